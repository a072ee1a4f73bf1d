"""Mutants of the project's inputs, made deterministically from a seed, each with what it damaged.

:func:`plan` draws ``n`` mutant specifications (:class:`Spec`: a family, a source, a seed)
from one seed; :func:`build` makes the files of one of them (:class:`Mutant`). Both are pure:
the same seed gives the same mutants, byte for byte, on any machine.

Families (``FAMILIES``; ``replay`` of the fixture recordings unless said otherwise):

* bytes of the file, written as damage happens (no CRC or offset fixed): ``truncate``,
  ``bitflip``, ``zero_range``, ``duplicate_chunk``, ``remove_chunk``, ``chunk_length``,
  ``chunk_opcode``, ``chunk_header``, ``record_damage`` (another record's opcode or length);
* content inside decompressed chunks, re-compressed with CRCs, sizes and the summary's offsets
  made right (:mod:`tests.fuzz.mcapfile`), so the damage reaches the decoder:
  ``extreme_value`` (a tension or displacement sample at 1e305, a temperature at 1e308 or
  -300 degC...), ``sample_rate``, ``timestamp``, ``json_garble``, ``drop_message`` (the file's
  statistics still count it), ``huge_message`` (a 200 MB message compressed into a small
  chunk, declared honestly or not), ``cdr_channel``;
* the ``belt`` metadata record (no CRC): ``metadata`` (unknown keys, flipped keys and values,
  extreme numbers);
* the TOML files of ``replay``: ``toml_belt`` (``--belt``), ``toml_windows`` (``--windows``),
  ``toml_topic_map`` (``--topic-map``);
* CSV inputs: ``csv_identify`` (a lab CSV for ``identify``), ``csv_discover`` (a lab CSV, or the
  DMA sweep of ``fixtures/data``, for ``discover``).

Each :class:`Mutant` says what the oracle (:mod:`tests.fuzz.oracle`) is to hold it to
(``expect``, see there) and, for a damaged message, the channel and time span it covered.
"""
from __future__ import annotations

import base64
import io
import json
import math
import random
import struct
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import zstandard
from mcap.opcode import Opcode

from tests.fuzz.mcapfile import (
    HEADER,
    MESSAGE_HEAD,
    McapFile,
    Record,
    chunk_fields,
    message,
    message_parts,
    regions_of,
)
from tests.helpers import DMA_SWEEP, RECORDINGS

#: The recordings mutated.
SOURCES = ("healthy", "degumming", "sensor_fault", "truncated")
#: Recordings with a summary (content mutations rebuild them).
WHOLE = ("healthy", "degumming", "sensor_fault")

#: Families and their weight in a campaign.
FAMILIES: dict[str, int] = {
    "truncate": 6, "bitflip": 12, "zero_range": 6, "duplicate_chunk": 3, "remove_chunk": 4, "chunk_length": 5,
    "chunk_opcode": 5, "chunk_header": 5, "record_damage": 5,
    "extreme_value": 8, "sample_rate": 4, "timestamp": 4, "json_garble": 5, "drop_message": 3, "huge_message": 2,
    "cdr_channel": 2, "metadata": 6,
    "toml_belt": 4, "toml_windows": 3, "toml_topic_map": 3,
    "csv_identify": 6, "csv_discover": 2,
}


@dataclass(frozen=True)
class Spec:
    """What to make: a family applied to a source, with its own seed.

    ``params`` (``(("key", value), ...)``) fix choices the seed would otherwise draw (see
    :func:`pick`), to name a mutant precisely (the reproducers of known defects).
    """

    family: str
    source: str
    seed: int
    params: tuple = ()

    @property
    def name(self) -> str:
        fixed = "".join(f"-{k}={v}" for k, v in self.params)
        return f"{self.family}-{self.source}-{self.seed}{fixed}"[:120]


def pick(spec: Spec, rng: random.Random, key: str, options):
    """``spec``'s value for ``key`` if it fixes one, else a choice of ``rng`` (drawn either way: the rest is unchanged)."""
    drawn = rng.choice(options)
    return dict(spec.params).get(key, drawn)


