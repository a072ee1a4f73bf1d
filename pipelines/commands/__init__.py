"""One module per ``belt-monitor`` subcommand, each defining ``register(subparsers)``.

:data:`COMMANDS` names them with their one-line help, so that the command line lists them
without importing any (``belt-monitor --help`` stays fast); only the module of the command
being run is imported, and it imports what it needs when it runs.
"""
from __future__ import annotations

from typing import NamedTuple

__all__ = ["Command", "COMMANDS"]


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
    "report": Command("pipelines.commands.report", "regenerate a belt's maintenance report from a results store"),
}
