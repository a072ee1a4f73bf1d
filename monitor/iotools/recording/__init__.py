"""Reading belt recordings (MCAP, docs/contract.md): streaming, aligned, with a report of losses.

Public API (other parts of the project rely on these names):

- :func:`read_recordings` - a :class:`RecordingReader`: iterate it for
  :class:`AlignedChunk` values (belt, segment, start time, sample rate, ``tension_N``,
  ``displacement_mm``, timing jitter, nearby temperature samples), then read its
  :attr:`~RecordingReader.report` (:class:`RecordingReport`: belts and their descriptions,
  ignored topics, what was lost and why, the temperature series per belt);
- :func:`load_time_series` - whole segments of a short recording as arrays
  (:class:`TimeSeriesSegment`);
- :class:`TopicMap`, :func:`load_topic_map` - topic names other than ``/belt/<id>/<channel>``;
- :func:`join_temperature` - the rule joining temperature to a time (ok / stale / absent).

How it reads (details in the submodules): :mod:`~monitor.iotools.recording.container` scans the
record framing of every file once and reads chunks in time order, CRC checked, surviving
truncation and damaged chunks (resuming after damage, and cross-checking the file's own summary:
:mod:`~monitor.iotools.recording.index`); :mod:`~monitor.iotools.recording.payload` decodes the
three message shapes and holds their values to the ranges and caps of
:mod:`~monitor.iotools.recording.limits`; :mod:`~monitor.iotools.recording.assemble` orders,
de-duplicates, segments at gaps and puts tension and displacement on one uniform grid. What could
not be used is in the report, never dropped silently (``docs/robustness.md``). Memory is bounded by ``chunk_samples`` and by
how much MCAP chunks overlap in time, not by the length of the recording.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping

import numpy as np

from monitor.errors import InputDataError
from monitor.identification.samples import TEMPERATURE_FLAGS, AlignedChunk, TemperatureSamples, join_temperature
from monitor.iotools.config import load_belt_file
from monitor.iotools.recording.container import Loss
from monitor.iotools.recording.reader import RecordingReader
from monitor.iotools.recording.summary import BeltSummary, FileSummary, RecordingReport
from monitor.iotools.recording.topics import CHANNELS, TopicMap, load_topic_map
from monitor.physics.description import BeltDescription

__all__ = [
    "read_recordings",
    "load_time_series",
    "RecordingReader",
    "RecordingReport",
    "BeltSummary",
    "FileSummary",
    "Loss",
    "AlignedChunk",
    "TemperatureSamples",
    "TimeSeriesSegment",
    "TopicMap",
    "load_topic_map",
    "join_temperature",
    "TEMPERATURE_FLAGS",
    "CHANNELS",
]


def read_recordings(
    paths: str | Path | Iterable[str | Path],
    topic_map: TopicMap | Mapping | None = None,
    belt_file: str | Path | None = None,
    belt_config: tuple[BeltDescription | None, dict] | None = None,
    chunk_samples: int = 1 << 18,
    temperature_lookahead_s: float = 120.0,
    temperature_resolution_s: float = 60.0,
    on_progress: Callable[[int], None] | None = None,
) -> RecordingReader:
    """Open recordings for streaming: one or several files (e.g. a logger's rotated files).

    Files are opened and scanned now (an unusable file raises at once); samples are read when
    the returned reader is iterated, each file opened again while its chunks are due (at most
    :data:`monitor.iotools.recording.reader.MAX_OPEN_FILES`, 16, at once, however many files).
    Several files replay as one time-ordered stream.

    Parameters
    ----------
    paths : path or iterable of paths
    topic_map : TopicMap or mapping, optional
        ``{topic: "belt_id/channel"}`` for topics not named ``/belt/<id>/<channel>``.
    belt_file : path, optional
        TOML belt file (:func:`monitor.physics.description.load_belt_file`): ``[belt]`` for belts the
        recording does not describe, ``[belts.<id>]`` overriding what it says.
    belt_config : (BeltDescription or None, dict), optional
        The same, already loaded (``belt_file`` wins when both are given).
    chunk_samples : int
        Most samples per :class:`AlignedChunk`.
    temperature_lookahead_s : float
        Temperature samples kept on either side of a chunk, and the age above which a joined
        temperature is ``stale``.
    temperature_resolution_s : float
        Resolution of the temperature series kept in the report.
    on_progress : callable, optional
        Called with the number of bytes of each chunk read.

    Returns
    -------
    RecordingReader

    Raises
    ------
    InputDataError
        A file is missing, empty, not MCAP, or (when its summary says so) has no belt channel;
        while iterating, when a file can no longer be opened or nothing usable is found.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if belt_file is not None:
        belt_config = load_belt_file(belt_file)
    return RecordingReader(
        paths, topic_map, belt_config, chunk_samples, temperature_lookahead_s, temperature_resolution_s,
        on_progress,
    )


@dataclass(frozen=True)
class TimeSeriesSegment:
    """One gap-free segment of one belt, as arrays.

    Attributes
    ----------
    belt_id : str
    segment : int
    start_ns : int
        Time of the first sample (ns since the Unix epoch).
    sample_rate_Hz : float
    t_s : ndarray
        Seconds from ``start_ns``.
    displacement_mm, tension_N : ndarray
    temperature_C : ndarray
        Joined by :func:`join_temperature` (``NaN`` where absent; the last known value where
        stale).
    description : BeltDescription
    description_source : str
        Where the description came from (``recording``, ``config``, ``recording+config``,
        ``default``), as :meth:`RecordingReader.description` says.
    """

    belt_id: str
    segment: int
    start_ns: int
    sample_rate_Hz: float
    t_s: np.ndarray
    displacement_mm: np.ndarray
    tension_N: np.ndarray
    temperature_C: np.ndarray
    description: BeltDescription
    description_source: str = "default"

    def __len__(self) -> int:
        return int(self.t_s.size)


def load_time_series(
    path: str | Path | Iterable[str | Path],
    belt_id: str | None = None,
    topic_map: TopicMap | Mapping | None = None,
    max_samples: int = 20_000_000,
    belt_config: tuple[BeltDescription | None, dict] | None = None,
) -> list[TimeSeriesSegment]:
    """Whole segments of one belt of a (short) recording.

    Parameters
    ----------
    path : path or iterable of paths
    belt_id : str, optional
        Needed when the recording holds several belts.
    topic_map : optional
        As for :func:`read_recordings`.
    max_samples : int
        Refuse recordings with more aligned samples (use :func:`read_recordings` to stream).
    belt_config : (BeltDescription or None, dict), optional
        As for :func:`read_recordings`: a default description and per-belt overrides.

    Returns
    -------
    list of TimeSeriesSegment
        In time order.
    """
    reader = read_recordings(path, topic_map=topic_map, belt_config=belt_config)
    parts: dict[int, list[AlignedChunk]] = {}
    temperature: dict[int, list[TemperatureSamples]] = {}
    total = 0
    for chunk in reader:
        if belt_id is not None and chunk.belt_id != belt_id:
            continue
        if belt_id is None:
            belt_id = chunk.belt_id
            belts = sorted(reader.report.belts)
            if len(belts) > 1:
                raise InputDataError(f"the recording holds several belts ({', '.join(belts)}): choose one with belt_id")
        total += chunk.n_samples
        if total > max_samples:
            raise InputDataError(f"more than {max_samples} samples for belt {belt_id}: stream it with read_recordings")
        parts.setdefault(chunk.segment, []).append(chunk)
        temperature.setdefault(chunk.segment, []).append(chunk.temperature)
    belts = reader.report.belts
    if belt_id is None or belt_id not in belts:
        known = ", ".join(sorted(belts)) or "none"
        raise InputDataError(f"no data for belt {belt_id!r} in the recording (belts: {known})")
    description, description_source = reader.description(belt_id)
    lookahead_ns = int(round(reader.temperature_lookahead_s * 1e9))
    out = []
    for number in sorted(parts):
        chunks = [c for c in parts[number] if c.n_samples]
        if not chunks:
            continue
        first = chunks[0]
        times = np.concatenate([c.times_ns() for c in chunks])
        samples = TemperatureSamples.merged(temperature[number])
        temp, _, _ = join_temperature(samples, times, lookahead_ns)
        out.append(
            TimeSeriesSegment(
                belt_id, number, int(times[0]), first.sample_rate_Hz, (times - times[0]) / 1e9,
                np.concatenate([c.displacement_mm for c in chunks]), np.concatenate([c.tension_N for c in chunks]),
                temp, description, description_source,
            )
        )
    return out
