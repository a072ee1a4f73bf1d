"""Charts as inline SVG, drawn without a plotting library: stacked panels sharing one x axis.

Drawing a few thousand points here takes milliseconds (a plotting library's import alone takes
longer than a whole report may) and gives a figure that scales with its container (``viewBox``).
A :class:`Chart` (time on x) or an :class:`XYChart` (numbers on x, linear or logarithmic) is a
list of :class:`Panel` values sharing the x axis; a panel holds layers: :class:`Band`,
:class:`Line`, :class:`Points` (optionally with error bars), :class:`HLine` and :class:`Span` (a
shaded x interval, e.g. an alert episode). A layer's first field, ``t_ns``, holds its x values:
integer ns since the epoch (UTC) in a :class:`Chart`, plain numbers in an :class:`XYChart`.

**Axes.** The x axis is the span of the data layers (lines, points, bands), or ``t_range_ns`` /
``x_range`` when given; spans and reference lines never stretch it, and everything is clipped
to it. Gaps longer than ``gap_factor`` median spacings break lines and bands (a bursty logger's
pauses are not drawn as data). Panel labels (quantity and unit) sit above their panel.

**Legend.** Every labelled layer that shows in the range has one entry (alert periods included):
above the plot as HTML in :meth:`Chart.html` (it wraps on a narrow screen), inside the SVG above
the panels in :meth:`Chart.svg` (a notebook shows a chart through ``_repr_svg_``).

**Sizes.** A chart is :data:`WIDTH` units wide, shown at most 760 px wide (tick labels about
15 px). On a phone (a 420 px screen shows it about 400 px wide) the style of
:func:`monitor.reports.html.html_page` raises tick and label sizes to :data:`NARROW_FONT` units
(about 12 px) and hides every other x tick (classes ``tk``, ``pl``, ``alt``); margins and tick
spacing are computed for that size, so labels neither overlap nor leave the figure.
"""
from __future__ import annotations

import html
import math
import zlib
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np

__all__ = ["Line", "Points", "Band", "HLine", "Span", "Panel", "Chart", "XYChart", "WIDTH", "NARROW_FONT"]

_NS = 1e9
#: Width of a chart in SVG units.
WIDTH = 600
#: Type sizes in SVG units: tick labels and legend, panel labels, title; and the size the page
#: style gives tick and panel labels on a narrow screen (margins are computed for it).
_TICK, _LABEL, _TITLE = 12, 13, 14
NARROW_FONT = 18
_CHAR = 0.62  # average advance of a character, in ems (digits and lower case of a sans-serif)
_RIGHT, _GAP, _ROW = 14, 10, 20
_TIME_STEPS_S = (60, 120, 300, 600, 900, 1800, 3600, 2 * 3600, 3 * 3600, 6 * 3600, 12 * 3600, 86400,
                 2 * 86400, 7 * 86400, 14 * 86400)
_MONTH_STEPS = (1, 2, 3, 6, 12, 24, 60)
_MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")


@dataclass(frozen=True)
class Line:
    """A line through ``(t_ns, y)``; NaN and long gaps break it."""

    t_ns: np.ndarray
    y: np.ndarray
    label: str | None
    color: str = "#222"
    width: float = 1.4
    dash: str | None = None


@dataclass(frozen=True)
class Points:
    """Markers at ``(t_ns, y)``, with vertical error bars ``y ± yerr`` when ``yerr`` is given."""

    t_ns: np.ndarray
    y: np.ndarray
    label: str | None
    color: str = "#222"
    radius: float = 2.2
    yerr: np.ndarray | None = None


@dataclass(frozen=True)
class Band:
    """A filled band between ``lo`` and ``hi``; NaN and long gaps break it."""

    t_ns: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    label: str | None
    color: str = "#cfd8e3"
    opacity: float = 0.8


@dataclass(frozen=True)
class HLine:
    """A horizontal reference line across the panel."""

    y: float
    label: str | None
    color: str = "#666"
    dash: str | None = "4 3"
    width: float = 1.0


@dataclass(frozen=True)
class Span:
    """A shaded x interval (e.g. an alert episode) across the panel, clipped to the axis."""

    t0_ns: float
    t1_ns: float
    label: str | None
    color: str
    opacity: float = 0.22


