"""What a discovered model predicts: forces for a displacement history, moduli for sweep points.

Recordings (:func:`predict_force`). The force of the belt driven by one run of displacement
``x(t)`` is the model of :mod:`monitor.discovery.timedomain` at the model's parameters: the known
Kelvin cords (docs/physics.md §1), the rubber (the base's standard linear solid in its Wiechert
form, ``q0 eps + Delta m_tau(eps)``, and the branches an effect adds), times the stiffness
factors of the effects, plus their additive forces, driven by ``x(t - skew)``. Every branch
starts relaxed at the first displacement (the belt held there long before the run). The run's
load frequency and amplitude (an amplitude dependence, the load cycles of a softening) are those
of the displacement's dominant sinusoid, as in discovery.

Sweeps (:func:`predict_moduli`). Storage and loss modulus at points ``(f, T [, M])``:
``E*(w, T, M)`` of :mod:`monitor.discovery.sweep` at the model's parameters and relaxation
spectrum.

Both take the model's reference values (:attr:`DiscoveredModel.references`), so the
parameters mean what they meant when fitted, and flag what lies outside the data the model was
fitted on (``extrapolated``). With ``uncertainty=True`` the prediction's standard error follows
from the parameters' covariance to first order, ``sqrt(diag(J C J'))``, the Jacobian exact for
the linear coefficients and by forward differences for the nonlinear ones; parameters without a
standard error count as exact.

:func:`time_model_moduli` gives the linear rubber of a recording's model at an operating point
(the complex modulus and the standard linear solid a window identification would see there),
for the truth of a simulated scenario.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from monitor.discovery.data import Run, TimeSeriesRecord
from monitor.discovery.model import DiscoveredModel
from monitor.discovery.runs import TimeProblem
from monitor.discovery.sweep import SweepProblem
from monitor.discovery.timedomain import TimeModel
from monitor.discovery.viscoelastic import branches_from_sls, maxwell_modulus
from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription
from monitor.physics.inversion import rubber_from_observables

__all__ = ["ForcePrediction", "ModulusPrediction", "predict_force", "predict_moduli", "time_model_moduli",
           "RubberAtPoint"]

#: Relative step of the forward differences of a nonlinear parameter (log ones: of its log).
_STEP = 1e-6


@dataclass(frozen=True)
class ForcePrediction:
    """The force a recording's model predicts for one run.

    Attributes
    ----------
    t_s, force_N : ndarray
    force_se_N : ndarray or None
        Standard error of the prediction (``uncertainty=True``).
    frequency_Hz, amplitude_mm : float
        Of the displacement's dominant sinusoid.
    extrapolated : tuple of str
        What lies outside the data the model was fitted on (empty when nothing does).
    """

    t_s: np.ndarray
    force_N: np.ndarray
    force_se_N: np.ndarray | None
    frequency_Hz: float
    amplitude_mm: float
    extrapolated: tuple[str, ...]


@dataclass(frozen=True)
class ModulusPrediction:
    """Storage and loss modulus a sweep's model predicts.

    Attributes
    ----------
    storage_MPa, loss_MPa : ndarray
    storage_se_MPa, loss_se_MPa : ndarray or None
        Standard errors (``uncertainty=True``).
    extrapolated : ndarray of bool
        Points outside the frequencies, temperatures or amplitudes the model was fitted on.
    """

    storage_MPa: np.ndarray
    loss_MPa: np.ndarray
    storage_se_MPa: np.ndarray | None
    loss_se_MPa: np.ndarray | None
    extrapolated: np.ndarray


def _outside(value, span, tolerance: float = 1e-6) -> bool:
    if span is None:
        return False
    lo, hi = span
    pad = tolerance * max(abs(hi - lo), abs(hi), 1e-12)
    return bool(np.any(np.asarray(value) < lo - pad) or np.any(np.asarray(value) > hi + pad))


def _steps(model: DiscoveredModel) -> dict[str, float]:
    return {p.name: _STEP * (abs(p.value) if p.log else max(abs(p.upper - p.lower), 1e-12))
            for p in model.parameters if p.kind == "nonlinear"}


def _propagated_se(jacobian: np.ndarray, model: DiscoveredModel, names: list[str]) -> np.ndarray:
    """``sqrt(diag(J C J'))`` over the parameters ``names`` that have a covariance."""
    where = [model.names.index(n) for n in names]
    cov = model.covariance[np.ix_(where, where)]
    known = np.isfinite(np.diag(cov))
    cov = np.where(np.isfinite(cov), cov, 0.0)[np.ix_(known, known)]
    J = jacobian[:, known]
    return np.sqrt(np.clip(np.einsum("ij,jk,ik->i", J, cov, J), 0.0, None))


def predict_force(model: DiscoveredModel, t_s, displacement_mm, temperature_C=None,
                  belt: BeltDescription | None = None, uncertainty: bool = False) -> ForcePrediction:
    """Force of the belt driven by ``displacement_mm`` at the uniform times ``t_s`` (module notes).

    Parameters
    ----------
    model : DiscoveredModel
        Of a recording (``model.data == "time"``).
    t_s, displacement_mm : array, (n,)
        Times on the time axis the model was fitted on (its drift, if any, is a function of it).
    temperature_C : float or array (n,), optional
        Needed when the model has a temperature dependence.
    belt : BeltDescription, optional
        Geometry and cords (default: the belt the model was fitted on).
    uncertainty : bool
        Also return the prediction's standard error.

    Raises
    ------
    InputDataError
        The model is not a recording's, the displacement shows no load cycle, or a temperature
        is needed and not given.
    """
    model.require("time", "a displacement history")
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(displacement_mm, dtype=float)
    if "temperature_dependence" in model.effects and temperature_C is None:
        raise InputDataError("the model's temperature_dependence needs the temperature of the run")
    temperature = None if temperature_C is None else np.broadcast_to(np.asarray(temperature_C, dtype=float), t.shape).copy()
    run = Run("prediction", t, x, np.zeros_like(t), temperature)
    problem = TimeProblem(TimeSeriesRecord((run,), belt or model.belt or BeltDescription()), frame=model.references,
                          split=False)
    if not problem.runs:
        raise InputDataError(f"the displacement cannot drive the model: {problem.rejected['prediction']}")
    data = problem.runs[0]
    working = model.working_model()
    working = TimeModel(working.base, working.effects, frozenset())  # every branch relaxed at the start
    theta, coef = model.theta, model.coefficients
    design = _complete(lambda: working.design(problem, data, theta))
    missing = [label for label in design.labels if label not in coef]
    if missing:
        raise InputDataError(f"the model lacks the coefficient(s) {', '.join(missing)} its effects need")
    beta = np.array([coef[label] for label in design.labels])
    force = design.known + design.columns @ beta
    se = None
    if uncertainty:
        names = list(design.labels)
        columns = [design.columns]
        for name, step in _steps(model).items():
            moved = working.design(problem, data, dict(theta, **{name: _moved(model, name, step)}))
            columns.append(((moved.known + moved.columns @ beta - force) / (_moved(model, name, step) - theta[name]))[:, None])
            names.append(name)
        se = _propagated_se(np.hstack(columns), model, names)
    notes = []
    if _outside(data.frequency_Hz, model.domain.get("frequency_Hz")):
        notes.append(f"load frequency {data.frequency_Hz:.3g} Hz")
    if _outside(data.amplitude_mm, model.domain.get("amplitude_mm")):
        notes.append(f"amplitude {data.amplitude_mm:.3g} mm")
    if temperature is not None and _outside(temperature, model.domain.get("temperature_C")):
        notes.append("temperature")
    if "sensor_offset_drift" in model.effects and _outside(t, model.domain.get("time_s")):
        notes.append("time (the drift is a function of the recording's time)")
    return ForcePrediction(data.t_s, force, se, data.frequency_Hz, data.amplitude_mm, tuple(notes))


def _complete(compute):
    """``compute()``, a parameter the model's effects need and its file lacks as one line."""
    try:
        return compute()
    except KeyError as exc:
        raise InputDataError(f"the model lacks the parameter {exc.args[0]!r} its effects need") from None


def _moved(model: DiscoveredModel, name: str, step: float) -> float:
    """``name`` moved by ``step`` (multiplicatively for a log parameter), inside its bounds."""
    p = model.parameter(name)
    value = p.value * np.exp(step / max(abs(p.value), 1e-300)) if p.log else p.value + step
    if value > p.upper:
        value = p.value * np.exp(-step / max(abs(p.value), 1e-300)) if p.log else p.value - step
    return float(value)


@dataclass(frozen=True)
class _Points:
    """Sweep points without measured moduli (what :class:`SweepProblem` reads of a record)."""

    frequency_Hz: np.ndarray
    temperature_C: np.ndarray
    amplitude_mm: np.ndarray | None

    def __len__(self) -> int:
        return int(self.frequency_Hz.size)


def predict_moduli(model: DiscoveredModel, frequency_Hz, temperature_C, amplitude_mm=None,
                   uncertainty: bool = False) -> ModulusPrediction:
    """Storage and loss modulus at the points ``(f, T [, M])`` (arrays broadcast together).

    Raises
    ------
    InputDataError
        The model is not a sweep's, or it has an amplitude dependence and no amplitude is given.
    """
    model.require("sweep", "a set of sweep points")
    if "amplitude_dependence" in model.effects and amplitude_mm is None:
        raise InputDataError("the model's amplitude_dependence needs the amplitude of each point")
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                   ((frequency_Hz, temperature_C) if amplitude_mm is None
                                    else (frequency_Hz, temperature_C, amplitude_mm))))
    f, T = arrays[0].ravel(), arrays[1].ravel()
    M = arrays[2].ravel() if amplitude_mm is not None else None
    if np.any(~np.isfinite(f)) or np.any(f <= 0):
        raise InputDataError("frequencies must be positive and finite")
    problem = SweepProblem(_Points(f, T, M), frame=model.references)
    working = model.working_model()
    theta, coef = model.theta, model.coefficients
    index = np.arange(f.size)
    spectrum = None if model.spectrum_s is None else np.array(model.spectrum_s)
    labels, cols, known = _complete(lambda: working.design(problem, index, theta, spectrum))
    beta = np.array([coef.get(label, 0.0) for label in labels])
    modulus = cols @ beta + known
    storage_se = loss_se = None
    if uncertainty:
        names = [label for label in labels if label in coef]
        columns = [cols[:, [k for k, label in enumerate(labels) if label in coef]]]
        for name, step in _steps(model).items():
            value = _moved(model, name, step)
            moved_labels, moved_cols, moved_known = working.design(problem, index, dict(theta, **{name: value}), spectrum)
            moved = moved_cols @ beta + moved_known
            columns.append(((moved - modulus) / (value - theta[name]))[:, None])
            names.append(name)
        J = np.hstack(columns)
        storage_se = _propagated_se(J.real, model, names).reshape(arrays[0].shape)
        loss_se = _propagated_se(J.imag, model, names).reshape(arrays[0].shape)
    extrapolated = np.zeros(f.size, dtype=bool)
    for values, key in ((f, "frequency_Hz"), (T, "temperature_C"), (M, "amplitude_mm")):
        span = model.domain.get(key)
        if values is not None and span is not None:
            pad = 1e-6 * max(abs(span[1] - span[0]), abs(span[1]), 1e-12)
            extrapolated |= (values < span[0] - pad) | (values > span[1] + pad)
    shape = arrays[0].shape
    return ModulusPrediction(modulus.real.reshape(shape), modulus.imag.reshape(shape), storage_se, loss_se,
                             extrapolated.reshape(shape))


