"""The SVG charts and the condition figures: axes clipped to the data, complete legends, readable labels."""
import html
import re

import numpy as np
import pandas as pd
import pytest

from monitor.detection import Alert
from monitor.reports.condition import change_figure, quality_figure, risk_figure, values_figure
from monitor.reports.svgchart import NARROW_FONT, WIDTH, Band, Chart, HLine, Line, Panel, Points, Span, XYChart

HOUR = 3600 * 10**9


def ns(iso: str) -> int:
    return pd.Timestamp(iso).as_unit("ns").value


def texts(svg: str) -> list[dict]:
    """Every <text> of a chart: position, anchor, size, classes and content."""
    out = []
    for m in re.finditer(r"<text ([^>]*)>([^<]*)</text>", svg):
        attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', m.group(1)))
        out.append({"x": float(attrs.get("x", "nan")), "y": float(attrs.get("y", "nan")),
                    "anchor": attrs.get("text-anchor", "start"), "size": float(attrs.get("font-size", "12")),
                    "cls": attrs.get("class", "").split(), "text": m.group(2)})
    return out


def extent(t: dict, size: float) -> tuple[float, float]:
    """Horizontal extent of a text at ``size`` (0.62 em a character, the charts' own upper estimate)."""
    width = len(t["text"].replace("&#x27;", "'").replace("&amp;", "&")) * 0.62 * size
    left = {"start": t["x"], "middle": t["x"] - width / 2, "end": t["x"] - width}[t["anchor"]]
    return left, left + width


def x_ticks(svg: str) -> list[dict]:
    y_max = max(t["y"] for t in texts(svg) if "tk" in t["cls"])
    return [t for t in texts(svg) if "tk" in t["cls"] and t["anchor"] == "middle" and t["y"] == y_max]


def axis_label(svg: str) -> str:
    return next(t["text"] for t in texts(svg) if t["text"].startswith("time (UTC)"))


def labels_fit(svg: str) -> None:
    """Every label inside the figure at both sizes; x ticks apart; y ticks left of the plot."""
    width = float(re.search(r'viewBox="0 0 (\d+) ', svg).group(1))
    for t in texts(svg):
        for size in ({t["size"], NARROW_FONT} if {"tk", "pl"} & set(t["cls"]) else {t["size"]}):
            left, right = extent(t, size)
            assert left >= 0 and right <= width + 0.5, f"{t['text']!r} leaves the figure at size {size}: {left}..{right}"
    ticks = x_ticks(svg)
    y_ticks = sorted((t for t in texts(svg) if "tk" in t["cls"] and t["anchor"] == "end"), key=lambda t: t["y"])
    for a, b in zip(y_ticks, y_ticks[1:]):  # lines of text apart (0.75 em above, 0.25 em below the baseline)
        assert b["y"] - a["y"] >= NARROW_FONT, f"y ticks {a['text']!r} and {b['text']!r} overlap at {NARROW_FONT}"
    if ticks and y_ticks:
        assert ticks[0]["y"] - 0.75 * NARROW_FONT > y_ticks[-1]["y"] + 0.25 * NARROW_FONT, "y and x ticks overlap"
    for size, shown in ((12, ticks), (NARROW_FONT, [t for t in ticks if "alt" not in t["cls"]])):
        for a, b in zip(shown, shown[1:]):
            assert extent(a, size)[1] < extent(b, size)[0], f"ticks {a['text']!r} and {b['text']!r} overlap at {size}"


