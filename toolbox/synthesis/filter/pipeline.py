"""Filter synthesis end to end: options, specification, solve, verification, outputs.

:func:`synthesize_filter` is what ``tics synthesize`` runs for a design without a ``[teleop]``
table. Written into ``out`` (when given):

* ``<design>_synthesized.toml``: the design with the synthesized filter appended to its
  ``[[filters]]`` and a ``[synthesis]`` table (specification and verified results); it loads
  with :func:`toolbox.design.load_design` and works with every other command;
* ``<filter>.fmu``: the filter as the ``derivative_filter`` FMU (FMI 2.0, its matrices as
  defaults), for use in other FMI tools;
* ``synthesis.json``: every order's solution, verification numbers, infeasibility analysis;
* ``report.md``, ``orders.csv``, ``tradeoff.png`` and ``tradeoff.csv``.
"""

from dataclasses import dataclass, field
from pathlib import Path

from toolbox import io
from toolbox.errors import UserError
from toolbox.synthesis.base import (SynthesisRun, check_keywords, failed_checks,
                                    fmu_with_values, resolve_options)
from toolbox.synthesis.filter.options import FAMILIES, OPTIONS

#: Options that steer the run but are no part of the written specification.
_RUN_ONLY = ("mc_samples", "seed", "front")


@dataclass
class FilterSynthesis(SynthesisRun):
    """Outcome of :func:`synthesize_filter` (see :class:`toolbox.synthesis.base.SynthesisRun`).

    Attributes
    ----------
    specification : Specification
        What was asked (:mod:`toolbox.synthesis.filter.constraints`).
    result : SynthesisResult
        Every order solved, and the chosen one (``result.best``).
    front : list of dict or None
        The noise / band edge / delay trade-off rows.
    filter : toolbox.design.FilterSpec or None
        The synthesized filter, as the written design holds it.
    """

    specification: object = field(default=None, repr=False)
    result: object = field(default=None, repr=False)
    front: list | None = field(default=None, repr=False)
    filter: object = None

    @property
    def fmus(self):
        """Paths of the FMUs written."""
        return [self.summary["fmu"]] if self.summary.get("fmu") else []


def synthesize_filter(design, *, out=None, **options):
    """Synthesize a derivative filter under physical constraints, verified independently.

    Parameters
    ----------
    design : toolbox.design.Design or str or path
        The design, or a design file / bundled design name for :func:`toolbox.load_design`.
    out : str or path, optional
        Directory for the solved design, FMU, report and ``synthesis.json``; ``None`` writes
        nothing.
    **options
        Any of :data:`toolbox.synthesis.filter.options.OPTIONS` (``bandwidth_hz`` [Hz],
        ``band_tol_db`` [dB], ``max_delay_s`` [s], ``delay_at_hz`` [Hz], ``max_noise`` and
        ``max_worst_case`` [unit/s^d], ``objective``, ``family``, ``max_order``, ``order``,
        ``derivative_order``, ``coordinate``, ``mc_samples``, ``seed``, ...). Options not
        given come from the design's ``[synthesis]`` table, then the defaults.

    Returns
    -------
    FilterSynthesis
        ``status`` ``"optimal"`` (or ``"feasible_not_converged"``) with the verified filter,
        or ``"infeasible"`` with the conflicting constraints in ``message``; ``to_dict()`` is
        ``synthesis.json``.

    Raises
    ------
    UserError
        An unknown option, a value out of range or a specification that cannot be posed,
        naming the parameter (``bandwidth_hz: expected ...``).
    """
    design = _as_design(design)
    check_keywords(options, OPTIONS)
    o = settings(options, design)
    spec, result, front = solve(design, o)
    out = Path(out) if out is not None else None
    # the outputs belong together: recorded as one run (docs/reliability.md)
    with io.run_record(out, "toolbox.synthesize_filter()"):
        return _outputs(design, o, spec, result, front, out)


def _as_design(design):
    from toolbox.design import load_design

    return design if hasattr(design, "sections") else load_design(design)


def settings(given, design):
    """Resolved options: ``given`` (name -> value, ``None`` = not given), then the design's
    ``[synthesis]`` table, then the defaults."""
    out, _ = resolve_options(given, design, OPTIONS)
    if out["family"] not in FAMILIES:
        raise UserError(f"expected one of {list(FAMILIES)}, found {out['family']!r}",
                        parameter="family")
    if out["max_order"] < 1 or out["max_order"] > 12:
        raise UserError(f"expected an integer 1..12, found {out['max_order']}",
                        parameter="max_order")
    if out["order"] is not None and not 1 <= out["order"] <= 12:
        raise UserError(f"expected an integer 1..12, found {out['order']}", parameter="order")
    if out["mc_samples"] < 0:
        raise UserError(f"expected >= 0, found {out['mc_samples']}", parameter="mc_samples")
    return out


