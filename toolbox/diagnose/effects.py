"""The effect catalog (docs/diagnosis.md): one class per cause, each an extension of the
nominal model with its own fitting procedure.

Encoder effects are fitted on a reference-driven replay (``q<i>_ref`` logged). The
observation model of the recorded position of one joint is::

    q_k = m_theta(q_ref)_k + c + e_k,     e_k ~ N(0, s_k^2),   s_k^2 = Delta^2 / 12 + extra_k

where ``m_theta`` is the position the code disk sees under the effect (the expected value of
the CasADi encoder model's ``q_enc``, :mod:`toolbox.models.encoder`), ``c`` a nuisance offset
(encoder zero and the -Delta/2 mean of truncation) and ``Delta^2 / 12`` the PQN variance of
the quantization error. Random effects add variance ``extra_k``; deterministic ones change
the mean. Each ``fit`` returns the maximum-likelihood (for the mean: least-squares)
parameters and the resulting mean and variance, from which :mod:`toolbox.diagnose.select`
scores the candidates by one criterion.

Plant effects (``coulomb_friction``, ``resonance``) and ``delay`` in a closed loop are
fitted on a closed-loop or free-response replay by :mod:`toolbox.diagnose.plant_effects`.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.ndimage
import scipy.optimize

from toolbox.diagnose.residual_tests import count_steps, position_spectrum

CAUSES = ("none", "resolution", "cyclic_error", "backlash", "delay", "sample_jitter",
          "additive_noise", "missed_counts", "joint_coupling", "coulomb_friction",
          "resonance", "elasticity", "sampling_irregularity", "force_ripple", "unexplained")


@dataclass
class JointData:
    """One joint of a reference-driven log (one or several runs, concatenated).

    Attributes
    ----------
    index : int
        0-based joint index.
    kind : {"revolute", "prismatic"}
    delta : float
        Nominal resolution [rad or m].
    t, q, q_ref, v, a : ndarray (N,)
        Times [s], recorded and reference positions, reference velocity and acceleration.
        The reference is ``q<i>_ref``, or the motor-side sensor ``q<i>_motor`` of a sensor
        pair.
    u : ndarray (N,) or None
        Logged joint effort [N.m or N] (elasticity needs it).
    seg : ndarray of int (N,) or None
        Run index of every sample (several logs diagnosed together); each run has its own
        offset.
    base_var : ndarray (N,) or None
        Variance of the recorded position about the mean under the *other* effects of a
        compound model; None for ideal quantization ``Delta^2 / 12`` (plus ``ref_var``).
    ref_var : float
        Variance of the reference sensor's own quantization [unit^2] (0 for a
        high-resolution reference).
    motor_turn : float or None
        Joint motion per motor revolution [rad or m] (``2 pi / |gear_ratio|``) when the
        reference is the motor-side sensor of a pair; None otherwise.
    """

    index: int
    kind: str
    delta: float
    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray
    v: np.ndarray
    a: np.ndarray
    u: np.ndarray | None = None
    seg: np.ndarray | None = None
    base_var: np.ndarray | None = None
    ref_var: float = 0.0
    motor_turn: float | None = None

    @property
    def dt(self):
        return float(np.median(np.diff(self.t)))

    def center(self, r):
        """``r`` minus its mean per run (the nuisance offset of every run)."""
        r = np.asarray(r, float)
        if self.seg is None:
            return r - r.mean()
        out = r.copy()
        for s in np.unique(self.seg):
            k = self.seg == s
            out[k] -= out[k].mean()
        return out

    @property
    def n_runs(self):
        return 1 if self.seg is None else int(self.seg.max()) + 1

    def with_(self, **changes):
        """A copy with some fields replaced."""
        return replace(self, **changes)


@dataclass
class Fit:
    """A fitted candidate on one joint (or on all joints, ``joint = None``).

    ``bound`` names a search limit the fit ended at (empty when it is interior): such a fit
    is not named (docs/diagnosis.md, "Naming the cause").
    """

    cause: str
    joint: int | None
    parameters: dict
    n_parameters: int
    residual: np.ndarray            # q - mean, shape (N,) or (N, n)
    variance: np.ndarray            # predicted variance, same shape
    encoder: dict = field(default_factory=dict)     # encoder model parameter overrides
    note: str = ""
    bound: str = ""
    mean_shift: np.ndarray | None = None    # the effect's change of the modelled mean
    reject: str = ""                        # why the fit is not this effect, if it is not

    def nll(self):
        """Gaussian negative log-likelihood [nat]."""
        return gaussian_nll(self.residual, self.variance)


def _pqn(d):
    if d.base_var is not None:
        return np.array(d.base_var, float)
    return np.full(len(d.t), d.delta ** 2 / 12 + d.ref_var)


# ----------------------------------------------------------------------------- effects
class Effect:
    """Base class: ``cause``, ``parameter_names``, ``simulate`` and ``fit``."""

    cause = ""
    parameter_names = ()

    def simulate(self, d, **parameters):
        """Expected disk position m_theta(q_ref) [rad or m] under the effect."""
        return d.q_ref.copy()

    def variance(self, d, **parameters):
        """Variance of the recorded position about the mean [unit^2]."""
        return _pqn(d)

    def fit(self, d):
        """Fit the effect to one joint; returns a :class:`Fit` (or None when the log cannot
        show it)."""
        raise NotImplementedError

    def _make(self, d, params, k, encoder=None, note="", bound=""):
        m = self.simulate(d, **params)
        return Fit(self.cause, d.index + 1, params, k + d.n_runs, d.center(d.q - m),
                   self.variance(d, **params), encoder or {}, note, bound,
                   d.center(m - d.q_ref))


class NoEffect(Effect):
    """The nominal model: ideal quantization of the reference (plus the offset)."""

    cause = "none"

    def fit(self, d):
        return self._make(d, {}, 0)


class Resolution(Effect):
    """The true counts-per-unit differ from the design's.

    The log records ``counts x Delta_nominal`` with ``counts = floor(q / Delta_true)``, so the
    recorded position is the reference scaled by ``Delta_nominal / Delta_true``: the slope of
    a least-squares line of ``q`` on ``q_ref`` gives ``resolution = Delta_nominal / slope``.
    A scale that gains or loses less than one count over the stroke is rejected: the log
    cannot tell it from a smooth error of a fraction of a count.
    (A grid coarser by a whole factor at the right scale is :class:`ResolutionGrid`.)
    """

    cause = "resolution"
    parameter_names = ("resolution",)

    def simulate(self, d, resolution):
        return d.q_ref * (d.delta / resolution)

    def fit(self, d):
        x, y = d.center(d.q_ref), d.center(d.q)
        slope = float(x @ y / max(x @ x, 1e-300))
        if slope <= 0:
            return None
        res = d.delta / slope
        f = self._make(d, {"resolution": float(res)}, 1, {"resolution": float(res)})
        # a grid whose scale is off shows as counts gained or lost over the stroke: less
        # than one count end to end is not told from a smooth error of a fraction of a count
        stroke = float(np.ptp(d.q_ref)) / d.delta
        gained = abs(slope - 1) * stroke
        if gained < 1:
            f.reject = (f"a scale {slope:.5f} times the design's gains or loses only "
                        f"{gained:.2f} counts over the {stroke:.0f}-count stroke (a grid "
                        "scale error shows as whole counts)")
        elif d.motor_turn:
            f.reject = transmission_error_alike(d)
        return f


def transmission_error_alike(d, harmonics=(1, 2)):
    """Why a scale between the two sensors of a pair is not told from the transmission's
    own error, or "".

    A gear train or a harmonic drive has a transmission error periodic in the motor
    revolution (eccentricity once per turn, a harmonic drive's twice per wave-generator
    turn). Over a stroke in which the motor turns through a small part of a revolution
    such an error is a straight line of the position: a ratio error. The scale must
    therefore still pay by the criterion's evidence threshold with the transmission error
    (sine and cosine of ``harmonics`` per motor revolution, linear least squares with the
    offset) in the model: BIC of the Gaussian likelihood with the residual scale fitted,
    tempered by the joint fit's standardized residual (:mod:`toolbox.diagnose.select`).
    """
    from toolbox.diagnose.select import EVIDENCE, tempering

    x, base = d.q_ref, _pqn(d)
    w = 1.0 / np.sqrt(base)
    y = d.center(d.q - d.q_ref)
    ang = 2 * np.pi * x / d.motor_turn
    periodic = [d.center(g(k * ang)) for k in harmonics for g in (np.sin, np.cos)]

    def fit(cols):
        A = np.column_stack(cols) * w[:, None]
        r = y - np.column_stack(cols) @ np.linalg.lstsq(A, y * w, rcond=None)[0]
        return r, excess_variance(r, base)

    r_p, s_p = fit(periodic)
    r_b, s_b = fit(periodic + [d.center(x)])
    tau = tempering(r_b / np.sqrt(base + s_b))
    n_eff = max(len(x) / tau, 2.0)
    score = (2 * (gaussian_nll(r_b, base + s_b) - gaussian_nll(r_p, base + s_p)) / tau
             + math.log(n_eff))
    if score < -EVIDENCE:
        return ""
    turns = float(np.ptp(x)) / d.motor_turn
    return (f"the motor turns through {turns:.3g} revolutions: with the transmission's error "
            f"periodic in the motor revolution in the model the scale changes BIC by "
            f"{score:+.1f} (a periodic error over a small part of its period is a ratio "
            "error's straight line)")


class ResolutionGrid(Effect):
    """A grid coarser than the design's by a whole factor g (x1 or x2 decoding read as x4):
    the scale is right but every count step is a multiple of g, so the quantization error
    is uniform over ``g Delta``: variance ``g^2 Delta^2 / 12``.

    Fit: g is the greatest common divisor of the nonzero count steps (at least 10 of them);
    the variance then follows with no free parameter.
    """

    cause = "resolution"
    parameter_names = ("resolution",)

    def variance(self, d, factor):
        return _pqn(d) + (factor ** 2 - 1) * d.delta ** 2 / 12

    def fit(self, d):
        g = count_step_gcd(d.q, d.delta)
        if g < 2:
            return None
        f = self._make(d, {"factor": g}, 0, {"resolution": float(g * d.delta)})
        f.parameters = {"resolution": float(g * d.delta)}
        f.note = f"every count step is a multiple of {g}"
        return f


def count_step_gcd(q, delta, min_steps=10):
    """Greatest common divisor of the nonzero count steps of a position (1 with fewer than
    ``min_steps`` steps)."""
    _, nz = count_steps(q, delta)
    return int(np.gcd.reduce(nz)) if nz.size >= min_steps else 1


class CyclicError(Effect):
    """Error periodic in the joint position: ``q_enc = q + A sin(2 pi q / P + phi)``.

    Fit: periodogram of the residual against the reference *position* (binned in position,
    :func:`~toolbox.diagnose.residual_tests.position_spectrum`) over periods from 8 Delta
    (shorter ones alias with the quantization sawtooth of period Delta) to half the range of
    motion (a period must be seen to repeat), then nonlinear least squares on (A, P, phi)
    from the periodogram peak. A period that ends at either end of the band is at a search
    bound.
    """

    cause = "cyclic_error"
    parameter_names = ("amplitude", "period", "phase")

    def simulate(self, d, amplitude, period, phase):
        return d.q_ref + amplitude * np.sin(2 * np.pi * d.q_ref / period + phase)

    def fit(self, d):
        r = d.center(d.q - d.q_ref)
        x = d.q_ref
        span = np.ptp(x)
        f_lo, f_hi = 2.0 / span, 1.0 / (8 * d.delta)
        if f_hi <= f_lo:
            return None
        freqs, power = position_spectrum(x, r, 2 * d.delta)
        band = (freqs >= f_lo) & (freqs <= f_hi)
        if not band.any():
            return None
        freqs, power = freqs[band], power[band]
        f0 = freqs[np.argmax(power)]
        w = 1.0 / np.sqrt(_pqn(d))
        basis = np.column_stack([np.sin(2 * np.pi * f0 * x), np.cos(2 * np.pi * f0 * x),
                                 np.ones_like(x)])
        a, b, _ = np.linalg.lstsq(basis * w[:, None], r * w, rcond=None)[0]

        def resid(p):
            amp, freq, ph, c = p
            return (r - amp * np.sin(2 * np.pi * freq * x + ph) - c) * w

        sol = scipy.optimize.least_squares(
            resid, [np.hypot(a, b), f0, np.arctan2(b, a), 0.0],
            x_scale=[d.delta, f0 * 1e-3, 0.1, d.delta],
            bounds=([-np.inf, f_lo, -np.inf, -np.inf], [np.inf, f_hi, np.inf, np.inf]))
        amp, freq, ph, _ = sol.x
        if amp < 0:
            amp, ph = -amp, ph + np.pi
        ph = float(np.mod(ph, 2 * np.pi))
        params = {"amplitude": float(amp), "period": float(1 / freq), "phase": ph}
        enc = {"cyclic_amplitude": params["amplitude"], "cyclic_period": params["period"],
               "cyclic_phase": ph}
        bound = ""
        if freq <= f_lo * 1.02:
            bound = (f"period {1 / freq:.4g} at the longest searched (half the range of "
                     "motion)")
        elif freq >= f_hi * 0.98:
            bound = f"period {1 / freq:.4g} at the shortest searched (8 counts)"
        return self._make(d, params, 3, enc, bound=bound)


def backlash_position(q, width, seg=None):
    """Disk position behind a play of total width ``width``: the encoder model's
    ``b_k = clamp(b_{k-1}, q_k - W/2, q_k + W/2)``, ``b_0 = q_0`` (again at the start of
    every run when ``seg`` gives the run of each sample).

    Evaluated phase by phase: while the play is taken up in one direction the disk follows
    the running maximum of ``q - W/2`` (or minimum of ``q + W/2``), exactly, until the
    other side of the play is reached; so the cost grows with the number of reversals, not
    with a Python step per sample.
    """
    q = np.asarray(q, float)
    if seg is not None:
        cuts = np.flatnonzero(np.diff(seg) != 0) + 1
        return np.concatenate([backlash_position(x, width) for x in np.split(q, cuts)])
    half = width / 2
    n = len(q)
    b = np.empty(n)
    k, prev = 0, q[0]
    while k < n:
        w = min(n - k, 4096)
        lo, hi = q[k:k + w] - half, q[k:k + w] + half
        up = np.maximum(prev, np.maximum.accumulate(lo))
        down = np.minimum(prev, np.minimum.accumulate(hi))
        bad_up = np.flatnonzero(hi < up)
        bad_down = np.flatnonzero(lo > down)
        e_up = int(bad_up[0]) if bad_up.size else w
        e_down = int(bad_down[0]) if bad_down.size else w
        e = max(e_up, e_down, 1)
        seg_b = up if e_up >= e_down else down
        b[k:k + e] = seg_b[:e]
        prev = b[k + e - 1]
        k += e
    return b


def _bounded_search(cost, hi, n_grid, xatol):
    """Grid over [0, hi] then a bounded scalar refinement; returns (x, at_upper_bound)."""
    grid = np.linspace(0, hi, n_grid)
    vals = [cost(g) for g in grid]
    i = int(np.argmin(vals))
    sol = scipy.optimize.minimize_scalar(cost, bounds=(grid[max(i - 1, 0)],
                                                       grid[min(i + 1, n_grid - 1)]),
                                         method="bounded", options={"xatol": xatol})
    x = float(sol.x if sol.fun < vals[i] else grid[i])
    return x, x >= grid[-2] + 0.5 * (grid[-1] - grid[-2])


class Backlash(Effect):
    """Direction-dependent lost motion of total width W.

    Fit: the least-squares width (with the offset) by a grid over [0, 64 Delta] refined by
    a bounded scalar search; a width at the top of the grid widens it to half the range of
    motion, and a width still at the top is at a search bound.
    """

    cause = "backlash"
    parameter_names = ("width",)

    def simulate(self, d, width):
        return backlash_position(d.q_ref, width, d.seg)

    def _ssr(self, d, w, wt):
        r = d.center(d.q - backlash_position(d.q_ref, w, d.seg))
        return float(np.sum(r * r * wt))

    def fit(self, d):
        wt = 1.0 / _pqn(d)
        limit = 0.5 * np.ptp(d.q_ref)
        hi = min(64 * d.delta, limit)
        w, top = _bounded_search(lambda w: self._ssr(d, w, wt), hi, 33, d.delta * 1e-3)
        if top and hi < limit:
            w, top = _bounded_search(lambda w: self._ssr(d, w, wt), limit, 65,
                                     d.delta * 1e-3)
        bound = f"width {w / d.delta:.1f} counts at half the range of motion" if top else ""
        return self._make(d, {"width": w}, 1, {"backlash": w}, bound=bound)


class Delay(Effect):
    """Constant latency of the reading (or between the two sensors of a pair):
    ``q_enc(t) = q(t - delay_s)``.

    Fit: least squares over whole samples 0..50, widened to 0..400 when the best is at 50,
    refined by a bounded scalar search with linear interpolation (as the FMU runtime delays
    inputs); a delay still at the top of the search is at a bound.
    """

    cause = "delay"
    parameter_names = ("delay_s",)

    def simulate(self, d, delay_s, extrapolate=False):
        m = np.interp(d.t - delay_s, d.t, d.q_ref)
        if extrapolate:
            # before the first sample the reading saw the motion of before the log: the
            # reference continued back smoothly (a log cut from a longer motion), rather
            # than held (an instrument that starts with the log)
            k = d.t - delay_s < d.t[0]
            if k.any():
                # a cubic through the first 40 samples, evaluated before the start
                n0 = min(40, len(d.t))
                x0 = d.t[:n0] - d.t[0]
                c = np.polyfit(x0, d.q_ref[:n0], min(3, n0 - 1))
                m[k] = np.polyval(c, d.t[k] - delay_s - d.t[0])
        return m

    def _ssr(self, d, tau, wt, extrapolate=False):
        r = d.center(d.q - self.simulate(d, tau, extrapolate))
        return float(np.sum(r * r * wt))

    def fit(self, d):
        wt = 1.0 / _pqn(d)
        for top in (50, 400):
            grid = np.arange(0, top + 1) * d.dt
            ssr = [min(self._ssr(d, g, wt), self._ssr(d, g, wt, True)) for g in grid]
            i = int(np.argmin(ssr))
            if i < top:
                break
        ext = self._ssr(d, grid[i], wt, True) < self._ssr(d, grid[i], wt)
        sol = scipy.optimize.minimize_scalar(
            lambda tau: self._ssr(d, tau, wt, ext), method="bounded",
            bounds=(grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]),
            options={"xatol": d.dt * 1e-4})
        tau = float(sol.x if sol.fun < ssr[i] else grid[i])
        bound = f"delay {tau / d.dt:.0f} samples at the longest searched" if i == top else ""
        m = self.simulate(d, tau, ext)
        return Fit(self.cause, d.index + 1, {"delay_s": tau}, 1 + d.n_runs,
                   d.center(d.q - m), _pqn(d), {"delay": tau}, bound=bound,
                   mean_shift=d.center(m - d.q_ref))


class SampleJitter(Effect):
    """Random error of the sampling instants, std ``jitter_std_s``: to first order the disk is
    read at ``q + v e``, so the variance grows as ``v^2 jitter^2``.

    Fit: maximum likelihood of the heteroscedastic Gaussian model over log(jitter), from a
    millionth of a sample period to 10 periods (or 100 counts at the peak speed); a value at
    the top is at a search bound.
    """

    cause = "sample_jitter"
    parameter_names = ("jitter_std_s",)

    def variance(self, d, jitter_std_s):
        return _pqn(d) + (d.v * jitter_std_s) ** 2

    def fit(self, d):
        r = d.center(d.q - d.q_ref)
        base = _pqn(d)

        def nll(log_j):
            s2 = base + (d.v * np.exp(log_j)) ** 2
            return float(0.5 * np.sum(np.log(s2) + r * r / s2))

        vmax = max(np.abs(d.v).max(), 1e-300)
        hi = np.log(max(100 * d.delta / vmax, 10 * d.dt))
        lo = np.log(1e-6 * d.dt)
        grid = np.linspace(lo, hi, 40)
        vals = [nll(g) for g in grid]
        i = int(np.argmin(vals))
        sol = scipy.optimize.minimize_scalar(nll, method="bounded",
                                             bounds=(grid[max(i - 1, 0)],
                                                     grid[min(i + 1, len(grid) - 1)]))
        j = float(np.exp(sol.x))
        bound = "jitter at the largest searched" if sol.x > grid[-2] else ""
        return self._make(d, {"jitter_std_s": j}, 1, {"jitter_std": j}, bound=bound)


class AdditiveNoise(Effect):
    """White Gaussian noise before quantization, std ``noise_std``.

    Fit: maximum likelihood of a constant extra variance over the model's variance.
    """

    cause = "additive_noise"
    parameter_names = ("noise_std",)

    def variance(self, d, noise_std):
        return _pqn(d) + noise_std ** 2

    def fit(self, d):
        r = d.center(d.q - d.q_ref)
        s2 = excess_variance(r, _pqn(d))
        s = float(np.sqrt(s2))
        return self._make(d, {"noise_std": s}, 1, {"noise_std": s})


def excess_variance(r, base):
    """Maximum-likelihood constant variance ``s^2 >= 0`` added to ``base`` for residual
    ``r`` (Gaussian)."""
    r2 = np.asarray(r, float) ** 2
    base = np.asarray(base, float)
    if np.mean(r2 / base) <= 1:
        return 0.0

    def nll(log_s2):
        v = base + np.exp(log_s2)
        return float(np.sum(np.log(v) + r2 / v))

    m = float(np.mean(r2 - base))
    hi = np.log(max(np.mean(r2), 1e-300))
    lo = np.log(max(np.min(base) * 1e-6, 1e-300))
    sol = scipy.optimize.minimize_scalar(nll, bounds=(lo, hi), method="bounded")
    s2 = float(np.exp(sol.x))
    return s2 if nll(np.log(s2)) < nll(np.log(max(m, 1e-300))) else max(m, 0.0)


class MissedCounts(Effect):
    """Lost or extra counts that accumulate: the residual, in counts, is a staircase.

    Fit: the integer level of the residual ``round((q - q_ref - c) / Delta)`` smoothed by a
    running median over 25 samples (so that single-sample flicker at count edges is not a
    jump); every change of the smoothed level is one missed count, and each level change is
    a fitted parameter (the complexity penalty grows with the number of jumps).
    ``rate_per_s`` is the number of missed counts over the duration.
    """

    cause = "missed_counts"
    parameter_names = ("rate_per_s",)

    def fit(self, d):
        r0 = d.q - d.q_ref
        c0 = np.median(r0[: max(25, len(r0) // 50)])
        level = np.rint((r0 - c0) / d.delta)
        smooth = scipy.ndimage.median_filter(level, size=25, mode="nearest")
        jumps = np.abs(np.diff(smooth))
        if d.seg is not None:
            jumps[np.diff(d.seg) != 0] = 0      # a new run is not a missed count
        n_missed = int(jumps.sum())
        n_changes = int(np.count_nonzero(jumps))
        duration = float(len(d.t) * d.dt)
        rate = n_missed / duration
        shift = smooth * d.delta
        return Fit(self.cause, d.index + 1, {"rate_per_s": rate}, 1 + n_changes + d.n_runs,
                   d.center(d.q - d.q_ref - shift), _pqn(d), {"missed_rate": rate},
                   f"{n_missed} missed counts in {n_changes} level changes",
                   mean_shift=d.center(shift),
                   reject=_reversible(smooth, d.q_ref) or _not_quantization(
                       d.q - d.q_ref - shift, d.q_ref, d.delta))


#: smallest correlation of what a missed-count staircase leaves with the reference's own
#: quantization error
SAWTOOTH_MIN = 0.7


def sawtooth_correlation(r, q_ref, delta, n_offsets=64):
    """Largest correlation of an error with the exact quantization error of the reference,
    ``Delta floor((q_ref - o) / Delta) + o - q_ref``, over the grid offset ``o``."""
    r = np.asarray(r, float) - np.mean(r)
    best = 0.0
    for o in np.arange(n_offsets) / n_offsets * delta:
        saw = delta * np.floor((q_ref - o) / delta) + o - q_ref
        saw -= saw.mean()
        den = math.sqrt(float(r @ r) * float(saw @ saw))
        if den > 0:
            best = max(best, float(r @ saw) / den)
    return best


def _not_quantization(r, q_ref, delta):
    """Why a missed-count staircase is not the answer, or "": once the missed counts are
    removed, what remains must be the quantization error of the true position, which the
    reference predicts sample by sample; a staircase that follows a smooth error leaves a
    sawtooth of the wrong phase."""
    c = sawtooth_correlation(r, q_ref, delta)
    # measured: 0.8..1 on joints whose only error is quantization (the reference's own
    # rounding and rests lower it), 0.05..0.6 for a staircase that follows a deflection
    if c < SAWTOOTH_MIN:
        return (f"what the staircase leaves is not the quantization error of the reference "
                f"(correlation {c:.2f} with it, below {SAWTOOTH_MIN:g}): a smooth error, not "
                "missed counts")
    return ""


def _reversible(level, x, bins=32):
    """Why a count level is not accumulated counts, or "": missed counts persist, so the
    level cannot be a function of the position (it would return with the position)."""
    level = level - level.mean()
    total = float(level @ level)
    if total == 0 or np.ptp(x) == 0:
        return ""
    idx = np.minimum(((x - x.min()) / np.ptp(x) * bins).astype(np.int64), bins - 1)
    counts = np.bincount(idx, minlength=bins)
    prof = np.bincount(idx, weights=level, minlength=bins) / np.maximum(counts, 1)
    explained = 1 - float(np.sum((level - prof[idx]) ** 2)) / total
    if explained > 0.5:
        return (f"the count level follows the position ({100 * explained:.0f} % of it is a "
                "function of position): a position-dependent error, not accumulated counts")
    return ""


class Elasticity(Effect):
    """A compliant transmission between the two sensors of a joint: the load side deflects
    from the motor side by ``u / stiffness`` (``u`` the transmitted effort, logged).

    Fit: linear least squares of the residual on ``-u``; a negative compliance (the load
    side leading the effort) is not this effect.
    """

    cause = "elasticity"
    parameter_names = ("stiffness",)

    def simulate(self, d, stiffness):
        return d.q_ref - d.u / stiffness

    def fit(self, d):
        if d.u is None or np.std(d.u) == 0:
            return None
        wt = 1.0 / _pqn(d)
        r, x = d.center(d.q - d.q_ref), d.center(-d.u)
        c = float(np.sum(wt * x * r) / np.sum(wt * x * x))
        if c <= 0:
            return None
        return self._make(d, {"stiffness": 1.0 / c}, 1)


#: per-joint encoder effects, fitted on reference-driven replays (additive noise and the
#: whole-factor grid are variance effects decided last, see toolbox.diagnose.select)
JOINT_EFFECTS = (NoEffect(), Resolution(), CyclicError(), Backlash(), Delay(), SampleJitter(),
                 AdditiveNoise(), MissedCounts(), Elasticity(), ResolutionGrid())
#: the effects that change the modelled mean or the shape of its spread
MEAN_EFFECTS = ("resolution", "cyclic_error", "backlash", "delay", "sample_jitter",
                "missed_counts", "elasticity")
#: effects of the size of the spread only
VARIANCE_EFFECTS = ("additive_noise", "resolution_grid")


def effect(cause):
    """The per-joint effect object of a cause (``resolution_grid`` for the whole-factor
    grid)."""
    if cause == "resolution_grid":
        return JOINT_EFFECTS[-1]
    return next(e for e in JOINT_EFFECTS if e.cause == cause)


# ----------------------------------------------------------------------------- cross-joint
@dataclass
class CrossFit:
    """A fitted cross-joint candidate with its own likelihood."""

    cause: str
    parameters: dict
    n_parameters: int
    nll_value: float
    residual: np.ndarray                 # (N, n) after the effect (for plots and sizes)
    variance: np.ndarray
    note: str = ""
    bound: str = ""
    joint: int | None = None
    encoder: dict = field(default_factory=dict)
    mean_shift: np.ndarray | None = None

    def nll(self):
        return self.nll_value


def gaussian_nll(r, v):
    """Independent Gaussian NLL [nat] of residuals ``r`` with variances ``v``."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    return float(0.5 * np.sum(np.log(2 * np.pi * v) + r * r / v))


