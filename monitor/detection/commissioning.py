"""Learning a belt's baseline from its healthy commissioning windows (:func:`fit_baseline`).

The steps, each a function here:

1. :func:`commissioning_data` - the usable windows (positive stiffnesses, a temperature), their
   log observables and covariances, standardised operating points ``(M, f, T)`` and time bins;
   windows are weighted so that each bin (one operating period) counts once;
2. :func:`choose_degree` - per observable, the polynomial degree with the least out-of-fold
   RMS of the bin means under grouped K-fold cross-validation (the folds never split a bin);
3. the spread (:func:`_spread_from_bins`): the covariance of the out-of-fold bin-mean
   residuals less the mean noise covariance of those means, what the baseline will miss at an
   operating point it has not seen; and the leverage share (:func:`with_leverage_share`):
   that error is larger where commissioning was sparse, so the squared residuals of the bins
   are regressed on their out-of-fold leverage;
4. :func:`commissioning_summary` - the domain and what the commissioning data was;
5. :func:`isolation_training` - the isolation forest's training deviations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from monitor.detection.baseline import SPREAD_FLOOR, CommissioningSummary, OperatingDomain
from monitor.detection.deviations import PooledBins, pool_bins
from monitor.detection.learned_baseline import LearnedBaseline, PolynomialModel
from monitor.detection.observables import OBSERVABLES, observe
from monitor.detection.rubber_drift import fit_ratios
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.times import iso_utc, now_iso, times_ns

__all__ = [
    "DEGREES",
    "CommissioningData",
    "DegreeChoice",
    "fit_baseline",
    "commissioning_data",
    "grouped_folds",
    "choose_degree",
    "with_leverage_share",
    "commissioning_summary",
    "isolation_training",
]

#: Degrees tried by :func:`fit_baseline`.
DEGREES = (1, 2, 3, 4)
#: Fewest distinct operating bins per regression term for a degree to be tried.
_BINS_PER_TERM = 3
#: Largest number of standardised deviations kept for the isolation forest.
_ISOLATION_SAMPLES = 2000


@dataclass(frozen=True)
class CommissioningData:
    """The usable commissioning windows of one belt (``n`` of them), ready for the regressions.

    Attributes
    ----------
    used : ndarray of bool
        Over the given windows: True for those used (positive stiffnesses and a temperature).
    operating : ndarray, (n, 3)
        ``(M, f, T)``.
    features : ndarray, (n, 3)
        ``operating`` standardised by ``feature_mean`` and ``feature_scale``.
    feature_mean, feature_scale : tuple of 3 float
    log_values : ndarray, (n, 3)
        Log whole-belt observables.
    window_covariance : ndarray, (n, 3, 3)
    t_start_s, t_end_s : ndarray, (n,)
        Window times, s since the epoch.
    bins : ndarray of int, (n,)
        Time bin of each window, ``floor(t_start / bin_s)``.
    bin_of : ndarray of int, (n,)
        Index of each window's bin among the distinct bins (in increasing order).
    n_bins : int
        Distinct bins.
    weight : ndarray, (n,)
        ``1 / (windows in the bin)``: every bin counts once.
    """

    used: np.ndarray
    operating: np.ndarray
    features: np.ndarray
    feature_mean: tuple[float, ...]
    feature_scale: tuple[float, ...]
    log_values: np.ndarray
    window_covariance: np.ndarray
    t_start_s: np.ndarray
    t_end_s: np.ndarray
    bins: np.ndarray
    bin_of: np.ndarray
    n_bins: int
    weight: np.ndarray

    def bin_sums(self, values: np.ndarray) -> np.ndarray:
        """Weighted sums per bin of per-window ``values``: each bin's mean, (n_bins,)."""
        return np.bincount(self.bin_of, weights=values * self.weight, minlength=self.n_bins)


@dataclass(frozen=True)
class DegreeChoice:
    """The degree cross-validation chose for one observable, and the fit at it.

    Attributes
    ----------
    model : PolynomialModel
        Fitted on every window, with its information inverse (no leverage share yet).
    out_of_fold : ndarray, (n,)
        The out-of-fold predictions at the chosen degree.
    rms : dict
        ``{degree: out-of-fold RMS of the bin means}`` of every degree tried.
    """

    model: PolynomialModel
    out_of_fold: np.ndarray
    rms: dict


