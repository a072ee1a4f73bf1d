"""Baselines: the whole-belt stiffness and damping a healthy belt shows at a given ``M, f, T``.

Two kinds, one interface (``predict(M, f, T) -> BaselinePrediction``, ``geometry``,
``level_covariance``, ``describe()``):

* :class:`PaperBaseline` - the paper's ST1600 laws (eqs. 5.1-5.3 as printed, or as refit
  from Tables 1, 3, 4; :mod:`monitor.physics.laws`), combined by the stated rule of
  :class:`monitor.physics.laws.CombinedLaw` (each one-variable law a factor relative to the reference
  point M 1.25 mm, f 0.1 Hz, T 20 degC). The predicted rubber parameters are turned into the
  whole-belt observables of :mod:`monitor.detection.deviations` with the belt's cords and geometry.
  Its spread is the laws' misfit on the paper's own tables. A real belt differs from the
  paper's specimen, so this baseline is a rough reference only: use it with caution.
* :class:`LearnedBaseline` - one belt's own baseline, learned from a healthy commissioning
  recording by :func:`fit_baseline`: for each observable, a polynomial regression of its log on
  ``(M, f, T)`` (scikit-learn, standardised features, all interactions up to a degree chosen by
  grouped cross-validation). Its spread is the covariance of the out-of-fold residuals of
  the commissioning bins, less the windows' own noise. It records the domain of the
  commissioning data; outside it, predictions are extrapolations.

A prediction outside the domain is returned, flagged ``extrapolated``; detection does not
accumulate evidence from such windows (their cause is ``out_of_domain``).

Missing temperature: the prediction is averaged over the temperature domain and the variance
of the prediction over that range is added to the spread (temperature matters little for
this belt, Table 4, so the window stays usable).

Serialisation is plain JSON (:func:`baselines_to_json`, :func:`baselines_from_json`; no pickle),
with ``schema_version`` and the package version. The isolation forest of
:mod:`monitor.detection.detector` is not stored: its training data (the commissioning deviations) is,
and it is refitted deterministically on load.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from monitor import __version__
from monitor.detection.deviations import OBSERVABLES, observe, pool_bins, whole_belt_log
from monitor.errors import InputDataError
from monitor.physics import paper
from monitor.physics.description import BeltDescription
from monitor.physics.laws import VARIABLES, CombinedLaw
from monitor.physics.model import BeltGeometry, StandardLinearSolid, StandardLinearSolidArray
from monitor.times import iso_utc, now_iso, times_ns

__all__ = [
    "SCHEMA_VERSION",
    "BaselinePrediction",
    "OperatingDomain",
    "PaperBaseline",
    "PolynomialModel",
    "CommissioningSummary",
    "LearnedBaseline",
    "fit_baseline",
    "baselines_to_json",
    "baselines_from_json",
    "PAPER_CAUTION",
]

#: Version of the baseline JSON layout.
SCHEMA_VERSION = 1
#: Printed when detection falls back to the paper's laws.
PAPER_CAUTION = (
    "no commissioning baseline for this belt: the paper's ST1600 laws are used. A real belt differs "
    "from the paper's specimen by more than the early stage of degumming changes it; expect "
    "deviations and alerts that reflect the belt, not damage. Commission the belt "
    "(belt-monitor baseline fit) before trusting alerts."
)
#: Temperatures at which the prediction is averaged when a window has no temperature.
_TEMPERATURE_GRID_POINTS = 9
#: Smallest variance of the spread of a log observable ((0.001 %)^2).
_SPREAD_FLOOR = 1e-10


@dataclass(frozen=True)
class BaselinePrediction:
    """Baseline values at operating points.

    Attributes
    ----------
    log_values : ndarray, (n, 3)
        ``log`` of :data:`monitor.detection.deviations.OBSERVABLES`.
    covariance : ndarray, (n, 3, 3)
        The baseline's spread at each point.
    extrapolated : ndarray of bool, (n,)
        True outside the baseline's domain.
    """

    log_values: np.ndarray
    covariance: np.ndarray
    extrapolated: np.ndarray


@dataclass(frozen=True)
class OperatingDomain:
    """A box of operating points ``(M, f, T)``.

    Parameters
    ----------
    amplitude_mm, frequency_Hz, temperature_C : (float, float)
        Closed ranges.
    tolerance : float
        Fraction of each range by which a point may lie outside and still count as inside.
    """

    amplitude_mm: tuple[float, float]
    frequency_Hz: tuple[float, float]
    temperature_C: tuple[float, float]
    tolerance: float = 0.0

    def contains(self, amplitude_mm, frequency_Hz, temperature_C) -> np.ndarray:
        """True where every variable lies in its range (a missing temperature counts as inside)."""
        values = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (amplitude_mm, frequency_Hz, temperature_C)))
        ok = np.ones(values[0].shape, dtype=bool)
        for k, ((lo, hi), v) in enumerate(zip(self.ranges(), values)):
            slack = (hi - lo) * self.tolerance + 1e-9 * max(abs(lo), abs(hi), 1.0)
            inside = (v >= lo - slack) & (v <= hi + slack)
            if k == 2:
                inside |= np.isnan(v)
            ok &= inside
        return ok

    def ranges(self) -> tuple[tuple[float, float], ...]:
        """The three ranges in :data:`monitor.physics.laws.VARIABLES` order."""
        return (self.amplitude_mm, self.frequency_Hz, self.temperature_C)

    def to_dict(self) -> dict:
        """Plain data."""
        return {var: list(r) for var, r in zip(VARIABLES, self.ranges())} | {"tolerance": self.tolerance}

    @classmethod
    def from_dict(cls, data: dict) -> "OperatingDomain":
        """Inverse of :meth:`to_dict`."""
        return cls(*(tuple(map(float, data[var])) for var in VARIABLES), float(data.get("tolerance", 0.0)))


def _temperature_averaged(predict_log, M, f, T, domain: OperatingDomain):
    """``predict_log(M, f, T)`` with missing temperatures replaced by an average over the domain.

    Returns the log values (n, 3) and the extra covariance (n, 3, 3) of the prediction over
    the temperature range (zero where the temperature is known).
    """
    M, f, T = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(M, f, T))
    values = np.zeros(M.shape + (3,))
    extra = np.zeros(M.shape + (3, 3))
    known = np.isfinite(T)
    if np.any(known):
        values[known] = predict_log(M[known], f[known], T[known])
    if np.any(~known):
        grid = np.linspace(*domain.temperature_C, _TEMPERATURE_GRID_POINTS)
        m, ff = M[~known], f[~known]
        stack = np.stack([predict_log(m, ff, np.full(m.shape, t)) for t in grid])  # (g, k, 3)
        mean = stack.mean(axis=0)
        dev = stack - mean
        values[~known] = mean
        extra[~known] = np.einsum("gki,gkj->kij", dev, dev) / grid.size
    return values, extra


@dataclass(frozen=True)
class PaperBaseline:
    """The paper's laws as a baseline (see the module docstring).

    Parameters
    ----------
    law : CombinedLaw
    belt : BeltDescription
        Cords and geometry used to turn rubber parameters into whole-belt observables.
    source : str
        ``"refit"`` (Tables 1, 3, 4 refit) or ``"printed"`` (eqs. 5.1-5.3 as printed).
    spread : ndarray, (3, 3)
        Mean outer product of the laws' log residuals on the paper's tables.
    """

    law: CombinedLaw
    belt: BeltDescription
    source: str
    spread: np.ndarray

    kind = "paper"

    @classmethod
    def from_paper(cls, source: str = "refit", belt: BeltDescription | None = None) -> "PaperBaseline":
        """The ST1600 laws, ``source`` ``"refit"`` or ``"printed"``, for ``belt`` (default the specimen)."""
        belt = belt or BeltDescription()
        law = CombinedLaw.from_paper(source)
        residuals = []
        for table in paper.LAW_TABLES.values():
            for row in table.itertuples(index=False):
                T = getattr(row, "temperature_C", paper.REFERENCE_POINT["temperature_C"])
                truth = StandardLinearSolid(row.E_m1_MPa, row.E_m2_MPa, row.eta_m_MPa_s)
                predicted = law.predict(row.amplitude_mm, row.frequency_Hz, T).rubber()
                residuals.append(
                    whole_belt_log(belt, truth, row.amplitude_mm, row.frequency_Hz)
                    - whole_belt_log(belt, predicted, row.amplitude_mm, row.frequency_Hz)
                )
        res = np.array(residuals)
        spread = res.T @ res / len(res) + _SPREAD_FLOOR * np.eye(3)
        return cls(law, belt, source, spread)

    @property
    def geometry(self) -> BeltGeometry:
        """The belt's section."""
        return self.belt.geometry

    @property
    def level_covariance(self) -> np.ndarray:
        """Uncertainty of the baseline's level, common to every window: the whole spread.

        A real belt differs from the paper's specimen as a whole, so the laws' misfit does
        not average out over many windows.
        """
        return self.spread

    @property
    def domain(self) -> OperatingDomain:
        """The laws' domain (M 0.75-1.5 mm, f 0.02-0.12 Hz, T 0-40 degC)."""
        d = self.law.domain()
        return OperatingDomain(*(d[v] for v in VARIABLES))

    def _predict_log(self, M, f, T) -> np.ndarray:
        values = self.law.predict(M, f, T).values
        rubber = StandardLinearSolidArray(values["E_m1_MPa"], values["E_m2_MPa"], values["eta_m_MPa_s"])
        return whole_belt_log(self.belt, rubber, M, f).reshape(-1, 3)

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> BaselinePrediction:
        """Baseline at operating points (1-D arrays of one length)."""
        domain = self.domain
        values, extra = _temperature_averaged(self._predict_log, amplitude_mm, frequency_Hz, temperature_C, domain)
        extrapolated = ~domain.contains(amplitude_mm, frequency_Hz, temperature_C)
        return BaselinePrediction(values, self.spread + extra, extrapolated)

    def describe(self) -> dict:
        """What a report shows about this baseline."""
        return {"kind": self.kind, "source": self.source, "belt_id": self.belt.belt_id,
                "spread_percent": (100 * np.sqrt(np.diag(self.spread))).round(4).tolist(),
                "domain": self.domain.to_dict(), "caution": PAPER_CAUTION}