class JointCoupling:
    """Encoders that read motor coordinates ``motor = M joint`` (cable and capstan drives):
    every joint is a combination of quantized motor readings, so the quantization errors
    ``e = M^-1 eps`` correlate across joints (``eps`` independent, of variance
    ``Delta_i^2 / 12`` per motor referred to its joint).

    Fit: maximum likelihood of the joint errors under ``cov(e) = M^-1 D M^-T`` over the
    off-diagonal entries of ``M`` (unit diagonal), ``D`` the per-joint model variance:
    ``NLL = sum_k 0.5 |D_k^-1/2 M e_k|^2 + 0.5 sum log D_k - N log|det M|``. Second moments
    pin ``M`` down only to a few hundredths (the quantization errors of sampled motion are
    not exactly uniform and uncorrelated), so when the recorded joints ``Q`` are given, every
    row is then refined on the motor grid (:func:`motor_grid_row`).
    """

    cause = "joint_coupling"

    @staticmethod
    def nll(R, V, M):
        z = R @ M.T
        sign, logdet = np.linalg.slogdet(M)
        if sign == 0:
            return math.inf
        return float(0.5 * np.sum(np.log(2 * np.pi * V) + z * z / V) - len(R) * logdet)

    def fit(self, R, V, Q=None, deltas=None):
        n = R.shape[1]
        if n < 2:
            return None
        off = [(i, j) for i in range(n) for j in range(n) if i != j]

        def mat(x):
            M = np.eye(n)
            for (i, j), val in zip(off, x):
                M[i, j] = val
            return M

        # start from the regression of each error on the others' (the first-order answer)
        x0 = []
        for i, j in off:
            x0.append(-float(R[:, i] @ R[:, j] / max(R[:, j] @ R[:, j], 1e-300)))
        # the search uses the sample covariance S and the mean variances D (exact for a
        # constant variance): NLL = N/2 (tr(D^-1 M S M^T) - 2 log|det M|) + const
        S = R.T @ R / len(R)
        Dinv = 1.0 / V.mean(axis=0)

        def cost(x):
            M = mat(x)
            sign, logdet = np.linalg.slogdet(M)
            if sign == 0:
                return math.inf
            return float(np.sum(Dinv * np.einsum("ij,jk,ik->i", M, S, M)) - 2 * logdet)

        sol = min((scipy.optimize.minimize(cost, x, method="BFGS")
                   for x in (np.zeros(len(off)), np.array(x0))), key=lambda s_: s_.fun)
        M = mat(sol.x)
        note = "motor-coordinate errors"
        if Q is not None:
            # from the covariance estimate, else from the unit row (a joint read directly)
            rows = [next((r for r in (motor_grid_row(start, Q, deltas[i], i)
                                      for start in (M[i], np.eye(n)[i])) if r is not None),
                         None) for i in range(n)]
            if all(r is not None for r in rows):
                refined = self._lattice_choice(np.array(rows), R, Q, deltas)
                # rows on the grid that are not independent (joint readings that stay on
                # their grids under more than one matrix) are no motor coordinates: then
                # the covariance estimate stands
                try:
                    np.linalg.inv(refined)
                    M = refined
                    note += "; every motor reading on its grid"
                except np.linalg.LinAlgError:
                    pass
        z = R @ M.T
        return CrossFit(self.cause, {"matrix": M.tolist()}, len(off), self.nll(R, V, M),
                        z, V, note=note)


    @staticmethod
    def _lattice_choice(M, R, Q, deltas, reach=3):
        """Among the rows that keep every motor reading on its grid, the one whose motor
        error is smallest. Where joint j's own reading lies on its grid, an entry ``M[i, j]``
        is fixed by the grid only up to whole multiples of ``Delta_i / Delta_j`` (a whole
        count of joint j is a whole count of motor i); a wrong multiple adds joint j's
        quantization error to motor i's, whose own spans one interval (variance
        ``Delta_i^2 / 12``). Row by row, so that the choice does not trade rows through the
        determinant of a Gaussian likelihood."""
        dQ = np.diff(Q, axis=0)
        for i, j in ((i, j) for i in range(len(M)) for j in range(len(M)) if i != j):
            step = deltas[i] / deltas[j]
            best = (float(np.var(R @ M[i])), M[i, j])
            for k in range(-reach, reach + 1):
                trial = M[i].copy()
                trial[j] += k * step
                inc = dQ @ trial / deltas[i]
                if k and np.max(np.abs(inc - np.rint(inc))) <= GRID_TOLERANCE:
                    best = min(best, (float(np.var(R @ trial)), trial[j]))
            M[i, j] = best[1]
        return M