def fit_baseline(
    windows: pd.DataFrame,
    belt: BeltDescription | None = None,
    rejects: pd.DataFrame | None = None,
    bin_s: float = 3600.0,
    degrees=DEGREES,
    n_splits: int = 5,
    ridge_alpha: float = 1e-6,
    domain_tolerance: float = 0.02,
    created_utc: str | None = None,
) -> LearnedBaseline:
    """Learn one belt's baseline from its healthy commissioning windows.

    For each observable, the log is regressed on polynomial features (all interactions) of
    standardised ``(M, f, T)``; windows are weighted so that each time bin (one operating
    period) counts once. The degree is chosen per observable by grouped K-fold
    cross-validation (the folds never split a bin), minimising the out-of-fold RMS of the bin
    means. The spread is the covariance of the out-of-fold bin-mean residuals less the mean
    noise covariance of those means; it is what the baseline will miss at an operating point
    it has not seen. That error is larger where commissioning was sparse (near the corners of
    the domain): the squared out-of-fold residuals of the bins are regressed on their
    out-of-fold leverage (non-negative least squares), and each variance is scaled by
    ``(1 - phi) + phi h / h_mean`` at a point of leverage ``h``, ``phi`` the share of the error
    that grows with the leverage (:meth:`PolynomialModel.spread_factor`). The isolation forest's
    training data are the out-of-fold deviations of the windows standardised exactly as
    detection standardises new ones: by the window covariance plus the baseline's covariance at
    the window's own operating point (:meth:`LearnedBaseline.predict`).

    Parameters
    ----------
    windows : DataFrame
        Accepted windows of **one** belt in healthy condition, covering its operating range
        (columns of ``windows.parquet``).
    belt : BeltDescription, optional
        The belt (default the ST1600 specimen); its ``belt_id`` must match the windows'.
    rejects : DataFrame, optional
        The commissioning rejects (for the reference reject fraction).
    bin_s : float
        Width of the time bins, s (the detector's bins).
    degrees : sequence of int
        Polynomial degrees to try.
    n_splits : int
        Folds of the cross-validation.
    ridge_alpha : float
        Ridge penalty on standardised features (only to keep the solve well conditioned).
    domain_tolerance : float
        Fraction of each commissioning range accepted outside it.
    created_utc : str, optional
        Creation time to record (default now).

    Returns
    -------
    LearnedBaseline

    Raises
    ------
    InputDataError
        When the windows hold several belts, too few operating periods, or lack columns.
    """
    if n_splits < 2:
        raise ValueError(f"the cross-validation needs at least 2 folds, got n_splits={n_splits}")
    belt = _commissioned_belt(windows, belt)
    data = commissioning_data(windows, belt, bin_s)
    tried = [d for d in degrees if _degree_fits(d, data.n_bins, n_splits)]
    if not tried:
        raise InputDataError(
            f"commissioning covers only {data.n_bins} time bins of {bin_s:g} s; a baseline needs at least "
            f"{_fewest_bins(min(degrees), n_splits)} spread over the operating range"
        )
    folds = grouped_folds(data, n_splits)
    choices = [choose_degree(data, folds, j, tried, ridge_alpha) for j in range(len(OBSERVABLES))]
    residual = data.log_values - np.stack([c.out_of_fold for c in choices], axis=1)
    pooled = pool_bins(data.bins, residual, data.window_covariance, np.zeros_like(data.window_covariance),
                       data.t_start_s, data.t_end_s)
    spread = _spread_from_bins(pooled.residual, pooled.noise_covariance)
    models = tuple(with_leverage_share(data, folds, c.model, pooled, j, ridge_alpha) for j, c in enumerate(choices))
    summary = commissioning_summary(windows, rejects, data, bin_s, _cross_validation(choices, models, pooled, spread))
    baseline = LearnedBaseline(
        belt=belt,
        feature_mean=data.feature_mean,
        feature_scale=data.feature_scale,
        models=models,
        spread=spread,
        domain=_domain(data, domain_tolerance),
        commissioning=summary,
        isolation_training=np.zeros((0, 3)),
        created_utc=created_utc or now_iso(),
    )
    return replace(baseline, isolation_training=isolation_training(baseline, data, residual),
                   rubber_reference=_rubber_reference(windows))


def _rubber_reference(windows: pd.DataFrame) -> tuple[float, float, float] | None:
    """The commissioning windows' ratios of the rubber's parameters to the laws (None when undetermined)."""
    try:
        fit = fit_ratios(windows, CombinedLaw.from_paper())
    except InputDataError:
        return None
    return tuple(float(v) for v in fit.values) if np.all(np.isfinite(fit.values)) else None


