"""Drift tracking of one belt: CUSUM and EWMA of the binned deviations, as a resumable state.

The unit of evidence is one **time bin** (default one hour, aligned to UTC): the windows of a
bin share their operating point and hence their baseline error, so they are pooled into one
deviation with one covariance (:func:`monitor.detection.deviations.pool_bins`) before anything is
tracked. From each bin's deviation ``r`` (log static stiffness, log dynamic stiffness, log
damping coefficient) and covariance ``C``:

* ``z = s / se(s)``, the standardised common **stiffness change** ``s`` (the GLS mean of the
  two stiffness deviations), clipped to ``[-clip, clip]`` so that one corrupted bin cannot
  raise an alarm alone;
* a two-sided CUSUM with allowance ``k`` (the log-likelihood-ratio CUSUM for a shift of ``2k``
  standard deviations):

      S_soft <- max(0, S_soft - z - k),     S_stiff <- max(0, S_stiff + z - k);

* for each side, the inverse-variance means of the bins' stiffness change and loss-factor
  change (:func:`monitor.detection.deviations.signature_contrasts`) since that side last left zero (the
  CUSUM's estimate of the change and of when it began), with the loss-factor rise a degumming
  would cause at those bins' operating points, used to name the cause
  (:func:`monitor.detection.cause.classify_cause`);
* an EWMA of the deviation vector with weight ``lambda`` and its covariance
  (``V <- (1-lambda)^2 V + lambda^2 C``), the smoothed trend a report shows.

Everything is a small frozen value with ``to_dict``/``from_dict`` (:mod:`monitor.detection.codec`):
a run can be saved and resumed, and processing a week in daily pieces gives the same numbers as one run.

Parameters (explicit, in :class:`DriftParameters`): ``bin_s`` 3600 s, ``allowance`` k = 1
(a reference shift of 2 standard deviations: in a new period the baseline's error is only
approximately what commissioning showed, with a bias of a fraction of a standard deviation and
heavier tails at the corners of the domain, which a CUSUM with k = 0.5 would accumulate; a
degumming of 0.5 %/day passes 2 standard deviations within hours), ``clip`` 4,
``ewma_lambda`` 0.1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from monitor.detection.codec import PlainData
from monitor.detection.deviations import signature_contrasts
from monitor.times import iso_utc

__all__ = ["DriftParameters", "ChangeEvidence", "DriftState", "DriftStep", "update_drift", "advance_drift"]


@dataclass(frozen=True)
class DriftParameters:
    """Parameters of the drift tracker.

    Parameters
    ----------
    bin_s : float
        Width of the evidence bins in seconds; bins are aligned to the Unix epoch (UTC).
    allowance : float
        CUSUM allowance ``k`` in standard deviations (``k = delta/2`` for a reference shift
        ``delta``).
    clip : float
        Largest ``|z|`` one bin contributes.
    ewma_lambda : float
        Weight of the newest bin in the EWMA, in (0, 1].
    """

    bin_s: float = 3600.0
    allowance: float = 1.0
    clip: float = 4.0
    ewma_lambda: float = 0.1

    def __post_init__(self) -> None:
        if not self.bin_s > 0:
            raise ValueError("bin_s must be positive")
        if not self.allowance >= 0:
            raise ValueError("allowance must be >= 0")
        if not self.clip > self.allowance:
            raise ValueError("clip must exceed the allowance")
        if not 0 < self.ewma_lambda <= 1:
            raise ValueError("ewma_lambda must be in (0, 1]")


@dataclass(frozen=True)
class ChangeEvidence(PlainData):
    """Inverse-variance means of the bins' signature contrasts since a CUSUM side left zero.

    The contrasts of bin ``b`` are ``x_b = (stiffness change, loss-factor change)`` with
    covariance ``V_b`` (:func:`monitor.detection.deviations.signature_contrasts`). Each contrast is
    averaged on its own, weights ``1 / V_b,ii`` (a joint GLS mean would "correct" the
    loss-factor mean by the stiffness values through their correlation, which is wrong when
    the first bins predate the change); the covariance of the two means follows from the
    ``V_b``.

    Attributes
    ----------
    weights : tuple of 2 float
        ``sum 1 / V_b,ii``.
    weighted_sum : tuple of 2 float
        ``sum x_b,i / V_b,ii``.
    cross : float
        ``sum V_b,01 / (V_b,00 V_b,11)``.
    n_bins : int
    t_start : str or None
        ISO time of the first bin of the change.
    data_quality_sum : float
        Sum of the bins' data-quality scores (their mean tells whether bad data coincided).
    degumming_ratio_sum : float
        ``sum r_b / V_b,11`` with ``r_b`` the bin's loss-factor rise per unit stiffness loss of a
        degumming with unchanged damping (:func:`monitor.detection.observables.degumming_loss_factor_ratio`).
    """

    weights: tuple[float, ...] = (0.0, 0.0)
    weighted_sum: tuple[float, ...] = (0.0, 0.0)
    cross: float = 0.0
    n_bins: int = 0
    t_start: str | None = None
    data_quality_sum: float = 0.0
    degumming_ratio_sum: float = 0.0

    def added(self, contrasts, covariance, data_quality: float, t_iso: str, degumming_ratio: float) -> "ChangeEvidence":
        """With one more bin's contrasts (2,), their covariance (2, 2) and its degumming ratio."""
        (v00, v01), (_, v11) = np.asarray(covariance, dtype=float).tolist()
        return _added(self, float(contrasts[0]), float(contrasts[1]), v00, v01, v11, float(data_quality),
                      lambda: t_iso, float(degumming_ratio))

    @property
    def degumming_ratio(self) -> float:
        """Loss-factor rise per unit stiffness loss a degumming (``g = 0``) causes in the mean change.

        The loss-factor mean weighs bin ``b`` by ``1 / V_b,11``; if the stiffness loss is about the
        same in every bin, degumming moves that mean by this weighted mean of the bins' ratios
        times the stiffness loss. NaN when empty.
        """
        return self.degumming_ratio_sum / self.weights[1] if self.n_bins else float("nan")

    def estimate(self):
        """Mean contrasts since the change began (2,) and their covariance (2, 2), or None."""
        if self.n_bins == 0:
            return None
        w = np.asarray(self.weights)
        cov = np.diag(1.0 / w)
        cov[0, 1] = cov[1, 0] = self.cross / (w[0] * w[1])
        return np.asarray(self.weighted_sum) / w, cov

    @property
    def mean_data_quality(self) -> float:
        """Mean data-quality score of the bins of the change (0 when empty)."""
        return self.data_quality_sum / self.n_bins if self.n_bins else 0.0


