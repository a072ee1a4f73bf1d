"""From decoded messages of one belt to aligned, uniformly sampled chunks, segment by segment.

Per channel (:class:`ChannelStream`):

* block messages give their samples the times ``t0 + i/fs``; scalar messages one sample each;
* samples at or before the last accepted one are dropped and classified: *repeated* (same
  instant and value as a sample already accepted), *conflicting* (same instant, another
  value), *overlapping* (inside an already covered span);
* the accepted samples form *runs*: a gap of more than two sample intervals, or a change of
  sample rate, starts a new run (CONTRACT.md). A scalar stream's interval is the median of
  its first intervals.

Per belt (:class:`BeltAssembler`), tension and displacement are put on one uniform grid:
a *segment* starts where both channels have a run and ends where either run ends, so no
segment spans a gap of either channel. The grid has the coarser of the two intervals and
starts at the later of the two first samples. Where a channel's samples lie on the grid
(block messages sharing their instants, the usual case) they are copied; otherwise (scalar
streams with their own timestamps, jittered block times) the grid value is the 4-point
Lagrange cubic through the neighbouring samples, whose error for a sinusoid sampled at ``h``
is of order ``(w h)^4`` (linear interpolation would bias the amplitude by up to
``(w h)^2 / 8`` and differently in the two channels). The *timing jitter* of each grid
sample, ``|dt - h| / h`` of the interval it was interpolated in, travels with the chunk for
the quality gates.

Aligned samples leave in :class:`AlignedChunk` of at most ``chunk_samples`` samples. A chunk is
held back until every temperature sample up to ``temperature_lookahead_s`` after its end has
been read, so that the temperature joined to a window does not depend on where chunks were
cut. Memory is bounded by the chunk size and the overlap of MCAP chunks in time, not by the
length of the recording: :attr:`BeltAssembler.peak_buffered_samples` measures it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = [
    "TemperatureSamples",
    "AlignedChunk",
    "ChannelStream",
    "BeltAssembler",
    "cubic_at",
    "sample_times_ns",
    "join_temperature",
    "TEMPERATURE_FLAGS",
]

_NS = 1_000_000_000
#: Intervals of a scalar stream used to estimate its sample interval.
_INTERVALS_FOR_RATE = 64
#: Samples within this fraction of an interval of a grid instant count as on the grid.
_ON_GRID = 1e-4
#: Accepted samples remembered per channel to classify later repeats (about 3 minutes at 20 Hz).
_RECENT = 4096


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


def cubic_at(t: np.ndarray, v: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Values at ``g`` of the piecewise 4-point Lagrange cubic through ``(t, v)``.

    ``t`` strictly increasing, ``t[0] <= g <= t[-1]``; near either end, where four
    neighbours are not available, the interpolation is linear.

    Parameters
    ----------
    t, v : ndarray (n,)
    g : ndarray (m,)

    Returns
    -------
    ndarray (m,)
    """
    n = t.size
    if n == 1:
        return np.full(g.shape, v[0])
    j = np.clip(np.searchsorted(t, g, side="right") - 1, 0, n - 2)
    t0, t1 = t[j], t[j + 1]
    x = g
    out = v[j] + (v[j + 1] - v[j]) * ((x - t0) / (t1 - t0))
    inner = (j >= 1) & (j + 2 <= n - 1)
    if np.any(inner):
        ji = j[inner]
        xi = x[inner]
        ta, tb, tc, td = t[ji - 1], t[ji], t[ji + 1], t[ji + 2]
        va, vb, vc, vd = v[ji - 1], v[ji], v[ji + 1], v[ji + 2]
        la = (xi - tb) * (xi - tc) * (xi - td) / ((ta - tb) * (ta - tc) * (ta - td))
        lb = (xi - ta) * (xi - tc) * (xi - td) / ((tb - ta) * (tb - tc) * (tb - td))
        lc = (xi - ta) * (xi - tb) * (xi - td) / ((tc - ta) * (tc - tb) * (tc - td))
        ld = (xi - ta) * (xi - tb) * (xi - tc) / ((td - ta) * (td - tb) * (td - tc))
        out[inner] = la * va + lb * vb + lc * vc + ld * vd
    return out