@dataclass
class Mutant:
    """The files of a mutant and what they damaged.

    Attributes
    ----------
    spec : Spec
    command : str
        ``replay``, ``identify`` or ``discover``.
    files : dict
        ``{file name: bytes}``; the first is the input.
    options : list of str
        Further options; ``{name}`` is replaced by the path of that file.
    expect : str
        The oracle's rule (:mod:`tests.fuzz.oracle`): ``framing``, ``rejected``, ``reported``,
        ``same``, ``any``, ``config``, ``unsupported``.
    what : str
        The damage, for a person.
    span : tuple or None
        ``(channel, t_first_ns, t_last_ns)`` of the damaged message, when one was.
    """

    spec: Spec
    command: str
    files: dict
    options: list = field(default_factory=list)
    expect: str = "framing"
    what: str = ""
    span: tuple | None = None


def plan(seed: int, n: int, families: dict[str, int] | None = None, sources: tuple | None = None) -> list[Spec]:
    """``n`` specifications drawn from ``seed`` (families by weight; every family at least once when n allows).

    ``sources``: only these recordings (and the CSV sources), e.g. the smaller ones for a quick run.
    """
    families = families or FAMILIES
    rng = random.Random(seed)
    names = sorted(families)
    out = rng.sample(names, min(n, len(names)))
    out += rng.choices(names, weights=[families[k] for k in names], k=max(n - len(names), 0))
    specs = []
    for family in out:
        allowed = [s for s in _sources(family) if sources is None or s in sources or s in ("lab", "dma")]
        specs.append(Spec(family, rng.choice(allowed or list(_sources(family))), rng.randrange(1 << 30)))
    return specs


def _sources(family: str) -> tuple:
    if family in ("truncate", "bitflip", "zero_range", "chunk_length", "chunk_opcode", "chunk_header", "duplicate_chunk",
                  "remove_chunk", "record_damage"):
        return SOURCES
    if family.startswith("toml"):
        return ("healthy",)
    if family == "csv_identify":
        return ("lab",)
    if family == "csv_discover":
        return ("lab", "dma")
    return WHOLE


def build(spec: Spec) -> Mutant:
    """The mutant of ``spec`` (deterministic)."""
    rng = random.Random(spec.seed)
    return _BUILDERS[spec.family](spec, rng)


# -- sources ------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def recording(name: str) -> bytes:
    return (RECORDINGS / f"{name}.mcap").read_bytes()


def _replay(spec: Spec, blob: bytes, expect: str, what: str, span=None, options=(), files=None) -> Mutant:
    return Mutant(spec, "replay", {"mutant.mcap": blob, **(files or {})}, list(options), expect, what, span)


def _regions(name: str):
    return regions_of(recording(name))


def _chunks(name: str):
    return [r for r in _regions(name) if r.kind == "chunk"]


def _chunk(spec, rng):
    found = _chunks(spec.source)
    return found[pick(spec, rng, "chunk", range(len(found))) % len(found)]


def _touches(name: str, start: int, end: int) -> list[str]:
    return sorted({r.kind for r in _regions(name) if r.start < end and start < r.end})


def _framing_expect(name: str, start: int, end: int) -> str:
    """``any`` when only the metadata record was hit (no CRC: a changed value can be right), else ``framing``."""
    return "any" if _touches(name, start, end) == ["metadata"] else "framing"


# -- bytes --------------------------------------------------------------------------------------
def _truncate(spec, rng):
    blob = recording(spec.source)
    cut = rng.randrange(1, len(blob))
    return _replay(spec, blob[:cut], "framing", f"cut at byte {cut} of {len(blob)}")


def _position(spec, rng) -> int:
    blob = recording(spec.source)
    if rng.random() < 0.5:
        chunk = rng.choice(_chunks(spec.source))
        return rng.randrange(chunk.start, chunk.end)
    return rng.randrange(len(blob))


def _bitflip(spec, rng):
    data = bytearray(recording(spec.source))
    pos = _position(spec, rng)
    bits = rng.randint(1, 8)
    for _ in range(bits):
        p = min(pos + rng.randrange(4), len(data) - 1)
        data[p] ^= 1 << rng.randrange(8)
    return _replay(spec, bytes(data), _framing_expect(spec.source, pos, pos + 4),
                   f"{bits} bit(s) flipped at byte {pos} ({', '.join(_touches(spec.source, pos, pos + 4))})")


