"""The composite belt model in the time domain, with model extensions, fitted by runs.

The force predicted for a run is

    F(t) = S_c (E_f eps + eta_f deps/dt)                          cords (known, PHYSICS.md 1)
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

The base model (CONTRACT.md) is the cords and one standard linear solid with constant
parameters, fitted (:class:`FittedBase`), or the standard linear solid a baseline's law
predicts for each run's amplitude, frequency and temperature (:class:`LawBase`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from monitor.errors import InputDataError
from monitor.physics.fourier import estimate_frequency, fit_harmonic
from monitor.physics.inversion import SIGNIFICANCE
from monitor.physics.laws import CombinedLaw
from monitor.discovery.data import Run, TimeSeriesRecord
from monitor.discovery.evidence import time_gap_metric
from monitor.discovery.fitting import Nonlinear, minimise, solve_linear, standard_error_rows
from monitor.discovery.viscoelastic import branches_from_sls, maxwell_stress, sls_rows

__all__ = ["RunData", "TimeProblem", "FittedBase", "LawBase", "TimeModel", "TimeFit", "fit_time_model",
           "parameter_table", "cycle_threshold"]

#: A recording of a single run is cut into up to this many time blocks of whole cycles ...
_BLOCKS_OF_A_SINGLE_RUN = 4
#: ... of at least this many cycles each.
_CYCLES_PER_BLOCK = 3
#: A branch's initial state is fitted only in runs at least this many relaxation times long
#: (where its transient is seen to decay); in shorter runs the branch starts relaxed. Over a
#: run much shorter than ``tau`` the column ``exp(-t/tau)`` is an offset and a slope, and
#: would let the model explain per-run offsets by a relaxation.
INITIAL_STATE_RUN_FRACTION = 5.0


@dataclass(frozen=True, eq=False)
class RunData:
    """One run (or one time block of a run) prepared for the model.

    Attributes
    ----------
    index : int
    run_id : str
    t_s : ndarray
        Absolute sample times.
    run_start_s : float
        Start of the run it belongs to (cycles of a run are counted from here).
    sample_rate_Hz : float
        Of the run it belongs to.
    displacement_mm, velocity_mm_s, force_N : ndarray
    temperature_C : ndarray or None
    frequency_Hz, amplitude_mm : float
        Of the dominant sinusoid of the displacement.
    spline : CubicSpline
        Of the displacement of the whole run it belongs to.
    """

    index: int
    run_id: str
    t_s: np.ndarray
    run_start_s: float
    sample_rate_Hz: float
    displacement_mm: np.ndarray
    velocity_mm_s: np.ndarray
    force_N: np.ndarray
    temperature_C: np.ndarray | None
    frequency_Hz: float
    amplitude_mm: float
    spline: CubicSpline = field(repr=False)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def mean_temperature_C(self) -> float:
        return float(np.mean(self.temperature_C)) if self.temperature_C is not None else float("nan")

    @property
    def cycles(self) -> np.ndarray:
        """Load cycles since the start of the run."""
        return (self.t_s - self.run_start_s) * self.frequency_Hz

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def kinematics(self, skew_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement and velocity at ``t - skew``, from the cubic spline of the samples.

        Beyond the ends the spline's end polynomials extrapolate (a skew is a fraction of a
        load cycle, a few samples at most).
        """
        if skew_s == 0.0:
            return self.displacement_mm, self.velocity_mm_s
        t = self.t_s - skew_s
        return self.spline(t), self.spline(t, 1)


def cycle_threshold(n_samples: int) -> float:
    """Amplitudes of a displacement, in standard errors, below which it shows no load cycle.

    The load frequency is searched over the run (about ``n`` trial frequencies: the
    periodogram's ``n/2``, refined continuously), and noise alone puts the largest of ``N``
    chi-square(2) amplitudes beyond ``k`` standard errors with probability about
    ``N exp(-k^2/2)``. The threshold ``k = sqrt(SIGNIFICANCE^2 + 2 ln n)`` keeps that chance at
    the single-frequency level of :data:`monitor.physics.inversion.SIGNIFICANCE` (1 %); measured on
    pure noise it keeps 1.5-2.5 % of runs of 100-2000 samples, where ``SIGNIFICANCE`` alone
    (3 standard errors) would keep 50-90 %.
    """
    return float(np.sqrt(SIGNIFICANCE**2 + 2.0 * np.log(max(n_samples, 2))))


