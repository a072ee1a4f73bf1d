"""``results.mcap``: a replay's results as scalar JSON topics per belt, for Foxglove plot panels.

Topics, per belt (``/belt/<belt_id>/...``), each from a column of the windows (a topic whose
column a table lacks is not written, so the detection topics are absent with ``--no-detection``):

* ``identified/<column>`` for :data:`RESULT_QUANTITIES` (e.g. ``/belt/b1/identified/E_m1_MPa``);
* ``detection/risk`` (``risk``, 0..1), ``detection/level`` (``alert_level`` as 0 ok, 1 watch,
  2 warning, 3 alarm), ``detection/stiffness_change_percent`` and
  ``detection/loss_factor_change_percent`` (``stiffness_change``, ``loss_factor_change`` x 100);
* ``operating/amplitude_mm``, ``operating/frequency_Hz``, ``operating/temperature_C``: the
  operating point M, f, T.

Every message is ``{"timestamp": {"sec": S, "nsec": NS}, "value": V, "se": SE}`` of schema
``belt.ScalarResult`` (:data:`RESULT_SCHEMA`: ``belt.Scalar`` of the recordings plus an optional,
nullable ``se``); ``se`` is left out where the quantity has no standard error (risk, level,
temperature), and a value or se that is not finite is ``null``. The timestamp (and ``log_time``)
is the window's midpoint. In Foxglove, plot ``/belt/b1/identified/E_m1_MPa.value``.

The file is a standard, seekable MCAP: zstd chunks with CRCs, each followed by its message
indexes (one per channel of the chunk); a ``belt-monitor`` metadata record (generator, what the
caller gives, ``skipped_windows``); a data-section CRC; and a summary with the schema, channels,
statistics (per-channel counts), chunk indexes, metadata index and summary offsets, so that
readers can jump to a time range. Message records are built column-wise for a whole batch of
windows - the JSON text of every value in one Arrow cast (the shortest text that reads back as the
same float), the records and the message indexes laid out with Arrow and numpy; every other record
is serialised by the ``mcap`` library's record classes.
"""
from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from monitor import __version__
from monitor.detection.hysteresis import LEVELS
from monitor.identification.frames import as_table, column
from monitor.iotools.recording.container import MAGIC
from monitor.iotools.recording.payload import SCHEMAS

__all__ = ["RESULT_QUANTITIES", "ResultTopic", "OPERATING_TOPICS", "DETECTION_TOPICS", "EXTRA_TOPICS", "DRIFT_TOPICS",
           "RESULT_SCHEMA_NAME", "RESULT_SCHEMA", "METADATA_NAME", "ResultsWriter"]

#: Columns of ``windows.parquet`` written to ``results.mcap`` (each with its ``_se``).
RESULT_QUANTITIES = (
    "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta",
)


@dataclass(frozen=True)
class ResultTopic:
    """A topic ``/belt/<belt_id>/<name>`` of ``results.mcap``, from a column of the windows.

    Parameters
    ----------
    name : str
        The topic below ``/belt/<belt_id>/``.
    column : str
        The column of the value.
    se : str, optional
        The column of its standard error (left out of the messages when absent from the table).
    scale : float
        Factor applied to value and se (100 for a fraction published in percent).
    levels : tuple of str, optional
        For a text column: the value is the index of the text in ``levels`` (``null`` for another).
    """

    name: str
    column: str
    se: str | None = None
    scale: float = 1.0
    levels: tuple[str, ...] | None = None


