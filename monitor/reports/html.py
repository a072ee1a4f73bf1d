"""Small helpers shared by the HTML reports: figures as inline SVG, escaped tables.

matplotlib is imported inside the functions (reports are optional at import time) and
always with the non-interactive Agg backend.
"""
from __future__ import annotations

import html
import io

__all__ = ["new_figure", "figure_svg", "html_table", "html_page"]


def new_figure(nrows: int = 1, ncols: int = 1, size=(7.0, 3.2), **kwargs):
    """A matplotlib figure and axes, Agg backend, constrained layout."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=size, layout="constrained", **kwargs)


def figure_svg(fig) -> str:
    """The figure as an inline ``<svg>`` element (no external resources); closes it."""
    import matplotlib.pyplot as plt

    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})  # reproducible output
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg"):]


def html_table(header, rows) -> str:
    """An HTML table; cells are escaped text."""
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_STYLE = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}td,th{border:1px solid #ccc;padding:.25em .55em;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}
.ok{color:#1a7f37;font-weight:600}.bad{color:#b42318;font-weight:600}.note{color:#555;font-size:.92em}
svg{max-width:100%;height:auto}
"""


def html_page(title: str, body: str) -> str:
    """A complete, self-contained HTML document."""
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body><h1>{html.escape(title)}</h1>{body}</body></html>"
    )
