"""The compiled stepping kernel: one C call runs a whole diagram, Python is called once per run.

:func:`simulate` turns a :class:`~toolbox.cosim.diagram.Diagram` into a flat plan
(value references, signal slots, connection table, parameter values, source samples,
filter matrices), hands it to ``tics_run`` in ``kernel.c`` and gets the traces back. The
kernel opens the FMU binaries with ``dlopen``, drives them through their ``fmi2`` function
pointers with preallocated buffers, and follows exactly the ordering rule of
:mod:`toolbox.cosim.diagram`, call for call like the reference master
:mod:`toolbox.cosim.master_fmpy` (the tests compare the two).

Why: fmpy's per-call overhead (ctypes argument conversion, Python loops) dominates a
7-FMU loop at 1 kHz (about 67 us per step); the FMU code itself is a small fraction.

Within a step the FMUs are independent (each reads the held inputs and writes its own
outputs), so with ``threads=2`` the kernel steps them on two threads, split by their
measured cost, and falls back to one thread, window by window, when the machine's load
makes two slower; every FMU sees the same calls in the same order, so the traces are the
same bits (docs/cosim.md, "Speed").

The kernel is compiled with gcc on first use into ``cosim/`` in the build cache
(:func:`toolbox.resources.cache_dir`) (the file name holds
the SHA-256 of the source and flags, so a changed source is rebuilt).

Model-spec blocks (:class:`~toolbox.cosim.blocks.SpecBlock`) run as C too: their CasADi
functions ``f``, ``h`` (and ``x0``) go through the FMUs' code generator
(:func:`toolbox.fmi.ccode.generate_c`) into one shared object per model, cached in
``cosim/`` of the build cache by the SHA-256 of the generated source and flags, which the kernel opens
and calls with CasADi's calling convention and preallocated work arrays.
"""

import ctypes
import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from toolbox.cosim.blocks import communication_grid
from toolbox.cosim.diagram import check_ordering
from toolbox.cosim.master_fmpy import _results, check_sampling_periods, needed_outputs
from toolbox.errors import UserError
from toolbox.fmi.build import fmi_headers, run_compiler
from toolbox.io import atomic_path
from toolbox.resources import cache_dir, package_path

#: the kernel's C source (package data)
SOURCE = package_path("toolbox.cosim", "kernel.c")
CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-D_POSIX_C_SOURCE=200809L",
          "-ffp-contract=off", "-Wall",
          "-Wextra", "-Wno-unused-parameter")

#: the kernel alone: C11 atomics and POSIX threads for its second thread
KERNEL_FLAGS = ("-std=c11", "-pthread")
#: steps timed on one thread before the FMUs are split over two (kernel.c ``calib_steps``)
CALIBRATION_STEPS = 64
#: how long a waiting thread spins before it sleeps [ns] (kernel.c ``spin_ns``;
#: docs/cosim.md, "Speed")
SPIN_NS = 50_000
#: threads=None: one. Measured on the 2-core machine (docs/cosim.md, "Speed"): two threads
#: at every step were 1.4x to 1.7x faster than one where the second core was free, 2x
#: slower where other work held it; threads=2 with its switching stayed within -11 % to
#: +14 % of one thread, but in the one run on an idle machine it did not take that gain
#: (8.34 against 8.45 us/step). Nothing measured makes two the better default, and two
#: threads per run oversubscribe the cores of parallel sweeps and test workers.
DEFAULT_THREADS = 1

_P = ctypes.POINTER
_c_int_p, _c_uint_p, _c_double_p = _P(ctypes.c_int), _P(ctypes.c_uint), _P(ctypes.c_double)
_c_str_p = _P(ctypes.c_char_p)


_TYPED = _c_int_p * 3, _c_uint_p * 3
#: kernel type codes (kernel.c T_REAL, T_INT, T_BOOL)
TYPE_CODES = {"Real": 0, "Integer": 1, "Boolean": 2}
#: kernel.c ``resolve`` per ordering
RESOLVE = {"jacobi": 0, "jacobi-refresh": 1, "gauss-seidel": 2}


