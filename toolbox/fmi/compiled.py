"""Generated C built into cached shared objects, and CasADi functions called through them.

In-process evaluations that must give CasADi's own results, only faster than its virtual
machine, go through here: CasADi's code generator writes the C, the system's compiler builds
it with IEEE semantics kept (no fast-math, ``-ffp-contract=off``: every operation stays the
same double operation in the same order, so the bits are the virtual machine's), and the
shared object is kept in the build cache (:func:`toolbox.resources.cache_dir`) as
``<name>-<hash>.so``, the hash that of the source and the compiler command, with
``<file>.sha256`` next to it recording that hash and the binary's own SHA-256, as an FMU's
archive comment does (docs/reliability.md, "Build cache"). A cached file is loaded only when
both match; otherwise it is built again, atomically, so that a killed build leaves no half
file and a damaged one is never loaded.

* :func:`shared_object`: build (or find) one shared object;
* :class:`CFunction`: one generated function called on numpy arrays;
* :class:`Accumulator` / :func:`accumulator`: a step function ``(x, u_k, *c) -> (x_next,
  y_k)`` run over every sample of a record in one C loop (the compiled counterpart of
  CasADi's ``mapaccum``).
"""

import ctypes
import os
import tempfile
import time
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.errors import UserError
from toolbox.io import atomic_path, remove_stale_temporaries, write_text
from toolbox.resources import cache_dir

#: flags of the accumulated step functions: optimized, IEEE semantics kept
ACCUMULATE_FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-ffp-contract=off")


def _record_path(library):
    return library.with_name(library.name + ".sha256")


def cached_ok(library, digest):
    """Whether ``library`` is what the build of ``digest`` wrote (its record holds the
    build hash and the binary's own hash; a truncated or edited binary would crash the
    loader instead of failing a check)."""
    from toolbox.fmi.build import _comment

    try:
        return _record_path(library).read_text() == _comment(digest, library.read_bytes())
    except OSError:
        return False


def shared_object(name, source, folder, flags, libs=("-lm",), what=None, build=True,
                  key=None):
    """The shared object compiled from the C text ``source``, built unless cached.

    Parameters
    ----------
    name : str
        Stem of the file name (``<name>-<hash>.so``).
    source : str or callable
        The C translation unit, or a function returning it (called only to build, when
        ``key`` is given).
    folder : path
        Where the file and its record live (e.g. ``cache_dir("batch")``).
    flags : sequence of str
        Compiler flags (``-shared`` and ``-fPIC`` included).
    libs : sequence of str, optional
        Libraries, after the source on the command line.
    what : str, optional
        What is built, for the error message (default ``name``).
    build : bool, optional
        False: only a file already built is returned (None otherwise).
    key : str, optional
        Hashed instead of the source: a text that determines the source (e.g. the
        serialized CasADi functions and CasADi's version), cheaper to make than the
        generated code itself.

    Returns
    -------
    toolbox.fmi.build.BuildResult or None
        ``path`` the shared object, ``rebuilt`` whether this call compiled it; None when
        ``build`` is False and nothing valid is cached.

    Raises
    ------
    UserError
        No C compiler, or the compilation failed (with the compiler's message).
    """
    from toolbox.fmi.build import BuildResult, _build_hash, _comment, _compiler

    t0 = time.perf_counter()
    cc = _compiler()
    command = [cc, *flags]
    if key is None:
        text = source() if callable(source) else source
        hashed = {"source.c": text}
    else:
        text, hashed = None, {"key": key}
    digest = _build_hash(hashed, [*command, *libs])
    library = Path(folder) / f"{name}-{digest[:16]}.so"
    if cached_ok(library, digest):
        return BuildResult(library, False, time.perf_counter() - t0)
    if not build:
        return None
    if text is None:
        text = source() if callable(source) else source
    data = _compile(text, command, libs, library, what or name)
    with atomic_path(library) as tmp:
        tmp.write_bytes(data)
    write_text(_record_path(library), _comment(digest, data))
    return BuildResult(library, True, time.perf_counter() - t0)


