"""The composite belt model in the time domain, with model extensions, fitted by runs.

The force predicted for a run is

    F(t) = S_c (E_f eps + eta_f deps/dt)                          cords (known, docs/physics.md §1)
         + g(t) S_m [q0 eps + sum_k Delta_k m_tau_k(eps)]          rubber, Wiechert form, times a
                                                                   stiffness factor (temperature,
                                                                   amplitude, softening)
         + additive columns                                        e.g. friction, drift
         + c exp(-(t - t_first)/tau_1)                             unknown initial state

with the strain ``eps = x(t - skew)/L`` of the measured displacement. For fixed nonlinear
parameters (relaxation times, skew, ...) the force is linear in every other coefficient.
The initial-state coefficient ``c`` of the base model's branch belongs to each run (or time
block) and is fitted on every run, held out or not: it is the run's initial condition, not
a property of the belt (only in runs at least five relaxation times long; which runs is
settled by the base model's fit, :class:`TimeModel`). Every branch is simulated run by run,
relaxed at the first sample of its run (the time blocks of a single run continue one
another); branches added by extensions have no initial-state column.

The base model (docs/contract.md) is the cords and one standard linear solid with constant
parameters, fitted (:class:`FittedBase`), or the standard linear solid a baseline's law
predicts for each run's amplitude, frequency and temperature (:class:`LawBase`).

The runs themselves (:class:`RunData`, :class:`TimeProblem`, :func:`cycle_threshold`) are
prepared in :mod:`monitor.discovery.runs`; they are importable from here too.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from monitor.discovery.fitting import (
    Nonlinear,
    ParameterEstimates,
    minimise,
    parameter_covariance,
    solve_linear,
    standard_error_rows,
)
from monitor.discovery.runs import RunData, TimeProblem, cycle_threshold
from monitor.discovery.viscoelastic import branches_from_sls, sls_rows
from monitor.physics.laws import CombinedLaw

__all__ = ["RunData", "TimeProblem", "FittedBase", "LawBase", "TimeModel", "TimeFit", "fit_time_model",
           "parameter_table", "parameter_estimates", "cycle_threshold", "RunBlock", "run_block", "solve_blocks",
           "theta_key"]

#: A branch's initial state is fitted only in runs at least this many relaxation times long
#: (where its transient is seen to decay); in shorter runs the branch starts relaxed. Over a
#: run much shorter than ``tau`` the column ``exp(-t/tau)`` is an offset and a slope, and
#: would let the model explain per-run offsets by a relaxation.
INITIAL_STATE_RUN_FRACTION = 5.0


@dataclass(frozen=True)
class RubberTerm:
    """One term of the rubber stress in a run: a column and whether its coefficient is free.

    A term with a ``relaxation_time_s`` has an unknown initial state in every run long enough
    to see it decay (an initial-state column ``exp(-(t - t_first)/tau)``, see
    :data:`INITIAL_STATE_RUN_FRACTION`); the base model's branch is such a term.
    Branches added by an extension start relaxed at the start of each run instead
    (:meth:`TimeProblem.maxwell`): a free initial state per run would let a slow branch stand
    in for a per-run offset.
    """

    label: str
    column: np.ndarray
    free: bool
    relaxation_time_s: float | None = None


@dataclass(frozen=True)
class FittedBase:
    """Cords and one standard linear solid with constant, fitted parameters."""

    name: str = "standard linear solid (constant parameters, fitted)"

    def parameters(self, problem: TimeProblem, initial_states: frozenset | None = None) -> tuple[Nonlinear, ...]:
        """The relaxation time, around ``1/w`` of the median load frequency.

        With settled initial states (:class:`TimeModel`) it stays below a fifth of every run
        whose initial state is fitted: slower, the initial-state column would be an offset and
        a slope per run (:data:`INITIAL_STATE_RUN_FRACTION`); a slower relaxation is an added
        branch's, which starts relaxed.
        """
        f = float(np.median(problem.frequencies_Hz))
        centre = 1.0 / (2 * np.pi * f)
        lower, upper = 1e-3 * centre, 1e3 * centre
        if initial_states:
            upper = min([upper] + [r.duration_s / INITIAL_STATE_RUN_FRACTION for r in problem.runs
                                   if (r.index, "branch_MPa") in initial_states])
        grid = tuple(t for t in centre * 10.0 ** np.arange(-1.5, 1.51, 0.5) if t <= upper) or (upper,)
        return (Nonlinear("relaxation_time_s", min(centre, upper), lower, upper, log=True, grid=grid),)

    def rubber_terms(self, problem: TimeProblem, run: RunData, theta, skew_s: float, tau_factor: float):
        tau = theta["relaxation_time_s"] * tau_factor
        area = problem.geometry.matrix_area_mm2
        return [
            RubberTerm("relaxed_MPa", problem.drive(run, skew_s).rubber_column, True),
            RubberTerm("branch_MPa", area * problem.maxwell(run, tau, skew_s), True, tau),
        ]

    def describe(self, theta: Mapping[str, float], coefficients: Mapping[str, float]) -> list[dict]:
        """The standard linear solid of the fit (:func:`~monitor.discovery.viscoelastic.sls_rows`)."""
        return sls_rows(coefficients["relaxed_MPa"], coefficients["branch_MPa"], theta["relaxation_time_s"])


@dataclass(frozen=True)
class LawBase:
    """The standard linear solid of a baseline law ``P(M, f, T)``, per run (no free parameter)."""

    law: CombinedLaw
    name: str = "standard linear solid from the baseline law"

    def parameters(self, problem: TimeProblem, initial_states: frozenset | None = None) -> tuple[Nonlinear, ...]:
        return ()

    def rubber_terms(self, problem: TimeProblem, run: RunData, theta, skew_s: float, tau_factor: float):
        temperature = run.mean_temperature_C
        if not np.isfinite(temperature):
            temperature = self.law.reference_point["temperature_C"]
        rubber = self.law.predict(run.amplitude_mm, run.frequency_Hz, temperature).rubber()
        q0, delta, tau = branches_from_sls(rubber)
        strain = problem.kinematics(run, skew_s)[0] / problem.geometry.gauge_length_mm
        area = problem.geometry.matrix_area_mm2
        tau = tau * tau_factor
        return [
            RubberTerm("law_relaxed", area * q0 * strain, False),
            RubberTerm("law_branch", area * delta * problem.maxwell(run, tau, skew_s), False, tau),
        ]

    def describe(self, theta, coefficients) -> list[dict]:
        return []


@dataclass(frozen=True)
class RunDesign:
    """The design of one run: known force, free columns by label, initial-state basis (orthonormal)."""

    known: np.ndarray
    labels: tuple[str, ...]
    columns: np.ndarray
    lower: np.ndarray
    nuisance: np.ndarray


@dataclass(frozen=True)
class TimeModel:
    """A base model and the effects added to it (in the order they were added).

    Attributes
    ----------
    base : FittedBase or LawBase
    effects : tuple of Effect
    initial_states : frozenset of (int, str), optional
        ``(run index, term label)`` of the terms with an initial-state column in each run,
        settled once (:meth:`with_initial_states`). ``None``: decided at every ``theta`` by
        :data:`INITIAL_STATE_RUN_FRACTION`, which makes the fit's cost jump where a relaxation
        time crosses a fifth of a run; a settled model has a cost continuous in its parameters
        (its held-out refits and finite differences do not meet the jump).
    """

    base: FittedBase | LawBase
    effects: tuple = ()
    initial_states: frozenset | None = None

    def with_effect(self, effect) -> "TimeModel":
        return TimeModel(self.base, self.effects + (effect,), self.initial_states)

    def without(self, effect) -> "TimeModel":
        """This model less ``effect`` (its initial states to be settled again)."""
        return TimeModel(self.base, tuple(e for e in self.effects if e is not effect))

    def with_initial_states(self, problem: TimeProblem, theta: Mapping[str, float]) -> "TimeModel":
        """This model with the initial-state columns it has at ``theta`` settled for every run."""
        settled = frozenset(
            (run.index, term.label) for run in problem.runs for term in self._terms(problem, run, theta)[0]
            if _has_initial_state(term, run, None)
        )
        return TimeModel(self.base, self.effects, settled)

    def parameters(self, problem: TimeProblem) -> tuple[Nonlinear, ...]:
        params = list(self.base.parameters(problem, self.initial_states))
        for effect in self.effects:
            params += effect.time_parameters(problem)
        return tuple(params)

    def _terms(self, problem: TimeProblem, run: RunData, theta: Mapping[str, float]):
        """The run's rubber terms and its delay."""
        skew = float(sum(e.time_shift_s(problem, run, theta) for e in self.effects))
        tau_factor = float(np.prod([e.relaxation_factor(problem, run, theta) for e in self.effects]))
        terms = list(self.base.rubber_terms(problem, run, theta, skew, tau_factor))
        for effect in self.effects:
            for label, tau in effect.extra_branches(theta):
                column = problem.geometry.matrix_area_mm2 * problem.maxwell(run, tau * tau_factor, skew)
                terms.append(RubberTerm(label, column, True))
        return terms, skew

    def design(self, problem: TimeProblem, run: RunData, theta: Mapping[str, float]) -> RunDesign:
        """Columns of one run at nonlinear parameters ``theta``.

        What depends on the delay alone (strain, rate, the cords' known force) is the run's
        :meth:`TimeProblem.drive`, computed once; a stiffness factor of exactly 1 (no effect
        that scales the rubber) leaves the rubber's columns as they are.
        """
        terms, skew = self._terms(problem, run, theta)
        drive = problem.drive(run, skew)
        strain, rate, known = drive.strain, drive.rate, drive.cord_force_N
        factor = 1.0
        for effect in self.effects:
            factor = factor * effect.stiffness_factor(problem, run, theta)
        scaled = not (np.isscalar(factor) and factor == 1.0)
        labels, columns, lower = [], [], []
        for term in terms:
            if term.free:
                labels.append(term.label)
                columns.append(factor * term.column if scaled else term.column)
                lower.append(0.0)
            else:
                known = known + (factor * term.column if scaled else term.column)
        for effect in self.effects:
            for label, column in effect.additive_columns(problem, run, strain, rate, theta):
                labels.append(label)
                columns.append(column)
                lower.append(-np.inf)
        taus = tuple(t.relaxation_time_s for t in terms if _has_initial_state(t, run, self.initial_states))
        nuisance = problem.initial_state_basis(run, taus)
        cols = np.column_stack(columns) if columns else np.zeros((run.n_samples, 0))
        return RunDesign(known, tuple(labels), cols, np.array(lower), nuisance)


