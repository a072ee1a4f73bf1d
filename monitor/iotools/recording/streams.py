"""The samples of one channel of one belt, accepted in time order and cut into runs.

Per channel (:class:`ChannelStream`):

* block messages give their samples the times ``t0 + i/fs``; scalar messages one sample each;
* samples at or before the last accepted one are dropped and classified: *repeated* (same
  instant and value as a sample already accepted), *conflicting* (same instant, another
  value), *overlapping* (inside an already covered span);
* the accepted samples form *runs* (:class:`Run`): a gap of more than two sample intervals, or
  a change of sample rate, starts a new run (docs/contract.md). A scalar stream's interval is
  the median of its first intervals.

:mod:`monitor.iotools.recording.assemble` aligns the runs of tension and displacement.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.identification.samples import sample_times_ns
from monitor.times import NS_PER_S as _NS

__all__ = ["Run", "ChannelStream", "head_run", "trim_run"]

#: Intervals of a scalar stream used to estimate its sample interval.
_INTERVALS_FOR_RATE = 64


#: Accepted samples remembered per channel to classify later repeats (about 3 minutes at 20 Hz).
_RECENT = 4096


@dataclass
class Run:
    """Contiguous accepted samples of one channel at one nominal interval."""

    t: np.ndarray  # int64 ns
    v: np.ndarray  # float64
    interval_ns: float | None  # None until estimated (scalar streams)
    sample_rate_Hz: float  # 0.0 for scalar streams
    closed: bool = False


class ChannelStream:
    """Accepted samples of one channel of one belt, as runs (see the module docstring)."""

    def __init__(self) -> None:
        self.runs: list[Run] = []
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
            self.runs.append(Run(t, v, None, fs))
            return
        cuts = np.flatnonzero(np.diff(t) > 2.0 * interval) + 1
        pieces = np.split(np.arange(t.size), cuts) if cuts.size else [slice(None)]
        for i, piece in enumerate(pieces):
            tp, vp = t[piece], v[piece]
            if fs == 0 and i > 0:
                interval = _estimate_interval(tp) or interval
            self.runs.append(Run(tp, vp, interval, fs, closed=i < len(pieces) - 1))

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


def head_run(stream: ChannelStream) -> Run | None:
    """The first run holding samples, after dropping closed runs that cannot be used."""
    runs = stream.runs
    while runs and runs[0].closed and (runs[0].t.size == 0 or runs[0].interval_ns is None):
        runs.pop(0)  # emptied, or a few scalar samples too short to know their rate
    if runs and runs[0].t.size:
        return runs[0]
    return None


def trim_run(run: Run, before_ns: int, keep: int) -> None:
    """Drop samples of ``run`` before ``before_ns`` but the last ``keep`` of them."""
    cut = int(np.searchsorted(run.t, before_ns, side="left")) - keep
    if cut > 0:
        run.t = run.t[cut:]
        run.v = run.v[cut:]