def _commissioned_belt(windows: pd.DataFrame, belt: BeltDescription | None) -> BeltDescription:
    """The belt the windows are of (one belt, matching ``belt`` when given)."""
    if len(windows) == 0:
        raise InputDataError("no accepted windows to learn a baseline from")
    belts = pd.unique(windows["belt_id"].astype(str)) if "belt_id" in windows else np.array([])
    if len(belts) != 1:
        raise InputDataError(f"a baseline is learned for one belt; the windows hold {len(belts)}: {', '.join(map(str, belts))}")
    belt = belt or BeltDescription(belt_id=str(belts[0]))
    if belt.belt_id != str(belts[0]):
        raise InputDataError(f"belt description is for {belt.belt_id!r}, the windows for {belts[0]!r}")
    return belt


def commissioning_data(windows: pd.DataFrame, belt: BeltDescription, bin_s: float) -> CommissioningData:
    """The usable windows of one belt, observed, standardised and binned.

    Raises
    ------
    InputDataError
        When no window has positive stiffnesses and a temperature, or columns are missing.
    """
    from sklearn.preprocessing import StandardScaler

    obs = observe(windows, belt.geometry)
    t0 = times_ns(windows["t_start"]) / 1e9
    t1 = times_ns(windows["t_end"]) / 1e9
    keep = obs.valid & np.isfinite(obs.temperature_C)
    if not np.any(keep):
        raise InputDataError("no commissioning window has positive stiffness and a temperature")
    X = np.stack([obs.amplitude_mm, obs.frequency_Hz, obs.temperature_C], axis=1)[keep]
    bins = np.floor(t0[keep] / bin_s).astype(np.int64)
    _, bin_of, per_bin = np.unique(bins, return_inverse=True, return_counts=True)
    scaler = StandardScaler().fit(X)
    return CommissioningData(
        used=keep, operating=X, features=scaler.transform(X),
        feature_mean=tuple(float(v) for v in scaler.mean_), feature_scale=tuple(float(v) for v in scaler.scale_),
        log_values=obs.log_values[keep], window_covariance=obs.covariance[keep], t_start_s=t0[keep], t_end_s=t1[keep],
        bins=bins, bin_of=bin_of, n_bins=int(per_bin.size), weight=1.0 / per_bin[bin_of],
    )


def grouped_folds(data: CommissioningData, n_splits: int) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``(train, test)`` window indices of grouped K-fold cross-validation: no bin is split."""
    from sklearn.model_selection import GroupKFold

    folds = min(n_splits, data.n_bins)
    return tuple(GroupKFold(n_splits=folds).split(data.features, groups=data.bins))


def choose_degree(data: CommissioningData, folds, j: int, degrees, ridge_alpha: float) -> DegreeChoice:
    """The degree of observable ``j`` with the least out-of-fold RMS of the bin means, and the fit at it."""
    y = data.log_values[:, j]
    predictions = {d: _out_of_fold(data, folds, y, d, ridge_alpha) for d in degrees}
    rms = {d: float(np.sqrt(np.mean(data.bin_sums(y - p) ** 2))) for d, p in predictions.items()}
    best = min(rms, key=rms.get)
    return DegreeChoice(_fit_polynomial(data, y, best, ridge_alpha), predictions[best], rms)


def _out_of_fold(data: CommissioningData, folds, y: np.ndarray, degree: int, ridge_alpha: float) -> np.ndarray:
    """Each window's prediction by the fit on the folds that do not hold it."""
    Z, weight = data.features, data.weight
    pred = np.zeros(len(Z))
    for train, test in folds:
        model = _polynomial_pipeline(degree, ridge_alpha).fit(Z[train], y[train], ridge__sample_weight=weight[train])
        pred[test] = model.predict(Z[test])
    return pred


def _fit_polynomial(data: CommissioningData, y: np.ndarray, degree: int, ridge_alpha: float) -> PolynomialModel:
    """The weighted ridge fit of ``y`` on every window, with the inverse of its information."""
    Z, weight = data.features, data.weight
    final = _polynomial_pipeline(degree, ridge_alpha).fit(Z, y, ridge__sample_weight=weight)
    poly, ridge = final.named_steps["polynomialfeatures"], final.named_steps["ridge"]
    model = PolynomialModel(degree, tuple(tuple(int(v) for v in p) for p in poly.powers_),
                            tuple(float(c) for c in ridge.coef_), float(ridge.intercept_))
    F = np.column_stack([np.ones(len(Z)), model.terms(Z)])
    return replace(model, information_inverse=_information_inverse(F, weight, ridge_alpha))


