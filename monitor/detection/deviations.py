"""Deviations of windows from a baseline, their pooling per time bin and the signature contrasts.

A deviation is ``log(measured) - log(baseline)`` of the whole-belt observables
(:mod:`monitor.detection.observables`); its covariance is the window's (from the identification)
plus the baseline's spread at that operating point. Windows of one time bin share their
operating point and therefore their baseline error: :func:`pool_bins` (and the additive
:class:`DeviationSums` the detector keeps per bin) averages their deviations by the window
covariances and adds the baseline spread once, undivided.

The causes are told apart on two contrasts of a deviation (docs/physics.md §6): the common
**stiffness change** (:func:`stiffness_change`, the GLS mean of the static and dynamic
stiffness deviations) and the **loss-factor change** (:func:`loss_factor_change`,
``dev(c) - dev(k_d)``), taken jointly by :func:`signature_contrasts`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd

from monitor.detection.baseline import Baseline
from monitor.detection.codec import PlainData
from monitor.detection.observables import observe

__all__ = [
    "Deviations",
    "compute_deviations",
    "DeviationSums",
    "PooledBin",
    "PooledBins",
    "pool_bins",
    "pooled_sums",
    "stiffness_change",
    "loss_factor_change",
    "signature_contrasts",
    "many_signature_contrasts",
    "LOSS_FACTOR_CONTRAST",
    "MEAN_CONTRASTS",
]


@dataclass(frozen=True)
class Deviations:
    """Deviation of every window from its baseline, with the two sources of uncertainty.

    Attributes
    ----------
    residual : ndarray, (n, 3)
        ``log(measured) - log(baseline)`` of :data:`monitor.detection.observables.OBSERVABLES`.
    window_covariance : ndarray, (n, 3, 3)
        From the identification.
    baseline_covariance : ndarray, (n, 3, 3)
        The baseline's spread at each window's operating point.
    in_domain : ndarray of bool, (n,)
        True where the operating point lies inside the baseline's domain.
    valid : ndarray of bool, (n,)
        See :class:`monitor.detection.observables.Observations`.
    rubber_share : ndarray, (n,)
        See :class:`monitor.detection.observables.Observations`.
    baseline_log_values : ndarray, (n, 3)
        The baseline's prediction (natural logs), for plotting values against it.
    """

    residual: np.ndarray
    window_covariance: np.ndarray
    baseline_covariance: np.ndarray
    in_domain: np.ndarray
    valid: np.ndarray
    rubber_share: np.ndarray
    baseline_log_values: np.ndarray

    def __len__(self) -> int:
        return self.residual.shape[0]

    @property
    def covariance(self) -> np.ndarray:
        """Total covariance of one window's deviation, (n, 3, 3)."""
        return self.window_covariance + self.baseline_covariance

    @property
    def standardized(self) -> np.ndarray:
        """Each deviation over its total standard error, (n, 3)."""
        return self.residual / np.sqrt(np.diagonal(self.covariance, axis1=1, axis2=2))

    @property
    def usable(self) -> np.ndarray:
        """Windows that feed the drift tracker: valid and inside the baseline's domain."""
        return self.valid & self.in_domain


def compute_deviations(windows: pd.DataFrame, baseline: Baseline) -> Deviations:
    """Deviation of every window from ``baseline``.

    Parameters
    ----------
    windows : DataFrame
        Accepted windows of one belt.
    baseline : Baseline
        Any baseline (:class:`monitor.detection.baseline.Baseline`).

    Returns
    -------
    Deviations
    """
    obs = observe(windows, baseline.geometry)
    pred = baseline.predict(obs.amplitude_mm, obs.frequency_Hz, obs.temperature_C)
    residual = np.where(obs.valid[:, None], obs.log_values - pred.log_values, 0.0)
    return Deviations(residual, obs.covariance, pred.covariance, ~pred.extrapolated, obs.valid, obs.rubber_share,
                      pred.log_values)


class PooledBin(NamedTuple):
    """One bin's pooled deviation (:meth:`DeviationSums.pooled`).

    Attributes
    ----------
    residual : ndarray, (3,)
        Mean deviation.
    noise_covariance : ndarray, (3, 3)
        Its covariance from the windows' noise, inflated by their overlap.
    baseline_covariance : ndarray, (3, 3)
        The mean baseline covariance of the windows.
    """

    residual: np.ndarray
    noise_covariance: np.ndarray
    baseline_covariance: np.ndarray

    @property
    def covariance(self) -> np.ndarray:
        """Total covariance of the mean deviation."""
        return self.noise_covariance + self.baseline_covariance