def _has_initial_state(term: RubberTerm, run: RunData, settled: frozenset | None) -> bool:
    if term.relaxation_time_s is None:
        return False
    if settled is not None:
        return (run.index, term.label) in settled
    return term.relaxation_time_s <= run.duration_s / INITIAL_STATE_RUN_FRACTION


@dataclass(frozen=True)
class TimeFit:
    """A model fitted to some runs.

    Attributes
    ----------
    model : TimeModel
    theta : dict
        Nonlinear parameters.
    coefficients : dict
        Linear coefficients by label (shared by all runs).
    runs : tuple of int
        Runs it was fitted to.
    """

    model: TimeModel
    theta: dict
    coefficients: dict
    runs: tuple[int, ...]

    def residual(self, problem: TimeProblem, run: RunData) -> np.ndarray:
        """Measured minus predicted force of ``run``, its initial state fitted on the run itself."""
        d = self.model.design(problem, run, self.theta)
        beta = np.array([self.coefficients[label] for label in d.labels])
        return _project_out(d.nuisance, run.force_N - d.known - d.columns @ beta)


def _project_out(basis: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` less their projection on the orthonormal columns of ``basis``."""
    if basis.shape[1] == 0:
        return values
    return values - basis @ (basis.T @ values)


@dataclass(frozen=True)
class _Stacked:
    """The least-squares problem of some runs at given nonlinear parameters.

    Attributes
    ----------
    labels : tuple of str
        Labels of the shared linear coefficients.
    columns, target : ndarray
        Their columns and the force they explain, the runs one after another, each run's
        initial-state columns profiled out.
    lower : ndarray
        Lower bounds of the coefficients.
    n_initial : int
        Number of initial-state columns profiled out (over all the runs).
    """

    labels: tuple[str, ...]
    columns: np.ndarray
    target: np.ndarray
    lower: np.ndarray
    n_initial: int


def _stacked(problem: TimeProblem, model: TimeModel, theta, runs: Sequence[int]) -> _Stacked:
    """Shared columns and target of ``runs``, with each run's initial-state columns profiled out."""
    designs = [model.design(problem, problem.runs[i], theta) for i in runs]
    X = np.vstack([_project_out(d.nuisance, d.columns) for d in designs])
    y = np.concatenate([_project_out(d.nuisance, problem.runs[i].force_N - d.known) for i, d in zip(runs, designs)])
    return _Stacked(designs[0].labels, X, y, designs[0].lower, sum(d.nuisance.shape[1] for d in designs))


@dataclass(frozen=True, eq=False)
class RunBlock:
    """One run's least-squares problem at given nonlinear parameters, initial states profiled out.

    Attributes
    ----------
    labels : tuple of str
    lower : ndarray
        Lower bounds of the shared coefficients.
    columns, target : ndarray
        The run's shared columns and the force they explain, its initial-state columns
        projected out.
    triangle : ndarray, (k + 1, k + 1)
        ``R`` of the QR factorisation of ``[columns, target]``: the run's whole contribution to
        the normal equations, so that the shared coefficients of any set of runs follow from
        their triangles alone (``|X b - y|^2 = |R [b; -1]|^2``).
    """

    labels: tuple[str, ...]
    lower: np.ndarray
    columns: np.ndarray
    target: np.ndarray
    triangle: np.ndarray


def run_block(problem: TimeProblem, model: TimeModel, run: RunData, theta: Mapping[str, float]) -> RunBlock:
    """:class:`RunBlock` of ``run`` at ``theta``."""
    d = model.design(problem, run, theta)
    k = d.columns.shape[1]
    both = np.empty((run.n_samples, k + 1))
    both[:, :k] = d.columns
    np.subtract(run.force_N, d.known, out=both[:, k])
    both = _project_out(d.nuisance, both)
    return RunBlock(d.labels, d.lower, both[:, :k], both[:, k], np.linalg.qr(both, mode="r"))


def theta_key(parameters: Sequence[Nonlinear], theta: Mapping[str, float]) -> tuple[float, ...]:
    """``theta`` as a key: its values in the order of ``parameters``."""
    return tuple(float(theta[p.name]) for p in parameters)


def solve_blocks(blocks: Sequence[RunBlock]) -> tuple[np.ndarray, np.ndarray]:
    """Shared coefficients of some runs (bounded least squares on their stacked triangles, the
    same solution as on their stacked samples) and the residual they leave, run after run."""
    coef = _coefficients(blocks)
    if coef.size == 0:
        return coef, np.concatenate([b.target for b in blocks])
    return coef, np.concatenate([b.target - b.columns @ coef for b in blocks])


def fit_time_model(
    problem: TimeProblem,
    model: TimeModel,
    runs: Sequence[int],
    start: Mapping[str, float] | None = None,
    max_nfev: int | None = None,
    shared: Mapping | None = None,
) -> TimeFit:
    """Fit ``model`` to ``runs`` by separable least squares.

    Parameters
    ----------
    problem : TimeProblem
    model : TimeModel
    runs : sequence of int
        Indices of the runs to fit.
    start : mapping, optional
        Nonlinear parameters to start from (a fit of a smaller model or on more runs).
    max_nfev : int, optional
        Budget of the nonlinear polish.
    shared : mapping, optional
        ``{(run index, theta_key): RunBlock}`` already computed (the blocks at the start of
        the held-out refits, :func:`monitor.discovery.fitting.polish_points`).

    Returns
    -------
    TimeFit
    """
    runs = tuple(runs)
    params = model.parameters(problem)
    shared = shared or {}
    triangles: dict = {}  # the runs' triangles at every theta evaluated: the coefficients at the end

    def blocks(theta):
        key = theta_key(params, theta)
        found = [shared.get((i, key)) or run_block(problem, model, problem.runs[i], theta) for i in runs]
        triangles[key] = [_Triangle(b.labels, b.lower, b.triangle) for b in found]
        return found

    def residual(theta):
        return solve_blocks(blocks(theta))[1]

    theta = minimise(residual, params, start, max_nfev)
    found = triangles.get(theta_key(params, theta)) or blocks(theta)
    coef = _coefficients(found)
    return TimeFit(model, theta, dict(zip(found[0].labels, map(float, coef))), runs)


@dataclass(frozen=True)
class _Triangle:
    """What the coefficients of a set of runs need of each (:class:`RunBlock`)."""

    labels: tuple[str, ...]
    lower: np.ndarray
    triangle: np.ndarray


def _coefficients(blocks) -> np.ndarray:
    """Shared coefficients from the runs' triangles (as :func:`solve_blocks`)."""
    k = len(blocks[0].labels)
    if k == 0:
        return np.zeros(0)
    R = np.vstack([b.triangle for b in blocks])
    return solve_linear(R[:, :k], R[:, k], blocks[0].lower).coefficients


def parameter_table(problem: TimeProblem, fit: TimeFit, noise_N: Mapping[int, float]) -> list[dict]:
    """Every fitted parameter with its standard error (:func:`parameter_estimates`)."""
    estimates = parameter_estimates(problem, fit, noise_N)
    return list(estimates.rows[: len(estimates.names)])


def parameter_estimates(problem: TimeProblem, fit: TimeFit, noise_N: Mapping[int, float]) -> ParameterEstimates:
    """Every fitted parameter with its standard error, ``s^2 (J'J)^-1`` on whitened residuals,
    their covariance, and the standard linear solid of the base (rows without standard error).

    The Jacobian is taken with respect to the nonlinear parameters (forward differences) and
    the shared linear coefficients, the runs' initial-state coefficients profiled out (exact
    for coefficients that enter linearly). ``s^2 = max(1, RSS_w / (n - p))``, ``RSS_w`` the
    whitened residual sum of squares and ``p`` every fitted coefficient with the initial
    states: a model that leaves more than the noise widens its errors by its lack of fit. A
    singular Jacobian leaves no standard error (``None``, with the reason).
    """
    model, runs = fit.model, fit.runs
    params = model.parameters(problem)
    stacked = _stacked(problem, model, fit.theta, runs)
    sol = solve_linear(stacked.columns, stacked.target, stacked.lower)
    weights = np.concatenate([np.full(problem.runs[i].n_samples, 1.0 / noise_N[i]) for i in runs])
    jac = [-(stacked.columns * weights[:, None])]
    for p in params:
        step = 1e-5 * (abs(fit.theta[p.name]) if p.log else max(abs(p.upper - p.lower), 1e-9))
        shifted = _stacked(problem, model, dict(fit.theta, **{p.name: fit.theta[p.name] + step}), runs)
        r2 = shifted.target - shifted.columns @ sol.coefficients
        jac.append(((r2 - sol.residual) / step * weights)[:, None])
    J = np.hstack(jac)
    whitened = sol.residual * weights
    dof = max(J.shape[0] - J.shape[1] - stacked.n_initial, 1)
    scale = max(1.0, float(whitened @ whitened) / dof)
    values = [float(c) for c in sol.coefficients] + [float(fit.theta[p.name]) for p in params]
    names = list(stacked.labels) + [p.name for p in params]
    cov = parameter_covariance(J, scale)
    rows = standard_error_rows(names, values, J, scale, covariance=cov)
    rows += model.base.describe(fit.theta, fit.coefficients)
    return ParameterEstimates(tuple(names), np.array(values), cov, tuple(rows))
