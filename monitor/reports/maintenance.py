"""The maintenance report: one self-contained HTML file (inline SVG, no network) per run.

Written for a maintenance planner deciding whether to inspect a belt. For each belt, first a
verdict (``.verdict``: the headline, what to do, the facts behind it, how much evidence there
is and what the belt is compared with) and the data behind it (windows, rejects and their
reasons in plain words, lost data in red); then the identified stiffness and damping against
the belt's baseline over time, the changes with their 95 % intervals, the risk timeline, the
alert table and the data quality. With several belts an overview table comes first. The page
ends with how to read it (including every reject reason, :mod:`monitor.reports.reasons`) and
its provenance (when, by which version, from which inputs, against which baselines, with
which options).

The verdicts come from the caller (:mod:`monitor.detection.verdict`); without one for a belt
the level and cause of its last bin are shown, with :func:`recommendation`. Only formats what
:class:`monitor.detection.detector.Detector` and the caller computed.
"""
from __future__ import annotations

import html
import math
import re
from importlib import metadata
from pathlib import Path

import pandas as pd

from monitor.detection import CAUSES
from monitor.detection.verdict import ACTIONS
from monitor.iotools.files import atomic_write_text
from monitor.reports.condition import (
    LEVEL_COLOURS,
    Z95,
    change_figure,
    quality_figure,
    quality_score_text,
    risk_figure,
    rubber_figure,
    values_figure,
)
from monitor.reports.html import Markup, html_page, html_table
from monitor.reports.reasons import REJECT_REASONS, explain, reason_rows

__all__ = ["render_maintenance_report", "write_maintenance_report", "recommendation", "fallback_verdict",
           "ci95_text"]

_LEVELS = ("ok", "watch", "warning", "alarm")


def recommendation(level: str, cause: str | None) -> str:
    """What to do about a belt at ``level`` with ``cause``, in plain words (used when no verdict is given)."""
    if level == "ok":
        return "No alert raised."
    if cause is None:
        return f"A {level} alert is raised without a known cause: have an engineer review the data."
    actions = ACTIONS.get(cause, {})
    return actions.get(level) or next(iter(actions.values()), "Review the data.")


# -- formatting --------------------------------------------------------------------------------
def _esc(text) -> str:
    """Text for element content (attribute values are written with :func:`_attr`)."""
    return html.escape(str(text), quote=False)


def _attr(text) -> str:
    return html.escape(str(text), quote=True)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _when(value) -> str:
    """``2024-03-05 18:03`` (UTC) of an ISO text or a timestamp; '–' when unknown."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    try:
        stamp = pd.Timestamp(value)
    except (ValueError, TypeError):
        return str(value)
    stamp = stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")
    return f"{stamp:%Y-%m-%d %H:%M}"


def _day(value) -> str:
    return _when(value)[:10]


def _ci(value, se, digits: int, unit: str = " %") -> str:
    """``-0.252 ± 0.017 %``: a value and its 95 % half-interval (from a standard error)."""
    if not _finite(value):
        return "–"
    if not _finite(se):
        return f"{value:+.{digits}f}{unit}"
    return f"{value:+.{digits}f} ± {Z95 * se:.{digits}f}{unit}"


_SE = re.compile(r"([+\-−]?\d+(?:\.(\d+))?) %\s*\(se (\d+(?:\.\d+)?)\)")


def ci95_text(text: str) -> str:
    """Detection's wording with ``X % (se S)`` rewritten as ``X % ± 1.96 S %`` (95 % intervals everywhere)."""
    def repl(m: re.Match) -> str:
        digits = len(m.group(2) or "")
        return f"{m.group(1)} % ± {Z95 * float(m.group(3)):.{digits}f} %"
    return _SE.sub(repl, text or "")


_LEADING_NUMBERS = re.compile(r"^stiffness [^;]*?\(se [^)]*\), loss factor [^;]*?\(se [^)]*\);\s*")


def _why(reason: str | None) -> str:
    """Detection's reason without its leading stiffness and loss-factor figures (the row's columns give them)."""
    rest = _LEADING_NUMBERS.sub("", reason or "")
    return ci95_text(rest[:1].upper() + rest[1:]) if rest else ""


def _bytes(n) -> str:
    if not _finite(n):
        return "–"
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit} ({int(n):,} bytes)"
    return f"{int(n)} bytes"


# -- verdicts ----------------------------------------------------------------------------------
def _baseline_kind(baseline: dict | None) -> str | None:
    if not baseline:
        return None
    if baseline.get("kind") == "paper":
        return "paper"
    return "self-commissioned" if str(baseline.get("origin", "")).startswith("self") else "own"


