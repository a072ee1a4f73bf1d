"""One belt's own baseline, learned from its healthy commissioning, and its JSON file.

:class:`LearnedBaseline` holds, for each whole-belt observable, a polynomial regression of its
log on ``(M, f, T)`` (:class:`PolynomialModel`: standardised features, all interactions up to a
degree chosen by grouped cross-validation; fitted by
:func:`monitor.detection.commissioning.fit_baseline`). Its spread is the covariance of the
out-of-fold residuals of the commissioning bins, less the windows' own noise, larger where
commissioning was sparse (:meth:`LearnedBaseline.spread_at`). It records the domain of the
commissioning data; outside it, predictions are extrapolations.

Serialisation is plain JSON (:func:`baselines_to_json`, :func:`baselines_from_json`; no pickle),
with ``schema_version`` and the package version. The isolation forest
(:mod:`monitor.detection.isolation`) is not stored: its training data (the commissioning
deviations) is, and it is refitted deterministically on load.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from monitor import __version__
from monitor.detection.baseline import BaselinePrediction, CommissioningSummary, OperatingDomain, temperature_averaged
from monitor.detection.observables import OBSERVABLES
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.laws import VARIABLES
from monitor.physics.model import BeltGeometry

__all__ = [
    "SCHEMA_VERSION",
    "FEATURES",
    "PolynomialModel",
    "LearnedBaseline",
    "baselines_to_json",
    "baselines_from_json",
]

#: Version of the baseline JSON layout.
SCHEMA_VERSION = 1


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
        (see :func:`monitor.detection.commissioning.fit_baseline`); the rest is the same everywhere.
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

    @property
    def max_power(self) -> int:
        """The highest power of a feature in a term."""
        return max((max(p) for p in self.powers), default=0)

    def terms(self, z: np.ndarray, power_table: np.ndarray | None = None) -> np.ndarray:
        """The regression terms ``prod_j z_j^p_kj``, (n, k).

        ``power_table`` (``z ** p`` for ``p = 0 ..`` at least :attr:`max_power`, (n, features,
        powers)) may be given when several models are evaluated at the same points.
        """
        P = np.asarray(self.powers, dtype=int).reshape(-1, z.shape[1])
        powers = power_table if power_table is not None else _power_table(z, int(P.max(initial=0)))
        out = np.ones((z.shape[0], P.shape[0]))
        for j in range(P.shape[1]):
            out *= powers[:, j, P[:, j]]
        return out

    def __call__(self, z: np.ndarray, terms: np.ndarray | None = None) -> np.ndarray:
        """The fitted value at ``z`` (from its :meth:`terms` when given)."""
        terms = self.terms(z) if terms is None else terms
        return terms @ np.asarray(self.coefficients) + self.intercept

    def leverage(self, z: np.ndarray, terms: np.ndarray | None = None) -> np.ndarray:
        """``f(z)' (F'WF)^-1 f(z)`` with ``f = (1, terms)``: the fit's variance at ``z`` in bins."""
        terms = self.terms(z) if terms is None else terms
        F = np.column_stack([np.ones(len(z)), terms])
        # per row, so that a window's value does not depend on the batch it comes in (a matrix
        # product's blocking would make it so)
        return np.einsum("ij,jk,ik->i", F, self.information_inverse, F)

    def spread_factor(self, z: np.ndarray, terms: np.ndarray | None = None) -> np.ndarray:
        """Factor on the spread's variance at ``z``: ``(1 - phi) + phi h / h_mean`` (1 without leverage data)."""
        if self.information_inverse is None or self.leverage_mean <= 0:
            return np.ones(len(z))
        return (1.0 - self.leverage_share) + self.leverage_share * self.leverage(z, terms) / self.leverage_mean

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


def _power_table(z: np.ndarray, max_power: int) -> np.ndarray:
    """``z ** p`` for ``p = 0 .. max_power``, (n, features, max_power + 1)."""
    return z[:, :, None] ** np.arange(max_power + 1, dtype=float)


#: Input features of a learned baseline, in order.
FEATURES = VARIABLES


