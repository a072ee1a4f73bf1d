"""Forward selection of missing effects, judged on held-out data.

``Discovery(...).fit(data)`` starts from the base model (cords and one standard linear solid
with constant parameters, fitted; or a baseline's law), measures its disagreement with the
data on held-out runs or temperatures, and then repeatedly

1. scores the signature of every applicable candidate in the held-out residual (a score
   test, :mod:`monitor.discovery.diagnostics`); candidates whose signature is absent
   (``F <`` :data:`SIGNATURE_SCREEN`) are not fitted, nor any beyond the :data:`MAX_FITTED`
   strongest;
2. fits the current model extended by each remaining candidate, in every cross-validation
   fold, and scores its held-out gap and test statistic;
3. ranks the candidates by held-out gap; adds the best one only when its improvement is
   significant (:mod:`monitor.discovery.evidence`: a test against chance **and** a material
   reduction). Parsimony breaks near ties: a significant candidate with fewer parameters is
   preferred when the best one does not beat it on held-out data (``z <`` :data:`Z_TIE`, the
   same z test with the simpler candidate as the reference);
4. refits and repeats, until no candidate is significant or the library is exhausted.

The result is a small immutable :class:`DiscoveryResult`; :mod:`monitor.reports.discovery`
formats it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from threadpoolctl import threadpool_limits

from monitor.discovery.data import SweepRecord, TimeSeriesRecord
from monitor.discovery.diagnostics import sweep_diagnostics, sweep_signature, time_diagnostics, time_signature
from monitor.discovery.effects import LIBRARY, Effect
from monitor.discovery.evidence import Comparison, GapEstimate, compare, noise_level, sweep_gap, time_gap
from monitor.discovery.runs import TimeProblem
from monitor.discovery.sweep import (
    FittedSweepBase,
    LawSweepBase,
    SweepFit,
    SweepModel,
    SweepProblem,
    fit_sweep_model,
    sweep_parameter_table,
)
from monitor.discovery.timedomain import FittedBase, LawBase, TimeFit, TimeModel, fit_time_model, parameter_table
from monitor.errors import InputDataError
from monitor.physics.laws import CombinedLaw

__all__ = ["Discovery", "DiscoveryResult", "Step", "CandidateScore"]

#: Smallest noise level assumed, relative to the force's standard deviation in a run (about the
#: resolution of a 16-bit channel): noise-free data would make every improvement "significant".
NOISE_FLOOR = 1e-4
#: Evaluations allowed to re-fit the nonlinear parameters in a cross-validation fold: from the
#: fit to all data, about one Gauss-Newton step (the linear coefficients are refitted exactly).
_FOLD_BUDGET = 3
#: Signature score below which a candidate is not fitted: the score test's ``F`` (chi-square
#: over its ``p`` columns, divided by ``p``) has mean 1 when the residual carries none of the
#: effect; P(F > 3) is 0.083, 0.050, 0.029 and 0.002 for 1, 2, 3 and 8 columns.
SIGNATURE_SCREEN = 3.0
#: At most this many candidates (the strongest signatures) are fitted at each step.
MAX_FITTED = 5
#: Held-out z below which the best candidate does not beat a simpler one (parsimony).
Z_TIE = 2.0


@dataclass(frozen=True)
class CandidateScore:
    """How one candidate did at one step (on held-out data).

    ``gap`` and ``comparison`` are ``None`` for a candidate screened out by its signature.
    """

    name: str
    signature: float
    gap: float | None = None
    comparison: Comparison | None = None

    @property
    def significant(self) -> bool:
        return self.comparison is not None and self.comparison.significant

    def as_dict(self) -> dict:
        out = {"name": self.name, "signature_F": float(self.signature), "fitted": self.comparison is not None}
        if self.comparison is not None:
            out.update(gap=float(self.gap), **self.comparison.as_dict())
        return out


@dataclass(frozen=True)
class Step:
    """One effect added: the evidence and the refitted parameters.

    Attributes
    ----------
    effect : str
    gap_before, gap_after : float
        Held-out gap of the model without and with it.
    comparison : Comparison
        The significance test that admitted it.
    candidates : tuple of CandidateScore
        Every candidate tried at this step, best first.
    parameters : tuple of dict
        ``{"name", "value", "standard_error"}`` of the extended model, refitted on all data.
    """

    effect: str
    gap_before: float
    gap_after: float
    comparison: Comparison
    candidates: tuple[CandidateScore, ...]
    parameters: tuple[dict, ...]

    def as_dict(self) -> dict:
        return {
            "effect": self.effect,
            "gap_before": float(self.gap_before),
            "gap_after": float(self.gap_after),
            "evidence": {**self.comparison.as_dict(), "candidates": [c.as_dict() for c in self.candidates]},
            "parameters": [dict(p) for p in self.parameters],
        }


@dataclass(frozen=True)
class DiscoveryResult:
    """What the workflow found.

    Attributes
    ----------
    domain : str
        ``"time"`` (a recording) or ``"sweep"``.
    effects : tuple of str
        Effects added, in order; empty when the base model explains the data.
    gap_before, gap_after : float
        Held-out gap of the base and of the final model.
    mean_square_before, mean_square_after : float
        Their squares before clipping at zero (for a recording, slightly negative when a model
        explains everything but the noise).
    gap_metric : dict
        Name, unit and definition of the gap, with the groups held out.
    steps : tuple of Step
    rejected : tuple of CandidateScore
        Candidates of the last round, none significant.
    not_applicable : dict
        ``{effect: reason}`` for candidates the data cannot reveal.
    rejected_runs : dict
        ``{run id: reason}`` for runs left out (no load cycle to fit).
    base : str
    base_parameters : tuple of dict
    noise : dict
        Noise of the force channel by run id (N, one level for a recording), or the final
        model's relative residual on all data (sweeps).
    heldout_before, heldout_after : dict
        Held-out residuals per group (N for recordings, relative for sweeps) of the base and
        of the final model, for the report's plots.
    groups : dict
        ``{group index: label}`` (run id or temperature).
    group_times : dict
        ``{group index: sample times from the start of the run or block, s}`` (recordings;
        empty for sweeps), for the report's plots.
    diagnostics_before, diagnostics_after : dict
        Residual diagnostics (:mod:`monitor.discovery.diagnostics`).
    source : str
    """

    domain: str
    effects: tuple[str, ...]
    gap_before: float
    gap_after: float
    mean_square_before: float
    mean_square_after: float
    gap_metric: dict
    steps: tuple[Step, ...]
    rejected: tuple[CandidateScore, ...]
    not_applicable: dict
    rejected_runs: dict
    base: str
    base_parameters: tuple[dict, ...]
    noise: dict
    heldout_before: dict = field(repr=False)
    heldout_after: dict = field(repr=False)
    groups: dict = field(repr=False)
    group_times: dict = field(repr=False)
    diagnostics_before: dict = field(repr=False)
    diagnostics_after: dict = field(repr=False)
    source: str = ""

    @property
    def gap_shrink(self) -> float:
        """``1 - gap_after / gap_before`` (0 when nothing was found)."""
        return float(1.0 - self.gap_after / self.gap_before) if self.gap_before > 0 else 0.0

    def as_dict(self) -> dict:
        """The contract's ``discovery.json`` (plus context keys)."""
        return {
            "effects": list(self.effects),
            "gap_before": float(self.gap_before),
            "gap_after": float(self.gap_after),
            "gap_metric": dict(self.gap_metric),
            "steps": [s.as_dict() for s in self.steps],
            "domain": self.domain,
            "source": self.source,
            "base_model": self.base,
            "base_parameters": [dict(p) for p in self.base_parameters],
            "rejected_candidates": [c.as_dict() for c in self.rejected],
            "not_applicable": dict(self.not_applicable),
            "rejected_runs": dict(self.rejected_runs),
            "noise": {str(k): float(v) for k, v in self.noise.items()},
        }