def with_leverage_share(data: CommissioningData, folds, model: PolynomialModel, pooled: PooledBins, j: int,
                        ridge_alpha: float) -> PolynomialModel:
    """``model`` with the share of its error that grows with the leverage (:func:`_leverage_share`).

    The baseline is worse where commissioning was sparse: how the error of the bins (their
    squared out-of-fold residual ``pooled.residual[:, j]`` less its noise variance) grows with
    their out-of-fold leverage is learned on the scale of the final fit's leverage, whose
    information inverse is inflated by ``folds / (folds - 1)`` (each out-of-fold fit saw that
    much less data).
    """
    Z, weight = data.features, data.weight
    F = np.column_stack([np.ones(len(Z)), model.terms(Z)])
    leverage = np.zeros(len(Z))
    for train, test in folds:
        A = _information_inverse(F[train], weight[train], ridge_alpha)
        leverage[test] = np.einsum("ij,jk,ik->i", F[test], A, F[test])
    per_bin = data.bin_sums(leverage)
    excess = pooled.residual[:, j] ** 2 - pooled.noise_covariance[:, j, j]
    inflation = len(folds) / (len(folds) - 1)
    return replace(model, information_inverse=model.information_inverse * inflation,
                   leverage_share=_leverage_share(per_bin, excess), leverage_mean=float(np.mean(per_bin)))


def _cross_validation(choices, models, pooled: PooledBins, spread: np.ndarray) -> dict:
    """Per observable: the degree chosen, the out-of-fold RMS of every degree tried (percent), the
    leverage share and the fraction of commissioning bins beyond 3 standard deviations."""
    z_bins = pooled.residual / np.sqrt(np.diagonal(pooled.noise_covariance + spread, axis1=1, axis2=2))
    return {name: {"degree": model.degree,
                   "oof_bin_rms_percent": {str(d): round(100 * s, 5) for d, s in choice.rms.items()},
                   "leverage_share": round(model.leverage_share, 4),
                   "fraction_beyond_3_sd": round(float(np.mean(np.abs(z_bins[:, j]) > 3)), 5)}
            for j, (name, choice, model) in enumerate(zip(OBSERVABLES, choices, models))}


def _domain(data: CommissioningData, tolerance: float) -> OperatingDomain:
    """The box of the commissioning operating points, with ``tolerance``."""
    lo, hi = data.operating.min(axis=0), data.operating.max(axis=0)
    return OperatingDomain(*((float(a), float(b)) for a, b in zip(lo, hi)), tolerance=tolerance)


def commissioning_summary(windows: pd.DataFrame, rejects: pd.DataFrame | None, data: CommissioningData,
                          bin_s: float, cross_validation: dict) -> CommissioningSummary:
    """What the commissioning data was: span, windows and bins, reject fraction, noise level."""
    belt_id = str(windows["belt_id"].iloc[0])
    reject_fraction = None
    if rejects is not None:
        n_rej = int((rejects["belt_id"].astype(str) == belt_id).sum()) if "belt_id" in rejects else len(rejects)
        reject_fraction = n_rej / (n_rej + len(windows))
    noise = None
    if "force_residual_N" in windows:
        res_n = windows["force_residual_N"].to_numpy(dtype=float)[data.used]
        res_n = res_n[np.isfinite(res_n) & (res_n > 0)]
        noise = float(np.median(res_n)) if res_n.size else None
    first_bin, last_bin = int(data.bins.min()), int(data.bins.max())
    return CommissioningSummary(
        t_first=iso_utc(int(times_ns(windows["t_start"]).min())),
        t_last=iso_utc(int(times_ns(windows["t_end"]).max())),
        n_windows=int(data.used.sum()), n_bins=data.n_bins, bin_s=float(bin_s),
        bin_coverage=float(data.n_bins / (last_bin - first_bin + 1)),
        reject_fraction=reject_fraction, noise_reference_N=noise, cross_validation=cross_validation,
    )


def isolation_training(baseline: LearnedBaseline, data: CommissioningData, residual: np.ndarray) -> np.ndarray:
    """The isolation forest's training deviations, (m, 3), at most :data:`_ISOLATION_SAMPLES`.

    The out-of-fold ``residual`` of evenly spaced windows on the scale detection scores new ones
    on (:attr:`monitor.detection.deviations.Deviations.standardized`): over the window covariance
    plus ``baseline``'s covariance at the window's own operating point.
    """
    pick = np.arange(len(data.operating))
    if len(pick) > _ISOLATION_SAMPLES:
        pick = np.linspace(0, len(pick) - 1, _ISOLATION_SAMPLES).round().astype(int)
    at = baseline.predict(*data.operating[pick].T).covariance
    return residual[pick] / np.sqrt(np.diagonal(data.window_covariance[pick] + at, axis1=1, axis2=2))