class _Plan(ctypes.Structure):
    _fields_ = [
        ("n_fmu", ctypes.c_int), ("fmi", _c_int_p), ("lib", _c_str_p), ("guid", _c_str_p),
        ("name", _c_str_p), ("resources", _c_str_p),
        ("par_off", _c_int_p), ("par_vr", _c_uint_p), ("par_type", _c_int_p),
        ("par_val", _c_double_p),
        ("in_off", _TYPED[0]), ("in_vr", _TYPED[1]), ("in_slot", _TYPED[0]),
        ("out_off", _TYPED[0]), ("out_vr", _TYPED[1]), ("out_slot", _TYPED[0]),
        ("n_ss", ctypes.c_int), ("ss_nx", _c_int_p), ("ss_mat_off", _c_int_p),
        ("ss_mat", _c_double_p), ("ss_steady", _c_int_p), ("ss_io_off", _c_int_p),
        ("ss_in_slot", _c_int_p), ("ss_out_slot", _c_int_p),
        ("n_src", ctypes.c_int), ("src_slot", _c_int_p), ("src_val", _c_double_p),
        ("n_conn", ctypes.c_int), ("conn_from", _c_int_p), ("conn_to", _c_int_p),
        ("conn_map", _c_int_p), ("conn_a", _c_double_p), ("conn_b", _c_double_p),
        ("n_y", ctypes.c_int), ("n_u", ctypes.c_int), ("u_start", _c_double_p),
        ("n_iter", ctypes.c_int),
        ("n_trace", ctypes.c_int), ("trace_slot", _c_int_p),
        ("times", _c_double_p), ("steps", _c_double_p), ("n_steps", ctypes.c_long),
        ("n_fn", ctypes.c_int), ("fn_lib", _c_str_p), ("fn_name", _c_str_p),
        ("fn_has_x0", _c_int_p), ("fn_x_off", _c_int_p), ("fn_x_start", _c_double_p),
        ("fn_p_off", _c_int_p), ("fn_p", _c_double_p), ("fn_in_off", _c_int_p),
        ("fn_in_slot", _c_int_p), ("fn_out_off", _c_int_p), ("fn_out_slot", _c_int_p),
        ("resolve", ctypes.c_int), ("n_visit", ctypes.c_int), ("visit_kind", _c_int_p),
        ("visit_index", _c_int_p), ("visit_conn_off", _c_int_p), ("visit_conn", _c_int_p),
        ("threads", ctypes.c_int), ("calib_steps", ctypes.c_long), ("spin_ns", ctypes.c_long),
        ("force_lane", _c_int_p), ("lane_out", _c_int_p), ("cost_out", _c_double_p),
        ("threads_out", _c_int_p), ("two_thread_steps", _P(ctypes.c_long)),
        ("ended_by", _c_int_p),
    ]


_LIB = None


def _compiler():
    cc = shutil.which(os.environ.get("CC", "gcc"))
    if cc is None:
        raise UserError("C compiler 'gcc' not found on PATH; install gcc (or set CC) to use "
                        "the co-simulation kernel (or use master='fmpy')")
    return cc


def _compile(path, sources, libs, what, flags=()):
    """Compile ``sources`` into the shared object ``path`` (atomically) with ``CFLAGS``
    and then ``flags``."""
    cc = _compiler()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        run_compiler([cc, *CFLAGS, *flags, f"-I{fmi_headers()}", *map(str, sources), "-o",
                      str(tmp), *libs], f"building {what}")


def library_path():
    """Path of the compiled kernel for the current source (compiled if missing)."""
    text = SOURCE.read_bytes()
    digest = hashlib.sha256(text + " ".join(CFLAGS + KERNEL_FLAGS).encode()).hexdigest()[:16]
    path = cache_dir("cosim") / f"tics_kernel-{digest}.so"
    if not path.is_file():
        _compile(path, [SOURCE], ["-ldl"], "the co-simulation kernel", KERNEL_FLAGS)
    return path


_SPEC_LIBS = {}

#: the C names of a model-spec block's functions (see kernel.c)
SPEC_FUNCTIONS = {"f": "tics_f", "h": "tics_h", "x0": "tics_x0"}


