"""Times as the project writes them: integer ns since the Unix epoch, and ISO-8601 UTC text.

MCAP times are integer nanoseconds since the epoch; Parquet times ``timestamp[ns, tz=UTC]``;
JSON times ISO-8601 strings in UTC ending in ``Z`` (docs/contract.md). :func:`iso_utc` is the
one formatter of every JSON time the project writes, :func:`times_ns` the one conversion of
timestamp columns to integers.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["NS_PER_S", "times_ns", "iso_utc", "now_iso"]

#: Nanoseconds per second.
NS_PER_S = 1_000_000_000


def times_ns(values) -> np.ndarray:
    """Integer nanoseconds since the epoch from timestamps (tz-aware, or naive taken as UTC)."""
    series = pd.Series(values)
    if series.empty:
        return np.zeros(0, dtype=np.int64)
    ts = pd.to_datetime(series, utc=True)
    return ts.dt.as_unit("ns").astype("int64").to_numpy()


def iso_utc(value) -> str | None:
    """ISO-8601 UTC text (``2024-03-01T00:00:00Z``) of a time; ``None`` stays ``None``.

    Parameters
    ----------
    value : int, Timestamp, datetime64 or str
        An integer is ns since the epoch; anything else is read by :class:`pandas.Timestamp`
        (naive values are taken as UTC).
    """
    if value is None:
        return None
    if isinstance(value, (int, np.integer)):
        stamp = pd.Timestamp(int(value), unit="ns", tz="UTC")
    else:
        stamp = pd.Timestamp(value)
        stamp = stamp.tz_localize("UTC") if stamp.tzinfo is None else stamp.tz_convert("UTC")
    return stamp.isoformat().replace("+00:00", "Z")


def now_iso() -> str:
    """The current time as :func:`iso_utc` text."""
    return iso_utc(pd.Timestamp.now(tz="UTC"))
