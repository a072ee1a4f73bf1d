"""Degumming detection: threshold and isolation-forest detectors, risk, alert levels, causes.

Per belt, in time order, each evidence bin (:mod:`monitor.detection.drift`) goes through:

1. **Threshold detector** on the tracked drift: the CUSUM sum ``S`` (the larger side) is turned
   into a drift risk by a piecewise-linear map through ``(0, 0)``, ``(h_watch, 0.25)``,
   ``(h_warning, 0.5)``, ``(h_alarm, 0.75)``, ``(2 h_alarm, 1)``, defaults ``h = 4, 5, 7``.
   For a one-sided CUSUM with ``k = 1`` the mean number of healthy bins between false
   crossings (Siegmund's approximation, ``(e^(2kb) - 2kb - 1)/(2k^2)``, ``b = h + 1.166``) is
   about 1.5e4, 1.1e5 and 6e6: with hourly bins a false watch every ~1.7 years per side, a
   false warning every ~13 years, a false alarm never. A clipped bin adds at most
   ``clip - k = 3``, so no single bin raises an alert.
2. **Isolation forest** (scikit-learn, ``random_state`` fixed) trained on the standardised
   out-of-fold deviations of the commissioning windows, stored in the baseline: a window's
   isolation risk is 0 while its anomaly score stays below the 99th percentile of the
   commissioning scores and rises to 1 at their maximum (:class:`IsolationScorer`); the
   bin's isolation risk is the mean over its windows. It reacts to anything
   unlike commissioning (in any direction), but knows nothing of uncertainty or persistence,
   so it may raise a ``watch`` alone and only corroborates the drift detector beyond that.
3. **Fusion**: ``risk = 1 - (1 - r_drift)(1 - w r_iso)``, ``w = 0.3``.
4. **Alert level with hysteresis** (:func:`step_level`): an alert is raised when the risk
   reaches the watch threshold (0.25) after ``persist_enter`` consecutive bins (2) at or above
   the watch's exit threshold (0.15), at the level the risk then reaches (entry thresholds
   0.25, 0.5, 0.75); a raised alert escalates when the risk reaches a higher threshold
   (``persist_escalate``, 1 bin). A level is left only after ``persist_leave`` consecutive
   bins (3) below a lower exit threshold (0.15, 0.4, 0.65). A single bad bin cannot raise an
   alert, and a noisy risk near a threshold does not flap.
5. **Cause** (:func:`classify_cause`), from the change evidence since the CUSUM left zero:

   =============== ======================================================================
   cause           signature (whole-belt quantities, PHYSICS.md section 5)
   =============== ======================================================================
   degumming       static and dynamic stiffness fall together (by the rubber's share of
                   the debonded fraction, about 0.62 d) **and** the loss factor ``a1/b1``
                   rises by at least what a degumming with unchanged damping (``g = 0``)
                   causes at the change's operating points: 0.70 to 1.00 times the
                   stiffness loss over the laws' domain (lowest at f 0.12 Hz, M 0.75 mm),
                   computed from the baseline and the belt's cords
                   (:func:`monitor.detection.deviations.degumming_loss_factor_ratio`); ``g = 1`` gives
                   1.1 to 1.6 times
   calibration     stiffnesses and damping scaled alike (a load-cell gain scales the whole
                   force): stiffness up or down, loss factor unchanged
   data_quality    the change coincides with bad data (many rejects, noise well above the
                   commissioning level, gaps), or a data-quality alert on its own
   out_of_domain   operation outside the baseline's domain (such windows feed no drift;
                   an alert of its own when they dominate)
   unexplained     a significant change that fits neither signature (e.g. the loss factor
                   falls, or rises together with a stiffening)
   =============== ======================================================================

   Why on the whole belt: a gain error scales ``a0, a1, b1`` alike, but the cords' known
   share is subtracted exactly before the rubber is identified, so the *rubber* observables
   move by different multiples of the gain (q0 by ~1.6x, E'' by ~2.8x at table level) and
   would mimic a change of material. A softening is called ``calibration`` only when the
   loss-factor change is significantly below what any degumming would produce and
   consistent with zero, and that degumming minimum itself lies significantly above zero
   (early in a change, when the stiffness has fallen by a few hundredths of a percent, the
   two signatures differ by less than the loss factor's noise); when the data cannot tell, it
   is called ``degumming`` (flagged ambiguous), because missing a degumming costs more than an
   inspection.

Two more channels have their own hysteresis: data quality (score from the excess reject
fraction, the force-noise ratio to commissioning and the fraction of missing bins; up to
``warning``) and domain (fraction of windows outside the baseline's domain; up to ``watch``).
A window's ``alert_level`` is the highest of the three; its ``cause`` is that channel's.

:class:`Detector` runs it all over windows and rejects frames, one belt at a time, and keeps a
:class:`DetectorState` (small frozen values, JSON via ``to_dict``/``from_dict``) so that a run
can be resumed. Resumption is exact when runs are split at bin boundaries (e.g. daily runs at
00:00 UTC with hourly bins); each run closes its last bin.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pandas as pd

from monitor.detection.alerts import Alert
from monitor.detection.baseline import PAPER_CAUTION, PaperBaseline
from monitor.detection.deviations import (
    MEAN_CONTRASTS,
    OBSERVABLES,
    DeviationSums,
    compute_deviations,
    degumming_loss_factor_ratio,
    loss_factor_change,
    signature_contrasts,
    stiffness_change,
)
from monitor.detection.drift import DriftParameters, DriftState, update_drift
from monitor.errors import ConfigError, InputDataError
from monitor.times import iso_utc, times_ns

__all__ = [
    "LEVELS",
    "CAUSES",
    "Hysteresis",
    "LevelState",
    "step_level",
    "ThresholdDetector",
    "IsolationScorer",
    "fuse_risk",
    "CauseRule",
    "Diagnosis",
    "classify_cause",
    "DataQualityParameters",
    "data_quality_score",
    "BinCounts",
    "BinAccumulator",
    "DetectionParameters",
    "BeltState",
    "DetectorState",
    "DetectionResult",
    "Detector",
    "DETECTION_COLUMNS",
    "STATE_SCHEMA_VERSION",
]

#: Alert levels, in increasing severity.
LEVELS = ("ok", "watch", "warning", "alarm")
#: Causes an alert can carry, and what each means.
CAUSES = {
    "degumming": "stiffness loss with a rising loss factor: rubber losing its bond to the cords",
    "calibration": "stiffness and damping scaled alike, loss factor unchanged: a load-cell gain error",
    "data_quality": "rejected windows, noise above the commissioning level or gaps in the data",
    "out_of_domain": "operation outside the baseline's domain",
    "unexplained": "a significant change that fits neither the degumming nor the calibration signature",
}
#: Columns :meth:`Detector.update` adds to the windows (``windows.parquet`` with detection).
DETECTION_COLUMNS: tuple[str, ...] = (
    *(f"dev_{name}{suffix}" for name in OBSERVABLES for suffix in ("", "_se")),
    "stiffness_change", "stiffness_change_se", "loss_factor_change", "loss_factor_change_se",
    "in_baseline_domain", "isolation_risk", "risk", "alert_level", "cause",
)
#: Version of the detector state JSON (2: the degumming ratio kept with bins and change evidence).
STATE_SCHEMA_VERSION = 2


@dataclass(frozen=True)
class Hysteresis:
    """Entry and exit thresholds of alert levels 1..n, with persistence.

    Parameters
    ----------
    enter : tuple of float
        Score at or above which level ``i + 1`` may be entered (increasing).
    leave : tuple of float
        Score below which level ``i + 1`` may be left (each below its entry threshold).
    persist_enter : int
        An alert is raised from ``ok`` only after this many consecutive bins at or above the
        lowest *exit* threshold (the evidence has been building), the last of them at or
        above the lowest entry threshold; it is raised at the level the score then reaches
        (held for ``persist_escalate`` bins).
    persist_leave : int
        Consecutive bins below the exit threshold before the level is left.
    persist_escalate : int
        Consecutive bins at or above a higher entry threshold before a raised alert
        escalates to it.
    """

    enter: tuple[float, ...] = (0.25, 0.5, 0.75)
    leave: tuple[float, ...] = (0.15, 0.4, 0.65)
    persist_enter: int = 2
    persist_leave: int = 3
    persist_escalate: int = 1

    def __post_init__(self) -> None:
        if len(self.enter) != len(self.leave) or not 1 <= len(self.enter) <= 3:
            raise ValueError("enter and leave need one threshold per level (1 to 3 levels)")
        if any(b <= a for a, b in zip(self.enter, self.enter[1:])):
            raise ValueError("entry thresholds must increase")
        if any(lv >= en for lv, en in zip(self.leave, self.enter)):
            raise ValueError("each exit threshold must lie below its entry threshold")
        if min(self.persist_enter, self.persist_leave, self.persist_escalate) < 1:
            raise ValueError("persistence must be at least one bin")

    @property
    def max_level(self) -> int:
        """Highest level this channel can reach."""
        return len(self.enter)


@dataclass(frozen=True)
class LevelState:
    """Current level of one channel and its persistence counters.

    Attributes
    ----------
    level : int
        Index into :data:`LEVELS`.
    enter_counts : tuple of int
        Consecutive bins at or above each entry threshold.
    leave_count : int
        Consecutive bins below the exit threshold of the current level.
    armed_count : int
        Consecutive bins at or above the lowest exit threshold.
    """

    level: int = 0
    enter_counts: tuple[int, ...] = ()
    leave_count: int = 0
    armed_count: int = 0


def step_level(state: LevelState, score: float, hysteresis: Hysteresis) -> LevelState:
    """Advance one channel by one bin.

    Parameters
    ----------
    state : LevelState
    score : float
        The bin's risk (or data-quality or domain score).
    hysteresis : Hysteresis

    Returns
    -------
    LevelState
    """
    n = hysteresis.max_level
    previous = state.enter_counts or (0,) * n
    counts = tuple(c + 1 if score >= hysteresis.enter[i] else 0 for i, c in enumerate(previous))
    armed = state.armed_count + 1 if score >= hysteresis.leave[0] else 0
    level, leave = state.level, 0
    persistent = level > 0 or armed >= hysteresis.persist_enter
    risen = max([i + 1 for i in range(n) if counts[i] >= hysteresis.persist_escalate], default=0) if persistent else 0
    if risen > level:
        level = risen
    elif level > 0 and score < hysteresis.leave[level - 1]:
        leave = state.leave_count + 1
        if leave >= hysteresis.persist_leave:
            level = max([i + 1 for i in range(level - 1) if score >= hysteresis.leave[i]], default=0)
            leave = 0
    return LevelState(level, counts, leave, armed)


@dataclass(frozen=True)
class ThresholdDetector:
    """CUSUM thresholds of the watch, warning and alarm levels, in standard deviations."""

    thresholds: tuple[float, float, float] = (4.0, 5.0, 7.0)

    def __post_init__(self) -> None:
        h = self.thresholds
        if len(h) != 3 or not 0 < h[0] < h[1] < h[2]:
            raise ValueError("thresholds must be three increasing positive numbers")

    def risk(self, cusum: float) -> float:
        """Drift risk of a CUSUM sum (piecewise linear, see the module docstring)."""
        h1, h2, h3 = self.thresholds
        return float(np.interp(cusum, [0.0, h1, h2, h3, 2 * h3], [0.0, 0.25, 0.5, 0.75, 1.0]))


class IsolationScorer:
    """Isolation forest on standardised deviations, scored as a risk in [0, 1].

    The risk of a point is where its anomaly score ``a = -score_samples`` falls among the
    training scores: ``(F(a) - q) / (1 - q)`` clipped to [0, 1], with ``F`` the empirical
    distribution of the training scores (interpolated, 1 beyond their maximum) and ``q`` the
    quantile below which nothing counts. So a window as isolated as the most isolated
    ``1 - q`` of commissioning windows starts to count, and one more isolated than any
    commissioning window counts fully. (With three features, a deviation along a single one
    is isolated slowly; the forest sees joint changes, such as both stiffnesses falling,
    far better.)

    Parameters
    ----------
    n_estimators : int
    random_state : int
        Fixed, so that refitting on the stored commissioning deviations gives the same forest.
    quantile : float
        ``q``.

    Attributes
    ----------
    forest_ : sklearn.ensemble.IsolationForest
    training_scores_ : ndarray
        Sorted anomaly scores of the training data.
    """

    def __init__(self, n_estimators: int = 200, random_state: int = 0, quantile: float = 0.99):
        self.n_estimators = n_estimators
        self.random_state = random_state
        self.quantile = quantile

    def fit(self, features) -> "IsolationScorer":
        """Fit on training features, (m, 3)."""
        from sklearn.ensemble import IsolationForest

        X = np.asarray(features, dtype=float)
        if X.ndim != 2 or X.shape[0] < 8:
            raise InputDataError("the isolation forest needs at least 8 commissioning deviations")
        self.forest_ = IsolationForest(n_estimators=self.n_estimators, random_state=self.random_state).fit(X)
        self.training_scores_ = np.sort(-self.forest_.score_samples(X))
        return self

    def risk(self, features) -> np.ndarray:
        """Risk of each row of ``features`` (see the class docstring)."""
        if not hasattr(self, "forest_"):
            from monitor.errors import NotFittedError

            raise NotFittedError("IsolationScorer is not fitted")
        X = np.asarray(features, dtype=float)
        if X.shape[0] == 0:
            return np.zeros(0)
        a = -self.forest_.score_samples(X)
        ref = self.training_scores_
        cdf = np.interp(a, ref, np.arange(1, ref.size + 1) / ref.size, left=0.0, right=1.0)
        return np.clip((cdf - self.quantile) / (1.0 - self.quantile), 0.0, 1.0)


def fuse_risk(drift_risk: float, isolation_risk: float, isolation_weight: float) -> float:
    """``1 - (1 - drift_risk)(1 - isolation_weight * isolation_risk)``."""
    return float(1.0 - (1.0 - drift_risk) * (1.0 - isolation_weight * isolation_risk))


@dataclass(frozen=True)
class CauseRule:
    """Parameters of :func:`classify_cause`.

    Parameters
    ----------
    degumming_ratio_margin : float
        Fraction of the loss-factor rise a degumming with unchanged damping causes (the ratio
        passed to :func:`classify_cause`) that a softening must show to count as degumming. The
        ratio is first order in the loss; at a 5 % loss the exact rise is up to 2.5 % lower, and
        the detector's stiffness change weighs the static and dynamic stiffness by their
        uncertainty rather than equally (they fall by up to 3 % differently): 0.9 covers both.
    significance : float
        Standard errors by which the loss-factor change must fall short of the degumming
        minimum for degumming to be ruled out; and by which that minimum must lie above zero
        (the gain error's loss-factor change) for the two to be told apart at all.
    consistency : float
        Standard errors within which a loss-factor change counts as zero (large, because the
        test is repeated at every bin of an alert and ``unexplained`` should need clear
        evidence).
    data_quality_limit : float
        Mean data-quality score of the change above which the cause is ``data_quality``.
    independent_bins : int
        Most bins whose baseline errors are trusted to average out. The baseline's errors
        are not independent from bin to bin (similar operating points recur, and its error
        varies over the domain), so the change estimate is given at least the spread over
        this many bins as uncertainty, besides the baseline's level uncertainty.
    """

    degumming_ratio_margin: float = 0.9
    significance: float = 2.0
    consistency: float = 4.0
    data_quality_limit: float = 0.4
    independent_bins: int = 24


@dataclass(frozen=True)
class Diagnosis:
    """A cause with the numbers behind it (log units; ``degumming_ratio`` as passed to :func:`classify_cause`)."""

    cause: str
    ambiguous: bool
    stiffness_change: float
    stiffness_change_se: float
    loss_factor_change: float
    loss_factor_change_se: float
    degumming_ratio: float
    reason: str


def classify_cause(change, covariance, direction: str, mean_data_quality: float, rule: CauseRule, *,
                   degumming_ratio: float) -> Diagnosis:
    """Name the cause of a change (see the table in the module docstring).

    Parameters
    ----------
    change : ndarray, (2,)
        Mean stiffness change and loss-factor change since the change began (log units).
    covariance : ndarray, (2, 2)
        Their covariance, including the baseline's level uncertainty (which no averaging
        removes).
    direction : str
        ``"softening"`` or ``"stiffening"``.
    mean_data_quality : float
        Mean data-quality score over the change.
    rule : CauseRule
    degumming_ratio : float
        Rise of the log loss factor per unit log stiffness loss that a degumming with
        unchanged damping causes at the change's operating points
        (:func:`monitor.detection.deviations.degumming_loss_factor_ratio`, averaged as
        :attr:`monitor.detection.drift.ChangeEvidence.degumming_ratio`); any ``g > 0`` raises it.

    Returns
    -------
    Diagnosis
    """
    s, t = (float(v) for v in change)
    s_se, t_se = (float(v) for v in np.sqrt(np.diag(covariance)))
    numbers = (s, s_se, t, t_se, float(degumming_ratio))
    pct = f"stiffness {100 * s:+.3f} % (se {100 * s_se:.3f}), loss factor {100 * t:+.3f} % (se {100 * t_se:.3f})"
    if mean_data_quality >= rule.data_quality_limit:
        return Diagnosis("data_quality", False, *numbers, f"{pct}; the change coincides with bad data "
                         f"(mean data-quality score {mean_data_quality:.2f})")
    zero_like = abs(t) <= rule.consistency * t_se
    if direction == "softening":
        expected = rule.degumming_ratio_margin * degumming_ratio * abs(s)
        # a gain error predicts t = 0, degumming t >= expected: they can be told apart only when
        # expected lies `significance` standard errors above zero; a t below both is no evidence
        # for either while they cannot
        distinguishable = expected >= rule.significance * t_se
        degumming_possible = t >= expected - rule.significance * t_se or (zero_like and not distinguishable)
        if degumming_possible:
            return Diagnosis("degumming", zero_like, *numbers,
                             f"{pct}; softening with the loss factor up by at least {100 * expected:.3f} %, as a degumming "
                             f"implies at these operating points ({degumming_ratio:.2f} x the stiffness loss, less a margin)"
                             + ("; a gain error cannot be ruled out yet" if zero_like else ""))
        if zero_like:
            return Diagnosis("calibration", False, *numbers,
                             f"{pct}; softening with an unchanged loss factor: the force reads low (load-cell gain)")
        return Diagnosis("unexplained", False, *numbers, f"{pct}; the loss factor moved in neither signature's way")
    if zero_like:
        return Diagnosis("calibration", False, *numbers,
                         f"{pct}; stiffening with an unchanged loss factor: the force reads high (load-cell gain)")
    return Diagnosis("unexplained", False, *numbers, f"{pct}; a stiffening with a changed loss factor fits no signature")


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
    lo, hi = lo_hi
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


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
        parts["noise"] = _ramp(math.log(noise_ratio), tuple(math.log(v) for v in parameters.noise_ratio))
    if missing_fraction is not None:
        parts["gaps"] = _ramp(missing_fraction, parameters.missing_fraction)
    return max(parts.values()), parts


@dataclass(frozen=True)
class DetectionParameters:
    """Every setting of the detector (recorded in its state, so a resumed run uses the same)."""

    drift: DriftParameters = field(default_factory=DriftParameters)
    threshold: ThresholdDetector = field(default_factory=ThresholdDetector)
    condition: Hysteresis = field(default_factory=Hysteresis)
    data_quality: Hysteresis = field(default_factory=lambda: Hysteresis((0.4, 0.7), (0.25, 0.55), 3, 3, 3))
    domain: Hysteresis = field(default_factory=lambda: Hysteresis((0.5,), (0.3,), 2, 3))
    isolation_weight: float = 0.3
    isolation_estimators: int = 200
    isolation_random_state: int = 0
    cause: CauseRule = field(default_factory=CauseRule)
    quality: DataQualityParameters = field(default_factory=DataQualityParameters)

    def to_dict(self) -> dict:
        """Plain data (JSON-normalised, so that it compares equal after a round trip)."""
        return json.loads(json.dumps(asdict(self)))


@dataclass(frozen=True)
class BinCounts:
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


_NO_RANGE = (math.inf, -math.inf) * 3


@dataclass(frozen=True)
class BinAccumulator:
    """Additive sums of the bin being filled (windows and rejects may arrive in several batches).

    Attributes
    ----------
    bin : int
        ``floor(t / bin_s)``.
    deviations : DeviationSums
        Of the usable windows (valid, inside the baseline's domain).
    accepted, rejected, out_of_domain : int
        Valid windows; rejects (including windows the detector could not use); valid windows
        outside the domain.
    isolation_sum : float
        Sum of the usable windows' isolation risk.
    share_sum : float
    share_count : int
        Sum and count of the usable windows' rubber share of the static stiffness.
    log_noise_sum : float
    noise_count : int
        Sum and count of ``log(force residual / commissioning noise)`` over valid windows.
    t_first, t_last : int or None
        Earliest window start and latest window end, ns.
    ranges : tuple of 6 float
        Min and max of ``M``, ``f``, ``T`` over valid windows.
    baseline_log_sum : tuple of 3 float
        Sum of the usable windows' baseline predictions (logs), for the report.
    degumming_ratio_sum : float
        Sum over the usable windows of the loss-factor rise per unit stiffness loss a degumming
        with unchanged damping causes at their operating points.
    """

    bin: int
    deviations: DeviationSums = field(default_factory=DeviationSums)
    accepted: int = 0
    rejected: int = 0
    out_of_domain: int = 0
    isolation_sum: float = 0.0
    share_sum: float = 0.0
    share_count: int = 0
    log_noise_sum: float = 0.0
    noise_count: int = 0
    t_first: int | None = None
    t_last: int | None = None
    ranges: tuple[float, ...] = _NO_RANGE
    baseline_log_sum: tuple[float, ...] = (0.0, 0.0, 0.0)
    degumming_ratio_sum: float = 0.0

    @property
    def degumming_ratio(self) -> float:
        """Mean degumming ratio of the usable windows (NaN without any)."""
        n = self.deviations.n_windows
        return self.degumming_ratio_sum / n if n else float("nan")

    def added(self, batch: "_BinBatch") -> "BinAccumulator":
        """With one batch's windows and rejects of this bin."""
        u = batch.usable
        deviations = self.deviations.added(batch.residual[u], batch.window_cov[u], batch.baseline_cov[u],
                                           batch.t0[u] / 1e9, batch.t1[u] / 1e9)
        ranges = list(self.ranges)
        for j, values in enumerate(batch.operating):
            v = values[np.isfinite(values)]
            if v.size:
                ranges[2 * j] = min(ranges[2 * j], float(v.min()))
                ranges[2 * j + 1] = max(ranges[2 * j + 1], float(v.max()))
        times0 = np.concatenate([batch.t0, batch.r0])
        times1 = np.concatenate([batch.t1, batch.r1])
        share = batch.share[u]
        share = share[np.isfinite(share)]
        return BinAccumulator(
            self.bin, deviations,
            self.accepted + int(batch.valid.sum()),
            self.rejected + int(batch.r0.size) + int((~batch.valid).sum()),
            self.out_of_domain + int((batch.valid & ~batch.in_domain).sum()),
            self.isolation_sum + float(batch.isolation[u].sum()),
            self.share_sum + float(share.sum()), self.share_count + int(share.size),
            self.log_noise_sum + float(batch.log_noise.sum()), self.noise_count + int(batch.log_noise.size),
            _min_opt(self.t_first, int(times0.min()) if times0.size else None),
            _max_opt(self.t_last, int(times1.max()) if times1.size else None),
            tuple(ranges),
            tuple((np.asarray(self.baseline_log_sum) + batch.baseline_log[u].sum(axis=0)).tolist()),
            self.degumming_ratio_sum + float(batch.degumming_ratio[u].sum()),
        )

    def to_dict(self) -> dict:
        """Plain data (infinite range ends as None)."""
        return {"bin": self.bin, "deviations": self.deviations.to_dict(), "accepted": self.accepted,
                "rejected": self.rejected, "out_of_domain": self.out_of_domain, "isolation_sum": self.isolation_sum,
                "share_sum": self.share_sum, "share_count": self.share_count, "log_noise_sum": self.log_noise_sum,
                "noise_count": self.noise_count, "t_first": self.t_first, "t_last": self.t_last,
                "ranges": [v if math.isfinite(v) else None for v in self.ranges],
                "baseline_log_sum": list(self.baseline_log_sum), "degumming_ratio_sum": self.degumming_ratio_sum}

    @classmethod
    def from_dict(cls, data: dict) -> "BinAccumulator":
        """Inverse of :meth:`to_dict`."""
        ranges = tuple(float(v) if v is not None else _NO_RANGE[i] for i, v in enumerate(data["ranges"]))
        return cls(int(data["bin"]), DeviationSums.from_dict(data["deviations"]), int(data["accepted"]),
                   int(data["rejected"]), int(data["out_of_domain"]), float(data["isolation_sum"]),
                   float(data["share_sum"]), int(data["share_count"]), float(data["log_noise_sum"]),
                   int(data["noise_count"]), data["t_first"], data["t_last"], ranges,
                   tuple(map(float, data["baseline_log_sum"])), float(data["degumming_ratio_sum"]))


def _min_opt(a, b):
    return b if a is None else a if b is None else min(a, b)


def _max_opt(a, b):
    return b if a is None else a if b is None else max(a, b)


@dataclass(frozen=True)
class _BinBatch:
    """One batch's windows (arrays) and rejects (times) of one bin."""

    residual: np.ndarray
    window_cov: np.ndarray
    baseline_cov: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    usable: np.ndarray
    valid: np.ndarray
    in_domain: np.ndarray
    isolation: np.ndarray
    share: np.ndarray
    log_noise: np.ndarray
    operating: tuple
    r0: np.ndarray
    r1: np.ndarray
    baseline_log: np.ndarray
    degumming_ratio: np.ndarray

    @classmethod
    def rejects_only(cls, r0: np.ndarray, r1: np.ndarray) -> "_BinBatch":
        """A bin of this batch with rejects (start and end times, ns) and no windows."""
        none = np.zeros(0)
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), none, none, np.zeros(0, bool),
                   np.zeros(0, bool), np.zeros(0, bool), none, none, none, (none,) * 3, r0, r1, np.zeros((0, 3)), none)


