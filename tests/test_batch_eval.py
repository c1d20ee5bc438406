"""The batch evaluation of CasADi functions (compiled C, exact or with vector sines and
cosines, and the numpy fallback) against CasADi's own evaluation; the compiled library's
cache; the generic sigma grid against the Jacobian route, for built-in and ``expressions``
kinematics, and against the Phantom's Jacobian by central differences."""

import casadi as ca
import numpy as np
import pytest
from reference import phantom_fk

from toolbox.analysis import joint_space, operational_space
from toolbox.analysis.batch import BLOCK, BatchFunction, compiled_library, split_trig
from toolbox.bench.predict import numpy_peer_sigmas
from toolbox.design import load_design
from toolbox.errors import UserError
from toolbox.models.kinematics import Kinematics

#: how each evaluation may differ from CasADi's: not at all (the same C code and library),
#: by the rounding of numpy's elementary functions, or by glibc's vector sine and cosine
#: (within 4 units in the last place of its scalar ones: an absolute error of a few 1e-16
#: on these O(1) values, relative where the terms cancel)
BACKENDS = {"exact C": ({"backend": "c", "exact": True}, 0.0, 0.0),
            "numpy": ({"backend": "numpy", "chunk": 8}, 1e-14, 1e-15),
            "vector C": ({"backend": "c"}, 1e-14, 1e-14)}


def _casadi(fn, *args):
    """CasADi's virtual machine, one point at a time (the reference)."""
    n = args[0].shape[0]
    return [np.array([np.asarray(fn(*[a[k] for a in args])[i]).ravel() for k in range(n)])
            for i in range(fn.n_out())]


def _operations():
    x, y = ca.SX.sym("x"), ca.SX.sym("y", 2)
    a, b = y[0], y[1]
    exprs = [ca.sin(x) * ca.cos(a) - ca.tan(b / 3), ca.asin(x / 4) + ca.acos(a / 4),
             ca.atan(b) + ca.atan2(x, a), ca.sqrt(ca.fabs(a)) * ca.exp(x / 3),
             ca.log(1 + b ** 2), ca.power(ca.fabs(x) + 1, b), ca.constpow(a, 3),
             ca.if_else(x > a, b, -b), ca.fmin(x, a) + ca.fmax(a, b), ca.floor(x) - ca.ceil(b),
             ca.sign(a) * ca.fmod(x, 0.7), ca.copysign(x, b), ca.erf(a), ca.tanh(b),
             ca.sinh(x / 2) - ca.cosh(a / 3), ca.asinh(b) + ca.acosh(2 + a ** 2),
             ca.atanh(x / 5), ca.logic_and(x > 0, a < 0) + ca.logic_or(x < 0, b > 0),
             ca.logic_not(x > 0.5), 1 / (2 + x ** 2), x <= a, x == a, x != a, ca.log1p(x ** 2),
             ca.expm1(a / 4), ca.hypot(x, b), 2.5 + 0 * x,
             ca.sin(ca.cos(x) + ca.sin(a)), ca.cos(b)]    # a sine of sines; a lone cosine
    return ca.Function("ops", [x, y], [ca.vertcat(*exprs), x * x * 2])


@pytest.mark.parametrize("backend", BACKENDS)
def test_every_operation_matches_casadi(backend):
    options, rtol, atol = BACKENDS[backend]
    fn = _operations()
    rng = np.random.default_rng(1)
    n = 2 * BLOCK + 37                 # several chunks and blocks, and a short last one
    X = rng.uniform(-3, 3, (n, 1))
    Y = rng.uniform(-3, 3, (n, 2))
    batch = BatchFunction(fn, **options)
    assert batch.backend == options["backend"]
    got = batch(X, Y)
    ref = _casadi(fn, X, Y)
    for g, r in zip(got, ref):
        assert g.shape == r.shape
        if rtol == 0:
            np.testing.assert_array_equal(g, r)
        else:
            np.testing.assert_allclose(g, r, rtol=rtol, atol=atol)
    for k in (0, 5, BLOCK + 3, n - 1):             # a point's bits do not depend on its place
        for g, alone in zip(got, batch(X[k:k + 1], Y[k:k + 1])):
            np.testing.assert_array_equal(g[k], alone[0])


def test_split_around_sines_and_cosines_computes_the_same():
    """The two parts of the vector loop, evaluated by CasADi, give the function's bits."""
    fn = _operations()
    angles, core, n_sin, n_cos = split_trig(fn)
    # sin x, sin a, cos x (twice), cos a, cos b: the sine of sines stays in the core
    assert (n_sin, n_cos) == (2, 3)
    rng = np.random.default_rng(2)
    for x, y in zip(rng.uniform(-3, 3, (20, 1)), rng.uniform(-3, 3, (20, 2))):
        s_args, c_args = angles(x, y)
        got = core(x, y, np.sin(np.asarray(s_args)), np.cos(np.asarray(c_args)))
        for g, r in zip(got, fn(x, y)):
            np.testing.assert_array_equal(np.asarray(g), np.asarray(r))


