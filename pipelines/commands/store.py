"""``belt-monitor store compact STORE``: merge the small files of a results store's partitions."""
from __future__ import annotations

import sys
from pathlib import Path

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "store",
        help=COMMANDS["store"].help,
        description="Look after a job's results store (layout: docs/contract.md, 'Results store of a job').",
    )
    sub = p.add_subparsers(dest="store_command", metavar="ACTION")
    sub.required = True
    compact = sub.add_parser(
        "compact",
        help="merge the part files of each partition (a belt's month, a belt's alerts) into a few large files",
        description="Merge the files of every partition holding at least --min-files of them into as few files "
        "as --max-file-mb allows, one staged commit per partition: a kill at any instant leaves each partition as "
        "it was or compacted, and readers see the same rows before, during and after. Takes the store's lock "
        "(a running job makes it exit with a message).",
    )
    compact.add_argument("store", metavar="STORE", type=Path)
    compact.add_argument("--min-files", type=int, default=2, metavar="N",
                         help="compact partitions holding at least N files (default 2)")
    compact.add_argument("--max-file-mb", type=float, default=512.0, metavar="MB",
                         help="rows per compacted file, MiB in memory (default 512)")
    compact.add_argument("--belt", action="append", metavar="ID", help="only this belt (repeatable)")
    compact.add_argument("--quiet", action="store_true", help="no summary on stderr")
    compact.set_defaults(func=_compact)


def _compact(args) -> int:
    from monitor.errors import ConfigError
    from monitor.store import ResultsStore

    if args.min_files < 2:
        raise ConfigError("--min-files must be 2 or more")
    if args.max_file_mb <= 0:
        raise ConfigError("--max-file-mb must be positive")
    store = ResultsStore(args.store).require()
    with store.lock("belt-monitor store compact"):
        recovered = store.recover()
        report = store.compact(args.min_files, belts=set(args.belt) if args.belt else None,
                               max_file_bytes=int(args.max_file_mb * 2**20))
    if not args.quiet:
        for line in recovered:
            print(f"recovery: {line}", file=sys.stderr)
        print(report.line(), file=sys.stderr)
    return 0
