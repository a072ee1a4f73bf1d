"""results.mcap (ResultsWriter): round trip, message indexes and seeking, summary, metadata, topics, times."""
import io
import json
import struct
import zlib
from collections import Counter, defaultdict
from datetime import UTC, datetime

import numpy as np
import pyarrow as pa
import pytest
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import NonSeekingReader, SeekingReader, make_reader
from mcap.records import Chunk, Message, MessageIndex, SummaryOffset
from mcap.stream_reader import breakup_chunk

import monitor
from monitor.iotools.recording.payload import SCHEMAS, decode_payload
from monitor.iotools.results_mcap import (
    DETECTION_TOPICS,
    EXTRA_TOPICS,
    METADATA_NAME,
    RESULT_QUANTITIES,
    RESULT_SCHEMA,
    RESULT_SCHEMA_NAME,
    ResultsWriter,
)

NS = 1_000_000_000
T0 = 1_709_251_200 * NS  # 2024-03-01
LEVEL_TEXT = ["ok", "watch", "warning", "alarm", None, "unknown"]
LEVEL_NUMBER = [0, 1, 2, 3, None, None]


def windows(n: int = 60, belt_id: str = "b1", start: int = T0, detection: bool = True, seed: int = 1) -> pa.Table:
    """Windows of one belt, 10 s apart and 20.000000001 s long (an odd sum: the midpoint floors)."""
    rng = np.random.default_rng(seed)
    t_start = start + np.arange(n, dtype=np.int64) * 10 * NS
    cols = {"belt_id": pa.array([belt_id] * n, pa.large_string()),
            "t_start": pa.array(t_start, pa.timestamp("ns", tz="UTC")),
            "t_end": pa.array(t_start + 20 * NS + 1, pa.timestamp("ns", tz="UTC"))}
    for q in RESULT_QUANTITIES:
        cols[q], cols[f"{q}_se"] = rng.uniform(1, 100, n), rng.uniform(0, 1, n)
    if n > 5:
        cols["E_m1_MPa"][3] = np.nan  # a value that is not finite is null
    cols["amplitude_mm"], cols["amplitude_mm_se"] = rng.uniform(1, 2, n), rng.uniform(0, 0.01, n)
    cols["frequency_Hz"], cols["frequency_se_Hz"] = rng.uniform(0.05, 0.2, n), rng.uniform(0, 1e-5, n)
    cols["temperature_C"] = rng.uniform(10, 30, n)
    if n > 5:
        cols["temperature_C"][5] = np.nan
    if detection:
        cols["risk"] = rng.uniform(0, 1, n)
        cols["alert_level"] = pa.array([LEVEL_TEXT[i % len(LEVEL_TEXT)] for i in range(n)], pa.large_string())
        for name in ("stiffness_change", "loss_factor_change"):
            cols[name], cols[f"{name}_se"] = rng.normal(0, 0.05, n), rng.uniform(0, 0.01, n)
    return pa.table(cols)


