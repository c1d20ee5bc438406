"""Compound causes, sensor pairs, motor-coordinate encoders, irregular sampling, whole-factor
grids, several runs, and logs from the independent second generator.

Reference values are the generators' truth (simulated with the hidden parameters), never
the fitting code. A right diagnosis names exactly the hidden set of causes.
"""

import math

import numpy as np
import pytest

from toolbox.design import load_design
from toolbox.diagnose import generate_independent as second
from toolbox.diagnose.confusion import named_causes
from toolbox.diagnose.diagnosis import diagnose
from toolbox.diagnose.generate import generate_log
from toolbox.diagnose.log import write_canonical_csv

DURATION = 5.0


def _first(tmp_path, hidden, seed, design="prr_example"):
    path = tmp_path / f"{hidden}_{seed}.csv"
    d, t, cols, truth = generate_log(hidden, seed, design=design, duration=DURATION)
    write_canonical_csv(path, t, cols)
    return d, truth, diagnose(path, d)


def _fitted(r, cause, joint):
    return next(c for c in r.causes if c["cause"] == cause and c["joint"] == joint)


@pytest.mark.parametrize("hidden,seed,design", [
    ("backlash+cyclic_error", 12, "phantom_premium"),
    ("resolution+backlash", 11, "prr_example"),
    ("backlash+elasticity", 13, "prr_example"),
    ("delay+additive_noise", 14, "phantom_premium"),
])
def test_compound_causes_are_all_named_with_their_parameters(tmp_path, hidden, seed, design):
    d, truth, r = _first(tmp_path, hidden, seed, design)
    assert set(named_causes(r)) == truth["expected"], r.evidence
    for hid in truth["causes"]:
        fit = _fitted(r, hid["cause"], hid["joint"])["parameters"]
        delta = d.resolutions[hid["joint"] - 1]
        tp = hid["parameters"]
        if hid["cause"] == "backlash":
            # refitted jointly with the other effect: within 0.35 of a count
            assert abs(fit["width"] - tp["width"]) < 0.35 * delta
        elif hid["cause"] == "cyclic_error":
            assert abs(fit["amplitude"] - tp["amplitude"]) < 0.15 * delta
        elif hid["cause"] == "elasticity":
            # deflection of 2..10 counts against 0.29-count errors: a few % on 1/k
            assert abs(fit["stiffness"] / tp["stiffness"] - 1) < 0.1
        elif hid["cause"] == "resolution":
            assert abs(fit["resolution"] / tp["resolution"] - 1) < 1e-3
        elif hid["cause"] == "delay":
            assert abs(fit["delay_s"] - tp["delay_s"]) < 0.2 * d.dt
        elif hid["cause"] == "additive_noise":
            assert abs(fit["noise_std"] / tp["noise_std"] - 1) < 0.2
    # every step gains on the same metric, and the steps chain to the whole gain
    steps = [c for c in r.causes if c["cause"] != "unexplained"]
    assert all(c["gain"]["after"] < c["gain"]["before"] for c in steps)
    assert steps[0]["gain"]["before"] == pytest.approx(r.gain["before"])
    assert steps[-1]["gain"]["after"] == pytest.approx(r.gain["after"])


@pytest.mark.parametrize("hidden,seed,design", [
    ("joint_coupling", 11, "prr_example"),
    ("joint_coupling", 12, "phantom_premium"),
    ("resolution_factor", 11, "prr_example"),
    ("sampling_irregularity", 12, "phantom_premium"),
    ("delay_one_frequency", 11, "prr_example"),
    ("delay_between_sensors", 12, "phantom_premium"),
    ("elasticity", 11, "prr_example"),
])
def test_scenarios_name_the_hidden_cause(tmp_path, hidden, seed, design):
    d, truth, r = _first(tmp_path, hidden, seed, design)
    assert set(named_causes(r)) == truth["expected"], r.evidence
    hid = truth["causes"][0]
    fit = _fitted(r, hid["cause"], hid["joint"])["parameters"]
    tp = hid["parameters"]
    if hidden == "joint_coupling":
        # exact to rounding on the motor grid (see test_diagnose_effects: at most 7.1e-15
        # measured over 41 logs of both generators)
        assert np.allclose(fit["matrix"], tp["matrix"], rtol=0, atol=1e-9)
    elif hidden == "resolution_factor":
        assert fit["resolution"] == pytest.approx(tp["resolution"])
    elif hidden == "sampling_irregularity":
        # 1..5 % of 5000 samples, only those while moving are seen: within 1 % absolute
        assert abs(fit["repeat_fraction"] - tp["repeat_fraction"]) < 0.01
        assert abs(fit["drop_fraction"] - tp["drop_fraction"]) < 0.01
    elif hidden in ("delay_one_frequency", "delay_between_sensors"):
        assert abs(fit["delay_s"] - tp["delay_s"]) < 0.2 * d.dt
    elif hidden == "elasticity":
        assert abs(fit["stiffness"] / tp["stiffness"] - 1) < 0.1