def _commissioning(baseline: dict | None) -> dict | None:
    period = (baseline or {}).get("commissioning_period")
    if not period:
        return None
    return {"from": period[0], "to": period[1], "windows": baseline.get("commissioning_windows"),
            "bins": baseline.get("commissioning_bins")}


def fallback_verdict(belt_id: str, bins: pd.DataFrame, belt_alerts, baseline: dict | None = None,
                     notes=()) -> dict:
    """A verdict in the shape of :mod:`monitor.detection.verdict`'s, from the belt's last bin.

    For callers that pass no verdict: the level and cause of the last bin, the action of
    :func:`recommendation`, the facts the bins and the last alert hold. ``evidence`` is None
    (not assessed) and the reject reasons are unknown.
    """
    last = bins.iloc[-1]
    level = str(last["alert_level"])
    cause = None if pd.isna(last["cause"]) else str(last["cause"])
    windows, rejects = int(bins["n_windows"].sum()), int(bins["n_rejects"].sum())
    facts = [f"Period: {_when(bins['t_first'].min())} to {_when(bins['t_last'].max())} UTC, {windows} windows "
             f"analysed in {len(bins)} hourly bin{'s' if len(bins) != 1 else ''} with data, {rejects} rejected."]
    measured = bins.dropna(subset=["stiffness_change"])
    if len(measured):
        b = measured.iloc[-1]
        facts.append(f"Stiffness in the last hour with data ({_when(b['bin_start'])} UTC): "
                     f"{_ci(100 * b['stiffness_change'], 100 * b['stiffness_change_se'], 3)} against the baseline "
                     "(95 % interval).")
    latest = belt_alerts[-1].evidence.get("latest", {}) if belt_alerts else {}
    if _finite(latest.get("current_rubber_stiffness_loss_percent")):
        facts.append("Estimated loss of rubber stiffness (debonded fraction) at the last alert's latest evidence: "
                     + _ci(latest["current_rubber_stiffness_loss_percent"],
                           latest.get("current_rubber_stiffness_loss_se_percent"), 2).lstrip("+")
                     + " (95 % interval).")
    if latest.get("cause_reason"):
        since = latest.get("change_since")
        when = f", averaged since the change began {_when(since)} UTC" if since else ""
        facts.append(f"Latest evidence ({_when(belt_alerts[-1].t_last)} UTC{when}): "
                     f"{ci95_text(latest['cause_reason'])} (95 % intervals).")
    kind = _baseline_kind(baseline)
    if kind == "paper" and baseline.get("caution") and not any("paper" in str(n) for n in notes):
        facts.append("Caution: " + baseline["caution"])
    headline = level.upper() + (f" — {cause.replace('_', ' ')}" if cause and level != "ok" else "")
    return {"level": level, "cause": cause, "evidence": None, "baseline": kind,
            "commissioning": _commissioning(baseline), "headline": headline,
            "action": recommendation(level, cause), "statements": facts, "projection": None,
            "data": {"windows": windows, "rejects": rejects,
                     "reject_fraction": rejects / max(windows + rejects, 1), "lost": None, "lost_lines": [],
                     "reject_reasons": None}}


def _baseline_line(v: dict) -> str:
    com = v.get("commissioning") or {}
    said = " ".join(v.get("statements") or ())
    if (com.get("from") and _day(com["from"]) in said) or (v.get("baseline") == "paper" and "paper" in said):
        return ""  # the verdict's statements already say it
    period = (f"{_day(com.get('from'))} to {_day(com.get('to'))}" if com.get("from") else None)
    counts = (f" ({com['windows']} windows in {com['bins']} hourly bins)"
              if com.get("windows") is not None and com.get("bins") is not None else "")
    kind = v.get("baseline")
    if kind == "paper":
        return ("Compared with: the paper's ST1600 laws, not this belt (it has no commissioning baseline), so "
                "alerts go no higher than watch.")
    if kind == "self-commissioned":
        return ("Compared with: a baseline commissioned on the first days of these data"
                + (f", {period}{counts}" if period else "") + "; a change that began before then cannot be seen.")
    if kind == "own":
        return "Compared with: the belt's own baseline" + (f", commissioned {period}{counts}." if period else ".")
    return ""


