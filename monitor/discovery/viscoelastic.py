"""Relaxation branches in the time and the frequency domain.

A standard linear solid is a spring ``q0`` in parallel with one Maxwell branch (spring
``Delta = E_m1 - q0``, relaxation time ``tau = p1``): the Wiechert form of docs/physics.md §1,

    sigma_m = q0 eps + Delta m_tau(eps),    E*(w) = q0 + Delta i w tau / (1 + i w tau).

``m_tau`` is the stress of a Maxwell branch of unit modulus. It is linear in the strain
history, so a model with several branches (a Prony series) is linear in its moduli for given
relaxation times. The branch is computed with the core's exact simulator
(:func:`monitor.physics.simulate.simulate_force`) on the unit standard linear solid
``E_m1 = 2, E_m2 = 2, eta_m = 4 tau`` (``q0 = 1``, ``Delta = 1``): its rubber stress is
``eps + m_tau(eps)``.
"""
from __future__ import annotations

import numpy as np

from monitor.physics.inversion import rubber_from_observables
from monitor.physics.model import Belt, BeltGeometry, StandardLinearSolid
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["maxwell_stress", "maxwell_modulus", "sls_from_branches", "branches_from_sls", "sls_rows"]

#: Names of the standard linear solid's parameters in a parameter table.
SLS_NAMES = ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")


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
