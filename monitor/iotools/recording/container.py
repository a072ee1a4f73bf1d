"""Robust access to MCAP files: a scan of the record framing, then chunks read in time order.

The ``mcap`` library's :func:`mcap.reader.make_reader` needs an intact summary section to seek
(without one it falls back to reading, and for time order *sorting*, the whole file in
memory), and it raises on the first damaged record. Recorded logs get truncated (a logger
killed mid-chunk) and damaged, so this module works one level lower, with the record framing
of the MCAP specification (``opcode u8, length u64, body``):

1. :func:`scan_file` walks the top-level records once, reading only small records (schemas,
   channels, metadata) and the fixed header of each chunk (time range, sizes, CRC); chunk data
   is skipped with a seek. Top-level messages (unchunked files) are grouped into byte ranges.
   A damaged record (an opcode no writer uses, a length beyond the file or that does not add
   up, a chunk header that cannot be right) is reported lost (:class:`Loss`) and the scan
   resumes at the next record it can find (:func:`monitor.iotools.recording.index.resync`);
   the file's own summary is then cross-checked against what was found
   (:func:`monitor.iotools.recording.index.cross_check`): chunks it lists that were not found
   are read where it puts them, or reported lost.
2. :func:`read_unit` reads one chunk (or range of top-level records): decompression bounded
   by the chunk's declared size, itself capped (:data:`~monitor.iotools.recording.limits.MAX_CHUNK_BYTES`),
   the chunk's CRC-32 checked, records parsed with bounds checks. A chunk that fails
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
from pathlib import Path

from mcap.opcode import Opcode
from mcap.records import Channel, Schema

from monitor.errors import InputDataError
from monitor.iotools.recording.framing import (
    CHUNK_HEADER_PEEK,
    HEADER,
    KNOWN_OPCODES,
    MAGIC,
    MESSAGE_HEAD,
    ChannelInfo,
    ChunkHeaderError,
    FileScan,
    Loss,
    ReadUnit,
    UnitContent,
    chunk_header,
    opcode_name,
    parse_small,
    plausible_chunk,
)
from monitor.iotools.recording.index import (
    FOOTER_BYTES,
    cross_check,
    footer_index,
    index_from_records,
    resync,
    summary_crc_ok,
)
from monitor.iotools.recording.limits import MAX_CHUNK_BYTES, MAX_SMALL_RECORD_BYTES, sane_time_ns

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

_HEADER = HEADER
_MESSAGE_HEAD = MESSAGE_HEAD
#: Top-level messages of an unchunked file are read in ranges of about this many bytes.
_LOOSE_RANGE_BYTES = 2**20
_KNOWN_OPCODES = KNOWN_OPCODES
#: Longest data-end record accepted (its one field is 4 bytes; later versions may add some).
_MAX_DATA_END = 64


def scan_file(path: str | Path, index: int = 0) -> FileScan:
    """Pass 1 over one file: framing, small records, chunk headers, the file's summary.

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
        known = footer_index(handle, size)
        walker = _Walker(handle, scan, known)
        walker.run()
        summary = walker.summary_index() or known
        if summary is not None:
            cross_check(handle, scan, summary, walker.damaged)
            _check_metadata(handle, scan, summary)
        else:
            scan.losses.extend(walker.damaged)
        scan.summary = summary
        return scan


