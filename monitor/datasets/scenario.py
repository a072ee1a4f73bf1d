"""Simulated belt recordings with known truth: scenarios, degumming, sensor faults.

A :class:`Scenario` (parsed from TOML or a mapping, validated with :class:`ConfigError`) says
which belts run, how they are logged and what happens to them; :func:`write_scenario`
simulates it with the exact time-domain model (:func:`monitor.physics.simulate.simulate_force`) and
writes an MCAP recording in the contract's format with ``<stem>.truth.parquet`` beside it.

Scenario format (TOML; durations are numbers of seconds or strings such as ``"30d"``,
``"2h"``, ``"90min"``, ``"45s"``; times are durations from ``start`` or ISO-8601 UTC)::

    name = "healthy"
    start = "2024-03-01T00:00:00Z"
    duration = "30d"
    seed = 1

    [recording]                  # how the logger writes
    sample_rate_hz = 20.0
    message = "packed"           # scalar | block | packed
    dtype = "float32"            # packed blocks: float32 | float64
    block_s = 1.0                # seconds of samples per block message
    compression = "zstd"         # zstd | lz4 | none
    chunk_kib = 1024
    temperature_every_s = 60.0
    extra_topics = []            # unrelated scalar topics, written beside the belt's

    [logging]
    mode = "bursts"              # bursts | continuous
    every = "1h"                 # bursts: one every ...
    burst = "5min"               # ... lasting ...
    offset = "0s"                # ... the first one this long after start

    [[belts]]
    belt_id = "b1"
    description = { gauge_length_mm = 1000.0 }     # BeltDescription keys (default ST1600)
    rubber = { law = "refit" }                     # CombinedLaw.from_paper("refit" | "printed"),
                                                   # or { E_m1_MPa = .., E_m2_MPa = .., eta_m_MPa_s = .. }
    noise = { tension_N = 15.0, displacement_mm = 0.002, temperature_C = 0.05 }

    [belts.schedule]             # each: a number, or a table
    amplitude_mm = { random = [0.75, 1.5] }        # uniform, a new value per burst (per = "burst")
    frequency_Hz = { cycle = [0.02, 0.05, 0.1] }   # in turn, per burst (or per = "2h")
    offset_mm = 1.9
    temperature_C = { daily = { mean = 20.0, amplitude = 20.0, peak = "15:00" } }
    # also: { steps = [["0s", 0.05], ["2h", 0.1]] }  piecewise constant from each time

    [belts.degumming]
    onset = "10d"
    rate_per_day = 0.005         # the debonded fraction grows this fast ...
    max = 0.05                   # ... up to this (default: no limit below 0.95)
    dissipation_gain = 1.0       # g

    [[belts.faults]]
    kind = "gain"                # measured tension = (1 + gain) x true tension
    start = "10d"                # duration: default to the end
    gain = 0.03

Fault kinds (each with ``start``, optional ``duration``, and ``channel`` = ``tension``,
``displacement``, ``both`` or ``temperature`` where it applies): ``gain`` (``gain``),
``noise`` (extra white noise, ``std``), ``dropout`` (samples not logged: a gap), ``clip``
(``high`` and/or ``low``: saturation), ``stuck`` (the first value measured at or after the
fault's start is repeated until its end, through every burst it spans: a flat line), ``spikes`` (``rate_per_min`` isolated samples offset by +-``magnitude``),
``nan`` (a ``fraction`` of samples logged as NaN), ``jitter`` (logged timestamps off by white
noise of ``std_s``; the samples themselves are taken on time).

**Degumming model.** Degumming is the loss of adhesion between the rubber matrix and the steel
cords. A debonded fraction ``d(t)`` (0 before the onset, then growing at ``rate_per_day``,
e.g. linearly to 0.05 over 10 days) scales the rubber springs by ``(1 - d)``,
``E_m1 -> (1 - d) E_m1`` and ``E_m2 -> (1 - d) E_m2``, because the debonded matrix no longer
carries load together with the cords, and the dashpot by ``(1 + g d)``,
``eta_m -> (1 + g d) eta_m``, because slip at the debonded interface dissipates energy
(``g = 1`` by default). The relaxed modulus ``q0`` and the storage modulus ``E'`` then fall by
the fraction ``d`` (both are proportional to the springs at a fixed ``w tau``; ``tau`` itself
rises by ``(1 + g d)/(1 - d)``, which raises the loss factor). The cords are unchanged. This is
the simplest model with the two signatures the detection needs - stiffness loss together with a
rising loss factor - and it is what distinguishes degumming from a load-cell gain error
(every force term scaled alike, loss factor unchanged). ``truth.parquet`` records ``d`` as
``stiffness_loss``.

The rubber's parameters follow the paper's combined law P(M, f, T)
(:meth:`monitor.physics.laws.CombinedLaw.predict`) at the current amplitude, frequency and temperature,
evaluated once per simulation step of at most ``truth_step_s`` (60 s) and at each schedule step;
the internal state of the matrix carries over from step to step. Each burst starts from the
matrix relaxed at the offset ``x0`` (the belt held at its pretension), so it begins with a
start-up transient; continuous logging is one motion.

Truth (``<stem>.truth.parquet``): one row per simulation step (at most a minute of logged
time): ``time`` (midpoint), ``t_start``, ``t_end``, ``belt_id``, ``burst``, ``amplitude_mm``,
``frequency_Hz``, ``offset_mm``, ``temperature_C``, ``E_m1_MPa``, ``E_m2_MPa``,
``eta_m_MPa_s``, ``relaxed_MPa`` (q0), ``storage_MPa`` (E'), ``loss_MPa`` (E''),
``tan_delta``, ``stiffness_loss`` (d), ``gain_error``, ``faults`` (active fault kinds,
comma separated), ``law_extrapolated``.
"""
from __future__ import annotations

