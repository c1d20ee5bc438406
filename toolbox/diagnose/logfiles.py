"""Reading the files of a measured log: text tables and streams, MAT files (v4, v5, v7.3).

This module knows file formats, not designs: :mod:`toolbox.diagnose.log` maps the arrays it
returns onto canonical columns (docs/diagnosis.md, "Logs"). Every problem raises
:class:`~toolbox.errors.UserError` with one line naming the file and, where there is one,
the line, column or variable; numbers in messages are plain numbers.

Sizes are checked against :data:`MAX_VALUES` before anything of that size is allocated:
a text file's lines are counted in fixed-size chunks first, a MAT variable's shape is read
from its header.
"""

import math
import re
import warnings
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from toolbox.errors import UserError

#: most numbers one log file (or MAT variable) may hold: 320 MB as float64, room for 40
#: columns of :data:`toolbox.diagnose.log.MAX_SAMPLES` samples
MAX_VALUES = 40_000_000
#: longest line of a text log [bytes]: a one-line stream of 400000 numbers
MAX_LINE_BYTES = 8 << 20
#: comment markers of text logs (MATLAB and shell conventions); a line that starts with
#: one is never data nor a header
COMMENTS = ("#", "%")
DELIMITERS = {"auto": "auto", ",": ",", ";": ";", "tab": "\t", "whitespace": None}

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$",
                     re.IGNORECASE)


def num(x):
    """A number as plain text for messages (no numpy repr)."""
    x = float(x)
    if math.isnan(x) or math.isinf(x):
        return str(x)
    return f"{x:.10g}"


def _one_line(exc):
    """A library's exception as one line (its class when it has no message)."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def is_mat(path):
    """Whether a file is a MAT file: its ``.mat`` suffix or MATLAB's text header."""
    if Path(path).suffix.lower() == ".mat":
        return True
    with open(path, "rb") as fh:
        return fh.read(6) == b"MATLAB"


