"""The runs of a recording, prepared for the time-domain model (:mod:`monitor.discovery.timedomain`).

:class:`TimeProblem` takes a :class:`~monitor.discovery.data.TimeSeriesRecord` apart into
:class:`RunData`: per run (or time block of a single run), the samples, the dominant load
cycle of the displacement (frequency and amplitude), and a cubic spline of the run's
displacement for a delayed drive. A run whose displacement shows no load cycle
(:func:`cycle_threshold`) is left out with its reason. The problem also defines the held-out
groups (one run each) and memoises what every fit asks for again and again: delayed
kinematics, unit Maxwell-branch stresses and the initial-state bases.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

import numpy as np
from scipy.interpolate import CubicSpline

from monitor.discovery.data import Run, TimeSeriesRecord
from monitor.discovery.evidence import time_gap_metric
from monitor.discovery.viscoelastic import BranchDrive
from monitor.errors import InputDataError
from monitor.physics.fourier import estimate_frequency, fit_harmonic
from monitor.physics.inversion import SIGNIFICANCE

__all__ = ["RunData", "TimeProblem", "Drive", "ArrayMemo", "cycle_threshold", "REFERENCE_KEYS", "MEMO_BYTES"]

#: Reference values of a recording that effects' parameters are relative to.
REFERENCE_KEYS = ("reference_temperature_C", "reference_amplitude_mm", "time_span_s")

#: Memory for the columns a problem memoises (:class:`ArrayMemo`): 64 MiB, some 8 million
#: values; a day of 24 ten-minute bursts at 20 Hz (288,000 samples) keeps about 30 columns of
#: every run, a million samples about 8 (docs/benchmarks.md, "Discovery": memory and speed).
MEMO_BYTES = 64 * 2**20
#: A recording of a single run is cut into up to this many time blocks of whole cycles ...
_BLOCKS_OF_A_SINGLE_RUN = 4
#: ... of at least this many cycles each.
_CYCLES_PER_BLOCK = 3


@dataclass(frozen=True, eq=False)
class RunData:
    """One run (or one time block of a run) prepared for the model.

    Attributes
    ----------
    index : int
    run_id : str
    t_s : ndarray
        Absolute sample times.
    run_start_s : float
        Start of the run it belongs to (cycles of a run are counted from here).
    sample_rate_Hz : float
        Of the run it belongs to.
    displacement_mm, velocity_mm_s, force_N : ndarray
    temperature_C : ndarray or None
    frequency_Hz, amplitude_mm : float
        Of the dominant sinusoid of the displacement.
    spline : CubicSpline
        Of the displacement of the whole run it belongs to.
    """

    index: int
    run_id: str
    t_s: np.ndarray
    run_start_s: float
    sample_rate_Hz: float
    displacement_mm: np.ndarray
    velocity_mm_s: np.ndarray
    force_N: np.ndarray
    temperature_C: np.ndarray | None
    frequency_Hz: float
    amplitude_mm: float
    spline: CubicSpline = field(repr=False)

    @property
    def n_samples(self) -> int:
        return int(self.t_s.size)

    @property
    def mean_temperature_C(self) -> float:
        return float(np.mean(self.temperature_C)) if self.temperature_C is not None else float("nan")

    @property
    def cycles(self) -> np.ndarray:
        """Load cycles since the start of the run."""
        return (self.t_s - self.run_start_s) * self.frequency_Hz

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def kinematics(self, skew_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement and velocity at ``t - skew``, from the cubic spline of the samples.

        Beyond the ends the spline's end polynomials extrapolate (a skew is a fraction of a
        load cycle, a few samples at most).
        """
        if skew_s == 0.0:
            return self.displacement_mm, self.velocity_mm_s
        t = self.t_s - skew_s
        return self.spline(t), self.spline(t, 1)