@dataclass(frozen=True)
class DriftState(PlainData):
    """CUSUM sums, change evidence and EWMA of one belt.

    Attributes
    ----------
    softening, stiffening : float
        The two CUSUM sums, in standard deviations.
    softening_change, stiffening_change : ChangeEvidence
    ewma : tuple of 3 float
        EWMA of the bin deviations (log units).
    ewma_covariance : tuple of 9 float
    n_bins : int
        Bins tracked so far.
    """

    softening: float = 0.0
    stiffening: float = 0.0
    softening_change: ChangeEvidence = field(default_factory=ChangeEvidence)
    stiffening_change: ChangeEvidence = field(default_factory=ChangeEvidence)
    ewma: tuple[float, ...] = (0.0,) * 3
    ewma_covariance: tuple[float, ...] = (0.0,) * 9
    n_bins: int = 0

    @property
    def cusum(self) -> float:
        """The larger of the two sums."""
        return max(self.softening, self.stiffening)

    @property
    def direction(self) -> str:
        """``"softening"`` or ``"stiffening"``: the side with the larger sum."""
        return "softening" if self.softening >= self.stiffening else "stiffening"

    @property
    def change(self) -> ChangeEvidence:
        """Change evidence of the leading side."""
        return self.softening_change if self.direction == "softening" else self.stiffening_change


@dataclass(frozen=True)
class DriftStep:
    """What one bin contributed.

    Attributes
    ----------
    z : float
        Standardised stiffness change of the bin, before clipping.
    stiffness_change, stiffness_change_se : float
        Log units.
    loss_factor_change, loss_factor_change_se : float
        Log units.
    """

    z: float
    stiffness_change: float
    stiffness_change_se: float
    loss_factor_change: float
    loss_factor_change_se: float


