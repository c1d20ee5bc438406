"""The compiled kernel against the fmpy reference master, and the ordering rule against an
independent computation (numpy quantizer, scipy state-space simulation)."""

import math
import shutil

import numpy as np
import pytest
import scipy.signal

from cosim_helpers import design, fmu_dir
from toolbox.analysis.filters import lowpass_derivative
from toolbox.cosim import kernel, master_fmpy
from toolbox.cosim.blocks import FmuBlock, SourceBlock, StateSpaceBlock
from toolbox.cosim.diagram import Diagram
from toolbox.cosim.results import max_relative_difference
from toolbox.systems.teleop import encoder_bank_parameters, teleop_diagram
from toolbox.errors import UserError
from toolbox.models.filter_block import filter_parameters

DT = 1e-3
DELTA = 1e-3
OFFSETS = (0.3e-3, 0.0, 0.71e-3)


def _chain():
    """source -> 3-channel encoder FMU -> (in-process filter, filter FMU)."""
    sys = lowpass_derivative(1, 2, 40.0, DT)
    d = Diagram(DT, name="chain")

    def src(t):
        q = np.column_stack([0.3 * np.sin(2 * np.pi * 1.7 * t + k) for k in range(3)])
        return np.hstack([q, np.gradient(q, axis=0)])

    d.add(SourceBlock.from_function("src", [(f"q{i}", "rad") for i in (1, 2, 3)]
                                    + [(f"v{i}", "rad/s") for i in (1, 2, 3)], src))
    d.add(FmuBlock.from_file("enc", fmu_dir() / "encoder_bank3.fmu",
                             encoder_bank_parameters([DELTA] * 3, OFFSETS)))
    d.add(StateSpaceBlock.from_system("ss", sys, 3, ("rad", "rad/s")))
    d.add(FmuBlock.from_file("ffmu", fmu_dir() / "derivative_filter.fmu", filter_parameters(sys)))
    for i in (1, 2, 3):
        d.connect(f"src.q{i}", f"enc.position_{i}")
        d.connect(f"src.v{i}", f"enc.velocity_{i}")
        d.connect(f"enc.position_measured_{i}", f"ss.u{i}")
        d.connect(f"enc.position_measured_{i}", f"ffmu.u{i}")
        d.trace(f"src.q{i}", f"enc.counts_{i}", f"enc.position_measured_{i}", f"ss.y{i}",
                f"ffmu.y{i}", f"ss.u{i}")
    return d, sys


@pytest.fixture(scope="module")
def chain_runs():
    d, sys = _chain()
    return d, sys, kernel.simulate(d, 1.0), master_fmpy.simulate(d, 1.0)


def test_kernel_equals_fmpy_master_on_chain(chain_runs):
    _, _, k, f = chain_runs
    # same FMU binaries and the same operations in the same order: the traces agree to the
    # last bit; 1e-12 leaves room for a libm that rounds differently in another process
    diff, where = max_relative_difference(k, f)
    assert diff <= 1e-12, where
    assert k.info["master"] == "kernel" and f.info["master"] == "fmpy"


def test_encoder_reading_is_one_step_late_and_exact(chain_runs):
    d, _, k, _ = chain_runs
    enc = d.blocks["enc"]
    for i in (1, 2, 3):
        q = k[f"src.q{i}"]
        K = enc.parameter_value(f"lines_{i}") * enc.parameter_value(f"decoding_{i}") * \
            enc.parameter_value(f"gear_ratio_{i}") / (2 * math.pi)
        off = OFFSETS[i - 1]
        counts = np.floor(K * (q - off) + 0.5)              # independent numpy quantizer
        # the reading at t_(k+1) quantizes the reference of t_k (Jacobi rule)
        assert np.array_equal(k[f"enc.counts_{i}"][1:], counts[:-1])
        assert k[f"enc.counts_{i}"][0] == counts[0]
        np.testing.assert_allclose(k[f"enc.position_measured_{i}"][1:], counts[:-1] / K + off,
                                   rtol=0, atol=1e-15)
        assert np.max(np.abs(k[f"enc.position_measured_{i}"][1:] - q[:-1])) <= 0.5 / K + 1e-15


def test_filters_are_their_transfer_function_one_step_late(chain_runs):
    _, sys, k, _ = chain_runs
    for i in (1, 2, 3):
        w = k[f"ss.u{i}"]                  # the input held over each step
        x0 = np.linalg.solve(np.eye(sys.nstates) - sys.A, sys.B[:, 0]) * w[0]
        _, y, _ = scipy.signal.dlsim((sys.A, sys.B, sys.C, sys.D, DT), w, x0=x0)
        ref = y[:, 0]
        scale = np.max(np.abs(ref))
        # output held: at t_(k+1) the filter's response to the inputs up to t_k
        for name in (f"ss.y{i}", f"ffmu.y{i}"):
            out = k[name]
            assert np.max(np.abs(out[1:] - ref[:-1])) <= 1e-12 * scale, name
            assert out[0] == pytest.approx(ref[0], abs=1e-12 * scale)


