"""What one sweep point computes.

``predict`` (default)
    :func:`toolbox.analysis.predict.predict` of the derived design, flattened to one row per
    (space, coordinate, quantity, filter): joint and operational positions and every filter's
    derivative estimate, with the worst-case bound and the PQN sigma, plus the point's PQN
    validity verdict (empty when the design has no trajectory to check it on).
``montecarlo``
    A seeded exact-quantizer Monte Carlo (:func:`toolbox.analysis.montecarlo.monte_carlo`)
    along the design's ``[trajectory]``: the measured sigma of each operational position and
    of each velocity filter's output, with its batch-means confidence interval, next to the
    PQN sigma of the same quantity. The seed is the ``seed`` pseudo-key (default 0).

:func:`evaluate_point` runs in a worker process (local or Dask); it takes and returns plain
data so that it pickles, and it never raises: a failure becomes a ``failed`` result with its
message, so one bad point cannot take the others down.
"""

import hashlib
import math
import os
import socket
import time
import warnings

from toolbox.errors import UserError

EVALUATIONS = ("predict", "montecarlo")

#: Table columns each evaluation fills, in order.
COLUMNS = {
    "predict": ("space", "coordinate", "quantity", "filter", "unit", "bound", "sigma",
                "pqn_valid"),
    "montecarlo": ("space", "coordinate", "quantity", "filter", "unit", "sigma", "sigma_low",
                   "sigma_high", "sigma_pqn", "max_abs", "n_runs", "n_samples", "seed"),
}

#: Monte Carlo defaults: runs per point, and the run length (None: the trajectory's).
MC_RUNS = 20


def check_evaluation(evaluation, design, varies, options):
    """Check before any point runs that ``evaluation`` applies to ``design``.

    Parameters
    ----------
    evaluation : {"predict", "montecarlo"}
    design : toolbox.design.Design
        The base design.
    varies : sequence of Vary
    options : dict
        ``mc_runs`` (int) and ``mc_duration_s`` (float or None).

    Raises
    ------
    UserError
    """
    if evaluation not in EVALUATIONS:
        raise UserError(parameter="evaluate", message=f"expected one of {list(EVALUATIONS)}, found {evaluation!r}")
    seeded = any(v.is_seed for v in varies)
    if evaluation == "predict":
        if seeded:
            raise UserError(parameter="vary", key="seed", message="the predict evaluation is deterministic, so every "
                            "seed would give the same rows; use evaluate montecarlo")
        return
    if design.trajectory is None:
        raise UserError(parameter="evaluate", key="montecarlo", message=f"design {design.name!r} ({design.path}) has no "
                        f"[trajectory] table; expected a sinusoidal trajectory to simulate")
    if not any(f.derivative_order == 1 for f in design.filters):
        raise UserError(parameter="evaluate", key="montecarlo", message=f"design {design.name!r} has no velocity filter "
                        f"(derivative_order = 1) in [[filters]]")
    # validation needs numpy: imported here so that the `tics` parser stays light
    from toolbox.validation import LIMITS, check_samples

    runs = options.get("mc_runs", MC_RUNS)
    if isinstance(runs, bool) or not isinstance(runs, int) or not 2 <= runs <= LIMITS["runs"]:
        raise UserError(parameter="mc_runs", message=f"expected an integer in 2..{LIMITS['runs']}, found {runs!r}")
    duration = options.get("mc_duration_s")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise UserError(parameter="mc_duration_s", message=f"expected a positive duration [s], found {duration!r}")
    if duration is not None:
        check_samples(duration, design.rate_hz, "mc_duration_s", None)


def point_id(point, evaluation, options):
    """A key for the journal: the derived design, the evaluation, its options, the seed and
    the tics version."""
    from toolbox.sweep.points import canonical_json

    if evaluation == "montecarlo":
        used = {k: options.get(k) for k in sorted(options)}
        seed = 0 if point.seed is None else point.seed  # what montecarlo_rows runs with
    else:
        used, seed = {}, None
    import toolbox

    # The version is part of the key: a journal written by another release is not reused.
    text = canonical_json({"design": point.design_hash, "evaluate": evaluation,
                           "options": used, "seed": seed, "tics": toolbox.__version__})
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def make_task(point, evaluation, options):
    """The picklable work item of one point for :func:`evaluate_point`."""
    return {"index": point.index, "raw": point.raw, "path": point.path, "seed": point.seed,
            "evaluate": evaluation, "options": dict(options)}


