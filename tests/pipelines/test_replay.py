"""End to end: recordings in, windows.parquet / rejects.parquet / summary.json / results.mcap out."""
import json
import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from monitor.datasets import write_scenario
from monitor.errors import InputDataError
from monitor.identification.frames import column
from monitor.identification.stream import MapStage, PassThrough, identify_frames
from monitor.iotools.recording import read_recordings
from monitor.iotools.recording.container import scan_file
from pipelines.cli import main
from pipelines.outputs import REPLAY_OUTPUTS
from pipelines.replay import replay
from tests.helpers import FOREIGN_MCAP, RECORDINGS, read_messages, read_metadata, scenario, write_messages

FIXTURES = RECORDINGS
FOREIGN = FOREIGN_MCAP
CONTRACT_COLUMNS = ["belt_id", "t_start", "t_end", "frequency_Hz", "amplitude_mm", "offset_mm", "temperature_C",
                    "a0_N", "a1_N", "b1_N", "r2", "relaxed_MPa", "storage_MPa", "loss_MPa", "E_m1_MPa", "E_m2_MPa",
                    "eta_m_MPa_s"] + [f"{c}_se" for c in ("relaxed_MPa", "storage_MPa", "loss_MPa", "E_m1_MPa",
                                                           "E_m2_MPa", "eta_m_MPa_s")]


@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    directory = tmp_path_factory.mktemp("replay")
    sc = scenario({
        "duration": "3h", "logging": {"every": "20min", "burst": "4min"},
        "belts": {"b1": {"schedule": {"frequency_Hz": {"cycle": [0.05, 0.1, 0.12]},
                                      "amplitude_mm": {"random": [0.75, 1.5]}}}},
    })
    recording, truth = write_scenario(sc, directory / "rt.mcap")
    result = replay(recording, directory / "out")
    return recording, truth, result


