"""Effects beside the rubber's parameters: a nonlinear elastic force, friction, a delay of the
force channel and a drifting force zero.
"""
from __future__ import annotations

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

    STRUCTURE = {"degree": 3}

    def __init__(self, degree: int = 3):
        #: Highest power of the strain (3 to 5).
        if degree not in (3, 4, 5):
            raise ValueError(f"stiffening_nonlinearity has degree 3, 4 or 5, got {degree!r}")
        self.degree = int(degree)

    @property
    def form(self) -> str:
        return "rubber stress + " + " + ".join(f"k{k} eps^{k}" for k in range(2, self.degree + 1))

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
    MAX_KNOTS = 6

    STRUCTURE = {"speed_knots_mm_s": (), "load": False}

    def __init__(self, speed_knots_mm_s: tuple[float, ...] = (), load: bool = False):
        #: Knots of the magnitude besides zero, increasing (``()``: a magnitude constant in speed).
        knots = tuple(float(k) for k in speed_knots_mm_s)
        if any(k <= 0 for k in knots) or list(knots) != sorted(set(knots)):
            raise ValueError(f"coulomb_friction's speed knots must be positive and increasing, got {knots!r}")
        self.speed_knots_mm_s = knots
        #: Whether the magnitude grows with the displacement.
        self.load = bool(load)

    @property
    def form(self) -> str:
        if self.speed_knots_mm_s:
            knots = ", ".join(f"{k:.3g}" for k in (0.0,) + self.speed_knots_mm_s)
            text = f"sign(v) m(|v|), m piecewise linear with knots at {knots} mm/s"
        else:
            text = "F_c sign(v)"
        return text + (", + c x sign(v)" if self.load else "")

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

    Time domain: the model is driven by ``x(t - skew)``; within the family, a delay that
    drifts over the recording (clocks that run apart), ``skew + d u`` with ``u`` the run's
    middle on the recording's time axis scaled to ``[-1, 1]``. Sweep: ``E* -> E* exp(-i w skew)``.
    """

    name = "channel_time_skew"
    meaning = "force and displacement channels offset in time"
    signature = "a phase error growing in proportion to frequency"
    rival = "frequency_dependence"

    STRUCTURE = {"drifting": False}

    def __init__(self, drifting: bool = False):
        #: Whether the delay drifts over the recording.
        self.drifting = bool(drifting)

    @property
    def form(self) -> str:
        return "x(t - skew - d u), a delay drifting over the recording" if self.drifting else "x(t - skew), a constant delay"

    def time_refinements(self, problem):
        return () if self.drifting or len(problem.runs) < 3 else (ChannelTimeSkew(drifting=True),)

    def _limit(self, frequency_Hz) -> float:
        return 0.25 / float(np.max(frequency_Hz))

    def time_parameters(self, problem):
        lim = self._limit(problem.frequencies_Hz)
        params = (Nonlinear("skew_s", 0.0, -lim, lim, grid=tuple(lim * np.array([-0.2, -0.02, 0.0, 0.02, 0.2]))),)
        if self.drifting:
            params += (Nonlinear("skew_drift_s", 0.0, -lim, lim, grid=(0.0,)),)
        return params

    def time_shift_s(self, problem, run, theta) -> float:
        if not self.drifting:
            return float(theta["skew_s"])
        t0, t1 = problem.time_span_s
        u = 2 * (0.5 * (run.t_s[0] + run.t_s[-1]) - t0) / max(t1 - t0, 1e-9) - 1
        return float(theta["skew_s"] + theta["skew_drift_s"] * u)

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
    the others: a higher degree fits better but predicts held-out runs worse.

    Within the family (each kept only when held-out runs show it): degrees up to
    :data:`MAX_DEGREE` (at most the number of runs less 3); a settling term
    ``c exp(-(t - t_0) / tau)`` (a warm-up); a step ``c H(t - t_step)`` in one of the rests
    between runs (a zero that jumps); and a local form, piecewise linear in time between knots
    in the middle of the rests (linear beyond the first and last), in place of the polynomial:
    a held-out run's drift is then the line between its neighbours' (a wandering zero).
    """

    #: Highest degree of the richer forms.
    MAX_DEGREE = 6

    name = "sensor_offset_drift"
    meaning = "the force zero drifts slowly"
    signature = "a slow residual that follows the recording time, not the load cycles"

    STRUCTURE = {"degree": None, "settling": False, "step": False, "knots_s": ()}

    def __init__(self, degree: int | None = None, settling: bool = False, step: bool = False,
                 knots_s: tuple[float, ...] = ()):
        #: Degree of the drift polynomial (``None``: from the number of runs; not used with knots).
        self.degree = degree
        #: Whether a settling (exponential) term is added.
        self.settling = bool(settling)
        #: Whether a step in a rest between runs is added.
        self.step = bool(step)
        #: Knots of the local (piecewise-linear) form, s on the recording's time axis (``()``: a polynomial).
        knots = tuple(float(k) for k in knots_s)
        if knots and (len(knots) < 2 or list(knots) != sorted(set(knots))):
            raise ValueError(f"sensor_offset_drift's knots must be at least two increasing times, got {knots!r}")
        self.knots_s = knots

    @property
    def form(self) -> str:
        if self.knots_s:
            text = f"force + piecewise linear in time, {len(self.knots_s)} knots in the rests"
        else:
            text = "force + Legendre polynomial of the recording time" + (
                f", degree {self.degree}" if self.degree is not None else "")
        return text + (" + a settling exp(-(t - t0)/tau)" if self.settling else "") + (
            " + a step in a rest" if self.step else "")

    def time_settings(self, problem) -> dict:
        out = {"knots_s": list(self.knots_s)} if self.knots_s else {"degree": self._degree(problem)}
        return out | ({"settling": True} if self.settling else {}) | ({"step": True} if self.step else {})


    def time_refinements(self, problem):
        richer = []
        if not self.knots_s:
            top = min(self.MAX_DEGREE, len(problem.runs) - 3)
            richer += [self.with_structure(degree=d) for d in range(self._degree(problem) + 1, top + 1)]
            rests = _rest_midpoints(problem)
            if len(rests) >= 2:
                richer.append(self.with_structure(knots_s=tuple(rests)))
        if not self.settling:
            richer.append(self.with_structure(settling=True))
        if not self.step and _rest_midpoints(problem):
            richer.append(self.with_structure(step=True))
        return tuple(richer)

    def time_alternatives(self, problem):
        """The local form: a polynomial extrapolates a wandering zero badly into the first and
        last runs held out, where lines between neighbours hold it."""
        rests = _rest_midpoints(problem)
        return (self.with_structure(knots_s=tuple(rests)),) if len(rests) >= 2 and not self.knots_s else ()

    def _degree(self, problem) -> int:
        if self.degree is not None:
            return self.degree
        return int(max(0, min(3, len(problem.runs) - 3)))

    def time_parameters(self, problem):
        t0, t1 = problem.time_span_s
        span = max(t1 - t0, 1e-9)
        params = []
        if self.settling:
            params.append(Nonlinear("drift_settling_time_s", 0.1 * span, 0.005 * span, span, log=True,
                                    grid=tuple(span * np.array([0.03, 0.1, 0.3]))))
        if self.step:
            rests = _rest_midpoints(problem) or [0.5 * (t0 + t1)]
            params.append(Nonlinear("drift_step_time_s", rests[len(rests) // 2], t0, t1, grid=tuple(rests)))
        return tuple(params)

    def additive_columns(self, problem, run, strain, strain_rate, theta):
        t0, t1 = problem.time_span_s
        out = []
        if self.knots_s:
            out += [(f"drift_knot{j}_N", column) for j, column in enumerate(_linear_pieces(run.t_s, np.array(self.knots_s)))]
        else:
            u = 2 * (run.t_s - t0) / max(t1 - t0, 1e-9) - 1
            for k in range(self._degree(problem) + 1):
                coef = np.zeros(k + 1)
                coef[k] = 1.0
                out.append((f"drift_P{k}_N", legendre.legval(u, coef)))
        if self.settling:
            out.append(("drift_settling_N", np.exp(-(run.t_s - t0) / theta["drift_settling_time_s"])))
        if self.step:
            out.append(("drift_step_N", (run.t_s > theta["drift_step_time_s"]).astype(float)))
        return out


def _rest_midpoints(problem) -> list[float]:
    """Middle of each gap between consecutive runs (or time blocks), in time order."""
    spans = sorted((float(r.t_s[0]), float(r.t_s[-1])) for r in problem.runs)
    return [0.5 * (a[1] + b[0]) for a, b in zip(spans, spans[1:])]


def _linear_pieces(t: np.ndarray, knots: np.ndarray) -> list[np.ndarray]:
    """Columns of the piecewise-linear functions of ``t`` with unit value at one knot and zero at
    the others, continued linearly beyond the first and last knot (so a line is held exactly)."""
    i = np.clip(np.searchsorted(knots, t) - 1, 0, knots.size - 2)
    w = (t - knots[i]) / (knots[i + 1] - knots[i])
    return [np.where(i == j, 1.0 - w, 0.0) + np.where(i + 1 == j, w, 0.0) for j in range(knots.size)]
