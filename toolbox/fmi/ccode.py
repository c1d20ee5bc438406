"""C sources of a model's FMU, generated from its :class:`~toolbox.fmi.interface.FmuInterface`.

Two files per model, besides the shared runtime in ``fmus/runtime``:

``<model>_eq.c`` / ``<model>_eq.h``
    The equations ``<model>_f``, ``<model>_h`` (each split in three, see "Speed" below)
    and ``<model>_x0`` from CasADi's ``CodeGenerator`` with the prefix ``<model>_eq_``.
``model.c``
    The model table :c:data:`rt_model_info` (sizes, start values, parameter ranges, the
    value-reference table ``vars`` that the runtime's getters and setters index), and the
    calls into the equations.
    It includes ``<model>_eq.c`` with ``CASADI_SYMBOL_EXPORT`` defined empty and hidden
    visibility (as ``runtime.h`` does for the runtime), so only the ``fmi2*`` / ``fmi3*``
    functions are exported, even when another tool rebuilds the sources without our
    ``-fvisibility=hidden``.

Speed: RK4 evaluates ``f`` 16 times per communication step (4 substeps), and much of a
plant's ``f`` was ``sin``/``cos`` (a libm call costs dozens of multiplications) and terms
of the parameters alone. So ``f`` and ``h`` are split (:func:`split_equation`) into
``<fn>_pre`` (the parameter-only terms, computed again only when ``inst->p_version``
changes), ``<fn>_targ`` (the distinct angles of ``sin``/``cos``), one memoized ``sin``/``cos``
pair per angle in ``model.c`` (the compiler makes it one ``sincos`` call; an angle that
repeats costs nothing: RK4's second and third stages share the time, the outputs share
the state of the next step's first stage), and ``<fn>_core`` (the rest). Every operation of
the CasADi function is kept, so the FMU computes the same bits as CasADi's own evaluation,
with one exception: in the ``f`` of a continuous-time model, the sine and cosine of an RK4
stage's angle come from those at the start of the substep by the angle-addition formulas
(``trig_near``, within one unit in the last place of the C library's), so each angle costs
one ``sincos`` per substep instead of four. The equations are CasADi's with CasADi's NULL
tests of the argument pointers removed (:func:`unchecked`; the wrappers pass every pointer).
The traces of the seven-FMU teleoperation loop are the same across masters (the same
binaries); against the C library's sine they differ from the first encoder count that a
last-bit difference flips (see ``docs/benchmarks.md``, "FMU code").

A continuous-time model's RK4 substep is also generated as one function
(:func:`rk4_substep`, the runtime's ``substep`` hook): the four stages of the split ``f``
with ``trig_near``'s formulas written in CasADi, operation for operation what the runtime
computes with four calls of ``f``, without the wrapper's memo look-ups and copies between
stages. The long equation functions are compiled twice on x86-64 GNU/Linux, for the
baseline instruction set and for AVX (:data:`CLONES`); the loader picks one. CasADi's
``fmax``/``fmin`` are inline on x86-64 glibc (:func:`inline_min_max`, the C library's
doubles).

A discrete-time model whose spec names ``switches`` (parameters that turn an effect off at
0) also gets variants of ``f`` and ``h`` without those effects (:func:`zero_effect_variant`,
:func:`variant_functions`), each shown by the generator to give the same doubles; the
wrappers use them while every switch is 0 (``docs/fmus.md``, "Zero-effect variants").
"""

import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from toolbox.fmi.interface import RUNTIME_DIR

RUNTIME_SOURCES = {"2": ("core.c", "fmi2.c"), "3": ("core.c", "fmi3.c")}
RUNTIME_HEADERS = ("runtime.h",)


def renamed(fn, name):
    """``fn`` as an SX function called ``name`` (the C symbol), inputs and outputs kept."""
    try:
        fn = fn.expand() if fn.is_a("MXFunction") else fn
        args = fn.sx_in()
    except RuntimeError:
        args = fn.mx_in()
    return ca.Function(name, args, fn.call(args), fn.name_in(), fn.name_out())


_FUNCTIONS = {}


def equation_functions(iface):
    """The CasADi functions compiled into the FMU, under their C names.

    Returns
    -------
    dict
        ``"f"``, ``"h"`` and, when the spec has one, ``"x0"`` -> casadi.Function named
        ``<model>_f`` etc.
    """
    key = id(iface.spec)
    if key not in _FUNCTIONS:
        spec, name = iface.spec, iface.name
        out = {"f": renamed(spec.f, f"{name}_f"), "h": renamed(spec.h, f"{name}_h")}
        if spec.x0 is not None:
            out["x0"] = renamed(spec.x0, f"{name}_x0")
        # keyed by the spec's identity; keep the spec alive so the id is never reused
        _FUNCTIONS[key] = (spec, out)
    return _FUNCTIONS[key][1]


@dataclass(frozen=True)
class Split:
    """An equation function in three parts (see :func:`split_equation`).

    Attributes
    ----------
    pre : casadi.Function
        ``p -> P``: the parameter-only terms the rest uses (computed once per parameter set).
    targ : casadi.Function
        ``(inputs.., P) -> a``: the distinct angles of ``sin``/``cos``.
    core : casadi.Function
        ``(inputs.., P, T) -> outputs`` with ``T = [sin a_1, cos a_1, ..]``.
    """

    pre: object
    targ: object
    core: object

    @property
    def n_pre(self):
        return self.pre.nnz_out(0)

    @property
    def n_angles(self):
        return self.targ.nnz_out(0)


#: position of the parameter vector among the inputs of f and h
_P_INPUT = 2


