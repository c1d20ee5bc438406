"""Blocks of a :class:`~toolbox.cosim.diagram.Diagram`.

:class:`FmuBlock`
    Any FMI 2.0 or FMI 3.0 co-simulation FMU (ours or another tool's); ports, types, units
    and feedthrough from its modelDescription.xml.
:class:`StateSpaceBlock`
    An in-process discrete filter: one SISO :class:`control.StateSpace` (the systems of
    :mod:`toolbox.analysis.filters`) applied to each of several channels, with exactly the
    semantics of the ``derivative_filter`` FMU (:mod:`toolbox.models.filter_block`: the
    output is held, computed in the step from the input held over it), so that the
    in-process and the FMU version of a filter give the same trace.
:class:`SpecBlock`
    A discrete-time :class:`~toolbox.models.spec.ModelSpec` (e.g. the virtual-coupling
    controller) evaluated in-process with its CasADi functions, with the semantics of its
    FMU (Mealy: ``h(x, u)`` read after the step, ``x <- f(x, u)`` in the step). The
    reference master evaluates it with CasADi; the compiled kernel with the C code of the
    same functions (:func:`toolbox.cosim.kernel.spec_library_path`).
:class:`SourceBlock`
    Known signals of time (a reference trajectory), sampled at the communication points.

In-process blocks are evaluated exactly like the corresponding discrete FMUs by the masters.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from toolbox.cosim.diagram import Block, Port
from toolbox.errors import UserError


# ----------------------------------------------------------------------------- FMU
#: model descriptions read in this process, by the file's identity and state (a study
#: builds the same diagram's blocks many times; a file that changes is read again)
_DESCRIPTIONS = {}


def _read_description(path):
    import fmpy

    path = Path(path)
    if not path.is_file():
        raise UserError(f"FMU {path}: no such file")
    st = path.stat()
    key = (str(path.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    if key in _DESCRIPTIONS:
        return _DESCRIPTIONS[key]
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - fmpy raises many types for a bad archive
        raise UserError(f"FMU {path}: cannot read its modelDescription.xml: {exc}") from None
    if len(_DESCRIPTIONS) >= 256:
        _DESCRIPTIONS.clear()
    _DESCRIPTIONS[key] = md
    return md


#: FMI 3 type names -> the port type the masters carry them as
_FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}


def _port_type(md, v):
    if md.fmiVersion.startswith("3"):
        return _FMI3_TYPES.get(v.type, v.type)
    return v.type


def _start(ptype, v):
    """A variable's start value as the masters hold it (Boolean 0.0/1.0, String str)."""
    raw = v.start
    if ptype == "String":
        return "" if raw is None else str(raw)
    if raw is None:
        return 0.0
    if ptype == "Boolean":
        return 1.0 if str(raw).strip().lower() in ("true", "1") else 0.0
    try:
        return float(raw)
    except (TypeError, ValueError):
        return 0.0          # arrays and other types: refused where they are used


def _unit(md, v, definitions):
    from toolbox.cosim.units import Unit

    name = v.unit or (v.declaredType.unit if v.declaredType is not None else None) or "1"
    d = definitions.get(name)
    return name, (Unit.from_fmpy(d) if d is not None else None)


def _parameter_value(block, path, key, port, value):
    """A parameter value checked against its port's type."""
    if port.type == "Integer":
        if isinstance(value, bool) or float(value) != int(round(float(value))):
            raise UserError(f"block {block!r}: parameter {key} is Integer, found {value!r}")
        return int(round(float(value)))
    if port.type == "Boolean":
        if value not in (0, 1, True, False):
            raise UserError(f"block {block!r}: parameter {key} is Boolean, found {value!r}")
        return bool(value)
    if port.type == "String":
        if not isinstance(value, str):
            raise UserError(f"block {block!r}: parameter {key} is String, found {value!r}")
        return value
    if port.type != "Real":
        raise UserError(f"block {block!r} ({Path(path).name}): parameter {key} has type "
                        f"{port.type}, which cannot be set; expected Real, Integer, Boolean "
                        "or String")
    if isinstance(value, (bool, str)):
        raise UserError(f"block {block!r}: parameter {key} is Real, found {value!r}")
    return float(value)


