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
import re
from pathlib import Path

import numpy as np

from monitor.discovery.data import SweepRecord
from monitor.discovery.effects import EFFECT_NAMES, effect_by_name
from monitor.iotools.discovery import write_model
from monitor.reports.html import figure_svg, html_page, html_table, new_figure
from monitor.reports.svgchart import HLine, Line, Panel, Points, XYChart

__all__ = ["write_discovery", "discovery_json", "report_html", "gap_text", "gap_unit"]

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


def gap_unit(domain: str) -> str:
    """The unit a gap is shown in: ``%`` (a sweep's relative gap) or ``N`` (a recording's force)."""
    return "%" if domain == "sweep" else "N"


def gap_text(domain: str, value: float) -> str:
    """A held-out gap as shown: a sweep's fraction in %, a recording's force in N."""
    if domain == "sweep":
        return f"{100 * value:.2f} %"
    return f"{value:.3g} N"


def _gap_text(result, value: float) -> str:
    return gap_text(result.domain, value)


#: A branch of a relaxation spectrum: ``branch_<relaxation time>s_MPa``.
_BRANCH = re.compile(r"^branch_(?P<tau>[0-9.e+-]+)s_MPa$")


def _branch_time(name: str) -> float | None:
    """The relaxation time (s) of a spectrum branch's parameter name, else ``None``."""
    match = _BRANCH.match(name)
    return float(match["tau"]) if match else None


def _seconds_text(value: float, se: float | None = None, like: float | None = None) -> str:
    """A short time in the unit that reads best for ``like`` (default ``value``: µs, ms or s), with
    its standard error in the same unit."""
    size = abs(value if like is None else like)
    scale, unit = (1e6, "µs") if size < 1e-3 else (1e3, "ms") if size < 1 else (1.0, "s")
    text = f"{value * scale:.4g} {unit}"
    return text + (f" ± {se * scale:.2g} {unit}" if se is not None and np.isfinite(se) else "")


def _value_cells(p: dict) -> tuple[str, str]:
    """``(value, standard error)`` cells of a parameter row; a channel skew in µs or ms."""
    if p["name"] == "skew_s" and p["value"] is not None:
        se = p["standard_error"]
        return _seconds_text(p["value"]), "-" if se is None else _seconds_text(se, like=p["value"])
    return _fmt(p["value"], 5), _fmt(p["standard_error"], 2)


def _skew_note(p: dict) -> str:
    """What a fitted channel skew means and what to check on the instrument."""
    v = p["value"]
    which = "after" if v > 0 else "before"
    return (f"<p class='note'>The force channel is recorded {html.escape(_seconds_text(abs(v), p['standard_error']))} "
            f"{which} the displacement (a phase error 2&pi; f &tau; growing in proportion to frequency). Check the "
            "channels' relative delay on the instrument: their anti-aliasing filters (a filter's group delay differs "
            "between channels of different bandwidth) and their sample clocks (channels sampled by different "
            "converters, or one sampled after the other).</p>")


def _parameter_rows(parameters) -> list[tuple]:
    """Rows of a parameter table: a spectrum's branches left out (they are plotted), undetermined
    derived values left out."""
    return [(p["name"], *_value_cells(p)) for p in parameters
            if _branch_time(p["name"]) is None and p["value"] is not None]


def _legend_above(fig, axes, ncol: int = 4) -> None:
    """One legend for the figure, above its axes (never over the data); each label once."""
    seen = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(label, handle)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside upper center", ncol=min(ncol, len(seen)),
                   fontsize=7, frameon=False)


def report_html(result, data, model_file: str | Path = "model.json") -> str:
    """The report page (see the module notes); ``model_file``: where the model was written."""
    parts = [_summary(result, data)]
    if result.domain == "time":
        parts.append(_time_figures(result))
    else:
        parts.append(_sweep_figures(result, data))
    parts.append(_steps(result))
    parts.append(_model(result, Path(model_file)))
    parts.append(_spectrum(result))
    parts.append(_candidates(result))
    parts.append(_diagnostics(result))
    return html_page("Discovery of missing effects", "".join(parts))