# ----------------------------------------------------------------------------- text
class TextFile:
    """A text log: comment lines, an optional header, then rows of numbers.

    Parameters
    ----------
    path : path
    delimiter : {"auto", ",", ";", "tab", "whitespace"}
        ``auto``: comma if the first non-comment line has one, else semicolon if it has
        one, else whitespace.
    header : {"auto", True, False}
        Whether the first non-comment line names the columns; ``auto``: it does when one
        of its cells is not a number.
    max_lines : int
        Refuse files with more lines than this before parsing them.
    date_columns : collection of str or int, optional
        Columns (header names or 1-based numbers) that hold ISO 8601 date-times
        (``2025-11-09T09:27:03.748Z``); they are read as seconds after the first row's
        date-time, exactly (microseconds), and a date-time without a zone is taken as UTC.

    Attributes
    ----------
    names : list of str or None
        Column names of the header.
    metadata : dict
        ``# key: value`` (or ``% key: value``) lines before the first non-comment line,
        and ``t0_<column>``: the first date-time of each date column.
    empty : ndarray of bool or None
        Where a cell was empty (its value is NaN), shape of :attr:`data`; None when none is.
    """

    def __init__(self, path, delimiter="auto", header="auto", max_lines=MAX_VALUES,
                 date_columns=()):
        self.path = Path(path)
        self._data = None
        self.empty = None
        self.date_columns = set(date_columns)
        n_lines, markers = _count_lines(self.path, max_lines)
        # numpy.loadtxt parses in C with one comment marker, line by line in Python with two
        self.comments = markers[0] if len(markers) == 1 else list(COMMENTS)
        self.metadata, first, self.first_lineno = _preamble(self.path)
        if first is None:
            raise UserError(f"{self.path}: expected rows of numbers, found no data line "
                            "(only blank or comment lines)")
        self.delimiter = _delimiter(first) if delimiter == "auto" else DELIMITERS[delimiter]
        cells = _split(first, self.delimiter)
        if len(cells) * max(n_lines, 1) > MAX_VALUES:
            raise UserError(f"{self.path}: {len(cells)} values per line over {n_lines} lines;"
                            f" a log file holds at most {MAX_VALUES} values "
                            "(docs/diagnosis.md, Limits)")
        if header == "auto":
            header = not all(_NUMBER.match(c) for c in cells)
        self.names = [c.strip('"\'') for c in cells] if header else None
        if self.names is not None:
            dup = [c for c in self.names if self.names.count(c) > 1]
            if dup:
                raise UserError(f"{self.path}: line {self.first_lineno} (header): column "
                                f"{dup[0]!r} appears twice")
        self.data_start = self.first_lineno + (1 if header else 0)   # 1-based file line
        self.n_lines = n_lines

    # ---- the table
    @property
    def data(self):
        """The rows of numbers, shape (N, k)."""
        if self._data is None:
            self._data = self._load()
        return self._data

    def _load(self):
        if self.date_columns:
            return self._parse_rows()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")      # "no data": said below, with the file
                data = np.loadtxt(self.path, delimiter=self.delimiter, comments=self.comments,
                                  skiprows=self.data_start - 1, ndmin=2, dtype=float,
                                  encoding="utf-8",
                                  quotechar='"' if isinstance(self.comments, str) else None)
        except (ValueError, UnicodeDecodeError) as exc:
            # numpy's C reader stops at the first cell that is not a number: read line by
            # line, which names that cell, or reads empty cells and date-times
            return self._parse_rows(exc)
        if data.shape[0] == 0:
            raise UserError(f"{self.path}: expected samples after line {self.data_start - 1},"
                            " found none")
        if self.names is not None and data.shape[1] != len(self.names):
            return self._parse_rows()
        return data

    def _parse_rows(self, exc=None):
        """Read the rows line by line: numbers, empty cells (NaN, marked in :attr:`empty`)
        and date columns; raise the UserError that names the first cell that is none of
        them, or the first line whose width differs."""
        dates = {j for j in range(len(self.names or ())) if self.names[j] in
                 self.date_columns} | {c - 1 for c in self.date_columns if isinstance(c, int)}
        width = len(self.names) if self.names is not None else None
        rows, empty, t0 = [], [], {}
        for lineno, cells in self._rows():
            if width is None:
                width = len(cells)
            if len(cells) != width:
                what = "as in the header" if self.names is not None else "as in line " \
                    f"{self.data_start}"
                raise UserError(f"{self.path}: line {lineno}: expected {width} values {what},"
                                f" found {len(cells)}")
            row, gaps = [], []
            for j, c in enumerate(cells):
                if not c:
                    row.append(math.nan)
                    gaps.append(True)
                    continue
                gaps.append(False)
                if j in dates:
                    stamp = self._date(lineno, j, c)
                    t0.setdefault(j, stamp)
                    row.append((stamp - t0[j]).total_seconds())
                elif _NUMBER.match(c):
                    row.append(float(c))
                else:
                    raise UserError(f"{self.path}: line {lineno}, {self._col(j)}: expected "
                                    f"{'a date-time' if j in dates else 'a number'}, "
                                    f"found {c[:40]!r}")
            rows.append(row)
            empty.append(gaps)
        if not rows:
            reason = f": {_one_line(exc)}" if exc is not None else ""
            raise UserError(f"{self.path}: expected samples after line {self.data_start - 1},"
                            f" found none{reason}")
        for j, stamp in t0.items():
            self.metadata[f"t0_{self.names[j] if self.names else j + 1}"] = stamp.isoformat()
        empty = np.array(empty, bool)
        self.empty = empty if empty.any() else None
        return np.array(rows, float)

    def _col(self, j):
        return f"column {self.names[j]!r}" if self.names else f"column {j + 1}"

    def _date(self, lineno, j, cell):
        try:
            stamp = datetime.fromisoformat(cell)
        except ValueError:
            raise UserError(f"{self.path}: line {lineno}, {self._col(j)}: expected an ISO "
                            f"8601 date-time (2025-11-09T09:27:03.748Z), found "
                            f"{cell[:40]!r}") from None
        return stamp if stamp.tzinfo else stamp.replace(tzinfo=timezone.utc)

    def _rows(self):
        with open(self.path, encoding="utf-8", errors="replace") as fh:
            for lineno, line in enumerate(fh, 1):
                if lineno < self.data_start:
                    continue
                s = _strip_comment(line)
                if s:
                    yield lineno, _split(s, self.delimiter)

    def line_of(self, row):
        """The 1-based file line of data row ``row`` (0-based), counting past comments."""
        for k, (lineno, _) in enumerate(self._rows()):
            if k == row:
                return lineno
        return None

    def column(self, name=None, column=None):
        """One column by header name or 1-based number."""
        data = self.data
        if name is not None:
            if self.names is None:
                raise UserError(f"{self.path}: column {name!r}: the file has no header line; "
                                "expected column = <number> (1 = first column)")
            if name not in self.names:
                raise UserError(f"{self.path}: no column {name!r}; the header has "
                                f"{self.names}")
            return data[:, self.names.index(name)]
        if not 1 <= column <= data.shape[1]:
            raise UserError(f"{self.path}: column {column}: the file has {data.shape[1]} "
                            f"columns; expected 1..{data.shape[1]}")
        return data[:, column - 1]

    def empty_cells(self, name=None, column=None):
        """Where the column's cells are empty (bool per row), or None when none is."""
        self.column(name, column)
        if self.empty is None:
            return None
        mask = self.empty[:, self.names.index(name) if name is not None else column - 1]
        return mask if mask.any() else None

    def values(self):
        """Every number of the file in reading order (a row-major stream), shape (M,).

        Lines may hold any number of values (a stream need not break lines per sample).
        """
        try:
            if self.data is not None and self.empty is None:
                return self.data.ravel()
        except UserError:
            if self.names is not None:
                raise
        # lines of different lengths, or an empty cell (named below)
        out = []
        for lineno, cells in self._rows():
            for j, c in enumerate(cells):
                if not _NUMBER.match(c):
                    raise UserError(f"{self.path}: line {lineno}, value {j + 1}: expected a "
                                    f"number, found {c[:40]!r}")
            out.append(np.array(cells, dtype=float))
        if not out:
            raise UserError(f"{self.path}: expected numbers after line {self.data_start - 1},"
                            " found none")
        return np.concatenate(out)


