"""Data quality of a bin: rejected windows, force noise and gaps, as a score in [0, 1] (0 good).

The detector's data-quality channel (its own hysteresis, up to ``warning``) scores each bin by
the worst of three parts (:func:`data_quality_score`), pooled over recent bins with data
(:func:`assess_data_quality`, from the :class:`BinCounts` the detector keeps of them):

* the reject fraction in excess of the commissioning's;
* the force-fit noise over the commissioning median (geometric mean, in logs);
* the fraction of the expected bins that are missing, the expected cadence being the median
  interval between the recent bins with data.

The mean score over a change decides whether bad data explains it
(:func:`monitor.detection.cause.classify_cause`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from monitor.detection.codec import PlainData

__all__ = ["DataQualityParameters", "data_quality_score", "BinCounts", "DataQuality", "recent_counts",
           "assess_data_quality"]

#: Fewest recent bins with data from which a fraction of missing bins is estimated.
_FEWEST_BINS_FOR_GAPS = 5


@dataclass(frozen=True)
class DataQualityParameters:
    """How bad data scores: each part maps linearly from 0 at its first to 1 at its second value.

    Parameters
    ----------
    reject_excess : (float, float)
        Reject fraction above the commissioning fraction, relative to what is left.
    noise_ratio : (float, float)
        Geometric-mean force-fit residual over the commissioning median (mapped in logs).
    missing_fraction : (float, float)
        Fraction of the expected bins missing over the last ``history_bins`` bins with data,
        the expected cadence being the median interval between them (so a logger that
        records every few hours has no gaps, one that skips its bursts has).
    history_bins : int
        Bins with data looked back over for gaps (at least 5 are needed).
    pooling_bins : int
        Last bins with data over which rejects and noise are pooled (a bin of a slow burst
        holds only a few windows, too few for a reject fraction of its own).
    default_reject_fraction : float
        Commissioning reject fraction assumed when the baseline does not know it.
    """

    reject_excess: tuple[float, float] = (0.2, 0.7)
    noise_ratio: tuple[float, float] = (1.5, 4.0)
    missing_fraction: tuple[float, float] = (0.2, 0.7)
    history_bins: int = 24
    pooling_bins: int = 6
    default_reject_fraction: float = 0.05


def _ramp(x: float, lo_hi: tuple[float, float]) -> float:
    """``(x - lo) / (hi - lo)`` clipped to [0, 1] (NaN stays NaN, as with ``np.clip``)."""
    lo, hi = lo_hi
    v = (x - lo) / (hi - lo)
    return 1.0 if v >= 1.0 else 0.0 if v <= 0.0 else float(v)


@functools.cache
def _log_ramp(lo_hi: tuple[float, float]) -> tuple[float, float]:
    return tuple(math.log(v) for v in lo_hi)


def data_quality_score(reject_fraction: float, reference_reject_fraction: float, noise_ratio: float | None,
                       missing_fraction: float | None, parameters: DataQualityParameters) -> tuple[float, dict]:
    """Data-quality score of a bin in [0, 1] (0 good) and its parts.

    Parameters
    ----------
    reject_fraction : float
        Rejected / (rejected + accepted) windows, pooled over the last ``pooling_bins`` bins
        with data.
    reference_reject_fraction : float
        The same during commissioning.
    noise_ratio : float or None
        Force noise over the commissioning level (None when unknown).
    missing_fraction : float or None
        Share of the expected recent bins with no data (None when unknown).
    parameters : DataQualityParameters

    Returns
    -------
    score : float
        The worst part.
    parts : dict
    """
    excess = (reject_fraction - reference_reject_fraction) / max(1.0 - reference_reject_fraction, 1e-9)
    parts = {"rejects": _ramp(excess, parameters.reject_excess)}
    if noise_ratio is not None and noise_ratio > 0:
        parts["noise"] = _ramp(math.log(noise_ratio), _log_ramp(tuple(parameters.noise_ratio)))
    if missing_fraction is not None:
        parts["gaps"] = _ramp(missing_fraction, parameters.missing_fraction)
    return max(parts.values()), parts


@dataclass(frozen=True)
class BinCounts(PlainData):
    """What data quality remembers of one past bin.

    Attributes
    ----------
    bin : int
    accepted, rejected : int
        Windows.
    log_noise_sum : float
        Sum over accepted windows of ``log(force residual / commissioning noise)``.
    noise_count : int
        Windows in that sum.
    """

    bin: int
    accepted: int
    rejected: int
    log_noise_sum: float
    noise_count: int


@dataclass(frozen=True)
class DataQuality:
    """A bin's data-quality score, its parts and the pooled reject fraction.

    Attributes
    ----------
    score : float
        The worst part.
    parts : dict
        ``rejects``, and ``noise`` and ``gaps`` when known (see :func:`data_quality_score`).
    reject_fraction : float
        Rejected / (rejected + accepted) windows over the last ``pooling_bins`` bins with data.
    """

    score: float
    parts: dict
    reject_fraction: float


def recent_counts(recent: tuple[BinCounts, ...], counts: BinCounts, history_bins: int) -> tuple[BinCounts, ...]:
    """The last ``history_bins`` bins with data once ``counts`` is added (replacing an earlier count of its bin)."""
    return (tuple(c for c in recent if c.bin != counts.bin) + (counts,))[-history_bins:]


def assess_data_quality(recent: tuple[BinCounts, ...], reference_reject_fraction: float,
                        parameters: DataQualityParameters) -> DataQuality:
    """Data quality of the last of the ``recent`` bins (:func:`recent_counts`).

    Rejects and noise are pooled over the last ``pooling_bins`` bins; the missing fraction is
    estimated from all of ``recent`` when it holds at least 5 bins (unknown otherwise).
    """
    n_noise = log_noise = accepted = rejected = 0  # summed in order, as sum() would
    for c in recent[-parameters.pooling_bins:]:
        n_noise += c.noise_count
        log_noise += c.log_noise_sum
        accepted += c.accepted
        rejected += c.rejected
    noise_ratio = math.exp(log_noise / n_noise) if n_noise else None
    missing = None
    if len(recent) >= _FEWEST_BINS_FOR_GAPS:
        bins = [c.bin for c in recent]
        expected = (bins[-1] - bins[0]) / _median([b - a for a, b in zip(bins, bins[1:])])
        missing = max(0.0, 1.0 - (len(recent) - 1) / expected)
    reject_fraction = rejected / max(accepted + rejected, 1)
    score, parts = data_quality_score(reject_fraction, reference_reject_fraction, noise_ratio, missing, parameters)
    return DataQuality(score, parts, reject_fraction)


def _median(values: list[int]) -> float:
    """``float(np.median(values))`` of integers (the mean of the two middle ones of an even count)."""
    ordered = sorted(values)
    half = len(ordered) // 2
    return float(ordered[half]) if len(ordered) % 2 else (ordered[half - 1] + ordered[half]) / 2