@pytest.fixture(scope="module")
def teleop_runs():
    dz = design("teleop_phantom")
    d = teleop_diagram(dz, fmu_dir=fmu_dir())
    d_in = teleop_diagram(dz, fmu_dir=fmu_dir(), filters_in_process=True)
    return kernel.simulate(d, 0.6), master_fmpy.simulate(d, 0.6), kernel.simulate(d_in, 0.6)


def test_kernel_equals_fmpy_master_on_teleop_loop(teleop_runs):
    k, f, _ = teleop_runs
    assert len(k.names) > 40
    diff, where = max_relative_difference(k, f)
    assert diff <= 1e-12, where


def test_in_process_filters_match_filter_fmus(teleop_runs):
    k, _, k_in = teleop_runs
    # the generated C sums the state update in another order than the in-process block:
    # round-off (1e-14 measured); a flipped count would show as ~1e-3 of a trace's peak
    diff, where = max_relative_difference(k_in, k)
    assert diff <= 1e-9, where


def test_fmu_error_is_a_user_error_with_the_fmu_message():
    d = Diagram(DT)
    d.add(FmuBlock.from_file("enc", fmu_dir() / "encoder_bank3.fmu", {"gear_ratio_2": -1.0}))
    d.trace("enc.position_measured_1")
    with pytest.raises(UserError, match="gear_ratio_2"):
        kernel.simulate(d, 0.01)


# ----------------------------------------------------------------------------- property
from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=15, deadline=None)
@given(poles=st.lists(st.floats(-0.95, 0.95), min_size=1, max_size=4),
       zeros=st.lists(st.floats(-2, 2), max_size=3), seed=st.integers(0, 2**31))
def test_in_process_filter_is_its_transfer_function_delayed(poles, zeros, seed):
    import control

    zeros = zeros[:len(poles)]
    sys = control.ss(control.tf(np.poly(zeros) if zeros else [1.0], np.poly(poles), DT))
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(201)
    d = Diagram(DT)
    d.add(SourceBlock.from_function("s", [("u", "1")], lambda t: u[:len(t), None]))
    d.add(StateSpaceBlock.from_system("f", sys, 1, steady_start=False))
    d.connect("s.u", "f.u1")
    d.trace("f.y1")
    k = kernel.simulate(d, 0.2)
    _, y, _ = scipy.signal.dlsim((sys.A, sys.B, sys.C, sys.D, DT), u)
    scale = max(1.0, float(np.max(np.abs(y))))
    assert k["f.y1"][0] == 0.0
    assert np.max(np.abs(k["f.y1"][1:] - y[:-1, 0])) <= 1e-12 * scale


def test_in_process_controller_matches_its_fmu_in_both_masters(teleop_runs):
    from toolbox.cosim.blocks import SpecBlock
    from toolbox.models.teleop_plants import teleop_slave

    k, _, _ = teleop_runs
    d = teleop_diagram(design("teleop_phantom"), fmu_dir=fmu_dir(), coupling_in_process=True)
    assert d.blocks["coupling"].kind == "spec"
    f = master_fmpy.simulate(d, 0.6)
    k_spec = kernel.simulate(d, 0.6)
    # CasADi's virtual machine and the generated C (-ffp-contract=off) do the same
    # operations; 1e-12 allows a different libm rounding of sin/cos
    for run in (f, k_spec):
        diff, where = max_relative_difference(run, k)
        assert diff <= 1e-12, where
    # the coupling really acts: its torques drive both arms
    assert np.max(np.abs(k_spec["coupling.F_z"])) > 1e-3
    with pytest.raises(UserError, match="expected a discrete-time model"):
        SpecBlock.from_spec("x", teleop_slave())


def _spec_filter_chain():
    """source -> encoder FMU -> derivative filter as FMU and as in-process ModelSpec (states,
    an x0 steady start and a 2-step state update in C)."""
    from toolbox.cosim.blocks import SpecBlock
    from toolbox.models.filter_block import derivative_filter

    d, sys = _chain()
    d.add(SpecBlock.from_spec("fspec", derivative_filter(), filter_parameters(sys)))
    for i in (1, 2, 3):
        d.connect(f"enc.position_measured_{i}", f"fspec.u{i}")
        d.trace(f"fspec.y{i}")
    return d