@dataclass
class FmuBlock(Block):
    """An FMU (FMI 2.0 or 3.0 co-simulation) in a diagram.

    Use :meth:`from_file`. ``parameters`` maps parameter names to values, checked against
    the FMU's parameters; ``fmi`` is ``"2"`` or ``"3"``.
    """

    path: str = ""
    model: str = ""
    guid: str = ""
    fmi: str = "2"
    parameters: dict = field(default_factory=dict)
    parameter_ports: dict = field(default_factory=dict)
    kind = "fmu"

    @classmethod
    def from_file(cls, name, path, parameters=None):
        """Block ``name`` running the FMU at ``path``.

        Parameters
        ----------
        name : str
            Block (and FMU instance) name.
        path : str or path
            ``.fmu`` file (FMI 2.0 or 3.0 with co-simulation).
        parameters : dict, optional
            Parameter name -> value (Real, Integer, Boolean or String parameters).

        Raises
        ------
        UserError
            Unreadable FMU, neither FMI 2.0 nor 3.0 co-simulation, an unknown parameter
            name or a value of the wrong type.
        """
        md = _read_description(path)
        supported = md.fmiVersion == "2.0" or md.fmiVersion.startswith("3.")
        if not supported or md.coSimulation is None:
            raise UserError(f"FMU {path}: expected an FMI 2.0 or 3.0 co-simulation FMU, found "
                            f"FMI {md.fmiVersion}"
                            f"{'' if md.coSimulation else ' without co-simulation'}")
        definitions = {u.name: u for u in md.unitDefinitions}
        ins, outs, pars = {}, {}, {}
        tables = {"input": ins, "output": outs, "parameter": pars,
                  "structuralParameter": pars}
        for v in md.modelVariables:
            if v.causality not in tables or getattr(v, "dimensions", None):
                continue
            ptype = _port_type(md, v)
            unit, definition = _unit(md, v, definitions)
            tables[v.causality][v.name] = Port(v.name, unit, ptype, v.valueReference,
                                               _start(ptype, v), definition)
        values = {}
        for key, value in (parameters or {}).items():
            if key not in pars:
                raise UserError(f"block {name!r} ({Path(path).name}): unknown parameter {key!r}; "
                                f"expected one of {sorted(pars)}")
            values[key] = _parameter_value(name, path, key, pars[key], value)
        # outputs depend on inputs: the FMU lists dependencies in ModelStructure (an output
        # without the attribute depends on every input)
        feedthrough = bool(ins) and any(o.dependencies is None or len(o.dependencies) > 0
                                        for o in md.outputs)
        discrete = all(v.variability in ("discrete", "constant") for v in md.modelVariables
                       if v.causality == "output")
        return cls(name=name, inputs=ins, outputs=outs, direct_feedthrough=feedthrough,
                   discrete=discrete, path=str(path), model=md.coSimulation.modelIdentifier,
                   guid=md.guid or "", fmi=md.fmiVersion[0], parameters=values,
                   parameter_ports=pars)

    def parameter_value(self, name):
        """The value the block gives parameter ``name`` (its own or the FMU's start)."""
        if name in self.parameters:
            return self.parameters[name]
        return self.parameter_ports[name].start

    def binary(self, unzipdir):
        """Path of the FMU's shared library for this platform inside ``unzipdir``."""
        from toolbox.fmi.build import PLATFORM_DIR

        return Path(unzipdir) / "binaries" / PLATFORM_DIR[self.fmi] / f"{self.model}.so"

    def spec(self):
        """The model's :class:`~toolbox.models.spec.ModelSpec` when it is a tics FMU, else None."""
        from toolbox.fmi.interface import available_models, load_interface

        if self.model not in available_models():
            return None
        return load_interface(self.model)


