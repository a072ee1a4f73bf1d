"""Reproduction of the paper's checkable numbers (pure computation; formatting elsewhere).

:func:`reproduce` returns plain data (JSON-ready) for:

- the round trip of the section-4 parameters (forward coefficients, inversion to 1e-9) and a
  simulated test like the paper's Figs. 5-6 (coincidence, maximum error);
- the errata of eqs. 4.6 and 4.8, demonstrated numerically;
- the refits of Tables 1, 3, 4 next to the printed coefficients and R^2;
- Table 2's forecast from the printed eq. 5.1 and its relative errors;
- the identifiability of docs/physics.md §5 (single windows against a joint fit).
"""
from __future__ import annotations

import numpy as np

from monitor.physics import paper
from monitor.physics.fourier import HarmonicBasis
from monitor.physics.inversion import Identification, identify, paper_eq_4_8, rubber_from_observables
from monitor.physics.joint import identify_jointly
from monitor.physics.laws import PARAMETERS, printed_laws, refit_laws
from monitor.physics.model import SECTION4_RUBBER, Belt, StandardLinearSolid
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["reproduce"]

FORCE_NOISE_N = 15.0
SAMPLE_RATE_HZ = 20.0


def _section4_loading() -> tuple[Belt, float, float, float]:
    """The belt of section 4 and its loading ``M, f, x0`` (eq. 4.1)."""
    s4 = paper.SECTION4
    return Belt(rubber=SECTION4_RUBBER), s4["amplitude_mm"], s4["frequency_Hz"], s4["offset_mm"]


def _section4() -> dict:
    belt, M, f, x0 = _section4_loading()
    w = 2 * np.pi * f
    rubber_c = belt.rubber_coefficients(M, f, x0)
    belt_c = belt.steady_state(M, f, x0)
    g = belt.geometry
    q0 = float(rubber_c.a0_N) * g.gauge_length_mm / (x0 * g.matrix_area_mm2)
    storage = float(rubber_c.b1_N) * g.gauge_length_mm / (M * g.matrix_area_mm2)
    loss = float(rubber_c.a1_N) * g.gauge_length_mm / (M * g.matrix_area_mm2)
    recovered = rubber_from_observables(q0, storage, loss, w)
    truth = (SECTION4_RUBBER.E_m1_MPa, SECTION4_RUBBER.E_m2_MPa, SECTION4_RUBBER.eta_m_MPa_s)
    rel = max(abs(r / t - 1) for r, t in zip(recovered, truth))
    return {
        "loading": {"amplitude_mm": M, "frequency_Hz": f, "offset_mm": x0},
        "parameters": {"E_m1_MPa": truth[0], "E_m2_MPa": truth[1], "eta_m_MPa_s": truth[2]},
        "rubber_coefficients_N": _coef_dict(rubber_c),
        "belt_coefficients_N": _coef_dict(belt_c),
        "recovered": dict(zip(("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"), map(float, recovered))),
        "max_relative_error": float(rel),
    }


def _coef_dict(c) -> dict:
    return {"a0": float(c.a0_N), "a1": float(c.a1_N), "b1": float(c.b1_N)}


