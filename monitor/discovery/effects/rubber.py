"""Effects that change the rubber's parameters with a condition: temperature, amplitude,
load frequency (a spectrum of relaxation times) and the load cycles of a run.

Those that scale the moduli multiply every rubber term by one factor, so the moduli change
together: they cannot shift the static force of a run without changing its oscillation in
proportion.
"""
from __future__ import annotations

import numpy as np

from monitor.discovery.data import TEMPERATURE_LEVEL_C, count_levels
from monitor.discovery.effects.base import (
    MIN_AMPLITUDE_RATIO,
    MIN_CYCLES_FOR_SOFTENING,
    MIN_FREQUENCY_RATIO,
    MIN_SWEEP_FREQUENCY_RATIO,
    MIN_TEMPERATURE_SPREAD_C,
    Effect,
)
from monitor.discovery.fitting import Nonlinear
from monitor.discovery.sweep import pairwise_shifts

__all__ = ["TemperatureDependence", "AmplitudeDependence", "FrequencyDependence", "CyclicSoftening"]


class TemperatureDependence(Effect):
    """Parameters change with temperature beyond the model's law.

    Time domain: the rubber moduli vary together as ``1 + a (T - T_ref) [+ b (T - T_ref)^2]``
    (a vertical shift; ``b`` with three temperature levels or more) and relaxation times as
    ``exp(c (T_run - T_ref))`` (a horizontal, Arrhenius-like shift); within the family, with
    three levels or more, ``exp(c dT + d dT^2)`` (a WLF-like shift, or a damping that changes
    with temperature apart from the moduli). Sweep: time-temperature
    superposition, ``w -> w a_T`` with ``log10 a_T`` a polynomial in ``u = (T - T_ref)/half
    span`` (degree 1, 2 or 3 for up to 4, 7 or more levels), a vertical factor ``10^(d u)``
    (four levels or more) and a relaxed modulus varying linearly between the coldest and the
    hottest level; started from the pairwise shifts of the measured curves.
    """

    name = "temperature_dependence"
    meaning = "parameters change with temperature beyond the model's law"
    signature = "residual in phase and in quadrature that correlates with the run temperature"

    STRUCTURE = {"degree": None, "relaxation_degree": 1}

    def __init__(self, degree: int | None = None, relaxation_degree: int = 1):
        #: Degree of the sweep's shift polynomial (``None``: from the number of levels).
        self.degree = degree
        #: Degree in ``T - T_ref`` of the log of the relaxation-time factor (recordings).
        self.relaxation_degree = int(relaxation_degree)

    @property
    def form(self) -> str:
        shift = "exp(c dT)" if self.relaxation_degree == 1 else "exp(c dT + d dT^2)"
        return f"moduli x (1 + a dT [+ b dT^2]), relaxation times x {shift}"

    def time_settings(self, problem) -> dict:
        return {"relaxation_degree": self.relaxation_degree} if self.relaxation_degree != 1 else {}

    def sweep_settings(self, problem) -> dict:
        return {"degree": self._degree(problem)}

    def time_refinements(self, problem):
        if self.relaxation_degree == 1 and self._quadratic(problem):
            return (TemperatureDependence(self.degree, relaxation_degree=2),)
        return ()

    def time_applicable(self, problem) -> str | None:
        if not problem.record.has_temperature:
            return "no temperature in the recording"
        temps = [r.mean_temperature_C for r in problem.runs]
        if max(temps) - min(temps) < MIN_TEMPERATURE_SPREAD_C:
            return f"run temperatures span less than {MIN_TEMPERATURE_SPREAD_C:g} degC"
        return None

    def _quadratic(self, problem) -> bool:
        return count_levels([r.mean_temperature_C for r in problem.runs], TEMPERATURE_LEVEL_C) >= 3

    def time_parameters(self, problem):
        span = max(abs(np.concatenate([r.temperature_C for r in problem.runs]) - problem.reference_temperature_C).max(), 1.0)
        params = [
            Nonlinear("log_relaxation_time_per_C", 0.0, -0.2, 0.2, grid=(-0.04, -0.01, 0.0, 0.01, 0.04)),
            Nonlinear("stiffness_per_C", 0.0, -0.8 / span, 0.8 / span),
        ]
        if self._quadratic(problem):
            params.append(Nonlinear("stiffness_per_C2", 0.0, -0.8 / span**2, 0.8 / span**2))
        if self.relaxation_degree >= 2:
            params.append(Nonlinear("log_relaxation_time_per_C2", 0.0, -0.2 / span, 0.2 / span))
        return tuple(params)

    def relaxation_factor(self, problem, run, theta) -> float:
        dt = run.mean_temperature_C - problem.reference_temperature_C
        return float(np.exp(theta["log_relaxation_time_per_C"] * dt + theta.get("log_relaxation_time_per_C2", 0.0) * dt**2))

    def stiffness_factor(self, problem, run, theta):
        dt = run.temperature_C - problem.reference_temperature_C
        return 1.0 + theta["stiffness_per_C"] * dt + theta.get("stiffness_per_C2", 0.0) * dt**2

    def sweep_applicable(self, problem) -> str | None:
        if problem.record.n_levels < 3:
            return "fewer than three temperature levels"
        return None

    def _degree(self, problem) -> int:
        if self.degree is not None:
            return self.degree
        return 1 if problem.record.n_levels <= 4 else (2 if problem.record.n_levels <= 7 else 3)

    def sweep_parameters(self, problem):
        params = [Nonlinear("log10_shift_c1", -1.0, -40.0, 40.0, grid=(-8.0, -3.0, -1.0, -0.3))]
        params += [Nonlinear(f"log10_shift_c{k}", 0.0, -40.0, 40.0) for k in range(2, self._degree(problem) + 1)]
        if problem.record.n_levels >= 4:
            params.append(Nonlinear("log10_vertical_shift", 0.0, -2.0, 2.0))
        return tuple(params)

    def sweep_start(self, problem, index):
        """Pairwise shifts of the curves (:func:`monitor.discovery.sweep.pairwise_shifts`), fitted by the polynomial."""
        temps, shifts = pairwise_shifts(problem.record, index)
        u = (temps - problem.reference_temperature_C) / problem.temperature_scale_C
        degree = self._degree(problem)
        # the shifts are log10 a_T relative to the coldest level; the constant goes into the moduli
        coef = np.polynomial.polynomial.polyfit(u, shifts, degree)
        return {f"log10_shift_c{k}": float(coef[k]) for k in range(1, degree + 1)}

    def log_frequency_shift(self, problem, index, theta):
        u = problem.scaled_temperature[index]
        return sum(theta[f"log10_shift_c{k}"] * u**k for k in range(1, self._degree(problem) + 1))

    def modulus_factor(self, problem, index, theta):
        if "log10_vertical_shift" not in theta:
            return 1.0
        return 10.0 ** (theta["log10_vertical_shift"] * problem.scaled_temperature[index])

    def relaxed_weights(self, problem, index):
        u = problem.scaled_temperature[index]
        lo, hi = problem.scaled_temperature_range
        w = (u - lo) / (hi - lo)
        return [("relaxed_cold_MPa", 1.0 - w), ("relaxed_hot_MPa", w)]


