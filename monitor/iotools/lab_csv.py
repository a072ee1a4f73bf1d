"""Reading the lab CSV of docs/contract.md: ``time_s, displacement_mm, tension_N`` [, ``temperature_C``].

A second header row of units is tolerated. Every problem is one clear
:class:`~monitor.errors.InputDataError` line naming the file, the column and the line.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from monitor.errors import InputDataError
from monitor.identification.lab import MIN_SAMPLES_PER_PERIOD, LabRecord
from monitor.iotools.recording.limits import MAX_TIME_NS, MIN_TIME_NS

__all__ = ["read_lab_csv", "is_mcap", "read_csv_strings", "require_columns", "split_units_row", "numeric_column", "REQUIRED",
           "OPTIONAL"]

REQUIRED = ("time_s", "displacement_mm", "tension_N")
OPTIONAL = ("temperature_C",)

#: Longest span of ``time_s`` (s): a record placed on the timeline must fit in the time range a
#: recording may hold (1970-2100, :mod:`monitor.iotools.recording.limits`), wherever it starts.
MAX_SPAN_S = (MAX_TIME_NS - MIN_TIME_NS) / 1e9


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
    _check_span(values["time_s"], path, header_rows)
    return LabRecord(
        values["time_s"], values["displacement_mm"], values["tension_N"], values.get("temperature_C"), str(path)
    )


def _check_span(time_s: np.ndarray, path: Path, header_rows: int) -> None:
    """Refuse times farther from the first than a record can span (:data:`MAX_SPAN_S`)."""
    far = np.abs(time_s - time_s[0]) > MAX_SPAN_S
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise InputDataError(f"{path}: time_s {time_s[i]:.6g} s at line {i + 1 + header_rows} lies more than "
                             f"{MAX_SPAN_S:.4g} s (130 years) from the first, more than a record can span")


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
