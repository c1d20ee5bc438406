"""A CasADi SX function evaluated over many points at once: compiled C, or numpy.

CasADi's ``Function.map`` runs the function's instruction list once per point in its
virtual machine; over 10^5 configurations that costs far more than the arithmetic.
:class:`BatchFunction` evaluates the same instruction list over all the points in one of
these ways (nothing is specific to a robot: any SX function, for instance the Jacobian of a
design's ``expressions`` kinematics, goes through the same path):

compiled C (``backend="c"``, the default when a C compiler is available)
    CasADi's ``CodeGenerator`` writes the function as C (:func:`toolbox.fmi.ccode.generate_c`,
    without the NULL tests of the argument pointers, which a loop that passes every pointer
    does not need), followed by a loop over the points (:func:`loop_source`). gcc builds it
    with the FMUs' flags (``-O2``, no fast-math, no floating-point contraction: IEEE
    arithmetic, operations in CasADi's order) into a shared object in ``batch/`` of the build
    cache (:func:`compiled_library`, reused under the FMU build's integrity rules), and one
    ctypes call evaluates every point, reading the inputs from and writing the outputs into
    the numpy arrays in place.

    By default the function is split around its sines and cosines (:func:`split_trig`):
    for a block of points the loop computes their angles, then all the sines and cosines of
    the block with glibc's vector functions (libmvec, four per call with AVX2, checked at run
    time), then the rest. Sines and cosines are most of the work in kinematics (a scalar
    ``sin`` costs about 10 ns, some 30 multiplications) and the vector ones take about an
    eighth of that; they are within 4 units in the last place of the scalar ones (glibc's
    manual), so the results may differ from CasADi's evaluation in the last bits (about
    1e-15 relative for the Phantom's sigmas). ``exact=True`` keeps the C library's scalar
    functions, point by point: then the results are CasADi's own evaluation's, bit for bit
    (the tests check every operation).
numpy (``backend="numpy"``, the fallback without a C compiler)
    Each instruction becomes one numpy ufunc call on a *chunk* of points (the chunk keeps the
    work vectors in the processor's cache). The same operations with the same operands in
    the same order, so results agree with CasADi's evaluation to the rounding of the
    elementary functions (numpy's ``erf``, ``tanh`` .. may differ from the C library's in the
    last bit).
"""

import ctypes
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.errors import UserError
from toolbox.resources import cache_dir

#: points per chunk: long enough that numpy's per-call overhead (about a microsecond) is
#: small against the arithmetic, short enough that the work vectors (64 kB each) stay in the
#: processor's cache
CHUNK = 8192


def _if_else_zero(c, x, out):
    # CasADi's c ? x : 0 (0 also where x is inf or nan); out may alias c or x
    out[...] = np.where(c != 0, x, 0.0)
    return out


def _logical(fn):
    def op(*args, out):
        out[...] = fn(*[a != 0 for a in args])
        return out
    return op


def _compare(fn):
    def op(a, b, out):
        out[...] = fn(a, b)
        return out
    return op


def _special(name):
    def op(a, out):
        import scipy.special

        return getattr(scipy.special, name)(a, out=out)
    return op


def _ASSIGN(a, out):
    out[...] = a
    return out


#: CasADi operation -> numpy function(*inputs, out=)
_OPS = {
    ca.OP_ASSIGN: _ASSIGN,
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_NEG: np.negative, ca.OP_EXP: np.exp, ca.OP_LOG: np.log, ca.OP_POW: np.power,
    ca.OP_CONSTPOW: np.power, ca.OP_SQRT: np.sqrt,
    ca.OP_SQ: lambda a, out: np.multiply(a, a, out=out),
    ca.OP_TWICE: lambda a, out: np.add(a, a, out=out),
    ca.OP_SIN: np.sin, ca.OP_COS: np.cos, ca.OP_TAN: np.tan, ca.OP_ASIN: np.arcsin,
    ca.OP_ACOS: np.arccos, ca.OP_ATAN: np.arctan,
    ca.OP_LT: _compare(np.less), ca.OP_LE: _compare(np.less_equal),
    ca.OP_EQ: _compare(np.equal), ca.OP_NE: _compare(np.not_equal),
    ca.OP_NOT: _logical(np.logical_not), ca.OP_AND: _logical(np.logical_and),
    ca.OP_OR: _logical(np.logical_or),
    ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil, ca.OP_FMOD: np.fmod, ca.OP_FABS: np.fabs,
    ca.OP_SIGN: np.sign, ca.OP_COPYSIGN: np.copysign, ca.OP_IF_ELSE_ZERO: _if_else_zero,
    ca.OP_ERF: _special("erf"), ca.OP_ERFINV: _special("erfinv"),
    ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax,
    ca.OP_INV: lambda a, out: np.divide(1.0, a, out=out),
    ca.OP_SINH: np.sinh, ca.OP_COSH: np.cosh, ca.OP_TANH: np.tanh, ca.OP_ASINH: np.arcsinh,
    ca.OP_ACOSH: np.arccosh, ca.OP_ATANH: np.arctanh, ca.OP_ATAN2: np.arctan2,
    ca.OP_LOG1P: np.log1p, ca.OP_EXPM1: np.expm1, ca.OP_HYPOT: np.hypot,
}


