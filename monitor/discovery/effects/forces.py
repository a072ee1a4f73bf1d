"""Effects beside the rubber's parameters: a nonlinear elastic force, friction, a delay of the
force channel and a drifting force zero.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from numpy.polynomial import legendre

from monitor.discovery.effects.base import Effect
from monitor.discovery.fitting import Nonlinear

__all__ = ["StiffeningNonlinearity", "CoulombFriction", "ChannelTimeSkew", "SensorOffsetDrift"]


class StiffeningNonlinearity(Effect):
    """Elastic force grows faster than linearly with strain.

    Time domain: rubber stress ``+ k2 eps^2 + k3 eps^3`` (MPa coefficients); within the family,
    up to ``+ k5 eps^5`` (an exponential, hyperelastic or one-sided stiffening).
    """

    name = "stiffening_nonlinearity"
    meaning = "elastic force grows faster than linearly with strain"
    signature = "2nd and 3rd harmonics in phase with the displacement, growing with amplitude"
    rival = "amplitude_dependence"
    #: Coefficient labels of the powers of the strain, from the 2nd.
    POWERS = ("quadratic_MPa", "cubic_MPa", "quartic_MPa", "quintic_MPa")

    def __init__(self, degree: int = 3):
        #: Highest power of the strain (3 to 5).
        if degree not in (3, 4, 5):
            raise ValueError(f"stiffening_nonlinearity has degree 3, 4 or 5, got {degree!r}")
        self.degree = int(degree)

    def __repr__(self) -> str:
        return f"StiffeningNonlinearity(degree={self.degree})" if self.degree != 3 else "StiffeningNonlinearity()"

    @property
    def form(self) -> str:
        return "rubber stress + " + " + ".join(f"k{k} eps^{k}" for k in range(2, self.degree + 1))

    def time_settings(self, problem) -> dict:
        return {"degree": self.degree} if self.degree != 3 else {}

    def configured(self, settings: Mapping) -> "StiffeningNonlinearity":
        unknown = set(settings) - {"degree"}
        if unknown:
            raise ValueError(f"{self.name} takes the setting degree, got {', '.join(sorted(unknown))}")
        return StiffeningNonlinearity(int(settings["degree"])) if "degree" in settings else self

    def time_refinements(self, problem):
        return tuple(StiffeningNonlinearity(d) for d in range(self.degree + 1, 6))

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        area = problem.geometry.matrix_area_mm2
        return [(label, area * strain**k) for k, label in enumerate(self.POWERS[: self.degree - 1], start=2)]


class CoulombFriction(Effect):
    """A force of constant magnitude opposing the velocity: ``+ F_c sign(v)``.

    Within the family, a magnitude that changes with the speed and with the load:
    ``+ sign(v) (m(|v|) + c x)``, ``m`` piecewise linear between knots at ``0`` and
    ``v_top / 2^j`` (``v_top`` the fastest run's peak speed; constant beyond the last knot),
    which holds a smooth (``tanh``), a Stribeck and a viscous-plus-Coulomb friction; ``c x``
    a friction growing with the displacement (the normal load of a stretched belt on its
    supports). Richer forms add knots halfway to zero, or the load term.
    """

    name = "coulomb_friction"
    meaning = "a force of constant magnitude opposing the velocity"
    signature = "a step at every velocity reversal: odd harmonics, a square wave in phase with the velocity"
    #: Most knots of the speed-dependent magnitude besides zero.
    MAX_KNOTS = 4

    def __init__(self, speed_knots_mm_s: tuple[float, ...] = (), load: bool = False):
        #: Knots of the magnitude besides zero, increasing (``()``: a magnitude constant in speed).
        knots = tuple(float(k) for k in speed_knots_mm_s)
        if any(k <= 0 for k in knots) or list(knots) != sorted(set(knots)):
            raise ValueError(f"coulomb_friction's speed knots must be positive and increasing, got {knots!r}")
        self.speed_knots_mm_s = knots
        #: Whether the magnitude grows with the displacement.
        self.load = bool(load)

    def __repr__(self) -> str:
        args = ([f"speed_knots_mm_s={self.speed_knots_mm_s}"] if self.speed_knots_mm_s else []) + (
            ["load=True"] if self.load else [])
        return f"CoulombFriction({', '.join(args)})"

    @property
    def form(self) -> str:
        if self.speed_knots_mm_s:
            knots = ", ".join(f"{k:.3g}" for k in (0.0,) + self.speed_knots_mm_s)
            text = f"sign(v) m(|v|), m piecewise linear with knots at {knots} mm/s"
        else:
            text = "F_c sign(v)"
        return text + (", + c x sign(v)" if self.load else "")

    def time_settings(self, problem) -> dict:
        return ({"speed_knots_mm_s": list(self.speed_knots_mm_s)} if self.speed_knots_mm_s else {}) | (
            {"load": True} if self.load else {})

    def configured(self, settings: Mapping) -> "CoulombFriction":
        unknown = set(settings) - {"speed_knots_mm_s", "load"}
        if unknown:
            raise ValueError(f"{self.name} takes the settings speed_knots_mm_s and load, got {', '.join(sorted(unknown))}")
        return CoulombFriction(tuple(settings.get("speed_knots_mm_s", self.speed_knots_mm_s)),
                               bool(settings.get("load", self.load)))

    def time_refinements(self, problem):
        top = max(2 * np.pi * r.frequency_Hz * r.amplitude_mm for r in problem.runs)
        n = len(self.speed_knots_mm_s)
        richer = [CoulombFriction(tuple(top / 2.0**j for j in reversed(range(k))), self.load)
                  for k in range(n + 1, self.MAX_KNOTS + 1)]
        return tuple(richer + ([] if self.load else [CoulombFriction(self.speed_knots_mm_s, load=True)]))

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        sign = np.sign(strain_rate)
        load = [("friction_N_per_mm", sign * strain * problem.geometry.gauge_length_mm)] if self.load else []
        if not self.speed_knots_mm_s:
            return [("friction_N", sign)] + load
        speed = np.abs(strain_rate) * problem.geometry.gauge_length_mm
        knots = np.array((0.0,) + self.speed_knots_mm_s)
        return [(f"friction_N_at_{j}", sign * np.interp(speed, knots, np.eye(knots.size)[j]))
                for j in range(knots.size)] + load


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


class SensorOffsetDrift(Effect):
    """The force zero drifts slowly: ``+ sum_k d_k P_k(u)``, Legendre polynomials of the
    recording time ``u`` in ``[-1, 1]``, degree up to 3 (at most the number of runs less 3).
    A held-out run's drift is interpolated (or, for the first and last run, extrapolated) from
    the others: a higher degree fits better but predicts held-out runs worse. Within the
    family, degrees up to :data:`MAX_DEGREE` (at most the number of runs less 3), each kept only
    when held-out runs show it.
    """

    #: Highest degree of the richer forms.
    MAX_DEGREE = 6

    name = "sensor_offset_drift"
    meaning = "the force zero drifts slowly"
    signature = "a slow residual that follows the recording time, not the load cycles"

    def __init__(self, degree: int | None = None):
        #: Degree of the drift polynomial (``None``: from the number of runs).
        self.degree = degree

    def __repr__(self) -> str:
        return f"SensorOffsetDrift(degree={self.degree})" if self.degree is not None else "SensorOffsetDrift()"

    @property
    def form(self) -> str:
        return "force + Legendre polynomial of the recording time" + (
            f", degree {self.degree}" if self.degree is not None else "")

    def time_settings(self, problem) -> dict:
        return {"degree": self._degree(problem)}

    def time_refinements(self, problem):
        return tuple(SensorOffsetDrift(d) for d in range(self._degree(problem) + 1,
                                                         min(self.MAX_DEGREE, len(problem.runs) - 3) + 1))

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
