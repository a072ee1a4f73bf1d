"""Sensor and calibration faults: the one vocabulary of the synthetic data, and its effect on samples.

A :class:`Fault` is a kind, a span ``[start_s, start_s + duration_s)`` (s from the scenario
start; the duration is infinite by default), a channel and the parameters of its kind
(:data:`FAULT_KINDS`). The same values describe the faults of the simulated recordings
(``[[belts.faults]]`` of a scenario, :mod:`monitor.datasets.scenario`) and of the window-level
belts (:class:`monitor.datasets.evaluation.EvaluationScenario`). Kinds and parameters:

``gain`` (``gain``)
    Measured tension ``(1 + gain)`` x true tension (a load-cell calibration error); tension only.
``noise`` (``std``, in the channel's unit)
    Extra white noise on top of the belt's own measurement noise.
``dropout`` (optional ``loss_probability``, ``gap_probability``)
    Samples not logged (a gap). Without parameters every sample in the span is lost. With either
    one the dropout is random, drawn once per burst it spans (continuous logging: per simulated
    hour): the burst is lost with ``loss_probability``, otherwise it has a gap covering a random
    20-50 % of it with ``gap_probability``; tension and displacement only.
``clip`` (``high`` and/or ``low``)
    Saturation.
``stuck``
    The first value measured at or after the start is repeated until the end, through every
    burst the fault spans (a flat line).
``spikes`` (``rate_per_min``, ``magnitude``)
    Isolated samples offset by +-``magnitude``, ``rate_per_min`` on average.
``nan`` (``fraction``)
    A fraction of the samples logged as NaN.
``jitter`` (``std_s``)
    Logged timestamps off by white noise (the samples themselves are taken on time); the
    logger's clock, so channel ``both``.

``channel`` is ``tension``, ``displacement``, ``both`` or ``temperature`` (``dropout``,
``noise``, ``stuck`` and ``nan`` only); the default is ``tension``, or ``both`` for ``dropout``
and ``jitter``. The recordings' simulator takes every kind (:func:`measure`,
:func:`apply_temperature_faults`); the window-level generator takes ``gain``, ``noise`` and
``dropout`` and applies each fault active at a burst's start to the whole burst.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from monitor.datasets.parsing import parse_duration, parse_time, read_number, read_table
from monitor.errors import ConfigError

__all__ = [
    "FAULT_KINDS", "FAULT_CHANNELS", "TEMPERATURE_FAULTS", "GAP_FRACTION",
    "Fault", "Measured", "measure", "apply_temperature_faults",
]

#: Fault kinds and their parameters (beyond start, duration, channel).
FAULT_KINDS: dict[str, tuple[str, ...]] = {
    "gain": ("gain",),
    "noise": ("std",),
    "dropout": ("loss_probability", "gap_probability"),
    "clip": ("high", "low"),
    "stuck": (),
    "spikes": ("rate_per_min", "magnitude"),
    "nan": ("fraction",),
    "jitter": ("std_s",),
}
#: Channels a fault may apply to.
FAULT_CHANNELS = ("tension", "displacement", "both", "temperature")
#: Kinds that apply to the temperature channel.
TEMPERATURE_FAULTS = ("dropout", "noise", "stuck", "nan")
#: Shortest and longest share of a burst covered by the gap of a random dropout.
GAP_FRACTION = (0.2, 0.5)
_DEFAULT_CHANNELS = {"gain": "tension", "jitter": "both", "dropout": "both"}
_REQUIRED = {"gain": ("gain",), "noise": ("std",), "spikes": ("magnitude",), "nan": ("fraction",), "jitter": ("std_s",)}
_PROBABILITIES = ("fraction", "loss_probability", "gap_probability")


@dataclass(frozen=True)
class Fault:
    """A sensor or calibration fault over ``[start_s, start_s + duration_s)`` (see the module docstring).

    Build with :meth:`of` (Python) or :meth:`from_mapping` (a scenario's table); both validate.

    Attributes
    ----------
    kind : str
        A key of :data:`FAULT_KINDS`.
    start_s, duration_s : float
        The span, s from the scenario start (``duration_s`` may be ``inf``).
    channel : str
        One of :data:`FAULT_CHANNELS`.
    params : tuple of (str, float)
        The kind's parameters given, sorted by name.
    """

    kind: str
    start_s: float
    duration_s: float
    channel: str
    params: tuple

    @classmethod
    def of(cls, kind: str, start_s: float = 0.0, duration_s: float = math.inf, channel: str | None = None,
           **params: float) -> "Fault":
        """A validated fault, e.g. ``Fault.of("gain", start_s=3 * DAY_S, gain=0.03)``.

        Raises
        ------
        ConfigError
            An unknown kind, channel or parameter, or a value out of range.
        """
        name = f"{kind} fault"
        if kind not in FAULT_KINDS:
            raise ConfigError(f"{name}: kind must be one of {', '.join(FAULT_KINDS)}")
        unknown = set(params) - set(FAULT_KINDS[kind])
        if unknown:
            raise ConfigError(f"{name}: unknown parameter(s) {', '.join(sorted(unknown))}; "
                              f"known: {', '.join(FAULT_KINDS[kind]) or 'none'}")
        start_s = read_number(start_s, f"{name}.start_s")
        if duration_s != math.inf:
            duration_s = read_number(duration_s, f"{name}.duration_s", low=0.0)
        return cls._validated(kind, start_s, duration_s, channel, params, name)

    @classmethod
    def from_mapping(cls, data, name: str = "fault", start_ns: int = 0) -> "Fault":
        """From a scenario's ``[[belts.faults]]`` table: ``kind``, ``start``, ``duration``, ``channel`` and parameters.

        ``start`` is a duration from the scenario start or an ISO-8601 time (``start_ns`` is the
        start, ns since the Unix epoch); without ``duration`` the fault lasts to the end.

        Raises
        ------
        ConfigError
        """
        if not isinstance(data, Mapping) or data.get("kind") not in FAULT_KINDS:
            raise ConfigError(f"{name}.kind must be one of {', '.join(FAULT_KINDS)}")
        kind = data["kind"]
        d = read_table(data, name, {"kind", "start", "duration", "channel", *FAULT_KINDS[kind]})
        start = parse_time(d.get("start", 0.0), start_ns, f"{name}.start")
        duration = parse_duration(d["duration"], f"{name}.duration") if "duration" in d else math.inf
        params = {key: d[key] for key in FAULT_KINDS[kind] if key in d}
        return cls._validated(kind, start, duration, d.get("channel"), params, name)

    @classmethod
    def _validated(cls, kind: str, start_s: float, duration_s: float, channel: str | None, params: Mapping,
                   name: str) -> "Fault":
        channel = _DEFAULT_CHANNELS.get(kind, "tension") if channel is None else channel
        if channel not in FAULT_CHANNELS:
            raise ConfigError(f"{name}.channel must be one of {', '.join(FAULT_CHANNELS)}")
        if kind == "gain" and channel != "tension":
            raise ConfigError(f"{name}: a gain error applies to the tension channel")
        if kind == "jitter" and channel != "both":
            raise ConfigError(f"{name}: timestamp jitter applies to the logger's clock: channel must be 'both'")
        if channel == "temperature" and kind not in TEMPERATURE_FAULTS:
            raise ConfigError(f"{name}: a {kind} fault does not apply to temperature "
                              f"(use one of {', '.join(TEMPERATURE_FAULTS)})")
        values = {key: read_number(params[key], f"{name}.{key}") for key in FAULT_KINDS[kind] if key in params}
        for key in _REQUIRED.get(kind, ()):
            if key not in values:
                raise ConfigError(f"{name}: {kind} needs {key}")
        if kind == "clip" and not values:
            raise ConfigError(f"{name}: clip needs high and/or low")
        for key in _PROBABILITIES:
            if key in values and not 0 <= values[key] <= 1:
                raise ConfigError(f"{name}.{key} must lie in [0, 1]")
        if kind == "dropout" and values and channel == "temperature":
            raise ConfigError(f"{name}: a random dropout applies to tension and displacement, not temperature")
        for key in ("std", "std_s", "rate_per_min", "magnitude"):
            if key in values and values[key] < 0:
                raise ConfigError(f"{name}.{key} must be >= 0")
        return cls(kind, start_s, duration_s, channel, tuple(sorted(values.items())))

    def param(self, name: str, default=None):
        """The value of parameter ``name``, or ``default`` when not given."""
        return dict(self.params).get(name, default)

    @property
    def end_s(self) -> float:
        """End of the span (s from the scenario start; ``inf`` for a fault lasting to the end)."""
        return self.start_s + self.duration_s

    @property
    def random_dropout(self) -> bool:
        """A dropout drawn per burst (``loss_probability`` or ``gap_probability`` given)."""
        return self.kind == "dropout" and bool(self.params)

    def active(self, t_s) -> np.ndarray:
        """Whether the fault is on at the times ``t_s`` (s from the scenario start)."""
        t = np.asarray(t_s, dtype=float)
        return (t >= self.start_s) & (t < self.end_s)

    def applies_to(self, channel: str) -> bool:
        """Whether the fault acts on ``channel`` (``both`` covers tension and displacement)."""
        return self.channel == channel or (self.channel == "both" and channel in ("tension", "displacement"))

    def draw_dropout(self, rng: np.random.Generator, n: float) -> tuple[bool, tuple[float, float] | None]:
        """One burst's draw of a random dropout over a burst of ``n`` samples.

        Returns
        -------
        lost : bool
            The whole burst is lost (nothing more is drawn).
        gap : (float, float) or None
            Otherwise, the samples ``[begin, end)`` not logged (positions from the burst's first
            sample), or ``None``.
        """
        if rng.uniform() < self.param("loss_probability", 0.0):
            return True, None
        if rng.uniform() < self.param("gap_probability", 0.0):
            length = rng.uniform(*GAP_FRACTION) * n
            begin = rng.uniform(0, n - length)
            return False, (begin, begin + length)
        return False, None


@dataclass
class Measured:
    """What the logger records of one piece of one belt.

    Attributes
    ----------
    tension_N, displacement_mm : ndarray
        Measured values at the sampling instants.
    present : dict
        ``{"tension" | "displacement": bool mask of the samples logged}``.
    stamp_offset_s : ndarray
        Error of each logged timestamp (jitter).
    gain : ndarray
        Gain error of the tension at each sample.
    """

    tension_N: np.ndarray
    displacement_mm: np.ndarray
    present: dict
    stamp_offset_s: np.ndarray
    gain: np.ndarray


def measure(faults: Sequence[Fault], t_s: np.ndarray, tension_N: np.ndarray, displacement_mm: np.ndarray,
            rng: np.random.Generator, sample_rate_Hz: float, stuck: dict, tension_noise_N: float = 0.0,
            displacement_noise_mm: float = 0.0) -> Measured:
    """Measurement of true signals: gain errors, white noise, then the other faults in turn.

    Parameters
    ----------
    faults : sequence of Fault
        All faults of the belt (temperature faults are skipped; see
        :func:`apply_temperature_faults`).
    t_s : ndarray
        Sampling instants, s from the scenario start.
    tension_N, displacement_mm : ndarray
        True signals (not changed).
    rng : Generator
        The piece's measurement stream (:func:`monitor.datasets.schedule.measurement_key`).
    sample_rate_Hz : float
    stuck : dict
        The value of each ``stuck`` fault (by fault number and channel) once taken, so that it
        stays the same in every burst and piece the fault spans; updated.
    tension_noise_N, displacement_noise_mm : float
        Standard deviations of the belt's own measurement noise.

    Returns
    -------
    Measured
    """
    t = t_s
    n = t.size
    gain = np.zeros(n)
    for fault in faults:
        if fault.kind == "gain":
            gain += np.where(fault.active(t), fault.param("gain"), 0.0)
    tension = tension_N * (1.0 + gain)
    tension = tension + rng.normal(0.0, tension_noise_N, n) if tension_noise_N else tension
    displacement = (displacement_mm + rng.normal(0.0, displacement_noise_mm, n)
                    if displacement_noise_mm else np.array(displacement_mm, dtype=float))
    stamp_offset = np.zeros(n)
    present = {"tension": np.ones(n, bool), "displacement": np.ones(n, bool)}
    signals = {"tension": tension, "displacement": displacement}
    for number, fault in enumerate(faults):
        if fault.kind == "gain" or fault.channel == "temperature":
            continue
        active = fault.active(t)
        if not np.any(active):
            continue
        if fault.kind == "jitter":
            stamp_offset = np.where(active, rng.normal(0.0, fault.param("std_s"), n), stamp_offset)
            continue
        if fault.random_dropout:
            active = _random_dropout(fault, active, rng)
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
                expected = fault.param("rate_per_min", 1.0) * active.sum() / sample_rate_Hz / 60.0
                count = min(int(rng.poisson(expected)), int(active.sum()))
                where = rng.choice(np.flatnonzero(active), size=count, replace=False)
                y[where] += fault.param("magnitude") * rng.choice([-1.0, 1.0], size=count)
            elif fault.kind == "nan":
                hit = active & (rng.random(n) < fault.param("fraction"))
                y[hit] = np.nan
    return Measured(tension, displacement, present, stamp_offset, gain)


def _random_dropout(fault: Fault, active: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The samples a random dropout removes from the active part of one piece."""
    where = np.flatnonzero(active)
    lost, gap = fault.draw_dropout(rng, where.size)
    if lost:
        return active
    out = np.zeros_like(active)
    if gap is not None:
        k = np.arange(where.size)
        out[where[(k >= gap[0]) & (k < gap[1])]] = True
    return out


def apply_temperature_faults(faults: Sequence[Fault], times_s: np.ndarray, values_C: np.ndarray,
                             rng: np.random.Generator, stuck: dict) -> tuple[np.ndarray, np.ndarray]:
    """The temperature faults on measured temperature samples (``values_C`` is changed in place).

    Parameters
    ----------
    faults : sequence of Fault
        All faults of the belt (numbered as for :func:`measure`); those on ``temperature`` act.
    times_s, values_C : ndarray
        Sample times (s from the scenario start) and measured values.
    rng : Generator
    stuck : dict
        As for :func:`measure`.

    Returns
    -------
    (times_s, values_C)
        The samples logged.
    """
    keep = np.ones(times_s.size, bool)
    for number, fault in enumerate(faults):
        if fault.channel != "temperature":
            continue
        active = fault.active(times_s)
        if fault.kind == "dropout":
            keep &= ~active
        elif fault.kind == "noise":
            values_C[active] += rng.normal(0.0, fault.param("std"), int(active.sum()))
        elif fault.kind == "stuck" and np.any(active):
            values_C[active] = stuck.setdefault((number, "temperature"), values_C[np.flatnonzero(active)[0]])
        elif fault.kind == "nan":
            values_C[active & (rng.random(times_s.size) < fault.param("fraction"))] = np.nan
    return times_s[keep], values_C[keep]
