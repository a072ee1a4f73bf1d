"""Rolling windows of whole periods, quality gates, and batched identification.

Input: the :class:`~monitor.iotools.recording.AlignedChunk` values of one belt, in time order
(:class:`BeltWindower` keeps what a window needs across chunk boundaries). Output: per chunk a
:class:`WindowBatch`, the accepted windows (contract columns of ``windows.parquet``) and the
rejected ones with their reason (``rejects.parquet``).

**Epochs.** A segment is cut into *epochs* of one frequency. An epoch starts with a skipped
start-up transient (``max(transient_s, transient_periods / f)``: the rubber's transient decays
with its relaxation time, 0.3-2 s for the ST1600). Its frequency is the IEEE-1057 four-parameter
sine fit (:func:`monitor.physics.fourier.estimate_frequency`) of the displacement over
``estimation_s``. The epoch is then cut into blocks of ``round(fs/f)`` samples (one period) and
windows of ``periods`` blocks step one block, fitted by :func:`monitor.physics.fourier.fit_rolling`
(each sample projected once).

**Changes of f, M or x0 inside a segment.** Each block's displacement is fitted alone. Its
phase, referred to the epoch's first block at the epoch's frequency, stays constant while the
frequency does; when it has drifted by ``resync_phase_rad`` the epoch ends there and a new one
(with its own transient skip and frequency) begins: the segment is split. Windows that would
have spanned the split are rejected (``frequency_change``). A window whose blocks differ in
amplitude, offset or phase by more than the noise allows (``stability_sigmas`` standard errors,
at least ``max_amplitude_spread`` / ``max_phase_spread_rad``) straddles a change and is
rejected (``operating_point_change``).

**Quality gates**, in this order, each failure a rejected window with its reason
(:data:`GATE_REASONS`): non-finite samples, flat line (stuck sensor), clipping/saturation,
spikes, timing jitter, operating-point change, harmonic distortion (a specific cause of a poor
fit, so checked before the general ones), fit R^2, signal-to-noise ratio. The windows that pass
are identified together, one call of :func:`monitor.physics.inversion.identify` for the windows an
epoch's buffered samples complete (one per pass over the epoch, usually one per chunk); the
inversion's own rejections (:data:`monitor.physics.inversion.REASONS`) are added.

Thresholds (:class:`WindowSettings`) and why: R^2 0.99 and SNR 20 sit far below healthy
windows (15 N of noise on a force amplitude of 2-4 kN gives an SNR of 150-280) and reject a
window whose residual exceeds about 5 % of its amplitude; harmonic distortion 5 %, a linear
model's windows having none; clipping at a run of 4 equal samples, which a sampled sinusoid
never gives (at most 2 equal samples at a peak between two instants); a flat line at 10 % of a
period or half the window; a spike at 12 times the median per-period RMS second difference
(white noise gives 3 to 5 over a period of 200 samples); timing jitter 5 % of an interval (a
5 % timing error at 20 Hz and 0.1 Hz moves a sample of a 3 kN sinusoid by up to 5 N, the size
of the noise).

**Temperature** is joined at each window's midpoint by
:func:`monitor.iotools.recording.join_temperature` (flag ``ok``, ``stale`` or ``absent``).

Results do not depend on how the input was cut into chunks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
import pandas as pd

from monitor.physics.description import BeltDescription
from monitor.errors import ConfigError, InputDataError
from monitor.physics.fourier import HarmonicFit, estimate_frequency, fit_rolling
from monitor.physics.inversion import identify
from monitor.iotools.recording.assemble import AlignedChunk, TemperatureSamples, join_temperature, sample_times_ns

__all__ = [
    "WindowSettings",
    "WindowBatch",
    "BeltWindower",
    "GATE_REASONS",
    "SEGMENT_REASONS",
    "WINDOW_COLUMNS",
    "REJECT_COLUMNS",
    "empty_windows_frame",
    "empty_rejects_frame",
]

_NS = 1_000_000_000

#: Reasons a window fails a quality gate, in the order they are checked.
GATE_REASONS: dict[str, str] = {
    "non_finite_samples": "a sample of tension or displacement is NaN or infinite",
    "flat_line": "a channel is stuck: half the window, or a long run, repeats one value",
    "clipping": "a channel sits at its extreme value for several samples (saturation)",
    "spike": "an isolated sample far from its neighbours (second difference above spike_ratio x noise)",
    "timing_jitter": "sample times deviate from the uniform grid by more than max_timing_jitter intervals",
    "operating_point_change": "amplitude, offset or phase differs between the window's periods",
    "harmonic_distortion": "2nd or 3rd harmonic above max_harmonic of the fundamental",
    "low_r2": "a channel's first-order Fourier fit explains too little variance",
    "low_snr": "a channel's fundamental is too weak against its residual",
}

#: Reasons a stretch of a segment yields no window at all.
SEGMENT_REASONS: dict[str, str] = {
    "segment_too_short": "the segment (after the start-up transient) is shorter than one window",
    "frequency_not_found": "no sinusoidal displacement to estimate a frequency from",
    "undersampled": "fewer than min_samples_per_period samples per period",
    "frequency_change": "the window would span a change of frequency (the segment was split there)",
}


@dataclass(frozen=True)
class WindowSettings:
    """Windowing and quality-gate parameters.

    Parameters
    ----------
    periods : int
        Periods per window ``K`` (step one period).
    estimation_s : float
        Displacement used to estimate an epoch's frequency.
    transient_s, transient_periods : float
        Start-up transient skipped at the start of each epoch: the longer of the two.
    min_samples_per_period : int
    resync_phase_rad : float
        Phase drift of a block (at the epoch's frequency) that ends the epoch.
    max_amplitude_spread : float
        Smallest tolerated relative spread of block amplitudes / offsets within a window.
    max_phase_spread_rad : float
        Smallest tolerated spread of block phases within a window.
    stability_sigmas : float
        Tolerated spread in standard errors of a block fit (when larger than the floors).
    min_r2, min_snr, max_harmonic : float
        Fit gates, on both channels.
    max_timing_jitter : float
        Largest ``|dt - h|/h`` of an interval a window's samples were interpolated in.
    clip_run : int
        Equal consecutive samples at a block's extreme that count as clipping.
    flat_fraction : float
        A run of equal samples this long (fraction of a period) is a flat line anywhere.
    spike_ratio : float
        Largest ``|second difference|`` over the median per-period RMS second difference.
    temperature_max_age_s : float
        Age above which a joined temperature is ``stale``.
    """

    periods: int = 3
    estimation_s: float = 120.0
    transient_s: float = 10.0
    transient_periods: float = 1.0
    min_samples_per_period: int = 16
    resync_phase_rad: float = 0.5
    max_amplitude_spread: float = 0.01
    max_phase_spread_rad: float = 0.02
    stability_sigmas: float = 6.0
    min_r2: float = 0.99
    min_snr: float = 20.0
    max_harmonic: float = 0.05
    max_timing_jitter: float = 0.05
    clip_run: int = 4
    flat_fraction: float = 0.1
    spike_ratio: float = 12.0
    temperature_max_age_s: float = 120.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"window setting {f.name} must be a finite number >= 0, got {value!r}")
        for name in ("periods", "clip_run", "min_samples_per_period"):
            value = getattr(self, name)
            if int(value) != value:
                raise ConfigError(f"window setting {name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.periods < 1:
            raise ConfigError(f"periods must be a positive integer, got {self.periods!r}")
        if self.clip_run < 2 or self.min_samples_per_period < 8:
            raise ConfigError("clip_run must be >= 2 and min_samples_per_period >= 8")

    @classmethod
    def from_mapping(cls, values: dict) -> "WindowSettings":
        """From a configuration table; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ConfigError(f"unknown window setting(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
        return cls(**values)


_TIME = "time"  # a column of int ns since the epoch, stored as timestamp[ns, UTC]
#: Columns of ``windows.parquet`` this module adds before the identification's own, and their types.
_WINDOW_HEAD_TYPES = {
    "belt_id": "string", "segment": "int64", "epoch": "int64", "t_start": _TIME, "t_end": _TIME,
    "n_samples": "int64", "sample_rate_Hz": "float64", "temperature_C": "float64",
    "temperature_flag": "string", "temperature_age_s": "float64",
}
#: Columns of ``windows.parquet`` after the identification's own: the window's diagnostics.
_WINDOW_DIAGNOSTIC_TYPES = {
    name: "float64"
    for name in ("frequency_se_Hz", "timing_jitter", "amplitude_spread", "offset_spread", "phase_spread_rad", "spike_score")
}
#: Columns of ``rejects.parquet`` and their types.
_REJECT_TYPES = {
    "belt_id": "string", "segment": "int64", "t_start": _TIME, "t_end": _TIME, "reason": "string",
    "detail": "string", "frequency_Hz": "Float64",
}
#: Columns of ``windows.parquet`` this module adds before the identification's own.
WINDOW_COLUMNS = tuple(_WINDOW_HEAD_TYPES)
#: Columns of ``rejects.parquet``.
REJECT_COLUMNS = tuple(_REJECT_TYPES)


@dataclass(frozen=True)
class WindowBatch:
    """Windows of one belt from one chunk.

    Attributes
    ----------
    windows : DataFrame
        Accepted windows, time ordered.
    rejects : DataFrame
        Rejected windows and stretches, time ordered.
    """

    windows: pd.DataFrame
    rejects: pd.DataFrame

    @property
    def empty(self) -> bool:
        return self.windows.empty and self.rejects.empty


def _time_column(values_ns) -> pd.Series:
    return pd.Series(pd.to_datetime(np.asarray(values_ns, dtype=np.int64), unit="ns", utc=True))


def _typed_frame(types: dict, values: dict) -> pd.DataFrame:
    """A frame with the columns of ``types`` (in its order and with its types) from ``values``."""
    if values.keys() != types.keys():
        raise ValueError(f"columns {sorted(values)} given for {sorted(types)}")
    return pd.DataFrame({
        name: _time_column(values[name]) if kind == _TIME else pd.Series(values[name], dtype=kind)
        for name, kind in types.items()
    })


def empty_rejects_frame() -> pd.DataFrame:
    """A rejects frame with no rows and the right column types."""
    return _EMPTY_REJECTS.copy()


_EMPTY_REJECTS = _typed_frame(_REJECT_TYPES, {name: [] for name in _REJECT_TYPES})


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
        self._windows: list[pd.DataFrame] = []
        self._rejects: list[tuple] = []  # rows of rejects.parquet, in the order of REJECT_COLUMNS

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
        windows = pd.concat(self._windows, ignore_index=True) if self._windows else None
        rejects = self._rejects
        self._windows, self._rejects = [], []
        if rejects:
            frame = _typed_frame(_REJECT_TYPES, dict(zip(REJECT_COLUMNS, map(list, zip(*rejects)))))
            frame = frame.sort_values("t_start", kind="stable", ignore_index=True)
        else:
            frame = empty_rejects_frame()
        return WindowBatch(windows if windows is not None else empty_windows_frame(), frame)

    def _reject(self, seg: _Segment, start: int, stop: int, reason: str, detail: str, frequency=None) -> None:
        """Reject the samples ``[start, stop)`` of the segment."""
        times = seg.time_ns([start, stop])
        self._reject_span(seg, times[0], times[1], reason, detail, frequency)

    def _reject_span(self, seg: _Segment, t_start_ns, t_end_ns, reason, detail, frequency=None) -> None:
        """Add a row to ``rejects.parquet`` (times in ns since the epoch)."""
        self._rejects.append((
            self.description.belt_id, seg.number, int(t_start_ns), int(t_end_ns), str(reason), str(detail),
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
        disp, force = np.where(finite_disp, disp, 0.0), np.where(finite_force, force, 0.0)
        jitter = None if seg.jitter is None else seg.jitter[span]
        blocks = _BlockStats.compute(disp, force, finite_disp & finite_force, jitter, seg.sample_rate_Hz, epoch,
                                     first_block, s)
        if epoch.phase_ref is None:
            epoch.phase_ref = float(blocks.phase[0])
        drift = _wrap(blocks.phase - epoch.phase_ref)
        broken = np.flatnonzero(np.abs(drift) > s.resync_phase_rad)
        if broken.size:
            b_star = int(broken[0])  # relative to first_block
            usable = b_star  # blocks [0, b_star) belong to this epoch
        else:
            b_star = None
            usable = n_blocks
        n_windows = usable - K + 1
        if n_windows > 0:
            self._emit_windows(seg, epoch, disp[: usable * L], force[: usable * L], blocks, first_block, n_windows)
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

    def _emit_windows(self, seg, epoch, disp, force, blocks, first_block, n_windows) -> None:
        """Gate, identify and record ``n_windows`` windows (``disp``, ``force``: finite samples)."""
        s = self.settings
        fs, f, L, K = seg.sample_rate_Hz, epoch.frequency_Hz, epoch.block_len, s.periods
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            disp_fit = fit_rolling(disp, fs, f, L, K)
            force_fit = fit_rolling(force, fs, f, L, K)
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
        ident = identify(disp_fit.take(index), force_fit.take(index), self.description.geometry, self.description.cords)
        accepted = ident.accepted
        for k in np.flatnonzero(~accepted):
            i = index[k]
            self._reject_span(seg, t_start[i], t_end[i], ident.reason[k], ident.detail[k], f)
        if not np.any(accepted):
            return
        keep = index[accepted]
        frame = ident.to_frame()
        mid = (t_start[keep] + t_end[keep]) // 2
        temperature, age, flag = join_temperature(self._temperature, mid, int(s.temperature_max_age_s * _NS))
        n = keep.size
        head = _typed_frame(_WINDOW_HEAD_TYPES, {
            "belt_id": [self.description.belt_id] * n, "segment": np.full(n, seg.number),
            "epoch": np.full(n, epoch.number), "t_start": t_start[keep], "t_end": t_end[keep],
            "n_samples": np.full(n, K * L), "sample_rate_Hz": np.full(n, fs), "temperature_C": temperature,
            "temperature_flag": flag, "temperature_age_s": age,
        })
        extra = _typed_frame(_WINDOW_DIAGNOSTIC_TYPES, {
            "frequency_se_Hz": np.full(n, epoch.frequency_se_Hz), "timing_jitter": gates.jitter[keep],
            "amplitude_spread": gates.amplitude_spread[keep], "offset_spread": gates.offset_spread[keep],
            "phase_spread_rad": gates.phase_spread[keep], "spike_score": gates.spike_score[keep],
        })
        self._windows.append(pd.concat([head, frame.reset_index(drop=True), extra], axis=1))


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class _Gates:
    reason: np.ndarray
    detail: np.ndarray
    jitter: np.ndarray
    amplitude_spread: np.ndarray
    offset_spread: np.ndarray
    phase_spread: np.ndarray
    spike_score: np.ndarray


@dataclass(frozen=True)
class _BlockStats:
    """Per-block (one period) diagnostics of both channels."""

    phase: np.ndarray  # displacement phase at the epoch frequency, referred to block 0 of the epoch
    amplitude: np.ndarray
    offset: np.ndarray
    residual: np.ndarray  # displacement residual std of the block fit
    n_samples: int
    non_finite: np.ndarray
    stuck_fraction: np.ndarray
    flat_run: np.ndarray
    clipped: np.ndarray
    d2_max: np.ndarray
    d2_rms: np.ndarray
    jitter: np.ndarray

    @classmethod
    def compute(cls, clean_d, clean_f, finite, jitter, fs, epoch: _Epoch, first_block: int,
                s: WindowSettings) -> "_BlockStats":
        """From the displacement and force with non-finite samples set to 0, and where both were finite."""
        L = epoch.block_len
        n = clean_d.size // L
        omega = 2 * np.pi * epoch.frequency_Hz
        non_finite = ~finite.reshape(n, L).all(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            block_fit = fit_rolling(clean_d, fs, epoch.frequency_Hz, L, 1)
        c0, c1, s1 = block_fit.coefficients.T
        absolute = first_block + np.arange(n)
        phase = np.arctan2(c1, s1) - omega * absolute * L / fs
        stuck_d, flat_d, clip_d = _runs(clean_d, L, n, s)
        stuck_f, flat_f, clip_f = _runs(clean_f, L, n, s)
        d2max_d, d2rms_d = _second_differences(clean_d, L, n)
        d2max_f, d2rms_f = _second_differences(clean_f, L, n)
        jit = np.zeros(n) if jitter is None else jitter[: n * L].reshape(n, L).max(axis=1).astype(np.float64)
        return cls(
            phase=phase, amplitude=np.hypot(c1, s1), offset=c0, residual=block_fit.residual_std, n_samples=L,
            non_finite=non_finite, stuck_fraction=np.maximum(stuck_d, stuck_f), flat_run=flat_d | flat_f,
            clipped=clip_d | clip_f, d2_max=np.stack([d2max_d, d2max_f]), d2_rms=np.stack([d2rms_d, d2rms_f]),
            jitter=jit,
        )

    def window_gates(self, K: int, n_windows: int, disp_fit: HarmonicFit, force_fit: HarmonicFit, s: WindowSettings) -> _Gates:
        def rolling(values, how):
            view = np.lib.stride_tricks.sliding_window_view(values[..., : n_windows + K - 1], K, axis=-1)
            return how(view, axis=-1)

        non_finite = rolling(self.non_finite, np.any)
        stuck = rolling(self.stuck_fraction, np.mean)
        flat = rolling(self.flat_run, np.any) | (stuck >= 0.5)
        clipped = rolling(self.clipped, np.any)
        d2_max = rolling(self.d2_max, np.max)  # (2, n)
        d2_ref = rolling(self.d2_rms, np.median)
        with np.errstate(invalid="ignore", divide="ignore"):
            spike_score = np.max(np.where(d2_ref > 0, d2_max / d2_ref, np.where(d2_max > 0, np.inf, 0.0)), axis=0)
        jitter = rolling(self.jitter, np.max)
        amp = np.lib.stride_tricks.sliding_window_view(self.amplitude[: n_windows + K - 1], K)
        off = np.lib.stride_tricks.sliding_window_view(self.offset[: n_windows + K - 1], K)
        ph = np.lib.stride_tricks.sliding_window_view(self.phase[: n_windows + K - 1], K)
        res = np.lib.stride_tricks.sliding_window_view(self.residual[: n_windows + K - 1], K)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_amp = amp.mean(axis=1)
            amplitude_spread = np.max(np.abs(amp - mean_amp[:, None]), axis=1) / mean_amp
            offset_spread = np.max(np.abs(off - off.mean(axis=1)[:, None]), axis=1) / mean_amp
            rel = _wrap(ph - ph[:, :1])
            phase_spread = rel.max(axis=1) - rel.min(axis=1)
            # standard error of a block's amplitude (and, over the amplitude, its phase): s sqrt(2/m)
            block_se = np.median(res, axis=1) * math.sqrt(2.0 / self.n_samples) / mean_amp
        amp_tol = np.maximum(s.max_amplitude_spread, s.stability_sigmas * block_se)
        phase_tol = np.maximum(s.max_phase_spread_rad, s.stability_sigmas * block_se)
        unstable = ~((amplitude_spread <= amp_tol) & (offset_spread <= amp_tol) & (phase_spread <= phase_tol))

        fits = {"displacement": disp_fit, "force": force_fit}
        r2 = {k: f.r2 for k, f in fits.items()}
        with np.errstate(invalid="ignore", divide="ignore"):
            snr = {k: f.signal_to_noise for k, f in fits.items()}
            harmonic = {k: np.max(f.harmonic_distortion, axis=1) for k, f in fits.items()}
        reason = np.full(n_windows, "", dtype=object)
        detail = np.full(n_windows, "", dtype=object)

        def mark(mask, name, describe):
            todo = mask & (reason == "")
            for i in np.flatnonzero(todo):
                reason[i] = name
                detail[i] = describe(i)

        mark(non_finite, "non_finite_samples", lambda i: "NaN or infinite sample in the window")
        mark(flat, "flat_line", lambda i: f"{stuck[i]:.0%} of samples in runs of equal values")
        mark(clipped, "clipping", lambda i: f"runs of >= {s.clip_run} equal samples at the extreme")
        mark(~(spike_score <= s.spike_ratio), "spike", lambda i: f"second difference {spike_score[i]:.1f} x the noise")
        mark(~(jitter <= s.max_timing_jitter), "timing_jitter", lambda i: f"interval deviates {jitter[i]:.3f} of the sample interval")
        mark(unstable, "operating_point_change",
             lambda i: f"spread between periods: amplitude {amplitude_spread[i]:.2%}, offset {offset_spread[i]:.2%}, phase {phase_spread[i]:.3f} rad")
        for channel in ("force", "displacement"):
            mark(~(harmonic[channel] <= s.max_harmonic), "harmonic_distortion",
                 lambda i, c=channel: f"{c} harmonic {harmonic[c][i]:.3f} > {s.max_harmonic}")
        for channel in ("force", "displacement"):
            mark(~(r2[channel] >= s.min_r2), "low_r2", lambda i, c=channel: f"{c} R2 {r2[c][i]:.4f} < {s.min_r2}")
        for channel in ("force", "displacement"):
            mark(~(snr[channel] >= s.min_snr), "low_snr", lambda i, c=channel: f"{c} SNR {snr[c][i]:.1f} < {s.min_snr}")
        return _Gates(reason, detail, jitter, amplitude_spread, offset_spread, phase_spread, spike_score)


def _runs(y: np.ndarray, L: int, n: int, s: WindowSettings):
    """Per block: fraction of samples in runs of >= clip_run equal values; flat runs; clipping.

    A run at the extreme value of the blocks it touches is clipping; a run elsewhere that lasts
    ``flat_fraction`` of a period, or any run covering a whole period, is a flat line.
    """
    stuck = np.zeros(n)
    flat = np.zeros(n, dtype=bool)
    clipped = np.zeros(n, dtype=bool)
    y = y[: n * L]
    equal = y[1:] == y[:-1]
    if not np.any(equal):
        return stuck, flat, clipped
    edges = np.diff(np.concatenate([[0], equal.view(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    lengths = np.flatnonzero(edges == -1) - starts + 1  # samples in the run
    long = lengths >= s.clip_run
    if not np.any(long):
        return stuck, flat, clipped
    flat_len = max(s.clip_run, int(math.ceil(s.flat_fraction * L)))
    blocks = y.reshape(n, L)
    high, low = blocks.max(axis=1), blocks.min(axis=1)
    for a, m in zip(starts[long].tolist(), lengths[long].tolist()):
        b0, b1 = a // L, (a + m - 1) // L
        for b in range(b0, b1 + 1):
            stuck[b] += min((b + 1) * L, a + m) - max(b * L, a)
        value = y[a]
        at_extreme = value >= high[b0 : b1 + 1].max() or value <= low[b0 : b1 + 1].min()
        if m >= L or (m >= flat_len and not at_extreme):
            flat[b0 : b1 + 1] = True
        elif at_extreme:
            clipped[b0 : b1 + 1] = True
    return stuck / L, flat, clipped


def _second_differences(y: np.ndarray, L: int, n: int):
    """Per block: largest |second difference| inside the block and its RMS."""
    blocks = y[: n * L].reshape(n, L)
    d2 = np.abs(blocks[:, 2:] - 2.0 * blocks[:, 1:-1] + blocks[:, :-2])
    return d2.max(axis=1), np.sqrt(np.mean(d2**2, axis=1))


def empty_windows_frame() -> pd.DataFrame:
    """A windows frame with no rows (the columns of a real one, float where unknown)."""
    if not _EMPTY_WINDOWS:
        _EMPTY_WINDOWS.append(_empty_windows())
    return _EMPTY_WINDOWS[0].copy()


_EMPTY_WINDOWS: list[pd.DataFrame] = []


def _empty_windows() -> pd.DataFrame:
    empty_fit = HarmonicFit(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0),
                            np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    frame = identify(empty_fit, empty_fit, BeltDescription().geometry, BeltDescription().cords).to_frame()
    head = _typed_frame(_WINDOW_HEAD_TYPES, {name: [] for name in _WINDOW_HEAD_TYPES})
    extra = _typed_frame(_WINDOW_DIAGNOSTIC_TYPES, {name: [] for name in _WINDOW_DIAGNOSTIC_TYPES})
    return pd.concat([head, frame, extra], axis=1)