def _zero_range(spec, rng):
    data = bytearray(recording(spec.source))
    pos = _position(spec, rng)
    n = min(rng.choice([1, 8, 64, 512, 4096]), len(data) - pos)
    data[pos : pos + n] = bytes(n)
    return _replay(spec, bytes(data), _framing_expect(spec.source, pos, pos + n),
                   f"{n} bytes zeroed at byte {pos} ({', '.join(_touches(spec.source, pos, pos + n))})")


def _duplicate_chunk(spec, rng):
    blob = recording(spec.source)
    chunk = _chunk(spec, rng)
    data = blob[: chunk.end] + blob[chunk.start : chunk.end] + blob[chunk.end :]
    return _replay(spec, data, "framing", f"chunk {chunk.chunk} (byte {chunk.start}) duplicated")


def _remove_chunk(spec, rng):
    blob = recording(spec.source)
    chunk = _chunk(spec, rng)
    data = blob[: chunk.start] + blob[chunk.end :]
    return _replay(spec, data, "reported", f"chunk {chunk.chunk} (byte {chunk.start}) removed")


def _chunk_length(spec, rng):
    data = bytearray(recording(spec.source))
    chunk = _chunk(spec, rng)
    length = chunk.end - chunk.start - HEADER.size
    change = pick(spec, rng, "length", ["+1", "-1", "+k", "-k", "2^62", "max", "0"])
    k = rng.randint(2, 5000)
    new = {"+1": length + 1, "-1": length - 1, "+k": length + k, "-k": max(length - k, 0), "2^62": 2**62,
           "max": 2**64 - 1, "0": 0}[change]
    struct.pack_into("<Q", data, chunk.start + 1, new)
    return _replay(spec, bytes(data), "framing", f"chunk {chunk.chunk} (byte {chunk.start}): length {length} -> {new}")


def _chunk_opcode(spec, rng):
    data = bytearray(recording(spec.source))
    chunk = _chunk(spec, rng)
    new = pick(spec, rng, "opcode", [0x05, rng.randint(0x80, 0xFF), rng.randint(0x10, 0x7F), 0x02, 0x0F, 0x0C, 0x03,
                                     0x07, 0x00])
    data[chunk.start] = new
    return _replay(spec, bytes(data), "framing", f"chunk {chunk.chunk} (byte {chunk.start}): opcode 0x06 -> 0x{new:02x}")


def _chunk_header(spec, rng):
    data = bytearray(recording(spec.source))
    chunk = _chunk(spec, rng)
    body = chunk.start + HEADER.size
    fields = chunk_fields(bytes(data[body : chunk.end]))
    name, offset, size = rng.choice([("start", 0, 8), ("end", 8, 8), ("uncompressed size", 16, 8), ("crc", 24, 4),
                                     ("compression length", 28, 4), ("compression", 32, len(fields["compression"])),
                                     ("data length", fields["data_offset"] - 8, 8)])
    value = rng.choice([0, 1, 2**63, 2**64 - 1, rng.getrandbits(64)])
    if name == "compression":
        data[body + offset : body + offset + size] = bytes(rng.choice([b"zstx", b"lz5!", b"\xff\xfe\xfd\xfc"])[:size])
    else:
        data[body + offset : body + offset + size] = (value % (1 << (8 * size))).to_bytes(size, "little")
    return _replay(spec, bytes(data), "framing", f"chunk {chunk.chunk} (byte {chunk.start}): {name} damaged")


def _record_damage(spec, rng):
    data = bytearray(recording(spec.source))
    victims = [r for r in _regions(spec.source) if r.kind not in ("chunk", "magic", "cut")]
    region = rng.choice(victims)
    if rng.random() < 0.5:
        new = rng.randint(0, 255)
        data[region.start] = new
        what = f"{region.kind} record at byte {region.start}: opcode -> 0x{new:02x}"
    else:
        length = region.end - region.start - HEADER.size
        new = rng.choice([length + 1, max(length - 1, 0), 2**40, rng.getrandbits(64)])
        struct.pack_into("<Q", data, region.start + 1, new)
        what = f"{region.kind} record at byte {region.start}: length {length} -> {new}"
    expect = "any" if region.kind == "metadata" else "framing"
    return _replay(spec, bytes(data), expect, what)