def build_specification(design, o):
    """A :class:`~toolbox.synthesis.filter.constraints.Specification` from resolved settings
    ``o`` (see :func:`settings`)."""
    from toolbox.synthesis.filter import constraints as sc

    src = sc.noise_source(design, o["coordinate"], "all" if o["all_configurations"] else None)
    obj = o["objective"]
    if obj not in sc.OBJECTIVES:
        raise UserError(f"expected one of {list(sc.OBJECTIVES)}, found {obj!r}",
                        parameter="objective")
    _check_below_nyquist(design, o)
    bw, delay, noise, worst = _constraints(sc, o)
    _check_objective_is_bounded(obj, bw, delay, noise, worst)
    return sc.Specification(o["derivative_order"], src, design.dt, obj, bandwidth=bw,
                            delay=delay, noise=noise, worst_case=worst)


def _check_below_nyquist(design, o):
    nyq = design.rate_hz / 2
    if o["bandwidth_hz"] is not None and not o["bandwidth_hz"] < nyq:
        raise UserError(f"expected a band edge below Nyquist ({nyq:g} Hz), found "
                        f"{o['bandwidth_hz']:g}", parameter="bandwidth_hz")
    if o["delay_at_hz"] is not None and not o["delay_at_hz"] < nyq:
        raise UserError(f"expected a frequency below Nyquist ({nyq:g} Hz), found "
                        f"{o['delay_at_hz']:g}", parameter="delay_at_hz")


def _constraints(sc, o):
    """``(bandwidth, delay, noise, worst_case)`` constraints of the settings; a bound on the
    quantity the objective optimizes is refused."""
    obj = o["objective"]
    if obj == "bandwidth":
        if o["bandwidth_hz"] is not None:
            raise UserError("the objective 'bandwidth' maximizes the band edge; give only "
                            "band_tol_db", parameter="bandwidth_hz")
        bw = sc.Bandwidth(None, o["band_tol_db"])
    else:
        bw = (sc.Bandwidth(o["bandwidth_hz"], o["band_tol_db"])
              if o["bandwidth_hz"] is not None else None)
    if obj == "delay" and o["max_delay_s"] is not None:
        raise UserError("the objective 'delay' minimizes the delay; give no bound",
                        parameter="max_delay_s")
    delay = (sc.Delay(o["max_delay_s"], o["delay_at_hz"])
             if o["max_delay_s"] is not None or o["delay_at_hz"] is not None or obj == "delay"
             else None)
    if obj == "noise" and o["max_noise"] is not None:
        raise UserError("the objective 'noise' minimizes the noise; give no bound",
                        parameter="max_noise")
    noise = sc.Noise(o["max_noise"]) if o["max_noise"] is not None else None
    worst = sc.WorstCase(o["max_worst_case"]) if o["max_worst_case"] is not None else None
    return bw, delay, noise, worst


def _check_objective_is_bounded(obj, bw, delay, noise, worst):
    """Each objective needs a constraint that stops it at a useful filter."""
    if obj == "noise" and bw is None and (delay is None or delay.max_s is None):
        raise UserError("objective 'noise' needs a bandwidth or delay constraint "
                        "(bandwidth_hz or max_delay_s): the least-noise filter is otherwise "
                        "the one that passes nothing")
    if obj == "delay" and bw is None and noise is None and worst is None:
        raise UserError("objective 'delay' needs a noise or bandwidth constraint (max_noise, "
                        "bandwidth_hz or max_worst_case)")
    if obj == "bandwidth" and noise is None and worst is None and (
            delay is None or delay.max_s is None):
        raise UserError("objective 'bandwidth' needs a noise, worst-case or delay constraint")


def solve(design, o):
    """Solve, verify and return ``(spec, result, front)`` for resolved settings ``o``."""
    from toolbox.synthesis.filter.problem import synthesize
    from toolbox.synthesis.filter.tradeoff import tradeoff_front
    from toolbox.synthesis.filter.verify import verify_solution

    spec = build_specification(design, o)
    orders = (o["order"],) if o["order"] is not None else tuple(range(1, o["max_order"] + 1))
    result = synthesize(spec, o["family"], orders, shared_cutoff=not o["per_stage_cutoffs"],
                        pole_margin=o["pole_margin"])
    for s in result.solutions:
        if s.feasible:
            # The Monte Carlo is the costly check: run it on the chosen order only.
            verify_solution(s, design, o["mc_samples"] if s is result.best else 0, o["seed"])
    front = None
    if o["front"]:
        front = tradeoff_front(spec, o["family"], orders, shared_cutoff=not o["per_stage_cutoffs"],
                               pole_margin=o["pole_margin"])
    return spec, result, front


