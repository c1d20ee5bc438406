"""Hidden-effect tests: a seeded generator hides one effect (catalog, none, or outside the
catalog) at a random magnitude, joint and motion; the diagnosis is not told which.

Reference values are the generator's truth (the CasADi encoder or closed loop simulated
with the hidden parameters), never the fitting code. Tolerances are justified per effect.
"""

import math

import numpy as np
import pytest

from toolbox.diagnose.diagnosis import diagnose
from toolbox.diagnose.generate import write_log

DURATION = 5.0      # [s] at 1 kHz: 5000 samples per joint


def _run(tmp_path, cause, seed, design="prr_example"):
    path = tmp_path / f"{cause}_{seed}.csv"
    d, truth = write_log(path, cause, seed, design=design, duration=DURATION)
    return d, truth, diagnose(path, d)


def _rel(a, b):
    return abs(a - b) / abs(b)


# (cause, seed, design): two seeds per effect, both bundled multi-joint designs
ENCODER_CASES = [(c, s, d) for c in ("resolution", "cyclic_error", "backlash", "delay",
                                     "sample_jitter", "additive_noise", "missed_counts",
                                     "joint_coupling")
                 for s, d in ((11, "prr_example"), (12, "phantom_premium"))]


@pytest.mark.parametrize("cause,seed,design", ENCODER_CASES)
def test_encoder_effect_is_named_and_fitted(tmp_path, cause, seed, design):
    d, truth, r = _run(tmp_path, cause, seed, design)
    assert r.cause == cause, r.evidence
    assert r.joint == truth["joint"]
    tp, fp = truth["parameters"], r.parameters
    delta = d.resolutions[(truth["joint"] or 1) - 1]
    if cause == "resolution":
        # slope of 5000 samples over >= 0.2 rad with 0.29-count errors: se ~1e-5 relative
        # (measured 8e-6 and 2e-6 on the two designs); 1e-4 is ~10 standard errors
        assert _rel(fp["resolution"], tp["resolution"]) < 1e-4
    elif cause == "cyclic_error":
        # least-squares amplitude se ~ 0.29 Delta sqrt(2 / N_eff) <= 0.05 Delta
        assert abs(fp["amplitude"] - tp["amplitude"]) < 0.1 * delta
        assert _rel(fp["period"], tp["period"]) < 0.01
        dphi = (fp["phase"] - tp["phase"] + math.pi) % (2 * math.pi) - math.pi
        assert abs(dphi) < 0.2
    elif cause == "backlash":
        # every reversal measures the width to a fraction of a count
        assert abs(fp["width"] - tp["width"]) < 0.2 * delta
    elif cause == "delay":
        assert abs(fp["delay_s"] - tp["delay_s"]) < 0.1 * d.dt
    elif cause == "sample_jitter":
        # ML of a variance component from N_eff ~ 5000 samples: a few % standard error
        assert _rel(fp["jitter_std_s"], tp["jitter_std_s"]) < 0.15
    elif cause == "additive_noise":
        assert _rel(fp["noise_std"], tp["noise_std"]) < 0.15
    elif cause == "missed_counts":
        # the realized count is Poisson(rate T): 3 sigma plus 2 for merged/edge events
        lam = tp["rate_per_s"] * DURATION
        assert abs(fp["rate_per_s"] * DURATION - lam) <= 3 * math.sqrt(lam) + 2
    elif cause == "joint_coupling":
        # motor-coordinate encoders: every motor reading of the log lies on its grid, and
        # the fit refines the covariance estimate on that grid, which gives the matrix to
        # rounding: largest entry error 2.6e-15 over 22 first-generator logs (these two and
        # the confusion matrix's seeds 1000..1019) and 7.1e-15 over the 19 of 20 independent
        # ones that name the coupling; 1e-9 leaves room for other platforms' rounding
        assert np.allclose(fp["matrix"], tp["matrix"], rtol=0, atol=1e-9)
    # a real gain: at least 0.02 nat per sample (noise of 0.3 Delta already gives ~0.17)
    assert r.gain["after"] < r.gain["before"] - 0.02
    assert r.candidates[0]["cause"] == cause


@pytest.mark.parametrize("cause,seed", [("coulomb_friction", 21), ("coulomb_friction", 22),
                                        ("resonance", 21), ("resonance", 22),
                                        ("force_ripple", 21)])
