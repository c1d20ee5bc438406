"""``tics export-ssp DESIGN --out FILE.ssp``: the design's loop as an SSP 1.0 archive.

The archive holds ``SystemStructure.ssd`` (components, connectors with units, one parameter
set, connections, the step size as libcosim, OMSimulator and ecos read it) and the FMUs,
built with the blocks' parameter values as their own defaults (a tool that applies no
parameter set runs the design too); libcosim and ecos run it with our masters' traces, and ``tics cosim FILE.ssp`` runs it again
(see toolbox/cosim/ssp.py and docs/fmus.md). ``teleop_phantom``: the seven-FMU loop;
``phantom_experiment``: the ``sine_source3`` reference FMU driving the 1 mrad encoders.
"""

from pathlib import Path

from toolbox.cosim import ssp
from toolbox.studies import cosim_runs as studies
from toolbox.cosim.fmus import ensure_fmus
from toolbox.studies.phantom_experiment import experiment_diagram
from toolbox.systems.teleop import teleop_config, teleop_diagram
from toolbox.design import load_design
from toolbox.errors import UserError


def run(args):
    design = load_design(args.design)
    out = Path(args.out)
    if out.suffix != ".ssp":
        raise UserError(f"--out: expected a file name ending in .ssp, found {args.out!r}")
    if studies.kind(design) == "teleop":
        cfg = teleop_config(design)
        diagram = teleop_diagram(design, cfg)
        stop = cfg.duration_s
    else:
        fmus = ensure_fmus(["encoder_bank3", "sine_source3"])
        diagram = experiment_diagram(design, design.trajectory, None, fmus["encoder_bank3"],
                                     source_fmu=fmus["sine_source3"])
        stop = design.trajectory.duration_s
    path = ssp.export_ssp(diagram, out, stop_time=stop)
    print(f"tics export-ssp {design.name}: wrote {path} ({len(diagram.blocks)} FMUs, "
          f"{len(diagram.connections)} connections, step {diagram.dt:g} s)")
