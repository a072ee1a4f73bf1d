"""Causes of a change, named from its whole-belt signature (docs/physics.md §6, §7).

A change is judged on the evidence since the CUSUM left zero (:mod:`monitor.detection.drift`):
the mean stiffness change and loss-factor change and their covariance, which :func:`diagnose`
widens by the baseline's systematic uncertainty before :func:`classify_cause` names it:

=============== ======================================================================
cause           signature (whole-belt quantities, docs/physics.md §6)
=============== ======================================================================
degumming       static and dynamic stiffness fall together (by the rubber's share of
                the debonded fraction, about 0.62 d) **and** the loss factor ``a1/b1``
                rises by at least what a degumming with unchanged damping (``g = 0``)
                causes at the change's operating points: 0.70 to 1.00 times the
                stiffness loss over the laws' domain (lowest at f 0.12 Hz, M 0.75 mm),
                computed from the baseline and the belt's cords
                (:func:`monitor.detection.observables.degumming_loss_factor_ratio`);
                ``g = 1`` gives 1.1 to 1.6 times
calibration     stiffnesses and damping scaled alike (a load-cell gain scales the whole
                force): stiffness up or down, loss factor unchanged
data_quality    the change coincides with bad data (many rejects, noise well above the
                commissioning level, gaps), or a data-quality alert on its own
out_of_domain   operation outside the baseline's domain (such windows feed no drift;
                an alert of its own when they dominate)
unexplained     a significant change that fits neither signature (e.g. the loss factor
                falls, or rises together with a stiffening)
=============== ======================================================================

Why on the whole belt: a gain error scales ``a0, a1, b1`` alike, but the cords' known share is
subtracted exactly before the rubber is identified, so the *rubber* observables move by
different multiples of the gain (q0 by ~1.6x, E'' by ~2.8x at table level) and would mimic a
change of material. A softening is called ``calibration`` only when the loss-factor change is
significantly below what any degumming would produce and consistent with zero, and that
degumming minimum itself lies significantly above zero (early in a change, when the stiffness
has fallen by a few hundredths of a percent, the two signatures differ by less than the loss
factor's noise); when the data cannot tell, it is called ``degumming`` (flagged ambiguous),
because missing a degumming costs more than an inspection.

A degumming's size is reported as the rubber's stiffness loss, the debonded fraction
(:func:`debonded_fraction`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monitor.detection.baseline import Baseline
from monitor.detection.deviations import MEAN_CONTRASTS, PooledBin, signature_contrasts
from monitor.detection.drift import DriftState, DriftStep

__all__ = ["CAUSES", "CauseRule", "Diagnosis", "classify_cause", "diagnose", "systematic_covariance",
           "debonded_fraction"]

#: Causes an alert can carry, and what each means.
CAUSES = {
    "degumming": "stiffness loss with a rising loss factor: rubber losing its bond to the cords",
    "calibration": "stiffness and damping scaled alike, loss factor unchanged: a load-cell gain error",
    "data_quality": "rejected windows, noise above the commissioning level or gaps in the data",
    "out_of_domain": "operation outside the baseline's domain",
    "unexplained": "a significant change that fits neither the degumming nor the calibration signature",
}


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
        (:func:`monitor.detection.observables.degumming_loss_factor_ratio`, averaged as
        :attr:`monitor.detection.drift.ChangeEvidence.degumming_ratio`); any ``g > 0`` raises it.

    Returns
    -------
    Diagnosis
    """
    s, t = (float(v) for v in change)
    s_se, t_se = (float(v) for v in np.sqrt(np.diag(covariance)))
    return _classify(s, s_se, t, t_se, direction, mean_data_quality, rule, degumming_ratio)


def _classify(s: float, s_se: float, t: float, t_se: float, direction: str, mean_data_quality: float,
              rule: CauseRule, degumming_ratio: float) -> Diagnosis:
    """:func:`classify_cause` of the stiffness change ``s`` and loss-factor change ``t`` with their standard errors."""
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


def systematic_covariance(baseline: Baseline, rule: CauseRule) -> np.ndarray:
    """The baseline's systematic uncertainty of the two contrasts (2, 2), which :func:`diagnose` adds.

    Its level uncertainty plus its spread over ``rule.independent_bins`` bins, through
    :data:`monitor.detection.deviations.MEAN_CONTRASTS`.
    """
    systematic = baseline.level_covariance + baseline.spread / rule.independent_bins
    return MEAN_CONTRASTS @ systematic @ MEAN_CONTRASTS.T


