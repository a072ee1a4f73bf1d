"""Identification of a stream of aligned chunks, belt by belt: the pure core of a replay.

:class:`StreamIdentifier` takes any :class:`ChunkSource` (a
:class:`~monitor.iotools.recording.RecordingReader`, or anything that yields
:class:`~monitor.identification.samples.AlignedChunk` values and describes their belts),
gives each belt its own :class:`~monitor.identification.windower.BeltWindower` and yields one
:class:`BeltBatch` of windows and rejects per chunk, in time order per belt. An optional
:class:`WindowStage` (detection, for one) sees every batch before it is handed out::

    source -> AlignedChunk -> BeltWindower -> (windows, rejects) -> stage.update -> BeltBatch

Windows and rejects travel as Arrow tables (columnar, one per chunk; :mod:`monitor.identification.frames`),
which is what a stage receives and returns. Nothing is written: the replay (:func:`pipelines.replay.replay`)
adds the writers, scheduled jobs and baseline fitting take pandas frames directly (:func:`identify_frames`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Protocol, runtime_checkable

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from monitor.identification.frames import (
    WindowBatch,
    as_table,
    concat_tables,
    empty_table,
    rejects_schema,
    to_pandas,
    windows_schema,
)
from monitor.identification.samples import AlignedChunk
from monitor.identification.settings import WindowSettings
from monitor.identification.windower import BeltWindower
from monitor.physics.description import BeltDescription

__all__ = ["ChunkSource", "WindowStage", "PassThrough", "MapStage", "BeltBatch", "StreamIdentifier",
           "IdentifiedFrames", "identify_frames"]


@runtime_checkable
class ChunkSource(Protocol):
    """Aligned chunks of one or several belts, and what is known of each belt."""

    def __iter__(self) -> Iterator[AlignedChunk]:
        """Chunks in time order per belt (belts may interleave)."""

    def description(self, belt_id: str) -> tuple[BeltDescription, str]:
        """The belt's description and where it came from (``recording``, ``config``, ``default``...)."""


@runtime_checkable
class WindowStage(Protocol):
    """A stage run on every batch of windows before it is handed out (e.g. detection).

    The identifier calls :meth:`describe` once per belt before its first batch, :meth:`update`
    with the batches of one belt in time order (belts interleave), :meth:`take_rejects` after
    each :meth:`update`, :meth:`flush` once the input has ended (for windows a stage holds back,
    e.g. until a time bin is complete), :meth:`take_rejects` once more, and then :meth:`finish`.
    """

    def describe(self, belt_id: str, description: BeltDescription) -> None:
        """The description the belt's windows were identified with (geometry and cords)."""

    def update(self, windows: pa.Table, rejects: pa.Table) -> pa.Table:
        """The windows to hand out (columns may be added, windows dropped)."""

    def take_rejects(self) -> pa.Table:
        """Windows the stage dropped since the last call, as rows of ``rejects.parquet``."""

    def flush(self) -> pa.Table:
        """The windows the stage still holds, handed out at the end of the input."""

    def finish(self) -> object:
        """The stage's result for the whole stream."""


class PassThrough:
    """The stage that changes nothing (identification only)."""

    def describe(self, belt_id: str, description: BeltDescription) -> None:
        """Nothing to remember."""

    def update(self, windows: pa.Table, rejects: pa.Table) -> pa.Table:
        """The windows as they are."""
        return windows

    def take_rejects(self) -> pa.Table:
        """Nothing is dropped."""
        return empty_table(rejects_schema())

    def flush(self) -> pa.Table:
        """Nothing is held."""
        return empty_table(windows_schema())

    def finish(self) -> None:
        """No result."""
        return None


class MapStage(PassThrough):
    """A stage from a function ``func(windows, rejects) -> windows`` of pandas frames (it drops no window).

    Parameters
    ----------
    func : callable
    """

    def __init__(self, func):
        self.func = func

    def update(self, windows: pa.Table, rejects: pa.Table) -> pa.Table:
        """``func(windows, rejects)`` on the pandas frames of the tables."""
        return as_table(self.func(to_pandas(windows), to_pandas(rejects)))


@dataclass(frozen=True)
class BeltBatch:
    """Windows and rejects of one belt from one chunk (after the stage).

    Attributes
    ----------
    belt_id : str
    windows, rejects : pyarrow.Table
        Columns of ``windows.parquet`` and ``rejects.parquet``; the rejects include the windows
        the stage dropped.
    """

    belt_id: str
    windows: pa.Table
    rejects: pa.Table

    @property
    def empty(self) -> bool:
        return self.windows.num_rows == 0 and self.rejects.num_rows == 0


