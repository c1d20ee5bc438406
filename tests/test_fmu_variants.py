"""Zero-effect variants of the generated equations (toolbox.fmi.ccode.zero_effect_variant).

The variant of the encoder bank's f and h, evaluated by CasADi, against the original
function on edge values: where its guards are finite, the outputs are the same doubles
(signed zeros included) and the next state equal up to the sign of a zero. And the inline
fmax/fmin of the generated C against the C library's.
"""

import ctypes
import ctypes.util
import math
import platform
import struct
import subprocess

import casadi as ca
import numpy as np
import pytest

from toolbox.fmi.build import CFLAGS, _compiler
from toolbox.fmi.ccode import (NoVariant, generate_c, inline_min_max, variant_functions,
                               zero_effect_variant)
from toolbox.fmi.interface import load_interface


@pytest.fixture(scope="module")
def bank():
    iface = load_interface("encoder_bank3")
    return iface.spec, variant_functions(iface)


def _ops(fn):
    return {fn.instruction_id(k) for k in range(fn.n_instructions())}


def test_variant_drops_the_switched_off_effects(bank):
    spec, variant = bank
    assert variant is not None
    names = [v.name for v in spec.parameters]
    assert sorted(names[i] for i in variant.switches) == sorted(spec.switches)
    for which in ("f", "h"):
        fn, _, n_guards = variant.functions[which]
        ops = _ops(fn)
        assert ca.OP_SIN not in ops and ca.OP_ERF not in ops
        assert n_guards == 3        # the cyclic-error angle of each channel
        assert fn.n_instructions() < 0.7 * getattr(spec, which).n_instructions()


def _bits(a):
    return np.asarray(a, dtype=float).view(np.uint64)


def _cases(spec, rng):
    """(x, u, p, w, dt) with every switch 0 (of either sign) and edge values elsewhere."""
    names = [v.name for v in spec.parameters]
    base = {v.name: float(v.start) for v in spec.parameters}
    edge = [0.0, -0.0, 5e-324, -5e-324, 1e-300, -2.5, 3.0, 1e300, -1e300, 1.7e308]
    for k in range(400):
        p = dict(base)
        for i in (1, 2, 3):
            p[f"gear_ratio_{i}"] = float(rng.choice([1.0, 1e-12, 3e4]))
            p[f"rounding_{i}"] = float(rng.integers(2))
            p[f"offset_{i}"] = float(rng.choice([0.0, 0.3, -1e-300, 2.0]))
            p[f"cyclic_period_{i}"] = float(rng.choice([2 * math.pi, 1e-12, 0.5]))
            p[f"cyclic_phase_{i}"] = float(rng.choice([0.0, 1.0, -3.0]))
        for s in spec.switches:
            p[s] = float(rng.choice([0.0, -0.0]))
        pv = np.array([p[n] for n in names])

        def pick(n):
            return np.where(rng.random(n) < 0.5, rng.choice(edge, n), rng.normal(size=n))

        x = pick(12)
        x[1::4] = rng.choice([0.0, 1.0, -2.0], 3)              # lost counts: never -0.0
        x[3::4] = rng.choice([0.0, 1.0, -1.0], 3)              # direction
        yield x, pick(6), pv, rng.normal(size=9) * (k % 2), float(rng.choice([0.0, 1e-3]))


def test_variant_gives_the_same_doubles_on_edge_values(bank):
    spec, variant = bank
    rng = np.random.default_rng(7)
    checked = 0
    for which in ("f", "h"):
        original = getattr(spec, which)
        fz = variant.functions[which][0]
        for x, u, p, w, dt in _cases(spec, rng):
            want = np.array(original(x, u, p, w, dt)).ravel()
            got, guards = (np.array(v).ravel() for v in fz(x, u, p, w, dt))
            if not np.all(np.isfinite(guards)):
                continue                    # the FMU takes the original function there
            checked += 1
            if which == "h":
                assert np.array_equal(_bits(got), _bits(want)), (x, u, p)
            else:
                # the next state: equal, NaN where the original is NaN, zeros of either sign
                assert np.array_equal(got, want, equal_nan=True), (x, u, p)
    assert checked > 600


def test_guard_covers_the_overflowing_angle(bank):
    spec, variant = bank
    names = [v.name for v in spec.parameters]
    p = np.array([float(v.start) for v in spec.parameters])
    p[names.index("cyclic_period_1")] = 1e-12
    p[names.index("gear_ratio_1")] = 1e-12
    x, u = np.zeros(12), np.zeros(6)
    u[0] = 1e300                    # 2 pi q / P overflows: the original's 0 * sin is NaN
    want = np.array(spec.h(x, u, p, np.zeros(9), 1e-3)).ravel()
    assert np.isnan(want[0])
    _, guards = variant.functions["h"][0](x, u, p, np.zeros(9), 1e-3)
    assert not np.all(np.isfinite(np.array(guards)))


def test_unprovable_steps_give_no_variant():
    x, u, p = ca.SX.sym("x", 1), ca.SX.sym("u", 1), ca.SX.sym("p", 2)
    # 0 * exp(u): exp may overflow, and 0 * inf is NaN
    fn = ca.Function("g", [x, u, p], [p[0] * ca.exp(u[0]) + p[1]])
    with pytest.raises(NoVariant):
        zero_effect_variant(fn, [0], same_outputs=(0,))
    # an output that is a state plus a switched-off term: equal only up to a zero's sign
    fn = ca.Function("g", [x, u, p], [x[0] + p[0] * u[0]])
    with pytest.raises(NoVariant):
        zero_effect_variant(fn, [0], same_outputs=(0,))
    outs, guards = zero_effect_variant(fn, [0])     # as a next state it is allowed
    assert guards == [] and ca.is_equal(outs[0], x[0])


@pytest.mark.skipif(platform.machine() != "x86_64" or platform.libc_ver()[0] != "glibc",
                    reason="the inline fmax/fmin are glibc's on x86-64")
def test_inline_min_max_are_the_c_library_s(tmp_path):
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    fn = ca.Function("mm", [a, b], [ca.fmax(a, b), ca.fmin(a, b)])
    text = inline_min_max(generate_c([fn], "mm", "t_")["mm.c"])
    assert text.count("glibc's") == 2
    (tmp_path / "mm.c").write_text(text)
    lib = tmp_path / "mm.so"
    subprocess.run([_compiler(), *CFLAGS, "-fvisibility=default", str(tmp_path / "mm.c"),
                    "-o", str(lib), "-lm"], check=True, capture_output=True)
    ours, libm = ctypes.CDLL(str(lib)), ctypes.CDLL(ctypes.util.find_library("m"))
    for f in (ours.t__fmax, ours.t__fmin, libm.fmax, libm.fmin):
        f.restype, f.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
    nan = struct.unpack("<d", struct.pack("<Q", 0x7FF8000000000123))[0]
    values = [0.0, -0.0, 1.0, -1.0, 5e-324, -5e-324, 1e308, math.inf, -math.inf,
              math.nan, -math.nan, nan]
    for x in values:
        for y in values:
            for mine, theirs in ((ours.t__fmax, libm.fmax), (ours.t__fmin, libm.fmin)):
                assert _bits(mine(x, y)) == _bits(theirs(x, y)), (x, y)
