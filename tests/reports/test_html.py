"""Page and table helpers: a page for phones and desktops, tables aligned by what their columns hold."""
import re

from monitor.reports.html import Markup, html_page, html_table, looks_like_date, looks_numeric


def cells(table: str, tag: str = "td") -> list[str]:
    return re.findall(rf"<{tag}( class='[^']*')?>", table)


def test_the_page_has_a_viewport_and_no_external_resource():
    page = html_page("T <x>", "<p>body</p>")
    assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in page
    assert "<title>T &lt;x&gt;</title>" in page and "<h1>T &lt;x&gt;</h1>" in page
    assert "<script" not in page and "<link" not in page and "@import" not in page
    # narrow screens: larger chart type, every other time tick hidden
    media = page[page.index("@media (max-width:600px)"):]
    assert "svg.chart .tk,svg.chart .pl{font-size:18px}" in media and "svg.chart .alt{display:none}" in media


def test_text_left_numbers_right_dates_unwrapped_and_the_table_scrolls_alone():
    table = html_table(["belt", "windows", "share", "when", "why"],
                       [["b1", "726", "7.0 %", "2024-03-05 18:03", "a long sentence " * 6],
                        ["b2", "1,204", "-0.252 ± 0.017 %", "2024-03-06 00:00", "short"]])
    assert table.startswith("<div class='table-wrap'><table>") and table.endswith("</table></div>")
    head = re.findall(r"<th( class='[^']*')?>([^<]*)</th>", table)
    assert [c for c, _ in head] == ["", " class='num'", " class='num'", "", " class='long'"]  # headings wrap
    first_row = cells(table)[:5]
    assert first_row == ["", " class='num'", " class='num'", " class='nowrap'", " class='long'"]


def test_flags_override_the_guess_and_markup_is_kept():
    table = html_table(["code", "n"], [[Markup("<code>x</code>"), "3"]], numeric=[False, False], nowrap=[True, False])
    assert "<td class='nowrap'><code>x</code></td><td>3</td>" in table
    assert "&lt;b&gt;" in html_table(["a"], [["<b>"]])


def test_a_header_of_empty_headings_is_left_out():
    table = html_table(["", ""], [["input", "file.csv"]])
    assert "<thead>" not in table and "<th" not in table and "<td>input</td>" in table


def test_what_reads_as_a_number_or_a_date():
    for text in ("726", "-0.252 ± 0.017 %", "+3.73 ± 0.75 %", "1.2e-05", "752.7 KiB", "0.1 h", "1,204", "3.76 (3.755)",
                 "168.1 h"):
        assert looks_numeric(text), text
    for text in ("b1", "storage_not_above_relaxed", "a long sentence", "Table 1 / eq. 5.1", "2024-03-05 18:03"):
        assert not looks_numeric(text), text
    assert looks_like_date("2024-03-05 18:03") and looks_like_date("2024-03-05T18:03:00Z")
    assert not looks_like_date("726")


def test_a_stacked_table_labels_its_cells_for_narrow_screens():
    table = html_table(["level, cause", "raised (UTC)"], [["alarm", "2024-03-05 18:03"]], stack=True)
    assert "<table class='stack'>" in table
    assert "<td data-label='level, cause'>alarm</td>" in table
    assert "<td class='nowrap' data-label='raised (UTC)'>2024-03-05 18:03</td>" in table
    page = html_page("t", table)
    media = page[page.index("@media (max-width:600px)"):]
    assert "table.stack thead{display:none}" in media and "content:attr(data-label)" in media
