"""The compiled per-sample loop of the replays gives CasADi's mapaccum bits, is cached with
the build cache's integrity rule, and falls back to CasADi without a compiler."""

import numpy as np
import pytest

from toolbox.diagnose import replay
from toolbox.fmi import compiled

RNG = np.random.default_rng(20261217)


def _parameters(**extra):
    p = dict(inertia=2e-3, damping=1e-3, coulomb=0.02, v_eps=1e-3, load_inertia=1e-3,
             stiffness=50.0, damping_ratio=0.05, load_damping=1e-4, asymmetry=0.1,
             gravity_torque=0.01, equilibrium=0.0, resolution=2 * np.pi / 4000, kp=2.0,
             kv=0.05, gain=1.0, ripple_amplitude=0.002, ripple_period=0.3,
             ripple_phase=0.4)
    p.update(extra)
    return np.array([p[k] for k in replay.CLOSED_LOOP_PARAMETERS])


N = 3001                           # three chunks of the virtual machine and one sample
T = np.arange(N) * 1e-3
PARAMS = dict(zip(replay.CLOSED_LOOP_PARAMETERS, _parameters()))
U = 0.05 * np.sin(2 * np.pi * 1.3 * T) + 0.01 * RNG.standard_normal(N)


def _replays():
    """The replays with the loop of each kind of step, each as a function of nothing."""
    q_cmd = 0.4 * np.sin(2 * np.pi * 0.7 * T) + 0.1 * np.sin(2 * np.pi * 3.1 * T)
    q = np.cumsum(RNG.standard_normal(N)) * 1e-3
    enc = replay.encoder_parameters("revolute", 2 * np.pi / 1000, cyclic_amplitude=1e-3,
                                    backlash=2e-3, jitter_std=1e-4, noise_std=1e-4,
                                    missed_rate=30.0)
    return {
        "closed_loop": lambda: replay.simulate_closed_loop("revolute", T, q_cmd, 0.05,
                                                           PARAMS),
        "input_driven": lambda: replay.simulate_input_driven("prismatic", T, U, [0.0, 0.1],
                                                             PARAMS, substeps=3),
        "sensitivity": lambda: replay.input_driven_sensitivity(
            "revolute", T, U, [0.1, 0.0], PARAMS, ("inertia", "coulomb", "ripple_phase")),
        "encoder": lambda: replay.simulate_encoder("revolute", T, q, np.gradient(q, T), enc,
                                                   seed=4),
    }


@pytest.mark.parametrize("name", ["closed_loop", "input_driven", "sensitivity", "encoder"])
def test_compiled_loop_gives_the_virtual_machine_bits(name, monkeypatch):
    run = _replays()[name]
    used = []
    monkeypatch.setattr(replay, "accumulator",
                        lambda step: used.append(compiled.accumulator(step)) or used[-1])
    fast = run()
    assert used and all(a is not None for a in used)               # the compiled loop ran
    monkeypatch.setattr(replay, "accumulator", lambda step: None)   # CasADi's mapaccum
    slow = run()
    for a, b in zip(fast, slow):
        assert a.shape == b.shape and np.array_equal(a, b)
    assert np.isfinite(fast[1]).all() and np.ptp(fast[1]) > 0     # the replay moved


def test_a_damaged_cached_loop_is_rebuilt_not_loaded(tmp_path):
    step = replay._open_loop_step("revolute", 2)
    first = compiled.Accumulator(step, folder=tmp_path)
    (lib,) = tmp_path.glob("acc_*.so")
    assert first.build_seconds > 0
    again = compiled.Accumulator(step, folder=tmp_path)
    assert again.build_seconds == 0.0             # found in the cache
    # a truncated binary in its place (a new file: the loaded one stays mapped)
    damaged = tmp_path / "damaged"
    damaged.write_bytes(lib.read_bytes()[:1000])
    damaged.replace(lib)
    rebuilt = compiled.Accumulator(step, folder=tmp_path)
    assert rebuilt.build_seconds > 0
    u = np.zeros((1, 10))
    p = _parameters()
    assert np.array_equal(rebuilt(np.zeros(4), u, p, 1e-3)[0], first(np.zeros(4), u, p, 1e-3)[0])


def test_without_a_compiler_the_replay_falls_back(monkeypatch):
    t = np.arange(300) * 1e-3
    params = dict(zip(replay.CLOSED_LOOP_PARAMETERS, _parameters()))

    def run():
        return replay.simulate_input_driven("revolute", t, 0.01 * np.ones(300), [0.0, 0.0],
                                            params, substeps=4)

    step = replay._open_loop_step("revolute", 4)
    compiled.accumulator.cache_clear()
    try:
        with monkeypatch.context() as m:
            m.setenv("CC", "tics-no-such-compiler")
            assert compiled.accumulator(step) is None
            slow = run()                               # CasADi's mapaccum
        compiled.accumulator.cache_clear()
        assert compiled.accumulator(step) is not None
        fast = run()
    finally:
        compiled.accumulator.cache_clear()
    for a, b in zip(slow, fast):
        assert np.array_equal(a, b) and np.ptp(a) > 0


def test_wrong_sizes_are_refused():
    acc = compiled.accumulator(replay._open_loop_step("revolute", 2))
    with pytest.raises(ValueError, match="expected a state of 4"):
        acc(np.zeros(3), np.zeros((1, 5)), _parameters(), 1e-3)
