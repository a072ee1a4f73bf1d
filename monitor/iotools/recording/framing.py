"""The record framing of MCAP files and what the reader learns of one file: shared values and parsers.

The MCAP specification frames every record as ``opcode u8, length u64, body``. This module
holds the values :mod:`~monitor.iotools.recording.container` (the scan and the reading of
chunks) and :mod:`~monitor.iotools.recording.index` (the file's own summary, resynchronisation
after damage, the cross-check) share: :class:`Loss`, :class:`ReadUnit`, :class:`FileScan`, and
the parsing of one chunk header, with every field checked (a header read from damaged bytes
must not be taken for a chunk).
"""
from __future__ import annotations

import io
import struct
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Metadata, Schema

from monitor.iotools.recording.limits import MAX_CHUNK_BYTES, sane_time_ns

__all__ = [
    "MAGIC",
    "HEADER",
    "MESSAGE_HEAD",
    "KNOWN_OPCODES",
    "COMPRESSIONS",
    "Loss",
    "ChannelInfo",
    "ReadUnit",
    "FileScan",
    "UnitContent",
    "ChunkHeaderError",
    "parse_small",
    "chunk_header",
    "plausible_chunk",
    "opcode_name",
    "CHUNK_HEADER_PEEK",
]

MAGIC = b"\x89MCAP0\r\n"
HEADER = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
#: Chunk compressions the reader decompresses.
COMPRESSIONS = ("", "zstd", "lz4")
#: Bytes of a chunk header read to parse it (the compression name is at most a few bytes).
CHUNK_HEADER_PEEK = _CHUNK_FIXED.size + 4 + 16 + 8


@dataclass(frozen=True)
class Loss:
    """Data that could not be read, and why.

    Attributes
    ----------
    file : str
    kind : str
        ``truncated``, ``corrupt_chunk``, ``corrupt_record``, ``oversized_record``,
        ``unsupported_compression``, ``undefined_channel``, ``missing_chunk`` (listed in the
        file's summary, not found) or ``missing_messages`` (fewer messages than the file's
        statistics list).
    detail : str
        One line for a person.
    offset : int
        Byte offset where the loss starts.
    n_bytes : int
        Bytes that could not be used.
    t_first_ns, t_last_ns : int or None
        Log-time range of the messages lost, when the file says it. Times read from damaged
        bytes are kept only when they could be true (:func:`~monitor.iotools.recording.limits.sane_time_ns`,
        first before last); otherwise both are None.
    """

    file: str
    kind: str
    detail: str
    offset: int
    n_bytes: int
    t_first_ns: int | None = None
    t_last_ns: int | None = None

    def __post_init__(self) -> None:
        first, last = sane_time_ns(self.t_first_ns), sane_time_ns(self.t_last_ns)
        if first is None or last is None or first > last:
            first = last = None
        object.__setattr__(self, "t_first_ns", first)
        object.__setattr__(self, "t_last_ns", last)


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
    record_end : int
        Offset just past the record (or the range).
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
    record_end: int = 0


@dataclass
class FileScan:
    """What pass 1 learnt of one file (mutable while scanning, then read only).

    ``losses`` are the parts that could not be read; ``conflicts`` the warnings (redefined
    channels, damage that cost no data, repairs made from the file's summary); ``index`` the
    file's own summary (:class:`monitor.iotools.recording.index.FileIndex`), when it could be
    read; ``missing_units`` the chunks it lists that are not in the file.
    """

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
    summary: object = None
    missing_units: int = 0
    metadata_offsets: set = field(default_factory=set)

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

    def warn(self, line: str) -> None:
        if line not in self.conflicts:
            self.conflicts.append(line)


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


def opcode_name(opcode: int) -> str:
    return Opcode(opcode).name.lower() if opcode in KNOWN_OPCODES else f"opcode 0x{opcode:02x}"


def parse_small(opcode: int, body: bytes):
    """A schema, channel or metadata record from its body (raises on damage)."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    return Metadata.read(stream)


class ChunkHeaderError(ValueError):
    """A chunk header that cannot be right; ``start_ns, end_ns`` as read (maybe garbage)."""

    def __init__(self, detail: str, start_ns=None, end_ns=None):
        super().__init__(detail)
        self.start_ns, self.end_ns = start_ns, end_ns


def chunk_header(head: bytes, file_index: int, pos: int, length: int) -> ReadUnit:
    """The :class:`ReadUnit` of the chunk record at ``pos`` whose body is ``length`` bytes.

    ``head`` is the start of the body (at least :data:`CHUNK_HEADER_PEEK` bytes, or all of
    it). Every field is checked against the others and against the limits: sizes that add up to
    the record, a known compression, an uncompressed size within the cap, a time range that
    could be true.

    Raises
    ------
    ChunkHeaderError
    """
    if len(head) < _CHUNK_FIXED.size + 4:
        raise ChunkHeaderError(f"chunk at byte {pos} is too short")
    start, end, usize, crc = _CHUNK_FIXED.unpack_from(head)
    (clen,) = struct.unpack_from("<I", head, _CHUNK_FIXED.size)
    header_len = _CHUNK_FIXED.size + 4 + clen + 8
    if header_len > length or clen > 16 or len(head) < header_len:
        raise ChunkHeaderError(f"chunk at byte {pos} has an unreadable header", start, end)
    compression = head[_CHUNK_FIXED.size + 4 : _CHUNK_FIXED.size + 4 + clen].decode("utf-8", "replace")
    (dlen,) = struct.unpack_from("<Q", head, _CHUNK_FIXED.size + 4 + clen)
    if header_len + dlen > length:
        raise ChunkHeaderError(f"chunk at byte {pos} claims {dlen} data bytes in a {length}-byte record", start, end)
    data_offset = pos + HEADER.size + header_len
    return ReadUnit(file_index, pos, data_offset, dlen, start, end, compression, usize, crc, pos + HEADER.size + length)


def plausible_chunk(unit: ReadUnit, exact: bool = True) -> bool:
    """Whether a parsed chunk header looks like one a writer made (used to find chunks after damage).

    ``exact``: the data ends the record (no slack), as every writer makes it.
    """
    if unit.compression not in COMPRESSIONS or unit.uncompressed_size > MAX_CHUNK_BYTES:
        return False
    if sane_time_ns(unit.start_ns) is None or sane_time_ns(unit.end_ns) is None or unit.start_ns > unit.end_ns:
        return False
    if unit.compression == "" and unit.data_length != unit.uncompressed_size:
        return False
    return not exact or unit.data_offset + unit.data_length == unit.record_end
