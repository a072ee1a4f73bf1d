"""Writing the paper reproduction: ``paper.json`` and a self-contained ``report.html``.

Only formats what :func:`monitor.physics.reproduction.reproduce` computed.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from monitor.iotools.files import atomic_write_text
from monitor.reports.html import figure_svg, html_page, html_table, new_figure
from monitor.reports.svgchart import HLine, Line, Panel, Points, XYChart

__all__ = ["write_paper_report"]

_PAR_LABEL = {"eta_m_MPa_s": r"$\eta_m$ [MPa·s]", "E_m1_MPa": r"$E_{m1}$ [MPa]", "E_m2_MPa": r"$E_{m2}$ [MPa]"}
_VAR_LABEL = {"amplitude_mm": "amplitude M [mm]", "frequency_Hz": "frequency f [Hz]", "temperature_C": "temperature T [°C]"}
_TABLE_OF = {"amplitude_mm": "Table 1 / eq. 5.1", "frequency_Hz": "Table 3 / eq. 5.2", "temperature_C": "Table 4 / eq. 5.3"}


def _without_curves(results: dict) -> dict:
    out = json.loads(json.dumps(results))
    out["simulated_test"].pop("curves", None)
    for laws in out["laws"].values():
        for entry in laws.values():
            entry.pop("table", None)
    return out


def write_paper_report(results: dict, out_dir: str | Path) -> dict[str, Path]:
    """Write ``paper.json`` and ``report.html`` into ``out_dir``.

    Returns
    -------
    dict
        ``{"json": path, "report": path}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, html_path = out / "paper.json", out / "report.html"
    atomic_write_text(json_path, json.dumps(_without_curves(results), indent=2) + "\n")
    atomic_write_text(html_path, html_page("Reproduction of the paper's checkable numbers", _body(results)))
    return {"json": json_path, "report": html_path}


def _fmt(x, digits=6) -> str:
    return f"{x:.{digits}g}"


def _body(r: dict) -> str:
    parts = [
        "<p class='note'>Source: <i>Establishment of constitutive model and dynamic parameter analysis of rubber "
        "conveyor belt</i> (ST1600). Every number below is recomputed by <code>belt-monitor reproduce-paper</code>; "
        "the corrections follow docs/physics.md §3.</p>",
        _section4_html(r["section4_round_trip"]),
        _simulated_html(r["simulated_test"]),
        _errata_html(r["errata"]),
        _laws_html(r["laws"]),
        _table2_html(r["table2"]),
        _identifiability_html(r["identifiability"]),
    ]
    return "".join(parts)


def _section4_html(s: dict) -> str:
    rows = []
    for key, label in (("rubber_coefficients_N", "rubber only"), ("belt_coefficients_N", "whole belt")):
        c = s[key]
        rows.append([label, f"{c['a0']:.2f}", f"{c['a1']:.2f}", f"{c['b1']:.2f}"])
    rec = [[k, _fmt(s["parameters"][k]), _fmt(v, 12)] for k, v in s["recovered"].items()]
    ok = s["max_relative_error"] < 1e-9
    return (
        "<h2>1. Round trip of the section-4 parameters</h2>"
        "<p>Loading x = 1.4 sin(0.2πt) + 1.9 mm (eq. 4.1), rubber E_m1 684.6, E_m2 2059.7 MPa, η_m 5487.4 MPa·s, "
        "cords E_f 9735.3 MPa, η_f 683.9 MPa·s.</p>"
        + html_table(["steady-state force", "a0 [N]", "a1 [N]", "b1 [N]"], rows)
        + html_table(["parameter", "given", "recovered by the inversion of docs/physics.md §2"], rec)
        + f"<p>Largest relative error: {s['max_relative_error']:.1e} "
        + ("<span class='ok'>(below 1e-9)</span>" if ok else "<span class='bad'>(above 1e-9)</span>")
        + "</p>"
    )


