"""How a belt's operating variables evolve, and the random streams of a scenario, keyed by its seed.

Each of :data:`SCHEDULE_KEYS` follows a :class:`Schedule`: a constant, piecewise-constant steps,
a uniform draw or a cycle of values per burst (or per period), or a daily cosine. Every random
draw of a scenario comes from a generator seeded by a sequence ``[seed, belt, stream, ...]``
(:func:`schedule_key`, :func:`measurement_key`): the streams never share a sequence, so
changing one thing (a fault, a burst's length) leaves the other draws as they were.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from monitor.datasets.parsing import DAY_S, NS, parse_duration, parse_time, read_number, read_table
from monitor.errors import ConfigError

__all__ = ["SCHEDULE_KEYS", "SCHEDULE_DEFAULTS", "Schedule", "schedule_key", "measurement_key"]

#: The scheduled variables of a belt, in the order of their random streams.
SCHEDULE_KEYS = ("amplitude_mm", "frequency_Hz", "offset_mm", "temperature_C")
#: Their values when a scenario does not schedule them.
SCHEDULE_DEFAULTS = {"amplitude_mm": 1.25, "frequency_Hz": 0.1, "offset_mm": 1.9, "temperature_C": 20.0}
#: Tags that keep the random streams apart: every seed sequence is ``[seed, belt, tag, ...]``.
_SCHEDULE_STREAM = 0
_MEASUREMENT_STREAM = 1


def schedule_key(seed: int, belt_index: int, variable: str) -> tuple:
    """Seed key of a schedule's ``random`` draws (the slot is appended)."""
    return (seed, belt_index, _SCHEDULE_STREAM, SCHEDULE_KEYS.index(variable))


def measurement_key(seed: int, belt_index: int, burst: int, piece: int) -> list:
    """Seed sequence of the noise, faults and temperature noise of one piece of one belt."""
    return [seed, belt_index, _MEASUREMENT_STREAM, burst, piece]


@dataclass(frozen=True)
class Schedule:
    """How one operating variable evolves.

    Attributes
    ----------
    kind : str
        ``constant``, ``steps``, ``random``, ``cycle`` or ``daily``.
    values : tuple of float
        ``constant``: (v,); ``steps``/``cycle``: the values; ``random``: (low, high);
        ``daily``: (mean, amplitude, peak time of day in s).
    times_s : tuple of float
        ``steps``: when each value starts (s from the scenario start).
    per : str or float
        ``random``/``cycle``: ``"burst"`` or a period in s.
    """

    kind: str
    values: tuple
    times_s: tuple = ()
    per: str | float = "burst"

    @classmethod
    def parse(cls, data, name: str, start_ns: int) -> "Schedule":
        """From a number or a table ``{steps | random | cycle | daily = ..., per = ...}``.

        Parameters
        ----------
        data : float or mapping
        name : str
            Where it was read, for error messages.
        start_ns : int
            The scenario's start (ns since the Unix epoch), for ISO-8601 step times.

        Raises
        ------
        ConfigError
        """
        if not isinstance(data, Mapping):
            return cls("constant", (read_number(data, name),))
        kinds = [k for k in ("steps", "random", "cycle", "daily") if k in data]
        if len(kinds) != 1:
            raise ConfigError(f"{name}: give a number or exactly one of steps, random, cycle, daily")
        kind = kinds[0]
        read_table(data, name, {kind, "per"})
        per = data.get("per", "burst")
        if per != "burst":
            per = parse_duration(per, f"{name}.per")
            if per <= 0:
                raise ConfigError(f"{name}.per must be > 0")
        spec = data[kind]
        if kind == "steps":
            if not isinstance(spec, list) or not spec or not all(isinstance(s, list) and len(s) == 2 for s in spec):
                raise ConfigError(f"{name}.steps: expected a list of [time, value] pairs")
            times = tuple(parse_time(t, start_ns, f"{name}.steps") for t, _ in spec)
            if list(times) != sorted(times):
                raise ConfigError(f"{name}.steps: times must increase")
            return cls("steps", tuple(read_number(v, f"{name}.steps") for _, v in spec), times)
        if kind == "random":
            if not isinstance(spec, list) or len(spec) != 2:
                raise ConfigError(f"{name}.random: expected [low, high]")
            low, high = (read_number(v, f"{name}.random") for v in spec)
            if high < low:
                raise ConfigError(f"{name}.random: high < low")
            return cls("random", (low, high), per=per)
        if kind == "cycle":
            if not isinstance(spec, list) or not spec:
                raise ConfigError(f"{name}.cycle: expected a non-empty list")
            return cls("cycle", tuple(read_number(v, f"{name}.cycle") for v in spec), per=per)
        spec = read_table(spec, f"{name}.daily", {"mean", "amplitude", "peak"})
        peak = spec.get("peak", "15:00")
        try:
            hours, minutes = (int(p) for p in str(peak).split(":"))
        except ValueError:
            raise ConfigError(f"{name}.daily.peak: expected 'HH:MM', got {peak!r}") from None
        return cls("daily", (read_number(spec.get("mean", 20.0), f"{name}.daily.mean"),
                             read_number(spec.get("amplitude", 0.0), f"{name}.daily.amplitude"),
                             hours * 3600.0 + minutes * 60.0))

    def step_times(self) -> tuple:
        """Times (s from start) where the value jumps within a burst."""
        return self.times_s if self.kind == "steps" else ()

    def value(self, t_s: float, burst: int, start_ns: int, seed_key: tuple) -> float:
        """The value at ``t_s`` (s from start) in burst ``burst``.

        ``seed_key`` (from :func:`schedule_key`) seeds the draws of ``random``, one per slot (a
        burst, or a period of ``per`` seconds).
        """
        if self.kind == "constant":
            return self.values[0]
        if self.kind == "steps":
            i = int(np.searchsorted(self.times_s, t_s, side="right")) - 1
            return self.values[max(i, 0)]
        if self.kind == "daily":
            mean, amplitude, peak = self.values
            seconds_of_day = ((start_ns / NS) + t_s) % DAY_S
            return mean + amplitude * math.cos(2 * math.pi * (seconds_of_day - peak) / DAY_S)
        slot = burst if self.per == "burst" else int(t_s // self.per)
        if self.kind == "cycle":
            return self.values[slot % len(self.values)]
        rng = np.random.default_rng([*seed_key, slot])
        low, high = self.values
        return float(rng.uniform(low, high))
