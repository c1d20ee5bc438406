"""The co-simulation study of a design, as run by ``tics cosim`` and the demo.

A design with ``[teleop]`` runs the teleoperation loop (traces and plots) and the
coupling-force noise study; a design with ``[trajectory]`` and ``[experiment]`` runs the
paper's section VI experiment (Figs. 12 and 13: the paper's commensurate motion and an
incommensurate variant with a dither).
"""

import math
import warnings
from pathlib import Path

from toolbox.cosim import kernel
from toolbox.studies import experiment_figures as figures
from toolbox.cosim.fmus import ensure_fmus
from toolbox.studies import phantom_experiment
from toolbox.studies import teleop_noise as tn
from toolbox.systems.teleop import AXES, teleop_config, teleop_diagram
from toolbox.errors import UserError
from toolbox.io import write_json
from toolbox.validation import check_samples


def kind(design):
    """``"teleop"`` or ``"experiment"``; UserError for a design with neither."""
    if "teleop" in design.sections:
        return "teleop"
    if design.trajectory is not None and "experiment" in design.sections:
        return "experiment"
    raise UserError(f"{design.path}: nothing to co-simulate: expected a [teleop] table "
                    "(teleoperation loop) or [trajectory] with [experiment] (encoder "
                    "experiment)")


def run_teleop(design, out, duration=None, fmu_dir=None, progress=True, noise=None,
               ordering=None, threads=None):
    """Traces of the teleoperation loop and the noise study; returns the summary dict.

    ``noise`` overrides the study's grid: dict with ``kd``, ``cutoffs_hz``, ``n_runs``.
    ``ordering`` overrides the design's ``[cosim] ordering`` for the traces run, ``threads``
    the kernel's (:func:`toolbox.cosim.kernel.simulate`).
    """
    out = Path(out)
    cfg = teleop_config(design)
    duration = cfg.duration_s if duration is None else duration
    check_samples(duration, design.rate_hz, "duration", None)
    dia = teleop_diagram(design, cfg, fmu_dir)
    res = kernel.simulate(dia, duration, ordering=ordering or cfg.ordering, threads=threads)
    files = list(res.save(out, "teleop_traces"))
    files.append(res.plot(out / "teleop_traces.png", [
        ("z [m]", ["master.p_z", "slave.p_z", "master.pd_z"]),
        ("x, y [m]", ["master.p_x", "slave.p_x", "master.p_y", "slave.p_y"]),
        ("force [N]", [f"coupling.F_{a}" for a in AXES] + ["slave.F_wall_z"]),
        ("penetration [m]", ["slave.penetration"])],
        title=f"{design.name}: master, slave, coupling force, wall"))
    with warnings.catch_warnings():
        # an unstable linearized loop is a result (flagged in the rows), not a problem
        warnings.simplefilter("ignore", RuntimeWarning)
        rows = tn.study(design, fmu_dir, progress, **{"contact": True, **(noise or {})})
    files += figures.teleop_noise_outputs(rows, out)
    valid = [r for r in rows if r.pqn_holds and r.stable]
    summary = {
        "design": design.name, "kind": "teleop", "duration_s": duration,
        "steps": res.info["steps"], "ordering": res.info["ordering"], "kernel_us_per_step": res.info["wall_s"] / res.info["steps"] * 1e6,
        "kernel_threads": res.info["threads"],
        "max_coupling_force_N": float(max(abs(res[f"coupling.F_{a}"]).max() for a in AXES)),
        "max_penetration_m": float(res["slave.penetration"].max()),
        "noise_rows": len(rows), "noise_rows_pqn_valid": len(valid),
        "noise_rows_agree_10pct": sum(r.agrees for r in valid),
        "worst_relative_where_valid": max((abs(r.relative) for r in valid), default=None),
        "unstable_cases": sorted({(r.Kd, r.cutoff_hz) for r in rows if not r.stable}),
        "files": [str(f) for f in files],
    }
    summary["rows"] = [r.to_json() for r in rows]
    write_json(out / "summary.json", summary)
    return summary


def variant_label(design, dither=None):
    """Label of an experiment variant: the paper's motion, or it plus the dither."""
    f = design.trajectory.frequency_hz
    if dither is None:
        return f"{f:g} Hz (paper)"
    return (f"{f:g} Hz + {math.degrees(dither.amplitude_rad):.3g} deg at "
            f"{dither.frequency_hz:.3f} Hz (incommensurate)")


