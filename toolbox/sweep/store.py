"""Sweep results on disk: the per-point journal and the final tidy table.

Journal
-------
``DIR/journal.jsonl`` holds one JSON object per finished point (ok or failed), appended and
flushed as soon as the point's result arrives, so that a sweep killed at any moment keeps
every point it finished (fsync at most every :data:`FSYNC_INTERVAL_S`, so that a machine
crash loses at most that much). A line cut short by the kill is dropped (and truncated
away before the next append). Points are keyed by ``id``
(:func:`toolbox.sweep.evaluate.point_id`); when one appears twice the last line wins. Floats
are written with Python's ``json`` (shortest repr, ``Infinity``/``NaN`` for non-finite), so
they read back bit for bit.

Table
-----
``DIR/sweep.csv`` is written atomically (:func:`toolbox.io.write_csv`) from the journal once
every point has a result: one row per (point, metric), points in sweep order. A failed point
has one row with ``status = failed``, its ``error`` and empty metric columns.
"""

import json
import os
import time
from pathlib import Path

from toolbox.io import write_csv

JOURNAL = "journal.jsonl"
TABLE = "sweep.csv"
SUMMARY = "sweep.json"

#: Columns before the varied keys and the evaluation's metric columns.
LEAD_COLUMNS = ("point", "design_hash", "status", "error", "warnings")

#: Longest time a journal line waits for fsync [s] (a machine crash loses at most this much).
FSYNC_INTERVAL_S = 1.0


LOCK = ".sweep.lock"


class SweepLock:
    """An exclusive lock on a sweep's output folder, held while the sweep runs.

    Two sweeps on one folder would compute every point twice and interleave their journal
    lines, and a ``--fresh`` one would delete the other's journal. The lock is an
    ``flock`` on ``DIR/.sweep.lock``: the kernel releases it when the holder exits, even
    when killed, so a crashed sweep never leaves a stale lock behind.

    Raises
    ------
    UserError
        Another process holds the lock (its pid is named).
    """

    def __init__(self, folder):
        self.path = Path(folder) / LOCK
        self._fh = None

    def __enter__(self):
        from toolbox.errors import UserError

        try:
            import fcntl
        except ImportError:      # no flock on this platform: run unlocked
            return self

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise UserError(parameter="out", key=self.path.parent, message=f"another sweep (pid {holder}) is "
                            f"running on this folder; wait for it to finish or choose "
                            f"another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc):
        if self._fh is not None:
            self._fh.close()     # closing releases the flock
            self._fh = None


class Journal:
    """Append-only JSON-lines record of finished points.

    Parameters
    ----------
    path : path-like
    """

    def __init__(self, path):
        self.path = Path(path)
        self._fh = None
        self._synced = 0.0

    def read(self):
        """Entries by point id (complete lines only; the last line per id wins)."""
        entries = {}
        if not self.path.exists():
            return entries
        with open(self.path, "rb") as fh:
            data = fh.read()
        for line in data.split(b"\n"):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
            except json.JSONDecodeError:
                # Only the last line can be cut short by a kill; it has no newline and the
                # next open truncates it.
                continue
            if isinstance(entry, dict) and "id" in entry:
                entries[entry["id"]] = entry
        return entries

    def open(self, fresh=False):
        """Open for appending; ``fresh`` empties the journal first."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if fresh and self.path.exists():
            self.path.unlink()
        if self.path.exists():
            self._drop_partial_line()
        self._fh = open(self.path, "a", encoding="utf-8")
        return self

    def _drop_partial_line(self):
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):
                fh.truncate(data.rfind(b"\n") + 1)

    def append(self, entry):
        """Write one entry; it survives a kill of this process as soon as this returns."""
        self._fh.write(json.dumps(entry, separators=(",", ":")) + "\n")
        # flush hands the line to the OS, which keeps it when the process is killed; fsync
        # (several ms on a disk) only guards against a crash of the machine, so it is paced.
        self._fh.flush()
        now = time.monotonic()
        if now - self._synced >= FSYNC_INTERVAL_S:
            os.fsync(self._fh.fileno())
            self._synced = now

    def close(self):
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def journal_entry(point, pid, result):
    """The journal line of a point's result (see :func:`toolbox.sweep.evaluate.evaluate_point`)."""
    return {"id": pid, "design_hash": point.design_hash, "values": point.values,
            "seed": point.seed, "status": result["status"], "error": result.get("error", ""),
            "warnings": result.get("warnings", []), "rows": result.get("rows", []),
            "elapsed_s": result.get("elapsed_s"), "host": result.get("host"),
            "pid": result.get("pid")}


def _metric_columns(varies, metric_columns):
    # A varied key that is also a metric column (seed) appears once, among the varied keys.
    keys = {v.key for v in varies}
    return [c for c in metric_columns if c not in keys]


def table_header(varies, metric_columns):
    return list(LEAD_COLUMNS) + [v.key for v in varies] + _metric_columns(varies, metric_columns)


def table_rows(points, ids, entries, varies, metric_columns):
    """Rows of the tidy table, points in sweep order (see the module docstring)."""
    metric_columns = _metric_columns(varies, metric_columns)
    for point, pid in zip(points, ids):
        entry = entries.get(pid)
        lead = [point.index, point.design_hash]
        values = [point.values[v.key] for v in varies]
        if entry is None:
            yield lead + ["missing", "", ""] + values + [""] * len(metric_columns)
            continue
        warn = "; ".join(entry.get("warnings", []))
        if entry["status"] != "ok" or not entry["rows"]:
            yield (lead + [entry["status"], entry.get("error", ""), warn] + values
                   + [""] * len(metric_columns))
            continue
        for row in entry["rows"]:
            yield (lead + ["ok", "", warn] + values
                   + [_cell(row.get(c, "")) for c in metric_columns])


def _cell(value):
    return "" if value is None else value


def write_table(path, points, ids, entries, varies, metric_columns):
    """Write the tidy CSV atomically; returns the number of data rows."""
    rows = list(table_rows(points, ids, entries, varies, metric_columns))
    write_csv(path, table_header(varies, metric_columns), rows)
    return len(rows)
