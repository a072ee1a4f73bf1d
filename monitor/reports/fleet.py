"""The fleet page: every belt of a results store on one self-contained HTML page (formatting only).

One row per belt: its level and cause, when its last data arrived and whether that is too long
ago (*stale*), a sparkline of its stiffness change over the period shown, the change now with
its 95 % interval, its open alerts and what it is compared with (its own baseline, a
self-commissioned one, or the paper's laws); the belt's id links to its maintenance report. A
summary comes first (``.verdict .headline``: "3 belts: 1 alarm, 2 ok; 1 stale", and in
``.verdict .action`` the belts to look at first), the provenance (generated at, version, store)
last.

Stale is judged against ``now`` (:func:`stale_for`), which the caller gives. Belt pages are
named by :func:`belt_file_name`, so that any belt id gives a safe file name and a link to it.
The trend is a :func:`sparkline`: one series as a small inline SVG without axes, a dotted line at
zero and a dot at the last value, its range in the tooltip.
"""
from __future__ import annotations

import hashlib
import html
import math
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pandas as pd

from monitor.iotools.files import atomic_write_text
from monitor.reports.html import Markup, html_page, html_table

__all__ = ["FleetRow", "render_fleet_page", "write_fleet_page", "belt_file_name", "stale_for", "age_text",
           "summary_line", "sparkline", "INDEX"]

#: The fleet page's file name in its directory.
INDEX = "index.html"
_LEVELS = ("alarm", "warning", "watch", "ok")  # worst first
_SOURCES = {"own": "own", "self-commissioned": "self-commissioned", "paper": "paper (not this belt)"}
_RESERVED = {"index"}  # names a belt page must not take in the page's directory
_MAX_NAME = 200


@dataclass(frozen=True)
class FleetRow:
    """What the fleet page shows of one belt.

    Attributes
    ----------
    belt_id : str
    level : str
        ``ok``, ``watch``, ``warning`` or ``alarm`` (its verdict's).
    cause : str or None
    headline : str
        Its verdict's headline (e.g. "ALARM — degumming", "NOT ENOUGH DATA").
    last_data : str or None
        End of its latest window, accepted or rejected (ISO-8601 UTC); None: no data yet.
    open_alerts : int
    baseline : str or None
        ``own``, ``self-commissioned`` or ``paper``.
    trend_t_ns, trend_percent : ndarray
        The stiffness change (%) of its hourly evidence bins over the period shown, and their times.
    change_percent, change_se_percent : float or None
        The stiffness change of its last bin with one, and its standard error.
    page : str or None
        File name of its maintenance report beside the fleet page (None: no link).
    """

    belt_id: str
    level: str = "ok"
    cause: str | None = None
    headline: str = ""
    last_data: str | None = None
    open_alerts: int = 0
    baseline: str | None = None
    trend_t_ns: tuple | np.ndarray = ()
    trend_percent: tuple | np.ndarray = ()
    change_percent: float | None = None
    change_se_percent: float | None = None
    page: str | None = None


def belt_file_name(belt_id: str) -> str:
    """The file name of a belt's page: its id percent-encoded, ``.html`` appended.

    Every character but ASCII letters, digits and ``-_.~`` is encoded (``b 1#2`` gives
    ``b%201%232.html``), and so is the first character of a name the fleet page takes
    (``index``); a name too long for a file system is cut and given a digest of the id. Link
    to it with ``quote(name)`` (the ``%`` is encoded once more in the URL).
    """
    name = quote(str(belt_id), safe="-_.~")
    if name.lower() in _RESERVED:
        name = f"%{ord(name[0]):02X}{name[1:]}"
    if len(name) > _MAX_NAME:
        cut = name[:_MAX_NAME - 17]
        cut = cut[:cut.rfind("%")] if "%" in cut[-2:] else cut  # no escape cut in two
        name = cut + "-" + hashlib.sha256(str(belt_id).encode()).hexdigest()[:16]
    return name + ".html"


def _stamp(value) -> pd.Timestamp:
    stamp = pd.Timestamp(value)
    return stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")


def stale_for(last_data, now, stale_after: timedelta) -> timedelta | None:
    """How long a belt has been without data when that is longer than ``stale_after``, else None.

    A belt without any data (``last_data`` None) is stale for an unknown time: ``timedelta.max``.
    """
    if last_data is None:
        return timedelta.max
    age = (_stamp(now) - _stamp(last_data)).to_pytimedelta()
    return age if age > stale_after else None


def age_text(age: timedelta) -> str:
    """``45 min``, ``7.5 h``, ``3.2 d`` (``never`` for ``timedelta.max``)."""
    if age == timedelta.max:
        return "never"
    seconds = age.total_seconds()
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    value, unit = (seconds / 3600, "h") if seconds < 2 * 86400 else (seconds / 86400, "d")
    return f"{value:.1f}".removesuffix(".0") + f" {unit}"


def _stale(row: FleetRow, now, stale_after) -> timedelta | None:
    return stale_for(row.last_data, now, stale_after)


