"""Measured logs: reading and validation (docs/diagnosis.md, "Logs" and "Sensors").

A canonical CSV is read with no mapping::

    # design: emps            <- optional ``# key: value`` metadata lines
    t,q1,q1_ref,u1,q1_cmd     <- header
    0.000,0.0,0.0,0.0,0.0     <- samples

``t`` [s] sample times as recorded, ``q<i>`` recorded joint position (counts times the
nominal resolution) [rad or m], optional ``q<i>_ref`` high-resolution reference of the same
joint, ``u<i>`` applied effort [N.m or N], ``q<i>_cmd`` commanded setpoint, ``q<i>_motor``
a motor-side position sensor referred to the joint (its resolution and gear ratio in the
design's ``[sensors.q<i>_motor]``), ``v<i>`` a velocity the instrument logged [rad/s or m/s].

Other layouts go through the design's ``[log]`` table: text with ``%`` or ``#`` comments,
any delimiter, with or without a header; row-major streams (``stride``); MAT v4/v5/v7.3
files, their matrices (``column``, ``row``) and struct fields (dotted names); several files
for one log (``file``); a unit, scale and offset per column::

    [log]
    format = "mat"
    [log.columns]
    t = {name = "data", column = 1, unit = "ms"}
    q1 = {name = "data", column = 2, unit = "counts"}
    u1 = {name = "vir", scale = 35.1507}     # value = factor(unit) * (scale * x + offset)

File formats are read by :mod:`toolbox.diagnose.logfiles`. Every problem raises
:class:`~toolbox.errors.UserError` (or :class:`~toolbox.errors.DesignError` for the tables)
with one line naming the file, the column and the row (or file line) and what was expected.
Nothing is written by this module.
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from toolbox.diagnose import logfiles as lf
from toolbox.diagnose.logfiles import num
from toolbox.errors import DesignError, UserError

FORMATS = ("csv", "text", "mat", "csv_mapped")
#: fewest samples a log (or its window) must hold: the residual tests use 20
#: autocorrelation lags with at least 10 samples per lag
MIN_SAMPLES = 200
#: most samples a log may hold (1000 s at 1 kHz); checked before the file is parsed
MAX_SAMPLES = 1_000_000
#: comment and header lines allowed beyond MAX_SAMPLES data lines in a text log
_PREAMBLE_LINES = 10_000
#: relative disagreement between the log's median sample period and the design's that we
#: accept (crystal and logging tolerances are far below 1 %)
RATE_TOLERANCE = 0.01
#: rms distance [counts] from the nominal grid above which positions are "not on the grid";
#: a raw encoder log is on the grid to rounding (SOURCE.md: 1e-2 counts for EMPS, 1e-8 for the
#: pendulum), while off-grid (filtered) data have the uniform value 1/sqrt(12) = 0.29.
GRID_TOLERANCE_COUNTS = 0.05
#: unit checks ("orders of magnitude"): a raw log whose every position step is a multiple
#: of this many counts is in another unit (a whole-factor grid such as x1 decoding read as
#: x4 is a diagnosis, not a unit error, and stays below it)
UNIT_STEP_FACTOR = 100
#: a column that follows its partner (q_ref, q_motor, q_cmd, v against q; u against the
#: controller's law) with this correlation must match it to within this ratio
CORRELATION_FOR_UNITS = 0.9
UNIT_RATIO = 10.0
#: no robot joint travels this far [m]: prismatic positions spanning more are not metres
MAX_TRAVEL_M = 100.0
#: positions (and velocities per sample) beyond this many counts of their resolution are
#: not in the design's unit (and would lose the grid in float64 arithmetic long before 2^53)
MAX_COUNTS = 1e12

_COLUMN = re.compile(r"^(t|q(\d+)(_ref|_cmd|_motor)?|[uv](\d+))$")


@dataclass(frozen=True)
class Log:
    """A validated log, in SI units.

    Attributes
    ----------
    path : str
    t : ndarray, shape (N,)
        Sample times as recorded [s].
    q : ndarray, shape (N, n)
        Recorded joint positions [rad or m].
    q_ref, u, q_cmd : dict
        Joint index (0-based) -> ndarray (N,): references [rad or m], efforts [N.m or N],
        setpoints [rad or m]; only the joints that have them.
    q_motor : dict
        Joint index (0-based) -> ndarray (N,): the motor-side position sensor referred to
        the joint (motor reading / gear ratio) [rad or m]; its resolution and the gear
        ratio are in :func:`sensors`.
    v : dict
        Joint index (0-based) -> ndarray (N,): a velocity the instrument logged
        [rad/s or m/s].
    metadata : dict
        ``# key: value`` lines of a canonical CSV.
    raw : bool
        Whether positions are raw encoder output (checked to lie on the grid).
    """

    path: str
    t: np.ndarray
    q: np.ndarray
    q_ref: dict = field(default_factory=dict)
    u: dict = field(default_factory=dict)
    q_cmd: dict = field(default_factory=dict)
    q_motor: dict = field(default_factory=dict)
    v: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    raw: bool = True
    q_motor: dict = field(default_factory=dict)
    v: dict = field(default_factory=dict)

    @property
    def n_samples(self):
        return len(self.t)

    @property
    def n_joints(self):
        return self.q.shape[1]

    @property
    def dt(self):
        """Median sampling period [s]."""
        return float(np.median(np.diff(self.t)))

    @property
    def duration(self):
        return float(self.t[-1] - self.t[0])


# ----------------------------------------------------------------------------- sensors
@dataclass(frozen=True)
class Sensors:
    """The design's sensor pairs (its ``[sensors]`` table), one entry per joint.

    Attributes
    ----------
    motor_resolution : tuple of float or None
        Per joint: the quantization interval of ``q<i>_motor`` referred to the joint, that
        is the motor encoder's own interval divided by ``|gear_ratio|`` [rad or m]; None for
        a joint without a motor-side sensor.
    gear_ratio : tuple of float or None
        Per joint: motor motion per joint motion (rad/rad; rad/m for a rotary motor on a
        prismatic joint); None for a joint without a motor-side sensor.
    """

    motor_resolution: tuple
    gear_ratio: tuple

    def has_motor(self, joint):
        """Whether joint ``joint`` (0-based) has a motor-side sensor."""
        return self.motor_resolution[joint] is not None


def with_motor_sensors(design, resolutions, gear_ratio=1.0):
    """``design`` with a ``[sensors.q<i>_motor]`` table per joint: motor encoders of the
    given ``resolutions`` (per joint, None for no sensor) [rad or m, on the motor side] and
    ``gear_ratio``; for logs whose ``q<i>_motor`` columns come from a simulation."""
    from dataclasses import replace

    table = {}
    for i, (joint, res) in enumerate(zip(design.joints, resolutions)):
        if res is not None:
            unit = "resolution_rad" if joint.type == "revolute" else "resolution_m"
            table[f"q{i + 1}_motor"] = {unit: float(res), "gear_ratio": float(gear_ratio)}
    return replace(design, sections={**design.sections, "sensors": table})


def sensors(design):
    """Validate the design's ``[sensors]`` table (docs/diagnosis.md, "Sensors").

    Each ``[sensors.q<i>_motor]`` table describes the motor-side position sensor of joint
    i: ``resolution_rad`` (or ``resolution_m`` for a linear motor), the interval of the
    motor encoder itself, and ``gear_ratio``, motor motion per joint motion.

    Returns
    -------
    Sensors

    Raises
    ------
    DesignError
        Naming ``sensors.<key>`` and what was expected.
    """
    raw = design.sections.get("sensors", {})
    path = design.path
    n = design.n_joints
    if not isinstance(raw, dict):
        raise DesignError(path, "sensors", f"expected a table, found {type(raw).__name__}")
    res, ratio = [None] * n, [None] * n
    for key, spec in raw.items():
        m = re.fullmatch(r"q(\d+)_motor", key)
        if not m or not 1 <= int(m.group(1)) <= n:
            raise DesignError(path, f"sensors.{key}", f"unknown key; expected q1_motor .. "
                              f"q{n}_motor (one table per joint with a motor-side sensor)")
        i = int(m.group(1)) - 1
        where = f"sensors.{key}"
        if not isinstance(spec, dict):
            raise DesignError(path, where, "expected a table {resolution_rad = ..., "
                              "gear_ratio = ...}")
        for k in spec:
            if k not in ("resolution_rad", "resolution_m", "gear_ratio"):
                raise DesignError(path, f"{where}.{k}", "unknown key; expected "
                                  "resolution_rad (or resolution_m) and gear_ratio")
        units = [k for k in ("resolution_rad", "resolution_m") if k in spec]
        if len(units) != 1:
            raise DesignError(path, where, "expected exactly one of resolution_rad (rotary "
                              "motor encoder) or resolution_m (linear)")
        if units[0] == "resolution_m" and design.joints[i].type == "revolute":
            raise DesignError(path, f"{where}.resolution_m", "a revolute joint's motor "
                              "sensor is rotary: expected resolution_rad")
        r = _finite(path, f"{where}.{units[0]}", spec[units[0]])
        if r <= 0:
            raise DesignError(path, f"{where}.{units[0]}", f"expected a positive "
                              f"quantization interval, found {r:g}")
        if "gear_ratio" not in spec:
            raise DesignError(path, f"{where}.gear_ratio", "missing; expected motor motion "
                              "per joint motion (1 for a direct drive)")
        g = _finite(path, f"{where}.gear_ratio", spec["gear_ratio"])
        if g == 0:
            raise DesignError(path, f"{where}.gear_ratio", "expected a non-zero ratio, "
                              "found 0")
        res[i], ratio[i] = r / abs(g), g
    return Sensors(tuple(res), tuple(ratio))


def _finite(path, where, v, expected="a finite number"):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise DesignError(path, where, f"expected {expected}, found {v!r}")
    return float(v)


# ----------------------------------------------------------------------------- log table
#: unit name -> factor to SI, per kind of column; "counts" is the column's own resolution
UNITS = {
    "t": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "iso8601": 1.0},
    "revolute": {"rad": 1.0, "deg": math.pi / 180, "counts": None},
    "prismatic": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "counts": None},
    "revolute_v": {"rad/s": 1.0, "deg/s": math.pi / 180, "counts/s": None},
    "prismatic_v": {"m/s": 1.0, "mm/s": 1e-3, "um/s": 1e-6, "counts/s": None},
    "revolute_u": {"N.m": 1.0},
    "prismatic_u": {"N": 1.0},
}
_SPEC_KEYS = ("name", "column", "row", "stride", "file", "scale", "offset", "unit")
_DELIMITERS = ("auto", ",", ";", "tab", "whitespace")
#: what a sample with an empty cell in a mapped text column gets: an error naming the line,
#: or left out (bus telemetry often logs a row before every field has a value)
EMPTY_CELLS = ("error", "skip")


@dataclass(frozen=True)
class ColumnSpec:
    """Where one canonical column comes from, and its conversion to SI units.

    ``value = factor(unit) * (scale * source + offset)``; ``column`` and ``row`` are
    1-based, as MATLAB counts; ``stride`` regroups a row-major stream into samples of
    ``stride`` values; ``file`` is relative to the log file's folder.
    """

    name: str | None = None
    column: int | None = None
    row: int | None = None
    stride: int | None = None
    file: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    factor: float = 1.0
    date: bool = False                  # ISO 8601 text, read as seconds after the first row

    def describe(self):
        """The source as a user wrote it, for messages (``'data' column 3``)."""
        parts = []
        if self.file:
            parts.append(f"file {self.file!r}")
        if self.name is not None:
            parts.append(repr(self.name))
        if self.stride:
            parts.append(f"stride {self.stride}")
        if self.column:
            parts.append(f"column {self.column}")
        if self.row:
            parts.append(f"row {self.row}")
        return " ".join(parts)


@dataclass(frozen=True)
class LogTable:
    """The design's validated ``[log]`` table (docs/diagnosis.md, "Logs")."""

    format: str = "csv"
    raw: bool = True
    start_s: float | None = None
    stop_s: float | None = None
    delimiter: str = "auto"
    header: object = "auto"
    columns: dict = field(default_factory=dict)   # canonical -> ColumnSpec
    empty: str = "error"                # a sample with an empty mapped cell: error | skip


