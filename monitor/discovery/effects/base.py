"""The base of the candidate effects: neutral hooks, overridden by each effect.

An effect is a small class with ``name`` and ``meaning`` (the contract's words) and
``signature`` (what it leaves in the residual of a model that lacks it); whether the data can
reveal it (``time_applicable`` / ``sweep_applicable``: ``None``, else why not); how it extends
the model, in the time domain (hooks read by :class:`monitor.discovery.timedomain.TimeModel`)
and, where it has a meaning there, in the frequency domain (hooks read by
:class:`monitor.discovery.sweep.SweepModel`); and its richer forms within its family
(:meth:`Effect.time_refinements`).
"""
from __future__ import annotations

from typing import ClassVar, Mapping

import numpy as np

from monitor.discovery.fitting import Nonlinear

__all__ = ["Effect", "MIN_TEMPERATURE_SPREAD_C", "MIN_AMPLITUDE_RATIO", "MIN_FREQUENCY_RATIO",
           "MIN_SWEEP_FREQUENCY_RATIO", "MIN_CYCLES_FOR_SOFTENING"]

#: Smallest spread of run temperatures (degC) that can reveal a temperature dependence.
MIN_TEMPERATURE_SPREAD_C = 3.0
#: Smallest ratio of largest to smallest run amplitude that can reveal an amplitude dependence.
MIN_AMPLITUDE_RATIO = 1.15
#: Smallest ratio of frequencies that separates relaxation times (as ``monitor.physics.joint``).
MIN_FREQUENCY_RATIO = 1.5
#: Smallest ratio of frequencies of a sweep for a relaxation spectrum to be tried: one
#: branch's loss peak spans about a decade at half height, and over much less than that (a
#: factor 3 is half a decade) a spectrum differs from one branch only by a curvature.
MIN_SWEEP_FREQUENCY_RATIO = 3.0
#: Fewest load cycles per run for a softening over the first cycles to be seen.
MIN_CYCLES_FOR_SOFTENING = 3.0


class Effect:
    """Base of the candidate effects: neutral hooks, overridden by each effect."""

    name: ClassVar[str] = ""
    meaning: ClassVar[str] = ""
    signature: ClassVar[str] = ""
    #: The effect whose signature is nearest to this one's, which the evidence must tell it from
    #: (``""``: whichever other candidate does best, :mod:`monitor.discovery.workflow`).
    rival: ClassVar[str] = ""

    # -- structure -----------------------------------------------------------------------
    #: The effect's structure, each name with the library form's value: constructor arguments
    #: held as attributes of the same names (``{}``: a structure fixed by the library).
    STRUCTURE: ClassVar[dict] = {}

    def structure(self) -> dict:
        """The structure where it differs from the library form's, as plain data."""
        out = {}
        for name, library in self.STRUCTURE.items():
            value = getattr(self, name)
            if value != library:
                out[name] = list(value) if isinstance(value, tuple) else value
        return out

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={getattr(self, k)!r}' for k in self.structure())})"

    def time_settings(self, problem) -> dict:
        """Structure chosen from a recording like ``problem`` that a discovered model must keep
        (beyond its nonlinear parameters and their bounds): :meth:`structure` by default."""
        return self.structure()

    def sweep_settings(self, problem) -> dict:
        """The same for a sweep."""
        return {}

    def configured(self, settings: Mapping) -> "Effect":
        """This effect with the structure ``settings`` (:meth:`time_settings`), not chosen from the data."""
        unknown = set(settings) - set(self.STRUCTURE)
        if unknown:
            takes = f"the settings {', '.join(sorted(self.STRUCTURE))}" if self.STRUCTURE else "no settings"
            raise ValueError(f"{self.name} takes {takes}, got {', '.join(sorted(unknown))}")
        return self.with_structure(**settings) if settings else self

    def with_structure(self, **changes) -> "Effect":
        """This effect with some of its structure changed."""
        return type(self)(**({name: getattr(self, name) for name in self.STRUCTURE} | changes))

    @property
    def form(self) -> str:
        """The form of the extension in a recording, in a few words."""
        return self.signature

    def time_refinements(self, problem) -> tuple["Effect", ...]:
        """Richer forms of the effect within its family, for a recording like ``problem``.

        Each contains this form (it can take every value this one can). Once the effect is in
        the model the best of them that lowers the held-out gap significantly is kept, and the
        search goes on from it (:mod:`monitor.discovery.workflow`, step 5): the number of terms
        is the penalty, chosen by held-out error, so that a form other than the one the library
        was written with is captured without a term the data do not support. ``()``: the form
        is fixed.
        """
        return ()

    def time_alternatives(self, problem) -> tuple["Effect", ...]:
        """Other forms of the family, tried in the search in place of the library's when it does
        not lower the held-out gap significantly (a form that predicts held-out data where the
        library's cannot); ``()`` for most effects."""
        return ()

    # -- time domain -------------------------------------------------------------------
    def time_applicable(self, problem) -> str | None:
        """``None`` when a recording like ``problem`` can reveal the effect, else the reason."""
        return None

    def time_parameters(self, problem) -> tuple[Nonlinear, ...]:
        """The extension's nonlinear parameters (its linear ones are its columns' coefficients)."""
        return ()

    def time_shift_s(self, problem, run, theta: Mapping[str, float]) -> float:
        """Delay of the force channel in the run: the model is driven by ``x(t - shift)``."""
        return 0.0

    def relaxation_factor(self, problem, run, theta) -> float:
        """A factor multiplying every relaxation time in the run."""
        return 1.0

    def extra_branches(self, theta) -> list[tuple[str, float]]:
        """Maxwell branches added to the rubber: ``(coefficient label, relaxation time)``."""
        return []

    def stiffness_factor(self, problem, run, theta) -> np.ndarray | float:
        """A factor multiplying every rubber term of the run (moduli changing together)."""
        return 1.0

    def additive_columns(self, problem, run, strain, strain_rate, theta) -> list[tuple[str, np.ndarray]]:
        """Forces added to the model, each ``(coefficient label, column in N per unit)``."""
        return []

    # -- frequency domain ---------------------------------------------------------------
    def sweep_applicable(self, problem) -> str | None:
        """``None`` when a sweep like ``problem`` can reveal the effect, else the reason."""
        return "needs a time series: a sweep of moduli cannot show it"

    def sweep_parameters(self, problem) -> tuple[Nonlinear, ...]:
        """The extension's nonlinear parameters in a sweep."""
        return ()

    def sweep_start(self, problem, index) -> dict | None:
        """Start values of the parameters estimated from the data alone, if the effect has any."""
        return None

    def log_frequency_shift(self, problem, index, theta) -> np.ndarray | float:
        """``log10`` of a factor multiplying the angular frequency (a horizontal shift)."""
        return 0.0

    def modulus_factor(self, problem, index, theta) -> np.ndarray | complex:
        """A complex factor multiplying the whole complex modulus."""
        return 1.0

    #: Whether the effect replaces the base model's single relaxation time by a spectrum (sweeps).
    spectrum: ClassVar[bool] = False

    def relaxed_weights(self, problem, index) -> list[tuple[str, np.ndarray]] | None:
        """Weights splitting the relaxed modulus into non-negative parts."""
        return None
