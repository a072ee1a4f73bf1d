"""Whole-belt observables of each window and their uncertainty-weighted deviation from a baseline.

Detection is driven by quantities that are well determined in every regime (PHYSICS.md
section 5), taken for the **whole belt** (cords and rubber together), where the signatures of
the causes are clean:

================  ===========================  =====================================
observable        definition                   unit
================  ===========================  =====================================
static stiffness  ``k_s = a0 / x0``            N/mm
dynamic stiffness ``k_d = b1 / M``             N/mm (the storage stiffness)
damping coeff.    ``c = a1 / (w M)``           N*s/mm (the loss stiffness over ``w``)
================  ===========================  =====================================

They are handled as natural logarithms, so a deviation of 0.01 is a 1 % change and a
load-cell gain error ``g`` moves all three by ``log(1 + g)``. The whole-belt loss factor is
``a1/b1 = w c / k_d``; its log change is ``dev(c) - dev(k_d)``.

Each quantity is an affine function of the rubber observable the inversion reports
(``k_s = S_c E_f/L + (S_m/L) q0``, ``k_d = S_c E_f/L + (S_m/L) E'``,
``w c = S_c w eta_f/L + (S_m/L) E''``), so their covariance is ``(S_m/L)^2`` times the covariance
of ``(q0, E', E'')``, which the windows carry as standard errors and correlations.

:func:`whole_belt_log` gives the same observables from the belt model (cords, geometry and a
rubber, :meth:`monitor.physics.model.Belt.steady_state`), for baselines and for the truth of simulations.

A deviation is ``log(measured) - log(baseline)``; its covariance is the window's (from the
identification) plus the baseline's spread at that operating point. Windows of one time bin
share their operating point and therefore their baseline error: :func:`pool_bins` averages
their deviations by the window covariances and adds the baseline spread once, undivided.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.model import BeltGeometry, StandardLinearSolid
from monitor.times import times_ns  # noqa: F401 (re-exported until importers move)

__all__ = [
    "OBSERVABLES",
    "REQUIRED_COLUMNS",
    "whole_belt_log",
    "degumming_loss_factor_ratio",
    "Observations",
    "observe",
    "Deviations",
    "compute_deviations",
    "DeviationSums",
    "PooledBins",
    "pool_bins",
    "stiffness_change",
    "loss_factor_change",
    "signature_contrasts",
    "LOSS_FACTOR_CONTRAST",
    "MEAN_CONTRASTS",
]

#: Names of the whole-belt observables, in column order of every array here.
OBSERVABLES: tuple[str, ...] = ("static_stiffness", "dynamic_stiffness", "damping_coefficient")

#: Columns a windows frame must have for detection.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "belt_id", "t_start", "t_end", "frequency_Hz", "amplitude_mm", "offset_mm", "temperature_C",
    "a0_N", "a1_N", "b1_N", "relaxed_MPa_se", "storage_MPa_se", "loss_MPa_se",
    "corr_relaxed_storage", "corr_relaxed_loss", "corr_storage_loss",
)

#: Smallest standard error allowed on a log observable (keeps covariances invertible).
_SE_FLOOR = 1e-9




def whole_belt_log(belt: BeltDescription, rubber: StandardLinearSolid, amplitude_mm, frequency_Hz) -> np.ndarray:
    """Log whole-belt observables (:data:`OBSERVABLES`) of a belt with ``rubber`` at ``M``, ``f``.

    ``log(a0/x0), log(b1/M), log(a1/(w M))`` of the steady state (:meth:`monitor.physics.model.Belt.steady_state`);
    none depends on the offset ``x0``.

    Parameters
    ----------
    belt : BeltDescription
        Cords and geometry.
    rubber : StandardLinearSolid or StandardLinearSolidArray
        Scalars, or arrays broadcasting with ``amplitude_mm`` and ``frequency_Hz``.
    amplitude_mm, frequency_Hz : float or ndarray
        ``M`` and ``f``.

    Returns
    -------
    ndarray, (..., 3)
    """
    M = np.asarray(amplitude_mm, dtype=float)
    omega = 2 * np.pi * np.asarray(frequency_Hz, dtype=float)
    coef = belt.belt(rubber).steady_state(M, frequency_Hz, 1.0)  # a0 per mm of offset at x0 = 1 mm
    return np.log(np.stack(np.broadcast_arrays(coef.a0_N, coef.b1_N / M, coef.a1_N / (omega * M)), axis=-1))


def degumming_loss_factor_ratio(log_values, frequency_Hz, belt: BeltDescription, damping_gain: float = 0.0) -> np.ndarray:
    """Rise of the whole-belt log loss factor per unit fall of the log stiffness in an early degumming.

    Degumming (:class:`monitor.datasets.scenario.Degumming`) scales the rubber's springs by ``1 - d`` and its
    dashpot by ``1 + g d``, i.e. ``E*(w) -> (1 - d) E*(w (1 + g d)/(1 - d))``. To first order in
    ``d`` the relaxed modulus falls by ``d q0`` and

        dE' = -d [E' - (1 + g) w dE'/dw],     dE'' = -d [E'' - (1 + g) w dE''/dw],

    where for a standard linear solid with ``x = w tau = (E' - q0)/E''`` (PHYSICS.md section 2)
    ``w dE'/dw = 2 x E''/(1 + x^2)`` and ``w dE''/dw = E'' (1 - x^2)/(1 + x^2)``. The rubber's
    ``q0, E', E''`` at each point are those the given whole-belt observables imply once the cords'
    known part is removed, so the ratio follows the baseline it is computed from (learned or the
    paper's). It is the loss-factor change ``dlog c - dlog k_d`` over minus the stiffness change,
    the plain mean of ``dlog k_s`` and ``dlog k_d``; ``g = 0`` (damping unchanged) gives the
    smallest ratio of any ``g >= 0``. Over the laws' domain it runs from about 0.70 (f 0.12 Hz,
    M 0.75 mm, where ``w tau`` reaches 0.4) to 1.00 (f 0.02 Hz) for ``g = 0``; an exact finite
    ``d`` of 5 % gives up to 2.5 % less than this first-order value.

    Parameters
    ----------
    log_values : ndarray, (..., 3)
        Log whole-belt observables (:data:`OBSERVABLES`) of the healthy belt, e.g. a baseline's.
    frequency_Hz : ndarray, (...)
    belt : BeltDescription
        Cords and geometry.
    damping_gain : float
        ``g``.

    Returns
    -------
    ndarray, (...)
        The ratio; 1 (the limit without dispersion) where the observables imply no rubber
        stiffness to lose.
    """
    k_static, k_dynamic, damping = np.moveaxis(np.exp(np.asarray(log_values, dtype=float)), -1, 0)
    g, cords = belt.geometry, belt.cords
    omega = 2 * np.pi * np.asarray(frequency_Hz, dtype=float)
    area = g.matrix_area_mm2 / g.gauge_length_mm
    cord_stiffness = g.total_cord_area_mm2 * cords.modulus_MPa / g.gauge_length_mm
    relaxed = (k_static - cord_stiffness) / area
    storage = (k_dynamic - cord_stiffness) / area
    loss = omega * (damping - g.total_cord_area_mm2 * cords.damping_MPa_s / g.gauge_length_mm) / area
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where((loss > 0) & (storage > relaxed), (storage - relaxed) / loss, 0.0)
        lag = 1.0 + damping_gain
        d_static = -area * relaxed / k_static
        d_dynamic = -area * (storage - lag * 2 * x * loss / (1 + x**2)) / k_dynamic
        d_damping = -area * (loss - lag * loss * (1 - x**2) / (1 + x**2)) / (omega * damping)
        stiffness = (d_static + d_dynamic) / 2
        ratio = (d_damping - d_dynamic) / -stiffness
    return np.where(np.isfinite(ratio) & (stiffness < 0), ratio, 1.0)


def _require(frame: pd.DataFrame, columns) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise InputDataError(f"windows lack column(s) {', '.join(missing)} needed for detection")


@dataclass(frozen=True)
class Observations:
    """Whole-belt observables of a batch of windows (natural logs), with covariance.

    Attributes
    ----------
    log_values : ndarray, (n, 3)
        ``log`` of :data:`OBSERVABLES`.
    covariance : ndarray, (n, 3, 3)
        Covariance of ``log_values`` from the identification.
    amplitude_mm, frequency_Hz, temperature_C : ndarray, (n,)
        Operating point ``M, f, T`` (``T`` may be NaN when not measured).
    rubber_share : ndarray, (n,)
        Share of the rubber in the static stiffness, ``S_m q0 / (L k_s)``: a degumming that
        lowers the rubber springs by ``d`` lowers ``k_s`` by ``rubber_share * d``.
    valid : ndarray of bool, (n,)
        False where a stiffness or the damping is not positive and finite (such a window
        cannot be compared with a baseline and counts as rejected).
    """

    log_values: np.ndarray
    covariance: np.ndarray
    amplitude_mm: np.ndarray
    frequency_Hz: np.ndarray
    temperature_C: np.ndarray
    rubber_share: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return self.log_values.shape[0]


def observe(windows: pd.DataFrame, geometry: BeltGeometry) -> Observations:
    """Whole-belt observables of every window, with their covariance.

    Parameters
    ----------
    windows : DataFrame
        Accepted windows (columns of :meth:`monitor.physics.inversion.Identification.to_frame`).
    geometry : BeltGeometry
        The belt's section, for the factor ``S_m / L`` between the rubber observables and
        the whole-belt stiffnesses.

    Returns
    -------
    Observations
    """
    _require(windows, [c for c in REQUIRED_COLUMNS if c not in ("belt_id", "t_start", "t_end")])
    col = {name: windows[name].to_numpy(dtype=float) for name in REQUIRED_COLUMNS[3:]}
    relaxed = windows["relaxed_MPa"].to_numpy(dtype=float) if "relaxed_MPa" in windows else np.full(len(windows), np.nan)
    omega = 2 * np.pi * col["frequency_Hz"]
    M, x0 = col["amplitude_mm"], col["offset_mm"]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.stack([col["a0_N"] / x0, col["b1_N"] / M, col["a1_N"] / M], axis=1)  # N/mm
        c = k / np.stack([np.ones_like(omega), np.ones_like(omega), omega], axis=1)
        valid = np.all(np.isfinite(c) & (c > 0), axis=1)
        log_values = np.where(valid[:, None], np.log(np.where(c > 0, c, 1.0)), 0.0)
        scale = geometry.matrix_area_mm2 / geometry.gauge_length_mm
        se = scale * np.stack([col["relaxed_MPa_se"], col["storage_MPa_se"], col["loss_MPa_se"]], axis=1) / k
    se = np.where(np.isfinite(se), np.maximum(se, _SE_FLOOR), np.inf)
    valid &= np.all(np.isfinite(se), axis=1)
    se = np.where(valid[:, None], se, 1.0)
    corr = np.ones((len(windows), 3, 3))
    for (i, j), name in {(0, 1): "corr_relaxed_storage", (0, 2): "corr_relaxed_loss", (1, 2): "corr_storage_loss"}.items():
        r = np.clip(np.nan_to_num(col[name], nan=0.0), -1.0, 1.0)
        corr[:, i, j] = corr[:, j, i] = r
    cov = corr * se[:, :, None] * se[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        share = scale * relaxed / k[:, 0]
    return Observations(log_values, cov, M, col["frequency_Hz"], col["temperature_C"], share, valid)


@dataclass(frozen=True)
class Deviations:
    """Deviation of every window from its baseline, with the two sources of uncertainty.

    Attributes
    ----------
    residual : ndarray, (n, 3)
        ``log(measured) - log(baseline)`` of :data:`OBSERVABLES`.
    window_covariance : ndarray, (n, 3, 3)
        From the identification.
    baseline_covariance : ndarray, (n, 3, 3)
        The baseline's spread at each window's operating point.
    in_domain : ndarray of bool, (n,)
        True where the operating point lies inside the baseline's domain.
    valid : ndarray of bool, (n,)
        See :class:`Observations`.
    rubber_share : ndarray, (n,)
        See :class:`Observations`.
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


def compute_deviations(windows: pd.DataFrame, baseline) -> Deviations:
    """Deviation of every window from ``baseline`` (any object with ``predict`` and ``geometry``).

    Parameters
    ----------
    windows : DataFrame
        Accepted windows of one belt.
    baseline : PaperBaseline or LearnedBaseline
        From :mod:`monitor.detection.baseline`.

    Returns
    -------
    Deviations
    """
    obs = observe(windows, baseline.geometry)
    pred = baseline.predict(obs.amplitude_mm, obs.frequency_Hz, obs.temperature_C)
    residual = np.where(obs.valid[:, None], obs.log_values - pred.log_values, 0.0)
    return Deviations(residual, obs.covariance, pred.covariance, ~pred.extrapolated, obs.valid, obs.rubber_share,
                      pred.log_values)


@dataclass(frozen=True)
class DeviationSums:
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

    def pooled(self):
        """Mean deviation (3,), its noise covariance and the mean baseline covariance (3, 3)."""
        noise = np.linalg.inv(np.asarray(self.information).reshape(3, 3))
        mean = noise @ np.asarray(self.weighted_sum)
        coverage = min(self.duration_s / self.union_s, float(self.n_windows)) if self.union_s > 0 else 1.0
        base = np.asarray(self.baseline_sum).reshape(3, 3) / self.n_windows
        return mean, noise * max(coverage, 1.0), base

    def to_dict(self) -> dict:
        """Plain data."""
        return {"information": list(self.information), "weighted_sum": list(self.weighted_sum),
                "baseline_sum": list(self.baseline_sum), "n_windows": self.n_windows,
                "duration_s": self.duration_s, "union_s": self.union_s, "reach_s": self.reach_s}

    @classmethod
    def from_dict(cls, data: dict) -> "DeviationSums":
        """Inverse of :meth:`to_dict`."""
        return cls(tuple(map(float, data["information"])), tuple(map(float, data["weighted_sum"])),
                   tuple(map(float, data["baseline_sum"])), int(data["n_windows"]), float(data["duration_s"]),
                   float(data["union_s"]), None if data["reach_s"] is None else float(data["reach_s"]))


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
    move them alike, PHYSICS.md section 5).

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
    C = np.asarray(covariance, dtype=float)
    A = np.stack([_stiffness_weights(C)[0], LOSS_FACTOR_CONTRAST])
    return A @ np.asarray(residual, dtype=float), A @ C @ A.T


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