#: a motor reading is on its grid when within this many counts of a whole count
GRID_TOLERANCE = 1e-3


def motor_grid_row(row, Q, delta, i):
    """One row of the motor matrix refined on the motor grid, or None when the log does not
    lie on it.

    An encoder that reads the motor coordinate ``x = row . q`` records whole counts of its
    interval ``delta``, so with the right row every increment of ``row . Q`` between two
    samples is a whole number of counts. Under a row a few hundredths off (the covariance
    fit) the increments round to the right counts where the joints move little per sample;
    the off-diagonal entries then follow by linear least squares from those counts, and
    again from all increments under the refined row. The row is returned only when every
    increment is then whole to :data:`GRID_TOLERANCE` (an exact structure: a log of joint
    encoders gives the unit row, one of noisy readings gives None).
    """
    dQ = np.diff(np.asarray(Q, float), axis=0) / delta
    others = [j for j in range(dQ.shape[1]) if j != i]
    row = np.array(row, float)
    # slow samples first: a row off by up to 0.1 moves their increments by under a quarter
    # count, so they round to the right counts
    slow = 0.1 * np.sum(np.abs(dQ[:, others]), axis=1) < 0.25
    for use in (slow, np.ones(len(dQ), bool), np.ones(len(dQ), bool)):
        if np.count_nonzero(use) < 10 * len(others):
            continue
        counts = np.rint(dQ[use] @ row)
        row[others] = np.linalg.lstsq(dQ[use][:, others], counts - dQ[use, i], rcond=None)[0]
    inc = dQ @ row
    if np.max(np.abs(inc - np.rint(inc))) > GRID_TOLERANCE:
        return None
    return row


