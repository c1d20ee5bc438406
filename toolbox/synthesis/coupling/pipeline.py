"""Coupling synthesis end to end for a teleoperation design (a ``[teleop]`` table).

:func:`synthesize_coupling` builds the loop (:mod:`.model`), solves :mod:`.problem`, verifies
with :mod:`.verify`, and writes into ``out`` (when given): ``<design>_synthesized.toml`` (the
design with the new ``Kp``, ``Kd`` and a filter ``<filter>_coupling`` with the new cut-off,
loadable by :func:`toolbox.design.load_design` and ``tics cosim``), ``synthesis.json``,
``report.md``, ``coupling_tradeoff.png``/``.csv`` and the velocity filter and coupling as
FMUs with the solved values compiled in (:mod:`.fmus`).

Without ``max_force_noise`` the bound is the force sigma of the design's own coupling (no
noisier than now).
"""

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from toolbox import io
from toolbox.errors import UserError
from toolbox.synthesis.base import SynthesisRun, check_keywords, failed_checks, resolve_options
from toolbox.synthesis.coupling.options import OPTIONS

#: Options of the verification and the report, not of the written specification.
_RUN_ONLY = ("cosim_runs", "cosim_along_runs", "mc_steps", "seed")


@dataclass
class CouplingSynthesis(SynthesisRun):
    """Outcome of :func:`synthesize_coupling` (see
    :class:`toolbox.synthesis.base.SynthesisRun`; ``solution`` is the
    :class:`~toolbox.synthesis.coupling.problem.CouplingSolution`).

    Attributes
    ----------
    Kp : float
        Coupling stiffness [N/m] (NaN without a solution).
    Kd : float
        Coupling damping [N.s/m].
    cutoff_hz : float
        Velocity-filter cut-off [Hz].
    max_force_noise : float
        The force-noise bound used [N] (given, or the design's own coupling's sigma).
    timings_s : dict
        Wall time of each step [s].
    """

    Kp: float = math.nan
    Kd: float = math.nan
    cutoff_hz: float = math.nan
    max_force_noise: float = math.nan
    timings_s: dict = field(default_factory=dict)

    @property
    def fmus(self):
        """Paths of the FMUs written (velocity filter, coupling)."""
        return [self.summary[k] for k in ("filter_fmu", "coupling_fmu") if k in self.summary]


def synthesize_coupling(design, *, out=None, front=True, **options):
    """Choose the virtual coupling's ``Kp``, ``Kd`` and the velocity filter's cut-off.

    Maximizes the coupling stiffness under a coupling-force noise bound, the sampled-data
    passivity condition and a stability margin (see :mod:`toolbox.synthesis.coupling.problem`).

    Parameters
    ----------
    design : toolbox.design.Design or str or path
        A design with a ``[teleop]`` table (``"teleop_phantom"``), or its file / name.
    out : str or path, optional
        Directory for the solved design, FMUs, report and ``synthesis.json``; ``None`` writes
        nothing.
    front : bool, optional
        Compute the Kd trade-off sweep for the report.
    **options
        Any of :data:`toolbox.synthesis.coupling.options.OPTIONS` (``max_force_noise`` [N],
        ``passivity_ports``, ``include_hand_damping``, ``coulomb_friction`` [N],
        ``min_stiffness`` [N/m], ``stability_margin``, ``cosim_runs``, ``cosim_along_runs``,
        ``mc_steps``) and ``seed``. Options not given come from the design's ``[synthesis]``
        table, then the defaults.

    Returns
    -------
    CouplingSynthesis
        ``status`` ``"optimal"`` with the verified gains, or ``"infeasible"`` / ``"unstable"``
        with the reason in ``message``; ``to_dict()`` is ``synthesis.json``.

    Raises
    ------
    UserError
        A design without ``[teleop]``, an unknown option or a value out of range, naming the
        parameter.
    """
    from toolbox.design import load_design

    design = design if hasattr(design, "sections") else load_design(design)
    if "teleop" not in design.sections:
        raise UserError(f"{design.path}: a coupling synthesis needs a [teleop] table (see "
                        "designs/teleop_phantom.toml)")
    check_keywords(options, OPTIONS, ("seed",))
    o = settings(options, design)
    timings = {}
    loop, spec = _timed(timings, "model", _specification, design, o)
    sol = _timed(timings, "solve", _solve, loop, spec)
    sweep = None
    if sol.feasible:
        _timed(timings, "verify", _verify, design, sol, o)
        sweep = _timed(timings, "tradeoff", _sweep, loop, sol, front)
    out = Path(out) if out is not None else None
    # the outputs belong together: recorded as one run (docs/reliability.md)
    with io.run_record(out, "toolbox.synthesize_coupling()"):
        return _outputs(design, o, spec, sol, sweep, timings, out)


def settings(given, design):
    """Resolved options: ``given`` (name -> value, ``None`` = not given), then the design's
    ``[synthesis]`` table, then the defaults; ``seed`` is shared with the filter options."""
    out, table = resolve_options(given, design, OPTIONS, allowed_extra=("seed",),
                                 what=" for a coupling synthesis")
    seed = given.get("seed")
    out["seed"] = seed if seed is not None else int(table.get("seed", 0))
    for name in ("cosim_runs", "cosim_along_runs", "mc_steps"):
        if out[name] is not None and out[name] < 0:
            raise UserError(f"expected >= 0, found {out[name]}", parameter=name)
    return out