def _evidence_line(v: dict) -> str:
    have, need = v.get("evidence_hours"), v.get("required_hours")
    amounts = f"{have:.0f} h of data, {need:.0f} h needed" if _finite(have) and _finite(need) else ""
    if v.get("evidence") == "sufficient":
        return "Evidence: sufficient" + (f" ({amounts})." if amounts else ".")
    if v.get("evidence") == "insufficient":
        return "Evidence: not enough data yet for a verdict" + (f" ({amounts})." if amounts else ".")
    return ""


def _projection_line(v: dict) -> str:
    p = v.get("projection")
    if not p or any(_day(p.get("earliest")) in s for s in v.get("statements") or ()):
        return ""  # the verdict's statements already give it
    rate = _ci(p.get("rate_percent_per_day"), p.get("rate_se_percent_per_day"), 3, " % per day")
    return (f"Projection: at the present rate ({rate}, 95 % interval) the stiffness loss reaches "
            f"{p.get('target_loss_percent', float('nan')):g} % between {_day(p.get('earliest'))} and "
            f"{_day(p.get('latest'))}.")


def _verdict_html(belt_id: str, v: dict, source: str) -> str:
    level = v.get("level") if v.get("level") in _LEVELS else "none"
    if v.get("evidence") == "insufficient":
        level = "none"
    lines = [line for line in (_evidence_line(v), _baseline_line(v), _projection_line(v)) if line]
    statements = "".join(f"<li>{_esc(s)}</li>" for s in v.get("statements") or ())
    return (f"<div class='verdict level-{level}' data-source='{source}' data-belt='{_attr(belt_id)}'>"
            f"<p class='headline'>{_esc(v.get('headline') or str(v.get('level', '')).upper())}</p>"
            f"<p class='action'>{_esc(v.get('action') or '')}</p>"
            + (f"<ul class='statements'>{statements}</ul>" if statements else "")
            + "".join(f"<p>{_esc(line)}</p>" for line in lines) + "</div>")


def _data_html(v: dict) -> str:
    d = v.get("data") or {}
    out = ["<div class='data-block'><h3>Data behind this verdict</h3>"]
    if d.get("lost"):
        lines = d.get("lost_lines") or ["part of the input could not be read"]
        out.append("<p class='lost'>Data lost: " + "; ".join(_esc(line) for line in lines) + "</p>")
    windows, rejects = d.get("windows"), d.get("rejects")
    if windows is not None and rejects is not None:
        fraction = d.get("reject_fraction")
        fraction = fraction if _finite(fraction) else rejects / max(windows + rejects, 1)
        out.append(f"<p>{int(windows)} windows accepted, {int(rejects)} rejected ({100 * fraction:.1f} % of the "
                   f"{int(windows + rejects)} windows analysed)"
                   + ("; nothing was lost reading the input.</p>" if d.get("lost") is False else ".</p>"))
    reasons = d.get("reject_reasons")
    if reasons:
        counts = {r["reason"]: r.get("count", 0) for r in reasons}
        meanings = {r["reason"]: r.get("meaning") for r in reasons if r.get("meaning")}
        total = (windows + rejects) if windows is not None and rejects is not None else None
        rows = reason_rows(counts, total, meanings)
        items = "".join(f"<li><code>{_esc(r[0])}</code>: <b>{r[1]} windows ({r[2]} of all)</b>"
                        + (f", {_esc(r[3])}" if r[3] else "") + f". {_esc(r[4])}</li>" for r in rows[:5])
        out.append(f"<p>Why windows were rejected (most frequent first):</p><ul class='reasons'>{items}</ul>")
        if len(rows) > 5:
            out.append("<p class='note'>Also: " + ", ".join(f"{_esc(r[0])} ({r[1]})" for r in rows[5:]) + ".</p>")
    elif rejects:
        out.append("<p class='note'>The reason of every rejected window is in <code>rejects.parquet</code> "
                   "(and counted in <code>summary.json</code>); <a href='#reasons'>what each reason means</a>.</p>")
    out.append("</div>")
    return "".join(out)


