"""Reading rows out of a store snapshot, only from the partitions (and row groups) a query needs.

Rules that make the rows of a partition (shared by readers and compaction, so compaction never
changes what is read):

* **windows, rejects** (rows of input files): every ``part-<key>.parquet`` holds the rows of one
  input file, and the compacted ``c-*.parquet`` files hold the rows of the others; compacted
  rows whose ``source_key`` also has a part file are superseded by that part (a file processed
  again after compaction; a part with no rows is a tombstone that only hides them);
* **bins, alerts** (records appended by each run, with their ``commit``): the latest record of
  each bin (``bin_start``) or alert episode (``level, cause, t_first``) wins.

Partitions are chosen by belt and month from the directory names; inside a file, row groups
whose time statistics lie before the query's start are not read.
"""
from __future__ import annotations

from datetime import timedelta

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from monitor.store.layout import MONTHLY_LOGS, is_compacted, month_of, part_key

__all__ = ["read_partition", "read_data", "read_log", "read_log_partition", "LOG_KEYS", "belts_of", "months_of"]

#: The columns that identify a record of each appended kind (within its belt).
LOG_KEYS = {"bins": ("bin_start",), "alerts": ("level", "cause", "t_first"), "drift": ("period_start",)}
#: The column a ``since`` applies to, and the order of the rows, of each appended kind.
_LOG_SINCE = {"bins": "bin_start", "alerts": "t_last", "drift": "period_end"}
_LOG_ORDER = {"bins": ["belt_id", "bin_start"], "alerts": ["belt_id", "t_first", "t_raised"],
              "drift": ["belt_id", "period_start"]}
_SLACK = timedelta(microseconds=1)
_NS_UTC = pa.timestamp("ns", tz="UTC")  # statistics of ns timestamps may come back truncated to us


def _utc(value) -> pd.Timestamp:
    ts = pd.Timestamp(value)
    return ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")


def _pandas(table: pa.Table) -> pd.DataFrame:
    """A frame of the table's Arrow types alone: the same whichever file (parts or compacted) the rows came from."""
    return table.replace_schema_metadata(None).to_pandas()


def _groups(pf: pq.ParquetFile, column: str, start: pd.Timestamp | None) -> list[int]:
    """Row groups that may hold ``column >= start``."""
    n = pf.metadata.num_row_groups
    if start is None or column not in pf.schema_arrow.names:
        return list(range(n))
    index = pf.schema_arrow.get_field_index(column)
    keep = []
    for i in range(n):
        stats = pf.metadata.row_group(i).column(index).statistics
        if stats is None or not stats.has_min_max or pd.Timestamp(stats.max) + _SLACK >= start:
            keep.append(i)
    return keep


def read_partition(snap, partition: str, columns=None, start=None, time_column: str = "t_start",
                   sources: bool = True) -> pa.Table | None:
    """The live rows of one windows/rejects partition (module docstring), or None.

    Parameters
    ----------
    snap : Snapshot
    partition : str
        Relative directory, e.g. ``windows/belt_id=b1/month=2024-03``.
    columns : list of str, optional
        Columns wanted (the time column and ``source_key`` are always read).
    start : Timestamp, optional
        Keep rows with ``time_column >= start``.
    """
    files = snap.files(partition)
    superseding = {k for k in map(part_key, files) if k is not None}
    start = None if start is None else _utc(start)
    tables = []
    for name, path in files.items():
        compacted = is_compacted(name)
        if not compacted and part_key(name) is None:
            continue
        pf = pq.ParquetFile(path)
        if pf.metadata.num_rows == 0:
            continue
        names = pf.schema_arrow.names
        want = None if columns is None else [c for c in dict.fromkeys([*columns, time_column, "source_key"]) if c in names]
        groups = _groups(pf, time_column, start)
        if not groups:
            continue
        table = pf.read_row_groups(groups, columns=want)
        if start is not None and time_column in table.column_names:
            table = table.filter(pc.greater_equal(table[time_column], pa.scalar(start.value, _NS_UTC)))
        if compacted and superseding and "source_key" in table.column_names:
            table = table.filter(pc.invert(pc.is_in(table["source_key"], pa.array(sorted(superseding)))))
        if table.num_rows:
            tables.append(table)
    if not tables:
        return None
    out = pa.concat_tables(tables, promote_options="permissive")
    return out if sources else out.drop_columns([c for c in ("source_key",) if c in out.column_names])