def run_experiment(design, out, duration=None, fmu_dir=None, progress=True, n_runs=None,
                   configurations=None, threads=None):
    """Figs. 12-13 by co-simulation: the paper's motion and the incommensurate variant
    (the same motion plus the dither of :mod:`toolbox.studies.phantom_experiment`);
    ``threads``: the kernel's for the traces run (its one FMU runs on one thread)."""
    from toolbox.analysis.pqn_validity import check_design

    out = Path(out)
    cfg = phantom_experiment.experiment_config(design, n_runs=n_runs, duration_s=duration)
    variants = {}
    for dither in (None, cfg.dither):
        variants[variant_label(design, dither)] = phantom_experiment.study(
            design, cfg, None, configurations, fmu_dir, progress, dither=dither)
    files = figures.experiment_tables(variants, out) + figures.experiment_figures(variants, out)
    # one run's traces, as every co-simulation leaves them
    fmu = ensure_fmus(["encoder_bank3"], fmu_dir)["encoder_bank3"]
    dia = phantom_experiment.experiment_diagram(design, design.trajectory, None, fmu)
    res = kernel.simulate(dia, cfg.duration_s, threads=threads)
    files += list(res.save(out, "experiment_traces"))
    files.append(res.plot(out / "experiment_traces.png", [
        ("q [rad]", [f"reference.q{i}" for i in (1, 2, 3)]),
        ("measured q [rad]", [f"enc.position_measured_{i}" for i in (1, 2, 3)])],
        title=f"{design.name}: reference and 1 mrad encoder readings"))
    verdict = check_design(design)
    summary = {"design": design.name, "kind": "experiment", "n_runs": cfg.n_runs,
               "duration_s": cfg.duration_s, "pqn_verdict": verdict.to_dict(),
               "confidence": phantom_experiment.CONFIDENCE,
               "family_confidence": phantom_experiment.FAMILY_CONFIDENCE,
               "variants": {}, "files": [str(f) for f in files]}
    frac = lambda c: f"{c[0]}/{c[1]}"  # noqa: E731
    for label, r in variants.items():
        a = phantom_experiment.agreement(r)
        dev = [abs(x["simulation"] / x["theory"] - 1) for x in r["derivative"]]
        dev_along = [abs(x["departure"]) for x in r["derivative"]]
        summary["variants"][label] = {
            "frequency_hz": r["frequency_hz"], "dither": r["dither"],
            "levels_per_sample_peak": r["levels_per_sample_peak"],
            "slow_step_fraction": r["slow_step_fraction"],
            "whiteness_bound": r["whiteness_bound"],
            "linearization_remainder": r["linearization_remainder"],
            "position_in_interval": frac(a["position"]),
            "velocity_in_interval": frac(a["velocity"]),
            "acceleration_in_interval": frac(a["acceleration"]),
            "derivative_in_interval": frac(a["derivative"]),
            "outside_interval": a["outside"], "expected_outside": a["expected_outside"],
            "binomial_p": a["binomial_p"],
            "n_cases": r["n_cases"], "case_confidence": r["case_confidence"],
            "in_joint_interval": frac(a["joint"]), "agrees_jointly": a["agrees"],
            "max_rel_departure_along": a["max_departure"],
            "max_departure_in_halfwidths": a["max_departure_halfwidths"],
            "position_max_rel_departure_theory": max(abs(x["simulation"] / x["theory"] - 1) for x in r["position"]),
            "position_max_rel_departure_along": max(abs(x["departure"]) for x in r["position"]),
            "position_max_linearization": max(abs(x["theory"] / x["theory_along"] - 1) for x in r["position"]),
            "derivative_max_rel_departure_theory": max(dev),
            "derivative_max_rel_departure_along": max(dev_along),
            "derivative_median_rel_departure_along": sorted(dev_along)[len(dev_along) // 2],
            "derivative_in_joint_interval_sine": frac(a["sine"]),
            "derivative_in_interval_sine": frac(a["sine_95"]),
            "derivative_max_rel_departure_sine": max(abs(x["simulation"] / x["theory_sine"] - 1)
                                                     for x in r["derivative"]),
        }
    write_json(out / "summary.json", summary)
    return summary
