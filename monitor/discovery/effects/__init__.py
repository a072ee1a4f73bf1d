"""The library of candidate effects: each a model extension with its own parameters.

Every effect of the contract's table (docs/contract.md, ``discover``) is a small class
(:mod:`.base`; the effects themselves in :mod:`.rubber` and :mod:`.forces`) with

* ``name`` and ``meaning`` (the contract's words) and ``signature`` (what it leaves in the
  residual of a model that lacks it);
* ``time_applicable`` / ``sweep_applicable``: ``None`` when the data can reveal it, else why not;
* how it extends the model, in the time domain (hooks read by
  :class:`monitor.discovery.timedomain.TimeModel`) and, where it has a meaning there, in the
  frequency domain (hooks read by :class:`monitor.discovery.sweep.SweepModel`).

The base class holds neutral defaults; each effect overrides the few hooks it needs.
Effects that change the rubber's parameters with a condition (temperature, amplitude, load
cycles) multiply every rubber term by one factor, so the moduli change together: they cannot
shift the static force of a run without changing its oscillation in proportion.
"""
from __future__ import annotations

from monitor.discovery.effects.base import Effect
from monitor.discovery.effects.forces import ChannelTimeSkew, CoulombFriction, SensorOffsetDrift, StiffeningNonlinearity
from monitor.discovery.effects.rubber import (
    AmplitudeDependence,
    CyclicSoftening,
    FrequencyDependence,
    TemperatureDependence,
)

__all__ = [
    "Effect",
    "TemperatureDependence",
    "AmplitudeDependence",
    "FrequencyDependence",
    "StiffeningNonlinearity",
    "CoulombFriction",
    "ChannelTimeSkew",
    "CyclicSoftening",
    "SensorOffsetDrift",
    "LIBRARY",
    "EFFECT_NAMES",
    "effect_by_name",
]


#: One instance of every effect, in the contract's order.
LIBRARY: tuple[Effect, ...] = (
    TemperatureDependence(),
    AmplitudeDependence(),
    FrequencyDependence(),
    StiffeningNonlinearity(),
    CoulombFriction(),
    ChannelTimeSkew(),
    CyclicSoftening(),
    SensorOffsetDrift(),
)

EFFECT_NAMES: tuple[str, ...] = tuple(e.name for e in LIBRARY)


def effect_by_name(name: str) -> Effect:
    """The library's effect called ``name``."""
    for effect in LIBRARY:
        if effect.name == name:
            return effect
    raise KeyError(f"unknown effect {name!r}; known: {', '.join(EFFECT_NAMES)}")
