"""``results.mcap``: identified values as scalar JSON topics per belt, for a Foxglove plot panel.

One topic per belt and quantity, ``/belt/<belt_id>/identified/<column>`` (for example
``/belt/b1/identified/E_m1_MPa``), carrying the contract's scalar shape with the standard
error beside the value: ``{"timestamp": {...}, "value": V, "se": SE}``. The timestamp (and
``log_time``) is the window's midpoint. In Foxglove, plot ``/belt/b1/identified/E_m1_MPa.value``.

The file is a standard chunked MCAP (zstd chunks with CRCs, summary with schemas, channels,
statistics and chunk indexes; no message indexes). Message records are built column-wise for a
whole batch of windows - the JSON text of every value in one Arrow cast (the shortest text that
reads back as the same float), the records laid out with numpy - so that seven messages per
window cost little beside reading the recording; every other record is serialised by the
``mcap`` library's record classes.
"""
from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics, SummaryOffset

from monitor.identification.frames import as_table, column
from monitor.iotools.recording.container import MAGIC
from monitor.iotools.recording.payload import SCHEMAS

__all__ = ["RESULT_QUANTITIES", "ResultsWriter"]

#: Columns of ``windows.parquet`` written to ``results.mcap`` (each with its ``_se``).
RESULT_QUANTITIES = (
    "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta",
)
#: A message record's fixed part: opcode, record length, channel, sequence, log time, publish time.
_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                  ("log_time", "<u8"), ("publish_time", "<u8")])
_MESSAGE_FIXED = 2 + 4 + 8 + 8
#: Records copied at once (keeps the index arrays of the copy to a few MB).
_RECORDS_PER_COPY = 8192


class ResultsWriter:
    """Streams windows into an MCAP file of scalar topics.

    Parameters
    ----------
    path : path
        File to write (created or replaced).
    quantities : sequence of str
        Columns to publish; a column ``<name>_se`` becomes the ``se`` field.
    chunk_bytes : int
        Uncompressed size at which a chunk is closed.
    """

    def __init__(self, path: str | Path, quantities=RESULT_QUANTITIES, chunk_bytes: int = 1 << 20):
        self.path = Path(path)
        self.quantities = tuple(quantities)
        self.chunk_bytes = int(chunk_bytes)
        self._file = open(self.path, "wb")
        self._file.write(MAGIC)
        self._file.write(_serialise(Header(profile="", library="belt-monitor")))
        self._schema = Schema(id=1, data=SCHEMAS["belt.Scalar"], encoding="jsonschema", name="belt.Scalar")
        self._channels: dict[tuple[str, str], Channel] = {}
        self._chunk = bytearray(_serialise(self._schema))
        self._chunk_times: list[int] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._first: int | None = None
        self._last: int | None = None
        self._compress = zstandard.ZstdCompressor().compress
        self.messages = 0

    def _channel(self, belt_id: str, quantity: str) -> int:
        key = (belt_id, quantity)
        channel = self._channels.get(key)
        if channel is None:
            channel = Channel(id=len(self._channels) + 1, topic=f"/belt/{belt_id}/identified/{quantity}",
                              message_encoding="json", metadata={}, schema_id=self._schema.id)
            self._channels[key] = channel
            self._chunk += _serialise(channel)
        return channel.id

    def write(self, windows) -> None:
        """Publish the windows of a table or frame (columns ``belt_id``, ``t_start``, ``t_end`` and the quantities)."""
        table = as_table(windows)
        if table.num_rows == 0:
            return
        belts = pc.unique(table.column("belt_id")).to_pylist()
        for belt_id in belts:
            rows = table if len(belts) == 1 else table.filter(pc.equal(table.column("belt_id"), belt_id))
            self._write_belt(str(belt_id), rows)

    def _write_belt(self, belt_id: str, table: pa.Table) -> None:
        t0, t1 = column(table, "t_start"), column(table, "t_end")
        mid = t0 + (t1 - t0) // 2  # the midpoint, without the overflow of (t0 + t1) // 2
        quantities = [q for q in self.quantities if q in table.column_names]
        if not quantities:
            return
        channels = [self._channel(belt_id, q) for q in quantities]
        sec, nsec = np.divmod(mid, 1_000_000_000)
        stamp = pc.binary_join_element_wise(
            '{"timestamp":{"sec":', pc.cast(pa.array(sec), pa.string()), ',"nsec":',
            pc.cast(pa.array(nsec), pa.string()), '},"value":', "")
        payloads = []
        for q in quantities:
            value = _json_numbers(column(table, q, float))
            se_name = f"{q}_se"
            if se_name in table.column_names:
                payloads.append(pc.binary_join_element_wise(stamp, value, ',"se":', _json_numbers(
                    column(table, se_name, float)), "}", ""))
            else:
                payloads.append(pc.binary_join_element_wise(stamp, value, "}", ""))
        n, k = table.num_rows, len(quantities)
        order = np.arange(n * k).reshape(k, n).T.ravel()  # window by window, the quantities in turn
        text = pa.concat_arrays(payloads).take(pa.array(order))
        times = np.repeat(mid, k)
        records = _message_records(np.tile(np.asarray(channels, dtype=np.uint16), n), times, text)
        for ch in channels:
            self._counts[ch] = self._counts.get(ch, 0) + n
        self.messages += n * k
        self._append(records, times, k)

    def _append(self, records: tuple[np.ndarray, np.ndarray], times: np.ndarray, per_window: int) -> None:
        """Add message records to chunks, closing a chunk after the window that fills it."""
        data, ends = records  # the bytes of all records, and where each ends
        start = 0
        while start < ends.size:
            room = self.chunk_bytes - len(self._chunk)
            base = ends[start - 1] if start else 0
            # the first window boundary at or past the room left, so that a window stays in one chunk
            reach = int(np.searchsorted(ends, base + room, side="left"))
            stop = min(ends.size, (reach // per_window + 1) * per_window)
            self._chunk += data[base:ends[stop - 1]].tobytes()
            self._chunk_times.extend((int(times[start:stop].min()), int(times[start:stop].max())))
            start = stop
            if len(self._chunk) >= self.chunk_bytes:
                self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._chunk_times:
            return
        data = bytes(self._chunk)
        start, end = min(self._chunk_times), max(self._chunk_times)
        record = Chunk(compression="zstd", data=self._compress(data), message_end_time=end, message_start_time=start,
                       uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data))
        offset = self._file.tell()
        encoded = _serialise(record)
        self._file.write(encoded)
        self._chunk_indexes.append(ChunkIndex(
            chunk_length=len(encoded), chunk_start_offset=offset, compression="zstd",
            compressed_size=len(record.data), message_end_time=end, message_index_length=0,
            message_index_offsets={}, message_start_time=start, uncompressed_size=len(data),
        ))
        self._first = start if self._first is None else min(self._first, start)
        self._last = end if self._last is None else max(self._last, end)
        self._chunk = bytearray()
        self._chunk_times = []

    def close(self) -> None:
        """Finish the file (summary, footer) and close it."""
        if self._file.closed:
            return
        self._finish_chunk()
        self._file.write(_serialise(DataEnd(data_section_crc=0)))
        summary_start = self._file.tell()
        groups = [
            (Opcode.SCHEMA, [self._schema]),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=0, channel_count=len(self._channels), channel_message_counts=dict(self._counts),
                chunk_count=len(self._chunk_indexes), message_count=self.messages,
                message_end_time=self._last or 0, message_start_time=self._first or 0, metadata_count=0,
                schema_count=1,
            )]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
        ]
        offsets = []
        for opcode, records in groups:
            group_start = self._file.tell()
            for record in records:
                self._file.write(_serialise(record))
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=group_start,
                                         group_length=self._file.tell() - group_start))
        offset_start = self._file.tell()
        for record in offsets:
            self._file.write(_serialise(record))
        self._file.write(_serialise(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=0)))
        self._file.write(MAGIC)
        self._file.close()

    def abort(self) -> None:
        """Close without finishing (the file is then to be discarded)."""
        if not self._file.closed:
            self._file.close()


