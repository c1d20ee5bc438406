"""The diagnosis: replay a log with the nominal model, test the residuals, fit every
catalog candidate, name the cause and measure the gain.

:func:`diagnose` computes everything in memory (nothing is written); :mod:`toolbox.diagnose.
report` writes ``diagnosis.json``, the extended design, FMUs and the HTML report.

Replay modes, chosen from the log's columns and the design:

``reference``
    every joint has ``q<i>_ref``: the reference drives the encoder model; the encoder
    effects of :mod:`toolbox.diagnose.effects` are the candidates.
``closed_loop``
    one joint with ``q1_cmd`` and ``u1`` and a ``[controller]`` in the design: the nominal
    plant, quantizer and controller are replayed on the setpoint; plant candidates of
    :mod:`toolbox.diagnose.plant_effects`.
``free_response``
    the design's ``[experiment]`` is ``kind = "free_response"``: a released pendulum.
``input``
    one joint with ``u1`` (no setpoint or no controller) and a ``[dynamics]`` table: the
    logged effort drives the plant open loop; candidate ``coulomb_friction``.
``statistics``
    only ``q<i>``: the measured count-step structure and derivative-noise statistics are
    compared with the quantization model's prediction.
"""

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from toolbox.diagnose import effects as fx
from toolbox.diagnose import plant_effects as pe
from toolbox.diagnose import residual_tests as rt
from toolbox.diagnose import select
from toolbox.diagnose.effects import gaussian_nll
from toolbox.diagnose.log import Log, read_log, sensors
from toolbox.diagnose.replay import encoder_parameters, simulate_encoder
from toolbox.errors import UserError

#: short sentence per cause for the evidence
MEANING = {
    "none": "the nominal model explains the data",
    "resolution": "the true counts per unit differ from the design's",
    "cyclic_error": "an error periodic in the joint position",
    "backlash": "direction-dependent lost motion",
    "delay": "a constant latency of the reading",
    "sample_jitter": "random error of the sampling instants",
    "additive_noise": "white noise beyond quantization",
    "missed_counts": "lost or extra counts that accumulate",
    "joint_coupling": "encoders reading coupled coordinates",
    "coulomb_friction": "dry friction in the plant",
    "resonance": "an unmodelled flexible mode",
    "elasticity": "a compliant transmission between the two sensors",
    "sampling_irregularity": "samples repeated, dropped or taken off their recorded instants",
    "force_ripple": "an effort ripple periodic in position",
    "unexplained": "a significant discrepancy that no catalog effect explains",
}


@dataclass
class Diagnosis:
    """Result of :func:`diagnose` (docs/diagnosis.md gives the JSON form)."""

    log: str
    design: object
    mode: str
    cause: str
    joint: int | None
    parameters: dict
    candidates: list
    evidence: list
    gain: dict
    tests: dict = field(default_factory=dict, repr=False)        # label -> [TestResult]
    tests_after: dict = field(default_factory=dict, repr=False)
    plots: dict = field(default_factory=dict, repr=False)        # before/after traces
    extension: dict = field(default_factory=dict, repr=False)    # section -> table updates
    fitted: object = field(default=None, repr=False)
    figures: list = field(default_factory=list, repr=False)     # set by write_outputs
    causes: list = field(default_factory=list)    # every cause, in the order added
    logs: list = field(default_factory=list)      # every log diagnosed together

    def __post_init__(self):
        if not self.logs:
            self.logs = [self.log]
        if not self.causes and self.cause not in ("none", "unexplained"):
            self.causes = [{"cause": self.cause, "joint": self.joint,
                            "parameters": self.parameters,
                            "gain": {"before": self.gain["before"],
                                     "after": self.gain["after"]}}]


def replay_mode(design, log):
    """The replay mode for a log (see the module docstring)."""
    if pe.experiment_table(design) is not None:
        return "free_response"
    refs = set(log.q_ref) | set(log.q_motor)
    if refs and len(refs) == log.n_joints:
        return "reference"
    if log.n_joints == 1 and 0 in log.q_cmd and 0 in log.u \
            and design.sections.get("controller") is not None:
        return "closed_loop"
    if log.n_joints == 1 and 0 in log.u and "dynamics" in design.sections:
        return "input"
    return "statistics"


def _as_logs(logs, design):
    """A list of :class:`~toolbox.diagnose.log.Log` from a path, a Log, or a list of them."""
    items = logs if isinstance(logs, (list, tuple)) else [logs]
    if not items:
        raise UserError("logs: expected at least one log, found none")
    return [x if isinstance(x, Log) else read_log(x, design) for x in items]


def diagnose(logs, design):
    """Diagnose one log, or several runs of one setup together, against a design.

    Parameters
    ----------
    logs : str, path, Log, or a list of them
        Several logs are diagnosed together: their parameters are shared (each run keeps
        its own offset and initial state), e.g. asymmetric Coulomb friction from a positive
        and a negative run.
    design : toolbox.design.Design

    Returns
    -------
    Diagnosis
    """
    logs = _as_logs(logs, design)
    modes = [replay_mode(design, lg) for lg in logs]
    if len(set(modes)) > 1:
        raise UserError(f"{logs[modes.index(modes[-1])].path}: replay mode {modes[-1]!r} "
                        f"differs from {logs[0].path}'s {modes[0]!r}; logs diagnosed together "
                        "must carry the same columns")
    mode = modes[0]
    fn = {"reference": _reference, "closed_loop": _closed_loop, "input": _input_driven,
          "free_response": _free_response, "statistics": _statistics}[mode]
    if mode in ("reference", "closed_loop", "input"):
        diag = fn(design, logs)
    else:
        if len(logs) > 1:
            raise UserError(f"{logs[1].path}: several logs are diagnosed together in the "
                            f"reference, closed-loop and input-driven modes; {mode!r} takes "
                            "one log")
        diag = fn(design, logs[0])
    diag.logs = [lg.path for lg in logs]
    return diag


def _candidate(cause, joint, score, parameters):
    return {"cause": cause, "joint": joint, "score": float(score), "parameters": parameters}


def _failed(tests):
    return [t for t in tests if t.significant]


def _describe(cause, params, unit, delta):
    def q(v):
        return f"{v:.4g} {unit} ({v / delta:.3g} counts)"

    if cause == "resolution":
        return (f"resolution {params['resolution']:.6g} {unit} instead of {delta:.6g} "
                f"({params['resolution'] / delta:.4f} times the design's)")
    if cause == "cyclic_error":
        return (f"cyclic error of amplitude {q(params['amplitude'])}, period "
                f"{params['period']:.5g} {unit} ({params['period'] / delta:.1f} counts), phase "
                f"{params['phase']:.3f} rad")
    if cause == "backlash":
        return f"backlash of total width {q(params['width'])}"
    if cause == "delay":
        return f"reading delayed by {params['delay_s'] * 1e3:.4g} ms"
    if cause == "sample_jitter":
        return f"sampling instants off by {params['jitter_std_s'] * 1e6:.4g} us rms"
    if cause == "additive_noise":
        return f"white noise of {q(params['noise_std'])} rms before quantization"
    if cause == "missed_counts":
        return f"{params['rate_per_s']:.3g} missed counts per second"
    if cause == "joint_coupling":
        m = np.array(params["matrix"])
        off = m - np.diag(np.diag(m))
        i, j = np.unravel_index(np.argmax(np.abs(off)), m.shape)
        return f"joint {i + 1} reads {m[i, j]:+.4g} times joint {j + 1} (largest coupling)"
    if cause == "coulomb_friction":
        s = f"Coulomb friction {params['coulomb']:.4g} {unit}"
        if "asymmetry" in params and params["asymmetry"] is None:
            s += " (symmetric: the asymmetry is not identifiable from these runs)"
        if params.get("asymmetry") is not None:
            s += (f" with asymmetry {params['asymmetry']:+.3g} {unit} (Fc+ = "
                  f"{params['coulomb'] + params['asymmetry']:.4g}, Fc- = "
                  f"{params['coulomb'] - params['asymmetry']:.4g})")
        return s
    if cause == "elasticity":
        return f"transmission stiffness {params['stiffness']:.4g} {unit}-effort per {unit}"
    if cause == "sampling_irregularity":
        return (f"{100 * params['repeat_fraction']:.2g} % of samples repeated, "
                f"{100 * params['drop_fraction']:.2g} % dropped, timing error "
                f"{params['timing_std_s'] * 1e6:.3g} us rms")
    if cause == "force_ripple":
        return (f"effort ripple of amplitude {params['amplitude']:.4g}, period "
                f"{params['period']:.4g}, phase {params['phase']:.3f} rad")
    if cause == "resonance":
        return (f"flexible mode at {params['frequency_hz']:.4g} Hz, damping ratio "
                f"{params['damping_ratio']:.3g}")
    return ""