def cycle_threshold(n_samples: int) -> float:
    """Amplitudes of a displacement, in standard errors, below which it shows no load cycle.

    The load frequency is searched over the run (about ``n`` trial frequencies: the
    periodogram's ``n/2``, refined continuously), and noise alone puts the largest of ``N``
    chi-square(2) amplitudes beyond ``k`` standard errors with probability about
    ``N exp(-k^2/2)``. The threshold ``k = sqrt(SIGNIFICANCE^2 + 2 ln n)`` keeps that chance at
    the single-frequency level of :data:`monitor.physics.inversion.SIGNIFICANCE` (1 %); measured on
    pure noise it keeps 1.5-2.5 % of runs of 100-2000 samples, where ``SIGNIFICANCE`` alone
    (3 standard errors) would keep 50-90 %.
    """
    return float(np.sqrt(SIGNIFICANCE**2 + 2.0 * np.log(max(n_samples, 2))))


def _prepare_run(index: int, run: Run, run_id: str, samples: slice, spline: CubicSpline) -> RunData:
    """The ``samples`` of ``run`` (all of it, or one time block) for the model.

    ``InputDataError`` when their displacement shows no load cycle.
    """
    t_s, x = run.t_s[samples], run.displacement_mm[samples]
    temperature = None if run.temperature_C is None else run.temperature_C[samples]
    frequency = float(estimate_frequency(t_s, x).frequency_Hz)
    cycles = frequency * float(t_s[-1] - t_s[0])
    if cycles < 1.0:
        raise InputDataError(f"{cycles:.2g} load cycles at {frequency:.3g} Hz: fewer than one")
    fit = fit_harmonic(t_s, x, frequency, max_error=False)
    _, c1, s1 = fit.coefficients[0]
    amplitude = float(fit.amplitude[0])
    gradient = np.array([0.0, c1, s1]) / amplitude
    se = float(np.sqrt(gradient @ fit.covariance[0] @ gradient))
    threshold = cycle_threshold(t_s.size)
    if not amplitude > threshold * se:
        raise InputDataError(
            f"no load cycle: the displacement's strongest sinusoid, {amplitude:.2g} mm at {frequency:.3g} Hz, "
            f"is under {threshold:.2g} standard errors ({se:.2g} mm)"
        )
    return RunData(
        index=index, run_id=run_id, t_s=t_s, run_start_s=float(run.t_s[0]), sample_rate_Hz=run.sample_rate_Hz,
        displacement_mm=x, velocity_mm_s=spline(t_s, 1), force_N=run.force_N[samples], temperature_C=temperature,
        frequency_Hz=frequency, amplitude_mm=amplitude, spline=spline,
    )