@dataclass(frozen=True)
class LearnedBaseline:
    """One belt's own baseline (see :func:`monitor.detection.commissioning.fit_baseline`).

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
    origin : str
        ``"commissioning"``: fitted on commissioning data (``belt-monitor baseline fit``);
        ``"self-commissioning"``: fitted by a replay on the first days of the recording it then
        judges (:mod:`monitor.detection.self_commissioning`), so damage already present then is
        invisible to it.
    rubber_reference : tuple of float, optional
        The commissioning windows' ratios of ``E_m1, E_m2, eta_m`` to the M/f/T laws
        (:func:`monitor.detection.rubber_drift.fit_ratios`): what the rubber's drift is
        measured from (None when commissioning could not determine them).

    Notes
    -----
    As a :class:`monitor.detection.baseline.Baseline`: ``kind`` ``"learned"``, not the fallback.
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
    origin: str = "commissioning"
    rubber_reference: tuple[float, float, float] | None = None

    kind: ClassVar[str] = "learned"
    is_fallback: ClassVar[bool] = False
    _last_terms: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        return self.__dict__ | {"_last_terms": None}  # the reused terms do not travel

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

    def _terms(self, z: np.ndarray) -> list[np.ndarray]:
        """Every model's terms at ``z``; the last are reused for the same points (a prediction
        evaluates the models and their spread at the same points)."""
        last = self._last_terms
        if last is not None and last[0].shape == z.shape and np.array_equal(last[0], z):
            return last[1]
        table = _power_table(z, max(model.max_power for model in self.models))
        terms = [model.terms(z, table) for model in self.models]
        object.__setattr__(self, "_last_terms", (z, terms))
        return terms

    def _predict_log(self, M, f, T) -> np.ndarray:
        z = self._standardise(M, f, T)
        return np.stack([model(z, terms) for model, terms in zip(self.models, self._terms(z))], axis=1)

    def spread_at(self, amplitude_mm, frequency_Hz, temperature_C) -> np.ndarray:
        """The spread at each operating point, (n, 3, 3): larger where commissioning was sparse.

        Each variance is scaled by its model's :meth:`PolynomialModel.spread_factor`; the
        correlations are those of :attr:`spread`. A missing temperature takes the middle of
        the domain.
        """
        M, f, T = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(amplitude_mm, frequency_Hz, temperature_C))
        T = np.where(np.isfinite(T), T, np.mean(self.domain.temperature_C))
        z = self._standardise(M, f, T)
        scale = np.sqrt(np.stack([model.spread_factor(z, terms) for model, terms in zip(self.models, self._terms(z))],
                                 axis=1))
        return self.spread[None] * scale[:, :, None] * scale[:, None, :]

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> BaselinePrediction:
        """Baseline at operating points (1-D arrays of one length)."""
        values, extra = temperature_averaged(self._predict_log, amplitude_mm, frequency_Hz, temperature_C, self.domain)
        extrapolated = ~self.domain.contains(amplitude_mm, frequency_Hz, temperature_C)
        return BaselinePrediction(values, self.spread_at(amplitude_mm, frequency_Hz, temperature_C) + extra, extrapolated)

    def describe(self) -> dict:
        """What a report shows about this baseline."""
        c = self.commissioning
        return {"kind": self.kind, "origin": self.origin, "belt_id": self.belt.belt_id, "created_utc": self.created_utc,
                "commissioning": f"{c.t_first} to {c.t_last}, {c.n_windows} windows in {c.n_bins} bins",
                "commissioning_period": [c.t_first, c.t_last], "commissioning_windows": c.n_windows,
                "commissioning_bins": c.n_bins,
                "degrees": [m.degree for m in self.models],
                "spread_percent": (100 * np.sqrt(np.diag(self.spread))).round(4).tolist(),
                "domain": self.domain.to_dict()}

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        c = self.commissioning
        return {
            "kind": self.kind,
            "origin": self.origin,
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
            **({"rubber_reference": list(self.rubber_reference)} if self.rubber_reference is not None else {}),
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
            origin=str(data.get("origin", "commissioning")),
            rubber_reference=(tuple(float(v) for v in data["rubber_reference"])
                              if data.get("rubber_reference") is not None else None),
        )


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