def solved_design(design, o, spec, best):
    """``(filter name, FilterSpec, TOML text)`` of the design with the chosen filter."""
    from toolbox.synthesis.design_output import design_toml

    name = o["filter_name"] or f"synthesized_d{spec.derivative_order}"
    fspec = best.filter_spec(name)
    table = {k: v for k, v in o.items() if v is not None and k in OPTIONS and
             k not in _RUN_ONLY}
    table["result"] = {"filter": name, "family": best.family.kind,
                       "order": best.family.order, "status": best.status,
                       "sigma": best.achieved["sigma"], "delay_s": best.achieved["delay_s"],
                       "verified": bool(best.verification and best.verification["passed"])}
    edge = best.parameters.get("band_edge_hz")
    if edge is not None:
        table["result"]["band_edge_hz"] = edge
    text = design_toml(design, [fspec], table,
                       header=f"{design.name} with a synthesized filter (tics synthesize).\n"
                              f"Objective {spec.objective}; see report.md next to this file.")
    return name, fspec, text


def _filter_fmu(design, fspec, out):
    """The synthesized filter as the ``derivative_filter`` FMU in ``out``; ``(path, note)``."""
    from toolbox.analysis.filters import from_spec
    from toolbox.models.filter_block import filter_parameters

    if out is None:
        return None, "Filter FMU not written: no output directory"
    path, error = fmu_with_values("derivative_filter", out / f"{fspec.name}.fmu",
                                  filter_parameters(from_spec(fspec, design.dt)))
    if path is None:
        return None, f"Filter FMU not written: {error}"
    return path, (f"Filter FMU {Path(path).name}: the derivative_filter FMU (FMI 2.0, the "
                  "synthesized filter's matrices as defaults) applied to each of its channels, "
                  "output held one communication step (toolbox.models.filter_block)")


def _outputs(design, o, spec, result, front, out):
    """Write the solved design, FMU, report and ``synthesis.json`` (when ``out``), and
    return the :class:`FilterSynthesis`."""
    from toolbox.synthesis.filter.report import write_report

    summary = result.to_dict()
    summary["design"] = design.name
    best = result.best
    name = fspec = toml_path = None
    text = ""
    if best is not None:
        name, fspec, text = solved_design(design, o, spec, best)
        if out is not None:
            toml_path = out / f"{design.name}_synthesized.toml"
            io.write_text(toml_path, text)
        summary["design_toml"] = str(toml_path) if toml_path is not None else None
        summary["filter"] = name
    fmu, note = _filter_fmu(design, fspec, out) if best is not None else (None, "no filter")
    if out is not None:
        summary.update(write_report(out, design, result, front,
                                    toml_path.name if toml_path is not None else None,
                                    name or "synthesized", note if best is not None else None))
    summary["fmu"], summary["fmu_note"] = fmu, note
    if out is not None:
        io.write_json(out / "synthesis.json", summary)
    failed = failed_checks(best.verification) if best is not None else []
    return FilterSynthesis(
        design.name, best.status if best is not None else result.status,
        best is not None and not failed, _message(design, spec, result, failed), summary, out,
        text, best, failed, specification=spec, result=result, front=front, filter=fspec)


def _message(design, spec, result, failed):
    """One line: the chosen filter, the verification failure, or why there is none."""
    from toolbox.synthesis.filter.report import derivative_unit

    best = result.best
    if best is None:
        rep = next((s.conflicts for s in result.solutions if s.conflicts is not None), None)
        if rep is not None:
            return rep.message
        return ("no order converged to a feasible filter "
                f"({', '.join(s.status for s in result.solutions)})")
    if failed:
        return f"verification FAILED for {best.family.label}: {', '.join(failed)}"
    a = best.achieved
    return (f"{design.name}: {best.family.label} ({best.status}): sigma {a['sigma']:.4g} "
            f"{derivative_unit(spec.source.unit, spec.derivative_order)}, "
            f"{a['delay_measure']} {a['delay_s'] * 1e3:.4g} ms, band edge "
            f"{best.parameters.get('band_edge_hz') or float('nan'):.4g} Hz; verified")