@dataclass
class _Run:
    """Contiguous accepted samples of one channel at one nominal interval."""

    t: np.ndarray  # int64 ns
    v: np.ndarray  # float64
    interval_ns: float | None  # None until estimated (scalar streams)
    sample_rate_Hz: float  # 0.0 for scalar streams
    closed: bool = False


class ChannelStream:
    """Accepted samples of one channel of one belt, as runs (see the module docstring)."""

    def __init__(self) -> None:
        self.runs: list[_Run] = []
        self.accepted = 0
        self.repeated = 0
        self.conflicting = 0
        self.overlapping = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        # the latest accepted samples, to tell a repeat from an overlap (kept apart from the runs,
        # which the alignment trims)
        self._recent_t = np.zeros(0, np.int64)
        self._recent_v = np.zeros(0)

    @property
    def buffered(self) -> int:
        return sum(r.t.size for r in self.runs)

    def push(self, messages: list) -> None:
        """Add decoded messages ``(t0_ns, sample_rate_Hz, values)`` sorted by ``t0_ns``."""
        start = 0
        while start < len(messages):
            fs = messages[start][1]
            stop = start + 1
            while stop < len(messages) and messages[stop][1] == fs:
                stop += 1
            self._push_uniform(messages[start:stop], fs)
            start = stop

    def _push_uniform(self, messages: list, fs: float) -> None:
        if fs > 0:
            counts = np.fromiter((m[2].size for m in messages), dtype=np.int64, count=len(messages))
            t0 = np.fromiter((m[0] for m in messages), dtype=np.int64, count=len(messages))
            values = np.concatenate([m[2] for m in messages], dtype=np.float64)
            first = np.cumsum(counts) - counts
            within = np.arange(values.size) - np.repeat(first, counts)
            t = sample_times_ns(np.repeat(t0, counts), _NS / fs, within)
            interval = _NS / fs
        else:
            t = np.fromiter((m[0] for m in messages), dtype=np.int64, count=len(messages))
            values = np.fromiter((m[2] for m in messages), dtype=np.float64, count=len(messages))
            interval = None
        tol = 0.5 * interval if interval else 0.0
        t, values = self._drop_old(t, values, tol)
        if t.size == 0:
            return
        self.accepted += t.size
        self.first_ns = int(t[0]) if self.first_ns is None else self.first_ns
        self.last_ns = int(t[-1])
        self._recent_t = np.concatenate([self._recent_t, t[-_RECENT:]])[-_RECENT:]
        self._recent_v = np.concatenate([self._recent_v, values[-_RECENT:]])[-_RECENT:]
        self._extend_runs(t, values, interval, fs)

    def _drop_old(self, t: np.ndarray, v: np.ndarray, tol: float):
        tol = int(tol)
        before = np.iinfo(np.int64).min // 2 if self.last_ns is None else self.last_ns
        if t[0] > before + tol and (t.size == 1 or np.all(np.diff(t) > tol)):
            return t, v
        running = np.maximum.accumulate(np.concatenate([np.array([before], np.int64), t[:-1]]))
        keep = t > running + tol
        if np.all(keep):
            return t, v
        self._classify_dropped(t, v, keep)
        return t[keep], v[keep]

    def _classify_dropped(self, t, v, keep) -> None:
        """Count dropped samples as repeats, conflicts (same instant) or overlaps."""
        kept_t = np.concatenate([self._recent_t, t[keep]])
        kept_v = np.concatenate([self._recent_v, v[keep]])
        order = np.argsort(kept_t, kind="stable")
        kept_t, kept_v = kept_t[order], kept_v[order]
        dt, dv = t[~keep], v[~keep]
        if kept_t.size == 0:
            self.overlapping += dt.size
            return
        j = np.clip(np.searchsorted(kept_t, dt), 0, kept_t.size - 1)
        jl = np.clip(j - 1, 0, kept_t.size - 1)
        near = np.where(np.abs(kept_t[jl] - dt) < np.abs(kept_t[j] - dt), jl, j)
        same_time = np.abs(kept_t[near] - dt) <= 1000  # within 1 us
        same_value = (kept_v[near] == dv) | (np.isnan(kept_v[near]) & np.isnan(dv))
        self.repeated += int(np.sum(same_time & same_value))
        self.conflicting += int(np.sum(same_time & ~same_value))
        self.overlapping += int(np.sum(~same_time))

    def _extend_runs(self, t, v, interval, fs) -> None:
        last = self.runs[-1] if self.runs else None
        if last is not None and not last.closed and last.sample_rate_Hz == fs:
            t = np.concatenate([last.t, t])
            v = np.concatenate([last.v, v])
            interval = last.interval_ns if interval is None else interval
            self.runs.pop()
        elif last is not None:
            last.closed = True
        if interval is None:
            interval = _estimate_interval(t)
        if interval is None:  # too few scalar samples to know the rate yet
            self.runs.append(_Run(t, v, None, fs))
            return
        cuts = np.flatnonzero(np.diff(t) > 2.0 * interval) + 1
        pieces = np.split(np.arange(t.size), cuts) if cuts.size else [slice(None)]
        for i, piece in enumerate(pieces):
            tp, vp = t[piece], v[piece]
            if fs == 0 and i > 0:
                interval = _estimate_interval(tp) or interval
            self.runs.append(_Run(tp, vp, interval, fs, closed=i < len(pieces) - 1))

    def close_before(self, watermark: int | None) -> None:
        """Close the open run when no sample can still continue it."""
        if not self.runs:
            return
        run = self.runs[-1]
        if run.closed:
            return
        if watermark is None:
            run.closed = True
        elif run.interval_ns is not None and watermark > run.t[-1] + 2.0 * run.interval_ns:
            run.closed = True