def summary_line(rows, now, stale_after: timedelta) -> str:
    """``3 belts: 1 alarm, 2 ok; 1 stale`` (levels worst first; the stale count only when there are any)."""
    counts = {level: sum(r.level == level for r in rows) for level in _LEVELS}
    other = len(rows) - sum(counts.values())
    parts = [f"{n} {level}" for level, n in counts.items() if n] + ([f"{other} unknown"] if other else [])
    text = f"{len(rows)} belt{'s' if len(rows) != 1 else ''}" + (": " + ", ".join(parts) if parts else "")
    stale = sum(_stale(r, now, stale_after) is not None for r in rows)
    return text + (f"; {stale} stale" if stale else "")


def _no_data(age: timedelta) -> str:
    return "no data " + ("yet" if age == timedelta.max else f"for {age_text(age)}")


def _first_look(rows, now, stale_after) -> str:
    """The belts to look at first: those with an alert, worst first, then those without recent data."""
    rank = {level: i for i, level in enumerate(_LEVELS)}
    items = []
    for r in sorted(rows, key=lambda r: (rank.get(r.level, len(_LEVELS)), r.belt_id)):
        facts = [r.level + (f", {r.cause.replace('_', ' ')}" if r.cause else "")] if r.level in _LEVELS[:3] else []
        age = _stale(r, now, stale_after)
        facts += [_no_data(age)] if age is not None else []
        if facts:
            items.append(f"{r.belt_id} ({', '.join(facts)})")
    if not items:
        return "No belt needs attention: no alert raised, and every belt has recent data."
    return "Look first at: " + "; ".join(items) + "."


def _slot_medians(t: np.ndarray, y: np.ndarray, slots: int) -> tuple[np.ndarray, np.ndarray]:
    """The medians of ``t`` and of ``y`` in each of ``slots`` equal stretches of ``t`` that hold points."""
    span = t[-1] - t[0]
    index = np.minimum(((t - t[0]) / span * slots).astype(int), slots - 1) if span > 0 else np.zeros(t.size, int)
    used = np.unique(index)
    return np.array([np.median(t[index == k]) for k in used]), np.array([np.median(y[index == k]) for k in used])