@dataclass(frozen=True)
class DeviationSums(PlainData):
    """Additive sums that pool the deviations of one bin's windows (see :func:`pool_bins`).

    Windows may be added in several batches, in time order; the pooled result does not
    depend on how they were split.

    Attributes
    ----------
    information : tuple of 9 float
        ``sum W_i`` with ``W_i`` the inverse window covariance (row-major 3x3).
    weighted_sum : tuple of 3 float
        ``sum W_i r_i``.
    baseline_sum : tuple of 9 float
        Sum of the baseline covariances.
    n_windows : int
    duration_s : float
        Sum of the window durations.
    union_s : float
        Length of the union of the windows (time order makes it additive).
    reach_s : float or None
        Latest window end so far.
    """

    information: tuple[float, ...] = (0.0,) * 9
    weighted_sum: tuple[float, ...] = (0.0,) * 3
    baseline_sum: tuple[float, ...] = (0.0,) * 9
    n_windows: int = 0
    duration_s: float = 0.0
    union_s: float = 0.0
    reach_s: float | None = None

    def added(self, residual, window_covariance, baseline_covariance, t_start_s, t_end_s) -> "DeviationSums":
        """With more windows (arrays over windows, in time order, all after the previous ones)."""
        if len(residual) == 0:
            return self
        info = np.linalg.inv(window_covariance)
        ts, te = np.asarray(t_start_s, float), np.asarray(t_end_s, float)
        previous = -np.inf if self.reach_s is None else self.reach_s
        reach_before = np.maximum(previous, np.r_[-np.inf, np.maximum.accumulate(te)[:-1]])
        union = float(np.sum(np.maximum(0.0, te - np.maximum(ts, reach_before))))
        return DeviationSums(
            tuple((np.asarray(self.information) + info.sum(axis=0).ravel()).tolist()),
            tuple((np.asarray(self.weighted_sum) + np.einsum("nij,nj->i", info, residual)).tolist()),
            tuple((np.asarray(self.baseline_sum) + np.asarray(baseline_covariance).sum(axis=0).ravel()).tolist()),
            self.n_windows + len(residual),
            self.duration_s + float(np.sum(te - ts)),
            self.union_s + union,
            float(max(previous, te.max())),
        )

    def pooled(self) -> PooledBin:
        """Mean deviation, its noise covariance and the mean baseline covariance (:func:`pooled_sums`)."""
        return pooled_sums([self])[0]


def pooled_sums(sums) -> list[PooledBin | None]:
    """:meth:`DeviationSums.pooled` of many bins at once (None for a bin without windows), equal to the last bit.

    Parameters
    ----------
    sums : sequence of DeviationSums

    Returns
    -------
    list of PooledBin or None
    """
    out: list[PooledBin | None] = [None] * len(sums)
    kept = [i for i, s in enumerate(sums) if s.n_windows]
    if not kept:
        return out
    chosen = [sums[i] for i in kept]
    noise = np.linalg.inv(np.array([s.information for s in chosen]).reshape(-1, 3, 3))
    mean = (noise @ np.array([s.weighted_sum for s in chosen])[..., None])[..., 0]
    factor = [max(min(s.duration_s / s.union_s, float(s.n_windows)) if s.union_s > 0 else 1.0, 1.0) for s in chosen]
    noise = noise * np.array(factor)[:, None, None]
    base = np.array([s.baseline_sum for s in chosen]).reshape(-1, 3, 3) / np.array([s.n_windows for s in chosen],
                                                                                   float)[:, None, None]
    for k, i in enumerate(kept):
        out[i] = PooledBin(mean[k], noise[k], base[k])
    return out


@dataclass(frozen=True)
class PooledBins:
    """Deviations pooled per time bin.

    Attributes
    ----------
    bins : ndarray of int, (m,)
        Bin indices, increasing.
    residual : ndarray, (m, 3)
        Mean deviation of the bin, weighted by the inverse window covariances.
    noise_covariance : ndarray, (m, 3, 3)
        Covariance of that mean from the windows' own noise, inflated by the overlap of the
        windows (rolling windows share samples; see :func:`pool_bins`).
    baseline_covariance : ndarray, (m, 3, 3)
        The baseline's spread, shared by every window of the bin, hence not divided.
    n_windows : ndarray of int, (m,)
    """

    bins: np.ndarray
    residual: np.ndarray
    noise_covariance: np.ndarray
    baseline_covariance: np.ndarray
    n_windows: np.ndarray

    @property
    def covariance(self) -> np.ndarray:
        """Total covariance of each bin's mean deviation."""
        return self.noise_covariance + self.baseline_covariance


