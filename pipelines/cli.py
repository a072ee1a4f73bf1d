"""Command line: ``belt-monitor`` (also ``python -m monitor``, which finds this through the entry point).

Each subcommand lives in a module of :mod:`pipelines.commands` that defines
``register(subparsers)``; the parser it adds carries ``func(args) -> int``. Only the module of
the command being run is imported (:data:`pipelines.commands.COMMANDS` lists the others with
their help), so that ``belt-monitor --help`` and the start of every command stay fast.

Exit status (docs/contract.md): 0 success; 2 usage error (an unknown option, a bad option value,
an output path that is a file; options are never abbreviated); 3 input data that cannot be used;
1 anything else. Every error is one line on stderr, no traceback (``--debug`` shows it).
"""
from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from monitor.errors import ConfigError, InputDataError, JobLockedError, MonitorError
from pipelines.commands import COMMANDS

EXIT_FAILURE, EXIT_USAGE, EXIT_BAD_INPUT = 1, 2, 3
#: Another run holds the results store: try again later (``EX_TEMPFAIL`` of sysexits.h, which
#: schedulers and mail systems read as "retry", not as a failure).
EXIT_BUSY = 75


class _Parser(argparse.ArgumentParser):
    """A parser that takes no abbreviations of options and reports a usage error in one line.

    ``--baselin`` is an error, not ``--baseline``; the error names the (sub)command whose
    option it was, and its ``--help``; exit status 2.
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.subcommands: argparse._SubParsersAction | None = None

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser: every subcommand listed, ``command``'s (when given) with all its options."""
    from monitor import __version__

    parser = _Parser(
        prog="belt-monitor",
        description="Condition monitoring of steel-cord rubber conveyor belts.",
    )
    parser.add_argument("--version", action="version", version=f"belt-monitor {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of unexpected errors")
    sub = parser.subcommands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, entry in COMMANDS.items():
        if name == command:
            importlib.import_module(entry.module).register(sub)
        else:
            sub.add_parser(name, help=entry.help)
    return parser


def _command(argv: list[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not an option), if any."""
    return next((word for word in argv if not word.startswith("-")), None)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = _command(argv)
    parser = build_parser(command)
    try:
        args, unknown = parser.parse_known_args(argv)
    except Exception as exc:  # noqa: BLE001 - an option's converter failed other than argparse expects
        print(f"belt-monitor: error: a value of the command line cannot be used: {type(exc).__name__}: "
              f"{_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    if unknown:  # reported by the subcommand's parser, which names its own usage
        owner = parser.subcommands.choices.get(args.command, parser)
        owner.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        with warnings.catch_warnings():
            if not args.debug:  # numerical warnings of rejected windows are not the user's; errors are one line
                warnings.simplefilter("ignore")
            return int(args.func(args) or 0)
    except InputDataError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ConfigError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except JobLockedError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BUSY
    except MonitorError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILURE
    except BrokenPipeError:  # output piped into a program that stopped reading (e.g. head)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("belt-monitor: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the last line of defence of a CLI
        if args.debug:
            raise
        print(f"belt-monitor: unexpected error: {type(exc).__name__}: {_one_line(exc)} (rerun with --debug for the traceback)", file=sys.stderr)
        return EXIT_FAILURE


#: Longest error message printed (a message quoting a whole damaged field is cut).
MAX_MESSAGE_CHARS = 400


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= MAX_MESSAGE_CHARS else text[: MAX_MESSAGE_CHARS - 20] + f"... ({len(text)} chars)"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