def _prepare_run(index: int, t_s, x, force, temperature, run: Run, run_id: str, spline: CubicSpline) -> RunData:
    """A run (or block) for the model; ``InputDataError`` when its displacement shows no load cycle."""
    frequency = float(estimate_frequency(t_s, x).frequency_Hz)
    cycles = frequency * float(t_s[-1] - t_s[0])
    if cycles < 1.0:
        raise InputDataError(f"{cycles:.2g} load cycles at {frequency:.3g} Hz: fewer than one")
    fit = fit_harmonic(t_s, x, frequency, max_error=False)
    _, c1, s1 = fit.coefficients[0]
    amplitude = float(fit.amplitude[0])
    gradient = np.array([0.0, c1, s1]) / amplitude
    se = float(np.sqrt(gradient @ fit.covariance[0] @ gradient))
    threshold = cycle_threshold(t_s.size)
    if not amplitude > threshold * se:
        raise InputDataError(
            f"no load cycle: the displacement's strongest sinusoid, {amplitude:.2g} mm at {frequency:.3g} Hz, "
            f"is under {threshold:.2g} standard errors ({se:.2g} mm)"
        )
    return RunData(
        index, run_id, t_s, float(run.t_s[0]), run.sample_rate_Hz, x, spline(t_s, 1), force, temperature,
        frequency, amplitude, spline,
    )


