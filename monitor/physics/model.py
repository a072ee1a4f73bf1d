"""The composite belt model: Kelvin cords in parallel with a standard-linear-solid matrix.

Paper eqs. 3.1-3.10, restated and corrected in docs/physics.md §1.

Errata handled here (docs/physics.md §3):

* eq. 3.1 prints the dashpot acting on ``eps_m1``; it acts on ``eps_m2`` (the strain of
  the Kelvin unit), which is what :class:`StandardLinearSolid` implements;
* eq. 3.10 drops the cross-section ``S`` from the static term; :meth:`Belt.steady_state`
  multiplies every term by its area;
* eq. 4.6 prints the cosine coefficient equal to the sine coefficient; the loss term is
  ``w M S_m (q1 - q0 p1) / (L (1 + w^2 p1^2))`` (:meth:`StandardLinearSolid.loss_modulus`).

Units: force N, displacement mm, time s, moduli MPa, damping MPa*s, areas mm^2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BeltGeometry",
    "KelvinCords",
    "StandardLinearSolid",
    "StandardLinearSolidArray",
    "Belt",
    "FourierCoefficients",
    "ST1600_GEOMETRY",
    "ST1600_CORDS",
    "SECTION4_RUBBER",
    "TABLE_RUBBER",
]


@dataclass(frozen=True)
class BeltGeometry:
    """Cross-section and gauge length of a belt specimen.

    Defaults are the paper's ST1600 test specimen (docs/physics.md §1).

    Parameters
    ----------
    gauge_length_mm : float
        Free length between the clamps, ``L``.
    width_mm, thickness_mm : float
        Outer dimensions of the section; ``S = width * thickness``.
    cord_count : int
        Number of steel cords, ``n``.
    cord_diameter_mm : float
        Diameter of one cord; ``S_f = pi d^2 / 4``.
    """

    gauge_length_mm: float = 1000.0
    width_mm: float = 75.0
    thickness_mm: float = 17.0
    cord_count: int = 6
    cord_diameter_mm: float = 5.0

    def __post_init__(self) -> None:
        for name in ("gauge_length_mm", "width_mm", "thickness_mm", "cord_diameter_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if int(self.cord_count) != self.cord_count or self.cord_count < 0:
            raise ValueError(f"cord_count must be a non-negative integer, got {self.cord_count!r}")
        if self.matrix_area_mm2 <= 0:
            raise ValueError("the cords fill the whole section: no rubber matrix is left")

    @property
    def cord_area_mm2(self) -> float:
        """Section of one cord, ``S_f``."""
        return math.pi * self.cord_diameter_mm**2 / 4.0

    @property
    def section_area_mm2(self) -> float:
        """Whole section, ``S``."""
        return self.width_mm * self.thickness_mm

    @property
    def matrix_area_mm2(self) -> float:
        """Rubber section, ``S_m = S - n S_f``."""
        return self.section_area_mm2 - self.cord_count * self.cord_area_mm2

    @property
    def total_cord_area_mm2(self) -> float:
        """Section of all cords, ``n S_f``."""
        return self.cord_count * self.cord_area_mm2


@dataclass(frozen=True)
class KelvinCords:
    """Identical Kelvin cords, ``sigma_f = E_f eps + eta_f deps/dt``.

    Parameters
    ----------
    modulus_MPa : float
        ``E_f``; the paper identifies 9735.3 MPa (eq. 4.5).
    damping_MPa_s : float
        ``eta_f``; the paper identifies 683.9 MPa*s.
    """

    modulus_MPa: float = 9735.3
    damping_MPa_s: float = 683.9

    def __post_init__(self) -> None:
        if not (math.isfinite(self.modulus_MPa) and self.modulus_MPa >= 0):
            raise ValueError(f"cord modulus must be finite and >= 0, got {self.modulus_MPa!r}")
        if not (math.isfinite(self.damping_MPa_s) and self.damping_MPa_s >= 0):
            raise ValueError(f"cord damping must be finite and >= 0, got {self.damping_MPa_s!r}")


@dataclass(frozen=True)
class StandardLinearSolid:
    """Rubber matrix: spring ``E_m1`` in series with a Kelvin unit (``E_m2`` parallel ``eta_m``).

    Differential form ``sigma + p1 dsigma/dt = q0 eps + q1 deps/dt`` with
    ``p1 = eta_m/(E_m1+E_m2)``, ``q0 = E_m1 E_m2/(E_m1+E_m2)``, ``q1 = eta_m E_m1/(E_m1+E_m2)``.

    Parameters
    ----------
    E_m1_MPa : float
        Instantaneous (glassy) modulus, the series spring.
    E_m2_MPa : float
        Spring of the Kelvin unit.
    eta_m_MPa_s : float
        Dashpot of the Kelvin unit.
    """

    E_m1_MPa: float
    E_m2_MPa: float
    eta_m_MPa_s: float

    def __post_init__(self) -> None:
        for name in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    @property
    def p1(self) -> float:
        """``p1 = eta_m / (E_m1 + E_m2)``, equal to the relaxation time in s."""
        return self.eta_m_MPa_s / (self.E_m1_MPa + self.E_m2_MPa)

    @property
    def q0(self) -> float:
        """Relaxed (long-time) modulus ``E_m1 E_m2 / (E_m1 + E_m2)`` in MPa."""
        return self.E_m1_MPa * self.E_m2_MPa / (self.E_m1_MPa + self.E_m2_MPa)

    @property
    def q1(self) -> float:
        """``q1 = eta_m E_m1 / (E_m1 + E_m2)`` in MPa*s."""
        return self.eta_m_MPa_s * self.E_m1_MPa / (self.E_m1_MPa + self.E_m2_MPa)

    @property
    def relaxation_time_s(self) -> float:
        """``tau = p1``: the time constant of stress relaxation and of start-up transients."""
        return self.p1

    def complex_modulus(self, omega):
        """``E*(w) = (q0 + i w q1) / (1 + i w p1)`` in MPa; ``omega`` in rad/s."""
        omega = np.asarray(omega, dtype=float)
        return (self.q0 + 1j * omega * self.q1) / (1.0 + 1j * omega * self.p1)

    def storage_modulus(self, omega):
        """``E'(w) = (q0 + q1 w^2 p1) / (1 + w^2 p1^2)`` in MPa."""
        omega = np.asarray(omega, dtype=float)
        p1 = self.p1
        return (self.q0 + self.q1 * omega**2 * p1) / (1.0 + omega**2 * p1**2)

    def loss_modulus(self, omega):
        """``E''(w) = w (q1 - q0 p1) / (1 + w^2 p1^2)`` in MPa (eq. 4.6 corrected)."""
        omega = np.asarray(omega, dtype=float)
        p1 = self.p1
        return omega * (self.q1 - self.q0 * p1) / (1.0 + omega**2 * p1**2)

    def loss_factor(self, omega):
        """``tan(delta) = E'' / E'``."""
        return self.loss_modulus(omega) / self.storage_modulus(omega)

    def scaled(self, stiffness: float = 1.0, damping: float = 1.0) -> "StandardLinearSolid":
        """A copy with both springs times ``stiffness`` and the dashpot times ``damping``."""
        return StandardLinearSolid(
            self.E_m1_MPa * stiffness, self.E_m2_MPa * stiffness, self.eta_m_MPa_s * damping
        )