def _estimate_interval(t: np.ndarray) -> float | None:
    if t.size < 9:
        return None
    steps = np.diff(t[: _INTERVALS_FOR_RATE + 1])
    interval = float(np.median(steps))
    return interval if interval > 0 else None


@dataclass
class _Segment:
    number: int
    start_ns: int
    interval_ns: float
    sample_rate_Hz: float
    next_index: int = 0

    def time(self, k) -> np.ndarray:
        return sample_times_ns(self.start_ns, self.interval_ns, k)


class BeltAssembler:
    """Aligns the tension and displacement of one belt into :class:`AlignedChunk` values.

    Parameters
    ----------
    belt_id : str
    chunk_samples : int
        Largest chunk emitted.
    temperature_lookahead_s : float
        Temperature kept (and awaited) around each chunk.

    Use :meth:`push` for decoded messages of a channel and :meth:`advance` with the reader's
    watermark after each MCAP chunk (``None`` at the end of the input: every segment closed);
    it returns the chunks ready to leave, in time order.
    """

    def __init__(self, belt_id: str, chunk_samples: int = 1 << 18, temperature_lookahead_s: float = 120.0,
                 temperature_resolution_s: float = 60.0):
        if chunk_samples < 16:
            raise ValueError("chunk_samples must be at least 16")
        self.belt_id = belt_id
        self.chunk_samples = int(chunk_samples)
        self.lookahead_ns = int(round(temperature_lookahead_s * _NS))
        self.resolution_ns = max(int(round(temperature_resolution_s * _NS)), 1)
        self._series: list[tuple[np.ndarray, np.ndarray]] = []
        self._series_last_bucket: int | None = None
        self.channels = {"tension": ChannelStream(), "displacement": ChannelStream()}
        self.temperature_t = np.zeros(0, np.int64)
        self.temperature_v = np.zeros(0)
        self.temperature_count = 0
        self.temperature_invalid = 0
        self.segments = 0
        self.aligned_samples = 0
        self.peak_buffered_samples = 0
        self._segment: _Segment | None = None
        self._out: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self._out_first = 0
        self._held: list[AlignedChunk] = []
        self._last_temperature_t: int | None = None

    # -- input -------------------------------------------------------------------------
    def push(self, channel: str, messages: list) -> None:
        """Decoded messages ``(t0_ns, sample_rate_Hz, values)`` of ``channel``, sorted by time."""
        if channel == "temperature":
            self._push_temperature(messages)
        else:
            self.channels[channel].push(messages)
            self.peak_buffered_samples = max(self.peak_buffered_samples, self.buffered_samples)

    def _push_temperature(self, messages: list) -> None:
        ts, vs = [], []
        for message in messages:
            t0, fs, values = message[0], message[1], message[2]
            values = np.atleast_1d(np.asarray(values, dtype=np.float64))
            ts.append(sample_times_ns(t0, _NS / fs, np.arange(values.size)) if fs > 0 else np.array([t0], np.int64))
            vs.append(values)
        if not ts:
            return
        t = np.concatenate(ts)
        v = np.concatenate(vs)
        finite = np.isfinite(v)
        self.temperature_invalid += int(np.sum(~finite))
        t, v = t[finite], v[finite]
        if self._last_temperature_t is not None:
            newer = t > self._last_temperature_t
            t, v = t[newer], v[newer]
        if t.size == 0:
            return
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, v = t[keep], v[keep]
        self.temperature_count += t.size
        self._last_temperature_t = int(t[-1])
        self.temperature_t = np.concatenate([self.temperature_t, t])
        self.temperature_v = np.concatenate([self.temperature_v, v])
        buckets = t // self.resolution_ns
        first = np.concatenate([[True], np.diff(buckets) > 0])
        if self._series_last_bucket is not None:
            first &= buckets > self._series_last_bucket
        if np.any(first):
            self._series.append((t[first], v[first]))
            self._series_last_bucket = int(buckets[first][-1])

    @property
    def temperature_series(self) -> TemperatureSamples:
        """Every temperature read, at most one point per resolution interval."""
        if not self._series:
            return TemperatureSamples.empty()
        return TemperatureSamples(np.concatenate([p[0] for p in self._series]), np.concatenate([p[1] for p in self._series]))

    def advance(self, watermark: int | None) -> list[AlignedChunk]:
        """Every message with ``log_time < watermark`` has been pushed (``None``: the end)."""
        for stream in self.channels.values():
            stream.close_before(watermark)
        self._align(watermark)
        self.peak_buffered_samples = max(self.peak_buffered_samples, self.buffered_samples)
        return self._release(watermark)

    @property
    def buffered_samples(self) -> int:
        """Samples held right now (channel runs, aligned output not yet released)."""
        held = sum(c.n_samples for c in self._held)
        pending = sum(part[0].size for part in self._out)
        return self.channels["tension"].buffered + self.channels["displacement"].buffered + held + pending

    # -- alignment ---------------------------------------------------------------------
    def _align(self, watermark: int | None) -> None:
        tension, displacement = self.channels["tension"], self.channels["displacement"]
        while True:
            rt, rd = _head(tension), _head(displacement)
            if rt is None or rd is None:
                self._discard_unpairable(watermark)
                return
            if rt.interval_ns is None or rd.interval_ns is None:
                return
            if self._segment is None and not self._open_segment(rt, rd):
                return
            if self._segment is None:
                continue
            if not self._emit(rt, rd):
                return

    def _open_segment(self, rt: _Run, rd: _Run) -> bool:
        """Start a segment where both runs cover; False to wait for data."""
        start = max(int(rt.t[0]), int(rd.t[0]))
        for stream, run in ((self.channels["tension"], rt), (self.channels["displacement"], rd)):
            if run.t[-1] < start:
                if run.closed:
                    stream.runs.pop(0)
                    return True  # retry with the next run
                return False
        if rt.sample_rate_Hz == rd.sample_rate_Hz > 0:
            fs = rt.sample_rate_Hz  # blocks at one declared rate: keep it (1e9 / (1e9 / fs) may not give it back)
            interval = _NS / fs
        else:
            interval = max(rt.interval_ns, rd.interval_ns)
            fs = _NS / interval
        self._segment = _Segment(self.segments, start, interval, fs)
        self.segments += 1
        self._out, self._out_first = [], 0
        return True

    def _usable_end(self, run: _Run) -> int | None:
        """Last time up to which the run's samples are complete (two more for the cubic)."""
        if run.closed:
            return int(run.t[-1])
        if run.t.size >= 3:
            return int(run.t[-3])
        return None

    def _emit(self, rt: _Run, rd: _Run) -> bool:
        """Emit grid samples covered by both runs; False when waiting for data."""
        seg = self._segment
        ends = (self._usable_end(rt), self._usable_end(rd))
        limit = None if None in ends else min(ends)
        if limit is not None and limit >= seg.start_ns:
            # exact integer offset first: ns since the epoch do not fit a float's 53 bits. Sample
            # times are rounded to whole ns, so a channel's last sample may lie up to 0.5 ns
            # before its grid instant: count it in with the on-grid tolerance
            last = int(math.floor((limit - seg.start_ns) / seg.interval_ns + _ON_GRID))
            while seg.next_index <= last:
                stop = min(last + 1, seg.next_index + self.chunk_samples)
                self._emit_range(rt, rd, seg.next_index, stop)
                seg.next_index = stop
        next_t = int(seg.time(seg.next_index))
        ended = [run for run in (rt, rd) if run.closed and next_t > run.t[-1]]
        if ended:
            self._close_segment()
            for stream in self.channels.values():
                if stream.runs and stream.runs[0].closed and stream.runs[0].t[-1] < next_t:
                    stream.runs.pop(0)
                elif stream.runs:
                    _trim(stream.runs[0], next_t, keep=0)
            return True
        for run in (rt, rd):
            _trim(run, next_t, keep=2)
        return False

    def _emit_range(self, rt: _Run, rd: _Run, k0: int, k1: int) -> None:
        seg = self._segment
        grid = seg.time(np.arange(k0, k1))
        tension, jt = _on_grid(rt, grid, seg)
        displacement, jd = _on_grid(rd, grid, seg)
        if jt is None and jd is None:
            jitter = None
        else:
            jitter = np.maximum(jt if jt is not None else 0.0, jd if jd is not None else 0.0).astype(np.float32)
        if not self._out:
            self._out_first = k0
        self._out.append((tension, displacement, jitter))
        self.aligned_samples += grid.size
        self._cut_chunks(final=False)

    def _cut_chunks(self, final: bool) -> None:
        total = sum(part[0].size for part in self._out)
        while total >= self.chunk_samples or (final and self._out):
            size = min(total, self.chunk_samples)
            tension, displacement, jitter = _take(self._out, size)
            last = final and size == total
            self._held.append(
                AlignedChunk(self.belt_id, self._segment.number, self._segment.start_ns, self._out_first,
                             self._segment.sample_rate_Hz, tension, displacement, jitter,
                             TemperatureSamples.empty(), last)
            )
            self._out_first += size
            total -= size
        if final and not self._held_final():
            if self._held and self._held[-1].segment == self._segment.number:
                self._held[-1] = replace(self._held[-1], final=True)
            else:
                self._held.append(
                    AlignedChunk(self.belt_id, self._segment.number, self._segment.start_ns, self._out_first,
                                 self._segment.sample_rate_Hz, np.zeros(0), np.zeros(0), None,
                                 TemperatureSamples.empty(), True)
                )

    def _held_final(self) -> bool:
        return bool(self._held) and self._held[-1].final and self._held[-1].segment == self._segment.number

    def _close_segment(self) -> None:
        self._cut_chunks(final=True)
        self._segment = None
        self._out = []

    def _discard_unpairable(self, watermark: int | None) -> None:
        """Drop samples of a channel that no future sample of the other can pair with.

        The other channel has nothing buffered, and every sample it has still to deliver
        comes at or after ``watermark``.
        """
        tension, displacement = self.channels["tension"], self.channels["displacement"]
        for stream, other in ((tension, displacement), (displacement, tension)):
            if _head(stream) is None or _head(other) is not None:
                continue
            if watermark is None:
                stream.runs.clear()
                continue
            while stream.runs and stream.runs[0].closed and (stream.runs[0].t.size == 0 or stream.runs[0].t[-1] < watermark):
                stream.runs.pop(0)
            for run in stream.runs:
                if run.interval_ns:
                    _trim(run, int(watermark - 3 * run.interval_ns), keep=0)

    # -- release with temperature --------------------------------------------------------
    def _release(self, watermark: int | None) -> list[AlignedChunk]:
        ready = []
        while self._held:
            chunk = self._held[0]
            if watermark is not None and watermark <= chunk.end_ns + self.lookahead_ns:
                break
            self._held.pop(0)
            ready.append(replace(chunk, temperature=self._temperature_around(chunk)))
        self._trim_temperature()
        return ready

    def _temperature_around(self, chunk: AlignedChunk) -> TemperatureSamples:
        lo = chunk.start_ns - self.lookahead_ns
        hi = chunk.end_ns + self.lookahead_ns
        i0 = max(int(np.searchsorted(self.temperature_t, lo, side="left")) - 1, 0)
        i1 = int(np.searchsorted(self.temperature_t, hi, side="right"))
        return TemperatureSamples(self.temperature_t[i0:i1].copy(), self.temperature_v[i0:i1].copy())

    def _trim_temperature(self) -> None:
        if self.temperature_t.size < 2:
            return
        if self._held:
            needed = self._held[0].start_ns
        elif self._segment is not None:
            needed = int(self._segment.time(self._out_first if self._out else self._segment.next_index))
        else:
            starts = [head.t[0] for head in map(_head, self.channels.values()) if head is not None]
            needed = int(min(starts)) if starts else int(self.temperature_t[-1])
        cut = int(np.searchsorted(self.temperature_t, needed - self.lookahead_ns, side="left")) - 1
        if cut > 0:
            self.temperature_t = self.temperature_t[cut:]
            self.temperature_v = self.temperature_v[cut:]


