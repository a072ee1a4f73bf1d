"""One module per ``belt-monitor`` subcommand, each defining ``register(subparsers)``.

:data:`COMMANDS` names them with their one-line help, so that the command line lists them
without importing any (``belt-monitor --help`` stays fast); only the module of the command
being run is imported, and it imports what it needs when it runs.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import NamedTuple

__all__ = ["Command", "COMMANDS", "output_directory", "output_file", "non_negative", "positive",
           "positive_int"]


class Command(NamedTuple):
    """A subcommand: the module (in :mod:`pipelines.commands`) defining it, and its one-line help."""

    module: str
    help: str


#: Every subcommand, in the order ``belt-monitor --help`` lists them.
COMMANDS: dict[str, Command] = {
    "identify": Command("pipelines.commands.identify", "identify moduli and damping of a lab test (CSV)"),
    "simulate": Command(
        "pipelines.commands.simulate",
        "simulate a scenario: an MCAP recording and its truth (<stem>.truth.parquet)",
    ),
    "replay": Command(
        "pipelines.commands.replay",
        "replay MCAP recordings: windows.parquet, rejects.parquet, summary.json, results.mcap",
    ),
    "baseline": Command("pipelines.commands.baseline", "learn a belt's own baseline from healthy commissioning data"),
    "discover": Command("pipelines.commands.discover", "find the effects the model lacks (recording or sweep CSV)"),
    "reproduce-paper": Command(
        "pipelines.commands.reproduce_paper",
        "recompute the paper's checkable numbers (paper.json + report.html)",
    ),
    "job": Command("pipelines.commands.job", "scheduled monitoring: process new recordings into the results store"),
    "status": Command(
        "pipelines.commands.status",
        "per belt: last data, risk, alert level, data quality (from a results store)",
    ),
    "report": Command("pipelines.commands.report", "the fleet page, or one belt's maintenance report, from a results store"),
    "store": Command("pipelines.commands.store", "look after a results store: verify it, repair it, compact its partitions"),
}


# -- argument types: a bad value is a usage error (exit status 2, one line) ----------------------

def output_directory(text: str) -> Path:
    """A directory to write into: created if missing, but not an existing file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory")
    return path


def output_file(text: str) -> Path:
    """A file to write: not an existing directory."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory; name the file to write")
    return path


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def positive(text: str) -> float:
    """A finite number above zero."""
    value = _number(text)
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number above 0, got {text}")
    return value


def non_negative(text: str) -> float:
    """A finite number at or above zero."""
    value = _number(text)
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number of at least 0, got {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number above zero."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text}")
    return value
