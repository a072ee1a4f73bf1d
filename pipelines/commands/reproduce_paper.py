"""``belt-monitor reproduce-paper --out DIR``: the paper's checkable numbers, recomputed."""
from __future__ import annotations

import sys

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce-paper",
        help=COMMANDS["reproduce-paper"].help,
        description="Round trip of section 4, errata of eqs. 4.6 and 4.8, refits of Tables 1, 3, 4, "
        "the Table 2 forecast and the identifiability analysis, with plots.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=run)


def run(args) -> int:
    from monitor.physics.reproduction import reproduce
    from monitor.reports.paper import write_paper_report

    paths = write_paper_report(reproduce(), args.out)
    print(f"wrote {paths['json']} and {paths['report']}", file=sys.stderr)
    return 0
