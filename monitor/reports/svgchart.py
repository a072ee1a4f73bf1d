"""Time-series charts as inline SVG: stacked panels on one time axis, drawn without a plotting library.

The condition figures of a report hold a few hundred to a few thousand points; drawing them
here takes milliseconds (a plotting library's import alone takes longer than a whole report may)
and gives a page that scales with its container (``viewBox``, width 100 %), with every layer
named in the legend.

A :class:`Chart` is a list of :class:`Panel` values sharing the time axis; a panel holds layers:
:class:`Band`, :class:`Line`, :class:`Points`, :class:`HLine` and :class:`Span` (a shaded time
interval). Times are integer ns since the epoch (UTC). Gaps longer than ``gap_factor`` times the
median spacing of a layer's points break its lines and bands, so that a bursty logger's pauses
are not drawn as data. In a notebook a chart shows itself (``_repr_svg_``).
"""
from __future__ import annotations

import html
import math
import zlib
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np

__all__ = ["Line", "Points", "Band", "HLine", "Span", "Panel", "Chart"]

_NS = 1e9
_TIME_STEPS_S = (60, 300, 900, 1800, 3600, 2 * 3600, 3 * 3600, 6 * 3600, 12 * 3600, 86400, 2 * 86400,
                 7 * 86400, 14 * 86400, 28 * 86400, 91 * 86400, 182 * 86400, 364 * 86400)


@dataclass(frozen=True)
class Line:
    """A line through ``(t_ns, y)``; NaN and long gaps break it."""

    t_ns: np.ndarray
    y: np.ndarray
    label: str
    color: str = "#222"
    width: float = 1.2
    dash: str | None = None


@dataclass(frozen=True)
class Points:
    """Markers at ``(t_ns, y)``."""

    t_ns: np.ndarray
    y: np.ndarray
    label: str
    color: str = "#222"
    radius: float = 1.8


@dataclass(frozen=True)
class Band:
    """A filled band between ``lo`` and ``hi``; NaN and long gaps break it."""

    t_ns: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    label: str
    color: str = "#cfd8e3"
    opacity: float = 0.8


@dataclass(frozen=True)
class HLine:
    """A horizontal reference line across the panel."""

    y: float
    label: str | None
    color: str = "#666"
    dash: str | None = "4 3"
    width: float = 0.8


@dataclass(frozen=True)
class Span:
    """A shaded time interval (e.g. an alert episode) across the panel."""

    t0_ns: int
    t1_ns: int
    label: str | None
    color: str
    opacity: float = 0.18


@dataclass(frozen=True)
class Panel:
    """One panel of a chart: layers drawn in order, a y-axis label and optionally fixed limits."""

    layers: tuple
    ylabel: str
    ylim: tuple[float, float] | None = None


@dataclass(frozen=True)
class Chart:
    """Panels sharing one time axis (see the module docstring).

    Parameters
    ----------
    panels : tuple of Panel
    title : str
    t_range_ns : (int, int), optional
        The time axis; default the span of the data.
    width, panel_height : int
        Size in SVG units (the drawing scales to its container).
    gap_factor : float
        Gaps longer than this many median spacings break lines and bands.
    """

    panels: tuple
    title: str
    t_range_ns: tuple[int, int] | None = None
    width: int = 760
    panel_height: int = 140
    gap_factor: float = 3.0

    def svg(self) -> str:
        """The chart as one ``<svg>`` element."""
        return _render(self)

    def _repr_svg_(self) -> str:
        return self.svg()


# -- rendering ---------------------------------------------------------------------------------
_LEFT, _RIGHT, _TOP, _AXIS, _GAP, _LEGEND_ROW = 70, 14, 26, 30, 12, 16


def _render(chart: Chart) -> str:
    t0, t1 = chart.t_range_ns or _time_range(chart.panels)
    if t1 <= t0:
        t0, t1 = t0 - 1800 * 1e9, t1 + 1800 * 1e9
    plot_w = chart.width - _LEFT - _RIGHT
    x_of = lambda t: _LEFT + (np.asarray(t, dtype=float) - t0) / (t1 - t0) * plot_w  # noqa: E731
    legend = _legend_entries(chart.panels)
    per_row = max(1, plot_w // 190)
    legend_h = _LEGEND_ROW * math.ceil(len(legend) / per_row) + 6 if legend else 0
    height = _TOP + len(chart.panels) * (chart.panel_height + _GAP) + _AXIS + legend_h
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {chart.width} {height}" width="100%" '
           f'role="img" aria-label="{_esc(chart.title)}" style="max-width:{chart.width}px;font-family:system-ui,'
           f'sans-serif">', f"<title>{_esc(chart.title)}</title>",
           f'<text x="{_LEFT}" y="16" font-size="12" font-weight="600">{_esc(chart.title)}</text>']
    ticks = _time_ticks(t0, t1, plot_w)
    prefix = f"c{zlib.crc32(chart.title.encode()):08x}"  # clip ids unique on a page of several charts
    for k, panel in enumerate(chart.panels):
        top = _TOP + k * (chart.panel_height + _GAP)
        out.append(_panel(panel, top, chart.panel_height, plot_w, x_of, t0, t1, ticks, chart.gap_factor,
                          f"{prefix}p{k}"))
    axis_y = _TOP + len(chart.panels) * (chart.panel_height + _GAP) - _GAP
    for t, label in ticks:
        x = x_of(t)
        out.append(f'<text x="{x:.1f}" y="{axis_y + 14}" font-size="10" text-anchor="middle" fill="#333">'
                   f"{_esc(label)}</text>")
    out.append(f'<text x="{_LEFT + plot_w}" y="{axis_y + 27}" font-size="10" text-anchor="end" fill="#555">'
               "time (UTC)</text>")
    y = axis_y + _AXIS + 4
    for i, (kind, color, label, extra) in enumerate(legend):
        col, row = i % per_row, i // per_row
        x = _LEFT + col * (plot_w / per_row)
        yy = y + row * _LEGEND_ROW
        out.append(_legend_mark(kind, color, extra, x, yy))
        out.append(f'<text x="{x + 22:.1f}" y="{yy + 4}" font-size="10" fill="#222">{_esc(label)}</text>')
    out.append("</svg>")
    return "".join(out)


