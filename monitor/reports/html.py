"""Small helpers shared by the HTML reports: one page style, tables, matplotlib figures as inline SVG.

The page (:func:`html_page`) is self-contained (no script, no external resource) and built for
a desktop screen and a phone alike: a viewport tag, tables that scroll inside their own
container (:func:`html_table`) instead of widening the page, text cells left-aligned and numbers
right-aligned, dates that do not wrap, and the narrow-screen sizes of the SVG charts of
:mod:`monitor.reports.svgchart` (classes ``tk``, ``pl``, ``alt``).

matplotlib is imported inside the functions (reports are optional at import time) and
always with the non-interactive Agg backend.
"""
from __future__ import annotations

import html
import io
import re

from monitor.reports.svgchart import NARROW_FONT

__all__ = ["Markup", "new_figure", "figure_svg", "html_table", "html_page", "looks_numeric", "looks_like_date"]


class Markup(str):
    """Text that is already HTML: :func:`html_table` inserts it as it is (everything else is escaped)."""


def new_figure(nrows: int = 1, ncols: int = 1, size=(7.0, 3.2), **kwargs):
    """A matplotlib figure and axes, Agg backend, constrained layout."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=size, layout="constrained", **kwargs)


def figure_svg(fig, min_width_px: int = 560) -> str:
    """The figure as an inline ``<svg>`` element (no external resources); closes it.

    It is wrapped in a container that scrolls sideways on a screen narrower than
    ``min_width_px``, so that a figure of several axes stays legible on a phone instead of
    shrinking to unreadable type.
    """
    import matplotlib.pyplot as plt

    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})  # reproducible output
    plt.close(fig)
    text = buf.getvalue()
    svg = text[text.index("<svg"):]
    return f"<div class='figure-wrap'><div style='min-width:{min_width_px}px'>{svg}</div></div>"


_NUMBER = re.compile(r"^[−+\-–]?(\d[\d,]*\.?\d*|\.\d+)(e[+\-−]?\d+)?(\s*(±|\+/-)\s*[\d.]+(e[+\-−]?\d+)?)?"
                     r"\s*(%|[A-Za-zµ°·/²]{1,8}(/[A-Za-z]+)?)?(\s*\([^)]{0,24}\))?$")
_TAG = re.compile(r"<[^>]+>")
_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}([ T]\d{2}:\d{2}(:\d{2})?(\.\d+)?Z?)?")


def looks_numeric(text) -> bool:
    """Whether a cell reads as a number (optionally ``± uncertainty``, a unit, a short note)."""
    return bool(_NUMBER.match(str(text).strip()))


def looks_like_date(text) -> bool:
    """Whether a cell starts with an ISO date (``2024-03-01``, optionally with a time)."""
    return bool(_DATE.match(str(text).strip()))


def _blank(cell) -> bool:
    return str(cell).strip() in ("", "-", "–", "—", "n/a")


def html_table(header, rows, numeric=None, nowrap=None, cls: str | None = None, stack: bool = False) -> str:
    """An HTML table inside a container that scrolls sideways when the table is wider than the page.

    Parameters
    ----------
    header : sequence of str
        Column headings; a header of empty headings is left out (no empty header row).
    rows : sequence of sequences
        Cells: text (escaped) or :class:`Markup` (inserted as it is).
    numeric : sequence of bool, optional
        Per column: right-aligned numbers (True) or left-aligned text (False). By default a
        column is numeric when every cell that is not blank reads as a number
        (:func:`looks_numeric`).
    nowrap : sequence of bool, optional
        Per column: never wrap. By default a column whose cells are dates
        (:func:`looks_like_date`) does not wrap.
    cls : str, optional
        CSS class of the table.
    stack : bool
        On a narrow screen, show each row as a card of labelled cells instead of a table
        that scrolls sideways (for a few rows of long cells).
    """
    rows = [list(row) for row in rows]
    width = max([len(header)] + [len(row) for row in rows]) if (header or rows) else 0
    columns = [[row[j] for row in rows if j < len(row) and not _blank(row[j])] for j in range(width)]
    if numeric is None:
        numeric = [bool(col) and all(not isinstance(c, Markup) and looks_numeric(c) for c in col) for col in columns]
    if nowrap is None:
        nowrap = [bool(col) and all(looks_like_date(c) for c in col) for col in columns]
    numeric, nowrap = list(numeric) + [False] * width, list(nowrap) + [False] * width
    long = [any(len(_TAG.sub("", str(c))) > 60 for c in col) and not numeric[j] for j, col in enumerate(columns)]

    labels = [html.escape(_TAG.sub("", str(h)), quote=True) for h in header] + [""] * width

    def attrs(j: int, head: bool = False) -> str:
        names = (["num"] if numeric[j] else []) + (["nowrap"] if nowrap[j] and not head else []) + (
            ["long"] if long[j] else [])
        label = f" data-label='{labels[j]}'" if stack and not head else ""
        return (f" class='{' '.join(names)}'" if names else "") + label

    def cell(c) -> str:
        return str(c) if isinstance(c, Markup) else html.escape(str(c))

    head = ""
    if any(str(h).strip() for h in header):
        head = "<thead><tr>" + "".join(f"<th{attrs(j, True)}>{cell(h)}</th>" for j, h in enumerate(header)) + "</tr></thead>"
    body = "".join("<tr>" + "".join(f"<td{attrs(j)}>{cell(c)}</td>" for j, c in enumerate(row)) + "</tr>" for row in rows)
    classes = " ".join(([cls] if cls else []) + (["stack"] if stack else []))
    table_cls = f" class='{html.escape(classes)}'" if classes else ""
    return f"<div class='table-wrap'><table{table_cls}>{head}<tbody>{body}</tbody></table></div>"


_STYLE = """
*,*::before,*::after{box-sizing:border-box}
html{-webkit-text-size-adjust:100%;text-size-adjust:100%}
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1080px;margin:1em auto;padding:0 14px;
color:#222;line-height:1.4;overflow-wrap:break-word}
h1{font-size:1.55em;margin:.3em 0 .2em}h2{font-size:1.25em;margin-top:1.5em;border-bottom:1px solid #ddd}
h3{font-size:1.08em;margin:1.2em 0 .4em}
.table-wrap{overflow-x:auto;max-width:100%;margin:.6em 0}
table{border-collapse:collapse;font-size:.92em}
td,th{border:1px solid #ccc;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.num,th.num{text-align:right;font-variant-numeric:tabular-nums}.nowrap{white-space:nowrap}
.ok{color:#1a7f37;font-weight:600}.bad{color:#b42318;font-weight:600}.note{color:#555;font-size:.92em}
.lead{color:#555;font-size:.9em;margin:0 0 .8em}
.verdict{border:1px solid #ddd;border-left:8px solid #888;border-radius:4px;padding:.5em .9em;margin:.6em 0;background:#fafafa}
.verdict .headline{font-size:1.4em;font-weight:700;margin:.1em 0 .25em}.verdict .action{font-weight:600;margin:.2em 0 .4em}
.verdict ul{margin:.3em 0;padding-left:1.2em}.verdict p{margin:.3em 0}
.level-ok{border-left-color:#1a7f37}.level-ok .headline{color:#1a7f37}
.level-watch{border-left-color:#c9a100}.level-watch .headline{color:#8a6d00}
.level-warning{border-left-color:#f08c2e}.level-warning .headline{color:#b35c00}
.level-alarm{border-left-color:#d93025}.level-alarm .headline{color:#b42318}
.level-none{border-left-color:#888}.level-none .headline{color:#444}
.lost{color:#b42318;font-weight:600}
figure{margin:1em 0}figure.chart figcaption{font-weight:600}
.caption{color:#555;font-size:.88em;margin:.2em 0 0}
ul.legend{list-style:none;padding:0;margin:.3em 0;display:flex;flex-wrap:wrap;gap:.15em 1.1em;font-size:.85em}
.key{display:inline-block;width:18px;height:10px;margin-right:.4em;vertical-align:middle}
.key-line{height:0}.key-dot{width:8px;height:8px;border-radius:50%;margin:0 5px 0 5px}
svg{max-width:100%;height:auto}svg.chart{display:block;width:100%}
.figure-wrap{overflow-x:auto;max-width:100%}pre{overflow-x:auto;max-width:100%;background:#f6f6f6;padding:.5em}
.digest{word-break:break-all}td.long{min-width:15em}
details{margin:.4em 0}dl.reasons dd{margin:0 0 .5em 1.2em}ul.reasons li{margin:.2em 0}summary{cursor:pointer}
@media (max-width:600px){body{padding:0 8px}
svg.chart .tk,svg.chart .pl{font-size:__NARROW__px}svg.chart .alt{display:none}
table.stack thead{display:none}table.stack,table.stack tbody,table.stack tr,table.stack td{display:block;width:100%}
table.stack tr{border:1px solid #ccc;margin:0 0 .7em}
table.stack td{border:none;border-bottom:1px solid #eee;text-align:left;min-width:0}
table.stack td::before{content:attr(data-label);display:block;font-size:.8em;color:#555;font-weight:600}}
""".replace("__NARROW__", str(NARROW_FONT))


def html_page(title: str, body: str) -> str:
    """A complete, self-contained HTML document (with a viewport tag for phones)."""
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body><h1>{html.escape(title)}</h1>{body}</body></html>"
    )
