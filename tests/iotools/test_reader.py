"""The reader: message shapes, belts, topics, order, repeats, alignment, gaps, temperature, files, memory."""
import os
import random
import resource

import numpy as np
import pytest

from monitor.datasets import write_scenario
from monitor.errors import ConfigError, InputDataError
from monitor.iotools.recording import TemperatureSamples, join_temperature, load_time_series, read_recordings
from monitor.iotools.recording.assemble import cubic_at
from monitor.iotools.recording.payload import encode_block, encode_scalar
from tests.helpers import read_messages, read_metadata, scenario, write_messages

T0 = 1_709_251_200_000_000_000  # 2024-03-01T00:00:00Z
H = 50_000_000  # 20 Hz


def samples_of(reader):
    """{belt: {time_ns: (tension, displacement)}} and the chunks, reading everything."""
    out, chunks = {}, []
    for chunk in reader:
        chunks.append(chunk)
        belt = out.setdefault(chunk.belt_id, {})
        for t, f, x in zip(chunk.times_ns().tolist(), chunk.tension_N.tolist(), chunk.displacement_mm.tolist()):
            belt[t] = (f, x)
    return out, chunks


@pytest.fixture(scope="module")
def packed64(tmp_path_factory):
    sc = scenario({"recording": {"dtype": "float64", "chunk_kib": 16}})
    path, _ = write_scenario(sc, tmp_path_factory.mktemp("reader") / "packed64.mcap")
    return path


@pytest.mark.parametrize("message", ["block", "scalar"])
def test_every_shape_gives_the_same_samples(packed64, tmp_path, message):
    reference, _ = samples_of(read_recordings(packed64))
    other, _ = write_scenario(scenario({"recording": {"dtype": "float64", "message": message}}), tmp_path / "x.mcap")
    samples, chunks = samples_of(read_recordings(other))
    assert samples == reference
    assert {c.sample_rate_Hz for c in chunks} == {20.0}
    assert all(c.timing_jitter is None for c in chunks)  # shared instants: copied, not interpolated


def test_several_belts_metadata_and_unrelated_topics(tmp_path):
    sc = scenario({
        "recording": {"extra_topics": ["/diagnostics/cpu", "/camera/info"]},
        "belts": [
            {"belt_id": "b1", "schedule": {"frequency_Hz": 0.1}},
            {"belt_id": "line-2", "description": {"gauge_length_mm": 900.0, "cord_count": 5},
             "schedule": {"frequency_Hz": 0.05}},
        ],
    })
    path, _ = write_scenario(sc, tmp_path / "two.mcap")
    reader = read_recordings(path)
    samples, chunks = samples_of(reader)
    report = reader.report
    assert set(samples) == {"b1", "line-2"} == set(report.belts)
    assert report.belts["line-2"].description.geometry.gauge_length_mm == 900.0
    assert report.belts["line-2"].description.geometry.cord_count == 5
    assert report.belts["b1"].description.geometry.gauge_length_mm == 1000.0
    assert report.belts["b1"].description_source == "recording"
    assert set(report.ignored_topics) == {"/diagnostics/cpu", "/camera/info"}
    assert all(n > 0 for n in report.ignored_topics.values())
    assert report.belts["b1"].topics == {"tension": "/belt/b1/tension", "displacement": "/belt/b1/displacement",
                                         "temperature": "/belt/b1/temperature"}
    # the two belts' chunks interleave in time order
    starts = [c.start_ns for c in chunks if c.n_samples]
    assert len({c.belt_id for c in chunks}) == 2 and max(np.diff(starts)) < 20 * 60 * 10**9


def test_a_belt_named_ignored_is_read_like_any_other(tmp_path):
    # regression: ignored topics were routed by the string "ignored", which a belt id can equal
    sc = scenario({"recording": {"extra_topics": ["/diagnostics/cpu"]}, "belts": [{"belt_id": "ignored"}]})
    path, _ = write_scenario(sc, tmp_path / "ignored.mcap")
    reader = read_recordings(path)
    samples, _ = samples_of(reader)
    assert len(samples["ignored"]) == 2 * 180 * 20
    assert reader.report.belts["ignored"].samples["tension"] == 2 * 180 * 20
    assert list(reader.report.ignored_topics) == ["/diagnostics/cpu"]


