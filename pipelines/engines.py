"""Engines that run a job's tasks: in this process, or on a dask.distributed cluster.

An engine is anything with ``name``, ``map(func, *iterables, progress=None) -> list`` (the
results in order) and ``close()`` (:class:`Engine`). Tasks are plain functions of picklable
arguments returning picklable values, so both engines give identical results.
"""
from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

__all__ = ["Engine", "LocalEngine", "DaskEngine", "make_engine", "ENGINES"]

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


class DaskEngine:
    """Tasks run on a dask.distributed cluster.

    Parameters
    ----------
    scheduler : str
        Address of a running scheduler (``tcp://host:8786``); empty for a local cluster of
        ``workers`` processes on this machine.
    workers : int
        Workers of the local cluster (one thread each).

    Workers must have this package installed and see the input files at the same paths
    (a shared file system); only results travel back to this process, which alone writes
    the store.
    """

    name = "dask"

    def __init__(self, scheduler: str = "", workers: int = 2):
        from dask.distributed import Client, LocalCluster

        self._cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout="30s")
        else:
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)

    def map(self, func, *iterables, progress=None) -> list:
        """The results of ``func`` over the iterables, in order, computed on the cluster."""
        from dask.distributed import as_completed

        iterables = [list(it) for it in iterables]
        if not iterables or not iterables[0]:
            return []
        # data (frames, baselines, states) goes to the workers once, ahead of the tasks, rather
        # than inside the task graph; file paths and belt ids travel as they are. Scattered data
        # is not keyed by its content (hash=False): equal values of an earlier map, released when
        # its futures go, would otherwise take this map's inputs with them
        iterables = [it if all(isinstance(v, str) for v in it) else self.client.scatter(it, hash=False)
                     for it in iterables]
        futures = self.client.map(func, *iterables, pure=False)
        if progress is not None:
            for _ in as_completed(futures):
                progress(1)
        return self.client.gather(futures)

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_engine(name: str, scheduler: str = "", workers: int = 2):
    """An engine by name (``local`` or ``dask``)."""
    if name == "local":
        return LocalEngine()
    if name == "dask":
        return DaskEngine(scheduler, workers)
    raise ValueError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}")