def sparkline(t_ns, y, label: str, width: int = 120, height: int = 28, color: str = "#222",
              gap_factor: float | None = 3.0, unit: str = " %", digits: int = 2) -> str:
    """One series as a small ``<svg>`` without axes: a line, a dotted line at zero, a dot at the last value.

    Parameters
    ----------
    t_ns, y : array-like
        x (e.g. ns since the epoch) and the values; NaN values are left out.
    label : str
        What the series is (the SVG's accessible name and tooltip, with its range and last value).
    width, height : int
        Size in px (also the ``viewBox``); more points than one per 2 px are drawn as medians.
    color : str
    gap_factor : float or None
        Gaps longer than this many median spacings break the line (None: never).
    unit : str
        Appended to the values in the tooltip.
    digits : int
        Decimals of the values in the tooltip.

    Returns
    -------
    str
        An ``<svg class='spark'>``; with no finite value, "no data" in words instead.
    """
    t, v = np.asarray(t_ns, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(t) & np.isfinite(v)
    order = np.argsort(t[ok], kind="stable")
    t, v = t[ok][order], v[ok][order]
    if t.size == 0:
        return "<span class='spark-none'>no data</span>"
    pad = 3.0
    slots = max(int((width - 2 * pad) // 2), 1)
    if t.size > slots:
        t, v = _slot_medians(t, v, slots)
    lo, hi = min(float(v.min()), 0.0), max(float(v.max()), 0.0)
    hi = hi if hi > lo else lo + 1.0
    span = t[-1] - t[0]
    x = pad + (t - t[0]) / span * (width - 2 * pad) if span > 0 else np.full(t.size, width / 2.0)
    yy = height - pad - (v - lo) / (hi - lo) * (height - 2 * pad)
    zero = height - pad - (0.0 - lo) / (hi - lo) * (height - 2 * pad)
    steps = np.diff(t)
    breaks = (np.flatnonzero(steps > gap_factor * np.median(steps)) + 1) if gap_factor and steps.size else []
    paths = ["M" + " L".join(f"{x[i]:.1f},{yy[i]:.1f}" for i in run)
             for run in np.split(np.arange(t.size), breaks) if run.size > 1]
    text = _esc(f"{label}: {v.min():+.{digits}f} to {v.max():+.{digits}f}{unit}, last {v[-1]:+.{digits}f}{unit}")
    return (f"<svg class='spark' viewBox='0 0 {width} {height}' width='{width}' height='{height}' role='img' "
            f"aria-label='{text}'><title>{text}</title>"
            f"<line x1='{pad}' x2='{width - pad}' y1='{zero:.1f}' y2='{zero:.1f}' stroke='#999' stroke-width='1' "
            "stroke-dasharray='2 2'/>"
            + (f"<path d='{' '.join(paths)}' fill='none' stroke='{color}' stroke-width='1.3' "
               "stroke-linejoin='round'/>" if paths else "")
            + f"<circle cx='{x[-1]:.1f}' cy='{yy[-1]:.1f}' r='2.2' fill='{color}'/></svg>")


def _esc(text) -> str:
    return html.escape(str(text), quote=True)


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _when(value) -> str:
    return "–" if value is None else f"{_stamp(value):%Y-%m-%d %H:%M}"


def _row(r: FleetRow, now, stale_after) -> list:
    # imported here: status, which needs only stale_for and age_text, does not import detection
    from monitor.reports.condition import LEVEL_COLOURS, Z95

    name = _esc(r.belt_id)
    belt = Markup(f"<a href='{html.escape(quote(r.page), quote=True)}'>{name}</a>" if r.page else name)
    colour = LEVEL_COLOURS.get(r.level, "#1a7f37" if r.level == "ok" else "#444")
    level = Markup(f"<b style='color:{colour}'>{_esc(r.level)}</b>"
                   + (" <span class='note'>(not enough data)</span>" if r.headline.startswith("NOT ENOUGH") else ""))
    age = _stale(r, now, stale_after)
    last = Markup(f"<span class='nowrap'>{_when(r.last_data)}</span>"
                  + (f"<br><span class='bad stale'>stale: {_no_data(age)}</span>" if age is not None else ""))
    trend = Markup(sparkline(r.trend_t_ns, r.trend_percent, f"stiffness change of belt {r.belt_id}"))
    if _finite(r.change_percent):
        change = f"{r.change_percent:+.2f} %" + (f" ± {Z95 * r.change_se_percent:.2f}" if _finite(r.change_se_percent)
                                                 else "")
    else:
        change = "–"
    return [belt, level, (r.cause or "–").replace("_", " "), last, trend, change, str(int(r.open_alerts)),
            _SOURCES.get(r.baseline, r.baseline or "–")]


_HEADER = ["belt", "level", "cause", "last data (UTC)", "stiffness change, trend", "stiffness change now, ± 95 %",
           "open alerts", "baseline"]


def _provenance(provenance: dict, now) -> str:
    rows = [["generated (UTC)", _when(provenance.get("generated") or now)],
            ["belt-monitor version", str(provenance.get("version") or "unknown")]]
    rows += [[str(k), str(v)] for k, v in (provenance.get("options") or {}).items()]
    return ("<section class='provenance' id='provenance'><h2>Provenance</h2>"
            + html_table(["", ""], rows, numeric=[False, False]) + "</section>")


def render_fleet_page(rows, now, stale_after: timedelta = timedelta(hours=24), provenance: dict | None = None,
                      title: str = "Fleet condition", period: str | None = None) -> str:
    """The fleet page as one HTML document.

    Parameters
    ----------
    rows : sequence of FleetRow
        One per belt, in the order shown.
    now : timestamp
        What "stale" is judged against (anything :class:`pandas.Timestamp` reads; UTC if naive).
    stale_after : timedelta
        A belt without data for longer than this is stale.
    provenance : dict, optional
        ``{"generated": ISO-8601 UTC, "version": str, "options": {str: str}}`` (e.g. the store);
        ``generated`` defaults to ``now``.
    title : str
    period : str, optional
        The period the trends show, in words (under the table).

    Returns
    -------
    str
    """
    provenance = provenance or {}
    rows = list(rows)
    worst = next((level for level in _LEVELS if any(r.level == level for r in rows)), "none")
    headline = summary_line(rows, now, stale_after)
    parts = [f"<p class='lead'>Generated {_esc(_when(provenance.get('generated') or now))} UTC; belt-monitor "
             f"{_esc(provenance.get('version') or 'unknown')} (<a href='#provenance'>provenance</a>).</p>",
             f"<div class='verdict level-{worst if rows else 'none'}' data-source='fleet'>"
             f"<p class='headline'>{_esc(headline)}</p>"
             f"<p class='action'>{_esc(_first_look(rows, now, stale_after) if rows else 'The store holds no belt yet.')}"
             f"</p></div>"]
    if rows:
        parts.append(html_table(_HEADER, [_row(r, now, stale_after) for r in rows],
                                numeric=[False, False, False, False, False, True, True, False],
                                nowrap=[True, False, False, False, False, True, False, False], cls="fleet",
                                stack=True))
        notes = [f"Stale: no data for more than {age_text(stale_after)} before {_when(now)} UTC."]
        if period:
            notes.append(f"Trends: {period}; the stiffness change against each belt's baseline, each on its own "
                         "scale (its range is in the tooltip): a dot marks the last hour with one, the dotted line "
                         "is no change.")
        parts.append("".join(f"<p class='note'>{_esc(n)}</p>" for n in notes))
    parts.append(_provenance(provenance, now))
    return html_page(title, "\n".join(parts))


def write_fleet_page(path, rows, now, stale_after: timedelta = timedelta(hours=24), provenance: dict | None = None,
                     title: str = "Fleet condition", period: str | None = None) -> Path:
    """Write :func:`render_fleet_page` to ``path`` atomically."""
    return atomic_write_text(path, render_fleet_page(rows, now, stale_after, provenance, title, period))
