"""Command line: ``belt-monitor`` (also ``python -m monitor``, which finds this through the entry point).

Each subcommand lives in a module of :mod:`pipelines.commands` that defines
``register(subparsers)``; the parser it adds carries ``func(args) -> int``. Only the module of
the command being run is imported (:data:`pipelines.commands.COMMANDS` lists the others with
their help), so that ``belt-monitor --help`` and the start of every command stay fast.

Exit status (docs/contract.md): 0 success; 2 usage error; 3 input data that cannot be used (one
line on stderr, no traceback); 1 anything else.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from monitor.errors import ConfigError, InputDataError, MonitorError
from pipelines.commands import COMMANDS

EXIT_FAILURE, EXIT_USAGE, EXIT_BAD_INPUT = 1, 2, 3


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser: every subcommand listed, ``command``'s (when given) with all its options."""
    parser = argparse.ArgumentParser(
        prog="belt-monitor",
        description="Condition monitoring of steel-cord rubber conveyor belts.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of unexpected errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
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
    parser = build_parser(_command(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputDataError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ConfigError as exc:
        print(f"belt-monitor: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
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


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