def midpoints(table: pa.Table) -> list[int]:
    """Midpoints in Python integers (no overflow possible)."""
    t0 = table.column("t_start").cast(pa.int64()).to_pylist()
    t1 = table.column("t_end").cast(pa.int64()).to_pylist()
    return [(a + b) // 2 for a, b in zip(t0, t1)]


def write(path, *tables, **kwargs) -> ResultsWriter:
    writer = ResultsWriter(path, **kwargs)
    for table in tables:
        writer.write(table)
    writer.close()
    return writer


def by_topic(messages) -> dict[str, list[tuple[int, dict]]]:
    out = defaultdict(list)
    for _, channel, message in messages:
        out[channel.topic].append((message.log_time, json.loads(message.data)))
    return out


def records(blob: bytes):
    """``(offset, opcode, body)`` of the MCAP records laid end to end in ``blob``."""
    position = 0
    while position < len(blob):
        opcode, length = struct.unpack_from("<BQ", blob, position)
        yield position, opcode, blob[position + 9:position + 9 + length]
        position += 9 + length
    assert position == len(blob)


def body(data: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


class Unseekable(io.BytesIO):
    def seekable(self):
        return False


@pytest.fixture(scope="module")
def two_belts(tmp_path_factory):
    """Two belts, two batches each, in chunks of 4 KiB (many chunks)."""
    path = tmp_path_factory.mktemp("results") / "results.mcap"
    tables = [windows(40, "b1"), windows(30, "b2", seed=2), windows(40, "b1", start=T0 + 400 * NS, seed=3),
              windows(30, "b2", start=T0 + 300 * NS, seed=4, detection=False)]
    writer = write(path, *tables, chunk_bytes=4096, metadata={"inputs": "a.mcap b.mcap", "baseline": "b1.json"})
    return path, tables, writer


def test_round_trip_seeking_and_streaming(two_belts):
    path, tables, writer = two_belts
    with open(path, "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        assert isinstance(reader, SeekingReader)
        seeking = by_topic(reader.iter_messages())
        summary = reader.get_summary()
    streamed = make_reader(Unseekable(path.read_bytes()), validate_crcs=True)  # checks the data section CRC
    assert isinstance(streamed, NonSeekingReader)
    assert by_topic(streamed.iter_messages()) == seeking
    for belt_id, batches in (("b1", tables[0::2]), ("b2", tables[1::2])):
        times = [m for t in batches for m in midpoints(t)]
        for q in RESULT_QUANTITIES:
            got = seeking[f"/belt/{belt_id}/identified/{q}"]
            values = np.concatenate([t.column(q).to_numpy() for t in batches])
            se = np.concatenate([t.column(f"{q}_se").to_numpy() for t in batches])
            assert [t for t, _ in got] == times
            assert [m["timestamp"]["sec"] * NS + m["timestamp"]["nsec"] for _, m in got] == times
            assert [m["value"] for _, m in got] == [None if np.isnan(v) else v for v in values]  # exact floats
            assert [m["se"] for _, m in got] == se.tolist()
    assert seeking["/belt/b1/identified/E_m1_MPa"][3][1]["value"] is None
    stats = summary.statistics
    counts = {summary.channels[ch].topic: n for ch, n in stats.channel_message_counts.items()}
    assert counts == {topic: len(got) for topic, got in seeking.items()}
    assert stats.message_count == writer.messages == sum(counts.values())
    assert stats.channel_count == len(summary.channels) == len(counts)
    assert stats.chunk_count == len(summary.chunk_indexes) > 10
    every = [t for got in seeking.values() for t, _ in got]
    assert (stats.message_start_time, stats.message_end_time) == (min(every), max(every))


def test_a_time_range_is_read_through_the_indexes(two_belts):
    path, tables, _ = two_belts
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        every = by_topic(reader.iter_messages())
        a, b = T0 + 155 * NS, T0 + 415 * NS
        window = by_topic(reader.iter_messages(starting_at=a, ending_before=b))
        one = by_topic(reader.iter_messages(topics=["/belt/b2/detection/risk"], starting_at=a, ending_before=b))
    expected = {topic: [m for m in got if a <= m[0] < b] for topic, got in every.items()}
    assert window == {topic: got for topic, got in expected.items() if got}
    assert 0 < sum(map(len, window.values())) < sum(map(len, every.values()))
    assert one == {"/belt/b2/detection/risk": expected["/belt/b2/detection/risk"]}
    # the b2 windows of the last batch have no detection: its risk topic ends with the first batch
    assert max(t for t, _ in every["/belt/b2/detection/risk"]) == max(midpoints(tables[1])) < a + 150 * NS


def test_every_chunk_has_message_indexes_of_all_its_channels(two_belts):
    path, tables, _ = two_belts
    data = path.read_bytes()
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    per_window = Counter()
    for index in summary.chunk_indexes:
        stream = ReadDataStream(io.BytesIO(data[index.chunk_start_offset + 9:index.chunk_start_offset + index.chunk_length]))
        chunk = Chunk.read(stream)
        assert index.message_index_length > 0 and index.compression == "zstd"
        assert (chunk.message_start_time, chunk.message_end_time) == (index.message_start_time, index.message_end_time)
        raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        messages = {at: Message.read(body(b), len(b)) for at, op, b in records(raw) if op == Opcode.MESSAGE}
        assert len(messages) == sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))
        # the message indexes follow the chunk, one per channel of the chunk, and point at its messages
        start = index.chunk_start_offset + index.chunk_length
        found = list(records(data[start:start + index.message_index_length]))
        assert {op for _, op, _ in found} == {Opcode.MESSAGE_INDEX}
        indexes = [MessageIndex.read(body(b)) for _, _, b in found]
        assert set(index.message_index_offsets) == {r.channel_id for r in indexes} == {
            m.channel_id for m in messages.values()}
        for record in indexes:
            at = index.message_index_offsets[record.channel_id]
            assert data[at] == Opcode.MESSAGE_INDEX and struct.unpack_from("<H", data, at + 9)[0] == record.channel_id
            assert sorted(offset for _, offset in record.records) == sorted(
                o for o, m in messages.items() if m.channel_id == record.channel_id)
            for log_time, offset in record.records:
                assert messages[offset].channel_id == record.channel_id and messages[offset].log_time == log_time
            assert [t for t, _ in record.records] == sorted(t for t, _ in record.records)
        for m in messages.values():
            per_window[(summary.channels[m.channel_id].topic.split("/")[2], m.log_time, index.chunk_start_offset)] += 1
    # a window's messages are never split between chunks (all its topics are in one chunk)
    assert len({key[:2] for key in per_window}) == len(per_window)
    assert len(per_window) == sum(t.num_rows for t in tables)


def test_summary_metadata_and_crcs(two_belts):
    path, _, writer = two_belts
    data = path.read_bytes()
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = list(reader.iter_metadata())
    assert header.library == f"belt-monitor {monitor.__version__}"
    assert [(s.id, s.name, s.encoding) for s in summary.schemas.values()] == [(1, RESULT_SCHEMA_NAME, "jsonschema")]
    assert {c.schema_id for c in summary.channels.values()} == {1}
    assert [m.name for m in summary.metadata_indexes] == [METADATA_NAME] and summary.statistics.metadata_count == 1
    assert [(m.name, m.metadata) for m in metadata] == [(METADATA_NAME, {
        "generator": f"belt-monitor {monitor.__version__}", "inputs": "a.mcap b.mcap", "baseline": "b1.json",
        "skipped_windows": "0"})]
    assert writer.skipped == 0
    # footer: summary offsets that point at their groups, and a summary CRC that holds
    footer_at = len(data) - 8 - 29
    summary_start, offset_start, crc = struct.unpack_from("<QQI", data, footer_at + 9)
    assert zlib.crc32(data[summary_start:footer_at + 9 + 16]) == crc
    found = list(records(data[offset_start:footer_at]))
    assert {op for _, op, _ in found} == {Opcode.SUMMARY_OFFSET}
    offsets = [SummaryOffset.read(body(b)) for _, _, b in found]
    assert {o.group_opcode for o in offsets} == {Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS,
                                                 Opcode.CHUNK_INDEX, Opcode.METADATA_INDEX}
    for o in offsets:
        assert data[o.group_start] == o.group_opcode
        assert summary_start <= o.group_start < o.group_start + o.group_length <= offset_start
    assert data[summary_start - 13] == Opcode.DATA_END
    assert struct.unpack_from("<I", data, summary_start - 4)[0] == zlib.crc32(data[:summary_start - 13]) != 0


def test_the_schema_declares_se_and_the_recordings_schema_is_unchanged():
    result = json.loads(RESULT_SCHEMA)
    scalar = json.loads(SCHEMAS["belt.Scalar"])
    assert result["properties"]["se"]["type"] == ["number", "null"]
    assert "se" not in result["required"] and result["required"] == scalar["required"] == ["timestamp", "value"]
    assert {k: v for k, v in result["properties"].items() if k != "se"} == scalar["properties"]
    assert "se" not in scalar["properties"] and RESULT_SCHEMA_NAME not in SCHEMAS
    # a recording's scalar message still decodes as before, and so does a results message
    assert decode_payload(b'{"timestamp":{"sec":1,"nsec":5},"value":2.5}') == (1 * NS + 5, 0.0, 2.5)
    assert decode_payload(b'{"timestamp":{"sec":1,"nsec":5},"value":2.5,"se":0.1}') == (1 * NS + 5, 0.0, 2.5)


def test_detection_and_operating_topics(tmp_path):
    table = windows(12)
    write(tmp_path / "r.mcap", table)
    with open(tmp_path / "r.mcap", "rb") as handle:
        got = by_topic(make_reader(handle).iter_messages())
        handle.seek(0)
        channels = {c.topic: c.metadata for c in make_reader(handle).get_summary().channels.values()}
    assert set(got) == {f"/belt/b1/identified/{q}" for q in RESULT_QUANTITIES} | {
        f"/belt/b1/{t.name}" for t in EXTRA_TOPICS}
    level = [m["value"] for _, m in got["/belt/b1/detection/level"]]
    assert level == [LEVEL_NUMBER[i % len(LEVEL_NUMBER)] for i in range(12)]
    assert all("se" not in m for topic in ("detection/level", "detection/risk", "operating/temperature_C")
               for _, m in got[f"/belt/b1/{topic}"])
    assert [m["value"] for _, m in got["/belt/b1/detection/risk"]] == table.column("risk").to_pylist()
    for name in ("stiffness_change", "loss_factor_change"):
        messages = [m for _, m in got[f"/belt/b1/detection/{name}_percent"]]
        np.testing.assert_allclose([m["value"] for m in messages], 100 * table.column(name).to_numpy(), rtol=1e-15)
        np.testing.assert_allclose([m["se"] for m in messages], 100 * table.column(f"{name}_se").to_numpy(), rtol=1e-15)
        assert channels[f"/belt/b1/detection/{name}_percent"] == {"column": name, "scale": "100.0"}
    frequency = [m for _, m in got["/belt/b1/operating/frequency_Hz"]]
    assert [m["value"] for m in frequency] == table.column("frequency_Hz").to_pylist()
    assert [m["se"] for m in frequency] == table.column("frequency_se_Hz").to_pylist()
    assert [m["se"] for _, m in got["/belt/b1/operating/amplitude_mm"]] == table.column("amplitude_mm_se").to_pylist()
    assert [m["value"] for _, m in got["/belt/b1/operating/temperature_C"]][4:6] == [
        table.column("temperature_C")[4].as_py(), None]
    assert channels["/belt/b1/detection/level"] == {"column": "alert_level", "levels": "ok,watch,warning,alarm"}
    assert channels["/belt/b1/identified/E_m1_MPa"] == {"column": "E_m1_MPa"}


def test_without_detection_columns_only_what_the_table_has(tmp_path):
    table = windows(8, detection=False).drop_columns(["temperature_C", "amplitude_mm_se"])
    write(tmp_path / "r.mcap", table.to_pandas())  # a frame is accepted as well
    with open(tmp_path / "r.mcap", "rb") as handle:
        got = by_topic(make_reader(handle).iter_messages())
    assert set(got) == {f"/belt/b1/identified/{q}" for q in RESULT_QUANTITIES} | {
        "/belt/b1/operating/amplitude_mm", "/belt/b1/operating/frequency_Hz"}
    assert not any("se" in m for _, m in got["/belt/b1/operating/amplitude_mm"])
    assert all(len(v) == 8 for v in got.values())
    assert not {f"/belt/b1/{t.name}" for t in DETECTION_TOPICS} & set(got)


def test_only_the_identified_topics_when_asked(tmp_path):
    writer = write(tmp_path / "r.mcap", windows(5), quantities=["storage_MPa"], extra_topics=())
    with open(tmp_path / "r.mcap", "rb") as handle:
        assert set(by_topic(make_reader(handle).iter_messages())) == {"/belt/b1/identified/storage_MPa"}
    assert writer.messages == 5


def test_far_future_times_do_not_overflow(tmp_path):
    top = 2**63 - 1  # the last int64 ns (2262-04-11): t_start + t_end overflows int64
    table = windows(3).set_column(1, "t_start", pa.array([top - 3, top - 2, 0], pa.timestamp("ns", tz="UTC")))
    table = table.set_column(2, "t_end", pa.array([top, top, 1], pa.timestamp("ns", tz="UTC")))
    writer = write(tmp_path / "r.mcap", table, extra_topics=())
    with open(tmp_path / "r.mcap", "rb") as handle:
        got = by_topic(make_reader(handle).iter_messages(log_time_order=False))["/belt/b1/identified/storage_MPa"]
    assert [t for t, _ in got] == [top - 2, top - 1, 0] and writer.skipped == 0
    assert got[0][1]["timestamp"] == {"sec": (top - 2) // NS, "nsec": (top - 2) % NS}


def test_microsecond_times_beyond_int64_ns_are_kept_within_uint64(tmp_path):
    """2400 is past int64 ns but within MCAP's uint64 ns; 3000 is past both (skipped)."""
    starts = [datetime(2400, 1, 1, tzinfo=UTC), datetime(3000, 1, 1, tzinfo=UTC)]
    table = windows(2).set_column(1, "t_start", pa.array(starts, pa.timestamp("us", tz="UTC")))
    table = table.set_column(2, "t_end", pa.array([starts[0].replace(microsecond=3), starts[1]],
                                                  pa.timestamp("us", tz="UTC")))
    writer = write(tmp_path / "r.mcap", table, extra_topics=())
    with open(tmp_path / "r.mcap", "rb") as handle:
        reader = make_reader(handle)
        got = by_topic(reader.iter_messages())["/belt/b1/identified/tan_delta"]
        skipped = next(reader.iter_metadata()).metadata["skipped_windows"]
    start_ns = int(starts[0].timestamp()) * NS
    assert [t for t, _ in got] == [start_ns + 1500] and start_ns + 1500 > 2**63  # 1.5 us: the half microsecond kept
    assert writer.skipped == 1 and skipped == "1"


def test_times_before_1970_or_missing_are_skipped_and_counted(tmp_path):
    table = windows(6)
    start, end = (table.column(name).cast(pa.int64()).to_pylist() for name in ("t_start", "t_end"))
    start[1], end[1] = -40 * NS, -20 * NS  # before 1970 (midpoint -30 s)
    start[2], end[2] = -20 * NS - 1, 20 * NS + 1  # midpoint at 0, the epoch itself: kept
    start[4] = None  # missing
    for i, (name, values) in enumerate((("t_start", start), ("t_end", end)), start=1):
        table = table.set_column(i, name, pa.array(values, pa.int64()).cast(pa.timestamp("ns", tz="UTC")))
    writer = write(tmp_path / "r.mcap", table, metadata={"inputs": "x.mcap"})
    with open(tmp_path / "r.mcap", "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        got = by_topic(reader.iter_messages(log_time_order=False))
        metadata = next(reader.iter_metadata()).metadata
        counts = reader.get_summary().statistics.channel_message_counts
    times = [t for t, _ in got["/belt/b1/identified/E_m2_MPa"]]
    expected = [m for i, m in enumerate(midpoints(windows(6))) if i not in (1, 2, 4)]
    assert times == [expected[0], 0, *expected[1:]]
    assert writer.skipped == 2 and metadata["skipped_windows"] == "2" and metadata["inputs"] == "x.mcap"
    assert set(counts.values()) == {4} and writer.messages == 4 * len(got)


def test_an_empty_file_is_valid_and_metadata_must_be_text(tmp_path):
    write(tmp_path / "empty.mcap", windows(0))
    with open(tmp_path / "empty.mcap", "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        summary = reader.get_summary()
        assert list(reader.iter_messages()) == [] and summary.statistics.message_count == 0
        assert summary.channels == {} and summary.chunk_indexes == []
        assert [m.name for m in reader.iter_metadata()] == [METADATA_NAME]
    with pytest.raises(TypeError, match="str to str"):
        ResultsWriter(tmp_path / "bad.mcap", metadata={"windows": 3})
    with pytest.raises(ValueError, match="twice"):
        ResultsWriter(tmp_path / "bad.mcap", extra_topics=DETECTION_TOPICS * 2)
    assert not (tmp_path / "bad.mcap").exists()
