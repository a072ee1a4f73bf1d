"""``results.mcap``: identified values as scalar JSON topics per belt, for a Foxglove plot panel.

One topic per belt and quantity, ``/belt/<belt_id>/identified/<column>`` (for example
``/belt/b1/identified/E_m1_MPa``), carrying the contract's scalar shape with the standard
error beside the value: ``{"timestamp": {...}, "value": V, "se": SE}``. The timestamp (and
``log_time``) is the window's midpoint. In Foxglove, plot ``/belt/b1/identified/E_m1_MPa.value``.

The file is a standard chunked MCAP (zstd chunks with CRCs, summary with schemas, channels,
statistics and chunk indexes; no message indexes). Message records are packed here directly
into the chunk buffer - seven messages per window would otherwise cost as much as reading the
recording - and every other record is serialised by the ``mcap`` library's record classes.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema, Statistics, SummaryOffset

from monitor.iotools.recording.container import MAGIC
from monitor.iotools.recording.payload import SCHEMAS, json_number
from monitor.times import times_ns

__all__ = ["RESULT_QUANTITIES", "ResultsWriter"]

#: Columns of ``windows.parquet`` written to ``results.mcap`` (each with its ``_se``).
RESULT_QUANTITIES = (
    "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta",
)
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIXED = 2 + 4 + 8 + 8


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

    def write(self, windows: pd.DataFrame) -> None:
        """Publish the windows of a frame (columns ``belt_id``, ``t_start``, ``t_end`` and the quantities)."""
        if windows.empty:
            return
        mid = ((times_ns(windows["t_start"]) + times_ns(windows["t_end"])) // 2).tolist()
        belts = windows["belt_id"].astype(str).tolist()
        columns = []
        for quantity in self.quantities:
            if quantity in windows:
                se_column = f"{quantity}_se"
                values = windows[quantity].to_numpy(dtype=np.float64).tolist()
                se = windows[se_column].to_numpy(dtype=np.float64).tolist() if se_column in windows else None
                columns.append((quantity, values, se))
        chunk = self._chunk
        pack = _MESSAGE.pack
        counts = self._counts
        for i, t in enumerate(mid):
            sec, nsec = divmod(t, 1_000_000_000)
            stamp = f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"value":'
            for quantity, values, se in columns:
                channel = self._channel(belts[i], quantity)
                text = stamp + json_number(values[i]) + (f',"se":{json_number(se[i])}}}' if se is not None else "}")
                payload = text.encode()
                chunk += pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(payload), channel, 0, t, t)
                chunk += payload
                counts[channel] = counts.get(channel, 0) + 1
            self._chunk_times.append(t)
            self.messages += len(columns)
            if len(chunk) >= self.chunk_bytes:
                self._finish_chunk()
                chunk = self._chunk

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


def _serialise(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()