# ----------------------------------------------------------------------------- state space
@dataclass
class StateSpaceBlock(Block):
    """One discrete SISO system applied to each of ``n_channels`` channels.

    Use :meth:`from_system`. Ports ``u1..``, ``y1..`` like the ``derivative_filter`` FMU.
    """

    A: np.ndarray = None
    B: np.ndarray = None
    C: np.ndarray = None
    D: float = 0.0
    steady_start: bool = True
    kind = "ss"

    @classmethod
    def from_system(cls, name, sys, n_channels=1, units=("1", "1"), steady_start=True):
        """In-process filter block.

        Parameters
        ----------
        name : str
        sys : control.StateSpace
            Discrete SISO system; its ``dt`` must equal the diagram's step (checked when the
            diagram runs).
        n_channels : int
            Independent channels ``u_i -> y_i``.
        units : (str, str)
            Units of the inputs and of the outputs.
        steady_start : bool
            Start in steady state for the first input (``x0 = (I - A)^-1 B u0``), else at 0.
        """
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise UserError(f"block {name!r}: expected a SISO system, found {sys.ninputs} "
                            f"inputs and {sys.noutputs} outputs")
        if not sys.isdtime(strict=True):
            raise UserError(f"block {name!r}: expected a discrete-time system (dt > 0)")
        A = np.atleast_2d(np.asarray(sys.A, dtype=float))
        nx = 0 if A.size == 0 else A.shape[0]
        A = A.reshape(nx, nx)
        B = np.asarray(sys.B, dtype=float).reshape(nx)
        C = np.asarray(sys.C, dtype=float).reshape(nx)
        D = float(np.asarray(sys.D, dtype=float).ravel()[0])
        n_channels = int(n_channels)
        if n_channels < 1:
            raise UserError(f"block {name!r}: n_channels: expected >= 1, found {n_channels}")
        ins = {f"u{i + 1}": Port(f"u{i + 1}", units[0]) for i in range(n_channels)}
        outs = {f"y{i + 1}": Port(f"y{i + 1}", units[1]) for i in range(n_channels)}
        blk = cls(name=name, inputs=ins, outputs=outs, direct_feedthrough=False,
                  A=A, B=B, C=C, D=D, steady_start=bool(steady_start))
        blk.sampling_period = float(sys.dt)
        return blk

    @property
    def n_states(self):
        return self.A.shape[0]

    @property
    def n_channels(self):
        return len(self.inputs)

    def initial_state(self, u):
        """States (n_states, n_channels) and held outputs (n_channels,) for first inputs ``u``."""
        u = np.asarray(u, dtype=float)
        if not self.steady_start:
            return np.zeros((self.n_states, u.size)), np.zeros(u.size)
        if self.n_states == 0:
            return np.zeros((0, u.size)), self.D * u
        gain = np.linalg.solve(np.eye(self.n_states) - self.A, self.B)
        x = gain[:, None] * u[None, :]
        return x, self._dot(self.C, x) + self.D * u

    @staticmethod
    def _dot(row, x):
        # summed left to right, as the compiled kernel does, so both give identical bits
        s = np.zeros(x.shape[1])
        for j in range(x.shape[0]):
            s = s + row[j] * x[j]
        return s

    def step(self, x, u):
        """One step: ``(x_next, held output)`` for states ``x`` and inputs ``u``."""
        held = self._dot(self.C, x) + self.D * u
        x_next = np.array([self._dot(self.A[r], x) + self.B[r] * u
                           for r in range(self.n_states)]).reshape(x.shape)
        return x_next, held


# ----------------------------------------------------------------------------- CasADi spec
@dataclass
class SpecBlock(Block):
    """A discrete-time ModelSpec evaluated in-process (use :meth:`from_spec`)."""

    spec: object = None
    p: np.ndarray = None
    kind = "spec"

    @classmethod
    def from_spec(cls, name, spec, parameters=None):
        """In-process block of a discrete-time ``spec`` without noise inputs.

        Parameters
        ----------
        name : str
        spec : toolbox.models.spec.ModelSpec
        parameters : dict, optional
            Parameter name -> value (defaults: the spec's start values).
        """
        if spec.time != "discrete" or spec.noise:
            raise UserError(f"block {name!r}: expected a discrete-time model without noise "
                            f"inputs, found {spec.name!r} ({spec.time}, {len(spec.noise)} "
                            "noise inputs); use its FMU")
        values = {v.name: float(v.start) for v in spec.parameters}
        for k, v in (parameters or {}).items():
            if k not in values:
                raise UserError(f"block {name!r}: unknown parameter {k!r}; expected one of "
                                f"{sorted(values)}")
            values[k] = float(v)
        ins = {v.name: Port(v.name, v.unit, v.type, None, v.start) for v in spec.inputs}
        outs = {v.name: Port(v.name, v.unit, v.type) for v in spec.outputs}
        return cls(name=name, inputs=ins, outputs=outs,
                   direct_feedthrough=spec.direct_feedthrough, discrete=True, spec=spec,
                   p=np.array([values[v.name] for v in spec.parameters]))

    def initial_state(self, u):
        if self.spec.x0 is not None:
            return np.asarray(self.spec.x0(u, self.p), dtype=float).ravel()
        return np.array([v.start for v in self.spec.states], dtype=float)

    def output(self, x, u):
        return np.asarray(self.spec.h(x, u, self.p), dtype=float).ravel()

    def step(self, x, u):
        return np.asarray(self.spec.f(x, u, self.p), dtype=float).ravel()