def _data_text(result, data) -> str:
    """What the input holds, in words (a recording's load frequencies and sample rates)."""
    if result.domain == "time":
        runs = data.runs
        rates = sorted({round(r.sample_rate_Hz, 6) for r in runs})
        loads = [row["frequency_Hz"] for row in result.diagnostics_before["runs"]]
        rate = " to ".join(f"{v:.4g}" for v in (rates[0], rates[-1])) if len(rates) > 1 else f"{rates[0]:.4g}"
        load = (f"loaded at {min(loads):.3g} to {max(loads):.3g} Hz" if max(loads) > min(loads)
                else f"loaded at {loads[0]:.3g} Hz")
        return f"recording (time domain): {len(runs)} runs {load}, sampled at {rate} Hz"
    return (f"sweep of moduli (frequency domain): {len(data)} points, {data.n_levels} temperatures, "
            f"{float(np.min(data.frequency_Hz)):.3g} to {float(np.max(data.frequency_Hz)):.3g} Hz")


def _summary(result, data) -> str:
    found = ", ".join(result.effects) if result.effects else "none: the base model explains the data"
    metric = result.gap_metric
    rows = [
        ("input", result.source or "-"),
        ("data", _data_text(result, data)),
        ("base model", result.base),
        ("effects found, in order", found),
        ("held-out gap", f"{_gap_text(result, result.gap_before)} before, {_gap_text(result, result.gap_after)} after "
                         f"({100 * result.gap_shrink:.1f} % less)"),
    ]
    if result.rejected_runs:
        rows.append(("runs left out", "; ".join(f"{k}: {v}" for k, v in result.rejected_runs.items())))
    table = html_table(["", ""], rows)
    return (
        "<h2>Summary</h2>" + table
        + f"<p class='note'><b>Gap</b>: {html.escape(metric['name'])}, in {gap_unit(result.domain)}: "
        f"{html.escape(metric['definition'])}.</p>"
    )


def _time_figures(result) -> str:
    groups = sorted(result.heldout_before)
    rows_before = {row["run_id"]: row for row in result.diagnostics_before["runs"]}
    rows_after = {row["run_id"]: row for row in result.diagnostics_after["runs"]}
    order = sorted(groups, key=lambda g: -float(np.std(result.heldout_before[g])))[:_RUNS_SHOWN]
    fig, axes = new_figure(len(order), 1, size=(8.0, 1.9 * len(order) + 0.9), squeeze=False)
    for ax, g in zip(axes[:, 0], sorted(order)):
        row, t = rows_before[result.groups[g]], result.group_times[g]
        ax.plot(t, result.heldout_before[g], lw=0.6, color="#c0504d", label="base model")
        ax.plot(t, result.heldout_after[g], lw=0.6, color="#1f5fa0", label="final model")
        ax.set_ylabel("N")
        ax.set_title(f"{row['run_id']}: f {row['frequency_Hz']:.3g} Hz, M {row['amplitude_mm']:.3g} mm"
                     + (f", T {row['temperature_C']:.3g} degC" if row["temperature_C"] is not None else ""), fontsize=9)
    _legend_above(fig, axes)
    axes[-1, 0].set_xlabel("time in run, s")
    residual_fig = figure_svg(fig)

    fig, (ax1, ax2) = new_figure(1, 2, size=(9.0, 3.5))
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
    spec_b, spec_a = result.diagnostics_before["spectrum"], result.diagnostics_after["spectrum"]
    ax2.semilogy(spec_b["harmonic_order"], spec_b["amplitude_N"], color="#c0504d", label="base model")
    ax2.semilogy(spec_a["harmonic_order"], spec_a["amplitude_N"], color="#1f5fa0", label="final model")
    ax2.set_xlabel("frequency / load frequency (harmonic order)")
    ax2.set_ylabel("residual amplitude, N")
    _legend_above(fig, (ax1, ax2))
    bars_fig = figure_svg(fig)
    return ("<h2>Disagreement on held-out runs</h2><p class='note'>Each run predicted by the model fitted to the "
            "other runs; residual = measured - predicted force.</p>" + residual_fig + bars_fig)