@dataclass(frozen=True)
class Panel:
    """One panel: layers drawn in order, its label (quantity and unit), optional limits, log scale."""

    layers: tuple
    ylabel: str
    ylim: tuple[float, float] | None = None
    ylog: bool = False


class _Figure:
    """What :class:`Chart` and :class:`XYChart` share: SVG, HTML with its legend, notebook display."""

    def svg(self, legend: bool = True, title: bool = True) -> str:
        """The chart as one ``<svg>`` element (legend and title drawn inside unless switched off)."""
        return _render(self, legend, title)

    def html(self) -> str:
        """The chart as a ``<figure>``: title, the legend as HTML above the plot, the SVG, the caption."""
        entries = _legend_entries(self.panels, _x_axis(self)[:2])
        legend = "".join(f"<li>{_html_key(kind, color, extra)}{_esc(label)}</li>" for kind, color, label, extra in entries)
        caption = f"<p class='caption'>{_esc(self.caption)}</p>" if self.caption else ""
        return (f"<figure class='chart'><figcaption>{_esc(self.title)}</figcaption>"
                + (f"<ul class='legend'>{legend}</ul>" if legend else "")
                + self.svg(legend=False, title=False) + caption + "</figure>")

    def _repr_svg_(self) -> str:
        return self.svg()


@dataclass(frozen=True)
class Chart(_Figure):
    """Panels sharing one time axis (see the module docstring).

    Parameters
    ----------
    panels : tuple of Panel
    title : str
    t_range_ns : (int, int), optional
        The time axis (ns since the epoch); default the span of the data layers. Data and
        spans outside it are not drawn.
    width, panel_height : int
        Size in SVG units (the drawing scales to its container).
    gap_factor : float
        Gaps longer than this many median spacings break lines and bands.
    caption : str, optional
        What the figure shows, under it (:meth:`html`).
    """

    panels: tuple
    title: str
    t_range_ns: tuple[float, float] | None = None
    width: int = WIDTH
    panel_height: int = 130
    gap_factor: float = 3.0
    caption: str | None = None


@dataclass(frozen=True)
class XYChart(_Figure):
    """Panels sharing one numeric x axis, linear or logarithmic (e.g. relaxation times, frequencies).

    Parameters
    ----------
    panels : tuple of Panel
        The layers' ``t_ns`` field holds the x values.
    title, xlabel : str
        ``xlabel`` names the quantity and its unit.
    xlog : bool
    x_range : (float, float), optional
        Default the span of the data layers.
    width, panel_height : int
    gap_factor : float or None
        None (default): lines join all their finite points.
    caption : str, optional
    """

    panels: tuple
    title: str
    xlabel: str
    xlog: bool = False
    x_range: tuple[float, float] | None = None
    width: int = WIDTH
    panel_height: int = 200
    gap_factor: float | None = None
    caption: str | None = None


