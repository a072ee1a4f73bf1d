"""Figures of a belt's condition over time, drawn from detection's hourly bins.

Each function takes one belt's rows of ``bins.parquet`` (:attr:`monitor.detection.DetectionResult.bins`)
and optionally its alerts (shaded), and returns a :class:`~monitor.reports.svgchart.Chart`: the
maintenance report embeds its SVG, a notebook shows it as it is.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from monitor.detection import LEVELS
from monitor.reports.svgchart import Band, Chart, HLine, Line, Panel, Points, Span
from monitor.times import times_ns

__all__ = ["values_figure", "change_figure", "risk_figure", "quality_figure", "LEVEL_COLOURS"]

#: Colour of each alert level in every figure and table.
LEVEL_COLOURS = {"watch": "#e8c547", "warning": "#f08c2e", "alarm": "#d93025"}

_LABEL = {
    "static_stiffness": "static stiffness\na0/x0 [N/mm]",
    "dynamic_stiffness": "dynamic stiffness\nb1/M [N/mm]",
    "damping_coefficient": "damping coefficient\na1/(wM) [N·s/mm]",
}


def _spans(belt_alerts) -> list[Span]:
    """The alert episodes as shaded intervals, labelled once per level."""
    out, named = [], set()
    for a in belt_alerts:
        label = None if a.level in named else f"{a.level} alert"
        named.add(a.level)
        out.append(Span(int(times_ns([a.t_first])[0]), int(times_ns([a.t_last])[0]), label,
                        LEVEL_COLOURS.get(a.level, "#999")))
    return out


def _column(bins: pd.DataFrame, name: str) -> np.ndarray:
    return bins[name].to_numpy(dtype=float, na_value=np.nan)


def values_figure(bins: pd.DataFrame, belt_alerts=()) -> Chart:
    """Identified static stiffness and damping against the baseline at the same M, f, T, with its band."""
    t = times_ns(bins["bin_start"])
    spans = _spans(belt_alerts)
    panels = []
    for name in ("static_stiffness", "damping_coefficient"):
        base, sd = _column(bins, f"baseline_{name}"), _column(bins, f"baseline_{name}_sd")
        panels.append(Panel((
            *spans,
            Band(t, base * np.exp(-2 * sd), base * np.exp(2 * sd), "baseline ± 2 sd", "#9bb8d3", 0.6),
            Line(t, base, "baseline at the same M, f, T", "#2f5f8a", 0.9),
            Points(t, _column(bins, f"measured_{name}"), "identified (hourly mean)", "#222"),
        ), _LABEL[name]))
    return Chart(tuple(panels), "Identified stiffness and damping against the belt's own baseline")


def change_figure(bins: pd.DataFrame, belt_alerts=()) -> Chart:
    """Hourly change of both stiffnesses and of the loss factor against the baseline, with the trend."""
    t = times_ns(bins["bin_start"])
    spans = _spans(belt_alerts)
    rows = (
        ("static stiffness\nchange [%]", "dev_static_stiffness", "dev_static_stiffness_se",
         _column(bins, "ewma_static_stiffness")),
        ("dynamic stiffness\nchange [%]", "dev_dynamic_stiffness", "dev_dynamic_stiffness_se",
         _column(bins, "ewma_dynamic_stiffness")),
        ("loss factor a1/b1\nchange [%]", "loss_factor_change", "loss_factor_change_se",
         _column(bins, "ewma_damping_coefficient") - _column(bins, "ewma_dynamic_stiffness")),
    )
    panels = []
    for label, dev, se, trend in rows:
        d, s = 100 * _column(bins, dev), 100 * _column(bins, se)
        panels.append(Panel((
            *spans,
            Band(t, -2 * s, 2 * s, "± 2 se (expected scatter)", "#cfd8e3", 0.9),
            HLine(0.0, None, "#666", None),
            Points(t, d, "change in the hour", "#222"),
            Line(t, 100 * trend, "trend (EWMA)", "#c0392b", 1.4),
        ), label))
    return Chart(tuple(panels), "Change against the baseline (degumming: stiffness down, loss factor up)")


def risk_figure(bins: pd.DataFrame, belt_alerts=()) -> Chart:
    """The risk over time with the thresholds of the alert levels."""
    t = times_ns(bins["bin_start"])
    layers = [*_spans(belt_alerts)]
    for level, y in zip(LEVELS[1:], (0.25, 0.5, 0.75)):
        layers.append(HLine(y, f"{level} threshold", LEVEL_COLOURS[level], "5 3", 1.0))
    layers.append(Line(t, _column(bins, "risk"), "risk", "#222", 1.2))
    return Chart((Panel(tuple(layers), "risk", (-0.02, 1.02)),), "Risk over time (shaded: alert periods)",
                 panel_height=120)


def quality_figure(bins: pd.DataFrame) -> Chart:
    """Reject fraction, out-of-domain fraction and the data-quality score over time."""
    t = times_ns(bins["bin_start"])
    layers = (
        Line(t, _column(bins, "reject_fraction"), "rejected windows (6 h)", "#1f77b4", 1.0),
        Line(t, _column(bins, "out_of_domain_fraction"), "outside the baseline's domain", "#ff7f0e", 1.0),
        Line(t, _column(bins, "data_quality"), "data-quality score", "#222", 1.2),
    )
    return Chart((Panel(layers, "fraction, score", (-0.02, 1.02)),), "Data quality (0 good, 1 unusable)",
                 panel_height=120)