def evaluate_point(task):
    """Evaluate one point (runs in a worker).

    Parameters
    ----------
    task : dict
        From :func:`make_task`.

    Returns
    -------
    dict
        ``index``, ``status`` (``"ok"`` or ``"failed"``), ``rows`` (list of dicts keyed by
        :data:`COLUMNS`), ``error`` (one line, failed only), ``warnings`` (list of str),
        ``elapsed_s``, ``host``, ``pid``.
    """
    from toolbox.design import parse_design

    start = time.perf_counter()
    out = {"index": task["index"], "status": "ok", "rows": [], "error": "", "warnings": []}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            design = parse_design(task["raw"], task["path"])
            if task["evaluate"] == "montecarlo":
                out["rows"] = montecarlo_rows(design, task["seed"], task["options"])
            else:
                out["rows"] = predict_rows(design)
        # A sweep must outlive any one point: whatever a point raises (a design value out of
        # range, a numerical failure) is that point's recorded result, not the sweep's end.
        except Exception as exc:  # noqa: BLE001
            out["status"] = "failed"
            out["error"] = one_line(exc)
            out["rows"] = []
    out["warnings"] = sorted({one_line(w.message) for w in caught})
    out["elapsed_s"] = time.perf_counter() - start
    out["host"] = socket.gethostname()
    out["pid"] = os.getpid()
    return out


def one_line(exc):
    """``Type: message`` on one line (the table and the journal hold one line per error)."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def _verdict(pqn):
    return "" if pqn is None or pqn.get("valid") is None else bool(pqn["valid"])


def predict_rows(design):
    """The tidy rows of :func:`toolbox.analysis.predict.predict` for ``design``."""
    from toolbox.analysis.predict import predict

    r = predict(design).to_dict()
    verdict = _verdict(r.get("pqn"))
    rows = []
    for j in r["joints"]:
        rows.append({"space": "joint", "coordinate": j["name"], "quantity": "position",
                     "filter": "", "unit": j["unit"], "bound": j["bound"], "sigma": j["sigma"],
                     "pqn_valid": verdict})
    for c in r["coordinates"]:
        p = c["position"]
        rows.append({"space": "operational", "coordinate": c["name"], "quantity": "position",
                     "filter": "", "unit": c["unit"], "bound": p["bound"], "sigma": p["sigma"],
                     "pqn_valid": verdict})
        for d in c["derivatives"]:
            rows.append({"space": "operational", "coordinate": c["name"],
                         "quantity": d["quantity"], "filter": d["filter"], "unit": d["unit"],
                         "bound": float(d["bound"]), "sigma": float(d["sigma"]),
                         "pqn_valid": verdict})
    return rows


def montecarlo_rows(design, seed, options):
    """Seeded exact-quantizer Monte Carlo of the operational position and velocity errors.

    Parameters
    ----------
    design : toolbox.design.Design
        With a ``[trajectory]``.
    seed : int or None
        ``numpy.random.default_rng`` seed; ``None`` means 0.
    options : dict
        ``mc_runs`` (runs per point) and ``mc_duration_s`` (run length [s], None for the
        trajectory's).

    Returns
    -------
    list of dict
    """
    from toolbox.analysis import filters as filt
    from toolbox.analysis import montecarlo as mc
    from toolbox.analysis.predict import predict

    if design.trajectory is None:
        raise UserError(f"design {design.name!r}: expected a [trajectory] for Monte Carlo")
    seed = 0 if seed is None else int(seed)
    runs = int(options.get("mc_runs", MC_RUNS))
    velocity = {f.name: filt.from_spec(f, design.dt) for f in design.filters
                if f.derivative_order == 1}
    res = mc.monte_carlo(design.kinematics(), design.trajectory, design.resolutions,
                         design.rate_hz, velocity, n_runs=runs, seed=seed,
                         duration_s=options.get("mc_duration_s"))
    theory = predict(design, pqn_verdict=False).to_dict()
    rows = []
    for j, coord in enumerate(theory["coordinates"]):
        est = res.operational[j]
        rows.append(_mc_row(coord["name"], "position", "", coord["unit"], est,
                            coord["position"]["sigma"], res, seed))
        for d in coord["derivatives"]:
            if d["filter"] in res.filtered:
                rows.append(_mc_row(coord["name"], d["quantity"], d["filter"], d["unit"],
                                    res.filtered[d["filter"]][j], float(d["sigma"]), res, seed))
    return rows


def _mc_row(coordinate, quantity, filter_name, unit, est, sigma_pqn, res, seed):
    return {"space": "operational", "coordinate": coordinate, "quantity": quantity,
            "filter": filter_name, "unit": unit, "sigma": est.sigma, "sigma_low": est.low,
            "sigma_high": est.high, "sigma_pqn": sigma_pqn, "max_abs": est.max_abs,
            "n_runs": res.n_runs, "n_samples": est.n_samples, "seed": seed}