@dataclass(frozen=True)
class PolynomialModel:
    """``y = intercept + sum_k coef_k prod_j z_j^p_kj`` on standardised features ``z``.

    Parameters
    ----------
    degree : int
    powers : tuple of tuple of int
        One row per term (scikit-learn's ``PolynomialFeatures.powers_`` without the bias).
    coefficients : tuple of float
    intercept : float
    information_inverse : ndarray, (k + 1, k + 1), optional
        ``(F'WF)^-1`` of the fit (``F`` the terms with a leading 1, ``W`` the bin weights), for
        the leverage of a new point.
    leverage_share : float
        ``phi`` in [0, 1]: the share of the baseline's error variance (at the mean leverage)
        that grows in proportion to the leverage, learned from the commissioning residuals
        (see :func:`fit_baseline`); the rest is the same everywhere.
    leverage_mean : float
        Mean leverage of the commissioning bins, at which the spread is the stated one.
    """

    degree: int
    powers: tuple[tuple[int, ...], ...]
    coefficients: tuple[float, ...]
    intercept: float
    information_inverse: np.ndarray | None = field(default=None, compare=False)
    leverage_share: float = 0.0
    leverage_mean: float = 0.0

    def terms(self, z: np.ndarray) -> np.ndarray:
        """The regression terms ``prod_j z_j^p_kj``, (n, k)."""
        P = np.asarray(self.powers, dtype=int).reshape(-1, z.shape[1])
        powers = z[:, :, None] ** np.arange(P.max(initial=0) + 1, dtype=float)  # (n, 3, degree + 1)
        out = np.ones((z.shape[0], P.shape[0]))
        for j in range(P.shape[1]):
            out *= powers[:, j, P[:, j]]
        return out

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return self.terms(z) @ np.asarray(self.coefficients) + self.intercept

    def leverage(self, z: np.ndarray) -> np.ndarray:
        """``f(z)' (F'WF)^-1 f(z)`` with ``f = (1, terms)``: the fit's variance at ``z`` in bins."""
        F = np.column_stack([np.ones(len(z)), self.terms(z)])
        return np.einsum("ij,jk,ik->i", F, self.information_inverse, F)

    def spread_factor(self, z: np.ndarray) -> np.ndarray:
        """Factor on the spread's variance at ``z``: ``(1 - phi) + phi h / h_mean`` (1 without leverage data)."""
        if self.information_inverse is None or self.leverage_mean <= 0:
            return np.ones(len(z))
        return (1.0 - self.leverage_share) + self.leverage_share * self.leverage(z) / self.leverage_mean

    def to_dict(self) -> dict:
        """Plain data."""
        out = {"degree": self.degree, "powers": [list(p) for p in self.powers],
               "coefficients": list(self.coefficients), "intercept": self.intercept}
        if self.information_inverse is not None:
            out.update(information_inverse=self.information_inverse.tolist(), leverage_share=self.leverage_share,
                       leverage_mean=self.leverage_mean)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "PolynomialModel":
        """Inverse of :meth:`to_dict`.

        Files written before the share was introduced store a gain ``g`` of
        ``(1 + g h)/(1 + g h_mean)``: the same factor with ``phi = g h_mean/(1 + g h_mean)``.
        """
        inverse = data.get("information_inverse")
        h_mean = float(data.get("leverage_mean", 0.0))
        if "leverage_share" in data:
            share = float(data["leverage_share"])
        else:
            gain = float(data.get("leverage_gain", 0.0))
            share = gain * h_mean / (1.0 + gain * h_mean)
        return cls(int(data["degree"]), tuple(tuple(int(v) for v in p) for p in data["powers"]),
                   tuple(float(c) for c in data["coefficients"]), float(data["intercept"]),
                   None if inverse is None else np.asarray(inverse, dtype=float), share, h_mean)


