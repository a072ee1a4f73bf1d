"""Quality gates of a window: why a window of samples cannot be trusted for identification.

The gates, in this order, each failure a rejected window with its reason
(:data:`GATE_REASONS`): non-finite samples, flat line (stuck sensor), clipping/saturation,
spikes, timing jitter, operating-point change, harmonic distortion (a specific cause of a poor
fit, so checked before the general ones), fit R^2, signal-to-noise ratio. Their thresholds are
:class:`~monitor.identification.settings.WindowSettings` (with the reasons for each value).

Per block (one period) of an epoch, :class:`BlockStats` holds the diagnostics of both channels;
:meth:`BlockStats.window_gates` rolls them over the windows of ``K`` blocks.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.identification.settings import WindowSettings
from monitor.physics.fourier import BlockProjections, HarmonicFit, fit_blocks

__all__ = ["GATE_REASONS", "Gates", "BlockStats", "wrap_angle"]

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


def wrap_angle(angle):
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Gates:
    reason: np.ndarray
    detail: np.ndarray
    jitter: np.ndarray
    amplitude_spread: np.ndarray
    offset_spread: np.ndarray
    phase_spread: np.ndarray
    spike_score: np.ndarray


@dataclass(frozen=True)
class BlockStats:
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
    def compute(cls, clean_d, clean_f, finite, jitter, displacement_blocks: BlockProjections, first_block: int,
                s: WindowSettings) -> "BlockStats":
        """From the displacement and force with non-finite samples set to 0, where both were finite, and the
        displacement's block projections (each block fitted alone from them)."""
        L = displacement_blocks.block_len
        fs, frequency_Hz = displacement_blocks.basis.sample_rate_Hz, displacement_blocks.basis.frequency_Hz
        n = clean_d.size // L
        omega = 2 * np.pi * frequency_Hz
        non_finite = ~finite.reshape(n, L).all(axis=1)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            block_fit = fit_blocks(displacement_blocks, 1)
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

    def window_gates(self, K: int, n_windows: int, disp_fit: HarmonicFit, force_fit: HarmonicFit, s: WindowSettings) -> Gates:
        def view(values):
            return _rolling_view(values[..., : n_windows + K - 1], K)

        non_finite = view(self.non_finite).any(axis=-1)
        stuck = view(self.stuck_fraction).mean(axis=-1)
        flat = view(self.flat_run).any(axis=-1) | (stuck >= 0.5)
        clipped = view(self.clipped).any(axis=-1)
        d2_max = view(self.d2_max).max(axis=-1)  # (2, n)
        d2_ref = np.median(view(self.d2_rms), axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            spike_score = np.max(np.where(d2_ref > 0, d2_max / d2_ref, np.where(d2_max > 0, np.inf, 0.0)), axis=0)
        jitter = view(self.jitter).max(axis=-1)
        amp, off, ph, res = view(self.amplitude), view(self.offset), view(self.phase), view(self.residual)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_amp = amp.mean(axis=1)
            amplitude_spread = np.max(np.abs(amp - mean_amp[:, None]), axis=1) / mean_amp
            offset_spread = np.max(np.abs(off - off.mean(axis=1)[:, None]), axis=1) / mean_amp
            rel = wrap_angle(ph - ph[:, :1])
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
        return Gates(reason, detail, jitter, amplitude_spread, offset_spread, phase_spread, spike_score)


def _rolling_view(values: np.ndarray, K: int) -> np.ndarray:
    """Read-only view of the windows of ``K`` consecutive values along the last axis.

    What :func:`numpy.lib.stride_tricks.sliding_window_view` gives, without its checks (called
    for every gate of every epoch).
    """
    values = np.asarray(values)
    shape = values.shape[:-1] + (values.shape[-1] - K + 1, K)
    strides = values.strides + values.strides[-1:]
    return np.lib.stride_tricks.as_strided(values, shape, strides, writeable=False)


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
    with np.errstate(over="ignore", invalid="ignore"):  # samples of extreme magnitude: inf, and the spike gate
        d2 = blocks[:, 1:-1] * -2.0  # (a - 2 b + c) in place, without the temporaries of the expression
        d2 += blocks[:, 2:]
        d2 += blocks[:, :-2]
        np.abs(d2, out=d2)
        peak = d2.max(axis=1)
        np.square(d2, out=d2)
        return peak, np.sqrt(np.mean(d2, axis=1))