def spec_library_path(spec):
    """Shared object with the C functions of a discrete-time ``spec`` (built if missing).

    Parameters
    ----------
    spec : toolbox.models.spec.ModelSpec

    Returns
    -------
    pathlib.Path
        ``cosim/spec-<name>-<hash>.so`` in the build cache exporting ``tics_f(x, u, p)``,
        ``tics_h(x, u, p)`` and, when the spec has one, ``tics_x0(u, p)``, with CasADi's
        ``_work`` / ``_incref`` / ``_decref`` companions.

    Raises
    ------
    UserError
        A function takes other arguments than ``(x, u, p)`` (``x0``: ``(u, p)``), or the
        compilation failed.
    """
    from toolbox.fmi.ccode import generate_c, renamed

    if id(spec) in _SPEC_LIBS:
        return _SPEC_LIBS[id(spec)][1]
    fns = {"f": spec.f, "h": spec.h}
    if spec.x0 is not None:
        fns["x0"] = spec.x0
    parts = []
    for key, fn in fns.items():
        want = 2 if key == "x0" else 3
        if fn.n_in() != want:
            raise UserError(f"model {spec.name!r}: the kernel runs {key} with {want} arguments "
                            f"({'u, p' if want == 2 else 'x, u, p'}), found {fn.n_in()}")
        parts.append(renamed(fn, SPEC_FUNCTIONS[key]))
    text = generate_c(parts, "spec", "tics_spec_")["spec.c"]
    digest = hashlib.sha256((text + " ".join(CFLAGS)).encode()).hexdigest()[:16]
    path = cache_dir("cosim") / f"spec-{spec.name}-{digest}.so"
    if not path.is_file():
        with tempfile.TemporaryDirectory() as tmp:
            source = Path(tmp) / "spec.c"
            source.write_text(text)
            _compile(path, [source], ["-lm"], f"the C functions of model {spec.name!r}")
    # keyed by the spec's identity; the spec is kept alive so the id is never reused
    _SPEC_LIBS[id(spec)] = (spec, path)
    return path


def _library():
    global _LIB
    if _LIB is None:
        lib = ctypes.CDLL(str(library_path()))
        lib.tics_run.argtypes = [_P(_Plan), _c_double_p, _P(ctypes.c_long), ctypes.c_char_p,
                                 ctypes.c_int]
        lib.tics_run.restype = ctypes.c_int
        _LIB = lib
    return _LIB


def _ints(values, ctype=ctypes.c_int):
    arr = (ctype * max(1, len(values)))(*values)
    return arr


def _doubles(values):
    values = np.ascontiguousarray(np.asarray(values, dtype=float).ravel())
    if values.size == 0:
        values = np.zeros(1)
    return values, values.ctypes.data_as(_c_double_p)


def _strings(values):
    return (ctypes.c_char_p * max(1, len(values)))(*[v.encode() for v in values])


