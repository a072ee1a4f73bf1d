"""An MCAP file as a list of records, to damage precisely and to rebuild consistently.

:class:`McapFile` parses a (clean) file into its top-level records and can write it back. Two
ways to damage it:

* bytes: :meth:`McapFile.regions` names what each byte range of the written file is (a chunk
  and its time range, a message index, the metadata record, the summary...), so that a
  mutation knows what it hit;
* content: a chunk's records are decompressed (:meth:`McapFile.chunk_records`), changed, and
  put back (:meth:`McapFile.set_chunk_records`); :meth:`McapFile.to_bytes` then re-lays the
  whole file as a writer would (compression, CRC and sizes of the chunk, every offset of the
  summary, chunk and metadata indexes, summary offsets, footer and its CRC), so the damage gets
  past the framing and the CRCs and reaches the decoder. The statistics are kept as they were
  (so a message dropped from a chunk shows as missing to a reader that checks them).
"""
from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, MetadataIndex, SummaryOffset

MAGIC = b"\x89MCAP0\r\n"
HEADER = struct.Struct("<BQ")
CHUNK_FIXED = struct.Struct("<QQQI")
MESSAGE_HEAD = struct.Struct("<HIQQ")


@dataclass
class Record:
    """One record: opcode and body (``offset``: where it was in the parsed file)."""

    opcode: int
    body: bytes
    offset: int = -1

    @property
    def size(self) -> int:
        return HEADER.size + len(self.body)

    def to_bytes(self) -> bytes:
        return HEADER.pack(self.opcode, len(self.body)) + self.body


@dataclass
class Region:
    """A byte range of the written file: ``kind`` and, for a chunk, its index and time range."""

    start: int
    end: int
    kind: str  # magic, header, metadata, chunk, message_index, data_end, schema, channel, summary, footer, other
    chunk: int | None = None
    t_first_ns: int | None = None
    t_last_ns: int | None = None


def parse_records(data: bytes, pos: int = 0) -> list[Record]:
    """Records of ``data`` from ``pos`` to its end (every record must fit)."""
    out = []
    while pos < len(data):
        opcode, length = HEADER.unpack_from(data, pos)
        body = data[pos + HEADER.size : pos + HEADER.size + length]
        if len(body) != length:
            raise ValueError(f"record at {pos} is cut")
        out.append(Record(opcode, body, pos))
        pos += HEADER.size + length
    return out


def chunk_fields(body: bytes) -> dict:
    """The fields of a chunk body, its data still compressed."""
    start, end, usize, crc = CHUNK_FIXED.unpack_from(body)
    (clen,) = struct.unpack_from("<I", body, CHUNK_FIXED.size)
    p = CHUNK_FIXED.size + 4
    compression = body[p : p + clen].decode()
    (dlen,) = struct.unpack_from("<Q", body, p + clen)
    data = body[p + clen + 8 : p + clen + 8 + dlen]
    return {"start": start, "end": end, "usize": usize, "crc": crc, "compression": compression, "data": data,
            "data_offset": p + clen + 8}


def compress(compression: str, data: bytes) -> bytes:
    if compression == "zstd":
        return zstandard.ZstdCompressor().compress(data)
    if compression == "lz4":
        return lz4.frame.compress(data)
    return data


def decompress(compression: str, data: bytes) -> bytes:
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data)
    if compression == "lz4":
        return lz4.frame.decompress(data)
    return data


def chunk_body(start: int, end: int, compression: str, raw: bytes, *, usize: int | None = None,
               crc: int | None = None, compressed: bytes | None = None) -> bytes:
    """A chunk body holding ``raw`` (the uncompressed records); sizes and CRC may be given to lie."""
    data = compress(compression, raw) if compressed is None else compressed
    name = compression.encode()
    return (CHUNK_FIXED.pack(start, end, len(raw) if usize is None else usize, zlib.crc32(raw) if crc is None else crc)
            + struct.pack("<I", len(name)) + name + struct.pack("<Q", len(data)) + data)


