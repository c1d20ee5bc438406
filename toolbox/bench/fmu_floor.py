"""The FMUs' own code alone: the floor under any master of a co-simulation diagram.

:func:`floor` runs the diagram once in the compiled kernel (:mod:`toolbox.cosim.kernel`),
records what every FMU received at every step, and then steps each FMU alone in a small C
harness (``fmu_floor.c``) that replays those inputs through the FMU's ``fmi2`` functions:
``fmi2SetReal`` of the inputs, ``fmi2DoStep``, ``fmi2Get*`` of the outputs the loop reads,
the calls a master makes, and nothing else. So each FMU does the work it does in the loop
(same states, same branches), and the sum over the FMUs is a time no master can beat. The
replayed outputs are compared with the loop's traces: equal to the bit, or the replay is
not the loop's work and :func:`floor` says so.

``python -m toolbox.bench.fmu_floor [--valgrind]`` prints it for ``teleop_phantom``.
:func:`instruction_counts` runs the same replay in a stand-alone build of the harness under
``valgrind --tool=callgrind --toggle-collect=tics_floor_run``: instructions per step, a
measure of the FMU code that does not depend on the machine's load.
"""

import ctypes
import hashlib
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from toolbox.cosim import kernel
from toolbox.cosim.master_fmpy import needed_outputs
from toolbox.errors import UserError
from toolbox.fmi.build import fmi_headers, run_compiler
from toolbox.io import atomic_path
from toolbox.resources import cache_dir, package_path

SOURCE = package_path("toolbox.bench", "fmu_floor.c")
CFLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Wextra")

_P = ctypes.POINTER
_uints = _P(ctypes.c_uint)
_dbls = _P(ctypes.c_double)


class _FloorPlan(ctypes.Structure):
    _fields_ = [
        ("lib", ctypes.c_char_p), ("guid", ctypes.c_char_p), ("name", ctypes.c_char_p),
        ("resources", ctypes.c_char_p),
        ("n_par", ctypes.c_int), ("par_vr", _uints), ("par_int", _P(ctypes.c_int)),
        ("par_val", _dbls),
        ("n_in", ctypes.c_int), ("in_vr", _uints), ("inputs", _dbls),
        ("n_rout", ctypes.c_int), ("n_iout", ctypes.c_int), ("rout_vr", _uints),
        ("iout_vr", _uints), ("outputs", _dbls), ("times", _dbls), ("n_steps", ctypes.c_long),
    ]


_LIB = None


def _library():
    """The harness, compiled next to the kernel on first use (file name from its hash)."""
    global _LIB
    if _LIB is None:
        text = SOURCE.read_bytes()
        digest = hashlib.sha256(text + " ".join(CFLAGS).encode()).hexdigest()[:16]
        path = cache_dir("cosim") / f"fmu_floor-{digest}.so"
        if not path.is_file():
            kernel._compile(path, [SOURCE], ["-ldl"], "the FMU floor harness")
        lib = ctypes.CDLL(str(path))
        lib.tics_floor_run.argtypes = [_P(_FloorPlan), _dbls, ctypes.c_char_p, ctypes.c_int]
        lib.tics_floor_run.restype = ctypes.c_int
        _LIB = lib
    return _LIB


def _array(ctype, values):
    return (ctype * max(1, len(values)))(*values)


def _replayed_inputs(diagram, duration):
    """Loop run -> (times, block -> (input names, array n_steps x n_in), results)."""
    fmus = [b for b in diagram.blocks.values() if b.kind == "fmu"]
    sources = {c.target: c.source for c in diagram.connections}
    extra = [sources[f"{b.name}.{p}"] for b in fmus for p in b.inputs
             if f"{b.name}.{p}" in sources]
    saved = list(diagram.traces)
    try:
        diagram.trace(*extra)
        run = kernel.simulate(diagram, duration)
    finally:
        diagram.traces[:] = saved
    inputs = {}
    for b in fmus:
        cols = []
        for p, port in b.inputs.items():
            ref = sources.get(f"{b.name}.{p}")
            cols.append(run[ref][:-1] if ref else np.full(len(run.t) - 1, port.start))
        inputs[b.name] = (list(b.inputs), np.column_stack(cols) if cols else
                          np.zeros((len(run.t) - 1, 0)))
    return run, inputs


