"""The library of candidate effects: each a model extension with its own parameters.

Every effect of the contract's table (docs/contract.md, ``discover``) is a small class with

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

from typing import ClassVar, Mapping

import numpy as np
from numpy.polynomial import legendre

from monitor.discovery.data import TEMPERATURE_LEVEL_C, count_levels
from monitor.discovery.fitting import Nonlinear
from monitor.discovery.sweep import pairwise_shifts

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

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    # -- structure -----------------------------------------------------------------------
    def time_settings(self, problem) -> dict:
        """Structure chosen from a recording like ``problem`` that a discovered model must keep
        (beyond its nonlinear parameters and their bounds); ``{}`` for most effects."""
        return {}

    def sweep_settings(self, problem) -> dict:
        """The same for a sweep."""
        return {}

    def configured(self, settings: Mapping) -> "Effect":
        """This effect with the structure ``settings`` (:meth:`time_settings`), not chosen from the data."""
        if settings:
            raise ValueError(f"{self.name} takes no settings, got {', '.join(sorted(settings))}")
        return self

    # -- time domain -------------------------------------------------------------------
    def time_applicable(self, problem) -> str | None:
        """``None`` when a recording like ``problem`` can reveal the effect, else the reason."""
        return None

    def time_parameters(self, problem) -> tuple[Nonlinear, ...]:
        """The extension's nonlinear parameters (its linear ones are its columns' coefficients)."""
        return ()

    def time_shift_s(self, theta: Mapping[str, float]) -> float:
        """Delay of the force channel: the model is driven by ``x(t - shift)``."""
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


class TemperatureDependence(Effect):
    """Parameters change with temperature beyond the model's law.

    Time domain: the rubber moduli vary together as ``1 + a (T - T_ref) [+ b (T - T_ref)^2]``
    (a vertical shift; ``b`` with three temperature levels or more) and relaxation times as
    ``exp(c (T_run - T_ref))`` (a horizontal, Arrhenius-like shift). Sweep: time-temperature
    superposition, ``w -> w a_T`` with ``log10 a_T`` a polynomial in ``u = (T - T_ref)/half
    span`` (degree 1, 2 or 3 for up to 4, 7 or more levels), a vertical factor ``10^(d u)``
    (four levels or more) and a relaxed modulus varying linearly between the coldest and the
    hottest level; started from the pairwise shifts of the measured curves.
    """

    name = "temperature_dependence"
    meaning = "parameters change with temperature beyond the model's law"
    signature = "residual in phase and in quadrature that correlates with the run temperature"

    def __init__(self, degree: int | None = None):
        #: Degree of the sweep's shift polynomial (``None``: from the number of levels).
        self.degree = degree

    def __repr__(self) -> str:
        return f"TemperatureDependence(degree={self.degree})" if self.degree is not None else "TemperatureDependence()"

    def sweep_settings(self, problem) -> dict:
        return {"degree": self._degree(problem)}

    def configured(self, settings: Mapping) -> "TemperatureDependence":
        unknown = set(settings) - {"degree"}
        if unknown:
            raise ValueError(f"{self.name} takes the setting degree, got {', '.join(sorted(unknown))}")
        return TemperatureDependence(int(settings["degree"])) if "degree" in settings else self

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
        return tuple(params)

    def relaxation_factor(self, problem, run, theta) -> float:
        return float(np.exp(theta["log_relaxation_time_per_C"] * (run.mean_temperature_C - problem.reference_temperature_C)))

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
    with the run amplitude ``M`` (``b`` with three amplitude levels or more). Sweep: the complex
    modulus times ``1 + a (M - M_ref)``.
    """

    name = "amplitude_dependence"
    meaning = "parameters change with load amplitude"
    signature = "residual in phase with the displacement whose size grows with the run amplitude"
    rival = "stiffening_nonlinearity"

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
        return tuple(params)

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
    ``tau_2``) beside the standard linear solid's. Sweep: the single relaxation time of the
    base model is replaced by a relaxation spectrum (a Prony series, four branches per decade
    over the measured reduced frequencies and one decade beyond, non-negative moduli).
    """

    name = "frequency_dependence"
    meaning = "the response across frequency needs more than one relaxation time"
    signature = "storage and loss residuals that change sign across frequency (a relaxation the model lacks)"
    rival = "channel_time_skew"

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
        return (
            Nonlinear("second_relaxation_time_s", np.sqrt(lower * upper), lower, upper, log=True,
                      grid=tuple(np.geomspace(lower, upper, 7))),
        )

    def extra_branches(self, theta):
        return [("second_branch_MPa", theta["second_relaxation_time_s"])]

    def sweep_applicable(self, problem) -> str | None:
        f = problem.record.frequency_Hz
        if f.max() < MIN_SWEEP_FREQUENCY_RATIO * f.min():
            return f"frequencies span less than a factor {MIN_SWEEP_FREQUENCY_RATIO:g}"
        return None

    spectrum = True


class StiffeningNonlinearity(Effect):
    """Elastic force grows faster than linearly with strain.

    Time domain: rubber stress ``+ k2 eps^2 + k3 eps^3`` (MPa coefficients).
    """

    name = "stiffening_nonlinearity"
    meaning = "elastic force grows faster than linearly with strain"
    signature = "2nd and 3rd harmonics in phase with the displacement, growing with amplitude"
    rival = "amplitude_dependence"

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        area = problem.geometry.matrix_area_mm2
        return [("quadratic_MPa", area * strain**2), ("cubic_MPa", area * strain**3)]


class CoulombFriction(Effect):
    """A force of constant magnitude opposing the velocity: ``+ F_c sign(v)``."""

    name = "coulomb_friction"
    meaning = "a force of constant magnitude opposing the velocity"
    signature = "a step at every velocity reversal: odd harmonics, a square wave in phase with the velocity"

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        return [("friction_N", np.sign(strain_rate))]


class ChannelTimeSkew(Effect):
    """Force and displacement channels offset in time: the force is recorded ``skew`` late.

    Time domain: the model is driven by ``x(t - skew)``. Sweep: ``E* -> E* exp(-i w skew)``.
    """

    name = "channel_time_skew"
    meaning = "force and displacement channels offset in time"
    signature = "a phase error growing in proportion to frequency"
    rival = "frequency_dependence"

    def _limit(self, frequency_Hz) -> float:
        return 0.25 / float(np.max(frequency_Hz))

    def time_parameters(self, problem):
        lim = self._limit(problem.frequencies_Hz)
        return (Nonlinear("skew_s", 0.0, -lim, lim, grid=tuple(lim * np.array([-0.2, -0.02, 0.0, 0.02, 0.2]))),)

    def time_shift_s(self, theta) -> float:
        return float(theta["skew_s"])

    def sweep_applicable(self, problem) -> str | None:
        return None

    def sweep_parameters(self, problem):
        lim = self._limit(problem.record.frequency_Hz)
        return (Nonlinear("skew_s", 0.0, -lim, lim, grid=(0.0,)),)

    def modulus_factor(self, problem, index, theta):
        return np.exp(-1j * problem.omega[index] * theta["skew_s"])


class CyclicSoftening(Effect):
    """Stiffness falls over the first load cycles of a run (Mullins-like softening).

    Time domain: the rubber moduli times ``1 + s exp(-N / N_s)``, ``N`` the cycles since the
    start of the run; ``s`` (the initial excess stiffness) and ``N_s`` fitted.
    """

    name = "cyclic_softening"
    meaning = "stiffness falls over the first load cycles of a run"
    signature = "a residual in phase with the displacement whose envelope decays over the first cycles of every run"

    def time_applicable(self, problem) -> str | None:
        cycles = [r.cycles[-1] for r in problem.runs]
        if float(np.median(cycles)) < MIN_CYCLES_FOR_SOFTENING:
            return f"runs are shorter than {MIN_CYCLES_FOR_SOFTENING:g} cycles"
        return None

    def time_parameters(self, problem):
        return (
            Nonlinear("initial_excess_stiffness", 0.0, -0.9, 5.0, grid=(-0.05, 0.05)),
            Nonlinear("softening_cycles", 1.0, 0.1, 30.0, log=True, grid=(0.3, 1.0, 3.0, 10.0)),
        )

    def stiffness_factor(self, problem, run, theta):
        return 1.0 + theta["initial_excess_stiffness"] * np.exp(-run.cycles / theta["softening_cycles"])


class SensorOffsetDrift(Effect):
    """The force zero drifts slowly: ``+ sum_k d_k P_k(u)``, Legendre polynomials of the
    recording time ``u`` in ``[-1, 1]``, degree up to 3 (at most the number of runs less 3).
    A held-out run's drift is interpolated (or, for the first and last run, extrapolated) from
    the others: a higher degree fits better but predicts held-out runs worse.
    """

    name = "sensor_offset_drift"
    meaning = "the force zero drifts slowly"
    signature = "a slow residual that follows the recording time, not the load cycles"

    def __init__(self, degree: int | None = None):
        #: Degree of the drift polynomial (``None``: from the number of runs).
        self.degree = degree

    def __repr__(self) -> str:
        return f"SensorOffsetDrift(degree={self.degree})" if self.degree is not None else "SensorOffsetDrift()"

    def time_settings(self, problem) -> dict:
        return {"degree": self._degree(problem)}

    def configured(self, settings: Mapping) -> "SensorOffsetDrift":
        unknown = set(settings) - {"degree"}
        if unknown:
            raise ValueError(f"{self.name} takes the setting degree, got {', '.join(sorted(unknown))}")
        return SensorOffsetDrift(int(settings["degree"])) if "degree" in settings else self

    def _degree(self, problem) -> int:
        if self.degree is not None:
            return self.degree
        return int(max(0, min(3, len(problem.runs) - 3)))

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        t0, t1 = problem.time_span_s
        u = 2 * (run.t_s - t0) / max(t1 - t0, 1e-9) - 1
        out = []
        for k in range(self._degree(problem) + 1):
            coef = np.zeros(k + 1)
            coef[k] = 1.0
            out.append((f"drift_P{k}_N", legendre.legval(u, coef)))
        return out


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
