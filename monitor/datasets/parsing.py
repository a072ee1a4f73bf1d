"""Reading the values of a scenario: durations, times, numbers, tables, and merging overrides.

Durations are numbers of seconds or strings of one or more ``<number><unit>`` parts, with the
units ``d``, ``h``, ``min``, ``s`` and ``ms`` (``"30d"``, ``"1h30min"``, ``"250ms"``). Times are
durations from the scenario's start or ISO-8601 instants (UTC unless they say otherwise). Every
reader raises :class:`monitor.errors.ConfigError` naming the value it could not read.
"""
from __future__ import annotations

import copy
import math
import re
from typing import Mapping

import pandas as pd

from monitor.errors import ConfigError

__all__ = ["DAY_S", "NS", "parse_duration", "parse_time", "read_number", "read_table", "deep_merge"]

#: Seconds in a day.
DAY_S = 86400.0
#: Nanoseconds in a second.
NS = 1_000_000_000
_UNITS = {"d": DAY_S, "h": 3600.0, "min": 60.0, "s": 1.0, "ms": 1e-3}
_DURATION = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(d|h|min|ms|s)\s*")


def parse_duration(value, name: str = "duration") -> float:
    """Seconds from a number or a string such as ``"1h30min"``, ``"30d"``, ``"45s"``.

    Parameters
    ----------
    value : float or str
    name : str
        What the value is, for the error message.

    Returns
    -------
    float
        Finite and ``>= 0``.

    Raises
    ------
    ConfigError
        When ``value`` is not a duration.
    """
    if isinstance(value, bool):
        raise ConfigError(f"{name}: expected a duration, got {value!r}")
    if isinstance(value, (int, float)):
        seconds = float(value)
    elif isinstance(value, str):
        pos, seconds = 0, 0.0
        text = value.strip()
        if not text:
            raise ConfigError(f"{name}: empty duration")
        while pos < len(text):
            match = _DURATION.match(text, pos)
            if not match:
                raise ConfigError(f"{name}: cannot read duration {value!r} (use e.g. '30d', '2h', '90min', '45s')")
            seconds += float(match.group(1)) * _UNITS[match.group(2)]
            pos = match.end()
    else:
        raise ConfigError(f"{name}: expected a duration, got {value!r}")
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ConfigError(f"{name}: duration must be finite and >= 0, got {value!r}")
    return seconds


def parse_time(value, start_ns: int, name: str) -> float:
    """Seconds from the scenario start (``start_ns``, ns since the Unix epoch) of a duration or an ISO-8601 time."""
    if isinstance(value, str) and ("T" in value or value.count("-") >= 2):
        try:
            stamp = pd.Timestamp(value)
            if stamp.tzinfo is None:
                stamp = stamp.tz_localize("UTC")
        except (ValueError, OverflowError):
            raise ConfigError(f"{name}: cannot read time {value!r}") from None
        return stamp.timestamp() - start_ns / NS
    return parse_duration(value, name)


def read_number(value, name: str, low: float | None = None, high: float | None = None,
                positive: bool = False) -> float:
    """A finite number, optionally ``> 0`` or within ``[low, high]``; :class:`ConfigError` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name}: must be finite, got {value!r}")
    if positive and not value > 0:
        raise ConfigError(f"{name}: must be > 0, got {value!r}")
    if low is not None and value < low or high is not None and value > high:
        raise ConfigError(f"{name}: must lie in [{low}, {high}], got {value!r}")
    return value


def read_table(data, name: str, allowed: set[str]) -> dict:
    """A table (``{}`` for ``None``) whose keys are all in ``allowed``; :class:`ConfigError` otherwise."""
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{name}: expected a table, got {data!r}")
    unknown = set(data) - allowed
    if unknown:
        raise ConfigError(f"{name}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(allowed))}")
    return dict(data)


def deep_merge(base: Mapping, overrides: Mapping) -> dict:
    """``base`` updated by ``overrides``, tables merged recursively, other values replaced.

    ``belts`` may be overridden by a table keyed by belt id, merged into the belt of that id.

    Parameters
    ----------
    base, overrides : mapping
        Scenario data (the TOML structure).

    Returns
    -------
    dict
        A new mapping; ``base`` is not changed.
    """
    out = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        if key == "belts" and isinstance(value, Mapping) and isinstance(out.get("belts"), list):
            belts = out["belts"]
            for belt_id, changes in value.items():
                matches = [b for b in belts if b.get("belt_id") == belt_id]
                if not matches:
                    raise ConfigError(f"override of belt {belt_id!r}: no such belt in the scenario")
                index = belts.index(matches[0])
                belts[index] = deep_merge(matches[0], changes)
        elif isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