def split_equation(fn):
    """Split ``f`` or ``h`` into parameter-only terms, angles and the rest.

    Every operation of ``fn`` is kept (same operands, same order), so the three parts
    compute the same bits as ``fn``; the only rewrites are ``sin(-a) = -sin(a)`` and
    ``cos(-a) = cos(a)``, exact in IEEE arithmetic (libm's ``sin`` is odd, ``cos`` even,
    to the bit).

    Parameters
    ----------
    fn : casadi.Function
        An SX function ``(x, u, p, ..)``.

    Returns
    -------
    Split or None
        None when there is nothing to split (no angle, no parameter-only term) or ``fn``
        is not an SX function.
    """
    if not fn.is_a("SXFunction") or fn.n_in() <= _P_INPUT:
        return None
    ins = fn.sx_in()
    outs = [ca.SX.zeros(fn.sparsity_out(i)) for i in range(fn.n_out())]
    # a node is ("p", expression in p) while it depends on parameters and constants only,
    # else ("x", expression in the core's inputs); dicts are keyed by node pointer and
    # their values keep the nodes alive, so no pointer is reused
    work = {}
    frontier, hoisted = {}, []
    negated, angle_index = {}, {}
    angles, trig_symbols = [], []

    def in_core(node):
        kind, e = node
        if kind == "x" or e.is_symbolic() or e.is_constant():
            return e
        key = e.element_hash()
        if key not in frontier:
            frontier[key] = (e, ca.SX.sym(f"P_{len(hoisted)}"))
            hoisted.append(key)
        return frontier[key][1]

    def trig(op, node):
        arg, sign = in_core(node), 1
        if arg.element_hash() in negated:
            arg = negated[arg.element_hash()].dep(0)
            sign = -1 if op == ca.OP_SIN else 1
        k = angle_index.get(arg.element_hash())
        if k is None:
            k = angle_index[arg.element_hash()] = len(angles)
            angles.append(arg)
            trig_symbols.append((ca.SX.sym(f"sin_{k}"), ca.SX.sym(f"cos_{k}")))
        value = trig_symbols[k][0 if op == ca.OP_SIN else 1]
        return ("x", -value if sign < 0 else value)

    for i in range(fn.n_instructions()):
        op = fn.instruction_id(i)
        out, inp = fn.instruction_output(i), fn.instruction_input(i)
        if op == ca.OP_INPUT:
            work[out[0]] = ("p" if inp[0] == _P_INPUT else "x", ins[inp[0]].nz[inp[1]])
        elif op == ca.OP_OUTPUT:
            outs[out[0]].nz[out[1]] = in_core(work[inp[0]])
        elif op == ca.OP_CONST:
            work[out[0]] = ("p", ca.SX(fn.instruction_constant(i)))
        else:
            args = [work[j] for j in inp]
            if all(kind == "p" for kind, _ in args):
                e = [a for _, a in args]
                work[out[0]] = ("p", ca.SX.unary(op, *e) if len(e) == 1 else
                                ca.SX.binary(op, *e))
            elif op in (ca.OP_SIN, ca.OP_COS):
                work[out[0]] = trig(op, args[0])
            else:
                e = [in_core(a) for a in args]
                r = ca.SX.unary(op, *e) if len(e) == 1 else ca.SX.binary(op, *e)
                # -(-a) simplifies to a: only a real negation node is an odd/even candidate
                if op == ca.OP_NEG and r.is_op(ca.OP_NEG):
                    negated[r.element_hash()] = r
                work[out[0]] = ("x", r)
    if not angles and not hoisted:
        return None
    P = ca.vertcat(*[frontier[k][1] for k in hoisted])
    T = ca.vertcat(*[s for pair in trig_symbols for s in pair])
    name = fn.name()
    pre = ca.Function(f"{name}_pre", [ins[_P_INPUT]],
                      [ca.vertcat(*[frontier[k][0] for k in hoisted])], ["p"], ["P"])
    targ = ca.Function(f"{name}_targ", ins + [P], [ca.vertcat(*angles)],
                       fn.name_in() + ["P"], ["a"])
    core = ca.Function(f"{name}_core", ins + [P, T], outs, fn.name_in() + ["P", "T"],
                       fn.name_out())
    return Split(pre, targ, core)


#: |angle - anchor| up to which ``trig_near`` (and :func:`_near`) use the Taylor series
NEAR = 2.0 ** -6


def _near(d, s0, c0):
    """``sin(a0 + d), cos(a0 + d)`` from ``s0 = sin a0``, ``c0 = cos a0`` for small ``d``:
    the arithmetic of ``trig_near`` (:data:`_TRIG_NEAR`), operation for operation."""
    z = d * d
    sd = d + d * (z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0))))
    cm1 = z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0))))
    return s0 + (c0 * sd + s0 * cm1), c0 + (c0 * cm1 - s0 * sd)


def rk4_substep(fn, split):
    """One RK4 substep of a continuous-time model as one function (the four stages).

    The same arithmetic as the runtime's RK4 over four evaluations of the split ``f``
    (``fmus/runtime/core.c``): the stage states ``x + (dt/2) k1``, ``x + (dt/2) k2``,
    ``x + dt k3`` and ``x + dt/6 (k1 + 2 k2 + 2 k3 + k4)``; the sines and cosines of the
    first stage are the anchors' (the angles at ``x``, computed by the C library in
    ``model.c``), those of the later stages come from the anchors by ``trig_near``'s
    Taylor formulas. In one function, what the stages share (the parameter terms, an
    angle that only depends on a state with a constant derivative, such as the time) is
    computed once, and the wrapper's memo look-ups and copies between stages disappear.

    Parameters
    ----------
    fn : casadi.Function
        The model's ``f`` (``(x, u, p, ..) -> xdot``).
    split : Split or None
        :func:`split_equation` of ``fn``.

    Returns
    -------
    casadi.Function
        ``<f>_rk4``: inputs those of ``fn``, then (with a split) ``P`` and the anchors
        ``A = [a_1, sin a_1, cos a_1, ..]``, then the substep ``dt`` unless ``fn`` has a
        ``dt`` input (the fifth, which then is the substep); outputs ``k = [k1, k2, k3]``,
        ``x_next`` and ``ok``: 0 when some stage angle is farther than :data:`NEAR` from
        its anchor (or not finite); then the caller integrates that substep with ``f``
        instead. (The formulas at ``d = 0`` give the anchor's sine and cosine, as
        ``trig_near``'s shortcut does, except for an anchor sine of ``-0.0``: the wrapper
        takes ``f`` then.)
    """
    ins = fn.sx_in()
    x = ins[0]
    h = ins[4] if fn.n_in() >= 5 else ca.SX.sym("dt")
    extra, ok = [], ca.SX(1)
    if split is None:
        def stage(xs, T):
            return fn.call([xs] + ins[1:])[0]
    else:
        P = ca.SX.sym("P", split.n_pre)
        A = ca.SX.sym("A", 3 * split.n_angles)
        extra = [P, A]
        a0 = [A[3 * k] for k in range(split.n_angles)]
        T0 = ca.vertcat(*[A[3 * k + j] for k in range(split.n_angles) for j in (1, 2)])

        def stage(xs, T):
            return split.core.call([xs] + ins[1:] + [P, T])[0]

        def trig(xs):
            nonlocal ok
            angles = ca.vertsplit(split.targ.call([xs] + ins[1:] + [P])[0])
            T = []
            for k, a in enumerate(angles):
                d = a - a0[k]
                s0, c0 = A[3 * k + 1], A[3 * k + 2]
                T += _near(d, s0, c0)
                ok = ca.logic_and(ok, ca.fabs(d) <= NEAR)
            return ca.vertcat(*T)
    k1 = stage(x, T0 if split is not None else None)
    xs = x + (0.5 * h) * k1
    k2 = stage(xs, trig(xs) if split is not None else None)
    xs = x + (0.5 * h) * k2
    k3 = stage(xs, trig(xs) if split is not None else None)
    xs = x + h * k3
    k4 = stage(xs, trig(xs) if split is not None else None)
    x_next = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    nx = x.numel()
    out = ca.cse(ca.vertcat(k1, k2, k3, x_next, ok))
    names = fn.name_in() + (["P", "A"] if split is not None else []) + \
        ([] if fn.n_in() >= 5 else ["dt"])
    return ca.Function(f"{fn.name()}_rk4", ins + extra + ([] if fn.n_in() >= 5 else [h]),
                       [out[:3 * nx], out[3 * nx:4 * nx], out[4 * nx]], names,
                       ["k", "x_next", "ok"])


# ------------------------------------------------------------------ zero-effect variants
#: |b| up to which a + b cannot overflow for any finite a (half the spacing of the doubles
#: at the largest one, 2^970, is not reached)
_SMALL = 2.0 ** 969