class _Alone:
    """One FMU of the diagram with its replayed inputs, ready to run alone."""

    def __init__(self, block, names, u, outputs, times, workdir):
        import fmpy

        unzip = Path(fmpy.extract(block.path, unzipdir=f"{workdir}/{block.name}"))
        self.block = block
        self.rout = [p for p in outputs if block.outputs[p].type != "Integer"]
        self.iout = [p for p in outputs if block.outputs[p].type == "Integer"]
        par = list(block.parameters.items())
        self.strings = (str(unzip / "binaries" / "linux64" / f"{block.model}.so"), block.guid,
                        block.name, (unzip / "resources").as_uri())
        self.par_vr = [block.parameter_ports[k].vr for k, _ in par]
        self.par_int = [int(block.parameter_ports[k].type == "Integer") for k, _ in par]
        self.par_val = [float(v) for _, v in par]
        self.in_vr = [block.inputs[p].vr for p in names]
        self.rout_vr = [block.outputs[p].vr for p in self.rout]
        self.iout_vr = [block.outputs[p].vr for p in self.iout]
        self.u = np.ascontiguousarray(u, dtype=float)
        self.times = np.ascontiguousarray(times, dtype=float)

    def run(self):
        """Step the FMU in this process: (wall seconds, output name -> values)."""
        n = len(self.times) - 1
        out = np.zeros((n + 1, len(self.rout) + len(self.iout)))
        keep = {"par_vr": _array(ctypes.c_uint, self.par_vr),
                "par_int": _array(ctypes.c_int, self.par_int),
                "par_val": _array(ctypes.c_double, self.par_val),
                "in_vr": _array(ctypes.c_uint, self.in_vr),
                "rout_vr": _array(ctypes.c_uint, self.rout_vr),
                "iout_vr": _array(ctypes.c_uint, self.iout_vr)}
        lib, guid, name, resources = (v.encode() for v in self.strings)
        plan = _FloorPlan(
            lib=lib, guid=guid, name=name, resources=resources,
            n_par=len(self.par_vr), n_in=len(self.in_vr), n_rout=len(self.rout),
            n_iout=len(self.iout), inputs=self.u.ctypes.data_as(_dbls) if self.u.size else None,
            outputs=out.ctypes.data_as(_dbls), times=self.times.ctypes.data_as(_dbls),
            n_steps=n, **{k: ctypes.cast(v, dict(_FloorPlan._fields_)[k])
                          for k, v in keep.items()})
        wall = ctypes.c_double(0.0)
        err = ctypes.create_string_buffer(1024)
        if _library().tics_floor_run(ctypes.byref(plan), ctypes.byref(wall), err, len(err)):
            raise UserError(f"FMU floor of block {self.block.name!r}: "
                            f"{err.value.decode(errors='replace')}")
        return wall.value, dict(zip(self.rout + self.iout, out.T))

    def write(self, path):
        """The plan file of the stand-alone driver (see ``main`` in ``fmu_floor.c``)."""
        def i32(values):
            return np.asarray(values, dtype=np.int32).tobytes()

        parts = []
        for text in self.strings:
            raw = text.encode()
            parts += [i32([len(raw)]), raw]
        parts += [i32([len(self.par_vr)]), np.asarray(self.par_vr, np.uint32).tobytes(),
                  i32(self.par_int), np.asarray(self.par_val, float).tobytes(),
                  i32([len(self.in_vr)]), np.asarray(self.in_vr, np.uint32).tobytes(),
                  i32([len(self.rout), len(self.iout)]),
                  np.asarray(self.rout_vr, np.uint32).tobytes(),
                  np.asarray(self.iout_vr, np.uint32).tobytes(),
                  i32([len(self.times) - 1]), self.times.tobytes(), self.u.tobytes()]
        Path(path).write_bytes(b"".join(parts))


def _driver():
    """The stand-alone driver executable (built next to the kernel on first use)."""
    text = SOURCE.read_bytes()
    digest = hashlib.sha256(text + b"main" + " ".join(CFLAGS).encode()).hexdigest()[:16]
    path = cache_dir("cosim") / f"fmu_floor-{digest}"
    if not path.is_file():
        flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC")]
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            run_compiler([kernel._compiler(), *flags, "-DTICS_FLOOR_MAIN",
                          f"-I{fmi_headers()}", str(SOURCE), "-o", str(tmp), "-ldl"],
                         "building the FMU floor driver")
        path.chmod(0o755)
    return path


def _prepare(diagram, duration, workdir):
    run, inputs = _replayed_inputs(diagram, duration)
    times, n = run.t, len(run.t) - 1        # the loop's own grid, replayed as it ran
    needed = needed_outputs(diagram)
    return run, n, {name: _Alone(diagram.blocks[name], names, u, sorted(needed[name]), times,
                                 workdir) for name, (names, u) in inputs.items()}