@dataclass(frozen=True)
class RubberAtPoint:
    """The linear rubber of a recording's model at one operating point.

    Attributes
    ----------
    relaxed_MPa, storage_MPa, loss_MPa : float
        ``q0, E', E''`` of the rubber (every branch, every stiffness factor).
    E_m1_MPa, E_m2_MPa, eta_m_MPa_s : float
        The standard linear solid with those ``q0, E', E''`` at that frequency (what a window
        identification finds, docs/physics.md §2); NaN where none has them.
    """

    relaxed_MPa: float
    storage_MPa: float
    loss_MPa: float
    E_m1_MPa: float
    E_m2_MPa: float
    eta_m_MPa_s: float


@dataclass(frozen=True)
class _Condition:
    """The operating point of one run, as the effects' hooks read a run."""

    temperature_C: np.ndarray | None
    amplitude_mm: float
    frequency_Hz: float
    cycles: np.ndarray
    mean_temperature_C: float


@dataclass(frozen=True)
class _Frame:
    """The reference values of a model, as the effects' hooks read a problem."""

    reference_temperature_C: float
    reference_amplitude_mm: float


def time_model_moduli(model: DiscoveredModel, frequency_Hz: float, amplitude_mm: float, temperature_C: float,
                      cycles: float = np.inf) -> RubberAtPoint:
    """The linear rubber of a recording's model at ``(f, M, T)``, after ``cycles`` load cycles of
    its run (a softening's factor; default: none left): the base and every added branch, times
    the effects' stiffness factors, relaxation times times their factors. Additive forces, a skew
    and nonlinear terms are not part of it."""
    model.require("time", "an operating point of a belt")
    refs: Mapping = model.references
    frame = _Frame(float("nan") if refs.get("reference_temperature_C") is None else float(refs["reference_temperature_C"]),
                   float(refs["reference_amplitude_mm"]))
    run = _Condition(None if temperature_C is None else np.array([float(temperature_C)]), float(amplitude_mm),
                     float(frequency_Hz), np.array([float(cycles)]), float(temperature_C))
    theta, coef = model.theta, model.coefficients
    effects = model.pinned_effects()
    factor = float(np.prod([np.asarray(e.stiffness_factor(frame, run, theta), dtype=float).ravel()[0] for e in effects]))
    tau_factor = float(np.prod([e.relaxation_factor(frame, run, theta) for e in effects]))
    omega = 2 * np.pi * float(frequency_Hz)
    if model.base == "law":
        law_T = temperature_C if temperature_C is not None else model.law.reference_point["temperature_C"]
        q0, delta, tau = branches_from_sls(model.law.predict(amplitude_mm, frequency_Hz, law_T).rubber())
    else:
        q0, delta, tau = coef["relaxed_MPa"], coef["branch_MPa"], theta["relaxation_time_s"]
    modulus = q0 + delta * maxwell_modulus(omega, tau * tau_factor)
    for effect in effects:
        for label, tau_k in effect.extra_branches(theta):
            modulus = modulus + coef[label] * maxwell_modulus(omega, tau_k * tau_factor)
    q0, modulus = factor * q0, factor * complex(modulus)
    storage, loss = modulus.real, modulus.imag
    with np.errstate(divide="ignore", invalid="ignore"):
        sls = rubber_from_observables(q0, storage, loss, omega) if storage > q0 and loss > 0 else (np.nan,) * 3
    return RubberAtPoint(float(q0), float(storage), float(loss), *(float(v) for v in sls))