_BOUNDED = {ca.OP_SIN: (-1.0, 1.0), ca.OP_COS: (-1.0, 1.0), ca.OP_ERF: (-1.0, 1.0),
            ca.OP_TANH: (-1.0, 1.0)}
_COMPARISONS = (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE, ca.OP_NOT, ca.OP_AND, ca.OP_OR)


@dataclass(frozen=True)
class _Fact:
    """What is known of one node about the pair (the original's value, the variant's value)
    at the same arguments: ``same`` (the same double; else equal up to the sign of a
    zero), ``finite`` (both finite, given that the guards are), both in ``[lo, hi]``
    unless NaN, ``nnz`` (neither is ``-0.0``)."""

    same: bool
    finite: bool = False
    lo: float = -math.inf
    hi: float = math.inf
    nnz: bool = False


class NoVariant(Exception):
    """A step of the zero-effect variant that :func:`zero_effect_variant` cannot show exact."""


def _bounds(values):
    if any(math.isnan(v) for v in values):
        return -math.inf, math.inf
    return min(values), max(values)


def _fresh(op, f):
    """Facts of an operation rebuilt with the same operator on the rebuilt operands.

    Rounding is monotone, so bounds computed in doubles bound the doubles computed."""
    same = all(x.same for x in f)
    if op in _COMPARISONS:
        # -0.0 and +0.0 compare equal: the same truth value either way
        return _Fact(same=True, finite=True, lo=0.0, hi=1.0, nnz=True)
    a = f[0]
    if op in _BOUNDED:
        lo, hi = _BOUNDED[op]
        return _Fact(same=same or op == ca.OP_COS, finite=a.finite, lo=lo, hi=hi)
    if op in (ca.OP_FABS, ca.OP_SQ):
        lo = 0.0 if op == ca.OP_FABS or a.finite else 0.0
        return _Fact(same=True, finite=a.finite and op == ca.OP_FABS, lo=lo, nnz=True)
    if op == ca.OP_NEG:
        return _Fact(same=same, finite=a.finite, lo=-a.hi, hi=-a.lo)
    if op in (ca.OP_FLOOR, ca.OP_CEIL):
        g = math.floor if op == ca.OP_FLOOR else math.ceil
        lo = g(a.lo) if math.isfinite(a.lo) else a.lo
        hi = g(a.hi) if math.isfinite(a.hi) else a.hi
        return _Fact(same=same, finite=a.finite, lo=lo, hi=hi, nnz=a.nnz)
    if op == ca.OP_IF_ELSE_ZERO:
        x = f[1]
        return _Fact(same=x.same, finite=x.finite, lo=min(0.0, x.lo), hi=max(0.0, x.hi),
                     nnz=x.nnz)
    b = f[1] if len(f) > 1 else None
    if op in (ca.OP_ADD, ca.OP_SUB):
        lo, hi = _bounds([a.lo + b.lo, a.hi + b.hi] if op == ca.OP_ADD else
                         [a.lo - b.hi, a.hi - b.lo])
        small = any(-_SMALL <= x.lo and x.hi <= _SMALL for x in (a, b))
        finite = a.finite and b.finite and (small or (math.isfinite(lo) and math.isfinite(hi)))
        # +-0 + c and +-0 - c for a c that is the same double and never -0.0: c, -c or +0
        # either way (a sum is -0.0 only when both terms are)
        if op == ca.OP_ADD:
            same = same or (a.same and a.nnz) or (b.same and b.nnz)
            nnz = a.nnz or b.nnz
        else:
            same = same or (a.same and a.nnz)
            nnz = a.nnz
        return _Fact(same=same, finite=finite, lo=lo, hi=hi, nnz=nnz)
    if op == ca.OP_MUL:
        lo, hi = _bounds([x * y for x in (a.lo, a.hi) for y in (b.lo, b.hi)])
        finite = a.finite and b.finite and math.isfinite(lo) and math.isfinite(hi)
        # both of positive sign: so is the product, never -0.0
        nnz = a.nnz and b.nnz and a.lo >= 0 and b.lo >= 0
        return _Fact(same=same, finite=finite, lo=lo, hi=hi, nnz=nnz)
    if op == ca.OP_DIV:
        if not b.same:
            raise NoVariant("a divisor equal only up to the sign of a zero")
        if b.lo == b.hi and abs(b.lo) >= 1.0 and math.isfinite(b.lo):
            # by a constant of magnitude >= 1: no overflow, the range scales
            lo, hi = _bounds([a.lo / b.lo, a.hi / b.lo])
            return _Fact(same=same, finite=a.finite, lo=lo, hi=hi)
        return _Fact(same=same)
    if op in (ca.OP_FMIN, ca.OP_FMAX):
        g = min if op == ca.OP_FMIN else max
        return _Fact(same=same, finite=a.finite and b.finite, lo=g(a.lo, b.lo),
                     hi=g(a.hi, b.hi))
    if not same:
        raise NoVariant(f"operation {op} on a value equal only up to the sign of a zero")
    return _Fact(same=True)


