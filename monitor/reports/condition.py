"""Figures of a belt's condition over time, drawn from detection's hourly bins.

Each function takes one belt's rows of ``bins.parquet`` (:attr:`monitor.detection.DetectionResult.bins`),
optionally its alerts (shaded, clipped to the time axis) and a time range, and returns a
:class:`~monitor.reports.svgchart.Chart`: the maintenance report embeds it
(:meth:`~monitor.reports.svgchart.Chart.html`), a notebook shows it as it is.

**Time axis.** From the first bin's hour to the end of the last bin's hour, or ``t_range``
``(start, end)`` (either may be None: the data's; anything :func:`monitor.times.times_ns`
reads), e.g. the ``--since`` of a store report. Bins outside it are left out; alert periods
never stretch it. A bin is drawn at the middle of its data (``t_first`` to ``t_last``).

**Long periods.** Over more than :data:`DAILY_AFTER_DAYS` days the hourly bins are summarised
per UTC day: the median as a line, the 5-95 % range of the day's hours as a band, and markers
only while there are at most :data:`POINTS_UP_TO_DAYS` days; the risk is the day's maximum.

Intervals are 95 % (± 1.96 standard errors or deviations) throughout, and say so in the legend.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from monitor.detection import LEVELS, DataQualityParameters, DetectionParameters
from monitor.reports.svgchart import Band, Chart, HLine, Line, Panel, Points, Span
from monitor.times import times_ns

__all__ = ["values_figure", "change_figure", "risk_figure", "quality_figure", "rubber_figure", "LEVEL_COLOURS", "Z95",
           "DAILY_AFTER_DAYS", "POINTS_UP_TO_DAYS", "quality_score_text"]

#: Colour of each alert level in every figure and table.
LEVEL_COLOURS = {"watch": "#e8c547", "warning": "#f08c2e", "alarm": "#d93025"}
#: Two-sided 95 % quantile of the normal distribution.
Z95 = 1.959963984540054
#: Periods longer than this many days are drawn as daily summaries.
DAILY_AFTER_DAYS = 14
#: Daily summaries carry markers up to this many days.
POINTS_UP_TO_DAYS = 45

_HOUR_NS, _DAY_NS = 3600 * 10**9, 86400 * 10**9
_LABEL = {
    "static_stiffness": "static stiffness a0/x0 [N/mm]",
    "dynamic_stiffness": "dynamic stiffness b1/M [N/mm]",
    "damping_coefficient": "damping coefficient a1/(ωM) [N·s/mm]",
}


@dataclass(frozen=True)
class _Series:
    """One belt's bins in the time range, and how they are drawn (per bin or per day)."""

    bins: pd.DataFrame
    x: np.ndarray  # ns, one per bin
    axis: tuple[float, float]
    daily: bool
    day: np.ndarray  # day index of each bin (daily only)

    @property
    def t(self) -> np.ndarray:
        """x of the drawn values: bins, or the middle of each day with data."""
        return np.unique(self.day) * _DAY_NS + _DAY_NS // 2 if self.daily else self.x

    @property
    def markers(self) -> bool:
        return not self.daily or np.unique(self.day).size <= POINTS_UP_TO_DAYS

    def column(self, name: str) -> np.ndarray:
        if name not in self.bins:
            return np.full(len(self.bins), np.nan)
        return pd.to_numeric(self.bins[name], errors="coerce").to_numpy(dtype=float, na_value=np.nan)

    def agg(self, values: np.ndarray, how: str = "median") -> np.ndarray:
        """Per bin, or the day's statistic (``median``, ``max``, ``q05``, ``q95``)."""
        if not self.daily:
            return values
        grouped = pd.Series(values).groupby(self.day)
        if how in ("q05", "q95"):
            return grouped.quantile(0.05 if how == "q05" else 0.95).to_numpy(dtype=float)
        return getattr(grouped, how)().to_numpy(dtype=float)


