"""What the simulation gets wrong: a battery of residual tests.

Each test returns a :class:`TestResult` with a statistic, a threshold derived from a stated
per-test false-alarm rate ``alpha`` (default :data:`ALPHA`), whether it is significant, a
sentence for the report and the data of its plot.

Residuals of sampled quantization are not independent (at slow speed the error is a
deterministic sawtooth), so tests that assume independence use an effective sample count
``N / tau`` with ``tau`` the integrated autocorrelation time (:func:`autocorrelation_time`).
"""

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.signal
import scipy.stats

#: per-test false-alarm rate; 10 tests give a family-wise rate of about 1 %
ALPHA = 1e-3
#: largest number of position bins of :func:`position_spectrum`
MAX_POSITION_BINS = 1 << 15


@dataclass
class TestResult:
    """One residual test."""

    name: str
    statistic: float
    threshold: float
    significant: bool
    description: str
    plot: dict = field(default_factory=dict, repr=False)

    def as_dict(self):
        return {"name": self.name, "statistic": self.statistic, "threshold": self.threshold,
                "significant": bool(self.significant), "description": self.description}


def autocorrelation(x, max_lag):
    """Sample autocorrelation at lags 0..max_lag (FFT based)."""
    x = np.asarray(x, float) - np.mean(x)
    n = len(x)
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: max_lag + 1]
    return acf / acf[0] if acf[0] > 0 else np.zeros(max_lag + 1)