# -- the belt's section ------------------------------------------------------------------------
def _alert_rows(belt_alerts):
    rows = []
    for a in belt_alerts:
        ev = a.evidence.get("raised") or a.evidence.get("latest") or {}
        hours = (pd.Timestamp(a.t_last) - pd.Timestamp(a.t_first)).total_seconds() / 3600
        colour = LEVEL_COLOURS.get(a.level, "#222")
        rows.append([
            Markup(f"<b style='color:{colour}'>{_esc(a.level)}</b><br>{_esc(a.cause or '–')}"),
            _when(a.t_raised),
            Markup(f"<span class='nowrap'>{_when(a.t_last)}</span><br>"
                   f"<span class='nowrap'>{'open, ' if a.open else ''}{hours:.1f} h</span>"),
            f"{a.peak_risk:.2f}" if _finite(a.peak_risk) else "–",
            _ci(ev.get("stiffness_change_percent"), ev.get("stiffness_change_se_percent"), 3),
            _ci(ev.get("loss_factor_change_percent"), ev.get("loss_factor_change_se_percent"), 2),
            _why(ev.get("cause_reason")) or _dq_reason(ev),
        ])
    return rows


def _dq_reason(ev: dict) -> str:
    dq = ev.get("data_quality", {})
    parts = [f"{k} {dq[k]:.2f}" for k in ("rejects", "noise", "gaps") if k in dq]
    return (f"data-quality score {dq.get('score', 0):.2f} ({', '.join(parts)}); "
            f"share outside the baseline's domain {ev.get('out_of_domain_fraction', 0):.2f}")


_ALERT_HEADER = ["level, cause", "raised (UTC)", "until (UTC), duration", "peak risk",
                 "stiffness change at raise, ± 95 %", "loss-factor change at raise, ± 95 %",
                 "why it was raised"]


def _belt_section(belt_id: str, bins: pd.DataFrame, belt_alerts, baseline: dict | None, verdict: dict | None,
                  notes, t_range, drift: pd.DataFrame | None = None) -> str:
    source = "verdict" if verdict else "bins"
    v = verdict or fallback_verdict(belt_id, bins, belt_alerts, baseline, notes)
    body = [f"<section class='belt' id='belt-{_attr(belt_id)}'><h2>Belt {_esc(belt_id)}</h2>",
            _verdict_html(belt_id, v, source), _data_html(v),
            values_figure(bins, belt_alerts, t_range).html(), change_figure(bins, belt_alerts, t_range).html(),
            risk_figure(bins, belt_alerts, t_range).html(), "<h3>Alerts</h3>"]
    if belt_alerts:
        body.append("<p class='note'>One row per alert episode; its figures are the evidence when it was raised "
                    "(mean change since the change began, with 95 % intervals).</p>")
        body.append(html_table(_ALERT_HEADER, _alert_rows(belt_alerts),
                               numeric=[False, False, False, True, True, True, False],
                               nowrap=[False, True, False, False, True, True, False], cls="alerts", stack=True))
    else:
        body.append("<p class='ok'>No alert in this period.</p>")
    body.append("<h3>Data quality</h3>")
    body.append(quality_figure(bins, belt_alerts, t_range).html())
    if drift is not None and len(drift):
        body.append("<h3>The rubber's parameters</h3>")
        body.append(rubber_figure(drift, t_range).html())
    body.append("</section>")
    return "\n".join(body)


def _overview(belts, verdicts, groups) -> str:
    rows = []
    for belt_id in belts:
        v = verdicts.get(belt_id) or fallback_verdict(belt_id, *groups[belt_id])
        rows.append([Markup(f"<a href='#belt-{_attr(belt_id)}'>{_esc(belt_id)}</a>"),
                     Markup(f"<b>{_esc(v.get('headline', ''))}</b>"), v.get("action", ""),
                     {"sufficient": "sufficient", "insufficient": "not enough data"}.get(v.get("evidence"), "–")])
    return "<div class='overview'>" + html_table(["belt", "verdict", "what to do", "evidence"], rows,
                                                 numeric=[False] * 4, cls="overview", stack=True) + "</div>"


# -- the page ----------------------------------------------------------------------------------
def _version(provenance: dict) -> str:
    if provenance.get("version"):
        return str(provenance["version"])
    try:
        return metadata.version("belt-monitor")
    except metadata.PackageNotFoundError:
        return "unknown"


def _lead(provenance: dict, baselines: dict, verdicts: dict) -> str:
    parts = []
    if provenance.get("generated"):
        parts.append(f"Generated {_when(provenance['generated'])} UTC")
    parts.append(f"belt-monitor {_version(provenance)}")
    names = [str(i.get("name", "")) for i in provenance.get("inputs") or ()]
    if names:
        parts.append("from " + (", ".join(names) if len(names) <= 3 else f"{names[0]} and {len(names) - 1} more files"))
    kinds = {b: (verdicts.get(b) or {}).get("baseline") or _baseline_kind(d) for b, d in baselines.items()}
    named = {"own": "the belt's own", "self-commissioned": "self-commissioned", "paper": "the paper's laws"}
    if kinds:
        parts.append("baseline " + ", ".join(f"{b}: {named.get(k, k or 'none')}" for b, k in sorted(kinds.items())))
    return "<p class='lead'>" + _esc("; ".join(parts)) + " (<a href='#provenance'>provenance</a>).</p>"