def log_table(design):
    """Validate ``design.sections["log"]``.

    Returns
    -------
    LogTable

    Raises
    ------
    DesignError
        Naming ``log.<key>`` and what was expected.
    """
    raw = design.sections.get("log", {})
    path = design.path
    if not isinstance(raw, dict):
        raise DesignError(path, "log", f"expected a table, found {type(raw).__name__}")
    known = {"format", "raw", "start_s", "stop_s", "delimiter", "header", "columns", "empty"}
    for k in raw:
        if k not in known:
            raise DesignError(path, f"log.{k}", f"unknown key; expected one of {sorted(known)}")
    fmt = raw.get("format", "csv")
    if fmt not in FORMATS:
        raise DesignError(path, "log.format", f"expected one of {list(FORMATS)}, found {fmt!r}")
    is_raw = raw.get("raw", True)
    if not isinstance(is_raw, bool):
        raise DesignError(path, "log.raw", f"expected true or false, found {is_raw!r}")
    delimiter = raw.get("delimiter", "auto")
    if delimiter not in _DELIMITERS:
        raise DesignError(path, "log.delimiter", f"expected one of {list(_DELIMITERS)}, "
                          f"found {delimiter!r}")
    header = raw.get("header", "auto")
    if header != "auto" and not isinstance(header, bool):
        raise DesignError(path, "log.header", f"expected true, false or \"auto\", found "
                          f"{header!r}")
    empty = raw.get("empty", "error")
    if empty not in EMPTY_CELLS:
        raise DesignError(path, "log.empty", f"expected one of {list(EMPTY_CELLS)}, found "
                          f"{empty!r}")
    window = {}
    for k in ("start_s", "stop_s"):
        v = raw.get(k)
        window[k] = None if v is None else _finite(path, f"log.{k}", v, "a time [s]")
    if None not in window.values() and window["stop_s"] <= window["start_s"]:
        raise DesignError(path, "log.stop_s", f"expected a time after log.start_s = "
                          f"{num(window['start_s'])}, found {num(window['stop_s'])}")
    cols = raw.get("columns", {})
    if not isinstance(cols, dict):
        raise DesignError(path, "log.columns", "expected a table canonical name -> "
                          "{name = ..., scale = ..., offset = ...}")
    columns = {canon: _column_spec(design, canon, spec) for canon, spec in cols.items()}
    if fmt != "csv" and "t" not in columns:
        raise DesignError(path, "log.columns.t", f"format {fmt!r} needs a column map with "
                          "at least t and q1..qn")
    return LogTable(fmt, is_raw, window["start_s"], window["stop_s"], delimiter, header,
                    columns, empty)


