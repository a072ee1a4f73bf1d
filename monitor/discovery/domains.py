"""The two kinds of data the workflow runs on: what fitting, holding out and testing mean for each.

:class:`TimeDomain` (recordings): whole runs are held out, residuals are forces in N, the noise
is estimated from the residual's high band (:func:`monitor.discovery.evidence.noise_level`), and
the held-out refits of a model start together from its fit to all runs (the blocks at their
common start computed once, :func:`monitor.discovery.fitting.polish_points`).
:class:`SweepDomain` (sweeps): whole temperature levels are held out, residuals are relative
modulus errors. Both hand :class:`monitor.discovery.workflow.Discovery` the same operations:
fit, hold out, gap, compare, signature, diagnostics, parameter estimates and the discovered
model of a fit (:mod:`monitor.discovery.capture`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from monitor.discovery.capture import sweep_model_of, time_model_of
from monitor.discovery.data import SweepRecord, TimeSeriesRecord
from monitor.discovery.diagnostics import sweep_diagnostics, sweep_signature, time_diagnostics, time_signature
from monitor.discovery.effects import Effect
from monitor.discovery.evidence import (
    Comparison,
    GapEstimate,
    compare,
    gap_difference,
    noise_level,
    sweep_gap,
    time_gap,
)
from monitor.discovery.fitting import ParameterEstimates, polish_points
from monitor.discovery.model import DiscoveredModel
from monitor.discovery.runs import TimeProblem
from monitor.discovery.sweep import (
    FittedSweepBase,
    LawSweepBase,
    SweepFit,
    SweepModel,
    SweepProblem,
    fit_sweep_model,
    sweep_parameter_estimates,
)
from monitor.discovery.timedomain import (
    FittedBase,
    LawBase,
    TimeFit,
    TimeModel,
    fit_time_model,
    parameter_estimates,
    run_block,
    theta_key,
)
from monitor.errors import InputDataError
from monitor.physics.laws import CombinedLaw

__all__ = ["TimeDomain", "SweepDomain", "InSample", "NOISE_FLOOR", "SHARED_BYTES"]


@dataclass(frozen=True, eq=False)
class InSample(GapEstimate):
    """The gap of a fit on the data it was fitted to, with those residuals by group."""

    residuals: dict = field(default_factory=dict, repr=False)


#: Smallest noise level assumed, relative to the force's standard deviation in a run (about the
#: resolution of a 16-bit channel): noise-free data would make every improvement "significant".
NOISE_FLOOR = 1e-4
#: Memory for the run blocks the held-out refits of a recording share (:meth:`TimeDomain.heldout`).
SHARED_BYTES = 32 * 2**20
#: Evaluations allowed to re-fit the nonlinear parameters in a cross-validation fold: from the
#: fit to all data, about one Gauss-Newton step (the linear coefficients are refitted exactly).
_FOLD_BUDGET = 3


class TimeDomain:
    """Recordings: whole runs held out, force residuals in N."""

    kind = "time"

    def __init__(self, record: TimeSeriesRecord, law: CombinedLaw | None, frame: dict | None = None):
        self.problem = TimeProblem(record, frame=frame)
        self.base = LawBase(law) if law is not None else FittedBase()
        self.all = tuple(range(len(self.problem.runs)))
        if len(self.all) < 3:
            reasons = "; ".join(f"{k}: {v}" for k, v in self.problem.rejected.items())
            raise InputDataError("discovery needs at least three runs to hold out (or one run of at least 9 load "
                                 "cycles)" + (f"; left out: {reasons}" if reasons else ""))
        self.noise: dict[int, float] = {}

    @property
    def metric(self) -> dict:
        return self.problem.gap_metric

    def groups(self) -> dict:
        return {r.index: r.run_id for r in self.problem.runs}

    def group_times(self) -> dict:
        return {r.index: r.t_s - r.t_s[0] for r in self.problem.runs}

    def base_model(self) -> TimeModel:
        return TimeModel(self.base)

    def applicable(self, effect: Effect) -> str | None:
        return effect.time_applicable(self.problem)

    def refinements(self, effect: Effect) -> tuple[Effect, ...]:
        """The effect's richer forms within its family (:meth:`Effect.time_refinements`)."""
        return effect.time_refinements(self.problem)

    def alternatives(self, effect: Effect) -> tuple[Effect, ...]:
        """Other forms of the effect's family tried in place of the library's (:meth:`Effect.time_alternatives`)."""
        return effect.time_alternatives(self.problem)

    def fit(self, model, start=None) -> TimeFit:
        """Fit to all runs; the initial-state columns settled where the fit ends (:class:`TimeModel`)."""
        fit = fit_time_model(self.problem, model, self.all, start=start)
        if model.initial_states is None:
            fit = TimeFit(model.with_initial_states(self.problem, fit.theta), fit.theta, fit.coefficients, fit.runs)
        return fit

    def heldout(self, model, full: TimeFit) -> dict:
        """Each fold refitted from the fit to all runs; the blocks of every run at the refits'
        common start (and its first Jacobian) computed once for all folds, as many as
        :data:`SHARED_BYTES` hold while the folds are refitted (the folds compute the others
        themselves; a day of 24 ten-minute bursts at 20 Hz and a model of three nonlinear
        parameters would need some 55 MB)."""
        problem = self.problem
        params = model.parameters(problem)
        shared, size = {}, 0
        for theta in polish_points(params, full.theta):
            key = theta_key(params, theta)
            for run in problem.runs:
                if size + run.n_samples * 8 * (len(full.coefficients) + 1) > SHARED_BYTES:
                    break
                block = shared[run.index, key] = run_block(problem, model, run, theta)
                size += block.columns.nbytes + block.target.nbytes
        out = {}
        for fold in problem.folds:
            train = [i for i in self.all if i not in fold]
            fit = fit_time_model(problem, model, train, start=full.theta, max_nfev=_FOLD_BUDGET, shared=shared)
            for i in fold:
                out[i] = fit.residual(problem, problem.runs[i])
        return out

    def noise_summary(self, final: TimeFit) -> dict:
        """Noise of the force channel in the runs of the final fit (one level), by run id."""
        return {self.problem.runs[i].run_id: self.noise[i] for i in final.runs}

    def rejected(self) -> dict:
        return dict(self.problem.rejected)

    def set_noise(self, full: TimeFit) -> None:
        runs = self.problem.runs
        try:
            estimate = noise_level([full.residual(self.problem, r) for r in runs], [r.frequency_Hz for r in runs],
                                   [r.sample_rate_Hz for r in runs])
        except ValueError as exc:
            raise InputDataError(f"{exc} (runs too short or sampled too slowly for their load frequency)") from None
        floor = NOISE_FLOOR * float(np.mean([np.std(r.force_N) for r in runs]))
        self.noise = {r.index: max(estimate, floor) for r in runs}

    def gap(self, residuals) -> GapEstimate:
        runs = self.problem.runs
        return time_gap(residuals, {i: runs[i].frequency_Hz for i in residuals},
                        {i: runs[i].sample_rate_Hz for i in residuals}, self.noise)

    def compare(self, before, after, gap_before, gap_after, extended: TimeFit) -> Comparison:
        return compare(before, after, self.noise, gap_before, gap_after)

    def difference(self, rival, effect, gap_rival, gap_effect, extended: TimeFit) -> dict:
        """An effect against its rival fitted in its place (:func:`monitor.discovery.evidence.gap_difference`)."""
        return gap_difference(rival, effect, self.noise, gap_rival, gap_effect)

    #: The phase error a delay ``tau`` of the force channel leaves in a model without it:
    #: ``-2 pi f tau`` in the diagnostics' quadrature over in-phase residual of a run.
    skew_phase_sign = -1.0

    def phase_rows(self, diagnostics: dict) -> list[tuple[float, float]]:
        """``(frequency, phase error)`` of the runs' held-out residuals (:mod:`monitor.discovery.diagnostics`)."""
        return [(r["frequency_Hz"], r["phase_error_rad"]) for r in diagnostics["runs"] if r["phase_error_rad"] is not None]

    def noise_rms(self) -> float:
        """The noise RMS the significance test compares with (:func:`monitor.discovery.evidence.compare`)."""
        runs = self.problem.runs
        return float(np.sqrt(sum(r.n_samples * self.noise[r.index] ** 2 for r in runs) / sum(r.n_samples for r in runs)))

    def in_sample(self, fit: TimeFit) -> "InSample":
        """The gap of ``fit`` on the runs it was fitted to (a lower bound of its held-out gap)."""
        residuals = {i: fit.residual(self.problem, self.problem.runs[i]) for i in fit.runs}
        gap = self.gap(residuals)
        return InSample(gap.gap, gap.mean_square, residuals)

    def power(self, residuals) -> dict:
        """``{run: |r|^2 / s^2}``: whitened residual power, as the significance test weighs it."""
        return {i: float(r @ r) / self.noise[i] ** 2 for i, r in residuals.items()}

    def estimates(self, fit: TimeFit) -> ParameterEstimates:
        return parameter_estimates(self.problem, fit, self.noise)

    def discovered(self, fit: TimeFit, estimates: ParameterEstimates, gap: GapEstimate, source: str) -> DiscoveredModel:
        noise = float(np.median([self.noise[i] for i in fit.runs]))
        return time_model_of(self.problem, fit, estimates, noise, gap, self.metric, source)

    def diagnostics(self, residuals) -> dict:
        return time_diagnostics(self.problem, residuals, self.noise)

    def signature(self, fit: TimeFit, effect: Effect, residuals) -> float:
        return time_signature(self.problem, fit, effect, residuals, self.noise)


