"""Reading the lab CSV of docs/contract.md: ``time_s, displacement_mm, tension_N`` [, ``temperature_C``].

A second header row of units is tolerated. Every problem is one clear
:class:`~monitor.errors.InputDataError` line naming the file, the column and the line.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from monitor.errors import InputDataError
from monitor.identification.lab import MIN_SAMPLES_PER_PERIOD, LabRecord
from monitor.iotools.recording.limits import MAX_TIME_NS, SAMPLE_RANGES, Range

__all__ = ["read_lab_csv", "is_mcap", "read_csv_strings", "require_columns", "split_units_row", "numeric_column",
           "check_ranges", "REQUIRED", "OPTIONAL", "LAB_RANGES"]

REQUIRED = ("time_s", "displacement_mm", "tension_N")
OPTIONAL = ("temperature_C",)

#: Ranges of a lab CSV's values: the recording decoder's sample ranges
#: (:mod:`monitor.iotools.recording.limits`) for the channels it shares, and for times those a
#: recording may hold. A value outside is refused with the count of such values and the first
#: line (:func:`check_ranges`), as a non-finite one is.
LAB_RANGES: dict[str, Range] = {
    "time_s": Range(-MAX_TIME_NS / 1e9, MAX_TIME_NS / 1e9, "s",
                    "times up to 2100-01-01 as Unix time, the recording format's range (either sign: times "
                    "from a start)"),
    "displacement_mm": SAMPLE_RANGES["displacement"],
    "tension_N": SAMPLE_RANGES["tension"],
    "temperature_C": SAMPLE_RANGES["temperature"],
}


def read_csv_strings(path: Path) -> pd.DataFrame:
    """A CSV file as strings, header names stripped (also of a byte-order mark).

    Raises
    ------
    InputDataError
        Missing, empty or unreadable file.
    """
    if path.is_dir():
        raise InputDataError(f"{path} is a directory, not a CSV file")
    if not path.is_file():
        raise InputDataError(f"{path}: no such file")
    try:
        frame = pd.read_csv(path, dtype=str, skipinitialspace=True, encoding="utf-8-sig")
    except pd.errors.EmptyDataError:
        raise InputDataError(f"{path}: the file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{path}: not a readable CSV ({' '.join(str(exc).split())})") from None
    frame.columns = [str(c).strip().lstrip("\ufeff") for c in frame.columns]
    return frame


def require_columns(frame: pd.DataFrame, path: Path, columns=REQUIRED) -> None:
    """Raise the one-line :class:`InputDataError` naming the columns of ``columns`` the frame lacks."""
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise InputDataError(
            f"{path}: missing column(s) {', '.join(missing)}; found {', '.join(frame.columns) or 'none'}"
        )


def split_units_row(frame: pd.DataFrame, columns=REQUIRED) -> tuple[pd.DataFrame, dict[str, str] | None]:
    """The frame without a leading row of units, and the units.

    The first row is a units row when it is non-numeric in every one of ``columns``.

    Returns
    -------
    frame : DataFrame
        The data rows.
    units : dict or None
        ``{column: unit text}`` (``""`` where blank) of every column, ``None`` without a units row.
    """
    if len(frame) and all(pd.to_numeric(pd.Series([frame[c].iloc[0]]), errors="coerce").isna().all() for c in columns):
        first = frame.iloc[0]
        units = {c: ("" if pd.isna(first[c]) else str(first[c]).strip()) for c in frame.columns}
        return frame.iloc[1:].reset_index(drop=True), units
    return frame, None


def is_mcap(path: str | Path) -> bool:
    """Whether ``path`` is a readable file that starts with the MCAP magic (a recording, not a CSV)."""
    try:
        with open(path, "rb") as fh:
            return fh.read(6) == b"\x89MCAP0"
    except OSError:
        return False


def read_lab_csv(path: str | Path) -> LabRecord:
    """Read and check a lab CSV.

    Raises
    ------
    InputDataError
        Missing file or columns, non-numeric or non-finite values, too few rows.
    """
    path = Path(path)
    frame = read_csv_strings(path)
    require_columns(frame, path)
    frame, units = split_units_row(frame)
    header_rows = 1 if units is None else 2
    values = {}
    for col in REQUIRED + tuple(c for c in OPTIONAL if c in frame.columns):
        values[col] = numeric_column(frame[col], col, path, header_rows)
    if values["time_s"].size < 2 * MIN_SAMPLES_PER_PERIOD:
        raise InputDataError(f"{path}: too short ({values['time_s'].size} rows) to identify anything")
    check_ranges(values, path, header_rows, {name: name for name in values})
    return LabRecord(
        values["time_s"], values["displacement_mm"], values["tension_N"], values.get("temperature_C"), str(path)
    )


def check_ranges(values: Mapping[str, np.ndarray], path: Path, header_rows: int, names: Mapping[str, str],
                 ranges: Mapping[str, Range] = LAB_RANGES) -> None:
    """Refuse values outside ``ranges`` in one line: their count, the range and its reason, the first line.

    Parameters
    ----------
    values : mapping
        ``{contract column: values}``.
    path : Path
    header_rows : int
        Rows above the data, to count lines from 1.
    names : mapping
        ``{contract column: its name in the file}`` of the columns to check.
    ranges : mapping
        ``{contract column: Range}``; a column without one is not checked.
    """
    for name, source in names.items():
        limits = ranges.get(name)
        if limits is None or name not in values:
            continue
        bad = (values[name] < limits.low) | (values[name] > limits.high)
        if bad.any():
            raise InputDataError(
                f"{path}: {int(bad.sum())} value(s) of {source} outside {limits.text()} ({limits.reason}), first at "
                f"line {int(np.argmax(bad)) + 1 + header_rows}")


def numeric_column(column: pd.Series, name: str, path: Path, header_rows: int) -> np.ndarray:
    """A column of strings as finite floats; the first bad value's line in a one-line error.

    Parameters
    ----------
    column : Series of str
    name : str
        The column's name in the file (for the message).
    path : Path
    header_rows : int
        Rows above the data (header, units), to count lines from 1.
    """
    numbers = pd.to_numeric(column.str.strip(), errors="coerce")
    bad = numbers.isna() & column.notna() & (column.str.strip().str.lower() != "nan")
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise InputDataError(f"{path}: non-numeric value {column.iloc[i]!r} in {name} at line {i + 1 + header_rows}")
    arr = numbers.to_numpy(dtype=float)
    if not np.all(np.isfinite(arr)):
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        count = int(np.sum(~np.isfinite(arr)))
        raise InputDataError(f"{path}: {count} empty or non-finite value(s) in {name}, first at line {i + 1 + header_rows}")
    return arr