def _column_spec(design, canon, spec):
    path, where = design.path, f"log.columns.{canon}"
    m = _COLUMN.match(canon)
    if not m:
        raise DesignError(path, where, "expected a canonical column name t, q<i>, q<i>_ref, "
                          "q<i>_cmd, q<i>_motor, u<i> or v<i>")
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, dict):
        raise DesignError(path, where, "expected {name = \"source\"} or {column = <number>}, "
                          "with optional scale, offset, unit, row, stride, file")
    for k in spec:
        if k not in _SPEC_KEYS:
            raise DesignError(path, f"{where}.{k}", f"unknown key; expected one of "
                              f"{list(_SPEC_KEYS)}")
    for k in ("name", "file"):
        if k in spec and (not isinstance(spec[k], str) or not spec[k]):
            raise DesignError(path, f"{where}.{k}", f"expected a non-empty string, found "
                              f"{spec[k]!r}")
    ints = {}
    for k in ("column", "row", "stride"):
        v = spec.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int)
                              or not 1 <= v <= 10**6):
            raise DesignError(path, f"{where}.{k}", f"expected a whole number 1..1000000 "
                              f"(1 = the first), found {v!r}")
        ints[k] = v
    if spec.get("name") is None and ints["column"] is None:
        raise DesignError(path, where, "expected name = \"source\" (header name or MAT "
                          "variable) or column = <number>")
    if ints["column"] is not None and ints["row"] is not None:
        raise DesignError(path, f"{where}.row", "expected either column or row, found both")
    if ints["stride"] is not None and ints["column"] is None:
        raise DesignError(path, f"{where}.column", f"a stream of {ints['stride']} values per "
                          "sample needs column = <which value of each sample> (1 = the "
                          "first)")
    if ints["stride"] is not None and ints["column"] > ints["stride"]:
        raise DesignError(path, f"{where}.column", f"expected a value 1..{ints['stride']} of "
                          f"each sample (stride {ints['stride']}), found {ints['column']}")
    scale = _finite(path, f"{where}.scale", spec.get("scale", 1.0), "a finite number")
    offset = _finite(path, f"{where}.offset", spec.get("offset", 0.0), "a finite number")
    if scale == 0:
        raise DesignError(path, f"{where}.scale", "expected a non-zero scale, found 0")
    units = _units(design, canon, m)
    unit = spec.get("unit", next(iter(units)))
    if unit not in units:
        raise DesignError(path, f"{where}.unit", f"expected one of {list(units)}, found "
                          f"{unit!r}")
    factor = units[unit]
    if factor is None:                          # counts of the column's own sensor
        i = int(m.group(2) or m.group(4)) - 1
        factor = (sensors(design).motor_resolution[i] if canon.endswith("_motor")
                  else design.joints[i].resolution)
        if factor is None:
            raise DesignError(path, f"{where}.unit", f"counts of a motor sensor need the "
                              f"design's [sensors.{canon}] table")
    return ColumnSpec(spec.get("name"), ints["column"], ints["row"], ints["stride"],
                      spec.get("file"), scale, offset, factor, unit == "iso8601")


