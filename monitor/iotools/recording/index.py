"""A file's own summary (chunk indexes, statistics), and what the reader does with it.

An MCAP writer ends the file with a summary section: a *chunk index* per chunk (offset, length,
time range, sizes), *statistics* (messages per channel), a *metadata index*, and a footer
holding a CRC of it all. The data section can be damaged or cut in ways its framing does not
show (a chunk removed, a chunk's opcode flipped to an extension opcode that readers skip), and
its framing can be damaged so that the records after the damage cannot be found by walking the
file. Three uses of the summary cover this:

1. :func:`resync` - after a damaged record, where the next record starts: the next offset the
   summary names that holds a plausible record, else the next position where a byte search
   finds one (a chunk header whose every field checks out, a message on a known channel, the
   data end, the footer). What lies between is reported lost; the rest of the file is used.
2. :func:`cross_check` - every chunk the summary lists must have been found: a chunk found at
   another offset (bytes removed or inserted before it) is matched by its sizes and times; a
   chunk whose record header is damaged (opcode or length) is read where the summary puts it
   (its CRC still guards its content); any other is a loss (``missing_chunk``) with the
   summary's time range. Damaged bytes in which the summary lists no lost chunk cost no data:
   they are a warning, not a loss.
3. The statistics' message counts per channel are compared with what was read
   (:meth:`monitor.iotools.recording.reader.RecordingReader`): fewer messages than listed, with
   no other loss in the file to explain it, is a loss (``missing_messages``).

The summary is used only when it can be trusted: its CRC matches (or none was written) and its
records parse to the footer.
"""
from __future__ import annotations

import bisect
import io
import re
import struct
import zlib
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, MetadataIndex, Statistics

from monitor.iotools.recording.framing import (
    CHUNK_HEADER_PEEK,
    HEADER,
    KNOWN_OPCODES,
    MAGIC,
    MESSAGE_HEAD,
    ChunkHeaderError,
    FileScan,
    Loss,
    ReadUnit,
    chunk_header,
    plausible_chunk,
)
from monitor.iotools.recording.limits import MAX_CHUNK_BYTES, MAX_MESSAGE_BYTES, MAX_SMALL_RECORD_BYTES, sane_time_ns

__all__ = ["ChunkEntry", "FileIndex", "footer_index", "index_from_records", "resync", "cross_check", "FOOTER_BYTES"]

#: The footer record and the closing magic: the last bytes of a complete file.
FOOTER_BYTES = HEADER.size + 20 + len(MAGIC)
_FOOTER = struct.Struct("<QQI")
#: Largest summary section read from the footer's offset (a summary is about 100 bytes per chunk).
_MAX_SUMMARY_BYTES = 256 * 2**20
_SEARCH_BLOCK = 1 << 20
_CANDIDATES = re.compile(b"[\x02\x05\x06\x0f]")
_SUMMARY_OPCODES = frozenset(int(op) for op in (
    Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX, Opcode.METADATA_INDEX,
    Opcode.STATISTICS, Opcode.SUMMARY_OFFSET, Opcode.FOOTER,
))


@dataclass(frozen=True)
class ChunkEntry:
    """One chunk index of the summary (offsets of the whole chunk record, header included)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass
class FileIndex:
    """What a file's summary says: its chunks, messages per channel, metadata records."""

    chunks: list = field(default_factory=list)
    channel_counts: dict | None = None
    metadata: list = field(default_factory=list)  # (name, offset, length)
    _offsets: list | None = field(default=None, repr=False, compare=False)

    def known_offsets(self) -> list[int]:
        """Offsets where the summary says a record starts (chunks, the records after them, metadata), sorted."""
        if self._offsets is None:
            offsets = {c.offset for c in self.chunks} | {c.offset + c.length for c in self.chunks}
            offsets |= {offset for _, offset, _ in self.metadata}
            self._offsets = sorted(offsets)
        return self._offsets


def index_from_records(records: list[tuple[int, bytes]]) -> FileIndex:
    """The index of the summary records ``(opcode, body)`` (unreadable ones are left out)."""
    index = FileIndex()
    for opcode, body in records:
        stream = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.CHUNK_INDEX:
                c = ChunkIndex.read(stream)
                index.chunks.append(ChunkEntry(c.chunk_start_offset, c.chunk_length, c.message_start_time,
                                               c.message_end_time, c.compression, c.compressed_size,
                                               c.uncompressed_size))
            elif opcode == Opcode.STATISTICS:
                index.channel_counts = dict(Statistics.read(stream).channel_message_counts)
            elif opcode == Opcode.METADATA_INDEX:
                m = MetadataIndex.read(stream)
                index.metadata.append((m.name, m.offset, m.length))
        except Exception:  # noqa: BLE001 - a record the CRC did not protect: left out
            continue
    return index