# ----------------------------------------------------------------------------- reference
#: at most this many causes are added to one model
MAX_STEPS = 5


@dataclass
class _Candidate:
    """One candidate extension at a step of the forward selection."""

    cause: str
    joint: int | None           # 1-based, None for a cross-joint effect
    dn: float                   # NLL change against the current model (robust scale)
    dk: int                     # parameters added
    size: float                 # rms change of the model [counts]
    z: np.ndarray               # standardized residual of the extended model
    fit: object                 # Fit or CrossFit
    model: object = None        # the extended JointModel (per-joint effects)
    score: float = math.inf
    confounded: str = ""        # why another candidate explains the same (not named)
    last: float | None = None   # its score at the last step it was scored (first step's)


def _sensor_reference(design, log, i):
    """(reference, its quantization variance, what it is) of joint ``i`` in one log: the
    high-resolution ``q<i>_ref``, else the motor-side sensor ``q<i>_motor`` of a pair."""
    if i in log.q_ref:
        return log.q_ref[i], 0.0, "reference"
    res = _motor_resolution(design, i)
    return log.q_motor[i], (res ** 2 / 12 if res else 0.0), "motor-side sensor"


def _motor_resolution(design, i):
    """Motor-side sensor resolution referred to joint ``i`` [rad or m], or None."""
    res = sensors(design).motor_resolution
    return res[i] if i < len(res) else None


def _joint_data(design, logs):
    """Per joint, the runs concatenated (each run keeps its own offset through ``seg``)."""
    out = []
    gear = sensors(design).gear_ratio
    for i, jt in enumerate(design.joints):
        parts = [_sensor_reference(design, lg, i) for lg in logs]
        qr = np.concatenate([p[0] for p in parts])
        v = np.concatenate([np.gradient(p[0], lg.t) for p, lg in zip(parts, logs)])
        a = np.concatenate([np.gradient(np.gradient(p[0], lg.t), lg.t)
                            for p, lg in zip(parts, logs)])
        t = np.concatenate([lg.t for lg in logs])
        q = np.concatenate([lg.q[:, i] for lg in logs])
        u = (np.concatenate([lg.u[i] for lg in logs])
             if all(i in lg.u for lg in logs) else None)
        seg = (np.concatenate([np.full(lg.n_samples, k) for k, lg in enumerate(logs)])
               if len(logs) > 1 else None)
        # one motor revolution in joint motion, where the reference is the motor side
        turn = (2 * math.pi / abs(gear[i]) if parts[0][2] == "motor-side sensor" else None)
        out.append(fx.JointData(i, jt.type, jt.resolution, t, q, qr, v, a, u, seg,
                                None, max(p[1] for p in parts), turn))
    return out


def _nominal_replay(joints):
    """The joints as the nominal model records them: the reference through the CasADi
    encoder with the design's resolution (zero offset matched to the log)."""
    return [_replay_mean(d, d.q_ref) for d in joints]


def _replay_mean(d, mean, phase=0.0):
    """Joint data whose recording is the modelled disk position ``mean`` through the CasADi
    encoder (an ideal quantizer of the joint's grid, zero offset matched to the log, then
    moved by ``phase`` counts)."""
    # a grid coarser by a whole factor is replayed as it is (see _coarse_grids)
    delta = d.delta * fx.count_step_gcd(d.q, d.delta)
    # encoder zero: truncation puts q - mean in (-Delta, 0] about the offset
    offset = float(np.mean(d.q - mean) + delta / 2) + phase * delta
    offset -= delta * math.floor(offset / delta)
    p = encoder_parameters(d.kind, delta, offset=offset)
    v = d.v if mean is d.q_ref else np.gradient(mean, d.t)
    counts, _ = simulate_encoder(d.kind, d.t, mean, v, p)
    return d.with_(q=counts * delta)


def _current_replay(models, cross=None, phase=0.0, nominal=None):
    """The current compound model's own replay: every joint's modelled disk position (the
    reference moved by the chosen effects) through the ideal quantizer, with the chosen
    parts kept as they are. What a candidate gains there, given the chosen parts, is
    structure of exact quantization of the current model (e.g. the aliased sawtooth of a
    rescaled grid), not evidence of a further effect. ``nominal`` (the nominal replay of
    every joint, :func:`_nominal_replay`) stands in for the joints without effects at grid
    phase 0."""
    if "joint_coupling" in (cross or {}):
        return _coupled_replay(models, np.array(cross["joint_coupling"].parameters["matrix"]))
    return [select.JointModel(nominal[j] if nominal is not None and phase == 0.0 and
                              not m.parts else
                              _replay_mean(m.d, m.d.q_ref + m.shift(), phase), m.parts)
            for j, m in enumerate(models)]


def _coupled_replay(models, M):
    """The current model's replay when the encoders read motor coordinates ``M q``: every
    motor coordinate of the modelled joint positions quantized on its joint's grid, the
    joints computed back (``M^-1``), as such an instrument records them."""
    X = np.column_stack([m.d.q_ref + m.shift() for m in models])
    Q = np.column_stack([m.d.q for m in models])
    deltas = np.array([m.d.delta for m in models])
    motor, motor_q = X @ M.T, Q @ M.T
    offsets = np.mean(motor_q - motor, axis=0) + deltas / 2
    quantized = deltas * np.floor((motor - offsets) / deltas) + offsets
    joints = quantized @ np.linalg.inv(M).T
    return [select.JointModel(m.d.with_(q=joints[:, j]), m.parts)
            for j, m in enumerate(models)]


def _scored(cands, n):
    """Temper and score the candidates of one step (BIC, see :mod:`select`); the tempering
    time is that of the best candidate's standardized residual."""
    if not cands:
        return 1.0
    raw = [2 * c.dn + c.dk * math.log(n) for c in cands]
    tau = select.tempering(cands[int(np.argmin(raw))].z)
    n_eff = max(n / tau, 2.0)
    for c in cands:
        c.score = 2 * c.dn / tau + c.dk * math.log(n_eff)
    cands.sort(key=lambda c: c.score)
    return tau


def _joint_candidates(models, done, only=None):
    """Every per-joint effect not yet in the model (or only those of ``only``, a set of
    (cause, joint)), fitted given the model's other parts."""
    out = []
    for j, m in enumerate(models):
        base, _ = m.robust()
        mine = []
        for cause in fx.MEAN_EFFECTS:
            if (cause, j + 1) in done or (only is not None and (cause, j + 1) not in only):
                continue
            part = m.fit_part(fx.effect(cause))
            if part is None:
                continue
            new = m.with_part(cause, part)
            nll, s2 = new.robust()
            mine.append(_Candidate(cause, j + 1, nll - base, part.k, new.size(m),
                                   new.residual / np.sqrt(new.variance + s2), part.fit, new))
        if only is None:
            _scale_or_torsion(m, mine)
        out += mine
    return out


#: two candidates that explain the same deflection between the two sensors of a joint
CONFOUNDED = ("resolution", "elasticity")


def _scale_or_torsion(m, cands):
    """A scale between the two readings of a joint (``resolution``: the gear ratio or a
    grid scale) and a torque-proportional deflection (``elasticity``) explain the same
    residual wherever the logged effort follows the position (gravity over a stroke), so
    where the effort is logged each is tested against the other on the same data: both are
    refitted jointly, and each must still pay by the evidence threshold with the other in
    the model (BIC, tempered by the joint fit's residual). One that does not is marked
    (``confounded``): it is not named, and said so; when neither pays given the other, the
    evidence cannot tell them apart and neither is named. The joint refit decides where the
    two act at once."""
    by = {c.cause: c for c in cands if c.cause in CONFOUNDED}
    if len(by) < 2 or any(getattr(c.fit, "reject", "") or c.fit.bound for c in by.values()):
        return
    both = by["resolution"].model.with_part("elasticity", by["elasticity"].model.parts[
        "elasticity"])
    both = both.refit({k: fx.effect(k) for k in both.parts})
    nll_both, s2 = both.robust()
    tau = select.tempering(both.residual / np.sqrt(both.variance + s2))
    n_eff = max(len(m.d.t) / tau, 2.0)
    for cause, other in (CONFOUNDED, CONFOUNDED[::-1]):
        c = by[cause]
        rest = by[other].model.robust()[0]
        score = 2 * (nll_both - rest) / tau + c.dk * math.log(n_eff)
        if score >= -select.EVIDENCE:
            c.confounded = (f"with {other} refitted jointly it changes BIC by {score:+.1f} "
                            f"(the {other} alone explains the same deflection between the two "
                            "sensors)")