def _simulated_html(s: dict) -> str:
    c = s["curves"]
    fig, (ax1, ax2, ax3) = new_figure(1, 3, size=(10, 3))
    t = np.array(c["t_s"])
    ax1.plot(t, c["measured_N"], ".", ms=2, color="0.5", label="simulated test (force with noise)")
    ax1.plot(t, c["model_N"], "-", color="C0", label="model identified from the window")
    ax1.set(xlabel="t [s]", ylabel="force [N]", title="curves (cf. Fig. 5)")
    fig.legend(loc="outside upper center", ncol=2, fontsize=9, frameon=False, markerscale=4)  # above the axes, not over the data
    ax2.plot(t, np.array(c["measured_N"]) - np.array(c["model_N"]), color="C3", lw=0.8)
    ax2.set(xlabel="t [s]", ylabel="error [N]", title="curve error (cf. Fig. 6)")
    tt, tr = np.array(c["transient_t_s"]), np.abs(np.array(c["transient_N"]))
    ax3.semilogy(tt[tr > 0], tr[tr > 0], color="C2")
    ax3.set(xlabel="t [s]", ylabel="|transient| [N]", title="start from rest: decay with τ")
    ident = s["identified"]
    rows = [[k, f"{ident[k]:.1f} ± {ident[k + '_se']:.1f}"] for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")]
    return (
        "<h2>2. A simulated test like the paper's (Figs. 5–6)</h2>"
        f"<p>The time-domain simulator drives the belt from rest with eq. 4.1; {s['noise_N']:g} N white noise is added; "
        f"the window {s['window_s'][0]:g}–{s['window_s'][1]:g} s (after 20 τ) is identified.</p>"
        + figure_svg(fig)
        + html_table(["identified", "value ± se"], rows)
        + html_table(
            ["curves compared", "coefficient of coincidence", "maximum error [N]"],
            [["this simulation", f"{s['coincidence']:.4f}", f"{s['max_error_N']:.0f}"],
             ["paper (measured data)", f"{s['paper_coincidence']:.2f}", f"{s['paper_max_error_N']:.0f}"]],
        )
        + "<p class='note'>The paper's 0.96 and 148 N come from its measured curves, which are not published; "
        "they cannot be recomputed, only compared in kind.</p>"
    )


def _errata_html(e: dict) -> str:
    e46, e48 = e["eq_4_6"], e["eq_4_8"]
    rows = [[k, _fmt(e48["truth"][k]), _fmt(v)] for k, v in e48["printed_closed_forms"].items()]
    return (
        "<h2>3. Errata of eqs. 4.6 and 4.8, numerically</h2>"
        f"<p>Eq. 4.6 prints the cosine coefficient of the rubber force equal to ω times the sine one: "
        f"{e46['printed_cos_coefficient_N']:.2f} N instead of the correct {e46['correct_cos_coefficient_N']:.2f} N "
        "(docs/physics.md §3).</p>"
        "<p>Eq. 4.8 applied to the exact coefficients of eq. 4.7 (section-4 parameters):</p>"
        + html_table(["parameter", "true value", "eq. 4.8 as printed"], rows)
    )


def _laws_html(laws: dict) -> str:
    fig, axes = new_figure(3, 3, size=(10, 8.5))
    rows = []
    for i, (var, pars) in enumerate(laws.items()):
        for j, (par, entry) in enumerate(pars.items()):
            ax = axes[i, j]
            x, y = np.array(entry["table"]["x"]), np.array(entry["table"]["y"])
            grid = np.linspace(x.min(), x.max(), 100)
            ax.plot(x, y, "ko", ms=4, label="table (printed values)")
            ax.plot(grid, np.polyval(entry["printed"]["coefficients"], grid), "--", color="C3", label="printed law")
            ax.plot(grid, np.polyval(entry["refit"]["coefficients"], grid), "-", color="C0", label="refit of the table")
            ax.set(xlabel=_VAR_LABEL[var], ylabel=_PAR_LABEL[par])
            if i == 0 and j == 0:  # one legend for the nine axes, above them (never over the data)
                fig.legend(loc="outside upper center", ncol=3, fontsize=9, frameon=False)
            scale = 1.0 if var == "temperature_C" else 1e3
            fmt = (lambda cs: ", ".join(f"{c / scale:.6g}" for c in cs))
            rows.append([
                _TABLE_OF[var], par, fmt(entry["printed"]["coefficients"]), f"{entry['printed']['r2_printed']:.2f}",
                f"{entry['printed']['r2_on_table']:.3f}", fmt(entry["refit"]["coefficients"]), f"{entry['refit']['r2']:.3f}",
            ])
    return (
        "<h2>4. The M, f, T laws: printed and refit</h2>"
        "<p>Coefficients highest power first, in units of 1e3 (M and f laws) or plain MPa (T laws). "
        "“R² on table” is the printed law evaluated on its own table.</p>"
        + html_table(["law", "parameter", "printed", "R² printed", "R² on table", "refit", "R² refit"], rows,
                     nowrap=[True, False, False, False, False, False, False])
        + figure_svg(fig)
        + "<p class='note'>Eq. 5.1 is not the least-squares fit of Table 1 (its E_m1 law scores R² below 0); "
        "eq. 5.2's E_m1 constant is about 100 MPa low; the text's “equation (5.9)” is eq. 5.3.</p>"
    )


def _table2_html(t: dict) -> str:
    pars = ("eta_m_MPa_s", "E_m1_MPa", "E_m2_MPa")
    rows = [
        ["identification (printed)"] + [f"{t['identification'][p]:.2f}" for p in pars],
        ["forecast (printed)"] + [f"{t['forecast_printed'][p]:.2f}" for p in pars],
        ["forecast recomputed from the printed eq. 5.1"] + [f"{t['forecast_from_printed_eq_5_1'][p]:.2f}" for p in pars],
        ["forecast from the refit law"] + [f"{t['forecast_from_refit'][p]:.2f}" for p in pars],
        ["relative error of the printed forecast [%], as printed (recomputed)"]
        + [f"{t['relative_error_percent_printed'][p]:.2f} ({t['relative_error_percent_from_printed_forecast'][p]:.3f})"
           for p in pars],
        ["relative error of the recomputed eq. 5.1 forecast [%]"]
        + [f"{t['relative_error_percent_from_computed_forecast'][p]:.3f}" for p in pars],
    ]
    return (
        f"<h2>5. Table 2: forecast at M = {t['point']['amplitude_mm']} mm</h2>"
        + html_table(["Table 2, M = 1.45 mm", "η_m [MPa·s]", "E_m1 [MPa]", "E_m2 [MPa]"], rows,
                     numeric=[False, True, True, True])
        + "<p class='note'>The printed forecast follows from the printed eq. 5.1 within the rounding of its "
        "coefficients (printed to 0.01e3); recomputed from those rounded coefficients, η_m is 5598.45 and E_m2 "
        "24586.30, which moves the η_m error from 3.76 % to 3.75 %. The refit law gives a different forecast.</p>"
    )


def _identifiability_html(d: dict) -> str:
    f = np.array([row["frequency_Hz"] for row in d["single_windows"]], dtype=float)
    layers = []
    for k, (name, colour) in enumerate((("E_m1", "#1f77b4"), ("E_m2", "#ff7f0e"), ("η_m", "#2ca02c"))):
        se = np.array([100 * row["relative_se"][k] for row in d["single_windows"]], dtype=float)
        layers += [Line(f, se, None, colour, 1.4), Points(f, se, f"{name}, one window", colour, 3.0),
                   HLine(100 * d["joint_50_windows"]["relative_se"][k], f"{name}, joint fit of 50 windows", colour, "2 3",
                         1.4)]
    chart = XYChart((Panel(tuple(layers), "relative standard error [%] (log scale)", ylog=True),),
                    "Single windows against a joint fit across frequencies", "loading frequency f [Hz]",
                    caption="Markers: the relative standard error of one window of 3 periods at each frequency; "
                            "dotted lines: the same parameter from one joint fit of 10 windows at each of the five "
                            "frequencies.")
    rows = [[f"{row['frequency_Hz']:g}", f"{row['accepted_fraction']:.2f}"] + [f"{100 * v:.3g}" for v in row["relative_se"]] for row in d["single_windows"]]
    rows.append(["joint, 10 windows at each", "–"] + [f"{100 * v:.3g}" for v in d["joint_50_windows"]["relative_se"]])
    return (
        "<h2>6. Identifiability (docs/physics.md §5)</h2>"
        f"<p>Table-level rubber, {d['noise_N']:g} N noise, {d['window']}. At low ωτ the single-window inversion for "
        "E_m2 and η_m is ill-conditioned (and many windows are inadmissible); pooling windows across frequencies "
        "conditions all three.</p>"
        + html_table(["f [Hz]", "admissible", "E_m1 se [%]", "E_m2 se [%]", "η_m se [%]"], rows,
                     numeric=[False, True, True, True, True])
        + chart.html()
    )