def _compile(source, command, libs, library, what):
    """The binary compiled from ``source`` in a temporary folder next to ``library``."""
    from toolbox.fmi.build import run_compiler

    folder = library.parent
    folder.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(folder)        # left by builds that were killed
    with tempfile.TemporaryDirectory(prefix=f".{library.name}.{os.getpid()}.",
                                     suffix=".partial", dir=folder) as work:
        src = Path(work) / "source.c"
        src.write_text(source)
        binary = Path(work) / library.name
        run_compiler([*command, str(src), "-o", str(binary), *libs], f"compiling {what}")
        return binary.read_bytes()


def _work_sizes(lib, name):
    sizes = [ctypes.c_longlong() for _ in range(4)]
    getattr(lib, name + "_work")(*[ctypes.byref(v) for v in sizes])
    return [max(1, v.value) for v in sizes]


class CFunction:
    """A CasADi-generated C function called with numpy arrays (dense inputs and outputs,
    returned as arrays): no conversion through CasADi matrices per call.

    Parameters
    ----------
    lib : ctypes.CDLL
        The shared object holding the generated code of ``fn``.
    fn : casadi.Function
        The function (its name, work sizes and output shapes are read from it).
    """

    def __init__(self, lib, fn):
        self._lib = lib                       # keeps the shared object loaded
        self._f = getattr(lib, fn.name())
        n_arg, n_res, n_iw, n_w = _work_sizes(lib, fn.name())
        # the pointer tables hold plain addresses: an integer is stored in a c_void_p slot
        # without building a ctypes pointer object per argument and call
        self._arg = (ctypes.c_void_p * n_arg)()
        self._res = (ctypes.c_void_p * n_res)()
        self._iw = (ctypes.c_longlong * n_iw)()
        self._w = (ctypes.c_double * n_w)()
        self._shapes = [fn.size_out(i) for i in range(fn.n_out())]

    def __call__(self, *args):
        ins = [np.ascontiguousarray(a, dtype=float) for a in args]
        for i, a in enumerate(ins):
            self._arg[i] = a.ctypes.data
        # column-major outputs: an (cols, rows) C-ordered array, returned transposed
        outs = [np.empty((c, r)) for r, c in self._shapes]
        for i, o in enumerate(outs):
            self._res[i] = o.ctypes.data
        if self._f(self._arg, self._res, self._iw, self._w, 0) != 0:
            raise RuntimeError(f"compiled function {self._f.__name__} failed")
        return [o.T for o in outs]


#: the C loop around the step (appended to CasADi's generated code of ``tics_acc_step``):
#: n samples, the state double-buffered, input and output k at u + k*NU and y + k*NY
_LOOP = r"""
#include <stdlib.h>
#include <string.h>

int tics_accumulate(long n, const double *x0, const double *u, const double *const *c,
                    double *y, double *x_end)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    tics_acc_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const double **arg = malloc(sizeof *arg * (size_t)(sz_arg > 0 ? sz_arg : 1));
    double **res = malloc(sizeof *res * (size_t)(sz_res > 0 ? sz_res : 1));
    casadi_int *iw = malloc(sizeof *iw * (size_t)(sz_iw > 0 ? sz_iw : 1));
    double *w = malloc(sizeof *w * (size_t)(sz_w > 0 ? sz_w : 1));
    double *xa = malloc(sizeof *xa * (NX > 0 ? NX : 1));
    double *xb = malloc(sizeof *xb * (NX > 0 ? NX : 1));
    int rc = !arg || !res || !iw || !w || !xa || !xb ? 2 : 0;
    if (!rc)
        memcpy(xa, x0, sizeof *xa * NX);
    for (long k = 0; k < n && !rc; k++) {
        arg[0] = xa;
        arg[1] = u + k * NU;
        for (int j = 0; j < NC; j++)
            arg[2 + j] = c[j];
        res[0] = xb;
        res[1] = y + k * NY;
        if (tics_acc_step(arg, res, iw, w, 0))
            rc = 1;
        double *tmp = xa;
        xa = xb;
        xb = tmp;
    }
    if (!rc)
        memcpy(x_end, xa, sizeof *xa * NX);
    free(arg);
    free(res);
    free(iw);
    free(w);
    free(xa);
    free(xb);
    return rc;
}
"""