def _cross_candidates(models, cross, only=None):
    """Cross-joint effects (motor-coordinate encoders, sampling irregularity) against the
    current per-joint models (or only those of ``only``)."""
    out = []
    if only is not None:
        cross = dict(cross, **{c: None for c in ("joint_coupling", "sampling_irregularity")
                               if (c, None) not in only})
    base = sum(m.robust()[0] for m in models)
    R = np.column_stack([m.residual for m in models])
    V = np.column_stack([m.variance for m in models])
    deltas = np.array([m.d.delta for m in models])
    if len(models) >= 2 and "joint_coupling" not in cross:
        f = fx.JointCoupling().fit(R, V, np.column_stack([m.d.q for m in models]), deltas)
        if f is not None:
            M = np.array(f.parameters["matrix"])
            cov = np.linalg.inv(M) @ np.diag(V.mean(axis=0)) @ np.linalg.inv(M).T
            size = math.sqrt(np.max(np.abs(cov - np.diag(V.mean(axis=0))))) / deltas.min()
            out.append(_Candidate("joint_coupling", None, f.nll() - base,
                                  f.n_parameters, size, f.residual / np.sqrt(V), f))
    if "sampling_irregularity" not in cross:
        Q = np.column_stack([m.d.q for m in models])
        means = Q - R
        VEL = np.column_stack([m.d.v for m in models])
        f = fx.SamplingIrregularity().fit(means, Q, V, VEL, models[0].d.dt, deltas)
        if f is not None:
            # a sparse effect: its size is the change where it acts (the repeated or
            # dropped samples), not diluted over the samples it leaves alone
            moved = np.any(f.mean_shift != 0, axis=1)
            shift = f.mean_shift[moved] if moved.any() else f.mean_shift
            size = float(np.sqrt(np.mean((shift / deltas) ** 2)
                                 + np.mean((f.variance - V) / deltas ** 2)))
            out.append(_Candidate("sampling_irregularity", None, f.nll() - base,
                                  f.n_parameters, size, f.residual / np.sqrt(f.variance), f))
    return out


#: grid phases [counts] of the null replays
NULL_PHASES = (0.0, 0.25, 0.5, 0.75)


def _null_gains(models, done, cross, only, cache=None, nominal=None):
    """NLL change of the candidates ``only`` (a set of (cause, joint)) on the current
    model's own replay (:func:`_current_replay`): structure of exact quantization that the
    Gaussian likelihood misses (e.g. the aliased sawtooth of constant-speed motion), not
    evidence of an effect; subtracted from the gains on the log.

    ``cache`` (a dict kept over the forward steps) holds the gains of per-joint candidates
    with the joint model they were computed for: without a cross-joint effect a joint's
    replay depends on its own model only, so a joint that a step left unchanged is not
    replayed and refitted again. ``nominal`` is the nominal replay
    (:func:`_nominal_replay`), for the first step."""
    if not only:
        return {}
    gains = {}
    if cache is not None and not cross:
        for key in [k for k in only if k[1] is not None]:
            hit = cache.get(key)
            if hit is not None and hit[0] is models[key[1] - 1]:
                gains[key] = hit[1]
        only = {k for k in only if k not in gains}
        if not only:
            return gains
    found = _replay_gains(models, done, cross, only, nominal)
    if cache is not None and not cross:
        for key in only:
            if key[1] is not None:
                cache[key] = (models[key[1] - 1], found.get(key, 0.0))
    gains.update(found)
    return gains


def _replay_gains(models, done, cross, only, nominal=None):
    """The gains of :func:`_null_gains`, computed."""
    replay = _current_replay(models, nominal=nominal)
    cands = _joint_candidates(replay, done, only)
    if not cross:
        cands += _cross_candidates(replay, cross, only)
    gains = {(c.cause, c.joint): min(c.dn, 0.0) for c in cands}
    # the aliased pattern of exact quantization depends on where the grid sits, which the
    # log pins down only to a fraction of a count: the largest over four grid phases
    for phase in NULL_PHASES[1:]:
        for c in _joint_candidates(_current_replay(models, phase=phase), done, only):
            key = (c.cause, c.joint)
            gains[key] = min(gains.get(key, 0.0), c.dn)
    if "joint_coupling" in cross:
        # the fitted coupling's small entries are a few hundredths off (docs/diagnosis.md,
        # Limits), which moves the sawtooth of every motor coordinate: a candidate must beat
        # the quantization structure of either reading, joint or motor coordinates
        coupled = _current_replay(models, cross)
        cands = _joint_candidates(coupled, done, only)
        _under_cross(cands, coupled, _replayed_cross(cross), len(coupled[0].d.t))
        for c in cands:
            key = (c.cause, c.joint)
            gains[key] = min(gains.get(key, 0.0), c.dn)
    return gains


def _replayed_cross(cross):
    """The cross-joint effects of the current model, on its own replay (the coupling matrix
    kept; repeated and dropped samples are not replayed, so they are left out)."""
    return {k: v for k, v in cross.items() if k == "joint_coupling"}


def _total_nll(models, cross):
    """Non-robust NLL [nat] of the whole model (the gain metric)."""
    if "joint_coupling" in cross:
        R = np.column_stack([m.residual for m in models])
        V = np.column_stack([m.variance for m in models])
        M = np.array(cross["joint_coupling"].parameters["matrix"])
        return fx.JointCoupling.nll(R, V, M)
    if "sampling_irregularity" in cross:
        return cross["sampling_irregularity"].nll()
    return sum(m.nll() for m in models)


def _forward_selection(joints, evidence, nominal=None):
    """Add the best candidate while one passes the criterion, refitting every chosen effect
    of its joint jointly after each step (and dropping those that no longer pay); on a joint
    the result leaves inadequate, try once to swap a chosen cause for another and go on.
    ``nominal`` is the nominal replay (:func:`_nominal_replay`), if already built.
    Returns (models, cross, steps, first_candidates, tau)."""
    n = len(joints[0].t)
    models = [select.JointModel(d) for d in joints]
    cross, steps, done, first = {}, [], set(), {}
    _coarse_grids(models, cross, steps, done)
    steps = _forward_steps(models, cross, steps, done, n, evidence, first, nominal)
    if _swap(models, steps, done, n, evidence):
        steps = _forward_steps(models, cross, steps, done, n, evidence, first, nominal)
    _rechain(models, cross, steps)
    return models, cross, steps, first.get("cands", []), first.get("tau", 1.0)


def _forward_steps(models, cross, steps, done, n, evidence, first, nominal=None):
    """The forward steps (see :func:`_forward_selection`); ``first`` records the first
    step's candidates and tempering time."""
    cache = {}
    for _ in range(MAX_STEPS):
        cands = _joint_candidates(models, done)
        if len(cross) == 0:
            cands += _cross_candidates(models, cross)
        else:
            _under_cross(cands, models, cross, n)
        # the null correction only matters to candidates that could pass without it
        null = _null_gains(models, done, cross,
                           {(c.cause, c.joint) for c in cands if _could_pass(c, n)}, cache,
                           nominal)
        for c in cands:
            c.dn -= null.get((c.cause, c.joint), 0.0)
        tau = _scored(cands, n)
        if "cands" not in first:
            first["cands"], first["tau"] = list(cands), tau
        firsts = {(x.cause, x.joint): x for x in first["cands"]}
        for c in cands:
            if (c.cause, c.joint) in firsts:
                firsts[c.cause, c.joint].last = c.score
        chosen = _choose(cands, evidence, models, cross)
        if chosen is None:
            break
        before = _total_nll(models, cross)
        if chosen.joint is None:
            cross[chosen.cause] = chosen.fit
        else:
            j = chosen.joint - 1
            models[j] = chosen.model.refit({k: fx.effect(k) for k in chosen.model.parts})
        done.add((chosen.cause, chosen.joint))
        steps.append({"candidate": chosen, "before": before,
                      "after": _total_nll(models, cross), "tau": tau})
        if chosen.joint is not None:
            models[j], dropped = _backward(models[j], n, evidence)
            steps = [s for s in steps if (s["candidate"].cause, s["candidate"].joint)
                     not in {(c, j + 1) for c in dropped}]
    return steps


def _swap(models, steps, done, n, evidence):
    """On a joint whose model stays inadequate, replace one chosen cause by another effect
    of the catalog when the joint refit of the swapped set is better by the evidence
    threshold (greedy forward selection commits to its first step: a delay that mimics an
    elastic lag on ramps is chosen before the elasticity that, with a backlash, explains
    the log). Returns whether a swap was made."""
    swapped = False
    for j, m in enumerate(models):
        keys = [k for k, p in m.parts.items() if p.k > 0]
        if not keys or select.adequacy(m.residual / np.sqrt(m.variance), 1.0)[0]:
            continue
        nll_cur, s2 = m.robust()
        tau = select.tempering(m.residual / np.sqrt(m.variance + s2))
        n_eff = max(n / tau, 2.0)
        best = None
        for key in keys:
            base = select.JointModel(m.d, {k: p for k, p in m.parts.items() if k != key})
            for alt in fx.MEAN_EFFECTS:
                if alt in m.parts:
                    continue
                part = base.fit_part(fx.effect(alt))
                if part is None or part.fit.bound or getattr(part.fit, "reject", ""):
                    continue
                new = base.with_part(alt, part)
                new = new.refit({k: fx.effect(k) for k in new.parts})
                score = (2 * (new.robust()[0] - nll_cur) / tau
                         + (new.k - m.k) * math.log(n_eff))
                if score < -select.EVIDENCE and (best is None or score < best[0]):
                    best = (score, key, alt, new)
        if best is None:
            continue
        score, key, alt, new = best
        models[j] = new
        done.add((alt, j + 1))
        for step in steps:
            c = step["candidate"]
            if (c.cause, c.joint) == (key, j + 1):
                step["candidate"] = _Candidate(alt, j + 1, 0.0, new.parts[alt].k,
                                               new.size(m), new.residual /
                                               np.sqrt(new.variance), new.parts[alt].fit,
                                               new, score)
        evidence.append(f"joint {j + 1}: {alt} in place of {key} explains the log better "
                        f"(BIC improves by {-score:.1f} on the joint refit): swapped")
        swapped = True
    return swapped


