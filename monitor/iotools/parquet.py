"""Parquet written as frames arrive: row groups of about ``row_group`` rows, schema from the first frame."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["ParquetStream"]


class ParquetStream:
    """Appends frames to one Parquet file.

    Parameters
    ----------
    path : path
        The file to write (a temporary name of :func:`monitor.iotools.files.atomic_output`).
    empty : DataFrame
        Written when no row arrives, so that the file always has the right columns.
    row_group : int
        Rows gathered before a row group is written.
    """

    def __init__(self, path: str | Path, empty: pd.DataFrame, row_group: int = 50_000):
        self.path = Path(path)
        self.empty = empty
        self.row_group = int(row_group)
        self.rows = 0
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[pd.DataFrame] = []
        self._pending_rows = 0

    def add(self, frame: pd.DataFrame) -> None:
        """Queue a frame; a row group is written once enough rows are queued."""
        if frame.empty:
            return
        self._pending.append(frame)
        self._pending_rows += len(frame)
        if self._pending_rows >= self.row_group:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        frame = pd.concat(self._pending, ignore_index=True)
        self._pending, self._pending_rows = [], 0
        if self._writer is None:
            table = pa.Table.from_pandas(frame, preserve_index=False)
            self._writer = pq.ParquetWriter(self.path, table.schema)
        else:
            table = pa.Table.from_pandas(frame, schema=self._writer.schema, preserve_index=False)
        self._writer.write_table(table)
        self.rows += len(frame)

    def close(self) -> None:
        """Write what is queued and finish the file."""
        self._flush()
        if self._writer is None:
            self.empty.to_parquet(self.path, index=False)
        else:
            self._writer.close()

    def abort(self) -> None:
        """Close without finishing (the file is then to be discarded)."""
        if self._writer is not None:
            self._writer.close()
