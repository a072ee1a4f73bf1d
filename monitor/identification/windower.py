"""Rolling windows of whole periods and their batched identification, belt by belt.

Input: the :class:`~monitor.identification.samples.AlignedChunk` values of one belt, in time
order (:class:`BeltWindower` keeps what a window needs across chunk boundaries). Output: per
chunk a :class:`~monitor.identification.frames.WindowBatch`, the accepted windows (contract
columns of ``windows.parquet``) and the rejected ones with their reason (``rejects.parquet``).

**Epochs.** A segment is cut into *epochs* of one frequency. An epoch starts with a skipped
start-up transient (``max(transient_s, transient_periods / f)``: the rubber's transient decays
with its relaxation time, 0.1-0.6 s over the laws' domain and 2 s for the paper's section-4
rubber, docs/physics.md §1). Its frequency is the IEEE-1057 four-parameter sine fit
(:func:`monitor.physics.fourier.estimate_frequency`) of the displacement over
``estimation_s``. The epoch is then cut into blocks of ``round(fs/f)`` samples (one period) and
windows of ``periods`` blocks step one block, fitted by
:func:`monitor.physics.fourier.fit_rolling` (each sample projected once).

**Changes of f, M or x0 inside a segment.** Each block's displacement is fitted alone. Its
phase, referred to the epoch's first block at the epoch's frequency, stays constant while the
frequency does; when it has drifted by ``resync_phase_rad`` the epoch ends there and a new one
(with its own transient skip and frequency) begins: the segment is split. Windows that would
have spanned the split are rejected (``frequency_change``). A window whose blocks differ in
amplitude, offset or phase by more than the noise allows (``stability_sigmas`` standard errors,
at least ``max_amplitude_spread`` / ``max_phase_spread_rad``) straddles a change and is
rejected (``operating_point_change``).

**Identification.** The windows that pass the quality gates (:mod:`monitor.identification.gates`)
are identified together, one call of :func:`monitor.physics.inversion.identify` for the windows
an epoch's buffered samples complete (one per pass over the epoch, usually one per chunk); the
inversion's own rejections (:data:`monitor.physics.inversion.REASONS`) are added.

**Temperature** is joined at each window's midpoint by
:func:`monitor.identification.samples.join_temperature` (flag ``ok``, ``stale`` or ``absent``).

Results do not depend on how the input was cut into chunks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from monitor.errors import InputDataError
from monitor.identification.frames import WindowBatch
from monitor.identification.gates import BlockStats, wrap_angle
from monitor.identification.samples import AlignedChunk, TemperatureSamples, join_temperature, sample_times_ns
from monitor.identification.settings import WindowSettings
from monitor.physics.description import BeltDescription
from monitor.physics.fourier import HarmonicBasis, estimate_frequency, fit_blocks, project_blocks
from monitor.physics.inversion import identify

__all__ = ["BeltWindower", "SEGMENT_REASONS"]

_NS = 1_000_000_000

#: Reasons a stretch of a segment yields no window at all.
SEGMENT_REASONS: dict[str, str] = {
    "segment_too_short": "the segment (after the start-up transient) is shorter than one window",
    "frequency_not_found": "no sinusoidal displacement to estimate a frequency from",
    "undersampled": "fewer than min_samples_per_period samples per period",
    "frequency_change": "the window would span a change of frequency (the segment was split there)",
}
















@dataclass
class _Epoch:
    start: int  # absolute sample index of the epoch (before the transient skip)
    origin: int  # first sample of block 0
    frequency_Hz: float
    frequency_se_Hz: float
    block_len: int
    number: int
    phase_ref: float | None = None
    next_window: int = 0
    _basis: HarmonicBasis | None = None

    def basis(self, sample_rate_Hz: float, periods: int) -> HarmonicBasis:
        """The design of the epoch's windows (made once, for every pass over the epoch)."""
        if self._basis is None:
            self._basis = HarmonicBasis(self.block_len * periods, sample_rate_Hz, self.frequency_Hz)
        return self._basis


@dataclass
class _Segment:
    number: int
    start_ns: int
    sample_rate_Hz: float
    buf_first: int = 0
    displacement: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tension: np.ndarray = field(default_factory=lambda: np.zeros(0))
    jitter: np.ndarray | None = None
    final: bool = False
    epoch: _Epoch | None = None
    next_epoch_start: int = 0
    epochs: int = 0
    windows: int = 0

    @property
    def interval_ns(self) -> float:
        return _NS / self.sample_rate_Hz

    @property
    def buf_end(self) -> int:
        return self.buf_first + self.displacement.size

    def time_ns(self, index) -> np.ndarray:
        return sample_times_ns(self.start_ns, self.interval_ns, index)