def zero_effect_variant(fn, zero, bounds=None, same_outputs=()):
    """``fn`` with the parameters ``zero`` set to 0, shown to give the same doubles.

    Every operation of ``fn`` is rebuilt in order with those parameters as the constant 0,
    so that CasADi drops what they switch off (an amplitude times ``sin``, a standard
    deviation times a noise sample). A rebuilt step that is not the original's IEEE
    operation is allowed only where it is exact up to the sign of a zero:

    * ``0 * x`` becomes 0 only for a finite ``x``: the inputs, states, parameters, noise
      samples and ``dt`` are finite in step mode (the runtime checks them), and so is a
      bounded function (``sin``, ``cos``, ``erf``, ``tanh``) of a finite argument; when the
      argument is not known finite it becomes a *guard*, an extra output the caller tests
      (the original's ``0 * sin(inf)`` is NaN);
    * ``x + 0`` and ``x - 0`` are ``x``; the original's ``+-0`` term changes nothing
      unless ``x`` is a zero;
    * a comparison that the operands' ranges decide (``0.5 (1 + erf(w)) < 0 * dt``) is
      false, also for a NaN operand;
    * ``if_else_zero(0, x)`` is the constant ``+0``.

    Values equal up to the sign of a zero stay so through ``+ - *``, ``floor``, ``fmin``,
    ``fmax``, ``sin`` and ``if_else``, and become the same double through a comparison,
    ``fabs``, ``cos``, and the addition of a value that is never ``-0.0`` (a sum is ``-0.0``
    only when both terms are). ``-0.0`` is tracked: never for a positive-signed product,
    the parameters are assumed not ``-0.0`` (the caller tests it) and ``dt`` is ``>= +0``.
    The states (input 0) are only assumed equal up to the sign of a zero, so that the
    argument carries from one step to the next.

    Parameters
    ----------
    fn : casadi.Function
        SX function ``(x, u, p[, w[, dt]])``.
    zero : iterable of int
        Indices into ``p`` set to 0.
    bounds : dict, optional
        Parameter index -> ``(lo, hi)``: its allowed range (from the spec's min, max,
        choices).
    same_outputs : iterable of int
        Outputs that must be the same doubles (the others, the next state, may differ in
        the sign of a zero).

    Returns
    -------
    outputs : list of casadi.SX
        The variant's outputs, in terms of ``fn.sx_in()``.
    guards : list of casadi.SX
        Expressions the variant is exact only where they are finite.

    Raises
    ------
    NoVariant
        A step the rules above do not cover (then the model has no variant).
    """
    ins = fn.sx_in()
    zero, bounds = set(zero), bounds or {}
    work, facts, guards = {}, {}, []
    outs = [ca.SX.zeros(fn.sparsity_out(i)) for i in range(fn.n_out())]
    out_facts = [[None] * fn.nnz_out(i) for i in range(fn.n_out())]
    zero_fact = _Fact(same=False, finite=True, lo=0.0, hi=0.0)
    finite_arg = {}

    def input_fact(k, j):
        if k == 0:
            return _Fact(same=False, finite=True)
        if k == _P_INPUT:
            lo, hi = bounds.get(j, (-math.inf, math.inf))
            return _Fact(same=True, finite=True, lo=lo, hi=hi, nnz=True)
        if k == 4:
            return _Fact(same=True, finite=True, lo=0.0, nnz=True)
        return _Fact(same=True, finite=True)

    for i in range(fn.n_instructions()):
        op = fn.instruction_id(i)
        o, a = fn.instruction_output(i), fn.instruction_input(i)
        if op == ca.OP_INPUT:
            k, j = a[0], a[1]
            if k == _P_INPUT and j in zero:
                work[o[0]], facts[o[0]] = ca.SX(0), zero_fact
            else:
                work[o[0]], facts[o[0]] = ins[k].nz[j], input_fact(k, j)
            continue
        if op == ca.OP_OUTPUT:
            outs[o[0]].nz[o[1]] = work[a[0]]
            out_facts[o[0]][o[1]] = facts[a[0]]
            continue
        if op == ca.OP_CONST:
            c = fn.instruction_constant(i)
            work[o[0]] = ca.SX(c)
            facts[o[0]] = _Fact(same=True, finite=math.isfinite(c), lo=c, hi=c,
                                nnz=not (c == 0 and math.copysign(1.0, c) < 0))
            continue
        e, f = [work[j] for j in a], [facts[j] for j in a]
        zeros = [x.is_zero() for x in e]
        if op == ca.OP_MUL and any(zeros):
            j = a[1] if zeros[0] else a[0]
            if not facts[j].finite:
                raise NoVariant(f"{fn.name()}: 0 times a value not known finite")
            guards += finite_arg.get(j, [])
            r, fact = ca.SX(0), zero_fact
        elif op in (ca.OP_ADD, ca.OP_SUB) and zeros[1] or op == ca.OP_ADD and zeros[0]:
            k = 1 if op == ca.OP_ADD and zeros[0] else 0
            x = f[k]
            r, fact = e[k], _Fact(same=x.same and x.nnz, finite=x.finite, lo=x.lo,
                                  hi=x.hi, nnz=x.nnz and x.same)
            finite_arg[o[0]] = finite_arg.get(a[k], [])
        elif op == ca.OP_DIV and zeros[0] and e[1].is_constant() and not zeros[1] and \
                math.isfinite(float(e[1])):
            r, fact = ca.SX(0), zero_fact       # +-0 / c is +-0
        elif op == ca.OP_IF_ELSE_ZERO and e[0].is_constant():
            if zeros[0]:
                r, fact = ca.SX(0), _Fact(same=True, finite=True, lo=0.0, hi=0.0, nnz=True)
            else:
                r, fact = e[1], f[1]
                finite_arg[o[0]] = finite_arg.get(a[1], [])
        elif op in (ca.OP_LT, ca.OP_LE) and (f[0].lo > f[1].hi or
                                             (op == ca.OP_LT and f[0].lo >= f[1].hi)):
            r, fact = ca.SX(0), _Fact(same=True, finite=True, lo=0.0, hi=0.0, nnz=True)
        else:
            r = ca.SX.unary(op, *e) if len(e) == 1 else ca.SX.binary(op, *e)
            if r.is_constant() and all(x.is_constant() and y.same for x, y in zip(e, f)):
                # constants folded by CasADi: the same IEEE operation on the same values
                c = float(r)
                fact = _Fact(same=True, finite=math.isfinite(c), lo=c, hi=c,
                             nnz=not (c == 0 and math.copysign(1.0, c) < 0))
            elif not r.is_op(op):
                raise NoVariant(f"{fn.name()}: CasADi simplified operation {op}: {e} -> {r}")
            else:
                fact = _fresh(op, f)
            # the guards this value's finiteness rests on (a truth value is always finite)
            relied = [] if op in _COMPARISONS else a[1:] if op == ca.OP_IF_ELSE_ZERO else a
            finite_arg[o[0]] = sum((finite_arg.get(j, []) for j in relied), [])
            if op in _BOUNDED and not f[0].finite:
                # finite only where its argument is: a guard if it is multiplied by 0
                fact = _Fact(same=fact.same, finite=True, lo=fact.lo, hi=fact.hi)
                finite_arg[o[0]] = [e[0]]
        work[o[0]], facts[o[0]] = r, fact
    for k in same_outputs:
        if not all(x.same for x in out_facts[k]):
            raise NoVariant(f"{fn.name()}: output {fn.name_out(k)} not shown the same")
    unique = []
    for g in guards:
        if not any(ca.is_equal(g, u, 64) for u in unique):
            unique.append(g)
    return outs, unique


_SPLITS = {}


def compiled_functions(iface):
    """What goes into the C equations: ``which -> (function, split or None)``.

    ``which`` is ``"f"``, ``"h"`` or ``"x0"``; the split is :func:`split_equation`'s
    result for ``f`` and ``h`` (``x0`` runs once).
    """
    key = id(iface.spec)
    if key not in _SPLITS:
        fns = equation_functions(iface)
        _SPLITS[key] = (iface.spec, {k: (fn, split_equation(fn) if k != "x0" else None)
                                     for k, fn in fns.items()})
    return _SPLITS[key][1]



@dataclass(frozen=True)
class Variant:
    """The zero-effect variants of a model (:func:`variant_functions`).

    Attributes
    ----------
    switches : tuple of int
        Parameter indices that must all be 0.
    others : tuple of int
        Parameter indices the proof assumes not ``-0.0``.
    functions : dict
        ``"f"``, ``"h"`` -> ``(casadi.Function, Split or None, n_guards)``: the variant
        named ``<model>_fz`` / ``<model>_hz`` with the guards as its last output.
    """

    switches: tuple
    others: tuple
    functions: dict


def _parameter_bounds(spec):
    bounds = {}
    for i, v in enumerate(spec.parameters):
        if v.choices:
            bounds[i] = (float(min(v.choices)), float(max(v.choices)))
        elif v.min is not None or v.max is not None:
            bounds[i] = (-math.inf if v.min is None else float(v.min),
                         math.inf if v.max is None else float(v.max))
    return bounds


_VARIANTS = {}