#: the exported C entry points of a compiled batch (see :func:`loop_source`)
ENTRY, VECTOR_ENTRY = "tics_batch", "tics_batch_vector_trig"

#: points per block of the vector loop, at most (its angle arrays live on the stack)
BLOCK = 256

_HEAD = """
/* The loop over points of toolbox.analysis.batch: input i of point k is read at
   in[i] + k * in_step[i], output j written at out[j] + k * out_step[j] (a step of 0 gives
   every point the same input). Returns 0, or 1 when the function failed at a point. */
"""

#: the batch entry's signature and CasADi's work arrays, shared by both loops
_ENTRY = """
__attribute__((visibility("default")))
int {entry}(long n, const casadi_real* const* in, const long* in_step,
            casadi_real* const* out, const long* out_step) {{
    const casadi_real* arg[{sz_arg}];
    casadi_real* res[{sz_res}];
    casadi_int iw[{sz_iw}];
    casadi_real w[{sz_w}];
"""

_SCALAR = """
__attribute__((visibility("default")))
int {vector_entry}(void) {{
    return 0;
}}
""" + _ENTRY + """    long k;
    int i;

    for (i = 0; i < {sz_arg}; i++) arg[i] = 0;
    for (i = 0; i < {sz_res}; i++) res[i] = 0;
    for (k = 0; k < n; k++) {{
        for (i = 0; i < {n_in}; i++) arg[i] = in[i] + k * in_step[i];
        for (i = 0; i < {n_out}; i++) res[i] = out[i] + k * out_step[i];
        if ({name}(arg, res, iw, w, 0)) return 1;
    }}
    return 0;
}}
"""

_VECTOR = """
/* Blocks of points in three passes: the angles of every sine and cosine (tics_angles), the
   sines and cosines of the whole block (glibc's vector functions of its vector ABI, libmvec,
   four at a time, when the processor has AVX2; the scalar ones otherwise), and the rest of
   the function (tics_core, which takes the sines and cosines as two more inputs). Every
   angle goes through the same four-lane function, padded with zeros, so a point's result
   does not depend on its place in the block. */
#include <string.h>

#define N_SIN {n_sin}
#define N_COS {n_cos}
#define BLOCK {block}
/* room for the padding of each array to a multiple of four */
#define PAD 4

/* four doubles in one AVX register, the argument and result of the vector functions */
typedef double tics_v4 __attribute__((vector_size(32)));
__attribute__((target("avx2"))) tics_v4 _ZGVdN4v_sin(tics_v4 x);
__attribute__((target("avx2"))) tics_v4 _ZGVdN4v_cos(tics_v4 x);

__attribute__((target("avx2")))
static void trig_avx2(double* a, double* s, long n_s, double* c, long n_c) {{
    tics_v4 x;
    long j;

    for (j = n_s; j % 4; j++) a[j] = 0.0;
    for (j = 0; j < n_s; j += 4) {{
        memcpy(&x, a + j, sizeof x);
        x = _ZGVdN4v_sin(x);
        memcpy(s + j, &x, sizeof x);
    }}
    a += n_s + PAD;
    for (j = n_c; j % 4; j++) a[j] = 0.0;
    for (j = 0; j < n_c; j += 4) {{
        memcpy(&x, a + j, sizeof x);
        x = _ZGVdN4v_cos(x);
        memcpy(c + j, &x, sizeof x);
    }}
}}

static void trig_scalar(double* a, double* s, long n_s, double* c, long n_c) {{
    long j;

    for (j = 0; j < n_s; j++) s[j] = sin(a[j]);
    a += n_s + PAD;
    for (j = 0; j < n_c; j++) c[j] = cos(a[j]);
}}

static int vector_trig(void) {{
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2");
}}

__attribute__((visibility("default")))
int {vector_entry}(void) {{
    return vector_trig();
}}
""" + _ENTRY + """    /* per block: the angles of the sines (point after point), PAD, those of the cosines */
    casadi_real angle[BLOCK * (N_SIN + N_COS) + 2 * PAD], sine[BLOCK * N_SIN + PAD],
        cosine[BLOCK * N_COS + PAD];
    int vector = vector_trig();
    long k0, k, m;
    int i;

    for (i = 0; i < {sz_arg}; i++) arg[i] = 0;
    for (i = 0; i < {sz_res}; i++) res[i] = 0;
    for (k0 = 0; k0 < n; k0 += BLOCK) {{
        m = n - k0 < BLOCK ? n - k0 : BLOCK;
        for (k = 0; k < m; k++) {{
            for (i = 0; i < {n_in}; i++) arg[i] = in[i] + (k0 + k) * in_step[i];
            res[0] = angle + k * N_SIN;
            res[1] = angle + m * N_SIN + PAD + k * N_COS;
            if (tics_angles(arg, res, iw, w, 0)) return 1;
        }}
        if (vector) trig_avx2(angle, sine, m * N_SIN, cosine, m * N_COS);
        else trig_scalar(angle, sine, m * N_SIN, cosine, m * N_COS);
        for (k = 0; k < m; k++) {{
            for (i = 0; i < {n_in}; i++) arg[i] = in[i] + (k0 + k) * in_step[i];
            arg[{n_in}] = sine + k * N_SIN;
            arg[{n_in} + 1] = cosine + k * N_COS;
            for (i = 0; i < {n_out}; i++) res[i] = out[i] + (k0 + k) * out_step[i];
            if (tics_core(arg, res, iw, w, 0)) return 1;
        }}
    }}
    return 0;
}}
"""