def _sweep_figures(result, data: SweepRecord) -> str:
    from monitor.discovery.sweep import SweepProblem

    problem = SweepProblem(data)
    fig, axes = new_figure(1, 2, size=(9.5, 4.0))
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
    _legend_above(fig, axes, ncol=6)
    curves_fig = figure_svg(fig)

    fig, (ax1, ax2) = new_figure(1, 2, size=(9.5, 3.6))
    gb, ga = result.diagnostics_before["groups"], result.diagnostics_after["groups"]
    axis_label, axis_value = problem.group_axis
    where = [axis_value[group] for group, _ in problem.folds]
    for rows, colour, label in ((gb, "#c0504d", "base model"), (ga, "#1f5fa0", "final model")):
        ax1.semilogy(where, [100 * r["storage_rms"] for r in rows], "o-", color=colour, ms=3, label=f"storage, {label}")
        ax1.semilogy(where, [100 * r["loss_rms"] for r in rows], "s--", color=colour, ms=3, label=f"loss, {label}")
    ax1.set_xlabel(axis_label)
    ax1.set_ylabel("RMS relative error, %")
    fb, fa = result.diagnostics_before["frequencies"], result.diagnostics_after["frequencies"]
    ax2.semilogx([r["frequency_Hz"] for r in fb], [r["phase_error_rad"] for r in fb], "o-", color="#c0504d")
    ax2.semilogx([r["frequency_Hz"] for r in fa], [r["phase_error_rad"] for r in fa], "o-", color="#1f5fa0")
    ax2.axhline(0, color="k", lw=0.5)
    ax2.set_xlabel("frequency, Hz")
    ax2.set_ylabel("mean loss-angle error, rad")
    _legend_above(fig, (ax1, ax2))
    error_fig = figure_svg(fig)
    held = "temperatures" if problem.by_temperature else "frequency groups"
    return (f"<h2>Disagreement on held-out {held}</h2><p class='note'>Dots: measured; dotted: base model, "
            f"solid: final model, each group predicted by the model fitted to the others ({html.escape(held)}). "
            "Right: the loss-angle error (predicted minus measured) of the base model (red) and the final model "
            "(blue).</p>" + curves_fig + error_fig)


def _steps(result) -> str:
    if not result.steps:
        return "<h2>Steps</h2><p>No candidate reduced the held-out gap significantly.</p>"
    path = [(str(k), step.action, step.effect, step.form,
             f"{_gap_text(result, step.gap_before)} → {_gap_text(result, step.gap_after)}")
            for k, step in enumerate(result.steps, 1)]
    parts = ["<h2>Steps</h2><p class='note'>The path of the search: each effect added in the library's form, each "
             "richer form of it within its family kept when held-out data show it (refined), and each effect removed "
             "when, given those added after it, it no longer reduced the held-out gap significantly.</p>",
             html_table(["step", "action", "effect", "form", "held-out gap"], path)]
    for k, step in enumerate(result.steps, 1):
        effect = effect_by_name(step.effect)
        c = step.comparison
        if step.action == "removed":
            parts.append(
                f"<h3>{k}. {html.escape(step.effect)} removed</h3><p>Given the effects added after it, the model "
                f"without it has a held-out gap of {_gap_text(result, step.gap_after)} against "
                f"{_gap_text(result, step.gap_before)} with it: adding it back gives held-out z = {_fmt(c.statistic, 3)}, "
                f"a reduction of the squared gap of {_fmt(100 * c.relative_reduction, 3)} %, not significant. It is "
                "not offered again.</p>")
            parts.append(html_table(["parameter (refitted on all data)", "value", "standard error"],
                                    _parameter_rows(step.parameters)))
            continue
        if step.action == "refined":
            parts.append(
                f"<h3>{k}. {html.escape(step.effect)} refined</h3><p>A richer form within its family: "
                f"{html.escape(step.form)}. Gap {_gap_text(result, step.gap_before)} &rarr; "
                f"{_gap_text(result, step.gap_after)}; against the form before, held-out z = {_fmt(c.statistic, 3)}, "
                f"{_reduction_text(c)}.</p>")
            rows = [(cand.name, _gap_text(result, cand.gap) if cand.gap is not None else "not held out",
                     "kept" if n == 0 else ("significant, not the best" if cand.significant else
                                            "not significant" if cand.gap is not None else "cannot win"))
                    for n, cand in enumerate(step.candidates)]
            parts.append(html_table(["form tried", "held-out gap", "result"], rows))
            if step is _last_refinement(result, "coulomb_friction"):
                parts.append(_friction_chart(result))
            parts.append(html_table(["parameter (refitted on all data)", "value", "standard error"],
                                    _parameter_rows(step.parameters)))
            continue
        parts.append(
            f"<h3>{k}. {html.escape(step.effect)}</h3><p>{html.escape(effect.meaning)}. Signature: "
            f"{html.escape(effect.signature)}. Gap {_gap_text(result, step.gap_before)} &rarr; "
            f"{_gap_text(result, step.gap_after)}; held-out z = {_fmt(c.statistic, 3)} (p = {_fmt(c.p_value, 2)}), "
            f"{_reduction_text(c)}.</p>"
        )
        if step.rival is not None:
            parts.append(_rival_text(result, step))
        if step.phase is not None:
            parts.append(_phase_chart(step))
        branches = [p for p in step.parameters if _branch_time(p["name"]) is not None]
        if branches:
            active = [p for p in branches if p["value"] is not None and p["value"] > 0]
            parts.append(f"<p class='note'>Relaxation spectrum: {len(active)} branches with a modulus above zero, "
                         f"{_fmt(sum(p['value'] for p in active), 4)} MPa together (plotted under "
                         "<i>Relaxation spectrum</i>).</p>")
        parts.append(html_table(["parameter (refitted on all data)", "value", "standard error"],
                                _parameter_rows(step.parameters)))
        parts += [_skew_note(p) for p in step.parameters if p["name"] == "skew_s" and step.effect == "channel_time_skew"]
    return "".join(parts)