def pool_bins(bins, residual, window_covariance, baseline_covariance, t_start_s, t_end_s) -> PooledBins:
    """Pool window deviations into one observation per bin.

    The mean is the generalised-least-squares mean of the windows (weights the inverse window
    covariances). Rolling windows overlap, so their noise is correlated: the mean of ``n``
    windows that cover each sample ``K`` times on average is about as uncertain as ``n/K``
    independent ones. The noise covariance is therefore multiplied by the coverage
    ``K = sum(window durations) / length(union of windows)``, at most ``n``
    (:class:`DeviationSums`).

    Parameters
    ----------
    bins : ndarray of int, (n,)
    residual : ndarray, (n, 3)
    window_covariance, baseline_covariance : ndarray, (n, 3, 3)
    t_start_s, t_end_s : ndarray, (n,)
        Window start and end in seconds (any origin).

    Returns
    -------
    PooledBins
    """
    bins = np.asarray(bins, dtype=np.int64)
    ts, te = np.asarray(t_start_s, float), np.asarray(t_end_s, float)
    order = np.lexsort((ts, bins))
    unique, first, counts = np.unique(bins[order], return_index=True, return_counts=True)
    out = [], [], []
    for lo, n in zip(first, counts):
        idx = order[lo : lo + n]
        pooled = DeviationSums().added(residual[idx], window_covariance[idx], baseline_covariance[idx], ts[idx], te[idx]).pooled()
        for acc, value in zip(out, pooled):
            acc.append(value)
    mean, noise, base = (np.array(a).reshape((-1,) + shape) for a, shape in zip(out, ((3,), (3, 3), (3, 3))))
    return PooledBins(unique, mean, noise, base, counts)


#: Contrast of the log change of the whole-belt loss factor ``a1/b1``: ``dev(c) - dev(k_d)``.
LOSS_FACTOR_CONTRAST = np.array([0.0, -1.0, 1.0])
#: Contrast matrix of the stiffness (plain mean of the two stiffnesses) and loss-factor changes,
#: for quantities without a per-bin weighting (the baseline's level uncertainty).
MEAN_CONTRASTS = np.array([[0.5, 0.5, 0.0], LOSS_FACTOR_CONTRAST])


def _stiffness_weights(covariance):
    """GLS weights (..., 3) of the common stiffness change (zero on the damping), and its information."""
    C = np.asarray(covariance, dtype=float)[..., :2, :2]
    w = np.linalg.solve(C, np.ones(C.shape[:-1])[..., None])[..., 0]
    info = np.sum(w, axis=-1)
    return np.concatenate([w / info[..., None], np.zeros(w.shape[:-1] + (1,))], axis=-1), info


def stiffness_change(residual, covariance):
    """Common log change of the static and dynamic stiffness, with its standard error.

    The generalised-least-squares mean of the first two deviations (both cause signatures
    move them alike, docs/physics.md §6).

    Parameters
    ----------
    residual : ndarray, (..., 3)
    covariance : ndarray, (..., 3, 3)

    Returns
    -------
    value, standard_error : ndarray, (...)
    """
    weights, info = _stiffness_weights(covariance)
    return np.sum(weights * np.asarray(residual, dtype=float), axis=-1), np.sqrt(1.0 / info)


def signature_contrasts(residual, covariance):
    """Stiffness change and loss-factor change of one deviation, jointly, with their covariance.

    ``(s, t) = A r`` with the first row of ``A`` the GLS weights of :func:`stiffness_change`
    and the second :data:`LOSS_FACTOR_CONTRAST` (:func:`loss_factor_change`); covariance ``A C A'``.
    Tracking these two contrasts bin by bin (rather than the mean deviation vector, whose
    components weigh the bins differently) keeps each one consistent across a step change:
    a gain error leaves ``t`` at zero in every bin, before and after.

    Parameters
    ----------
    residual : ndarray, (3,)
    covariance : ndarray, (3, 3)

    Returns
    -------
    values : ndarray, (2,)
    covariance : ndarray, (2, 2)
    """
    values, contrast_covariance = many_signature_contrasts(np.asarray(residual, dtype=float)[None],
                                                           np.asarray(covariance, dtype=float)[None])
    return values[0], contrast_covariance[0]


def many_signature_contrasts(residual, covariance):
    """:func:`signature_contrasts` of many deviations at once, equal to the last bit.

    Parameters
    ----------
    residual : ndarray, (m, 3)
    covariance : ndarray, (m, 3, 3)

    Returns
    -------
    values : ndarray, (m, 2)
    covariance : ndarray, (m, 2, 2)
    """
    C = np.asarray(covariance, dtype=float)
    A = np.empty(C.shape[:-2] + (2, 3))
    A[..., 0, :] = _stiffness_weights(C)[0]
    A[..., 1, :] = LOSS_FACTOR_CONTRAST
    values = (A @ np.asarray(residual, dtype=float)[..., None])[..., 0]
    return values, A @ C @ np.swapaxes(A, -1, -2)


def loss_factor_change(residual, covariance):
    """Log change of the whole-belt loss factor ``a1/b1``: ``dev(c) - dev(k_d)``, with its se.

    Parameters
    ----------
    residual : ndarray, (..., 3)
    covariance : ndarray, (..., 3, 3)

    Returns
    -------
    value, standard_error : ndarray, (...)
    """
    contrast = LOSS_FACTOR_CONTRAST
    value = np.asarray(residual, dtype=float) @ contrast
    var = np.einsum("i,...ij,j->...", contrast, np.asarray(covariance, dtype=float), contrast)
    return value, np.sqrt(var)