def split_trig(fn):
    """``fn`` in two parts around its sines and cosines.

    The instruction list is replayed with every ``sin(a)`` / ``cos(a)`` (of an angle ``a``
    that needs no other sine or cosine) replaced by a symbol: ``tics_angles`` maps the
    inputs to the distinct angles of the sines and of the cosines, ``tics_core`` maps the
    inputs, the sines and the cosines to the outputs. Every other operation is kept, with
    the same operands.

    Parameters
    ----------
    fn : casadi.Function
        An SX function.

    Returns
    -------
    tuple or None
        ``(angles, core, n_sin, n_cos)``, or None when ``fn`` has no such sine or cosine.
    """
    ins = fn.sx_in()
    outs = [ca.SX.zeros(fn.sparsity_out(i)) for i in range(fn.n_out())]
    work = {}
    # per function (sin, cos): angle hash -> index, the angles, their symbols
    index, angles, symbols = ({}, {}), ([], []), ([], [])
    for i in range(fn.n_instructions()):
        op = fn.instruction_id(i)
        out, inp = fn.instruction_output(i), fn.instruction_input(i)
        if op == ca.OP_INPUT:
            work[out[0]] = ins[inp[0]].nz[inp[1]]
        elif op == ca.OP_OUTPUT:
            outs[out[0]].nz[out[1]] = work[inp[0]]
        elif op == ca.OP_CONST:
            work[out[0]] = ca.SX(fn.instruction_constant(i))
        elif op in (ca.OP_SIN, ca.OP_COS) and not _depends(work[inp[0]], symbols):
            t, a = (0 if op == ca.OP_SIN else 1), work[inp[0]]
            k = index[t].setdefault(a.element_hash(), len(angles[t]))
            if k == len(angles[t]):
                angles[t].append(a)
                symbols[t].append(ca.SX.sym(f"{'sc'[t]}{k}"))
            work[out[0]] = symbols[t][k]
        else:
            e = [work[j] for j in inp]
            work[out[0]] = ca.SX.unary(op, *e) if len(e) == 1 else ca.SX.binary(op, *e)
    if not angles[0] and not angles[1]:
        return None
    sines, cosines = ca.vertcat(*symbols[0]), ca.vertcat(*symbols[1])
    angle_fn = ca.Function("tics_angles", ins, [ca.vertcat(*angles[0]), ca.vertcat(*angles[1])])
    core = ca.Function("tics_core", [*ins, sines, cosines], outs)
    return angle_fn, core, len(angles[0]), len(angles[1])