class BeltWindower:
    """Windows, gates and identifies the chunks of one belt (see the module docstring).

    Parameters
    ----------
    description : BeltDescription
        Geometry and cords used by the inversion.
    settings : WindowSettings, optional
    """

    def __init__(self, description: BeltDescription, settings: WindowSettings | None = None):
        self.description = description
        self.settings = settings or WindowSettings()
        self._segment: _Segment | None = None
        self._temperature = TemperatureSamples.empty()
        self.peak_buffered_samples = 0
        self._windows: list[dict] = []  # columns of the windows of each epoch pass
        self._rejects: list[tuple] = []  # rows of rejects.parquet (without belt_id), in the order of REJECT_COLUMNS

    # -- public ------------------------------------------------------------------------------
    def process(self, chunk: AlignedChunk) -> WindowBatch:
        """Add one chunk (chunks of the belt in time order); return what it completed."""
        if chunk.belt_id != self.description.belt_id:
            raise ValueError(f"chunk of belt {chunk.belt_id} given to the windower of {self.description.belt_id}")
        seg = self._segment
        if seg is not None and seg.number != chunk.segment:
            seg.final = True
            self._work()
            seg = None
        if seg is None:
            seg = _Segment(chunk.segment, chunk.segment_start_ns, chunk.sample_rate_Hz, buf_first=chunk.first_index,
                           next_epoch_start=chunk.first_index)
            self._segment = seg
        self._merge_temperature(chunk.temperature)
        if chunk.n_samples:
            if chunk.first_index != seg.buf_end:
                raise ValueError(f"chunk starts at sample {chunk.first_index}, expected {seg.buf_end}")
            seg.displacement = np.concatenate([seg.displacement, chunk.displacement_mm])
            seg.tension = np.concatenate([seg.tension, chunk.tension_N])
            if chunk.timing_jitter is not None or seg.jitter is not None:
                old = seg.jitter if seg.jitter is not None else np.zeros(seg.buf_end - chunk.n_samples - seg.buf_first, np.float32)
                new = chunk.timing_jitter if chunk.timing_jitter is not None else np.zeros(chunk.n_samples, np.float32)
                seg.jitter = np.concatenate([old, new])
        self.peak_buffered_samples = max(self.peak_buffered_samples, seg.displacement.size)
        seg.final = chunk.final
        self._work()
        if seg.final:
            self._segment = None
        return self._take()

    def finish(self) -> WindowBatch:
        """End of input: close the open segment (normally already closed by a final chunk)."""
        if self._segment is not None:
            self._segment.final = True
            self._work()
            self._segment = None
        return self._take()

    # -- bookkeeping ----------------------------------------------------------------------------
    def _take(self) -> WindowBatch:
        """What the work so far completed (rejects in time order)."""
        windows, rejects = self._windows, self._rejects
        self._windows, self._rejects = [], []
        rejects = tuple(sorted(rejects, key=lambda row: row[1]))  # by t_start, stable
        return WindowBatch(self.description.belt_id, tuple(windows), (rejects,) if rejects else ())

    def _reject(self, seg: _Segment, start: int, stop: int, reason: str, detail: str, frequency=None) -> None:
        """Reject the samples ``[start, stop)`` of the segment."""
        times = seg.time_ns([start, stop])
        self._reject_span(seg, times[0], times[1], reason, detail, frequency)

    def _reject_span(self, seg: _Segment, t_start_ns, t_end_ns, reason, detail, frequency=None) -> None:
        """Add a row to ``rejects.parquet`` (times in ns since the epoch)."""
        self._rejects.append((
            seg.number, int(t_start_ns), int(t_end_ns), str(reason), str(detail),
            None if frequency is None else float(frequency),
        ))

    def _merge_temperature(self, samples: TemperatureSamples) -> None:
        if len(samples):
            self._temperature = TemperatureSamples.merged([self._temperature, samples])

    def _trim_temperature(self, before_ns: int) -> None:
        t = self._temperature.t_ns
        max_age = int(self.settings.temperature_max_age_s * _NS)
        cut = int(np.searchsorted(t, before_ns - max_age, side="left")) - 1
        if cut > 0:
            self._temperature = TemperatureSamples(t[cut:], self._temperature.values[cut:])

    def _drop_before(self, seg: _Segment, index: int) -> None:
        cut = min(index, seg.buf_end) - seg.buf_first
        if cut <= 0:
            return
        seg.displacement = seg.displacement[cut:]
        seg.tension = seg.tension[cut:]
        if seg.jitter is not None:
            seg.jitter = seg.jitter[cut:]
        seg.buf_first += cut

    # -- the work -------------------------------------------------------------------------------
    def _work(self) -> None:
        seg = self._segment
        s = self.settings
        fs = seg.sample_rate_Hz
        skip0 = int(math.ceil(s.transient_s * fs))
        n_est = max(int(round(s.estimation_s * fs)), 16)
        while True:
            if seg.epoch is None:
                start = seg.next_epoch_start
                have = seg.buf_end - start
                if have <= 0 and seg.final:
                    break
                if have < skip0 + n_est and not seg.final:
                    return
                if not self._start_epoch(seg, start, skip0, min(n_est, have - skip0)):
                    continue  # a reject was written and next_epoch_start moved on
            if self._windows_of_epoch(seg):
                continue  # the epoch was split: start the next one
            if not seg.final:
                break
            self._end_of_segment(seg)
        self._trim_temperature(int(seg.time_ns(seg.buf_first)))

    def _start_epoch(self, seg: _Segment, start: int, skip0: int, n_est: int) -> bool:
        """Estimate the frequency of a new epoch; False (with a reject) when it cannot."""
        s = self.settings
        fs = seg.sample_rate_Hz
        est_first = start + skip0
        end = seg.buf_end
        if n_est < 16:
            if end > start:
                self._reject(seg, start, end, "segment_too_short",
                             f"{(end - start) / fs:.1f} s left, the transient skip alone is {skip0 / fs:.1f} s")
            seg.next_epoch_start = end
            self._drop_before(seg, end)
            return False
        lo = est_first - seg.buf_first
        x = seg.displacement[lo : lo + n_est]
        t = np.arange(n_est) / fs
        finite = np.isfinite(x)
        try:
            if finite.mean() < 0.5:
                raise InputDataError("mostly non-finite displacement")
            estimate = estimate_frequency(t[finite], x[finite])
            frequency = estimate.frequency_Hz
            if not (np.isfinite(frequency) and frequency > 0):
                raise InputDataError("no positive frequency")
        except InputDataError as exc:
            stop = est_first + n_est
            self._reject(seg, start, stop, "frequency_not_found", str(exc))
            seg.next_epoch_start = stop
            self._drop_before(seg, stop)
            return False
        block_len = int(round(fs / frequency))
        if block_len < s.min_samples_per_period:
            stop = est_first + n_est
            self._reject(seg, start, stop, "undersampled",
                         f"{fs / frequency:.1f} samples per period at {frequency:.4g} Hz", frequency)
            seg.next_epoch_start = stop
            self._drop_before(seg, stop)
            return False
        skip = max(skip0, int(round(s.transient_periods * fs / frequency)))
        seg.epoch = _Epoch(start, start + skip, frequency, estimate.standard_error_Hz, block_len, seg.epochs)
        seg.epochs += 1
        self._drop_before(seg, start + skip)
        return True

    def _end_of_segment(self, seg: _Segment) -> None:
        epoch = seg.epoch
        if epoch is not None and epoch.next_window == 0:
            end = seg.buf_end
            self._reject(seg, epoch.start, end, "segment_too_short",
                         f"{(end - epoch.start) / seg.sample_rate_Hz:.1f} s, a window needs "
                         f"{self.settings.periods + self.settings.transient_periods:g} periods at {epoch.frequency_Hz:.4g} Hz",
                         epoch.frequency_Hz)
        seg.epoch = None
        seg.next_epoch_start = seg.buf_end
        self._drop_before(seg, seg.buf_end)

    def _windows_of_epoch(self, seg: _Segment) -> bool:
        """Form every window the buffer allows; True when the epoch ended (loop on)."""
        s = self.settings
        epoch = seg.epoch
        L, K = epoch.block_len, s.periods
        first_block = epoch.next_window
        block0 = epoch.origin + first_block * L  # first sample needed
        n_blocks = (seg.buf_end - block0) // L
        if n_blocks < K:
            return False
        lo = block0 - seg.buf_first
        span = slice(lo, lo + n_blocks * L)
        disp, force = seg.displacement[span], seg.tension[span]
        finite_disp, finite_force = np.isfinite(disp), np.isfinite(force)
        # non-finite samples as 0 for the fits: the non_finite_samples gate rejects their windows
        if not finite_disp.all():
            disp = np.where(finite_disp, disp, 0.0)
        if not finite_force.all():
            force = np.where(finite_force, force, 0.0)
        jitter = None if seg.jitter is None else seg.jitter[span]
        basis = epoch.basis(seg.sample_rate_Hz, K)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            disp_blocks, force_blocks = project_blocks(disp, basis, L), project_blocks(force, basis, L)
        blocks = BlockStats.compute(disp, force, finite_disp & finite_force, jitter, disp_blocks, first_block, s)
        if epoch.phase_ref is None:
            epoch.phase_ref = float(blocks.phase[0])
        drift = wrap_angle(blocks.phase - epoch.phase_ref)
        broken = np.flatnonzero(np.abs(drift) > s.resync_phase_rad)
        if broken.size:
            b_star = int(broken[0])  # relative to first_block
            usable = b_star  # blocks [0, b_star) belong to this epoch
        else:
            b_star = None
            usable = n_blocks
        n_windows = usable - K + 1
        if n_windows > 0:
            self._emit_windows(seg, epoch, disp_blocks.head(usable), force_blocks.head(usable), blocks, first_block,
                               n_windows)
            epoch.next_window = first_block + n_windows
        if b_star is None:
            self._drop_before(seg, epoch.origin + epoch.next_window * L)
            return False
        # split: windows containing block b_star are never formed
        absolute = first_block + b_star
        for j in range(max(epoch.next_window, absolute - K + 1), absolute + 1):
            start = epoch.origin + j * L
            self._reject(seg, start, start + K * L, "frequency_change",
                         f"displacement phase drifted {drift[b_star]:+.3f} rad at {epoch.frequency_Hz:.5g} Hz; segment split",
                         epoch.frequency_Hz)
        seg.next_epoch_start = epoch.origin + absolute * L
        seg.epoch = None
        self._drop_before(seg, seg.next_epoch_start)
        return True

    def _emit_windows(self, seg, epoch, disp_blocks, force_blocks, blocks, first_block, n_windows) -> None:
        """Gate, identify and record ``n_windows`` windows (from the block projections of the finite samples)."""
        s = self.settings
        fs, f, L, K = seg.sample_rate_Hz, epoch.frequency_Hz, epoch.block_len, s.periods
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            disp_fit = fit_blocks(disp_blocks, K)
            force_fit = fit_blocks(force_blocks, K)
        gates = blocks.window_gates(K, n_windows, disp_fit, force_fit, s)
        j = first_block + np.arange(n_windows)
        starts = epoch.origin + j * L
        t_start = seg.time_ns(starts)
        t_end = seg.time_ns(starts + K * L)
        passed = gates.reason == ""
        for i in np.flatnonzero(~passed):
            self._reject_span(seg, t_start[i], t_end[i], gates.reason[i], gates.detail[i], f)
        if not np.any(passed):
            return
        index = np.flatnonzero(passed)
        with np.errstate(over="ignore"):  # forces of extreme magnitude: their moduli overflow, the inversion rejects
            ident = identify(disp_fit.take(index), force_fit.take(index), self.description.geometry, self.description.cords)
        accepted = ident.accepted
        for k in np.flatnonzero(~accepted):
            i = index[k]
            self._reject_span(seg, t_start[i], t_end[i], ident.reason[k], ident.detail[k], f)
        if not np.any(accepted):
            return
        keep = index[accepted]
        with np.errstate(over="ignore"):
            identified = ident.to_columns()
        mid = (t_start[keep] + t_end[keep]) // 2
        temperature, age, flag = join_temperature(self._temperature, mid, int(s.temperature_max_age_s * _NS))
        n = keep.size
        self._windows.append({
            "segment": np.full(n, seg.number, dtype=np.int64), "epoch": np.full(n, epoch.number, dtype=np.int64),
            "t_start": t_start[keep], "t_end": t_end[keep], "n_samples": np.full(n, K * L, dtype=np.int64),
            "sample_rate_Hz": np.full(n, fs), "temperature_C": temperature, "temperature_flag": flag,
            "temperature_age_s": age,
            **identified,
            "frequency_se_Hz": np.full(n, epoch.frequency_se_Hz), "timing_jitter": gates.jitter[keep],
            "amplitude_spread": gates.amplitude_spread[keep], "offset_spread": gates.offset_spread[keep],
            "phase_spread_rad": gates.phase_spread[keep], "spike_score": gates.spike_score[keep],
        })
