class AmplitudeDependence(Effect):
    """Parameters change with load amplitude (the Payne effect of filled rubber).

    Time domain: the rubber moduli vary together as ``1 + a (M - M_ref) [+ b (M - M_ref)^2]``
    with the run amplitude ``M`` (``b`` with three amplitude levels or more); within the family,
    relaxation times also change, as ``exp(c (M - M_ref))`` (a loss that changes with amplitude
    apart from the storage). Sweep: the complex modulus times ``1 + a (M - M_ref)``.
    """

    name = "amplitude_dependence"
    meaning = "parameters change with load amplitude"
    signature = "residual in phase with the displacement whose size grows with the run amplitude"
    rival = "stiffening_nonlinearity"

    STRUCTURE = {"relaxation": False}

    def __init__(self, relaxation: bool = False):
        #: Whether relaxation times change with the amplitude too (recordings).
        self.relaxation = bool(relaxation)

    @property
    def form(self) -> str:
        return "moduli x (1 + a dM [+ b dM^2])" + (", relaxation times x exp(c dM)" if self.relaxation else "")

    def time_refinements(self, problem):
        return () if self.relaxation else (AmplitudeDependence(relaxation=True),)

    def time_applicable(self, problem) -> str | None:
        amps = [r.amplitude_mm for r in problem.runs]
        if max(amps) < MIN_AMPLITUDE_RATIO * min(amps):
            return f"run amplitudes differ by less than a factor {MIN_AMPLITUDE_RATIO:g}"
        return None

    def time_parameters(self, problem):
        span = max(abs(r.amplitude_mm - problem.reference_amplitude_mm) for r in problem.runs)
        params = [Nonlinear("stiffness_per_mm", 0.0, -0.8 / span, 0.8 / span)]
        if count_levels([r.amplitude_mm for r in problem.runs], 0.05 * problem.reference_amplitude_mm) >= 3:
            params.append(Nonlinear("stiffness_per_mm2", 0.0, -0.8 / span**2, 0.8 / span**2))
        if self.relaxation:
            params.append(Nonlinear("log_relaxation_time_per_mm", 0.0, -3.0 / span, 3.0 / span))
        return tuple(params)

    def relaxation_factor(self, problem, run, theta) -> float:
        if not self.relaxation:
            return 1.0
        return float(np.exp(theta["log_relaxation_time_per_mm"] * (run.amplitude_mm - problem.reference_amplitude_mm)))

    def stiffness_factor(self, problem, run, theta):
        dm = run.amplitude_mm - problem.reference_amplitude_mm
        return 1.0 + theta["stiffness_per_mm"] * dm + theta.get("stiffness_per_mm2", 0.0) * dm**2

    def sweep_applicable(self, problem) -> str | None:
        amps = problem.record.amplitude_mm
        if amps is None:
            return "the sweep has no amplitude column"
        if amps.max() < MIN_AMPLITUDE_RATIO * amps.min():
            return f"amplitudes differ by less than a factor {MIN_AMPLITUDE_RATIO:g}"
        return None

    def sweep_parameters(self, problem):
        return (Nonlinear("amplitude_slope_per_mm", 0.0, -0.9 / problem.amplitude_span_mm, 0.9 / problem.amplitude_span_mm,
                          grid=(0.0,)),)

    def modulus_factor(self, problem, index, theta):
        return 1.0 + theta["amplitude_slope_per_mm"] * (problem.record.amplitude_mm[index] - problem.reference_amplitude_mm)