def _could_pass(c, n):
    """Could candidate ``c`` pass the evidence threshold at some tempering time tau in
    [1, N / 2]? (The score ``2 dn / tau + k log(N / tau)`` is smallest at tau = -2 dn / k.)"""
    if c.dn >= 0:
        return False
    taus = (1.0, min(max(-2 * c.dn / max(c.dk, 1), 1.0), n / 2))
    return min(2 * c.dn / t + c.dk * math.log(max(n / t, 2.0)) for t in taus) \
        < -select.EVIDENCE


def _under_cross(cands, models, cross, n):
    """Once a cross-joint effect is in the model, a per-joint candidate is scored under its
    likelihood (the motor-coordinate covariance, or the repeated and dropped samples
    refitted on the candidate's mean), not as if the joints were independent: a second
    cause must pay against the model with the first one in place."""
    R = np.column_stack([m.residual for m in models])
    V = np.column_stack([m.variance for m in models])
    base = _total_nll(models, cross)
    for c in cands:
        if not _could_pass(c, n):
            continue        # it cannot pass either way
        j = c.joint - 1
        R1, V1 = R.copy(), V.copy()
        R1[:, j], V1[:, j] = c.model.residual, c.model.variance
        if "joint_coupling" in cross:
            M = np.array(cross["joint_coupling"].parameters["matrix"])
            c.dn = fx.JointCoupling.nll(R1, V1, M) - base
        else:
            Q = np.column_stack([m.d.q for m in models])
            VEL = np.column_stack([m.d.v for m in models])
            deltas = np.array([m.d.delta for m in models])
            f = fx.SamplingIrregularity().fit(Q - R1, Q, V1, VEL, models[0].d.dt, deltas)
            c.dn = (f.nll() - base) if f is not None else c.dn
        c.z = R1[:, j] / np.sqrt(V1[:, j])


def _backward(model, n, evidence):
    """Drop the chosen effects of a joint that no longer pay for themselves once a later
    one is in (the joint refit without it, scored by the same criterion, loses less than
    the evidence threshold, or the model changes by less than quantization can fake): an
    early cause that only mimicked a later one (a delay standing in for an elastic lag on
    ramps) does not stay. Returns (model, dropped causes)."""
    dropped = []
    while len(model.parts) > 1:
        nll_full, s2 = model.robust()
        tau = select.tempering(model.residual / np.sqrt(model.variance + s2))
        n_eff = max(n / tau, 2.0)
        worst = None
        for key, part in model.parts.items():
            if part.k == 0:         # a whole-factor grid is decisive (count steps)
                continue
            rest = select.JointModel(model.d, {k: p for k, p in model.parts.items()
                                               if k != key})
            rest = rest.refit({k: fx.effect(k) for k in rest.parts})
            score = 2 * (rest.robust()[0] - nll_full) / tau - part.k * math.log(n_eff)
            size = model.size(rest)
            if score < select.EVIDENCE or size < select.MIN_EFFECT_COUNTS:
                if worst is None or score < worst[0]:
                    worst = (score, key, rest, size)
        if worst is None:
            break
        score, key, model, size = worst
        dropped.append(key)
        why = (f"BIC improves by {-score:.1f} without it" if score < 0 else
               f"it gains only {score:.1f} in BIC")
        evidence.append(f"{key} on joint {model.d.index + 1} no longer pays for itself once "
                        f"the others are refitted ({why}, and it changes the model by "
                        f"{size:.2f} counts rms): dropped")
    return model, dropped


def _rechain(models, cross, steps):
    """Each kept step's gain from the model with the causes before it to the model with it,
    all with their final (jointly refitted) parameters: the steps chain from the nominal
    to the final model."""
    partial = [select.JointModel(m.d) for m in models]
    partial_cross = {}
    before = _total_nll(partial, partial_cross)
    for step in steps:
        c = step["candidate"]
        if c.joint is None:
            partial_cross[c.cause] = cross[c.cause]
        else:
            j = c.joint - 1
            partial[j] = partial[j].with_part(c.cause, models[j].parts[c.cause])
            c.model = models[j]
        after = _total_nll(partial, partial_cross)
        step["before"], step["after"] = before, after
        before = after


def _coarse_grids(models, cross, steps, done):
    """A grid coarser by a whole factor comes first: every count step a multiple of g > 1
    (with at least 10 steps) is decisive, and it sets the quantization floor (g^2 times the
    nominal variance) that every other candidate is judged against."""
    for j, m in enumerate(models):
        part = m.fit_part(fx.effect("resolution_grid"), "resolution")
        if part is None:
            continue
        before = _total_nll(models, cross)
        models[j] = m.with_part("resolution", part)
        z = models[j].residual / np.sqrt(models[j].variance)
        done.add(("resolution", j + 1))
        steps.append({"candidate": _Candidate("resolution", j + 1, 0.0, 0,
                                              models[j].size(m), z, part.fit, models[j],
                                              2 * (_total_nll(models, cross) - before)),
                      "before": before, "after": _total_nll(models, cross), "tau": 1.0})


def _choose(cands, evidence, models, cross):
    """The best candidate that passes: BIC gain, an interior fit, a size that quantization
    cannot fake, and a model that gets better on the gain metric."""
    small, current = False, None        # current: the model's gain metric, once needed
    for c in cands:
        if c.score >= -select.EVIDENCE:
            return None
        where = f"joint {c.joint}" if c.joint else "all joints"
        if getattr(c.fit, "reject", ""):
            evidence.append(f"{c.cause} on {where} improves BIC by {-c.score:.1f} but "
                            f"{c.fit.reject}: rejected")
            continue
        if c.confounded:
            said = f"{c.cause} on {where} improves BIC by "
            if not any(e.startswith(said) and e.endswith("not told apart, not named")
                       for e in evidence):     # once, not at every step
                evidence.append(f"{said}{-c.score:.1f} but {c.confounded}: not told apart, "
                                "not named")
            continue
        if c.fit.bound:
            evidence.append(f"{c.cause} on {where} improves BIC by {-c.score:.1f} but its fit "
                            f"ends at a search bound ({c.fit.bound}): rejected")
            continue
        if c.size < select.MIN_EFFECT_COUNTS:
            if not small:
                evidence.append(f"{c.cause} on {where} improves BIC by {-c.score:.1f} but "
                                f"changes the model by only {c.size:.3f} counts rms (below "
                                f"{select.MIN_EFFECT_COUNTS:g}): not told apart from "
                                "quantization")
            small = True
            continue
        if current is None:
            current = _total_nll(models, cross)
        if c.joint is not None:
            trial = list(models)
            trial[c.joint - 1] = c.model
            worse = _total_nll(trial, cross) >= current
        else:
            worse = c.fit.nll() >= current
        if worse:
            evidence.append(f"{c.cause} on {where} would make the model worse on the gain "
                            "metric (it only trades spread for mean): not named")
            continue
        return c
    return None


def _white_share(r, s2, r_null):
    """Share of an excess variance ``s2`` that is white: white noise adds ``2 s2`` to the
    variance of the first differences of the error, a slowly varying error almost nothing
    (the quantization's own share is that of the nominal replay's error ``r_null``)."""
    if s2 <= 0:
        return 0.0
    return (float(np.var(np.diff(r))) - float(np.var(np.diff(r_null)))) / (2 * s2)


