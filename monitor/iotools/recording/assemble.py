"""From decoded messages of one belt to aligned, uniformly sampled chunks, segment by segment.

Each channel's samples are accepted and cut into runs by
:class:`~monitor.iotools.recording.streams.ChannelStream`. Per belt (:class:`BeltAssembler`),
tension and displacement are put on one uniform grid: a *segment* starts where both channels
have a run and ends where either run ends, so no segment spans a gap of either channel. The grid has the coarser of the two intervals and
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

from monitor.identification.samples import AlignedChunk, TemperatureSamples, sample_times_ns
from monitor.iotools.recording.streams import ChannelStream, Run, head_run, trim_run

__all__ = ["BeltAssembler", "cubic_at"]

_NS = 1_000_000_000
#: Samples within this fraction of an interval of a grid instant count as on the grid.
_ON_GRID = 1e-4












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
            rt, rd = head_run(tension), head_run(displacement)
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

    def _open_segment(self, rt: Run, rd: Run) -> bool:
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

    def _usable_end(self, run: Run) -> int | None:
        """Last time up to which the run's samples are complete (two more for the cubic)."""
        if run.closed:
            return int(run.t[-1])
        if run.t.size >= 3:
            return int(run.t[-3])
        return None

    def _emit(self, rt: Run, rd: Run) -> bool:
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
                    trim_run(stream.runs[0], next_t, keep=0)
            return True
        for run in (rt, rd):
            trim_run(run, next_t, keep=2)
        return False

    def _emit_range(self, rt: Run, rd: Run, k0: int, k1: int) -> None:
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
            if head_run(stream) is None or head_run(other) is not None:
                continue
            if watermark is None:
                stream.runs.clear()
                continue
            while stream.runs and stream.runs[0].closed and (stream.runs[0].t.size == 0 or stream.runs[0].t[-1] < watermark):
                stream.runs.pop(0)
            for run in stream.runs:
                if run.interval_ns:
                    trim_run(run, int(watermark - 3 * run.interval_ns), keep=0)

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
            starts = [head.t[0] for head in map(head_run, self.channels.values()) if head is not None]
            needed = int(min(starts)) if starts else int(self.temperature_t[-1])
        cut = int(np.searchsorted(self.temperature_t, needed - self.lookahead_ns, side="left")) - 1
        if cut > 0:
            self.temperature_t = self.temperature_t[cut:]
            self.temperature_v = self.temperature_v[cut:]


def _on_grid(run: Run, grid: np.ndarray, seg: _Segment):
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
