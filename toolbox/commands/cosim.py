"""``tics cosim DESIGN|FILE.ssp [--duration S] [--ordering O] [--threads N] [--out DIR]``:
run a co-simulation.

``FILE.ssp`` (an SSP 1.0 archive, ours or another tool's, see toolbox/cosim/ssp.py): its
components with their parameter values, connections with their transformations, step size
and default experiment, run in the kernel (``--master fmpy``: the reference master); every
output of every component is traced into ``DIR/<archive name>/traces.{npz,csv}``.

``teleop_phantom`` (a design with ``[teleop]``): the seven-FMU teleoperation loop (traces,
plots) and the predicted vs co-simulated coupling-force noise over Kd and filter cut-off.
``phantom_experiment`` (``[trajectory]`` and ``[experiment]``): the paper's Figs. 12-13 by
co-simulation, for the paper's motion and for an incommensurate variant (the same motion
plus a fast dither). Writes into
``DIR/<design name>/``; prints a summary.
"""

import math
import tempfile
from pathlib import Path

from toolbox.studies import cosim_runs as studies
from toolbox.design import load_design
from toolbox.errors import UserError
from toolbox.io import write_json


def run(args):
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration: expected a positive number of seconds, found "
                        f"{args.duration!r}")
    if args.design.endswith(".ssp"):
        return _run_ssp(args)
    threads = {} if getattr(args, "threads", None) is None else {"threads": args.threads}
    if args.master != "kernel":
        raise UserError("--master: a design runs in the kernel; expected 'kernel', found "
                        f"{args.master!r} (--master fmpy is for FILE.ssp)")
    design = load_design(args.design)
    out = Path(args.out) / design.name
    what = studies.kind(design)
    if what == "teleop":
        s = studies.run_teleop(design, out, args.duration, ordering=args.ordering, **threads)
        threads_used = f"{s['kernel_threads']} thread{'s' if s['kernel_threads'] > 1 else ''}"
        print(f"tics cosim {design.name}: {s['steps']} steps ({s['ordering']}), kernel "
              f"{s['kernel_us_per_step']:.2f} us/step ({threads_used}), peak coupling force "
              f"{s['max_coupling_force_N']:.3g} N, peak wall "
              f"penetration {s['max_penetration_m'] * 1e3:.3g} mm")
        print(f"  force noise: {s['noise_rows_agree_10pct']}/{s['noise_rows_pqn_valid']} cases "
              f"within 10 % of the Lyapunov prediction where PQN holds (worst "
              f"{(s['worst_relative_where_valid'] or 0) * 100:.1f} %); "
              f"{s['noise_rows'] - s['noise_rows_pqn_valid']} rows flagged "
              f"(PQN not holding or loop unstable: {s['unstable_cases']})")
    else:
        if args.ordering not in (None, "jacobi"):
            raise UserError(f"--ordering: {design.name} runs its open-loop experiment with the "
                            f"Jacobi rule; expected 'jacobi', found {args.ordering!r}")
        s = studies.run_experiment(design, out, args.duration, **threads)
        print(f"tics cosim {design.name}: {s['n_runs']} Monte Carlo runs of "
              f"{s['duration_s']:g} s per case; PQN verdict: "
              f"{'valid' if s['pqn_verdict']['valid'] else 'NOT valid'}")
        for label, v in s["variants"].items():
            print(f"  {label}: theory along the motion inside the 95 % interval for positions "
                  f"{v['position_in_interval']}, velocities {v['velocity_in_interval']}, "
                  f"accelerations {v['acceleration_in_interval']} ({v['outside_interval']} "
                  f"outside, {v['expected_outside']:.1f} expected); joint test (Bonferroni, "
                  f"family 95 %): {v['in_joint_interval']} "
                  f"{'AGREE' if v['agrees_jointly'] else 'DEPART'}; largest departure "
                  f"{v['max_rel_departure_along'] * 100:.2f} % "
                  f"({v['max_departure_in_halfwidths']:.2f} half-widths); PQN at the centre "
                  f"departs up to {v['derivative_max_rel_departure_theory'] * 100:.1f} % "
                  f"(derivatives), {v['position_max_rel_departure_theory'] * 100:.1f} % "
                  f"(positions); the sine's error correlation (expected, not PQN) is inside "
                  f"{v['derivative_in_joint_interval_sine']} derivative Bonferroni intervals "
                  f"(largest departure {v['derivative_max_rel_departure_sine'] * 100:.2f} %)")
    print(f"  wrote {out}/summary.json and {len(s['files'])} files")


def _run_ssp(args):
    """Run an SSP archive; traces and a summary into ``DIR/<archive name>/``."""
    from toolbox.cosim import kernel, master_fmpy, ssp

    path = Path(args.design)
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    out = Path(args.out) / path.stem
    master = {"kernel": kernel, "fmpy": master_fmpy}[args.master]
    options = {}
    if getattr(args, "threads", None) is not None:
        if args.master != "kernel":
            raise UserError(f"--threads: the fmpy master runs on one thread; expected no "
                            f"--threads with --master fmpy, found --threads {args.threads}")
        options["threads"] = args.threads
    with tempfile.TemporaryDirectory(prefix="tics-ssp-") as tmp:
        archive = ssp.read_ssp(path, tmp)
        duration = args.duration
        if duration is None:
            if archive.stop_time is None or not archive.stop_time > archive.start_time:
                raise UserError(f"{path}: DefaultExperiment has no stopTime after its startTime; "
                                "give --duration")
            duration = archive.stop_time - archive.start_time
        res = master.simulate(archive.diagram, duration, t0=archive.start_time,
                              ordering=args.ordering, **options)
    d = archive.diagram
    files = list(res.save(out, "traces"))
    summary = {"archive": str(path), "kind": "ssp", "components": len(d.blocks),
               "connections": len(d.connections), "step_s": d.dt,
               "start_time_s": archive.start_time, "duration_s": duration,
               "steps": res.info["steps"], "master": res.info["master"],
               "threads": res.info.get("threads", 1),
               "ordering": res.info["ordering"], "traces": len(res.names),
               "stopped": res.info.get("stopped")}
    write_json(out / "summary.json", summary)
    print(f"tics cosim {path.name}: {len(d.blocks)} components, {len(d.connections)} "
          f"connections, {res.info['steps']} steps of {d.dt:g} s ({res.info['ordering']}, "
          f"{res.info['master']})")
    if res.info.get("stopped"):
        st = res.info["stopped"]
        print(f"  stopped at t = {st['t']:g} s by {st['block']}: {st['reason']}")
    print(f"  wrote {out}/summary.json and {len(files)} files")