def _variance_step(models, cross, evidence, null_residuals):
    """The spread that remains, as white noise beyond quantization (``additive_noise``),
    decided on the final mean model with the variance fixed (a fitted scale would absorb
    exactly this); a grid coarser by a whole factor is :func:`_coarse_grids`'s."""
    steps, tried = [], {}
    n = len(models[0].d.t)
    if "joint_coupling" in cross:
        return steps, tried     # the motor-coordinate model already predicts the spread
    irregular = cross.get("sampling_irregularity")
    cause = "additive_noise"
    for j, m in enumerate(models):
        r, v = m.residual, m.variance
        if irregular is not None:
            r, v = irregular.residual[:, j], irregular.variance[:, j]
        s2 = fx.excess_variance(r, v)
        if s2 <= 0:
            continue
        params = {"noise_std": math.sqrt(s2)}
        var = v + s2
        z = r / np.sqrt(var)
        tau = select.tempering(z)
        score = (2 * (gaussian_nll(r, var) - gaussian_nll(r, v)) / tau
                 + math.log(max(n / tau, 2.0)))
        size = math.sqrt(max(np.mean(var - v), 0.0)) / m.d.delta
        tried[(cause, j + 1)] = (score, params)
        if score >= -select.EVIDENCE or size < select.MIN_EFFECT_COUNTS:
            continue
        ok, why = select.adequacy(z, tau)
        white = _white_share(r, float(np.mean(var - v)), null_residuals[j])
        if white < 0.5:
            evidence.append(f"joint {j + 1}: the spread beyond quantization is not white "
                            f"(only {100 * max(white, 0):.0f} % of it shows in the sample "
                            "differences): a slowly varying error, not additive_noise")
            continue
        if not ok:
            evidence.append(f"joint {j + 1}: the spread beyond quantization is not white "
                            f"noise ({'; '.join(why)}): not named additive_noise")
            continue
        quiet = _quiet_gain(m, r, v, n)
        if quiet is not None and quiet > -select.EVIDENCE:
            evidence.append(f"joint {j + 1}: the spread beyond the model does not show where "
                            "its speed-dependent spread is small (BIC "
                            f"{-quiet:+.1f} there): what the first-order model of the "
                            "chosen effect leaves at speed, not additive_noise")
            continue
        enc = dict(params)
        fit = fx.Fit(cause, j + 1, params, 1, r, var, enc)
        before = _total_nll(models, cross)
        part = select.Part(fit, v)
        models[j] = m.with_part("variance", part)
        steps.append({"candidate": _Candidate(cause, j + 1, 0.0, 1, size, z, fit,
                                              models[j], score),
                      "before": before, "after": _total_nll(models, cross), "tau": tau})
    return steps, tried


def _quiet_gain(model, r, v, n):
    """BIC score of a constant extra variance on the samples where the joint model's own
    speed-dependent spread (sample jitter) adds less than the quantization variance, or None
    when the model has no such spread. White noise shows at every speed; what a first-order
    jitter model leaves where the acceleration is large shows only where it acts."""
    extra = model.extra()
    if np.ptp(extra) <= 0:
        return None
    quiet = extra < model.d.delta ** 2 / 12
    if np.count_nonzero(quiet) < 50:
        return 0.0          # too few quiet samples to tell
    rq, vq = r[quiet], v[quiet]
    s2 = fx.excess_variance(rq, vq)
    if s2 <= 0:
        return 0.0
    z = rq / np.sqrt(vq + s2)
    tau = select.tempering(z)
    nq = len(rq)
    return (2 * (gaussian_nll(rq, vq + s2) - gaussian_nll(rq, vq)) / tau
            + math.log(max(nq / tau, 2.0)))


def _adequacy(models, cross):
    """Per joint, (ok, reasons) of the final model's standardized residual."""
    out = []
    R = np.column_stack([m.residual for m in models])
    V = np.column_stack([m.variance for m in models])
    if "joint_coupling" in cross:
        M = np.array(cross["joint_coupling"].parameters["matrix"])
        Z = (R @ M.T) / np.sqrt(V)
    elif "sampling_irregularity" in cross:
        f = cross["sampling_irregularity"]
        Z = f.residual / np.sqrt(f.variance)
    else:
        Z = R / np.sqrt(V)
    tau = select.tempering(Z)
    for j in range(Z.shape[1]):
        out.append(select.adequacy(Z[:, j], tau))
    return out, tau


def _reference(design, logs):
    joints = _joint_data(design, logs)
    n = len(joints[0].t)
    evidence = []
    # the nominal model's own replay: the null of the first step, and the quantization's
    # share of the sample-difference variance (see _white_share)
    nominal = _nominal_replay(joints)
    null_residuals = [select.JointModel(d).residual for d in nominal]
    models, cross, steps, first, tau = _forward_selection(joints, evidence, nominal)
    var_steps, var_tried = _variance_step(models, cross, evidence, null_residuals)
    steps += var_steps
    verdict, tau_end = _adequacy(models, cross)
    tests = _reference_tests(joints)
    evidence = [f"{label} nominal: {t.description}" for label, ts in tests.items()
                for t in _failed(ts)] + evidence
    bad = [(j + 1, why) for j, (ok, why) in enumerate(verdict) if not ok]
    chosen = {(s["candidate"].cause, s["candidate"].joint) for s in steps}
    steps = _demote(steps, {j for j, _ in bad}, evidence)
    # the extended model keeps only the named causes; the partial one shows what remains
    partial = list(models)
    models = [select.JointModel(m.d) if m.d.index + 1 in {j for j, _ in bad} else m
              for m in models]
    if bad:
        cross = {}
    causes = _reference_causes(design, steps, n, evidence)
    if bad:
        for j, why in bad:
            evidence.append(f"joint {j}: what remains is not explained by the catalog ("
                            + "; ".join(why) + ")" + (" after " + ", ".join(
                                c["cause"] for c in causes) if causes else ""))
    elif not causes:
        evidence.append(f"no candidate improves BIC by more than {select.EVIDENCE:g}; the "
                        "residual is what ideal quantization predicts")
    if not causes:
        evidence += _near_misses(design, first, n, tau, chosen)
    evidence.append(f"criterion: BIC of the Gaussian likelihood with the residual scale "
                    f"fitted, tempered by the residual's autocorrelation time (tau = "
                    f"{tau:.1f} samples at the first step, N = {n}); a candidate must gain "
                    f"{select.EVIDENCE:g}")
    cause = causes[0]["cause"] if causes else ("unexplained" if bad else "none")
    if bad:
        causes.append({"cause": "unexplained", "joint": None, "parameters": {},
                       "gain": {"before": causes[-1]["gain"]["after"] if causes else None,
                                "after": None}})
    nominal_nll = sum(select.JointModel(d).nll() for d in joints) / n
    after = _total_nll(models, cross) / n if steps else nominal_nll
    gain = {"metric": "gaussian_nll_per_sample", "unit": "nat/sample",
            "before": float(nominal_nll), "after": float(after)}
    if bad and causes[-1]["gain"]["before"] is None:
        causes[-1]["gain"]["before"] = gain["before"]
    candidates = _reference_candidates(first, var_tried)
    plots = {"t": joints[0].t, "deltas": design.resolutions,
             "nominal": {f"q{d.index + 1}": select.JointModel(d).residual for d in joints}}
    tests_after, extension, fitted = {}, {}, None
    # the partial models of the inadequate joints, the named ones of the others
    plots["extended"] = {f"q{m.d.index + 1}": m.residual
                         for m in (partial if bad else []) + (models if steps else [])
                         if m.parts}
    if steps:
        for m in models:
            if m.parts:
                d = m.d
                tests_after[f"q{d.index + 1}"] = rt.battery(d.t, m.residual, d.delta,
                                                            q=d.q_ref, v=d.v, a=d.a)
        extension = {"effects": _effects_table(causes)}
        c0 = steps[0]["candidate"]
        fitted = _fmu_fit(c0, models)
        if c0.joint is not None and len(steps) == 1:
            evidence.append(_resimulate(design, joints[c0.joint - 1], c0.fit))
    first_c = causes[0] if causes and causes[0]["cause"] != "unexplained" else None
    diag = Diagnosis(logs[0].path, design, "reference", cause,
                     first_c["joint"] if first_c else None,
                     first_c["parameters"] if first_c else {}, candidates,
                     [e for e in evidence if e], gain, tests, tests_after, plots, extension,
                     fitted)
    diag.causes = causes
    return diag


def _near_misses(design, first, n, tau, chosen=()):
    """When nothing is named: the first step's candidates that improve BIC but fall short
    of the evidence threshold (and are not rejected by their own physics, a search bound or
    their size), said with their fit and gain, so that a user sees what the log hints at
    but does not establish; and those that passed at the first step but were never chosen
    (``chosen``: the (cause, joint) of every step, partial explanations included)."""
    out = []
    for c in first:
        if getattr(c.fit, "reject", "") or c.fit.bound or c.size < select.MIN_EFFECT_COUNTS \
                or c.confounded:
            continue
        jt = design.joints[(c.joint or 1) - 1]
        where = f"joint {c.joint}" if c.joint else "all joints"
        what = _describe(c.cause, _final_parameters(c), jt.unit, jt.resolution)
        if c.score < -select.EVIDENCE and c.last is not None:
            if (c.cause, c.joint) in chosen:
                continue        # a partial explanation, said as such
            if c.last < -select.EVIDENCE:
                why = (f"and by {-c.last:.1f} at the last step, but the selection stops at "
                       f"{MAX_STEPS} steps")
            else:
                why = (f"but by only {-c.last:.1f} once the other joints' partial "
                       "explanations are in the model (the tempering follows each step's best "
                       "candidate)")
            out.append(f"{c.cause} on {where} ({what}) improves BIC by {-c.score:.1f} at the "
                       f"first step {why}; not named")
            continue
        if not -select.EVIDENCE <= c.score < 0:
            continue
        out.append(f"{c.cause} on {where} ({what}) improves BIC by {-c.score:.1f}, short of the "
                   f"{select.EVIDENCE:g} the criterion asks: the residual stays correlated "
                   f"over {tau:.0f} samples, so the {n} samples hold about {n / tau:.0f} "
                   "independent ones of it; not named")
    return out