def _reduction_text(c) -> str:
    """How much of the squared held-out gap a step removed (all of it when the noise-corrected
    square falls below zero)."""
    if c.relative_reduction >= 1.0:
        return "the whole squared gap removed (its noise-corrected estimate falls below zero)"
    return f"reduction of the squared gap {100 * c.relative_reduction:.1f} %"


def _last_refinement(result, effect: str):
    """The last ``refined`` step of ``effect`` when it is in the final model, else ``None``."""
    if result.model is None or effect not in result.model.effects:
        return None
    return next((st for st in reversed(result.steps) if st.effect == effect and st.action == "refined"), None)


def _friction_chart(result) -> str:
    """The final model's friction magnitude against speed, beside the library's constant (the
    first step's ``F_c``); empty when the friction kept a magnitude constant in speed."""
    model = result.model
    knots = (model.settings.get("coulomb_friction") or {}).get("speed_knots_mm_s")
    if not knots:
        return ""
    speed = np.array([0.0] + [float(k) for k in knots])
    rows = [model.parameter(f"friction_N_at_{j}") for j in range(speed.size)]
    value = np.array([p.value for p in rows])
    se = np.array([p.standard_error if p.standard_error is not None else 0.0 for p in rows])
    first = next(st for st in result.steps if st.effect == "coulomb_friction" and st.action == "added")
    constant = next((p["value"] for p in first.parameters if p["name"] == "friction_N"), None)
    layers = [Line(speed, value, "piecewise linear magnitude m(|v|)", "#1f5fa8"),
              Points(speed, value, "at the knots, ± 1 standard error", "#1f5fa8", 2.6, yerr=se)]
    if constant is not None:
        layers.append(HLine(float(constant), f"the library's constant F_c = {_fmt(constant, 3)} N", "#b03a2e"))
    load = "load" in (model.settings.get("coulomb_friction") or {})
    chart = XYChart((Panel(tuple(layers), "friction force [N]"),), "Friction against speed", "speed |v| [mm/s]",
                    caption="The friction's magnitude as the refined form holds it: linear between the knots, constant "
                            "beyond the last" + (", at zero displacement (the load term adds c x)" if load else "")
                            + "; the red line is the constant magnitude the library's form fitted first.")
    return chart.html()


def _squares_text(result, value: float) -> str:
    """A difference of squared gaps in the gap's unit squared."""
    if result.domain == "sweep":
        return f"{1e4 * value:.3g} %²"
    return f"{value:.3g} N²"