# -- content ------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def _parsed(name: str):
    """The file, its channels ``{id: topic}`` and every message ``(chunk, index, channel id)``."""
    mcap = McapFile.parse(recording(name))
    topics = {}
    for k in range(len(mcap.chunk_positions())):
        for r in mcap.chunk_records(k)[1]:
            if r.opcode == Opcode.CHANNEL:
                (cid,) = struct.unpack_from("<H", r.body)
                (tlen,) = struct.unpack_from("<I", r.body, 4)
                topics[cid] = r.body[8 : 8 + tlen].decode()
    return topics, mcap.messages()


def _pick_message(spec, rng, channels=("tension", "displacement", "temperature")):
    topics, messages = _parsed(spec.source)
    wanted = {cid for cid, topic in topics.items() if topic.rsplit("/", 1)[-1] in channels and topic.startswith("/belt/")}
    k, j, cid = rng.choice([m for m in messages if m[2] in wanted])
    mcap = McapFile.parse(recording(spec.source))
    fields, records = mcap.chunk_records(k)
    return mcap, k, records, j, topics[cid]


def _span(payload: dict, log_time: int) -> tuple[int, int]:
    stamp = payload.get("timestamp", {})
    t0 = int(stamp.get("sec", 0)) * 10**9 + int(stamp.get("nsec", 0)) if isinstance(stamp, dict) else log_time
    fs = payload.get("sample_rate_hz")
    n = len(_values(payload)) if "value" not in payload else 1
    t1 = t0 + (int((n - 1) * 1e9 / fs) if isinstance(fs, (int, float)) and fs and n > 1 else 0)
    return t0, t1


def _values(payload: dict) -> list:
    if "values" in payload:
        return list(payload["values"])
    if "values_b64" in payload:
        dtype = "<f4" if payload.get("dtype") == "float32" else "<f8"
        return np.frombuffer(base64.b64decode(payload["values_b64"]), dtype=dtype).astype(float).tolist()
    return [payload["value"]]


def _with_values(payload: dict, values: list) -> dict:
    out = dict(payload)
    if "values" in out:
        out["values"] = values
    elif "values_b64" in out:
        out["dtype"] = "float64"  # float32 cannot hold 1e305
        out["values_b64"] = base64.b64encode(np.asarray(values, dtype="<f8").tobytes()).decode()
    else:
        out["value"] = values[0]
    return out


def _rewrite(mcap: McapFile, k: int, records: list, j: int, payload: bytes) -> bytes:
    channel, sequence, log_time, _ = message_parts(records[j])
    records = list(records)
    records[j] = message(channel, log_time, payload, sequence)
    mcap.set_chunk_records(k, records)
    return mcap.to_bytes()


def _dumps(obj) -> bytes:
    return json.dumps(obj, allow_nan=True).encode()


def _extreme_value(spec, rng):
    channel = pick(spec, rng, "channel", ["tension", "displacement", "displacement", "temperature"])
    mcap, k, records, j, topic = _pick_message(spec, rng, (channel,))
    _, _, log_time, raw = message_parts(records[j])
    payload = json.loads(raw)
    values = _values(payload)
    if channel == "temperature":
        bad = pick(spec, rng, "value", [1e308, -300.0, 1e6, -1e308, math.inf])
    else:
        bad = pick(spec, rng, "value", [1e305, -1e305, 1e200, 1e12 if channel == "tension" else 1e10, 1.7e308, math.inf])
    i = rng.randrange(len(values))
    values[i] = bad
    t0, t1 = _span(payload, log_time)
    blob = _rewrite(mcap, k, records, j, _dumps(_with_values(payload, values)))
    return _replay(spec, blob, "rejected", f"{topic} sample {i} at t={t0} -> {bad!r}", (channel, t0, t1))


def _sample_rate(spec, rng):
    mcap, k, records, j, topic = _pick_message(spec, rng, ("tension", "displacement"))
    _, _, log_time, raw = message_parts(records[j])
    payload = json.loads(raw)
    t0, t1 = _span(payload, log_time)
    bad = pick(spec, rng, "value", [1e-300, 0.0, -20.0, 1e300, math.nan, "20", None, 1e7, 5e-5])
    payload["sample_rate_hz"] = bad
    blob = _rewrite(mcap, k, records, j, _dumps(payload))
    return _replay(spec, blob, "rejected", f"{topic} sample_rate_hz -> {bad!r}", (topic.rsplit("/", 1)[-1], t0, t1))