def _fmu_fit(first, models):
    """The fit the encoder FMU is built from: the first cause's, with the encoder
    parameters of every named effect of its joint merged in (the FMU carries them all)."""
    if first.joint is None:
        return first.fit
    merged = {}
    for part in models[first.joint - 1].parts.values():
        merged.update(part.fit.encoder)
    return dataclasses.replace(first.fit, encoder=merged)


def _demote(steps, bad_joints, evidence):
    """Steps on a joint whose final model stays inadequate are partial explanations, not
    causes: what remains may be an effect outside the catalog that they only mimic."""
    keep = []
    for step in steps:
        c = step["candidate"]
        if c.joint in bad_joints or (c.joint is None and bad_joints):
            where = f"joint {c.joint}" if c.joint else "all joints"
            evidence.append(f"{c.cause} on {where} explains part of the discrepancy (Gaussian "
                            f"NLL {step['before']:.1f} -> {step['after']:.1f} nat) but the "
                            "model stays inadequate, so it is not named")
            continue
        keep.append(step)
    return keep


def _reference_tests(joints):
    """The residual battery on every joint's nominal error."""
    tests = {}
    nominal = [select.JointModel(d).residual for d in joints]
    for d, r in zip(joints, nominal):
        others = [x for k, x in enumerate(nominal) if k != d.index]
        tests[f"q{d.index + 1}"] = rt.battery(d.t, r, d.delta, q=d.q_ref, v=d.v, a=d.a,
                                              r_others=others, q_meas=d.q, q_ref=d.q_ref)
    return tests


def _reference_causes(design, steps, n, evidence):
    """``causes`` entries of the accepted steps (parameters refitted jointly), with a
    sentence each."""
    out = []
    for step in steps:
        c = step["candidate"]
        params = _final_parameters(c)
        jt = design.joints[(c.joint or 1) - 1]
        where = f"joint {c.joint}" if c.joint else "all joints"
        evidence.append(f"step {len(out) + 1}: {c.cause} on {where} ({MEANING[c.cause]}): "
                        f"{_describe(c.cause, params, jt.unit, jt.resolution)}; BIC improves "
                        f"by {-c.score:.1f}; Gaussian NLL {step['before'] / n:.4f} -> "
                        f"{step['after'] / n:.4f} nat/sample"
                        + (f" ({c.fit.note})" if c.fit.note else ""))
        out.append({"cause": c.cause, "joint": c.joint, "parameters": params,
                    "gain": {"before": float(step["before"] / n),
                             "after": float(step["after"] / n)}})
    return out


def _final_parameters(c):
    """Parameters of a chosen candidate after the joint refit of its joint's model."""
    if c.model is not None and c.cause in c.model.parts:
        return dict(c.model.parts[c.cause].fit.parameters)
    return dict(c.fit.parameters)


def _effects_table(causes):
    """``[effects]`` of the extended design: one table per cause, ``[effects.<cause>]``
    with its joint, or ``[effects.<cause>.q<j>]`` when the cause is on several joints."""
    out = {}
    by_cause = {}
    for c in causes:
        if c["cause"] == "unexplained":
            continue
        by_cause.setdefault(c["cause"], []).append(c)
    for cause, entries in by_cause.items():
        tables = [dict({"joint": e["joint"]} if e["joint"] else {}, **e["parameters"])
                  for e in entries]
        out[cause] = (tables[0] if len(tables) == 1 else
                      {f"q{e['joint']}": t for e, t in zip(entries, tables)})
    return out


def _reference_candidates(first, var_tried):
    """Every catalog effect tried, best first, with ``none`` at 0: the mean effects as
    scored at the first step, the spread effects as scored on the final mean model."""
    out = [_candidate("none", None, 0.0, {})]
    for c in first:
        out.append(_candidate(c.cause, c.joint, c.score, _final_parameters(c)))
    for (cause, joint), (score, params) in var_tried.items():
        out.append(_candidate(cause, joint, score, params))
    out.sort(key=lambda c: c["score"])
    return out


def _resimulate(design, d, fit):
    """Re-simulate the joint with the CasADi encoder, nominal and extended parameters."""
    kind, delta = d.kind, d.delta
    nominal = encoder_parameters(kind, delta)
    ext = dict(nominal)
    enc = dict(fit.encoder)
    if not enc:
        return ""
    if "resolution" in enc:
        ext = encoder_parameters(kind, enc.pop("resolution"))
    ext.update(enc)
    out = []
    for p in (nominal, ext):
        counts, _ = simulate_encoder(kind, d.t, d.q_ref, d.v, p, seed=1)
        sim = counts * delta
        e = d.q - sim
        out.append(float(np.std(e) / delta))
    return (f"re-simulated with the CasADi encoder model (one seeded run): the recorded minus "
            f"simulated position has std {out[0]:.3f} counts with the nominal encoder and "
            f"{out[1]:.3f} with the extended one")


# ----------------------------------------------------------------------------- plant modes
def _plant_select(design, fits, floor, n, metric, unit, scale_fn, label, t, extra_evidence,
                  tests, effort_unit):
    """Shared selection of the plant modes from fitted candidates (dicts of plant_effects)."""
    nom = fits[0]
    z = fits[int(np.argmin([f["nll"] for f in fits]))]["residual"]
    tau = select.tempering(z / max(np.std(z), 1e-300))
    n_eff = max(n / tau, 2.0)
    scored = []
    for f in fits[1:]:
        s = 2 * (f["nll"] - nom["nll"]) / tau + f["k"] * math.log(n_eff)
        scored.append((s, f))
    scored.sort(key=lambda s: s[0])
    ms0 = float(np.mean(nom["residual"] ** 2))
    evidence = list(extra_evidence)
    cause, joint, params, best = "none", None, {}, None
    eligible = []
    for s, f in scored:
        if f.get("bound"):
            if s < -select.EVIDENCE:
                evidence.append(f"{f['cause']} improves BIC by {-s:.1f} but its fit ends at a "
                                f"search bound ({f['bound']}): rejected")
            continue
        eligible.append((s, f))
    if eligible and eligible[0][0] < -select.EVIDENCE:
        s, f = eligible[0]
        ms1 = float(np.mean(f["residual"] ** 2))
        explained = 1 - max(ms1 - floor, 0) / max(ms0 - floor, 1e-300)
        desc = _describe(f["cause"], f["parameters"], effort_unit, 1.0)
        if explained >= select.PLANT_EXPLAINED:
            cause, joint, params, best = f["cause"], 1, f["parameters"], f
            evidence.append(f"best extension: {f['cause']} ({MEANING[f['cause']]}): {desc}; it "
                            f"removes {100 * explained:.1f} % of the nominal model's excess "
                            f"mean-square {label} error; BIC improves by {-s:.1f}")
        else:
            cause = "unexplained"
            evidence.append(f"the best extension, {f['cause']} ({desc}), removes only "
                            f"{100 * explained:.1f} % of the excess {label} error (needs "
                            f"{100 * select.PLANT_EXPLAINED:g} %)")
    elif ms0 > 4 * floor:
        cause = "unexplained"
        evidence.append(f"the nominal {label} error is {math.sqrt(ms0 / floor):.1f} times the "
                        f"quantization floor and no candidate improves BIC by {select.EVIDENCE:g}")
    else:
        evidence.append("the nominal model explains the data to the quantization floor")
    evidence.append(f"criterion: BIC of the Gaussian likelihood of the {label} error tempered by "
                    f"its autocorrelation time tau = {tau:.1f} samples (N = {n})")
    before = scale_fn(nom["residual"])
    after = scale_fn(best["residual"]) if best else before
    gain = {"metric": metric, "unit": unit, "before": float(before), "after": float(after)}
    candidates = [_candidate("none", None, 0.0, {})] + [
        _candidate(f["cause"], 1, s, f["parameters"]) for s, f in scored]
    candidates.sort(key=lambda c: c["score"])
    return cause, joint, params, best, candidates, evidence, gain