@dataclass(frozen=True)
class BeltState:
    """Everything the detector remembers of one belt between bins and runs.

    Attributes
    ----------
    drift : DriftState
    condition, data_quality, domain : LevelState
        The three channels, as of the last completed bin.
    cause : str or None
        Current cause of the condition channel.
    episode : Alert or None
        The open alert episode.
    first_bin, last_bin : int or None
        Indices (``floor(t / bin_s)``) of the first and the last completed bin.
    recent : tuple of BinCounts
        The last ``history_bins`` completed bins with data, with their counts.
    open_bin : BinAccumulator or None
        The bin still being filled; it is completed when data of a later bin arrives.
    """

    drift: DriftState = field(default_factory=DriftState)
    condition: LevelState = field(default_factory=LevelState)
    data_quality: LevelState = field(default_factory=LevelState)
    domain: LevelState = field(default_factory=LevelState)
    cause: str | None = None
    episode: Alert | None = None
    first_bin: int | None = None
    last_bin: int | None = None
    recent: tuple = ()
    open_bin: BinAccumulator | None = None

    def to_dict(self) -> dict:
        """Plain data."""
        return {"drift": self.drift.to_dict(),
                **{name: asdict(getattr(self, name)) for name in ("condition", "data_quality", "domain")},
                "cause": self.cause, "episode": None if self.episode is None else self.episode.to_record(),
                "first_bin": self.first_bin, "last_bin": self.last_bin,
                "recent": [list(asdict(c).values()) for c in self.recent],
                "open_bin": None if self.open_bin is None else self.open_bin.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> "BeltState":
        """Inverse of :meth:`to_dict`."""
        def level(d):
            return LevelState(int(d["level"]), tuple(int(c) for c in d["enter_counts"]), int(d["leave_count"]),
                              int(d["armed_count"]))

        return cls(DriftState.from_dict(data["drift"]), level(data["condition"]), level(data["data_quality"]),
                   level(data["domain"]), data["cause"],
                   None if data["episode"] is None else Alert.from_record(data["episode"]),
                   data["first_bin"], data["last_bin"],
                   tuple(BinCounts(int(b), int(a), int(r), float(s), int(n)) for b, a, r, s, n in data["recent"]),
                   None if data["open_bin"] is None else BinAccumulator.from_dict(data["open_bin"]))


@dataclass(frozen=True)
class DetectorState:
    """States of all belts, with the parameters they were made with.

    Attributes
    ----------
    belts : dict
        ``{belt_id: BeltState}``.
    parameters : dict
        :meth:`DetectionParameters.to_dict` of the run that made it.
    """

    belts: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {"schema_version": STATE_SCHEMA_VERSION, "parameters": self.parameters,
                "belts": {k: v.to_dict() for k, v in sorted(self.belts.items())}}

    @classmethod
    def from_dict(cls, data: dict) -> "DetectorState":
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputDataError
            When ``data`` is not a detector state of the schema this version reads.
        """
        if not isinstance(data, dict):
            raise InputDataError(f"a detector state is a JSON object, not a {type(data).__name__}")
        if data.get("schema_version") != STATE_SCHEMA_VERSION:
            raise InputDataError(f"detector state schema {data.get('schema_version')!r}; this version reads {STATE_SCHEMA_VERSION}")
        belts, parameters = data.get("belts"), data.get("parameters")
        if not isinstance(belts, dict) or not isinstance(parameters, dict):
            raise InputDataError("detector state lacks its 'belts' and 'parameters' objects")
        try:
            return cls({str(k): BeltState.from_dict(v) for k, v in belts.items()}, dict(parameters))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputDataError(f"detector state is incomplete or malformed ({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class DetectionResult:
    """What detection produced.

    Attributes
    ----------
    windows : DataFrame or None
        The input windows with ``risk``, ``alert_level``, ``cause``, the deviation of each
        observable (``dev_<observable>`` and ``_se``, log units), ``stiffness_change``,
        ``loss_factor_change`` (with ``_se``), ``in_baseline_domain`` and ``isolation_risk``
        (from :meth:`Detector.process`; None from :meth:`Detector.finish`, since
        :meth:`Detector.update` returned them batch by batch).
    rejects : DataFrame
        Windows the detector could not use (``reason`` ``non_positive_stiffness``: a stiffness
        or the damping is not positive), removed from the windows; add them to the rejects.
    bins : DataFrame
        One row per evidence bin (what the report plots); ``complete`` is False for a bin
        still open at the end (evaluated with the data so far).
    alerts : tuple of Alert
        Episodes that ended, and those still open at the end (``open``).
    state : DetectorState
        To resume from (open bins stay open in it).
    notes : tuple of str
        Cautions (e.g. belts without a commissioning baseline).
    """

    windows: pd.DataFrame | None
    rejects: pd.DataFrame
    bins: pd.DataFrame
    alerts: tuple
    state: DetectorState
    notes: tuple


@dataclass(frozen=True)
class _Context:
    """What committing a bin needs besides the state."""

    belt_id: str
    baseline: object
    parameters: DetectionParameters
    reject_reference: float


@dataclass(frozen=True)
class _Outcome:
    risk: float
    level: int
    cause: str | None
    record: dict


def _commit(state: BeltState, acc: BinAccumulator, ctx: _Context) -> tuple[BeltState, _Outcome, list]:
    """Complete bin ``acc``: data quality, drift, risk, levels, cause, alert episodes."""
    p = ctx.parameters
    b = acc.bin
    first_bin = state.first_bin if state.first_bin is not None else b
    counts = BinCounts(b, acc.accepted, acc.rejected, acc.log_noise_sum, acc.noise_count)
    recent = (tuple(c for c in state.recent if c.bin != b) + (counts,))[-p.quality.history_bins:]
    pooled_q = recent[-p.quality.pooling_bins:]
    n_noise = sum(c.noise_count for c in pooled_q)
    noise_ratio = math.exp(sum(c.log_noise_sum for c in pooled_q) / n_noise) if n_noise else None
    missing = None
    if len(recent) >= 5:
        intervals = np.diff([c.bin for c in recent])
        expected = (recent[-1].bin - recent[0].bin) / float(np.median(intervals))
        missing = max(0.0, 1.0 - (len(recent) - 1) / expected)
    pooled_acc = sum(c.accepted for c in pooled_q)
    pooled_rej = sum(c.rejected for c in pooled_q)
    reject_fraction = pooled_rej / max(pooled_acc + pooled_rej, 1)
    dq, dq_parts = data_quality_score(reject_fraction, ctx.reject_reference, noise_ratio, missing, p.quality)
    ood_fraction = acc.out_of_domain / acc.accepted if acc.accepted else 0.0
    t_first = acc.t_first if acc.t_first is not None else int(b * p.drift.bin_s * 1e9)
    t_last = acc.t_last if acc.t_last is not None else t_first

    drift, step, pooled = state.drift, None, None
    n_usable = acc.deviations.n_windows
    if n_usable:
        pooled = acc.deviations.pooled()
        drift, step = update_drift(drift, pooled[0], pooled[1] + pooled[2], dq, iso_utc(t_first), p.drift,
                                   degumming_ratio=acc.degumming_ratio)
    iso_bin = acc.isolation_sum / n_usable if n_usable else 0.0
    drift_risk = p.threshold.risk(drift.cusum)
    risk = fuse_risk(drift_risk, iso_bin, p.isolation_weight)
    condition = step_level(state.condition, risk, p.condition)
    dq_state = step_level(state.data_quality, dq, p.data_quality)
    domain_state = step_level(state.domain, ood_fraction, p.domain)

    diagnosis = None
    if condition.level > 0 and (drift.cusum > 0 or state.cause is None):
        # a change under way is judged on its evidence; an alert held by hysteresis after the
        # CUSUM fell back to zero keeps its cause; an alert raised without a CUSUM change (by
        # the isolation forest) is judged on the bin itself
        change = drift.change
        estimate = change.estimate() if drift.cusum > 0 else None
        direction, mean_dq, ratio = drift.direction, change.mean_data_quality, change.degumming_ratio
        if estimate is None and pooled is not None:
            estimate = signature_contrasts(pooled[0], pooled[1] + pooled[2])
            direction = "softening" if step.stiffness_change <= 0 else "stiffening"
            mean_dq, ratio = dq, acc.degumming_ratio
        if estimate is not None:
            systematic = ctx.baseline.level_covariance + ctx.baseline.spread / p.cause.independent_bins
            level_cov = MEAN_CONTRASTS @ systematic @ MEAN_CONTRASTS.T
            diagnosis = classify_cause(estimate[0], estimate[1] + level_cov, direction, mean_dq, p.cause,
                                       degumming_ratio=ratio)
    cause = diagnosis.cause if diagnosis is not None else (state.cause if condition.level > 0 else None)
    if condition.level > 0 and cause is None:
        cause = "unexplained"
    level = max(condition.level, dq_state.level, domain_state.level)
    if level == 0:
        final_cause = None
    elif condition.level == level:
        final_cause = cause
    elif dq_state.level == level:
        final_cause = "data_quality"
    else:
        final_cause = "out_of_domain"

    share = acc.share_sum / acc.share_count if acc.share_count else float("nan")
    evidence = _evidence(drift, step, diagnosis, risk, drift_risk, iso_bin, dq, dq_parts, reject_fraction,
                         ood_fraction, acc, share, ctx.baseline)
    closed = []
    episode = state.episode
    if episode is not None and (level == 0 or (LEVELS[level], final_cause) != (episode.level, episode.cause)):
        closed.append(episode.closed())
        episode = None
    if level > 0:
        if episode is None:
            episode = Alert(ctx.belt_id, LEVELS[level], final_cause, iso_utc(t_first), iso_utc(t_last), iso_utc(t_last),
                            1, risk, True, {"raised": evidence, "latest": evidence})
        else:
            episode = episode.extended(iso_utc(t_last), risk, evidence)
    new = BeltState(drift, condition, dq_state, domain_state, cause if condition.level > 0 else None, episode,
                    first_bin, b, recent, None)
    record = _bin_record(ctx.belt_id, acc, p.drift.bin_s, t_first, t_last, pooled, step, drift, drift_risk, iso_bin,
                         risk, dq, dq_parts, reject_fraction, ood_fraction, condition.level, level, final_cause, share)
    return new, _Outcome(risk, level, final_cause, record), closed


class Detector:
    """Runs detection over windows and rejects, belt by belt, in time order.

    Feed batches with :meth:`update` (each returns its windows with the detection columns),
    then call :meth:`finish` for the alerts, the bins and the state; or do both at once with
    :meth:`process`. Batches of one belt must come in time order; belts may interleave.

    A bin is completed when data of a later bin of the same belt arrives. Windows of completed
    bins get that bin's result; windows of the bin still open at the end of a batch get its
    result with the data so far (so the columns of a bin split across batches reflect what
    had arrived). :meth:`finish` evaluates the open bins the same way but keeps them open in
    the state: resuming from the state merges later data of the same bin into it, so the state
    never depends on how the data was split, and the alerts do not either when runs end at bin
    boundaries (e.g. daily runs at 00:00 UTC with hourly bins).

    Parameters
    ----------
    baselines : mapping, optional
        ``{belt_id: baseline}`` (learned, or a :class:`PaperBaseline` for that belt's cords and
        geometry); belts without one use ``default_baseline``. Only learned baselines carry
        the commissioning deviations of the isolation forest.
    parameters : DetectionParameters, optional
    state : DetectorState, optional
        From an earlier run, to resume.
    default_baseline : PaperBaseline, optional
        Default: the paper's refit laws for the ST1600 specimen (with :data:`PAPER_CAUTION`).

    Raises
    ------
    ConfigError
        When ``state`` was made with other parameters, or a learned baseline with bins of
        another width than ``parameters.drift.bin_s`` (its spread is that of its bins).
    """

    def __init__(self, baselines=None, parameters: DetectionParameters | None = None,
                 state: DetectorState | None = None, default_baseline=None):
        self.baselines = dict(baselines or {})
        self.parameters = parameters or DetectionParameters()
        self.default_baseline = default_baseline or PaperBaseline.from_paper()
        self.state = state or DetectorState(parameters=self.parameters.to_dict())
        if self.state.parameters and self.state.parameters != self.parameters.to_dict():
            raise ConfigError("the detector state was made with other detection parameters; resume with the same")
        bin_s = self.parameters.drift.bin_s
        for belt_id, baseline in sorted(self.baselines.items()):
            commissioning = getattr(baseline, "commissioning", None)
            if commissioning is not None and commissioning.bin_s != bin_s:
                raise ConfigError(
                    f"the baseline of belt {belt_id} was learned with {commissioning.bin_s:g} s bins, detection uses "
                    f"{bin_s:g} s bins: its spread would not fit the detector's bins; refit it with --bin-s {bin_s:g}")
        self._scorers: dict = {}
        self._reset_run()

    def _reset_run(self) -> None:
        self._alerts: list = []
        self._bins: list = []
        self._rejects: list = []
        self._rejects_taken = 0
        self._notes: dict = {}

    def baseline_for(self, belt_id: str):
        """The baseline used for a belt (its own, or the default); the paper's laws are noted with a caution."""
        baseline = self.baselines.get(belt_id, self.default_baseline)
        if baseline.kind == "paper":
            self._notes[belt_id] = f"belt {belt_id}: {PAPER_CAUTION}"
        return baseline

    def _scorer(self, belt_id: str):
        baseline = self.baselines.get(belt_id)
        if getattr(baseline, "isolation_training", None) is None:
            return None
        if belt_id not in self._scorers:
            p = self.parameters
            self._scorers[belt_id] = IsolationScorer(p.isolation_estimators, p.isolation_random_state).fit(baseline.isolation_training)
        return self._scorers[belt_id]

    def _context(self, belt_id: str) -> _Context:
        baseline = self.baseline_for(belt_id)
        commissioning = getattr(baseline, "commissioning", None)
        reject_ref = (commissioning.reject_fraction if commissioning is not None and commissioning.reject_fraction is not None
                      else self.parameters.quality.default_reject_fraction)
        return _Context(belt_id, baseline, self.parameters, reject_ref)

    def update(self, windows: pd.DataFrame, rejects: pd.DataFrame | None = None) -> pd.DataFrame:
        """Process one batch; return its windows with the detection columns.

        Parameters
        ----------
        windows : DataFrame
            Accepted windows (``windows.parquet`` columns), of one or several belts.
        rejects : DataFrame, optional
            ``belt_id, t_start, t_end, reason``.

        Returns
        -------
        DataFrame
            The usable windows, in time order per belt, with the detection columns.

        Raises
        ------
        InputDataError
            Missing columns, or data older than what the state has already seen.
        """
        for frame, name in ((windows, "windows"), (rejects, "rejects")):
            if frame is not None and len(frame):
                missing = [c for c in ("belt_id", "t_start", "t_end") if c not in frame.columns]
                if missing:
                    raise InputDataError(f"{name} lack column(s) {', '.join(missing)}")
        windows = windows if windows is not None and len(windows) else None
        rejects = rejects if rejects is not None and len(rejects) else None
        ids = set() if windows is None else set(windows["belt_id"].astype(str))
        ids |= set() if rejects is None else set(rejects["belt_id"].astype(str))
        out = []
        belts = dict(self.state.belts)
        for belt_id in sorted(ids):
            w = windows[windows["belt_id"].astype(str) == belt_id] if windows is not None else None
            r = rejects[rejects["belt_id"].astype(str) == belt_id] if rejects is not None else None
            state, w_out = self._update_belt(belt_id, w, r, belts.get(belt_id, BeltState()))
            belts[belt_id] = state
            if w_out is not None:
                out.append(w_out)
        self.state = DetectorState(belts, self.parameters.to_dict())
        if not out:
            return windows.iloc[0:0].copy() if windows is not None else pd.DataFrame()
        return pd.concat(out, ignore_index=True)

    def take_rejects(self) -> pd.DataFrame:
        """The windows :meth:`update` dropped since the last call (or the start of the run), as rejects.

        :meth:`update` leaves out of what it returns the windows it cannot use (reason
        ``non_positive_stiffness``: a whole-belt stiffness or the damping is not positive); a
        caller that writes rejects as it goes (the replay) takes them after each batch. They
        carry ``belt_id, t_start, t_end, reason, detail``, and ``segment`` and ``frequency_Hz``
        when the windows had them (the columns of ``rejects.parquet``). :meth:`finish` still
        returns every one of the run.
        """
        new = self._rejects[self._rejects_taken:]
        self._rejects_taken = len(self._rejects)
        return pd.concat(new, ignore_index=True) if new else _dropped_rows(pd.DataFrame())

    def finish(self) -> DetectionResult:
        """Alerts, bins and state of the run so far; open bins are evaluated, and stay open.

        Returns
        -------
        DetectionResult
            With ``windows`` None.
        """
        alerts, bins = list(self._alerts), list(self._bins)
        for belt_id, state in sorted(self.state.belts.items()):
            if state.open_bin is not None:
                provisional, outcome, closed = _commit(state, state.open_bin, self._context(belt_id))
                alerts.extend(closed)
                bins.append(dict(outcome.record, complete=False))
                state = provisional
            if state.episode is not None:
                alerts.append(state.episode)
        rejects = pd.concat(self._rejects, ignore_index=True) if self._rejects else _dropped_rows(pd.DataFrame())
        result = DetectionResult(None, rejects, pd.DataFrame(bins), tuple(alerts), self.state,
                                 tuple(self._notes[k] for k in sorted(self._notes)))
        self._reset_run()
        return result

    def process(self, windows: pd.DataFrame, rejects: pd.DataFrame | None = None) -> DetectionResult:
        """:meth:`update` with one batch, then :meth:`finish`."""
        w = self.update(windows, rejects)
        return replace(self.finish(), windows=w)

    def _update_belt(self, belt_id: str, w, r, state: BeltState):
        """One belt's batch: its bins in time order, each a contiguous slice of the sorted windows."""
        p = self.parameters
        ctx = self._context(belt_id)
        bin_ns = p.drift.bin_s * 1e9
        w = None if w is None or not len(w) else w.iloc[np.argsort(times_ns(w["t_start"]), kind="stable")]
        tw0 = times_ns(w["t_start"]) if w is not None else np.zeros(0, np.int64)
        tw1 = times_ns(w["t_end"]) if w is not None else np.zeros(0, np.int64)
        tr0 = times_ns(r["t_start"]) if r is not None else np.zeros(0, np.int64)
        tr1 = times_ns(r["t_end"]) if r is not None else np.zeros(0, np.int64)
        order = np.argsort(tr0, kind="stable")
        tr0, tr1 = tr0[order], tr1[order]
        bw = np.floor(tw0 / bin_ns).astype(np.int64)  # non-decreasing: the windows are sorted
        br = np.floor(tr0 / bin_ns).astype(np.int64)
        bins = np.unique(np.concatenate([bw, br]))
        current = state.open_bin.bin if state.open_bin is not None else (state.last_bin + 1 if state.last_bin is not None else None)
        if current is not None and bins.size and bins[0] < current:
            raise InputDataError(
                f"belt {belt_id}: data from {iso_utc(bins[0] * bin_ns)} is older than what the detector state has "
                f"already processed (its bin of {iso_utc(current * bin_ns)})")
        if w is not None:
            dev = compute_deviations(w, ctx.baseline)
            iso = np.zeros(len(w))
            scorer = self._scorer(belt_id)
            if scorer is not None and np.any(dev.usable):
                iso[dev.usable] = scorer.risk(dev.standardized[dev.usable])
            residual_N = w["force_residual_N"].to_numpy(dtype=float) if "force_residual_N" in w else np.full(len(w), np.nan)
            noise_ref = getattr(getattr(ctx.baseline, "commissioning", None), "noise_reference_N", None)
            operating = [w[c].to_numpy(dtype=float) for c in ("amplitude_mm", "frequency_Hz", "temperature_C")]
            ratio = degumming_loss_factor_ratio(dev.baseline_log_values, operating[1], ctx.baseline.belt)
        w_edges = np.searchsorted(bw, bins, side="left"), np.searchsorted(bw, bins, side="right")
        r_edges = np.searchsorted(br, bins, side="left"), np.searchsorted(br, bins, side="right")
        outcomes: dict[int, _Outcome] = {}
        for b, w_lo, w_hi, r_lo, r_hi in zip(bins.tolist(), *w_edges, *r_edges):
            rejected = tr0[r_lo:r_hi], tr1[r_lo:r_hi]
            if w_hi > w_lo:
                at = slice(w_lo, w_hi)
                valid = dev.valid[at]
                rn = residual_N[at][valid]
                rn = rn[np.isfinite(rn) & (rn > 0)]
                batch = _BinBatch(dev.residual[at], dev.window_covariance[at], dev.baseline_covariance[at],
                                  tw0[at], tw1[at], dev.usable[at], valid, dev.in_domain[at], iso[at],
                                  dev.rubber_share[at], np.log(rn / noise_ref) if noise_ref else np.zeros(0),
                                  tuple(v[at][valid] for v in operating), *rejected, dev.baseline_log_values[at],
                                  ratio[at])
            else:
                batch = _BinBatch.rejects_only(*rejected)
            if state.open_bin is not None and state.open_bin.bin != b:
                completed = state.open_bin.bin
                state, outcome, closed = _commit(state, state.open_bin, ctx)
                self._alerts.extend(closed)
                self._bins.append(dict(outcome.record, complete=True))
                outcomes[completed] = outcome
            acc = state.open_bin if state.open_bin is not None else BinAccumulator(b)
            state = replace(state, open_bin=acc.added(batch))
        if w is None:
            return state, None
        if bw[-1] == state.open_bin.bin:  # windows of the bin still open: its result with the data so far
            outcomes[state.open_bin.bin] = _commit(state, state.open_bin, ctx)[1]
        w_out = w.copy().reset_index(drop=True)
        window_bins, index = np.unique(bw, return_inverse=True)
        _add_window_columns(w_out, dev, iso, [outcomes[b] for b in window_bins.tolist()], index)
        unusable = ~dev.valid
        if np.any(unusable):
            self._rejects.append(_dropped_rows(w_out[unusable]))
            w_out = w_out[~unusable].reset_index(drop=True)
        return state, w_out


def _dropped_rows(windows: pd.DataFrame) -> pd.DataFrame:
    """Reject rows (the columns and types of ``rejects.parquet`` the windows have) for windows detection cannot use."""
    n = len(windows)
    out = {"belt_id": pd.Series(windows["belt_id"] if n else [], dtype="string")}
    if "segment" in windows:
        out["segment"] = windows["segment"].astype("int64")
    for name in ("t_start", "t_end"):
        out[name] = windows[name] if n else pd.Series([], dtype="datetime64[ns, UTC]")
    out["reason"] = pd.Series(["non_positive_stiffness"] * n, dtype="string")
    out["detail"] = pd.Series(["a whole-belt stiffness or the damping coefficient is not positive"] * n, dtype="string")
    if "frequency_Hz" in windows:
        out["frequency_Hz"] = windows["frequency_Hz"].astype("Float64")
    return pd.DataFrame({k: pd.Series(v).reset_index(drop=True) for k, v in out.items()})


def _debonded_fraction(log_change: float, measured_share: float, log_change_se: float = 0.0) -> tuple[float, float]:
    """Debonded fraction ``d`` from the log change of the static stiffness, with its se.

    Degumming lowers the rubber's part of the static stiffness: ``k = k0 (1 - s0 d)``, where
    ``s0`` is the rubber's share of the *healthy* stiffness. The share measured now,
    ``s = 1 - C/k`` (``C`` the cords' part), gives ``s0 = 1 - (1 - s) k/k0``; then
    ``d = (1 - k/k0) / s0`` with ``k/k0 = exp(log_change)``.
    """
    ratio = math.exp(log_change)
    healthy_share = 1.0 - (1.0 - measured_share) * ratio
    d = -math.expm1(log_change) / healthy_share
    # d(d)/d(log_change) = -ratio/s0 + d (1 - s) ratio / s0
    slope = ratio * (-1.0 + d * (1.0 - measured_share)) / healthy_share
    return d, abs(slope) * log_change_se


def _evidence(drift: DriftState, step, diagnosis, risk, drift_risk, iso_bin, dq, dq_parts, reject_fraction,
              ood_fraction, acc: BinAccumulator, share, baseline) -> dict:
    """JSON-ready numbers behind a bin's alert state (percent where a change)."""
    ev = {"risk": round(risk, 4), "drift_risk": round(drift_risk, 4), "isolation_risk": round(iso_bin, 4),
          "cusum_softening": round(drift.softening, 3), "cusum_stiffening": round(drift.stiffening, 3),
          "data_quality": {"score": round(dq, 3), **{k: round(v, 3) for k, v in dq_parts.items()},
                           "reject_fraction": round(reject_fraction, 3)},
          "out_of_domain_fraction": round(ood_fraction, 3), "n_windows": acc.accepted, "n_rejects": acc.rejected,
          "baseline": baseline.kind}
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
        if diagnosis.cause == "degumming" and math.isfinite(share) and share > 0:
            ev["rubber_stiffness_loss_percent"] = round(100 * _debonded_fraction(diagnosis.stiffness_change, share)[0], 3)
            if step is not None:
                d, d_se = _debonded_fraction(step.stiffness_change, share, step.stiffness_change_se)
                ev["current_rubber_stiffness_loss_percent"] = round(100 * d, 3)
                ev["current_rubber_stiffness_loss_se_percent"] = round(100 * d_se, 3)
    if acc.accepted:
        names = ("amplitude_mm", "frequency_Hz", "temperature_C")
        ev["operating_range"] = {name: [round(acc.ranges[2 * j], 4), round(acc.ranges[2 * j + 1], 4)]
                                 for j, name in enumerate(names) if math.isfinite(acc.ranges[2 * j])}
    return ev


def _bin_record(belt_id, acc: BinAccumulator, bin_s, t_first, t_last, pooled, step, drift, drift_risk, iso_bin, risk,
                dq, dq_parts, reject_fraction, ood_fraction, condition_level, level, cause, share) -> dict:
    rec = {"belt_id": belt_id, "bin_start": pd.Timestamp(int(acc.bin * bin_s * 1e9), tz="UTC"),
           "t_first": pd.Timestamp(t_first, tz="UTC"), "t_last": pd.Timestamp(t_last, tz="UTC"),
           "n_windows": acc.accepted, "n_rejects": acc.rejected, "n_out_of_domain": acc.out_of_domain}
    n = acc.deviations.n_windows
    for j, name in enumerate(OBSERVABLES):
        if pooled is not None:
            total = pooled[1] + pooled[2]
            rec[f"dev_{name}"] = pooled[0][j]
            rec[f"dev_{name}_se"] = math.sqrt(total[j, j])
            rec[f"baseline_{name}_sd"] = math.sqrt(pooled[2][j, j])
            rec[f"baseline_{name}"] = math.exp(acc.baseline_log_sum[j] / n)
            rec[f"measured_{name}"] = math.exp(acc.baseline_log_sum[j] / n + pooled[0][j])
        else:
            for key in ("dev_{}", "dev_{}_se", "baseline_{}_sd", "baseline_{}", "measured_{}"):
                rec[key.format(name)] = np.nan
        rec[f"ewma_{name}"] = drift.ewma[j]
        rec[f"ewma_{name}_se"] = math.sqrt(max(drift.ewma_covariance[4 * j], 0.0))
    rec.update({
        "stiffness_change": step.stiffness_change if step else np.nan,
        "stiffness_change_se": step.stiffness_change_se if step else np.nan,
        "loss_factor_change": step.loss_factor_change if step else np.nan,
        "loss_factor_change_se": step.loss_factor_change_se if step else np.nan,
        "z": step.z if step else np.nan,
        "rubber_share": share,
        "cusum_softening": drift.softening, "cusum_stiffening": drift.stiffening,
        "drift_risk": drift_risk, "isolation_risk": iso_bin, "risk": risk,
        "data_quality": dq, "dq_rejects": dq_parts.get("rejects", np.nan), "dq_noise": dq_parts.get("noise", np.nan),
        "dq_gaps": dq_parts.get("gaps", np.nan), "reject_fraction": reject_fraction,
        "out_of_domain_fraction": ood_fraction, "condition_level": LEVELS[condition_level],
        "alert_level": LEVELS[level], "cause": cause,
    })
    return rec


def _add_window_columns(frame: pd.DataFrame, dev, iso, outcomes, index) -> None:
    """Deviation, change and alert columns; window ``i`` takes the outcome ``outcomes[index[i]]`` of its bin."""
    cov = dev.covariance
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    for j, name in enumerate(OBSERVABLES):
        frame[f"dev_{name}"] = np.where(dev.valid, dev.residual[:, j], np.nan)
        frame[f"dev_{name}_se"] = np.where(dev.valid, sd[:, j], np.nan)
    s, s_se = stiffness_change(dev.residual, cov)
    t, t_se = loss_factor_change(dev.residual, cov)
    frame["stiffness_change"], frame["stiffness_change_se"] = s, s_se
    frame["loss_factor_change"], frame["loss_factor_change_se"] = t, t_se
    frame["in_baseline_domain"] = dev.in_domain
    frame["isolation_risk"] = iso
    frame["risk"] = np.array([o.risk for o in outcomes], dtype=float)[index]
    frame["alert_level"] = pd.Series(np.array([LEVELS[o.level] for o in outcomes], dtype=object)[index],
                                     index=frame.index, dtype="string")
    frame["cause"] = pd.Series(np.array([o.cause for o in outcomes], dtype=object)[index], index=frame.index, dtype="string")
