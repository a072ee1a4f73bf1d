"""``belt-monitor store compact STORE``: merge the small files of a results store's partitions;
``belt-monitor store verify STORE [--repair]``: check it, and repair what can be rebuilt."""
from __future__ import annotations

import sys
from pathlib import Path

from pipelines.commands import COMMANDS

#: Exit status of a command that could not write the results store (disk full, read-only, not the user's).
EXIT_UNWRITABLE = 4


def unwritable(exc) -> int:
    """Report a :class:`monitor.store.StoreWriteError` in one line; return :data:`EXIT_UNWRITABLE`."""
    from pipelines.cli import _one_line

    print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
    return EXIT_UNWRITABLE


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
    verify = sub.add_parser(
        "verify",
        help="check the store's files; --repair rebuilds what can be rebuilt from its parts",
        description="Check that every data file each partition lists exists, has its size and a readable Parquet "
        "footer (no rows are read), and that the head, outbox, ledger and belt states parse. One line per "
        "problem; status 0 when the store is sound, 3 when not. --repair (under the store's lock) removes "
        "damaged files, marks the input files whose rows were lost for processing again by the next run, "
        "rebuilds belt states, the head and the ledger summary, and says what was lost.",
    )
    verify.add_argument("store", metavar="STORE", type=Path)
    verify.add_argument("--repair", action="store_true", help="repair what can be repaired (takes the lock)")
    verify.set_defaults(func=_verify)


def _compact(args) -> int:
    from monitor.errors import ConfigError
    from monitor.store import ResultsStore, StoreWriteError

    if args.min_files < 2:
        raise ConfigError("--min-files must be 2 or more")
    if args.max_file_mb <= 0:
        raise ConfigError("--max-file-mb must be positive")
    store = ResultsStore(args.store).require()
    try:
        with store.lock("belt-monitor store compact"):
            recovered = store.recover()
            report = store.compact(args.min_files, belts=set(args.belt) if args.belt else None,
                                   max_file_bytes=int(args.max_file_mb * 2**20))
    except StoreWriteError as exc:
        return unwritable(exc)
    if not args.quiet:
        for line in recovered:
            print(f"recovery: {line}", file=sys.stderr)
        print(report.line(), file=sys.stderr)
    return 0


def _verify(args) -> int:
    from monitor.errors import InputDataError
    from monitor.store import ResultsStore, StoreWriteError

    store = ResultsStore(args.store)
    if args.store.exists() and not args.store.is_dir():
        raise InputDataError(f"{args.store}: a file, not a results store")
    report = store.verify()
    for line in report.lines():
        print(line)
    if not args.repair:
        return 0 if report.sound else 3
    try:
        with store.lock("belt-monitor store verify --repair"):
            done = store.repair()
            after = store.verify()
    except StoreWriteError as exc:
        return unwritable(exc)
    for line in done:
        print(f"repair: {line}")
    print("after repair: " + after.lines()[-1].split(": ", 1)[-1] if after.sound else
          "after repair, still: " + "; ".join(f.line() for f in after.problems)[:300])
    return 0 if after.sound else 3
