"""The samples identification consumes: aligned chunks of tension and displacement, temperature.

Readers of recordings (:mod:`monitor.iotools.recording`) produce :class:`AlignedChunk` values:
consecutive samples of one belt and gap-free segment on one uniform grid, with the temperature
samples around them. :func:`join_temperature` is the one rule that gives a window its
temperature; :func:`sample_times_ns` the one formula for the time of a sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.times import NS_PER_S as _NS

__all__ = ["sample_times_ns", "TemperatureSamples", "AlignedChunk", "TEMPERATURE_FLAGS", "join_temperature"]

def sample_times_ns(start_ns, interval_ns: float, index) -> np.ndarray:
    """Times of samples ``index`` of a uniform series: ``start_ns + round(index * interval_ns)``.

    The one formula for every sample time (block samples, grid samples, window bounds): the
    offset is computed in floating point and rounded to whole ns before the integer start is
    added (ns since the epoch do not fit a float's 53 bits).

    Parameters
    ----------
    start_ns : int or ndarray of int64
        Time of sample 0 (ns since the Unix epoch); an array broadcasts against ``index``.
    interval_ns : float
    index : int or array of int

    Returns
    -------
    ndarray of int64
    """
    offset = np.round(np.asarray(index, dtype=np.float64) * interval_ns).astype(np.int64)
    return start_ns + offset


@dataclass(frozen=True)
class TemperatureSamples:
    """Temperature samples of a belt, time ordered.

    Attributes
    ----------
    t_ns : ndarray of int64
    values : ndarray of float64
        degC.
    """

    t_ns: np.ndarray
    values: np.ndarray

    @classmethod
    def empty(cls) -> "TemperatureSamples":
        return cls(np.zeros(0, np.int64), np.zeros(0))

    @classmethod
    def merged(cls, pieces) -> "TemperatureSamples":
        """One time-ordered series from overlapping pieces; at a time found in several, the
        first piece's value is kept."""
        pieces = [p for p in pieces if len(p)]
        if not pieces:
            return cls.empty()
        t = np.concatenate([p.t_ns for p in pieces])
        v = np.concatenate([p.values for p in pieces])
        t, first = np.unique(t, return_index=True)
        return cls(t, v[first])

    def __len__(self) -> int:
        return int(self.t_ns.size)


@dataclass(frozen=True)
class AlignedChunk:
    """Consecutive samples of one belt and segment on a uniform grid.

    Sample ``k`` of the segment is at ``segment_start_ns + round(k * 1e9 / sample_rate_Hz)``;
    this chunk holds samples ``first_index .. first_index + n_samples - 1``.

    Attributes
    ----------
    belt_id : str
    segment : int
        Segment number within the belt, from 0 in time order.
    segment_start_ns : int
        Time of the segment's first sample (ns since the Unix epoch).
    first_index : int
    sample_rate_Hz : float
    tension_N, displacement_mm : ndarray of float64
        May hold NaN/inf where the recording did.
    timing_jitter : ndarray of float32 or None
        ``|dt - h|/h`` of the recorded interval each sample was interpolated in (max of the
        two channels); ``None`` when every sample was recorded on the grid.
    temperature : TemperatureSamples
        Temperature samples from ``temperature_lookahead`` before the chunk to as long after
        it, plus the last one before that (for staleness).
    final : bool
        Last chunk of its segment.
    """

    belt_id: str
    segment: int
    segment_start_ns: int
    first_index: int
    sample_rate_Hz: float
    tension_N: np.ndarray
    displacement_mm: np.ndarray
    timing_jitter: np.ndarray | None
    temperature: TemperatureSamples
    final: bool

    @property
    def n_samples(self) -> int:
        return int(self.tension_N.size)

    @property
    def interval_ns(self) -> float:
        return _NS / self.sample_rate_Hz

    def time_ns(self, index) -> np.ndarray:
        """Times of segment sample indices (ns since the epoch)."""
        return sample_times_ns(self.segment_start_ns, self.interval_ns, index)

    @property
    def start_ns(self) -> int:
        return int(self.time_ns(self.first_index))

    @property
    def end_ns(self) -> int:
        """Time of the last sample (the start for an empty chunk)."""
        return int(self.time_ns(self.first_index + max(self.n_samples - 1, 0)))

    def times_ns(self) -> np.ndarray:
        """Time of every sample."""
        return self.time_ns(np.arange(self.first_index, self.first_index + self.n_samples))


#: Flags of a joined temperature.
TEMPERATURE_FLAGS = ("ok", "stale", "absent")


def join_temperature(samples: TemperatureSamples, query_ns, max_age_ns: int):
    """Temperature at each query time, with its age and a flag.

    Rule (deterministic, needs samples up to ``max_age_ns`` after the queries): between two
    samples both within ``max_age_ns``, linear interpolation (``ok``); else the nearest sample
    within ``max_age_ns`` (``ok``); else the last sample before (``stale``); else ``NaN``
    (``absent``). ``age`` is the distance to the nearest sample used, in s.

    Parameters
    ----------
    samples : TemperatureSamples
    query_ns : array of int64
    max_age_ns : int

    Returns
    -------
    values : ndarray of float64
    age_s : ndarray of float64 (NaN when absent)
    flags : ndarray of object
    """
    q = np.asarray(query_ns, dtype=np.int64)
    t, v = samples.t_ns, samples.values
    n = t.size
    values = np.full(q.shape, np.nan)
    age = np.full(q.shape, np.nan)
    flags = np.full(q.shape, "absent", dtype=object)
    if n == 0 or q.size == 0:
        return values, age, flags
    i = np.searchsorted(t, q, side="right")
    has_prev, has_next = i > 0, i < n
    prev = np.clip(i - 1, 0, n - 1)
    nxt = np.clip(i, 0, n - 1)
    age_prev = np.where(has_prev, (q - t[prev]).astype(np.float64), np.inf)
    age_next = np.where(has_next, (t[nxt] - q).astype(np.float64), np.inf)
    ok_prev, ok_next = age_prev <= max_age_ns, age_next <= max_age_ns
    both = ok_prev & ok_next
    span = np.where(both, (t[nxt] - t[prev]).astype(np.float64), 1.0)
    weight = np.where(both & (span > 0), age_prev / np.where(span > 0, span, 1.0), 0.0)
    values = np.where(both, v[prev] + weight * (v[nxt] - v[prev]), values)
    only_prev = ok_prev & ~ok_next
    only_next = ok_next & ~ok_prev
    values = np.where(only_prev, v[prev], values)
    values = np.where(only_next, v[nxt], values)
    stale = ~ok_prev & ~ok_next & has_prev
    values = np.where(stale, v[prev], values)
    nearest = np.minimum(np.where(ok_prev | stale, age_prev, np.inf), np.where(ok_next, age_next, np.inf))
    age = np.where(np.isfinite(nearest), nearest / _NS, np.nan)
    flags[ok_prev | ok_next] = "ok"
    flags[stale] = "stale"
    return values, age, flags