def _on_grid(run: _Run, grid: np.ndarray, seg: _Segment):
    """Values of ``run`` at ``grid`` and the timing jitter (None when exactly on the grid)."""
    tol = int(_ON_GRID * seg.interval_ns)
    i = int(np.searchsorted(run.t, grid[0] - tol))
    n = grid.size
    if i + n <= run.t.size:
        seen = run.t[i : i + n]
        if np.all(np.abs(seen - grid) <= tol):
            return run.v[i : i + n].copy(), None
    # general case: interpolate on the samples around the grid span
    lo = max(int(np.searchsorted(run.t, grid[0], side="right")) - 2, 0)
    hi = min(int(np.searchsorted(run.t, grid[-1], side="left")) + 2, run.t.size)
    origin = int(grid[0])
    t = (run.t[lo:hi] - origin).astype(np.float64)
    g = (grid - origin).astype(np.float64)
    values = cubic_at(t, run.v[lo:hi], g)
    j = np.clip(np.searchsorted(t, g, side="right") - 1, 0, max(t.size - 2, 0))
    if t.size >= 2:
        deviation = np.abs((t[j + 1] - t[j]) - run.interval_ns)
        jitter = np.where(deviation <= tol, 0.0, deviation / run.interval_ns)
    else:
        jitter = np.zeros(g.size)
    return values, jitter