class _Walker:
    """Walks the records of one file (pass 1), resynchronising after damage."""

    def __init__(self, handle, scan: FileScan, known):
        self.handle, self.scan, self.known = handle, scan, known
        self.damaged: list[Loss] = []
        self.summary_records: list[tuple[int, bytes]] = []
        self.summary_start: int | None = None
        self.summary_trusted = False
        self._loose_start = self._loose_end = None
        self._loose_times: list[int] = []

    def close_loose(self) -> None:
        if self._loose_start is not None:
            times = [t for t in self._loose_times if sane_time_ns(t) is not None] or [0]
            length = self._loose_end - self._loose_start
            self.scan.units.append(ReadUnit(self.scan.index, self._loose_start, self._loose_start, length,
                                            min(times), max(times), None, length, 0, self._loose_end))
        self._loose_start = self._loose_end = None
        self._loose_times = []

    def summary_index(self):
        if not self.summary_trusted or not self.summary_records:
            return None
        return index_from_records(self.summary_records)

    def run(self) -> None:
        handle, scan = self.handle, self.scan
        pos, size = len(MAGIC), scan.size
        in_summary = False
        while True:
            if pos == size or pos + _HEADER.size > size:
                self.close_loose()
                if in_summary:
                    scan.warn(f"{scan.path}: the file ends inside its summary section (no footer); no data is lost")
                elif pos == size:
                    scan.losses.append(Loss(scan.path, "truncated", "the file ends without a footer (cut short)", pos, 0))
                else:
                    scan.losses.append(Loss(scan.path, "truncated", f"the file ends inside a record header at byte {pos}",
                                            pos, size - pos))
                return
            handle.seek(pos)
            head = handle.read(_HEADER.size + CHUNK_HEADER_PEEK)
            opcode, length = _HEADER.unpack_from(head)
            body_start = pos + _HEADER.size
            end = body_start + length
            if opcode != Opcode.CHUNK and not in_summary and length <= size - body_start \
                    and self._chunk_in_disguise(pos, opcode, length, head):
                opcode, problem = Opcode.CHUNK, None
            else:
                problem = self._problem(pos, opcode, length, head, in_summary)
            if problem is not None:
                self.close_loose()
                nxt = resync(handle, scan, pos, self.known, in_summary)
                self._damage(pos, opcode, length, problem, nxt, in_summary)
                if nxt is None:
                    return
                pos = nxt
                continue
            if opcode == Opcode.MESSAGE and not in_summary:
                log_time = _MESSAGE_HEAD.unpack_from(head, _HEADER.size)[2]
                if self._loose_start is None:
                    self._loose_start = pos
                self._loose_end = end
                self._loose_times.append(log_time)
                if self._loose_end - self._loose_start >= _LOOSE_RANGE_BYTES:
                    self.close_loose()
            else:
                self.close_loose()
                if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
                    _scan_small(handle, scan, pos, opcode, length)
                elif opcode == Opcode.CHUNK and not in_summary:
                    scan.units.append(self._chunk)
                    slack = self._chunk.record_end - self._chunk.data_offset - self._chunk.data_length
                    if slack:  # writers end a chunk record with its data: its header may be damaged
                        self.damaged.append(Loss(
                            scan.path, "corrupt_record", f"chunk at byte {pos}: {slack} bytes of its record follow its "
                            "data and are not read (a damaged header?)", self._chunk.data_offset + self._chunk.data_length,
                            slack, self._chunk.start_ns, self._chunk.end_ns))
                elif opcode == Opcode.DATA_END:
                    in_summary = True
                    self.summary_start = end
                elif opcode == Opcode.FOOTER:
                    scan.complete = True
                    self._footer(pos, head[_HEADER.size : _HEADER.size + 20])
                    return
                elif in_summary and opcode in (Opcode.CHUNK_INDEX, Opcode.STATISTICS, Opcode.METADATA_INDEX) \
                        and length <= MAX_SMALL_RECORD_BYTES:
                    handle.seek(body_start)
                    self.summary_records.append((opcode, handle.read(length)))
            pos = end

    def _chunk_in_disguise(self, pos: int, opcode: int, length: int, head: bytes) -> bool:
        """A record whose opcode was damaged but whose body is a chunk: every field of its header checks out
        (sizes adding up to the record exactly, a known compression, times that could be true)."""
        if length < 64:
            return False
        try:
            unit = chunk_header(head[_HEADER.size :], self.scan.index, pos, length)
        except ChunkHeaderError:
            return False
        if not plausible_chunk(unit):
            return False
        self._chunk = unit
        self.scan.warn(f"{self.scan.path}: the record at byte {pos} has opcode 0x{opcode:02x} but is a chunk "
                       "(its header checks out); read as one")
        return True

    def _problem(self, pos: int, opcode: int, length: int, head: bytes, in_summary: bool) -> str | None:
        """Why the record at ``pos`` cannot be right, or None."""
        self._bad_chunk = None
        remaining = self.scan.size - pos - _HEADER.size
        if length > remaining:
            return "cut"
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            return f"invalid record opcode 0x{opcode:02x} at byte {pos}"
        if opcode == Opcode.HEADER and pos != len(MAGIC):
            return f"a second header record at byte {pos}"
        if opcode == Opcode.FOOTER and (length != 20 or pos + FOOTER_BYTES != self.scan.size):
            return f"a footer record at byte {pos} that does not end the file"
        if opcode == Opcode.DATA_END and length > _MAX_DATA_END:
            return f"a data-end record at byte {pos} claiming {length} bytes"
        if in_summary:
            return None
        if opcode == Opcode.MESSAGE and length < _MESSAGE_HEAD.size:
            return f"message record at byte {pos} is too short"
        if opcode == Opcode.CHUNK:
            try:
                self._chunk = chunk_header(head[_HEADER.size :], self.scan.index, pos, length)
            except ChunkHeaderError as exc:
                self._bad_chunk = exc
                return str(exc)
        return None

    def _damage(self, pos: int, opcode: int, length: int, problem: str, nxt: int | None, in_summary: bool) -> None:
        scan = self.scan
        stop = scan.size if nxt is None else nxt
        resumed = "the rest of the file is unreadable" if nxt is None else f"reading resumed at byte {nxt}"
        start_ns = end_ns = None
        if opcode == Opcode.CHUNK:
            exc = getattr(self, "_bad_chunk", None)
            if problem == "cut":
                self.handle.seek(pos + _HEADER.size)
                times = self.handle.read(16)
                if len(times) == 16:
                    start_ns, end_ns = struct.unpack("<QQ", times)
            elif exc is not None:
                start_ns, end_ns = exc.start_ns, exc.end_ns
        if problem == "cut":
            name = opcode_name(opcode)
            if length > 4 * scan.size:
                kind = "oversized_record"
                detail = f"{name} record at byte {pos} claims {length} bytes, far more than the file holds; {resumed}"
            elif nxt is None:
                kind = "truncated"
                detail = (f"the file is cut inside a {name} record at byte {pos} "
                          f"({scan.size - pos - _HEADER.size} of {length} bytes present)")
            else:
                kind = "corrupt_record"
                detail = f"{name} record at byte {pos} claims {length} bytes, past the next records; {resumed}"
        else:
            kind = "corrupt_record"
            detail = f"{problem}; {resumed}"
        if in_summary:
            scan.warn(f"{scan.path}: damaged summary section ({detail}); no data is lost")
            return
        self.damaged.append(Loss(scan.path, kind, detail, pos, stop - pos, start_ns, end_ns))

    def _footer(self, pos: int, body: bytes) -> None:
        if self.summary_start is None or not self.summary_records:
            return
        if summary_crc_ok(self.handle, self.summary_start, pos, body):
            self.summary_trusted = True
        else:
            self.scan.warn(f"{self.scan.path}: the file's summary fails its CRC check; it is not used to check what was read")