def summary_crc_ok(handle, start: int, footer_pos: int, footer_body: bytes) -> bool:
    """Whether the summary section ``[start, footer_pos)`` matches the footer's CRC (True when none was written)."""
    _, _, crc = _FOOTER.unpack_from(footer_body)
    if crc == 0:
        return True
    if footer_pos - start > _MAX_SUMMARY_BYTES:
        return False
    handle.seek(start)
    value = zlib.crc32(handle.read(footer_pos - start))
    value = zlib.crc32(HEADER.pack(Opcode.FOOTER, 20) + footer_body[:16], value)
    return value == crc


def footer_index(handle, size: int) -> FileIndex | None:
    """The index of the summary the footer points at, or None (no footer, damaged, CRC mismatch)."""
    if size < len(MAGIC) + FOOTER_BYTES:
        return None
    footer_pos = size - FOOTER_BYTES
    handle.seek(footer_pos)
    tail = handle.read(FOOTER_BYTES)
    opcode, length = HEADER.unpack_from(tail)
    if opcode != Opcode.FOOTER or length != 20 or tail[-len(MAGIC):] != MAGIC:
        return None
    body = tail[HEADER.size : HEADER.size + 20]
    start = _FOOTER.unpack_from(body)[0]
    if not len(MAGIC) < start < footer_pos or footer_pos - start > _MAX_SUMMARY_BYTES:
        return None
    if not summary_crc_ok(handle, start, footer_pos, body):
        return None
    handle.seek(start)
    data = handle.read(footer_pos - start)
    records, pos = [], 0
    while pos < len(data):
        if pos + HEADER.size > len(data):
            return None
        opcode, length = HEADER.unpack_from(data, pos)
        end = pos + HEADER.size + length
        if opcode not in _SUMMARY_OPCODES or end > len(data):
            return None
        records.append((opcode, data[pos + HEADER.size : end]))
        pos = end
    return index_from_records(records)


# -- resynchronisation -------------------------------------------------------------------------
def _peek(handle, offset: int, n: int) -> bytes:
    handle.seek(offset)
    return handle.read(n)


def plausible_record(handle, scan: FileScan, offset: int, in_summary: bool = False) -> bool:
    """Whether a record that a writer could have made starts at ``offset`` (see the module docstring)."""
    size = scan.size
    head = _peek(handle, offset, HEADER.size + CHUNK_HEADER_PEEK)
    if len(head) < HEADER.size:
        return False
    opcode, length = HEADER.unpack_from(head)
    if opcode not in KNOWN_OPCODES or length > size - offset - HEADER.size:
        return False
    if opcode == Opcode.FOOTER:
        return length == 20 and offset + FOOTER_BYTES == size
    if opcode == Opcode.DATA_END:
        return length == 4 and _next_is_record(handle, scan, offset + HEADER.size + 4)
    if opcode == Opcode.CHUNK:
        if in_summary:
            return False
        try:
            unit = chunk_header(head[HEADER.size :], scan.index, offset, length)
        except ChunkHeaderError:
            return False
        return plausible_chunk(unit)
    if opcode == Opcode.MESSAGE:
        if in_summary or not MESSAGE_HEAD.size <= length <= MAX_MESSAGE_BYTES + MESSAGE_HEAD.size:
            return False
        channel_id, _, log_time, _ = MESSAGE_HEAD.unpack_from(head, HEADER.size)
        return channel_id in scan.channels and sane_time_ns(log_time) is not None \
            and _next_is_record(handle, scan, offset + HEADER.size + length)
    if length > MAX_SMALL_RECORD_BYTES:
        return False
    return _next_is_record(handle, scan, offset + HEADER.size + length)


def _next_is_record(handle, scan: FileScan, offset: int) -> bool:
    """The bytes at ``offset`` start a record whose length fits the file (or the file ends there)."""
    if offset == scan.size:
        return True
    head = _peek(handle, offset, HEADER.size)
    if len(head) < HEADER.size:
        return False
    opcode, length = HEADER.unpack_from(head)
    return opcode in KNOWN_OPCODES and length <= scan.size - offset - HEADER.size


def resync(handle, scan: FileScan, damaged_at: int, known: FileIndex | None, in_summary: bool = False) -> int | None:
    """Where the next readable record after the damaged one at ``damaged_at`` starts, or None.

    The offsets the file's summary names come first; else a byte search (module docstring).
    """
    if known is not None:
        offsets = known.known_offsets()
        for offset in offsets[bisect.bisect_right(offsets, damaged_at) :]:
            if offset < scan.size and plausible_record(handle, scan, offset, in_summary):
                return offset
    start = damaged_at + 1
    while start < scan.size:
        block = _peek(handle, start, _SEARCH_BLOCK)
        for match in _CANDIDATES.finditer(block):
            i = match.start()
            offset = start + i
            if i + HEADER.size <= len(block) and HEADER.unpack_from(block, i)[1] > scan.size - offset - HEADER.size:
                continue  # the usual case, decided from the block: a length beyond the file
            if plausible_record(handle, scan, offset, in_summary):
                return offset
        start += max(len(block), 1)
    return None


# -- the cross-check ---------------------------------------------------------------------------
def _same_chunk(unit: ReadUnit, entry: ChunkEntry) -> bool:
    return (unit.compression == entry.compression and unit.data_length == entry.compressed_size
            and unit.uncompressed_size == entry.uncompressed_size)