def diagnose(drift: DriftState, pooled: PooledBin | None, step: DriftStep | None, data_quality: float,
             degumming_ratio: float, baseline: Baseline, rule: CauseRule, *,
             systematic: np.ndarray | None = None) -> Diagnosis | None:
    """Cause of the change under way, or of the bin itself when the CUSUM holds none.

    A change under way (``drift.cusum > 0``) is judged on its evidence since the CUSUM left
    zero; otherwise (an alert raised by the isolation forest alone) on the bin's own pooled
    deviation, with the bin's data quality and degumming ratio. Either way the covariance gets
    the baseline's systematic uncertainty, which no averaging removes: its level uncertainty
    plus its spread over ``rule.independent_bins`` bins.

    Parameters
    ----------
    drift : DriftState
        After this bin.
    pooled : PooledBin or None
        The bin's pooled deviation (None without usable windows).
    step : DriftStep or None
        What the bin contributed to the drift (None without usable windows).
    data_quality : float
        The bin's data-quality score.
    degumming_ratio : float
        The bin's mean degumming ratio (:attr:`monitor.detection.bins.BinAccumulator.degumming_ratio`).
    baseline : Baseline
    rule : CauseRule
    systematic : ndarray, (2, 2), optional
        :func:`systematic_covariance` of ``baseline`` and ``rule``, when already known.

    Returns
    -------
    Diagnosis or None
        None when there is neither a change under way nor a usable bin.
    """
    change = drift.change
    if drift.cusum > 0 and change.n_bins:
        # the change's mean contrasts and their variances (ChangeEvidence.estimate), in plain floats
        (w_s, w_t), (x_s, x_t) = change.weights, change.weighted_sum
        s, t, var_s, var_t = x_s / w_s, x_t / w_t, 1.0 / w_s, 1.0 / w_t
        direction, mean_dq, ratio = drift.direction, change.mean_data_quality, change.degumming_ratio
    elif pooled is not None:
        x, V = signature_contrasts(pooled.residual, pooled.covariance)
        s, t, var_s, var_t = float(x[0]), float(x[1]), float(V[0, 0]), float(V[1, 1])
        direction = "softening" if step.stiffness_change <= 0 else "stiffening"
        mean_dq, ratio = data_quality, degumming_ratio
    else:
        return None
    if systematic is None:
        systematic = systematic_covariance(baseline, rule)
    s_se, t_se = (_sqrt(v) for v in (var_s + float(systematic[0, 0]), var_t + float(systematic[1, 1])))
    return _classify(s, s_se, t, t_se, direction, mean_dq, rule, ratio)


def _sqrt(value: float) -> float:
    """``float(np.sqrt(value))``: NaN for a negative value (as numpy gives), rather than an error."""
    return math.sqrt(value) if value >= 0 else math.nan


def debonded_fraction(log_change: float, measured_share: float, log_change_se: float = 0.0) -> tuple[float, float]:
    """Debonded fraction ``d`` (the rubber's stiffness loss) from the log change of the stiffness, with its se.

    Degumming lowers the rubber's part of the static stiffness: ``k = k0 (1 - s0 d)``, where
    ``s0`` is the rubber's share of the *healthy* stiffness (docs/physics.md §6, §7). The share
    measured now, ``s = 1 - C/k`` (``C`` the cords' part), gives ``s0 = 1 - (1 - s) k/k0``; then
    ``d = (1 - k/k0) / s0`` with ``k/k0 = exp(log_change)``.

    Parameters
    ----------
    log_change : float
        ``log(k/k0)``, the stiffness change of a degumming.
    measured_share : float
        ``s``, the rubber's share of the static stiffness measured now.
    log_change_se : float
        Standard error of ``log_change``.

    Returns
    -------
    d, d_se : float
        The debonded fraction and its standard error (first order).
    """
    ratio = math.exp(log_change)
    healthy_share = 1.0 - (1.0 - measured_share) * ratio
    d = -math.expm1(log_change) / healthy_share
    # d(d)/d(log_change) = -ratio/s0 + d (1 - s) ratio / s0
    slope = ratio * (-1.0 + d * (1.0 - measured_share)) / healthy_share
    return d, abs(slope) * log_change_se
