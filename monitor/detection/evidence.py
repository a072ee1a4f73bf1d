"""What a committed bin says: its assessment, the evidence an alert carries and the row of ``bins.parquet``.

The detector's commit of a bin (:mod:`monitor.detection.detector`) computes one
:class:`BinAssessment`; :func:`evidence` turns it into the JSON-ready numbers behind an alert
(``alerts.jsonl``, percent where a change) and :func:`bin_record` into the bin's row of the
bins frame the report plots.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from monitor.detection.bins import BinAccumulator
from monitor.detection.cause import Diagnosis, debonded_fraction
from monitor.detection.deviations import PooledBin, stiffness_change
from monitor.detection.drift import DriftState, DriftStep
from monitor.detection.hysteresis import LEVELS
from monitor.detection.observables import OBSERVABLES
from monitor.detection.quality import DataQuality

__all__ = ["BinAssessment", "evidence", "bin_record", "bins_frame"]

#: Names of the operating variables, in the order of :attr:`BinAccumulator.ranges`.
_OPERATING = ("amplitude_mm", "frequency_Hz", "temperature_C")
#: The times of a bin's row.
_TIMES = ("bin_start", "t_first", "t_last")
#: The keys of a bin's row for each observable, in the order of the row.
_OBSERVABLE_KEYS = tuple(tuple(key.format(name) for key in ("dev_{}", "dev_{}_se", "baseline_{}_sd", "baseline_{}",
                                                            "measured_{}", "ewma_{}", "ewma_{}_se"))
                         for name in OBSERVABLES)


@dataclass(frozen=True)
class BinAssessment:
    """Everything the commit of one bin found.

    Attributes
    ----------
    belt_id : str
    sums : BinAccumulator
        The bin's sums.
    bin_start_ns, t_first, t_last : int
        Start of the bin; first window (or reject) start and last end, ns (the bin's start when
        it holds neither).
    pooled : PooledBin or None
        The bin's pooled deviation (None without usable windows).
    step : DriftStep or None
        What the bin contributed to the drift (None without usable windows).
    drift : DriftState
        The drift after the bin.
    diagnosis : Diagnosis or None
        The cause judged at this bin (None when none was judged).
    drift_risk, isolation_risk, risk : float
        The CUSUM's risk, the mean isolation risk of the usable windows, and their fusion.
    quality : DataQuality
    out_of_domain_fraction : float
        Share of the valid windows outside the baseline's domain.
    share : float
        Mean rubber share of the usable windows' static stiffness (NaN without any).
    condition_level, level : int
        Level of the condition channel, and the alert level (the highest of the three
        channels), indices into :data:`monitor.detection.hysteresis.LEVELS`.
    cause : str or None
        The alert's cause (None at level ``ok``).
    """

    belt_id: str
    sums: BinAccumulator
    bin_start_ns: int
    t_first: int
    t_last: int
    pooled: PooledBin | None
    step: DriftStep | None
    drift: DriftState
    diagnosis: Diagnosis | None
    drift_risk: float
    isolation_risk: float
    risk: float
    quality: DataQuality
    out_of_domain_fraction: float
    share: float
    condition_level: int
    level: int
    cause: str | None


def evidence(a: BinAssessment, baseline_kind: str) -> dict:
    """JSON-ready numbers behind the bin's alert state (percent where a change).

    Parameters
    ----------
    a : BinAssessment
    baseline_kind : str
        :attr:`monitor.detection.baseline.Baseline.kind` of the belt's baseline.

    Returns
    -------
    dict
        Risks, CUSUM sums, data quality and its parts, out-of-domain fraction, counts and the
        baseline's kind; the EWMA trend once the drift has bins; the bin's own changes when it
        had usable windows; the change since the CUSUM left zero and the reason for its cause
        when a cause was judged (with the rubber's stiffness loss for a degumming); the
        operating range of the valid windows.
    """
    drift, step, diagnosis, acc, quality = a.drift, a.step, a.diagnosis, a.sums, a.quality
    ev = {"risk": round(a.risk, 4), "drift_risk": round(a.drift_risk, 4), "isolation_risk": round(a.isolation_risk, 4),
          "cusum_softening": round(drift.softening, 3), "cusum_stiffening": round(drift.stiffening, 3),
          "data_quality": {"score": round(quality.score, 3), **{k: round(v, 3) for k, v in quality.parts.items()},
                           "reject_fraction": round(quality.reject_fraction, 3)},
          "out_of_domain_fraction": round(a.out_of_domain_fraction, 3), "n_windows": acc.accepted,
          "n_rejects": acc.rejected, "baseline": baseline_kind}
    if drift.n_bins:
        trend, trend_se = stiffness_change(np.asarray(drift.ewma), np.asarray(drift.ewma_covariance).reshape(3, 3)
                                           + 1e-18 * np.eye(3))
        ev["trend_stiffness_change_percent"] = round(100 * float(trend), 4)
        ev["trend_stiffness_change_se_percent"] = round(100 * float(trend_se), 4)
    if step is not None:
        ev["bin_stiffness_change_percent"] = round(100 * step.stiffness_change, 4)
        ev["bin_stiffness_change_se_percent"] = round(100 * step.stiffness_change_se, 4)
        ev["bin_loss_factor_change_percent"] = round(100 * step.loss_factor_change, 4)
        ev["bin_loss_factor_change_se_percent"] = round(100 * step.loss_factor_change_se, 4)
    if diagnosis is not None:
        ev.update({
            "stiffness_change_percent": round(100 * diagnosis.stiffness_change, 4),
            "stiffness_change_se_percent": round(100 * diagnosis.stiffness_change_se, 4),
            "loss_factor_change_percent": round(100 * diagnosis.loss_factor_change, 4),
            "loss_factor_change_se_percent": round(100 * diagnosis.loss_factor_change_se, 4),
            "change_since": drift.change.t_start, "bins_in_change": drift.change.n_bins,
            "degumming_loss_factor_ratio": round(diagnosis.degumming_ratio, 4),
            "cause_reason": diagnosis.reason, "cause_ambiguous": diagnosis.ambiguous,
        })
        share = a.share
        if diagnosis.cause == "degumming" and math.isfinite(share) and share > 0:
            ev["rubber_stiffness_loss_percent"] = round(100 * debonded_fraction(diagnosis.stiffness_change, share)[0], 3)
            if step is not None:
                d, d_se = debonded_fraction(step.stiffness_change, share, step.stiffness_change_se)
                ev["current_rubber_stiffness_loss_percent"] = round(100 * d, 3)
                ev["current_rubber_stiffness_loss_se_percent"] = round(100 * d_se, 3)
    if acc.accepted:
        ev["operating_range"] = {name: [round(acc.ranges[2 * j], 4), round(acc.ranges[2 * j + 1], 4)]
                                 for j, name in enumerate(_OPERATING) if math.isfinite(acc.ranges[2 * j])}
    return ev


def bin_record(a: BinAssessment, *, as_ns: bool = False) -> dict:
    """The bin's row of :attr:`monitor.detection.detector.DetectionResult.bins` (without ``complete``).

    Counts; per observable the pooled deviation with its se, the baseline's sd, value and the
    measured value (NaN without usable windows), and the EWMA with its se; the bin's stiffness
    and loss-factor change, ``z`` and rubber share; CUSUM sums, risks, data quality and its
    parts, fractions, the condition and alert levels and the cause. The times (``bin_start``,
    ``t_first``, ``t_last``) are pandas timestamps, or integer ns with ``as_ns`` (for
    :func:`bins_frame`, which makes them timestamps a column at a time).
    """
    acc, pooled, step, drift, quality = a.sums, a.pooled, a.step, a.drift, a.quality
    times = (a.bin_start_ns, a.t_first, a.t_last) if as_ns else (pd.Timestamp(t, tz="UTC") for t in
                                                                  (a.bin_start_ns, a.t_first, a.t_last))
    rec = {"belt_id": a.belt_id, **dict(zip(_TIMES, times)),
           "n_windows": acc.accepted, "n_rejects": acc.rejected, "n_out_of_domain": acc.out_of_domain}
    n = acc.deviations.n_windows
    if pooled is not None:
        residual = pooled.residual.tolist()
        total, base = np.diagonal(pooled.covariance).tolist(), np.diagonal(pooled.baseline_covariance).tolist()
    for j, keys in enumerate(_OBSERVABLE_KEYS):
        dev, dev_se, base_sd, base_value, measured, ewma, ewma_se = keys
        if pooled is not None:
            rec[dev] = residual[j]
            rec[dev_se] = math.sqrt(total[j])
            rec[base_sd] = math.sqrt(base[j])
            rec[base_value] = math.exp(acc.baseline_log_sum[j] / n)
            rec[measured] = math.exp(acc.baseline_log_sum[j] / n + residual[j])
        else:
            rec[dev] = rec[dev_se] = rec[base_sd] = rec[base_value] = rec[measured] = np.nan
        rec[ewma] = drift.ewma[j]
        rec[ewma_se] = math.sqrt(max(drift.ewma_covariance[4 * j], 0.0))
    rec.update({
        "stiffness_change": step.stiffness_change if step else np.nan,
        "stiffness_change_se": step.stiffness_change_se if step else np.nan,
        "loss_factor_change": step.loss_factor_change if step else np.nan,
        "loss_factor_change_se": step.loss_factor_change_se if step else np.nan,
        "z": step.z if step else np.nan,
        "rubber_share": a.share,
        "cusum_softening": drift.softening, "cusum_stiffening": drift.stiffening,
        "drift_risk": a.drift_risk, "isolation_risk": a.isolation_risk, "risk": a.risk,
        "data_quality": quality.score, "dq_rejects": quality.parts.get("rejects", np.nan),
        "dq_noise": quality.parts.get("noise", np.nan), "dq_gaps": quality.parts.get("gaps", np.nan),
        "reject_fraction": quality.reject_fraction,
        "out_of_domain_fraction": a.out_of_domain_fraction, "condition_level": LEVELS[a.condition_level],
        "alert_level": LEVELS[a.level], "cause": a.cause,
    })
    return rec


def bins_frame(records: list[dict]) -> pd.DataFrame:
    """The bins frame of rows :func:`bin_record` made with ``as_ns`` (times made timestamps, UTC, ns)."""
    frame = pd.DataFrame(records)
    for name in _TIMES:
        if name in frame.columns:
            frame[name] = pd.to_datetime(frame[name], unit="ns", utc=True)
    return frame
