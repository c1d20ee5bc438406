"""Naming the cause: one criterion for every candidate, and the rules for ``none`` and
``unexplained``.

Criterion: the Bayesian information criterion of each candidate's Gaussian likelihood,
tempered for correlated residuals::

    BIC_c = 2 NLL_c / tau + k_c log(N / tau),     score_c = BIC_c - BIC_none

(in reference mode each NLL gain is first reduced by the gain of the same fit on the nominal
model's own replay, see :func:`toolbox.diagnose.diagnosis._reference`), with ``k_c`` the
number of fitted parameters (nuisance offsets included, each level change
of ``missed_counts`` counted), ``N`` the sample count and ``tau`` the integrated
autocorrelation time of the best candidate's standardized residual: N correlated samples
carry the evidence of about N / tau independent ones, so a smooth, slowly varying residual
does not buy parameters. A candidate must improve on the nominal model by
:data:`EVIDENCE` (Kass and Raftery's "very strong" evidence, 2 ln B > 10) to be considered.

Then:

* ``none`` when no candidate reaches the evidence threshold and the nominal model is
  adequate;
* the best candidate's name when it reaches the threshold *and* the extended model is
  adequate (the residual is what the model says it is: see :func:`adequacy`);
* ``unexplained`` otherwise: the discrepancy is significant but no candidate removes it.
"""

import math

import numpy as np

from toolbox.diagnose.residual_tests import autocorrelation_time

#: minimum BIC improvement over the nominal model for a candidate to count
EVIDENCE = 10.0
#: smallest effect an encoder candidate may be named for: the rms change it makes to the
#: modelled position (mean and spread) in counts. PQN (uniform, white quantization error)
#: is itself only accurate to about this level for sampled motion, so smaller "effects" can
#: be artefacts of the quantization model rather than of the encoder.
MIN_EFFECT_COUNTS = 0.1
#: plant modes: share of the nominal model's excess mean-square error above the
#: quantization floor that the dominant missing effect must remove
PLANT_EXPLAINED = 0.5
#: encoder modes: largest kurtosis of the standardized residual of an adequate model.
#: Uniform quantization error has 1.8 and Gaussian noise 3, so any mixture stays below 3;
#: the margin covers the sampling error of the kurtosis of N_eff >= 200 samples
#: (std sqrt(24 / N_eff) <= 0.35 for Gaussian data, three of them).
MAX_KURTOSIS = 4.0


def tempering(residuals):
    """Autocorrelation time tau of standardized residuals (max over columns)."""
    r = np.asarray(residuals, float)
    if r.ndim == 1:
        r = r[:, None]
    return max(autocorrelation_time(r[:, i]) for i in range(r.shape[1]))


def scores(candidates, n, tau):
    """BIC score of each candidate relative to the first (the nominal model).

    Parameters
    ----------
    candidates : list of (nll, k)
    n : int
        Samples.
    tau : float
        Autocorrelation time.
    """
    n_eff = max(n / tau, 2.0)
    bic = [2 * nll / tau + k * math.log(n_eff) for nll, k in candidates]
    return [b - bic[0] for b in bic]


def effect_size(fit, nominal, delta):
    """Rms change [counts] a fitted encoder candidate makes to the model of one joint (or
    all joints): ``sqrt(mean((m - m0)^2) + mean(s^2 - s0^2)) / Delta``."""
    dm = np.asarray(nominal.residual) - np.asarray(fit.residual)
    dm = dm - dm.mean(axis=0)
    dv = np.asarray(fit.variance) - np.asarray(nominal.variance)
    return float(math.sqrt(max(np.mean(dm * dm) + np.mean(dv), 0.0)) / delta)


def adequacy(z, tau):
    """Is a standardized residual what an adequate encoder model predicts?

    Parameters
    ----------
    z : ndarray
        Residual divided by the model's predicted standard deviation.
    tau : float
        Its autocorrelation time.

    Returns
    -------
    ok : bool
    reasons : list of str
    """
    z = np.asarray(z, float).ravel()
    n_eff = max(len(z) / tau, 2.0)
    ms = float(np.mean(z * z))
    # var(z^2) is 0.8 for uniform and 2 for Gaussian z: 5 standard errors of the larger,
    # with a floor of 0.3 for the bias of PQN at slow motion (the error of a sampled
    # sine is not exactly uniform)
    tol = max(0.3, 5 * math.sqrt(2.0 / n_eff))
    zc = z - z.mean()
    kurt = float(np.mean(zc ** 4) / max(np.mean(zc ** 2) ** 2, 1e-300))
    reasons = []
    if ms > 1 + tol:
        reasons.append(f"the residual is {math.sqrt(ms):.2f} times the predicted standard "
                       f"deviation (adequate up to {math.sqrt(1 + tol):.2f})")
    if kurt > MAX_KURTOSIS:
        reasons.append(f"the residual has heavy tails (kurtosis {kurt:.1f}; quantization "
                       f"plus Gaussian noise stays below {MAX_KURTOSIS:g})")
    return not reasons, reasons


