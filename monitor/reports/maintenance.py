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

import pandas as pd

from monitor.detection import CAUSES
from monitor.iotools.files import atomic_write_text
from monitor.reports.condition import LEVEL_COLOURS, change_figure, quality_figure, risk_figure, values_figure
from monitor.reports.html import html_page, html_table

__all__ = ["render_maintenance_report", "write_maintenance_report", "recommendation"]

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
    colour = LEVEL_COLOURS.get(level, "#1a7f37")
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
    body.append(values_figure(bins, belt_alerts).svg())
    body.append(change_figure(bins, belt_alerts).svg())
    body.append(risk_figure(bins, belt_alerts).svg())
    body.append("<h3>Alerts</h3>")
    if belt_alerts:
        body.append(html_table(["level", "cause", "raised (UTC)", "until", "duration", "stiffness change",
                                "loss-factor change", "peak risk", "why"], _alert_rows(belt_alerts)))
    else:
        body.append("<p class='ok'>No alert.</p>")
    body.append("<h3>Data quality</h3>")
    body.append(quality_figure(bins).svg())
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
