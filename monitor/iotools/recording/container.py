"""Robust access to MCAP files: a scan of the record framing, then chunks read in time order.

The ``mcap`` library's :func:`mcap.reader.make_reader` needs an intact summary section to seek
(without one it falls back to reading, and for time order *sorting*, the whole file in
memory), and it raises on the first damaged record. Recorded logs get truncated (a logger
killed mid-chunk) and damaged, so this module works one level lower, with the record framing
of the MCAP specification (``opcode u8, length u64, body``):

1. :func:`scan_file` walks the top-level records once, reading only small records (schemas,
   channels, metadata) and the fixed header of each chunk (time range, sizes, CRC); chunk data
   is skipped with a seek. Top-level messages (unchunked files) are grouped into byte ranges.
   A record that claims more bytes than remain, or an unreadable header, ends the scan: what
   follows is reported as lost (:class:`Loss`), what came before is kept.
2. :func:`read_unit` reads one chunk (or range of top-level records): decompression with a
   size cap, the chunk's CRC-32 checked, records parsed with bounds checks. A chunk that fails
   is skipped and reported; the others are unaffected.

Chunks of all files are then read in order of their start time (:func:`plan_units`); after
each unit, every message not yet read has ``log_time`` at or after the next unit's start
(the *watermark*), which is what lets the reader release time-ordered data while holding in
memory only the chunks that overlap in time.
"""
from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema

from monitor.errors import InputDataError

__all__ = [
    "MAGIC",
    "Loss",
    "ChannelInfo",
    "ReadUnit",
    "FileScan",
    "UnitContent",
    "scan_file",
    "plan_units",
    "read_unit",
    "MAX_CHUNK_BYTES",
    "MAX_SMALL_RECORD_BYTES",
]

MAGIC = b"\x89MCAP0\r\n"
_HEADER = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
#: Largest uncompressed chunk accepted (a larger claim is treated as corruption).
MAX_CHUNK_BYTES = 256 * 2**20
#: Largest schema / channel / metadata record accepted.
MAX_SMALL_RECORD_BYTES = 16 * 2**20
#: Top-level messages of an unchunked file are read in ranges of about this many bytes.
_LOOSE_RANGE_BYTES = 2**20
_KNOWN_OPCODES = {int(op) for op in Opcode}


@dataclass(frozen=True)
class Loss:
    """Data that could not be read, and why.

    Attributes
    ----------
    file : str
    kind : str
        ``truncated``, ``corrupt_chunk``, ``corrupt_record``, ``oversized_record``,
        ``unsupported_compression`` or ``undefined_channel``.
    detail : str
        One line for a person.
    offset : int
        Byte offset where the loss starts.
    n_bytes : int
        Bytes that could not be used.
    t_first_ns, t_last_ns : int or None
        Log-time range of the messages lost, when the file says it.
    """

    file: str
    kind: str
    detail: str
    offset: int
    n_bytes: int
    t_first_ns: int | None = None
    t_last_ns: int | None = None