def variant_functions(iface):
    """The model's zero-effect variants of ``f`` and ``h``, or None.

    None when the spec declares no ``switches``, is continuous, or a variant cannot be
    shown exact (:class:`NoVariant`) or still needs a sine (nothing gained).
    """
    spec = iface.spec
    key = id(spec)
    if key in _VARIANTS:
        return _VARIANTS[key][1]
    result = None
    if spec.switches and not iface.continuous:
        names = [v.name for v in spec.parameters]
        if [p.name for p in iface.parameters] != names:
            raise ValueError(f"model {spec.name}: the FMU's parameters are not the spec's")
        switches = tuple(names.index(n) for n in spec.switches)
        fns = equation_functions(iface)
        try:
            functions = {}
            for which, same in (("f", ()), ("h", tuple(range(fns["h"].n_out())))):
                fn = fns[which]
                # where a guard fails the wrapper evaluates the original at the variant's
                # states (equal up to signed zeros): the original must give the same
                # outputs there too
                zero_effect_variant(fn, (), _parameter_bounds(spec), same)
                outs, guards = zero_effect_variant(fn, switches, _parameter_bounds(spec),
                                                   same)
                variant = ca.Function(f"{fn.name()}z", fn.sx_in(),
                                      outs + [ca.vertcat(*guards) if guards else ca.SX(0, 1)],
                                      fn.name_in(), fn.name_out() + ["guards"])
                split = split_equation(variant)
                if split is not None and split.n_angles:
                    raise NoVariant(f"{variant.name()} still computes a sine or cosine")
                functions[which] = (variant, split, len(guards))
            others = tuple(i for i in range(len(names)) if i not in switches)
            result = Variant(switches, others, functions)
        except NoVariant:
            result = None
    _VARIANTS[key] = (spec, result)
    return result


_SUBSTEPS = {}


def substep_function(iface):
    """:func:`rk4_substep` of a continuous-time model's ``f``; None for a discrete one."""
    if not iface.continuous:
        return None
    key = id(iface.spec)
    if key not in _SUBSTEPS:
        fn, split = compiled_functions(iface)["f"]
        _SUBSTEPS[key] = (iface.spec, rk4_substep(fn, split))
    return _SUBSTEPS[key][1]


def generate_equations(iface):
    """C source and header of the equations.

    Returns
    -------
    dict
        ``{"<model>_eq.c": text, "<model>_eq.h": text}``.
    """
    name = iface.name
    parts = []
    for fn, split in compiled_functions(iface).values():
        parts += [split.pre, split.targ, split.core] if split else [fn]
    if iface.continuous:
        parts.append(substep_function(iface))
    variant = variant_functions(iface)
    for fn, split, _ in (variant.functions.values() if variant else ()):
        parts += [split.pre, split.core] if split else [fn]
    files = generate_c(parts, f"{name}_eq", f"{name}_eq_", checked=False)
    files[f"{name}_eq.c"] = with_clones(inline_min_max(files[f"{name}_eq.c"]))
    return files


#: CasADi's ``fmax``/``fmin`` wrappers return the C library's; on x86-64 with glibc the
#: same doubles without the call (which makes the compiler save every live register around
#: it in the long equation functions). glibc's ``fmax`` there is ``maxsd`` (``x > y ? x :
#: y``, the second argument for two zeros) when neither is NaN, and the other argument when
#: one is a quiet NaN, the first when both are; ``fmin`` likewise with ``minsd``.
_MIN_MAX = {
    "fmax": "y != y ? x : (x > y ? x : y)",
    "fmin": "y != y ? x : (x < y ? x : y)",
}


def inline_min_max(text):
    """``text`` (CasADi's C) with ``casadi_fmax``/``casadi_fmin`` inline on x86-64 glibc."""
    for fn, expr in _MIN_MAX.items():
        old = f"#else\n  return {fn}(x, y);\n#endif"
        new = ("#elif defined(__x86_64__) && defined(__GLIBC__)\n"
               f"  /* glibc's {fn} on x86-64, bit for bit (toolbox.fmi.ccode._MIN_MAX) */\n"
               f"  return {expr};\n{old}")
        text = text.replace(old, new)
    return text


#: x86-64 GNU/Linux: each equation function in two machine-code versions, the baseline
#: (SSE2) and AVX's three-operand encoding of the same scalar IEEE operations (fewer
#: register copies and spills: a fifth fewer instructions in the plants' RK4 substep),
#: chosen by the loader for the CPU it runs on; elsewhere one version. Same arithmetic,
#: same bits (each operation stays the same IEEE double operation; -ffp-contract=off
#: keeps fused multiply-adds out).
CLONES = """\
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define TICS_CLONES __attribute__((target_clones("avx", "default")))
#else
#define TICS_CLONES
#endif
"""

_CASADI_FUNCTION = re.compile(r"^static int (casadi_f\d+)\(", re.M)


#: operations (lines) from which a function is worth two versions: a call of a cloned
#: function goes through the loader's choice, a few instructions more
CLONE_MIN_LINES = 100


def with_clones(text, min_lines=CLONE_MIN_LINES):
    """``text`` (CasADi's C) with each long function body marked :data:`CLONES`."""
    out, last, marked = [], 0, False
    for m in _CASADI_FUNCTION.finditer(text):
        end = text.index("\n}\n", m.end())
        if text.count("\n", m.end(), end) >= min_lines:
            out += [text[last:m.start()], "TICS_CLONES "]
            last, marked = m.start(), True
    if not marked:
        return text
    out.append(text[last:])
    text = "".join(out)
    first = text.index("TICS_CLONES ")
    return text[:first] + CLONES + "\n" + text[first:]


#: CasADi's guards for absent arguments and results (``arg[i]? arg[i][k] : 0``,
#: ``if (res[i]!=0) res[i][k]=``)
_ARG_GUARD = re.compile(r"(arg\[\d+\])\? \1(\[\d+\]) : 0")
_RES_GUARD = re.compile(r"if \((res\[\d+\])!=0\) (\1\[\d+\]=)")


def unchecked(text):
    """CasADi's C without its NULL tests of the argument and result pointers.

    For callers that always pass every pointer (the FMU wrappers of :func:`generate_model`
    do): a test and a branch less per input read and output write, the same arithmetic.
    """
    return _RES_GUARD.sub(r"\2", _ARG_GUARD.sub(r"\1\2", text))


def generate_c(functions, stem, prefix, checked=True):
    """C source and header of CasADi functions (CasADi's ``CodeGenerator``).

    Parameters
    ----------
    functions : sequence of casadi.Function
        Generated under their own names, with CasADi's calling convention
        (``name(arg, res, iw, w, mem)``, ``name_work``, ``name_incref`` ..).
    stem : str
        File name without extension.
    prefix : str
        Prefix of the file's internal symbols.
    checked : bool, optional
        Keep CasADi's NULL tests of the argument and result pointers (default); False
        for callers that always pass every pointer (:func:`unchecked`).

    Returns
    -------
    dict
        ``{"<stem>.c": text, "<stem>.h": text}``.
    """
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{stem}.c", {"prefix": prefix, "with_header": True})
        for fn in functions:
            cg.add(fn)
        cg.generate(str(Path(tmp)) + "/")
        text = (Path(tmp) / f"{stem}.c").read_text()
        return {f"{stem}.c": text if checked else unchecked(text),
                f"{stem}.h": (Path(tmp) / f"{stem}.h").read_text()}


def _c_double(x):
    x = float(x)
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(x)


