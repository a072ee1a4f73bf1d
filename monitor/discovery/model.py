"""The discovered model: the base model and every effect added to it, with the fitted parameters.

``belt-monitor discover`` ends with a model that explains the data better than the base model
(docs/contract.md, "Output of discover"). :class:`DiscoveredModel` is that model as a value:

* the kind of data it describes (``"time"``: force of a belt driven by its displacement,
  docs/physics.md §1; ``"sweep"``: the rubber's storage and loss moduli over frequency and
  temperature);
* the base model (a standard linear solid with constant, fitted parameters, or the standard
  linear solid of a combined law, docs/physics.md §4) and the effects added, in order, each with
  the structure it was fitted with (:class:`~monitor.discovery.pinned.PinnedEffect`);
* every fitted parameter with its standard error, its bounds and the part of the model it
  belongs to, and their covariance (``s^2 (J'J)^-1`` of the final fit,
  :func:`monitor.discovery.timedomain.parameter_estimates`);
* the reference values its parameters are relative to (a reference temperature, amplitude, the
  time span of a drift) and the domain it was fitted on (ranges of frequency, amplitude,
  temperature and time), outside which a prediction is an extrapolation.

It predicts (:meth:`DiscoveredModel.predict_force`, :meth:`DiscoveredModel.predict_moduli`,
:mod:`monitor.discovery.prediction`), is the starting point of a further discovery
(``Discovery(start=model)``), and is plain data: :meth:`DiscoveredModel.to_dict` /
:meth:`DiscoveredModel.from_dict` (``model.json``, written and read by
:mod:`monitor.iotools.discovery`, schema :data:`SCHEMA_VERSION`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from monitor.discovery.effects import EFFECT_NAMES, effect_by_name
from monitor.discovery.fitting import Nonlinear
from monitor.discovery.pinned import PinnedEffect
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw

__all__ = ["DiscoveredModel", "ModelParameter", "SCHEMA_VERSION", "MODEL_KIND", "DATA_KINDS"]

#: Version of the ``model.json`` layout; a file of another version is refused.
SCHEMA_VERSION = 1
#: The ``kind`` of a model file.
MODEL_KIND = "belt-monitor discovered model"
#: Kinds of data a model describes, with their words for messages.
DATA_KINDS = {"time": "a recording (force and displacement over time)",
              "sweep": "a sweep of moduli over frequency and temperature"}
#: Kinds of base model.
BASE_KINDS = ("fitted", "law")


@dataclass(frozen=True)
class ModelParameter:
    """One fitted parameter of a discovered model.

    Attributes
    ----------
    name : str
        With its unit (``relaxation_time_s``, ``friction_N``, ``branch_MPa``).
    value : float
    standard_error : float or None
        ``None`` where the fit left none (a modulus at its bound of zero, a singular Jacobian).
    belongs_to : str
        ``"base"`` or the effect's name.
    kind : {"linear", "nonlinear"}
        Linear coefficients (moduli, forces) enter the prediction linearly; nonlinear ones
        (relaxation times, a skew, shift coefficients) do not.
    lower, upper : float or None
        Bounds of the fit (``None``: unbounded).
    log : bool
        A nonlinear parameter fitted on a log scale (positive, scale-free).
    """

    name: str
    value: float
    standard_error: float | None
    belongs_to: str
    kind: str
    lower: float | None = None
    upper: float | None = None
    log: bool = False

    def nonlinear(self) -> Nonlinear:
        """The parameter as the fitting code knows it (start value: the fitted one)."""
        return Nonlinear(self.name, self.value, self.lower, self.upper, log=self.log)

    def as_dict(self) -> dict:
        out = {"name": self.name, "value": float(self.value), "standard_error": _number_or_none(self.standard_error),
               "belongs_to": self.belongs_to, "kind": self.kind, "lower": _number_or_none(self.lower),
               "upper": _number_or_none(self.upper)}
        if self.kind == "nonlinear":
            out["log"] = bool(self.log)
        return out


def _number_or_none(value):
    return float(value) if value is not None and np.isfinite(value) else None


@dataclass(frozen=True, eq=False)
class DiscoveredModel:
    """A base model and the effects added to it, fitted (see the module notes).

    Attributes
    ----------
    data : {"time", "sweep"}
        The kind of data it describes (:data:`DATA_KINDS`).
    base : {"fitted", "law"}
        A standard linear solid with constant fitted parameters, or the one of ``law``.
    effects : tuple of str
        Effects added to the base, in order (names of docs/contract.md).
    parameters : tuple of ModelParameter
    covariance : ndarray, (p, p)
        Of the parameters, in their order; NaN where a parameter has no standard error.
    references : dict
        Values the parameters are relative to (``reference_temperature_C``, ...).
    domain : dict
        Ranges of the data it was fitted on (``{"frequency_Hz": [lo, hi], ...}``).
    settings : dict
        ``{effect: {setting: value}}``: structure chosen from the data (a drift's degree).
    law : CombinedLaw, optional
        The base's law (``base == "law"``).
    spectrum_s : tuple of float, optional
        Relaxation times of a sweep model's relaxation spectrum (``frequency_dependence``).
    belt : BeltDescription, optional
        The belt of the recording it was fitted on (recordings).
    fit : dict
        The final fit's held-out gap, its metric and the noise level.
    source : str
        What it was fitted on.
    base_name : str
        The base model in words.
    derived : tuple of dict
        Values derived from the parameters, for people (the base's ``E_m1, E_m2, eta_m``).
    """

    data: str
    base: str
    effects: tuple[str, ...]
    parameters: tuple[ModelParameter, ...]
    covariance: np.ndarray = field(repr=False)
    references: dict = field(default_factory=dict)
    domain: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    law: CombinedLaw | None = field(default=None, repr=False)
    spectrum_s: tuple[float, ...] | None = field(default=None, repr=False)
    belt: BeltDescription | None = field(default=None, repr=False)
    fit: dict = field(default_factory=dict, repr=False)
    source: str = ""
    base_name: str = ""
    derived: tuple[dict, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if self.data not in DATA_KINDS:
            raise InputDataError(f"a model describes {' or '.join(DATA_KINDS)} data, not {self.data!r}")
        if self.base not in BASE_KINDS:
            raise InputDataError(f"a model's base is one of {', '.join(BASE_KINDS)}, not {self.base!r}")
        if self.base == "law" and self.law is None:
            raise InputDataError("a model whose base is a law must hold the law")
        for name in self.effects:
            if name not in EFFECT_NAMES:
                raise InputDataError(f"unknown effect {name!r} in the model; known: {', '.join(EFFECT_NAMES)}")
        if len(set(self.effects)) != len(self.effects):
            raise InputDataError("the model names an effect twice")
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise InputDataError("the model names a parameter twice")
        owners = {"base", *self.effects}
        for p in self.parameters:
            if p.belongs_to not in owners:
                raise InputDataError(f"parameter {p.name!r} belongs to {p.belongs_to!r}, which is not in the model")
            if p.kind not in ("linear", "nonlinear"):
                raise InputDataError(f"parameter {p.name!r}: kind must be linear or nonlinear, not {p.kind!r}")
            if p.kind == "nonlinear" and (p.lower is None or p.upper is None or not p.lower <= p.value <= p.upper):
                raise InputDataError(f"parameter {p.name!r}: a nonlinear parameter needs bounds around its value")
        cov = np.array(self.covariance, dtype=float).reshape(len(names), len(names))
        cov.setflags(write=False)
        object.__setattr__(self, "covariance", cov)
        object.__setattr__(self, "effects", tuple(self.effects))
        object.__setattr__(self, "parameters", tuple(self.parameters))

    # -- values ---------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}

    @property
    def standard_errors(self) -> dict[str, float | None]:
        return {p.name: p.standard_error for p in self.parameters}

    @property
    def theta(self) -> dict[str, float]:
        """Nonlinear parameters by name."""
        return {p.name: p.value for p in self.parameters if p.kind == "nonlinear"}

    @property
    def coefficients(self) -> dict[str, float]:
        """Linear coefficients by name."""
        return {p.name: p.value for p in self.parameters if p.kind == "linear"}

    def parameter(self, name: str) -> ModelParameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"no parameter {name!r}; the model has {', '.join(self.names)}")

    def with_values(self, values: Mapping[str, float]) -> "DiscoveredModel":
        """The same model with some parameter values replaced (a truth to simulate from, say).

        The covariance is kept: it belongs to the fit the model came from.
        """
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(f"no parameter(s) {', '.join(sorted(unknown))}; the model has {', '.join(self.names)}")
        params = tuple(replace(p, value=float(values[p.name])) if p.name in values else p for p in self.parameters)
        return replace(self, parameters=params)

    # -- the working model -----------------------------------------------------------------
    def pinned_effects(self) -> tuple[PinnedEffect, ...]:
        """The effects with the structure they were fitted with, in order."""
        out = []
        for name in self.effects:
            params = tuple(p.nonlinear() for p in self.parameters if p.belongs_to == name and p.kind == "nonlinear")
            out.append(PinnedEffect(effect_by_name(name), params, self.settings.get(name, {})))
        return tuple(out)

    def working_model(self):
        """The :class:`~monitor.discovery.timedomain.TimeModel` or
        :class:`~monitor.discovery.sweep.SweepModel` of this model (initial states of a recording's
        runs not settled: they belong to the data, not to the model)."""
        if self.data == "time":
            from monitor.discovery.timedomain import FittedBase, LawBase, TimeModel

            return TimeModel(LawBase(self.law) if self.base == "law" else FittedBase(), self.pinned_effects())
        from monitor.discovery.sweep import FittedSweepBase, LawSweepBase, SweepModel

        return SweepModel(LawSweepBase(self.law) if self.base == "law" else FittedSweepBase(), self.pinned_effects())

    def require(self, data: str, what: str) -> None:
        """``InputDataError`` unless the model describes ``data`` (``"time"`` or ``"sweep"``)."""
        if data != self.data:
            raise InputDataError(f"the model describes {DATA_KINDS[self.data]}; {what} is {DATA_KINDS[data]}")

    def describe(self) -> str:
        """One line: the base and the effects."""
        effects = ", ".join(self.effects) if self.effects else "no effect added"
        return f"{self.base_name or self.base} + {effects}"

    # -- predictions ------------------------------------------------------------------------
    def predict_force(self, t_s, displacement_mm, temperature_C=None, belt: BeltDescription | None = None,
                      uncertainty: bool = False):
        """Force of the belt driven by one run of displacement (recordings;
        :func:`monitor.discovery.prediction.predict_force`)."""
        from monitor.discovery.prediction import predict_force

        return predict_force(self, t_s, displacement_mm, temperature_C, belt=belt, uncertainty=uncertainty)

    def predict_moduli(self, frequency_Hz, temperature_C, amplitude_mm=None, uncertainty: bool = False):
        """Storage and loss modulus at sweep points (sweeps;
        :func:`monitor.discovery.prediction.predict_moduli`)."""
        from monitor.discovery.prediction import predict_moduli

        return predict_moduli(self, frequency_Hz, temperature_C, amplitude_mm, uncertainty=uncertainty)

    # -- plain data -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready data (``model.json``, docs/contract.md); inverse of :meth:`from_dict`."""
        cov = [[_number_or_none(v) for v in row] for row in self.covariance]
        return {
            "kind": MODEL_KIND,
            "schema_version": SCHEMA_VERSION,
            "data": self.data,
            "source": self.source,
            "base": {"kind": self.base, "name": self.base_name,
                     "law": self.law.to_dict() if self.law is not None else None},
            "effects": [{"name": name, "settings": dict(self.settings.get(name, {}))} for name in self.effects],
            "parameters": [p.as_dict() for p in self.parameters],
            "covariance": cov,
            "references": {k: _plain(v) for k, v in self.references.items()},
            "domain": {k: _plain(v) for k, v in self.domain.items()},
            "spectrum_s": None if self.spectrum_s is None else [float(t) for t in self.spectrum_s],
            "belt": self.belt.to_strings() if self.belt is not None else None,
            "fit": {k: _plain(v) for k, v in self.fit.items()},
            "derived": [dict(d) for d in self.derived],
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> "DiscoveredModel":
        """Read :meth:`to_dict`'s data; ``InputDataError`` (one line) for another version, an
        unknown effect or anything inconsistent."""
        if not isinstance(data, Mapping) or data.get("kind") != MODEL_KIND:
            raise InputDataError(f"not a discovered model (kind {MODEL_KIND!r})")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            raise InputDataError(f"a model file of schema version {version!r}; this belt-monitor reads version "
                                 f"{SCHEMA_VERSION} (rerun discover to write it again)")
        try:
            base = data["base"]
            law = CombinedLaw.from_dict(base["law"]) if base.get("law") is not None else None
            effects = [e["name"] for e in data["effects"]]
            settings = {e["name"]: dict(e.get("settings") or {}) for e in data["effects"] if e.get("settings")}
            params = tuple(
                ModelParameter(str(p["name"]), float(p["value"]), _float_or_none(p.get("standard_error")),
                               str(p["belongs_to"]), str(p["kind"]), _float_or_none(p.get("lower")),
                               _float_or_none(p.get("upper")), bool(p.get("log", False)))
                for p in data["parameters"]
            )
            cov = np.array([[np.nan if v is None else float(v) for v in row] for row in data["covariance"]], dtype=float)
            if cov.shape != (len(params), len(params)):
                raise InputDataError(f"the covariance is {cov.shape[0]} x {cov.shape[-1] if cov.ndim == 2 else 0}; "
                                     f"the model has {len(params)} parameters")
            belt = BeltDescription.from_mapping(data["belt"]) if data.get("belt") else None
            spectrum = data.get("spectrum_s")
            return cls(
                data=str(data["data"]), base=str(base["kind"]), effects=tuple(effects), parameters=params,
                covariance=cov, references=dict(data.get("references") or {}), domain=dict(data.get("domain") or {}),
                settings=settings, law=law, spectrum_s=None if spectrum is None else tuple(map(float, spectrum)),
                belt=belt, fit=dict(data.get("fit") or {}), source=str(data.get("source", "")),
                base_name=str(base.get("name", "")), derived=tuple(dict(d) for d in data.get("derived") or ()),
            )
        except InputDataError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputDataError(f"the model is incomplete or malformed ({type(exc).__name__}: {exc})") from None


def _float_or_none(value):
    return None if value is None else float(value)


def _plain(value):
    """JSON-ready: tuples and arrays to lists, NaN to None."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value
