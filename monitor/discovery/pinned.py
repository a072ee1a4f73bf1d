"""An effect of a discovered model: the library's effect with the structure it was fitted with.

An effect's structure depends on the data it is fitted to: how many nonlinear parameters it has
and their bounds (a quadratic temperature factor with three temperature levels or more, a
relaxation time within the load frequencies' reach, a skew below a quarter of the fastest
period), and settings such as the degree of a drift polynomial. A discovered model
(:class:`monitor.discovery.model.DiscoveredModel`, docs/contract.md "Output of discover") keeps
that structure, so that its parameters mean the same on any data it is evaluated or refitted on.
:class:`PinnedEffect` is that effect: the library's effect configured with the stored settings
(:meth:`monitor.discovery.effects.Effect.configured`), its nonlinear parameters the stored
ones; every other hook is the library effect's own.
"""
from __future__ import annotations

from typing import Mapping

from monitor.discovery.effects import Effect
from monitor.discovery.fitting import Nonlinear

__all__ = ["PinnedEffect"]


class PinnedEffect(Effect):
    """``effect`` with fixed nonlinear parameters (bounds included) and settings.

    Parameters
    ----------
    effect : Effect
        The library's effect.
    parameters : tuple of Nonlinear
        Its nonlinear parameters in the domain of the model (recordings or sweeps).
    settings : mapping
        Structure chosen from the data at fitting time (:meth:`Effect.time_settings`, :meth:`Effect.sweep_settings`).
    """

    def __init__(self, effect: Effect, parameters: tuple[Nonlinear, ...] = (), settings: Mapping | None = None):
        self.inner = effect.configured(dict(settings or {}))
        self.pinned_parameters = tuple(parameters)
        self.pinned_settings = dict(settings or {})

    def __repr__(self) -> str:
        return f"PinnedEffect({self.inner!r}, {[p.name for p in self.pinned_parameters]})"

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.inner.name

    @property
    def meaning(self) -> str:  # type: ignore[override]
        return self.inner.meaning

    @property
    def signature(self) -> str:  # type: ignore[override]
        return self.inner.signature

    @property
    def spectrum(self) -> bool:  # type: ignore[override]
        return self.inner.spectrum

    @property
    def form(self) -> str:
        return self.inner.form

    def time_settings(self, problem) -> dict:
        return dict(self.pinned_settings)

    def sweep_settings(self, problem) -> dict:
        return dict(self.pinned_settings)

    def configured(self, settings: Mapping) -> "PinnedEffect":
        return self

    # -- time domain -------------------------------------------------------------------
    def time_applicable(self, problem) -> str | None:
        return self.inner.time_applicable(problem)

    def time_parameters(self, problem) -> tuple[Nonlinear, ...]:
        return self.pinned_parameters

    def time_shift_s(self, problem, run, theta) -> float:
        return self.inner.time_shift_s(problem, run, theta)

    def relaxation_factor(self, problem, run, theta):
        return self.inner.relaxation_factor(problem, run, theta)

    def extra_branches(self, theta):
        return self.inner.extra_branches(theta)

    def stiffness_factor(self, problem, run, theta):
        return self.inner.stiffness_factor(problem, run, theta)

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        return self.inner.additive_columns(problem, run, strain, strain_rate, theta)

    # -- frequency domain ---------------------------------------------------------------
    def sweep_applicable(self, problem) -> str | None:
        return self.inner.sweep_applicable(problem)

    def sweep_parameters(self, problem) -> tuple[Nonlinear, ...]:
        return self.pinned_parameters

    def sweep_start(self, problem, index):
        start = self.inner.sweep_start(problem, index)
        if not start:
            return start
        names = {p.name for p in self.pinned_parameters}
        return {k: v for k, v in start.items() if k in names}

    def log_frequency_shift(self, problem, index, theta):
        return self.inner.log_frequency_shift(problem, index, theta)

    def modulus_factor(self, problem, index, theta):
        return self.inner.modulus_factor(problem, index, theta)

    def relaxed_weights(self, problem, index):
        return self.inner.relaxed_weights(problem, index)
