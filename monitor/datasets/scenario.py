"""The scenario format: which belts run, how they are logged and what happens to them.

A :class:`Scenario` is parsed from TOML (:meth:`Scenario.from_toml`) or a mapping
(:meth:`Scenario.from_mapping`) and validated, every problem raised as
:class:`monitor.errors.ConfigError`; :func:`monitor.datasets.simulation.write_scenario`
simulates it into a recording in the format of docs/contract.md, with its truth beside it.

Format (TOML; durations are numbers of seconds or strings such as ``"30d"``, ``"2h"``,
``"90min"``, ``"45s"``; times are durations from ``start`` or ISO-8601 UTC)::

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

    [belts.degumming]            # the model of docs/physics.md §7 (monitor.datasets.degumming)
    onset = "10d"
    rate_per_day = 0.005         # the debonded fraction grows this fast ...
    max = 0.05                   # ... up to this (default: no limit below 0.95)
    dissipation_gain = 1.0       # g

    [[belts.faults]]
    kind = "gain"                # measured tension = (1 + gain) x true tension
    start = "10d"                # duration: default to the end
    gain = 0.03

Fault kinds (``gain``, ``noise``, ``dropout``, ``clip``, ``stuck``, ``spikes``, ``nan``,
``jitter``), their parameters and channels: :mod:`monitor.datasets.faults`. Schedules and the
random streams keyed by ``seed``: :mod:`monitor.datasets.schedule`.

Bounds, checked when the scenario is read, before anything is simulated or allocated:

* ``start`` and the end (``start + duration``) lie in the recording format's time range,
  1970-01-01 to 2100-01-01 UTC (:data:`monitor.iotools.recording.limits.MAX_TIME_NS`: message
  times are ns since the Unix epoch, and a reader refuses later ones);
* at most :data:`MAX_SAMPLES` samples (10^9: sample times of every belt's tension and
  displacement over the logged time; a year of continuous 20 Hz logging of one belt is
  6.3 x 10^8, some 5 GB of float32 channels before compression and an hour or more of
  simulation) and :data:`MAX_TRUTH_ROWS` rows of truth (2 x 10^6, about four years of
  continuous logging of one belt at one row a minute: the truth is held in memory, about 1 kB
  a row, until it is written). ``duration = 1e300`` or a century of continuous logging is
  refused with the estimate, in one line.

A discovered model (``model.json`` of ``discover``, :class:`monitor.discovery.model.DiscoveredModel`)
replaces every belt's rubber with :meth:`Scenario.with_model` (``belt-monitor simulate --model``):
each burst is then one run of the model (its base and its effects, at the burst's operating
points, :mod:`monitor.datasets.simulation`). A model describes runs, so it needs bursts
(``logging.mode = "bursts"``), and it holds no degumming.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import pandas as pd

from monitor.datasets.degumming import Degumming
from monitor.datasets.faults import Fault
from monitor.datasets.parsing import DAY_S, NS, deep_merge, parse_duration, read_number, read_table
from monitor.datasets.schedule import SCHEDULE_DEFAULTS, SCHEDULE_KEYS, Schedule
from monitor.discovery.model import DiscoveredModel
from monitor.errors import ConfigError
from monitor.iotools.config import read_toml
from monitor.iotools.recording.limits import MAX_TIME_NS, MIN_TIME_NS
from monitor.physics.description import BELT_KEYS, BeltDescription
from monitor.physics.model import StandardLinearSolid

__all__ = ["Scenario", "RecordingFormat", "Logging", "BeltScenario", "Noise", "MAX_SAMPLES", "MAX_TRUTH_ROWS",
           "logged_seconds"]

#: Most samples a scenario may simulate: sample times of every belt over the logged time (module notes).
MAX_SAMPLES = 1_000_000_000
#: Most rows of truth a scenario may produce (module notes).
MAX_TRUTH_ROWS = 2_000_000
#: Bytes of tension and displacement per sample time before compression, by message shape
#: (packed: base64 of the dtype; block: JSON numbers; scalar: a message per value).
_BYTES_PER_SAMPLE = {"packed": {"float32": 2 * 4 * 4 / 3, "float64": 2 * 8 * 4 / 3}, "block": 2 * 20, "scalar": 2 * 70}
_TIME_RANGE = "1970-01-01 to 2100-01-01 UTC, the recording format's time range"

_TOP_KEYS = {"name", "start", "duration", "seed", "recording", "logging", "belts", "truth_step_s"}


@dataclass(frozen=True)
class Noise:
    """White measurement noise (standard deviations)."""

    tension_N: float = 15.0
    displacement_mm: float = 0.002
    temperature_C: float = 0.05


@dataclass(frozen=True)
class BeltScenario:
    """One belt: description, rubber law or constants, schedules, noise, degumming, faults.

    Attributes
    ----------
    belt_id : str
    description : BeltDescription
    rubber_law : str or None
        ``refit`` or ``printed`` (the rubber follows that combined law), or ``None``.
    rubber : StandardLinearSolid or None
        Constant rubber, when no law is given.
    schedule : dict
        :class:`Schedule` by variable (:data:`monitor.datasets.schedule.SCHEDULE_KEYS`).
    noise : Noise
    degumming : Degumming or None
    faults : tuple of Fault
    model : DiscoveredModel or None
        A discovered model of a recording that replaces the rubber (:meth:`Scenario.with_model`).
    model_name : str
        How the truth names it (the model file).
    """

    belt_id: str
    description: BeltDescription
    rubber_law: str | None
    rubber: StandardLinearSolid | None
    schedule: dict
    noise: Noise
    degumming: Degumming | None
    faults: tuple
    model: DiscoveredModel | None = field(default=None, repr=False)
    model_name: str = ""


@dataclass(frozen=True)
class RecordingFormat:
    """How the simulated logger writes its file (the ``[recording]`` table)."""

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
        """Most samples in one block message."""
        return max(int(round(self.block_s * self.sample_rate_Hz)), 1)

    @property
    def shape(self) -> str:
        """Schema name of the belts' tension and displacement messages."""
        return {"scalar": "belt.Scalar", "block": "belt.Block", "packed": "belt.PackedBlock"}[self.message]