@dataclass(frozen=True, eq=False)
class Trial:
    """One candidate tried at one step: the current model extended by it, fitted and held out.

    Attributes
    ----------
    effect : Effect
        The candidate.
    score : CandidateScore
        Its signature, held-out gap and significance test, as reported.
    model : TimeModel or SweepModel
        The current model extended by the candidate.
    fit : TimeFit or SweepFit
        That model fitted to all data.
    residuals : dict
        Its held-out residuals by group (cross-validation refits started from ``fit``).
    gap : GapEstimate
        Its held-out gap.
    """

    effect: Effect
    score: CandidateScore
    model: TimeModel | SweepModel
    fit: TimeFit | SweepFit
    residuals: dict
    gap: GapEstimate

    @property
    def mean_square(self) -> float:
        """The held-out gap's square before clipping at zero: what trials are ranked by."""
        return self.gap.mean_square

    @property
    def size(self) -> int:
        """Fitted parameters of the extended model (nonlinear ones and linear coefficients)."""
        return len(self.fit.theta) + len(self.fit.coefficients)


class _TimeDomain:
    """Recordings: whole runs held out, force residuals in N."""

    kind = "time"

    def __init__(self, record: TimeSeriesRecord, law: CombinedLaw | None):
        self.problem = TimeProblem(record)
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

    def fit(self, model, start=None) -> TimeFit:
        """Fit to all runs; the initial-state columns settled where the fit ends (:class:`TimeModel`)."""
        fit = fit_time_model(self.problem, model, self.all, start=start)
        if model.initial_states is None:
            fit = TimeFit(model.with_initial_states(self.problem, fit.theta), fit.theta, fit.coefficients, fit.runs)
        return fit

    def heldout(self, model, full: TimeFit) -> dict:
        out = {}
        for fold in self.problem.folds:
            train = [i for i in self.all if i not in fold]
            fit = fit_time_model(self.problem, model, train, start=full.theta, max_nfev=_FOLD_BUDGET)
            for i in fold:
                out[i] = fit.residual(self.problem, self.problem.runs[i])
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

    def parameters(self, fit: TimeFit) -> tuple[dict, ...]:
        return tuple(parameter_table(self.problem, fit, self.noise) + fit.model.base.describe(fit.theta, fit.coefficients))

    def diagnostics(self, residuals) -> dict:
        return time_diagnostics(self.problem, residuals, self.noise)

    def signature(self, fit: TimeFit, effect: Effect, residuals) -> float:
        return time_signature(self.problem, fit, effect, residuals, self.noise)


