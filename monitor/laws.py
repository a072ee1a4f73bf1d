"""Polynomial laws of the rubber parameters in load amplitude, frequency and temperature.

The paper fits each parameter (``eta_m``, ``E_m1``, ``E_m2``) against one variable at a time
(Tables 1, 3, 4; eqs. 5.1-5.3). This module holds those one-variable laws, both as printed
and as refit by least squares from the tables.

Errata (PHYSICS.md sections 3-4): eq. 5.1 is not the least-squares fit of Table 1 (its R^2
on the table is far below the printed one for ``E_m1`` and ``E_m2``); eq. 5.2's ``E_m1``
constant is about 100 MPa low. Table 2's forecast (5598.40, 1692.90, 24586.00) follows from
the printed eq. 5.1, not from the refit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import paper

__all__ = ["PolynomialLaw", "fit_law", "printed_laws", "refit_laws", "REFIT_DEGREES", "PARAMETERS"]

PARAMETERS = ("eta_m_MPa_s", "E_m1_MPa", "E_m2_MPa")

#: Degrees of the refits: quadratic in M and f; cubic, quadratic, linear in T (as the paper).
REFIT_DEGREES = {
    "amplitude_mm": {"eta_m_MPa_s": 2, "E_m1_MPa": 2, "E_m2_MPa": 2},
    "frequency_Hz": {"eta_m_MPa_s": 2, "E_m1_MPa": 2, "E_m2_MPa": 2},
    "temperature_C": {"eta_m_MPa_s": 3, "E_m1_MPa": 2, "E_m2_MPa": 1},
}


@dataclass(frozen=True)
class PolynomialLaw:
    """``p(v) = c[0] v^d + ... + c[d]`` of one parameter in one variable.

    Parameters
    ----------
    parameter : str
        e.g. ``"E_m1_MPa"``.
    variable : str
        ``"amplitude_mm"``, ``"frequency_Hz"`` or ``"temperature_C"``.
    coefficients : tuple of float
        Highest power first.
    domain : (float, float)
        Range of the data the law was fitted to; outside it a value is an extrapolation.
    """

    parameter: str
    variable: str
    coefficients: tuple[float, ...]
    domain: tuple[float, float]

    def __call__(self, value):
        return np.polyval(self.coefficients, np.asarray(value, dtype=float))

    def in_domain(self, value, tolerance: float = 1e-9):
        """True where ``value`` lies within the fitted range."""
        v = np.asarray(value, dtype=float)
        lo, hi = self.domain
        span = (hi - lo) * tolerance
        return (v >= lo - span) & (v <= hi + span)

    def r2(self, x, y) -> float:
        """Coefficient of determination of this law on data ``(x, y)`` (may be negative)."""
        y = np.asarray(y, dtype=float)
        resid = y - self(x)
        return float(1.0 - resid @ resid / np.sum((y - y.mean()) ** 2))

    def __str__(self) -> str:
        d = len(self.coefficients) - 1
        terms = [f"{c:+.5g}*{self.variable}^{d - i}" if d - i > 1 else (f"{c:+.5g}*{self.variable}" if d - i == 1 else f"{c:+.5g}")
                 for i, c in enumerate(self.coefficients)]
        return f"{self.parameter}({self.variable}) = " + " ".join(terms)


def fit_law(x, y, degree: int, parameter: str, variable: str) -> PolynomialLaw:
    """Least-squares polynomial law of ``y`` in ``x``."""
    x = np.asarray(x, dtype=float)
    coef = np.polyfit(x, np.asarray(y, dtype=float), degree)
    return PolynomialLaw(parameter, variable, tuple(float(c) for c in coef), (float(x.min()), float(x.max())))


def printed_laws() -> dict[str, dict[str, PolynomialLaw]]:
    """The paper's eqs. 5.1-5.3 as printed: ``{variable: {parameter: law}}``."""
    return {
        var: {
            par: PolynomialLaw(par, var, tuple(coefs), paper.LAW_DOMAIN[var])
            for par, coefs in laws.items()
        }
        for var, laws in paper.PRINTED_LAWS.items()
    }


def refit_laws() -> dict[str, dict[str, PolynomialLaw]]:
    """Least-squares refits of Tables 1, 3 and 4, degrees :data:`REFIT_DEGREES`."""
    out: dict[str, dict[str, PolynomialLaw]] = {}
    for var, table in paper.LAW_TABLES.items():
        out[var] = {
            par: fit_law(table[var], table[par], REFIT_DEGREES[var][par], par, var) for par in PARAMETERS
        }
    return out
