"""The fleet page renderer (pure: rows in, HTML out), belt page names and the sparkline."""
import re
from datetime import timedelta
from html.parser import HTMLParser
from urllib.parse import unquote

import numpy as np
import pandas as pd
import pytest

from monitor.reports.fleet import (
    FleetRow,
    age_text,
    belt_file_name,
    render_fleet_page,
    sparkline,
    stale_for,
    summary_line,
)

NOW = pd.Timestamp("2024-03-10T12:00:00Z")
HOUR_NS = 3600 * 10**9


def _row(belt_id, level="ok", cause=None, hours_ago=1.0, **kw) -> FleetRow:
    t = (NOW - pd.Timedelta("3D")).value + np.arange(48) * HOUR_NS
    last = None if hours_ago is None else (NOW - pd.Timedelta(hours=hours_ago)).isoformat()
    values = dict(headline=level.upper(), last_data=last, baseline="own", trend_t_ns=t,
                  trend_percent=-np.linspace(0, 2, 48), change_percent=-2.0, change_se_percent=0.05,
                  page=belt_file_name(belt_id))
    return FleetRow(belt_id, level, cause, **(values | kw))


class _Cells(HTMLParser):
    """The fleet table's cells: (class attribute, text) per cell, per row."""

    def __init__(self):
        super().__init__()
        self.rows, self.cell, self.inside = [], None, False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "table" and "fleet" in (attrs.get("class") or ""):
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = [attrs.get("class") or "", ""]

    def handle_endtag(self, tag):
        if tag == "table":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append(tuple(self.cell))
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell[1] += data


def _cells(page: str):
    parser = _Cells()
    parser.feed(page)
    return parser.rows


def test_summary_line_is_verdict_first_and_counts_stale_belts():
    rows = [_row("b1", "alarm", "degumming"), _row("b2", hours_ago=30), _row("b3")]
    assert summary_line(rows, NOW, timedelta(hours=24)) == "3 belts: 1 alarm, 2 ok; 1 stale"
    assert summary_line(rows, NOW, timedelta(hours=48)) == "3 belts: 1 alarm, 2 ok"
    page = render_fleet_page(rows, NOW)
    first = page.index("<div class='verdict")
    assert first < page.index("<table") and "level-alarm" in page[first:first + 40]
    assert "<p class='headline'>3 belts: 1 alarm, 2 ok; 1 stale</p>" in page
    assert "Look first at: b1 (alarm, degumming); b2 (no data for 30 h)." in page


def test_a_quiet_fleet_says_so():
    page = render_fleet_page([_row("b1"), _row("b2")], NOW)
    assert "<p class='headline'>2 belts: 2 ok</p>" in page and "level-ok" in page
    assert "No belt needs attention" in page and "stale:" not in page


def test_stale_is_judged_against_now():
    last = "2024-03-10T06:00:00Z"
    assert stale_for(last, NOW, timedelta(hours=6)) is None  # exactly six hours: not more
    assert stale_for(last, NOW, timedelta(hours=5)) == timedelta(hours=6)
    assert stale_for(None, NOW, timedelta(hours=5)) == timedelta.max
    page = render_fleet_page([_row("b1", hours_ago=None), _row("b2", hours_ago=50)], NOW)
    assert "stale: no data yet" in page and "stale: no data for 2.1 d" in page
    assert [age_text(timedelta(minutes=m)) for m in (30, 24 * 60, 7.5 * 60, 3 * 1440)] == ["30 min", "24 h", "7.5 h", "3 d"]


def test_text_left_numbers_right_and_every_column_filled():
    page = render_fleet_page([_row("b1", "warning", "degumming", open_alerts=2, baseline="paper")], NOW)
    (head, row) = _cells(page)
    header = [text for _, text in head]
    assert header[:4] == ["belt", "level", "cause", "last data (UTC)"] and header[-2:] == ["open alerts", "baseline"]
    columns = dict(zip(header, row))
    assert "num" in columns["open alerts"][0] and columns["open alerts"][1] == "2"
    assert "num" in columns["stiffness change now, ± 95 %"][0]
    assert columns["stiffness change now, ± 95 %"][1] == "-2.00 % ± 0.10"
    for text_column in ("belt", "level", "cause", "last data (UTC)", "baseline"):
        assert "num" not in columns[text_column][0], text_column
    assert columns["cause"][1] == "degumming" and columns["baseline"][1] == "paper (not this belt)"
    assert "nowrap" in columns["belt"][0]  # an id such as "b 3" stays on one line
    assert columns["last data (UTC)"][1] == "2024-03-10 11:00"
    assert '<meta name="viewport"' in page