def _rival_text(result, step) -> str:
    """What tells the effect added from its nearest rival fitted in its place."""
    r = step.rival
    if r.get("effect") is None:
        return f"<p class='note'>Nearest rival: none ({html.escape(r.get('why', ''))}).</p>"
    se, z = r["standard_error"], r["z"]
    verdict = ("" if z is None or z >= 2 else " The held-out data do not tell the two apart." if z > -2
               else f" {html.escape(r['effect'])} does better here: the data favour it, not {html.escape(step.effect)}.")
    return (
        f"<p><b>Against its nearest rival</b>, {html.escape(r['effect'])} ({html.escape(r['fitted'])}): held-out gap "
        f"{_gap_text(result, r['gap_effect'])} with {html.escape(step.effect)}, {_gap_text(result, r['gap_rival'])} "
        f"with {html.escape(r['effect'])}; their squares differ by {_squares_text(result, r['difference'])} ± "
        f"{_squares_text(result, se)} (z = {_fmt(z, 3)}).{verdict}</p>")


def _phase_chart(step) -> str:
    """A channel skew's phase evidence: the residual's phase before it against frequency, the line
    the fitted skew gives, and what its rival leaves."""
    ph, rival = step.phase, (step.rival or {}).get("effect")
    f = np.array(ph["frequency_Hz"])
    layers = [Points(f, np.array(ph["before_rad"]), "before the skew (held-out residual)", "#c0504d", 3.0),
              Line(f, np.array(ph["skew_rad"]), f"the fitted skew, 2πfτ with τ = {_seconds_text(ph['skew_s'])}",
                   "#1f5fa0", 1.6)]
    already = (step.rival or {}).get("fitted", "").startswith("already")
    if rival and not already:
        layers.append(Points(f, np.array(ph["rival_rad"]), f"{rival} in its place", "#2e8b57", 2.6))
    rival_words = (f"{rival} is already in the model, so the phase before is what it leaves" if already
                   else f"green: what {rival} leaves in its place")
    layers.append(Points(f, np.array(ph["after_rad"]), "with the skew", "#555555", 2.0))
    chart = XYChart((Panel(tuple(layers), "phase error [rad]"),), "Phase against frequency", "frequency f [Hz] (log scale)",
                    xlog=True, caption=f"A delay gives a phase linear in f; {rival_words}. The line through the phase "
                                       f"before gives τ = {_seconds_text(ph['skew_from_phase_s'])} (the model's other "
                                       "parameters take up part of a delay's phase before it is added); RMS phase error "
                                       f"{_fmt(ph['rms_before_rad'], 3)} rad before, "
                                       f"{_fmt(ph['rms_before_about_line_rad'], 3)} rad about that line, "
                                       f"{_fmt(ph['rms_after_rad'], 3)} rad with the skew"
                                       + ("" if already else f", {_fmt(ph['rms_rival_rad'], 3)} rad with {rival}") + ".")
    return chart.html()


def _model(result, path: Path) -> str:
    """The discovered model: its parameters with standard errors, and how to use it."""
    model = result.model
    if model is None:
        return ""
    rows = [(p.name, p.belongs_to, *_value_cells(p.as_dict())) for p in model.parameters
            if _branch_time(p.name) is None]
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
                     for k, v in model.references.items() if v is not None)
    n_branches = sum(1 for p in model.parameters if _branch_time(p.name) is not None)
    spectrum = f" The {n_branches} branches of its relaxation spectrum are plotted below." if n_branches else ""
    usage = ("<p class='note'>Use it: <code>discover --model</code> continues the search from it (its effects are "
             "refitted to the new data and not offered again)"
             + ("; <code>simulate --model</code> writes recordings that carry its effects, each burst one run."
                if model.data == "time" else "; <code>simulate --model</code> takes models of recordings only.")
             + "</p>")
    return (
        f"<h2>The discovered model ({html.escape(name)})</h2><p>{html.escape(model.describe())}, fitted to all the data; "
        f"{len(model.parameters)} parameters with their covariance, relative to {html.escape(refs)}.{started}"
        f"{spectrum}</p>"
        + html_table(["parameter", "belongs to", "value", "standard error"], rows)
        + usage + f"<pre>{html.escape(commands)}</pre>"
        "<p class='note'>Predictions outside the data it was fitted on (frequencies, amplitudes, temperatures "
        "of the domain in the file) are flagged as extrapolated.</p>"
    )