def _count_lines(path, max_lines):
    """Line count of a file, read in 1 MB chunks, and the comment markers it contains;
    refuses more than ``max_lines`` lines or a line longer than :data:`MAX_LINE_BYTES`."""
    n, found, run = 0, set(), 0
    with open(path, "rb") as fh:
        head = fh.read(4)
        if head[:2] in (b"\xff\xfe", b"\xfe\xff") or b"\x00" in head:
            raise UserError(f"{path}: the file is UTF-16 or binary; expected a text log in "
                            "UTF-8 or ASCII (or a MAT file)")
        chunk = head
        while chunk:
            k = chunk.count(b"\n")
            n += k
            # a line inside a 1 MB chunk is shorter than the limit: only a line that runs
            # across chunks can be longer
            longest = run + (chunk.find(b"\n") if k else len(chunk))
            run = len(chunk) - 1 - chunk.rfind(b"\n") if k else longest
            if longest > MAX_LINE_BYTES:
                raise UserError(f"{path}: a line longer than {MAX_LINE_BYTES} bytes; expected "
                                "a text log (docs/diagnosis.md, Limits)")
            found.update(c for c in COMMENTS if c.encode() in chunk)
            chunk = fh.read(1 << 20)
            if n > max_lines:
                raise UserError(f"{path}: more than {max_lines} lines; a log holds at most "
                                f"{max_lines} lines here (docs/diagnosis.md, Limits): cut "
                                "the file to the experiment")
    return n, sorted(found) or [COMMENTS[0]]


def _strip_comment(line):
    s = line.strip()
    if s.startswith("\ufeff"):
        s = s[1:].strip()
    return "" if not s or s.startswith(COMMENTS) else s


def _preamble(path):
    """Metadata of the leading comment lines, the first non-comment line and its number."""
    metadata = {}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip().lstrip("\ufeff").strip()
            if not s:
                continue
            if s.startswith(COMMENTS):
                key, sep, value = s[1:].partition(":")
                if sep and key.strip() and " " not in key.strip():
                    metadata[key.strip()] = value.strip()
                continue
            return metadata, s, lineno
    return metadata, None, None


def _delimiter(line):
    for d in (",", ";"):
        if d in line:
            return d
    return None


def _split(s, delimiter):
    # an inline comment ends the data of a line, as numpy.loadtxt reads it
    for c in COMMENTS:
        s = s.split(c, 1)[0]
    cells = s.split(delimiter) if delimiter else s.split()
    return [c.strip().strip('"') for c in cells]


