"""The frames identification writes: columns and types of ``windows.parquet`` and ``rejects.parquet``.

Times are columns of integer ns since the epoch, stored as ``timestamp[ns, UTC]``
(docs/contract.md). Through the hot path of a replay, windows and rejects travel as Arrow tables
(:class:`WindowBatch`: columnar, built once per chunk from numpy arrays, written to Parquet
without conversion); :func:`to_pandas` turns one into the pandas frame of the library's API, with
the same types a Parquet file of it reads back as. :func:`column` reads a column of either kind
as a numpy array.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from monitor.physics.description import BeltDescription
from monitor.physics.fourier import HarmonicFit
from monitor.physics.inversion import identify

__all__ = [
    "WINDOW_HEAD_TYPES", "WINDOW_DIAGNOSTIC_TYPES", "REJECT_TYPES", "WINDOW_COLUMNS", "REJECT_COLUMNS",
    "WindowBatch", "typed_frame", "empty_windows_frame", "empty_rejects_frame", "windows_schema", "rejects_schema",
    "columns_table", "empty_table", "as_table", "to_pandas", "column", "column_names", "concat_tables",
]

_TIME = "time"  # a column of int ns since the epoch, stored as timestamp[ns, UTC]

#: Columns of ``windows.parquet`` this module adds before the identification's own, and their types.
WINDOW_HEAD_TYPES = {
    "belt_id": "string", "segment": "int64", "epoch": "int64", "t_start": _TIME, "t_end": _TIME,
    "n_samples": "int64", "sample_rate_Hz": "float64", "temperature_C": "float64",
    "temperature_flag": "string", "temperature_age_s": "float64",
}

#: Columns of ``windows.parquet`` after the identification's own: the window's diagnostics.
WINDOW_DIAGNOSTIC_TYPES = {
    name: "float64"
    for name in ("frequency_se_Hz", "timing_jitter", "amplitude_spread", "offset_spread", "phase_spread_rad", "spike_score")
}

#: Columns of ``rejects.parquet`` and their types.
REJECT_TYPES = {
    "belt_id": "string", "segment": "int64", "t_start": _TIME, "t_end": _TIME, "reason": "string",
    "detail": "string", "frequency_Hz": "Float64",
}

#: Columns of ``windows.parquet`` this module adds before the identification's own.
WINDOW_COLUMNS = tuple(WINDOW_HEAD_TYPES)

#: Columns of ``rejects.parquet``.
REJECT_COLUMNS = tuple(REJECT_TYPES)


@dataclass(frozen=True)
class WindowBatch:
    """Windows and rejects of one belt, as the windower made them: columns of numpy arrays.

    The tables are built when first asked for, once for however many passes and chunks the
    batch gathers (:meth:`merge`), so that a stream of short segments does not pay for a table
    per segment.

    Attributes
    ----------
    belt_id : str
    window_parts : tuple of dict
        ``{column: ndarray}`` of every column of :func:`windows_schema` but ``belt_id``, per pass.
    reject_parts : tuple of tuple
        Rows of ``rejects.parquet`` (without ``belt_id``), each part in time order.
    """

    belt_id: str
    window_parts: tuple = ()
    reject_parts: tuple = ()

    @property
    def n_windows(self) -> int:
        """Accepted windows in the batch (without building its table)."""
        return sum(len(p["t_start"]) for p in self.window_parts)

    @property
    def empty(self) -> bool:
        return not self.n_windows and not any(self.reject_parts)

    @cached_property
    def windows(self) -> pa.Table:
        """Accepted windows, time ordered (:func:`windows_schema`)."""
        schema = windows_schema()
        parts = [p for p in self.window_parts if len(p["t_start"])]
        if not parts:
            return empty_table(schema)
        columns = {name: np.concatenate([p[name] for p in parts]) for name in schema.names if name != "belt_id"}
        return columns_table(schema, {"belt_id": self.belt_id} | columns)

    @cached_property
    def rejects(self) -> pa.Table:
        """Rejected windows and stretches, time ordered within each chunk (:func:`rejects_schema`)."""
        schema = rejects_schema()
        rows = [row for part in self.reject_parts for row in part]
        if not rows:
            return empty_table(schema)
        segment, t0, t1, reason, detail, frequency = zip(*rows)
        return columns_table(schema, {
            "belt_id": self.belt_id, "segment": np.asarray(segment, dtype=np.int64),
            "t_start": np.asarray(t0, dtype=np.int64), "t_end": np.asarray(t1, dtype=np.int64),
            "reason": list(reason), "detail": list(detail), "frequency_Hz": list(frequency),
        })

    @classmethod
    def merge(cls, batches) -> "WindowBatch":
        """One batch holding the windows and rejects of several of one belt, in order."""
        batches = list(batches)
        return cls(batches[0].belt_id, tuple(p for b in batches for p in b.window_parts),
                   tuple(p for b in batches for p in b.reject_parts))


def _time_column(values_ns) -> pd.Series:
    return pd.Series(pd.to_datetime(np.asarray(values_ns, dtype=np.int64), unit="ns", utc=True))


def typed_frame(types: dict, values: dict) -> pd.DataFrame:
    """A frame with the columns of ``types`` (in its order and with its types) from ``values``."""
    if values.keys() != types.keys():
        raise ValueError(f"columns {sorted(values)} given for {sorted(types)}")
    return pd.DataFrame({
        name: _time_column(values[name]) if kind == _TIME else pd.Series(values[name], dtype=kind)
        for name, kind in types.items()
    })


def empty_rejects_frame() -> pd.DataFrame:
    """A rejects frame with no rows and the right column types."""
    return _empty_rejects().copy()


def empty_windows_frame() -> pd.DataFrame:
    """A windows frame with no rows (the columns of a real one, float where unknown)."""
    return _empty_windows().copy()


@cache
def _empty_rejects() -> pd.DataFrame:
    return typed_frame(REJECT_TYPES, {name: [] for name in REJECT_TYPES})


@cache
def _empty_windows() -> pd.DataFrame:
    empty_fit = HarmonicFit(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0),
                            np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    frame = identify(empty_fit, empty_fit, BeltDescription().geometry, BeltDescription().cords).to_frame()
    head = typed_frame(WINDOW_HEAD_TYPES, {name: [] for name in WINDOW_HEAD_TYPES})
    extra = typed_frame(WINDOW_DIAGNOSTIC_TYPES, {name: [] for name in WINDOW_DIAGNOSTIC_TYPES})
    return pd.concat([head, frame, extra], axis=1)


@cache
def windows_schema() -> pa.Schema:
    """The Arrow schema of ``windows.parquet`` without detection (with the pandas metadata of its frame)."""
    return pa.Schema.from_pandas(_empty_windows(), preserve_index=False)


@cache
def rejects_schema() -> pa.Schema:
    """The Arrow schema of ``rejects.parquet`` (with the pandas metadata of its frame)."""
    return pa.Schema.from_pandas(_empty_rejects(), preserve_index=False)


def _array(values, type_: pa.DataType, n: int) -> pa.Array:
    """An Arrow array of ``n`` values of ``type_``; a ``str`` is one value repeated ``n`` times."""
    if isinstance(values, str):
        return pa.array([values], type=type_).take(pa.array(np.zeros(n, dtype=np.int64)))
    if pa.types.is_timestamp(type_):
        return pa.array(np.asarray(values, dtype=np.int64)).cast(type_)
    if pa.types.is_large_string(type_) or pa.types.is_string(type_):
        return pa.array(values if isinstance(values, (list, pa.Array)) else list(values), type=type_)
    return pa.array(values, type=type_, from_pandas=True)


def columns_table(schema: pa.Schema, columns: dict) -> pa.Table:
    """A table of ``schema`` from numpy arrays (times as int ns; a string value for a constant column).

    Parameters
    ----------
    schema : pyarrow.Schema
        :func:`windows_schema` or :func:`rejects_schema` (or one extended with detection's columns).
    columns : dict
        ``{name: values}`` for every field of ``schema``; floats NaN are kept as NaN, except in
        nullable columns given as arrays with ``None``.
    """
    if list(columns) != schema.names:
        missing, extra = set(schema.names) - set(columns), set(columns) - set(schema.names)
        raise ValueError(f"columns do not match the schema (missing {sorted(missing)}, extra {sorted(extra)})")
    n = next((len(v) for v in columns.values() if not isinstance(v, str)), 0)
    return pa.Table.from_arrays([_array(columns[f.name], f.type, n) for f in schema], schema=schema)


def empty_table(schema: pa.Schema) -> pa.Table:
    """A table of ``schema`` with no rows."""
    return schema.empty_table()


def as_table(frame, schema: pa.Schema | None = None) -> pa.Table:
    """``frame`` as an Arrow table (a table as it is; a pandas frame converted, to ``schema`` when given)."""
    if isinstance(frame, pa.Table):
        return frame
    if schema is not None and list(frame.columns) == schema.names:
        return pa.Table.from_pandas(frame, schema=schema, preserve_index=False)
    return pa.Table.from_pandas(frame, preserve_index=False)


def _pandas_type(type_: pa.DataType):
    return pd.StringDtype() if pa.types.is_large_string(type_) or pa.types.is_string(type_) else None


def to_pandas(table: pa.Table) -> pd.DataFrame:
    """The pandas frame of a table: strings as ``string``, times as ``datetime64[ns, UTC]``."""
    return table.to_pandas(types_mapper=_pandas_type)


def concat_tables(tables, schema: pa.Schema) -> pa.Table:
    """One table from several of one schema (an empty table of ``schema`` when none)."""
    tables = [t for t in tables if t.num_rows]
    if not tables:
        return empty_table(schema)
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]


def column(frame, name: str, dtype=None) -> np.ndarray:
    """A column of a pandas frame or an Arrow table as a numpy array (times as int ns since the epoch).

    Parameters
    ----------
    frame : DataFrame or pyarrow.Table
    name : str
    dtype : numpy dtype, optional
        Convert to this type (e.g. ``float`` for a nullable column: nulls become NaN).
    """
    if isinstance(frame, pa.Table):
        values = frame.column(name)
        if pa.types.is_timestamp(values.type):
            return pc.cast(values, pa.int64()).to_numpy()
        if dtype is not None and values.null_count:
            values = pc.fill_null(pc.cast(values, pa.float64()), np.nan)
        array = values.to_numpy(zero_copy_only=False)
    else:
        series = frame[name]
        if isinstance(series.dtype, pd.DatetimeTZDtype) or np.issubdtype(series.dtype, np.datetime64):
            return pd.to_datetime(series, utc=True).dt.as_unit("ns").astype("int64").to_numpy()
        array = series.to_numpy(dtype=dtype, na_value=np.nan) if dtype is not None else series.to_numpy()
    return array if dtype is None else np.asarray(array, dtype=dtype)


def column_names(frame) -> list[str]:
    """The column names of a pandas frame or an Arrow table."""
    return list(frame.column_names) if isinstance(frame, pa.Table) else list(frame.columns)