def _timestamp(spec, rng):
    mcap, k, records, j, topic = _pick_message(spec, rng)
    _, _, log_time, raw = message_parts(records[j])
    payload = json.loads(raw)
    t0, t1 = _span(payload, log_time)
    bad = pick(spec, rng, "value", [4_200_000_000, 4_700_000_000, 5_000_000_000, 10**10, 2**63, -1, 1.5, "x",
                                    9_223_372_036])
    payload["timestamp"] = {"sec": bad, "nsec": 0}
    blob = _rewrite(mcap, k, records, j, _dumps(payload))
    return _replay(spec, blob, "rejected", f"{topic} timestamp sec -> {bad!r}", (topic.rsplit("/", 1)[-1], t0, t1))


def _json_garble(spec, rng):
    mcap, k, records, j, topic = _pick_message(spec, rng)
    _, _, log_time, raw = message_parts(records[j])
    data = bytearray(raw)
    for _ in range(rng.randint(1, 4)):
        p = rng.randrange(len(data))
        data[p] = rng.choice([data[p] ^ (1 << rng.randrange(8)), rng.randrange(256), ord(rng.choice('{}[]",:0e-'))])
    payload = json.loads(raw)
    t0, t1 = _span(payload, log_time)
    try:
        json.loads(bytes(data))
        expect = "any"  # still JSON: a changed value can look right
    except ValueError:
        expect = "rejected"
    blob = _rewrite(mcap, k, records, j, bytes(data))
    return _replay(spec, blob, expect, f"{topic} payload at t={t0} garbled", (topic.rsplit("/", 1)[-1], t0, t1))


def _drop_message(spec, rng):
    mcap, k, records, j, topic = _pick_message(spec, rng, ("tension", "displacement"))
    records = list(records)
    del records[j]
    mcap.set_chunk_records(k, records)
    return _replay(spec, mcap.to_bytes(), "reported", f"a {topic} message of chunk {k} removed (statistics kept)")


#: Size of the message of ``huge_message`` (the campaign's reproducer: 200 MB in a file of 400 kB).
HUGE_BYTES = 200 * 2**20