def _units(design, canon, m):
    if canon == "t":
        return UNITS["t"]
    i = int(m.group(2) or m.group(4)) - 1
    if i >= design.n_joints:
        raise DesignError(design.path, f"log.columns.{canon}", f"design {design.name!r} has "
                          f"{design.n_joints} joints")
    kind = design.joints[i].type
    return UNITS[kind + {"q": "", "v": "_v", "u": "_u"}[canon[0]]]


# ----------------------------------------------------------------------------- sources
class _Sources:
    """The files of one log, each opened once; columns come out as SI arrays with a
    function naming a sample's place in its file."""

    def __init__(self, path, table):
        self.path, self.table = path, table
        self.files = {}

    def open(self, spec):
        p = self.path if spec.file is None else self.path.parent / spec.file
        if p not in self.files:
            if not p.is_file():
                raise UserError(f"{p}: no such file (log.columns file {spec.file!r}, relative "
                                f"to the log's folder {str(self.path.parent)!r})")
            stride = max([s.stride or 1 for s in self.table.columns.values()] + [1])
            if lf.is_mat(p):
                names = [s.name for s in self.table.columns.values()
                         if s.name and (s.file or None) == spec.file]
                self.files[p] = lf.MatFile(p, names, MAX_SAMPLES * stride)
            else:
                dates = [s.name if s.name is not None else s.column
                         for s in self.table.columns.values()
                         if s.date and (s.file or None) == spec.file]
                self.files[p] = lf.TextFile(p, self.table.delimiter, self.table.header,
                                            MAX_SAMPLES * stride + _PREAMBLE_LINES, dates)
        return p, self.files[p]

    def close(self):
        for f in self.files.values():
            if isinstance(f, lf.MatFile):
                f.close()

    def canonical(self):
        """Columns of a canonical CSV (its header has t and q1), or None."""
        if lf.is_mat(self.path):
            return None
        _, text = self.open(ColumnSpec())
        if text.names is None or not {"t", "q1"} <= set(text.names):
            return None
        cols, where = {}, {}
        for name in text.names:
            if _COLUMN.match(name):
                cols[name] = text.column(name)
                where[name] = _text_where(self.path, text, name, None)
        return cols, where, text.metadata

    def column(self, canon, spec):
        """SI values of one mapped column, its ``where(row)`` function and where its cells
        are empty (None: nowhere)."""
        p, src = self.open(spec)
        label = f"column {canon!r} ({spec.describe()})"
        empty = None
        if spec.date and (isinstance(src, lf.MatFile) or spec.stride):
            raise UserError(f"{p}: {label}: unit \"iso8601\" reads date-time text; a MAT "
                            "file or a stream holds numbers")
        if isinstance(src, lf.MatFile):
            if spec.name is None:
                raise UserError(f"{p}: {label}: a MAT file's column needs name = "
                                "\"variable\"")
            values = _select(p, label, src.get(spec.name), spec)
            def where(i):
                return f"{p}: {label}, sample {i + 1}"
        elif spec.stride:
            values = _select(p, label, src.values(), spec)
            def where(i):
                return f"{p}: {label}, sample {i + 1}"
        else:
            if spec.row is not None:
                raise UserError(f"{p}: {label}: a text file's columns are chosen by name or "
                                "column, not row")
            values = src.column(spec.name, spec.column)
            empty = src.empty_cells(spec.name, spec.column)
            where = _text_where(p, src, canon, spec)
        return _convert(values, spec, where), where, empty


