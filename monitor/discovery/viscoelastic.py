"""Relaxation branches in the time and the frequency domain.

A standard linear solid is a spring ``q0`` in parallel with one Maxwell branch (spring
``Delta = E_m1 - q0``, relaxation time ``tau = p1``): the Wiechert form of docs/physics.md §1,

    sigma_m = q0 eps + Delta m_tau(eps),    E*(w) = q0 + Delta i w tau / (1 + i w tau).

``m_tau`` is the stress of a Maxwell branch of unit modulus. It is linear in the strain
history, so a model with several branches (a Prony series) is linear in its moduli for given
relaxation times. The branch is the rubber stress, less ``eps``, of the unit standard linear
solid ``E_m1 = 2, E_m2 = 2, eta_m = 4 tau`` (``q0 = 1``, ``Delta = 1``) as the core's exact
simulator computes it (:func:`monitor.physics.simulate.simulate_force`: the Kelvin strain
integrated exactly between samples of a Hermite-interpolated motion); :class:`BranchDrive`
holds what the integration needs of a run's motion, computed once for the many relaxation
times a fit tries, with the very operations of the simulator (the tests hold the two equal
bit for bit).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from monitor.physics.inversion import rubber_from_observables
from monitor.physics.model import Belt, BeltGeometry, StandardLinearSolid
from monitor.physics.simulate import SimulationState, exponential_moments, simulate_force

__all__ = ["maxwell_stress", "maxwell_modulus", "sls_from_branches", "branches_from_sls", "sls_rows", "BranchDrive"]

#: Names of the standard linear solid's parameters in a parameter table.
SLS_NAMES = ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")


@dataclass(frozen=True, eq=False)
class BranchDrive:
    """A run's motion as the branch integration uses it, for any relaxation time.

    Attributes
    ----------
    step_s : float
        The uniform sample interval (as the simulator takes it, the mean of the steps).
    strain : ndarray
        ``eps = x/L``.
    start, start_rate, end, end_rate : ndarray
        ``eps_k``, ``h deps_k``, ``eps_{k+1}`` and ``h deps_{k+1}`` of every interval.
    """

    step_s: float
    strain: np.ndarray
    start: np.ndarray
    start_rate: np.ndarray
    end: np.ndarray
    end_rate: np.ndarray

    @classmethod
    def of(cls, t_s, displacement_mm, velocity_mm_s, geometry: BeltGeometry) -> "BranchDrive":
        t = np.asarray(t_s, dtype=float)
        steps = np.diff(t)
        h = float(np.mean(steps))
        if t.size < 2 or not h > 0 or np.max(np.abs(steps - h)) > 1e-6 * h:
            raise ValueError("the branch needs uniformly spaced samples")
        L = geometry.gauge_length_mm
        eps = np.asarray(displacement_mm, dtype=float) / L
        deps = np.asarray(velocity_mm_s, dtype=float) / L
        return cls(h, eps, eps[:-1], h * deps[:-1], eps[1:], h * deps[1:])

    def stress(self, relaxation_time_s: float) -> np.ndarray:
        """:func:`maxwell_stress` of this motion."""
        tau = float(relaxation_time_s)
        a = self.step_s / tau
        decay = np.exp(-a)
        j0, j1, j2, j3 = exponential_moments(a)
        w00, w10, w01, w11 = 2 * j3 - 3 * j2 + j0, j3 - 2 * j2 + j1, -2 * j3 + 3 * j2, j3 - j2
        # the unit solid: E_m1 = 2, eta_m = 4 tau, relaxed at the first strain (kelvin strain eps_0 / 2)
        gain = 2.0 / (4.0 * tau) * self.step_s
        eps = self.strain
        kelvin = np.empty_like(eps)
        kelvin[0] = eps[0] * 2.0 / (2.0 + 2.0)
        if eps.size > 1:
            drive = gain * (w00 * self.start + w10 * self.start_rate + w01 * self.end + w11 * self.end_rate)
            kelvin[1:], _ = lfilter([1.0], [1.0, -decay], drive, zi=[decay * kelvin[0]])
        return 2.0 * (eps - kelvin) - eps


def maxwell_stress(t_s, displacement_mm, velocity_mm_s, relaxation_time_s: float, geometry: BeltGeometry) -> np.ndarray:
    """Stress (per unit modulus) of a Maxwell branch strained by ``eps = x/L``.

    The branch starts unstressed (relaxed at the first displacement), so a run that begins
    in another state differs from this by ``c exp(-(t - t0)/tau)``.

    Parameters
    ----------
    t_s, displacement_mm, velocity_mm_s : array, (n,)
        Uniform sample times, displacement and its rate.
    relaxation_time_s : float
    geometry : BeltGeometry
        Supplies the gauge length ``L``.

    Returns
    -------
    ndarray, (n,)
        ``m_tau(eps)``, dimensionless (MPa per MPa of branch modulus).
    """
    unit = Belt(rubber=StandardLinearSolid(2.0, 2.0, 4.0 * relaxation_time_s), geometry=geometry)
    x = np.asarray(displacement_mm, dtype=float)
    start = SimulationState.relaxed(unit, float(x[0]))
    sim = simulate_force(unit, t_s, x, velocity_mm_s, initial_state=start)
    return sim.rubber_stress_MPa - x / geometry.gauge_length_mm


def maxwell_modulus(omega, relaxation_time_s) -> np.ndarray:
    """``i w tau / (1 + i w tau)``: complex modulus of a unit Maxwell branch."""
    wt = 1j * np.asarray(omega, dtype=float) * relaxation_time_s
    return wt / (1.0 + wt)


def sls_from_branches(relaxed_MPa: float, branch_MPa: float, relaxation_time_s: float) -> StandardLinearSolid:
    """The standard linear solid ``q0 + Delta m_tau``: ``E_m1 = q0 + Delta``, ``E_m2 = q0 E_m1 / Delta``,
    ``eta_m = tau (E_m1 + E_m2)`` (docs/physics.md §2).

    Computed by the core's inversion at ``w tau = 1``, where ``E' = q0 + Delta/2`` and
    ``E'' = Delta/2``. Raises ``ValueError`` unless both moduli are positive.
    """
    half = 0.5 * branch_MPa
    moduli = rubber_from_observables(relaxed_MPa, relaxed_MPa + half, half, 1.0 / relaxation_time_s)
    return StandardLinearSolid(*map(float, moduli))


def sls_rows(relaxed_MPa: float, branch_MPa: float, relaxation_time_s: float) -> list[dict]:
    """Rows ``E_m1_MPa, E_m2_MPa, eta_m_MPa_s`` of a parameter table (no standard error).

    A modulus at its bound of zero leaves no standard linear solid: the rows then hold no value
    and the reason.
    """
    if not branch_MPa > 0:
        reason = "the branch modulus is zero: no relaxation, so no standard linear solid"
    elif not relaxed_MPa > 0:
        reason = "the relaxed modulus is zero (E_m2 = 0): no standard linear solid"
    else:
        rubber = sls_from_branches(relaxed_MPa, branch_MPa, relaxation_time_s)
        values = (rubber.E_m1_MPa, rubber.E_m2_MPa, rubber.eta_m_MPa_s)
        return [{"name": n, "value": float(v), "standard_error": None} for n, v in zip(SLS_NAMES, values)]
    return [{"name": n, "value": None, "standard_error": None, "reason": reason} for n in SLS_NAMES]


def branches_from_sls(rubber: StandardLinearSolid) -> tuple[float, float, float]:
    """``(q0, Delta, tau)`` of a standard linear solid."""
    return rubber.q0, rubber.E_m1_MPa - rubber.q0, rubber.relaxation_time_s