class FrequencyDependence(Effect):
    """The response across frequency needs more than one relaxation time.

    Time domain: a second Maxwell branch (modulus ``Delta_2 >= 0``, relaxation time
    ``tau_2``) beside the standard linear solid's; within the family, a third (``Delta_3``,
    ``tau_3``), for a spectrum broader than two times can stand for. Sweep: the single relaxation time of the
    base model is replaced by a relaxation spectrum (a Prony series, four branches per decade
    over the measured reduced frequencies and one decade beyond, non-negative moduli).
    """

    name = "frequency_dependence"
    meaning = "the response across frequency needs more than one relaxation time"
    signature = "storage and loss residuals that change sign across frequency (a relaxation the model lacks)"
    rival = "channel_time_skew"

    STRUCTURE = {"branches": 1}

    def __init__(self, branches: int = 1):
        #: Maxwell branches added in a recording (1 or 2).
        if branches not in (1, 2):
            raise ValueError(f"frequency_dependence adds 1 or 2 branches, got {branches!r}")
        self.branches = int(branches)

    @property
    def form(self) -> str:
        return "one Maxwell branch added" if self.branches == 1 else "two Maxwell branches added"

    def time_refinements(self, problem):
        return (FrequencyDependence(2),) if self.branches == 1 else ()

    def time_applicable(self, problem) -> str | None:
        f = problem.frequencies_Hz
        if f.max() < MIN_FREQUENCY_RATIO * f.min():
            return f"run frequencies span less than a factor {MIN_FREQUENCY_RATIO:g}"
        return None

    def time_parameters(self, problem):
        # only relaxation times the load frequencies resolve: 0.1 <= w tau <= 10 at one of them
        # (a branch far outside acts as a bare dashpot or spring, which other effects mimic)
        w = 2 * np.pi * problem.frequencies_Hz
        lower, upper = 0.1 / w.max(), 10.0 / w.min()
        names = ("second_relaxation_time_s", "third_relaxation_time_s")[: self.branches]
        return tuple(Nonlinear(name, np.sqrt(lower * upper), lower, upper, log=True, grid=tuple(np.geomspace(lower, upper, 7)))
                     for name in names)

    def extra_branches(self, theta):
        labels = (("second_branch_MPa", "second_relaxation_time_s"), ("third_branch_MPa", "third_relaxation_time_s"))
        return [(label, theta[tau]) for label, tau in labels[: self.branches]]

    def sweep_applicable(self, problem) -> str | None:
        f = problem.record.frequency_Hz
        if f.max() < MIN_SWEEP_FREQUENCY_RATIO * f.min():
            return f"frequencies span less than a factor {MIN_SWEEP_FREQUENCY_RATIO:g}"
        return None

    spectrum = True