# ----------------------------------------------------------------------------- sources
@dataclass
class SourceBlock(Block):
    """Signals known in advance, sampled at the communication points.

    Use :meth:`from_function`. ``function(t)`` takes times ``t`` [s] of shape (N,) and
    returns an array (N, n_outputs).
    """

    function: object = None
    kind = "source"

    @classmethod
    def from_function(cls, name, outputs, function):
        """Source block.

        Parameters
        ----------
        name : str
        outputs : sequence of (name, unit)
        function : callable
            ``t -> array (len(t), len(outputs))``.
        """
        outs = {n: Port(n, u) for n, u in outputs}
        return cls(name=name, inputs={}, outputs=outs, direct_feedthrough=False,
                   discrete=False, function=function)

    def values(self, times):
        """Output samples at ``times``, shape (N, n_outputs)."""
        times = np.asarray(times, dtype=float)
        v = np.asarray(self.function(times), dtype=float)
        if v.shape != (times.size, len(self.outputs)):
            raise UserError(f"source {self.name!r}: expected values of shape "
                            f"{(times.size, len(self.outputs))}, found {v.shape}")
        if not np.all(np.isfinite(v)):
            raise UserError(f"source {self.name!r}: non-finite values")
        return v


def communication_times(dt, duration, t0=0.0):
    """Communication points [s] and the step count ``n``.

    Time is counted in whole nanoseconds, as libcosim and the SSP tools do:
    ``t_k = (t0_ns + k h_ns) / 1e9``, and the step from ``t_k`` is ``t_(k+1) - t_k`` in
    floating point (which differs from ``dt`` by an ulp now and then). Every master uses
    these same numbers, so that all of them, libcosim included, hand the FMUs identical
    step sizes and give identical traces.
    """
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or \
            not (math.isfinite(duration) and duration > 0):
        raise UserError(f"duration: expected a positive number of seconds, found {duration!r}")
    h_ns = int(round(dt * 1e9))
    if h_ns < 1 or abs(h_ns - dt * 1e9) > 1e-6 * max(1.0, dt * 1e9):
        raise UserError(f"dt: expected a whole number of nanoseconds, found {dt!r} s")
    n = int(round(duration / dt))
    if n < 1:
        raise UserError(f"duration: {duration!r} s is shorter than one step of {dt:g} s")
    t0_ns = int(round(t0 * 1e9))
    return (t0_ns + h_ns * np.arange(n + 1, dtype=np.int64)).astype(float) / 1e9, n


#: the time grids of :func:`communication_grid`
TIME_GRIDS = ("nanoseconds", "accumulated")


def communication_grid(dt, duration, t0=0.0, grid="nanoseconds"):
    """Communication points [s], the step sizes [s] handed to the FMUs, and the step count.

    ``"nanoseconds"`` (default; libcosim's): :func:`communication_times`, each step
    ``t_(k+1) - t_k``. ``"accumulated"`` (ecos's): ``t_(k+1) = t_k + dt`` in floating point
    and every step exactly ``dt``. The two differ by an ulp now and then, which is enough for
    an encoder count to flip after some seconds of a closed loop: to reproduce a tool's
    traces over long runs, use its grid.
    """
    if grid not in TIME_GRIDS:
        raise UserError(f"time_grid: expected one of {list(TIME_GRIDS)}, found {grid!r}")
    times, n = communication_times(dt, duration, t0)
    if grid == "nanoseconds":
        return times, np.diff(times), n
    acc = np.empty(n + 1)
    acc[0] = t = float(t0)
    for k in range(n):
        t = t + dt
        acc[k + 1] = t
    return acc, np.full(n, float(dt)), n