def _timed(timings, key, fn, *args):
    t0 = time.perf_counter()
    result = fn(*args)
    timings[key] = time.perf_counter() - t0
    return result


def _specification(design, o):
    """The linearized loop and the :class:`CouplingSpec` of the settings."""
    from toolbox.synthesis.coupling import problem as cp
    from toolbox.synthesis.coupling import report as cr
    from toolbox.synthesis.coupling.model import coupling_loop

    loop = coupling_loop(design)
    bound = o["max_force_noise"]
    if bound is None:
        cfg = loop.cfg
        bound = cr.max_force_sigma(loop, cfg.Kp, cfg.Kd, cfg.filter.cutoff_hz)
        if not math.isfinite(bound):
            raise UserError(f"not given, and the design's own coupling ({design.name}) is "
                            "unstable: give a bound [N]", parameter="max_force_noise")
    spec = cp.CouplingSpec(max_force_noise=bound, passivity_ports=o["passivity_ports"],
                           include_hand_damping=o["include_hand_damping"],
                           coulomb_friction=o["coulomb_friction"],
                           min_stiffness=o["min_stiffness"],
                           stability_margin=o["stability_margin"])
    return loop, spec


def _solve(loop, spec):
    from toolbox.synthesis.coupling import problem as cp

    return cp.synthesize_coupling(loop, spec)


def _verify(design, sol, o):
    from toolbox.synthesis.coupling.verify import verify_coupling

    runs = "auto" if o["cosim_runs"] is None else o["cosim_runs"]
    verify_coupling(sol, design, mc_steps=o["mc_steps"], seed=o["seed"], cosim_runs=runs,
                    along_runs=o["cosim_along_runs"])


def _sweep(loop, sol, front):
    from toolbox.synthesis.coupling import report as cr

    return cr.kd_sweep(loop, sol) if front is not False else None


def _message(design, spec, sol, failed):
    """One line: the solution, the verification failure, or why there is no solution."""
    if not sol.feasible:
        if sol.conflicts is not None:
            return sol.conflicts.message
        if sol.status == "unstable":
            return ("every local optimum meeting the constraints is an unstable loop "
                    f"(spectral radius >= 1 - {spec.stability_margin:g}): the constraints do "
                    "not keep the loop damped enough")
        return f"no feasible coupling found ({sol.status})"
    if failed:
        return f"verification FAILED: {', '.join(failed)}"
    a = sol.achieved
    return (f"{design.name}: Kp {sol.Kp:.5g} N/m, Kd {sol.Kd:.4g} N.s/m, f_c "
            f"{sol.cutoff_hz:.4g} Hz ({sol.status}); rendered {a['rendered_stiffness']:.4g} "
            f"N/m; force sigma {a['sigma_max']:.4g} N (bound {spec.max_force_noise:.4g}); "
            "verified")


def _outputs(design, o, spec, sol, sweep, timings, out):
    """Write the solved design, FMUs, report and ``synthesis.json`` (when ``out``), and
    return the :class:`CouplingSynthesis`."""
    from toolbox.synthesis.coupling import report as cr
    from toolbox.synthesis.coupling.fmus import write_coupling_fmus

    toml_path, text = None, ""
    fmus, fmu_note = {}, None
    if sol.feasible:
        table = {k: v for k, v in o.items() if v is not None and k not in _RUN_ONLY}
        table["max_force_noise"] = float(spec.max_force_noise)
        table["result"] = {"Kp": sol.Kp, "Kd": sol.Kd, "cutoff_hz": sol.cutoff_hz,
                           "rendered_stiffness": sol.achieved["rendered_stiffness"],
                           "sigma_max": sol.achieved["sigma_max"],
                           "required_damping": sol.achieved["required_damping"],
                           "spectral_radius": sol.achieved["spectral_radius"],
                           "status": sol.status,
                           "verified": bool(sol.verification["passed"])}
        text = cr.solved_design_toml(design, sol, table)
        if out is not None:
            toml_path = out / f"{design.name}_synthesized.toml"
            io.write_text(toml_path, text)
            fmus, fmu_note = write_coupling_fmus(design, sol, out)
    paths = {}
    if out is not None:
        paths = cr.write_report(out, design, sol, sweep, toml_path.name if toml_path else None,
                                timings, fmu_note)
    summary = {"design": design.name, "kind": "coupling", **sol.to_dict(), **paths, **fmus,
               "timings_s": timings, "design_toml": str(toml_path) if toml_path else None}
    if out is not None:
        io.write_json(out / "synthesis.json", summary)
    failed = failed_checks(sol.verification) if sol.feasible else []
    return CouplingSynthesis(
        design.name, sol.status, sol.feasible and not failed,
        _message(design, spec, sol, failed), summary, out, text, sol if sol.feasible else None,
        failed, Kp=sol.Kp, Kd=sol.Kd, cutoff_hz=sol.cutoff_hz,
        max_force_noise=float(spec.max_force_noise), timings_s=timings)