def _chunk_at(handle, scan: FileScan, entry: ChunkEntry) -> ReadUnit | None:
    """The chunk the summary lists at ``entry.offset``, read past a damaged record header, or None.

    The chunk header there must agree with the index in everything (sizes, compression, times).
    """
    if entry.length < HEADER.size or entry.offset + entry.length > scan.size or entry.offset < len(MAGIC):
        return None
    head = _peek(handle, entry.offset + HEADER.size, CHUNK_HEADER_PEEK)
    try:
        unit = chunk_header(head, scan.index, entry.offset, entry.length - HEADER.size)
    except ChunkHeaderError:
        return None
    if not _identical(unit, entry) or unit.uncompressed_size > MAX_CHUNK_BYTES:
        return None
    return unit


def _identical(unit: ReadUnit, entry: ChunkEntry) -> bool:
    return _same_chunk(unit, entry) and (unit.start_ns, unit.end_ns) == (entry.start_ns, entry.end_ns)


def _identity(chunk) -> tuple:
    """What tells a chunk (a unit or an index entry) from another: compression, sizes, time range."""
    if isinstance(chunk, ReadUnit):
        return chunk.compression, chunk.data_length, chunk.uncompressed_size, chunk.start_ns, chunk.end_ns
    return chunk.compression, chunk.compressed_size, chunk.uncompressed_size, chunk.start_ns, chunk.end_ns


def _with_index_times(unit: ReadUnit, entry: ChunkEntry) -> ReadUnit:
    return ReadUnit(unit.file_index, unit.offset, unit.data_offset, unit.data_length, entry.start_ns, entry.end_ns,
                    unit.compression, unit.uncompressed_size, unit.crc, unit.record_end)


def cross_check(handle, scan: FileScan, index: FileIndex, damaged: list[Loss]) -> None:
    """Match the chunks the summary lists with those found (module docstring); settle ``damaged``.

    ``damaged`` are the losses the scan recorded for damaged framing. When the summary lists
    chunks, each of them is found, read past its damaged header or reported lost, so these
    become warnings; otherwise they stay losses. Units, losses and warnings are added to ``scan``.
    """
    if not index.chunks:
        scan.losses.extend(damaged)
        return
    chunks = [u for u in scan.units if u.compression is not None]
    unmatched = dict(enumerate(chunks))
    by_identity: dict[tuple, list[int]] = {}
    by_offset: dict[int, list[int]] = {}
    for i, u in enumerate(chunks):
        by_identity.setdefault(_identity(u), []).append(i)
        by_offset.setdefault(u.offset, []).append(i)
    replaced: dict[int, ReadUnit] = {}
    pending = []
    shifted = 0
    # 1. identical chunks (sizes and times), at the same offset or elsewhere
    for entry in index.chunks:
        same = [i for i in by_identity.get(_identity(entry), ()) if i in unmatched]
        if not same:
            pending.append(entry)
            continue
        i = next((i for i in same if unmatched[i].offset == entry.offset), same[0])
        shifted += unmatched[i].offset != entry.offset
        del unmatched[i]
    # 2. the same chunk at the same offset with a damaged time range; 3. a damaged record header
    recovered: list[ReadUnit] = []
    for entry in pending:
        i = next((i for i in by_offset.get(entry.offset, ()) if i in unmatched and _same_chunk(unmatched[i], entry)), None)
        if i is not None and sane_time_ns(entry.start_ns) is not None and sane_time_ns(entry.end_ns) is not None \
                and entry.start_ns <= entry.end_ns:
            replaced[id(unmatched.pop(i))] = None
            recovered.append(_with_index_times(chunks[i], entry))
            scan.warn(f"{scan.path}: chunk at byte {entry.offset}: its time range is damaged; the summary's is used")
            continue
        unit = _chunk_at(handle, scan, entry)
        if unit is not None:
            recovered.append(unit)
            scan.warn(f"{scan.path}: chunk at byte {entry.offset}: its record header is damaged; read where the "
                      "file's summary puts it")
            continue
        scan.missing_units += 1
        scan.losses.append(Loss(scan.path, "missing_chunk",
                                f"a chunk the file's summary lists at byte {entry.offset} ({entry.length} bytes) is "
                                "missing or unreadable", entry.offset, entry.length, entry.start_ns, entry.end_ns))
    if shifted:
        scan.warn(f"{scan.path}: {shifted} chunk(s) found away from the offsets the file's summary gives "
                  "(bytes removed or inserted before them)")
    spans = [(u.offset, u.record_end) for u in recovered]
    kept = []
    for unit in scan.units:
        if id(unit) in replaced:
            continue
        if any(a < max(unit.record_end, unit.offset + 1) and unit.offset < b for a, b in spans):
            continue  # the bytes of a recovered chunk, misread (e.g. as top-level messages)
        kept.append(unit)
    scan.units = kept + recovered
    for loss in damaged:
        scan.warn(f"{loss.file}: {loss.detail}; the file's summary accounts for every chunk there")