def _text_where(path, text, canon, spec):
    src = f" ({spec.describe()})" if spec is not None else ""

    def where(i):
        line = text.line_of(i)
        at = f"line {line}" if line is not None else f"row {i + 1}"
        return f"{path}: column {canon!r}{src}, {at}"
    return where


def _select(path, label, arr, spec):
    """One signal from a MAT array or a stream: a vector, a column, a row or every
    ``stride``-th value."""
    if spec.stride:
        flat = arr.ravel(order="F") if arr.ndim > 1 else arr
        if flat.size % spec.stride:
            raise UserError(f"{path}: {label}: {flat.size} values are not whole samples of "
                            f"{spec.stride} values (stride)")
        return flat.reshape(-1, spec.stride)[:, spec.column - 1]
    if arr.ndim > 2:
        arr = arr.squeeze()
        if arr.ndim > 2:
            dims = "x".join(str(s) for s in arr.shape)
            raise UserError(f"{path}: {label}: is a {dims} array; expected a vector or a "
                            "matrix")
    if spec.column is not None or spec.row is not None:
        if arr.ndim != 2:
            raise UserError(f"{path}: {label}: is a vector of {arr.size} values; expected a "
                            "matrix to choose a column or row from (drop column/row)")
        axis, k = (1, spec.column) if spec.column is not None else (0, spec.row)
        if k > arr.shape[axis]:
            what = "columns" if axis == 1 else "rows"
            raise UserError(f"{path}: {label}: the matrix has {arr.shape[axis]} {what}; "
                            f"expected 1..{arr.shape[axis]}")
        return arr[:, k - 1] if axis == 1 else arr[k - 1, :]
    if arr.ndim == 2 and min(arr.shape) > 1:
        r, c = arr.shape
        raise UserError(f"{path}: {label}: is a {r}x{c} matrix; choose a signal with "
                        f"column = 1..{c} (one signal per column) or row = 1..{r} (one per "
                        "row)")
    return arr.ravel()


def _convert(values, spec, where):
    """``factor * (scale * source + offset)``; a value that the conversion makes infinite
    is named with its source value."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = spec.factor * (spec.scale * values + spec.offset)
    bad = np.flatnonzero(~np.isfinite(out) & np.isfinite(values))
    if bad.size:
        i = bad[0]
        raise UserError(f"{where(i)}: the file's value {num(values[i])} times scale "
                        f"{num(spec.scale)} is not a finite number; expected a scale that "
                        "gives SI units")
    return out


def _read_columns(path, table):
    """Canonical name -> SI values, name -> where(row), metadata, whether mapped."""
    sources = _Sources(path, table)
    try:
        # a canonical CSV needs no map; a map for text files applies even to a header
        # that has t and q1, a map for MAT files does not (generated logs of a MAT design)
        mapped_text = table.format in ("text", "csv_mapped")
        canon = None if mapped_text and table.columns else sources.canonical()
        if not table.columns or canon is not None:
            if canon is None:
                kind = "MAT file" if lf.is_mat(path) else "file"
                raise UserError(f"{path}: a {kind} without the header t,q1,... needs a column "
                                "map in the design's [log.columns] (docs/diagnosis.md, Logs)")
            cols, where, metadata = canon
            return cols, where, metadata, False
        cols, where, empty = {}, {}, {}
        for canon_name, spec in table.columns.items():
            cols[canon_name], where[canon_name], empty[canon_name] = \
                sources.column(canon_name, spec)
        lengths = {k: len(v) for k, v in cols.items()}
        if len(set(lengths.values())) > 1:
            first = next(iter(lengths))
            odd = next(k for k in lengths if lengths[k] != lengths[first])
            raise UserError(f"{path}: column {odd!r} has {lengths[odd]} samples but "
                            f"{first!r} has {lengths[first]}; expected one value per sample in "
                            "every column")
        metadata = {}
        for f in sources.files.values():
            metadata.update(getattr(f, "metadata", {}))
        cols, where = _empty_cells(path, table, cols, where, empty, metadata)
        return cols, where, metadata, True
    finally:
        sources.close()


def _empty_cells(path, table, cols, where, empty, metadata):
    """Samples with an empty mapped cell: an error naming the first (``log.empty =
    "error"``), or left out, counted in ``metadata["empty_samples_skipped"]``."""
    masks = {c: m for c, m in empty.items() if m is not None}
    if not masks:
        return cols, where
    if table.empty == "error":
        c = min(masks, key=lambda c: np.flatnonzero(masks[c])[0])
        i = np.flatnonzero(masks[c])[0]
        raise UserError(f"{where[c](i)}: empty cell ({int(masks[c].sum())} in this column); "
                        "expected a value, or log.empty = \"skip\" to leave such samples out")
    drop = np.logical_or.reduce(list(masks.values()))
    keep = np.flatnonzero(~drop)
    metadata["empty_samples_skipped"] = str(int(drop.sum()))

    def shifted(w):
        return lambda i: w(int(keep[i])) if 0 <= i < keep.size else w(i)
    return ({c: v[keep] for c, v in cols.items()},
            {c: shifted(w) for c, w in where.items()})


# ----------------------------------------------------------------------------- validation
def read_log(path, design):
    """Read and validate a log for a design.

    Parameters
    ----------
    path : str or path
        Canonical CSV, or text or MAT file(s) described by the design's ``[log]`` table
        (docs/diagnosis.md, "Logs").
    design : toolbox.design.Design

    Returns
    -------
    Log

    Raises
    ------
    UserError
        One line naming the file, the column and the row (or file line) and what was
        expected: missing file or column, a value that is not a finite real number, fewer
        than :data:`MIN_SAMPLES` or more than :data:`MAX_SAMPLES` samples, time that is not
        strictly increasing, a sample rate that disagrees with the design, positions off the
        quantization grid when the log is raw, units that contradict the design by orders
        of magnitude.
    DesignError
        A bad ``[log]`` or ``[sensors]`` table.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such log file" if not path.exists() else
                        f"{path}: is a directory; expected a log file")
    table = log_table(design)
    pair = sensors(design)
    cols, where, metadata, mapped = _read_columns(path, table)
    n = design.n_joints
    _check_names(path, design, cols, pair)
    _check_values(path, cols, where)
    idx = _window(path, cols["t"], table if mapped else LogTable())
    sel = {c: v[idx] for c, v in cols.items()}
    _check_rate(path, sel["t"], design)
    q = np.column_stack([sel[f"q{i + 1}"] for i in range(n)])
    _check_magnitudes(path, design, sel, pair)
    if table.raw:
        for i, joint in enumerate(design.joints):
            _check_grid(path, f"q{i + 1}", q[:, i], joint.resolution, joint.unit)
            if f"q{i + 1}_motor" in sel:
                _check_grid(path, f"q{i + 1}_motor", sel[f"q{i + 1}_motor"],
                            pair.motor_resolution[i], joint.unit)
    _check_units(path, design, sel, pair)

    def pick(prefix, suffix=""):
        return {i: sel[f"{prefix}{i + 1}{suffix}"] for i in range(n)
                if f"{prefix}{i + 1}{suffix}" in sel}

    return Log(str(path), sel["t"], q, pick("q", "_ref"), pick("u"), pick("q", "_cmd"),
               pick("q", "_motor"), pick("v"), metadata, table.raw)


