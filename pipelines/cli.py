"""Command line: ``belt-monitor`` (also ``python -m monitor``, which finds this through the entry point).

Each subcommand lives in a module of :mod:`pipelines.commands` that defines
``register(subparsers)``; the parser it adds carries ``func(args) -> int``.

Exit status (docs/contract.md): 0 success; 2 usage error; 3 input data that cannot be used (one
line on stderr, no traceback); 1 anything else.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from monitor.errors import ConfigError, InputDataError, MonitorError

EXIT_FAILURE, EXIT_USAGE, EXIT_BAD_INPUT = 1, 2, 3


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand of :mod:`pipelines.commands`."""
    import pipelines.commands as commands

    parser = argparse.ArgumentParser(
        prog="belt-monitor",
        description="Condition monitoring of steel-cord rubber conveyor belts.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of unexpected errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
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
