"""Polynomial laws of the rubber parameters in load amplitude, frequency and temperature.

The paper fits each parameter (``eta_m``, ``E_m1``, ``E_m2``) against one variable at a time
(Tables 1, 3, 4; eqs. 5.1-5.3). This module holds those one-variable laws, both as printed
and as refit by least squares from the tables.

Errata (docs/physics.md §3-4): eq. 5.1 is not the least-squares fit of Table 1 (its R^2
on the table is far below the printed one for ``E_m1`` and ``E_m2``); eq. 5.2's ``E_m1``
constant is about 100 MPa low. Table 2's forecast (5598.40, 1692.90, 24586.00) follows from
the printed eq. 5.1, not from the refit.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.physics import paper
from monitor.physics.model import StandardLinearSolid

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


#: Variables of a combined law, in argument order.
VARIABLES = ("amplitude_mm", "frequency_Hz", "temperature_C")


@dataclass(frozen=True)
class LawPrediction:
    """Rubber parameters predicted by a :class:`CombinedLaw`.

    Attributes
    ----------
    values : dict
        ``{parameter: ndarray}`` for ``eta_m_MPa_s``, ``E_m1_MPa``, ``E_m2_MPa``.
    extrapolated : ndarray of bool
        True where any variable lies outside the law's domain.
    """

    values: dict
    extrapolated: np.ndarray

    def rubber(self, index=()) -> StandardLinearSolid:
        """The standard linear solid at one point (``index`` into the arrays)."""
        return StandardLinearSolid(
            float(np.asarray(self.values["E_m1_MPa"])[index]),
            float(np.asarray(self.values["E_m2_MPa"])[index]),
            float(np.asarray(self.values["eta_m_MPa_s"])[index]),
        )


@dataclass(frozen=True)
class CombinedLaw:
    """One prediction ``P(M, f, T)`` from three one-variable laws.

    Rule (stated, since the paper gives none): each one-variable law acts as a factor
    relative to the shared reference point (M 1.25 mm, f 0.1 Hz, T 20 degC),

        P(M, f, T) = P_ref * p_M(M)/p_M(M_ref) * p_f(f)/p_f(f_ref) * p_T(T)/p_T(T_ref),

    with ``P_ref`` the median of the three tables at the reference point (they disagree
    there: ``E_m1`` is 1789.69 in Table 1 and 1740.69 in Table 3, docs/physics.md §4).
    Factors keep each table's *shape* while one value anchors the level. Outside
    :data:`paper.LAW_DOMAIN` a prediction is flagged as an extrapolation.

    Parameters
    ----------
    laws : dict
        ``{variable: {parameter: PolynomialLaw}}`` for the three :data:`VARIABLES`.
    reference_point : dict
        ``{variable: value}``.
    reference_values : dict
        ``{parameter: P_ref}``.
    """

    laws: dict
    reference_point: dict
    reference_values: dict

    @classmethod
    def from_paper(cls, source: str = "refit") -> "CombinedLaw":
        """The ST1600 law of the paper, from the refit tables or the printed equations."""
        if source == "refit":
            laws = refit_laws()
        elif source == "printed":
            laws = printed_laws()
        else:
            raise ValueError(f"source must be 'refit' or 'printed', got {source!r}")
        ref = dict(paper.REFERENCE_POINT)
        values = {}
        for par in PARAMETERS:
            at_ref = [
                float(paper.TABLE1.loc[paper.TABLE1.amplitude_mm == ref["amplitude_mm"], par].iloc[0]),
                float(paper.TABLE3.loc[paper.TABLE3.frequency_Hz == ref["frequency_Hz"], par].iloc[0]),
                float(paper.TABLE4.loc[paper.TABLE4.temperature_C == ref["temperature_C"], par].iloc[0]),
            ]
            values[par] = float(np.median(at_ref))
        return cls(laws, ref, values)

    def domain(self) -> dict:
        """``{variable: (low, high)}``: the intersection of the laws' domains."""
        out = {}
        for var in VARIABLES:
            lows, highs = zip(*(law.domain for law in self.laws[var].values()))
            out[var] = (max(lows), min(highs))
        return out

    def in_domain(self, amplitude_mm, frequency_Hz, temperature_C) -> np.ndarray:
        """True where every variable lies within the laws' domain."""
        args = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (amplitude_mm, frequency_Hz, temperature_C)))
        ok = np.ones(args[0].shape, dtype=bool)
        for var, value in zip(VARIABLES, args):
            for law in self.laws[var].values():
                ok &= law.in_domain(value)
        return ok

    def predict(self, amplitude_mm, frequency_Hz, temperature_C) -> LawPrediction:
        """Parameters at the given operating points (arrays broadcast together)."""
        args = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (amplitude_mm, frequency_Hz, temperature_C)))
        values = {}
        for par in PARAMETERS:
            p = np.full(args[0].shape, self.reference_values[par])
            for var, value in zip(VARIABLES, args):
                law = self.laws[var][par]
                p = p * law(value) / law(self.reference_point[var])
            values[par] = p
        return LawPrediction(values, ~self.in_domain(*args))

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {
            "rule": "P_ref * prod_v law_v(v) / law_v(v_ref)",
            "reference_point": dict(self.reference_point),
            "reference_values": dict(self.reference_values),
            "laws": {
                var: {par: {"coefficients": list(law.coefficients), "domain": list(law.domain)} for par, law in laws.items()}
                for var, laws in self.laws.items()
            },
        }

    @classmethod
    def from_dict(cls, data: dict) -> "CombinedLaw":
        """Inverse of :meth:`to_dict`."""
        laws = {
            var: {
                par: PolynomialLaw(par, var, tuple(map(float, d["coefficients"])), tuple(map(float, d["domain"])))
                for par, d in pars.items()
            }
            for var, pars in data["laws"].items()
        }
        return cls(laws, dict(data["reference_point"]), {k: float(v) for k, v in data["reference_values"].items()})
