"""The paper report's tables and figures: no empty headings, no repeated rows, legends off the data."""
import re

import pytest

from monitor.physics.reproduction import reproduce
from monitor.reports.paper import write_paper_report


@pytest.fixture(scope="module")
def results():
    return reproduce()


@pytest.fixture(scope="module")
def page(results, tmp_path_factory):
    paths = write_paper_report(results, tmp_path_factory.mktemp("paper"))
    return paths["report"].read_text(encoding="utf-8")


def tables(text: str) -> list[str]:
    return re.findall(r"<table[^>]*>.*?</table>", text, flags=re.S)


def rows(table: str, tag: str) -> list[tuple[str, ...]]:
    return [tuple(re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(rf"<{tag}[^>]*>(.*?)</{tag}>", row))
            for row in re.findall(r"<tr>(.*?)</tr>", table)]


def test_every_table_has_named_columns_and_no_repeated_row(page):
    assert len(tables(page)) >= 8
    for table in tables(page):
        heads = [r for r in rows(table, "th") if r]
        assert heads and all(all(h for h in head) for head in heads), f"an empty heading in {table[:120]}"
        body = [r for r in rows(table, "td") if r]
        values = [r[1:] for r in body]
        assert len(set(body)) == len(body), f"a repeated row in {table[:120]}"
        assert len(set(values)) == len(values), f"two rows with the same numbers in {table[:160]}"


def test_the_table2_errors_say_printed_and_recomputed_apart(page):
    t2 = next(t for t in tables(page) if "Table 2, M = 1.45 mm" in t)
    body = {r[0]: r[1:] for r in rows(t2, "td") if r}
    assert body["relative error of the printed forecast [%], as printed (recomputed)"][0] == "3.76 (3.755)"
    assert body["relative error of the recomputed eq. 5.1 forecast [%]"][0] == "3.754"


def test_legends_sit_above_the_plots(page):
    # the identifiability chart is drawn here: its legend is HTML, above the SVG
    figure = page[page.index("<figure class='chart'><figcaption>Single windows"):]
    figure = figure[:figure.index("</figure>")]
    assert figure.index("<ul class='legend'>") < figure.index("<svg")
    assert figure.count("<li>") == 6 and "joint fit of 50 windows" in figure
    assert "relative standard error [%] (log scale)" in figure and "loading frequency f [Hz]" in figure
    assert page.count("<svg") == 3


def test_matplotlib_legends_are_above_every_axes(results, monkeypatch):
    from monitor.reports import paper

    figures = []
    monkeypatch.setattr(paper, "figure_svg", lambda fig, **kwargs: figures.append(fig) or "<svg></svg>")
    paper._body(results)
    assert len(figures) == 2
    for fig in figures:
        assert all(ax.get_legend() is None for ax in fig.axes)  # no legend inside a plot
        assert len(fig.legends) == 1
        fig.canvas.draw()
        legend = fig.legends[0].get_window_extent()
        assert all(legend.y0 >= ax.get_window_extent().y1 - 1 for ax in fig.axes)