#: The operating point: amplitude M, frequency f, temperature T.
OPERATING_TOPICS = (
    ResultTopic("operating/amplitude_mm", "amplitude_mm", "amplitude_mm_se"),
    ResultTopic("operating/frequency_Hz", "frequency_Hz", "frequency_se_Hz"),
    ResultTopic("operating/temperature_C", "temperature_C"),
)
#: Detection's outcome (columns there only when the replay ran detection).
DETECTION_TOPICS = (
    ResultTopic("detection/risk", "risk"),
    ResultTopic("detection/level", "alert_level", levels=LEVELS),
    ResultTopic("detection/stiffness_change_percent", "stiffness_change", "stiffness_change_se", 100.0),
    ResultTopic("detection/loss_factor_change_percent", "loss_factor_change", "loss_factor_change_se", 100.0),
)
#: Topics written besides ``identified/<column>`` by default.
EXTRA_TOPICS = OPERATING_TOPICS + DETECTION_TOPICS
#: The rubber's ratios to the laws per period (``drift.parquet``), at each period's middle.
DRIFT_TOPICS = tuple(ResultTopic(f"rubber/{p}_ratio", f"{p}_ratio", f"{p}_ratio_se") for p in ("E_m1", "E_m2", "eta_m"))

#: The schema of the messages: the recordings' ``belt.Scalar`` plus an optional, nullable ``se``.
RESULT_SCHEMA_NAME = "belt.ScalarResult"
_schema = json.loads(SCHEMAS["belt.Scalar"])
_schema["properties"]["se"] = {"type": ["number", "null"], "description": "standard error of value"}
RESULT_SCHEMA: bytes = json.dumps(_schema).encode()
del _schema
#: Name of the metadata record.
METADATA_NAME = "belt-monitor"

#: A message record's fixed part: opcode, record length, channel, sequence, log time, publish time.
_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                  ("log_time", "<u8"), ("publish_time", "<u8")])
_MESSAGE_FIXED = 2 + 4 + 8 + 8
#: Windows turned into records at once (keeps a batch's text far below Arrow's 2 GiB offsets).
_WINDOWS_PER_BATCH = 1 << 15
_NS = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}
_U64_MAX = 2**64 - 1
_EMPTY = pa.scalar(b"", pa.binary())
_NULL = pa.scalar(b"null", pa.binary())
#: The constant text of a message: before sec, between sec and nsec, before the value; before se.
_STAMP = (b'{"timestamp":{"sec":', b',"nsec":', b'},"value":')
_SE = b',"se":'