# ----------------------------------------------------------------------------- MAT
class MatFile:
    """A MAT file's variables, read on demand by dotted path (``Theta1.signals.values``).

    v4 and v5 files are read with :func:`scipy.io.loadmat`, v7.3 (HDF5) files with h5py.
    Arrays come back in MATLAB's orientation (rows x columns).
    """

    def __init__(self, path, names, max_length=MAX_VALUES):
        self.path = Path(path)
        self.max_length = max_length
        if self.path.stat().st_size == 0:
            raise UserError(f"{self.path}: the file is empty; expected a MAT file")
        with open(self.path, "rb") as fh:
            head = fh.read(520)
        self.v73 = head[512:520] == _HDF5_SIGNATURE or head[:8] == _HDF5_SIGNATURE
        top = sorted({n.split(".")[0] for n in names})
        self._vars = self._load_h5(top) if self.v73 else self._load_v5(top)

    def _load_v5(self, top):
        import scipy.io

        try:
            present = _v5_variables(self.path) if _is_v5(self.path) else {
                name: (shape, cls) for name, shape, cls in scipy.io.whosmat(self.path)}
        except UserError:
            raise
        except Exception as exc:       # any failure of the parser means "not readable"
            raise UserError(f"{self.path}: could not read it as a MAT file (v4, v5 or v7.3): "
                            f"{_one_line(exc)}") from None
        for name in top:
            if name in present:
                shape, cls = present[name]
                _check_size(f"{self.path}: variable {name!r}", shape, self.max_length)
                if cls == "logical":         # loadmat returns MATLAB logicals as uint8
                    raise UserError(f"{self.path}: variable {name!r}: holds logical "
                                    "(true/false) values; expected real numbers")
        try:
            return scipy.io.loadmat(self.path, variable_names=top, simplify_cells=True)
        except Exception as exc:       # truncated or corrupted data past the headers
            raise UserError(f"{self.path}: could not read it as a MAT file (v4, v5 or v7.3): "
                            f"{_one_line(exc)}") from None

    def _load_h5(self, top):
        try:
            import h5py
        except ImportError:
            raise UserError(f"{self.path}: a MAT v7.3 (HDF5) file needs the h5py package: "
                            "pip install h5py") from None
        try:
            self._h5 = h5py.File(self.path, "r")
        except Exception as exc:
            raise UserError(f"{self.path}: could not read it as a MAT v7.3 (HDF5) file: "
                            f"{_one_line(exc)}") from None
        return self._h5

    def close(self):
        if self.v73:
            self._h5.close()

    def get(self, dotted):
        """The array at a dotted path, as float64 in MATLAB orientation (at least 1-D)."""
        try:
            obj, parts = self._vars, dotted.split(".")
            for k, part in enumerate(parts):
                here = ".".join(parts[:k]) or "the file"
                obj = self._child(obj, part, here, dotted)
            return self._array(obj, dotted)
        except UserError:
            raise
        except Exception as exc:      # HDF5 raises on damaged objects only when read
            raise UserError(f"{self.path}: variable {dotted!r}: could not read it: "
                            f"{_one_line(exc)}") from None

    def _child(self, obj, part, here, dotted):
        if self.v73:
            import h5py

            if not isinstance(obj, h5py.Group) or obj is not self._vars and \
                    _h5_class(obj) != "struct" and "MATLAB_sparse" not in obj.attrs:
                raise UserError(f"{self.path}: variable {dotted!r}: {here} is not a struct")
            if part not in obj:
                self._no_field(dotted, part, here, (k for k in obj if not k.startswith("#")))
            return obj[part]
        if isinstance(obj, np.ndarray) and obj.dtype == object and obj.size > 1:
            raise UserError(f"{self.path}: variable {dotted!r}: {here} is an array of "
                            f"{obj.size} structs or cells; expected a single struct")
        if not isinstance(obj, dict):
            raise UserError(f"{self.path}: variable {dotted!r}: {here} is not a struct")
        if part not in obj:
            self._no_field(dotted, part, here, (k for k in obj if not k.startswith("__")))
        return obj[part]

    def _no_field(self, dotted, part, here, fields):
        raise UserError(f"{self.path}: variable {dotted!r}: no {part!r} in {here}; found "
                        f"{sorted(fields)}")

    def _array(self, obj, dotted):
        where = f"{self.path}: variable {dotted!r}"
        if self.v73:
            obj = self._h5_array(obj, where)
        import scipy.sparse

        if scipy.sparse.issparse(obj):
            _check_size(where, obj.shape, self.max_length)
            try:
                # a damaged file gives indices out of range: toarray() would read past
                # its buffers (a segmentation fault), so the structure is checked first
                obj.check_format(full_check=True)
            except ValueError as exc:
                raise UserError(f"{where}: a damaged sparse matrix: {_one_line(exc)}") \
                    from None
            obj = obj.toarray()
        if isinstance(obj, dict):
            raise UserError(f"{where}: is a struct with fields {sorted(obj)}; expected a "
                            "numeric array (name a field with a dotted path)")
        if isinstance(obj, (str, list)) or isinstance(obj, np.ndarray) and obj.dtype.kind in \
                "OUS":
            what = "text" if isinstance(obj, str) or obj.dtype.kind in "US" else \
                "a cell array"
            raise UserError(f"{where}: is {what}; expected a numeric array")
        arr = np.atleast_1d(np.asarray(obj))
        kind = arr.dtype.kind
        if kind == "b":
            raise UserError(f"{where}: holds logical (true/false) values; expected real "
                            "numbers")
        if kind == "c":
            raise UserError(f"{where}: holds complex numbers; expected real numbers")
        if kind not in "iuf":
            raise UserError(f"{where}: holds {arr.dtype} values; expected real numbers")
        if arr.size == 0:
            raise UserError(f"{where}: is empty; expected samples")
        return arr.astype(float, copy=False)

    def _h5_array(self, obj, where):
        import h5py
        import scipy.sparse

        cls = _h5_class(obj)
        if isinstance(obj, h5py.Group):
            if "MATLAB_sparse" in obj.attrs:
                rows = int(obj.attrs["MATLAB_sparse"])
                jc = obj["jc"][()]
                _check_size(where, (rows, len(jc) - 1), self.max_length)
                data = obj["data"][()] if "data" in obj else np.zeros(0)
                ir = obj["ir"][()] if "ir" in obj else np.zeros(0, int)
                if data.dtype.names:
                    raise UserError(f"{where}: holds complex numbers; expected real numbers")
                return scipy.sparse.csc_matrix((data, ir, jc), shape=(rows, len(jc) - 1))
            return {k: None for k in obj}          # a struct: reported by the caller
        if "MATLAB_empty" in obj.attrs and obj.attrs["MATLAB_empty"]:
            raise UserError(f"{where}: is empty; expected samples")
        if cls == "logical":
            raise UserError(f"{where}: holds logical (true/false) values; expected real "
                            "numbers")
        if cls in ("char", "cell"):
            raise UserError(f"{where}: is {'text' if cls == 'char' else 'a cell array'}; "
                            "expected a numeric array")
        if obj.dtype.names:
            what = "complex numbers" if "real" in obj.dtype.names else "records"
            raise UserError(f"{where}: holds {what}; expected real numbers")
        _check_size(where, obj.shape, self.max_length)
        try:
            # HDF5 stores MATLAB's column-major arrays with the dimensions reversed
            return np.asarray(obj[()]).T
        except Exception as exc:
            raise UserError(f"{where}: could not read it: {_one_line(exc)}") from None


