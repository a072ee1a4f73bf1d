"""``belt-monitor report STORE --belt ID [--since DATE]``: regenerate a maintenance report."""
from __future__ import annotations

import sys
from pathlib import Path

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help=COMMANDS["report"].help,
        description="Re-runs detection over everything the store holds for the belt (the same results as the "
        "runs that wrote it) and writes the self-contained maintenance report.",
    )
    p.add_argument("store", metavar="STORE", type=Path)
    p.add_argument("--belt", required=True, metavar="ID")
    p.add_argument("--since", metavar="DATE", help="show from this date (ISO-8601; default: everything)")
    p.add_argument("--out", type=Path, metavar="FILE.html", help="default: report-<belt>.html here")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from pipelines.fleet import belt_report

    out = args.out or Path(f"report-{args.belt}.html")
    path = belt_report(args.store, args.belt, since=args.since, out=out)
    print(f"report: {path.resolve()}", file=sys.stderr)
    return 0