def _closed_loop(design, logs):
    exp = pe.ClosedLoop(design, logs)
    fits = pe.fit_closed_loop(exp)
    log = logs[0]
    t_all = exp.t if len(logs) == 1 else np.arange(len(exp.t)) * design.dt
    p = exp.nominal
    dt = design.dt
    # effort noise of ideal quantization through the controller (e_k white, var Delta^2/12)
    c0 = p["kp"] + (1 / (2 * dt) if exp.central else 1 / dt)
    c2 = 1 / (2 * dt) if exp.central else 1 / dt
    floor = (p["gain"] * p["kv"]) ** 2 * p["resolution"] ** 2 / 12 * (c0 ** 2 + c2 ** 2)
    u_rms = float(np.sqrt(np.mean(exp.u ** 2)))
    tests = {"u1": rt.battery(t_all, fits[0]["residual"], p["resolution"],
                              v=np.gradient(fits[0]["position"], t_all), scale=u_rms * 0.01,
                              unit="% of rms effort")}
    extra = [f"closed-loop replay of the logged setpoint with the nominal plant "
             f"(mass/inertia {p['inertia']:g}, viscous {p['damping']:g}), the quantizer and "
             f"the design's controller"]
    extra += [f"u1 nominal: {t.description}" for t in _failed(tests["u1"])]
    for f in fits:
        for name, why in f.get("unidentified", {}).items():
            extra.append(f"{f['cause']}: {name} is null: {why}")
    cause, joint, params, best, cands, evidence, gain = _plant_select(
        design, fits, floor, len(t_all), "relative_rms_effort_error", "%",
        lambda r: 100 * float(np.sqrt(np.mean(r * r))) / u_rms, "effort", t_all, extra, tests,
        "N" if exp.kind == "prismatic" else "N.m")
    plots = {"t": t_all, "measured_u": exp.u, "nominal_u": exp.u - fits[0]["residual"],
             "effort": "N" if exp.kind == "prismatic" else "N.m"}
    extension, tests_after = {}, {}
    if best is not None:
        plots["extended_u"] = exp.u - best["residual"]
        tests_after["u1"] = rt.battery(t_all, best["residual"], p["resolution"],
                                       scale=u_rms * 0.01, unit="% of rms effort")
        dyn = dict(design.sections.get("dynamics", {}))
        for k in ("inertia", "damping", "coulomb", "load_inertia", "stiffness",
                  "damping_ratio", "load_damping", "asymmetry"):
            if best["plant"][k] != p[k]:
                dyn[k] = float(best["plant"][k])
        extension = {"dynamics": dyn, "effects": {cause: dict(
            joint=1, **{k: v for k, v in params.items() if v is not None})}}
        evidence.append(f"re-simulated closed loop: effort error {gain['before']:.2f} % -> "
                        f"{gain['after']:.2f} % of the rms effort "
                        f"({u_rms:.3g}); position error "
                        f"{_rms(fits[0]['position'] - exp.q) / p['resolution']:.1f} -> "
                        f"{_rms(best['position'] - exp.q) / p['resolution']:.1f} counts rms")
    return Diagnosis(log.path, design, "closed_loop", cause, joint, params, cands, evidence,
                     gain, tests, tests_after, plots, extension, best)


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def _input_driven(design, logs):
    exp = pe.InputDriven(design, logs)
    fits = pe.fit_input_driven(exp)
    delta = exp.delta
    t_all = exp.t
    v = np.concatenate([np.gradient(q, t) for t, q in _split(fits[0]["position"], exp.runs)])
    tests = {"q1": rt.battery(np.arange(len(t_all)) * design.dt, fits[0]["residual"], delta,
                              q=fits[0]["position"], v=v, q_meas=exp.q)}
    p = exp.nominal
    extra = [f"input-driven replay of {len(exp.runs)} run(s): the logged effort drives the "
             f"nominal plant open loop (mass/inertia {p['inertia']:g}, viscous "
             f"{p['damping']:g}); initial state of every run fitted, plant shared"]
    extra += [f"q1 nominal: {t.description}" for t in _failed(tests["q1"])]
    for f in fits:
        for name, why in f.get("unidentified", {}).items():
            extra.append(f"{f['cause']}: {name} is null: {why}")
    cause, joint, params, best, cands, evidence, gain = _plant_select(
        design, fits, delta ** 2 / 12, len(t_all), "rms_position_error", "counts",
        lambda r: _rms(r) / delta, "position", t_all, extra, tests,
        "N" if exp.kind == "prismatic" else "N.m")
    plots = {"t": np.arange(len(t_all)) * design.dt, "measured_q": exp.q,
             "nominal_q": fits[0]["position"], "free": True, "delta": delta,
             "caption": "Logged position and the input-driven replays of the nominal and "
                        "extended models (top); their errors in counts (bottom)"}
    extension, tests_after = {}, {}
    if best is not None:
        plots["extended_q"] = best["position"]
        tests_after["q1"] = rt.battery(plots["t"], best["residual"], delta)
        dyn = dict(design.sections.get("dynamics", {}))
        # every fitted plant parameter goes into the model's table (the asymmetry too: the
        # extended design must replay as the fit did)
        for k, val in params.items():
            dyn[k] = float(val) if val is not None else 0.0
        extension = {"dynamics": dyn, "effects": {cause: dict(
            joint=1, **{k: val for k, val in params.items() if val is not None})}}
        evidence.append(f"re-simulated open loop: position error {gain['before']:.1f} -> "
                        f"{gain['after']:.1f} counts rms")
    return Diagnosis(logs[0].path, design, "input", cause, joint, params, cands, evidence,
                     gain, tests, tests_after, plots, extension, best)


def _split(x, runs):
    """``x`` (the runs concatenated) cut into (t, x) per run."""
    out, k = [], 0
    for t, *_ in runs:
        out.append((t, x[k:k + len(t)]))
        k += len(t)
    return out


def _free_response(design, log):
    exp = pe.FreeResponse(design, log)
    fits = pe.fit_free_response(exp)
    delta = exp.delta
    floor = delta ** 2 / 12
    tests = {"q1": rt.battery(exp.t, fits[0]["residual"], delta, q=exp.q - fits[0]["residual"],
                              v=np.gradient(exp.q - fits[0]["residual"], exp.t),
                              q_meas=log.q[:, 0])}
    extra = [f"free-response replay: rigid pendulum with viscous damping fitted to the log "
             f"(natural frequency {fits[0]['plant']['frequency_hz']:.4g} Hz, damping ratio "
             f"{fits[0]['plant']['damping_ratio']:.3g}); compared every "
             f"{int(round(exp.dt / design.dt))}th sample"]
    if len(exp.peaks) >= 3:
        k = np.arange(len(exp.peaks))
        lin = np.polyfit(k, exp.peaks, 1)
        lin_rms = _rms(np.polyval(lin, k) - exp.peaks) / delta
        ex = np.polyfit(k, np.log(exp.peaks), 1)
        exp_rms = _rms(np.exp(np.polyval(ex, k)) - exp.peaks) / delta
        amps = ", ".join(f"{a / delta:.0f}" for a in exp.peaks)
        extra.append(f"swing amplitude per period: {amps}"
                     f" counts; a linear decay fits to {lin_rms:.1f} counts rms "
                     f"({lin[0] / delta:.1f} counts per period), an exponential (viscous) one to "
                     f"{exp_rms:.1f}: linear decay is the signature of dry friction")
    q_all = log.q[:, 0]
    moving = np.flatnonzero(np.diff(q_all) != 0)
    if moving.size and moving[-1] < len(q_all) - 2:
        rest_t = log.t[moving[-1] + 1]
        eq = fits[-1]["plant"]["equilibrium"]
        extra.append(f"the last count change is at t = {rest_t:.2f} s; the pendulum then rests "
                     f"{(q_all[-1] - eq) / delta:+.1f} counts from the fitted equilibrium: a "
                     "static friction band holds it off equilibrium (the smoothed Coulomb model "
                     "has no stiction)")
    extra += [f"q1 nominal: {t.description}" for t in _failed(tests["q1"])]
    cause, joint, params, best, cands, evidence, gain = _plant_select(
        design, fits, floor, len(exp.t), "rms_position_error", "counts",
        lambda r: _rms(r) / delta, "position", exp.t, extra, tests,
        "rad/s^2 (torque per unit inertia)")
    plots = {"t": exp.t, "measured_q": exp.q, "nominal_q": fits[0]["position"], "free": True,
             "delta": delta}
    extension, tests_after = {}, {}
    if best is not None:
        plots["extended_q"] = best["position"]
        tests_after["q1"] = rt.battery(exp.t, best["residual"], delta)
        ex_table = dict(design.sections.get("experiment", {}))
        ex_table.update(coulomb=params["coulomb"],
                        frequency_hz=best["plant"]["frequency_hz"],
                        damping_ratio=best["plant"]["damping_ratio"])
        extension = {"experiment": ex_table, "effects": {cause: dict(joint=1, **params)}}
        evidence.append(f"fitted with Coulomb friction: natural frequency "
                        f"{best['plant']['frequency_hz']:.4g} Hz, damping ratio "
                        f"{best['plant']['damping_ratio']:.3g}, equilibrium "
                        f"{best['plant']['equilibrium'] / delta:.1f} counts; position error "
                        f"{gain['before']:.1f} -> {gain['after']:.1f} counts rms")
    return Diagnosis(log.path, design, "free_response", cause, joint, params, cands, evidence,
                     gain, tests, tests_after, plots, extension, best)