def belts_of(snap, kind: str) -> list[str]:
    """Belts with a partition of ``kind``."""
    return [d.split("=", 1)[1] for d in snap.dirs(kind) if d.startswith("belt_id=")]


def months_of(snap, kind: str, belt_id: str) -> list[str]:
    """Months (``YYYY-MM``) with a partition of ``kind`` for the belt."""
    return [d.split("=", 1)[1] for d in snap.dirs(f"{kind}/belt_id={belt_id}") if d.startswith("month=")]


def _months(snap, kind, belt_id, start, margin: timedelta) -> list[str]:
    months = months_of(snap, kind, belt_id)
    if start is not None:
        first = month_of(_utc(start) - margin)
        months = [m for m in months if m >= first]
    return months


def read_data(snap, kind: str, belt_ids=None, start=None, columns=None, time_column: str = "t_start",
              sources: bool = False) -> pd.DataFrame:
    """Live rows of windows or rejects with a ``belt_id`` column, sorted by belt, ``t_start`` and source.

    Only the belts' partitions of months that can hold ``time_column >= start`` are read (a
    row's month is that of its ``t_start``; a ``t_end`` filter looks one day further back).
    """
    belt_ids = belts_of(snap, kind) if belt_ids is None else list(belt_ids)
    margin = timedelta(0) if time_column == "t_start" else timedelta(days=1)
    tables = []
    for belt_id in sorted(belt_ids):
        for month in _months(snap, kind, belt_id, start, margin):
            table = read_partition(snap, f"{kind}/belt_id={belt_id}/month={month}", columns, start, time_column)
            if table is not None:
                tables.append(table.append_column("belt_id", pa.array([belt_id] * table.num_rows, pa.string())))
    if not tables:
        return pd.DataFrame()
    frame = _pandas(pa.concat_tables(tables, promote_options="permissive"))
    order = [c for c in ("belt_id", "t_start", "source_key") if c in frame.columns]
    frame = frame.sort_values(order, kind="stable").reset_index(drop=True)
    if columns is not None:
        frame = frame[[c for c in dict.fromkeys(["belt_id", *columns, "source_key"]) if c in frame.columns]]
    return frame if sources else frame.drop(columns=["source_key"], errors="ignore")


def read_log_partition(snap, partition: str, kind: str) -> pa.Table | None:
    """The latest record of each key in one bins or alerts partition, in key order (None if none)."""
    tables = []
    for name, path in snap.files(partition).items():
        if part_key(name) is None and not is_compacted(name):
            continue
        table = pq.read_table(path)
        if table.num_rows:
            tables.append(table)
    if not tables:
        return None
    table = pa.concat_tables(tables, promote_options="permissive")
    keys = list(LOG_KEYS[kind])
    index = table.select([*keys, "commit"]).to_pandas()
    index["_row"] = range(len(index))
    keep = index.sort_values([*keys, "commit"], kind="stable").drop_duplicates(keys, keep="last")["_row"]
    return table.take(pa.array(keep.to_numpy()))


def read_log(snap, kind: str, belt_ids=None, start=None) -> pd.DataFrame:
    """Latest records of bins (``bin_start >= start``), alerts (``t_last >= start``) or drift
    (``period_end >= start``), with ``belt_id``."""
    belt_ids = belts_of(snap, kind) if belt_ids is None else list(belt_ids)
    frames = []
    for belt_id in sorted(belt_ids):
        if kind in MONTHLY_LOGS:
            margin = timedelta(0) if kind == "bins" else timedelta(days=1)  # a period ends after it starts
            partitions = [f"{kind}/belt_id={belt_id}/month={m}" for m in _months(snap, kind, belt_id, start, margin)]
        else:
            partitions = [f"alerts/belt_id={belt_id}"]
        for partition in partitions:
            table = read_log_partition(snap, partition, kind)
            if table is not None:
                frames.append(_pandas(table).assign(belt_id=belt_id))
    if not frames:
        return pd.DataFrame()
    frame = pd.concat(frames, ignore_index=True)
    if start is not None:
        frame = frame[pd.to_datetime(frame[_LOG_SINCE[kind]], utc=True) >= _utc(start)]
    return frame.sort_values(_LOG_ORDER[kind], kind="stable").reset_index(drop=True)