def _huge_message(spec, rng):
    """A message of :data:`HUGE_BYTES` of JSON (``0.0,`` repeated), streamed through the compressor (little memory)."""
    mcap, k, records, j, topic = _pick_message(spec, rng, ("tension", "displacement"))
    channel, sequence, log_time, raw = message_parts(records[j])
    stamp = json.loads(raw)["timestamp"]
    head = (json.dumps({"timestamp": stamp, "sample_rate_hz": 5.0})[:-1] + ',"values":[').encode()
    piece = b"0.0," * (2**20 // 4)
    repeats = -(-(HUGE_BYTES - len(head)) // len(piece))  # at least HUGE_BYTES
    payload_size = len(head) + repeats * len(piece) + 4
    sink = io.BytesIO()
    crc, usize = 0, 0
    with zstandard.ZstdCompressor(level=3).stream_writer(sink, closefd=False) as writer:
        def put(data: bytes):
            nonlocal crc, usize
            writer.write(data)
            crc, usize = zlib.crc32(data, crc), usize + len(data)
        for record in records[:j]:
            put(record.to_bytes())
        put(HEADER.pack(Opcode.MESSAGE, MESSAGE_HEAD.size + payload_size) + MESSAGE_HEAD.pack(channel, sequence, log_time, log_time))
        put(head)
        for _ in range(repeats):
            put(piece)
        put(b"0.0]")
        for record in records[j + 1 :]:
            put(record.to_bytes())
    fields, _ = mcap.chunk_records(k)
    honest = pick(spec, rng, "honest", [True, False])
    name = b"zstd"
    body = (struct.pack("<QQQI", fields["start"], fields["end"], usize if honest else fields["usize"],
                        crc if honest else fields["crc"])
            + struct.pack("<I", len(name)) + name + struct.pack("<Q", len(sink.getvalue())) + sink.getvalue())
    mcap.set_chunk_body(k, body)
    how = "declared" if honest else "declared as its original size"
    return _replay(spec, mcap.to_bytes(), "reported", f"a {payload_size >> 20} MB message in chunk {k} ({how})")


def _cdr_channel(spec, rng):
    mcap = McapFile.parse(recording(spec.source))
    everything = pick(spec, rng, "everything", [True, False])
    victims = ("tension", "displacement", "temperature") if everything else ("temperature",)

    def recode(record: Record) -> Record:
        if record.opcode != Opcode.CHANNEL:
            return record
        (tlen,) = struct.unpack_from("<I", record.body, 4)
        topic = record.body[8 : 8 + tlen].decode()
        if not (topic.startswith("/belt/") and topic.rsplit("/", 1)[-1] in victims):
            return record
        p = 8 + tlen
        (elen,) = struct.unpack_from("<I", record.body, p)
        return Record(Opcode.CHANNEL, record.body[:p] + struct.pack("<I", 3) + b"cdr" + record.body[p + 4 + elen :])

    for k in range(len(mcap.chunk_positions())):
        mcap.set_chunk_records(k, [recode(r) for r in mcap.chunk_records(k)[1]])
    mcap.summary = [recode(r) for r in mcap.summary]
    expect = "unsupported" if everything else "any"
    return _replay(spec, mcap.to_bytes(), expect, f"{'every belt channel' if everything else 'the temperature channel'} "
                   "in encoding cdr")


_BELT_KEYS = ("belt_id", "belt_type", "gauge_length_mm", "width_mm", "thickness_mm", "cord_count", "cord_diameter_mm",
              "cord_E_f_MPa", "cord_eta_f_MPa_s")


def _metadata_record(values: dict) -> Record:
    body = struct.pack("<I", 4) + b"belt"
    items = b"".join(struct.pack("<I", len(k.encode())) + k.encode() + struct.pack("<I", len(v.encode())) + v.encode()
                     for k, v in values.items())
    return Record(Opcode.METADATA, body + struct.pack("<I", len(items)) + items)


def _metadata(spec, rng):
    mcap = McapFile.parse(recording(spec.source))
    i = next(i for i, r in enumerate(mcap.data) if r.opcode == Opcode.METADATA)
    values = {"belt_id": "b1", "belt_type": "ST1600", "gauge_length_mm": "1000.0", "width_mm": "75.0",
              "thickness_mm": "17.0", "cord_count": "6", "cord_diameter_mm": "5.0", "cord_E_f_MPa": "9735.3",
              "cord_eta_f_MPa_s": "683.9"}
    kind = pick(spec, rng, "kind", ["unknown_key", "flipped_key", "extreme", "garbage", "plausible"])
    key = pick(spec, rng, "key", _BELT_KEYS[2:])
    if kind == "unknown_key":
        values[rng.choice(["colour", "belt_idx", "gauge_length_m", "\u00e9\u00e8", "x" * 300])] = "1"
        expect = "same"
    elif kind == "flipped_key":
        position = rng.randrange(len(key))
        flipped = key[:position] + chr(ord(key[position]) ^ (1 << rng.randrange(5))) + key[position + 1 :]
        values = {(flipped if k == key else k): v for k, v in values.items()}
        expect = "same"  # ignored: the default, which is what the fixtures record
    elif kind == "extreme":
        values[key] = pick(spec, rng, "value", ["1e308", "1e200", "0", "-5", "1e-300", "nan", "inf", "-inf", "1" * 5000])
        # 0 cords, and cords of no stiffness or no damping, are belts too: a true value, not damage
        possible = values[key] in ("0", "1e-300") and key in ("cord_E_f_MPa", "cord_eta_f_MPa_s") or \
            (values[key] == "0" and key == "cord_count")
        expect = "any" if possible else "same"
    elif kind == "garbage":
        values[key] = rng.choice(["", "wide", "1,5", "0x10", "\u0000", "6 mm", "[1]"])
        expect = "same"
    else:
        values[key] = rng.choice(["1200.0", "80.0", "15.5", "7", "4.5", "9000.0", "700.0"])
        expect = "any"
    mcap.data[i] = Record(Opcode.METADATA, _metadata_record(values).body, mcap.data[i].offset)
    return _replay(spec, mcap.to_bytes(), expect, f"belt metadata: {kind} ({key})")


# -- TOML ---------------------------------------------------------------------------------------
_TOML_VALUES = ["1e200", "1e308", "0", "-1", "nan", "inf", "-inf", '"x"', "[]", "{}", "true", "1" * 40, "1e-300",
                "9" * 30, '"' + "y" * 600 + '"', "[[1], [2]]", "2024-03-01T00:00:00Z"]
_TOML_BASE = {
    "toml_belt": ("--belt", "belt.toml", '[belt]\ngauge_length_mm = 1000.0\nwidth_mm = 75.0\ncord_count = 6\n'
                  'cord_diameter_mm = 5.0\n\n[belts.b1]\ncord_E_f_MPa = 9735.3\nthickness_mm = 17.0\n'),
    "toml_windows": ("--windows", "windows.toml", "[windows]\nperiods = 3\nestimation_s = 120.0\nmin_r2 = 0.99\n"
                     "spike_ratio = 12.0\ntemperature_max_age_s = 120.0\n"),
    "toml_topic_map": ("--topic-map", "topics.toml", '[topics]\n"/belt/b1/tension" = "b1/tension"\n'
                       '"/belt/b1/displacement" = "b1/displacement"\nuse_defaults = true\n'),
}


def _toml(spec, rng):
    option, name, text = _TOML_BASE[spec.family]
    lines = text.splitlines()
    kind = pick(spec, rng, "kind", ["value", "value", "bytes", "truncate", "unknown_key", "duplicate", "nesting", "header"])
    if kind == "value":
        keys = [line.split("=")[0].strip() for line in lines if "=" in line]
        key = pick(spec, rng, "key", keys)
        i = next(i for i, line in enumerate(lines) if line.split("=")[0].strip() == key)
        lines[i] = lines[i].split("=")[0] + "= " + pick(spec, rng, "value", _TOML_VALUES)
        out = "\n".join(lines) + "\n"
    elif kind == "bytes":
        data = bytearray(text.encode())
        for _ in range(rng.randint(1, 6)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        out = bytes(data)
    elif kind == "truncate":
        out = text[: rng.randrange(len(text))]
    elif kind == "unknown_key":
        i = rng.randrange(len(lines) + 1)
        lines.insert(i, rng.choice(["colour = 1", '"k" = "v"', "[extra]", "z" * 200 + " = 2"]))
        out = "\n".join(lines) + "\n"
    elif kind == "duplicate":
        out = text + rng.choice(lines) + "\n"
    elif kind == "nesting":
        out = text + "deep = " + "[" * 5000 + "]" * 5000 + "\n"
    else:
        i = rng.choice([i for i, line in enumerate(lines) if line.startswith("[")])
        lines[i] = rng.choice(["[[belt]]", "[belts]", "[windows.x]", "[topics.t]", "[]", "[" + "a." * 100 + "b]"])
        out = "\n".join(lines) + "\n"
    data = out if isinstance(out, bytes) else out.encode()
    return _replay(spec, recording("healthy"), "config", f"{name}: {kind}", None, [option, "{" + name + "}"],
                   {name: data})


# -- CSV ----------------------------------------------------------------------------------------
@lru_cache(maxsize=None)
def lab_csv() -> bytes:
    """A lab test from rest at the section-4 loading: 150 s at 20 Hz, 0.1 Hz (as tests/pipelines makes them)."""
    from monitor.physics.model import SECTION4_RUBBER, Belt
    from monitor.physics.simulate import SimulationState, simulate_force

    belt = Belt(rubber=SECTION4_RUBBER)
    t = np.arange(0, 150.0, 1 / 20.0)
    w = 2 * np.pi * 0.1
    x = 1.4 * np.sin(w * t) + 1.9
    force = simulate_force(belt, t, x, 1.4 * w * np.cos(w * t), SimulationState.at_rest()).force_N
    noise = np.random.default_rng(0)
    rows = ["time_s,displacement_mm,tension_N,temperature_C"]
    rows += [f"{a!r},{b!r},{c!r},25.0" for a, b, c in zip(t.tolist(), (x + noise.normal(0, 1e-3, t.size)).tolist(),
                                                         (force + noise.normal(0, 15.0, t.size)).tolist())]
    return ("\n".join(rows) + "\n").encode()


_CELLS = ["1e305", "-1e308", "nan", "inf", "-inf", "", "abc", "1e400", "0", "-0", "9" * 5000, "1e-320", "NULL", '"1"']


def _csv(spec, rng):
    text = (lab_csv() if spec.source == "lab" else DMA_SWEEP.read_bytes()).decode("utf-8-sig")
    lines = text.splitlines()
    first = 2 if spec.source == "dma" else 1  # the sweep has a units row
    kind = rng.choice(["cell", "cell", "column", "drop_column", "rename", "truncate", "bytes", "shuffle", "duplicate",
                       "empty", "header_only", "separator", "time"])
    if kind == "cell":
        for _ in range(rng.choice([1, 1, 5, 50])):
            i = rng.randrange(first, len(lines))
            cells = lines[i].split(",")
            cells[rng.randrange(len(cells))] = rng.choice(_CELLS)
            lines[i] = ",".join(cells)
    elif kind in ("column", "drop_column", "rename"):
        c = rng.randrange(len(lines[0].split(",")))
        value = rng.choice(_CELLS + ["1.0"])
        for i, line in enumerate(lines):
            cells = line.split(",")
            if c >= len(cells):
                continue
            if kind == "drop_column":
                del cells[c]
            elif kind == "rename" and i == 0:
                cells[c] = rng.choice(["time", "x", "", "tension_N", "f"])
            elif kind == "column" and i >= first:
                cells[c] = value
            lines[i] = ",".join(cells)
    elif kind == "truncate":
        lines = ("\n".join(lines))[: rng.randrange(len(text))].splitlines()
    elif kind == "bytes":
        data = bytearray("\n".join(lines).encode())
        for _ in range(rng.randint(1, 20)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return _csv_mutant(spec, bytes(data), kind)
    elif kind == "shuffle":
        body = lines[first:]
        rng.shuffle(body)
        lines = lines[:first] + body
    elif kind == "duplicate":
        lines = lines[:first] + lines[first:] + lines[first:]
    elif kind == "empty":
        lines = []
    elif kind == "header_only":
        lines = lines[:first]
    elif kind == "separator":
        lines = [line.replace(",", rng.choice([";", "\t", " , "])) for line in lines]
    else:  # time column made absurd
        scale = rng.choice([1e-300, 1e300, -1.0, 0.0])
        for i in range(first, len(lines)):
            cells = lines[i].split(",")
            cells[0] = repr(float(cells[0]) * scale)
            lines[i] = ",".join(cells)
    return _csv_mutant(spec, ("\n".join(lines) + ("\n" if lines else "")).encode(), kind)


def _csv_mutant(spec: Spec, data: bytes, kind: str) -> Mutant:
    name = "sweep.csv" if spec.source == "dma" else "lab.csv"
    if spec.family == "csv_identify":
        return Mutant(spec, "identify", {name: data}, ["--json"], "config", f"{name}: {kind}")
    return Mutant(spec, "discover", {name: data}, ["--max-effects", "1"], "config", f"{name}: {kind}")


_BUILDERS = {
    "truncate": _truncate, "bitflip": _bitflip, "zero_range": _zero_range, "duplicate_chunk": _duplicate_chunk,
    "remove_chunk": _remove_chunk, "chunk_length": _chunk_length, "chunk_opcode": _chunk_opcode,
    "chunk_header": _chunk_header, "record_damage": _record_damage,
    "extreme_value": _extreme_value, "sample_rate": _sample_rate, "timestamp": _timestamp, "json_garble": _json_garble,
    "drop_message": _drop_message, "huge_message": _huge_message, "cdr_channel": _cdr_channel, "metadata": _metadata,
    "toml_belt": _toml, "toml_windows": _toml, "toml_topic_map": _toml, "csv_identify": _csv, "csv_discover": _csv,
}


def write(mutant: Mutant, directory: Path) -> tuple[list[str], Path]:
    """Write the mutant's files into ``directory``; the command line (after ``belt-monitor``) and its output dir."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, data in mutant.files.items():
        paths[name] = directory / name
        paths[name].write_bytes(data)
    first = paths[next(iter(mutant.files))]
    out = directory / "out"
    options = [str(paths[o[1:-1]]) if o.startswith("{") and o.endswith("}") else o for o in mutant.options]
    if mutant.command == "replay":
        return ["replay", str(first), "--out", str(out), "--quiet", *options], out
    if mutant.command == "identify":
        return ["identify", str(first), *options], out
    return ["discover", str(first), "--out", str(out), *options], out