@dataclass(frozen=True)
class FourierCoefficients:
    """Steady-state force ``F(t) = a0 + a1 cos(wt) + b1 sin(wt)`` under ``x = M sin(wt) + x0``.

    Values may be scalars or arrays of one shape.
    """

    a0_N: np.ndarray | float
    a1_N: np.ndarray | float
    b1_N: np.ndarray | float


#: ST1600 specimen of the paper (docs/physics.md §1).
ST1600_GEOMETRY = BeltGeometry()
#: Cord parameters identified in the paper, eq. 4.5.
ST1600_CORDS = KelvinCords()
#: Rubber parameters of the paper's section 4 (f 0.1 Hz, M 1.4 mm, x0 1.9 mm).
SECTION4_RUBBER = StandardLinearSolid(684.6, 2059.7, 5487.4)
#: Table-level rubber parameters at the reference point (f 0.1 Hz, M 1.25 mm, 20 degC).
TABLE_RUBBER = StandardLinearSolid(1740.69, 19332.34, 5726.50)


def _loading(amplitude_mm, frequency_Hz, offset_mm):
    """``M``, ``w = 2 pi f`` and ``x0`` as float arrays of one shape."""
    M, f, x0 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (amplitude_mm, frequency_Hz, offset_mm)))
    return M, 2 * np.pi * f, x0


