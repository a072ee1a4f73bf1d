"""The discovered model of a fit: what the workflow hands out at its end.

:func:`time_model_of` and :func:`sweep_model_of` turn the final fit of the workflow
(:mod:`monitor.discovery.workflow`) into a :class:`~monitor.discovery.model.DiscoveredModel`:
every fitted parameter with its standard error, bounds and owner (the base or the effect whose
columns or parameters it is), the covariance of the fit (:class:`~monitor.discovery.fitting.ParameterEstimates`),
the problem's reference values, the ranges of the data it was fitted on, and each effect's
structure (:meth:`~monitor.discovery.effects.Effect.time_settings`). docs/contract.md, "Output
of discover", describes the file it is written to.
"""
from __future__ import annotations

import numpy as np

from monitor.discovery.evidence import GapEstimate
from monitor.discovery.fitting import ParameterEstimates
from monitor.discovery.model import DiscoveredModel, ModelParameter
from monitor.discovery.sweep import SweepFit, SweepModel, SweepProblem
from monitor.discovery.timedomain import TimeFit, TimeModel, TimeProblem

__all__ = ["time_model_of", "sweep_model_of"]


def _span(values) -> list[float] | None:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return [float(values.min()), float(values.max())] if values.size else None


def _first_owner(label_sets: list[tuple[str, ...]], owners: list[str]) -> dict[str, str]:
    """Owner of each label: the first model of the chain (base, base + effect 1, ...) that has it."""
    out: dict[str, str] = {}
    for labels, owner in zip(label_sets, owners):
        for label in labels:
            out.setdefault(label, owner)
    return out


def _nonlinear(groups, theta: dict, estimates: ParameterEstimates) -> list[ModelParameter]:
    """The nonlinear parameters of ``groups`` (``(owner, parameters)`` pairs) at the fit ``theta``."""
    return [ModelParameter(p.name, float(theta[p.name]), _standard_error(estimates, p.name), name, "nonlinear",
                           float(p.lower), float(p.upper), bool(p.log))
            for name, nonlinear in groups for p in nonlinear]


def _linear(name, value, se, owner, lower) -> ModelParameter:
    lower = None if lower is None or not np.isfinite(lower) else float(lower)
    return ModelParameter(name, float(value), se, owner, "linear", lower, None)


def _standard_error(estimates: ParameterEstimates, name: str) -> float | None:
    if name not in estimates.names:
        return None
    k = estimates.names.index(name)
    se = float(np.sqrt(max(estimates.covariance[k, k], 0.0))) if np.isfinite(estimates.covariance[k, k]) else None
    return se


def _covariance(names: list[str], estimates: ParameterEstimates) -> np.ndarray:
    """The estimates' covariance over ``names`` (NaN for parameters it does not hold)."""
    cov = np.full((len(names), len(names)), np.nan)
    where = [estimates.names.index(n) if n in estimates.names else -1 for n in names]
    for i, a in enumerate(where):
        for j, b in enumerate(where):
            if a >= 0 and b >= 0:
                cov[i, j] = estimates.covariance[a, b]
    return cov


def _base_kind(base) -> tuple[str, object]:
    law = getattr(base, "law", None)
    return ("law", law) if law is not None else ("fitted", None)


