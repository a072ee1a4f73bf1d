"""Parquet written as tables arrive: row groups of about ``row_group`` rows, one schema."""
from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["ParquetStream"]


class ParquetStream:
    """Appends Arrow tables of one schema to one Parquet file.

    Parameters
    ----------
    path : path
        The file to write (a temporary name of :func:`monitor.iotools.files.atomic_output`).
    schema : pyarrow.Schema
        Of the file when no row arrives; otherwise the first table's is kept.
    row_group : int
        Rows gathered before a row group is written.
    """

    def __init__(self, path: str | Path, schema: pa.Schema, row_group: int = 50_000):
        self.path = Path(path)
        self.schema = schema
        self.row_group = int(row_group)
        self.rows = 0
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[pa.Table] = []
        self._pending_rows = 0

    def add(self, table: pa.Table) -> None:
        """Queue a table; a row group is written once enough rows are queued."""
        if table.num_rows == 0:
            return
        self._pending.append(table)
        self._pending_rows += table.num_rows
        if self._pending_rows >= self.row_group:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        table = pa.concat_tables(self._pending) if len(self._pending) > 1 else self._pending[0]
        self._pending, self._pending_rows = [], 0
        if self._writer is None:
            self.schema = table.schema
            self._writer = pq.ParquetWriter(self.path, self.schema)
        self._writer.write_table(table.cast(self.schema) if not table.schema.equals(self.schema) else table)
        self.rows += table.num_rows

    def close(self) -> None:
        """Write what is queued and finish the file."""
        self._flush()
        if self._writer is None:
            pq.write_table(self.schema.empty_table(), self.path)
        else:
            self._writer.close()

    def abort(self) -> None:
        """Close without finishing (the file is then to be discarded)."""
        if self._writer is not None:
            self._writer.close()
