"""The inputs of the discovery workflow, as small immutable values.

Two kinds of data are supported (docs/contract.md, ``discover``):

* :class:`TimeSeriesRecord` - time-domain force and displacement of one belt, in one or
  several runs (a run is a stretch of uniformly sampled data with one unknown initial state);
* :class:`SweepRecord` - storage and loss modulus over frequency and temperature (a DMA sweep).

Units: time s, displacement mm, force N, temperature degC, frequency Hz, moduli MPa.
"""
from __future__ import annotations

from dataclasses import InitVar, dataclass, field
from functools import cached_property

import numpy as np

from monitor.errors import InputDataError
from monitor.physics.description import BeltDescription

__all__ = ["Run", "TimeSeriesRecord", "SweepRecord", "TIME_JITTER_FRACTION", "TEMPERATURE_LEVEL_C", "level_index",
           "count_levels"]

#: Largest deviation of a sample time from a uniform grid taken as timestamp jitter, as a
#: fraction of the step (beyond half the resolution the times were printed to).
TIME_JITTER_FRACTION = 0.005
#: Temperatures closer than this (degC) belong to one level (a controlled chamber holds a set
#: point to about +-0.5 degC).
TEMPERATURE_LEVEL_C = 1.5


def level_index(values, tolerance: float) -> np.ndarray:
    """Index of each value's level, in increasing order: sorted values more than ``tolerance``
    apart start a new level."""
    values = np.asarray(values, dtype=float)
    order = np.argsort(values, kind="stable")
    level = np.zeros(values.size, dtype=int)
    level[order] = np.concatenate([[0], np.cumsum(np.diff(values[order]) > tolerance)])
    return level


def count_levels(values, tolerance: float) -> int:
    """Number of levels of ``values`` (:func:`level_index`)."""
    return int(level_index(values, tolerance).max() + 1) if np.size(values) else 0


