"""Time-domain simulation of the belt for an arbitrary displacement history.

The rubber matrix is written in its internal state, the strain ``eps_2`` of the Kelvin unit:

    eta_m deps_2/dt = E_m1 (eps - eps_2) - E_m2 eps_2,    sigma_m = E_m1 (eps - eps_2),

a first-order linear ODE with time constant ``tau = eta_m/(E_m1+E_m2)`` driven by the strain
``eps = x/L``. Between two samples the displacement is taken as the cubic Hermite
interpolant of the sampled positions and velocities; the ODE is then integrated *exactly*
over each interval (no time-stepping error), so the only approximation is the Hermite
interpolation of ``x``, whose error is ``O(h^4)``. The update is a linear recursion
``eps_2[k+1] = exp(-h/tau) eps_2[k] + g[k]``, evaluated for all samples at once by a
first-order IIR filter (``scipy.signal.lfilter``): a month of samples at 20 Hz takes seconds.

Long histories can be simulated in chunks: :class:`SimulationState` carries the internal
state from the end of one chunk to the start of the next, with no loss of exactness.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import lfilter

from monitor.physics.model import Belt

__all__ = ["SimulationState", "Simulation", "simulate_force", "exponential_moments"]


@dataclass(frozen=True)
class SimulationState:
    """Internal state of the rubber matrix at one instant.

    Parameters
    ----------
    kelvin_strain : float
        ``eps_2``, strain of the Kelvin unit (dimensionless).
    """

    kelvin_strain: float = 0.0

    @classmethod
    def at_rest(cls) -> "SimulationState":
        """Unstrained and unrelaxed: a sudden first displacement meets the glassy modulus."""
        return cls(0.0)

    @classmethod
    def relaxed(cls, belt: Belt, displacement_mm: float) -> "SimulationState":
        """Fully relaxed at a held displacement (the matrix carries ``q0 eps``)."""
        r = belt.rubber
        eps = displacement_mm / belt.geometry.gauge_length_mm
        return cls(eps * r.E_m1_MPa / (r.E_m1_MPa + r.E_m2_MPa))


@dataclass(frozen=True)
class Simulation:
    """Result of :func:`simulate_force`.

    Attributes
    ----------
    force_N : ndarray
        Total belt force at each sample.
    rubber_stress_MPa : ndarray
        ``sigma_m`` at each sample.
    final_state : SimulationState
        State at the last sample, to continue with the next chunk.
    """

    force_N: np.ndarray
    rubber_stress_MPa: np.ndarray
    final_state: SimulationState


def exponential_moments(a: float) -> np.ndarray:
    """``J_j(a) = integral_0^1 exp(-a (1 - s)) s^j ds`` for ``j = 0..3``.

    A power series for small ``a`` (where the recurrence cancels),
    ``J_j = sum_n (-a)^n j!/(j+n+1)!``, and the stable upward recurrence
    ``J_j = (1 - j J_{j-1}) / a`` otherwise. Plain floats: it runs once per simulation.

    Parameters
    ----------
    a : float
        ``h / tau``, the sample interval in units of the relaxation time (>= 0).

    Returns
    -------
    ndarray, shape (4,)
    """
    a = float(a)
    if a < 4.0:
        out = []
        for j in range(4):
            term = total = 1.0 / (j + 1)  # n = 0: j!/(j+1)!
            for n in range(1, 60):  # terms fall as a^n/n!: at most ~45 for a < 4
                term *= -a / (j + n + 1)
                total += term
                if abs(term) <= 1e-17 * abs(total):
                    break
            out.append(total)
        return np.array(out)
    out = [-math.expm1(-a) / a]
    for j in range(1, 4):
        out.append((1.0 - j * out[-1]) / a)
    return np.array(out)


def _hermite_weights(a: float) -> np.ndarray:
    """Weights of (x_k, h v_k, x_{k+1}, h v_{k+1}) in ``integral_0^1 exp(-a(1-s)) x(s) ds``."""
    j0, j1, j2, j3 = exponential_moments(a)
    return np.array(
        [
            2 * j3 - 3 * j2 + j0,  # h00 = 2s^3 - 3s^2 + 1
            j3 - 2 * j2 + j1,  # h10 = s^3 - 2s^2 + s
            -2 * j3 + 3 * j2,  # h01 = -2s^3 + 3s^2
            j3 - j2,  # h11 = s^3 - s^2
        ]
    )


def _uniform_step(t_s: np.ndarray) -> float:
    if t_s.ndim != 1 or t_s.size < 2:
        raise ValueError("t_s must be a 1-D array of at least two sample times")
    steps = np.diff(t_s)
    h = float(np.mean(steps))
    if not np.isfinite(h) or h <= 0:
        raise ValueError("sample times must increase")
    if np.max(np.abs(steps - h)) > 1e-6 * h:
        raise ValueError("the simulator needs uniformly spaced samples; simulate each segment apart")
    return h


def simulate_force(
    belt: Belt,
    t_s,
    displacement_mm,
    velocity_mm_s=None,
    initial_state: SimulationState | None = None,
) -> Simulation:
    """Force of the belt driven by a sampled displacement history.

    Parameters
    ----------
    belt : Belt
        Model to simulate.
    t_s : array, shape (n,)
        Uniformly spaced sample times.
    displacement_mm : array, shape (n,)
        ``x(t)`` at the samples.
    velocity_mm_s : array, shape (n,), optional
        ``dx/dt`` at the samples. Give it when known (a prescribed motion): the simulation
        is then accurate to ``O(h^4)``. Otherwise it is taken from a cubic spline of ``x``.
    initial_state : SimulationState, optional
        State at ``t_s[0]``; default :meth:`SimulationState.at_rest`.

    Returns
    -------
    Simulation
    """
    t_s = np.asarray(t_s, dtype=float)
    x = np.asarray(displacement_mm, dtype=float)
    if x.shape != t_s.shape:
        raise ValueError("t_s and displacement_mm must have the same shape")
    h = _uniform_step(t_s)
    if velocity_mm_s is None:
        v = CubicSpline(t_s, x).derivative()(t_s)
    else:
        v = np.asarray(velocity_mm_s, dtype=float)
        if v.shape != x.shape:
            raise ValueError("velocity_mm_s must have the same shape as displacement_mm")
    state = initial_state or SimulationState.at_rest()

    g, r = belt.geometry, belt.rubber
    L = g.gauge_length_mm
    eps = x / L
    deps = v / L
    tau = r.relaxation_time_s
    a = h / tau
    decay = np.exp(-a)
    w00, w10, w01, w11 = _hermite_weights(a)
    # eps_2[k+1] = decay eps_2[k] + (E_m1/eta_m) h * integral(exp(-(h-s)/tau) eps(s) ds)/h
    gain = r.E_m1_MPa / r.eta_m_MPa_s * h
    drive = gain * (w00 * eps[:-1] + w10 * h * deps[:-1] + w01 * eps[1:] + w11 * h * deps[1:])
    kelvin = np.empty_like(eps)
    kelvin[0] = state.kelvin_strain
    if eps.size > 1:
        kelvin[1:], _ = lfilter([1.0], [1.0, -decay], drive, zi=[decay * state.kelvin_strain])
    rubber_stress = r.E_m1_MPa * (eps - kelvin)
    cord_stress = belt.cords.modulus_MPa * eps + belt.cords.damping_MPa_s * deps
    force = g.total_cord_area_mm2 * cord_stress + g.matrix_area_mm2 * rubber_stress
    return Simulation(force, rubber_stress, SimulationState(float(kelvin[-1])))