@dataclass(frozen=True)
class Logging:
    """When the logger records: ``continuous``, or bursts of ``burst_s`` every ``every_s``."""

    mode: str = "bursts"
    every_s: float = 3600.0
    burst_s: float = 300.0
    offset_s: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A simulated recording: belts, logging pattern, file format (see the module docstring).

    Build with :meth:`from_toml` or :meth:`from_mapping`; change with :meth:`with_overrides`.

    Attributes
    ----------
    name : str
    start_ns : int
        Start, ns since the Unix epoch.
    duration_s : float
    seed : int
    recording : RecordingFormat
    logging : Logging
    belts : tuple of BeltScenario
    truth_step_s : float
        Longest simulation step (one row of truth).
    source : dict
        The data it was built from.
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
        """Read a scenario file.

        Raises
        ------
        ConfigError
            The file is missing, not TOML or not a valid scenario (the message names the file).
        """
        path = Path(path)
        data = read_toml(path, "scenario")
        try:
            return cls.from_mapping(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    @classmethod
    def from_mapping(cls, data: Mapping) -> "Scenario":
        """Build and validate from plain data (the TOML structure).

        Raises
        ------
        ConfigError
        """
        data = read_table(data, "scenario", _TOP_KEYS)
        source = copy.deepcopy(data)
        try:
            start = pd.Timestamp(data.get("start", "2024-01-01T00:00:00Z"))
        except (ValueError, OverflowError):
            raise ConfigError(f"start: cannot read time {data.get('start')!r}") from None
        if start.tzinfo is None:
            start = start.tz_localize("UTC")
        if not MIN_TIME_NS / NS <= start.timestamp() < MAX_TIME_NS / NS:
            raise ConfigError(f"start {data.get('start')!r} is outside {_TIME_RANGE}")
        start_ns = int(start.value)
        duration = parse_duration(data.get("duration", "1h"), "duration")
        if duration <= 0:
            raise ConfigError("duration must be > 0")
        seed = data.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        recording = _recording(read_table(data.get("recording"), "recording", {
            "sample_rate_hz", "message", "dtype", "block_s", "compression", "chunk_kib", "temperature_every_s",
            "extra_topics"}))
        logging = _logging(read_table(data.get("logging"), "logging", {"mode", "every", "burst", "offset"}))
        belts_data = data.get("belts")
        if not isinstance(belts_data, list) or not belts_data:
            raise ConfigError("belts: give at least one [[belts]] table")
        belts = tuple(_belt(b, i, start_ns) for i, b in enumerate(belts_data))
        ids = [b.belt_id for b in belts]
        if len(set(ids)) != len(ids):
            raise ConfigError(f"belts: belt ids must be distinct, got {ids}")
        belt_topics = {f"/belt/{b}/{channel}" for b in ids for channel in ("tension", "displacement", "temperature")}
        if belt_topics & set(recording.extra_topics):
            raise ConfigError("recording.extra_topics must not repeat a belt's own topics")
        step = read_number(data.get("truth_step_s", 60.0), "truth_step_s", positive=True)
        _preflight(duration, recording, logging, len(belts), step)
        if start_ns + duration * NS > MAX_TIME_NS:
            raise ConfigError(f"start + duration ends after 2100-01-01: outside {_TIME_RANGE}")
        return cls(str(data.get("name", "scenario")), start_ns, duration, seed, recording, logging, belts, step, source)

    def with_overrides(self, overrides: Mapping) -> "Scenario":
        """A new scenario: this one's data updated by ``overrides`` (see :func:`deep_merge`)."""
        return Scenario.from_mapping(deep_merge(self.source, overrides))

    def with_model(self, model: DiscoveredModel, name: str = "") -> "Scenario":
        """This scenario with every belt's rubber replaced by a discovered model of a recording.

        Parameters
        ----------
        model : DiscoveredModel
        name : str
            How the truth names it (default: the model's base and effects).

        Raises
        ------
        InputDataError
            The model describes a sweep, not a recording.
        ConfigError
            The scenario logs continuously, or a belt degums (a model holds no degumming).
        """
        model.require("time", "a scenario's belt")
        if self.logging.mode != "bursts":
            raise ConfigError("a discovered model describes runs: simulate it with logging.mode = \"bursts\" "
                              "(each burst one run)")
        degumming = [b.belt_id for b in self.belts if b.degumming is not None]
        if degumming:
            raise ConfigError(f"belt(s) {', '.join(degumming)}: a discovered model holds no degumming; "
                              "drop [belts.degumming] to simulate the model")
        label = name or model.describe()
        belts = tuple(dataclasses.replace(b, model=model, model_name=label) for b in self.belts)
        return dataclasses.replace(self, belts=belts)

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


def logged_seconds(duration_s: float, logging: Logging) -> tuple[float, float]:
    """``(logged seconds, logged intervals)`` of a scenario, counted without listing them."""
    if logging.mode == "continuous":
        return duration_s, 1.0
    if duration_s <= logging.offset_s:
        return 0.0, 0.0
    bursts = math.ceil((duration_s - logging.offset_s) / logging.every_s)
    last = min(logging.burst_s, duration_s - logging.offset_s - (bursts - 1) * logging.every_s)
    return (bursts - 1) * logging.burst_s + last, float(bursts)


def _preflight(duration_s: float, recording: RecordingFormat, logging: Logging, belts: int, step_s: float) -> None:
    """Refuse a scenario beyond :data:`MAX_SAMPLES` or :data:`MAX_TRUTH_ROWS`, from an estimate
    made before anything is simulated."""
    logged, intervals = logged_seconds(duration_s, logging)
    samples = logged * recording.sample_rate_Hz * belts
    per_sample = _BYTES_PER_SAMPLE[recording.message]
    per_sample = per_sample[recording.dtype] if isinstance(per_sample, dict) else per_sample
    if samples > MAX_SAMPLES:
        raise ConfigError(
            f"the scenario logs {logged / DAY_S:.3g} days at {recording.sample_rate_Hz:g} Hz for {belts} belt(s): "
            f"{samples:.3g} samples (about {samples * per_sample / 1e9:.3g} GB of tension and displacement before "
            f"compression), more than the {MAX_SAMPLES:.0e} a scenario may simulate; shorten the duration, log in "
            "bursts or lower the sample rate")
    rows = (logged / step_s + intervals) * belts
    if rows > MAX_TRUTH_ROWS:
        raise ConfigError(
            f"the scenario's truth would have {rows:.3g} rows (one per {step_s:g} s of logged time and belt), more "
            f"than the {MAX_TRUTH_ROWS:.0e} held in memory; shorten the duration or raise truth_step_s")


def _recording(d: dict) -> RecordingFormat:
    fs = read_number(d.get("sample_rate_hz", 20.0), "recording.sample_rate_hz", positive=True)
    message = d.get("message", "packed")
    if message not in ("scalar", "block", "packed"):
        raise ConfigError(f"recording.message must be scalar, block or packed, got {message!r}")
    dtype = d.get("dtype", "float32")
    if dtype not in ("float32", "float64"):
        raise ConfigError(f"recording.dtype must be float32 or float64, got {dtype!r}")
    compression = d.get("compression", "zstd")
    if compression not in ("zstd", "lz4", "none"):
        raise ConfigError(f"recording.compression must be zstd, lz4 or none, got {compression!r}")
    chunk = read_number(d.get("chunk_kib", 1024), "recording.chunk_kib", positive=True)
    extra = d.get("extra_topics", [])
    if not isinstance(extra, list) or not all(isinstance(t, str) and t.startswith("/") for t in extra):
        raise ConfigError("recording.extra_topics must be a list of topic names starting with '/'")
    if len(set(extra)) != len(extra):
        raise ConfigError("recording.extra_topics must be distinct")
    return RecordingFormat(
        fs, message, dtype, read_number(d.get("block_s", 1.0), "recording.block_s", positive=True), compression,
        int(chunk * 1024),
        read_number(d.get("temperature_every_s", 60.0), "recording.temperature_every_s", positive=True),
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
    d = read_table(data, name, {"belt_id", "description", "rubber", "noise", "schedule", "degumming", "faults"})
    belt_id = d.get("belt_id")
    if not isinstance(belt_id, str) or not belt_id or "/" in belt_id:
        raise ConfigError(f"{name}.belt_id: a non-empty name without '/' is required")
    desc = read_table(d.get("description"), f"{name}.description", set(BELT_KEYS) - {"belt_id"})
    description = BeltDescription.from_mapping({**desc, "belt_id": belt_id}, error=ConfigError)
    rubber = read_table(d.get("rubber"), f"{name}.rubber", {"law", "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"})
    constants = [k for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s") if k in rubber]
    if constants and "law" in rubber:
        raise ConfigError(f"{name}.rubber: give a law or constants, not both")
    if constants:
        if len(constants) != 3:
            raise ConfigError(f"{name}.rubber: give all of E_m1_MPa, E_m2_MPa, eta_m_MPa_s")
        solid = StandardLinearSolid(*(read_number(rubber[k], f"{name}.rubber.{k}", positive=True)
                                      for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")))
        law = None
    else:
        law, solid = rubber.get("law", "refit"), None
        if law not in ("refit", "printed"):
            raise ConfigError(f"{name}.rubber.law must be refit or printed, got {law!r}")
    noise_d = read_table(d.get("noise"), f"{name}.noise", {"tension_N", "displacement_mm", "temperature_C"})
    noise = Noise(**{k: read_number(v, f"{name}.noise.{k}", low=0.0) for k, v in noise_d.items()})
    sched_d = read_table(d.get("schedule"), f"{name}.schedule", set(SCHEDULE_KEYS))
    schedule = {
        key: Schedule.parse(sched_d.get(key, SCHEDULE_DEFAULTS[key]), f"{name}.schedule.{key}", start_ns)
        for key in SCHEDULE_KEYS
    }
    degumming = None
    if d.get("degumming") is not None:
        degumming = Degumming.from_mapping(d["degumming"], f"{name}.degumming", start_ns)
    faults_d = d.get("faults", [])
    if not isinstance(faults_d, list):
        raise ConfigError(f"{name}.faults: expected a list of [[belts.faults]] tables")
    faults = tuple(Fault.from_mapping(f, f"{name}.faults[{i}]", start_ns) for i, f in enumerate(faults_d))
    return BeltScenario(belt_id, description, law, solid, schedule, noise, degumming, faults)