class StreamIdentifier:
    """Iterate for the :class:`BeltBatch` values of a :class:`ChunkSource` (module docstring).

    The windows of a belt are given to the stage in batches of about ``batch_windows`` windows
    (a stage's work per call is then spread over many chunks and segments of a bursty logger);
    a stage's results must not depend on where batches are cut (detection's do not).

    Parameters
    ----------
    source : ChunkSource
    settings : WindowSettings, optional
    stage : WindowStage, optional
        Default :class:`PassThrough`.
    batch_windows : int
        Windows gathered per belt before the stage is called (1: every chunk on its own).

    Attributes
    ----------
    descriptions : dict
        ``{belt_id: BeltDescription}`` of the belts met so far.
    peak_buffered_samples : dict
        ``{belt_id: n}``: the most samples a belt's windower held at once.
    """

    def __init__(self, source: ChunkSource, settings: WindowSettings | None = None, stage: WindowStage | None = None,
                 batch_windows: int = 20_000):
        self.source = source
        self.settings = settings or WindowSettings()
        self.stage = stage if stage is not None else PassThrough()
        self.batch_windows = max(int(batch_windows), 1)
        self.descriptions: dict[str, BeltDescription] = {}
        self._windowers: dict[str, BeltWindower] = {}
        self._pending: dict[str, list] = {}
        self._pending_windows: dict[str, int] = {}

    @property
    def peak_buffered_samples(self) -> dict[str, int]:
        return {belt_id: w.peak_buffered_samples for belt_id, w in self._windowers.items()}

    def __iter__(self) -> Iterator[BeltBatch]:
        for chunk in self.source:
            windower = self._windowers.get(chunk.belt_id)
            if windower is None:
                description, _ = self.source.description(chunk.belt_id)
                self.descriptions[chunk.belt_id] = description
                windower = self._windowers[chunk.belt_id] = BeltWindower(description, self.settings)
                self.stage.describe(chunk.belt_id, description)
            batch = self._gathered(chunk.belt_id, windower.process(chunk), final=False)
            if batch is not None:
                yield batch
        for belt_id, windower in self._windowers.items():
            batch = self._gathered(belt_id, windower.finish(), final=True)
            if batch is not None:
                yield batch
        held = as_table(self.stage.flush())
        dropped = as_table(self.stage.take_rejects(), rejects_schema())
        belts = {str(b) for t in (held, dropped) if t.num_rows for b in pc.unique(t.column("belt_id")).to_pylist()}
        for belt_id in sorted(belts):
            yield BeltBatch(belt_id, _rows_of(held, belt_id), _rows_of(dropped, belt_id, rejects_schema()))

    def _gathered(self, belt_id: str, batch, final: bool) -> BeltBatch | None:
        """The belt's batches gathered so far, through the stage, once enough (or the last) have come."""
        pending = self._pending.setdefault(belt_id, [])
        if not batch.empty:
            pending.append(batch)
            self._pending_windows[belt_id] = self._pending_windows.get(belt_id, 0) + batch.n_windows
        if not pending or not (final or self._pending_windows[belt_id] >= self.batch_windows):
            return None
        del self._pending[belt_id], self._pending_windows[belt_id]
        merged = WindowBatch.merge(pending)
        windows, rejects = merged.windows, merged.rejects
        windows = self.stage.update(windows, rejects)
        dropped = self.stage.take_rejects()
        if len(dropped):
            rejects = concat_tables([rejects, as_table(dropped, rejects_schema())], rejects_schema())
        return BeltBatch(belt_id, windows, rejects)


def _rows_of(table: pa.Table, belt_id: str, schema: pa.Schema | None = None) -> pa.Table:
    """The rows of one belt (an empty table of ``schema`` when there are none)."""
    if table.num_rows == 0:
        return empty_table(schema) if schema is not None else table
    return table.filter(pc.equal(pc.cast(table.column("belt_id"), pa.large_string()), belt_id))


@dataclass(frozen=True)
class IdentifiedFrames:
    """Everything a stream gave, as frames.

    Attributes
    ----------
    windows, rejects : DataFrame
        Every belt's, in time order per belt.
    descriptions : dict
        ``{belt_id: BeltDescription}`` the windows were identified with.
    stage_result : object
        What the stage's ``finish`` returned.
    """

    windows: pd.DataFrame
    rejects: pd.DataFrame
    descriptions: dict
    stage_result: object = None


def identify_frames(source: ChunkSource, settings: WindowSettings | None = None,
                    stage: WindowStage | None = None, batch_windows: int = 20_000) -> IdentifiedFrames:
    """Identify a whole stream into two frames (see :class:`StreamIdentifier`).

    Parameters
    ----------
    source : ChunkSource
        E.g. ``monitor.read_recordings("log.mcap")``.
    settings : WindowSettings, optional
    stage : WindowStage, optional
    batch_windows : int
        Windows per call of the stage (see :class:`StreamIdentifier`).

    Returns
    -------
    IdentifiedFrames
    """
    identifier = StreamIdentifier(source, settings, stage, batch_windows)
    windows, rejects = [], []
    for batch in identifier:
        windows.append(batch.windows)
        rejects.append(batch.rejects)
    windows = [w for w in windows if w.num_rows]
    schema = windows[0].schema if windows else windows_schema()
    return IdentifiedFrames(to_pandas(concat_tables(windows, schema)), to_pandas(concat_tables(rejects, rejects_schema())),
                            dict(identifier.descriptions), identifier.stage.finish())