# MAT v5 headers (MathWorks, "MAT-File Format", 2023: 128-byte file header, then data
# elements with an 8-byte tag; variables are miMATRIX elements, compressed ones miCOMPRESSED
# zlib streams of one miMATRIX). Read here so that sizes are known before anything is
# decompressed into memory: scipy.io.whosmat inflates a compressed variable whole.
_MI_MATRIX, _MI_COMPRESSED = 14, 15
_MX_CLASSES = {1: "cell", 2: "struct", 3: "object", 4: "char", 5: "sparse", 6: "double",
               7: "single", 8: "int8", 9: "uint8", 10: "int16", 11: "uint16", 12: "int32",
               13: "uint32", 14: "int64", 15: "uint64"}
#: most bytes one MAT variable may inflate to (MAX_VALUES float64 plus its headers)
_MAX_VARIABLE_BYTES = 8 * MAX_VALUES + (1 << 20)


def _is_v5(path):
    with open(path, "rb") as fh:
        head = fh.read(128)
    return len(head) == 128 and head[:6] == b"MATLAB" and head[126:128] in (b"IM", b"MI")


def _v5_variables(path):
    """name -> (shape, class) of a MAT v5 file's variables, from their headers; a
    compressed variable is inflated in 64 kB steps and only counted, never held."""
    import struct
    import zlib

    out = {}
    with open(path, "rb") as fh:
        head = fh.read(128)
        end = "<" if head[126:128] == b"IM" else ">"
        k = 0
        while tag := fh.read(8):
            k += 1
            if len(tag) < 8:
                raise UserError(f"{path}: truncated after variable {k - 1}; expected a MAT "
                                "file's data element")
            mdtype, nbytes = struct.unpack(end + "II", tag)
            start = fh.tell()
            if mdtype == _MI_COMPRESSED:
                prefix = _inflate_prefix(path, fh, nbytes, k, zlib)
            elif mdtype == _MI_MATRIX:
                prefix = tag + fh.read(min(nbytes, 4096))
            else:
                prefix = None                  # not a variable (e.g. a subsystem block)
            if prefix is not None:
                name, shape, cls = _v5_matrix_header(prefix, end, struct)
                out[name] = (shape, cls)
            fh.seek(start + nbytes + (0 if mdtype == _MI_COMPRESSED else -nbytes % 8))
    return out


