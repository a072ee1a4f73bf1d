"""Command-line options that describe a belt (shared by the commands that need one)."""
from __future__ import annotations

import argparse

from monitor.errors import ConfigError
from monitor.iotools.config import load_belt_file
from monitor.physics.description import BeltDescription

_OPTIONS = (
    ("--gauge-length-mm", "gauge_length_mm", float, "free length between clamps, L"),
    ("--width-mm", "width_mm", float, "section width"),
    ("--thickness-mm", "thickness_mm", float, "section thickness"),
    ("--cord-count", "cord_count", int, "number of steel cords, n"),
    ("--cord-diameter-mm", "cord_diameter_mm", float, "cord diameter"),
    ("--cord-E-f", "cord_E_f_MPa", float, "cord modulus E_f in MPa"),
    ("--cord-eta-f", "cord_eta_f_MPa_s", float, "cord damping eta_f in MPa*s"),
)


def add_belt_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--belt FILE.toml`` and one option per belt key (defaults: the ST1600 specimen)."""
    group = parser.add_argument_group("belt (default: the paper's ST1600 specimen)")
    group.add_argument("--belt", metavar="FILE.toml", help="belt description: a [belt] table with the keys below")
    for flag, key, kind, text in _OPTIONS:
        group.add_argument(flag, dest=key, type=kind, metavar="X", help=text)


def belt_from_args(args: argparse.Namespace) -> BeltDescription:
    """The belt described by ``--belt`` and the individual options (options win)."""
    base = None
    if getattr(args, "belt", None):
        base, _ = load_belt_file(args.belt)
    overrides = {key: getattr(args, key) for _, key, _, _ in _OPTIONS if getattr(args, key, None) is not None}
    return BeltDescription.from_mapping(overrides, error=ConfigError, base=base)