def _with_truth(windows: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    mid = windows["t_start"] + (windows["t_end"] - windows["t_start"]) / 2
    left = windows.assign(time=mid).sort_values("time")
    right = truth.rename(columns={c: f"{c}_true" for c in truth.columns if c != "time"}).sort_values("time")
    return pd.merge_asof(left, right, on="time", direction="nearest")


def test_identified_values_match_the_truth(round_trip):
    _, truth_path, result = round_trip
    windows = pd.read_parquet(result.outputs["windows"])
    merged = _with_truth(windows, pd.read_parquet(truth_path))
    assert len(merged) > 100
    # frequency (one estimate per epoch) and amplitude within 5 of their standard errors
    for name, se in (("frequency_Hz", "frequency_se_Hz"), ("amplitude_mm", "amplitude_mm_se")):
        z = (merged[name] - merged[f"{name}_true"]) / merged[se]
        assert np.max(np.abs(z)) < 5, name
    # E_m1 = q0 + E''(1 + (w tau)^2)/(w tau) with w tau = (E' - q0)/E'': its first-order standard
    # error holds only where E' - q0 is well determined (docs/physics.md §5); at 0.05 Hz it is not
    gap = merged["storage_MPa"] - merged["relaxed_MPa"]
    gap_se = np.sqrt(merged["storage_MPa_se"] ** 2 + merged["relaxed_MPa_se"] ** 2
                     - 2 * merged["corr_relaxed_storage"] * merged["storage_MPa_se"] * merged["relaxed_MPa_se"])
    determined = gap / gap_se > 5
    assert determined.sum() > 50 and not determined[merged["frequency_Hz"] < 0.06].any()
    for name, rows in (("relaxed_MPa", merged), ("storage_MPa", merged), ("loss_MPa", merged),
                       ("E_m1_MPa", merged[determined])):
        z = (rows[name] - rows[f"{name}_true"]) / rows[f"{name}_se"]
        # Gaussian errors: no |z| above 5 in a few hundred windows; windows overlap by two thirds,
        # so their mean z has a standard error of about sqrt(3/n)
        assert np.max(np.abs(z)) < 5, name
        assert abs(z.mean()) < 4 * math.sqrt(3 / len(rows)), name
    assert (merged["temperature_C"] - 20.0).abs().max() < 0.25  # 0.05 degC noise, interpolated


def test_output_files_and_columns(round_trip):
    _, _, result = round_trip
    out = result.out_dir
    assert sorted(p.name for p in out.iterdir()) == sorted(REPLAY_OUTPUTS.values())
    windows = pd.read_parquet(out / "windows.parquet")
    assert [c for c in CONTRACT_COLUMNS if c not in windows] == []
    for name in ("windows", "rejects"):
        schema = pq.read_schema(out / f"{name}.parquet")
        for field_name in ("t_start", "t_end"):
            assert str(schema.field(field_name).type) == "timestamp[ns, tz=UTC]"
    assert windows["t_start"].is_monotonic_increasing
    assert not windows[[c for c in CONTRACT_COLUMNS if c != "temperature_C"]].isna().any().any()
    rejects = pd.read_parquet(out / "rejects.parquet")
    assert list(rejects.columns[:5]) == ["belt_id", "segment", "t_start", "t_end", "reason"]
    summary = json.loads((out / "summary.json").read_text())
    belt = summary["belts"]["b1"]
    assert belt["counts"] == {"windows": len(windows), "rejects": len(rejects), "alerts": 0,
                              "reject_reasons": rejects["reason"].value_counts().sort_index().to_dict()}
    assert summary["inputs"][0]["complete"] and summary["complete"] and not summary["data_lost"]
    assert summary["detection"] == "none" and summary["belts"]["b1"]["segments"] == 9
    assert pd.Timestamp(summary["created"]).tzinfo is not None


def test_results_mcap_has_scalar_topics_per_quantity(round_trip):
    _, _, result = round_trip
    windows = pd.read_parquet(result.outputs["windows"])
    with open(result.outputs["results"], "rb") as handle:
        reader = make_reader(handle, validate_crcs=True)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert "/belt/b1/identified/E_m1_MPa" in topics and "/belt/b1/identified/tan_delta" in topics
        got = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/belt/b1/identified/storage_MPa"])]
    assert len(got) == len(windows)
    np.testing.assert_allclose([g["value"] for g in got], windows["storage_MPa"], rtol=1e-15)
    np.testing.assert_allclose([g["se"] for g in got], windows["storage_MPa_se"], rtol=1e-15)
    mid = windows["t_start"] + (windows["t_end"] - windows["t_start"]) / 2
    assert got[0]["timestamp"]["sec"] == mid.iloc[0].value // 10**9


class Stage(PassThrough):
    """A stage recording what it sees."""

    def __init__(self):
        self.calls = []
        self.described = {}

    def describe(self, belt_id, description):
        self.described[belt_id] = description

    def update(self, windows, rejects):
        belts = pc.unique(windows.column("belt_id")).to_pylist()
        assert set(belts) <= set(self.described)  # each belt described before its first batch
        self.calls.append((belts, column(windows, "t_start").tolist(), len(rejects)))
        return windows.append_column("risk", pa.array(np.full(windows.num_rows, 0.25)))

    def finish(self):
        return {"calls": len(self.calls)}


def test_a_stage_sees_each_belt_in_time_order_and_adds_columns(tmp_path):
    sc = scenario({"belts": [{"belt_id": "b1"}, {"belt_id": "b2", "schedule": {"frequency_Hz": 0.05}}]})
    recording, _ = write_scenario(sc, tmp_path / "two.mcap")
    stage = Stage()
    frames = identify_frames(read_recordings(recording, chunk_samples=500), stage=stage, batch_windows=1)
    plain = replay(recording, tmp_path / "plain", chunk_samples=500)
    assert len(stage.calls) > 4 and frames.stage_result == {"calls": len(stage.calls)}
    assert {b: d.belt_id for b, d in stage.described.items()} == {"b1": "b1", "b2": "b2"}
    for belt in ("b1", "b2"):
        times = [t for belts, ts, _ in stage.calls if belts == [belt] for t in ts]
        assert times == sorted(times) and len(times) == plain.belts[belt]["windows"]
    assert (frames.windows["risk"] == 0.25).all()
    # a function is a stage too
    mapped = identify_frames(read_recordings(recording), stage=MapStage(lambda w, r: w.assign(cause="none")))
    assert set(mapped.windows["cause"]) == {"none"} and len(mapped.windows) == len(frames.windows)


class BrokenDetector(PassThrough):
    """A detector that fails on its first batch."""

    def update(self, windows, rejects):
        raise RuntimeError("stage failed")


def test_a_failed_run_leaves_no_partial_files(tmp_path, round_trip):
    recording, _, _ = round_trip
    out = tmp_path / "out"
    out.mkdir()
    (out / "windows.parquet").write_text("the previous run's output")

    with pytest.raises(RuntimeError):
        replay(recording, out, detector=BrokenDetector())
    assert [p.name for p in out.iterdir()] == ["windows.parquet"]
    assert (out / "windows.parquet").read_text() == "the previous run's output"


def test_rotated_files_give_the_same_windows(round_trip, tmp_path):
    recording, _, result = round_trip
    messages, metadata = read_messages(recording), read_metadata(recording)
    cut = messages[len(messages) // 2][1]
    parts = [write_messages(tmp_path / f"part{i}.mcap", [m for m in messages if (m[1] < cut) == (i == 0)],
                            metadata=metadata) for i in range(2)]
    rotated = replay(parts[::-1], tmp_path / "out")
    pd.testing.assert_frame_equal(pd.read_parquet(rotated.outputs["windows"]), pd.read_parquet(result.outputs["windows"]))


def test_invalid_messages_are_skipped_and_counted(round_trip, tmp_path):
    recording, _, result = round_trip
    messages = read_messages(recording)
    bad = [("/belt/b1/tension", messages[10][1], b'{"timestamp": {"sec": 1}, "values": [1.0]}'),
           ("/belt/b1/displacement", messages[11][1], b"garbage"),
           ("/belt/b1/tension", messages[12][1], b'{"timestamp": {"sec": 1, "nsec": 0}, "sample_rate_hz": 20.0, '
                                                 b'"dtype": "float32", "values_b64": "AAAAAAA="}')]
    path = write_messages(tmp_path / "bad.mcap", messages[:13] + bad + messages[13:], metadata=read_metadata(recording))
    out = replay(path, tmp_path / "out")
    assert out.summary["invalid_messages"] == {"/belt/b1/tension": {"bad_timestamp": 1, "bad_payload_length": 1},
                                               "/belt/b1/displacement": {"not_json": 1}}
    assert out.summary["data_lost"] and out.windows == result.windows


def _cli(capsys, *args):
    code = main(list(map(str, args)))
    captured = capsys.readouterr()
    return code, captured.err


def test_cli_truncated_fixture_replays_what_is_there(capsys, tmp_path):
    code, err = _cli(capsys, "replay", FIXTURES / "truncated.mcap", "--out", tmp_path / "out")
    assert code == 0
    assert "LOST" in err and "cut inside a chunk" in err and "Traceback" not in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert not summary["complete"] and summary["losses"][0]["kind"] == "truncated"
    assert summary["losses"][0]["t_first"].endswith("Z") and summary["totals"]["windows"] > 30


def test_cli_corrupted_chunk(capsys, tmp_path):
    source = FIXTURES / "healthy.mcap"
    unit = scan_file(source).units[1]
    data = bytearray(source.read_bytes())
    data[unit.data_offset + 100 : unit.data_offset + 140] = bytes(40)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, err = _cli(capsys, "replay", bad, "--out", tmp_path / "out")
    assert code == 0 and "LOST" in err and "chunk at byte" in err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["losses"][0]["kind"] == "corrupt_chunk" and summary["totals"]["windows"] > 100


def test_cli_sensor_fault_fixture(capsys, tmp_path):
    code, err = _cli(capsys, "replay", FIXTURES / "sensor_fault.mcap", "--out", tmp_path / "out")
    assert code == 0 and "/diagnostics/logger_cpu" in err
    rejects = pd.read_parquet(tmp_path / "out" / "rejects.parquet")
    start = pd.Timestamp("2024-03-01T08:00:00Z")
    minutes = (rejects["t_start"] - start).dt.total_seconds() / 60
    # each fault's windows are rejected for the matching reason, in the fault's time
    for reason, (a, b) in {"low_r2": (4, 9), "clipping": (15, 20), "flat_line": (22, 25),
                           "non_finite_samples": (34, 38), "timing_jitter": (39, 43)}.items():
        hits = minutes[rejects["reason"] == reason]
        assert len(hits) >= 3 and hits.between(a - 0.5, b).all(), reason
    assert ((minutes[rejects["reason"] == "spike"] > 27).sum()) >= 1
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["belts"]["b1"]["segments"] == 2  # the 30 s dropout


def test_the_foreign_files_are_there():
    assert len(FOREIGN) >= 5, "the foreign MCAP files (fixtures/data/mcap-foreign) are missing"


@pytest.mark.parametrize("path", FOREIGN, ids=[p.name for p in FOREIGN])
def test_cli_foreign_files_exit_3_with_one_line(capsys, tmp_path, path):
    code, err = _cli(capsys, "replay", path, "--out", tmp_path / "out")
    assert code == 3
    assert err.count("\n") == 1 and "no belt channels" in err and "Traceback" not in err
    assert not (tmp_path / "out" / "windows.parquet").exists()


def test_cli_unusable_inputs(capsys, tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "text.mcap").write_text("id,value\n1,2\n")
    for name, expected in (("empty.mcap", "empty"), ("text.mcap", "not an MCAP file"), ("none.mcap", "no such file")):
        code, err = _cli(capsys, "replay", tmp_path / name, "--out", tmp_path / "out")
        assert code == 3 and expected in err and err.count("\n") == 1
    settings = tmp_path / "windows.toml"
    settings.write_text("[windows]\nperiods = 0\n")
    code, err = _cli(capsys, "replay", FIXTURES / "healthy.mcap", "--out", tmp_path / "out", "--windows", settings)
    assert code == 2 and "periods" in err


def test_cli_prints_a_summary_and_honours_options(capsys, tmp_path):
    code, err = _cli(capsys, "replay", FIXTURES / "healthy.mcap", "--out", tmp_path / "out", "--periods", "4",
                     "--no-results-mcap")
    assert code == 0 and "belt b1:" in err and "windows" in err
    assert not (tmp_path / "out" / "results.mcap").exists()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["settings"]["periods"] == 4
    code, err = _cli(capsys, "replay", FIXTURES / "healthy.mcap", "--out", tmp_path / "quiet", "--quiet")
    # stderr is not a terminal here: no progress bar either; --quiet leaves only the caution (no baseline)
    assert code == 0 and all(line.startswith("belt-monitor: caution:") for line in err.splitlines())


def test_progress_bar_on_request(capsys, tmp_path):
    replay(FIXTURES / "truncated.mcap", tmp_path / "out", progress=True)
    assert "replay" in capsys.readouterr().err


def test_nothing_usable_raises(tmp_path):
    messages = [("/belt/b1/tension", 10**18, b'{"timestamp": {"sec": 1000000000, "nsec": 0}, "value": 1.0}')]
    path = write_messages(tmp_path / "lonely.mcap", messages)
    with pytest.raises(InputDataError, match="no usable displacement"):
        replay(path, tmp_path / "out")


def test_operating_point_steps_inside_a_continuous_recording(tmp_path):
    sc = scenario({"duration": "24min", "logging": {"mode": "continuous"}, "belts": {"b1": {"schedule": {
        "frequency_Hz": {"steps": [["0s", 0.1], ["10min", 0.05]]},
        "amplitude_mm": {"steps": [["0s", 1.25], ["17min", 1.0]]},
    }}}})
    recording, truth_path = write_scenario(sc, tmp_path / "steps.mcap")
    result = replay(recording, tmp_path / "out")
    windows = pd.read_parquet(result.outputs["windows"])
    rejects = pd.read_parquet(result.outputs["rejects"])
    start = pd.Timestamp("2024-03-01T00:00:00Z")
    for change, reason in ((start + pd.Timedelta("10min"), "frequency_change"),
                           (start + pd.Timedelta("17min"), "operating_point_change")):
        assert not ((windows["t_start"] < change) & (windows["t_end"] > change)).any()
        straddling = rejects[(rejects["t_start"] < change) & (rejects["t_end"] > change)]
        assert len(straddling) >= 1 and reason in set(straddling["reason"])
    late = windows[windows["t_start"] > start + pd.Timedelta("10min")]
    assert len(late) > 10 and np.max(np.abs(late["frequency_Hz"] - 0.05) / late["frequency_se_Hz"]) < 5
    merged = _with_truth(windows, pd.read_parquet(truth_path))
    z = (merged["storage_MPa"] - merged["storage_MPa_true"]) / merged["storage_MPa_se"]
    assert np.max(np.abs(z)) < 5
