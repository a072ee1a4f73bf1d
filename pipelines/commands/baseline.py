"""``belt-monitor baseline fit INPUT [INPUT ...] --out BASELINE.json``: learn belts' own baselines.

INPUT is either MCAP recordings of healthy commissioning (identified as a replay would,
:func:`pipelines.baselines.fit_baselines_from_recordings`; ``--belt`` applies as in the replay), or
``windows.parquet`` files / replay output directories (``rejects.parquet`` and ``summary.json``
beside them are used when present: the rejects for the reference reject fraction, the summary
for each belt's description, with ``--belt`` over it). One baseline is learned per belt
(:func:`pipelines.baselines.fit_baselines`); all go into one JSON file.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.detection import OBSERVABLES
from monitor.errors import ConfigError, InputDataError
from monitor.iotools.config import load_belt_file
from monitor.iotools.detection_files import write_baselines
from monitor.physics.description import BeltDescription
from pipelines.baselines import fit_baselines, fit_baselines_from_recordings
from pipelines.commands import COMMANDS


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "baseline",
        help=COMMANDS["baseline"].help,
        description="Baselines of whole-belt stiffness and damping against load amplitude, frequency and temperature.",
    )
    sub = p.add_subparsers(dest="baseline_command", metavar="ACTION")
    sub.required = True
    fit = sub.add_parser(
        "fit",
        help="fit baselines from commissioning recordings or windows.parquet",
        description=(
            "Learn each belt's baseline from a healthy commissioning period covering its operating range: "
            "a regression of the log whole-belt stiffnesses and damping on M, f and T (degree chosen by "
            "grouped cross-validation), the spread of its out-of-fold residuals and the domain covered. "
            "Written as versioned JSON; use it with 'belt-monitor replay ... --baseline FILE'."
        ),
    )
    fit.add_argument("inputs", nargs="+", metavar="INPUT",
                     help="MCAP recordings, or windows.parquet files or replay output directories")
    fit.add_argument("--out", required=True, metavar="BASELINE.json", help="file to write")
    fit.add_argument("--belt-id", action="append", dest="belt_ids", metavar="ID",
                     help="only this belt (repeatable; default every belt found)")
    fit.add_argument("--belt", metavar="FILE.toml", help="belt descriptions overriding the recordings' ([belt], [belts.<id>])")
    fit.add_argument("--bin-s", type=float, default=3600.0, metavar="S", help="width of the evidence bins, s (default 3600, the detector's; detection refuses a baseline "
                          "learned with other bins)")
    fit.set_defaults(func=run)


def _read_parquet(path: Path, what: str) -> pd.DataFrame:
    try:
        return pd.read_parquet(path)
    except FileNotFoundError:
        raise InputDataError(f"{what} not found: {path}") from None
    except Exception as exc:  # pyarrow raises several types for a file that is not Parquet
        raise InputDataError(f"{path}: not a readable Parquet file ({type(exc).__name__})") from None


def _from_windows_files(inputs: list[Path]):
    """Windows, rejects and the descriptions the replays used (``summary.json``), from replay outputs."""
    windows, rejects, descriptions = [], [], {}
    for item in inputs:
        path = item / "windows.parquet" if item.is_dir() else item
        windows.append(_read_parquet(path, "windows"))
        if (path.parent / "rejects.parquet").exists():
            rejects.append(_read_parquet(path.parent / "rejects.parquet", "rejects"))
        summary = path.parent / "summary.json"
        if summary.exists():
            try:
                belts = json.loads(summary.read_text(encoding="utf-8")).get("belts", {})
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
                raise InputDataError(f"{summary}: not a replay summary") from None
            for belt_id, entry in belts.items():
                if "description" in entry:
                    descriptions[belt_id] = BeltDescription.from_mapping(entry["description"])
    windows = pd.concat(windows, ignore_index=True)
    return windows, (pd.concat(rejects, ignore_index=True) if rejects else None), descriptions


def _with_belt_file(descriptions: dict, belt_ids, belt_file) -> dict:
    """The replays' descriptions with a belt file's ``[belt]`` (where none) and ``[belts.<id>]`` over them."""
    default, overrides = load_belt_file(belt_file) if belt_file else (None, {})
    out = {}
    for belt_id in belt_ids:
        base = descriptions.get(belt_id) or default
        if base is None and belt_id not in overrides:
            print(f"belt-monitor: belt {belt_id}: no description found; the ST1600 specimen's is assumed", file=sys.stderr)
        out[belt_id] = BeltDescription.from_mapping({**overrides.get(belt_id, {}), "belt_id": belt_id}, error=ConfigError,
                                                    base=base or BeltDescription())
    return out


def run(args: argparse.Namespace) -> int:
    inputs = [Path(p) for p in args.inputs]
    recordings = [p.suffix.lower() == ".mcap" for p in inputs]
    if any(recordings) and not all(recordings):
        raise ConfigError("give either MCAP recordings or windows.parquet files, not both")
    if all(recordings):
        baselines = fit_baselines_from_recordings(inputs, belt_file=args.belt, belt_ids=args.belt_ids, bin_s=args.bin_s)
    else:
        windows, rejects, descriptions = _from_windows_files(inputs)
        found = sorted(pd.unique(windows["belt_id"].astype(str))) if "belt_id" in windows else []
        wanted = [b for b in args.belt_ids or found if b in found]  # fit_baselines names any missing one
        descriptions = _with_belt_file(descriptions, wanted, args.belt)
        baselines = fit_baselines(windows, rejects, descriptions, belt_ids=args.belt_ids, bin_s=args.bin_s)
    for belt_id, baseline in baselines.items():
        c = baseline.commissioning
        spread = ", ".join(f"{name} {100 * np.sqrt(baseline.spread[j, j]):.3f} %" for j, name in enumerate(OBSERVABLES))
        print(f"{belt_id}: {c.n_windows} windows in {c.n_bins} bins ({c.t_first[:16]} to {c.t_last[:16]}); "
              f"degrees {[m.degree for m in baseline.models]}; spread {spread}")
    path = write_baselines(args.out, baselines.values())
    print(f"baseline written: {path}")
    return 0