@dataclass(frozen=True, eq=False)
class TimeProblem:
    """A recording prepared for discovery: runs, the belt, reference values and folds.

    Parameters
    ----------
    record : TimeSeriesRecord

    Notes
    -----
    Held-out data are whole runs (leave one run out). A recording of one run is cut into up to
    four time blocks of at least three whole cycles, each then treated as a run with its own
    unknown initial state (cycles still count from the start of the run). A run or block whose
    displacement shows no load cycle (:func:`cycle_threshold`) or less than one is left out,
    its reason in ``rejected`` under its id (``run01#4`` for a block).
    """

    record: TimeSeriesRecord
    runs: tuple[RunData, ...] = field(init=False)
    rejected: dict = field(init=False)

    def __post_init__(self) -> None:
        prepared, rejected = [], {}
        for run in self.record.runs:
            try:
                pieces = _split_single_run(run) if len(self.record.runs) == 1 else [
                    (run.t_s, run.displacement_mm, run.force_N, run.temperature_C, run.run_id)]
            except InputDataError as exc:
                rejected[run.run_id] = str(exc)
                continue
            spline = CubicSpline(run.t_s, run.displacement_mm)
            for t, x, force, temp, rid in pieces:
                try:
                    prepared.append(_prepare_run(len(prepared), t, x, force, temp, run, rid, spline))
                except InputDataError as exc:
                    rejected[rid] = str(exc)
        object.__setattr__(self, "runs", tuple(prepared))
        object.__setattr__(self, "rejected", rejected)

    @property
    def geometry(self):
        return self.record.belt.geometry

    @property
    def cords(self):
        return self.record.belt.cords

    @cached_property
    def folds(self) -> tuple[tuple[int, ...], ...]:
        """Held-out groups of run indices: one run each."""
        return tuple((r.index,) for r in self.runs)

    @cached_property
    def gap_metric(self) -> dict:
        """Name, unit and definition of the held-out gap, with the groups held out."""
        if len(self.record.runs) == 1:
            return time_gap_metric("time blocks of the recording's single run (leave one block out)")
        return time_gap_metric("runs (leave one run out)")

    @cached_property
    def reference_temperature_C(self) -> float:
        temps = [r.mean_temperature_C for r in self.runs if r.temperature_C is not None]
        return float(np.median(temps)) if temps else float("nan")

    @cached_property
    def reference_amplitude_mm(self) -> float:
        return float(np.median([r.amplitude_mm for r in self.runs]))

    @cached_property
    def time_span_s(self) -> tuple[float, float]:
        return float(self.runs[0].t_s[0]), float(max(r.t_s[-1] for r in self.runs))

    @cached_property
    def frequencies_Hz(self) -> np.ndarray:
        return np.array([r.frequency_Hz for r in self.runs])

    def maxwell(self, run: RunData, tau_s: float, skew_s: float) -> np.ndarray:
        """Unit Maxwell-branch stress of a run (or time block), relaxed at the start of its run.

        Each run of the recording is simulated on its own, from a relaxed branch at its first
        sample; the time blocks of a single run are simulated together, so that a block
        continues from the one before. Any other initial state differs from this by
        ``c exp(-(t - t_first)/tau)``, the initial-state column of the terms that have one.
        """
        key = (run.run_start_s, float(tau_s), float(skew_s))
        cache = self._maxwell_cache
        if key not in cache:
            if len(cache) > 64 * len(self._blocks):
                cache.pop(next(iter(cache)))
            blocks = self._blocks[run.run_start_s]
            x = np.concatenate([self.kinematics(b, skew_s)[0] for b in blocks])
            v = np.concatenate([self.kinematics(b, skew_s)[1] for b in blocks])
            t = np.concatenate([b.t_s for b in blocks])
            stress = maxwell_stress(t, x, v, tau_s, self.geometry)
            edges = np.cumsum([0] + [b.n_samples for b in blocks])
            cache[key] = {b.index: stress[lo:hi] for b, lo, hi in zip(blocks, edges[:-1], edges[1:])}
        return cache[key][run.index]

    @cached_property
    def _blocks(self) -> dict[float, tuple[RunData, ...]]:
        """``{run start: its prepared blocks, in time order}`` (one block for most runs)."""
        out: dict[float, list[RunData]] = {}
        for r in self.runs:
            out.setdefault(r.run_start_s, []).append(r)
        return {start: tuple(blocks) for start, blocks in out.items()}

    def kinematics(self, run: RunData, skew_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement and velocity of a run at ``t - skew`` (memoised)."""
        key = (run.index, float(skew_s))
        cache = self._kinematics_cache
        if key not in cache:
            if len(cache) > 8 * len(self.runs):
                cache.pop(next(iter(cache)))
            cache[key] = run.kinematics(skew_s)
        return cache[key]

    def initial_state_basis(self, run: RunData, taus: tuple[float, ...]) -> np.ndarray:
        """Orthonormal basis of ``exp(-(t - t_first)/tau_k)`` over the run (memoised)."""
        key = (run.index, taus)
        cache = self._basis_cache
        if key not in cache:
            if len(cache) > 16 * len(self.runs):
                cache.pop(next(iter(cache)))
            if taus:
                start = run.t_s - run.t_s[0]
                cache[key] = np.linalg.qr(np.column_stack([np.exp(-start / tau) for tau in taus]))[0]
            else:
                cache[key] = np.zeros((run.n_samples, 0))
        return cache[key]

    @cached_property
    def _basis_cache(self) -> dict:
        return {}

    @cached_property
    def _maxwell_cache(self) -> dict:
        return {}

    @cached_property
    def _kinematics_cache(self) -> dict:
        return {}


def _split_single_run(run: Run):
    est = estimate_frequency(run.t_s, run.displacement_mm)
    period_samples = run.sample_rate_Hz / est.frequency_Hz
    cycles = int(run.n_samples // period_samples)
    blocks = min(_BLOCKS_OF_A_SINGLE_RUN, cycles // _CYCLES_PER_BLOCK)
    if blocks < 2:
        return [(run.t_s, run.displacement_mm, run.force_N, run.temperature_C, run.run_id)]
    per_block = cycles // blocks
    edges = [int(round(k * per_block * period_samples)) for k in range(blocks)] + [run.n_samples]
    out = []
    for k in range(blocks):
        sl = slice(edges[k], edges[k + 1])
        temp = None if run.temperature_C is None else run.temperature_C[sl]
        out.append((run.t_s[sl], run.displacement_mm[sl], run.force_N[sl], temp, f"{run.run_id}#{k + 1}"))
    return out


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
        strain = problem.kinematics(run, skew_s)[0] / problem.geometry.gauge_length_mm
        tau = theta["relaxation_time_s"] * tau_factor
        area = problem.geometry.matrix_area_mm2
        return [
            RubberTerm("relaxed_MPa", area * strain, True),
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
        skew = float(sum(e.time_shift_s(theta) for e in self.effects))
        tau_factor = float(np.prod([e.relaxation_factor(problem, run, theta) for e in self.effects]))
        terms = list(self.base.rubber_terms(problem, run, theta, skew, tau_factor))
        for effect in self.effects:
            for label, tau in effect.extra_branches(theta):
                column = problem.geometry.matrix_area_mm2 * problem.maxwell(run, tau * tau_factor, skew)
                terms.append(RubberTerm(label, column, True))
        return terms, skew

    def design(self, problem: TimeProblem, run: RunData, theta: Mapping[str, float]) -> RunDesign:
        """Columns of one run at nonlinear parameters ``theta``."""
        terms, skew = self._terms(problem, run, theta)
        x, v = problem.kinematics(run, skew)
        g, cords = problem.geometry, problem.cords
        strain, rate = x / g.gauge_length_mm, v / g.gauge_length_mm
        known = g.total_cord_area_mm2 * (cords.modulus_MPa * strain + cords.damping_MPa_s * rate)
        factor = np.ones(run.n_samples)
        for effect in self.effects:
            factor = factor * effect.stiffness_factor(problem, run, theta)
        labels, columns, lower = [], [], []
        for term in terms:
            if term.free:
                labels.append(term.label)
                columns.append(factor * term.column)
                lower.append(0.0)
            else:
                known = known + factor * term.column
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


def _stacked(problem: TimeProblem, model: TimeModel, theta, runs: Sequence[int]):
    """Shared columns and target of ``runs``, with each run's initial-state columns profiled out.

    Returns the labels, the columns, the target, the lower bounds and the number of
    initial-state columns profiled out.
    """
    designs = [model.design(problem, problem.runs[i], theta) for i in runs]
    X = np.vstack([_project_out(d.nuisance, d.columns) for d in designs])
    y = np.concatenate([_project_out(d.nuisance, problem.runs[i].force_N - d.known) for i, d in zip(runs, designs)])
    return designs[0].labels, X, y, designs[0].lower, sum(d.nuisance.shape[1] for d in designs)


def fit_time_model(
    problem: TimeProblem,
    model: TimeModel,
    runs: Sequence[int],
    start: Mapping[str, float] | None = None,
    max_nfev: int | None = None,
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

    Returns
    -------
    TimeFit
    """
    runs = tuple(runs)

    def residual(theta):
        _, X, y, lower, _ = _stacked(problem, model, theta, runs)
        return solve_linear(X, y, lower).residual

    theta = minimise(residual, model.parameters(problem), start, max_nfev)
    labels, X, y, lower, _ = _stacked(problem, model, theta, runs)
    coef = solve_linear(X, y, lower).coefficients
    return TimeFit(model, theta, dict(zip(labels, map(float, coef))), runs)


def parameter_table(problem: TimeProblem, fit: TimeFit, noise_N: Mapping[int, float]) -> list[dict]:
    """Every fitted parameter with its standard error, ``s^2 (J'J)^-1`` on whitened residuals.

    The Jacobian is taken with respect to the nonlinear parameters (forward differences) and
    the shared linear coefficients, the runs' initial-state coefficients profiled out (exact
    for coefficients that enter linearly). ``s^2 = max(1, RSS_w / (n - p))``, ``RSS_w`` the
    whitened residual sum of squares and ``p`` every fitted coefficient with the initial
    states: a model that leaves more than the noise widens its errors by its lack of fit. A
    singular Jacobian leaves no standard error (``None``, with the reason).
    """
    model, runs = fit.model, fit.runs
    params = model.parameters(problem)
    labels, X, y, lower, n_initial = _stacked(problem, model, fit.theta, runs)
    sol = solve_linear(X, y, lower)
    weights = np.concatenate([np.full(problem.runs[i].n_samples, 1.0 / noise_N[i]) for i in runs])
    jac = [-(X * weights[:, None])]
    for p in params:
        step = 1e-5 * (abs(fit.theta[p.name]) if p.log else max(abs(p.upper - p.lower), 1e-9))
        shifted = dict(fit.theta, **{p.name: fit.theta[p.name] + step})
        _, X2, y2, _, _ = _stacked(problem, model, shifted, runs)
        r2 = y2 - X2 @ sol.coefficients
        jac.append(((r2 - sol.residual) / step * weights)[:, None])
    J = np.hstack(jac)
    whitened = sol.residual * weights
    dof = max(J.shape[0] - J.shape[1] - n_initial, 1)
    scale = max(1.0, float(whitened @ whitened) / dof)
    values = [float(c) for c in sol.coefficients] + [float(fit.theta[p.name]) for p in params]
    names = list(labels) + [p.name for p in params]
    return standard_error_rows(names, values, J, scale)