class CyclicSoftening(Effect):
    """Stiffness falls over the first load cycles of a run (Mullins-like softening).

    Time domain: the rubber moduli times ``1 + s exp(-N / N_s)``, ``N`` the cycles since the
    start of the run; ``s`` (the initial excess stiffness) and ``N_s`` fitted. Within the
    family, two time scales, ``1 + s exp(-N / N_s) + s_2 exp(-N / N_2)`` (a power-law,
    logarithmic or two-stage softening), and a softening driven by the displacement travelled
    rather than by the cycles counted: each exponent ``- N / N_j - k S``, ``S = 4 M N`` the
    travel of the run's sinusoid, so that runs of larger amplitude soften in fewer cycles.
    """

    name = "cyclic_softening"
    meaning = "stiffness falls over the first load cycles of a run"
    signature = "a residual in phase with the displacement whose envelope decays over the first cycles of every run"

    STRUCTURE = {"terms": 1, "travel": False}

    def __init__(self, terms: int = 1, travel: bool = False):
        #: Exponential terms of the softening (1 or 2).
        if terms not in (1, 2):
            raise ValueError(f"cyclic_softening has 1 or 2 terms, got {terms!r}")
        self.terms = int(terms)
        #: Whether the softening also proceeds with the displacement travelled.
        self.travel = bool(travel)

    @property
    def form(self) -> str:
        decay = "N/N_s - k S" if self.travel else "N/N_s"
        second = " + s_2 exp(-N/N_2" + (" - k S" if self.travel else "") + ")" if self.terms == 2 else ""
        return f"moduli x (1 + s exp(-{decay}){second})" + (", S = 4 M N the displacement travelled" if self.travel else "")

    def time_refinements(self, problem):
        richer = [CyclicSoftening(2, self.travel)] if self.terms == 1 else []
        return tuple(richer + ([] if self.travel else [CyclicSoftening(self.terms, travel=True)]))

    def time_applicable(self, problem) -> str | None:
        cycles = [r.cycles[-1] for r in problem.runs]
        if float(np.median(cycles)) < MIN_CYCLES_FOR_SOFTENING:
            return f"runs are shorter than {MIN_CYCLES_FOR_SOFTENING:g} cycles"
        return None

    def time_parameters(self, problem):
        params = [
            Nonlinear("initial_excess_stiffness", 0.0, -0.9, 5.0, grid=(-0.05, 0.05)),
            Nonlinear("softening_cycles", 1.0, 0.1, 30.0, log=True, grid=(0.3, 1.0, 3.0, 10.0)),
        ]
        if self.terms == 2:
            params += [Nonlinear("initial_excess_stiffness_2", 0.0, -0.9, 5.0, grid=(-0.05, 0.05)),
                       Nonlinear("softening_cycles_2", 3.0, 0.1, 30.0, log=True, grid=(0.3, 3.0, 10.0))]
        if self.travel:
            params.append(Nonlinear("softening_per_mm_travelled", 0.0, 0.0, 5.0, grid=(0.0, 0.1, 0.5)))
        return tuple(params)

    def stiffness_factor(self, problem, run, theta):
        travel = theta.get("softening_per_mm_travelled", 0.0) * 4 * run.amplitude_mm * run.cycles
        factor = 1.0 + theta["initial_excess_stiffness"] * np.exp(-run.cycles / theta["softening_cycles"] - travel)
        if self.terms == 2:
            factor = factor + theta["initial_excess_stiffness_2"] * np.exp(-run.cycles / theta["softening_cycles_2"] - travel)
        return factor
