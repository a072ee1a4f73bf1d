"""Identification of a stream of aligned chunks, belt by belt: the pure core of a replay.

:class:`StreamIdentifier` takes any :class:`ChunkSource` (a
:class:`~monitor.iotools.recording.RecordingReader`, or anything that yields
:class:`~monitor.identification.samples.AlignedChunk` values and describes their belts),
gives each belt its own :class:`~monitor.identification.windower.BeltWindower` and yields one
:class:`BeltBatch` of windows and rejects per chunk, in time order per belt. An optional
:class:`WindowStage` (detection, for one) sees every batch before it is handed out::

    source -> AlignedChunk -> BeltWindower -> (windows, rejects) -> stage.update -> BeltBatch

Nothing is written: the replay (:func:`pipelines.replay.replay`) adds the writers, scheduled
jobs and baseline fitting take the frames directly (:func:`identify_frames`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Iterator, Protocol, runtime_checkable

import pandas as pd

from monitor.identification.frames import empty_rejects_frame, empty_windows_frame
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
    each :meth:`update`, and :meth:`finish` once at the end of the stream.
    """

    def describe(self, belt_id: str, description: BeltDescription) -> None:
        """The description the belt's windows were identified with (geometry and cords)."""

    def update(self, windows: pd.DataFrame, rejects: pd.DataFrame) -> pd.DataFrame:
        """The windows to hand out (columns may be added, windows dropped)."""

    def take_rejects(self) -> pd.DataFrame:
        """Windows the stage dropped since the last call, as rows of ``rejects.parquet``."""

    def finish(self) -> object:
        """The stage's result for the whole stream."""


class PassThrough:
    """The stage that changes nothing (identification only)."""

    def describe(self, belt_id: str, description: BeltDescription) -> None:
        """Nothing to remember."""

    def update(self, windows: pd.DataFrame, rejects: pd.DataFrame) -> pd.DataFrame:
        """The windows as they are."""
        return windows

    def take_rejects(self) -> pd.DataFrame:
        """Nothing is dropped."""
        return empty_rejects_frame()

    def finish(self) -> None:
        """No result."""
        return None


class MapStage(PassThrough):
    """A stage from a function ``func(windows, rejects) -> windows`` (it drops no window).

    Parameters
    ----------
    func : callable
    """

    def __init__(self, func):
        self.func = func

    def update(self, windows: pd.DataFrame, rejects: pd.DataFrame) -> pd.DataFrame:
        """``func(windows, rejects)``."""
        return self.func(windows, rejects)


@dataclass(frozen=True)
class BeltBatch:
    """Windows and rejects of one belt from one chunk (after the stage).

    Attributes
    ----------
    belt_id : str
    windows, rejects : DataFrame
        Columns of ``windows.parquet`` and ``rejects.parquet``; the rejects include the windows
        the stage dropped.
    """

    belt_id: str
    windows: pd.DataFrame
    rejects: pd.DataFrame

    @property
    def empty(self) -> bool:
        return self.windows.empty and self.rejects.empty


class StreamIdentifier:
    """Iterate for the :class:`BeltBatch` values of a :class:`ChunkSource` (module docstring).

    Parameters
    ----------
    source : ChunkSource
    settings : WindowSettings, optional
    stage : WindowStage, optional
        Default :class:`PassThrough`.

    Attributes
    ----------
    descriptions : dict
        ``{belt_id: BeltDescription}`` of the belts met so far.
    peak_buffered_samples : dict
        ``{belt_id: n}``: the most samples a belt's windower held at once.
    """

    def __init__(self, source: ChunkSource, settings: WindowSettings | None = None, stage: WindowStage | None = None):
        self.source = source
        self.settings = settings or WindowSettings()
        self.stage = stage if stage is not None else PassThrough()
        self.descriptions: dict[str, BeltDescription] = {}
        self._windowers: dict[str, BeltWindower] = {}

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
            batch = self._staged(chunk.belt_id, windower.process(chunk))
            if not batch.empty:
                yield batch
        for belt_id, windower in self._windowers.items():
            batch = self._staged(belt_id, windower.finish())
            if not batch.empty:
                yield batch

    def _staged(self, belt_id: str, batch) -> BeltBatch:
        windows, rejects = batch.windows, batch.rejects
        if windows.empty and rejects.empty:
            return BeltBatch(belt_id, windows, rejects)
        windows = self.stage.update(windows, rejects)
        dropped = self.stage.take_rejects()
        if len(dropped):
            rejects = pd.concat([rejects, dropped], ignore_index=True) if len(rejects) else dropped
        return BeltBatch(belt_id, windows, rejects)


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
                    stage: WindowStage | None = None) -> IdentifiedFrames:
    """Identify a whole stream into two frames (see :class:`StreamIdentifier`).

    Parameters
    ----------
    source : ChunkSource
        E.g. ``monitor.read_recordings("log.mcap")``.
    settings : WindowSettings, optional
    stage : WindowStage, optional

    Returns
    -------
    IdentifiedFrames
    """
    identifier = StreamIdentifier(source, settings, stage)
    windows, rejects = [], []
    for batch in identifier:
        if len(batch.windows):
            windows.append(batch.windows)
        if len(batch.rejects):
            rejects.append(batch.rejects)
    return IdentifiedFrames(_concat(windows, empty_windows_frame), _concat(rejects, empty_rejects_frame),
                            dict(identifier.descriptions), identifier.stage.finish())


def _concat(frames: Iterable[pd.DataFrame], empty) -> pd.DataFrame:
    frames = list(frames)
    return pd.concat(frames, ignore_index=True) if frames else empty()
