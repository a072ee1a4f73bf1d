"""The discovery report as text: units, the spectrum as a plot, no empty or duplicated parts,
legends outside the data, a channel skew in words an instrument engineer can act on."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from monitor.datasets.discovery import simulate_recording
from monitor.discovery import Discovery
from monitor.iotools.discovery import load_sweep_csv
from monitor.reports.discovery import _legend_above, report_html
from monitor.reports.html import new_figure
from tests.helpers import DMA_SWEEP


@pytest.fixture(scope="module")
def sweep_page():
    record = load_sweep_csv(DMA_SWEEP)
    result = Discovery().fit(record)
    return result, report_html(result, record)


@pytest.fixture(scope="module")
def recording_page():
    case = simulate_recording({"channel_time_skew": 0.04}, noise_N=15.0, seed=7)
    result = Discovery().fit(case.record)
    return result, report_html(result, case.record)


def _text(page: str) -> str:
    page = re.sub(r"<svg.*?</svg>", " ", page, flags=re.S)
    page = re.sub(r"<style.*?</style>", " ", page, flags=re.S)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", page))


def _summary_rows(page: str) -> list[str]:
    summary = page[page.index("<h2>Summary</h2>"):page.index("</table>", page.index("<h2>Summary</h2>"))]
    return re.findall(r"<tr><td>([^<]*)</td>", summary)


def test_the_gap_is_in_percent_for_a_sweep_and_newton_for_a_recording(sweep_page, recording_page):
    sweep, page = sweep_page
    assert sweep.gap_metric["unit"] == "fraction"
    assert "fraction;" not in page and "x100" not in page
    assert "in %:" in _text(page)
    assert f"{100 * sweep.gap_before:.2f} % before" in _text(page)
    assert "in N:" in _text(recording_page[1])


def test_the_spectrum_is_plotted_not_tabulated(sweep_page):
    result, page = sweep_page
    assert "frequency_dependence" in result.effects
    n_branches = sum(1 for p in result.model.parameters if p.name.startswith("branch_") and p.name != "branch_MPa")
    assert n_branches > 20
    assert "<h2>Relaxation spectrum</h2>" in page
    section = page[page.index("<h2>Relaxation spectrum</h2>"):page.index("<h2>", page.index("<h2>Relaxation spectrum</h2>") + 5)]
    assert "<svg" in section and "relaxation time" in section and "(log scale)" in section
    # every branch is drawn as a point of the final spectrum: none sits in a table
    assert not re.search(r"<td>branch_[0-9]", page)
    for table in re.findall(r"<table.*?</table>", page, flags=re.S):
        assert table.count("<tr>") <= 45, "a table longer than the page needs"


def test_the_summary_has_no_duplicate_rows(sweep_page, recording_page):
    for result, page in (sweep_page, recording_page):
        labels = _summary_rows(page)
        assert len(labels) == len(set(labels)), labels
        summary = page[page.index("<h2>Summary</h2>"):page.index("<h2>", page.index("<h2>Summary</h2>") + 5)]
        assert summary.count(", ".join(result.effects)) == 1


def test_no_heading_without_content_and_no_blank_table_headers(sweep_page, recording_page):
    for _, page in (sweep_page, recording_page):
        body = re.sub(r"<style.*?</style>", "", page, flags=re.S)
        assert not re.search(r"<h3[^>]*>[^<]*</h3>\s*(<h[23]|</body>)", body)  # a subsection with nothing in it
        assert not re.search(r"<h2[^>]*>[^<]*</h2>\s*(<h2|</body>)", body)  # a section with nothing in it
        for head in re.findall(r"<thead>(.*?)</thead>", body, flags=re.S):
            cells = re.findall(r"<th[^>]*>(.*?)</th>", head)
            assert all(c.strip() for c in cells), cells


def test_a_skew_is_shown_in_its_unit_with_what_to_check(sweep_page, recording_page):
    sweep, page = sweep_page
    skew = next(p for p in sweep.steps[-1].parameters if p["name"] == "skew_s")
    assert abs(skew["value"]) < 1e-3
    text = _text(page)
    assert f"{skew['value'] * 1e6:.4g} µs" in text
    assert not re.search(r"-?\d\.\d+e-0[4-6] s\b", text)
    assert "anti-aliasing filters" in text and "sample clocks" in text
    assert "before the displacement" in text  # a negative skew: the force leads
    rec_text = _text(recording_page[1])
    assert re.search(r"\b4\d\.\d+ ms\b", rec_text) and "after the displacement" in rec_text


def test_the_report_says_how_the_data_were_sampled_and_how_to_use_the_model(recording_page, sweep_page):
    result, page = recording_page
    text = _text(page)
    assert "sampled at 10 Hz" in text  # the generator's rate, not a load frequency
    assert "simulate --model" in text and "discover --model" in text
    assert "simulate --model takes models of recordings only" in _text(sweep_page[1])


def test_legends_sit_outside_the_axes(sweep_page, recording_page):
    """Every matplotlib legend of the report is the figure's, not one drawn inside an axes."""
    for _, page in (sweep_page, recording_page):
        svgs = re.findall(r"<svg xmlns.*?</svg>", page, flags=re.S)
        assert svgs
        for svg in svgs:
            root = ET.fromstring(svg)
            for parent in root.iter():
                for child in parent:
                    if child.get("id", "").startswith("legend_"):
                        assert not parent.get("id", "").startswith("axes_"), "a legend drawn over the data"


def test_the_legend_helper_does_not_overlap_the_axes():
    fig, axes = new_figure(1, 2, size=(6, 3))
    for ax in axes:
        ax.plot(np.arange(10), np.arange(10), label="a line")
        ax.plot(np.arange(10), np.arange(10)[::-1], label="another")
    _legend_above(fig, axes)
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    assert len(fig.legends[0].get_texts()) == 2  # each label once
    for ax in axes:
        assert not legend.overlaps(ax.get_window_extent())


def test_each_step_says_what_tells_it_from_its_rival(sweep_page, recording_page):
    result, page = sweep_page
    text = _text(page)
    for step in result.steps:
        assert f"Against its nearest rival , {step.rival['effect']}" in text
    assert "Phase against frequency" in page and "the fitted skew, 2πfτ" in page
    steps = page[page.index("<h2>Steps</h2>"):page.index("</table>", page.index("<h2>Steps</h2>"))]
    assert steps.count("<tr>") == len(result.steps) + 1  # the path: one row per step
    rec_text = _text(recording_page[1])
    assert "frequency_dependence in its place" in recording_page[1] and "Against its nearest rival" in rec_text