class _Compiled:
    """A diagram flattened into the kernel's plan (keeps every buffer alive).

    The plan is built in named steps, each filling the fields of one part of ``kernel.c``'s
    ``tics_plan``: signal slots, FMUs, state-space filters, sources, model-spec blocks,
    connections and traces, the ordering's visits.
    """

    def __init__(self, diagram, times, steps, workdir, ordering):
        self.ints, self.doubles, self.strings = {}, {}, {}
        self.typed = {}
        self.counts = {}
        blocks = self._blocks(diagram)
        self._slots(diagram)
        self._fmus(blocks["fmu"], needed_outputs(diagram), workdir)
        self._state_space(blocks["ss"])
        self._sources(blocks["source"], times)
        self._specs(blocks["spec"])
        self._connections(diagram)
        self._visits(diagram, ordering, blocks)
        self.doubles["times"] = times
        self.doubles["steps"] = steps
        self.counts.update(n_iter=len(diagram.blocks), n_steps=len(times) - 1,
                           resolve=RESOLVE[ordering])
        self.plan = self._pack()

    # ------------------------------------------------------------------ the steps
    @staticmethod
    def _blocks(diagram):
        """Blocks by kind; a kind the kernel does not run, or a String port, is refused."""
        kinds = {"fmu": [], "ss": [], "source": [], "spec": []}
        other = [f"{b.name} ({b.kind})" for b in diagram.blocks.values() if b.kind not in kinds]
        if other:
            raise UserError(f"blocks {other}: the kernel runs FMU, state-space, model-spec and "
                            "source blocks only (use master_fmpy for other blocks)")
        for b in diagram.blocks.values():
            kinds[b.kind].append(b)
        used = {c.source for c in diagram.connections} | {c.target for c in diagram.connections}
        for b in kinds["fmu"]:
            strings = [f"{b.name}.{k}" for k, p in list(b.inputs.items()) + list(b.outputs.items())
                       if p.type == "String" and f"{b.name}.{k}" in used]
            strings += [f"{b.name}.{k}" for k in b.parameters
                        if b.parameter_ports[k].type == "String"]
            if strings:
                raise UserError(f"{strings[0]}: the kernel carries Real, Integer and Boolean "
                                "values, not String; use master='fmpy'")
        return kinds

    def _slots(self, diagram):
        """Y slots of every output and U slots (with start values) of every input."""
        self.y_slot, self.u_slot, u_start = {}, {}, []
        for name, b in diagram.blocks.items():
            for p in b.outputs:
                self.y_slot[f"{name}.{p}"] = len(self.y_slot)
            for p, port in b.inputs.items():
                self.u_slot[f"{name}.{p}"] = len(self.u_slot)
                u_start.append(0.0 if port.type == "String" else port.start)
        self.doubles["u_start"] = u_start
        self.counts.update(n_y=len(self.y_slot), n_u=len(self.u_slot))

    def _fmus(self, fmus, needed, workdir):
        """Libraries, identities, parameters and the typed input / output tables."""
        import fmpy

        lib, guid, names, resources, fmi = [], [], [], [], []
        par_off, par_vr, par_type, par_val = [0], [], [], []
        typed = {key: [([0], [], []) for _ in TYPE_CODES] for key in ("in", "out")}
        for b in fmus:
            unzip = Path(fmpy.extract(b.path, unzipdir=f"{workdir}/{b.name}"))
            binary = b.binary(unzip)
            if not binary.is_file():
                raise UserError(f"block {b.name!r}: {b.path} has no binary for this platform "
                                f"({binary.relative_to(unzip)})")
            lib.append(str(binary))
            guid.append(b.guid)
            names.append(b.name)
            fmi.append(int(b.fmi))
            res = unzip / "resources"
            resources.append(res.as_uri() if b.fmi == "2" else f"{res}{os.sep}")
            for k, v in b.parameters.items():
                port = b.parameter_ports[k]
                par_vr.append(port.vr)
                par_type.append(TYPE_CODES[port.type])
                par_val.append(float(v))
            par_off.append(len(par_vr))
            for key, ports, slots, keep in (
                    ("in", b.inputs, self.u_slot, lambda p: True),
                    ("out", b.outputs, self.y_slot, lambda p: p in needed[b.name])):
                for pname, port in ports.items():
                    if keep(pname) and port.type in TYPE_CODES:
                        _, vrs, sl = typed[key][TYPE_CODES[port.type]]
                        vrs.append(port.vr)
                        sl.append(slots[f"{b.name}.{pname}"])
                for off, vrs, _ in typed[key]:
                    off.append(len(vrs))
        self.strings.update(lib=lib, guid=guid, name=names, resources=resources)
        self.ints.update(fmi=fmi, par_off=par_off, par_type=par_type)
        self.ints["par_vr"] = (par_vr, ctypes.c_uint)
        self.doubles["par_val"] = par_val
        self.typed = typed
        self.counts["n_fmu"] = len(fmus)

    def _state_space(self, ss):
        """Matrices (A, B, C, D and the steady-state gain) and slots of the filters."""
        nx_, mat_off, mat, steady, io_off, ins, outs = [], [], [], [], [0], [], []
        for b in ss:
            nx = b.n_states
            nx_.append(nx)
            mat_off.append(len(mat))
            gain = np.linalg.solve(np.eye(nx) - b.A, b.B) if (b.steady_start and nx) else \
                np.zeros(nx)
            mat += list(b.A.ravel()) + list(b.B) + list(b.C) + [b.D] + list(gain)
            steady.append(int(b.steady_start))
            ins += [self.u_slot[f"{b.name}.{p}"] for p in b.inputs]
            outs += [self.y_slot[f"{b.name}.{p}"] for p in b.outputs]
            io_off.append(len(ins))
        self.ints.update(ss_nx=nx_, ss_mat_off=mat_off, ss_steady=steady, ss_io_off=io_off,
                         ss_in_slot=ins, ss_out_slot=outs)
        self.doubles["ss_mat"] = mat
        self.counts["n_ss"] = len(ss)

    def _sources(self, srcs, times):
        """Source samples at every communication point, one column per output."""
        slots, cols = [], []
        for b in srcs:
            vals = b.values(times)
            for j, p in enumerate(b.outputs):
                slots.append(self.y_slot[f"{b.name}.{p}"])
                cols.append(vals[:, j])
        self.ints["src_slot"] = slots
        self.doubles["src_val"] = np.column_stack(cols) if cols else np.zeros((len(times), 0))
        self.counts["n_src"] = len(slots)

    def _specs(self, specs):
        """The model-spec blocks' compiled functions, states, parameters and slots."""
        libs, names, has_x0 = [], [], []
        x_off, x_start, p_off, pars = [0], [], [0], []
        in_off, in_slot, out_off, out_slot = [0], [], [0], []
        for b in specs:
            libs.append(str(spec_library_path(b.spec)))
            names.append(b.name)
            has_x0.append(int(b.spec.x0 is not None))
            x_start += [float(v.start) for v in b.spec.states]
            x_off.append(len(x_start))
            pars += [float(v) for v in b.p]
            p_off.append(len(pars))
            in_slot += [self.u_slot[f"{b.name}.{p}"] for p in b.inputs]
            in_off.append(len(in_slot))
            out_slot += [self.y_slot[f"{b.name}.{p}"] for p in b.outputs]
            out_off.append(len(out_slot))
        self.strings.update(fn_lib=libs, fn_name=names)
        self.ints.update(fn_has_x0=has_x0, fn_x_off=x_off, fn_p_off=p_off, fn_in_off=in_off,
                         fn_in_slot=in_slot, fn_out_off=out_off, fn_out_slot=out_slot)
        self.doubles.update(fn_x_start=x_start, fn_p=pars)
        self.counts["n_fn"] = len(specs)

    def _connections(self, diagram):
        """The connection table (with each connection's linear map) and the trace slots."""
        conns = diagram.connections
        self.ints.update(conn_from=[self.y_slot[c.source] for c in conns],
                         conn_to=[self.u_slot[c.target] for c in conns],
                         conn_map=[int(not c.identity) for c in conns],
                         trace_slot=[self.y_slot[r] if r in self.y_slot else
                                     -(self.u_slot[r] + 1) for r in diagram.traces])
        self.doubles.update(conn_a=[c.a for c in conns], conn_b=[c.b for c in conns])
        self.counts.update(n_conn=len(conns), n_trace=len(diagram.traces))

    def _visits(self, diagram, ordering, blocks):
        """The feedthrough blocks visited after each exchange (none for Jacobi), and for
        Gauss-Seidel the connections copied after each visit."""
        if ordering == "jacobi":
            names = []
        elif ordering == "jacobi-refresh":
            names = [n for n, b in diagram.blocks.items() if b.direct_feedthrough]
        else:
            names = diagram.feedthrough_order()
        index = {b.name: (0, i) for i, b in enumerate(blocks["fmu"])}
        index.update({b.name: (1, i) for i, b in enumerate(blocks["spec"])})
        kind, idx, conn_off, conn = [], [], [0], []
        for name in names:
            if name not in index:
                raise UserError(f"block {name!r}: ordering {ordering} visits "
                                "direct-feedthrough FMU and model-spec blocks only")
            kind.append(index[name][0])
            idx.append(index[name][1])
            if ordering == "gauss-seidel":
                conn += [j for j, c in enumerate(diagram.connections)
                         if c.source.split(".", 1)[0] == name]
            conn_off.append(len(conn))
        self.ints.update(visit_kind=kind, visit_index=idx, visit_conn_off=conn_off,
                         visit_conn=conn)
        self.counts["n_visit"] = len(names)

    def threads(self, n_threads, lanes):
        """The threading fields: threads, calibration, spin, the forced split (or none)
        and the buffers the kernel writes (the split, the costs, the threads used)."""
        n_fmu = self.counts["n_fmu"]
        self.lane_out = (ctypes.c_int * max(1, n_fmu))()
        self.cost_out = (ctypes.c_double * max(1, n_fmu))()
        self.threads_out = (ctypes.c_int * 1)()
        self.two_thread_steps = (ctypes.c_long * 1)()
        self.ended_by = (ctypes.c_int * 1)()
        plan = self.plan
        plan.threads, plan.calib_steps, plan.spin_ns = n_threads, CALIBRATION_STEPS, SPIN_NS
        plan.lane_out = ctypes.cast(self.lane_out, _c_int_p)
        plan.cost_out = ctypes.cast(self.cost_out, _c_double_p)
        plan.threads_out = ctypes.cast(self.threads_out, _c_int_p)
        plan.two_thread_steps = ctypes.cast(self.two_thread_steps, _P(ctypes.c_long))
        plan.ended_by = ctypes.cast(self.ended_by, _c_int_p)
        if lanes is not None:
            self.force_lane = _ints(lanes)
            plan.force_lane = ctypes.cast(self.force_lane, _c_int_p)

    def _pack(self):
        """The ctypes plan pointing at buffers kept alive in ``self.keep``."""
        plan = _Plan()
        fields = dict(_Plan._fields_)
        self.keep = []
        for key, vals in self.strings.items():
            arr = _strings(vals)
            self.keep.append(arr)
            setattr(plan, key, ctypes.cast(arr, fields[key]))
        for key, vals in self.ints.items():
            vals, ctype = vals if isinstance(vals, tuple) else (vals, ctypes.c_int)
            arr = _ints(vals, ctype)
            self.keep.append(arr)
            setattr(plan, key, ctypes.cast(arr, fields[key]))
        for key, vals in self.doubles.items():
            arr, ptr = _doubles(vals)
            self.keep.append(arr)
            setattr(plan, key, ptr)
        for key, tables in self.typed.items():
            offs, vrs, slots = (fields[f"{key}_off"](), fields[f"{key}_vr"](),
                                fields[f"{key}_slot"]())
            for t, (off, vr, sl) in enumerate(tables):
                arrs = _ints(off), _ints(vr, ctypes.c_uint), _ints(sl)
                self.keep += list(arrs)
                offs[t] = ctypes.cast(arrs[0], _c_int_p)
                vrs[t] = ctypes.cast(arrs[1], _c_uint_p)
                slots[t] = ctypes.cast(arrs[2], _c_int_p)
            setattr(plan, f"{key}_off", offs)
            setattr(plan, f"{key}_vr", vrs)
            setattr(plan, f"{key}_slot", slots)
        for key, value in self.counts.items():
            setattr(plan, key, value)
        return plan