def _depends(expression, symbols):
    found = [s for group in symbols for s in group]
    return bool(found) and ca.depends_on(expression, ca.vertcat(*found))


def _sizes(*fns):
    """Work array sizes enough for each of ``fns`` (C has no arrays of length 0)."""
    return {k: max(1, *(int(getattr(f, k)()) for f in fns))
            for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}


def loop_source(fn, vector_trig=False):
    """C source evaluating an SX function at many points.

    CasADi's generated code (without the NULL tests of the argument pointers: the loop
    passes every one) and the exported loop :data:`ENTRY`::

        int tics_batch(long n, const double* const* in, const long* in_step,
                       double* const* out, const long* out_step);

    and :data:`VECTOR_ENTRY` (``int tics_batch_vector_trig(void)``: whether the sines and
    cosines are glibc's vector functions on this processor).

    Parameters
    ----------
    fn : casadi.Function
        An SX function.
    vector_trig : bool, optional
        Split ``fn`` around its sines and cosines (:func:`split_trig`) and evaluate them
        for blocks of points with glibc's vector functions (link ``-lmvec``). Without
        sines or cosines, or when False (default), the function is evaluated point by
        point as generated.

    Returns
    -------
    str
    """
    from toolbox.fmi.ccode import generate_c

    parts = split_trig(fn) if vector_trig else None
    names = {"entry": ENTRY, "vector_entry": VECTOR_ENTRY, "n_in": fn.n_in(),
             "n_out": fn.n_out()}
    if parts is None:
        code = generate_c([fn], "batch", "tics_batch_", checked=False)["batch.c"]
        return code + _HEAD + _SCALAR.format(name=fn.name(), **names, **_sizes(fn))
    angle_fn, core, n_sin, n_cos = parts
    code = generate_c([angle_fn, core], "batch", "tics_batch_", checked=False)["batch.c"]
    # the angle arrays hold BLOCK points of every angle on the stack: fewer points per
    # block for functions with many angles
    block = max(1, min(BLOCK, 8192 // (n_sin + n_cos)))
    return code + _HEAD + _VECTOR.format(n_sin=n_sin, n_cos=n_cos, block=block, **names,
                                         **_sizes(angle_fn, core))


def compiled_library(fn, folder=None, vector_trig=True):
    """The shared object of :func:`loop_source` for ``fn``, compiled unless cached.

    The file is ``<name>-<hash>.so`` in ``folder`` (default ``batch/`` in the build cache,
    :func:`toolbox.resources.cache_dir`), the hash that of the source and the compiler
    command (:mod:`toolbox.fmi.build`'s flags); next to it ``<file>.sha256`` records the
    build hash and the binary's SHA-256. A cached file is used only when both match;
    otherwise it is rebuilt (written atomically, so a killed build leaves no half file):
    :func:`toolbox.fmi.compiled.shared_object`.

    Parameters
    ----------
    fn : casadi.Function
        An SX function.
    folder : str or path, optional
    vector_trig : bool, optional
        Try the vector sines and cosines first (see :func:`loop_source`); when that build
        fails (no libmvec, a compiler without AVX2 support), build the point-by-point loop.

    Returns
    -------
    toolbox.fmi.build.BuildResult

    Raises
    ------
    UserError
        No C compiler, or the compilation failed (with the compiler's message).
    """
    from toolbox.fmi.build import CFLAGS
    from toolbox.fmi.compiled import shared_object

    t0 = time.perf_counter()
    folder = Path(folder) if folder is not None else cache_dir("batch")
    variants = [True, False] if vector_trig else [False]
    for vector in variants:
        try:
            built = shared_object(fn.name(), loop_source(fn, vector), folder, CFLAGS,
                                  ["-lmvec", "-lm"] if vector else ["-lm"],
                                  what=f"the batch evaluation of {fn.name()!r}")
        except UserError:
            if vector == variants[-1]:
                raise
            continue
        return type(built)(built.path, built.rebuilt, time.perf_counter() - t0)


_P_DOUBLE, _P_LONG = ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_long)


def _load(library):
    lib = ctypes.CDLL(str(library))
    entry = getattr(lib, ENTRY)
    entry.argtypes = [ctypes.c_long, _P_DOUBLE, _P_LONG, _P_DOUBLE, _P_LONG]
    entry.restype = ctypes.c_int
    vector = getattr(lib, VECTOR_ENTRY)
    vector.argtypes, vector.restype = [], ctypes.c_int
    return lib, entry, bool(vector())


BACKENDS = ("c", "numpy")


class BatchFunction:
    """Evaluate a CasADi function at many points, compiled or with numpy.

    Parameters
    ----------
    fn : casadi.Function
        An SX function (an MX function is expanded to SX first).
    chunk : int, optional
        Points per chunk of the numpy evaluation (default :data:`CHUNK`).
    backend : {None, "c", "numpy"}, optional
        ``"c"``: compile (:func:`compiled_library`); ``"numpy"``: the numpy evaluation;
        None (default): ``"c"`` when a C compiler is available, otherwise ``"numpy"``
        (a compiler that fails also falls back, with a warning).
    exact : bool, optional
        Compiled, evaluate the sines and cosines with the C library's scalar functions,
        so that the results are CasADi's own evaluation's to the bit. Default False: glibc's
        vector sine and cosine when the processor has AVX2 (see :attr:`vector_trig`).

    Attributes
    ----------
    backend : str
        The evaluation in use, ``"c"`` or ``"numpy"``.
    vector_trig : bool
        Whether the sines and cosines are glibc's vector functions (libmvec, within 4 units
        in the last place of the scalar ones per glibc's manual, so the results may differ
        from CasADi's evaluation in their last bits); False for exact evaluation, numpy, a
        function without sines or cosines, or a processor without AVX2.
    build : toolbox.fmi.build.BuildResult or None
        The compiled library, whether it was compiled now and the seconds the build (or
        the cache check) took; None for numpy.
    fallback : str or None
        Why ``backend`` is numpy although C was allowed (no compiler, a failed build).

    Raises
    ------
    ValueError
        ``fn`` is not an SX or MX function, ``backend`` is unknown, or (numpy) ``fn`` uses
        an operation numpy has no exact counterpart for (the error names it).
    UserError
        ``backend="c"`` without a C compiler, or its compilation failed.
    """

    def __init__(self, fn, chunk=CHUNK, backend=None, exact=False):
        if fn.is_a("MXFunction"):
            fn = fn.expand()
        if not fn.is_a("SXFunction"):
            raise ValueError(f"fn: expected a CasADi SX (or MX) function, found {fn.class_name()}")
        if backend not in (None, *BACKENDS):
            raise ValueError(f"backend: expected None, 'c' or 'numpy', found {backend!r}")
        self.fn, self.chunk = fn, max(1, int(chunk))
        self.build, self.fallback, self._entry, self.vector_trig = None, None, None, False
        if backend != "numpy":
            self._compile(backend == "c", exact)
        self.backend = "numpy" if self._entry is None else "c"
        if self.backend == "numpy":
            self.program = _program(fn)
            self.n_work = fn.sz_w()

    def _compile(self, required, exact):
        """Build and load the C evaluation; without it, record why (``required``: raise)."""
        from toolbox.fmi.build import _compiler

        try:
            _compiler()
        except UserError as exc:     # no compiler: numpy is the documented fallback
            if required:
                raise
            self.fallback = str(exc)
            return
        try:
            self.build = compiled_library(self.fn, vector_trig=not exact)
            self._lib, self._entry, self.vector_trig = _load(self.build.path)
        except (UserError, OSError) as exc:   # a compiler that fails, a library not loaded
            if required:
                raise
            self.build, self.fallback = None, str(exc)
            warnings.warn(f"batch evaluation of {self.fn.name()!r} falls back to numpy: "
                          f"{exc}", RuntimeWarning, stacklevel=3)

    def __call__(self, *args):
        """Evaluate at N points.

        Parameters
        ----------
        *args : array_like, shape (N, nnz_in_i) or (nnz_in_i,)
            One row of input nonzeros per point (CasADi's column-major order); a 1-D
            argument is the same at every point.

        Returns
        -------
        list of ndarray, shape (N, nnz_out_i)
            The output nonzeros per point.
        """
        values, n = self._arguments(args)
        outs = [np.empty((n, self.fn.nnz_out(i))) for i in range(self.fn.n_out())]
        if n == 0:
            return outs
        if self.backend == "c":
            self._call_c(values, outs, n)
        else:
            self._call_numpy(values, outs, n)
        return outs

    def _arguments(self, args):
        """The inputs as C-ordered float arrays, and the number of points."""
        fn = self.fn
        if len(args) != fn.n_in():
            raise ValueError(f"{fn.name()}: expected {fn.n_in()} arguments, found {len(args)}")
        values, sizes = [], set()
        for i, a in enumerate(args):
            a = np.ascontiguousarray(a, dtype=float)
            if a.ndim not in (1, 2) or a.shape[-1] != fn.nnz_in(i):
                raise ValueError(f"{fn.name()} input {fn.name_in(i)}: expected (N, "
                                 f"{fn.nnz_in(i)}) values, found shape {a.shape}")
            if a.ndim == 2:
                sizes.add(a.shape[0])
            values.append(a)
        if len(sizes) > 1:
            raise ValueError(f"{fn.name()}: inputs have different numbers of points "
                             f"{sorted(sizes)}")
        return values, sizes.pop() if sizes else 1

    def _call_c(self, values, outs, n):
        # rows are contiguous: a point's input (output) nonzeros follow one another
        def pointers(arrays):
            return (ctypes.c_void_p * max(1, len(arrays)))(*[a.ctypes.data for a in arrays])

        def steps(arrays):
            return (ctypes.c_long * max(1, len(arrays)))(
                *[a.shape[1] if a.ndim == 2 else 0 for a in arrays])

        status = self._entry(n, pointers(values), steps(values), pointers(outs), steps(outs))
        if status != 0:
            raise RuntimeError(f"{self.fn.name()}: the compiled evaluation failed")

    def _call_numpy(self, values, outs, n):
        fn = self.fn
        width = min(self.chunk, n)
        # fixed buffers, so that the bound program serves every full chunk
        work = np.empty((max(1, self.n_work), width))
        ins = [np.empty((fn.nnz_in(i), width)) for i in range(fn.n_in())]
        res = [np.empty((fn.nnz_out(i), width)) for i in range(fn.n_out())]
        calls = self._bind(list(work), ins, res)
        for start in range(0, n, width):
            stop = min(n, start + width)
            if stop - start != width:          # the last, shorter chunk
                width = stop - start
                ins = [b[:, :width] for b in ins]
                res = [b[:, :width] for b in res]
                calls = self._bind(list(work[:, :width]), ins, res)
            # one column at a time: 1-D strided copies (numpy's 2-D transpose of a narrow
            # array is several times slower)
            for buf, a in zip(ins, values):
                for k in range(buf.shape[0]):
                    buf[k] = a[start:stop, k] if a.ndim == 2 else a[k]
            for f, operands, out in calls:
                f(*operands, out=out)
            for o, r in zip(outs, res):
                for k in range(r.shape[0]):
                    o[start:stop, k] = r[k]

    def _bind(self, rows, inputs, outs):
        """The numpy program on one chunk: ``(function, operands, out)`` per numpy call.

        A work slot that holds a constant is passed as a Python float (numpy's scalar
        loops) and one that holds an input as the input's row (no copy).
        """
        held = {}                  # slot -> float or input row, until overwritten
        calls = []
        for kind, slot, what in self.program:
            if kind == "const":
                held[slot] = what
            elif kind == "input":
                held[slot] = inputs[what[0]][what[1]]
            elif kind == "op":
                f, inp = what
                calls.append((f, [held.get(j, rows[j]) for j in inp], rows[slot]))
                held.pop(slot, None)
            else:
                calls.append((_ASSIGN, [held.get(what, rows[what])], outs[slot[0]][slot[1]]))
        return calls

    def dense(self, *args, index=0):
        """Output ``index`` as dense matrices, shape (N, rows, cols)."""
        values = self(*args)[index]
        sp = self.fn.sparsity_out(index)
        r, c = sp.get_triplet()
        out = np.zeros((values.shape[0], sp.size1(), sp.size2()))
        out[:, r, c] = values
        return out


def _program(fn):
    """The instruction list of an SX function as numpy steps ``(kind, slot, what)``."""
    names = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}
    program = []
    for i in range(fn.n_instructions()):
        op = fn.instruction_id(i)
        out, inp = fn.instruction_output(i), fn.instruction_input(i)
        if op == ca.OP_CONST:
            program.append(("const", out[0], fn.instruction_constant(i)))
        elif op == ca.OP_INPUT:
            program.append(("input", out[0], inp))
        elif op == ca.OP_OUTPUT:
            program.append(("output", out, inp[0]))
        elif op in _OPS:
            program.append(("op", out[0], (_OPS[op], inp)))
        else:
            raise ValueError(f"fn {fn.name()!r}: operation {names.get(op, op)} has no "
                             "numpy counterpart")
    return program
