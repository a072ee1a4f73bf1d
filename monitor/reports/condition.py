"""Figures of a belt's condition over time, drawn from detection's hourly bins.

Each function takes one belt's rows of ``bins.parquet`` (:attr:`monitor.detection.DetectionResult.bins`)
and optionally its alerts (shaded), and returns a matplotlib figure (Agg backend). The
maintenance report embeds them as inline SVG; a notebook shows them as they are.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from monitor.detection import LEVELS
from monitor.reports.html import new_figure

__all__ = ["values_figure", "change_figure", "risk_figure", "quality_figure", "LEVEL_COLOURS"]

#: Colour of each alert level in every figure and table.
LEVEL_COLOURS = {"watch": "#e8c547", "warning": "#f08c2e", "alarm": "#d93025"}


_LABEL = {
    "static_stiffness": "static stiffness a0/x0 [N/mm]",
    "dynamic_stiffness": "dynamic stiffness b1/M [N/mm]",
    "damping_coefficient": "damping coefficient a1/(wM) [N·s/mm]",
}


def _times(series) -> np.ndarray:
    return pd.to_datetime(series, utc=True).dt.tz_convert(None).to_numpy()


def _shade_alerts(ax, belt_alerts) -> None:
    for a in belt_alerts:
        t0 = pd.Timestamp(a.t_first).tz_convert(None)
        t1 = pd.Timestamp(a.t_last).tz_convert(None)
        ax.axvspan(t0, t1, color=LEVEL_COLOURS.get(a.level, "#999"), alpha=0.15, lw=0)


def values_figure(bins: pd.DataFrame, belt_alerts=()):
    """Identified static stiffness and damping against the baseline at the same M, f, T, with its band."""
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
    return fig


def change_figure(bins: pd.DataFrame, belt_alerts=()):
    """Hourly change of both stiffnesses and of the loss factor against the baseline, with the trend."""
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
    return fig


def risk_figure(bins: pd.DataFrame, belt_alerts=()):
    """The risk over time with the thresholds of the alert levels."""
    fig, ax = new_figure(1, 1, size=(7.2, 2.8))
    t = _times(bins["bin_start"])
    _shade_alerts(ax, belt_alerts)
    ax.plot(t, bins["risk"], color="#222", lw=1.0, drawstyle="steps-mid", label="risk")
    for level, y in zip(LEVELS[1:], (0.25, 0.5, 0.75)):
        ax.axhline(y, color=LEVEL_COLOURS[level], ls="--", lw=0.9, label=f"{level} threshold")
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("risk", fontsize=8)
    ax.tick_params(labelsize=7)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=4, fontsize=7)
    ax.set_title("Risk over time (shaded: alert periods)", fontsize=9)
    fig.autofmt_xdate()
    return fig


def quality_figure(bins: pd.DataFrame):
    """Reject fraction, out-of-domain fraction and the data-quality score over time."""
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
    return fig