def _json_numbers(values: np.ndarray) -> pa.Array:
    """JSON text of floats: the shortest that reads back as the same value, ``null`` when not finite."""
    text = pc.cast(pa.array(values), pa.string())
    return pc.if_else(pa.array(np.isfinite(values)), text, "null")


def _message_records(channels: np.ndarray, times: np.ndarray, payloads: pa.Array) -> tuple[np.ndarray, np.ndarray]:
    """MCAP message records (opcode, length, channel, sequence 0, log and publish time, payload) laid end to end.

    Returns
    -------
    data : ndarray of uint8
    ends : ndarray of int64
        The offset after each record.
    """
    offsets = np.frombuffer(payloads.buffers()[1], dtype=np.int32, count=len(payloads) + 1, offset=payloads.offset * 4)
    body = np.frombuffer(payloads.buffers()[2], dtype=np.uint8)
    lengths = np.diff(offsets).astype(np.int64)
    n = lengths.size
    head = np.zeros(n, dtype=_HEAD)
    head["opcode"] = int(Opcode.MESSAGE)
    head["length"] = _MESSAGE_FIXED + lengths
    head["channel"] = channels
    head["log_time"] = head["publish_time"] = times
    sizes = _HEAD.itemsize + lengths
    ends = np.cumsum(sizes)
    data = np.empty(int(ends[-1]) if n else 0, dtype=np.uint8)
    # each record is its fixed part then its payload: copy both in blocks of records, so that the
    # index arrays stay small whatever the batch
    for a in range(0, n, _RECORDS_PER_COPY):
        b = min(a + _RECORDS_PER_COPY, n)
        start = ends[a] - sizes[a]
        block = np.zeros(int(ends[b - 1] - start), dtype=np.uint8)
        rel = (ends[a:b] - sizes[a:b] - start).astype(np.int32)
        block[(rel[:, None] + np.arange(_HEAD.itemsize, dtype=np.int32)).ravel()] = head[a:b].view(np.uint8)
        src = body[offsets[a]:offsets[b]]
        block[np.arange(src.size, dtype=np.int32) + np.repeat(rel + _HEAD.itemsize - (offsets[a:b] - offsets[a]),
                                                              lengths[a:b])] = src
        data[start:ends[b - 1]] = block
    return data, ends


def _serialise(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()