@dataclass
class McapFile:
    """A parsed MCAP file: data-section records (header first), summary records, footer."""

    data: list[Record]
    summary: list[Record]
    footer: Record | None

    @classmethod
    def parse(cls, blob: bytes) -> "McapFile":
        if not blob.startswith(MAGIC):
            raise ValueError("not MCAP")
        data, summary, footer, in_summary = [], [], None, False
        for record in parse_records(blob[: len(blob) - len(MAGIC)] if blob.endswith(MAGIC) else blob, len(MAGIC)):
            if record.opcode == Opcode.FOOTER:
                footer = record
            elif in_summary:
                summary.append(record)
            else:
                data.append(record)
                in_summary = record.opcode == Opcode.DATA_END
        return cls(data, summary, footer)

    # -- chunks --------------------------------------------------------------------------
    def chunk_positions(self) -> list[int]:
        """Positions in :attr:`data` of the chunk records, in file order."""
        return [i for i, r in enumerate(self.data) if r.opcode == Opcode.CHUNK]

    def chunk_records(self, k: int) -> tuple[dict, list[Record]]:
        """The fields and the records (schemas, channels, messages) of the ``k``-th chunk."""
        body = self.data[self.chunk_positions()[k]].body
        fields = chunk_fields(body)
        return fields, parse_records(decompress(fields["compression"], fields["data"]))

    def set_chunk_records(self, k: int, records: list[Record]) -> None:
        """Replace the records of the ``k``-th chunk (recompressed, CRC and sizes made right)."""
        i = self.chunk_positions()[k]
        fields = chunk_fields(self.data[i].body)
        raw = b"".join(r.to_bytes() for r in records)
        times = [MESSAGE_HEAD.unpack_from(r.body)[2] for r in records if r.opcode == Opcode.MESSAGE]
        start, end = (min(times), max(times)) if times else (fields["start"], fields["end"])
        self.data[i] = Record(Opcode.CHUNK, chunk_body(start, end, fields["compression"], raw), self.data[i].offset)

    def set_chunk_body(self, k: int, body: bytes) -> None:
        i = self.chunk_positions()[k]
        self.data[i] = Record(Opcode.CHUNK, body, self.data[i].offset)

    def messages(self) -> list[tuple[int, int, int]]:
        """``(chunk, record index in the chunk, channel id)`` of every message."""
        out = []
        for k in range(len(self.chunk_positions())):
            _, records = self.chunk_records(k)
            out += [(k, j, MESSAGE_HEAD.unpack_from(r.body)[0]) for j, r in enumerate(records) if r.opcode == Opcode.MESSAGE]
        return out

    # -- writing -------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        """The file, laid out again: every offset, size and CRC of the summary made right."""
        out = io.BytesIO()
        out.write(MAGIC)
        new_offsets: dict[int, tuple[int, int]] = {}  # old offset -> (new offset, size)
        data_records = list(self.data)
        for record in data_records:
            pos = out.tell()
            if record.opcode == Opcode.DATA_END and struct.unpack_from("<I", record.body)[0]:
                record = Record(Opcode.DATA_END, struct.pack("<I", zlib.crc32(out.getvalue())) + record.body[4:],
                                record.offset)
            out.write(record.to_bytes())
            new_offsets[record.offset] = (pos, record.size)
        summary_start = out.tell()
        summary = [self._relocated(r, new_offsets, data_records) for r in self.summary]
        summary = self._with_summary_offsets(summary, summary_start)
        summary_bytes = b"".join(r.to_bytes() for r in summary)
        out.write(summary_bytes)
        offsets_start = summary_start + sum(r.size for r in summary if r.opcode != Opcode.SUMMARY_OFFSET)
        has_offsets = any(r.opcode == Opcode.SUMMARY_OFFSET for r in summary)
        prefix = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start if summary else 0,
                             offsets_start if has_offsets else 0)
        crc = zlib.crc32(prefix, zlib.crc32(summary_bytes))
        out.write(prefix + struct.pack("<I", crc))
        out.write(MAGIC)
        return out.getvalue()

    def _relocated(self, record: Record, new_offsets: dict, data_records: list[Record]) -> Record:
        stream = ReadDataStream(io.BytesIO(record.body))
        if record.opcode == Opcode.CHUNK_INDEX:
            index = ChunkIndex.read(stream)
            if index.chunk_start_offset not in new_offsets:
                return record  # a chunk removed from the data section: its index stays as it was
            pos, size = new_offsets[index.chunk_start_offset]
            chunk = next(r for r in data_records if r.offset == index.chunk_start_offset)
            fields = chunk_fields(chunk.body)
            index.message_index_offsets = {
                channel: new_offsets.get(offset, (offset, 0))[0] for channel, offset in index.message_index_offsets.items()
            }
            index.chunk_start_offset, index.chunk_length = pos, size
            index.compressed_size, index.uncompressed_size = len(fields["data"]), fields["usize"]
            index.message_start_time, index.message_end_time = fields["start"], fields["end"]
            return _record_of(index)
        if record.opcode == Opcode.METADATA_INDEX:
            index = MetadataIndex.read(stream)
            if index.offset in new_offsets:
                index.offset, index.length = new_offsets[index.offset]
            return _record_of(index)
        return record

    @staticmethod
    def _with_summary_offsets(summary: list[Record], start: int) -> list[Record]:
        """The summary offsets recomputed for the new layout (the same groups, in the same order)."""
        body = [r for r in summary if r.opcode != Opcode.SUMMARY_OFFSET]
        wanted = [SummaryOffset.read(ReadDataStream(io.BytesIO(r.body))).group_opcode
                  for r in summary if r.opcode == Opcode.SUMMARY_OFFSET]
        if not wanted:
            return summary
        spans, pos = {}, start
        for record in body:
            first, size = spans.get(record.opcode, (pos, 0))
            spans[record.opcode] = (first, size + record.size)
            pos += record.size
        offsets, cursor = [], start
        for opcode in wanted:
            first, size = spans.get(opcode, (cursor, 0))
            offsets.append(_record_of(SummaryOffset(opcode, first, size)))
            cursor = first + size
        return body + offsets

    def regions(self) -> list[Region]:
        """What each byte range of :meth:`to_bytes` is."""
        return regions_of(self.to_bytes())


