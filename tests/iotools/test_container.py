"""Damaged and foreign files: each case read as far as it can be, with the loss reported."""
import struct
import zlib

import pytest
from mcap.writer import CompressionType

from monitor.datasets import write_scenario
from monitor.errors import InputDataError
from monitor.iotools.recording import read_recordings
from monitor.iotools.recording.container import MAX_CHUNK_BYTES, scan_file
from tests.helpers import FOREIGN_MCAP, read_messages, scenario, write_messages

FOREIGN = FOREIGN_MCAP


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A recording of many small chunks (8 KiB), one 3-minute burst."""
    sc = scenario({"duration": "4min", "recording": {"chunk_kib": 8}})
    path, _ = write_scenario(sc, tmp_path_factory.mktemp("container") / "rec.mcap")
    return path


def _samples(path) -> dict:
    """All aligned samples: {time_ns: (tension, displacement)}."""
    reader = read_recordings(path)
    out = {}
    for chunk in reader:
        for t, f, x in zip(chunk.times_ns(), chunk.tension_N, chunk.displacement_mm):
            out[int(t)] = (f, x)
    return out, reader.report


def test_not_mcap_empty_missing(tmp_path):
    (tmp_path / "text.mcap").write_text("hello, this is not MCAP\n")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(InputDataError, match="not an MCAP file"):
        read_recordings(tmp_path / "text.mcap")
    with pytest.raises(InputDataError, match="empty"):
        read_recordings(tmp_path / "empty.mcap")
    with pytest.raises(InputDataError, match="no such file"):
        read_recordings(tmp_path / "missing.mcap")
    with pytest.raises(InputDataError, match="directory"):
        read_recordings(tmp_path)


def test_the_foreign_files_are_there():
    assert len(FOREIGN) >= 5, "the foreign MCAP files (fixtures/data/mcap-foreign) are missing"


@pytest.mark.parametrize("path", FOREIGN, ids=[p.name for p in FOREIGN])
def test_foreign_files_have_no_belt_channels(path):
    with pytest.raises(InputDataError) as info:
        list(read_recordings(path))
    message = str(info.value)
    assert "no belt channels" in message and "\n" not in message
    assert path.name in message


def test_truncated_file_keeps_what_comes_before_the_cut(recording, tmp_path):
    full, _ = _samples(recording)
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    kept, report = _samples(cut)
    assert report.files[0].complete is False
    kinds = {loss.kind for loss in report.losses}
    assert "truncated" in kinds
    lost = [loss for loss in report.losses if loss.kind == "truncated"][0]
    # the cut chunk's header survived: the report says which time range was lost
    assert lost.t_first_ns is not None and lost.t_last_ns >= lost.t_first_ns
    assert 0.4 * len(full) < len(kept) < 0.7 * len(full)
    # everything kept is exactly what the intact file holds, and it is the earliest part
    assert all(full[t] == v for t, v in kept.items())
    assert max(kept) < min(set(full) - set(kept))


def test_corrupted_chunk_is_skipped_and_reported(recording, tmp_path):
    full, _ = _samples(recording)
    units = scan_file(recording).units
    victim = units[len(units) // 2]
    data = bytearray(recording.read_bytes())
    middle = victim.data_offset + victim.data_length // 2
    data[middle : middle + 16] = bytes(b ^ 0x5A for b in data[middle : middle + 16])
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    kept, report = _samples(bad)
    corrupt = [loss for loss in report.losses if loss.kind == "corrupt_chunk"]
    assert len(corrupt) == 1 and corrupt[0].offset == victim.offset
    assert (corrupt[0].t_first_ns, corrupt[0].t_last_ns) == (victim.start_ns, victim.end_ns)
    assert all(full[t] == v for t, v in kept.items())
    missing = sorted(set(full) - set(kept))
    # what is missing lies within the damaged chunk's time range (the two channels of a block may sit
    # in neighbouring chunks, so a block's partner is lost with it)
    assert missing and victim.start_ns - 2e9 <= missing[0] and missing[-1] <= victim.end_ns + 2e9
    assert report.belts["b1"].segments == 2  # the hole splits the burst


def test_chunk_record_claiming_a_huge_size(recording, tmp_path):
    units = scan_file(recording).units
    victim = units[3]
    data = bytearray(recording.read_bytes())
    struct.pack_into("<Q", data, victim.offset + 1, 2**62)
    bad = tmp_path / "huge.mcap"
    bad.write_bytes(bytes(data))
    kept, report = _samples(bad)
    # the file's summary says where the chunk and the records after it are: the chunk is read past its
    # damaged length (its CRC vouches for its content), and nothing is lost (tests/iotools/test_damage.py
    # has the same damage without a summary)
    full, _ = _samples(recording)
    assert kept == full and not report.losses
    assert any("claims" in w and f"byte {victim.offset}" in w for w in report.warnings)


def test_chunk_claiming_a_huge_uncompressed_size(recording, tmp_path):
    units = scan_file(recording).units
    victim = units[2]
    data = bytearray(recording.read_bytes())
    # chunk body: start u64, end u64, uncompressed size u64, crc u32, ...
    struct.pack_into("<Q", data, victim.offset + 9 + 16, MAX_CHUNK_BYTES + 1)
    bad = tmp_path / "bomb.mcap"
    bad.write_bytes(bytes(data))
    kept, report = _samples(bad)
    loss = [l for l in report.losses if l.kind == "oversized_record"]
    assert len(loss) == 1 and loss[0].offset == victim.offset
    assert any(t > victim.end_ns for t in kept)  # later chunks are read


def test_message_record_claiming_more_than_its_chunk(tmp_path):
    messages = [(f"/belt/b1/{c}", 10**18 + i * 10**9, f'{{"timestamp":{{"sec":{10**9 + i},"nsec":0}},"value":{i}.0}}'.encode())
                for i in range(40) for c in ("tension", "displacement")]
    path = write_messages(tmp_path / "plain.mcap", messages, compression=CompressionType.NONE, chunk_size=1 << 20)
    unit = scan_file(path).units[0]
    data = bytearray(path.read_bytes())
    chunk = bytes(data[unit.data_offset : unit.data_offset + unit.data_length])
    # find the 30th message record inside the chunk and make it claim 1 GB; fix the chunk CRC
    pos, seen = 0, 0
    while True:
        opcode, length = struct.unpack_from("<BQ", chunk, pos)
        if opcode == 5:
            seen += 1
            if seen == 30:
                break
        pos += 9 + length
    patched = bytearray(chunk)
    struct.pack_into("<Q", patched, pos + 1, 10**9)
    data[unit.data_offset : unit.data_offset + unit.data_length] = patched
    struct.pack_into("<I", data, unit.offset + 9 + 24, zlib.crc32(bytes(patched)))
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    reader = read_recordings(bad)
    chunks = list(reader)
    report = reader.report
    loss = [l for l in report.losses if l.kind == "corrupt_chunk"]
    assert len(loss) == 1 and "beyond the chunk" in loss[0].detail
    # the 29 messages before the bad record are kept: 15 tension and 14 displacement samples, 1 s apart
    assert report.belts["b1"].samples["tension"] + report.belts["b1"].samples["displacement"] == 29
    assert sum(c.n_samples for c in chunks) == 14


@pytest.mark.parametrize("compression, chunked", [(CompressionType.LZ4, True), (CompressionType.NONE, True),
                                                  (CompressionType.NONE, False)])
def test_other_layouts_read_alike(recording, tmp_path, compression, chunked):
    reference, _ = _samples(recording)
    messages = read_messages(recording)
    from tests.helpers import read_metadata

    copy = write_messages(tmp_path / "copy.mcap", messages, metadata=read_metadata(recording),
                          compression=compression, chunked=chunked)
    samples, report = _samples(copy)
    assert samples == reference
    assert report.files[0].complete and not report.losses