def _c_string(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _array(name, values):
    body = ", ".join(_c_double(v) for v in values) or "0.0"
    return f"static const double {name}[] = {{{body}}};"


def _memo_layout(compiled):
    """Where the memos live in ``inst->wk`` (after CasADi's work doubles).

    Returns
    -------
    pre : dict
        ``which -> offset`` of ``[parameter version, P..]`` (``n_pre + 1`` doubles).
    angles : dict
        ``which -> [offset, ..]`` of each angle's ``[angle, sin, cos]``. An angle of
        ``h`` that is the same expression as one of ``f`` shares its memo: the outputs
        after a step are computed at the state where the next step's first RK4 stage
        starts.
    size : int
        Doubles used.
    """
    pre, angles, known, size = {}, {}, [], 0
    for which, (fn, split) in compiled.items():
        if split is None:
            continue
        pre[which] = size
        size += split.n_pre + 1
    common_in = compiled["f"][0].sx_in()
    for which, (fn, split) in compiled.items():
        if split is None:
            continue
        # angles in terms of (x, u, p): comparable between f and h
        ins = common_in[:fn.n_in()]
        P = split.pre.call([ins[_P_INPUT]])[0]
        angles[which] = []
        for angle in ca.vertsplit(split.targ.call(ins + [P])[0]):
            for j, other in enumerate(known):
                if ca.is_equal(angle, other, 64):
                    angles[which].append(j)
                    break
            else:
                angles[which].append(len(known))
                known.append(angle)
    base = size
    angles = {k: [base + 3 * j for j in v] for k, v in angles.items()}
    return pre, angles, base + 3 * len(known)


def _call(iface, which, n_args, split=None, memo=None, c_name=None, wrapper=None,
          n_guards=None):
    """Wrapper that fills CasADi's argument array from the instance.

    With a ``split`` (:func:`split_equation`), the wrapper takes the parameter-only terms
    ``P`` from their memo (recomputed by ``<fn>_pre`` when ``inst->p_version`` changed),
    evaluates the angles ``<fn>_targ``, takes each sine and cosine from its memo or
    computes them, and calls ``<fn>_core``. ``memo = (work offset expression, pre offset,
    angle offsets)`` in doubles from ``inst->wk``.

    The ``f`` of a continuous-time model also evaluates the angles at ``inst->x``, the
    state at the start of the RK4 substep (the runtime integrates from there), and takes
    the sine and cosine of a stage's angle from those of that anchor by the angle-addition
    formulas (:data:`_TRIG_NEAR`): one ``sincos`` per angle and substep instead of four.

    ``c_name`` and ``wrapper`` rename the CasADi function and the wrapper (a zero-effect
    variant's); with ``n_guards`` the function's last output holds that many guards and
    the wrapper returns -1 when one is not finite (then the variant is not exact there).
    """
    name = iface.name
    wrapper = wrapper or f"eval_{which}"
    if which == "x0":
        lines = ["static int eval_x0(rt_instance *inst, const double *u, double *out)", "{",
                 "    inst->arg[0] = u;", "    inst->arg[1] = inst->p;"]
    else:
        lines = [f"static int {wrapper}(rt_instance *inst, const double *x, const double *u,"
                 " double dt, double *out)", "{",
                 "    inst->arg[0] = x;", "    inst->arg[1] = u;", "    inst->arg[2] = inst->p;"]
        if n_args >= 4:
            lines.append("    inst->arg[3] = inst->w;")
        if n_args >= 5:
            lines.append("    inst->arg[4] = &dt;")
        else:
            lines.append("    (void)dt;")
    fn = c_name or f"{name}_{which}"
    if split is not None:
        base, pre_off, angle_off = memo
        n = split.n_angles
        anchored = n and which == "f" and iface.continuous
        head = ["    double *memo = inst->wk + " + base + ";",
                f"    double *P = memo + {pre_off};"]
        if n:
            head.append(f"    double a[{n}], T[{2 * n}];")
        if anchored:
            head.append(f"    double a0[{n}], T0[2];")
        if split.n_pre:
            head += _pre_check(fn)
        lines[2:2] = head
        lines.append(f"    inst->arg[{n_args}] = P + 1;")
        if anchored:
            lines += ["    /* the angles at the start of the substep: the anchors */",
                      "    inst->arg[0] = inst->x;",
                      "    inst->res[0] = a0;",
                      f"    if ({fn}_targ(inst->arg, inst->res, inst->iw, inst->wk, 0))",
                      "        return 1;",
                      "    inst->arg[0] = x;"]
        if n:
            lines += ["    inst->res[0] = a;",
                      f"    if ({fn}_targ(inst->arg, inst->res, inst->iw, inst->wk, 0))",
                      "        return 1;"]
            for k, off in enumerate(angle_off):
                if anchored:
                    lines += [f"    trig(memo + {off}, a0[{k}], T0);",
                              f"    trig_near(a0[{k}], T0, a[{k}], T + {2 * k});"]
                else:
                    lines.append(f"    trig(memo + {off}, a[{k}], T + {2 * k});")
        lines.append(f"    inst->arg[{n_args + 1}] = T;" if n else
                     f"    inst->arg[{n_args + 1}] = NULL;")
        fn += "_core"
    if n_guards is not None:
        finite = " && ".join(f"isfinite(g[{k}])" for k in range(n_guards)) or "1"
        lines[2:2] = [f"    double g[{max(n_guards, 1)}];"]
        lines += ["    inst->res[0] = out;", "    inst->res[1] = g;",
                  f"    if ({fn}(inst->arg, inst->res, inst->iw, inst->wk, 0))",
                  "        return 1;",
                  f"    return {finite} ? 0 : -1;", "}"]
        return "\n".join(lines)
    lines += ["    inst->res[0] = out;",
              f"    return {fn}(inst->arg, inst->res, inst->iw, inst->wk, 0);", "}"]
    return "\n".join(lines)


def _zero_effects(iface, variant, base, offset):
    """``zero_effects`` and the ``eval_f``/``eval_h`` that dispatch to the variants.

    The test of the parameters runs once per parameter version (its result is memoized
    at ``offset`` doubles into the memo); the variants are used in step mode only (where
    the runtime has checked the states finite) and without an input delay (the inputs are
    then the finite values set)."""
    # without an input delay: the runtime checks the inputs finite, but an interpolation
    # between two finite inputs next to the largest double can round to an infinity
    delay = [iface.parameter_index(iface.spec.delay)] if iface.spec.delay else []
    tests = [f"p[{i}] == 0.0" for i in variant.switches + tuple(delay)] + \
        [f"!(p[{i}] == 0.0 && signbit(p[{i}]))" for i in variant.others if i not in delay]
    lines = ["/* the effects the switches turn off cost nothing while they are all 0: the",
             " * variants of f and h without them give the same doubles (docs/fmus.md,",
             ' * "Zero-effect variants"); the other parameters must not be -0.0 there */',
             "static inline int zero_effects(rt_instance *inst)", "{",
             f"    double *memo = inst->wk + {base} + {offset};",
             "    const double *p = inst->p;",
             "    if (memo[0] != (double)inst->p_version) {",
             "        memo[1] = (" + "\n                   && ".join(tests) + ") ? 1.0 : 0.0;",
             "        memo[0] = (double)inst->p_version;", "    }",
             "    return memo[1] != 0.0 && inst->dyn.mode == RT_STEP;", "}"]
    for which in ("f", "h"):
        lines += ["", f"static int eval_{which}(rt_instance *inst, const double *x, "
                  "const double *u, double dt, double *out)", "{",
                  "    if (zero_effects(inst)) {",
                  f"        int status = eval_{which}z(inst, x, u, dt, out);",
                  "        if (status >= 0)", "            return status;", "    }",
                  f"    return eval_{which}_full(inst, x, u, dt, out);", "}"]
    return "\n".join(lines)


def _substep_call(iface, n_args, split=None, memo=None):
    """Wrapper of :func:`rk4_substep`'s function: the runtime's ``substep`` hook.

    It takes the parameter terms from their memo as :func:`_call` does, evaluates the
    angles at ``x`` (the anchors) and their memoized sines and cosines, and calls
    ``<model>_f_rk4``; -1 (integrate with ``f``) when that function's ``ok`` is 0.
    """
    fn = f"{iface.name}_f"
    lines = ["static int substep(rt_instance *inst, const double *x, const double *u, "
             "double dt, double *k, double *x_next)", "{", "    double ok;"]
    args = ["    inst->arg[0] = x;", "    inst->arg[1] = u;", "    inst->arg[2] = inst->p;"]
    if n_args >= 4:
        args.append("    inst->arg[3] = inst->w;")
    if n_args >= 5:
        args.append("    inst->arg[4] = &dt;")
    tail = []
    if split is None:
        lines += args
        if n_args < 5:
            lines.append(f"    inst->arg[{n_args}] = &dt;")
    else:
        base, pre_off, angle_off = memo
        n = split.n_angles
        lines += [f"    double *memo = inst->wk + {base};",
                  f"    double *P = memo + {pre_off};",
                  f"    double a0[{max(n, 1)}], A[{max(3 * n, 1)}];"]
        if split.n_pre:
            lines += _pre_check(fn)
        lines += args
        lines.append(f"    inst->arg[{n_args}] = P + 1;")
        if n:
            lines += ["    /* the anchors: the angles at x and their sines and cosines */",
                      "    inst->res[0] = a0;",
                      f"    if ({fn}_targ(inst->arg, inst->res, inst->iw, inst->wk, 0))",
                      "        return 1;"]
            for j, off in enumerate(angle_off):
                lines += [f"    A[{3 * j}] = a0[{j}];",
                          f"    trig(memo + {off}, a0[{j}], A + {3 * j + 1});"]
            # sin(-0.0) = -0.0: the Taylor formulas at d = 0 give +0.0 there, trig_near -0.0
            zero = " || ".join(f"(A[{3 * j + 1}] == 0.0 && signbit(A[{3 * j + 1}]))"
                               for j in range(n))
            lines += [f"    if ({zero})", "        return -1;"]
        lines.append(f"    inst->arg[{n_args + 1}] = A;")
        if n_args < 5:
            lines.append(f"    inst->arg[{n_args + 2}] = &dt;")
    lines += ["    inst->res[0] = k;", "    inst->res[1] = x_next;", "    inst->res[2] = &ok;",
              f"    if ({fn}_rk4(inst->arg, inst->res, inst->iw, inst->wk, 0))",
              "        return 1;",
              "    return ok != 0.0 ? 0 : -1;", "}"]
    return "\n".join(lines)


def _pre_check(fn):
    """Lines that recompute the parameter terms ``P`` when the parameters changed."""
    return ["    if (P[0] != (double)inst->p_version) {",
            "        inst->arg[0] = inst->p;",
            "        inst->res[0] = P + 1;",
            f"        if ({fn}_pre(inst->arg, inst->res, inst->iw, inst->wk, 0))",
            "            return 1;",
            "        P[0] = (double)inst->p_version;",
            "    }"]


#: the memoized sine and cosine of the split equations (see the module docstring)
_TRIG = """\
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline void trig(double *memo, double a, double *out)
{
    /* the memo holds (angle, sin, cos), from the start (init_work: +0.0, +0.0, 1.0, the
     * C library's values at +0.0); equal bits give equal values (a bitwise test: -0.0 ==
     * 0.0 but sin(-0.0) is -0.0) */
    uint64_t bits, seen;
    memcpy(&bits, &a, sizeof bits);
    memcpy(&seen, &memo[0], sizeof seen);
    if (bits == seen) {
        out[0] = memo[1];
        out[1] = memo[2];
        return;
    }
    /* both: the compiler merges them into one sincos call */
    out[0] = sin(a);
    out[1] = cos(a);
    memo[0] = a;
    memo[1] = out[0];
    memo[2] = out[1];
}"""

#: sine and cosine of an RK4 stage's angle from those of its anchor (see :func:`_call`)
_TRIG_NEAR = """\
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline void trig_near(double a0, const double *T0, double a, double *out)
{
    /* sin(a0 + d) = s0 + (c0 sin d + s0 (cos d - 1)), cos(a0 + d) = c0 + (c0 (cos d - 1)
     * - s0 sin d), with the Taylor series of sin d and cos d - 1: for |d| <= 2^-6 the
     * first neglected terms are below 2^-60 relative, so the result is within about one
     * unit in the last place of the C library's (which computes the anchor). Farther
     * away, or not finite: the C library. */
    uint64_t bits, bits0;
    double d = a - a0;
    memcpy(&bits, &a, sizeof bits);
    memcpy(&bits0, &a0, sizeof bits0);
    if (bits == bits0) {
        out[0] = T0[0];
        out[1] = T0[1];
    } else if (fabs(d) <= 0.015625) {
        double z = d * d;
        double sd = d + d * (z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0))));
        double cm1 = z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0))));
        out[0] = T0[0] + (T0[1] * sd + T0[0] * cm1);
        out[1] = T0[1] + (T0[1] * cm1 - T0[0] * sd);
    } else {
        out[0] = sin(a);
        out[1] = cos(a);
    }
}"""


def _noise_active(iface):
    """``noise_active``: 1 unless every noise sample is scaled by a parameter that is 0
    (the spec's ``noise_scales``); None when the spec declares no scales."""
    spec = iface.spec
    if not spec.noise or not spec.noise_scales:
        return None
    if len(spec.noise_scales) != len(spec.noise):
        raise ValueError(f"model {spec.name}: noise_scales names {len(spec.noise_scales)} "
                         f"parameters, expected one per noise variable ({len(spec.noise)})")
    tests = " || ".join(f"inst->p[{iface.parameter_index(name)}] != 0.0"
                        for name in dict.fromkeys(spec.noise_scales))
    return "\n".join([
        "/* the noise samples change nothing while their scales are 0: no draws then */",
        "static int noise_active(const rt_instance *inst)", "{",
        f"    return {tests};", "}"])


def _variables(iface):
    """The value-reference table ``vars`` (``rt_var`` per value reference, see
    ``fmus/runtime/runtime.h``): what each names, so that the runtime's getters and setters
    index it instead of calling a switch per value."""
    rows = {0: ("RT_TIME", "RT_REAL", 0, "time")}
    for v in iface.variables:
        if v.type == "Real":
            kind = {"input": "RT_INPUT", "output": "RT_OUTPUT"}.get(v.causality, "RT_PARAMETER")
        else:
            kind = "RT_OUTPUT" if v.causality == "output" else "RT_PARAMETER"
        rows[v.vr] = (kind, "RT_INTEGER" if v.type == "Integer" else "RT_REAL", v.index, v.name)
    lines = ["static const rt_var vars[] = {"]
    lines += [f"    [{vr}] = {{{kind}, {type_}, {i}}}, /* {name} */"
              for vr, (kind, type_, i, name) in sorted(rows.items())]
    lines.append("};")
    return "\n".join(lines), max(rows) + 1


def generate_model(iface, token):
    """``model.c``: the model table, accessors and equation calls.

    Parameters
    ----------
    iface : FmuInterface
    token : str
        GUID / instantiation token, checked at instantiation.
    """
    spec, name = iface.spec, iface.name
    compiled = compiled_functions(iface)
    fns = {k: fn for k, (fn, _) in compiled.items()}
    n_args = fns["f"].n_in()
    params = iface.parameters
    choices, rows = [], []
    for i, p in enumerate(params):
        ch = "NULL"
        if p.choices:
            choices.append(_array(f"choices_{i}", p.choices))
            ch = f"choices_{i}"
        rows.append("    {{{}, {}, {}, {}, {}, {}, {}, {}, {}}},".format(
            _c_string(p.name), iface.variable(p.name).vr,
            "RT_INTEGER" if p.type == "Integer" else "RT_REAL",
            int(p.min is not None), int(p.max is not None),
            _c_double(p.min if p.min is not None else 0.0),
            _c_double(p.max if p.max is not None else 0.0),
            len(p.choices or ()), ch))
    c_names = []
    for k, (_, split) in compiled.items():
        c_names += [f"{name}_{k}_{part}" for part in ("pre", "targ", "core")] if split \
            else [f"{name}_{k}"]
    if iface.continuous:
        c_names.append(f"{name}_f_rk4")
    variant = variant_functions(iface)
    for k, (_, split, _) in (variant.functions.items() if variant else ()):
        c_names += [f"{name}_{k}z_{part}" for part in ("pre", "core")] if split \
            else [f"{name}_{k}z"]

    def size(kind):
        expr = "0"
        for c in c_names:
            expr = f"RT_MAX({c}_SZ_{kind}, {expr})"
        return expr

    pre_off, angle_off, n_memo = _memo_layout(compiled)
    memos = sorted({off for offs in angle_off.values() for off in offs})
    init_work = "\n".join(
        ["/* every angle memo holds a true (angle, sin, cos) from the start: +0.0's */",
         "static void init_work(rt_instance *inst)", "{",
         f"    double *memo = inst->wk + {size('W')};"] +
        [f"    memo[{off}] = 0.0; memo[{off + 1}] = 0.0; memo[{off + 2}] = 1.0;"
         for off in memos] + ["}"]) if memos else ""
    noise = _noise_active(iface)
    variables, n_vars = _variables(iface)
    memo = {k: (size("W"), pre_off[k], angle_off[k]) for k in pre_off}
    variant_code = ""
    if variant:
        # the variants' parameter terms, then (version, result) of zero_effects
        calls = []
        for k, (fn, split, n_guards) in variant.functions.items():
            vmemo = None
            if split is not None:
                vmemo, n_memo = (size("W"), n_memo, []), n_memo + split.n_pre + 1
            calls.append(_call(iface, k, n_args, split, vmemo, c_name=f"{name}_{k}z",
                               wrapper=f"eval_{k}z", n_guards=n_guards))
        variant_code = "\n\n".join(calls + [_zero_effects(iface, variant, size("W"), n_memo)])
        n_memo += 2
    full = "_full" if variant else ""

    parts = [
        f"/* {name}: generated by toolbox.fmi from fmus/{name}/model.toml and the model's",
        " * CasADi equations. Do not edit: regenerate with `tics fmu build`. */",
        "/* system headers first: their declarations must keep default visibility */",
        "#include <limits.h>",
        "#include <math.h>",
        "#include <stddef.h>",
        "#include <stdint.h>",
        "#include <stdio.h>",
        "#include <stdlib.h>",
        "#include <string.h>",
        "",
        "/* the equations are internal: hidden whatever flags another build system uses */",
        "#define CASADI_SYMBOL_EXPORT",
        "#if defined(__GNUC__) && !defined(_WIN32)",
        "#pragma GCC visibility push(hidden)",
        "#endif",
        f'#include "{name}_eq.c"',
        f'#include "{name}_eq.h"',
        "#if defined(__GNUC__) && !defined(_WIN32)",
        "#pragma GCC visibility pop",
        "#endif",
        "",
        '#include "runtime.h"',
        "",
        "#define RT_MAX(a, b) ((a) > (b) ? (a) : (b))",
        "",
        _array("x_start", [v.start for v in spec.states]),
        _array("u_start", [v.start for v in spec.inputs]),
        _array("p_start", [v.start for v in params]),
        *choices,
        "static const rt_param_info params[] = {",
        *rows,
        "};",
        "",
        _TRIG if any(split and split.n_angles for _, split in compiled.values()) else "",
        "",
        _TRIG_NEAR if iface.continuous and compiled["f"][1] and compiled["f"][1].n_angles
        else "",
        "",
        _call(iface, "f", n_args, compiled["f"][1], memo.get("f"), wrapper=f"eval_f{full}"),
        "",
        _call(iface, "h", n_args, compiled["h"][1], memo.get("h"), wrapper=f"eval_h{full}"),
        "",
        variant_code,
        "",
        _call(iface, "x0", 2) if "x0" in fns else "",
        "",
        _substep_call(iface, n_args, compiled["f"][1], memo.get("f")) if iface.continuous
        else "",
        "",
        noise or "",
        "",
        init_work,
        "",
        variables,
        "",
        "const rt_model rt_model_info = {",
        f"    {_c_string(name)}, {_c_string(token)},",
        f"    {int(iface.continuous)}, {len(spec.states)}, {len(spec.inputs)}, "
        f"{len(spec.outputs)}, {len(params)}, {len(spec.noise)},",
        "    x_start, u_start, p_start, params,",
        f"    {iface.parameter_index('n_substeps' if iface.continuous else None)}, "
        f"{iface.parameter_index(spec.delay)}, {iface.parameter_index(spec.seed)}, "
        f"{int('x0' in fns)},",
        f"    eval_f, eval_h, {'eval_x0' if 'x0' in fns else 'NULL'},",
        f"    vars, {n_vars},",
        f"    {size('ARG')}, {size('RES')},",
        f"    {size('IW')}, {size('W')} + {n_memo},",
        f"    {'noise_active' if noise else 'NULL'},",
        f"    {'substep' if iface.continuous else 'NULL'},",
        f"    {'init_work' if memos else 'NULL'}",
        "};",
        "",
    ]
    return "\n".join(parts)


def runtime_sources(fmi):
    """The runtime files an FMI ``fmi`` ("2" or "3") build needs: name -> text."""
    files = RUNTIME_HEADERS + RUNTIME_SOURCES[fmi]
    return {f: (RUNTIME_DIR / f).read_text() for f in files}


def compiled_sources(fmi):
    """Translation units, in compile order (``<model>_eq.c`` is included by model.c)."""
    return RUNTIME_SOURCES[fmi] + ("model.c",)