def _provenance_html(provenance: dict, baselines: dict, verdicts: dict, belts) -> str:
    out = ["<section class='provenance' id='provenance'><h2>Provenance</h2>"]
    rows = [["generated (UTC)", _when(provenance["generated"]) if provenance.get("generated") else "not recorded"],
            ["belt-monitor version", _version(provenance)]]
    out.append(html_table(["", ""], rows, numeric=[False, False]))
    inputs = provenance.get("inputs") or ()
    if inputs:
        out.append("<h3>Inputs</h3>")
        complete = any("complete" in i for i in inputs)
        header = ["file", "size", "SHA-256"] + (["read completely"] if complete else [])
        rows = [[i.get("name", "–"), _bytes(i.get("bytes")), Markup(f"<code class='digest'>{_esc(i.get('sha256', '–'))}</code>")]
                + ([{True: "yes", False: "no: data lost"}.get(i.get("complete"), "–")] if complete else []) for i in inputs]
        out.append(html_table(header, rows, numeric=[False, True, False, False]))
    out.append("<h3>Baselines</h3>")
    rows = []
    for belt_id in belts:
        v, d = verdicts.get(belt_id) or {}, baselines.get(belt_id)
        com = v.get("commissioning") or _commissioning(d) or {}
        kind = v.get("baseline") or _baseline_kind(d) or "none"
        period = f"{_when(com['from'])} to {_when(com['to'])}" if com.get("from") else "–"
        rows.append([belt_id, kind, period, com.get("windows", "–"), com.get("bins", "–")])
    out.append(html_table(["belt", "baseline", "commissioning period (UTC)", "windows", "hourly bins"], rows,
                          numeric=[False, False, False, True, True], nowrap=[False, False, True, False, False]))
    options = provenance.get("options") or {}
    if options:
        out.append("<h3>Options</h3>")
        out.append(html_table(["option", "value"], [[k, str(val)] for k, val in options.items()],
                              numeric=[False, False]))
    out.append("</section>")
    return "".join(out)


def _glossary() -> str:
    kinds = {"expected": "expected, not a fault", "sensor": "instrumentation", "data": "recording"}
    items = "".join(f"<dt><code>{_esc(r)}</code> ({_esc(e.stage)}; {kinds.get(e.kind, e.kind)})</dt>"
                    f"<dd>{_esc(explain(r))}</dd>" for r, e in REJECT_REASONS.items())
    return (
        "<section class='glossary'><h2>How to read this report</h2><ul>"
        "<li><b>Stiffness and damping</b> are measured on the whole belt (cords and rubber) from every few periods "
        "of loading, and compared with what this belt showed at the same load amplitude M, frequency f and "
        "temperature T when it was commissioned. Degumming lowers the stiffness and raises the loss factor.</li>"
        "<li><b>Intervals</b> are 95 % intervals (± 1.96 standard errors) throughout.</li>"
        "<li><b>Risk</b> (0 to 1) combines the accumulated evidence of a change (a CUSUM of the hourly deviations, "
        "each weighed by its uncertainty) with an isolation forest that flags hours unlike commissioning.</li>"
        "<li><b>Levels</b>: watch (early evidence), warning (a change is established), alarm (a strong, "
        "persistent change). A level needs two hours of building evidence to be raised and three quiet hours "
        "to be lowered (a day for operation outside the commissioned range, half a day for data quality: a "
        "condition that lasts is one episode).</li>"
        "<li><b>Causes</b>: " + "; ".join(f"<i>{k}</i>: {_esc(v)}" for k, v in CAUSES.items()) + ".</li>"
        f"<li><b>Data quality</b>: {_esc(quality_score_text())}</li></ul>"
        "<h3 id='reasons'>Why windows are rejected</h3>"
        "<p>A window is a few loading cycles analysed together; it is rejected when it cannot be measured "
        "reliably. Many rejects are expected and say nothing about the belt.</p>"
        f"<details><summary>Every reject reason and what it means</summary><dl class='reasons'>{items}</dl>"
        "</details></section>"
    )


