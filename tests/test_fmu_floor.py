"""The FMU floor harness replays the loop's work exactly; an encoder with its noise off
draws nothing, one with any noise on draws the stream the Python port draws."""

import numpy as np

import fmu_helpers as H
from toolbox.bench import fmu_floor
from toolbox.cosim.blocks import FmuBlock, SourceBlock
from toolbox.cosim.diagram import Diagram
from toolbox.fmi.build import generate_sources
from toolbox.fmi.reference import Simulator

DT = 1e-3


def test_floor_replays_the_loop_bit_for_bit():
    d = Diagram(DT, name="chain")

    def src(t):
        q = 0.3 * np.sin(2 * np.pi * 1.7 * t)
        return np.column_stack([q, np.gradient(q), 1e-3 * np.cos(2 * np.pi * 3.1 * t)])

    d.add(SourceBlock.from_function("src", [("q", "rad"), ("v", "rad/s"), ("tau", "N.m")],
                                    src))
    d.add(FmuBlock.from_file("enc", H.fmu_path("encoder"), {"lines": 1000}))
    d.add(FmuBlock.from_file("plant", H.fmu_path("joint_plant"), {"gravity_torque": 0.02}))
    d.connect("src.q", "enc.position")
    d.connect("src.v", "enc.velocity")
    d.connect("src.tau", "plant.u")
    d.trace("enc.counts", "enc.position_measured", "plant.q", "plant.qd")
    traces = list(d.traces)
    r = fmu_floor.floor(d, 0.5, repeats=2)
    # every output the loop reads, replayed alone, is the loop's to the bit: same work
    assert r["identical"] and r["steps"] == 500
    assert set(r["us_per_step_by_block"]) == {"enc", "plant"}
    assert all(v > 0 for v in r["us_per_step_by_block"].values())
    assert d.traces == traces                        # the diagram is left as it was


def test_noise_is_drawn_only_when_some_scale_is_on():
    model_c = generate_sources("encoder")["sources/model.c"]
    assert "static int noise_active" in model_c and model_c.count("inst->p[") >= 3
    n = 400
    t = np.arange(n) * DT
    u = np.column_stack([0.8 * t + 0.01, np.full(n, 0.8)])
    # each effect alone: the FMU draws all three samples per step, as the Python port does
    for params in ({"missed_rate": 50.0, "seed": 3}, {"noise_std": 4e-4, "seed": 5},
                   {"jitter_std": 3e-4, "seed": 9}):
        y = H.run_slave("encoder", u, DT, params)
        ref = Simulator("encoder", params, inputs=u[0]).run(u, DT)
        np.testing.assert_array_equal(y, ref)
    # all off: the ideal quantizer (no draw changes anything)
    y = H.run_slave("encoder", u, DT, {"seed": 3})
    K = 2500 * 4 / (2 * np.pi)
    np.testing.assert_array_equal(y[:, 0], np.floor(K * u[:, 0]))


def test_prepared_floor_times_each_fmu_and_detects_a_different_replay(tmp_path):
    d = Diagram(DT, name="plant")
    d.add(SourceBlock.from_function("src", [("tau", "N.m")],
                                    lambda t: 1e-3 * np.sin(2 * np.pi * 2.3 * t)[:, None]))
    d.add(FmuBlock.from_file("plant", H.fmu_path("joint_plant"), {"gravity_torque": 0.02}))
    d.connect("src.tau", "plant.u")
    d.trace("plant.q")
    replay = fmu_floor.Floor(d, 0.2, str(tmp_path))
    walls = [replay.time() for _ in range(2)]
    assert replay.steps == 200 and replay.identical
    assert all(set(w) == {"plant"} and w["plant"] > 0 for w in walls)
    # the same replay against a loop trace that is one ulp off somewhere: not the loop's work
    q = replay._loop["plant.q"]
    q[100] = np.nextafter(q[100], np.inf)
    replay.time()
    assert not replay.identical