@pytest.mark.parametrize("hidden,seed", [
    ("delay+additive_noise", 1), ("joint_coupling", 2), ("none", 5), ("backlash+elasticity", 4),
    # a large jitter is not first-order small: forward selection alone added a backlash for
    # what the jitter model leaves (the backward step and the null on the current model's
    # own replay take it out)
    ("sample_jitter", 2016),
    # ramps: a delay stood in for the elastic lag and then a resolution and a cyclic error
    # for what it left; the backward step drops them once backlash and elasticity are in
    ("backlash+elasticity", 2000),
    # repeats and drops below a count per sample (no exact stalls): read as additive noise
    # when the mixture was tried only on stalls
    ("sampling_irregularity", 3004),
])
def test_independent_generator(tmp_path, hidden, seed):
    path = tmp_path / f"second_{hidden}.csv"
    d, truth = second.write(path, hidden, seed)
    r = diagnose(path, d)
    assert set(named_causes(r)) - {"none"} == truth["expected"], r.evidence


def _runs(tmp_path, directions, seed=5):
    """Closed-loop runs of the EMPS plant with asymmetric Coulomb friction, one direction
    each, the setpoint dropped: input-driven logs."""
    from toolbox.diagnose.plant_effects import closed_loop_parameters
    from toolbox.diagnose.replay import simulate_closed_loop

    d = load_design("emps")
    rng = np.random.default_rng(seed)
    p = closed_loop_parameters(d)
    p.update(coulomb=20.0, asymmetry=-4.0)          # Fc+ = 16 N, Fc- = 24 N
    t = np.arange(2500) * d.dt
    paths = []
    for k, sign in enumerate(directions):
        # a slow stroke in one direction with a varying speed
        q_cmd = sign * (0.05 * t + 0.004 * np.sin(2 * math.pi * 0.7 * t))
        u, y, _ = simulate_closed_loop("prismatic", t, q_cmd, 0.0, p)
        path = tmp_path / f"run{k}.csv"
        write_canonical_csv(path, t, {"q1": y, "u1": u + rng.normal(0, 0.3, len(t))})
        paths.append(path)
    return d, paths


def test_two_runs_identify_asymmetric_friction_and_one_run_does_not(tmp_path):
    from toolbox.design import load_design as load
    from toolbox.diagnose.report import write_outputs

    d, paths = _runs(tmp_path, (1, -1))
    r = diagnose(paths, d)
    assert r.mode == "input" and r.cause == "coulomb_friction", r.evidence
    # 0.3 N effort noise over two 2.5 s strokes: Fc+ and Fc- within 0.5 N
    assert r.parameters["coulomb"] == pytest.approx(20.0, abs=0.5)
    assert r.parameters["asymmetry"] == pytest.approx(-4.0, abs=0.5)
    assert r.logs == [str(p) for p in paths]
    # the extended design replays with the fitted asymmetry
    out = write_outputs(r, tmp_path / "out", fmus=False)
    ext = load(out["extended_design"])
    assert ext.sections["dynamics"]["asymmetry"] == pytest.approx(r.parameters["asymmetry"])
    assert out["log"] == [str(p) for p in paths] and out["causes"][0]["cause"] == \
        "coulomb_friction"
    # one run turns one way only: the asymmetry is not identifiable -> null, with the reason
    one = diagnose(paths[0], d)
    assert one.cause == "coulomb_friction"
    assert one.parameters["asymmetry"] is None
    assert any("asymmetry is null" in e for e in one.evidence)
    assert one.parameters["coulomb"] == pytest.approx(16.0, abs=0.5)


