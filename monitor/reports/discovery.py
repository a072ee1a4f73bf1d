"""Formatting of a :class:`~monitor.discovery.workflow.DiscoveryResult`: JSON and a report.

Only formats: ``discovery.json`` (the contract's keys, plus context), ``model.json`` (the
discovered model, written by :func:`monitor.iotools.discovery.write_model`) and ``report.html``,
one self-contained page (inline SVG figures, :mod:`monitor.reports.html`) showing the
disagreement on held-out data before and after the effects were added, the evidence of every
step, the diagnostics of the residual, and the discovered model with how to use it.
"""
from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from monitor.discovery.data import SweepRecord
from monitor.discovery.effects import EFFECT_NAMES, effect_by_name
from monitor.iotools.discovery import write_model
from monitor.reports.html import figure_svg, html_page, html_table, new_figure

__all__ = ["write_discovery", "discovery_json", "report_html"]

#: Runs shown in the residual figure of a recording.
_RUNS_SHOWN = 4


def discovery_json(result) -> str:
    """``discovery.json``: the contract's keys first, then context."""
    return json.dumps(result.as_dict(), indent=1, allow_nan=False)


def write_discovery(result, data, out_dir) -> dict[str, Path]:
    """Write ``discovery.json``, ``model.json`` and ``report.html`` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "discovery.json", "model": out / "model.json", "report": out / "report.html"}
    paths["json"].write_text(discovery_json(result) + "\n")
    if result.model is not None:
        write_model(result.model, paths["model"])
    paths["report"].write_text(report_html(result, data, model_file=paths["model"]))
    return paths


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    value = float(value)
    if not np.isfinite(value):
        return "-"
    return f"{value:.{digits}g}"


def _gap_text(result, value: float) -> str:
    if result.domain == "sweep":
        return f"{100 * value:.2f} %"
    return f"{value:.3g} N"


def report_html(result, data, model_file: str | Path = "model.json") -> str:
    """The report page (see the module notes); ``model_file``: where the model was written."""
    parts = [_summary(result)]
    if result.domain == "time":
        parts.append(_time_figures(result))
    else:
        parts.append(_sweep_figures(result, data))
    parts.append(_steps(result))
    parts.append(_model(result, Path(model_file)))
    parts.append(_candidates(result))
    parts.append(_diagnostics(result))
    return html_page("Discovery of missing effects", "".join(parts))


def _summary(result) -> str:
    found = ", ".join(result.effects) if result.effects else "none: the base model explains the data"
    metric = result.gap_metric
    rows = [
        ("input", result.source or "-"),
        ("data", "recording (time domain)" if result.domain == "time" else "sweep of moduli (frequency domain)"),
        ("base model", result.base),
        ("model written", result.model.describe() if result.model is not None else "-"),
        ("effects found, in order", found),
        ("held-out gap before", _gap_text(result, result.gap_before)),
        ("held-out gap after", _gap_text(result, result.gap_after)),
        ("shrink", f"{100 * result.gap_shrink:.1f} %"),
    ]
    if result.rejected_runs:
        rows.append(("runs left out", "; ".join(f"{k}: {v}" for k, v in result.rejected_runs.items())))
    table = html_table(["", ""], rows)
    return (
        "<h2>Summary</h2>" + table
        + f"<p class='note'><b>Gap</b>: {html.escape(metric['name'])} ({html.escape(metric['unit'])}): "
        f"{html.escape(metric['definition'])}.</p>"
    )


def _time_figures(result) -> str:
    groups = sorted(result.heldout_before)
    rows_before = {row["run_id"]: row for row in result.diagnostics_before["runs"]}
    rows_after = {row["run_id"]: row for row in result.diagnostics_after["runs"]}
    order = sorted(groups, key=lambda g: -float(np.std(result.heldout_before[g])))[:_RUNS_SHOWN]
    fig, axes = new_figure(len(order), 1, size=(8.0, 1.9 * len(order) + 0.6), squeeze=False)
    for ax, g in zip(axes[:, 0], sorted(order)):
        row, t = rows_before[result.groups[g]], result.group_times[g]
        ax.plot(t, result.heldout_before[g], lw=0.6, color="#c0504d", label="base model")
        ax.plot(t, result.heldout_after[g], lw=0.6, color="#1f5fa0", label="final model")
        ax.set_ylabel("N")
        ax.set_title(f"{row['run_id']}: f {row['frequency_Hz']:.3g} Hz, M {row['amplitude_mm']:.3g} mm"
                     + (f", T {row['temperature_C']:.3g} degC" if row["temperature_C"] is not None else ""), fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time in run, s")
    residual_fig = figure_svg(fig)

    fig, (ax1, ax2) = new_figure(1, 2, size=(9.0, 3.2))
    labels = [result.groups[g] for g in groups]
    x = np.arange(len(groups))
    before = [rows_before[label]["rms_N"] for label in labels]
    after = [rows_after[label]["rms_N"] for label in labels]
    noise = [result.noise[label] for label in labels]
    ax1.bar(x - 0.2, before, 0.4, color="#c0504d", label="base model")
    ax1.bar(x + 0.2, after, 0.4, color="#1f5fa0", label="final model")
    ax1.plot(x, noise, "k_", markersize=14, label="noise")
    ax1.set_xticks(x, labels, rotation=60, fontsize=7)
    ax1.set_ylabel("held-out residual RMS, N")
    ax1.legend(fontsize=8)
    spec_b, spec_a = result.diagnostics_before["spectrum"], result.diagnostics_after["spectrum"]
    ax2.semilogy(spec_b["harmonic_order"], spec_b["amplitude_N"], color="#c0504d", label="base model")
    ax2.semilogy(spec_a["harmonic_order"], spec_a["amplitude_N"], color="#1f5fa0", label="final model")
    ax2.set_xlabel("frequency / load frequency (harmonic order)")
    ax2.set_ylabel("residual amplitude, N")
    ax2.legend(fontsize=8)
    bars_fig = figure_svg(fig)
    return ("<h2>Disagreement on held-out runs</h2><p class='note'>Each run predicted by the model fitted to the "
            "other runs; residual = measured - predicted force.</p>" + residual_fig + bars_fig)


def _sweep_figures(result, data: SweepRecord) -> str:
    from monitor.discovery.sweep import SweepProblem

    problem = SweepProblem(data)
    fig, axes = new_figure(1, 2, size=(9.5, 3.6))
    levels = list(problem.folds)
    shown = levels[:: max(1, len(levels) // 5)]
    colours = ["#1f5fa0", "#c0504d", "#2e8b57", "#8064a2", "#e6850e", "#555555"]
    for (group, index), colour in zip(shown, colours):
        order = index[np.argsort(data.frequency_Hz[index])]
        n = index.size
        pos = {p: k for k, p in enumerate(index)}
        for ax, values, offset in ((axes[0], data.storage_MPa, 0), (axes[1], data.loss_MPa, n)):
            rb = np.array([result.heldout_before[group][pos[p] + offset] for p in order])
            ra = np.array([result.heldout_after[group][pos[p] + offset] for p in order])
            f = data.frequency_Hz[order]
            ax.loglog(f, values[order], "o", color=colour, ms=4, label=problem.group_labels[group])
            ax.loglog(f, values[order] * (1 + rb), ":", color=colour, lw=1)
            ax.loglog(f, values[order] * (1 + ra), "-", color=colour, lw=1.2)
    axes[0].set_ylabel("storage modulus, MPa")
    axes[1].set_ylabel("loss modulus, MPa")
    for ax in axes:
        ax.set_xlabel("frequency, Hz")
    axes[0].legend(fontsize=7)
    curves_fig = figure_svg(fig)

    fig, (ax1, ax2) = new_figure(1, 2, size=(9.5, 3.2))
    gb, ga = result.diagnostics_before["groups"], result.diagnostics_after["groups"]
    axis_label, axis_value = problem.group_axis
    where = [axis_value[group] for group, _ in problem.folds]
    for rows, colour, label in ((gb, "#c0504d", "base model"), (ga, "#1f5fa0", "final model")):
        ax1.semilogy(where, [100 * r["storage_rms"] for r in rows], "o-", color=colour, ms=3, label=f"storage, {label}")
        ax1.semilogy(where, [100 * r["loss_rms"] for r in rows], "s--", color=colour, ms=3, label=f"loss, {label}")
    ax1.set_xlabel(axis_label)
    ax1.set_ylabel("RMS relative error, %")
    ax1.legend(fontsize=7)
    fb, fa = result.diagnostics_before["frequencies"], result.diagnostics_after["frequencies"]
    ax2.semilogx([r["frequency_Hz"] for r in fb], [r["phase_error_rad"] for r in fb], "o-", color="#c0504d", label="base model")
    ax2.semilogx([r["frequency_Hz"] for r in fa], [r["phase_error_rad"] for r in fa], "o-", color="#1f5fa0", label="final model")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xlabel("frequency, Hz")
    ax2.set_ylabel("mean loss-angle error, rad")
    ax2.legend(fontsize=7)
    error_fig = figure_svg(fig)
    held = "temperatures" if problem.by_temperature else "frequency groups"
    return (f"<h2>Disagreement on held-out {held}</h2><p class='note'>Dots: measured; dotted: base model, "
            f"solid: final model, each group predicted by the model fitted to the others ({html.escape(held)}).</p>"
            + curves_fig + error_fig)


def _steps(result) -> str:
    if not result.steps:
        return "<h2>Steps</h2><p>No candidate reduced the held-out gap significantly.</p>"
    parts = ["<h2>Steps</h2>"]
    for k, step in enumerate(result.steps, 1):
        effect = effect_by_name(step.effect)
        c = step.comparison
        parts.append(
            f"<h3>{k}. {html.escape(step.effect)}</h3><p>{html.escape(effect.meaning)}. Signature: "
            f"{html.escape(effect.signature)}. Gap {_gap_text(result, step.gap_before)} &rarr; "
            f"{_gap_text(result, step.gap_after)}; held-out z = {_fmt(c.statistic, 3)} (p = {_fmt(c.p_value, 2)}), "
            f"reduction of the squared gap {100 * c.relative_reduction:.1f} %.</p>"
        )
        rows = [(p["name"], _fmt(p["value"], 5), _fmt(p["standard_error"], 2)) for p in step.parameters]
        parts.append(html_table(["parameter (refitted on all data)", "value", "standard error"], rows))
    return "".join(parts)


def _model(result, path: Path) -> str:
    """The discovered model: its parameters with standard errors, and how to use it."""
    model = result.model
    if model is None:
        return ""
    rows = [(p.name, p.belongs_to, _fmt(p.value, 6), _fmt(p.standard_error, 2)) for p in model.parameters]
    started = ""
    if result.started_from is not None:
        started = (f" The search started from the model of {html.escape(result.started_from.source or 'a previous run')} "
                   f"({html.escape(', '.join(result.started_from.effects) or 'no effect')}), refitted to this data.")
    name = path.name
    lines = []
    if model.data == "time":
        lines.append(f"belt-monitor simulate SCENARIO.toml --model {name} --out SIM.mcap   # recordings with its effects")
    lines += [
        f"belt-monitor discover INPUT --model {name} --out DIR2   # with these effects in, is anything else missing?",
        "",
        "from monitor.iotools.discovery import read_model",
        f"model = read_model({name!r})",
    ]
    if model.data == "time":
        lines.append("model.predict_force(t_s, displacement_mm, temperature_C=T, uncertainty=True).force_N")
    else:
        lines.append("model.predict_moduli(frequency_Hz, temperature_C, uncertainty=True).storage_MPa")
    commands = "\n".join(lines)
    refs = ", ".join(f"{k} {_fmt(v, 5) if not isinstance(v, (list, tuple)) else ' to '.join(_fmt(x, 5) for x in v)}"
                     for k, v in model.references.items())
    return (
        f"<h2>The discovered model ({html.escape(name)})</h2><p>{html.escape(model.describe())}, fitted to all the data; "
        f"{len(model.parameters)} parameters with their covariance, relative to {html.escape(refs)}.{started}</p>"
        + html_table(["parameter", "belongs to", "value", "standard error"], rows)
        + f"<p class='note'>Use it:</p><pre>{html.escape(commands)}</pre>"
        "<p class='note'>Predictions outside the data it was fitted on (frequencies, amplitudes, temperatures "
        "of the domain in the file) are flagged as extrapolated.</p>"
    )


def _candidates(result) -> str:
    parts = ["<h2>Candidates at each step</h2><p class='note'>Signature F: score test of the effect's columns "
             "against the held-out residual (about 1 when absent). Fitted candidates: held-out gap, z and "
             "reduction; significant = z above the threshold, at least the required reduction of the squared gap, "
             "and a removed systematic RMS of at least the required fraction of the noise. A candidate whose gap on "
             "the data it was fitted to (never above its held-out gap) shows it cannot win is not held out, and "
             "none is fitted when the current gap leaves too little to explain.</p>"]
    rounds = [(f"step {k}: {s.effect}", s.candidates) for k, s in enumerate(result.steps, 1)]
    rounds.append(("last round (nothing added)", result.rejected))
    for title, cands in rounds:
        if not cands:
            continue
        rows = []
        for c in cands:
            comp = c.comparison
            held = "not held out" if c.note.startswith("not held out") else "not fitted"
            rows.append((c.name, _fmt(c.signature, 3), _gap_text(result, c.gap) if c.gap is not None else held,
                         _fmt(comp.statistic, 3) if comp else "-",
                         f"{100 * comp.relative_reduction:.1f} %" if comp and np.isfinite(comp.relative_reduction) else "-",
                         _fmt(comp.significant) if comp else "-", c.note.removeprefix("not held out: ") or "-"))
        parts.append(f"<h3>{html.escape(title)}</h3>")
        parts.append(html_table(["candidate", "signature F", "held-out gap", "z", "reduction", "significant", "why not"],
                                rows))
    if result.not_applicable:
        parts.append("<h3>Not testable on this input</h3>")
        parts.append(html_table(["effect", "why"], sorted(result.not_applicable.items())))
    started = set(result.started_from.effects) if result.started_from is not None else set()
    if started:
        parts.append(f"<p class='note'>In the model started from, not offered again: "
                     f"{html.escape(', '.join(result.started_from.effects))}.</p>")
    missing = [n for n in EFFECT_NAMES if n not in result.not_applicable and n not in result.effects and n not in started]
    if missing:
        parts.append(f"<p class='note'>Tested and not found: {html.escape(', '.join(missing))}.</p>")
    return "".join(parts)


def _diagnostics(result) -> str:
    parts = ["<h2>Residual diagnostics (held-out)</h2>"]
    for title, diag in (("base model", result.diagnostics_before), ("final model", result.diagnostics_after)):
        parts.append(f"<h3>{title}</h3>")
        if result.domain == "time":
            keys = ["run_id", "frequency_Hz", "amplitude_mm", "temperature_C", "rms_N", "noise_N", "in_phase_N",
                    "quadrature_N", "phase_error_rad", "harmonic2_N", "harmonic3_N", "mean_N", "velocity_sign_step_N",
                    "first_over_last_cycle"]
            rows = [[r[k] if isinstance(r[k], str) else _fmt(r[k], 3) for k in keys] for r in diag["runs"]]
            parts.append(html_table(keys, rows))
        else:
            keys = ["group", "temperature_C", "storage_rms", "loss_rms"]
            rows = [[r[k] if isinstance(r[k], str) else _fmt(r[k], 3) for k in keys] for r in diag["groups"]]
            parts.append(html_table(keys, rows))
        corr = diag["correlations"]
        rows = [(var, *(f"{k} {_fmt(v, 2)}" for k, v in vals.items())) for var, vals in corr.items()]
        if rows:
            width = max(len(r) for r in rows)
            rows = [r + ("",) * (width - len(r)) for r in rows]
            parts.append("<p class='note'>Correlation across held-out groups of the residual with:</p>")
            parts.append(html_table(["variable"] + [""] * (width - 1), rows))
    return "".join(parts)
