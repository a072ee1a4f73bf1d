"""Forward selection of missing effects, judged on held-out data.

``Discovery(...).fit(data)`` starts from the base model (cords and one standard linear solid
with constant parameters, fitted; or a baseline's law), measures its disagreement with the
data on held-out runs or temperatures, and then repeatedly

1. scores the signature of every applicable candidate in the held-out residual (a score
   test, :mod:`monitor.discovery.diagnostics`); candidates whose signature is absent
   (``F <`` :data:`SIGNATURE_SCREEN`) are not fitted, nor any beyond the :data:`MAX_FITTED`
   strongest, nor any when the current gap leaves nothing an extension could significantly
   remove (:mod:`monitor.discovery.pruning`);
2. fits the current model extended by each remaining candidate to all data, then, in order of
   their gap on that fit (a lower bound of the held-out gap), in every cross-validation fold,
   and scores its held-out gap and test statistic; a candidate whose lower bound shows it
   cannot win is set aside unrefitted (:mod:`monitor.discovery.pruning`); a candidate whose
   library form is not significant is also tried in its alternative forms
   (:meth:`Effect.time_alternatives <monitor.discovery.effects.Effect.time_alternatives>`), and
   scored in the best of them;
3. ranks the candidates by held-out gap; adds the best one only when its improvement is
   significant (:mod:`monitor.discovery.evidence`: a test against chance **and** a material
   reduction). Parsimony breaks near ties: a significant candidate with fewer parameters is
   preferred when the best one does not beat it on held-out data (``z <`` :data:`Z_TIE`, the
   same z test with the simpler candidate as the reference);
4. tells the effect added from its nearest rival (:attr:`Effect.rival <monitor.discovery.effects.Effect.rival>`,
   else the best other candidate held out, else the first other one), fitted in its place:
   both held-out gaps and the difference of their squares with its standard error
   (:func:`monitor.discovery.evidence.gap_difference`); the rival already in the model is the
   model before the step. A significant rival that does better than the effect
   chosen (``z <`` ``-Z_TIE``) is added instead, told from the first choice. A significant
   named rival is also compared in the richest forms each keeps (step 5), and added instead
   when it does better there. For a channel skew, also the
   residual's phase against frequency before it is added, against the phase the fitted skew
   gives (``2 pi f tau``, linear in ``f``) and the one the rival leaves;
5. tries the effect's richer forms within its family
   (:meth:`Effect.time_refinements <monitor.discovery.effects.Effect.time_refinements>`: more
   knots, a higher degree, another relaxation time), each against the form kept so far by the
   test of step 3, keeps the best significant one and goes on from it: a form is kept only when
   held-out data show it, so the number of terms is chosen by held-out error. Each form kept is
   a step ``refined`` of the path. Not tried when the gap left is under a tenth of the noise
   (:func:`monitor.discovery.pruning.nothing_to_explain`);
6. re-tests the effects added before: one whose removal, given the others, no longer increases
   the held-out gap significantly (adding it back would not pass the test of step 3) is
   removed (the least significant first, one at a time) and not offered again; the path of
   additions and removals is the result's ``steps``;
7. refits and repeats, until no candidate is significant or the library is exhausted.

The result is a small immutable :class:`DiscoveryResult`; :mod:`monitor.reports.discovery`
formats it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from threadpoolctl import threadpool_limits

from monitor.discovery.data import SweepRecord, TimeSeriesRecord
from monitor.discovery.domains import SweepDomain, TimeDomain
from monitor.discovery.effects import LIBRARY, Effect
from monitor.discovery.evidence import GapEstimate, skew_phase_evidence
from monitor.discovery.fitting import ParameterEstimates
from monitor.discovery.model import DiscoveredModel
from monitor.discovery.outcome import CandidateScore, DiscoveryResult, Step
from monitor.discovery.pruning import cannot_win, nothing_to_explain
from monitor.discovery.sweep import SweepFit, SweepModel
from monitor.discovery.timedomain import TimeFit, TimeModel
from monitor.errors import InputDataError
from monitor.physics.laws import CombinedLaw

__all__ = ["Discovery", "DiscoveryResult", "Step", "CandidateScore"]

#: Signature score below which a candidate is not fitted: the score test's ``F`` (chi-square
#: over its ``p`` columns, divided by ``p``) has mean 1 when the residual carries none of the
#: effect; P(F > 3) is 0.083, 0.050, 0.029 and 0.002 for 1, 2, 3 and 8 columns.
SIGNATURE_SCREEN = 3.0
#: At most this many candidates (the strongest signatures) are fitted at each step.
MAX_FITTED = 5
#: Held-out z below which the best candidate does not beat a simpler one (parsimony).
Z_TIE = 2.0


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


class Discovery:
    """Find the effects a model lacks, on held-out data.

    Parameters
    ----------
    library : sequence of Effect
        Candidates (default: every effect of the contract).
    law : CombinedLaw, optional
        Start from the rubber this law predicts instead of a fitted standard linear solid.
    max_effects : int, optional
        Stop after this many effects added (default: as many as are significant).
    start : DiscoveredModel, optional
        Start from this model (a previous discovery's, :mod:`monitor.discovery.model`): its base,
        its effects with their structure and its reference values, refitted to the data from its
        parameters; its effects are not offered again. Not together with ``law`` (a model whose
        base is a law holds it).
    """

    def __init__(self, library: Sequence[Effect] = LIBRARY, law: CombinedLaw | None = None, max_effects: int | None = None,
                 start: DiscoveredModel | None = None):
        if start is not None and law is not None:
            raise ValueError("give a law or a model to start from, not both")
        self.library = tuple(library)
        self.law = law
        self.max_effects = max_effects
        self.start = start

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

    @staticmethod
    def _try(domain, model, full, residuals, gap, candidates):
        """One round: every candidate's signature; the strongest fitted to all data, then held out
        in order of their in-sample gap unless they cannot win (:mod:`monitor.discovery.pruning`).

        Returns the trials, the candidates screened out and those set aside, and the fits of the
        latter (``{name: (squared in-sample gap, extended model, its fit)}``) for the rival's evidence.
        """
        screened: list[CandidateScore] = []
        signatures = sorted(((domain.signature(full, e, residuals), k, e) for k, e in enumerate(candidates)),
                            key=lambda item: (-item[0], item[1]))
        noise_rms = domain.noise_rms()
        hopeless = nothing_to_explain(gap, noise_rms)
        fitted = []
        for rank, (signature, _, effect) in enumerate(signatures):
            if signature < SIGNATURE_SCREEN or rank >= MAX_FITTED or hopeless:
                screened.append(CandidateScore(effect.name, signature, note=hopeless or ""))
                continue
            extended = model.with_effect(effect)
            ext_full = domain.fit(extended, start=full.theta)
            fitted.append((domain.in_sample(ext_full), rank, signature, effect, extended, ext_full))
        if noise_rms is not None:
            fitted.sort(key=lambda item: (item[0].mean_square, item[1]))
        trials: list[Trial] = []
        set_aside: list[CandidateScore] = []
        aside_fits: dict[str, tuple] = {}
        for in_sample, _, signature, effect, extended, ext_full in fitted:
            reason = _cannot_win(domain, in_sample, ext_full, gap, trials) if in_sample is not None else None
            if reason:
                set_aside.append(CandidateScore(effect.name, signature, note=f"not held out: {reason}"))
                aside_fits[effect.name] = (in_sample.mean_square, extended, ext_full)
                continue
            trial = library = _held_out(domain, effect, extended, ext_full, residuals, gap, effect.name, signature)
            for other in (() if library.score.significant else domain.alternatives(effect)):
                alt_model = model.with_effect(other)
                alt = _held_out(domain, other, alt_model, domain.fit(alt_model, start=full.theta), residuals, gap,
                                effect.name, signature, note=f"in its form {other.form}, in place of the library's "
                                                             f"(held-out gap {library.gap.gap:.3g}, not significant)")
                if alt.score.significant or alt.mean_square < trial.mean_square:
                    trial = alt
            trials.append(trial)
        return trials, screened, set_aside, aside_fits

    @staticmethod
    def _rival(domain, model, full, residuals, gap, best: Trial, trials: list[Trial], candidates,
               scores, aside_fits: dict) -> tuple[dict, dict, Trial | None]:
        """The evidence that tells ``best`` from its nearest rival fitted in its place, the
        rival's held-out residuals, and the rival as a trial when it is a candidate (module
        notes, step 4). Without a named rival: the best other candidate held out, else the first
        other candidate; a fit of the round (a candidate set aside) is held out, not made again."""
        in_model = {e.name for e in model.effects}
        others = [t for t in trials if t is not best]
        name = best.effect.rival
        trial = None
        if name in in_model:
            how, rival_residuals, rival_gap = "already in the model: the model before this step", residuals, gap
        else:
            trial = next((t for t in others if t.effect.name == name), None)
            effect = next((c for c in candidates if c.name == name and c.name != best.effect.name), None)
            if trial is None and effect is None and others:
                trial = others[0]
            if trial is None and effect is None:
                effect = next((c for c in candidates if c.name != best.effect.name), None)
            if trial is None and effect is None:
                return {"effect": None, "why": "no other candidate applies to this data"}, residuals, None
            if trial is None:
                if effect.name in aside_fits:
                    _, extended, ext_full = aside_fits[effect.name]
                else:
                    extended = model.with_effect(effect)
                    ext_full = domain.fit(extended, start=full.theta)
                signature = next((c.signature for c in scores if c.name == effect.name), float("nan"))
                trial = _held_out(domain, effect, extended, ext_full, residuals, gap, effect.name, signature)
            rival_residuals, rival_gap, name = trial.residuals, trial.gap, trial.effect.name
            how = f"in place of {best.effect.name}, from the model before this step"
        evidence = domain.difference(rival_residuals, best.residuals, rival_gap, best.gap, best.fit)
        return {"effect": name, "fitted": how, **evidence}, rival_residuals, trial

    @staticmethod
    def _refine(domain, model, trial: Trial, beat: Trial | None = None) -> list[tuple[Trial, tuple[CandidateScore, ...]]]:
        """The richer forms of ``trial``'s effect kept (module notes, step 5), each with the forms
        tried since the one before it (the one kept first): ``model`` is the model before the
        effect was added. The forms are held out in the order of their gap on all data, and one
        that cannot be significant, or cannot beat a form already held out (or ``beat``, a
        rival's), is set aside unrefitted (:func:`monitor.discovery.pruning.cannot_win`)."""
        kept = []
        noise_rms = domain.noise_rms()
        while not nothing_to_explain(trial.gap, noise_rms):
            fitted = []
            for richer in domain.refinements(trial.effect):
                extended = model.with_effect(richer)
                ext_full = domain.fit(extended, start=trial.fit.theta)
                fitted.append((domain.in_sample(ext_full), richer, extended, ext_full))
            fitted.sort(key=lambda item: item[0].mean_square)
            tried, set_aside = [], []
            for in_sample, richer, extended, ext_full in fitted:
                reason = _cannot_win(domain, in_sample, ext_full, trial.gap, tried + [beat] * (beat is not None))
                if reason:
                    set_aside.append(CandidateScore(richer.form, float("nan"), note=f"not held out: {reason}"))
                    continue
                tried.append(_held_out(domain, richer, extended, ext_full, trial.residuals, trial.gap, richer.form,
                                       float("nan")))
            significant = sorted((t for t in tried if t.score.significant), key=lambda t: t.mean_square)
            if not significant:
                break
            trial = significant[0]
            kept.append((trial, (trial.score, *(t.score for t in tried if t is not trial), *set_aside)))
        return kept

    @classmethod
    def _decide(cls, domain, model, best: Trial, rival: dict, rival_residuals: dict, rival_trial: Trial | None,
                scores: tuple):
        """The effect added, between the round's best and its rival (module notes, steps 4 and 5):
        ``(trial added, its refined forms kept, the rival's evidence, the rival's held-out
        residuals, the round's scores)``."""
        other = rival_trial
        if rival_trial is not None and rival_trial.score.significant and rival["z"] is not None and rival["z"] < -Z_TIE:
            # fitted in its place, the rival does better: it is added instead, told from the first choice
            other, best = best, rival_trial
            rival = {"effect": other.effect.name, "fitted": f"first chosen; {best.effect.name} in its place does "
                     "better", **domain.difference(other.residuals, best.residuals, other.gap, best.gap, best.fit)}
            rival_residuals = other.residuals
            scores = (best.score,) + tuple(c for c in scores if c.name != best.effect.name)
        path = cls._refine(domain, model, best)
        mine = path[-1][0] if path else best
        # the named rival (the nearest signature, Effect.rival) in its richer forms too, while the
        # effect leaves something to explain: a rival in any form can remove no more than that
        named = other is not None and best.effect.name != other.effect.name and (
            other.effect.name == best.effect.rival or best.effect.name == other.effect.rival)
        if not (named and other.score.significant and not nothing_to_explain(mine.gap, domain.noise_rms())):
            return best, path, rival, rival_residuals, scores
        other_path = cls._refine(domain, model, other, beat=mine)
        if not other_path:
            return best, path, rival, rival_residuals, scores
        theirs = other_path[-1][0]
        rival["richest_forms"] = _richest(domain, mine, theirs)
        if rival["richest_forms"]["z"] is None or rival["richest_forms"]["z"] >= -Z_TIE:
            return best, path, rival, rival_residuals, scores
        # in the richest forms held-out data keep, the rival does better: it is added instead
        rival = {"effect": best.effect.name, "fitted": f"first chosen; {other.effect.name} in its place does better "
                 "in the richest forms held-out data keep of each",
                 **domain.difference(best.residuals, other.residuals, best.gap, other.gap, other.fit),
                 "richest_forms": _richest(domain, theirs, mine)}
        scores = (other.score,) + tuple(c for c in scores if c.name != other.effect.name)
        return other, other_path, rival, best.residuals, scores

    @staticmethod
    def _weakest(domain, model, full, residuals, gap, earlier: list[Effect]):
        """The earlier effect whose removal, given the others, costs least and not significantly:
        ``(effect, reduced model, its fit, held-out residuals, gap, comparison of adding it back)``,
        or ``None`` when every one still earns its place."""
        weakest = None
        for effect in earlier:
            reduced = model.without(effect)
            reduced_fit = domain.fit(reduced, start=full.theta)
            reduced_residuals = domain.heldout(reduced_fit.model, reduced_fit)
            reduced_gap = domain.gap(reduced_residuals)
            comparison = domain.compare(reduced_residuals, residuals, reduced_gap, gap, full)
            if not comparison.significant and (weakest is None or comparison.statistic < weakest[-1].statistic):
                weakest = (effect, reduced_fit.model, reduced_fit, reduced_residuals, reduced_gap, comparison)
        return weakest

    def fit(self, data: TimeSeriesRecord | SweepRecord) -> DiscoveryResult:
        """Run the workflow on a recording or a sweep.

        Linear algebra runs on one BLAS thread: the workflow solves thousands of small least
        squares problems, which threads only slow down (30 times on a busy two-core machine).
        """
        with threadpool_limits(limits=1):
            return self._fit(data)

    def _fit(self, data: TimeSeriesRecord | SweepRecord) -> DiscoveryResult:
        start = self.start
        if isinstance(data, TimeSeriesRecord):
            kind, make = "time", TimeDomain
        elif isinstance(data, SweepRecord):
            kind, make = "sweep", SweepDomain
        else:
            raise TypeError(f"cannot discover effects in a {type(data).__name__}")
        if start is not None:
            start.require(kind, "the data")
            domain = make(data, start.law if start.base == "law" else None, start.references)
            try:
                full = domain.fit(start.working_model(), start=start.theta)
            except KeyError as exc:
                raise InputDataError(f"the model lacks the parameter {exc.args[0]!r} its effects need") from None
        else:
            domain = make(data, self.law)
            full = domain.fit(domain.base_model())
        model = full.model
        domain.set_noise(full)
        residuals = domain.heldout(model, full)
        gap = domain.gap(residuals)
        base_residuals, base_gap, base_fit = residuals, gap, full
        estimates: dict[int, ParameterEstimates] = {}

        def estimated(fit) -> ParameterEstimates:
            if id(fit) not in estimates:
                estimates[id(fit)] = domain.estimates(fit)
            return estimates[id(fit)]

        not_applicable, candidates = {}, []
        started = {e.name for e in model.effects}
        for effect in self.library:
            if effect.name in started:
                continue
            reason = domain.applicable(effect)
            if reason is None:
                candidates.append(effect)
            else:
                not_applicable[effect.name] = reason
        steps: list[Step] = []
        rejected: tuple[CandidateScore, ...] = ()
        added: list[Effect] = []
        limit = len(candidates) if self.max_effects is None else min(self.max_effects, len(candidates))
        while candidates and sum(s.action == "added" for s in steps) < limit:
            trials, screened, set_aside, aside_fits = self._try(domain, model, full, residuals, gap, candidates)
            trials.sort(key=lambda t: t.mean_square)
            scores = tuple(t.score for t in trials) + tuple(set_aside) + tuple(screened)
            best = self._choose(domain, [t for t in trials if t.score.significant])
            if best is None:
                rejected = scores
                break
            rival, rival_residuals, rival_trial = self._rival(domain, model, full, residuals, gap, best, trials,
                                                              candidates, scores, aside_fits)
            best, path, rival, rival_residuals, scores = self._decide(domain, model, best, rival, rival_residuals,
                                                                      rival_trial, scores)
            phase = None
            if best.effect.name == "channel_time_skew":
                phase = skew_phase_evidence(domain, residuals, best.residuals, rival_residuals, best.fit.theta["skew_s"])
            steps.append(Step(best.effect.name, gap.gap, best.gap.gap, best.score.comparison, scores,
                              estimated(best.fit).rows, rival=rival, phase=phase, form=best.effect.form))
            candidates = [c for c in candidates if c.name != best.effect.name]
            for richer, tried in path:
                steps.append(Step(richer.effect.name, best.gap.gap, richer.gap.gap, richer.score.comparison, tried,
                                  estimated(richer.fit).rows, action="refined", form=richer.effect.form))
                best = richer
            model, full, residuals, gap = best.model, best.fit, best.residuals, best.gap
            added.append(best.effect)
            while (weakest := self._weakest(domain, model, full, residuals, gap, added[:-1])) is not None:
                effect, reduced, reduced_fit, reduced_residuals, reduced_gap, comparison = weakest
                steps.append(Step(effect.name, gap.gap, reduced_gap.gap, comparison, (), estimated(reduced_fit).rows,
                                  action="removed", form=effect.form))
                model, full, residuals, gap = reduced, reduced_fit, reduced_residuals, reduced_gap
                added.remove(effect)
        return DiscoveryResult(
            domain=domain.kind,
            effects=tuple(e.name for e in added),
            gap_before=base_gap.gap,
            gap_after=gap.gap,
            mean_square_before=base_gap.mean_square,
            mean_square_after=gap.mean_square,
            gap_metric=dict(domain.metric),
            steps=tuple(steps),
            rejected=rejected,
            not_applicable=not_applicable,
            rejected_runs=domain.rejected(),
            base=domain.base.name if start is None else f"discovered model: {start.describe()}",
            base_parameters=estimated(base_fit).rows,
            noise=domain.noise_summary(full),
            heldout_before=base_residuals,
            heldout_after=residuals,
            groups=domain.groups(),
            group_times=domain.group_times(),
            diagnostics_before=domain.diagnostics(base_residuals),
            diagnostics_after=domain.diagnostics(residuals),
            source=getattr(data, "source", ""),
            model=domain.discovered(full, estimated(full), gap, getattr(data, "source", "")),
            started_from=start,
        )


def _richest(domain, effect: Trial, rival: Trial) -> dict:
    """An effect told from its rival, each in the richest form held-out data keep: the forms and
    the difference of their held-out gaps' squares (:func:`monitor.discovery.evidence.gap_difference`)."""
    return {"effect_form": effect.effect.form, "rival_form": rival.effect.form,
            **domain.difference(rival.residuals, effect.residuals, rival.gap, effect.gap, effect.fit)}


def _held_out(domain, effect: Effect, extended, ext_full, residuals: dict, gap: GapEstimate, name: str,
              signature: float, note: str = "") -> Trial:
    """``extended`` (a model with ``effect``), fitted to all data as ``ext_full``, held out and
    judged against a model whose held-out ``residuals`` and ``gap`` are given; scored as ``name``."""
    ext_res = domain.heldout(extended, ext_full)
    ext_gap = domain.gap(ext_res)
    score = CandidateScore(name, signature, ext_gap.gap, domain.compare(residuals, ext_res, gap, ext_gap, ext_full), note)
    return Trial(effect=effect, score=score, model=extended, fit=ext_full, residuals=ext_res, gap=ext_gap)


def _cannot_win(domain, in_sample: GapEstimate, ext_full, gap: GapEstimate, held: list[Trial]) -> str | None:
    """Why a fit leaving ``in_sample`` cannot be significant against ``gap`` nor beat the
    significant ``held`` (:func:`monitor.discovery.pruning.cannot_win`), or ``None``."""
    size = len(ext_full.theta) + len(ext_full.coefficients)
    others = [(t.mean_square, t.size, domain.power(t.residuals)) for t in held if t.score.significant]
    return cannot_win(in_sample, gap, domain.noise_rms(), size, others, domain.power(in_sample.residuals), Z_TIE)