class _SweepDomain:
    """Sweeps: whole temperature levels held out, relative modulus residuals."""

    kind = "sweep"

    def __init__(self, record: SweepRecord, law: CombinedLaw | None):
        self.problem = SweepProblem(record)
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

    def parameters(self, fit: SweepFit) -> tuple[dict, ...]:
        return tuple(sweep_parameter_table(self.problem, fit))

    def diagnostics(self, residuals) -> dict:
        return sweep_diagnostics(self.problem, residuals)

    def signature(self, fit: SweepFit, effect: Effect, residuals) -> float:
        return sweep_signature(self.problem, fit, effect, residuals)


class Discovery:
    """Find the effects a model lacks, on held-out data.

    Parameters
    ----------
    library : sequence of Effect
        Candidates (default: every effect of the contract).
    law : CombinedLaw, optional
        Start from the rubber this law predicts instead of a fitted standard linear solid.
    max_effects : int, optional
        Stop after this many effects (default: as many as are significant).
    """

    def __init__(self, library: Sequence[Effect] = LIBRARY, law: CombinedLaw | None = None, max_effects: int | None = None):
        self.library = tuple(library)
        self.law = law
        self.max_effects = max_effects

    @staticmethod
    def _choose(domain, significant: list[Trial]) -> Trial | None:
        """The best significant trial, or a simpler one it does not beat (parsimony)."""
        if not significant:
            return None
        best = significant[0]
        simpler = sorted((t for t in significant[1:] if t.size < best.size), key=lambda t: (t.size, t.mean_square))
        for other in simpler:
            z = domain.compare(other.residuals, best.residuals, other.gap, best.gap, best.fit).statistic
            if z < Z_TIE:
                return other
        return best

    def fit(self, data: TimeSeriesRecord | SweepRecord) -> DiscoveryResult:
        """Run the workflow on a recording or a sweep.

        Linear algebra runs on one BLAS thread: the workflow solves thousands of small least
        squares problems, which threads only slow down (30 times on a busy two-core machine).
        """
        with threadpool_limits(limits=1):
            return self._fit(data)

    def _fit(self, data: TimeSeriesRecord | SweepRecord) -> DiscoveryResult:
        if isinstance(data, TimeSeriesRecord):
            domain = _TimeDomain(data, self.law)
        elif isinstance(data, SweepRecord):
            domain = _SweepDomain(data, self.law)
        else:
            raise TypeError(f"cannot discover effects in a {type(data).__name__}")
        full = domain.fit(domain.base_model())
        model = full.model
        domain.set_noise(full)
        residuals = domain.heldout(model, full)
        gap = domain.gap(residuals)
        base_residuals, base_gap, base_fit = residuals, gap, full
        not_applicable, candidates = {}, []
        for effect in self.library:
            reason = domain.applicable(effect)
            if reason is None:
                candidates.append(effect)
            else:
                not_applicable[effect.name] = reason
        steps: list[Step] = []
        rejected: tuple[CandidateScore, ...] = ()
        limit = len(candidates) if self.max_effects is None else min(self.max_effects, len(candidates))
        while candidates and len(steps) < limit:
            trials: list[Trial] = []
            screened: list[CandidateScore] = []
            signatures = sorted(((domain.signature(full, e, residuals), k, e) for k, e in enumerate(candidates)),
                                key=lambda item: (-item[0], item[1]))
            for rank, (signature, _, effect) in enumerate(signatures):
                if signature < SIGNATURE_SCREEN or rank >= MAX_FITTED:
                    screened.append(CandidateScore(effect.name, signature))
                    continue
                extended = model.with_effect(effect)
                ext_full = domain.fit(extended, start=full.theta)
                ext_res = domain.heldout(extended, ext_full)
                ext_gap = domain.gap(ext_res)
                score = CandidateScore(effect.name, signature, ext_gap.gap, domain.compare(residuals, ext_res, gap, ext_gap, ext_full))
                trials.append(Trial(effect=effect, score=score, model=extended, fit=ext_full, residuals=ext_res, gap=ext_gap))
            trials.sort(key=lambda t: t.mean_square)
            scores = tuple(t.score for t in trials) + tuple(screened)
            best = self._choose(domain, [t for t in trials if t.score.significant])
            if best is None:
                rejected = scores
                break
            steps.append(Step(best.effect.name, gap.gap, best.gap.gap, best.score.comparison, scores,
                              domain.parameters(best.fit)))
            model, full, residuals, gap = best.model, best.fit, best.residuals, best.gap
            candidates = [c for c in candidates if c is not best.effect]
        return DiscoveryResult(
            domain=domain.kind,
            effects=tuple(s.effect for s in steps),
            gap_before=base_gap.gap,
            gap_after=gap.gap,
            mean_square_before=base_gap.mean_square,
            mean_square_after=gap.mean_square,
            gap_metric=dict(domain.metric),
            steps=tuple(steps),
            rejected=rejected,
            not_applicable=not_applicable,
            rejected_runs=domain.rejected(),
            base=domain.base.name,
            base_parameters=domain.parameters(base_fit),
            noise=domain.noise_summary(full),
            heldout_before=base_residuals,
            heldout_after=residuals,
            groups=domain.groups(),
            group_times=domain.group_times(),
            diagnostics_before=domain.diagnostics(base_residuals),
            diagnostics_after=domain.diagnostics(residuals),
            source=getattr(data, "source", ""),
        )