def test_sample_jitter_from_positions_alone(tmp_path):
    d, t, cols, truth = generate_log("sample_jitter", 51, design="phantom_premium",
                                     duration=DURATION)
    path = tmp_path / "positions.csv"
    write_canonical_csv(path, t, {k: v for k, v in cols.items() if not k.endswith("_ref")})
    r = diagnose(path, d)
    assert r.mode == "statistics" and r.cause == "sample_jitter", r.evidence
    assert r.joint == truth["joint"]
    # variance of 5000 second differences: a few % on the std
    assert abs(r.parameters["jitter_std_s"] / truth["parameters"]["jitter_std_s"] - 1) < 0.1


def test_a_fit_at_a_search_bound_is_not_named(tmp_path):
    """A delay longer than the widened search (400 samples) is at the bound: rejected."""
    d, t, cols, truth = generate_log("none", 31, design="prr_example", duration=DURATION)
    k = 450
    shifted = dict(cols)
    shifted["q2"] = np.concatenate([np.full(k, cols["q2"][0]), cols["q2"][:-k]])
    path = tmp_path / "late.csv"
    write_canonical_csv(path, t, shifted)
    r = diagnose(path, d)
    assert "delay" not in named_causes(r)
    assert any("search bound" in e for e in r.evidence), r.evidence


def _rest_move_rest(tmp_path, seed, jitter_counts=0.0):
    """A drive that rests, rises to speed with two time constants (a first-order rise and a
    slow creep), is stopped hard and rests again, read by an ideal quantizer at 200 Hz with
    positions only (the statistics replay); optionally read at mistimed instants, the
    reading off by ``jitter_counts`` counts rms at full speed."""
    import dataclasses

    d = load_design("micromouse_wheel")
    d = dataclasses.replace(d, sections={k: v for k, v in d.sections.items() if k != "log"})
    delta, dt = d.joints[0].resolution, 1 / d.rate_hz
    rng = np.random.default_rng(seed)
    t = np.arange(800) * dt
    t0, t1 = rng.uniform(0.8, 1.5), rng.uniform(2.8, 3.5)
    speed = -rng.uniform(8, 12) * delta / dt
    tau1, tau2 = rng.uniform(0.05, 0.12), rng.uniform(0.15, 0.3)
    s = np.clip(t - t0, 0, t1 - t0)
    q = speed * (0.8 * (s - tau1 * (1 - np.exp(-s / tau1)))
                 + 0.2 * (s - tau2 * (1 - np.exp(-s / tau2))))
    q = q + jitter_counts * delta * rng.standard_normal(len(t)) * np.gradient(q, t) / speed
    path = tmp_path / f"drive_{seed}_{jitter_counts}.csv"
    write_canonical_csv(path, t, {"q1": np.floor((q - rng.uniform(0, delta)) / delta) * delta})
    return diagnose(path, d)


@pytest.mark.parametrize("seed", [3, 4])
def test_quantization_growing_with_speed_is_not_jitter(tmp_path, seed):
    """An ideal quantizer's second differences are zero at rest and up to a count squared at
    speed: against a global nominal variance that growth read as sample jitter (the old
    statistics replay named it on every such log). A real jitter of a count at speed is
    still named."""
    r = _rest_move_rest(tmp_path, seed)
    assert r.mode == "statistics" and r.cause == "none", r.evidence
    r = _rest_move_rest(tmp_path, seed, jitter_counts=1.0)
    assert r.cause == "sample_jitter", r.evidence