class ResultsWriter:
    """Streams windows into an MCAP file of scalar topics.

    Windows whose midpoint MCAP cannot hold - ``t_start`` or ``t_end`` missing, the midpoint before
    1970 or past 2**64 ns (year 2554) - are skipped and counted (:attr:`skipped`, and
    ``skipped_windows`` in the metadata record); a midpoint is never computed by an overflowing sum.

    Parameters
    ----------
    path : path
        File to write (created or replaced).
    quantities : sequence of str
        Columns published as ``identified/<column>``; a column ``<name>_se`` becomes the ``se`` field.
    chunk_bytes : int
        Uncompressed size at which a chunk is closed.
    extra_topics : sequence of ResultTopic
        Further topics (:data:`EXTRA_TOPICS`: operating point and detection).
    metadata : dict of str to str, optional
        Written in the ``belt-monitor`` metadata record (e.g. inputs, baseline), beside
        ``generator`` (``belt-monitor <version>``) and ``skipped_windows``.

    Attributes
    ----------
    topics : tuple of ResultTopic
        The topics published (where the table has their column).
    metadata : dict
        The metadata record's entries, but ``skipped_windows`` (added on closing).
    messages : int
        Messages written so far.
    skipped : int
        Windows skipped for their times.
    """

    def __init__(self, path: str | Path, quantities=RESULT_QUANTITIES, chunk_bytes: int = 1 << 20, *,
                 extra_topics=EXTRA_TOPICS, metadata: dict[str, str] | None = None):
        self.path = Path(path)
        self.quantities = tuple(quantities)
        self.topics = tuple(ResultTopic(f"identified/{q}", q, f"{q}_se") for q in self.quantities) + tuple(extra_topics)
        names = [t.name for t in self.topics]
        if len(set(names)) != len(names):
            raise ValueError(f"topics named twice: {sorted({n for n in names if names.count(n) > 1})}")
        self.metadata = {"generator": f"belt-monitor {__version__}"}
        for key, value in (metadata or {}).items():
            if not (isinstance(key, str) and isinstance(value, str)):
                raise TypeError(f"metadata must map str to str, got {key!r}: {value!r}")
            self.metadata[key] = value
        self.chunk_bytes = int(chunk_bytes)
        self._schema = Schema(id=1, data=RESULT_SCHEMA, encoding="jsonschema", name=RESULT_SCHEMA_NAME)
        self._channels: dict[tuple[str, str], Channel] = {}
        self._chunk = bytearray(_serialise(self._schema))
        self._chunk_times: list[int] = []
        self._chunk_messages: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # channel, time, offset
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}
        self._first: int | None = None
        self._last: int | None = None
        self._compress = zstandard.ZstdCompressor().compress
        self.messages = 0
        self.skipped = 0
        self._file = open(self.path, "wb")
        self._position = 0
        self._crc = 0
        self._write(MAGIC + _serialise(Header(profile="", library=f"belt-monitor {__version__}")))

    def _write(self, data) -> None:
        """Write to the data section (its CRC kept)."""
        self._file.write(data)
        self._position += len(data)
        self._crc = zlib.crc32(data, self._crc)

    def _channel(self, belt_id: str, topic: ResultTopic) -> int:
        key = (belt_id, topic.name)
        channel = self._channels.get(key)
        if channel is None:
            metadata = {"column": topic.column}
            if topic.scale != 1.0:
                metadata["scale"] = repr(topic.scale)
            if topic.levels is not None:
                metadata["levels"] = ",".join(topic.levels)
            channel = Channel(id=len(self._channels) + 1, topic=f"/belt/{belt_id}/{topic.name}",
                              message_encoding="json", metadata=metadata, schema_id=self._schema.id)
            self._channels[key] = channel
            self._chunk += _serialise(channel)
        return channel.id

    def write(self, windows, topics=None) -> None:
        """Publish the rows of a table or frame (columns ``belt_id``, ``t_start``, ``t_end`` and the topics').

        ``topics`` (default the writer's) lets other rows than windows be published, each at
        the midpoint of its ``t_start, t_end``: e.g. the rubber's daily ratios with
        :data:`DRIFT_TOPICS` (``period_start``, ``period_end`` renamed).
        """
        table = as_table(windows)
        if table.num_rows == 0:
            return
        topics = self.topics if topics is None else tuple(topics)
        belts = pc.unique(table.column("belt_id")).to_pylist()
        for belt_id in belts:
            rows = table if len(belts) == 1 else table.filter(pc.equal(table.column("belt_id"), belt_id))
            for start in range(0, rows.num_rows, _WINDOWS_PER_BATCH):
                self._write_belt(str(belt_id), rows.slice(start, _WINDOWS_PER_BATCH), topics)

    def _write_belt(self, belt_id: str, table: pa.Table, topics) -> None:
        mid, keep = _midpoints(table)
        if not keep.all():
            self.skipped += int(keep.size - np.count_nonzero(keep))
            table, mid = table.filter(pa.array(keep)), mid[keep]
        topics = [t for t in topics if t.column in table.column_names]
        if not topics or table.num_rows == 0:
            return
        channels = [self._channel(belt_id, t) for t in topics]
        sec, nsec = (_text(pa.array(v)) for v in np.divmod(mid, np.uint64(1_000_000_000)))
        stamp_length = _lengths(sec) + _lengths(nsec) + sum(map(len, _STAMP))
        records = []
        for channel, t in zip(channels, topics):
            value = _json_numbers(_values(table, t.column, t))
            pieces, length = [_STAMP[0], sec, _STAMP[1], nsec, _STAMP[2], value], stamp_length + _lengths(value)
            if t.se is not None and t.se in table.column_names:
                se = _json_numbers(_values(table, t.se, t))
                pieces += [_SE, se]
                length += len(_SE) + _lengths(se)
            records.append(pc.binary_join_element_wise(_heads(channel, mid, length + 1), *pieces, b"}", _EMPTY))
        n, k = table.num_rows, len(topics)
        order = np.arange(n * k).reshape(k, n).T.ravel()  # window by window, the topics in turn
        joined = pa.concat_arrays(records).take(pa.array(order))
        offsets = np.frombuffer(joined.buffers()[1], dtype=np.int32, count=n * k + 1, offset=joined.offset * 4)
        data = np.frombuffer(joined.buffers()[2], dtype=np.uint8)[offsets[0]:offsets[-1]]
        ends = offsets[1:].astype(np.int64) - offsets[0]
        per_record = np.tile(np.asarray(channels, dtype=np.uint16), n)
        times = np.repeat(mid, k)
        for ch in channels:
            self._counts[ch] = self._counts.get(ch, 0) + n
        self.messages += n * k
        self._append(data, ends, per_record, times, k)

    def _append(self, data: np.ndarray, ends: np.ndarray, channels: np.ndarray, times: np.ndarray,
                per_window: int) -> None:
        """Add message records to chunks, closing a chunk after the window that fills it."""
        starts = np.concatenate(([0], ends[:-1]))
        start = 0
        while start < ends.size:
            position = len(self._chunk)
            base = starts[start]
            # the first window boundary at or past the room left, so that a window stays in one chunk
            reach = int(np.searchsorted(ends, base + self.chunk_bytes - position, side="left"))
            stop = min(ends.size, (reach // per_window + 1) * per_window)
            self._chunk += memoryview(data[base:ends[stop - 1]])
            self._chunk_messages.append((channels[start:stop], times[start:stop], starts[start:stop] - base + position))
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
        offset = self._position
        encoded = _serialise(record)
        self._write(encoded)
        indexes, index_offsets = _message_indexes(*map(np.concatenate, zip(*self._chunk_messages)), self._position)
        self._write(indexes)
        self._chunk_indexes.append(ChunkIndex(
            chunk_length=len(encoded), chunk_start_offset=offset, compression="zstd",
            compressed_size=len(record.data), message_end_time=end, message_index_length=len(indexes),
            message_index_offsets=index_offsets, message_start_time=start, uncompressed_size=len(data),
        ))
        self._first = start if self._first is None else min(self._first, start)
        self._last = end if self._last is None else max(self._last, end)
        self._chunk = bytearray()
        self._chunk_times = []
        self._chunk_messages = []

    def close(self) -> None:
        """Finish the file (last chunk, metadata, summary, footer) and close it."""
        if self._file.closed:
            return
        self._finish_chunk()
        metadata_offset = self._position
        encoded = _serialise(Metadata(name=METADATA_NAME, metadata={**self.metadata,
                                                                     "skipped_windows": str(self.skipped)}))
        self._write(encoded)
        metadata_index = MetadataIndex(offset=metadata_offset, length=len(encoded), name=METADATA_NAME)
        self._file.write(_serialise(DataEnd(data_section_crc=self._crc)))
        summary_start = self._file.tell()
        groups = [
            (Opcode.SCHEMA, [self._schema]),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=0, channel_count=len(self._channels), channel_message_counts=dict(self._counts),
                chunk_count=len(self._chunk_indexes), message_count=self.messages,
                message_end_time=self._last or 0, message_start_time=self._first or 0, metadata_count=1,
                schema_count=1,
            )]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.METADATA_INDEX, [metadata_index]),
        ]
        summary, offsets = bytearray(), []
        for opcode, records in groups:
            group_start = len(summary)
            for record in records:
                summary += _serialise(record)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=len(summary) - group_start))
        offset_start = summary_start + len(summary)
        for record in offsets:
            summary += _serialise(record)
        # the summary CRC covers the summary, the summary offsets and the footer up to the CRC
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start),
                         zlib.crc32(summary))
        self._file.write(summary)
        self._file.write(_serialise(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                           summary_crc=crc)))
        self._file.write(MAGIC)
        self._file.close()

    def abort(self) -> None:
        """Close without finishing (the file is then to be discarded)."""
        if not self._file.closed:
            self._file.close()