def read_logs(paths, design):
    """Read several runs of one setup and check that they can be diagnosed together.

    Parameters
    ----------
    paths : sequence of str or path
    design : toolbox.design.Design

    Returns
    -------
    list of Log

    Raises
    ------
    UserError
        A log that :func:`read_log` refuses, or runs that differ in their columns or in
        their sample period by more than :data:`RATE_TOLERANCE`.
    """
    paths = list(paths)
    if not paths:
        raise UserError("tics diagnose: expected at least one log file")
    logs = [read_log(p, design) for p in paths]
    first = logs[0]
    for log in logs[1:]:
        a, b = _signature(first), _signature(log)
        if a != b:
            missing = sorted(set(a) ^ set(b))
            raise UserError(f"{log.path}: columns {missing} are in one run but not in "
                            f"{first.path}; expected the same columns in every run of one "
                            "setup")
        if abs(log.dt / first.dt - 1) > RATE_TOLERANCE:
            raise UserError(f"{log.path}: sample period {num(log.dt)} s, but {first.path} "
                            f"has {num(first.dt)} s; expected one rate for every run")
    return logs


def _signature(log):
    names = [f"q{i + 1}" for i in range(log.n_joints)]
    for prefix, suffix, d in (("q", "_ref", log.q_ref), ("u", "", log.u),
                              ("q", "_cmd", log.q_cmd), ("q", "_motor", log.q_motor),
                              ("v", "", log.v)):
        names += [f"{prefix}{i + 1}{suffix}" for i in d]
    return sorted(names)


def _check_names(path, design, cols, pair):
    n = design.n_joints
    needed = ["t"] + [f"q{i + 1}" for i in range(n)]
    for c in needed:
        if c not in cols:
            raise UserError(f"{path}: missing column {c!r}; expected t and q1..q{n} for design "
                            f"{design.name!r} ({n} joints), found {sorted(cols)}")
    for c in cols:
        m = _COLUMN.match(c)
        joint = int(m.group(2) or m.group(4) or 0)
        if joint > n:
            raise UserError(f"{path}: column {c!r}: design {design.name!r} has {n} joints")
        if c.endswith("_motor") and not pair.has_motor(joint - 1):
            raise UserError(f"{path}: column {c!r}: the design {design.name!r} has no "
                            f"[sensors.{c}] table; expected its resolution_rad and "
                            "gear_ratio")