def hourly_bins(start: str, hours: int, step_h: int = 1, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = pd.Timestamp(start, tz="UTC") + pd.to_timedelta(np.arange(hours) * step_h, unit="h")
    n = len(t)
    base = np.full(n, 3000.0)
    frame = {"belt_id": "b1", "bin_start": t, "t_first": t + pd.Timedelta("1min"), "t_last": t + pd.Timedelta("5min"),
             "n_windows": 10, "n_rejects": 1, "risk": np.clip(rng.normal(0.1, 0.05, n), 0, 1),
             "data_quality": np.zeros(n), "dq_rejects": np.zeros(n), "reject_fraction": rng.uniform(0.05, 0.17, n),
             "out_of_domain_fraction": np.zeros(n), "alert_level": "ok", "cause": None,
             "stiffness_change": rng.normal(0, 1e-3, n), "stiffness_change_se": np.full(n, 1e-4),
             "loss_factor_change": rng.normal(0, 1e-2, n), "loss_factor_change_se": np.full(n, 1e-2)}
    for name in ("static_stiffness", "dynamic_stiffness", "damping_coefficient"):
        frame |= {f"baseline_{name}": base, f"baseline_{name}_sd": np.full(n, 1e-3),
                  f"measured_{name}": base * (1 + rng.normal(0, 1e-3, n)), f"dev_{name}": rng.normal(0, 1e-3, n),
                  f"dev_{name}_se": np.full(n, 1e-4), f"ewma_{name}": np.zeros(n)}
    return pd.DataFrame(frame)


def alarm(t_first: str, t_last: str) -> Alert:
    return Alert("b1", "alarm", "degumming", t_first, t_first, t_last)


def test_one_hour_of_data_gives_a_one_hour_axis_whatever_the_alert_spans():
    bins = hourly_bins("2024-03-01T08:00", 1)
    for figure in (values_figure, change_figure, risk_figure):
        chart = figure(bins, [alarm("2022-01-01T00:00:00Z", "2026-01-01T00:00:00Z")])
        assert chart.t_range_ns == (ns("2024-03-01T08:00"), ns("2024-03-01T09:00"))
        svg = chart.svg()
        assert axis_label(svg) == "time (UTC), 2024-03-01"
        assert [t["text"] for t in x_ticks(svg)][0] == "08:00" and "2022" not in svg and "2026" not in svg
        labels_fit(svg)
        # the alert period is clipped to the hour: its shading covers the plot, no more
        rects = [float(w) for w in re.findall(r'<rect x="[\d.]+" y="[\d.]+" width="([\d.]+)" height="[\d.]+" fill="#d93025"', svg)]
        plot = float(re.search(r'<rect x="[\d.]+" y="[\d.]+" width="([\d.]+)" height="[\d.]+" fill="#fff"', svg).group(1))
        assert rects and max(rects) <= plot + 0.5
        assert "alarm alert period" in chart.html()  # and it is in the legend


def test_a_since_range_starts_the_axis_there_and_keeps_later_alert_labels():
    bins = hourly_bins("2024-03-01T00:00", 10 * 24)
    alerts = [alarm("2024-03-02T00:00:00Z", "2024-03-02T05:00:00Z"), alarm("2024-03-08T00:00:00Z", "2024-03-09T00:00:00Z")]
    chart = change_figure(bins, alerts, t_range=("2024-03-05", None))
    assert chart.t_range_ns == (ns("2024-03-05"), ns("2024-03-11"))  # to the end of the last bin's hour
    svg = chart.svg(legend=False)
    points = re.findall(r'<circle cx="([\d.]+)"', svg)
    assert len(points) == 3 * 6 * 24  # only the bins from the 5th on, in three panels
    # the first alarm lies before the range, the second inside: the level is still in the legend
    assert chart.html().count("alarm alert period") == 1
    labels_fit(svg)


def test_sixty_days_of_hourly_bins_are_drawn_as_daily_summaries():
    bins = hourly_bins("2024-01-01", 60 * 24)
    chart = values_figure(bins)
    svg, page = chart.svg(legend=False), html.unescape(chart.html())
    assert "identified (daily median)" in page and "5–95 % of the day's hours" in page
    assert len(re.findall(r"<circle ", svg)) == 0  # 60 days: no markers, a line and a band
    paths = re.findall(r'<path d="([^"]+)" fill="none"', svg)
    assert paths and max(p.count("L") + 1 for p in paths) <= 60
    assert axis_label(svg) == "time (UTC), 2024"
    labels_fit(svg)
    short = values_figure(hourly_bins("2024-01-01", 30 * 24))  # a month: one marker a day
    assert len(re.findall(r"<circle ", short.svg(legend=False))) == 2 * 30
    risk = risk_figure(bins)
    assert "risk (daily maximum)" in risk.html()


@pytest.mark.parametrize("span", ["1h", "6h", "1D", "2D", "5D", "14D", "60D", "365D", "1500D"])
def test_tick_labels_never_overlap_nor_leave_the_figure(span):
    t0 = ns("2024-03-01T07:13")
    t1 = t0 + pd.Timedelta(span).value
    t = np.linspace(t0, t1, 50)
    chart = Chart((Panel((Line(t, 1e4 + np.sin(t / 1e15) * 2e3, "a long series label [unit]"),), "force [N]"),), "title",
                  t_range_ns=(t0, t1))
    svg = chart.svg()
    assert len(x_ticks(svg)) >= 2
    labels_fit(svg)


def test_legend_lists_every_shown_layer_once_and_sits_above_the_plot():
    t = np.arange(10) * HOUR + ns("2024-03-01")
    panels = (Panel((Span(t[2], t[4], "alarm alert period", "#d93025"), Band(t, t * 0, t * 0 + 1, "band"),
                     Line(t, np.ones(10), "line"), Points(t, np.ones(10), "points"), HLine(0.5, "reference")), "a [1]"),
              Panel((Span(t[5], t[6], "alarm alert period", "#d93025"), Span(t[0] - 9 * HOUR, t[0] - 8 * HOUR,
                     "warning alert period", "#f08c2e"), Line(t, np.full(10, np.nan), "no data")), "b [1]"))
    chart = Chart(panels, "legend")
    page = chart.html()
    legend = re.findall(r"<li>.*?</span>([^<]*)</li>", page)
    assert legend == ["alarm alert period", "band", "line", "points", "reference"]  # nothing invisible listed
    assert page.index("<ul class='legend'>") < page.index("<svg")
    svg = chart.svg()  # the notebook form draws it inside the SVG, above the first panel
    first_panel = float(re.search(r'<rect x="[\d.]+" y="([\d.]+)" width="[\d.]+" height="[\d.]+" fill="#fff"', svg).group(1))
    legend_y = [t["y"] for t in texts(svg) if t["text"] in legend]
    assert len(legend_y) == 5 and max(legend_y) < first_panel


def test_every_figure_names_its_units():
    bins = hourly_bins("2024-03-01", 48)
    for figure in (values_figure, change_figure, risk_figure, quality_figure):
        svg = figure(bins).svg()
        panel_labels = [t["text"] for t in texts(svg) if "pl" in t["cls"] and not t["text"].startswith("time")]
        assert panel_labels and all(re.search(r"\[[^\]]+\]", label) for label in panel_labels), panel_labels
        assert axis_label(svg).startswith("time (UTC)")


def test_the_quality_figure_says_what_its_score_measures():
    bins = hourly_bins("2024-03-01", 48)
    chart = quality_figure(bins, reference_reject_fraction=0.05)
    page = chart.html()
    assert "worst of three parts" in page and "rejects count only above about 24 %" in page
    assert "rejects start to count against the score" in page and "data-quality watch (0.4)" in page
    # the reject share is drawn in %, the score on its own 0-1 panel
    assert "windows rejected or outside the domain [%]" in page and "data-quality score [0 good to 1 unusable]" in page


def test_a_lone_point_of_a_line_or_band_still_shows():
    t = np.array([ns("2024-03-01T08:30")])
    svg = Chart((Panel((Band(t, [0.0], [2.0], "band"), Line(t, [1.0], "line")), "y [1]"),), "one").svg()
    assert re.search(r'<path d="M[\d.]+,[\d.]+L[\d.]+,[\d.]+"', svg)  # the line: a short dash
    assert re.search(r'<path d="M[^"]+Z" fill=', svg)  # the band: a bar


def test_xy_chart_with_log_axes_and_error_bars():
    tau = np.logspace(-12, 11, 45)
    moduli = np.linspace(10, 400, 45)
    chart = XYChart((Panel((Points(tau, moduli, "branch modulus", yerr=np.full(45, 20.0)),
                            Points(np.array([-1.0, 0.0]), np.array([1.0, 1.0]), None)), "modulus [MPa]"),),
                    "Relaxation spectrum", "relaxation time τ [s]", xlog=True)
    svg = chart.svg(legend=False)
    assert len(re.findall(r"<circle ", svg)) == 45  # x <= 0 cannot be drawn on a log axis
    assert len(re.findall(r'<line x1="([\d.]+)" x2="\1"', svg)) >= 45  # error bars (and grid lines)
    ticks = [t["text"] for t in x_ticks(svg)]
    assert "1e-12" in ticks and "1" in ticks and all(re.fullmatch(r"1(e-?\d+|0*)?", s) for s in ticks), ticks
    labels_fit(svg)
    assert "relaxation time τ [s]" in svg and f'viewBox="0 0 {WIDTH} ' in svg


def test_the_rubber_figure_draws_each_day_with_its_interval_and_the_laws_at_one():
    from monitor.reports.condition import rubber_figure

    days = pd.date_range("2024-03-01", periods=4, freq="D", tz="UTC")
    drift = pd.DataFrame({"belt_id": "b1", "period_start": days, "period_end": days + pd.Timedelta("1D"),
                          "E_m1_ratio": [1.0, 0.99, 0.98, 0.97], "E_m1_ratio_se": 0.001,
                          "E_m2_ratio": [1.0, np.nan, 0.98, 0.97], "E_m2_ratio_se": 0.01,
                          "eta_m_ratio": [1.0, 1.01, 1.02, 1.03], "eta_m_ratio_se": 0.02,
                          "reference": "commissioning"})
    chart = rubber_figure(drift)
    svg = html.unescape(chart.svg())
    assert [p.ylabel for p in chart.panels] == ["E_m1 ratio [measured / expected]", "E_m2 ratio [measured / expected]",
                                                 "eta_m ratio [measured / expected]"]
    assert "1: the laws × the belt's commissioning" in svg and "measured / expected, ± 95 %" in svg
    assert "1 day(s) leave a ratio undetermined" in chart.caption
    points = chart.panels[0].layers[1]
    assert np.allclose(points.yerr, 1.959964 * 0.001, rtol=1e-6) and len(points.t_ns) == 4