def _inflate_prefix(path, fh, nbytes, k, zlib):
    """The first 4 kB of a compressed variable, after checking what it inflates to."""
    z = zlib.decompressobj()
    prefix, total, left = b"", 0, nbytes
    while left > 0:
        chunk = fh.read(min(left, 1 << 16))
        if not chunk:
            raise UserError(f"{path}: variable {k} is truncated; expected {nbytes} "
                            "compressed bytes")
        left -= len(chunk)
        data = chunk
        while data:
            piece = z.decompress(data, 1 << 16)
            total += len(piece)
            if len(prefix) < 4096:
                prefix += piece[:4096 - len(prefix)]
            if total > _MAX_VARIABLE_BYTES:
                raise UserError(f"{path}: variable {k} inflates to more than "
                                f"{_MAX_VARIABLE_BYTES} bytes; a log file holds at most "
                                f"{MAX_VALUES} values (docs/diagnosis.md, Limits)")
            data = z.unconsumed_tail
    return prefix


def _v5_matrix_header(b, end, struct):
    """(name, dims, class) from the start of a miMATRIX element."""
    def element(off):
        mdtype, nbytes = struct.unpack_from(end + "II", b, off)
        if mdtype >> 16:                       # small element: data in the tag itself
            return mdtype >> 16, off + 4, off + 8
        return nbytes, off + 8, off + 8 + nbytes + (-nbytes % 8)

    mdtype, _ = struct.unpack_from(end + "II", b, 0)
    if mdtype != _MI_MATRIX:
        raise ValueError(f"expected a matrix element, found type {mdtype}")
    _, flags_at, nxt = element(8)
    flags = struct.unpack_from(end + "I", b, flags_at)[0]
    n, dims_at, nxt = element(nxt)
    dims = struct.unpack_from(end + f"{n // 4}i", b, dims_at)
    n, name_at, _ = element(nxt)
    name = b[name_at:name_at + n].decode("latin-1")
    cls = "logical" if flags & 0x200 else _MX_CLASSES.get(flags & 0xFF, "unknown")
    return name, tuple(dims), cls


def _h5_class(obj):
    c = obj.attrs.get("MATLAB_class", b"")
    return c.decode() if isinstance(c, bytes) else str(c)


def _check_size(where, shape, max_length):
    """Refuse an array of more than :data:`MAX_VALUES` numbers or longer than
    ``max_length`` along a dimension, from its shape alone."""
    size = math.prod(int(s) for s in shape)
    dims = "x".join(str(int(s)) for s in shape)
    if size > MAX_VALUES:
        raise UserError(f"{where}: is {dims} ({size} values); a log file holds at most "
                        f"{MAX_VALUES} values (docs/diagnosis.md, Limits)")
    if shape and max(int(s) for s in shape) > max_length:
        raise UserError(f"{where}: is {dims}; a log holds at most {max_length} values per "
                        "signal (docs/diagnosis.md, Limits): split the file")