def _check_values(path, cols, where):
    """Finite values, at most :data:`MAX_SAMPLES` of them, strictly increasing time."""
    for c, v in cols.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise UserError(f"{where[c](bad[0])}: expected a finite number, found "
                            f"{num(v[bad[0]])} ({bad.size} such values)")
    t = cols["t"]
    if len(t) > MAX_SAMPLES:
        raise UserError(f"{path}: {len(t)} samples; a log holds at most {MAX_SAMPLES} "
                        "(docs/diagnosis.md, Limits): split the file")
    dts = np.diff(t)
    bad = np.flatnonzero(dts <= 0)
    if bad.size:
        i = bad[0] + 1
        what = "duplicated" if dts[bad[0]] == 0 else "decreasing"
        raise UserError(f"{where['t'](i)}: {what} time {num(t[i])} s after {num(t[i - 1])} s;"
                        " expected strictly increasing sample times")


def _window(path, t, table):
    """Indices of the samples in ``[start_s, stop_s]``, at least :data:`MIN_SAMPLES`."""
    keep = np.ones(len(t), bool)
    if table.start_s is not None:
        keep &= t >= table.start_s
    if table.stop_s is not None:
        keep &= t <= table.stop_s
    idx = np.flatnonzero(keep)
    if idx.size < MIN_SAMPLES:
        span = "" if table.start_s is None and table.stop_s is None else \
            f" in the window log.start_s = {table.start_s} .. log.stop_s = {table.stop_s} s"
        raise UserError(f"{path}: {idx.size} samples{span}; expected at least {MIN_SAMPLES} "
                        "(the residual tests use 20 autocorrelation lags, 10 samples each)")
    return idx


def _check_rate(path, t, design):
    dt = float(np.median(np.diff(t)))
    ratio = dt * design.rate_hz
    if abs(ratio - 1) <= RATE_TOLERANCE:
        return
    # a whole power of 1000 off is a time column in ms or us
    hint = {3: " (is t in ms? set log.columns.t.unit = \"ms\")",
            6: " (is t in us? set log.columns.t.unit = \"us\")"}.get(
        round(math.log10(ratio)) if abs(math.log10(ratio) - round(math.log10(ratio))) < 0.01
        else None, "")
    raise UserError(f"{path}: column 't': median sample period {dt:.6g} s ({1 / dt:.6g} Hz) "
                    f"disagrees with the design's sampling.rate_hz = {design.rate_hz:g}; "
                    f"expected within {100 * RATE_TOLERANCE:g} %{hint}")


def _check_grid(path, name, q, resolution, unit):
    rms = grid_residual(q, resolution)
    if rms <= GRID_TOLERANCE_COUNTS:
        return
    hint = ""
    step = _smallest_step(q)
    if step is not None and not 0.1 < step / resolution < 10:
        hint = (f"; its smallest position step is {step / resolution:.4g} counts: the unit "
                "contradicts the design's (set log.columns." + name + ".unit or scale)")
    raise UserError(
        f"{path}: column {name!r}: positions are not on the quantization grid of the "
        f"design's resolution {resolution:.6g} {unit} (rms distance {rms:.3f} counts, "
        f"expected below {GRID_TOLERANCE_COUNTS}; off-grid data give 0.29){hint}; a filtered "
        "or simulated log needs log.raw = false")


def _smallest_step(q):
    """The smallest clearly nonzero position step (the 1st percentile of the steps)."""
    d = np.abs(np.diff(q))
    d = d[d > 1e-12 * max(1.0, float(np.max(np.abs(q))))]
    return float(np.percentile(d, 1)) if d.size >= 10 else None


def _check_units(path, design, sel, pair):
    """Refuse columns that contradict the design by orders of magnitude (one line each)."""
    n = design.n_joints
    for i, joint in enumerate(design.joints):
        q = sel[f"q{i + 1}"]
        name = f"q{i + 1}"
        steps = np.round(np.diff(q) / joint.resolution)
        nz = np.abs(steps[steps != 0]).astype(np.int64)
        if nz.size >= 10 and grid_residual(q, joint.resolution) <= GRID_TOLERANCE_COUNTS:
            g = int(np.gcd.reduce(nz))
            if g >= UNIT_STEP_FACTOR:
                raise UserError(f"{path}: column {name!r}: every position step is a multiple "
                                f"of {g} counts of the design's resolution "
                                f"{joint.resolution:.6g} {joint.unit}; the log's unit "
                                f"contradicts the design's (set log.columns.{name}.unit or "
                                "scale)")
        if joint.type == "prismatic" and np.ptp(q) > MAX_TRAVEL_M:
            raise UserError(f"{path}: column {name!r}: the positions span {np.ptp(q):.4g} m; "
                            f"expected metres (a joint's travel below {MAX_TRAVEL_M:g} m): set "
                            f"log.columns.{name}.unit (mm, um)")
        for other in (f"q{i + 1}_ref", f"q{i + 1}_motor", f"q{i + 1}_cmd"):
            if other in sel:
                _check_ratio(path, other, sel[other], name, q)
        if f"v{i + 1}" in sel:
            _check_ratio(path, f"v{i + 1}", sel[f"v{i + 1}"], f"the rate of {name}",
                         np.gradient(q, sel["t"]))
    if n == 1 and "u1" in sel and "q1_cmd" in sel and design.sections.get("controller"):
        from toolbox.diagnose.plant_effects import controller

        law = _controller_effort(controller(design), sel["t"], sel["q1"], sel["q1_cmd"])
        _check_ratio(path, "u1", sel["u1"], "the effort the design's [controller] computes "
                     "from the logged q1 and q1_cmd", law)