# ----------------------------------------------------------------------------- statistics
def _statistics_jitter(nll, var0, v, delta, dt):
    """Sample jitter seen from positions alone: a reading at ``t + e`` (std ``j``) is off by
    ``v e``, so the second difference gains variance ``6 v^2 j^2``: noise that grows with
    the speed. Maximum likelihood over log(j) (bounded: 1e-6 to 10 sample periods); returns
    (j, NLL, size in counts) or None when the speed is too low to show it."""
    import scipy.optimize

    if np.max(np.abs(v)) * dt < 0.5 * delta:
        return None

    def cost(log_j):
        return nll(var0 + 6 * (v * np.exp(log_j)) ** 2)

    lo, hi = math.log(1e-6 * dt), math.log(10 * dt)
    sol = scipy.optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded")
    if sol.x > hi - 0.05:
        return None       # at the search bound: not a jitter
    j = float(math.exp(sol.x))
    return j, float(sol.fun), float(math.sqrt(np.mean((v * j) ** 2)) / delta)


#: one-sided false-alarm rate of the count-step test of a statistics-mode noise candidate
LEVELS_ALPHA = 1e-3


def _levels_refute(entry, log, design, smooths, evidence):
    """Is a statistics-mode spread candidate (``additive_noise``, ``sample_jitter``)
    refuted by the count steps? Where the estimated motion follows the log, an ideal
    quantizer's count steps take only the two levels next to the motion's own step
    (``floor`` and ``ceil`` of it); noise or jitter of the fitted size pushes some steps
    outside. When the log has far fewer such steps than the candidate predicts (Poisson
    lower tail below :data:`LEVELS_ALPHA`; the prediction by seeded simulation of the
    candidate on the estimated motion), the extra second-difference spread is not that
    candidate (it is, e.g., the quantization pattern of a speed the smoothing misses)."""
    import scipy.stats

    _, cause, joint, params, _ = entry
    if cause not in ("additive_noise", "sample_jitter"):
        return False
    i = joint - 1
    delta = design.joints[i].resolution
    q, smooth = log.q[:, i], smooths[i]
    w = np.diff(smooth) / delta

    def outside(x):
        """(steps outside the two levels, steps looked at): only where the record stays
        within a count of the estimated motion at both ends (the same rule for the log
        and for the simulations, so the selection biases both alike)."""
        follows = np.abs(x - smooth) <= delta
        use = follows[1:] & follows[:-1]
        steps = np.rint(np.diff(x) / delta)
        out = ((steps < np.floor(w)) | (steps > np.ceil(w))) & use
        return int(np.count_nonzero(out)), int(np.count_nonzero(use))

    seen, used = outside(q)
    if used < 50:
        return False
    if cause == "additive_noise":
        std = np.full(len(q), params["noise_std"])
    else:
        std = np.abs(np.gradient(smooth, log.t)) * params["jitter_std_s"]
    rng = np.random.default_rng(0)
    sims = [outside(delta * np.floor((smooth + std * rng.standard_normal(len(q))) / delta))
            for _ in range(20)]
    lam = used * sum(o for o, _ in sims) / max(sum(u for _, u in sims), 1)
    p = float(scipy.stats.poisson.cdf(seen, lam)) if lam > 0 else 1.0
    if p >= LEVELS_ALPHA:
        return False
    evidence.append(f"q{joint}: {cause} ({_describe(cause, params, design.joints[i].unit, delta)}) "
                    f"would put {lam:.1f} count steps outside the two levels next to the "
                    f"motion's own step where the estimated motion follows the log; the log "
                    f"has {seen} of {used} (Poisson p = {p:.1e}): not "
                    "named")
    return True


def _statistics(design, log):
    """Only positions: count-step structure and second-difference noise vs the model.

    The motion is estimated by a cubic Savitzky-Golay fit over 51 samples, and replayed
    through the nominal quantizer; the model's prediction of the second-difference
    variance is that of the replay (not the PQN value 6 Delta^2 / 12, which is wrong for
    slow or commensurate motion). White noise of std s adds ``6 s^2`` to the logged one.
    A greatest common divisor g > 1 of the count steps means a resolution g times coarser.
    """
    import scipy.ndimage
    import scipy.signal

    n = log.n_samples
    tests, evidence, entries = {}, [], []
    nominal_nll = {}
    d2s, smooths = [], []
    for i, jt in enumerate(design.joints):
        q, delta = log.q[:, i], jt.resolution
        smooth = scipy.signal.savgol_filter(q, 51, 3)
        smooths.append(smooth)
        r = q - smooth
        sim = np.floor(smooth / delta) * delta
        d2 = np.diff(q, 2)
        d2_sim = np.diff(sim, 2)
        d2s.append(d2 - d2.mean())
        tests[f"q{i + 1}"] = rt.battery(log.t, r, delta, q=smooth,
                                        v=np.gradient(smooth, log.t), q_meas=q)
        for t in _failed(tests[f"q{i + 1}"]):
            evidence.append(f"q{i + 1}: {t.description}")
        # the replay's second-difference variance where it is: zero at rest, up to a count
        # squared at a speed of a half-integer count per sample (a global value would make
        # the quantization's own growth with speed read as sample jitter)
        local = scipy.ndimage.uniform_filter1d((d2_sim - d2_sim.mean()) ** 2, 51,
                                               mode="nearest")
        var0 = np.maximum(local, delta ** 2 / 12)

        def nll(var, x=d2 - d2.mean()):
            return gaussian_nll(x, var)

        nominal_nll[i] = nll(var0)
        extra = fx.excess_variance(d2 - d2.mean(), var0) / 6
        if extra > 0:
            s = math.sqrt(extra)
            entries.append(("additive_noise", i + 1, {"noise_std": s},
                            nll(var0 + 6 * extra) - nominal_nll[i], 1, s / delta))
        jitter = _statistics_jitter(nll, var0, np.gradient(smooth, log.t)[1:-1], delta,
                                    design.dt)
        if jitter is not None:
            entries.append(("sample_jitter", i + 1, {"jitter_std_s": jitter[0]},
                            jitter[1] - nominal_nll[i], 1, jitter[2]))
        g = fx.count_step_gcd(q, delta)
        if g > 1:
            # a g-times coarser grid: PQN variance g^2 times larger
            entries.append(("resolution", i + 1, {"resolution": g * delta},
                            nll(var0 * g * g) - nominal_nll[i], 1, float(g)))
    tau = select.tempering(np.column_stack(d2s))
    n_eff = max(n / tau, 2.0)
    scored = sorted(((2 * dn / tau + k * math.log(n_eff), c, j, p, size)
                     for c, j, p, dn, k, size in entries), key=lambda e: e[0])
    cause, joint, params, dn_best = "none", None, {}, 0.0
    eligible = [e for e in scored if e[4] >= select.MIN_EFFECT_COUNTS
                and e[0] < -select.EVIDENCE
                and not _levels_refute(e, log, design, smooths, evidence)]
    if eligible:
        s, cause, joint, params, _ = eligible[0]
        dn_best = [e for e in entries if e[0] == cause and e[1] == joint][0][3]
        jt = design.joints[joint - 1]
        evidence.append(f"statistics-only: {cause} on joint {joint}: "
                        f"{_describe(cause, params, jt.unit, jt.resolution)}; BIC improves by "
                        f"{-s:.1f}")
    else:
        evidence.append("statistics-only: the derivative-noise statistics and count steps agree "
                        "with the nominal quantizer replayed on the estimated motion (no "
                        "reference, setpoint or effort logged, so effects of the mean such as "
                        "cyclic error or backlash are not testable)")
    before = sum(nominal_nll.values()) / n
    gain = {"metric": "gaussian_nll_per_sample_second_difference", "unit": "nat/sample",
            "before": float(before), "after": float(before + dn_best / n)}
    cands = [_candidate("none", None, 0.0, {})] + [_candidate(c, j, s, p)
                                                    for s, c, j, p, _ in scored]
    cands.sort(key=lambda c: c["score"])
    ext = {"effects": {cause: dict(joint=joint, **params)}} if cause != "none" else {}
    return Diagnosis(log.path, design, "statistics", cause, joint, params, cands, evidence,
                     gain, tests, {}, {"t": log.t}, ext, None)