def test_out_of_order_and_repeated_messages(packed64, tmp_path):
    reference, _ = samples_of(read_recordings(packed64))
    messages = read_messages(packed64)
    rng = random.Random(3)
    # shuffle within runs of 200 messages (chunks then overlap in time), repeat 5 % of them
    shuffled = []
    for i in range(0, len(messages), 200):
        part = messages[i : i + 200]
        rng.shuffle(part)
        shuffled.extend(part)
    repeated = rng.sample(range(len(shuffled)), len(shuffled) // 20)
    for i in sorted(repeated, reverse=True):
        shuffled.insert(min(i + rng.randrange(1, 300), len(shuffled)), shuffled[i])
    path = write_messages(tmp_path / "shuffled.mcap", shuffled, metadata=read_metadata(packed64), chunk_size=4096)
    reader = read_recordings(path)
    samples, _ = samples_of(reader)
    assert samples == reference
    belt = reader.report.belts["b1"]
    data_repeats = [m for m in (shuffled[i] for i in repeated) if not m[0].endswith("temperature")]
    assert sum(belt.repeated.values()) == 20 * len(data_repeats)  # 1 s blocks of 20 samples
    assert sum(belt.conflicting.values()) == 0 and sum(belt.overlapping.values()) == 0


def _block(topic, t_ns, values, fs=20.0):
    return (topic, t_ns, encode_block(t_ns, fs, values))


def test_overlapping_and_conflicting_blocks_keep_the_first(tmp_path):
    x = list(1.9 + 1.4 * np.sin(2 * np.pi * 0.1 * np.arange(100) / 20.0))
    messages = [
        _block("/belt/b1/displacement", T0, x[:20]),
        _block("/belt/b1/tension", T0, [v * 3000 for v in x[:20]]),
        # tension block starting inside the first one, between its instants: 10 overlapping samples
        _block("/belt/b1/tension", T0 + 10 * H + H // 2, [0.0] * 20),
        # displacement block at the first one's instant with other values: 20 conflicting samples
        _block("/belt/b1/displacement", T0, [9.9] * 20),
        _block("/belt/b1/displacement", T0 + 20 * H, x[20:40]),
    ]
    path = write_messages(tmp_path / "overlap.mcap", messages)
    reader = read_recordings(path)
    samples, chunks = samples_of(reader)
    belt = reader.report.belts["b1"]
    assert belt.overlapping["tension"] == 10 and belt.conflicting["displacement"] == 20
    assert samples["b1"][T0 + 5 * H] == (x[5] * 3000, x[5])  # the first block's values
    # the overlapping block's tail continues the tension stream, off the grid by half an interval:
    # interpolated (all zeros there); the junction's interval of 1.5 h is timing jitter |dt - h|/h
    # = 0.5 on the two grid samples interpolated across it, the tail's own intervals none
    assert samples["b1"][T0 + 25 * H][0] == 0.0
    [chunk] = chunks
    assert chunk.first_index == 0 and chunk.n_samples == 30  # tension ends at 29.5 h
    assert chunk.timing_jitter.tolist() == [0.0] * 19 + [0.5, 0.5] + [0.0] * 9
    assert any("overlapping" in line for line in reader.report.lost_lines())


def test_scalar_streams_with_their_own_timestamps_are_aligned(tmp_path):
    h_s = 0.05
    omega = 2 * np.pi * 0.1
    force = lambda t: 3300.0 + 3000.0 * np.sin(omega * t + 0.3)
    disp = lambda t: 1.9 + 1.4 * np.sin(omega * t)
    n = 400
    ns_force = np.arange(n) * H  # tension sampled on the second
    ns_disp = np.arange(n) * H + H // 3  # displacement a third of an interval later
    messages = []
    for i in range(n):
        for topic, ns, fn in (("tension", ns_force[i], force), ("displacement", ns_disp[i], disp)):
            t = T0 + int(ns)
            messages.append((f"/belt/b1/{topic}", t, encode_scalar(t, fn(ns / 1e9))))
    messages.sort(key=lambda m: m[1])
    path = write_messages(tmp_path / "scalars.mcap", messages)
    _, chunks = samples_of(read_recordings(path))
    assert len({c.segment for c in chunks}) == 1
    t = np.concatenate([(c.times_ns() - T0) / 1e9 for c in chunks])
    f = np.concatenate([c.tension_N for c in chunks])
    x = np.concatenate([c.displacement_mm for c in chunks])
    assert t[0] == (H // 3) / 1e9  # the grid starts at the later first sample
    np.testing.assert_allclose(x, disp(t), rtol=0, atol=1e-12)  # on the grid: copied
    # 4-point Lagrange error bound for a sinusoid: A (w h)^4 * (9/16)/4! = 6.8e-5 N here (linear
    # interpolation would be off by up to A (w h)^2 / 8 = 0.37 N); the ends fall back to linear
    inner = slice(2, -2)
    bound = 3000.0 * (omega * h_s) ** 4 * (9 / 16) / 24
    assert np.max(np.abs(f[inner] - force(t[inner]))) < 1.5 * bound
    assert np.max(np.abs(f - force(t))) < 3000.0 * (omega * h_s) ** 2 / 8


def test_cubic_is_exact_for_cubics_on_uneven_nodes(rng):
    t = np.cumsum(rng.uniform(0.5, 1.5, 30))
    poly = lambda x: 2.0 - 0.5 * x + 0.01 * x**2 - 0.003 * x**3
    g = np.linspace(t[1], t[-2], 200)
    np.testing.assert_allclose(cubic_at(t, poly(t), g), poly(g), rtol=1e-10, atol=1e-9)


def _scalar_stream(times_ns, fn):
    return [(topic, t, encode_scalar(t, fn(topic, t))) for t in times_ns for topic in ("/belt/b1/tension", "/belt/b1/displacement")]


def test_a_rate_of_fractional_ns_intervals_keeps_every_sample_and_its_rate(tmp_path):
    # regression: at 7.3 Hz sample times rounded to whole ns fall up to 0.5 ns before the grid
    # instants; the last sample of each segment was lost, and the rate came back as 7.300000000000001
    path, _ = write_scenario(scenario({"recording": {"sample_rate_hz": 7.3}}), tmp_path / "odd.mcap")
    reader = read_recordings(path)
    _, chunks = samples_of(reader)
    belt = reader.report.belts["b1"]
    per_burst = 1314  # 180 s at 7.3 Hz
    assert belt.samples["tension"] == belt.samples["displacement"] == 2 * per_burst
    assert belt.aligned_samples == 2 * per_burst and belt.segments == 2
    assert {c.sample_rate_Hz for c in chunks} == {7.3}
    assert all(c.timing_jitter is None for c in chunks)  # every sample on the grid


def test_a_gap_longer_than_two_intervals_ends_a_segment(tmp_path):
    value = lambda topic, t: float(t % 997)
    one_missing = [T0 + k * H for k in range(100) if k != 50]  # a 2-interval gap: same segment
    three_missing = [T0 + k * H for k in range(100) if k not in (50, 51, 52)]  # a 4-interval gap: a new one
    for times, segments in ((one_missing, 1), (three_missing, 2)):
        path = write_messages(tmp_path / f"gap{segments}.mcap", _scalar_stream(times, value))
        reader = read_recordings(path)
        _, chunks = samples_of(reader)
        assert reader.report.belts["b1"].segments == segments
        for chunk in chunks:  # no chunk spans the gap
            span = chunk.times_ns()
            assert not (span.min() < T0 + 50 * H < span.max()) or segments == 1


def test_dropouts_of_either_channel_split_segments(tmp_path):
    for channel in ("both", "tension", "displacement"):
        sc = scenario({"belts": {"b1": {"faults": [{"kind": "dropout", "channel": channel, "start": "60s",
                                                     "duration": "5s"}]}}})
        path, _ = write_scenario(sc, tmp_path / f"drop-{channel}.mcap")
        reader = read_recordings(path)
        samples, _ = samples_of(reader)
        assert reader.report.belts["b1"].segments == 3  # two bursts, the first split by the dropout
        lost = [t for t in samples["b1"] if T0 + 60 * 10**9 <= t < T0 + 65 * 10**9]
        assert lost == []


def test_temperature_join_rule():
    samples = TemperatureSamples(np.array([0, 60, 120, 1000], np.int64) * 10**9, np.array([10.0, 16.0, 22.0, 30.0]))
    query = np.array([30, 120, 150, 500, 990, -50], np.int64) * 10**9
    values, age, flags = join_temperature(samples, query, 120 * 10**9)
    np.testing.assert_allclose(values[:3], [13.0, 22.0, 22.0])  # interpolated; on a sample; nearest within 120 s
    assert list(flags) == ["ok", "ok", "ok", "stale", "ok", "ok"]
    assert values[3] == 22.0 and age[3] == pytest.approx(380.0)  # last known value, stale
    assert values[4] == 30.0 and values[5] == 10.0  # the nearest sample within the age limit
    values, age, flags = join_temperature(TemperatureSamples.empty(), query, 120 * 10**9)
    assert np.all(np.isnan(values)) and set(flags) == {"absent"} and np.all(np.isnan(age))


def test_temperature_in_chunks_stale_after_a_sensor_dropout(tmp_path):
    sc = scenario({"belts": {"b1": {"faults": [{"kind": "dropout", "channel": "temperature", "start": "5min"}]}}})
    path, _ = write_scenario(sc, tmp_path / "temp.mcap")
    _, chunks = samples_of(read_recordings(path))
    first, second = [c for c in chunks if c.start_ns < T0 + 5 * 60 * 10**9], [c for c in chunks if c.start_ns > T0 + 5 * 60 * 10**9]
    mid = lambda c: np.array([(c.start_ns + c.end_ns) // 2])
    assert all(join_temperature(c.temperature, mid(c), 120 * 10**9)[2][0] == "ok" for c in first if c.n_samples)
    # the second burst only knows the last sample of the first: stale, not absent
    assert all(join_temperature(c.temperature, mid(c), 120 * 10**9)[2][0] == "stale" for c in second if c.n_samples)


def test_no_temperature_topic_is_reported(tmp_path):
    messages = [m for m in read_messages(write_scenario(scenario(), tmp_path / "t.mcap")[0]) if "temperature" not in m[0]]
    path = write_messages(tmp_path / "no-temp.mcap", messages)
    reader = read_recordings(path)
    _, chunks = samples_of(reader)
    assert all(len(c.temperature) == 0 for c in chunks)
    assert any("no temperature topic" in w for w in reader.report.warnings)
    assert any("no 'belt' metadata" in w for w in reader.report.warnings)
    assert reader.report.belts["b1"].description_source == "default"


def test_reading_the_report_mid_stream_changes_nothing(tmp_path):
    # a cut file (no summary) whose temperature sensor comes up late: at the first chunk the
    # temperature topic is not known yet; the report read then must not leave its warning behind
    messages = []
    for k in range(300):  # 300 s of 1 s blocks, temperature from 200 s on
        t = T0 + k * 10**9
        x = 1.9 + 1.25 * np.sin(2 * np.pi * 0.1 * (k + np.arange(20) / 20))
        messages += [_block("/belt/b1/tension", t, 3000 * x), _block("/belt/b1/displacement", t, x)]
        if k >= 200 and k % 10 == 0:
            messages.append(("/belt/b1/temperature", t, encode_scalar(t, 21.0)))
    whole = write_messages(tmp_path / "late.mcap", messages, chunk_size=4096)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.9)])
    reader = read_recordings(cut, chunk_samples=100)
    early = None
    for chunk in reader:
        early = early or reader.report
    warning = "belt b1: no temperature topic; windows are flagged 'absent'"
    assert warning in early.warnings  # true when it was read
    final = reader.report
    assert "temperature" in final.belts["b1"].topics and final.belts["b1"].samples["temperature"] > 0
    assert warning not in final.warnings and final.warnings == reader.report.warnings


def test_rotated_files_replay_as_one_stream(packed64, tmp_path):
    reference, ref_chunks = samples_of(read_recordings(packed64))
    messages = read_messages(packed64)
    metadata = read_metadata(packed64)
    cut = T0 + 90 * 10**9  # in the middle of the first burst
    first = write_messages(tmp_path / "log_000.mcap", [m for m in messages if m[1] < cut], metadata=metadata)
    second = write_messages(tmp_path / "log_001.mcap", [m for m in messages if m[1] >= cut], metadata=metadata)
    reader = read_recordings([second, first])  # given in the wrong order
    samples, chunks = samples_of(reader)
    assert samples == reference
    assert reader.report.belts["b1"].segments == 2  # no break at the file boundary
    assert len(reader.report.files) == 2


def test_more_rotated_files_than_the_open_file_limit(tmp_path):
    # regression: every input file was opened at once; a logger's hundreds of hourly files hit
    # the open-file limit. Here 60 files whose messages interleave in time (each is needed from
    # the first chunk to the last, the worst case) are read under a limit of 24 more descriptors
    source, _ = write_scenario(scenario({"duration": "4min"}), tmp_path / "source.mcap")
    messages, metadata = read_messages(source), read_metadata(source)
    n = 60
    paths = [write_messages(tmp_path / f"part{i:03d}.mcap", messages[i::n], metadata=metadata) for i in range(n)]
    reference, _ = samples_of(read_recordings(source))
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (len(os.listdir("/proc/self/fd")) + 24, hard))
    try:
        reader = read_recordings(paths)
        samples, _ = samples_of(reader)
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    assert samples == reference and len(reader.report.files) == n


def test_a_file_removed_before_it_is_read_is_an_input_error(packed64, tmp_path):
    copy = tmp_path / "rotated.mcap"
    copy.write_bytes(packed64.read_bytes())
    reader = read_recordings([copy])
    copy.unlink()  # e.g. a log rotation deleting old files while the replay runs
    with pytest.raises(InputDataError, match="cannot be opened"):
        list(reader)


def test_conflicting_belt_descriptions_and_bad_metadata(packed64, tmp_path):
    messages = read_messages(packed64)
    metadata = read_metadata(packed64)
    other = [(name, {**values, "gauge_length_mm": "900"}) for name, values in metadata]
    a = write_messages(tmp_path / "a.mcap", messages[:10], metadata=metadata)
    b = write_messages(tmp_path / "b.mcap", messages[10:], metadata=other)
    # metadata has no CRC: a disagreement or a damaged value never refuses the recording; the first
    # description is kept, a damaged value takes the default, each with a warning
    reader = read_recordings([a, b])
    samples, _ = samples_of(reader)
    assert samples["b1"]
    assert reader.description("b1")[0].geometry.gauge_length_mm == 1000.0
    assert any("described differently" in w for w in reader.report.warnings)
    bad = write_messages(tmp_path / "bad.mcap", messages, metadata=[("belt", {"belt_id": "b1", "width_mm": "wide",
                                                                             "cord_count": "5", "colour": "red"})])
    reader = read_recordings(bad)
    samples_of(reader)
    belt = reader.report.belts["b1"]
    assert belt.description.geometry.width_mm == 75.0 and belt.description.geometry.cord_count == 5
    assert belt.description_source == "recording"
    assert any("width_mm" in w and "default 75.0" in w for w in belt.description_warnings)
    assert any("unknown key 'colour' ignored" in w for w in belt.description_warnings)
    assert set(belt.description_warnings) <= set(reader.report.warnings)
    assert belt.to_dict()["description_warnings"] == list(belt.description_warnings)


def test_belt_file_overrides_the_recording(packed64, tmp_path):
    belts = tmp_path / "belts.toml"
    belts.write_text("[belts.b1]\ncord_E_f_MPa = 9000.0\n")
    reader = read_recordings(packed64, belt_file=belts)
    description, source = reader.description("b1")
    assert description.cords.modulus_MPa == 9000.0 and source == "recording+config"
    belts.write_text("[belts.b1]\ncord_E_f_MPa = 'stiff'\n")
    with pytest.raises(ConfigError):
        read_recordings(packed64, belt_file=belts)


def test_topic_map_reaches_other_names(packed64, tmp_path):
    rename = {"/belt/b1/tension": "/plc/line7/loadcell", "/belt/b1/displacement": "/plc/line7/lvdt"}
    messages = [(rename.get(t, t), lt, d) for t, lt, d in read_messages(packed64) if "temperature" not in t]
    path = write_messages(tmp_path / "plc.mcap", messages)
    with pytest.raises(InputDataError, match="no belt channels"):
        list(read_recordings(path))
    mapping = {"/plc/line7/loadcell": "line7/tension", "/plc/line7/lvdt": "line7/displacement"}
    samples, _ = samples_of(read_recordings(path, topic_map=mapping))
    assert set(samples) == {"line7"} and len(samples["line7"]) == 2 * 180 * 20
    with pytest.raises(ConfigError):
        read_recordings(path, topic_map={"/plc/line7/lvdt": "line7/pressure"})


def test_memory_is_bounded_by_chunks_not_length(tmp_path):
    """The mechanism: the samples held at once do not grow with the recording's length."""
    peaks = {}
    for minutes in (10, 40):
        sc = scenario({"duration": f"{minutes}min", "logging": {"mode": "continuous"},
                       "recording": {"chunk_kib": 32}})
        path, _ = write_scenario(sc, tmp_path / f"c{minutes}.mcap")
        reader = read_recordings(path, chunk_samples=2048)
        _, chunks = samples_of(reader)
        assert max(c.n_samples for c in chunks) == 2048
        peaks[minutes] = reader.report.belts["b1"].peak_buffered_samples
    # a 32 KiB MCAP chunk holds about 2 x 1,000 samples; held: a chunk of output plus what one
    # MCAP chunk brings, at most ~2 x 2048 + 2 x 1,000 whatever the length
    assert peaks[40] <= 1.1 * peaks[10] and peaks[40] < 8000


def test_chunking_does_not_change_the_samples(packed64):
    small, small_chunks = samples_of(read_recordings(packed64, chunk_samples=100))
    large, _ = samples_of(read_recordings(packed64))
    assert small == large and max(c.n_samples for c in small_chunks) == 100


def test_load_time_series(tmp_path, packed64):
    segments = load_time_series(packed64)
    assert [s.segment for s in segments] == [0, 1]
    first = segments[0]
    assert len(first) == 180 * 20 and first.sample_rate_Hz == 20.0
    np.testing.assert_allclose(np.diff(first.t_s), 0.05)
    # 20 degC sampled with 0.05 degC noise; joined values interpolate between samples, so none is
    # farther from 20 than the farthest of the few samples: within 5 standard deviations
    assert np.all(np.abs(first.temperature_C - 20.0) < 5 * 0.05)
    assert first.description.belt_id == "b1" and first.description_source == "recording"
    widened = load_time_series(packed64, belt_config=(None, {"b1": {"width_mm": 80}}))
    assert widened[0].description.geometry.width_mm == 80 and widened[0].description_source == "recording+config"
    sc = scenario({"belts": [{"belt_id": "a"}, {"belt_id": "b"}]})
    two, _ = write_scenario(sc, tmp_path / "two.mcap")
    with pytest.raises(InputDataError, match="several belts"):
        load_time_series(two)
    assert load_time_series(two, belt_id="b")[0].belt_id == "b"
    with pytest.raises(InputDataError, match="no data for belt"):
        load_time_series(two, belt_id="c")


def test_log_times_far_from_the_timestamps_are_reported(packed64, tmp_path):
    reference, _ = samples_of(read_recordings(packed64))
    # a logger that stamps log_time when it wrote the file, an hour later, in file order
    messages = [(t, lt + 3600 * 10**9, d) for t, lt, d in read_messages(packed64)]
    path = write_messages(tmp_path / "late.mcap", messages, metadata=read_metadata(packed64))
    reader = read_recordings(path)
    samples, _ = samples_of(reader)
    assert samples == reference
    assert any("log_time more than 1 s" in w for w in reader.report.warnings)


def test_chunks_claiming_wrong_time_ranges_do_not_hold_everything(packed64, tmp_path, monkeypatch):
    import monitor.iotools.recording.reader as reader_module

    monkeypatch.setattr(reader_module, "MAX_HELD_MESSAGES", 50)
    messages = read_messages(packed64)
    # every log_time 0 but the last: the watermark cannot advance until the end of the file
    rewritten = [(t, 0 if i < len(messages) - 1 else lt, d) for i, (t, lt, d) in enumerate(messages)]
    path = write_messages(tmp_path / "zero.mcap", rewritten, metadata=read_metadata(packed64), chunk_size=2048)
    reader = read_recordings(path)
    samples, _ = samples_of(reader)
    assert samples == samples_of(read_recordings(packed64))[0]  # the file was in time order anyway
    assert any("out of log-time order" in w for w in reader.report.warnings)
    assert 0 < reader.peak_held_messages <= 50


def test_a_message_repeated_much_later_is_counted_as_a_repeat(packed64, tmp_path):
    messages = [m for m in read_messages(packed64) if "temperature" not in m[0]]
    # the 100th block re-sent a minute later: logged then (log_time), its samples long aligned
    topic, _, payload = messages[100]
    again = (topic, messages[100 + 2 * 60][1], payload)
    later = messages[: 100 + 2 * 60] + [again] + messages[100 + 2 * 60 :]
    path = write_messages(tmp_path / "again.mcap", later, metadata=read_metadata(packed64), chunk_size=2048)
    reader = read_recordings(path)
    list(reader)
    belt = reader.report.belts["b1"]
    channel = again[0].rsplit("/", 1)[1]
    assert belt.repeated[channel] == 20 and belt.overlapping[channel] == 0 == belt.conflicting[channel]