def _series(bins: pd.DataFrame, t_range=None) -> _Series:
    b = bins.sort_values("bin_start") if len(bins) else bins
    start = times_ns(b["bin_start"]) if len(b) else np.zeros(0, dtype=np.int64)
    given = tuple(t_range) if t_range is not None else (None, None)
    lo = times_ns([given[0]])[0] if given[0] is not None else (start.min() if start.size else 0)
    hi = times_ns([given[1]])[0] if given[1] is not None else (start.max() + _HOUR_NS if start.size else lo + _HOUR_NS)
    keep = (start + _HOUR_NS > lo) & (start < hi)
    b, start = b[keep], start[keep]
    x = start + _HOUR_NS // 2
    if len(b) and "t_first" in b and "t_last" in b:
        first, last = times_ns(b["t_first"]), times_ns(b["t_last"])
        x = np.where((first > 0) & (last >= first), first + (last - first) // 2, x)
    x = np.clip(x, lo, hi)
    daily = (hi - lo) > DAILY_AFTER_DAYS * _DAY_NS
    return _Series(b, x, (float(lo), float(hi)), daily, x // _DAY_NS)


def _spans(belt_alerts, causes=None) -> list[Span]:
    """The alert episodes as shaded intervals (every one labelled: the legend lists each level once)."""
    out = []
    for a in belt_alerts:
        if causes is None or a.cause in causes:
            t0, t1 = times_ns([a.t_first])[0], times_ns([a.t_last])[0]  # one by one: formats may differ
            out.append(Span(int(t0), int(t1), f"{a.level} alert period", LEVEL_COLOURS.get(a.level, "#999")))
    return out


def _per_hour(s: _Series, what: str) -> str:
    return f"{what} (daily median)" if s.daily else f"{what} (hourly mean)" if what == "identified" else what


def values_figure(bins: pd.DataFrame, belt_alerts=(), t_range=None) -> Chart:
    """Identified static stiffness and damping against the baseline at the same M, f, T, with its 95 % range."""
    s = _series(bins, t_range)
    spans, panels = _spans(belt_alerts), []
    for name in ("static_stiffness", "damping_coefficient"):
        base, sd = s.column(f"baseline_{name}"), s.column(f"baseline_{name}_sd")
        measured = s.column(f"measured_{name}")
        layers = [*spans, Band(s.t, s.agg(base * np.exp(-Z95 * sd)), s.agg(base * np.exp(Z95 * sd)),
                               "baseline 95 % range (healthy belt at the same M, f, T)", "#9bb8d3", 0.6),
                  Line(s.t, s.agg(base), "baseline at the same M, f, T", "#2f5f8a", 1.0)]
        if s.daily:
            layers += [Band(s.t, s.agg(measured, "q05"), s.agg(measured, "q95"), "identified, 5–95 % of the day's hours",
                            "#555", 0.25), Line(s.t, s.agg(measured), _per_hour(s, "identified"), "#222", 1.2)]
        if s.markers:
            layers.append(Points(s.t, s.agg(measured), _per_hour(s, "identified"), "#222"))
        panels.append(Panel(tuple(layers), _LABEL[name]))
    caption = ("Each marker is the mean of the windows identified in one hour (a summary per day over long periods); "
               "the blue band is where a healthy belt's hourly mean falls 95 % of the time at the same load "
               "amplitude M, frequency f and temperature T.")
    return Chart(tuple(panels), "Identified stiffness and damping against the baseline", t_range_ns=s.axis,
                 caption=caption)


def change_figure(bins: pd.DataFrame, belt_alerts=(), t_range=None) -> Chart:
    """Hourly change of both stiffnesses and of the loss factor against the baseline, with the trend."""
    s = _series(bins, t_range)
    spans = _spans(belt_alerts)
    rows = (
        ("static stiffness change [%]", "dev_static_stiffness", "dev_static_stiffness_se",
         s.column("ewma_static_stiffness")),
        ("dynamic stiffness change [%]", "dev_dynamic_stiffness", "dev_dynamic_stiffness_se",
         s.column("ewma_dynamic_stiffness")),
        ("loss factor a1/b1 change [%]", "loss_factor_change", "loss_factor_change_se",
         s.column("ewma_damping_coefficient") - s.column("ewma_dynamic_stiffness")),
    )
    panels = []
    for label, dev, se, trend in rows:
        d, e = 100 * s.column(dev), 100 * Z95 * s.column(se)
        layers = [*spans, Band(s.t, -s.agg(e), s.agg(e), "95 % interval of one hour's change when nothing changed",
                               "#cfd8e3", 0.9),
                  HLine(0.0, "no change against the baseline", "#666", None)]
        if s.daily:
            layers += [Band(s.t, s.agg(d, "q05"), s.agg(d, "q95"), "change, 5–95 % of the day's hours", "#555", 0.25),
                       Line(s.t, s.agg(d), "change (daily median)", "#222", 1.2)]
        if s.markers:
            layers.append(Points(s.t, s.agg(d), "change (daily median)" if s.daily else "change in the hour", "#222"))
        layers.append(Line(s.t, s.agg(100 * trend), "trend (EWMA)", "#c0392b", 1.6))
        panels.append(Panel(tuple(layers), label))
    caption = ("Change of the whole-belt stiffnesses and of the loss factor against the baseline at the same "
               "operating point. Degumming lowers both stiffnesses and raises the loss factor; a load-cell gain "
               "error moves both stiffnesses alike and leaves the loss factor unchanged.")
    return Chart(tuple(panels), "Change against the baseline (degumming: stiffness down, loss factor up)",
                 t_range_ns=s.axis, caption=caption)


def risk_figure(bins: pd.DataFrame, belt_alerts=(), t_range=None) -> Chart:
    """The risk over time with the thresholds of the alert levels."""
    s = _series(bins, t_range)
    layers = [*_spans(belt_alerts)]
    for level, y in zip(LEVELS[1:], DetectionParameters().condition.enter):
        layers.append(HLine(y, f"{level} threshold ({y:g})", LEVEL_COLOURS[level], "5 3", 1.2))
    label = "risk (daily maximum)" if s.daily else "risk"
    layers.append(Line(s.t, s.agg(s.column("risk"), "max"), label, "#222", 1.4))
    if s.markers and len(s.t) <= 3:  # a line of one or two points would not show
        layers.append(Points(s.t, s.agg(s.column("risk"), "max"), label, "#222"))
    caption = ("Risk (0 to 1) combines the accumulated evidence of a stiffness change with how unlike commissioning "
               "the hour is; a level is raised when the risk stays above its threshold.")
    return Chart((Panel(tuple(layers), "risk [0 to 1]", (-0.02, 1.02)),), "Risk over time", t_range_ns=s.axis,
                 panel_height=110, caption=caption)


def quality_score_text(parameters: DataQualityParameters | None = None, reference: float | None = None) -> str:
    """What the data-quality score measures, in words, from the detector's parameters."""
    p = parameters or DataQualityParameters()
    ref = p.default_reject_fraction if reference is None else reference
    onset = ref + p.reject_excess[0] * (1 - ref)
    enter = DetectionParameters().data_quality.enter
    return (f"The data-quality score (0 good, 1 unusable) is the worst of three parts: rejected windows in excess "
            f"of the commissioning share (0 below {100 * p.reject_excess[0]:.0f} % of the remaining windows, 1 at "
            f"{100 * p.reject_excess[1]:.0f} %), force-fit noise against commissioning (0 below "
            f"{p.noise_ratio[0]:g} times, 1 at {p.noise_ratio[1]:g} times) and missing hours (0 below "
            f"{100 * p.missing_fraction[0]:.0f} % of the expected bins, 1 at {100 * p.missing_fraction[1]:.0f} %). "
            f"With {100 * ref:.0f} % of windows rejected at commissioning, rejects count only above about "
            f"{100 * onset:.0f} %, so the score stays 0 while the reject share stays below that. It raises a "
            f"data-quality watch at {enter[0]:g} and a warning at {enter[1]:g}.")


def quality_figure(bins: pd.DataFrame, belt_alerts=(), t_range=None, reference_reject_fraction: float | None = None
                   ) -> Chart:
    """Reject and out-of-domain shares, and the data-quality score with its parts and thresholds."""
    s = _series(bins, t_range)
    spans = _spans(belt_alerts, causes=("data_quality", "out_of_domain"))
    pooled = DataQualityParameters().pooling_bins
    rejects = s.agg(100 * s.column("reject_fraction"))
    outside = s.agg(100 * s.column("out_of_domain_fraction"))
    shares = [*spans, Line(s.t, rejects, f"rejected windows (share over the last {pooled} hours with data)", "#1f77b4",
                           1.4),
              Line(s.t, outside, "windows outside the baseline's domain", "#ff7f0e", 1.4)]
    peaks = [float(np.nanmax(v)) for v in (rejects, outside) if np.isfinite(v).any()]
    if reference_reject_fraction is not None:
        p = DataQualityParameters()
        onset = 100 * (reference_reject_fraction + p.reject_excess[0] * (1 - reference_reject_fraction))
        shares.append(HLine(onset, "rejects start to count against the score", "#1f77b4", "2 3"))
        peaks.append(onset)
    top = min(100.0, max([10.0] + [1.15 * v for v in peaks]))
    score = [*spans]
    for name, label, colour, dash in (("dq_rejects", "part: rejects", "#1f77b4", "3 2"),
                                      ("dq_noise", "part: noise", "#8c564b", "3 2"),
                                      ("dq_gaps", "part: missing hours", "#7f7f7f", "3 2")):
        values = s.column(name)
        if np.isfinite(values).any():
            score.append(Line(s.t, s.agg(values, "max"), label, colour, 1.0, dash))
    enter = DetectionParameters().data_quality.enter
    for level, y in zip(LEVELS[1:], enter):
        score.append(HLine(y, f"data-quality {level} ({y:g})", LEVEL_COLOURS[level], "5 3", 1.2))
    score.append(Line(s.t, s.agg(s.column("data_quality"), "max"),
                      "data-quality score" + (" (daily maximum)" if s.daily else ""), "#222", 1.6))
    panels = (Panel(tuple(shares), "windows rejected or outside the domain [%]", (-0.02 * top, top)),
              Panel(tuple(score), "data-quality score [0 good to 1 unusable]", (-0.02, 1.02)))
    return Chart(panels, "Rejected windows and the data-quality score", t_range_ns=s.axis, panel_height=110,
                 caption=quality_score_text(reference=reference_reject_fraction))


def rubber_figure(drift: pd.DataFrame, t_range=None) -> Chart:
    """The rubber's daily ratios to the M/f/T laws (``drift.parquet`` rows of one belt), with 95 % intervals."""
    rows = drift.sort_values("period_start") if len(drift) else drift
    start, end = (times_ns(rows[c]) if len(rows) else np.zeros(0, dtype=np.int64) for c in ("period_start", "period_end"))
    given = tuple(t_range) if t_range is not None else (None, None)
    lo = times_ns([given[0]])[0] if given[0] is not None else (start.min() if start.size else 0)
    hi = times_ns([given[1]])[0] if given[1] is not None else (end.max() if end.size else lo + _DAY_NS)
    keep = (end > lo) & (start < hi)
    rows, mid = rows[keep], (start[keep] + (end[keep] - start[keep]) // 2)
    reference = "the laws × the belt's commissioning" if (rows.get("reference") == "commissioning").any() else "the laws"
    panels = []
    for name, label in (("E_m1", "E_m1 ratio"), ("E_m2", "E_m2 ratio"), ("eta_m", "eta_m ratio")):
        ratio = pd.to_numeric(rows[f"{name}_ratio"], errors="coerce").to_numpy(dtype=float, na_value=np.nan)
        se = pd.to_numeric(rows[f"{name}_ratio_se"], errors="coerce").to_numpy(dtype=float, na_value=np.nan)
        panels.append(Panel((HLine(1.0, f"1: {reference}", "#2f5f8a", "4 3", 1.2),
                             Points(mid, ratio, "measured / expected, ± 95 %", "#222", yerr=Z95 * se)),
                            f"{label} [measured / expected]"))
    missing = int(rows[[f"{p}_ratio" for p in ("E_m1", "E_m2", "eta_m")]].isna().any(axis=1).sum()) if len(rows) else 0
    caption = ("One point per day: the rubber's E_m1, E_m2 and eta_m fitted to all the day's windows together, "
               f"as ratios to {reference} at each window's M, f and T. A degumming of debonded fraction d reads "
               "1 - d, 1 - d and 1 + g d (g the extra dissipation); a load-cell gain error moves them unlike that.")
    if missing:
        caption += f" {missing} day(s) leave a ratio undetermined (see drift.parquet's note)."
    return Chart(tuple(panels), "The rubber's parameters against the laws", t_range_ns=(float(lo), float(hi)),
                 caption=caption)