def test_kernel_runs_stateful_spec_blocks_like_the_fmpy_master():
    d = _spec_filter_chain()
    k, f = kernel.simulate(d, 0.3), master_fmpy.simulate(d, 0.3)
    # same operations in CasADi's virtual machine (fmpy master) and the generated C
    # (-ffp-contract=off): identical to the last bit; 1e-12 leaves room for another libm
    diff, where = max_relative_difference(k, f)
    assert diff <= 1e-12, where
    for i in (1, 2, 3):
        # and the spec block is the filter FMU: same equations, same Mealy semantics
        assert np.max(np.abs(k[f"fspec.y{i}"] - k[f"ffmu.y{i}"])) <= \
            1e-12 * np.max(np.abs(k[f"ffmu.y{i}"]))
        assert np.max(np.abs(k[f"fspec.y{i}"])) > 0.1


def test_kernel_rejects_an_unsupported_block_by_name():
    from toolbox.cosim.diagram import Block

    class Custom(Block):
        kind = "custom"

    d = Diagram(DT)
    d.add(SourceBlock.from_function("s", [("u", "1")], lambda t: t[:, None]))
    d.add(Custom(name="mystery", inputs={}, outputs={}))
    d.trace("s.u")
    with pytest.raises(UserError, match=r"mystery \(custom\).*FMU, state-space, model-spec"):
        kernel.simulate(d, 0.01)


# ----------------------------------------------------------------------------- generated code
def test_teleop_master_equals_its_lagrangian_equations():
    """The plants' evaluation form (monomials, L D L^T) against the equations written out
    in numpy from the Lagrangian terms of phantom_dynamics and the forward kinematics."""
    import casadi as ca

    from toolbox.models.plants import phantom_dynamics
    from toolbox.models.teleop_plants import _fk, teleop_master

    spec = teleop_master()
    names = [v.name for v in spec.parameters]
    p = np.array([v.start for v in spec.parameters])
    rng = np.random.default_rng(3)
    for k, v in {"m_h": 0.3, "k_h": 150.0, "b_h": 4.0}.items():
        p[names.index(k)] = v
    for a in "xyz":
        p[names.index(f"path_amplitude_{a}")] = rng.uniform(0.01, 0.05)
        p[names.index(f"path_phase_{a}")] = rng.uniform(0, 6)
    P = dict(zip(names, p))
    n_arm = phantom_dynamics().size1_in(2)
    q_s, qd_s = ca.SX.sym("q", 3), ca.SX.sym("qd", 3)
    pos_s = _fk(q_s, P["l1"], P["l2"])
    J_s = ca.jacobian(pos_s, q_s)
    kin = ca.Function("kin", [q_s, qd_s], [pos_s, J_s, ca.jtimes(J_s @ qd_s, q_s, qd_s)])
    worst = 0.0
    for _ in range(20):
        q, qd, t = rng.uniform(-1.2, 1.2, 3), rng.uniform(-3, 3, 3), rng.uniform(0, 15)
        tau = rng.uniform(-0.2, 0.2, 3)
        M, c, G, _, _ = (np.array(v) for v in phantom_dynamics()(q, qd, p[:n_arm]))
        pos, J, jdq = (np.array(v) for v in kin(q, qd))
        w = np.array([2 * np.pi * P[f"path_frequency_{a}"] for a in "xyz"])
        arg = w * t + np.array([P[f"path_phase_{a}"] for a in "xyz"])
        amp = np.array([P[f"path_amplitude_{a}"] for a in "xyz"])
        pd = np.array([P[f"path_center_{a}"] for a in "xyz"]) + amp * np.sin(arg)
        F = P["k_h"] * (pd - pos[:, 0]) + P["b_h"] * (amp * w * np.cos(arg) - J @ qd)
        rhs = tau - np.array([P["b1"], P["b2"], P["b3"]]) * qd - c[:, 0] - G[:, 0] + \
            J.T @ (F - P["m_h"] * jdq[:, 0])
        qdd = np.linalg.solve(M + P["m_h"] * J.T @ J, rhs)
        out = np.array(spec.f(np.r_[q, qd, t], tau, p)).ravel()
        assert np.array_equal(out[:3], qd) and out[6] == 1.0
        worst = max(worst, np.max(np.abs(out[3:6] - qdd)) / np.max(np.abs(qdd)))
    # regrouped sums and another factorization: round-off of a well-conditioned 3x3 solve
    # (1e-15 measured); a wrong monomial or coefficient would be of order 1
    assert worst <= 1e-11