def _midpoints(table: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """The windows' midpoints, ns since the epoch (uint64), and which of them MCAP can hold.

    ``t_start`` and ``t_end`` are timestamps (any unit) or integers (ns). The midpoint is
    ``floor((t_start + t_end) / 2)``, computed without the overflow of the sum.
    """
    ends, units = [], []
    for name in ("t_start", "t_end"):
        values = table.column(name)
        if pa.types.is_timestamp(values.type):
            units.append(_NS[values.type.unit])
        elif pa.types.is_integer(values.type):
            units.append(1)
        else:
            raise TypeError(f"{name} must be a timestamp or integer (ns) column, not {values.type}")
        ends.append(pc.cast(values, pa.int64()))
    unit = min(units)
    ends = [e if u == unit else pc.multiply_checked(e, u // unit) for e, u in zip(ends, units)]
    valid = np.asarray(pc.and_(pc.is_valid(ends[0]), pc.is_valid(ends[1])))
    a, b = (np.asarray(pc.fill_null(e, 0), dtype=np.int64) for e in ends)
    half = a // 2 + b // 2 + (a & b & 1)  # floor((a + b) / 2), in the columns' unit
    odd = (a ^ b) & 1  # the half unit floor drops
    keep = valid & (half >= 0) & (half <= (_U64_MAX - unit // 2) // unit)
    mid = half.astype(np.uint64) * np.uint64(unit) + odd.astype(np.uint64) * np.uint64(unit // 2)
    return mid, keep


def _values(table: pa.Table, name: str, topic: ResultTopic) -> np.ndarray:
    """A column as floats for a topic: text mapped to its level, scaled."""
    if topic.levels is not None:
        codes = pc.index_in(pc.cast(table.column(name), pa.string()), value_set=pa.array(topic.levels))
        return np.asarray(pc.fill_null(pc.cast(codes, pa.float64()), np.nan))
    values = column(table, name, float)
    return values * topic.scale if topic.scale != 1.0 else values


def _text(values: pa.Array) -> pa.Array:
    """Numbers as JSON text (binary): for floats, the shortest text that reads back as the same value."""
    return pc.cast(pc.cast(values, pa.string()), pa.binary())


def _json_numbers(values: np.ndarray) -> pa.Array:
    """JSON text (binary) of floats, ``null`` where not finite."""
    finite = np.isfinite(values)
    text = _text(pa.array(values))
    return text if finite.all() else pc.if_else(pa.array(finite), text, _NULL)


def _lengths(text: pa.Array) -> np.ndarray:
    """The byte length of each item of a binary array."""
    offsets = np.frombuffer(text.buffers()[1], dtype=np.int32, count=len(text) + 1, offset=text.offset * 4)
    return np.diff(offsets).astype(np.int64)


def _heads(channel: int, times: np.ndarray, payload_lengths: np.ndarray) -> pa.Array:
    """The fixed parts of message records (opcode, length, channel, sequence 0, log and publish time), as binary."""
    n = times.size
    head = np.zeros(n, dtype=_HEAD)
    head["opcode"] = int(Opcode.MESSAGE)
    head["length"] = _MESSAGE_FIXED + payload_lengths
    head["channel"] = channel
    head["log_time"] = head["publish_time"] = times
    offsets = np.arange(0, (n + 1) * _HEAD.itemsize, _HEAD.itemsize, dtype=np.int32)
    return pa.Array.from_buffers(pa.binary(), n, [None, pa.py_buffer(offsets), pa.py_buffer(head)])


def _message_indexes(channels: np.ndarray, times: np.ndarray, offsets: np.ndarray,
                     position: int) -> tuple[bytes, dict[int, int]]:
    """The message index records of a chunk's messages, one per channel, and their file offsets.

    Each record lists its channel's (log time, offset in the uncompressed chunk) pairs in log
    time order (ties in record order); ``position`` is where the first record is written.
    """
    order = np.lexsort((offsets, times, channels))
    pairs = np.empty((order.size, 2), dtype="<u8")
    pairs[:, 0], pairs[:, 1] = times[order], offsets[order]
    ids, first, counts = np.unique(channels[order], return_index=True, return_counts=True)
    out, where = bytearray(), {}
    for channel, a, m in zip(ids.tolist(), first.tolist(), counts.tolist()):
        where[channel] = position + len(out)
        out += struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + 16 * m, channel, 16 * m)
        out += pairs[a:a + m].tobytes()
    return bytes(out), where


def _serialise(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()
