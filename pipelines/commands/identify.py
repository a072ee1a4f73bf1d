"""``belt-monitor identify FILE.csv [--json]``: identify every window of a lab test."""
from __future__ import annotations

import argparse
import json
import math
import sys

import pandas as pd

from monitor.errors import ConfigError
from monitor.identification.lab import identify_cord_record, identify_record
from monitor.iotools.lab_csv import is_mcap, read_lab_csv
from monitor.times import iso_utc
from pipelines.belt_options import add_belt_options, belt_from_args
from pipelines.commands import COMMANDS, non_negative, positive

_TABLE = [
    # column, heading, format
    ("t_start_s", "t0 s", "{:.1f}"),
    ("t_end_s", "t1 s", "{:.1f}"),
    ("amplitude_mm", "M mm", "{:.4f}"),
    ("offset_mm", "x0 mm", "{:.4f}"),
    ("r2", "R2", "{:.5f}"),
    ("relaxed_MPa", "q0 MPa", "{:.2f}"),
    ("storage_MPa", "E' MPa", "{:.2f}"),
    ("loss_MPa", "E'' MPa", "{:.3f}"),
    ("tan_delta", "tan d", "{:.4f}"),
    ("E_m1_MPa", "E_m1 MPa", "{:.1f}"),
    ("E_m2_MPa", "E_m2 MPa", "{:.0f}"),
    ("eta_m_MPa_s", "eta_m MPa*s", "{:.0f}"),
]
_WITH_SE = {"relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta", "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "identify",
        help=COMMANDS["identify"].help,
        description=(
            "Identify the rubber matrix of a belt specimen from a sinusoidal test: estimates the "
            "loading frequency, skips the start-up transient, fits every window of K periods and "
            "inverts it with propagated uncertainty."
        ),
    )
    p.add_argument("csv", metavar="FILE.csv", help="columns time_s, displacement_mm, tension_N [, temperature_C]")
    p.add_argument("--json", action="store_true", help='print {"windows": [...], "rejects": [...]} instead of a table')
    p.add_argument("--periods", type=positive, default=3.0, metavar="K", help="window length in periods (default 3)")
    p.add_argument("--step-periods", type=positive, default=None, metavar="S", help="step between windows in periods (default K: independent windows)")
    p.add_argument("--skip-s", type=non_negative, default=None, metavar="SECONDS", help="start-up time to skip (default: max(1 period, 10 relaxation times))")
    p.add_argument("--specimen", choices=("belt", "cord"), default="belt", help="a belt section (default) or a single cord (eq. 4.5)")
    p.add_argument(
        "--start-time", type=_utc, default=pd.Timestamp(0, tz="UTC"), metavar="ISO",
        help="wall-clock time of time_s = 0, for t_start/t_end (default: time_s is Unix time)",
    )
    add_belt_options(p)
    p.set_defaults(func=run)


def run(args) -> int:
    belt = belt_from_args(args)
    if is_mcap(args.csv):
        raise ConfigError(f"{args.csv} is an MCAP recording, not a lab CSV: replay it with "
                          f"belt-monitor replay {args.csv} --out DIR")
    record = read_lab_csv(args.csv)
    if args.specimen == "cord":
        frame = identify_cord_record(record, belt.geometry.cord_diameter_mm, belt.geometry.gauge_length_mm, args.periods)
        _emit(args, frame, pd.DataFrame(), header=f"cord test {args.csv}")
        return 0
    result = identify_record(
        record, belt.geometry, belt.cords, periods=args.periods, step_periods=args.step_periods, skip_s=args.skip_s
    )
    windows, rejects = (_with_times(f, belt.belt_id, args.start_time) for f in (result.windows(), result.rejects()))
    header = (
        f"{args.csv}: f = {result.frequency_Hz:.6g} Hz (se {result.frequency_se_Hz:.2g}), "
        f"skipped {result.skipped_s:.3g} s of start-up, {len(windows)} window(s) identified, {len(rejects)} rejected"
    )
    _emit(args, windows, rejects, header)
    return 0


def _utc(text: str) -> pd.Timestamp:
    """An ISO-8601 time within the range a recording may hold (1970-2100)."""
    from monitor.iotools.recording.limits import MAX_TIME_NS, MIN_TIME_NS

    try:
        stamp = pd.Timestamp(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"not an ISO-8601 time between 1970 and 2100: {text!r}") from None
    stamp = stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")
    if not pd.Timestamp(MIN_TIME_NS, tz="UTC") <= stamp < pd.Timestamp(MAX_TIME_NS, tz="UTC"):
        raise argparse.ArgumentTypeError(f"{text!r} is outside 1970-2100, the times a recording may hold")
    return stamp


def _with_times(frame: pd.DataFrame, belt_id: str, start: pd.Timestamp) -> pd.DataFrame:
    """Add the contract's ``belt_id``, ``t_start``, ``t_end`` (ISO-8601 UTC) in front."""
    iso = lambda s: [iso_utc(start + pd.to_timedelta(v, unit="s")) for v in s]
    head = pd.DataFrame({"belt_id": belt_id, "t_start": iso(frame["t_start_s"]), "t_end": iso(frame["t_end_s"])}, index=frame.index)
    return pd.concat([head, frame], axis=1)


def _emit(args, windows: pd.DataFrame, rejects: pd.DataFrame, header: str) -> None:
    if args.json:
        json.dump({"windows": _records(windows), "rejects": _records(rejects)}, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return
    print(header)
    if "relaxed_MPa" in windows:
        print(format_table(windows))
    else:
        print(windows.to_string(index=False))
    for row in rejects.itertuples(index=False):
        print(f"rejected {row.t_start_s:.1f}-{row.t_end_s:.1f} s: {row.reason} ({row.detail})")


def _records(frame: pd.DataFrame) -> list[dict]:
    out = []
    for row in frame.to_dict(orient="records"):
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()})
    return out


def format_table(windows: pd.DataFrame) -> str:
    """A readable fixed-width table: value +- standard error where one exists."""
    cells = []
    for _, row in windows.iterrows():
        line = []
        for col, _, fmt in _TABLE:
            text = fmt.format(row[col])
            if col in _WITH_SE:
                text += " ±" + fmt.format(row[f"{col}_se"])
            line.append(text)
        cells.append(line)
    heads = [h for _, h, _ in _TABLE]
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(heads)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(heads, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in cells]
    return "\n".join(lines)
