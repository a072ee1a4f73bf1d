"""Engines that run a job's tasks: in this process, or on a dask.distributed cluster.

An engine is anything with ``name``, ``map(func, *iterables, progress=None) -> list`` (the
results in order) and ``close()`` (:class:`Engine`). Tasks are plain functions of picklable
arguments returning picklable values, so both engines give identical results.
"""
from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

from monitor.errors import MonitorError

__all__ = ["Engine", "LocalEngine", "DaskEngine", "EngineError", "make_engine", "ENGINES"]

#: Engine names a job spec may give.
ENGINES = ("local", "dask")


@runtime_checkable
class Engine(Protocol):
    """Runs tasks and returns their results in order."""

    name: str

    def map(self, func: Callable, *iterables, progress: Callable[[int], None] | None = None) -> list:
        """``[func(*args) for args in zip(*iterables)]``, computed by the engine; ``progress(1)`` per task."""

    def close(self) -> None:
        """Release the engine's resources."""

class LocalEngine:
    """Tasks run one after another in this process."""

    name = "local"

    def map(self, func, *iterables, progress=None) -> list:
        """``[func(*args) for args in zip(*iterables)]``; ``progress(1)`` after each task."""
        out = []
        for args in zip(*iterables):
            out.append(func(*args))
            if progress is not None:
                progress(1)
        return out

    def close(self) -> None:
        pass


class EngineError(MonitorError, RuntimeError):
    """The engine could not run the tasks (the cluster unreachable, or lost while they ran)."""


class DaskEngine:
    """Tasks run on a dask.distributed cluster.

    Parameters
    ----------
    scheduler : str
        Address of a running scheduler (``tcp://host:8786``); empty for a local cluster of
        ``workers`` processes on this machine.
    workers : int
        Workers of the local cluster (one thread each).
    retries : int
        How many times the tasks left unfinished are submitted again when the cluster loses
        them (a worker dies, taking its tasks' inputs with it). A task whose worker dies is
        also retried by the scheduler itself on another worker.
    no_worker_timeout_s : float
        Give up when the cluster has had no worker for this long.
    connect_timeout_s : float
        How long to try to reach the scheduler.

    Workers must have this package installed and see the input files at the same paths
    (a shared file system); only results travel back to this process, which alone writes
    the store. A cluster that cannot be reached, or is lost for good, raises
    :class:`EngineError` (one line; nothing is committed, the next run does the work).
    """

    name = "dask"

    def __init__(self, scheduler: str = "", workers: int = 2, retries: int = 2, no_worker_timeout_s: float = 120.0,
                 connect_timeout_s: float = 30.0):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        self.retries, self.no_worker_timeout_s = int(retries), float(no_worker_timeout_s)
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=f"{connect_timeout_s}s")
            except (OSError, TimeoutError) as exc:
                raise EngineError(f"cannot reach the dask scheduler at {scheduler}: {' '.join(str(exc).split())}") from None
        else:
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)

    def map(self, func, *iterables, progress=None) -> list:
        """The results of ``func`` over the iterables, in order, computed on the cluster.

        A task's own exception is raised as it is; the cluster losing tasks (or their inputs)
        resubmits the unfinished ones up to ``retries`` times, then raises :class:`EngineError`.
        """
        rows = list(zip(*[list(it) for it in iterables]))
        results = [_MISSING] * len(rows)
        lost, killed = _cluster_failures()
        for attempt in range(self.retries + 1):
            todo = [i for i, r in enumerate(results) if r is _MISSING]
            if not todo:
                break
            try:
                self._run(func, rows, todo, results, progress)
            except killed as exc:
                raise EngineError(f"dask: {' '.join(str(exc).split())[:300]}; nothing was committed") from None
            except lost as exc:
                if attempt == self.retries:
                    raise EngineError(f"the dask cluster lost tasks {self.retries + 1} times ({type(exc).__name__}: "
                                      f"{' '.join(str(exc).split())[:200]}); nothing was committed") from None
        return results

    def _run(self, func, rows, todo, results, progress) -> None:
        """Submit the rows ``todo``; store each result as it arrives."""
        from dask.distributed import wait

        columns = [[rows[i][k] for i in todo] for k in range(len(rows[0]))]
        # data (frames, baselines, states) goes to the workers once, ahead of the tasks, rather
        # than inside the task graph; file paths and belt ids travel as they are. Scattered data
        # is not keyed by its content (hash=False): equal values of an earlier map, released when
        # its futures go, would otherwise take this map's inputs with them
        columns = [c if all(isinstance(v, str) for v in c) else self.client.scatter(c, hash=False) for c in columns]
        futures = self.client.map(func, *columns, pure=False)
        index = {f.key: i for f, i in zip(futures, todo)}
        pending, idle_since = set(futures), None
        while pending:
            try:
                done, pending = wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                idle_since = self._check_workers(idle_since)
                continue
            idle_since = None
            done = list(done)
            for f, value in zip(done, self.client.gather(done)):  # a task's error, or a lost future, raises here
                results[index[f.key]] = value
                if progress is not None:
                    progress(1)

    def _check_workers(self, idle_since: float | None) -> float | None:
        import time

        if self.client.scheduler_info().get("workers"):
            return None
        now = time.monotonic()
        if idle_since is not None and now - idle_since > self.no_worker_timeout_s:
            raise EngineError(f"the dask cluster has had no worker for {self.no_worker_timeout_s:.0f} s; "
                              "nothing was committed")
        return now if idle_since is None else idle_since

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


_MISSING = object()


def _cluster_failures() -> tuple:
    """Exceptions of the cluster losing work (retried), and of a task killing its workers (not retried)."""
    from concurrent.futures import CancelledError

    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    return (CancelledError, CommClosedError), KilledWorker


def make_engine(name: str, scheduler: str = "", workers: int = 2):
    """An engine by name (``local`` or ``dask``)."""
    if name == "local":
        return LocalEngine()
    if name == "dask":
        return DaskEngine(scheduler, workers)
    raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}")