def instruction_counts(diagram, duration=2.0):
    """Instructions per step of each FMU alone, counted by valgrind's callgrind.

    A measure of the FMU code that does not depend on the machine's load (the time does).

    Returns
    -------
    dict or None
        Block name -> instructions per communication step (``tics_floor_run``, setup
        excluded: the difference of two run lengths); None when valgrind is not installed.
    """
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        return None
    exe = _driver()
    workdir = tempfile.mkdtemp(prefix="tics-floor-")
    counts = {}
    try:
        per_length = {}
        for length in (duration, 2 * duration):
            _, n, alone = _prepare(diagram, length, workdir + f"/{len(per_length)}")
            per_length[n] = {}
            for name, a in alone.items():
                plan, out = Path(workdir) / f"{name}.plan", Path(workdir) / f"{name}.cg"
                a.write(plan)
                proc = subprocess.run([valgrind, "--tool=callgrind", "--collect-atstart=no",
                                       "--toggle-collect=tics_floor_run",
                                       f"--callgrind-out-file={out}", str(exe), str(plan)],
                                      capture_output=True, text=True, check=False)
                if proc.returncode != 0:
                    raise UserError(f"valgrind on the FMU floor of {name!r} failed: "
                                    f"{proc.stderr.strip()[-500:]}")
                per_length[n][name] = _callgrind_total(out)
        (n1, c1), (n2, c2) = sorted(per_length.items())
        counts = {name: (c2[name] - c1[name]) / (n2 - n1) for name in c1}
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return counts


def _callgrind_total(path):
    for line in Path(path).read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1])
    raise UserError(f"{path}: no instruction total in the callgrind output")


class Floor:
    """The FMUs of a diagram, each ready to step alone on the inputs it saw in the loop.

    Parameters
    ----------
    diagram : toolbox.cosim.diagram.Diagram
    duration : float
        Simulated time [s].
    workdir : str
        Folder for the extracted FMUs (the caller removes it).

    Attributes
    ----------
    steps : int
        Communication steps of one replay.
    identical : bool
        Every replay so far gave the loop's outputs to the bit.
    """

    def __init__(self, diagram, duration, workdir):
        self._loop, self.steps, self._alone = _prepare(diagram, duration, workdir)
        self.identical = True

    def time(self):
        """One replay of every FMU: block name -> wall seconds of its stepping."""
        walls = {}
        for name, a in self._alone.items():
            walls[name], got = a.run()
            for p in a.rout + a.iout:
                ref = f"{name}.{p}"
                if ref in self._loop.names:
                    self.identical &= bool(np.array_equal(got[p], self._loop[ref]))
        return walls


def floor(diagram, duration, repeats=5):
    """Time each FMU of ``diagram`` alone on the inputs it sees in the loop.

    Parameters
    ----------
    diagram : toolbox.cosim.diagram.Diagram
    duration : float
        Simulated time [s].
    repeats : int
        Runs per FMU; the median is reported.

    Returns
    -------
    dict
        ``us_per_step`` (sum over the FMUs of their median), ``us_per_step_by_block``,
        ``spread_us_per_step`` (sum of each FMU's min and max), ``steps``, and
        ``identical`` (the replayed outputs equal the loop's traces to the bit).
    """
    workdir = tempfile.mkdtemp(prefix="tics-floor-")
    try:
        replay = Floor(diagram, duration, workdir)
        runs = [replay.time() for _ in range(repeats)]
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    n = replay.steps
    by_block = {name: statistics.median(r[name] for r in runs) / n * 1e6 for name in runs[0]}
    low = sum(min(r[name] for r in runs) for name in runs[0]) / n * 1e6
    high = sum(max(r[name] for r in runs) for name in runs[0]) / n * 1e6
    return {"us_per_step": sum(by_block.values()), "us_per_step_by_block": by_block,
            "spread_us_per_step": (low, high), "steps": n, "identical": replay.identical}


def main(argv=None):
    from toolbox.design import load_design
    from toolbox.systems.teleop import teleop_diagram

    argv = sys.argv[1:] if argv is None else argv
    d = teleop_diagram(load_design("teleop_phantom"))
    r = floor(d, 15.0)
    print(f"FMU floor, teleop_phantom ({r['steps']} steps): {r['us_per_step']:.2f} us/step "
          f"(sum of medians; min..max {r['spread_us_per_step'][0]:.2f}.."
          f"{r['spread_us_per_step'][1]:.2f}); outputs identical to the loop: {r['identical']}")
    print("  " + ", ".join(f"{k} {v:.2f}" for k, v in r["us_per_step_by_block"].items()))
    if "--valgrind" in argv:
        counts = instruction_counts(d)
        if counts is None:
            print("  instruction counts: valgrind not installed")
        else:
            print(f"  instructions per step (callgrind): {sum(counts.values()):.0f}: " +
                  ", ".join(f"{k} {v:.0f}" for k, v in counts.items()))


if __name__ == "__main__":
    main()