class SweepDomain:
    """Sweeps: whole temperature levels held out, relative modulus residuals."""

    kind = "sweep"

    def __init__(self, record: SweepRecord, law: CombinedLaw | None, frame: dict | None = None):
        self.problem = SweepProblem(record, frame=frame)
        self.base = LawSweepBase(law) if law is not None else FittedSweepBase()

    @property
    def metric(self) -> dict:
        return self.problem.gap_metric

    def groups(self) -> dict:
        return dict(self.problem.group_labels)

    def group_times(self) -> dict:
        return {}

    def base_model(self) -> SweepModel:
        return SweepModel(self.base)

    def applicable(self, effect: Effect) -> str | None:
        return effect.sweep_applicable(self.problem)

    def refinements(self, effect: Effect) -> tuple[Effect, ...]:
        """None: a sweep's effects keep the forms of the library."""
        return ()

    def alternatives(self, effect: Effect) -> tuple[Effect, ...]:
        """None: a sweep's effects keep the forms of the library."""
        return ()

    def fit(self, model, start=None) -> SweepFit:
        return fit_sweep_model(self.problem, model, self.problem.all_points, start=start)

    def heldout(self, model, full: SweepFit) -> dict:
        out = {}
        for group, held in self.problem.folds:
            train = np.setdiff1d(self.problem.all_points, held)
            fit = fit_sweep_model(self.problem, model, train, start=full.theta, max_nfev=_FOLD_BUDGET)
            out[group] = fit.relative_residual(self.problem, held)
        return out

    def set_noise(self, full: SweepFit) -> None:
        return None

    def rejected(self) -> dict:
        return {}

    def noise_summary(self, final: SweepFit) -> dict:
        return {"relative_residual_of_final_model": self._residual_level(final)}

    def _residual_level(self, fit: SweepFit) -> float:
        r = fit.relative_residual(self.problem, self.problem.all_points)
        free = len(fit.theta) + sum(1 for v in fit.coefficients.values() if v > 0)
        return float(np.sqrt(float(r @ r) / max(r.size - free, 1)))

    def gap(self, residuals) -> GapEstimate:
        return sweep_gap(residuals)

    def compare(self, before, after, gap_before, gap_after, extended: SweepFit) -> Comparison:
        level = self._residual_level(extended)
        return compare(before, after, {g: level for g in before}, gap_before, gap_after)

    def difference(self, rival, effect, gap_rival, gap_effect, extended: SweepFit) -> dict:
        """An effect against its rival fitted in its place, the noise the effect's fit leaves."""
        level = self._residual_level(extended)
        return gap_difference(rival, effect, {g: level for g in effect}, gap_rival, gap_effect)

    #: The loss-angle error a delay ``tau`` of the force channel leaves in a model without it:
    #: ``E* exp(-i w tau)`` measured, so ``+2 pi f tau`` predicted minus measured.
    skew_phase_sign = 1.0

    def phase_rows(self, diagnostics: dict) -> list[tuple[float, float]]:
        """``(frequency, mean loss-angle error)`` of the held-out residuals (:mod:`monitor.discovery.diagnostics`)."""
        return [(r["frequency_Hz"], r["phase_error_rad"]) for r in diagnostics["frequencies"]]

    def noise_rms(self) -> None:
        """``None``: a sweep's test takes its noise from each extended fit, so no bound applies
        before fitting (sweeps are fast; every candidate is held out)."""
        return None

    def in_sample(self, fit: SweepFit) -> None:
        return None

    def estimates(self, fit: SweepFit) -> ParameterEstimates:
        return sweep_parameter_estimates(self.problem, fit)

    def discovered(self, fit: SweepFit, estimates: ParameterEstimates, gap: GapEstimate, source: str) -> DiscoveredModel:
        return sweep_model_of(self.problem, fit, estimates, self._residual_level(fit), gap, self.metric, source)

    def diagnostics(self, residuals) -> dict:
        return sweep_diagnostics(self.problem, residuals)

    def signature(self, fit: SweepFit, effect: Effect, residuals) -> float:
        return sweep_signature(self.problem, fit, effect, residuals)
