"""What a discovery found, as small immutable values: each candidate's score, the steps of the
path (added, refined, removed) and the result (:class:`DiscoveryResult`, the contract's
``discovery.json``). :mod:`monitor.discovery.workflow` makes them; :mod:`monitor.reports.discovery`
formats them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from monitor.discovery.evidence import Comparison
from monitor.discovery.model import DiscoveredModel

__all__ = ["CandidateScore", "Step", "DiscoveryResult"]


@dataclass(frozen=True)
class CandidateScore:
    """How one candidate did at one step (on held-out data).

    ``gap`` and ``comparison`` are ``None`` for a candidate screened out by its signature, or
    set aside because it cannot win (:mod:`monitor.discovery.pruning`; ``note`` says why).
    """

    name: str
    signature: float
    gap: float | None = None
    comparison: Comparison | None = None
    note: str = ""

    @property
    def significant(self) -> bool:
        return self.comparison is not None and self.comparison.significant

    def as_dict(self) -> dict:
        # a richer form of an effect already in the model has no signature score of its own
        signature = float(self.signature) if np.isfinite(self.signature) else None
        out = {"name": self.name, "signature_F": signature, "fitted": self.comparison is not None}
        if self.comparison is not None:
            out.update(gap=float(self.gap), **self.comparison.as_dict())
        if self.note:
            out["note"] = self.note
        return out


@dataclass(frozen=True)
class Step:
    """One effect added, refined or removed: the evidence and the refitted parameters.

    Attributes
    ----------
    effect : str
    gap_before, gap_after : float
        Held-out gap of the model before and after the step.
    comparison : Comparison
        Added: the significance test that admitted it. Refined: the same test of the richer
        form against the form before. Removed: the test of adding it back to the model without
        it, which it no longer passes.
    candidates : tuple of CandidateScore
        Every candidate tried at this step, best first (added); the richer forms tried, the
        one kept first (refined); none for a removal.
    parameters : tuple of dict
        ``{"name", "value", "standard_error"}`` of the model after the step, refitted on all data.
    action : str
        ``"added"``, ``"refined"`` or ``"removed"``.
    rival : dict, optional
        Added: the nearest rival fitted in its place (module notes): ``effect``, ``fitted`` (how),
        ``gap_effect``, ``gap_rival``, ``difference`` (of their squares), ``standard_error``,
        ``z``; ``effect`` ``None`` with ``why`` when no rival applies.
    phase : dict, optional
        A channel skew's phase evidence: ``frequency_Hz``, ``before_rad`` (the residual's phase
        error before it is added), ``skew_rad`` (what the fitted skew gives), ``after_rad`` and
        ``rival_rad`` (what the model with it, and with its rival in its place, leave),
        ``skew_s``, ``skew_from_phase_s`` (the delay of the line through ``before_rad``) and
        RMS values (``rms_before_about_line_rad``: about that line).
    form : str
        The effect's form after the step (:attr:`Effect.form <monitor.discovery.effects.Effect.form>`).
    """

    effect: str
    gap_before: float
    gap_after: float
    comparison: Comparison
    candidates: tuple[CandidateScore, ...]
    parameters: tuple[dict, ...]
    action: str = "added"
    rival: dict | None = None
    phase: dict | None = None
    form: str = ""

    def as_dict(self) -> dict:
        out = {
            "effect": self.effect,
            "action": self.action,
            "form": self.form,
            "gap_before": float(self.gap_before),
            "gap_after": float(self.gap_after),
            "evidence": {**self.comparison.as_dict(), "candidates": [c.as_dict() for c in self.candidates]},
            "parameters": [dict(p) for p in self.parameters],
        }
        if self.rival is not None:
            out["evidence"]["rival"] = dict(self.rival)
        if self.phase is not None:
            out["evidence"]["phase_against_frequency"] = dict(self.phase)
        return out


@dataclass(frozen=True)
class DiscoveryResult:
    """What the workflow found.

    Attributes
    ----------
    domain : str
        ``"time"`` (a recording) or ``"sweep"``.
    effects : tuple of str
        Effects added and kept, in the order added; empty when the base model explains the data.
    gap_before, gap_after : float
        Held-out gap of the base and of the final model.
    mean_square_before, mean_square_after : float
        Their squares before clipping at zero (for a recording, slightly negative when a model
        explains everything but the noise).
    gap_metric : dict
        Name, unit and definition of the gap, with the groups held out.
    steps : tuple of Step
        The path: every effect added, refined and removed, in order.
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
    model : DiscoveredModel
        The final model: the base, the effects it started with and those added, fitted to all
        the data (``model.json``, :mod:`monitor.discovery.model`).
    started_from : DiscoveredModel, optional
        The model the search started from (``Discovery(start=...)``): its effects were not
        offered again, and ``gap_before`` is its held-out gap on this data.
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
    model: DiscoveredModel | None = field(default=None, repr=False)
    started_from: DiscoveredModel | None = field(default=None, repr=False)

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
            "removed": [s.effect for s in self.steps if s.action == "removed"],
            "domain": self.domain,
            "source": self.source,
            "base_model": self.base,
            "base_parameters": [dict(p) for p in self.base_parameters],
            "rejected_candidates": [c.as_dict() for c in self.rejected],
            "not_applicable": dict(self.not_applicable),
            "rejected_runs": dict(self.rejected_runs),
            "noise": {str(k): float(v) for k, v in self.noise.items()},
            "model_effects": list(self.model.effects) if self.model is not None else list(self.effects),
            "started_from": None if self.started_from is None else {
                "effects": list(self.started_from.effects), "source": self.started_from.source,
                "base": self.started_from.base_name},
        }
