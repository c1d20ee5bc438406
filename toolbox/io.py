"""Atomic output: single files written to a temporary file and renamed; a command's output
folder recorded run by run.

A reader never sees a half-written file, and an error while writing leaves any previous
file in place. A command whose outputs belong together (a report beside its figures and
data) runs inside :func:`run_record`: ``DIR/tics-run.json`` says whether the run completed,
and no file of an older run stays beside the new ones. Temporaries left by a process that was killed (it could
not clean up) carry its process id and are removed by the next writer once that process is
gone (:func:`remove_stale_temporaries`).
"""

import contextlib
import glob
import json
import math
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

#: Name stems of temporaries: ``.<name>.<pid>.<random>.tmp`` (files), ``.partial`` (folders).
_TMP_PATTERN = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[A-Za-z0-9_]+\.(tmp|partial|old)$")


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder, name=None):
    """Delete the temporary files and folders in ``folder`` whose writing process is gone.

    Parameters
    ----------
    folder : str or path
    name : str, optional
        Only the temporaries of this target file or folder name.

    Returns
    -------
    list of pathlib.Path
        What was removed.
    """
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    entries = folder.glob(f".{glob.escape(name)}.*") if name else folder.iterdir()
    for entry in entries:
        m = _TMP_PATTERN.match(entry.name)
        if m is None or int(m["pid"]) == os.getpid() or _alive(int(m["pid"])):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                entry.unlink()
        removed.append(entry)
    return removed


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` when the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, path.name)   # of earlier writers that were killed
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp",
                               dir=path.parent)
    os.close(fd)
    # mkstemp creates 0600; give the file the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text):
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path, obj):
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def save_figure(fig, path, dpi=110):
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def write_csv(path, header, rows):
    """Write rows (sequences) under a header to a CSV file atomically."""
    import csv

    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for r in rows:
                w.writerow(r)
    return Path(path)


# ----------------------------------------------------------------------------- TOML
def _toml_string(text):
    """A TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(k):
    k = str(k)
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _toml_string(k)


def _toml_value(v):
    if hasattr(v, "ndim") and v.ndim > 0:
        v = v.tolist()
    elif hasattr(v, "item"):
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}"
                               for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to TOML")


def _is_table_array(v):
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def toml_text(data, header=""):
    """A TOML document for nested dicts (tables), lists of dicts (arrays of tables), scalars
    and arrays (numpy scalars and arrays included).

    Parameters
    ----------
    data : dict
    header : str, optional
        Comment at the top; each of its lines becomes a ``#`` line.

    ``None`` values are omitted (TOML has no null); non-finite floats are written as TOML's
    ``nan``, ``inf`` and ``-inf``.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def table(d, prefix):
        for k, v in d.items():
            if v is not None and not isinstance(v, dict) and not _is_table_array(v):
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in d.items():
            name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
            if isinstance(v, dict):
                lines.extend(["", f"[{name}]"])
                table(v, name)
            elif _is_table_array(v):
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    table(item, name)

    table(data, "")
    return "\n".join(lines).strip("\n") + "\n"


# ----------------------------------------------------------------------------- run records
#: the record of the run that wrote a command's output folder
RUN_RECORD = "tics-run.json"


def _recorded_files(out):
    try:
        record = json.loads((out / RUN_RECORD).read_text())
        files = record.get("files", [])
    except (OSError, ValueError, AttributeError):
        return None, []
    return record, [f for f in files if isinstance(f, str)]


def _written_since(out, start_s):
    skip = {RUN_RECORD}
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")
                  if p.is_file() and not p.is_symlink() and p.name not in skip
                  and not _TMP_PATTERN.match(p.name) and p.stat().st_mtime >= start_s)


def _inside(out, rel):
    path = (out / rel)
    try:
        path.resolve().relative_to(out.resolve())
    except ValueError:
        return None
    return path


#: the output folders with a record open in this process (resolved paths)
_OPEN_RECORDS = set()


@contextlib.contextmanager
def run_record(out, command):
    """Mark a command's output folder complete, and leave no file of an older run beside it.

    While the command runs, ``out/tics-run.json`` says ``"complete": false``. When it
    succeeds, the files of the previous run (as its record lists them) that this run did not
    write again are removed and the record lists this run's files with ``"complete": true``.
    When it fails before writing anything (bad input), the previous record is put back as it
    was: nothing is lost. When it fails after writing, the record stays incomplete and lists
    the files of both runs, so that the next run removes them. Only files a record lists are
    ever removed; a user's own files in ``out`` are left alone (docs/reliability.md).

    Parameters
    ----------
    out : str, path or None
        The command's ``--out`` folder. None (nothing is written) records nothing, and so
        does a folder whose record is already open in this process: the outer writer (the
        ``tics`` command around a library function that records its own outputs) owns it.
    command : str
        What the record names as the writer (e.g. ``"tics cosim"``).
    """
    key = Path(out).resolve() if out is not None else None
    if key is None or key in _OPEN_RECORDS:
        yield Path(out) if out is not None else None
        return
    _OPEN_RECORDS.add(key)
    try:
        with _recorded(Path(out), command):
            yield Path(out)
    finally:
        _OPEN_RECORDS.discard(key)


@contextlib.contextmanager
def _recorded(out, command):
    """:func:`run_record`'s work on one folder."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    previous, old_files = _recorded_files(out)
    old_text = (out / RUN_RECORD).read_text() if previous is not None else None
    start_s = math.floor(time.time())   # filesystems with whole-second times included
    write_json(out / RUN_RECORD, {"command": command, "complete": False, "pid": os.getpid(),
                                  "files": old_files})
    try:
        yield out
    except BaseException:
        new_files = _written_since(out, start_s)
        if not new_files and old_text is not None:
            write_text(out / RUN_RECORD, old_text)
        elif not new_files:
            (out / RUN_RECORD).unlink(missing_ok=True)
            if created and not any(out.iterdir()):
                out.rmdir()
        else:
            write_json(out / RUN_RECORD, {"command": command, "complete": False,
                                          "files": sorted(set(old_files) | set(new_files))})
        raise
    new_files = _written_since(out, start_s)
    for rel in set(old_files) - set(new_files):
        path = _inside(out, rel)
        if path is not None and path.is_file():
            path.unlink()
    write_json(out / RUN_RECORD, {"command": command, "complete": True, "files": new_files})