def test_a_scale_error_of_less_than_a_count_over_the_stroke_is_not_named():
    """A compound model leaves errors of a fraction of a count (first-order superposition of
    a cyclic error behind a backlash); a slope of 1.0001 absorbed them and was named
    ``resolution``. A grid scale error shows as counts gained or lost over the stroke: one
    that adds up to less than a count is rejected, one of a few percent is not."""
    from toolbox.diagnose import effects as fx

    rng = np.random.default_rng(7)
    delta, n = 1e-4, 3000
    t = np.arange(n) * 1e-3
    q_ref = 400 * delta * np.sin(2 * math.pi * 0.3 * t + rng.uniform(0, 2 * math.pi))
    for scale, rejected in ((1.0001, True), (1.03, False)):
        q = delta * np.floor(q_ref * scale / delta + rng.uniform())
        d = fx.JointData(0, "revolute", delta, t, q, q_ref, np.gradient(q_ref, t),
                         np.zeros(n))
        fit = fx.effect("resolution").fit(d)
        assert bool(fit.reject) == rejected, fit.reject
        assert fit.parameters["resolution"] == pytest.approx(delta / scale, rel=2e-3)


def _sensor_pair(effort):
    """One joint with a motor-side reference (0.3 rad sine, 1 kHz, 3 s) and a load encoder
    (1e-4 rad) behind a transmission of stiffness 1000 N.m/rad under the given effort."""
    from toolbox.diagnose import effects as fx

    t = np.arange(3000) * 1e-3
    q_motor = 0.3 * np.sin(2 * np.pi * 0.5 * t)
    v = np.gradient(q_motor, t)
    a = np.gradient(v, t)
    u = effort(q_motor, v, a)
    delta = 1e-4
    q = delta * np.floor((q_motor - u / 1000.0) / delta)
    return fx.JointData(0, "revolute", delta, t, q, q_motor, v, a, u,
                        ref_var=(delta / 50) ** 2 / 12)


@pytest.mark.parametrize("load,confounded", [
    # a gravity-like effort, linear in the position: the torsion is a scale of the position
    # (10 counts over the stroke), so a ratio error and the elasticity explain the same
    ("position", {"resolution", "elasticity"}),
    # an inertial and viscous effort: the torsion does not follow the position, and the
    # scale the fit finds is the torsion's share along the position (the elasticity explains it)
    ("motion", {"resolution"}),
])
def test_scale_and_torsion_are_tested_against_each_other(load, confounded):
    from toolbox.diagnose import diagnosis as dg
    from toolbox.diagnose import select

    effort = {"position": lambda q, v, a: 2.0 + (1000.0 / 600) * q,    # 1e-3 rad of torsion
              "motion": lambda q, v, a: 0.5 * a + 2.0 * v}[load]
    d = _sensor_pair(effort)
    others = {(c, 1) for c in dg.fx.MEAN_EFFECTS if c not in dg.CONFOUNDED}
    cands = {c.cause: c for c in dg._joint_candidates([select.JointModel(d)], others)}
    assert "elasticity" in cands
    marked = {c for c in ("resolution", "elasticity") if c in cands and cands[c].confounded}
    assert marked == confounded, {c: (cands[c].dn, cands[c].confounded) for c in cands}


@pytest.mark.parametrize("turns,named", [(0.02, False), (20.0, True)])
def test_a_ratio_error_needs_the_motor_to_turn(turns, named):
    """A 1 % ratio error between the sensors of a 100:1 pair, over a stroke in which the
    motor turns 0.02 or 20 times: over a small part of a motor turn the transmission's error
    periodic in it is the same straight line, so the scale is not told from it."""
    from toolbox.diagnose import effects as fx

    gear, delta = 100.0, 1e-5
    turn = 2 * np.pi / gear
    t = np.arange(4000) * 1e-3
    q_motor = 0.5 * turns * turn * (1 - np.cos(2 * np.pi * t / 4.0))     # one stroke, back
    v = np.gradient(q_motor, t)
    q = delta * np.floor(1.01 * q_motor / delta)
    d = fx.JointData(0, "revolute", delta, t, q, q_motor, v, np.gradient(v, t),
                     ref_var=(delta / 100) ** 2 / 12, motor_turn=turn)
    f = fx.Resolution().fit(d)
    assert f.parameters["resolution"] == pytest.approx(delta / 1.01, rel=1e-3)
    assert (not f.reject) == named, f.reject