def test_plant_effect_is_named_and_fitted(tmp_path, cause, seed):
    _, truth, r = _run(tmp_path, cause, seed)
    assert r.cause == cause, r.evidence
    tp, fp = truth["parameters"], r.parameters
    if cause == "coulomb_friction":
        # 0.5 N effort noise over 5000 samples against a 5..40 N friction: < 1 % error
        assert _rel(fp["coulomb"], tp["coulomb"]) < 0.05
        assert abs(fp["asymmetry"]) < 0.05 * tp["coulomb"]
    elif cause == "force_ripple":
        # the generator's plant carries the same ripple term: the fit reaches the noise
        # floor (measured 0.02 % on the amplitude, 0.1 % on the period)
        assert _rel(fp["amplitude"], tp["amplitude"]) < 0.02
        assert _rel(fp["period"], tp["period"]) < 0.005
    else:
        assert _rel(fp["frequency_hz"], tp["frequency_hz"]) < 0.03
        assert _rel(fp["damping_ratio"], tp["damping_ratio"]) < 0.2
    # the effort error must at least halve
    assert r.gain["after"] < 0.5 * r.gain["before"]


@pytest.mark.parametrize("seed,design", [(31, "prr_example"), (32, "phantom_premium"),
                                         (33, "prr_example")])
def test_none_when_the_nominal_model_is_right(tmp_path, seed, design):
    _, _, r = _run(tmp_path, "none", seed, design)
    assert r.cause == "none", r.evidence
    assert r.gain["after"] == r.gain["before"]


@pytest.mark.parametrize("hidden,seed", [("glitches", 41), ("glitches", 42),
                                         ("quadratic_scale", 41), ("quadratic_scale", 42)])
def test_effect_outside_the_catalog_is_not_named(tmp_path, hidden, seed):
    _, _, r = _run(tmp_path, hidden, seed)
    assert r.cause == "unexplained", r.evidence


def _statistics_only(tmp_path, cause, seed, coarsen=1):
    """A generated log with the references dropped: only positions remain."""
    from toolbox.diagnose.generate import generate_log
    from toolbox.diagnose.log import write_canonical_csv

    d, t, cols, truth = generate_log(cause, seed, duration=DURATION)
    out = {}
    for k, v in cols.items():
        if k.endswith("_ref"):
            continue
        if coarsen > 1 and k == f"q{truth['joint']}":
            # a true resolution `coarsen` times the design's, logged in nominal counts
            res = d.resolutions[truth["joint"] - 1]
            v = np.floor(cols[f"{k}_ref"] / (coarsen * res)) * coarsen * res
        out[k] = v
    path = tmp_path / f"stats_{cause}_{seed}.csv"
    write_canonical_csv(path, t, out)
    return d, truth, diagnose(path, d)


@pytest.mark.parametrize("seed", [51, 52])
def test_statistics_only(tmp_path, seed):
    _, _, r = _statistics_only(tmp_path, "none", seed)
    assert r.mode == "statistics" and r.cause == "none", r.evidence
    d, truth, r = _statistics_only(tmp_path, "additive_noise", seed)
    assert r.cause == "additive_noise" and r.joint == truth["joint"], r.evidence
    # variance difference of 5000 second differences: a few % on the std
    assert _rel(r.parameters["noise_std"], truth["parameters"]["noise_std"]) < 0.15
    assert r.gain["after"] < r.gain["before"] - 0.02
    d, truth, r = _statistics_only(tmp_path, "none", seed, coarsen=3)
    if truth["joint"] is None:
        return
    assert r.cause == "resolution", r.evidence
    assert r.parameters["resolution"] == pytest.approx(3 * d.resolutions[truth["joint"] - 1])


@pytest.mark.parametrize("seed", [61])
def test_input_driven_coulomb_friction(tmp_path, seed):
    """Closed-loop log with the setpoint dropped: the logged effort drives the plant."""
    from toolbox.diagnose.generate import generate_log
    from toolbox.diagnose.log import write_canonical_csv

    d, t, cols, truth = generate_log("coulomb_friction", seed, duration=DURATION)
    path = tmp_path / "input.csv"
    write_canonical_csv(path, t, {k: v for k, v in cols.items() if not k.endswith("_cmd")})
    r = diagnose(path, d)
    assert r.mode == "input" and r.cause == "coulomb_friction", r.evidence
    # 0.5 N white effort noise integrated open loop: the friction level still to 2 %
    assert _rel(r.parameters["coulomb"], truth["parameters"]["coulomb"]) < 0.02
    assert r.gain["after"] < 0.1 * r.gain["before"]
