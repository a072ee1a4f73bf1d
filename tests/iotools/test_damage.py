"""Damaged framing, the file's summary cross-checked, bounded decompression: nothing lost silently."""
import json
import struct

import pytest
import zstandard

from monitor.datasets import write_scenario
from monitor.iotools.recording import read_recordings
from monitor.iotools.recording.container import MAX_CHUNK_BYTES, scan_file
from monitor.iotools.recording.framing import Loss
from tests.fuzz.mcapfile import HEADER, McapFile, chunk_body, message, message_parts, regions_of
from tests.helpers import scenario


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Many small chunks (8 KiB), one 3-minute burst, with the summary a writer makes."""
    sc = scenario({"duration": "4min", "recording": {"chunk_kib": 8}})
    path, _ = write_scenario(sc, tmp_path_factory.mktemp("damage") / "rec.mcap")
    return path


def read(path):
    """{time_ns: (tension, displacement)} of every aligned sample, and the report."""
    reader = read_recordings(path)
    out = {}
    for chunk in reader:
        for t, f, x in zip(chunk.times_ns().tolist(), chunk.tension_N.tolist(), chunk.displacement_mm.tolist()):
            out[t] = (f, x)
    return out, reader.report


@pytest.fixture(scope="module")
def intact(recording):
    return read(recording)


def chunks(blob):
    return [r for r in regions_of(blob) if r.kind == "chunk"]


def write(tmp_path, data, name="bad.mcap"):
    path = tmp_path / name
    path.write_bytes(bytes(data))
    return path


def length_plus_one(data, chunk):
    struct.pack_into("<Q", data, chunk.start + 1, chunk.end - chunk.start - HEADER.size + 1)


def length_minus_one(data, chunk):
    struct.pack_into("<Q", data, chunk.start + 1, chunk.end - chunk.start - HEADER.size - 1)


def opcode(value):
    def damage(data, chunk):
        data[chunk.start] = value
    damage.__name__ = f"opcode_0x{value:02x}"
    return damage


@pytest.mark.parametrize("damage", [length_plus_one, length_minus_one, opcode(0x05), opcode(0x80), opcode(0xFF),
                                    opcode(0x02), opcode(0x0F), opcode(0x31)], ids=lambda d: d.__name__)
def test_a_damaged_chunk_record_header_is_read_where_the_summary_puts_it(recording, intact, tmp_path, damage):
    blob = recording.read_bytes()
    victim = chunks(blob)[len(chunks(blob)) // 2]
    data = bytearray(blob)
    damage(data, victim)
    samples, report = read(write(tmp_path, data))
    # the chunk's content is intact (its CRC says so) and the summary says where it is: nothing is lost
    assert samples == intact[0]
    assert not report.losses and not report.data_lost and report.files[0].complete
    assert report.files[0].units == intact[1].files[0].units and report.files[0].units_lost == 0
    assert report.warnings  # what was damaged, and how it was read past


def test_a_removed_chunk_is_lost_with_the_time_range_the_summary_gives(recording, intact, tmp_path):
    blob = recording.read_bytes()
    victim = chunks(blob)[3]
    samples, report = read(write(tmp_path, blob[: victim.start] + blob[victim.end :]))
    lost = [loss for loss in report.losses if loss.kind == "missing_chunk"]
    assert len(lost) == 1 and (lost[0].t_first_ns, lost[0].t_last_ns) == (victim.t_first_ns, victim.t_last_ns)
    assert report.data_lost and report.files[0].units_lost == 1
    assert report.files[0].units == intact[1].files[0].units
    missing = sorted(set(intact[0]) - set(samples))
    assert missing and all(samples[t] == intact[0][t] for t in samples)
    # what is missing lies in the chunk's time range (a block's partner may sit in a neighbouring chunk)
    assert victim.t_first_ns - 2e9 <= missing[0] and missing[-1] <= victim.t_last_ns + 2e9
    assert any("away from the offsets" in w for w in report.warnings)  # the later chunks moved up


def without_summary(blob) -> bytes:
    """The same file, closed properly but with an empty summary section (nothing to cross-check)."""
    mcap = McapFile.parse(blob)
    mcap.summary = []
    return mcap.to_bytes()


@pytest.mark.parametrize("value", [0x80, 0xFF, 0x05, 0x02, 0x31])
def test_without_a_summary_a_chunk_with_a_damaged_opcode_is_known_by_its_header(recording, intact, tmp_path, value):
    blob = without_summary(recording.read_bytes())
    victim = chunks(blob)[2]
    data = bytearray(blob)
    data[victim.start] = value
    samples, report = read(write(tmp_path, data))
    assert samples == intact[0] and not report.data_lost and report.files[0].complete
    assert any(f"byte {victim.start} has opcode 0x{value:02x} but is a chunk" in w for w in report.warnings)


def test_without_a_summary_reading_resumes_at_the_next_chunk(recording, intact, tmp_path):
    blob = without_summary(recording.read_bytes())
    found = chunks(blob)
    victim = found[3]
    data = bytearray(blob)
    struct.pack_into("<Q", data, victim.start + 1, 2**62)
    samples, report = read(write(tmp_path, data))
    loss = [l for l in report.losses if l.kind == "oversized_record"]
    assert len(loss) == 1 and loss[0].offset == victim.start and "reading resumed at byte" in loss[0].detail
    # the loss covers the damaged chunk and its message indexes, up to the next chunk found by its header
    assert loss[0].offset + loss[0].n_bytes == found[4].start
    assert report.files[0].complete  # the footer was found
    assert any(t > victim.t_last_ns for t in samples)  # later chunks are read
    missing = sorted(set(intact[0]) - set(samples))
    assert missing and victim.t_first_ns - 2e9 <= missing[0] and missing[-1] <= victim.t_last_ns + 2e9
    assert all(samples[t] == intact[0][t] for t in samples)


def test_a_chunk_with_a_damaged_header_reports_no_impossible_times(recording, tmp_path):
    blob = without_summary(recording.read_bytes())
    victim = chunks(blob)[1]
    data = bytearray(blob)
    # times of garbage and a data length beyond the record: the chunk cannot be read, its times cannot be true
    struct.pack_into("<QQ", data, victim.start + HEADER.size, 2**64 - 5, 12345)
    struct.pack_into("<Q", data, victim.start + HEADER.size + 32 + 4, 2**40)
    _, report = read(write(tmp_path, data))
    assert report.data_lost
    loss = [l for l in report.losses if l.offset == victim.start]
    assert len(loss) == 1 and loss[0].t_first_ns is None and loss[0].t_last_ns is None
    json.dumps(report.to_dict())


def test_loss_times_that_cannot_be_true_are_dropped():
    assert Loss("f", "k", "d", 0, 0, 14058219955602593720, 101881468415).t_first_ns is None
    assert Loss("f", "k", "d", 0, 0, 2 * 10**18, 10**18).t_last_ns is None  # last before first
    assert Loss("f", "k", "d", 0, 0, 10**18, 2 * 10**18).t_last_ns == 2 * 10**18


def test_a_duplicated_chunk_loses_nothing(recording, intact, tmp_path):
    blob = recording.read_bytes()
    victim = chunks(blob)[2]
    samples, report = read(write(tmp_path, blob[: victim.end] + blob[victim.start : victim.end] + blob[victim.end :]))
    assert samples == intact[0] and not report.data_lost
    assert sum(report.belts["b1"].repeated.values()) > 0


def test_damage_in_the_summary_costs_no_data(recording, intact, tmp_path):
    blob = recording.read_bytes()
    summary = [r for r in regions_of(blob) if r.kind == "summary"]
    data = bytearray(blob)
    data[summary[len(summary) // 2].start + 12] ^= 0x55
    samples, report = read(write(tmp_path, data))
    assert samples == intact[0] and not report.data_lost and report.files[0].complete
    assert any("summary" in w for w in report.warnings)


def _mutated(recording, edit):
    mcap = McapFile.parse(recording.read_bytes())
    fields, records = mcap.chunk_records(2)
    edit(mcap, records)
    return mcap.to_bytes()


def test_a_message_missing_from_a_chunk_is_found_by_the_statistics(recording, intact, tmp_path):
    def drop(mcap, records):
        j = next(j for j, r in enumerate(records) if r.opcode == 5 and b"values_b64" in message_parts(r)[3])
        mcap.set_chunk_records(2, records[:j] + records[j + 1 :])

    samples, report = read(write(tmp_path, _mutated(recording, drop)))
    lost = [loss for loss in report.losses if loss.kind == "missing_messages"]
    assert len(lost) == 1 and "statistics list" in lost[0].detail and report.data_lost
    assert len(samples) < len(intact[0])


def test_a_huge_message_is_refused_with_bounded_decompression(recording, intact, tmp_path):
    def bomb(mcap, records, honest):
        j = next(j for j, r in enumerate(records) if r.opcode == 5)
        channel, sequence, log_time, raw = message_parts(records[j])
        head = json.loads(raw)
        huge = json.dumps({"timestamp": head["timestamp"], "sample_rate_hz": 20.0, "values": [0.0] * 2}).encode()
        huge = huge.replace(b"0.0, 0.0", b"0.0," * (100 * 2**20 // 4) + b"0.0")  # 100 MB of JSON
        records = records[:j] + [message(channel, log_time, huge, sequence)] + records[j + 1 :]
        raw_chunk = b"".join(r.to_bytes() for r in records)
        fields, _ = mcap.chunk_records(2)
        body = chunk_body(fields["start"], fields["end"], "zstd", raw_chunk,
                          compressed=zstandard.ZstdCompressor(level=1).compress(raw_chunk),
                          usize=None if honest else fields["usize"], crc=None if honest else fields["crc"])
        mcap.set_chunk_body(2, body)

    honest = write(tmp_path, _mutated(recording, lambda m, r: bomb(m, r, True)), "honest.mcap")
    assert len(honest.read_bytes()) < 2 * len(recording.read_bytes())  # a small file
    samples, report = read(honest)
    assert [loss.kind for loss in report.losses] == ["oversized_record"]
    assert f"limit {MAX_CHUNK_BYTES}" in report.losses[0].detail
    lying = write(tmp_path, _mutated(recording, lambda m, r: bomb(m, r, False)), "lying.mcap")
    samples, report = read(lying)
    assert [loss.kind for loss in report.losses] == ["corrupt_chunk"]
    assert "more than the" in report.losses[0].detail  # decompression stopped one byte past the declared size
    assert len(samples) < len(intact[0]) and all(samples[t] == intact[0][t] for t in samples)


def test_scan_units_of_an_intact_file_are_its_summarys(recording):
    scan = scan_file(recording)
    assert scan.complete and not scan.losses and not scan.conflicts and scan.missing_units == 0
    assert [u.offset for u in scan.units] == [c.offset for c in scan.summary.chunks]
    assert sum(scan.summary.channel_counts.values()) > 0


def test_a_zeroed_chunk_header_is_a_loss_even_without_a_summary(recording, intact, tmp_path):
    # zeros make a header that parses (an empty uncompressed chunk, no CRC), the chunk's data left as slack
    blob = without_summary(recording.read_bytes())
    victim = chunks(blob)[2]
    data = bytearray(blob)
    body = victim.start + HEADER.size
    data[body : body + 64] = bytes(64)
    samples, report = read(write(tmp_path, data))
    assert report.data_lost
    loss = [l for l in report.losses if "follow its data" in l.detail]
    assert len(loss) == 1 and loss[0].n_bytes > 0
    assert len(samples) < len(intact[0]) and all(samples[t] == intact[0][t] for t in samples)


def test_zeroed_records_inside_an_uncompressed_chunk_without_a_crc_are_a_loss(recording, intact, tmp_path):
    from mcap.writer import CompressionType

    from tests.helpers import read_messages, read_metadata, write_messages

    plain = write_messages(tmp_path / "plain.mcap", read_messages(recording), metadata=read_metadata(recording),
                           compression=CompressionType.NONE, chunk_size=8192)
    blob = without_summary(plain.read_bytes())
    victim = chunks(blob)[3]
    data = bytearray(blob)
    body = victim.start + HEADER.size
    data[body + 24 : body + 28] = bytes(4)  # no CRC
    data[body + 200 : body + 400] = bytes(200)  # records zeroed: opcode 0, length 0
    samples, report = read(write(tmp_path, data))
    assert [loss.kind for loss in report.losses] == ["corrupt_chunk"] and "opcode 0x00" in report.losses[0].detail
    assert all(samples[t] == intact[0][t] for t in samples)
