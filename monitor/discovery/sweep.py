"""The rubber's complex modulus over frequency and temperature, with model extensions.

The predicted complex modulus of a sweep point is

    E*(w, T, M) = factor(w, T, M) * [ sum_j r_j(T) q0_j + sum_k Delta_k i w' tau_k / (1 + i w' tau_k) + known ]

with the reduced frequency ``w' = w 10^(shift(T))`` (time-temperature superposition) and a
complex ``factor`` (a vertical shift, an amplitude factor, a channel skew's phase). Moduli
``q0_j, Delta_k >= 0`` enter linearly; the residual is relative, point by point,

    (Re E*_pred / E'_meas - 1,  Im E*_pred / E''_meas - 1),

so storage and loss weigh alike across the decades a glass transition spans.

The base model (docs/contract.md) is one standard linear solid with constant parameters fitted to
the data (:class:`FittedSweepBase`), or the one a baseline's law predicts at each point
(:class:`LawSweepBase`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import numpy as np

from monitor.discovery.data import SweepRecord
from monitor.discovery.evidence import sweep_gap_metric
from monitor.discovery.fitting import (
    Nonlinear,
    ParameterEstimates,
    minimise,
    parameter_covariance,
    solve_linear,
    standard_error_rows,
)
from monitor.discovery.viscoelastic import branches_from_sls, maxwell_modulus, sls_rows
from monitor.physics.laws import CombinedLaw

__all__ = ["SWEEP_REFERENCE_KEYS", "SweepProblem", "FittedSweepBase", "LawSweepBase", "SweepModel", "SweepFit", "fit_sweep_model",
           "sweep_parameter_table", "sweep_parameter_estimates", "pairwise_shifts", "linear_system"]

#: Reference values of a sweep that effects' parameters are relative to.
SWEEP_REFERENCE_KEYS = ("reference_temperature_C", "temperature_scale_C", "temperature_range_C", "reference_amplitude_mm")
#: Branches per decade of a relaxation spectrum (two leave ripples of several per cent in the
#: loss modulus between branches; four keep them below 1 %) ...
SPECTRUM_DENSITY = 4
#: ... but no more branches than this (a glass transition spans some twenty decades).
MAX_BRANCHES = 48
#: Groups of frequencies held out in turn when the sweep has fewer than three temperatures.
_FREQUENCY_FOLDS = 5


@dataclass(frozen=True, eq=False)
class SweepProblem:
    """A sweep prepared for discovery: reference values and the held-out groups.

    Held-out data are whole temperature levels (leave one level out) when there are at least
    three; otherwise interleaved groups of frequencies.
    """

    record: SweepRecord
    #: Reference values to use instead of those of the data (:data:`SWEEP_REFERENCE_KEYS`; a
    #: discovered model's, so that its parameters keep their meaning on other points).
    frame: Mapping | None = None

    def _pinned(self, key: str):
        if self.frame is not None and key in self.frame:
            return self.frame[key]
        return None

    @cached_property
    def omega(self) -> np.ndarray:
        return 2 * np.pi * self.record.frequency_Hz

    @cached_property
    def all_points(self) -> np.ndarray:
        return np.arange(len(self.record))

    @cached_property
    def reference_temperature_C(self) -> float:
        pinned = self._pinned("reference_temperature_C")
        return float(pinned) if pinned is not None else float(np.mean(self.record.temperatures_C))

    @cached_property
    def temperature_scale_C(self) -> float:
        pinned = self._pinned("temperature_scale_C")
        if pinned is not None:
            return float(pinned)
        t = self.record.temperatures_C
        return float(max((t.max() - t.min()) / 2, 1.0))

    @cached_property
    def scaled_temperature(self) -> np.ndarray:
        """``u = (T - T_ref) / half-span`` in ``[-1, 1]``."""
        return (self.record.temperature_C - self.reference_temperature_C) / self.temperature_scale_C

    @cached_property
    def temperature_range_C(self) -> tuple[float, float]:
        """Coldest and hottest point (the ends of a relaxed modulus varying with temperature)."""
        pinned = self._pinned("temperature_range_C")
        if pinned is not None:
            return float(pinned[0]), float(pinned[1])
        return float(self.record.temperature_C.min()), float(self.record.temperature_C.max())

    @cached_property
    def scaled_temperature_range(self) -> tuple[float, float]:
        """:attr:`temperature_range_C` scaled as :attr:`scaled_temperature`."""
        lo, hi = self.temperature_range_C
        return ((lo - self.reference_temperature_C) / self.temperature_scale_C,
                (hi - self.reference_temperature_C) / self.temperature_scale_C)

    @cached_property
    def reference_amplitude_mm(self) -> float:
        pinned = self._pinned("reference_amplitude_mm")
        if pinned is not None:
            return float(pinned)
        return float(np.median(self.record.amplitude_mm)) if self.record.amplitude_mm is not None else float("nan")

    @property
    def references(self) -> dict:
        """The reference values the effects' parameters are relative to (:data:`SWEEP_REFERENCE_KEYS`)."""
        return {"reference_temperature_C": self.reference_temperature_C, "temperature_scale_C": self.temperature_scale_C,
                "temperature_range_C": list(self.temperature_range_C),
                "reference_amplitude_mm": self.reference_amplitude_mm}

    @cached_property
    def amplitude_span_mm(self) -> float:
        a = self.record.amplitude_mm
        return float(max(a.max() - a.min(), 1e-9)) if a is not None else 1.0

    @cached_property
    def by_temperature(self) -> bool:
        """Whether whole temperature levels are held out (else groups of frequencies)."""
        return self.record.n_levels >= 3

    @cached_property
    def folds(self) -> tuple[tuple[int, np.ndarray], ...]:
        level = self.record.temperature_level
        if self.by_temperature:
            return tuple((k, np.flatnonzero(level == k)) for k in range(self.record.n_levels))
        order = np.argsort(self.record.frequency_Hz, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        return tuple((k, np.flatnonzero(rank % _FREQUENCY_FOLDS == k)) for k in range(_FREQUENCY_FOLDS))

    @cached_property
    def group_labels(self) -> dict:
        if self.by_temperature:
            return {k: f"{t:.1f} degC" for k, t in enumerate(self.record.temperatures_C)}
        return {k: f"frequency group {k + 1}" for k, _ in self.folds}

    @cached_property
    def gap_metric(self) -> dict:
        """Name, unit and definition of the held-out gap, with the groups held out."""
        if self.by_temperature:
            return sweep_gap_metric("temperatures", "leave one temperature level out")
        return sweep_gap_metric(
            "frequency groups",
            f"fewer than three temperature levels: {_FREQUENCY_FOLDS} interleaved groups of frequencies held out in turn",
        )

    @cached_property
    def group_axis(self) -> tuple[str, dict]:
        """Label and value of each held-out group for a plot: its temperature, or its number."""
        if self.by_temperature:
            return "held-out temperature, degC", dict(enumerate(map(float, self.record.temperatures_C)))
        return "held-out frequency group", {k: float(k + 1) for k, _ in self.folds}


@dataclass(frozen=True)
class FittedSweepBase:
    """One standard linear solid with constant parameters, fitted."""

    name: str = "standard linear solid (constant parameters, fitted)"

    def parameters(self, problem: SweepProblem) -> tuple[Nonlinear, ...]:
        centre = 1.0 / float(np.exp(np.mean(np.log(problem.omega))))
        return (Nonlinear("relaxation_time_s", centre, 1e-6 * centre, 1e6 * centre, log=True,
                          grid=tuple(centre * 10.0 ** np.arange(-3.0, 3.01, 0.5))),)

    def columns(self, problem, index, reduced_omega, theta):
        return [("branch_MPa", maxwell_modulus(reduced_omega, theta["relaxation_time_s"]))]

    def known(self, problem, index, reduced_omega):
        return 0.0

    def has_relaxed(self) -> bool:
        return True

    def describe(self, theta, coefficients) -> list[dict]:
        """The standard linear solid of the fit (:func:`~monitor.discovery.viscoelastic.sls_rows`),
        while the model still has its single relaxation time."""
        if "relaxation_time_s" not in theta or "relaxed_MPa" not in coefficients or "branch_MPa" not in coefficients:
            return []
        return sls_rows(coefficients["relaxed_MPa"], coefficients["branch_MPa"], theta["relaxation_time_s"])


@dataclass(frozen=True)
class LawSweepBase:
    """The standard linear solid a baseline law predicts at each point's (M, f, T)."""

    law: CombinedLaw
    name: str = "standard linear solid from the baseline law"

    def parameters(self, problem: SweepProblem) -> tuple[Nonlinear, ...]:
        return ()

    def columns(self, problem, index, reduced_omega, theta):
        return []

    def known(self, problem, index, reduced_omega):
        rec = problem.record
        amp = rec.amplitude_mm[index] if rec.amplitude_mm is not None else self.law.reference_point["amplitude_mm"]
        prediction = self.law.predict(amp, rec.frequency_Hz[index], rec.temperature_C[index])
        q0, delta, tau = np.array([branches_from_sls(prediction.rubber(k)) for k in range(index.size)]).T
        return q0 + delta * maxwell_modulus(reduced_omega, tau)

    def has_relaxed(self) -> bool:
        return False

    def describe(self, theta, coefficients) -> list[dict]:
        return []


@dataclass(frozen=True)
class SweepModel:
    """A base model and the effects added to it."""

    base: FittedSweepBase | LawSweepBase
    effects: tuple = ()

    def with_effect(self, effect) -> "SweepModel":
        return SweepModel(self.base, self.effects + (effect,))

    def without(self, effect) -> "SweepModel":
        """This model less ``effect``."""
        return SweepModel(self.base, tuple(e for e in self.effects if e is not effect))

    def parameters(self, problem: SweepProblem) -> tuple[Nonlinear, ...]:
        params = [] if self._has_spectrum() else list(self.base.parameters(problem))
        for effect in self.effects:
            params += effect.sweep_parameters(problem)
        return tuple(params)

    def _has_spectrum(self) -> bool:
        return any(e.spectrum for e in self.effects)

    def reduced_omega(self, problem: SweepProblem, index, theta) -> np.ndarray:
        shift = sum(np.asarray(e.log_frequency_shift(problem, index, theta), dtype=float) for e in self.effects)
        return problem.omega[index] * 10.0 ** np.broadcast_to(shift, problem.omega[index].shape)

    def design(self, problem: SweepProblem, index, theta, spectrum_s) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        """Labels, complex columns (n, p) and the complex known part (n,), factor applied."""
        wr = self.reduced_omega(problem, index, theta)
        factor = np.ones(index.size, dtype=complex)
        for effect in self.effects:
            factor = factor * np.asarray(effect.modulus_factor(problem, index, theta))
        columns: list[tuple[str, np.ndarray]] = []
        if self.base.has_relaxed():
            weights = next((w for w in (e.relaxed_weights(problem, index) for e in self.effects) if w is not None), None)
            columns += weights or [("relaxed_MPa", np.ones(index.size))]
        if spectrum_s is not None:
            columns += [(f"branch_{tau:.3g}s_MPa", maxwell_modulus(wr, tau)) for tau in spectrum_s]
        else:
            columns += self.base.columns(problem, index, wr, theta)
        labels = tuple(label for label, _ in columns)
        cols = np.column_stack([np.asarray(c, dtype=complex) for _, c in columns]) if columns else np.zeros((index.size, 0), complex)
        known = np.asarray(self.base.known(problem, index, wr), dtype=complex) * np.ones(index.size)
        return labels, cols * factor[:, None], known * factor

    def spectrum_for(self, problem: SweepProblem, theta) -> np.ndarray | None:
        """Relaxation times of the spectrum (if any) covering the reduced frequencies at ``theta``."""
        if not self._has_spectrum():
            return None
        wr = self.reduced_omega(problem, problem.all_points, theta)
        lo = np.floor(np.log10(1.0 / wr.max())) - 1
        hi = np.ceil(np.log10(1.0 / wr.min())) + 1
        density = min(SPECTRUM_DENSITY, max(1.0, MAX_BRANCHES / (hi - lo)))
        return 10.0 ** np.linspace(lo, hi, int(round((hi - lo) * density)) + 1)


def linear_system(problem, model, index, theta, spectrum_s):
    labels, cols, known = model.design(problem, index, theta, spectrum_s)
    es, el = problem.record.storage_MPa[index], problem.record.loss_MPa[index]
    A = np.concatenate([cols.real / es[:, None], cols.imag / el[:, None]])
    b = np.concatenate([1.0 - known.real / es, 1.0 - known.imag / el])
    return labels, A, b


@dataclass(frozen=True)
class SweepFit:
    """A sweep model fitted to some points."""

    model: SweepModel
    theta: dict
    coefficients: dict
    spectrum_s: np.ndarray | None = field(repr=False)

    def relative_residual(self, problem: SweepProblem, index) -> np.ndarray:
        """``(E'_pred/E'_meas - 1, E''_pred/E''_meas - 1)`` at ``index``, storage then loss."""
        labels, A, b = linear_system(problem, self.model, np.asarray(index), self.theta, self.spectrum_s)
        beta = np.array([self.coefficients[label] for label in labels])
        return A @ beta - b


def fit_sweep_model(problem: SweepProblem, model: SweepModel, index, start: Mapping[str, float] | None = None,
                    max_nfev: int | None = None) -> SweepFit:
    """Fit ``model`` to the points ``index`` (separable least squares, non-negative moduli).

    Started from ``start`` and, when no budget is set, also from the data-driven start values
    of the model's effects (:meth:`Effect.sweep_start`, e.g. pairwise time-temperature
    shifts); the better fit is kept. A relaxation spectrum is placed over the reduced
    frequencies at the start parameters, and placed again (and the fit repeated) if the fitted
    shift moved the data off it.
    """
    index = np.asarray(index)
    params = model.parameters(problem)
    names = {p.name for p in params}
    starts = [{k: v for k, v in (start or {}).items() if k in names}]
    if max_nfev is None:
        for effect in model.effects:
            data_start = effect.sweep_start(problem, index)
            if data_start:
                starts.append(dict(starts[0], **data_start))
    best, best_cost = None, np.inf
    for known in starts:
        fit = _fit_from(problem, model, index, params, known, max_nfev)
        r = fit.relative_residual(problem, index)
        cost = float(r @ r)
        if best is None or cost < best_cost:
            best, best_cost = fit, cost
    return best


def _fit_from(problem, model, index, params, known, max_nfev) -> SweepFit:
    spectrum = model.spectrum_for(problem, {p.name: known.get(p.name, p.initial) for p in params})
    for _ in range(3):
        def residual(th, spectrum=spectrum):
            _, A, b = linear_system(problem, model, index, th, spectrum)
            return solve_linear(A, b, np.zeros(A.shape[1])).residual

        theta = minimise(residual, params, known, max_nfev)
        known = theta
        new_spectrum = model.spectrum_for(problem, theta)
        if spectrum is None or (new_spectrum[0] >= spectrum[0] and new_spectrum[-1] <= spectrum[-1]):
            break
        spectrum = new_spectrum
    labels, A, b = linear_system(problem, model, index, theta, spectrum)
    coef = solve_linear(A, b, np.zeros(A.shape[1])).coefficients
    return SweepFit(model, theta, dict(zip(labels, map(float, coef))), spectrum)


def pairwise_shifts(record: SweepRecord, index, max_decades: float = 10.0, step: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal shifts of adjacent temperature curves, apart from any model (the classic
    construction of a master curve).

    For each pair of neighbouring temperature levels, the shift ``d`` (decades of frequency)
    minimises the mean squared difference of ``ln E'`` and ``ln E''`` between the warmer
    curve and the colder one read at ``log f + d`` (linear interpolation, only where they
    overlap, at least two points); the shifts add up to ``log10 a_T`` of every level,
    relative to the first.

    Returns
    -------
    temperatures_C, log10_shift : ndarray
        One value per level present in ``index``.
    """
    index = np.asarray(index)
    level = record.temperature_level[index]
    levels = np.unique(level)
    temps = np.array([record.temperature_C[index][level == k].mean() for k in levels])
    curves = []
    for k in levels:
        sel = index[level == k]
        order = np.argsort(record.frequency_Hz[sel])
        sel = sel[order]
        curves.append((np.log10(record.frequency_Hz[sel]), np.log(record.storage_MPa[sel]), np.log(record.loss_MPa[sel])))
    shifts = [0.0]
    grid = np.arange(-max_decades, max_decades + step / 2, step)
    for (x0, s0, l0), (x1, s1, l1) in zip(curves[:-1], curves[1:]):
        best, best_cost = 0.0, np.inf
        for d in grid:
            xs = x1 + d
            inside = (xs >= x0[0]) & (xs <= x0[-1])
            if inside.sum() < 2:
                continue
            cost = float(np.mean((np.interp(xs[inside], x0, s0) - s1[inside]) ** 2
                                 + (np.interp(xs[inside], x0, l0) - l1[inside]) ** 2))
            if cost < best_cost - 1e-12 or (abs(cost - best_cost) <= 1e-12 and abs(d) < abs(best)):
                best, best_cost = float(d), cost
        shifts.append(shifts[-1] + best)
    return temps, np.array(shifts)


def sweep_parameter_table(problem: SweepProblem, fit: SweepFit) -> list[dict]:
    """Fitted parameters with standard errors, then the base's standard linear solid
    (:func:`sweep_parameter_estimates`)."""
    return list(sweep_parameter_estimates(problem, fit).rows)


def sweep_parameter_estimates(problem: SweepProblem, fit: SweepFit) -> ParameterEstimates:
    """Fitted parameters with standard errors, ``s^2 (J'J)^-1`` with ``s^2 = RSS/(n - p)``, and
    their covariance.

    Moduli held at their bound of zero are left out (a spectrum keeps only its active branches).
    """
    index = problem.all_points
    labels, A, b = linear_system(problem, fit.model, index, fit.theta, fit.spectrum_s)
    beta = np.array([fit.coefficients[label] for label in labels])
    active = beta > 0
    r0 = A @ beta - b
    params = fit.model.parameters(problem)
    jac = [A[:, active]]
    for p in params:
        step = 1e-6 * (abs(fit.theta[p.name]) if p.log else max(1e-4 * abs(p.upper - p.lower), 1e-9))
        shifted = dict(fit.theta, **{p.name: fit.theta[p.name] + step})
        _, A2, b2 = linear_system(problem, fit.model, index, shifted, fit.spectrum_s)
        jac.append(((A2 @ beta - b2 - r0) / step)[:, None])
    J = np.hstack(jac)
    dof = max(r0.size - J.shape[1], 1)
    names = [label for label, a in zip(labels, active) if a] + [p.name for p in params]
    values = [fit.coefficients[label] for label, a in zip(labels, active) if a] + [fit.theta[p.name] for p in params]
    cov = parameter_covariance(J, float(r0 @ r0) / dof)
    rows = standard_error_rows(names, values, J, float(r0 @ r0) / dof, covariance=cov)
    rows += fit.model.base.describe(fit.theta, fit.coefficients)
    return ParameterEstimates(tuple(names), np.array(values, dtype=float), cov, tuple(rows))