def check_threads(threads, n_fmu):
    """The number of threads a run of ``n_fmu`` FMUs uses for ``threads``.

    Parameters
    ----------
    threads : {None, 1, 2}
        None: :data:`DEFAULT_THREADS`.
    n_fmu : int
        FMU blocks of the diagram.

    Returns
    -------
    int
        1 when the process may run on one CPU only (``os.sched_getaffinity``) or there are
        fewer than two FMUs, else ``threads``.

    Raises
    ------
    UserError
        ``threads`` is not None, 1 or 2.
    """
    if threads is None:
        threads = DEFAULT_THREADS
    if isinstance(threads, bool) or threads not in (1, 2):
        raise UserError(f"threads: expected 1 or 2 (or None for the default, "
                        f"{DEFAULT_THREADS}), found {threads!r}")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else \
        (os.cpu_count() or 1)
    return 1 if cpus < 2 or n_fmu < 2 else int(threads)


class _Stopped(NamedTuple):
    """The FMU block that ended the run (tics_run returned 2) and the reason it gave."""

    block: str
    reason: str


def simulate(diagram, duration, t0=0.0, ordering=None, time_grid="nanoseconds", threads=None,
             split=None):
    """Run a diagram in the compiled kernel.

    Parameters and result as :func:`toolbox.cosim.master_fmpy.simulate` (identical traces,
    the same ``info["stopped"]`` when an FMU ends the run); ``info["wall_s"]`` is the time
    of the C call alone and ``info["setup_s"]`` that of flattening and extracting the FMUs.

    Parameters
    ----------
    threads : {None, 1, 2}
        Threads stepping the FMUs within each step (see :func:`check_threads`): with 2,
        after :data:`CALIBRATION_STEPS` steps timed on one thread, the FMUs are split over
        the calling thread and a second one by their measured cost (longest first, each to
        the less loaded thread). The traces, errors and last completed point are the same
        bits with 1 or 2 (every FMU sees the same calls in the same order; docs/cosim.md,
        "Speed"). Window by window the kernel runs on one thread instead when that is
        faster (a loaded machine). None: :data:`DEFAULT_THREADS` (1: the switching was
        never measured faster than one thread as a default; ask for 2 where a core is
        free).
    split : dict, optional
        FMU block name -> 0 (the calling thread) or 1 (the second thread), for every FMU
        block: this split instead of the timed one, and two threads at every step after
        the calibration (no switching to one thread under load); for checking that the
        split does not matter.

    Returns
    -------
    Results
        Also ``info["threads"]`` (the threads the run used) and, with 2,
        ``info["split"]`` (the FMU names on each thread) and ``info["fmu_us_per_step"]``
        (each FMU's timed cost per step over the calibration steps) [us].

    Raises
    ------
    UserError
        An FMU call failed (the first failure, with the FMU's logged message), a String
        port is connected (the kernel carries Real, Integer and Boolean), ``threads`` or
        ``split`` is not one of the values above, or the kernel cannot be built.
    """
    ordering = check_ordering(ordering or diagram.ordering)
    check_sampling_periods(diagram)
    fmu_names = [name for name, b in diagram.blocks.items() if b.kind == "fmu"]
    n_threads = check_threads(threads, len(fmu_names))
    lanes = _check_split(split, fmu_names)
    times, steps, n = communication_grid(diagram.dt, duration, t0, time_grid)
    lib = _library()
    workdir = tempfile.mkdtemp(prefix="tics-kernel-")
    try:
        t_setup = time.perf_counter()
        compiled = _Compiled(diagram, times, steps, workdir, ordering)
        compiled.threads(n_threads, lanes)
        trace = np.zeros((n + 1, max(1, len(diagram.traces))))
        err = ctypes.create_string_buffer(1024)
        done = ctypes.c_long(0)
        t_setup = time.perf_counter() - t_setup
        wall = time.perf_counter()
        rc = lib.tics_run(ctypes.byref(compiled.plan), trace.ctypes.data_as(_c_double_p),
                          ctypes.byref(done), err, len(err))
        wall = time.perf_counter() - wall
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    message = err.value.decode(errors="replace")
    if rc == 1:
        raise UserError(f"co-simulation of {diagram.name} failed: {message}")
    stopped = _Stopped(fmu_names[compiled.ended_by[0]], message) if rc == 2 else None
    info = {"master": "kernel", "steps": done.value, "dt": diagram.dt, "wall_s": wall,
            "setup_s": t_setup, "ordering": ordering, "time_grid": time_grid,
            "threads": compiled.threads_out[0],
            "two_thread_steps": compiled.two_thread_steps[0]}
    if info["threads"] == 2:
        info["split"] = [[name for name, lane in zip(fmu_names, compiled.lane_out)
                          if lane == k] for k in (0, 1)]
        info["fmu_us_per_step"] = {name: cost * 1e6 for name, cost in
                                   zip(fmu_names, compiled.cost_out)}
    return _results(diagram, times, trace, done.value, stopped, info)


def _check_split(split, fmu_names):
    """The lane of each FMU (in block order) for ``split`` (None: None)."""
    if split is None:
        return None
    if not isinstance(split, dict) or sorted(split) != sorted(fmu_names) or \
            any(v not in (0, 1) or isinstance(v, bool) for v in split.values()):
        raise UserError(f"split: expected a dict of every FMU block {fmu_names} to 0 or 1, "
                        f"found {split!r}")
    return [split[name] for name in fmu_names]
