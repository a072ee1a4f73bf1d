"""``belt-monitor status STORE``: the fleet at a glance."""
from __future__ import annotations

from pathlib import Path

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "status",
        help=COMMANDS["status"].help,
        description="The fleet at a glance, from a job's results store.",
    )
    p.add_argument("store", metavar="STORE", type=Path)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import json

    from pipelines.fleet import fleet_status, format_status

    rows = fleet_status(args.store)
    print(json.dumps(rows, indent=1) if args.json else format_status(rows))
    return 0