def regions_of(blob: bytes) -> list[Region]:
    """What each byte range of a file is (a file cut short ends in a region of kind ``cut``)."""
    kinds = {Opcode.HEADER: "header", Opcode.METADATA: "metadata", Opcode.MESSAGE_INDEX: "message_index",
             Opcode.DATA_END: "data_end", Opcode.SCHEMA: "schema", Opcode.CHANNEL: "channel",
             Opcode.FOOTER: "footer", Opcode.CHUNK: "chunk"}
    out = [Region(0, len(MAGIC), "magic")]
    chunk, pos, in_summary = 0, len(MAGIC), False
    while pos + HEADER.size <= len(blob):
        opcode, length = HEADER.unpack_from(blob, pos)
        end = pos + HEADER.size + length
        if end > len(blob):
            break
        kind = kinds.get(opcode, "other")
        if in_summary and kind != "footer":
            kind = "summary"
        if kind == "chunk":
            f = chunk_fields(blob[pos + HEADER.size : end])
            out.append(Region(pos, end, "chunk", chunk, f["start"], f["end"]))
            chunk += 1
        else:
            out.append(Region(pos, end, kind))
        in_summary |= opcode == Opcode.DATA_END
        pos = end
        if opcode == Opcode.FOOTER:
            break
    if pos < len(blob):
        out.append(Region(pos, len(blob), "magic" if blob[pos:] == MAGIC else "cut"))
    return out


def _record_of(value) -> Record:
    builder = RecordBuilder()
    value.write(builder)
    raw = builder.end()
    opcode, length = HEADER.unpack_from(raw)
    return Record(opcode, raw[HEADER.size :])


def message(channel: int, log_time: int, payload: bytes, sequence: int = 0) -> Record:
    """A message record."""
    return Record(Opcode.MESSAGE, MESSAGE_HEAD.pack(channel, sequence, log_time, log_time) + payload)


def message_parts(record: Record) -> tuple[int, int, int, bytes]:
    """``(channel, sequence, log_time, payload)`` of a message record."""
    channel, sequence, log_time, _ = MESSAGE_HEAD.unpack_from(record.body)
    return channel, sequence, log_time, record.body[MESSAGE_HEAD.size :]