def update_drift(state: DriftState, residual, covariance, data_quality: float, t_iso: str,
                 parameters: DriftParameters, *, degumming_ratio: float) -> tuple[DriftState, DriftStep]:
    """Track one bin.

    Parameters
    ----------
    state : DriftState
    residual : ndarray, (3,)
        The bin's pooled deviation.
    covariance : ndarray, (3, 3)
        Its total covariance (window noise and baseline spread).
    data_quality : float
        The bin's data-quality score (kept with the change evidence).
    t_iso : str
        ISO time of the bin's first window.
    parameters : DriftParameters
    degumming_ratio : float
        The bin's loss-factor rise per unit stiffness loss of a degumming with unchanged
        damping (kept with the change evidence).

    Returns
    -------
    DriftState, DriftStep
    """
    residual = np.asarray(residual, dtype=float)
    covariance = np.asarray(covariance, dtype=float)
    x, V = signature_contrasts(residual, covariance)
    return _advance(state, x, V, residual.tolist(), covariance.tolist(), data_quality, lambda: t_iso, parameters,
                    degumming_ratio)


#: The change evidence of a side at zero.
_NO_CHANGE = ChangeEvidence()


def advance_drift(state: DriftState, contrasts, contrast_covariance, residual, covariance, data_quality: float,
                  t_first_ns: int, parameters: DriftParameters, *,
                  degumming_ratio: float) -> tuple[DriftState, DriftStep]:
    """:func:`update_drift` from the bin's signature contrasts, in plain floats, equal to it to the last bit.

    The detector computes the contrasts of all bins of a batch at once
    (:func:`monitor.detection.deviations.many_signature_contrasts`); this tracks one bin with
    them, the ISO time of ``t_first_ns`` written only when a change begins.

    Parameters
    ----------
    state : DriftState
    contrasts : array-like, (2,)
        :func:`monitor.detection.deviations.signature_contrasts` of the bin's deviation.
    contrast_covariance : array-like, (2, 2)
        Their covariance.
    residual, covariance : array-like, (3,) and (3, 3)
        As for :func:`update_drift` (nested lists of floats are fastest).
    data_quality : float
    t_first_ns : int
        Start of the bin's first window, ns.
    parameters : DriftParameters
    degumming_ratio : float

    Returns
    -------
    DriftState, DriftStep
    """
    return _advance(state, contrasts, contrast_covariance, residual, covariance, data_quality,
                    lambda: iso_utc(t_first_ns), parameters, degumming_ratio)


def _advance(state: DriftState, contrasts, contrast_covariance, residual, covariance, data_quality: float,
             t_start, parameters: DriftParameters, degumming_ratio: float) -> tuple[DriftState, DriftStep]:
    """One bin of the CUSUMs, change evidence and EWMA, in plain floats (``t_start()``: the ISO time
    a change that begins here starts at)."""
    s, t = float(contrasts[0]), float(contrasts[1])
    (v00, v01), (_, v11) = contrast_covariance
    v00, v01, v11 = float(v00), float(v01), float(v11)
    se, t_se = math.sqrt(v00), math.sqrt(v11)
    z = s / se
    c = parameters.clip
    zc = z if -c <= z <= c else c if z > c else -c if z < -c else z
    k = parameters.allowance
    soft = max(0.0, state.softening - zc - k)
    stiff = max(0.0, state.stiffening + zc - k)
    dq, ratio = float(data_quality), float(degumming_ratio)
    soft_change = _added(state.softening_change, s, t, v00, v01, v11, dq, t_start, ratio) if soft > 0 else _NO_CHANGE
    stiff_change = _added(state.stiffening_change, s, t, v00, v01, v11, dq, t_start, ratio) if stiff > 0 else _NO_CHANGE
    lam = parameters.ewma_lambda
    keep, keep2, lam2 = 1 - lam, (1 - lam) ** 2, lam**2
    ewma = tuple([keep * e + lam * float(r) for e, r in zip(state.ewma, residual)])
    flat = [v for row in covariance for v in row]
    ewma_cov = tuple([keep2 * e + lam2 * float(v) for e, v in zip(state.ewma_covariance, flat)])
    new = DriftState(soft, stiff, soft_change, stiff_change, ewma, ewma_cov, state.n_bins + 1)
    return new, DriftStep(z, s, se, t, t_se)


def _added(change: ChangeEvidence, s, t, v00, v01, v11, data_quality, t_start, ratio) -> ChangeEvidence:
    """``change`` with one more bin, in plain floats (``t_start()``: its start when it begins here)."""
    (w0, w1), (x0, x1) = change.weights, change.weighted_sum
    return ChangeEvidence((w0 + 1.0 / v00, w1 + 1.0 / v11), (x0 + s / v00, x1 + t / v11),
                          change.cross + v01 / (v00 * v11), change.n_bins + 1, change.t_start or t_start(),
                          change.data_quality_sum + data_quality, change.degumming_ratio_sum + ratio / v11)
