"""Windowing and quality-gate settings, with the reasons for their defaults.

Thresholds and why: R^2 0.99 and SNR 20 sit far below healthy windows (15 N of noise on a
force amplitude of 2-4 kN gives an SNR of 150-280) and reject a window whose residual exceeds
about 5 % of its amplitude; harmonic distortion 5 %, a linear model's windows having none;
clipping at a run of 4 equal samples, which a sampled sinusoid never gives (at most 2 equal
samples at a peak between two instants); a flat line at 10 % of a period or half the window; a
spike at 12 times the median per-period RMS second difference (white noise gives 3 to 5 over a
period of 200 samples); timing jitter 5 % of an interval (a 5 % timing error at 20 Hz and
0.1 Hz moves a sample of a 3 kN sinusoid by up to 5 N, the size of the noise).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

from monitor.errors import ConfigError

__all__ = ["WindowSettings"]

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