def _head(stream: ChannelStream) -> _Run | None:
    """The first run holding samples, after dropping closed runs that cannot be used."""
    runs = stream.runs
    while runs and runs[0].closed and (runs[0].t.size == 0 or runs[0].interval_ns is None):
        runs.pop(0)  # emptied, or a few scalar samples too short to know their rate
    if runs and runs[0].t.size:
        return runs[0]
    return None


def _trim(run: _Run, before_ns: int, keep: int) -> None:
    """Drop samples of ``run`` before ``before_ns`` but the last ``keep`` of them."""
    cut = int(np.searchsorted(run.t, before_ns, side="left")) - keep
    if cut > 0:
        run.t = run.t[cut:]
        run.v = run.v[cut:]


def _take(parts: list, size: int):
    """Remove the first ``size`` aligned samples from ``parts`` and return them joined."""
    taken = [[], [], []]
    need = size
    any_jitter = False
    while need:
        tension, displacement, jitter = parts[0]
        n = tension.size
        if n <= need:
            parts.pop(0)
            piece = (tension, displacement, jitter)
            need -= n
        else:
            piece = (tension[:need], displacement[:need], None if jitter is None else jitter[:need])
            parts[0] = (tension[need:], displacement[need:], None if jitter is None else jitter[need:])
            need = 0
        any_jitter |= piece[2] is not None
        for slot, array in zip(taken, piece):
            slot.append(array)
    tension = np.concatenate(taken[0])
    displacement = np.concatenate(taken[1])
    if any_jitter:
        jitter = np.concatenate([np.zeros(t.size, np.float32) if j is None else j for t, j in zip(taken[0], taken[2])])
    else:
        jitter = None
    return tension, displacement, jitter