def _polynomial_pipeline(degree: int, alpha: float):
    from sklearn.linear_model import Ridge
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import PolynomialFeatures

    return make_pipeline(PolynomialFeatures(degree, include_bias=False), Ridge(alpha=alpha))


def _psd(matrix: np.ndarray, floor: float) -> np.ndarray:
    """Nearest symmetric matrix with eigenvalues at least ``floor``."""
    sym = (matrix + matrix.T) / 2
    vals, vecs = np.linalg.eigh(sym)
    return (vecs * np.maximum(vals, floor)) @ vecs.T


def _information_inverse(F: np.ndarray, weight: np.ndarray, alpha: float) -> np.ndarray:
    """``(F'WF + alpha I)^-1`` (no penalty on the constant, as the ridge's intercept)."""
    penalty = alpha * np.eye(F.shape[1])
    penalty[0, 0] = 0.0
    return np.linalg.inv(F.T @ (F * weight[:, None]) + penalty)


def _leverage_share(leverage: np.ndarray, excess: np.ndarray) -> float:
    """``phi`` of ``E[excess] = b0 + b1 h`` (``b0, b1 >= 0``, non-negative least squares): ``b1 h_mean / (b0 + b1 h_mean)``.

    ``excess`` is a bin's squared out-of-fold residual less its noise variance, ``h`` its
    out-of-fold leverage. ``b1 h`` is the part of the error that comes from the fit itself: the
    commissioning noise propagated to the prediction (``h`` times the bins' error variance)
    and any misfit that grows where data were sparse; ``b0`` is the rest. Where the
    commissioning noise dominates, ``b0`` is small or, fitted freely, negative, and the whole
    error grows with the leverage (``phi = 1``). ``phi = 0`` (spread the same everywhere) when
    the excess does not grow with ``h``.
    """
    from scipy.optimize import nnls

    (b0, b1), _ = nnls(np.column_stack([np.ones_like(leverage), leverage]), excess)
    at_mean = b1 * float(np.mean(leverage))
    return float(at_mean / (b0 + at_mean)) if b0 + at_mean > 0 else 0.0


def _spread_from_bins(residual: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Covariance of the baseline's error from out-of-fold bin residuals and their noise.

    Moment estimate ``mean(r r') - mean(N)`` (not centred: a bias of the baseline is part of
    its error). Where the noise dominates, that difference is itself uncertain and may come
    out below zero; each variance is kept at least at its own standard error
    ``sd(r_j^2 - N_jj) / sqrt(m)``, since a smaller spread could not be told from zero.
    Correlations are capped at 0.99 and the result made positive definite.
    """
    m = residual.shape[0]
    excess = residual[:, :, None] * residual[:, None, :] - noise  # (m, 3, 3)
    moment = excess.mean(axis=0)
    diag_excess = np.diagonal(excess, axis1=1, axis2=2)
    floor = diag_excess.std(axis=0, ddof=1) / np.sqrt(m) if m > 1 else np.zeros(3)
    var = np.maximum(np.diag(moment), np.maximum(floor, SPREAD_FLOOR))
    sd = np.sqrt(var)
    corr = np.clip(moment / np.outer(sd, sd), -0.99, 0.99)
    np.fill_diagonal(corr, 1.0)
    return _psd(corr * np.outer(sd, sd), SPREAD_FLOOR)


def _n_terms(degree: int) -> int:
    """Terms of a full polynomial in three variables without the constant."""
    return math.comb(degree + 3, 3) - 1


def _degree_fits(degree: int, n_bins: int, n_splits: int) -> bool:
    """Whether ``degree`` is tried on ``n_bins`` bins: at least two folds, and every fold's
    training part (``(folds - 1)/folds`` of the bins) holds :data:`_BINS_PER_TERM` bins per term."""
    folds = min(n_splits, n_bins)
    return folds >= 2 and _n_terms(degree) * _BINS_PER_TERM <= n_bins * (folds - 1) / folds


def _fewest_bins(degree: int, n_splits: int) -> int:
    """The smallest number of bins on which :func:`_degree_fits` tries ``degree``."""
    n_bins = 2
    while not _degree_fits(degree, n_bins, n_splits):
        n_bins += 1
    return n_bins