def autocorrelation_time(x, max_lag=500):
    """Integrated autocorrelation time ``1 + 2 sum rho_k`` over the initial positive sequence
    (Geyer's truncation), at least 1."""
    rho = autocorrelation(x, min(max_lag, len(x) // 4))
    s = 0.0
    for r in rho[1:]:
        if r <= 0:
            break
        s += r
    return max(1.0, 1.0 + 2.0 * s)


def position_spectrum(x, r, bin_width):
    """Periodogram of an error against position.

    The error is averaged in position bins of ``bin_width`` (samples are unevenly spaced in
    position), empty bins are set to the mean, and the binned profile is transformed by FFT.
    Much faster than a Lomb-Scargle periodogram of every sample, and exact for the periodic
    errors we look for (periods of several bins).

    Returns
    -------
    freqs : ndarray
        Spatial frequencies [cycles per unit of position], without zero.
    power : ndarray
        Periodogram of the binned profile.
    """
    x = np.asarray(x, float)
    r = np.asarray(r, float) - np.mean(r)
    # at most MAX_POSITION_BINS bins: a fine encoder over a long stroke (50 nm over 0.1 m)
    # would otherwise ask for millions (hundreds of MB); shorter periods go untested
    bin_width = max(bin_width, float(np.ptp(x)) / MAX_POSITION_BINS)
    edges_n = max(int(np.ceil(np.ptp(x) / bin_width)), 1)
    idx = np.minimum(((x - x.min()) / bin_width).astype(np.int64), edges_n - 1)
    counts = np.bincount(idx, minlength=edges_n)
    sums = np.bincount(idx, weights=r, minlength=edges_n)
    prof = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    n_fft = 1 << int(np.ceil(np.log2(max(4 * edges_n, 64))))
    spec = np.abs(np.fft.rfft(prof, n_fft)) ** 2
    freqs = np.fft.rfftfreq(n_fft, d=bin_width)
    return freqs[1:], spec[1:]


def _corr_test(name, r, x, n_eff, alpha, what):
    if np.std(x) == 0 or np.std(r) == 0:
        return TestResult(name, 0.0, math.inf, False, f"no variation of {what}")
    rho = float(np.corrcoef(r, x)[0, 1])
    z = abs(math.atanh(min(abs(rho), 1 - 1e-12))) * math.sqrt(max(n_eff - 3, 1))
    thr = scipy.stats.norm.isf(alpha / 2)
    sig = z > thr
    return TestResult(name, z, thr, sig,
                      f"correlation of the error with {what} is {rho:+.3f} "
                      f"({'significant' if sig else 'not significant'}: |z| = {z:.1f}, "
                      f"threshold {thr:.1f})",
                      {"kind": "scatter", "x": x, "y": r, "xlabel": what})


def battery(t, r, delta, q=None, v=None, a=None, r_others=None, q_meas=None, q_ref=None,
            alpha=ALPHA, unit="counts", scale=None):
    """Run the residual tests on one joint's error.

    Parameters
    ----------
    t : ndarray (N,)
        Sample times [s].
    r : ndarray (N,)
        Error (measured minus simulated) [rad or m].
    delta : float
        Quantization interval [rad or m]; the error is reported in counts (``r / delta``).
    q, v, a : ndarray (N,), optional
        Position, velocity and acceleration of the joint (reference or simulated).
    r_others : list of ndarray, optional
        Errors of the other joints (cross-joint correlation).
    q_meas, q_ref : ndarray, optional
        Measured and reference positions (lag by cross-correlation, count steps).
    alpha : float
        Per-test false-alarm rate.
    scale : float, optional
        Unit of the error for the report (default ``delta``, i.e. counts).

    Returns
    -------
    list of TestResult
    """
    scale = delta if scale is None else scale
    e = (np.asarray(r, float) - np.mean(r)) / scale
    n_eff = len(e) / autocorrelation_time(e)
    out = []
    if scale == delta:
        out.append(distribution_test(e, n_eff, alpha))
    out.append(whiteness_test(e, alpha))
    out.append(spectrum_test(t, e, alpha))
    if q is not None and np.ptp(q) > 16 * delta:
        out += position_periodicity_test(q, e, delta, alpha)
    if v is not None:
        out.append(_corr_test("velocity", e, v, n_eff, alpha, "velocity"))
        out.append(_corr_test("velocity_sign", e, np.sign(v), n_eff, alpha, "sign of velocity"))
    if a is not None:
        out.append(_corr_test("acceleration", e, a, n_eff, alpha, "acceleration"))
    out.append(timestamps_test(t))
    if r_others:
        out.append(cross_joint_test(e, r_others, n_eff, alpha))
    if q_meas is not None and q_ref is not None:
        out.append(lag_test(t, q_meas, q_ref))
    if q_meas is not None:
        out.append(count_step_test(q_meas, delta))
    out.append(trend_test(t, e, alpha, unit))
    return out


def distribution_test(e, n_eff, alpha):
    """Kolmogorov-Smirnov distance of the error [counts] to uniform +-Delta/2, with the
    threshold for N_eff independent samples."""
    d_ks = scipy.stats.kstest(e, scipy.stats.uniform(loc=-0.5, scale=1.0).cdf).statistic
    thr = scipy.stats.kstwobign.isf(alpha) / math.sqrt(n_eff)
    return TestResult(
        "distribution", float(d_ks), float(thr), d_ks > thr,
        f"error distribution vs uniform +-Delta/2: KS distance {d_ks:.3f} (threshold "
        f"{thr:.3f} at N_eff = {n_eff:.0f}); error std {e.std():.3f} counts vs "
        f"{1 / math.sqrt(12):.3f} for ideal quantization",
        {"kind": "hist", "y": e})


def whiteness_test(e, alpha):
    """Ljung-Box on 20 lags, with the N/tau correction omitted on purpose (it is the test
    of independence itself)."""
    n = len(e)
    lags = min(20, n // 10)
    rho = autocorrelation(e, max(lags, 50))
    q_lb = n * (n + 2) * np.sum(rho[1:lags + 1] ** 2 / (n - np.arange(1, lags + 1)))
    thr = scipy.stats.chi2.isf(alpha, lags)
    band = scipy.stats.norm.isf(alpha / 2) / math.sqrt(n)
    return TestResult(
        "whiteness", float(q_lb), float(thr), q_lb > thr,
        f"autocorrelation: Ljung-Box Q = {q_lb:.3g} over {lags} lags (threshold {thr:.3g}); "
        f"lag-1 autocorrelation {rho[1]:+.3f} (band +-{band:.3f})",
        {"kind": "acf", "y": rho, "band": band})


def spectrum_test(t, e, alpha):
    """Largest periodogram ordinate over the mean: Exp(1) ordinates for white noise."""
    f, p = scipy.signal.periodogram(e, fs=1 / float(np.median(np.diff(t))))
    f, p = f[1:], p[1:]
    ratio = p / np.mean(p)
    k = int(np.argmax(ratio))
    thr = -math.log(alpha / len(p))
    return TestResult(
        "spectrum", float(ratio[k]), thr, ratio[k] > thr,
        f"largest spectral line of the error at {f[k]:.4g} Hz, {ratio[k]:.1f} times the mean "
        f"level (threshold {thr:.1f})", {"kind": "spectrum", "x": f, "y": p})


def position_periodicity_test(q, e, delta, alpha):
    """Periodicity in position (periods 8 Delta .. range); [] when the band is empty."""
    span = np.ptp(q)
    freqs, pw = position_spectrum(q, e, 2 * delta)
    keep = (freqs >= 1 / span) & (freqs <= 1 / (8 * delta))
    if not keep.any():
        return []
    freqs, pw = freqs[keep], pw[keep]
    ratio = pw / np.mean(pw)
    k = int(np.argmax(ratio))
    # binned-profile periodogram ordinates / mean are about Exp(1) for an error that does
    # not depend on position (bins of similar occupancy); the FFT is padded 4x, so about
    # len/4 of the ordinates are independent
    thr = -math.log(alpha / max(len(pw) / 4, 1))
    return [TestResult(
        "position_periodicity", float(ratio[k]), float(thr), ratio[k] > thr,
        f"periodicity in position: strongest period {1 / freqs[k]:.4g} "
        f"(= {1 / freqs[k] / delta:.1f} counts), {ratio[k]:.1f} times the mean level "
        f"(threshold {thr:.1f})", {"kind": "lomb", "x": 1 / freqs, "y": pw})]


def timestamps_test(t):
    """Spread of the recorded sample periods: above 1e-3 of the period is more than clock
    rounding."""
    dts = np.diff(t)
    jit = float(np.std(dts) / np.median(dts))
    return TestResult(
        "timestamps", jit, 1e-3, jit > 1e-3,
        f"recorded sample periods: std/median {jit:.2e}, min {dts.min():.6g} s, max "
        f"{dts.max():.6g} s (threshold 1e-3)", {"kind": "hist", "y": dts})


def cross_joint_test(e, r_others, n_eff, alpha):
    """Largest Fisher z of the correlation with another joint's error."""
    rho_best = 0.0
    for ro in r_others:
        if np.std(ro) > 0:
            rho_c = float(np.corrcoef(e, ro)[0, 1])
            if abs(rho_c) > abs(rho_best):
                rho_best = rho_c
    best = abs(math.atanh(min(abs(rho_best), 1 - 1e-12))) * math.sqrt(max(n_eff - 3, 1))
    thr = scipy.stats.norm.isf(alpha / 2)
    return TestResult(
        "cross_joint", best, thr, best > thr,
        f"largest correlation with another joint's error {rho_best:+.3f} (|z| = {best:.1f},"
        f" threshold {thr:.1f})")


def lag_test(t, q_meas, q_ref, max_lag=50):
    """Lag of the peak cross-correlation of measured and reference increments."""
    dm, dr = np.diff(q_meas), np.diff(q_ref)
    xc = scipy.signal.correlate(dm - dm.mean(), dr - dr.mean(), mode="full")
    mid = len(dr) - 1
    win = xc[mid - max_lag: mid + max_lag + 1]
    lag = int(np.argmax(win)) - max_lag
    return TestResult(
        "lag", float(lag), 0.5, abs(lag) > 0.5,
        f"cross-correlation of measured and reference increments peaks at lag {lag} "
        f"samples ({lag * float(np.median(np.diff(t))) * 1e3:.3g} ms)",
        {"kind": "xcorr", "x": np.arange(-max_lag, max_lag + 1), "y": win})


def count_steps(q, delta):
    """A position's steps in counts of ``delta`` (signed) and the sizes of the nonzero ones."""
    steps = np.rint(np.diff(q) / delta).astype(np.int64)
    return steps, np.abs(steps[steps != 0])


def count_step_test(q_meas, delta):
    """Greatest common divisor of the nonzero count steps: with 10 or more steps a common
    factor > 1 by chance is negligible for moving data."""
    steps, nz = count_steps(q_meas, delta)
    g = int(np.gcd.reduce(nz)) if nz.size else 0
    return TestResult(
        "count_step_gcd", float(g), 1.0, g > 1 and nz.size >= 10,
        f"count steps: greatest common divisor {g} over {nz.size} nonzero steps "
        f"(1 for a full-resolution encoder)",
        {"kind": "hist", "y": steps})


def trend_test(t, e, alpha, unit):
    """Least-squares slope of the error (accumulation), standard error inflated by tau."""
    n = len(e)
    tau = autocorrelation_time(e)
    tt = t - t.mean()
    slope = float(np.dot(tt, e) / np.dot(tt, tt))
    res = e - slope * tt
    se = math.sqrt(np.var(res) / np.dot(tt, tt) * tau)
    z = abs(slope) / se if se > 0 else 0.0
    thr = scipy.stats.norm.isf(alpha / 2)
    return TestResult(
        "trend", z, thr, z > thr,
        f"trend of the error {slope:+.3g} {unit}/s (|z| = {z:.1f}, threshold {thr:.1f}); "
        f"first-tenth vs last-tenth mean {e[: n // 10].mean():+.3f} vs {e[-n // 10:].mean():+.3f}"
        f" {unit}", {"kind": "trend", "x": t, "y": e})