#: likelihood odds at which a sample reads as a neighbour's instant (screening of
#: :class:`SamplingIrregularity`)
SHIFT_ODDS = 100.0


class SamplingIrregularity:
    """Samples repeated, dropped or taken off their recorded instants (a logger fault shared
    by all joints): sample k holds the reading of instant ``t_k + s_k dt + e_k`` with
    ``s_k`` = -1 (the previous sample repeated, probability ``repeat_fraction``), +1 (the
    sample dropped and the next one's taken, ``drop_fraction``) or 0, and ``e_k`` a timing
    error of std ``timing_std_s``.

    Fit: maximum likelihood of the three-component mixture by expectation-maximization (the
    shifts are latent), alternating with a bounded search of the timing std.
    """

    cause = "sampling_irregularity"

    def fit(self, means, Q, V, VEL, dt, deltas):
        n_s, n_j = Q.shape
        if n_s < 100:
            return None
        # no gate on exact stalls (a repeat holding its neighbour while a joint moves by a
        # count per sample): below a count per sample a repeat or drop moves the reading by
        # a fraction of a count, which the mixture still sees on every joint at once
        shifted = []
        for s in (-1, 0, 1):
            m = np.roll(means, -s, axis=0)
            if s < 0:
                m[0] = means[0]
            elif s > 0:
                m[-1] = means[-1]
            shifted.append(m)
        pi = np.array([0.01, 0.98, 0.01])
        jit = 0.0
        # screen: a repeat or drop is seen only where a sample is far better explained by
        # a neighbour's instant than by its own (odds of SHIFT_ODDS to 1 over all joints);
        # with fewer than 3 such samples the mixture has nothing to fit
        ll = [-0.5 * np.sum((Q - m) ** 2 / V, axis=1) for m in shifted]
        if int(np.count_nonzero(np.maximum(ll[0], ll[2]) - ll[1] > math.log(SHIFT_ODDS))) < 3:
            return None

        def comp_ll(jit):
            var = V + (VEL * jit) ** 2
            return np.stack([-0.5 * np.sum(np.log(2 * np.pi * var) + (Q - m) ** 2 / var,
                                           axis=1) for m in shifted], axis=1)

        def total(pi, jit):
            ll = comp_ll(jit) + np.log(np.maximum(pi, 1e-300))
            mx = ll.max(axis=1, keepdims=True)
            return float(-np.sum(mx[:, 0] + np.log(np.exp(ll - mx).sum(axis=1)))), ll, mx

        # alternate: the fractions by expectation-maximization given the timing std, then
        # the timing std given the fractions (a bounded search), twice
        for _ in range(2):
            for _ in range(12):
                _, ll, mx = total(pi, jit)
                w = np.exp(ll - mx)
                w /= w.sum(axis=1, keepdims=True)
                pi_new = np.clip(w.mean(axis=0), 1e-6, 1)
                pi_new /= pi_new.sum()
                done = np.max(np.abs(pi_new - pi)) < 1e-5
                pi = pi_new
                if done:
                    break
            best = scipy.optimize.minimize_scalar(
                lambda lj: total(pi, math.exp(lj))[0], method="bounded",
                bounds=(math.log(dt * 1e-6), math.log(dt)), options={"xatol": 1e-2})
            jit = math.exp(best.x) if best.fun < total(pi, 0.0)[0] else 0.0
        nll, ll, _ = total(pi, jit)
        pick = np.argmax(ll, axis=1)
        m_best = np.choose(pick[:, None].repeat(n_j, axis=1), shifted)
        var = V + (VEL * jit) ** 2
        params = {"repeat_fraction": float(pi[0]), "drop_fraction": float(pi[2]),
                  "timing_std_s": float(jit)}
        return CrossFit(self.cause, params, 3, nll, Q - m_best, var,
                        note=f"{int(np.sum(pick == 0))} repeated and {int(np.sum(pick == 2))} "
                        "dropped samples",
                        mean_shift=m_best - means)