def test_parameter_terms_are_recomputed_after_a_parameter_change():
    """The generated code keeps parameter-only terms between calls: a reset with another
    link length must give what a fresh instance gives."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    from cosim_helpers import fmu_dir as built

    path = built() / "teleop_slave.fmu"
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = fmpy.extract(str(path))
    out = [vr[f"q{i}"] for i in (1, 2, 3)]

    def run(fmu, l1):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["l1"], vr["q2_start"]], [l1, 0.4])
        fmu.exitInitializationMode()
        for k in range(50):
            fmu.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        return np.array(fmu.getReal(out))

    def fresh(l1):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
        fmu.instantiate()
        try:
            return fmu, run(fmu, l1)
        except Exception:
            fmu.freeInstance()
            raise

    fmu, first = fresh(0.21)
    fmu.reset()
    reused = run(fmu, 0.25)
    fmu.terminate()
    fmu.freeInstance()
    other, expected = fresh(0.25)
    other.terminate()
    other.freeInstance()
    shutil.rmtree(unzip, ignore_errors=True)
    assert np.array_equal(reused, expected)
    assert np.max(np.abs(expected - first)) > 1e-4      # gravity moves the arms differently


@settings(max_examples=25, deadline=None)
@given(x=st.lists(st.floats(-3, 3), min_size=7, max_size=7),
       u=st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_split_equations_compute_the_same_bits(x, u):
    """pre -> angles -> libm sin/cos -> core is the CasADi function, to the bit."""
    import math

    from toolbox.fmi.ccode import compiled_functions
    from toolbox.fmi.interface import load_interface

    iface = load_interface("teleop_master")
    p = np.array([v.start for v in iface.spec.parameters])
    for which in ("f", "h"):
        fn, split = compiled_functions(iface)[which]
        P = np.array(split.pre(p)).ravel()
        a = np.array(split.targ(x, u, p, P)).ravel()
        T = [v for angle in a for v in (math.sin(angle), math.cos(angle))]
        assert np.array_equal(np.array(split.core(x, u, p, P, T)), np.array(fn(x, u, p)))


def _trig_near(a0, s0, c0, a):
    """``trig_near`` of the generated model.c, in Python's IEEE doubles."""
    import math

    d = a - a0
    if np.float64(a).tobytes() == np.float64(a0).tobytes():
        return s0, c0
    if abs(d) <= 2.0 ** -6:
        z = d * d
        sd = d + d * (z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0))))
        cm1 = z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0))))
        return s0 + (c0 * sd + s0 * cm1), c0 + (c0 * cm1 - s0 * sd)
    return math.sin(a), math.cos(a)


@settings(max_examples=25, deadline=None)
@given(x=st.lists(st.floats(-3, 3), min_size=7, max_size=7),
       u=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       dt=st.sampled_from([2.5e-4, 1e-3]))
def test_rk4_substep_function_is_the_runtime_rk4_to_the_bit(x, u, dt):
    """The generated substep (four stages in one function) computes what the runtime's RK4
    computes with four calls of the split f and trig_near, bit for bit; far from the
    anchors it says so (ok = 0) and the runtime integrates with f."""
    import math

    from toolbox.fmi.ccode import compiled_functions, substep_function
    from toolbox.fmi.interface import load_interface

    iface = load_interface("teleop_master")
    p = np.array([v.start for v in iface.spec.parameters])
    fn, split = compiled_functions(iface)["f"]
    P = np.array(split.pre(p)).ravel()
    x = np.array(x)
    a0 = np.array(split.targ(x, u, p, P)).ravel()
    anchors = [(a, math.sin(a), math.cos(a)) for a in a0]

    def f(xs):
        a = np.array(split.targ(xs, u, p, P)).ravel()
        T = [v for (b, s, c), ak in zip(anchors, a) for v in _trig_near(b, s, c, ak)]
        return np.array(split.core(xs, u, p, P, T)).ravel()

    # core.c's rk4, operation for operation
    k1 = f(x)
    k2 = f(np.array([x[i] + 0.5 * dt * k1[i] for i in range(7)]))
    k3 = f(np.array([x[i] + 0.5 * dt * k2[i] for i in range(7)]))
    k4 = f(np.array([x[i] + dt * k3[i] for i in range(7)]))
    x_next = [x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(7)]
    A = [v for anchor in anchors for v in anchor]
    substep = substep_function(iface)
    # the stage angles move by dt/2 qd, dt qd from the anchors: within 2^-6 here
    k, got, ok = substep(x, u, p, P, A, dt)
    assert float(ok) == 1.0
    assert np.array_equal(np.array(k).ravel(), np.concatenate([k1, k2, k3]))
    assert np.array_equal(np.array(got).ravel(), np.array(x_next))
    # 100 rad/s over a millisecond is farther: the runtime takes f for that substep
    fast = np.concatenate([x[:3], [100.0, 0.0, 0.0], x[6:]])
    A = [v for a in np.array(split.targ(fast, u, p, P)).ravel()
         for v in (a, math.sin(a), math.cos(a))]
    assert float(substep(fast, u, p, P, A, 1e-3)[2]) == 0.0
