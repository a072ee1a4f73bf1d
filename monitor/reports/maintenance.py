"""The maintenance report: one self-contained HTML file (inline SVG, no network) per run.

Written for a maintenance planner deciding whether to inspect a belt. For each belt: a verdict
in plain words with the recommended action, the identified stiffness and damping against the
belt's own baseline over time (values with the baseline's band, and deviations with their
uncertainty), the risk timeline with the alert levels, the alert table with the evidence, and
the data quality. Only formats what :class:`monitor.detection.detector.Detector` computed.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.detection import CAUSES, LEVELS
from monitor.iotools.files import atomic_write_text
from monitor.reports.html import figure_svg, html_page, html_table, new_figure

__all__ = ["render_maintenance_report", "write_maintenance_report", "recommendation"]

_LEVEL_COLOUR = {"watch": "#e8c547", "warning": "#f08c2e", "alarm": "#d93025"}
_LABEL = {
    "static_stiffness": "static stiffness a0/x0 [N/mm]",
    "dynamic_stiffness": "dynamic stiffness b1/M [N/mm]",
    "damping_coefficient": "damping coefficient a1/(wM) [N·s/mm]",
}
_ACTIONS = {
    "degumming": {
        "alarm": "Plan an inspection of the belt soon: the rubber is losing stiffness and dissipating more energy, "
                 "the signature of rubber coming away from the steel cords (degumming).",
        "warning": "Schedule an inspection at the next planned stop: the belt shows the early signature of degumming.",
        "watch": "No action yet; the belt is being watched for a possible early degumming.",
    },
    "calibration": {
        "alarm": "Check the load cell before anything else: stiffness and damping changed by the same factor, which a "
                 "gain error of the tension measurement causes; the belt itself shows no sign of degumming.",
        "warning": "Check the load-cell calibration: the readings scale as a gain error would make them.",
        "watch": "No action yet; the tension readings may be drifting in scale.",
    },
    "data_quality": {
        "alarm": "Repair the instrumentation: the data is too poor to judge the belt.",
        "warning": "Repair the instrumentation: many windows are rejected, noisy or missing, so the belt's condition "
                   "cannot be judged reliably until the data is good again.",
        "watch": "Check the sensors and the logger: the data quality has dropped.",
    },
    "out_of_domain": {
        "watch": "No action on the belt: it runs outside the loads, speeds or temperatures it was commissioned at, "
                 "where the baseline cannot say what is normal. Recommission if this is the new normal.",
    },
    "unexplained": {
        "alarm": "Have an engineer review the data: the belt changed in a way that fits neither degumming nor a "
                 "calibration error.",
        "warning": "Have an engineer review the data: a significant change that fits no known signature.",
        "watch": "No action yet; a change without a known signature is being watched.",
    },
}


def recommendation(level: str, cause: str | None) -> str:
    """What to do about a belt at ``level`` with ``cause``, in plain words."""
    if level == "ok" or cause is None:
        return "No action: the belt behaves as it did at commissioning."
    actions = _ACTIONS.get(cause, {})
    return actions.get(level) or next(iter(actions.values()), "Review the data.")


def _times(series) -> np.ndarray:
    return pd.to_datetime(series, utc=True).dt.tz_convert(None).to_numpy()


def _shade_alerts(ax, belt_alerts) -> None:
    for a in belt_alerts:
        t0 = pd.Timestamp(a.t_first).tz_convert(None)
        t1 = pd.Timestamp(a.t_last).tz_convert(None)
        ax.axvspan(t0, t1, color=_LEVEL_COLOUR.get(a.level, "#999"), alpha=0.15, lw=0)


def _values_figure(bins: pd.DataFrame, belt_alerts) -> str:
    fig, axes = new_figure(2, 1, size=(7.2, 4.6), sharex=True)
    t = _times(bins["bin_start"])
    for ax, name in zip(axes, ("static_stiffness", "damping_coefficient")):
        base = bins[f"baseline_{name}"].to_numpy(dtype=float)
        sd = bins[f"baseline_{name}_sd"].to_numpy(dtype=float)
        ax.fill_between(t, base * np.exp(-2 * sd), base * np.exp(2 * sd), color="#9bb8d3", alpha=0.6, lw=0,
                        label="baseline ± 2 sd", step="mid")
        ax.plot(t, base, color="#2f5f8a", lw=0.8, drawstyle="steps-mid", label="baseline at the same M, f, T")
        ax.plot(t, bins[f"measured_{name}"], "o", ms=2.2, color="#222", label="identified (hourly mean)")
        _shade_alerts(ax, belt_alerts)
        ax.set_ylabel(_LABEL[name], fontsize=8)
        ax.tick_params(labelsize=7)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=7)
    axes[0].set_title("Identified stiffness and damping against the belt's own baseline", fontsize=9)
    fig.autofmt_xdate()
    return figure_svg(fig)


def _deviation_figure(bins: pd.DataFrame, belt_alerts) -> str:
    fig, axes = new_figure(3, 1, size=(7.2, 5.6), sharex=True)
    t = _times(bins["bin_start"])
    panels = (
        ("static stiffness\nchange [%]", bins["dev_static_stiffness"], bins["dev_static_stiffness_se"],
         bins["ewma_static_stiffness"]),
        ("dynamic stiffness\nchange [%]", bins["dev_dynamic_stiffness"], bins["dev_dynamic_stiffness_se"],
         bins["ewma_dynamic_stiffness"]),
        ("loss factor a1/b1\nchange [%]", bins["loss_factor_change"], bins["loss_factor_change_se"],
         bins["ewma_damping_coefficient"] - bins["ewma_dynamic_stiffness"]),
    )
    for ax, (label, dev, se, trend) in zip(axes, panels):
        dev, se = 100 * dev.to_numpy(dtype=float), 100 * se.to_numpy(dtype=float)
        ax.fill_between(t, -2 * se, 2 * se, color="#cfd8e3", lw=0, step="mid", label="± 2 se (expected scatter)")
        ax.plot(t, dev, "o", ms=2.2, color="#222", label="change in the hour")
        ax.plot(t, 100 * trend.to_numpy(dtype=float), color="#c0392b", lw=1.2, label="trend (EWMA)")
        ax.axhline(0, color="#666", lw=0.6)
        _shade_alerts(ax, belt_alerts)
        ax.set_ylabel(label, fontsize=7)
        ax.tick_params(labelsize=7)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=7)
    axes[0].set_title("Change against the baseline (degumming: stiffness down, loss factor up)", fontsize=9)
    fig.autofmt_xdate()
    return figure_svg(fig)


def _risk_figure(bins: pd.DataFrame, belt_alerts) -> str:
    fig, ax = new_figure(1, 1, size=(7.2, 2.8))
    t = _times(bins["bin_start"])
    _shade_alerts(ax, belt_alerts)
    ax.plot(t, bins["risk"], color="#222", lw=1.0, drawstyle="steps-mid", label="risk")
    for level, y in zip(LEVELS[1:], (0.25, 0.5, 0.75)):
        ax.axhline(y, color=_LEVEL_COLOUR[level], ls="--", lw=0.9, label=f"{level} threshold")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("risk", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=7)
    ax.set_title("Risk over time (shaded: alert periods)", fontsize=9)
    fig.autofmt_xdate()
    return figure_svg(fig)


def _quality_figure(bins: pd.DataFrame) -> str:
    fig, ax = new_figure(1, 1, size=(7.2, 2.8))
    t = _times(bins["bin_start"])
    ax.plot(t, bins["reject_fraction"], lw=0.9, drawstyle="steps-mid", label="rejected windows (6 h)")
    ax.plot(t, bins["out_of_domain_fraction"], lw=0.9, drawstyle="steps-mid", label="outside the baseline's domain")
    ax.plot(t, bins["data_quality"], color="#222", lw=1.1, drawstyle="steps-mid", label="data-quality score")
    ax.set_ylim(-0.02, 1.02)
    ax.tick_params(labelsize=7)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=7)
    ax.set_title("Data quality (0 good, 1 unusable)", fontsize=9)
    fig.autofmt_xdate()
    return figure_svg(fig)


def _fmt(value, digits=2, suffix="") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{digits}f}{suffix}"


def _alert_rows(belt_alerts):
    rows = []
    for a in belt_alerts:
        ev = a.evidence.get("latest", {})
        raised = a.evidence.get("raised", {})
        hours = (pd.Timestamp(a.t_last) - pd.Timestamp(a.t_first)).total_seconds() / 3600
        stiff = ev.get("stiffness_change_percent")
        stiff_se = ev.get("stiffness_change_se_percent")
        loss = ev.get("loss_factor_change_percent")
        loss_se = ev.get("loss_factor_change_se_percent")
        rows.append([
            a.level, a.cause, a.t_raised[:16].replace("T", " "), a.t_last[:16].replace("T", " ") + (" (open)" if a.open else ""),
            _fmt(hours, 1, " h"),
            f"{_fmt(stiff, 3)} ± {_fmt(stiff_se and 2 * stiff_se, 3)} %" if stiff is not None else "–",
            f"{_fmt(loss, 2)} ± {_fmt(loss_se and 2 * loss_se, 2)} %" if loss is not None else "–",
            _fmt(a.peak_risk, 2),
            raised.get("cause_reason") or _dq_reason(raised),
        ])
    return rows


def _dq_reason(ev: dict) -> str:
    dq = ev.get("data_quality", {})
    parts = [f"{k} {dq[k]:.2f}" for k in ("rejects", "noise", "gaps") if k in dq]
    return f"data-quality score {dq.get('score', 0):.2f} ({', '.join(parts)}); out of domain {ev.get('out_of_domain_fraction', 0):.2f}"


def _belt_section(belt_id: str, bins: pd.DataFrame, belt_alerts, baseline: dict | None) -> str:
    last = bins.iloc[-1]
    level, cause = str(last["alert_level"]), (None if pd.isna(last["cause"]) else str(last["cause"]))
    colour = _LEVEL_COLOUR.get(level, "#1a7f37")
    head = (f"<h2>Belt {html.escape(belt_id)}: <span style='color:{colour}'>{level.upper()}</span>"
            + (f" ({html.escape(cause)})" if cause else "") + "</h2>")
    latest = belt_alerts[-1].evidence.get("latest", {}) if belt_alerts else {}
    facts = [
        f"Period: {bins['t_first'].min():%Y-%m-%d %H:%M} to {bins['t_last'].max():%Y-%m-%d %H:%M} UTC, "
        f"{int(bins['n_windows'].sum())} windows analysed in {len(bins)} hourly bins with data, "
        f"{int(bins['n_rejects'].sum())} rejected.",
    ]
    measured = bins.dropna(subset=["stiffness_change"])
    if len(measured):
        last_bin = measured.iloc[-1]
        facts.append(f"Stiffness in the last hour with data ({last_bin['bin_start']:%Y-%m-%d %H:%M}): "
                     f"{100 * last_bin['stiffness_change']:+.3f} % ± {200 * last_bin['stiffness_change_se']:.3f} % against "
                     "the baseline (95 % interval).")
    if "current_rubber_stiffness_loss_percent" in latest:
        facts.append(f"Estimated loss of rubber stiffness (debonded fraction): {latest['current_rubber_stiffness_loss_percent']:.2f} %"
                     f" ± {2 * latest['current_rubber_stiffness_loss_se_percent']:.2f} %.")
    if latest.get("cause_reason"):
        since = latest.get("change_since")
        when = f" (averaged since the change began, {since[:16].replace('T', ' ')} UTC)" if since else ""
        facts.append(f"Evidence{when}: " + latest["cause_reason"] + ".")
    if baseline:
        if baseline.get("kind") == "paper":
            facts.append("<b>Caution:</b> " + html.escape(baseline.get("caution", "")))
        else:
            facts.append(f"Baseline: learned from commissioning ({html.escape(str(baseline.get('commissioning', '')))}); "
                         f"spread {', '.join(f'{v:.3f} %' for v in baseline.get('spread_percent', []))} "
                         "(static, dynamic, damping).")
    body = [head, f"<p><b>{html.escape(recommendation(level, cause))}</b></p>",
            "<ul>" + "".join(f"<li>{f}</li>" for f in facts) + "</ul>"]
    body.append(_values_figure(bins, belt_alerts))
    body.append(_deviation_figure(bins, belt_alerts))
    body.append(_risk_figure(bins, belt_alerts))
    body.append("<h3>Alerts</h3>")
    if belt_alerts:
        body.append(html_table(["level", "cause", "raised (UTC)", "until", "duration", "stiffness change",
                                "loss-factor change", "peak risk", "why"], _alert_rows(belt_alerts)))
    else:
        body.append("<p class='ok'>No alert.</p>")
    body.append("<h3>Data quality</h3>")
    body.append(_quality_figure(bins))
    return "\n".join(body)


_GLOSSARY = (
    "<h2>How to read this report</h2><ul>"
    "<li><b>Stiffness and damping</b> are measured on the whole belt (cords and rubber) from every few periods "
    "of loading, and compared with what this belt showed at the same load amplitude M, frequency f and "
    "temperature T when it was commissioned. Degumming lowers the stiffness and raises the loss factor.</li>"
    "<li><b>Risk</b> (0 to 1) combines the accumulated evidence of a change (a CUSUM of the hourly deviations, "
    "each weighed by its uncertainty) with an isolation forest that flags hours unlike commissioning.</li>"
    "<li><b>Levels</b>: watch (early evidence), warning (a change is established), alarm (a strong, "
    "persistent change). A level needs two hours of building evidence to be raised and three quiet hours "
    "to be lowered.</li>"
    "<li><b>Causes</b>: " + "; ".join(f"<i>{k}</i>: {html.escape(v)}" for k, v in CAUSES.items()) + ".</li></ul>"
)


def render_maintenance_report(bins: pd.DataFrame, alerts, baselines: dict | None = None, notes=(),
                              title: str = "Belt condition report") -> str:
    """The report as one HTML document.

    Parameters
    ----------
    bins : DataFrame
        :attr:`monitor.detection.detector.DetectionResult.bins` (one or several belts).
    alerts : sequence of Alert
    baselines : dict, optional
        ``{belt_id: baseline.describe()}``.
    notes : sequence of str
        Cautions to show at the top.
    title : str

    Returns
    -------
    str
    """
    baselines = baselines or {}
    parts = []
    if notes:
        parts.append("<div class='note'>" + "".join(f"<p>{html.escape(n)}</p>" for n in notes) + "</div>")
    if bins is None or bins.empty:
        parts.append("<p>No windows were analysed: nothing to report.</p>")
        return html_page(title, "\n".join(parts) + _GLOSSARY)
    overview = []
    for belt_id, b in bins.groupby("belt_id", sort=True):
        last = b.iloc[-1]
        cause = None if pd.isna(last["cause"]) else str(last["cause"])
        overview.append([belt_id, str(last["alert_level"]), cause or "–", recommendation(str(last["alert_level"]), cause)])
    parts.append(html_table(["belt", "level now", "cause", "what to do"], overview))
    for belt_id, b in bins.groupby("belt_id", sort=True):
        belt_alerts = [a for a in alerts if a.belt_id == belt_id]
        parts.append(_belt_section(str(belt_id), b.sort_values("bin_start"), belt_alerts, baselines.get(belt_id)))
    parts.append(_GLOSSARY)
    return html_page(title, "\n".join(parts))


def write_maintenance_report(path, bins: pd.DataFrame, alerts, baselines: dict | None = None, notes=(),
                             title: str = "Belt condition report") -> Path:
    """Write :func:`render_maintenance_report` to ``path`` atomically (:func:`monitor.iotools.files.atomic_write_text`)."""
    return atomic_write_text(path, render_maintenance_report(bins, alerts, baselines, notes, title))