@dataclass(frozen=True)
class CommissioningSummary:
    """What the commissioning data was and how well the baseline explains it.

    Attributes
    ----------
    t_first, t_last : str
        ISO-8601 UTC span of the commissioning windows.
    n_windows, n_bins : int
        Windows used and time bins they fall in (distinct operating periods).
    bin_s : float
        Width of the time bins, s.
    bin_coverage : float
        Fraction of the bins between the first and last that hold data.
    reject_fraction : float or None
        Rejected / (rejected + accepted) windows, when the rejects were given.
    noise_reference_N : float or None
        Median residual standard deviation of the force fits (the healthy noise level).
    cross_validation : dict
        Per observable: out-of-fold RMS of the bin residuals for every degree tried, the
        degree chosen, and the fraction of commissioning bins beyond 3 standard deviations.
    """

    t_first: str
    t_last: str
    n_windows: int
    n_bins: int
    bin_s: float
    bin_coverage: float
    reject_fraction: float | None
    noise_reference_N: float | None
    cross_validation: dict = field(default_factory=dict)


#: Input features of a learned baseline, in order.
FEATURES = VARIABLES


@dataclass(frozen=True)
class LearnedBaseline:
    """One belt's own baseline (see :func:`fit_baseline`).

    Attributes
    ----------
    belt : BeltDescription
    feature_mean, feature_scale : tuple of float
        Standardisation of ``(M, f, T)``.
    models : tuple of PolynomialModel
        One per observable.
    spread : ndarray, (3, 3)
        Covariance of the baseline's error at an operating point of average leverage
        (:meth:`spread_at` scales it to each point).
    domain : OperatingDomain
        Of the commissioning data.
    commissioning : CommissioningSummary
    isolation_training : ndarray, (m, 3)
        Standardised out-of-fold deviations of the commissioning windows (training data of the
        isolation forest).
    created_utc : str
    package_version : str
    """

    belt: BeltDescription
    feature_mean: tuple[float, ...]
    feature_scale: tuple[float, ...]
    models: tuple[PolynomialModel, ...]
    spread: np.ndarray
    domain: OperatingDomain
    commissioning: CommissioningSummary
    isolation_training: np.ndarray
    created_utc: str
    package_version: str = __version__

    kind = "learned"

    @property
    def geometry(self) -> BeltGeometry:
        """The belt's section."""
        return self.belt.geometry

    @property
    def level_covariance(self) -> np.ndarray:
        """Uncertainty of the baseline's level, common to every window: ``spread / n_bins``.

        The regression is learned from ``n_bins`` operating periods, so its mean over the
        operating range is known to about that; a change estimated from many bins cannot be
        more precise than this, however many bins it averages.
        """
        return self.spread / max(self.commissioning.n_bins, 1)

    def _standardise(self, M, f, T) -> np.ndarray:
        return (np.stack([M, f, T], axis=1) - np.asarray(self.feature_mean)) / np.asarray(self.feature_scale)

    def _predict_log(self, M, f, T) -> np.ndarray:
        z = self._standardise(M, f, T)
        return np.stack([model(z) for model in self.models], axis=1)

    def spread_at(self, amplitude_mm, frequency_Hz, temperature_C) -> np.ndarray:
        """The spread at each operating point, (n, 3, 3): larger where commissioning was sparse.

        Each variance is scaled by its model's :meth:`PolynomialModel.spread_factor`; the
        correlations are those of :attr:`spread`. A missing temperature takes the middle of
        the domain.
        """
        M, f, T = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(amplitude_mm, frequency_Hz, temperature_C))
        T = np.where(np.isfinite(T), T, np.mean(self.domain.temperature_C))
        z = self._standardise(M, f, T)
        scale = np.sqrt(np.stack([model.spread_factor(z) for model in self.models], axis=1))
        return self.spread[None] * scale[:, :, None] * scale[:, None, :]

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> BaselinePrediction:
        """Baseline at operating points (1-D arrays of one length)."""
        values, extra = _temperature_averaged(self._predict_log, amplitude_mm, frequency_Hz, temperature_C, self.domain)
        extrapolated = ~self.domain.contains(amplitude_mm, frequency_Hz, temperature_C)
        return BaselinePrediction(values, self.spread_at(amplitude_mm, frequency_Hz, temperature_C) + extra, extrapolated)

    def describe(self) -> dict:
        """What a report shows about this baseline."""
        c = self.commissioning
        return {"kind": self.kind, "belt_id": self.belt.belt_id, "created_utc": self.created_utc,
                "commissioning": f"{c.t_first} to {c.t_last}, {c.n_windows} windows in {c.n_bins} bins",
                "degrees": [m.degree for m in self.models],
                "spread_percent": (100 * np.sqrt(np.diag(self.spread))).round(4).tolist(),
                "domain": self.domain.to_dict()}

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        c = self.commissioning
        return {
            "kind": self.kind,
            "belt": self.belt.to_strings(),
            "created_utc": self.created_utc,
            "package_version": self.package_version,
            "observables": list(OBSERVABLES),
            "features": list(FEATURES),
            "feature_mean": list(self.feature_mean),
            "feature_scale": list(self.feature_scale),
            "models": [m.to_dict() for m in self.models],
            "spread": self.spread.tolist(),
            "domain": self.domain.to_dict(),
            "commissioning": {
                "t_first": c.t_first, "t_last": c.t_last, "n_windows": c.n_windows, "n_bins": c.n_bins,
                "bin_s": c.bin_s, "bin_coverage": c.bin_coverage, "reject_fraction": c.reject_fraction,
                "noise_reference_N": c.noise_reference_N, "cross_validation": c.cross_validation,
            },
            "isolation_training": np.round(self.isolation_training, 6).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "LearnedBaseline":
        """Inverse of :meth:`to_dict`."""
        if list(data.get("observables", [])) != list(OBSERVABLES) or list(data.get("features", [])) != list(FEATURES):
            raise InputDataError("baseline was made for other observables or features than this version uses")
        c = data["commissioning"]
        return cls(
            belt=BeltDescription.from_mapping(data["belt"]),
            feature_mean=tuple(map(float, data["feature_mean"])),
            feature_scale=tuple(map(float, data["feature_scale"])),
            models=tuple(PolynomialModel.from_dict(m) for m in data["models"]),
            spread=np.asarray(data["spread"], dtype=float).reshape(3, 3),
            domain=OperatingDomain.from_dict(data["domain"]),
            commissioning=CommissioningSummary(
                c["t_first"], c["t_last"], int(c["n_windows"]), int(c["n_bins"]), float(c["bin_s"]),
                float(c["bin_coverage"]), c.get("reject_fraction"), c.get("noise_reference_N"),
                dict(c.get("cross_validation", {})),
            ),
            isolation_training=np.asarray(data["isolation_training"], dtype=float).reshape(-1, 3),
            created_utc=str(data["created_utc"]),
            package_version=str(data.get("package_version", "")),
        )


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
    var = np.maximum(np.diag(moment), np.maximum(floor, _SPREAD_FLOOR))
    sd = np.sqrt(var)
    corr = np.clip(moment / np.outer(sd, sd), -0.99, 0.99)
    np.fill_diagonal(corr, 1.0)
    return _psd(corr * np.outer(sd, sd), _SPREAD_FLOOR)


#: Degrees tried by :func:`fit_baseline`.
DEGREES = (1, 2, 3, 4)
#: Fewest distinct operating bins per regression term for a degree to be tried.
_BINS_PER_TERM = 3
#: Largest number of standardised deviations kept for the isolation forest.
_ISOLATION_SAMPLES = 2000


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
    from sklearn.model_selection import GroupKFold
    from sklearn.preprocessing import StandardScaler

    if n_splits < 2:
        raise ValueError(f"the cross-validation needs at least 2 folds, got n_splits={n_splits}")
    if len(windows) == 0:
        raise InputDataError("no accepted windows to learn a baseline from")
    belts = pd.unique(windows["belt_id"].astype(str)) if "belt_id" in windows else np.array([])
    if len(belts) != 1:
        raise InputDataError(f"a baseline is learned for one belt; the windows hold {len(belts)}: {', '.join(map(str, belts))}")
    belt = belt or BeltDescription(belt_id=str(belts[0]))
    if belt.belt_id != str(belts[0]):
        raise InputDataError(f"belt description is for {belt.belt_id!r}, the windows for {belts[0]!r}")

    obs = observe(windows, belt.geometry)
    t0 = times_ns(windows["t_start"]) / 1e9
    t1 = times_ns(windows["t_end"]) / 1e9
    keep = obs.valid & np.isfinite(obs.temperature_C)
    if not np.any(keep):
        raise InputDataError("no commissioning window has positive stiffness and a temperature")
    X = np.stack([obs.amplitude_mm, obs.frequency_Hz, obs.temperature_C], axis=1)[keep]
    Y = obs.log_values[keep]
    window_cov = obs.covariance[keep]
    bins = np.floor(t0[keep] / bin_s).astype(np.int64)
    _, bin_of, per_bin = np.unique(bins, return_inverse=True, return_counts=True)
    n_bins = per_bin.size
    weight = 1.0 / per_bin[bin_of]
    scaler = StandardScaler().fit(X)
    Z = scaler.transform(X)
    folds = min(n_splits, n_bins)
    tried = [d for d in degrees if _degree_fits(d, n_bins, n_splits)]
    if not tried:
        raise InputDataError(
            f"commissioning covers only {n_bins} time bins of {bin_s:g} s; a baseline needs at least "
            f"{_fewest_bins(min(degrees), n_splits)} spread over the operating range"
        )
    splits = list(GroupKFold(n_splits=folds).split(Z, groups=bins))

    def out_of_fold(j: int, degree: int) -> np.ndarray:
        pred = np.zeros(len(Z))
        for train, test in splits:
            model = _polynomial_pipeline(degree, ridge_alpha).fit(Z[train], Y[train, j], ridge__sample_weight=weight[train])
            pred[test] = model.predict(Z[test])
        return pred

    def out_of_fold_leverage(model: PolynomialModel) -> np.ndarray:
        F = np.column_stack([np.ones(len(Z)), model.terms(Z)])
        lev = np.zeros(len(Z))
        for train, test in splits:
            A = _information_inverse(F[train], weight[train], ridge_alpha)
            lev[test] = np.einsum("ij,jk,ik->i", F[test], A, F[test])
        return lev

    def bin_rms(residual: np.ndarray) -> float:
        sums = np.bincount(bin_of, weights=residual * weight, minlength=n_bins)
        return float(np.sqrt(np.mean(sums**2)))

    models, oof, cv = [], np.zeros_like(Y), {}
    for j, name in enumerate(OBSERVABLES):
        scores = {d: (bin_rms(Y[:, j] - (p := out_of_fold(j, d))), p) for d in tried}
        best = min(scores, key=lambda d: scores[d][0])
        oof[:, j] = scores[best][1]
        final = _polynomial_pipeline(best, ridge_alpha).fit(Z, Y[:, j], ridge__sample_weight=weight)
        poly, ridge = final.named_steps["polynomialfeatures"], final.named_steps["ridge"]
        model = PolynomialModel(best, tuple(tuple(int(v) for v in p) for p in poly.powers_),
                                tuple(float(c) for c in ridge.coef_), float(ridge.intercept_))
        F = np.column_stack([np.ones(len(Z)), model.terms(Z)])
        models.append(replace(model, information_inverse=_information_inverse(F, weight, ridge_alpha)))
        cv[name] = {"degree": best, "oof_bin_rms_percent": {str(d): round(100 * s[0], 5) for d, s in scores.items()}}

    residual = Y - oof
    base_zero = np.zeros_like(window_cov)
    pooled = pool_bins(bins, residual, window_cov, base_zero, t0[keep], t1[keep])
    spread = _spread_from_bins(pooled.residual, pooled.noise_covariance)
    # the baseline is worse where commissioning was sparse: learn how its error grows with the
    # (out-of-fold) leverage of the bins, on the scale of the final fit's leverage
    inflation = folds / (folds - 1)
    for j, model in enumerate(models):
        lev = np.bincount(bin_of, weights=out_of_fold_leverage(model) * weight, minlength=n_bins)
        excess = pooled.residual[:, j] ** 2 - pooled.noise_covariance[:, j, j]
        share = _leverage_share(lev, excess)
        models[j] = replace(model, information_inverse=model.information_inverse * inflation,
                            leverage_share=share, leverage_mean=float(np.mean(lev)))
        cv[OBSERVABLES[j]]["leverage_share"] = round(share, 4)
    z_bins = pooled.residual / np.sqrt(np.diagonal(pooled.noise_covariance + spread, axis1=1, axis2=2))
    for j, name in enumerate(OBSERVABLES):
        cv[name]["fraction_beyond_3_sd"] = round(float(np.mean(np.abs(z_bins[:, j]) > 3)), 5)

    lo, hi = X.min(axis=0), X.max(axis=0)
    domain = OperatingDomain(*((float(a), float(b)) for a, b in zip(lo, hi)), tolerance=domain_tolerance)
    first_bin, last_bin = int(bins.min()), int(bins.max())
    reject_fraction = None
    if rejects is not None:
        n_rej = int((rejects["belt_id"].astype(str) == belt.belt_id).sum()) if "belt_id" in rejects else len(rejects)
        reject_fraction = n_rej / (n_rej + len(windows))
    noise = None
    if "force_residual_N" in windows:
        res_n = windows["force_residual_N"].to_numpy(dtype=float)[keep]
        res_n = res_n[np.isfinite(res_n) & (res_n > 0)]
        noise = float(np.median(res_n)) if res_n.size else None
    summary = CommissioningSummary(
        t_first=iso_utc(int(times_ns(windows["t_start"]).min())),
        t_last=iso_utc(int(times_ns(windows["t_end"]).max())),
        n_windows=int(keep.sum()), n_bins=int(n_bins), bin_s=float(bin_s),
        bin_coverage=float(n_bins / (last_bin - first_bin + 1)),
        reject_fraction=reject_fraction, noise_reference_N=noise, cross_validation=cv,
    )
    baseline = LearnedBaseline(
        belt=belt,
        feature_mean=tuple(float(v) for v in scaler.mean_),
        feature_scale=tuple(float(v) for v in scaler.scale_),
        models=tuple(models),
        spread=spread,
        domain=domain,
        commissioning=summary,
        isolation_training=np.zeros((0, 3)),
        created_utc=created_utc or now_iso(),
    )
    # the forest's training deviations on the scale detection scores new ones on
    # (monitor.detection.deviations.Deviations.standardized): window covariance plus the baseline's at the point
    pick = np.arange(len(X))
    if len(pick) > _ISOLATION_SAMPLES:
        pick = np.linspace(0, len(pick) - 1, _ISOLATION_SAMPLES).round().astype(int)
    at = baseline.predict(*X[pick].T).covariance
    standardized = residual[pick] / np.sqrt(np.diagonal(window_cov[pick] + at, axis1=1, axis2=2))
    return replace(baseline, isolation_training=standardized)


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


def baselines_to_json(baselines) -> str:
    """One JSON document holding learned baselines keyed by belt id.

    Parameters
    ----------
    baselines : iterable of LearnedBaseline
    """
    belts = {}
    for b in baselines:
        if b.belt.belt_id in belts:
            raise ValueError(f"two baselines for belt {b.belt.belt_id!r}")
        belts[b.belt.belt_id] = b.to_dict()
    return json.dumps({"schema_version": SCHEMA_VERSION, "package_version": __version__,
                       "kind": "belt-monitor baseline", "belts": belts}, indent=1)


def baselines_from_json(text: str) -> dict[str, LearnedBaseline]:
    """Inverse of :func:`baselines_to_json`: ``{belt_id: LearnedBaseline}``.

    Raises
    ------
    InputDataError
        When the text is not a baseline document of a schema this version reads.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputDataError(f"baseline is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict) or data.get("kind") != "belt-monitor baseline":
        raise InputDataError("not a belt-monitor baseline file")
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InputDataError(f"baseline schema version {version!r}; this version reads {SCHEMA_VERSION}")
    belts = data.get("belts")
    if not isinstance(belts, dict) or not all(isinstance(v, dict) for v in belts.values()):
        raise InputDataError("baseline file holds no 'belts' object of one baseline object per belt id")
    try:
        return {str(k): LearnedBaseline.from_dict(v) for k, v in belts.items()}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise InputDataError(f"baseline file is incomplete or malformed ({type(exc).__name__}: {exc})") from None