# -- scales and ticks --------------------------------------------------------------------------
@dataclass(frozen=True)
class _Scale:
    """Maps ``[lo, hi]`` (in logs when ``log``) onto ``[a, b]`` SVG units."""

    lo: float
    hi: float
    a: float
    b: float
    log: bool = False

    def __call__(self, v):
        v = np.asarray(v, dtype=float)
        lo, hi = self.lo, self.hi
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                v = np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)
            lo, hi = math.log10(lo), math.log10(hi)
        return self.a + (v - lo) / (hi - lo) * (self.b - self.a)

    def inside(self, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        span = abs(self.hi - self.lo) * 1e-9
        return np.isfinite(v) & (v >= self.lo - span) & (v <= self.hi + span) & ((v > 0) | (not self.log))


def _text_width(text: str, size: float) -> float:
    return len(text) * _CHAR * size


def _nice_ticks(lo: float, hi: float, count: int) -> list[float]:
    """Round values in ``[lo, hi]``, about ``count`` of them and never fewer than 3."""
    for wanted in (count, 2 * count, 4 * count):
        raw = (hi - lo) / max(wanted, 1)
        magnitude = 10 ** math.floor(math.log10(raw))
        step = next(m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw)
        ticks, v = [], math.ceil(lo / step) * step
        while v <= hi + 1e-9 * step:
            ticks.append(0.0 if abs(v) < 1e-12 * step else v)
            v += step
        if len(ticks) >= 3:
            break
    return ticks


def _log_ticks(lo: float, hi: float, count: int) -> list[float]:
    k0, k1 = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
    decades = list(range(k0, k1 + 1))
    if len(decades) < 2:  # less than a decade: 1-2-5 steps
        ticks = [m * 10.0 ** k for k in range(k0 - 1, k1 + 1) for m in (1, 2, 5) if lo <= m * 10.0 ** k <= hi]
        return ticks if len(ticks) >= 2 else _nice_ticks(lo, hi, count)
    every = max(1, math.ceil(len(decades) / max(count, 1)))
    return [10.0 ** k for k in decades if k % every == 0]


def _number(v: float) -> str:
    if v == 0:
        return "0"
    if abs(v) >= 1e5 or abs(v) < 1e-3:
        mantissa, exponent = f"{v:.1e}".split("e")
        return f"{mantissa.replace('.0', '')}e{int(exponent)}"
    return f"{v:.5g}"


def _y_ticks(lo: float, hi: float, log: bool, height: float) -> list[tuple[float, str]]:
    count = max(2, int(height // (2.4 * NARROW_FONT)))
    values = _log_ticks(lo, hi, count) if log else _nice_ticks(lo, hi, count)
    scale = _Scale(lo, hi, height, 0.0, log)
    while len(values) > 2 and abs(float(scale(values[0]) - scale(values[1]))) < 1.6 * NARROW_FONT:
        values = values[::2]  # labels at least 1.6 lines apart at the narrow-screen size
    return [(v, _number(v)) for v in values]


def _month_ticks(t0: float, t1: float, fits) -> list[tuple[float, str]]:
    start = datetime.fromtimestamp(t0 / _NS, tz=timezone.utc)
    firsts = [datetime(start.year + (start.month - 1 + k) // 12, (start.month - 1 + k) % 12 + 1, 1, tzinfo=timezone.utc)
              for k in range(int((t1 - t0) / _NS / 86400 / 28) + 2)]
    firsts = [d for d in firsts if t0 <= d.timestamp() * _NS <= t1]
    for step in _MONTH_STEPS:
        out = [(d.timestamp() * _NS, f"{_MONTHS[d.month - 1]} {d.year}") for d in firsts if (d.month - 1) % step == 0]
        if fits(out) or step == _MONTH_STEPS[-1]:
            return out
    return []


def _time_ticks(t0: float, t1: float, plot_w: float) -> tuple[list[tuple[float, str]], str]:
    """Ticks ``(t_ns, label)`` spaced for their labels at the narrow-screen size, and the axis label."""
    span_s = (t1 - t0) / _NS

    def fits(ticks) -> bool:  # every other tick is shown on a narrow screen, at a larger size
        if len(ticks) < 2:
            return True
        spacing = (ticks[1][0] - ticks[0][0]) / (t1 - t0) * plot_w
        width = max(_text_width(label, _TICK) for _, label in ticks)
        narrow = max(_text_width(label, NARROW_FONT) for _, label in ticks)
        return spacing >= 1.25 * width and 2 * spacing >= 1.15 * narrow

    ticks = []
    for step in _TIME_STEPS_S:
        if span_s / step > 40:
            continue
        fmt = "%H:%M" if step < 86400 and span_s <= 2 * 86400 else "~d %b %H:%M" if step < 86400 else "~d %b"
        first = math.ceil(t0 / _NS / step) * step
        ticks = [(s * _NS, _strftime(s, "~d %b" if fmt == "%H:%M" and s % 86400 == 0 and span_s > 3600 else fmt))
                 for s in range(int(first), int(t1 / _NS) + 1, step)]  # midnight ticks name the day
        if fits(ticks):
            break
    else:
        ticks = _month_ticks(t0, t1, fits)
    first, last = _strftime(t0 / _NS, "%Y-%m-%d"), _strftime(t1 / _NS, "%Y-%m-%d")
    if span_s <= 2 * 86400:
        context = first if first == last else f"{first} to {last}"
    else:
        context = first[:4] if first[:4] == last[:4] else f"{first[:4]} to {last[:4]}"
    return ticks, f"time (UTC), {context}"


def _strftime(seconds: float, fmt: str) -> str:
    when = datetime.fromtimestamp(seconds, tz=timezone.utc)
    return when.strftime(fmt.replace("%b", _MONTHS[when.month - 1]).replace("~d", str(when.day)))


# -- layout and rendering ----------------------------------------------------------------------
def _x_axis(fig) -> tuple[float, float, bool]:
    """The x range of a figure and whether it is logarithmic."""
    log = isinstance(fig, XYChart) and fig.xlog
    given = fig.t_range_ns if isinstance(fig, Chart) else fig.x_range
    lo, hi = given if given is not None else _data_range(fig.panels, log)
    if given is None and isinstance(fig, XYChart) and hi > lo:  # markers at the ends stay whole
        lo, hi = (lo * (hi / lo) ** -0.03, hi * (hi / lo) ** 0.03) if log else (lo - 0.03 * (hi - lo), hi + 0.03 * (hi - lo))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = (1.0, 10.0) if log else (0.0, 3600 * _NS) if isinstance(fig, Chart) else (0.0, 1.0)
    if hi <= lo:
        if isinstance(fig, Chart):
            lo, hi = lo - 1800 * _NS, lo + 1800 * _NS
        else:
            lo, hi = (lo / 2, lo * 2) if log else (lo - max(abs(lo), 1.0) * 0.1, lo + max(abs(lo), 1.0) * 0.1)
    return float(lo), float(hi), log


def _wrap(text: str, size: float, width: float) -> list[str]:
    words, lines = text.replace("\n", " ").split(), [""]
    for word in words:
        trial = f"{lines[-1]} {word}".strip()
        if _text_width(trial, size) <= width or not lines[-1]:
            lines[-1] = trial
        else:
            lines.append(word)
    return lines


def _render(fig, legend: bool, title: bool) -> str:
    x_lo, x_hi, x_log = _x_axis(fig)
    W, h = fig.width, fig.panel_height
    y_ranges = [panel.ylim or _y_range(panel.layers, panel.ylog, _Scale(x_lo, x_hi, 0, 1, x_log)) for panel in fig.panels]
    y_ticks = [_y_ticks(lo, hi, p.ylog, h) for (lo, hi), p in zip(y_ranges, fig.panels)]
    widest = max((_text_width(label, NARROW_FONT) for ticks in y_ticks for _, label in ticks), default=20.0)
    left = max(math.ceil(widest + 12), 64)  # charts of a page align unless a label needs more
    plot_w = W - left - _RIGHT
    x_of = _Scale(x_lo, x_hi, left, left + plot_w, x_log)
    if isinstance(fig, Chart):
        x_ticks, x_label = _time_ticks(x_lo, x_hi, plot_w)
    else:
        values = _log_ticks(x_lo, x_hi, 6) if x_log else _nice_ticks(x_lo, x_hi, max(2, int(plot_w // 90)))
        x_ticks, x_label = [(v, _number(v)) for v in values], fig.xlabel
    x_ticks = [(t, s) for t, s in x_ticks
               if x_of(t) - _text_width(s, NARROW_FONT) / 2 >= 1 and x_of(t) + _text_width(s, NARROW_FONT) / 2 <= W - 1]
    out, y = [], 0.0
    if title:
        for line in _wrap(fig.title, _TITLE, W - 4):
            y += _ROW
            out.append(f'<text x="2" y="{y - 5:.0f}" font-size="{_TITLE}" font-weight="600" class="tt">{_esc(line)}</text>')
    if legend:
        y, marks = _svg_legend(_legend_entries(fig.panels, (x_lo, x_hi)), y, W)
        out.append(marks)
    key = "|".join([fig.title, f"{x_lo:.6g}", f"{x_hi:.6g}", *(p.ylabel for p in fig.panels)])
    prefix = f"c{zlib.crc32(key.encode()):08x}"  # clip ids unique on a page of several charts
    for k, (panel, (lo, hi), ticks) in enumerate(zip(fig.panels, y_ranges, y_ticks)):
        for line in _wrap(panel.ylabel, NARROW_FONT + 1, W - 4):
            y += _ROW
            out.append(f'<text x="2" y="{y - 5:.0f}" font-size="{_LABEL}" fill="#222" class="pl">{_esc(line)}</text>')
        y += 9  # room for the top tick label
        y_of = _Scale(lo, hi, y + h, y, panel.ylog)
        out.append(_panel(fig, panel, k, y, h, left, plot_w, x_of, y_of, ticks, x_ticks, f"{prefix}p{k}y{y:.0f}"))
        y += h + _GAP
    y -= _GAP
    for i, (t, label) in enumerate(x_ticks):
        alt = ' alt' if i % 2 else ''
        out.append(f'<text x="{float(x_of(t)):.1f}" y="{y + 25:.0f}" font-size="{_TICK}" text-anchor="middle" '
                   f'fill="#333" class="tk{alt}">{_esc(label)}</text>')
    lines = _wrap(x_label, NARROW_FONT + 1, plot_w)
    for i, line in enumerate(lines):
        out.append(f'<text x="{left + plot_w}" y="{y + 47 + i * _ROW:.0f}" font-size="{_LABEL}" text-anchor="end" '
                   f'fill="#444" class="pl">{_esc(line)}</text>')
    height = math.ceil(y + 53 + (len(lines) - 1) * _ROW)
    return (f'<svg xmlns="http://www.w3.org/2000/svg" class="chart" viewBox="0 0 {W} {height}" width="100%" '
            f'role="img" aria-label="{_esc(fig.title)}" style="max-width:760px;height:auto;'
            f'font-family:system-ui,sans-serif"><title>{_esc(fig.title)}</title>' + "".join(out) + "</svg>")


def _panel(fig, panel: Panel, k: int, top: float, h: float, left: float, plot_w: float, x_of, y_of, y_ticks,
           x_ticks, clip: str) -> str:
    out = [f'<clipPath id="{clip}"><rect x="{left}" y="{top:.1f}" width="{plot_w}" height="{h}"/></clipPath>',
           f'<rect x="{left}" y="{top:.1f}" width="{plot_w}" height="{h}" fill="#fff" stroke="#bbb" stroke-width="0.8"/>']
    for t, _ in x_ticks:
        x = float(x_of(t))
        out.append(f'<line x1="{x:.1f}" x2="{x:.1f}" y1="{top:.1f}" y2="{top + h:.1f}" stroke="#eee" stroke-width="0.8"/>')
    for v, label in y_ticks:
        yy = float(y_of(v))
        out.append(f'<line x1="{left}" x2="{left + plot_w}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="#eee" stroke-width="0.8"/>')
        out.append(f'<text x="{left - 6}" y="{yy + 4:.1f}" font-size="{_TICK}" text-anchor="end" fill="#333" '
                   f'class="tk">{_esc(label)}</text>')
    out.append(f'<g clip-path="url(#{clip})">')
    for layer in panel.layers:
        out.append(_layer(layer, x_of, y_of, top, h, fig.gap_factor))
    out.append("</g>")
    return "".join(out)


def _layer(layer, x_of: _Scale, y_of: _Scale, top: float, h: float, gap_factor) -> str:
    if isinstance(layer, Span):
        a, b = max(float(layer.t0_ns), x_of.lo), min(float(layer.t1_ns), x_of.hi)
        if b < a:
            return ""
        x0, x1 = float(x_of(a)), float(x_of(b))
        return (f'<rect x="{x0:.1f}" y="{top:.1f}" width="{max(x1 - x0, 1.5):.1f}" height="{h}" fill="{layer.color}" '
                f'fill-opacity="{layer.opacity}"/>')
    if isinstance(layer, HLine):
        yy = float(y_of(layer.y))
        if not math.isfinite(yy):
            return ""
        dash = f' stroke-dasharray="{layer.dash}"' if layer.dash else ""
        return (f'<line x1="{x_of.a:.1f}" x2="{x_of.b:.1f}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="{layer.color}" '
                f'stroke-width="{layer.width}"{dash}/>')
    t = np.asarray(layer.t_ns, dtype=float)
    inside = x_of.inside(t)
    if isinstance(layer, Points):
        y = np.asarray(layer.y, dtype=float)
        ok = inside & y_of.inside(y)
        xs, ys = x_of(t[ok]), y_of(y[ok])
        bars = ""
        if layer.yerr is not None:
            err = np.abs(np.asarray(layer.yerr, dtype=float))[ok]
            lo, hi = y_of(np.clip(y[ok] - err, y_of.lo, y_of.hi)), y_of(np.clip(y[ok] + err, y_of.lo, y_of.hi))
            bars = "".join(f'<line x1="{a:.1f}" x2="{a:.1f}" y1="{b:.1f}" y2="{c:.1f}"/>'
                           for a, b, c in zip(xs, lo, hi) if math.isfinite(b) and math.isfinite(c))
            bars = f'<g stroke="{layer.color}" stroke-width="1">{bars}</g>'
        return bars + f'<g fill="{layer.color}">' + "".join(
            f'<circle cx="{a:.1f}" cy="{b:.1f}" r="{layer.radius}"/>' for a, b in zip(xs, ys)) + "</g>"
    if isinstance(layer, Line):
        y = np.asarray(layer.y, dtype=float)
        paths = []
        for part in _runs(t, (np.where(inside, y_of(y), np.nan),), gap_factor):
            xs, ys = x_of(t[part]), y_of(y[part])
            if part.size == 1:  # a lone point of a line: a short dash, so that it shows
                xs, ys = np.array([xs[0] - 4, xs[0] + 4]), np.repeat(ys, 2)
            paths.append("M" + "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs, ys)))
        dash = f' stroke-dasharray="{layer.dash}"' if layer.dash else ""
        return (f'<path d="{"".join(paths)}" fill="none" stroke="{layer.color}" stroke-width="{layer.width}" '
                f'stroke-linejoin="round"{dash}/>') if paths else ""
    if isinstance(layer, Band):
        lo, hi = np.asarray(layer.lo, dtype=float), np.asarray(layer.hi, dtype=float)
        paths = []
        ylo, yhi = np.clip(y_of(lo), top - 2, top + h + 2), np.clip(y_of(hi), top - 2, top + h + 2)
        for part in _runs(t, (np.where(inside, ylo, np.nan), yhi), gap_factor):
            xs = x_of(t[part])
            if part.size == 1:  # a lone point of a band: a bar of its width, so that it shows
                xs, part = np.array([xs[0] - 4, xs[0] + 4]), np.repeat(part, 2)
            upper = "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs, yhi[part]))
            lower = "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs[::-1], ylo[part][::-1]))
            paths.append(f"M{upper}L{lower}Z")
        return (f'<path d="{"".join(paths)}" fill="{layer.color}" fill-opacity="{layer.opacity}" stroke="none"/>'
                if paths else "")
    raise TypeError(f"not a chart layer: {layer!r}")


def _runs(t: np.ndarray, values: tuple, gap_factor) -> list[np.ndarray]:
    """Index arrays of the stretches of finite points without a long gap."""
    ok = np.isfinite(t)
    for v in values:
        ok &= np.isfinite(v)
    index = np.flatnonzero(ok)
    if index.size == 0:
        return []
    steps = np.diff(t[index])
    typical = np.median(steps) if steps.size else 0.0
    if gap_factor is None or typical <= 0:
        return [index]
    return [part for part in np.split(index, np.flatnonzero(steps > gap_factor * typical) + 1) if part.size]


def _visible(layer, x_range: tuple[float, float]) -> bool:
    lo, hi = x_range
    if isinstance(layer, Span):
        return min(float(layer.t1_ns), hi) >= max(float(layer.t0_ns), lo)
    if isinstance(layer, HLine):
        return math.isfinite(layer.y)
    t = np.asarray(layer.t_ns, dtype=float)
    values = (layer.lo, layer.hi) if isinstance(layer, Band) else (layer.y,)
    ok = np.isfinite(t) & (t >= lo - 1e-9 * abs(hi - lo)) & (t <= hi + 1e-9 * abs(hi - lo))
    for v in values:
        ok &= np.isfinite(np.asarray(v, dtype=float))
    return bool(ok.any())


def _legend_entries(panels, x_range) -> list[tuple]:
    """``(kind, colour, label, dash or opacity)`` of every labelled layer that shows, once per label."""
    seen, out = set(), []
    for panel in panels:
        for layer in panel.layers:
            label = getattr(layer, "label", None)
            if not label or label in seen or not _visible(layer, x_range):
                continue
            seen.add(label)
            kind = type(layer).__name__
            extra = getattr(layer, "dash", None) if kind in ("Line", "HLine") else getattr(layer, "opacity", None)
            out.append((kind, layer.color, label, extra))
    return out


def _svg_legend(entries, y: float, W: float) -> tuple[float, str]:
    out, x = [], W  # start a new row at once
    for kind, color, label, extra in entries:
        width = 26 + _text_width(label, _TICK) + 14
        if x + width > W:
            x, y = 2.0, y + _ROW
        yy = y - 9
        if kind == "Points":
            out.append(f'<circle cx="{x + 9:.1f}" cy="{yy:.1f}" r="3" fill="{color}"/>')
        elif kind in ("Band", "Span"):
            out.append(f'<rect x="{x:.1f}" y="{yy - 5:.1f}" width="18" height="10" fill="{color}" '
                       f'fill-opacity="{extra if extra is not None else 1}"/>')
        else:
            dash = f' stroke-dasharray="{extra}"' if extra else ""
            out.append(f'<line x1="{x:.1f}" x2="{x + 18:.1f}" y1="{yy:.1f}" y2="{yy:.1f}" stroke="{color}" '
                       f'stroke-width="2"{dash}/>')
        out.append(f'<text x="{x + 24:.1f}" y="{yy + 4:.1f}" font-size="{_TICK}" fill="#222" class="lg">{_esc(label)}</text>')
        x += width
    return y + (6 if entries else 0), "".join(out)


def _html_key(kind: str, color: str, extra) -> str:
    if kind == "Points":
        return f"<span class='key key-dot' style='background:{color}'></span>"
    if kind in ("Band", "Span"):
        return f"<span class='key key-box' style='background:{color};opacity:{extra if extra is not None else 1}'></span>"
    style = "dashed" if extra else "solid"
    return f"<span class='key key-line' style='border-top:2px {style} {color}'></span>"


def _data_range(panels, log: bool) -> tuple[float, float]:
    values = []
    for panel in panels:
        for layer in panel.layers:
            if isinstance(layer, (Line, Points, Band)):
                t = np.asarray(layer.t_ns, dtype=float)
                v = np.asarray(layer.lo if isinstance(layer, Band) else layer.y, dtype=float)
                values.append(t[np.isfinite(t) & np.isfinite(v) & ((t > 0) | (not log))])
    t = np.concatenate(values) if values else np.zeros(0)
    if t.size == 0:
        return math.nan, math.nan
    return float(t.min()), float(t.max())


def _y_range(layers, log: bool, x_of: _Scale) -> tuple[float, float]:
    values = []
    for layer in layers:
        if isinstance(layer, (Line, Points, Band)):
            inside = x_of.inside(np.asarray(layer.t_ns, dtype=float))
            if isinstance(layer, Band):
                values += [np.asarray(layer.lo, dtype=float)[inside], np.asarray(layer.hi, dtype=float)[inside]]
            else:
                y = np.asarray(layer.y, dtype=float)[inside]
                values.append(y)
                if isinstance(layer, Points) and layer.yerr is not None:
                    err = np.abs(np.asarray(layer.yerr, dtype=float))[inside]
                    values += [y - err, y + err]
        elif isinstance(layer, HLine):
            values.append(np.array([layer.y], dtype=float))
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v) & ((v > 0) | (not log))]
    if v.size == 0:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if log:
        lo, hi = math.log10(lo), math.log10(hi)
        pad = max(0.05 * (hi - lo), 0.15)
        return 10 ** (lo - pad), 10 ** (hi + pad)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        pad = max(abs(lo) * 0.01, 1e-9)
        return lo - pad, hi + pad
    pad = 0.06 * (hi - lo)
    return lo - pad, hi + pad


def _esc(text) -> str:
    return html.escape(str(text), quote=True)