def test_provenance_block_and_lead():
    page = render_fleet_page([_row("b1")], NOW, provenance={"generated": "2024-03-10T12:01:00Z", "version": "9.9",
                                                           "options": {"store": "/data/store"}})
    prov = page[page.index("id='provenance'"):]
    assert "<td>2024-03-10 12:01</td>" in prov and "<td>9.9</td>" in prov and "<td>/data/store</td>" in prov
    assert page.index("Generated 2024-03-10 12:01 UTC; belt-monitor 9.9") < page.index("<div class='verdict")


def test_links_and_file_names_of_any_belt_id():
    ids = ["b1", "b 1", "b%1", "B#1?", "index", "Index", "é-7", "x" * 300, "x" * 299 + "y",
           "é" * 100, "a" + "é" * 100, "aa" + "é" * 100]  # the last two are cut at an escape's middle
    names = [belt_file_name(b) for b in ids]
    assert len(set(names)) == len(ids)
    assert all(re.fullmatch(r"([A-Za-z0-9._~-]|%[0-9A-F]{2})+\.html", n) and len(n) <= 205 for n in names), names
    assert [unquote(n[:-5]) for n in names[:7]] == ids[:7]  # reversible unless cut for length
    assert names[4] != "index.html" and names[5].lower() != "index.html"
    page = render_fleet_page([_row(b) for b in ids[:4]], NOW)
    links = re.findall(r"<a href='([^']+)'>([^<]+)</a>", page[page.index("<table class='fleet"):])
    assert [unquote(href) for href, _ in links] == names[:4]  # a browser decodes the link once
    assert [text for _, text in links] == ["b1", "b 1", "b%1", "B#1?"]


def test_row_without_page_or_trend():
    page = render_fleet_page([_row("b1", page=None, trend_t_ns=(), trend_percent=(), change_percent=None)], NOW)
    (_, row) = _cells(page)
    assert row[0][1] == "b1" and "no data" in row[4][1] and row[5][1] == "–"
    assert "<a href='b1.html'" not in page


def test_empty_fleet():
    page = render_fleet_page([], NOW)
    assert "<p class='headline'>0 belts</p>" in page and "holds no belt yet" in page and "<table class='fleet" not in page


def test_sparkline_draws_the_series_within_its_box():
    t = np.arange(2000) * HOUR_NS
    y = np.where(np.arange(2000) == 700, np.nan, np.sin(np.arange(2000) / 100.0) - 1.0)
    svg = sparkline(t, y, "change", width=120, height=28)
    numbers = [float(v) for v in re.findall(r"[ML](-?[\d.]+),(-?[\d.]+)", svg) for v in v]
    xs, ys = numbers[0::2], numbers[1::2]
    assert 2 < len(xs) <= 60  # reduced to at most one point per 2 px
    assert min(xs) >= 0 and max(xs) <= 120 and min(ys) >= 0 and max(ys) <= 28
    assert "change: -2.00 to -0.00 %" in svg and "last " in svg
    gap = sparkline(np.r_[np.arange(10), np.arange(100, 110)] * HOUR_NS, np.ones(20), "g")
    assert gap.count("M") == 2  # a long pause breaks the line
    assert "no data" in sparkline([1, 2], [np.nan, np.nan], "none")


@pytest.mark.parametrize("values, zero_at_bottom", [(np.linspace(1, 3, 10), True), (-np.linspace(1, 3, 10), False)])
def test_sparkline_shows_zero(values, zero_at_bottom):
    svg = sparkline(np.arange(10) * HOUR_NS, values, "v", height=28)
    zero = float(re.search(r"y1='([\d.]+)'", svg).group(1))
    assert (zero > 20) == zero_at_bottom
