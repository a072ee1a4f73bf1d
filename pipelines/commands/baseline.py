"""``belt-monitor baseline fit INPUT [INPUT ...] --out BASELINE.json``: learn belts' own baselines.

INPUT is either MCAP recordings of healthy commissioning (replayed here, into a temporary
directory, with :func:`pipelines.replay.replay`), or ``windows.parquet`` files / replay output
directories (``rejects.parquet`` and ``summary.json`` beside them are used when present: the
rejects for the reference reject fraction, the summary for each belt's description). One
baseline is learned per belt (:func:`monitor.baseline.fit_baseline`); all go into one JSON file.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.baseline import fit_baseline
from monitor.config import BeltDescription, load_belt_file
from monitor.deviation import OBSERVABLES
from monitor.errors import ConfigError, InputDataError
from pipelines.detect import write_baselines


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "baseline",
        help="learn a belt's own baseline from healthy commissioning data",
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
    windows, rejects, descriptions = [], [], {}
    for item in inputs:
        path = item / "windows.parquet" if item.is_dir() else item
        windows.append(_read_parquet(path, "windows"))
        if (path.parent / "rejects.parquet").exists():
            rejects.append(_read_parquet(path.parent / "rejects.parquet", "rejects"))
        summary = path.parent / "summary.json"
        if summary.exists():
            try:
                belts = json.loads(summary.read_text()).get("belts", {})
            except json.JSONDecodeError:
                raise InputDataError(f"{summary}: not valid JSON") from None
            for belt_id, entry in belts.items():
                if "description" in entry:
                    descriptions[belt_id] = BeltDescription.from_mapping(entry["description"])
    return windows, rejects, descriptions


def _from_recordings(inputs: list[Path], belt_file):
    try:
        from pipelines.replay import replay
    except ImportError:  # the replay is a separate issue; without it only windows.parquet can be read
        raise InputDataError("recordings need the replay, which is not installed; give a windows.parquet instead") from None
    with tempfile.TemporaryDirectory(prefix="belt-monitor-baseline-") as tmp:
        replay(inputs, tmp, belt_file=belt_file, results_mcap=False)
        return _from_windows_files([Path(tmp)])


def run(args: argparse.Namespace) -> int:
    inputs = [Path(p) for p in args.inputs]
    recordings = [p.suffix.lower() == ".mcap" for p in inputs]
    if any(recordings) and not all(recordings):
        raise ConfigError("give either MCAP recordings or windows.parquet files, not both")
    if all(recordings):
        windows, rejects, descriptions = _from_recordings(inputs, args.belt)
    else:
        windows, rejects, descriptions = _from_windows_files(inputs)
    windows = pd.concat(windows, ignore_index=True)
    rejects = pd.concat(rejects, ignore_index=True) if rejects else None
    if windows.empty or "belt_id" not in windows:
        raise InputDataError("no accepted windows in the input: nothing to learn a baseline from")
    default, overrides = load_belt_file(args.belt) if args.belt else (None, {})
    found = sorted(pd.unique(windows["belt_id"].astype(str)))
    wanted = args.belt_ids or found
    missing = sorted(set(wanted) - set(found))
    if missing:
        raise InputDataError(f"belt(s) {', '.join(missing)} not in the input; found {', '.join(found)}")
    baselines = []
    for belt_id in wanted:
        base = descriptions.get(belt_id) or default or BeltDescription()
        belt = BeltDescription.from_mapping({**overrides.get(belt_id, {}), "belt_id": belt_id}, error=ConfigError, base=base)
        if belt_id not in descriptions and default is None and belt_id not in overrides:
            print(f"belt-monitor: belt {belt_id}: no description found; the ST1600 specimen's is assumed", file=sys.stderr)
        w = windows[windows["belt_id"].astype(str) == belt_id]
        r = rejects[rejects["belt_id"].astype(str) == belt_id] if rejects is not None else None
        baseline = fit_baseline(w, belt=belt, rejects=r, bin_s=args.bin_s)
        baselines.append(baseline)
        c = baseline.commissioning
        spread = ", ".join(f"{name} {100 * np.sqrt(baseline.spread[j, j]):.3f} %" for j, name in enumerate(OBSERVABLES))
        print(f"{belt_id}: {c.n_windows} windows in {c.n_bins} bins ({c.t_first[:16]} to {c.t_last[:16]}); "
              f"degrees {[m.degree for m in baseline.models]}; spread {spread}")
    path = write_baselines(args.out, baselines)
    print(f"baseline written: {path}")
    return 0
