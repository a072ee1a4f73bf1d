"""The degumming model of the simulators (docs/physics.md §7).

Degumming is the loss of adhesion between the rubber matrix and the steel cords. A debonded
fraction ``d(t)`` - 0 before the onset, then growing at ``rate_per_day`` (e.g. linearly to 0.05
over 10 days) up to a maximum - scales the rubber's springs by ``(1 - d)``, because debonded
matrix no longer carries load together with the cords, and its dashpot by ``(1 + g d)``,
because slip at the debonded interface dissipates energy (``g``, the dissipation gain, 1 by
default)::

    E_m1 -> (1 - d) E_m1,   E_m2 -> (1 - d) E_m2,   eta_m -> (1 + g d) eta_m,   cords unchanged

The relaxed modulus ``q0`` falls by exactly ``d``, the storage modulus ``E'`` by slightly less,
and ``tau`` rises by ``(1 + g d)/(1 - d)``, which raises the loss factor over the laws' domain.
This is the simplest model with the two signatures detection needs - stiffness loss together
with a rising loss factor - and what tells degumming from a load-cell gain error (every force
term scaled alike, loss factor unchanged). Both simulators use it: the recordings
(:mod:`monitor.datasets.simulation`, ``d`` in the truth as ``stiffness_loss``) and the
window-level belts (:mod:`monitor.datasets.evaluation`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.datasets.parsing import DAY_S, parse_time, read_number, read_table
from monitor.physics.model import StandardLinearSolid

__all__ = ["Degumming"]


@dataclass(frozen=True)
class Degumming:
    """Debonded fraction ``d(t)``: 0 before ``onset_s``, then ``rate_per_day`` per day, at most ``maximum``.

    Parameters
    ----------
    onset_s : float
        When debonding starts (s from the scenario start).
    rate_per_day : float
        Growth of ``d`` per day.
    maximum : float
        Largest ``d`` (at most 0.95).
    dissipation_gain : float
        ``g``: the dashpot is scaled by ``1 + g d``.
    """

    onset_s: float
    rate_per_day: float
    maximum: float = 0.95
    dissipation_gain: float = 1.0

    @classmethod
    def from_mapping(cls, data, name: str = "degumming", start_ns: int = 0) -> "Degumming":
        """From a scenario's ``[belts.degumming]`` table (``onset``, ``rate_per_day``, ``max``, ``dissipation_gain``).

        Raises
        ------
        ConfigError
        """
        g = read_table(data, name, {"onset", "rate_per_day", "max", "dissipation_gain"})
        return cls(
            parse_time(g.get("onset", 0.0), start_ns, f"{name}.onset"),
            read_number(g.get("rate_per_day", 0.005), f"{name}.rate_per_day", low=0.0),
            read_number(g.get("max", 0.95), f"{name}.max", low=0.0, high=0.95),
            read_number(g.get("dissipation_gain", 1.0), f"{name}.dissipation_gain", low=0.0),
        )

    def fraction(self, t_s) -> np.ndarray:
        """``d`` at ``t_s`` (s from the scenario start)."""
        t = np.asarray(t_s, dtype=float)
        return np.clip((t - self.onset_s) / DAY_S * self.rate_per_day, 0.0, self.maximum)

    def apply(self, rubber: StandardLinearSolid, d: float) -> StandardLinearSolid:
        """The rubber with debonded fraction ``d``."""
        return rubber.scaled(stiffness=1.0 - d, damping=1.0 + self.dissipation_gain * d)