def _simulated_test(seed: int = 4) -> dict:
    """A test from rest like the paper's (eq. 4.1, 15 N noise): identify, compare curves."""
    s4 = paper.SECTION4
    belt, M, f, x0 = _section4_loading()
    w = 2 * np.pi * f
    rng = np.random.default_rng(seed)
    t = np.arange(0, 80, 1 / SAMPLE_RATE_HZ)
    x = M * np.sin(w * t) + x0
    force = simulate_force(belt, t, x, M * w * np.cos(w * t), SimulationState.at_rest()).force_N
    measured = force + rng.normal(0, FORCE_NOISE_N, t.size)
    window = (t >= 40) & (t < 70)  # 20 tau skipped, 3 periods
    basis = HarmonicBasis(int(window.sum()), SAMPLE_RATE_HZ, f)
    ident = identify(basis.fit(x[window]), basis.fit(measured[window], max_error=True), belt.geometry, belt.cords)
    fit = ident.force_fit
    values = {name: float(ident[name][0]) for name in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")}
    errors = {f"{name}_se": float(ident.standard_error(name)[0]) for name in values}
    return {
        "noise_N": FORCE_NOISE_N,
        "window_s": [40.0, 70.0],
        "identified": {**values, **errors},
        "coincidence": float(fit.coincidence[0]),
        "max_error_N": float(fit.max_abs_error[0]),
        "paper_coincidence": s4["coincidence"],
        "paper_max_error_N": s4["max_error_N"],
        "curves": {
            "t_s": t[window].tolist(),
            "measured_N": measured[window].tolist(),
            "model_N": belt.steady_state_force(t[window], M, f, x0).tolist(),
            "transient_t_s": t[t < 40].tolist(),
            "transient_N": (force[t < 40] - belt.steady_state_force(t[t < 40], M, f, x0)).tolist(),
        },
    }


def _errata() -> dict:
    belt, M, f, x0 = _section4_loading()
    w = 2 * np.pi * f
    c = belt.rubber_coefficients(M, f, x0)
    e1, e2, eta = paper_eq_4_8(float(c.a0_N), float(c.a1_N), float(c.b1_N), M, x0, belt.geometry)
    return {
        "eq_4_6": {
            "printed_cos_coefficient_N": float(w * c.b1_N),
            "correct_cos_coefficient_N": float(c.a1_N),
            "note": "printed: w M S_m (q1 w^2 p1 + q0)/(L(1 + w^2 p1^2)); correct: w M S_m (q1 - q0 p1)/(L(1 + w^2 p1^2))",
        },
        "eq_4_8": {
            "printed_closed_forms": {"E_m1_MPa": e1, "E_m2_MPa": e2, "eta_m_MPa_s": eta},
            "truth": {"E_m1_MPa": SECTION4_RUBBER.E_m1_MPa, "E_m2_MPa": SECTION4_RUBBER.E_m2_MPa,
                      "eta_m_MPa_s": SECTION4_RUBBER.eta_m_MPa_s},
            "note": "eq. 4.8 applied to the exact coefficients of eq. 4.7 does not return the parameters",
        },
    }


def _laws() -> dict:
    printed, refit = printed_laws(), refit_laws()
    out = {}
    for var, table in paper.LAW_TABLES.items():
        out[var] = {}
        for par in PARAMETERS:
            p, r = printed[var][par], refit[var][par]
            out[var][par] = {
                "table": {"x": table[var].tolist(), "y": table[par].tolist()},
                "printed": {
                    "coefficients": list(p.coefficients),
                    "r2_printed": paper.PRINTED_R2[var][par],
                    "r2_on_table": p.r2(table[var], table[par]),
                },
                "refit": {"coefficients": list(r.coefficients), "r2": r.r2(table[var], table[par])},
            }
    return out


def _table2() -> dict:
    laws = printed_laws()["amplitude_mm"]
    M = paper.TABLE2_POINT["amplitude_mm"]
    ident, forecast = paper.TABLE2.loc["identification"], paper.TABLE2.loc["forecast"]
    computed = {par: float(laws[par](M)) for par in PARAMETERS}
    return {
        "point": dict(paper.TABLE2_POINT),
        "identification": ident.to_dict(),
        "forecast_printed": forecast.to_dict(),
        "forecast_from_printed_eq_5_1": computed,
        "relative_error_percent_printed": paper.TABLE2.loc["relative_error_percent"].to_dict(),
        "relative_error_percent_from_printed_forecast": {
            par: float(100 * abs(forecast[par] - ident[par]) / ident[par]) for par in PARAMETERS
        },
        "relative_error_percent_from_computed_forecast": {
            par: float(100 * abs(computed[par] - ident[par]) / ident[par]) for par in PARAMETERS
        },
        "forecast_from_refit": {par: float(refit_laws()["amplitude_mm"][par](M)) for par in PARAMETERS},
    }


def _identifiability(trials: int = 2000, seed: int = 17) -> dict:
    """Relative sd of single-window estimates vs a joint multi-frequency fit (docs/physics.md §5)."""
    rng = np.random.default_rng(seed)
    rubber = StandardLinearSolid(1741.0, 19332.0, 5727.0)
    belt = Belt(rubber=rubber)
    M, x0 = 1.25, 1.75
    truth = np.array([rubber.E_m1_MPa, rubber.E_m2_MPa, rubber.eta_m_MPa_s])
    rows, pooled = [], []
    for f in (0.02, 0.05, 0.08, 0.1, 0.12):
        m = int(round(3 * SAMPLE_RATE_HZ / f))
        t = np.arange(m) / SAMPLE_RATE_HZ
        x = M * np.sin(2 * np.pi * f * t) + x0
        force = belt.steady_state_force(t, M, f, x0)
        basis = HarmonicBasis(m, SAMPLE_RATE_HZ, f)
        ident = identify(
            basis.fit(x + rng.normal(0, 1e-3, (trials, m))),
            basis.fit(force + rng.normal(0, FORCE_NOISE_N, (trials, m))),
            belt.geometry, belt.cords,
        )
        ok = ident.accepted
        rel = [float(np.median(ident.standard_error(p)[ok] / truth[i])) for i, p in enumerate(("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"))]
        rows.append({"frequency_Hz": f, "accepted_fraction": float(ok.mean()), "relative_se": rel})
        pooled.append(ident.take(np.arange(10)))
    joint = identify_jointly(Identification.concat(pooled))
    return {
        "rubber": {"E_m1_MPa": truth[0], "E_m2_MPa": truth[1], "eta_m_MPa_s": truth[2]},
        "noise_N": FORCE_NOISE_N,
        "window": "windows of 3 periods sampled at 20 Hz",
        "single_windows": rows,
        "joint_50_windows": {**joint.as_dict(), "relative_se": (joint.standard_errors / joint.values).tolist()},
    }


def reproduce() -> dict:
    """Everything the paper prints that can be checked, recomputed."""
    return {
        "section4_round_trip": _section4(),
        "simulated_test": _simulated_test(),
        "errata": _errata(),
        "laws": _laws(),
        "table2": _table2(),
        "identifiability": _identifiability(),
    }