def test_library_cache_is_reused_and_a_damaged_one_rebuilt(tmp_path):
    x = ca.SX.sym("x", 2)
    fn = ca.Function("cached", [x], [ca.sin(x[0]) * x[1]])
    first = compiled_library(fn, folder=tmp_path)
    again = compiled_library(fn, folder=tmp_path)
    assert first.rebuilt and not again.rebuilt and again.path == first.path
    good = first.path.read_bytes()
    first.path.write_bytes(good[: len(good) // 2])  # truncated: would crash the loader
    assert compiled_library(fn, folder=tmp_path).rebuilt
    assert first.path.read_bytes() == good
    record = first.path.with_name(first.path.name + ".sha256")
    record.write_text(record.read_text()[:-1] + "0")  # a record that is not this binary's
    assert compiled_library(fn, folder=tmp_path).rebuilt
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


def test_without_a_compiler_numpy_takes_over(monkeypatch):
    monkeypatch.setenv("CC", "tics-no-such-compiler")
    x = ca.SX.sym("x", 2)
    fn = ca.Function("no_cc", [x], [ca.sin(x[0]) * ca.cos(x[1])])
    batch = BatchFunction(fn)
    assert batch.backend == "numpy" and batch.build is None
    assert "tics-no-such-compiler" in batch.fallback
    X = np.random.default_rng(3).uniform(-2, 2, (50, 2))
    np.testing.assert_allclose(batch(X)[0][:, 0], np.sin(X[:, 0]) * np.cos(X[:, 1]),
                               rtol=1e-15)
    with pytest.raises(UserError, match="tics-no-such-compiler"):
        BatchFunction(fn, backend="c")
    monkeypatch.setenv("CC", "false")                # a compiler that fails: said, not hidden
    with pytest.warns(RuntimeWarning, match="falls back to numpy: compiling"):
        failed = BatchFunction(fn)
    assert failed.backend == "numpy" and "exited with status 1" in failed.fallback


@pytest.mark.parametrize("backend", ["numpy", "vector C"])
def test_one_dimensional_argument_is_broadcast_and_errors_name_the_input(backend):
    options = BACKENDS[backend][0]
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    fn = ca.Function("f", [x, p], [x * p * ca.cos(p)], ["x", "p"], ["y"])
    batch = BatchFunction(fn, **options)
    out = batch(np.arange(6.0).reshape(3, 2), [2.0])[0]
    np.testing.assert_allclose(out, 2 * np.cos(2.0) * np.arange(6.0).reshape(3, 2),
                               rtol=1e-15)
    assert batch(np.zeros((0, 2)), [2.0])[0].shape == (0, 2)
    with pytest.raises(ValueError, match="input x: expected \\(N, 2\\)"):
        batch(np.zeros((3, 3)), [1.0])
    with pytest.raises(ValueError, match="different numbers of points"):
        batch(np.zeros((3, 2)), np.zeros((4, 1)))


@pytest.mark.parametrize("kin", [
    Kinematics("phantom_premium", 3, {"l1_m": 0.21, "l2_m": 0.18}),
    Kinematics("prr", 3, {"l_m": 0.1}),
    Kinematics("expressions", 2, {"a": 0.3, "b": 0.2},
               {"x": "a*cos(q1) + b*cos(q1 + q2)", "y": "a*sin(q1) + b*sin(q1 + q2)",
                "phi": "atan2(sin(q1 + q2), cos(q1)) + sqrt(1 + q2**2)"}),
])
def test_sigma_grid_equals_the_jacobian_route(kin):
    rng = np.random.default_rng(4)
    q = rng.uniform(-1.5, 1.5, (5000, kin.n))
    cov = joint_space.pqn_covariance(np.linspace(1e-4, 3e-4, kin.n))
    full = cov + 0.3 * np.sqrt(np.outer(np.diag(cov), np.diag(cov))) * (1 - np.eye(kin.n))
    for S in (cov, full):                            # independent and correlated joints
        got = operational_space.sigma_grid(kin, q, S)
        ref = operational_space.sigmas(kin.jacobian(q), S)
        assert got.shape == (len(q), kin.m)
        np.testing.assert_allclose(got, ref, rtol=1e-13)
    with pytest.raises(ValueError, match=f"expected configurations of shape \\(N, {kin.n}\\)"):
        operational_space.sigma_grid(kin, np.zeros((2, kin.n + 1)), cov)


def test_phantom_sigmas_match_independent_jacobians():
    """The generic path against the Phantom's Jacobian by central differences of
    tests/reference.py's map (no CasADi involved) and against the hand-written numpy
    Jacobian of the benchmark's peer."""
    d = load_design("phantom_premium")
    l1, l2 = d.robot_parameters["l1_m"], d.robot_parameters["l2_m"]
    q = np.random.default_rng(5).uniform([-1.0, -0.5, -0.2], [1.0, 1.0, 1.2], (1000, 3))
    cov = joint_space.pqn_covariance(d.resolutions)
    got = operational_space.sigma_grid(d.kinematics(), q, cov)
    # h = 1e-6 rad: truncation error ~h^2 (1e-13), rounding ~1e-16 / h (1e-10) of entries
    # of 0.1 m
    h = 1e-6
    J = np.stack([(phantom_fk(q + h * e, l1, l2) - phantom_fk(q - h * e, l1, l2)) / (2 * h)
                  for e in np.eye(3)], axis=-1)
    var = np.asarray(d.resolutions, dtype=float) ** 2 / 12
    np.testing.assert_allclose(got, np.sqrt(np.einsum("kji,i->kj", J ** 2, var)), rtol=1e-8)
    np.testing.assert_allclose(got, numpy_peer_sigmas(d, q), rtol=1e-14)