@dataclass(frozen=True, eq=False)
class TimeProblem:
    """A recording prepared for discovery: runs, the belt, reference values and folds.

    Parameters
    ----------
    record : TimeSeriesRecord
    frame : mapping, optional
        Reference values to use instead of those of the data (:data:`REFERENCE_KEYS`; a
        discovered model's, so that its parameters keep their meaning on other data).
    split : bool
        Cut a recording of a single run into time blocks (below); ``False`` keeps every run
        whole (a prediction).

    Notes
    -----
    Held-out data are whole runs (leave one run out). A recording of one run is cut into up to
    four time blocks of at least three whole cycles, each then treated as a run with its own
    unknown initial state (cycles still count from the start of the run). A run or block whose
    displacement shows no load cycle (:func:`cycle_threshold`) or less than one is left out,
    its reason in ``rejected`` under its id (``run01#4`` for a block).
    """

    record: TimeSeriesRecord
    runs: tuple[RunData, ...] = field(init=False)
    rejected: dict = field(init=False)
    frame: Mapping | None = None
    split: bool = True

    def __post_init__(self) -> None:
        prepared, rejected = [], {}
        single = len(self.record.runs) == 1 and self.split
        for run in self.record.runs:
            try:
                pieces = _split_single_run(run) if single else [(run.run_id, slice(None))]
            except InputDataError as exc:
                rejected[run.run_id] = str(exc)
                continue
            spline = CubicSpline(run.t_s, run.displacement_mm)
            for rid, samples in pieces:
                try:
                    prepared.append(_prepare_run(len(prepared), run, rid, samples, spline))
                except InputDataError as exc:
                    rejected[rid] = str(exc)
        object.__setattr__(self, "runs", tuple(prepared))
        object.__setattr__(self, "rejected", rejected)

    @property
    def geometry(self):
        return self.record.belt.geometry

    @property
    def cords(self):
        return self.record.belt.cords

    @cached_property
    def folds(self) -> tuple[tuple[int, ...], ...]:
        """Held-out groups of run indices: one run each."""
        return tuple((r.index,) for r in self.runs)

    @cached_property
    def gap_metric(self) -> dict:
        """Name, unit and definition of the held-out gap, with the groups held out."""
        if len(self.record.runs) == 1:
            return time_gap_metric("time blocks of the recording's single run (leave one block out)")
        return time_gap_metric("runs (leave one run out)")

    @cached_property
    def reference_temperature_C(self) -> float:
        """Median run temperature (NaN without temperature), unless the frame gives one."""
        if self.frame is not None and self.frame.get("reference_temperature_C") is not None:
            return float(self.frame["reference_temperature_C"])
        temps = [r.mean_temperature_C for r in self.runs if r.temperature_C is not None]
        return float(np.median(temps)) if temps else float("nan")

    @cached_property
    def reference_amplitude_mm(self) -> float:
        """Median run amplitude, unless the frame gives it."""
        if self.frame is not None and self.frame.get("reference_amplitude_mm") is not None:
            return float(self.frame["reference_amplitude_mm"])
        return float(np.median([r.amplitude_mm for r in self.runs]))

    @cached_property
    def time_span_s(self) -> tuple[float, float]:
        """First and last sample time of the runs, unless the frame gives them."""
        if self.frame is not None and self.frame.get("time_span_s") is not None:
            t0, t1 = self.frame["time_span_s"]
            return float(t0), float(t1)
        return float(self.runs[0].t_s[0]), float(max(r.t_s[-1] for r in self.runs))

    @property
    def references(self) -> dict:
        """The reference values the effects' parameters are relative to (:data:`REFERENCE_KEYS`)."""
        return {"reference_temperature_C": self.reference_temperature_C,
                "reference_amplitude_mm": self.reference_amplitude_mm, "time_span_s": list(self.time_span_s)}

    @cached_property
    def frequencies_Hz(self) -> np.ndarray:
        return np.array([r.frequency_Hz for r in self.runs])

    def maxwell(self, run: RunData, tau_s: float, skew_s: float) -> np.ndarray:
        """Unit Maxwell-branch stress of a run (or time block), relaxed at the start of its run.

        Each run of the recording is simulated on its own, from a relaxed branch at its first
        sample; the time blocks of a single run are simulated together, so that a block
        continues from the one before. Any other initial state differs from this by
        ``c exp(-(t - t_first)/tau)``, the initial-state column of the terms that have one.
        """
        def make():
            blocks = self._blocks[run.run_start_s]
            stress = self._branch_drive(run.run_start_s, float(skew_s)).stress(tau_s)
            edges = np.cumsum([0] + [b.n_samples for b in blocks])
            return {b.index: stress[lo:hi] for b, lo, hi in zip(blocks, edges[:-1], edges[1:])}

        return self._memo.get(("maxwell", run.run_start_s, float(tau_s), float(skew_s)), make)[run.index]

    def _branch_drive(self, run_start_s: float, skew_s: float) -> BranchDrive:
        """The motion of a run (its blocks together) as the branch integration uses it (memoised)."""
        def make():
            blocks = self._blocks[run_start_s]
            x = np.concatenate([self.kinematics(b, skew_s)[0] for b in blocks])
            v = np.concatenate([self.kinematics(b, skew_s)[1] for b in blocks])
            t = np.concatenate([b.t_s for b in blocks])
            return BranchDrive.of(t, x, v, self.geometry)

        return self._memo.get(("branch drive", run_start_s, skew_s), make)

    @cached_property
    def _blocks(self) -> dict[float, tuple[RunData, ...]]:
        """``{run start: its prepared blocks, in time order}`` (one block for most runs)."""
        out: dict[float, list[RunData]] = {}
        for r in self.runs:
            out.setdefault(r.run_start_s, []).append(r)
        return {start: tuple(blocks) for start, blocks in out.items()}

    def drive(self, run: RunData, skew_s: float) -> "Drive":
        """What the model needs of a run's delayed displacement (memoised): strain, strain rate,
        the cords' known force (docs/physics.md §1) and the rubber's relaxed column ``S_m eps``."""
        def make():
            x, v = self.kinematics(run, skew_s)
            g, cords = self.geometry, self.cords
            strain, rate = x / g.gauge_length_mm, v / g.gauge_length_mm
            known = g.total_cord_area_mm2 * (cords.modulus_MPa * strain + cords.damping_MPa_s * rate)
            arrays = (strain, rate, known, g.matrix_area_mm2 * strain)
            for a in arrays:
                a.setflags(write=False)
            return Drive(*arrays)

        return self._memo.get(("drive", run.index, float(skew_s)), make)

    def kinematics(self, run: RunData, skew_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement and velocity of a run at ``t - skew`` (memoised)."""
        return self._memo.get(("kinematics", run.index, float(skew_s)), lambda: run.kinematics(skew_s))

    def initial_state_basis(self, run: RunData, taus: tuple[float, ...]) -> np.ndarray:
        """Orthonormal basis of ``exp(-(t - t_first)/tau_k)`` over the run (memoised)."""
        def make():
            if not taus:
                return np.zeros((run.n_samples, 0))
            start = run.t_s - run.t_s[0]
            return np.linalg.qr(np.column_stack([np.exp(-start / tau) for tau in taus]))[0]

        return self._memo.get(("basis", run.index, taus), make)

    @cached_property
    def _memo(self) -> "ArrayMemo":
        return ArrayMemo(MEMO_BYTES)


def _nbytes(value) -> int:
    """Bytes of the arrays in ``value`` (an array, a mapping or sequence of them, a dataclass)."""
    if isinstance(value, np.ndarray):
        return value.nbytes
    if isinstance(value, dict):
        return sum(_nbytes(v) for v in value.values())
    if isinstance(value, (tuple, list)):
        return sum(_nbytes(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return sum(_nbytes(getattr(value, name)) for name in value.__dataclass_fields__)
    return 0


class ArrayMemo:
    """Memoised arrays of a problem up to ``max_bytes`` together: the least recently used go first.

    The workflow evaluates the same columns many times (every candidate, every fold, every
    Jacobian step); they are kept while they fit the budget, so that memory does not grow with
    the recording (a million samples hold 8 MB per column).
    """

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self._items: dict = {}
        self._sizes: dict = {}
        self.nbytes = 0

    def get(self, key, make):
        """The value memoised under ``key``, made by ``make()`` when absent."""
        if key in self._items:
            value = self._items.pop(key)  # the most recently used go last
            self._items[key] = value
            return value
        value = make()
        size = _nbytes(value)
        while self._items and self.nbytes + size > self.max_bytes:
            oldest = next(iter(self._items))
            del self._items[oldest]
            self.nbytes -= self._sizes.pop(oldest)
        if size <= self.max_bytes:
            self._items[key], self._sizes[key] = value, size
            self.nbytes += size
        return value


@dataclass(frozen=True)
class Drive:
    """A run's delayed displacement as the model uses it (:meth:`TimeProblem.drive`)."""

    strain: np.ndarray
    rate: np.ndarray
    cord_force_N: np.ndarray
    rubber_column: np.ndarray


def _split_single_run(run: Run) -> list[tuple[str, slice]]:
    """``(block id, its samples)`` of the time blocks a recording's single run is cut into.

    Up to :data:`_BLOCKS_OF_A_SINGLE_RUN` blocks of whole cycles, at least
    :data:`_CYCLES_PER_BLOCK` each (the last one takes the samples left over); the whole run,
    under its own id, when it is too short for two.
    """
    est = estimate_frequency(run.t_s, run.displacement_mm)
    period_samples = run.sample_rate_Hz / est.frequency_Hz
    cycles = int(run.n_samples // period_samples)
    blocks = min(_BLOCKS_OF_A_SINGLE_RUN, cycles // _CYCLES_PER_BLOCK)
    if blocks < 2:
        return [(run.run_id, slice(None))]
    per_block = cycles // blocks
    edges = [int(round(k * per_block * period_samples)) for k in range(blocks)] + [run.n_samples]
    return [(f"{run.run_id}#{k + 1}", slice(edges[k], edges[k + 1])) for k in range(blocks)]