def time_model_of(problem: TimeProblem, fit: TimeFit, estimates: ParameterEstimates, noise_N: float,
                  gap: GapEstimate, metric: dict, source: str) -> DiscoveredModel:
    """The discovered model of a recording's final fit (module notes).

    Parameters
    ----------
    problem : TimeProblem
    fit : TimeFit
        Fitted to every run.
    estimates : ParameterEstimates
        Of ``fit`` (:func:`monitor.discovery.timedomain.parameter_estimates`).
    noise_N : float
        The force channel's noise level.
    gap : GapEstimate
        The model's held-out gap.
    metric : dict
        The gap's name, unit and definition.
    source : str
    """
    model = fit.model
    effects = model.effects
    chain = [TimeModel(model.base, effects[:k], model.initial_states) for k in range(len(effects) + 1)]
    run = problem.runs[0]
    designs = [m.design(problem, run, fit.theta) for m in chain]
    owners = ["base"] + [e.name for e in effects]
    owner = _first_owner([d.labels for d in designs], owners)
    final = designs[-1]
    params = [_linear(label, fit.coefficients[label], _standard_error(estimates, label), owner[label], lower)
              for label, lower in zip(final.labels, final.lower)]
    groups = [("base", model.base.parameters(problem, model.initial_states))]
    groups += [(e.name, e.time_parameters(problem)) for e in effects]
    params += _nonlinear(groups, fit.theta, estimates)
    names = [p.name for p in params]
    kind, law = _base_kind(model.base)
    runs = problem.runs
    temps = np.concatenate([r.temperature_C for r in runs]) if all(r.temperature_C is not None for r in runs) else []
    domain = {
        "frequency_Hz": _span([r.frequency_Hz for r in runs]),
        "amplitude_mm": _span([r.amplitude_mm for r in runs]),
        "temperature_C": _span(temps),
        "time_s": [float(runs[0].t_s[0]), float(max(r.t_s[-1] for r in runs))],
        "sample_rate_Hz": _span([r.sample_rate_Hz for r in runs]),
        "runs": len(runs),
    }
    settings = {e.name: e.time_settings(problem) for e in effects if e.time_settings(problem)}
    return DiscoveredModel(
        data="time", base=kind, effects=tuple(e.name for e in effects), parameters=tuple(params),
        covariance=_covariance(names, estimates), references=problem.references, domain=domain, settings=settings,
        law=law, belt=problem.record.belt,
        fit={"gap": gap.gap, "mean_square": gap.mean_square, "gap_metric": dict(metric), "noise_N": float(noise_N)},
        source=source, base_name=model.base.name, derived=tuple(estimates.rows[len(estimates.names):]),
    )


def sweep_model_of(problem: SweepProblem, fit: SweepFit, estimates: ParameterEstimates, residual_level: float,
                   gap: GapEstimate, metric: dict, source: str) -> DiscoveredModel:
    """The discovered model of a sweep's final fit (module notes; ``residual_level``: the final
    model's relative residual on all points)."""
    model = fit.model
    effects = model.effects
    chain = [SweepModel(model.base, effects[:k]) for k in range(len(effects) + 1)]
    first = problem.all_points[:1]
    # the base's relaxation time, replaced by a spectrum in the final model, for the chain's first models
    theta = {**{p.name: p.initial for p in model.base.parameters(problem)}, **fit.theta}
    label_sets = [m.design(problem, first, theta, fit.spectrum_s if m._has_spectrum() else None)[0] for m in chain]
    owner = _first_owner(label_sets, ["base"] + [e.name for e in effects])
    params = [_linear(label, fit.coefficients[label], _standard_error(estimates, label), owner[label], 0.0)
              for label in label_sets[-1]]
    groups = [] if model._has_spectrum() else [("base", model.base.parameters(problem))]
    groups += [(e.name, e.sweep_parameters(problem)) for e in effects]
    params += _nonlinear(groups, fit.theta, estimates)
    names = [p.name for p in params]
    kind, law = _base_kind(model.base)
    rec = problem.record
    domain = {
        "frequency_Hz": _span(rec.frequency_Hz),
        "temperature_C": _span(rec.temperature_C),
        "amplitude_mm": _span(rec.amplitude_mm) if rec.amplitude_mm is not None else None,
        "points": len(rec),
        "temperature_levels": int(rec.n_levels),
    }
    settings = {e.name: e.sweep_settings(problem) for e in effects if e.sweep_settings(problem)}
    return DiscoveredModel(
        data="sweep", base=kind, effects=tuple(e.name for e in effects), parameters=tuple(params),
        covariance=_covariance(names, estimates), references=problem.references, domain=domain, settings=settings,
        law=law, spectrum_s=None if fit.spectrum_s is None else tuple(float(t) for t in fit.spectrum_s),
        fit={"gap": gap.gap, "mean_square": gap.mean_square, "gap_metric": dict(metric),
             "relative_residual": float(residual_level)},
        source=source, base_name=model.base.name, derived=tuple(estimates.rows[len(estimates.names):]),
    )