# ----------------------------------------------------------------------------- compound
#: BIC parameters of a robust residual scale (one per joint model)
SCALE_PARAMETERS = 1


#: effects that act on the disk position (fitted on the reference moved by the other
#: effects of the joint)
POSITION_EFFECTS = ("cyclic_error", "backlash")


class Part:
    """One effect inside a compound joint model: its fit, its change of the modelled mean
    and its extra variance (both additive: effects of a fraction of a count to a few counts
    superpose to first order)."""

    def __init__(self, fit, base_var):
        self.fit = fit
        self.shift = (np.zeros(len(base_var)) if fit.mean_shift is None
                      else np.asarray(fit.mean_shift, float))
        self.extra = np.asarray(fit.variance, float) - base_var
        self.k = fit.n_parameters - 1          # the offset belongs to the joint model


class JointModel:
    """A compound encoder model of one joint: ideal quantization plus effects.

    ``residual`` and ``variance`` are those of the whole model; :meth:`robust_nll` fits an
    extra constant variance (the residual scale) on top, so that a candidate that changes
    the mean is not scored as if only quantization noise remained.
    """

    def __init__(self, d, parts=None):
        self.d = d
        self.parts = dict(parts or {})
        self.pqn = np.full(len(d.t), d.delta ** 2 / 12 + d.ref_var)

    def _sum(self, attr, exclude):
        out = np.zeros(len(self.d.t))
        for c, p in self.parts.items():
            if c != exclude:
                out = out + getattr(p, attr)
        return out

    def shift(self, exclude=None):
        """The parts' change of the modelled mean, but ``exclude``'s."""
        return self._sum("shift", exclude)

    def extra(self, exclude=None):
        """The parts' extra variance, but ``exclude``'s."""
        return self._sum("extra", exclude)

    def data_for(self, cause):
        """The joint data a part ``cause`` is fitted on: the other parts' mean removed and
        their variance as the base. A cyclic error and a backlash act on the disk position,
        so they see the reference moved by the other parts (behind a backlash of several
        counts, or past an elastic deflection, the disk is not where the reference is)."""
        base_var = self.pqn + self.extra(cause)
        if cause in POSITION_EFFECTS:
            return self.d.with_(q_ref=self.d.q_ref + self.shift(cause), base_var=base_var)
        return self.d.with_(q=self.d.q - self.shift(cause), base_var=base_var)

    def fit_part(self, effect, key=None):
        """Fit ``effect`` given the other parts; returns a :class:`Part` or None."""
        key = key or effect.cause
        dd = self.data_for(key)
        f = effect.fit(dd)
        return None if f is None else Part(f, dd.base_var)

    def with_part(self, key, part):
        return JointModel(self.d, dict(self.parts, **{key: part}))

    @property
    def residual(self):
        return self.d.center(self.d.q - self.d.q_ref - self.shift())

    @property
    def variance(self):
        return self.pqn + self.extra()

    @property
    def k(self):
        return sum(p.k for p in self.parts.values()) + self.d.n_runs

    def nll(self):
        from toolbox.diagnose.effects import gaussian_nll

        return gaussian_nll(self.residual, self.variance)

    def robust(self):
        """(NLL, fitted excess variance) with the residual scale fitted."""
        from toolbox.diagnose.effects import excess_variance, gaussian_nll

        r, v = self.residual, self.variance
        s2 = excess_variance(r, v)
        return gaussian_nll(r, v + s2), s2

    def refit(self, effects, sweeps=2):
        """Refit every part given the others (block coordinate descent), ``sweeps`` times:
        the chosen effects are fitted jointly."""
        model = self
        for _ in range(sweeps):
            for key in list(model.parts):
                part = model.fit_part(effects[key], key)
                if part is not None:
                    model = model.with_part(key, part)
        return model

    def size(self, other):
        """Rms change [counts] of the modelled mean and spread from ``other``."""
        dm = self.shift() - other.shift()
        dm = dm - dm.mean()
        dv = self.extra() - other.extra()
        return float(math.sqrt(max(np.mean(dm * dm) + np.mean(dv), 0.0)) / self.d.delta)