@dataclass(frozen=True)
class Belt:
    """A steel-cord belt: geometry, cords and rubber matrix, strained equally (``eps = x/L``).

    Force ``F = n S_f sigma_f + S_m sigma_m`` (N).
    """

    rubber: StandardLinearSolid = field(default=SECTION4_RUBBER)
    cords: KelvinCords = field(default=ST1600_CORDS)
    geometry: BeltGeometry = field(default=ST1600_GEOMETRY)

    def cord_coefficients(self, amplitude_mm, frequency_Hz, offset_mm) -> FourierCoefficients:
        """Steady-state coefficients of the cords alone (eq. 4.2 for all ``n`` cords)."""
        amplitude_mm, omega, offset_mm = _loading(amplitude_mm, frequency_Hz, offset_mm)
        k = self.geometry.total_cord_area_mm2 / self.geometry.gauge_length_mm
        return FourierCoefficients(
            a0_N=k * offset_mm * self.cords.modulus_MPa,
            a1_N=k * amplitude_mm * omega * self.cords.damping_MPa_s,
            b1_N=k * amplitude_mm * self.cords.modulus_MPa,
        )

    def rubber_coefficients(self, amplitude_mm, frequency_Hz, offset_mm) -> FourierCoefficients:
        """Steady-state coefficients of the rubber matrix alone (eq. 4.6 corrected)."""
        amplitude_mm, omega, offset_mm = _loading(amplitude_mm, frequency_Hz, offset_mm)
        k = self.geometry.matrix_area_mm2 / self.geometry.gauge_length_mm
        return FourierCoefficients(
            a0_N=k * offset_mm * self.rubber.q0,
            a1_N=k * amplitude_mm * self.rubber.loss_modulus(omega),
            b1_N=k * amplitude_mm * self.rubber.storage_modulus(omega),
        )

    def steady_state(self, amplitude_mm, frequency_Hz, offset_mm) -> FourierCoefficients:
        """Steady-state coefficients of the whole belt (eq. 3.10 with ``S`` restored).

        Parameters
        ----------
        amplitude_mm : float or array
            ``M``.
        frequency_Hz : float or array
            ``f``; ``w = 2 pi f``.
        offset_mm : float or array
            ``x0``.
        """
        cords = self.cord_coefficients(amplitude_mm, frequency_Hz, offset_mm)
        rubber = self.rubber_coefficients(amplitude_mm, frequency_Hz, offset_mm)
        return FourierCoefficients(
            a0_N=cords.a0_N + rubber.a0_N,
            a1_N=cords.a1_N + rubber.a1_N,
            b1_N=cords.b1_N + rubber.b1_N,
        )

    def steady_state_force(self, t_s, amplitude_mm, frequency_Hz, offset_mm):
        """Steady-state force at times ``t_s`` under ``x = M sin(wt) + x0``."""
        c = self.steady_state(amplitude_mm, frequency_Hz, offset_mm)
        wt = 2 * np.pi * np.asarray(frequency_Hz, float) * np.asarray(t_s, float)
        return c.a0_N + c.a1_N * np.cos(wt) + c.b1_N * np.sin(wt)


@dataclass(frozen=True)
class StandardLinearSolidArray(StandardLinearSolid):
    """A :class:`StandardLinearSolid` whose parameters are arrays of one shape.

    One rubber per window (e.g. a law's prediction at every window's operating point); every
    property and modulus of the parent then works element-wise, and so does
    :meth:`Belt.steady_state`.
    """

    def __post_init__(self) -> None:
        for name in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value) & (value > 0)):
                raise ValueError(f"{name} must be positive and finite everywhere")
            object.__setattr__(self, name, value)
