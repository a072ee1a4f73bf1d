"""``belt-monitor status STORE [--stale-after D]``: the fleet at a glance, relative to now."""
from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.commands import COMMANDS


def duration(text: str):
    """A duration above zero (``6h``, ``2d``, ``90min``) as a :class:`datetime.timedelta`."""
    from datetime import timedelta

    from monitor.datasets.parsing import parse_duration
    from monitor.errors import ConfigError

    try:
        seconds = parse_duration(text, "duration")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("duration: ")) from None
    if seconds <= 0:
        raise argparse.ArgumentTypeError(f"expected a duration above 0, got {text}")
    return timedelta(seconds=seconds)


def add_stale_after(parser) -> None:
    """The ``--stale-after`` option (default 24 h)."""
    parser.add_argument("--stale-after", type=duration, metavar="D", default=None,
                        help="a belt without data for longer than this is stale (e.g. 6h, 2d; default 24h)")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "status",
        help=COMMANDS["status"].help,
        description="The fleet at a glance, from a job's results store: per belt the end of its last window "
        "(accepted or rejected) and whether that is older than --stale-after, level, cause, risk, baseline "
        "(own, self-commissioned or paper), windows and rejects of the 24 h before now, open alerts.",
    )
    p.add_argument("store", metavar="STORE", type=Path)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_stale_after(p)
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json

    from pipelines import fleet

    now, stale_after = fleet.utc_now(), args.stale_after or fleet.STALE_AFTER
    rows = fleet.fleet_status(args.store, now=now, stale_after=stale_after)
    print(json.dumps(rows, indent=1) if args.json else fleet.format_status(rows, now, stale_after))
    return 0