def render_maintenance_report(bins: pd.DataFrame, alerts, baselines: dict | None = None, notes=(),
                              title: str = "Belt condition report", verdicts: dict | None = None,
                              provenance: dict | None = None, t_range=None, drift: pd.DataFrame | None = None,
                              back_link: tuple[str, str] | None = None) -> str:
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
    verdicts : dict, optional
        ``{belt_id: verdict}`` (:mod:`monitor.detection.verdict`): ``level``, ``cause``,
        ``evidence`` (``"sufficient"``/``"insufficient"``), ``evidence_hours``,
        ``required_hours``, ``baseline`` (``"own"``, ``"self-commissioned"``, ``"paper"``),
        ``commissioning`` (``{"from", "to", "windows", "bins"}`` or None), ``headline``,
        ``action``, ``statements`` (list of str), ``projection`` (``{"target_loss_percent",
        "earliest", "latest", "rate_percent_per_day", "rate_se_percent_per_day"}`` or None) and
        ``data`` (``{"windows", "rejects", "reject_fraction", "lost", "lost_lines",
        "reject_reasons": [{"reason", "count", "fraction", "meaning"}]}``). A belt without one
        shows the level and cause of its last bin (:func:`fallback_verdict`).
    provenance : dict, optional
        ``{"generated": ISO-8601 UTC, "version": str, "inputs": [{"name": str, "bytes": int,
        "sha256": str}, ...], "options": {str: str}}``; every key optional (an input may add
        ``"complete": bool``). Shown at the end, summarised under the title. The version
        defaults to the installed package's.
    t_range : (start, end), optional
        Time axis of every figure (either end None: the data's), e.g. a store report's
        ``--since``; see :mod:`monitor.reports.condition`.
    drift : DataFrame, optional
        ``drift.parquet`` (:mod:`monitor.detection.rubber_drift`): each belt's daily ratios of
        its rubber to the laws, plotted in its section.
    back_link : (str, str), optional
        ``(href, text)`` of a link shown first, e.g. back to the fleet page.

    Returns
    -------
    str
    """
    baselines, verdicts, provenance = baselines or {}, verdicts or {}, provenance or {}
    parts = [f"<p class='back'><a href='{_attr(back_link[0])}'>{_esc(back_link[1])}</a></p>"] if back_link else []
    empty = bins is None or bins.empty
    belts = [] if empty else [str(b) for b in sorted(bins["belt_id"].unique())]
    parts.append(_lead(provenance, {b: baselines.get(b) for b in belts} if belts else baselines, verdicts))
    if notes:
        parts.append("<div class='note notes'>" + "".join(f"<p>{_esc(n)}</p>" for n in notes) + "</div>")
    if empty:
        parts.append("<p>No windows were analysed: nothing to report.</p>")
        for belt_id, v in sorted(verdicts.items()):
            parts.append(f"<section class='belt'><h2>Belt {_esc(belt_id)}</h2>{_verdict_html(belt_id, v, 'verdict')}"
                         f"{_data_html(v)}</section>")
        return html_page(title, "\n".join(parts) + _glossary() + _provenance_html(provenance, baselines, verdicts,
                                                                                  sorted(verdicts)))
    groups = {}
    for belt_id, b in bins.groupby("belt_id", sort=True):
        belt_id = str(belt_id)
        groups[belt_id] = (b.sort_values("bin_start"), [a for a in alerts if a.belt_id == belt_id],
                           baselines.get(belt_id), notes)
    if len(belts) > 1:
        parts.append(_overview(belts, verdicts, groups))
    for belt_id in belts:
        b, belt_alerts, baseline, _ = groups[belt_id]
        rows = drift[drift["belt_id"] == belt_id] if drift is not None and len(drift) else None
        parts.append(_belt_section(belt_id, b, belt_alerts, baseline, verdicts.get(belt_id), notes, t_range, rows))
    parts.append(_glossary())
    parts.append(_provenance_html(provenance, baselines, verdicts, belts))
    return html_page(title, "\n".join(parts))


def write_maintenance_report(path, bins: pd.DataFrame, alerts, baselines: dict | None = None, notes=(),
                             title: str = "Belt condition report", verdicts: dict | None = None,
                             provenance: dict | None = None, t_range=None, drift: pd.DataFrame | None = None,
                             back_link: tuple[str, str] | None = None) -> Path:
    """Write :func:`render_maintenance_report` to ``path`` atomically (:func:`monitor.iotools.files.atomic_write_text`)."""
    return atomic_write_text(path, render_maintenance_report(bins, alerts, baselines, notes, title, verdicts,
                                                             provenance, t_range, drift, back_link))
