"""Run a sweep: parse and check the varies, build the points, run the missing ones on an
executor while journaling each result, then write the table and a summary."""

import contextlib
import platform
import shlex
import signal
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from toolbox.errors import UserError
from toolbox.io import remove_stale_temporaries, write_json
from toolbox.sweep import evaluate as ev
from toolbox.sweep.executor import open_executor
from toolbox.sweep.points import build_points, load_base, resolve_varies
from toolbox.sweep.spec import Vary, parse_vary
from toolbox.sweep.store import (JOURNAL, SUMMARY, TABLE, Journal, SweepLock, journal_entry,
                                 write_table)

#: Failed points listed in the summary (all of them are in the table).
MAX_LISTED_FAILURES = 20


@dataclass
class SweepSummary:
    """What a sweep did (also ``DIR/sweep.json`` and ``tics sweep --json``).

    Attributes
    ----------
    design : str
        The base design's name.
    points : int
        Points in the sweep.
    ran : int
        Points computed by this invocation.
    reused : int
        Points taken from the journal of an earlier (interrupted) invocation.
    ok, failed : int
        Points with each status, over the whole sweep.
    failures : list of dict
        ``point``, ``values``, ``error`` of the first failed points.
    elapsed_s : float
        Wall time of this invocation [s].
    """

    design: str
    design_path: str
    evaluate: str
    executor: str
    varies: list
    points: int
    ran: int
    reused: int
    ok: int
    failed: int
    rows: int
    table: str
    journal: str
    elapsed_s: float
    command: str
    failures: list = field(default_factory=list)
    versions: dict = field(default_factory=dict)

    def to_dict(self):
        return asdict(self)


def _versions():
    import casadi
    import control
    import numpy
    import scipy

    import toolbox

    return {"tics": toolbox.__version__, "python": platform.python_version(),
            "numpy": numpy.__version__, "scipy": scipy.__version__,
            "control": control.__version__, "casadi": casadi.__version__}


def _command(design, varies, out, evaluate, options):
    parts = ["tics", "sweep", str(design)]
    for v in varies:
        parts += ["--vary", v.text]
    parts += ["--out", str(out)]
    if evaluate != "predict":
        parts += ["--evaluate", evaluate, "--mc-runs", str(options["mc_runs"])]
        if options.get("mc_duration_s") is not None:
            parts += ["--mc-duration", repr(options["mc_duration_s"])]
    return shlex.join(parts)


def run_sweep(design, vary, out="out/sweep", scheduler=None, workers=None, evaluate="predict",
              resume=True, retry_failed=False, mc_runs=ev.MC_RUNS, mc_duration_s=None,
              progress=None):
    """Run (or resume) a sweep over a design.

    Parameters
    ----------
    design : str or path
        Base design: a TOML path or a name in ``designs/``.
    vary : sequence of str or Vary
        ``KEY=VALUES`` specifications (see :mod:`toolbox.sweep.spec`); the cartesian product
        of their values is swept, the first changing slowest.
    out : path-like
        Output folder: ``sweep.csv`` (table), ``journal.jsonl``, ``sweep.json`` (summary).
    scheduler : str, optional
        Dask scheduler address or scheduler file; default: local processes.
    workers : int, optional
        Local worker processes; default ``os.cpu_count()``.
    evaluate : {"predict", "montecarlo"}
        What each point computes (see :mod:`toolbox.sweep.evaluate`).
    resume : bool
        Keep the journal's finished points and run only the missing ones; ``False`` starts
        afresh (the journal is emptied).
    retry_failed : bool
        On resume, run again the points the journal records as failed.
    mc_runs : int
        Monte Carlo runs per point.
    mc_duration_s : float, optional
        Monte Carlo run length [s]; default the trajectory's duration.
    progress : bool or None
        Show a progress bar; ``None`` shows it when stderr is a terminal.

    Returns
    -------
    SweepSummary

    Raises
    ------
    UserError
        For a bad design, ``--vary`` or option, before any point runs.
    """
    t0 = time.perf_counter()
    varies = [v if isinstance(v, Vary) else parse_vary(v) for v in (vary or [])]
    if not varies:
        raise UserError(parameter="vary", message="expected at least one KEY=VALUES (e.g. "
                        "filters[0].cutoff_hz=10:200:20)")
    raw, path, base = load_base(design)
    varies = resolve_varies(raw, path, varies)
    options = ({"mc_runs": mc_runs, "mc_duration_s": mc_duration_s}
               if evaluate == "montecarlo" else {})
    ev.check_evaluation(evaluate, base, varies, options)

    points = build_points(raw, path, varies)
    ids = [ev.point_id(p, evaluate, options) for p in points]
    out = Path(out)
    with SweepLock(out), _terminate_as_exit():
        return _run_locked(design, raw, path, base, varies, points, ids, out, evaluate,
                           options, resume, retry_failed, scheduler, workers, progress, t0)