class Accumulator:
    """``step(x, u_k, *constants) -> (x_next, y_k)`` run over all samples in one C call.

    The same operations as CasADi's ``step.mapaccum`` in the same order: the same bits
    (tested), without the virtual machine. Inputs and outputs are dense column vectors.

    Parameters
    ----------
    step : casadi.Function
        Inputs ``x`` (state), ``u`` (one sample's inputs), then constants; outputs
        ``x_next`` and ``y``.
    folder : path, optional
        Build folder (default ``compiled/`` in the build cache).

    Raises
    ------
    UserError
        No C compiler, or the build failed.
    """

    def __init__(self, step, folder=None):
        sym = step.sx_in() if step.is_a("SXFunction") else step.mx_in()
        dense = ca.Function("tics_acc_step", sym, [ca.densify(o) for o in step.call(sym)])
        self.nx, self.nu = dense.nnz_in(0), dense.nnz_in(1)
        self.ny = dense.nnz_out(1)
        self._constants = [dense.nnz_in(i) for i in range(2, dense.n_in())]
        gen = ca.CodeGenerator("tics_acc.c", {"with_header": False})
        gen.add(dense)
        head = f"#define NX {self.nx}\n#define NU {self.nu}\n#define NY {self.ny}\n" \
               f"#define NC {len(self._constants)}\n"
        built = shared_object(f"acc_{step.name()}", gen.dump() + head + _LOOP,
                              folder if folder is not None else cache_dir("compiled"),
                              ACCUMULATE_FLAGS, what=f"the compiled loop of {step.name()!r}")
        self.build_seconds = built.seconds if built.rebuilt else 0.0
        self._lib = ctypes.CDLL(str(built.path))
        self._run = self._lib.tics_accumulate
        dp = ctypes.POINTER(ctypes.c_double)
        self._run.argtypes = [ctypes.c_long, dp, dp, ctypes.POINTER(dp), dp, dp]
        self._run.restype = ctypes.c_int
        self._dp = dp

    def __call__(self, x0, inputs, *constants):
        """Outputs ``y`` (shape (ny, N)) and the final state, for ``inputs`` of shape
        (nu, N) (one column per sample) from the state ``x0``."""
        x0 = np.ascontiguousarray(x0, dtype=float).ravel()
        u = np.ascontiguousarray(np.asarray(inputs, float).T)        # (N, nu), sample-major
        n = u.shape[0]
        consts = [np.ascontiguousarray(c, dtype=float).ravel() for c in constants]
        if x0.size != self.nx or (n and u.shape[1] != self.nu) or \
                [c.size for c in consts] != self._constants:
            raise ValueError(f"inputs: expected a state of {self.nx}, {self.nu} inputs per "
                             f"sample and constants of sizes {self._constants}, found "
                             f"{x0.size}, {u.shape[1] if n else '?'} and "
                             f"{[c.size for c in consts]}")
        y = np.empty((n, self.ny))
        x_end = x0.copy()
        ptrs = (self._dp * max(1, len(consts)))(*[c.ctypes.data_as(self._dp) for c in consts])
        rc = self._run(n, x0.ctypes.data_as(self._dp), u.ctypes.data_as(self._dp), ptrs,
                       y.ctypes.data_as(self._dp), x_end.ctypes.data_as(self._dp))
        if rc:
            raise RuntimeError("the compiled step failed" if rc == 1 else "out of memory")
        return y.T, x_end


@lru_cache(maxsize=None)
def accumulator(step):
    """The :class:`Accumulator` of ``step`` (one per function and process), or None when
    there is no C compiler, the build fails or the built object cannot be loaded (a cache
    on a file system that forbids executing): the caller then uses CasADi's ``mapaccum``,
    which gives the same bits, slower."""
    try:
        return Accumulator(step)
    except (UserError, OSError):
        return None