import copy
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from mcap.writer import CompressionType, Writer

from monitor.errors import ConfigError
from monitor.iotools.config import read_toml
from monitor.iotools.recording.payload import SCHEMAS, encode_block, encode_packed, encode_scalar
from monitor.physics.description import BELT_KEYS, BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import StandardLinearSolid
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = [
    "Scenario",
    "RecordingFormat",
    "Logging",
    "BeltScenario",
    "Schedule",
    "Degumming",
    "Fault",
    "FAULT_KINDS",
    "write_scenario",
    "parse_duration",
    "truth_path_for",
    "deep_merge",
]

_NS = 1_000_000_000
_DAY = 86400.0
#: Fault kinds and their parameters (beyond start, duration, channel).
FAULT_KINDS: dict[str, tuple[str, ...]] = {
    "gain": ("gain",),
    "noise": ("std",),
    "dropout": (),
    "clip": ("high", "low"),
    "stuck": (),
    "spikes": ("rate_per_min", "magnitude"),
    "nan": ("fraction",),
    "jitter": ("std_s",),
}
_FAULT_CHANNELS = ("tension", "displacement", "both", "temperature")
_TEMPERATURE_FAULTS = ("dropout", "noise", "stuck", "nan")
_UNITS = {"d": _DAY, "h": 3600.0, "min": 60.0, "s": 1.0, "ms": 1e-3}
_DURATION = re.compile(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(d|h|min|ms|s)\s*")


def parse_duration(value, name: str = "duration") -> float:
    """Seconds from a number or a string such as ``"1h30min"``, ``"30d"``, ``"45s"``."""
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


def _parse_time(value, start_ns: int, name: str) -> float:
    """Seconds from the scenario start: a duration, or an ISO-8601 time."""
    if isinstance(value, str) and ("T" in value or value.count("-") >= 2):
        try:
            stamp = pd.Timestamp(value)
        except ValueError:
            raise ConfigError(f"{name}: cannot read time {value!r}") from None
        if stamp.tzinfo is None:
            stamp = stamp.tz_localize("UTC")
        return (stamp.value - start_ns) / _NS
    return parse_duration(value, name)


def _number(value, name: str, low: float | None = None, high: float | None = None, positive: bool = False) -> float:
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


def _table(data, name: str, allowed: set[str]) -> dict:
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


# -- values ------------------------------------------------------------------------------------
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
        if not isinstance(data, Mapping):
            return cls("constant", (_number(data, name),))
        kinds = [k for k in ("steps", "random", "cycle", "daily") if k in data]
        if len(kinds) != 1:
            raise ConfigError(f"{name}: give a number or exactly one of steps, random, cycle, daily")
        kind = kinds[0]
        _table(data, name, {kind, "per"})
        per = data.get("per", "burst")
        if per != "burst":
            per = parse_duration(per, f"{name}.per")
            if per <= 0:
                raise ConfigError(f"{name}.per must be > 0")
        spec = data[kind]
        if kind == "steps":
            if not isinstance(spec, list) or not spec or not all(isinstance(s, list) and len(s) == 2 for s in spec):
                raise ConfigError(f"{name}.steps: expected a list of [time, value] pairs")
            times = tuple(_parse_time(t, start_ns, f"{name}.steps") for t, _ in spec)
            if list(times) != sorted(times):
                raise ConfigError(f"{name}.steps: times must increase")
            return cls("steps", tuple(_number(v, f"{name}.steps") for _, v in spec), times)
        if kind == "random":
            if not isinstance(spec, list) or len(spec) != 2:
                raise ConfigError(f"{name}.random: expected [low, high]")
            low, high = (_number(v, f"{name}.random") for v in spec)
            if high < low:
                raise ConfigError(f"{name}.random: high < low")
            return cls("random", (low, high), per=per)
        if kind == "cycle":
            if not isinstance(spec, list) or not spec:
                raise ConfigError(f"{name}.cycle: expected a non-empty list")
            return cls("cycle", tuple(_number(v, f"{name}.cycle") for v in spec), per=per)
        spec = _table(spec, f"{name}.daily", {"mean", "amplitude", "peak"})
        peak = spec.get("peak", "15:00")
        try:
            hours, minutes = (int(p) for p in str(peak).split(":"))
        except ValueError:
            raise ConfigError(f"{name}.daily.peak: expected 'HH:MM', got {peak!r}") from None
        return cls("daily", (_number(spec.get("mean", 20.0), f"{name}.daily.mean"),
                             _number(spec.get("amplitude", 0.0), f"{name}.daily.amplitude"),
                             hours * 3600.0 + minutes * 60.0))

    def step_times(self) -> tuple:
        """Times (s from start) where the value jumps within a burst."""
        return self.times_s if self.kind == "steps" else ()

    def value(self, t_s: float, burst: int, start_ns: int, seed_key: tuple) -> float:
        """The value at ``t_s`` (s from start) in burst ``burst``; ``seed_key`` (from
        :func:`_schedule_key`) seeds the draws of ``random``."""
        if self.kind == "constant":
            return self.values[0]
        if self.kind == "steps":
            i = int(np.searchsorted(self.times_s, t_s, side="right")) - 1
            return self.values[max(i, 0)]
        if self.kind == "daily":
            mean, amplitude, peak = self.values
            seconds_of_day = ((start_ns / _NS) + t_s) % _DAY
            return mean + amplitude * math.cos(2 * math.pi * (seconds_of_day - peak) / _DAY)
        slot = burst if self.per == "burst" else int(t_s // self.per)
        if self.kind == "cycle":
            return self.values[slot % len(self.values)]
        rng = np.random.default_rng([*seed_key, slot])
        low, high = self.values
        return float(rng.uniform(low, high))


@dataclass(frozen=True)
class Degumming:
    """Debonded fraction ``d(t)``: 0 before ``onset_s``, then ``rate_per_day`` per day, at most ``maximum``.

    ``E_m1, E_m2`` are scaled by ``(1 - d)``, ``eta_m`` by ``(1 + dissipation_gain d)``.
    """

    onset_s: float
    rate_per_day: float
    maximum: float = 0.95
    dissipation_gain: float = 1.0

    def fraction(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        return np.clip((t - self.onset_s) / _DAY * self.rate_per_day, 0.0, self.maximum)

    def apply(self, rubber: StandardLinearSolid, d: float) -> StandardLinearSolid:
        """The rubber with debonded fraction ``d``."""
        return rubber.scaled(stiffness=1.0 - d, damping=1.0 + self.dissipation_gain * d)


@dataclass(frozen=True)
class Fault:
    """A sensor or calibration fault over ``[start_s, start_s + duration_s)``."""

    kind: str
    start_s: float
    duration_s: float
    channel: str
    params: tuple

    def param(self, name: str, default=None):
        return dict(self.params).get(name, default)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        return (t >= self.start_s) & (t < self.end_s)

    def applies_to(self, channel: str) -> bool:
        return self.channel == channel or (self.channel == "both" and channel in ("tension", "displacement"))


@dataclass(frozen=True)
class Noise:
    """White measurement noise (standard deviations)."""

    tension_N: float = 15.0
    displacement_mm: float = 0.002
    temperature_C: float = 0.05


@dataclass(frozen=True)
class BeltScenario:
    """One belt: description, rubber law or constants, schedules, noise, degumming, faults."""

    belt_id: str
    description: BeltDescription
    rubber_law: str | None
    rubber: StandardLinearSolid | None
    schedule: dict
    noise: Noise
    degumming: Degumming | None
    faults: tuple


@dataclass(frozen=True)
class RecordingFormat:
    """How the simulated logger writes its file."""

    sample_rate_Hz: float = 20.0
    message: str = "packed"
    dtype: str = "float32"
    block_s: float = 1.0
    compression: str = "zstd"
    chunk_bytes: int = 1 << 20
    temperature_every_s: float = 60.0
    extra_topics: tuple = ()

    @property
    def block_samples(self) -> int:
        return max(int(round(self.block_s * self.sample_rate_Hz)), 1)


@dataclass(frozen=True)
class Logging:
    """When the logger records: ``continuous``, or bursts of ``burst_s`` every ``every_s``."""

    mode: str = "bursts"
    every_s: float = 3600.0
    burst_s: float = 300.0
    offset_s: float = 0.0


_TOP_KEYS = {"name", "start", "duration", "seed", "recording", "logging", "belts", "truth_step_s"}
_SCHEDULE_KEYS = ("amplitude_mm", "frequency_Hz", "offset_mm", "temperature_C")
#: Tags that keep the random streams apart: every seed sequence is ``[seed, belt, tag, ...]``.
_SCHEDULE_STREAM = 0
_MEASUREMENT_STREAM = 1


def _schedule_key(seed: int, belt_index: int, variable: str) -> tuple:
    """Seed key of a schedule's ``random`` draws (the slot is appended)."""
    return (seed, belt_index, _SCHEDULE_STREAM, _SCHEDULE_KEYS.index(variable))


def _measurement_key(seed: int, belt_index: int, burst: int, piece: int) -> list:
    """Seed sequence of the noise, faults and temperature noise of one piece of one belt."""
    return [seed, belt_index, _MEASUREMENT_STREAM, burst, piece]
_SCHEDULE_DEFAULTS = {"amplitude_mm": 1.25, "frequency_Hz": 0.1, "offset_mm": 1.9, "temperature_C": 20.0}


@dataclass(frozen=True)
class Scenario:
    """A simulated recording: belts, logging pattern, file format (see the module docstring).

    Build with :meth:`from_toml` or :meth:`from_mapping`; change with :meth:`with_overrides`.
    """

    name: str
    start_ns: int
    duration_s: float
    seed: int
    recording: RecordingFormat
    logging: Logging
    belts: tuple
    truth_step_s: float = 60.0
    source: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scenario":
        """Read a scenario file."""
        path = Path(path)
        data = read_toml(path, "scenario")
        try:
            return cls.from_mapping(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    @classmethod
    def from_mapping(cls, data: Mapping) -> "Scenario":
        """Build and validate from plain data (the TOML structure)."""
        data = _table(data, "scenario", _TOP_KEYS)
        source = copy.deepcopy(data)
        try:
            start = pd.Timestamp(data.get("start", "2024-01-01T00:00:00Z"))
        except ValueError:
            raise ConfigError(f"start: cannot read time {data.get('start')!r}") from None
        if start.tzinfo is None:
            start = start.tz_localize("UTC")
        start_ns = int(start.value)
        duration = parse_duration(data.get("duration", "1h"), "duration")
        if duration <= 0:
            raise ConfigError("duration must be > 0")
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        recording = _recording(_table(data.get("recording"), "recording", {
            "sample_rate_hz", "message", "dtype", "block_s", "compression", "chunk_kib", "temperature_every_s",
            "extra_topics"}))
        logging = _logging(_table(data.get("logging"), "logging", {"mode", "every", "burst", "offset"}))
        belts_data = data.get("belts")
        if not isinstance(belts_data, list) or not belts_data:
            raise ConfigError("belts: give at least one [[belts]] table")
        belts = tuple(_belt(b, i, start_ns) for i, b in enumerate(belts_data))
        ids = [b.belt_id for b in belts]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"belts: belt ids must be distinct, got {ids}")
        step = _number(data.get("truth_step_s", 60.0), "truth_step_s", positive=True)
        return cls(str(data.get("name", "scenario")), start_ns, duration, seed, recording, logging, belts, step, source)

    def with_overrides(self, overrides: Mapping) -> "Scenario":
        """A new scenario: this one's data updated by ``overrides`` (see :func:`deep_merge`)."""
        return Scenario.from_mapping(deep_merge(self.source, overrides))

    # -- logged intervals ---------------------------------------------------------------------
    def intervals(self) -> list[tuple[int, float, float]]:
        """``(burst, start_s, end_s)`` of every logged interval (continuous logging: one)."""
        if self.logging.mode == "continuous":
            return [(0, 0.0, self.duration_s)]
        out = []
        k = 0
        while True:
            t0 = self.logging.offset_s + k * self.logging.every_s
            if t0 >= self.duration_s:
                break
            out.append((k, t0, min(t0 + self.logging.burst_s, self.duration_s)))
            k += 1
        return out


def _recording(d: dict) -> RecordingFormat:
    fs = _number(d.get("sample_rate_hz", 20.0), "recording.sample_rate_hz", positive=True)
    message = d.get("message", "packed")
    if message not in ("scalar", "block", "packed"):
        raise ConfigError(f"recording.message must be scalar, block or packed, got {message!r}")
    dtype = d.get("dtype", "float32")
    if dtype not in ("float32", "float64"):
        raise ConfigError(f"recording.dtype must be float32 or float64, got {dtype!r}")
    compression = d.get("compression", "zstd")
    if compression not in ("zstd", "lz4", "none"):
        raise ConfigError(f"recording.compression must be zstd, lz4 or none, got {compression!r}")
    chunk = _number(d.get("chunk_kib", 1024), "recording.chunk_kib", positive=True)
    extra = d.get("extra_topics", [])
    if not isinstance(extra, list) or not all(isinstance(t, str) and t.startswith("/") for t in extra):
        raise ConfigError("recording.extra_topics must be a list of topic names starting with '/'")
    return RecordingFormat(
        fs, message, dtype, _number(d.get("block_s", 1.0), "recording.block_s", positive=True), compression,
        int(chunk * 1024), _number(d.get("temperature_every_s", 60.0), "recording.temperature_every_s", positive=True),
        tuple(extra),
    )


def _logging(d: dict) -> Logging:
    mode = d.get("mode", "bursts")
    if mode not in ("bursts", "continuous"):
        raise ConfigError(f"logging.mode must be bursts or continuous, got {mode!r}")
    every = parse_duration(d.get("every", "1h"), "logging.every")
    burst = parse_duration(d.get("burst", "5min"), "logging.burst")
    if mode == "bursts" and not (0 < burst <= every):
        raise ConfigError("logging: need 0 < burst <= every")
    return Logging(mode, every, burst, parse_duration(d.get("offset", 0.0), "logging.offset"))


def _belt(data, index: int, start_ns: int) -> BeltScenario:
    name = f"belts[{index}]"
    d = _table(data, name, {"belt_id", "description", "rubber", "noise", "schedule", "degumming", "faults"})
    belt_id = d.get("belt_id")
    if not isinstance(belt_id, str) or not belt_id or "/" in belt_id:
        raise ConfigError(f"{name}.belt_id: a non-empty name without '/' is required")
    desc = _table(d.get("description"), f"{name}.description", set(BELT_KEYS) - {"belt_id"})
    description = BeltDescription.from_mapping({**desc, "belt_id": belt_id}, error=ConfigError)
    rubber = _table(d.get("rubber"), f"{name}.rubber", {"law", "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"})
    constants = [k for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s") if k in rubber]
    if constants and "law" in rubber:
        raise ConfigError(f"{name}.rubber: give a law or constants, not both")
    if constants:
        if len(constants) != 3:
            raise ConfigError(f"{name}.rubber: give all of E_m1_MPa, E_m2_MPa, eta_m_MPa_s")
        solid = StandardLinearSolid(*(_number(rubber[k], f"{name}.rubber.{k}", positive=True)
                                      for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")))
        law = None
    else:
        law, solid = rubber.get("law", "refit"), None
        if law not in ("refit", "printed"):
            raise ConfigError(f"{name}.rubber.law must be refit or printed, got {law!r}")
    noise_d = _table(d.get("noise"), f"{name}.noise", {"tension_N", "displacement_mm", "temperature_C"})
    noise = Noise(**{k: _number(v, f"{name}.noise.{k}", low=0.0) for k, v in noise_d.items()})
    sched_d = _table(d.get("schedule"), f"{name}.schedule", set(_SCHEDULE_KEYS))
    schedule = {
        key: Schedule.parse(sched_d.get(key, _SCHEDULE_DEFAULTS[key]), f"{name}.schedule.{key}", start_ns)
        for key in _SCHEDULE_KEYS
    }
    degumming = None
    if d.get("degumming") is not None:
        g = _table(d["degumming"], f"{name}.degumming", {"onset", "rate_per_day", "max", "dissipation_gain"})
        degumming = Degumming(
            _parse_time(g.get("onset", 0.0), start_ns, f"{name}.degumming.onset"),
            _number(g.get("rate_per_day", 0.005), f"{name}.degumming.rate_per_day", low=0.0),
            _number(g.get("max", 0.95), f"{name}.degumming.max", low=0.0, high=0.95),
            _number(g.get("dissipation_gain", 1.0), f"{name}.degumming.dissipation_gain", low=0.0),
        )
    faults_d = d.get("faults", [])
    if not isinstance(faults_d, list):
        raise ConfigError(f"{name}.faults: expected a list of [[belts.faults]] tables")
    faults = tuple(_fault(f, f"{name}.faults[{i}]", start_ns) for i, f in enumerate(faults_d))
    return BeltScenario(belt_id, description, law, solid, schedule, noise, degumming, faults)


def _fault(data, name: str, start_ns: int) -> Fault:
    if not isinstance(data, Mapping) or data.get("kind") not in FAULT_KINDS:
        raise ConfigError(f"{name}.kind must be one of {', '.join(FAULT_KINDS)}")
    kind = data["kind"]
    d = _table(data, name, {"kind", "start", "duration", "channel", *FAULT_KINDS[kind]})
    start = _parse_time(d.get("start", 0.0), start_ns, f"{name}.start")
    duration = parse_duration(d["duration"], f"{name}.duration") if "duration" in d else math.inf
    default_channel = {"gain": "tension", "jitter": "both", "dropout": "both"}.get(kind, "tension")
    channel = d.get("channel", default_channel)
    if channel not in _FAULT_CHANNELS:
        raise ConfigError(f"{name}.channel must be one of {', '.join(_FAULT_CHANNELS)}")
    if kind == "gain" and channel != "tension":
        raise ConfigError(f"{name}: a gain error applies to the tension channel")
    if kind == "jitter" and channel != "both":
        raise ConfigError(f"{name}: timestamp jitter applies to the logger's clock: channel must be 'both'")
    if channel == "temperature" and kind not in _TEMPERATURE_FAULTS:
        raise ConfigError(f"{name}: a {kind} fault does not apply to temperature (use one of {', '.join(_TEMPERATURE_FAULTS)})")
    params = {}
    for key in FAULT_KINDS[kind]:
        if key in d:
            params[key] = _number(d[key], f"{name}.{key}")
    required = {"gain": ("gain",), "noise": ("std",), "spikes": ("magnitude",), "nan": ("fraction",), "jitter": ("std_s",)}
    for key in required.get(kind, ()):
        if key not in params:
            raise ConfigError(f"{name}: {kind} needs {key}")
    if kind == "clip" and not params:
        raise ConfigError(f"{name}: clip needs high and/or low")
    if kind == "nan" and not 0 <= params["fraction"] <= 1:
        raise ConfigError(f"{name}.fraction must lie in [0, 1]")
    for key in ("std", "std_s", "rate_per_min", "magnitude"):
        if key in params and params[key] < 0:
            raise ConfigError(f"{name}.{key} must be >= 0")
    return Fault(kind, start, duration, channel, tuple(sorted(params.items())))


# -- simulation ---------------------------------------------------------------------------------
@dataclass
class _Burst:
    """Samples of one logged interval of one belt, true and measured."""

    t_s: np.ndarray  # s from scenario start, true sampling instants
    displacement: np.ndarray
    tension: np.ndarray
    present: dict  # channel -> bool mask of logged samples
    stamp_offset_s: np.ndarray  # jitter of logged timestamps
    truth: list


def _simulate_piece(scenario: Scenario, belt: BeltScenario, belt_index: int, burst: int, t0: float, t1: float,
                    law: CombinedLaw | None, carry: tuple | None, extra_sample: bool):
    """Simulate samples in ``[t0, t1)`` of one belt.

    ``carry`` is ``(state, phase)`` at ``t0`` (``None``: start relaxed at the offset, phase 0).
    With ``extra_sample`` one more sample is simulated at ``t1`` to hand the state and phase
    over to the next piece; it is not returned.
    """
    fs = scenario.recording.sample_rate_Hz
    n_own = int(math.floor((t1 - t0) * fs + 1e-9))
    n = n_own + (1 if extra_sample else 0)
    if n < 2:
        return None, carry
    t = t0 + np.arange(n) / fs
    # simulation steps: at most truth_step_s, and at every schedule step
    cuts = set(range(0, n, max(int(round(scenario.truth_step_s * fs)), 1)))
    for sched in belt.schedule.values():
        for ts in sched.step_times():
            if t0 < ts < t1:
                cuts.add(int(math.ceil((ts - t0) * fs - 1e-9)))
    cuts = sorted(c for c in cuts if c < n - 1) + [n - 1]
    x = np.empty(n)
    force = np.empty(n)
    state, phase = carry if carry is not None else (None, 0.0)
    truth = []

    def at(var: str, when: float) -> float:
        return belt.schedule[var].value(when, burst, scenario.start_ns, _schedule_key(scenario.seed, belt_index, var))

    for a, b in zip(cuts[:-1], cuts[1:]):
        ta, tb = float(t[a]), float(t[b])
        # the step's truth covers [ta, tb); the last one owned runs to the end of the piece
        t_end = t0 + n_own / fs if b >= n_own else tb
        M, f, x0 = at("amplitude_mm", ta), at("frequency_Hz", ta), at("offset_mm", ta)
        mid = 0.5 * (ta + t_end)
        T = at("temperature_C", mid)
        if not (M > 0 and f > 0):
            raise ConfigError(f"belt {belt.belt_id}: amplitude and frequency must be > 0 (got M={M}, f={f})")
        if law is not None:
            prediction = law.predict(M, f, T)
            try:
                rubber = prediction.rubber()
            except ValueError:
                raise ConfigError(f"belt {belt.belt_id}: the law gives no valid rubber at M={M}, f={f}, T={T}") from None
            extrapolated = bool(np.asarray(prediction.extrapolated))
        else:
            rubber, extrapolated = belt.rubber, False
        d = float(belt.degumming.fraction(mid)) if belt.degumming is not None else 0.0
        if d > 0:
            rubber = belt.degumming.apply(rubber, d)
        model = belt.description.belt(rubber)
        seg_t = t[a : b + 1]
        omega = 2 * np.pi * f
        ph = phase + omega * (seg_t - ta)
        xs = x0 + M * np.sin(ph)
        vs = M * omega * np.cos(ph)
        if state is None:
            state = SimulationState.relaxed(model, xs[0])
        sim = simulate_force(model, seg_t, xs, vs, state)
        state = sim.final_state
        x[a : b + 1] = xs
        force[a : b + 1] = sim.force_N
        phase = float(ph[-1])
        if a < n_own:
            truth.append({
                "t_start_s": ta, "t_end_s": t_end,
                "burst": burst, "amplitude_mm": M, "frequency_Hz": f, "offset_mm": x0, "temperature_C": T,
                "E_m1_MPa": rubber.E_m1_MPa, "E_m2_MPa": rubber.E_m2_MPa, "eta_m_MPa_s": rubber.eta_m_MPa_s,
                "relaxed_MPa": rubber.q0, "storage_MPa": float(rubber.storage_modulus(omega)),
                "loss_MPa": float(rubber.loss_modulus(omega)), "tan_delta": float(rubber.loss_factor(omega)),
                "stiffness_loss": d, "law_extrapolated": extrapolated,
            })
    own = slice(0, n_own)
    return _Burst(t[own], x[own], force[own], {}, np.zeros(n_own), truth), (state, phase)


def _apply_faults(burst: _Burst, belt: BeltScenario, rng: np.random.Generator, fs: float, stuck: dict) -> np.ndarray:
    """Measurement: noise and faults on the true signals; returns the gain error per sample.

    ``stuck`` holds the value of each ``stuck`` fault (by fault number and channel) once taken,
    so that it stays the same in every burst and piece the fault spans.
    """
    t = burst.t_s
    n = t.size
    gain = np.zeros(n)
    for fault in belt.faults:
        if fault.kind == "gain":
            gain += np.where(fault.active(t), fault.param("gain"), 0.0)
    burst.tension = burst.tension * (1.0 + gain)
    burst.tension = burst.tension + rng.normal(0.0, belt.noise.tension_N, n) if belt.noise.tension_N else burst.tension
    burst.displacement = (burst.displacement + rng.normal(0.0, belt.noise.displacement_mm, n)
                          if belt.noise.displacement_mm else burst.displacement)
    present = {"tension": np.ones(n, bool), "displacement": np.ones(n, bool)}
    signals = {"tension": burst.tension, "displacement": burst.displacement}
    for number, fault in enumerate(belt.faults):
        if fault.kind == "gain" or fault.channel == "temperature":
            continue
        active = fault.active(t)
        if not np.any(active):
            continue
        if fault.kind == "jitter":
            burst.stamp_offset_s = np.where(active, rng.normal(0.0, fault.param("std_s"), n), burst.stamp_offset_s)
            continue
        for channel in ("tension", "displacement"):
            if not fault.applies_to(channel):
                continue
            y = signals[channel]
            if fault.kind == "noise":
                y[active] += rng.normal(0.0, fault.param("std"), int(active.sum()))
            elif fault.kind == "dropout":
                present[channel] &= ~active
            elif fault.kind == "clip":
                high, low = fault.param("high", math.inf), fault.param("low", -math.inf)
                y[active] = np.clip(y[active], low, high)
            elif fault.kind == "stuck":
                value = stuck.setdefault((number, channel), y[int(np.flatnonzero(active)[0])])
                y[active] = value
            elif fault.kind == "spikes":
                expected = fault.param("rate_per_min", 1.0) * active.sum() / fs / 60.0
                count = min(int(rng.poisson(expected)), int(active.sum()))
                where = rng.choice(np.flatnonzero(active), size=count, replace=False)
                y[where] += fault.param("magnitude") * rng.choice([-1.0, 1.0], size=count)
            elif fault.kind == "nan":
                hit = active & (rng.random(n) < fault.param("fraction"))
                y[hit] = np.nan
    burst.present = present
    return gain


class _McapOut:
    """The simulated logger's MCAP writer."""

    def __init__(self, path: Path, scenario: Scenario):
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        self.file = open(path, "wb")
        fmt = scenario.recording
        self.writer = Writer(self.file, chunk_size=fmt.chunk_bytes, compression=compression[fmt.compression])
        self.writer.start(profile="", library="belt-monitor simulate")
        shape = {"scalar": "belt.Scalar", "block": "belt.Block", "packed": "belt.PackedBlock"}[fmt.message]
        self.data_schema = self.writer.register_schema(shape, "jsonschema", SCHEMAS[shape])
        self.scalar_schema = self.writer.register_schema("belt.Scalar", "jsonschema", SCHEMAS["belt.Scalar"])
        self.channels = {}
        for belt in scenario.belts:
            self.writer.add_metadata("belt", belt.description.to_strings())
            for channel in ("tension", "displacement"):
                self.channels[belt.belt_id, channel] = self.writer.register_channel(
                    f"/belt/{belt.belt_id}/{channel}", "json", self.data_schema)
            self.channels[belt.belt_id, "temperature"] = self.writer.register_channel(
                f"/belt/{belt.belt_id}/temperature", "json", self.scalar_schema)
        for topic in fmt.extra_topics:
            self.channels[None, topic] = self.writer.register_channel(topic, "json", self.scalar_schema)

    def close(self) -> None:
        self.writer.finish()
        self.file.close()


def _messages(burst: _Burst, belt_id: str, scenario: Scenario, channels: dict, temperature: tuple) -> list:
    """``(log_time_ns, channel_id, payload)`` of one burst of one belt."""
    fmt = scenario.recording
    fs = fmt.sample_rate_Hz
    start_ns = scenario.start_ns
    stamps = start_ns + np.round((burst.t_s + burst.stamp_offset_s) * _NS).astype(np.int64)
    out = []
    for channel, values in (("tension", burst.tension), ("displacement", burst.displacement)):
        cid = channels[belt_id, channel]
        present = burst.present[channel]
        if fmt.message == "scalar":
            for i in np.flatnonzero(present):
                t = int(stamps[i])
                out.append((t, cid, encode_scalar(t, float(values[i]))))
            continue
        size = fmt.block_samples
        index = np.arange(values.size)
        # blocks: at most `size` samples, cut at multiples of `size` and where samples are missing
        before = np.concatenate([[False], present[:-1]])
        after = np.concatenate([present[1:], [False]])
        starts = np.flatnonzero(present & (~before | (index % size == 0)))
        run_ends = np.flatnonzero(present & ~after) + 1
        ends = np.minimum(run_ends[np.searchsorted(run_ends, starts, side="right")], (starts // size + 1) * size)
        for a, b in zip(starts.tolist(), ends.tolist()):
            t = int(stamps[a])
            chunk = values[a:b]
            payload = encode_packed(t, fs, chunk, fmt.dtype) if fmt.message == "packed" else encode_block(t, fs, chunk)
            out.append((t, cid, payload))
    temp_times, temp_values = temperature
    cid = channels[belt_id, "temperature"]
    for t_s, value in zip(temp_times, temp_values):
        t = start_ns + int(round(t_s * _NS))
        out.append((t, cid, encode_scalar(t, float(value))))
    return out


def _extra_topic_messages(scenario: Scenario, channels: dict, t0: float, t1: float) -> list:
    """``(log_time_ns, channel_id, payload)`` of the unrelated topics in ``[t0, t1)``: the
    logger's own, written once whatever the number of belts, at the temperature's instants."""
    out = []
    for t_s in _slow_sample_times(scenario, t0, t1):
        t = scenario.start_ns + int(round(t_s * _NS))
        out.extend((t, channels[None, topic], encode_scalar(t, 1.0)) for topic in scenario.recording.extra_topics)
    return out


def truth_path_for(recording_path: str | Path) -> Path:
    """Where :func:`write_scenario` puts the truth of a recording: ``<stem>.truth.parquet``."""
    path = Path(recording_path)
    return path.with_name(f"{path.stem}.truth.parquet")


def write_scenario(scenario: Scenario, out_path: str | Path) -> tuple[Path, Path]:
    """Simulate a scenario; write the recording and its truth.

    Parameters
    ----------
    scenario : Scenario
    out_path : path
        The MCAP file to write; the truth goes to ``<stem>.truth.parquet`` beside it. Both are
        written under temporary names and renamed when complete.

    Returns
    -------
    (recording path, truth path)
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    truth_path = truth_path_for(out_path)
    partial = out_path.with_name(f".{out_path.name}.partial-{os.getpid()}")
    truth_partial = truth_path.with_name(f".{truth_path.name}.partial-{os.getpid()}")
    fs = scenario.recording.sample_rate_Hz
    laws = {source: CombinedLaw.from_paper(source) for source in {b.rubber_law for b in scenario.belts} if source}
    rows = []
    out = None
    try:
        out = _McapOut(partial, scenario)
        continuous = scenario.logging.mode == "continuous"
        stuck = {b.belt_id: {} for b in scenario.belts}  # values of stuck faults, kept across bursts
        for burst_index, t0, t1 in scenario.intervals():
            carries = {b.belt_id: None for b in scenario.belts}
            pieces = _pieces(scenario, t0, t1)
            for piece_index, (p0, p1) in enumerate(pieces):
                extra = continuous and piece_index < len(pieces) - 1
                messages = []
                for belt_index, belt in enumerate(scenario.belts):
                    burst, carries[belt.belt_id] = _simulate_piece(
                        scenario, belt, belt_index, burst_index, p0, p1, laws.get(belt.rubber_law),
                        carries[belt.belt_id], extra)
                    if burst is None:
                        continue
                    rng = np.random.default_rng(_measurement_key(scenario.seed, belt_index, burst_index, piece_index))
                    gain = _apply_faults(burst, belt, rng, fs, stuck[belt.belt_id])
                    temperature = _temperature_samples(scenario, belt, belt_index, burst_index, p0, p1, rng,
                                                       stuck[belt.belt_id])
                    messages.extend(_messages(burst, belt.belt_id, scenario, out.channels, temperature))
                    rows.extend(_truth_rows(burst, belt, gain, scenario))
                messages.extend(_extra_topic_messages(scenario, out.channels, p0, p1))
                messages.sort(key=lambda m: m[0])
                add = out.writer.add_message
                for t, cid, payload in messages:
                    add(cid, t, payload, t)
        out.close()
        out = None
        truth = _truth_frame(rows, scenario)
        truth.to_parquet(truth_partial, index=False)
        os.replace(partial, out_path)
        os.replace(truth_partial, truth_path)
    except BaseException:
        if out is not None:
            out.file.close()
        partial.unlink(missing_ok=True)
        truth_partial.unlink(missing_ok=True)
        raise
    return out_path, truth_path


#: Longest piece of a continuous recording simulated at once (s).
_PIECE_S = 3600.0


def _pieces(scenario: Scenario, t0: float, t1: float) -> list[tuple[float, float]]:
    """Continuous logging is simulated an hour at a time (state carried); a burst at once."""
    if scenario.logging.mode != "continuous":
        return [(t0, t1)]
    fs = scenario.recording.sample_rate_Hz
    step = round(_PIECE_S * fs) / fs
    edges = [t0 + k * step for k in range(int(math.ceil((t1 - t0) / step - 1e-9)))] + [t1]
    return list(zip(edges[:-1], edges[1:]))


def _slow_sample_times(scenario: Scenario, t0: float, t1: float) -> np.ndarray:
    """Times (s from start) in ``[t0, t1)`` of the slow topics: every ``temperature_every_s``."""
    every = scenario.recording.temperature_every_s
    return np.arange(math.ceil(t0 / every - 1e-9) * every, t1, every)


def _temperature_samples(scenario, belt, belt_index, burst_index, t0, t1, rng, stuck: dict):
    times = _slow_sample_times(scenario, t0, t1)
    key = _schedule_key(scenario.seed, belt_index, "temperature_C")
    sched = belt.schedule["temperature_C"]
    values = np.array([sched.value(ts, burst_index, scenario.start_ns, key) for ts in times])
    if belt.noise.temperature_C and values.size:
        values = values + rng.normal(0.0, belt.noise.temperature_C, values.size)
    keep = np.ones(times.size, bool)
    for number, fault in enumerate(belt.faults):
        if fault.channel != "temperature":
            continue
        active = fault.active(times)
        if fault.kind == "dropout":
            keep &= ~active
        elif fault.kind == "noise":
            values[active] += rng.normal(0.0, fault.param("std"), int(active.sum()))
        elif fault.kind == "stuck" and np.any(active):
            values[active] = stuck.setdefault((number, "temperature"), values[np.flatnonzero(active)[0]])
        elif fault.kind == "nan":
            values[active & (rng.random(times.size) < fault.param("fraction"))] = np.nan
    return times[keep], values[keep]


def _truth_rows(burst: _Burst, belt: BeltScenario, gain: np.ndarray, scenario: Scenario) -> list:
    rows = []
    for row in burst.truth:
        a, b = row["t_start_s"], row["t_end_s"]
        mid = 0.5 * (a + b)
        active = sorted({f.kind for f in belt.faults if f.start_s < b and f.end_s > a})
        g = sum(f.param("gain") for f in belt.faults if f.kind == "gain" and f.start_s <= mid < f.end_s)
        rows.append({**row, "belt_id": belt.belt_id, "gain_error": float(g), "faults": ",".join(active)})
    return rows


def _truth_frame(rows: list, scenario: Scenario) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    if frame.empty:
        raise ConfigError("the scenario logs nothing (no burst long enough for two samples)")
    frame = frame.sort_values(["belt_id", "t_start_s"], kind="stable")
    to_time = lambda s: pd.to_datetime(scenario.start_ns + np.round(np.asarray(s) * _NS).astype(np.int64), unit="ns", utc=True)
    out = pd.DataFrame({
        "time": to_time(0.5 * (frame["t_start_s"] + frame["t_end_s"])),
        "t_start": to_time(frame["t_start_s"]),
        "t_end": to_time(frame["t_end_s"]),
        "belt_id": frame["belt_id"].astype("string"),
        "burst": frame["burst"].astype("int64"),
    })
    for column in ("amplitude_mm", "frequency_Hz", "offset_mm", "temperature_C", "E_m1_MPa", "E_m2_MPa",
                   "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta", "stiffness_loss",
                   "gain_error"):
        out[column] = frame[column].to_numpy(dtype=np.float64)
    out["faults"] = frame["faults"].astype("string").to_numpy()
    out["law_extrapolated"] = frame["law_extrapolated"].astype(bool).to_numpy()
    return out.sort_values(["time", "belt_id"], kind="stable", ignore_index=True)