@contextlib.contextmanager
def _terminate_as_exit():
    """Turn SIGTERM (``kill PID``) into SystemExit, so that the executor's cleanup runs and
    the worker processes end with the sweep instead of running on."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run_locked(design, raw, path, base, varies, points, ids, out, evaluate, options, resume,
                retry_failed, scheduler, workers, progress, t0):
    """The sweep proper, while this process holds the folder's lock."""
    remove_stale_temporaries(out)
    # the table and summary describe a finished sweep: an older run's must not stand beside
    # a journal that this run is extending (their absence says "not finished")
    for name in (TABLE, SUMMARY):
        (out / name).unlink(missing_ok=True)
    journal = Journal(out / JOURNAL)
    entries = journal.read() if resume else {}

    def needed(pid):
        entry = entries.get(pid)
        return entry is None or (retry_failed and entry["status"] != "ok")

    todo = [(p, pid) for p, pid in zip(points, ids) if needed(pid)]
    ran = len(todo)
    executor_name = "none (all points in the journal)"
    with journal.open(fresh=not resume):
        if todo:
            executor_name = _run_points(todo, entries, journal, evaluate, options, scheduler,
                                        workers, progress)
    rows = write_table(out / TABLE, points, ids, entries, varies, ev.COLUMNS[evaluate])

    statuses = [entries[pid]["status"] for pid in ids]
    failures = [{"point": p.index, "values": p.values, "error": entries[pid]["error"]}
                for p, pid in zip(points, ids) if entries[pid]["status"] != "ok"]
    summary = SweepSummary(
        design=base.name, design_path=path, evaluate=evaluate, executor=executor_name,
        varies=[{"key": v.key, "values": list(v.values)} for v in varies],
        points=len(points), ran=ran, reused=len(points) - ran,
        ok=statuses.count("ok"), failed=len(points) - statuses.count("ok"), rows=rows,
        table=str(out / TABLE), journal=str(out / JOURNAL),
        elapsed_s=time.perf_counter() - t0,
        command=_command(design, varies, out, evaluate, options),
        failures=failures[:MAX_LISTED_FAILURES], versions=_versions())
    write_json(out / SUMMARY, summary.to_dict())
    return summary


def _run_points(todo, entries, journal, evaluate, options, scheduler, workers, progress):
    """Submit every point, journal each result as it arrives; returns the executor's name."""
    from tqdm import tqdm

    executor = open_executor(scheduler, workers)
    interrupted = True
    try:
        futures = {executor.submit(ev.evaluate_point, ev.make_task(p, evaluate, options)):
                   (p, pid) for p, pid in todo}
        failed = 0
        with tqdm(total=len(todo), desc="sweep", unit="point",
                  disable=None if progress is None else not progress) as bar:
            for future in executor.as_completed(futures):
                point, pid = futures[future]
                try:
                    result = future.result()
                # A worker that died (killed, out of memory) fails its point, not the sweep;
                # --retry-failed runs it again.
                except Exception as exc:  # noqa: BLE001
                    result = {"status": "failed", "error": "worker: " + ev.one_line(exc)}
                entry = journal_entry(point, pid, result)
                journal.append(entry)
                entries[pid] = entry
                failed += entry["status"] != "ok"
                bar.update(1)
                if failed:
                    bar.set_postfix(failed=failed)
        interrupted = False
    finally:
        executor.close(cancel=interrupted)
    return executor.description
