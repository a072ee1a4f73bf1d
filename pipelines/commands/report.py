"""``belt-monitor report STORE (--belt ID | --out DIR) [--since DATE]``: a belt's maintenance report, or the fleet page."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipelines.commands import COMMANDS
from pipelines.commands.status import add_stale_after


def date(text: str) -> str:
    """An ISO-8601 date or time (returned as given)."""
    import pandas as pd

    try:
        pd.Timestamp(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a date: {text!r} (ISO-8601, e.g. 2024-03-01)") from None
    return text


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help=COMMANDS["report"].help,
        description="From the evidence bins and alerts a job's runs committed: with --belt, that belt's "
        "self-contained maintenance report; without it, the fleet page DIR/index.html (one row per belt: level, "
        "cause, last data and whether it is stale, stiffness trend, open alerts, baseline) and each belt's "
        "report beside it, DIR/<belt>.html.",
    )
    p.add_argument("store", metavar="STORE", type=Path)
    p.add_argument("--belt", metavar="ID", help="one belt's report (default: the fleet page and every belt's)")
    p.add_argument("--since", metavar="DATE", type=date,
                   help="show from this date (ISO-8601; default: everything with --belt, else the last 30 days "
                   "of each belt's data)")
    p.add_argument("--out", type=Path, metavar="FILE.html|DIR",
                   help="with --belt the report's file (default: report-<belt>.html here), else the directory")
    add_stale_after(p)
    p.set_defaults(func=_run, parser=p)


def _run(args) -> int:
    from pipelines.commands import output_directory, output_file
    from pipelines.fleet import STALE_AFTER, belt_report, fleet_report

    try:
        if args.belt is not None:
            if args.stale_after is not None:
                args.parser.error("--stale-after is for the fleet page (without --belt)")
            out = output_file(str(args.out or f"report-{args.belt}.html"))
        elif args.out is None:
            args.parser.error("the fleet page needs --out DIR (or give --belt ID for one belt's report)")
        else:
            out = output_directory(str(args.out))
    except argparse.ArgumentTypeError as exc:
        args.parser.error(f"argument --out: {exc}")
    if args.belt is not None:
        path = belt_report(args.store, args.belt, since=args.since, out=out)
    else:
        path = fleet_report(args.store, out, since=args.since, stale_after=args.stale_after or STALE_AFTER)
    print(f"report: {path.resolve()}", file=sys.stderr)
    return 0