@dataclass(frozen=True)
class ChannelInfo:
    """A channel of one file."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str


@dataclass(frozen=True)
class ReadUnit:
    """A chunk, or a byte range of top-level records, to be read in pass 2.

    Attributes
    ----------
    file_index : int
    offset : int
        Offset of the chunk record (or of the first record of the range).
    data_offset, data_length : int
        Bytes to read: compressed chunk data, or the raw range.
    start_ns, end_ns : int
        Log-time range of its messages.
    compression : str
        ``""``, ``"zstd"``, ``"lz4"``; ``None`` for a range of top-level records.
    uncompressed_size : int
    crc : int
        CRC-32 of the uncompressed chunk data (0: not given).
    """

    file_index: int
    offset: int
    data_offset: int
    data_length: int
    start_ns: int
    end_ns: int
    compression: str | None
    uncompressed_size: int
    crc: int


@dataclass
class FileScan:
    """What pass 1 learnt of one file (mutable while scanning, then read only)."""

    path: str
    index: int
    size: int
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    schemas: dict[int, tuple[str, str]] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    units: list[ReadUnit] = field(default_factory=list)
    losses: list[Loss] = field(default_factory=list)
    complete: bool = False
    conflicts: list[str] = field(default_factory=list)

    def register_schema(self, schema: Schema) -> None:
        """Remember a schema record (first definition wins)."""
        self.schemas.setdefault(schema.id, (schema.name, schema.encoding))

    def register_channel(self, channel: Channel) -> None:
        """Remember a channel record; a conflicting redefinition is noted and ignored."""
        name, encoding = self.schemas.get(channel.schema_id, ("", ""))
        info = ChannelInfo(channel.id, channel.topic, channel.message_encoding, name, encoding)
        known = self.channels.get(channel.id)
        if known is None:
            self.channels[channel.id] = info
        elif known.topic != info.topic:
            self.conflicts.append(
                f"{self.path}: channel {channel.id} defined as {known.topic!r} and as {info.topic!r}; first kept"
            )


@dataclass(frozen=True)
class UnitContent:
    """Records of one :class:`ReadUnit`.

    Attributes
    ----------
    data : bytes
        The uncompressed bytes; messages point into it.
    messages : list of (channel_id, log_time_ns, start, end)
        Payload of each message is ``data[start:end]``.
    channels, schemas : list
        Channel and schema records found in the unit.
    loss : Loss or None
        Set when the unit could not be read, or only in part.
    """

    data: bytes
    messages: list
    channels: list
    schemas: list
    loss: Loss | None


class _ScanStop(Exception):
    def __init__(self, loss: Loss):
        self.loss = loss


def _parse_small(opcode: int, body: bytes):
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    return Metadata.read(stream)


def scan_file(path: str | Path, index: int = 0) -> FileScan:
    """Pass 1 over one file: framing, small records, chunk headers.

    Parameters
    ----------
    path : str or Path
    index : int
        Position of the file among the inputs (kept in each :class:`ReadUnit`).

    Returns
    -------
    FileScan

    Raises
    ------
    InputDataError
        When the file is missing, empty or not an MCAP file.
    """
    path = Path(path)
    try:
        handle = open(path, "rb")
    except FileNotFoundError:
        raise InputDataError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputDataError(f"{path}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise InputDataError(f"{path}: cannot be read ({exc.strerror})") from None
    with handle:
        size = path.stat().st_size
        if size == 0:
            raise InputDataError(f"{path}: the file is empty")
        magic = handle.read(len(MAGIC))
        if magic != MAGIC:
            raise InputDataError(f"{path}: not an MCAP file (no MCAP magic at the start)")
        scan = FileScan(str(path), index, size)
        try:
            _scan_records(handle, scan)
        except _ScanStop as stop:
            scan.losses.append(stop.loss)
        return scan


def _scan_records(handle, scan: FileScan) -> None:
    pos = len(MAGIC)
    size = scan.size
    loose_start = loose_end = None
    loose_times: list[int] = []

    def close_loose():
        nonlocal loose_start, loose_end, loose_times
        if loose_start is not None:
            scan.units.append(
                ReadUnit(scan.index, loose_start, loose_start, loose_end - loose_start,
                         min(loose_times), max(loose_times), None, loose_end - loose_start, 0)
            )
        loose_start = loose_end = None
        loose_times = []

    in_summary = False
    while True:
        if pos == size:
            close_loose()
            scan.losses.append(Loss(scan.path, "truncated", "the file ends without a footer (cut short)", pos, 0))
            return
        if pos + _HEADER.size > size:
            close_loose()
            raise _ScanStop(Loss(scan.path, "truncated", f"the file ends inside a record header at byte {pos}", pos, size - pos))
        handle.seek(pos)
        head = handle.read(_HEADER.size)
        opcode, length = _HEADER.unpack(head)
        body_start = pos + _HEADER.size
        remaining = size - body_start
        if length > remaining:
            close_loose()
            raise _ScanStop(_cut_record_loss(handle, scan, pos, opcode, length, remaining))
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            close_loose()
            raise _ScanStop(Loss(scan.path, "corrupt_record", f"invalid record opcode 0x{opcode:02x} at byte {pos}; the rest of the file is unreadable", pos, size - pos))
        end = body_start + length
        if opcode == Opcode.MESSAGE and not in_summary:
            if length < _MESSAGE_HEAD.size:
                close_loose()
                raise _ScanStop(Loss(scan.path, "corrupt_record", f"message record at byte {pos} is too short", pos, size - pos))
            log_time = _MESSAGE_HEAD.unpack(handle.read(_MESSAGE_HEAD.size))[2]
            if loose_start is None:
                loose_start = pos
            loose_end = end
            loose_times.append(log_time)
            if loose_end - loose_start >= _LOOSE_RANGE_BYTES:
                close_loose()
        else:
            close_loose()
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
                _scan_small(handle, scan, pos, opcode, length)
            elif opcode == Opcode.CHUNK and not in_summary:
                scan.units.append(_chunk_unit(handle, scan, pos, length))
            elif opcode == Opcode.DATA_END:
                in_summary = True
            elif opcode == Opcode.FOOTER:
                scan.complete = True
                return
        pos = end


def _scan_small(handle, scan: FileScan, pos: int, opcode: int, length: int) -> None:
    if length > MAX_SMALL_RECORD_BYTES:
        scan.losses.append(Loss(scan.path, "oversized_record", f"{Opcode(opcode).name.lower()} record at byte {pos} claims {length} bytes; skipped", pos, length))
        return
    body = handle.read(length)
    try:
        record = _parse_small(opcode, body)
    except Exception as exc:  # noqa: BLE001 - any parse failure of a damaged record
        scan.losses.append(Loss(scan.path, "corrupt_record", f"unreadable {Opcode(opcode).name.lower()} record at byte {pos} ({type(exc).__name__}); skipped", pos, length))
        return
    if isinstance(record, Schema):
        scan.register_schema(record)
    elif isinstance(record, Channel):
        scan.register_channel(record)
    else:
        scan.metadata.append((record.name, dict(record.metadata)))


def _chunk_unit(handle, scan: FileScan, pos: int, length: int) -> ReadUnit:
    fixed = handle.read(_CHUNK_FIXED.size + 4)
    if len(fixed) < _CHUNK_FIXED.size + 4:
        raise _ScanStop(Loss(scan.path, "corrupt_record", f"chunk at byte {pos} is too short", pos, length))
    start, end, usize, crc = _CHUNK_FIXED.unpack_from(fixed)
    (clen,) = struct.unpack_from("<I", fixed, _CHUNK_FIXED.size)
    header_len = _CHUNK_FIXED.size + 4 + clen + 8
    if header_len > length:
        raise _ScanStop(Loss(scan.path, "corrupt_record", f"chunk at byte {pos} has an unreadable header", pos, length, start, end))
    rest = handle.read(clen + 8)
    compression = rest[:clen].decode("utf-8", "replace")
    (dlen,) = struct.unpack_from("<Q", rest, clen)
    data_offset = pos + _HEADER.size + header_len
    if header_len + dlen > length:
        raise _ScanStop(Loss(scan.path, "corrupt_record", f"chunk at byte {pos} claims {dlen} data bytes in a {length}-byte record", pos, length, start, end))
    return ReadUnit(scan.index, pos, data_offset, dlen, start, end, compression, usize, crc)


def _cut_record_loss(handle, scan: FileScan, pos: int, opcode: int, length: int, remaining: int) -> Loss:
    start = end = None
    if opcode == Opcode.CHUNK and remaining >= 16:
        start, end = struct.unpack("<QQ", handle.read(16))
    name = Opcode(opcode).name.lower() if opcode in _KNOWN_OPCODES else f"opcode 0x{opcode:02x}"
    if length > 4 * scan.size:
        kind = "oversized_record"
        detail = f"{name} record at byte {pos} claims {length} bytes, far more than the file holds; the rest of the file is unreadable"
    else:
        kind = "truncated"
        detail = f"the file is cut inside a {name} record at byte {pos} ({remaining} of {length} bytes present)"
    return Loss(scan.path, kind, detail, pos, _HEADER.size + remaining, start, end)


def plan_units(scans: list[FileScan]) -> list[ReadUnit]:
    """Every unit of every file, in order of start time (then file, then offset)."""
    units = [u for scan in scans for u in scan.units]
    units.sort(key=lambda u: (u.start_ns, u.file_index, u.offset))
    return units


def _decompress(unit: ReadUnit, data: bytes) -> bytes:
    if unit.compression in ("", None):
        return data
    if unit.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=unit.uncompressed_size)
    if unit.compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=unit.uncompressed_size)
        return bytes(out)
    raise ValueError(f"unsupported compression {unit.compression!r}")


def read_unit(handle, unit: ReadUnit, path: str) -> UnitContent:
    """Pass 2: the records of one unit, or what of them can be read.

    Parameters
    ----------
    handle : binary file
        Open file the unit belongs to.
    unit : ReadUnit
    path : str
        For the loss report.

    Returns
    -------
    UnitContent
    """
    def lost(kind: str, detail: str) -> UnitContent:
        return UnitContent(b"", [], [], [], Loss(path, kind, detail, unit.offset, unit.data_length, unit.start_ns, unit.end_ns))

    where = f"chunk at byte {unit.offset}" if unit.compression is not None else f"records at byte {unit.offset}"
    if unit.compression is not None:
        if unit.compression not in ("", "zstd", "lz4"):
            return lost("unsupported_compression", f"{where}: unsupported compression {unit.compression!r}; skipped")
        if unit.uncompressed_size > MAX_CHUNK_BYTES:
            return lost("oversized_record", f"{where} claims {unit.uncompressed_size} uncompressed bytes (limit {MAX_CHUNK_BYTES}); skipped")
    handle.seek(unit.data_offset)
    raw = handle.read(unit.data_length)
    if len(raw) != unit.data_length:
        return lost("truncated", f"{where}: file shorter than the chunk")
    if unit.compression is not None:
        try:
            data = _decompress(unit, raw)
        except Exception as exc:  # noqa: BLE001 - any decoder failure means a damaged chunk
            return lost("corrupt_chunk", f"{where} cannot be decompressed ({type(exc).__name__}); skipped")
        if len(data) != unit.uncompressed_size:
            return lost("corrupt_chunk", f"{where} decompresses to {len(data)} bytes, not {unit.uncompressed_size}; skipped")
        if unit.crc and zlib.crc32(data) != unit.crc:
            return lost("corrupt_chunk", f"{where} fails its CRC check; skipped")
    else:
        data = raw
    return _parse_records(data, unit, path, where)


def _parse_records(data: bytes, unit: ReadUnit, path: str, where: str) -> UnitContent:
    messages, channels, schemas = [], [], []
    pos, n = 0, len(data)
    unpack_head, unpack_msg = _HEADER.unpack_from, _MESSAGE_HEAD.unpack_from
    message_op, head_size, msg_size = int(Opcode.MESSAGE), _HEADER.size, _MESSAGE_HEAD.size
    loss = None
    while pos < n:
        if pos + head_size > n:
            loss = Loss(path, "corrupt_chunk", f"{where}: a record header is cut at byte {pos} of the chunk", unit.offset, n - pos, unit.start_ns, unit.end_ns)
            break
        opcode, length = unpack_head(data, pos)
        body = pos + head_size
        end = body + length
        if end > n:
            loss = Loss(path, "corrupt_chunk", f"{where}: a record claims {length} bytes beyond the chunk's end; the rest of the chunk is skipped", unit.offset, n - pos, unit.start_ns, unit.end_ns)
            break
        if opcode == message_op:
            if length < msg_size:
                loss = Loss(path, "corrupt_chunk", f"{where}: a message record is too short", unit.offset, n - pos, unit.start_ns, unit.end_ns)
                break
            channel_id, _, log_time, _ = unpack_msg(data, body)
            messages.append((channel_id, log_time, body + msg_size, end))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            try:
                record = _parse_small(opcode, data[body:end])
            except Exception:  # noqa: BLE001 - damaged record inside a chunk
                loss = Loss(path, "corrupt_chunk", f"{where}: an unreadable {Opcode(opcode).name.lower()} record; the rest of the chunk is skipped", unit.offset, n - pos, unit.start_ns, unit.end_ns)
                break
            (channels if opcode == Opcode.CHANNEL else schemas).append(record)
        pos = end
    return UnitContent(data, messages, channels, schemas, loss)