def _spectrum(result) -> str:
    """The relaxation spectrum of the final model, and of each step that had one: modulus of each
    branch against its relaxation time (log scale), with standard errors; a short table."""
    series = []
    final_shown = result.model is not None and result.model.spectrum_s is not None
    for k, step in enumerate(result.steps, 1):
        rows = [(_branch_time(p["name"]), p["value"], p["standard_error"]) for p in step.parameters
                if _branch_time(p["name"]) is not None and p["value"] is not None]
        if rows and not (final_shown and k == len(result.steps)):  # the last step's fit is the final model
            series.append((f"after step {k} ({step.effect})", rows))
    if final_shown:
        rows = [(_branch_time(p.name), p.value, p.standard_error) for p in result.model.parameters
                if _branch_time(p.name) is not None]
        series.append(("final model (model.json)", rows))
    if not series:
        return ""
    colours = ["#bbbbbb", "#8064a2", "#e6850e", "#2e8b57", "#1f5fa0"]
    layers = []
    for (label, rows), colour in zip(series[-len(colours):], colours[-len(series):]):
        tau, value, se = (np.array([r[j] if r[j] is not None else 0.0 for r in sorted(rows)], dtype=float)
                          for j in range(3))
        layers.append(Points(tau, value, label, colour, 2.6, yerr=se))
    chart = XYChart((Panel(tuple(layers), "branch modulus [MPa]"),), "Relaxation spectrum",
                    "relaxation time τ [s] (log scale)", xlog=True,
                    caption="Each point a Maxwell branch of the spectrum (modulus and its standard error); branches "
                            "held at zero lie on the axis. Relaxation times are at the reference temperature of the "
                            "shift.")
    final = series[-1][1]
    active = [(t, v) for t, v, _ in final if v is not None and v > 0]
    total = sum(v for _, v in active)
    centre = 10 ** (sum(v * np.log10(t) for t, v in active) / total) if total > 0 else float("nan")
    table = html_table(["spectrum", series[-1][0]], [
        ("branches (above zero)", f"{len(final)} ({len(active)})"),
        ("relaxation times", f"{_fmt(min(t for t, _, _ in final), 3)} to {_fmt(max(t for t, _, _ in final), 3)} s"),
        ("moduli together", f"{_fmt(total, 4)} MPa"),
        ("modulus-weighted centre", f"{_fmt(centre, 3)} s"),
    ])
    return "<h2>Relaxation spectrum</h2>" + chart.html() + table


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
    if len(parts) == 1:
        return ""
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


def _correlations(corr: dict) -> str:
    """The residual's correlations across held-out groups, one row per variable and quantity;
    empty when there is none."""
    rows = [(var, quantity, _fmt(value, 2)) for var, values in corr.items() for quantity, value in values.items()
            if value is not None]
    if not rows:
        return ""
    return ("<p class='note'>Correlation across held-out groups of the residual with:</p>"
            + html_table(["variable", "residual quantity", "correlation"], rows))


def _diagnostics(result) -> str:
    parts = ["<h2>Residual diagnostics (held-out)</h2>"]
    for title, diag in (("base model", result.diagnostics_before), ("final model", result.diagnostics_after)):
        if result.domain == "time":
            keys = ["run_id", "frequency_Hz", "amplitude_mm", "temperature_C", "rms_N", "noise_N", "in_phase_N",
                    "quadrature_N", "phase_error_rad", "harmonic2_N", "harmonic3_N", "mean_N", "velocity_sign_step_N",
                    "first_over_last_cycle"]
            rows = [[r[k] if isinstance(r[k], str) else _fmt(r[k], 3) for k in keys] for r in diag["runs"]]
        else:
            keys = ["group", "temperature_C", "storage_rms", "loss_rms"]
            rows = [[r[k] if isinstance(r[k], str) else _fmt(r[k], 3) for k in keys] for r in diag["groups"]]
        body = (html_table(keys, rows) if rows else "") + _correlations(diag["correlations"])
        if body:
            parts.append(f"<h3>{title}</h3>" + body)
    return "".join(parts) if len(parts) > 1 else ""