def _panel(panel: Panel, top: float, h: float, plot_w: float, x_of, t0, t1, ticks, gap_factor, clip: str) -> str:
    lo, hi = panel.ylim or _y_range(panel.layers)
    y_of = lambda v: top + h - (np.asarray(v, dtype=float) - lo) / (hi - lo) * h  # noqa: E731
    out = [f'<clipPath id="{clip}"><rect x="{_LEFT}" y="{top}" width="{plot_w}" height="{h}"/></clipPath>',
           f'<rect x="{_LEFT}" y="{top}" width="{plot_w}" height="{h}" fill="#fff" stroke="#bbb" stroke-width="0.8"/>']
    for t, _ in ticks:
        x = x_of(t)
        out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{top}" y2="{top + h}" stroke="#eee" stroke-width="0.8"/>')
    for v in _nice_ticks(lo, hi, max(3, int(h // 35))):
        y = float(y_of(v))
        out.append(f'<line x1="{_LEFT}" x2="{_LEFT + plot_w}" y1="{y:.1f}" y2="{y:.1f}" stroke="#eee" '
                   'stroke-width="0.8"/>')
        out.append(f'<text x="{_LEFT - 5}" y="{y + 3.5:.1f}" font-size="10" text-anchor="end" fill="#333">'
                   f"{_esc(_number(v))}</text>")
    lines = panel.ylabel.split("\n")
    for i, text in enumerate(lines):
        offset = (i - (len(lines) - 1) / 2) * 12
        out.append(f'<text transform="translate({14 + offset:.1f},{top + h / 2:.1f}) rotate(-90)" font-size="10" '
                   f'text-anchor="middle" fill="#222">{_esc(text)}</text>')
    body = [f'<g clip-path="url(#{clip})">']
    for layer in panel.layers:
        body.append(_layer(layer, x_of, y_of, top, h, t0, t1, gap_factor))
    body.append("</g>")
    return "".join(out + body)


def _layer(layer, x_of, y_of, top, h, t0, t1, gap_factor) -> str:
    if isinstance(layer, Span):
        a, b = max(layer.t0_ns, t0), min(layer.t1_ns, t1)
        if b < a:
            return ""
        x0, x1 = float(x_of(a)), float(x_of(b))
        return (f'<rect x="{x0:.1f}" y="{top}" width="{max(x1 - x0, 1.5):.1f}" height="{h}" fill="{layer.color}" '
                f'fill-opacity="{layer.opacity}"/>')
    if isinstance(layer, HLine):
        y = float(y_of(layer.y))
        dash = f' stroke-dasharray="{layer.dash}"' if layer.dash else ""
        x0, x1 = float(x_of(t0)), float(x_of(t1))
        return (f'<line x1="{x0:.1f}" x2="{x1:.1f}" y1="{y:.1f}" y2="{y:.1f}" stroke="{layer.color}" '
                f'stroke-width="{layer.width}"{dash}/>')
    t = np.asarray(layer.t_ns, dtype=float)
    if isinstance(layer, Points):
        y = np.asarray(layer.y, dtype=float)
        ok = np.isfinite(t) & np.isfinite(y)
        xs, ys = x_of(t[ok]), y_of(y[ok])
        return f'<g fill="{layer.color}">' + "".join(
            f'<circle cx="{a:.1f}" cy="{b:.1f}" r="{layer.radius}"/>' for a, b in zip(xs, ys)) + "</g>"
    if isinstance(layer, Line):
        paths = []
        for part in _runs(t, (np.asarray(layer.y, dtype=float),), gap_factor):
            xs, ys = x_of(t[part]), y_of(np.asarray(layer.y, dtype=float)[part])
            paths.append("M" + "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs, ys)))
        dash = f' stroke-dasharray="{layer.dash}"' if layer.dash else ""
        return (f'<path d="{"".join(paths)}" fill="none" stroke="{layer.color}" stroke-width="{layer.width}" '
                f'stroke-linejoin="round"{dash}/>') if paths else ""
    if isinstance(layer, Band):
        lo, hi = np.asarray(layer.lo, dtype=float), np.asarray(layer.hi, dtype=float)
        paths = []
        for part in _runs(t, (lo, hi), gap_factor):
            xs = x_of(t[part])
            upper = "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs, y_of(hi[part])))
            lower = "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs[::-1], y_of(lo[part][::-1])))
            paths.append(f"M{upper}L{lower}Z")
        return (f'<path d="{"".join(paths)}" fill="{layer.color}" fill-opacity="{layer.opacity}" stroke="none"/>'
                if paths else "")
    raise TypeError(f"not a chart layer: {layer!r}")


def _runs(t: np.ndarray, values: tuple, gap_factor: float) -> list[np.ndarray]:
    """Index arrays of the stretches of finite points without a long gap."""
    ok = np.isfinite(t)
    for v in values:
        ok &= np.isfinite(v)
    index = np.flatnonzero(ok)
    if index.size == 0:
        return []
    steps = np.diff(t[index])
    typical = np.median(steps) if steps.size else 0.0
    breaks = np.flatnonzero(steps > gap_factor * typical) + 1 if typical > 0 else np.zeros(0, dtype=int)
    return [part for part in np.split(index, breaks) if part.size]


def _legend_entries(panels) -> list[tuple]:
    seen, out = set(), []
    for panel in panels:
        for layer in panel.layers:
            label = getattr(layer, "label", None)
            if not label or label in seen:
                continue
            seen.add(label)
            kind = type(layer).__name__
            extra = getattr(layer, "dash", None) if kind in ("Line", "HLine") else getattr(layer, "opacity", None)
            out.append((kind, layer.color, label, extra))
    return out


def _legend_mark(kind: str, color: str, extra, x: float, y: float) -> str:
    if kind == "Points":
        return f'<circle cx="{x + 9:.1f}" cy="{y:.1f}" r="2.5" fill="{color}"/>'
    if kind in ("Band", "Span"):
        return (f'<rect x="{x:.1f}" y="{y - 5:.1f}" width="18" height="10" fill="{color}" '
                f'fill-opacity="{extra if extra is not None else 1}"/>')
    dash = f' stroke-dasharray="{extra}"' if extra else ""
    return f'<line x1="{x:.1f}" x2="{x + 18:.1f}" y1="{y:.1f}" y2="{y:.1f}" stroke="{color}" stroke-width="1.6"{dash}/>'


def _time_range(panels) -> tuple[float, float]:
    values = []
    for panel in panels:
        for layer in panel.layers:
            if hasattr(layer, "t_ns"):
                t = np.asarray(layer.t_ns, dtype=float)
                values.append(t[np.isfinite(t)])
    t = np.concatenate(values) if values else np.zeros(0)
    if t.size == 0:
        return 0.0, 3600e9
    return float(t.min()), float(t.max())


def _y_range(layers) -> tuple[float, float]:
    values = []
    for layer in layers:
        if isinstance(layer, (Line, Points)):
            values.append(np.asarray(layer.y, dtype=float))
        elif isinstance(layer, Band):
            values += [np.asarray(layer.lo, dtype=float), np.asarray(layer.hi, dtype=float)]
        elif isinstance(layer, HLine):
            values.append(np.array([layer.y], dtype=float))
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        pad = max(abs(lo) * 0.01, 1e-9)
        return lo - pad, hi + pad
    pad = 0.06 * (hi - lo)
    return lo - pad, hi + pad


def _nice_ticks(lo: float, hi: float, count: int) -> list[float]:
    span = hi - lo
    raw = span / max(count, 1)
    magnitude = 10 ** math.floor(math.log10(raw))
    step = next(m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw)
    first = math.ceil(lo / step) * step
    ticks = []
    v = first
    while v <= hi + 1e-9 * step:
        ticks.append(0.0 if abs(v) < 1e-12 * step else v)
        v += step
    return ticks


def _number(v: float) -> str:
    if v == 0:
        return "0"
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        return f"{v:.2g}"
    return f"{v:.4g}"


def _time_ticks(t0: float, t1: float, plot_w: float) -> list[tuple[float, str]]:
    span_s = (t1 - t0) / _NS
    wanted = max(2, int(plot_w // 110))
    step = next((s for s in _TIME_STEPS_S if span_s / s <= wanted), _TIME_STEPS_S[-1])
    first = math.ceil(t0 / _NS / step) * step
    fmt = "%H:%M" if span_s <= 86400 else "%m-%d %H:%M" if step < 86400 else "%Y-%m-%d"
    out = []
    s = first
    while s * _NS <= t1:
        out.append((s * _NS, datetime.fromtimestamp(s, tz=timezone.utc).strftime(fmt)))
        s += step
    return out


def _esc(text: str) -> str:
    return html.escape(str(text), quote=True)