def _vector(values, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise InputDataError(f"{name} must be one-dimensional")
    array = array.copy()
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Run:
    """One uniformly sampled stretch of a recording.

    Parameters
    ----------
    run_id : str
    t_s : array, (n,)
        Sample times, increasing and uniformly spaced up to jitter: each may deviate from the
        least-squares uniform grid by :data:`TIME_JITTER_FRACTION` of the step plus half of
        ``time_resolution_s``. They are replaced by that grid, ``t0 + k h``.
    displacement_mm, force_N : array, (n,)
    temperature_C : array (n,) or None
        Belt temperature at each sample, when measured.
    time_resolution_s : float, init only
        Resolution the times were written with (0.1 ms for ``12.3456``), when known.
    """

    run_id: str
    t_s: np.ndarray
    displacement_mm: np.ndarray
    force_N: np.ndarray
    temperature_C: np.ndarray | None = None
    time_resolution_s: InitVar[float] = 0.0

    def __post_init__(self, time_resolution_s: float) -> None:
        object.__setattr__(self, "run_id", str(self.run_id))
        object.__setattr__(self, "t_s", _vector(self.t_s, "t_s"))
        object.__setattr__(self, "displacement_mm", _vector(self.displacement_mm, "displacement_mm"))
        object.__setattr__(self, "force_N", _vector(self.force_N, "force_N"))
        if self.temperature_C is not None:
            object.__setattr__(self, "temperature_C", _vector(self.temperature_C, "temperature_C"))
        n = self.t_s.size
        shapes = [self.displacement_mm.size, self.force_N.size]
        if self.temperature_C is not None:
            shapes.append(self.temperature_C.size)
        if any(s != n for s in shapes):
            raise InputDataError(f"run {self.run_id!r}: time, displacement, force and temperature differ in length")
        if n < 16:
            raise InputDataError(f"run {self.run_id!r}: {n} samples are too few (need at least 16)")
        arrays = [self.t_s, self.displacement_mm, self.force_N]
        if self.temperature_C is not None:
            arrays.append(self.temperature_C)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise InputDataError(f"run {self.run_id!r}: samples contain NaN or infinite values")
        object.__setattr__(self, "t_s", _vector(self._uniform_times(time_resolution_s), "t_s"))

    def _uniform_times(self, time_resolution_s: float) -> np.ndarray:
        """The least-squares grid ``t0 + k h`` of the sample times, if they lie on it up to jitter."""
        t = self.t_s
        if not np.all(np.diff(t) > 0):
            raise InputDataError(f"run {self.run_id!r}: sample times must increase")
        k = np.arange(t.size, dtype=float)
        h, t0 = np.polyfit(k - k.mean(), t, 1)
        grid = t0 + h * (k - k.mean())
        deviation = float(np.max(np.abs(t - grid)))
        allowed = TIME_JITTER_FRACTION * h + 0.5 * time_resolution_s
        if deviation > allowed:
            raise InputDataError(
                f"run {self.run_id!r}: sample times are not uniform: one lies {deviation:.3g} s off the grid of step "
                f"{h:.6g} s (jitter allowed: {allowed:.2g} s)"
            )
        return grid

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def sample_rate_Hz(self) -> float:
        return float((self.t_s.size - 1) / (self.t_s[-1] - self.t_s[0]))


@dataclass(frozen=True)
class TimeSeriesRecord:
    """Force and displacement of one belt, in one or more runs.

    Parameters
    ----------
    runs : tuple of Run
        In time order; run ids are unique.
    belt : BeltDescription
        Geometry and cords (default: the ST1600 specimen).
    source : str
        Where the data came from (for the report).
    """

    runs: tuple[Run, ...]
    belt: BeltDescription = field(default_factory=BeltDescription)
    source: str = ""

    def __post_init__(self) -> None:
        runs = tuple(self.runs)
        if not runs:
            raise InputDataError("the recording holds no run")
        ids = [r.run_id for r in runs]
        if len(set(ids)) != len(ids):
            raise InputDataError("run ids must be unique")
        object.__setattr__(self, "runs", tuple(sorted(runs, key=lambda r: r.t_s[0])))

    @property
    def has_temperature(self) -> bool:
        return all(r.temperature_C is not None for r in self.runs)


@dataclass(frozen=True)
class SweepRecord:
    """Storage and loss modulus measured over frequency and temperature.

    Parameters
    ----------
    frequency_Hz, temperature_C, storage_MPa, loss_MPa : array, (n,)
    amplitude_mm : array (n,) or None
    source : str
    """

    frequency_Hz: np.ndarray
    temperature_C: np.ndarray
    storage_MPa: np.ndarray
    loss_MPa: np.ndarray
    amplitude_mm: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        names = ["frequency_Hz", "temperature_C", "storage_MPa", "loss_MPa"]
        if self.amplitude_mm is not None:
            names.append("amplitude_mm")
        for name in names:
            object.__setattr__(self, name, _vector(getattr(self, name), name))
        n = self.frequency_Hz.size
        if any(getattr(self, name).size != n for name in names):
            raise InputDataError("sweep columns differ in length")
        if n < 6:
            raise InputDataError(f"a sweep needs at least 6 points, got {n}")
        for name in names:
            if not np.all(np.isfinite(getattr(self, name))):
                raise InputDataError(f"sweep column {name} holds NaN or infinite values")
        for name in ("frequency_Hz", "storage_MPa", "loss_MPa"):
            bad = int(np.sum(getattr(self, name) <= 0))
            if bad:
                raise InputDataError(f"sweep column {name} must be positive ({bad} points are not)")
        if self.amplitude_mm is not None and np.any(self.amplitude_mm <= 0):
            raise InputDataError("sweep column amplitude_mm must be positive")

    def __len__(self) -> int:
        return int(self.frequency_Hz.size)

    @cached_property
    def temperature_level(self) -> np.ndarray:
        """Index of each point's temperature level, in increasing temperature (points within
        :data:`TEMPERATURE_LEVEL_C` of the next are one level)."""
        level = level_index(self.temperature_C, TEMPERATURE_LEVEL_C)
        level.setflags(write=False)
        return level

    @cached_property
    def n_levels(self) -> int:
        return int(self.temperature_level.max() + 1)

    @cached_property
    def temperatures_C(self) -> np.ndarray:
        """Mean temperature of each level."""
        means = np.array([self.temperature_C[self.temperature_level == k].mean() for k in range(self.n_levels)])
        means.setflags(write=False)
        return means
