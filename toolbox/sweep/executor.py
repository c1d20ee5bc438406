"""Where sweep points run: local processes, or a Dask distributed cluster.

Both executors offer the same small interface: ``submit(fn, arg) -> future``,
``as_completed(futures)`` yielding futures as they finish, ``future.result()``, and
``close()``. Work items and results are plain picklable data (see
:mod:`toolbox.sweep.evaluate`), so a point computes the same numbers wherever it runs.

Local runs use a :class:`concurrent.futures.ProcessPoolExecutor` whose workers start from a
``forkserver`` that has already imported the toolbox: forking the command's own process
would copy its threads' locks (BLAS, progress bar) into the children, and spawning would make
every worker import CasADi and SciPy again (about 1 s each).

A Dask cluster is reached with ``distributed.Client(ADDRESS)``. Its workers must be able to
import the same version of ``toolbox`` (install tics on every worker machine); this is
checked when the client connects.
"""

import concurrent.futures
import multiprocessing
import os
from pathlib import Path

from toolbox.errors import UserError

#: How long to wait for a Dask scheduler to answer, and for its first worker [s].
CONNECT_TIMEOUT_S = 10.0
WORKER_TIMEOUT_S = 60.0


def _exit_with(sweep_pid):
    """Worker initializer: end this worker as soon as the sweep process ``sweep_pid`` ends.

    A killed sweep cannot tell its workers: they are children of the forkserver, which
    stays alive as long as they do, and they wait on a task queue whose write end they hold
    themselves. So each worker watches the sweep: a daemon thread waits on a pidfd (Linux;
    elsewhere it polls the pid) and exits the worker when the sweep is gone, so that
    ``kill PID`` (even SIGKILL) leaves no worker computing on or holding the sweep's stdout.
    """
    import threading

    def watch():
        try:
            import select

            fd = os.pidfd_open(sweep_pid)
            select.select([fd], [], [])
        except (AttributeError, OSError):
            import time

            while True:
                try:
                    os.kill(sweep_pid, 0)
                except ProcessLookupError:
                    break
                except PermissionError:
                    pass
                time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="tics-sweep-watch", daemon=True).start()


class LocalExecutor:
    """Points in local worker processes.

    Parameters
    ----------
    workers : int, optional
        Worker processes; default ``os.cpu_count()``.
    """

    def __init__(self, workers=None):
        if workers is None:
            workers = os.cpu_count() or 1
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise UserError(parameter="workers", message=f"expected a positive integer, found {workers!r}")
        self.workers = workers
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["toolbox.sweep.evaluate", "toolbox.analysis.predict",
                                    "toolbox.analysis.montecarlo"])
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_exit_with,
            initargs=(os.getpid(),))

    @property
    def description(self):
        return f"local, {self.workers} worker process{'es' if self.workers > 1 else ''}"

    def submit(self, fn, arg):
        return self._pool.submit(fn, arg)

    def as_completed(self, futures):
        return concurrent.futures.as_completed(futures)

    def close(self, cancel=False):
        if cancel:
            # interrupted: stop the points that are running, do not wait for them
            for process in list(getattr(self._pool, "_processes", {}).values()):
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=cancel)


def _worker_version():
    import toolbox

    return toolbox.__version__


class DaskExecutor:
    """Points on a Dask distributed cluster.

    Parameters
    ----------
    address : str
        The scheduler's address (``tcp://host:8786``) or the path of a scheduler file
        (``dask scheduler --scheduler-file FILE``).
    """

    def __init__(self, address):
        try:
            import distributed
        except ModuleNotFoundError:
            raise UserError(parameter="scheduler", message="needs the 'distributed' package (pip install "
                            "distributed) to reach a Dask cluster") from None
        self._distributed = distributed
        kwargs = {"timeout": CONNECT_TIMEOUT_S, "set_as_default": False}
        if address.endswith(".json") and Path(address).is_file():
            kwargs["scheduler_file"] = address
        else:
            kwargs["address"] = address
        try:
            self._client = distributed.Client(**kwargs)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(parameter="scheduler", key=address, message=f"could not connect to a Dask scheduler "
                            f"({type(exc).__name__}: {' '.join(str(exc).split())}); expected "
                            f"tcp://HOST:PORT or a scheduler file") from None
        self.address = address
        self._futures = []
        try:
            self._client.wait_for_workers(1, timeout=WORKER_TIMEOUT_S)
            self._check_workers()
        except BaseException:
            self._client.close()
            raise

    def _check_workers(self):
        import toolbox

        try:
            versions = self._client.run(_worker_version)
        except (ImportError, ModuleNotFoundError) as exc:
            raise UserError(parameter="scheduler", key=self.address, message=f"the Dask workers cannot import the "
                            f"toolbox ({exc}); install tics on every worker") from None
        wrong = {w: v for w, v in versions.items() if v != toolbox.__version__}
        if wrong:
            w, v = next(iter(wrong.items()))
            raise UserError(parameter="scheduler", key=self.address, message=f"worker {w} runs tics {v}, expected "
                            f"{toolbox.__version__} (the same version as this command)")
        self.n_workers = len(versions)

    @property
    def description(self):
        return f"dask {self.address}, {self.n_workers} workers"

    def submit(self, fn, arg):
        # pure=False: never merge two submissions into one task by argument hash.
        future = self._client.submit(fn, arg, pure=False)
        self._futures.append(future)
        return future

    def as_completed(self, futures):
        return self._distributed.as_completed(list(futures), loop=self._client.loop)

    def close(self, cancel=False):
        if cancel and self._futures:
            self._client.cancel(self._futures)
        self._futures = []
        self._client.close()


def open_executor(scheduler=None, workers=None):
    """A :class:`DaskExecutor` when ``scheduler`` is given, else a :class:`LocalExecutor`."""
    if scheduler:
        if workers is not None:
            raise UserError(parameter="workers", message="applies to local runs; a Dask cluster (scheduler) "
                            "brings its own workers")
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
