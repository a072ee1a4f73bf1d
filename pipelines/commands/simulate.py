"""``belt-monitor simulate SCENARIO.toml --out FILE.mcap``: a simulated recording with its truth."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser(
        "simulate",
        help=COMMANDS["simulate"].help,
        description=(
            "Simulate the belts of a scenario (TOML; format in monitor.datasets.scenario) with the exact "
            "time-domain model and write them as an MCAP recording in the contract's format, with "
            "the true parameters beside it in <stem>.truth.parquet. With --model the belts' rubber is a "
            "discovered model (DIR/model.json of discover), each burst one run of it."
        ),
    )
    parser.add_argument("scenario", type=Path, metavar="SCENARIO.toml")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.mcap")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--duration", help="override the scenario's duration (e.g. 2h, 30d)")
    parser.add_argument("--model", type=Path, metavar="MODEL.json",
                        help="simulate every belt with this discovered model (model.json of discover) instead of "
                             "the scenario's rubber; the truth names it")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the recording and its truth; print both paths."""
    from monitor.datasets import Scenario, write_scenario

    scenario = Scenario.from_toml(args.scenario)
    overrides = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.duration is not None:
        overrides["duration"] = args.duration
    if overrides:
        scenario = scenario.with_overrides(overrides)
    if args.model is not None:
        from monitor.iotools.discovery import read_model

        scenario = scenario.with_model(read_model(args.model), name=str(args.model))
    recording, truth = write_scenario(scenario, args.out)
    print(f"recording: {recording}", file=sys.stderr)
    print(f"truth:     {truth}", file=sys.stderr)
    return 0