def _check_metadata(handle, scan: FileScan, summary) -> None:
    """Read the metadata records the summary lists that the walk did not find (their framing damaged)."""
    for name, offset, length in summary.metadata:
        if offset in scan.metadata_offsets:
            continue
        if length < _HEADER.size or length > MAX_SMALL_RECORD_BYTES or offset + length > scan.size:
            scan.warn(f"{scan.path}: the {name!r} metadata record the file's summary lists at byte {offset} is missing")
            continue
        handle.seek(offset + _HEADER.size)
        try:
            record = parse_small(Opcode.METADATA, handle.read(length - _HEADER.size))
        except Exception:  # noqa: BLE001 - a damaged record
            record = None
        if record is None or record.name != name:
            scan.warn(f"{scan.path}: the {name!r} metadata record the file's summary lists at byte {offset} is "
                      "unreadable")
            continue
        scan.metadata.append((record.name, dict(record.metadata)))
        scan.metadata_offsets.add(offset)
        scan.warn(f"{scan.path}: the {name!r} metadata record at byte {offset} was read where the file's summary "
                  "puts it (its record header is damaged)")


def _scan_small(handle, scan: FileScan, pos: int, opcode: int, length: int) -> None:
    if length > MAX_SMALL_RECORD_BYTES:
        scan.losses.append(Loss(scan.path, "oversized_record", f"{opcode_name(opcode)} record at byte {pos} claims {length} bytes; skipped", pos, length))
        return
    handle.seek(pos + _HEADER.size)
    body = handle.read(length)
    try:
        record = parse_small(opcode, body)
    except Exception as exc:  # noqa: BLE001 - any parse failure of a damaged record
        scan.losses.append(Loss(scan.path, "corrupt_record", f"unreadable {opcode_name(opcode)} record at byte {pos} ({type(exc).__name__}); skipped", pos, length))
        return
    if isinstance(record, Schema):
        scan.register_schema(record)
    elif isinstance(record, Channel):
        scan.register_channel(record)
    else:
        scan.metadata.append((record.name, dict(record.metadata)))
        scan.metadata_offsets.add(pos)


def plan_units(scans: list[FileScan]) -> list[ReadUnit]:
    """Every unit of every file, in order of start time (then file, then offset)."""
    units = [u for scan in scans for u in scan.units]
    units.sort(key=lambda u: (u.start_ns, u.file_index, u.offset))
    return units


def _decompress(unit: ReadUnit, data: bytes) -> bytes:
    """The chunk's data, at most one byte more than it declares (so that a longer one is seen, at no cost)."""
    if unit.compression in ("", None):
        return data
    limit = unit.uncompressed_size + 1
    if unit.compression == "zstd":
        import zstandard

        # streamed: a frame header declaring a huge content size allocates nothing
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True)
        parts, total = [], 0
        while total < limit:
            part = reader.read(min(limit - total, 1 << 20))
            if not part:
                break
            parts.append(part)
            total += len(part)
        return b"".join(parts)
    if unit.compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=limit)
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
        if len(data) > unit.uncompressed_size:
            return lost("corrupt_chunk", f"{where} decompresses to more than the {unit.uncompressed_size} bytes it declares; skipped")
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
                record = parse_small(opcode, data[body:end])
            except Exception:  # noqa: BLE001 - damaged record inside a chunk
                loss = Loss(path, "corrupt_chunk", f"{where}: an unreadable {Opcode(opcode).name.lower()} record; the rest of the chunk is skipped", unit.offset, n - pos, unit.start_ns, unit.end_ns)
                break
            (channels if opcode == Opcode.CHANNEL else schemas).append(record)
        elif opcode < 0x80 and unit.compression is not None:
            # a chunk holds schemas, channels and messages only (extensions, 0x80 and up, are skipped)
            loss = Loss(path, "corrupt_chunk", f"{where}: a record of opcode 0x{opcode:02x}, which no chunk holds; the "
                        "rest of the chunk is skipped", unit.offset, n - pos, unit.start_ns, unit.end_ns)
            break
        pos = end
    return UnitContent(data, messages, channels, schemas, loss)