def _check_magnitudes(path, design, sel, pair):
    """Positions within :data:`MAX_COUNTS` counts of zero, velocities within as many
    counts per sample."""
    for i, joint in enumerate(design.joints):
        for suffix in ("", "_ref", "_cmd", "_motor", "v"):
            name = f"v{i + 1}" if suffix == "v" else f"q{i + 1}{suffix}"
            if name not in sel:
                continue
            res = pair.motor_resolution[i] if suffix == "_motor" else joint.resolution
            per = design.dt if suffix == "v" else 1.0
            with np.errstate(over="ignore"):
                big = float(np.max(np.abs(sel[name]))) * per / res
            if big > MAX_COUNTS:
                counts = f"{big:.3g} counts" if math.isfinite(big) else \
                    f"more than {MAX_COUNTS:g} counts"
                unit = f"{joint.unit}/s" if suffix == "v" else joint.unit
                raise UserError(f"{path}: column {name!r}: values reach "
                                f"{np.max(np.abs(sel[name])):.4g} {unit}, {counts}"
                                f"{' per sample' if suffix == 'v' else ''} of the resolution "
                                f"{res:.6g} {joint.unit}; expected below {MAX_COUNTS:g}: the "
                                f"unit or scale contradicts the design's (log.columns.{name})")


def _check_ratio(path, name, x, reference, y):
    """Refuse ``x`` when it follows ``y`` closely but scaled by an order of magnitude or
    with the opposite sign."""
    x = x - np.mean(x)
    y = y - np.mean(y)
    sxy, syy, sxx = float(x @ y), float(y @ y), float(x @ x)
    if syy == 0 or sxx == 0:
        return
    r = sxy / math.sqrt(sxx * syy)
    if abs(r) < CORRELATION_FOR_UNITS:
        return
    b = sxy / syy
    if b < 0:
        raise UserError(f"{path}: column {name!r} has the opposite sign of {reference} "
                        f"(ratio {b:.4g}, correlation {r:.3f}); expected the same sign "
                        f"(set log.columns.{name}.scale negative)")
    if not 1 / UNIT_RATIO < b < UNIT_RATIO:
        raise UserError(f"{path}: column {name!r} is {b:.4g} times {reference} (correlation "
                        f"{r:.3f}); expected 1: its unit or scale contradicts the design's "
                        f"(set log.columns.{name}.unit or scale)")


def _controller_effort(ctl, t, q, q_cmd):
    """The PD law of docs/diagnosis.md ("Replay modes") on the logged position."""
    dt = np.diff(t)
    if ctl["velocity"] == "central":
        v = np.zeros_like(q)
        v[2:] = (q[2:] - q[:-2]) / (t[2:] - t[:-2])
    else:
        v = np.zeros_like(q)
        v[1:] = np.diff(q) / dt
    return ctl["gain"] * ctl["kv"] * (ctl["kp"] * (q_cmd - q) - v)


def load_diagnosis_design(ref):
    """Load a design for :func:`read_log` and the diagnosis, where ``[robot]`` is optional.

    A diagnosis replays joints, not the robot's kinematics; a design without ``[robot]``
    gets the operational coordinates equal to the joint coordinates (``x<i> = q<i>``).

    Returns
    -------
    toolbox.design.Design
    """
    from toolbox.design import load_design_dict

    raw, path = load_design_dict(ref)
    return parse_diagnosis_design(raw, path)


def parse_diagnosis_design(raw, path="<design>"):
    """:func:`toolbox.design.parse_design` with ``[robot]`` optional (see
    :func:`load_diagnosis_design`)."""
    from toolbox.design import parse_design

    if "robot" not in raw:
        # a bad [[joints]] is then reported as such, not as a missing [robot]
        joints = raw.get("joints") if isinstance(raw.get("joints"), list) else [{}]
        units = ["rad" if isinstance(j, dict) and j.get("type") == "revolute" else "m"
                 for j in joints]
        raw = dict(raw, robot={"kinematics": "expressions", "output_units": units,
                               "expressions": {f"x{i + 1}": f"q{i + 1}"
                                               for i in range(len(joints))}})
    return parse_design(raw, path)


def grid_residual(q, resolution):
    """Rms distance of positions from the best-offset grid ``offset + k resolution`` [counts].

    The grid offset is the circular mean of the fractional counts, so a log whose zero is
    not a multiple of the resolution is still on its grid.
    """
    c = np.asarray(q, float) / resolution
    frac = c - np.round(c)
    offset = np.angle(np.mean(np.exp(2j * np.pi * frac))) / (2 * np.pi)
    d = frac - offset
    d -= np.round(d)
    return float(np.sqrt(np.mean(d * d)))


def write_canonical_csv(path, t, columns, metadata=None):
    """Write a canonical log (atomic). ``columns``: ordered name -> array (N,)."""
    from toolbox.io import write_text

    lines = [f"# {k}: {v}" for k, v in (metadata or {}).items()]
    names = ["t"] + list(columns)
    lines.append(",".join(names))
    data = np.column_stack([t] + [columns[c] for c in columns])
    lines += [",".join(repr(float(x)) for x in row) for row in data]
    return write_text(path, "\n".join(lines) + "\n")
