"""Scenarios: parsing and validation, schedules, the degumming model, faults, truth, determinism."""
import math

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import Scenario, parse_duration, truth_path_for, write_scenario
from monitor.errors import ConfigError
from monitor.iotools.recording import read_recordings
from monitor.physics.laws import CombinedLaw
from tests.helpers import read_messages, scenario

T0 = pd.Timestamp("2024-03-01T00:00:00Z")


def test_durations():
    assert parse_duration("30d") == 30 * 86400
    assert parse_duration("1h30min") == 5400
    assert parse_duration("90 s") == 90 and parse_duration(2.5) == 2.5 and parse_duration("250ms") == 0.25
    for bad in ("ten minutes", "", "5 weeks", -1, True, "nan s"):
        with pytest.raises(ConfigError):
            parse_duration(bad)


BAD = [
    ({"colour": "red"}, "unknown key"),
    ({"duration": "0s"}, "duration"),
    ({"seed": -3}, "seed"),
    ({"recording": {"message": "protobuf"}}, "recording.message"),
    ({"recording": {"dtype": "int16"}}, "recording.dtype"),
    ({"recording": {"compression": "gzip"}}, "compression"),
    ({"recording": {"sample_rate_hz": 0}}, "sample_rate_hz"),
    ({"recording": {"extra_topics": ["no-slash"]}}, "extra_topics"),
    ({"recording": {"extra_topics": ["/x", "/x"]}}, "distinct"),
    ({"recording": {"extra_topics": ["/belt/b1/tension"]}}, "belt's own topics"),
    ({"belts": {"b1": {"faults": [{"kind": "dropout", "gap_probability": 2.0}]}}}, "gap_probability"),
    ({"logging": {"mode": "bursts", "every": "1min", "burst": "5min"}}, "burst <= every"),
    ({"belts": []}, "at least one"),
    ({"belts": [{"belt_id": "a/b"}]}, "belt_id"),
    ({"belts": [{"belt_id": "a"}, {"belt_id": "a"}]}, "distinct"),
    ({"belts": {"b1": {"description": {"gauge_length_mm": -5}}}}, "gauge_length_mm"),
    ({"belts": {"b1": {"rubber": {"law": "magic"}}}}, "law"),
    ({"belts": {"b1": {"rubber": {"E_m1_MPa": 1.0}}}}, "all of"),
    ({"belts": {"b1": {"schedule": {"frequency_Hz": {"random": [0.1]}}}}}, "low, high"),
    ({"belts": {"b1": {"schedule": {"frequency_Hz": {"steps": [["1h", 0.1], ["0s", 0.2]]}}}}}, "increase"),
    ({"belts": {"b1": {"schedule": {"frequency_Hz": {"cycle": [], "per": "1h"}}}}}, "non-empty"),
    ({"belts": {"b1": {"schedule": {"pressure": 3.0}}}}, "unknown key"),
    ({"belts": {"b1": {"schedule": {"temperature_C": {"daily": {"peak": "noon"}}}}}}, "HH:MM"),
    ({"belts": {"b1": {"degumming": {"max": 2.0}}}}, "degumming.max"),
    ({"belts": {"b1": {"faults": [{"kind": "gremlin"}]}}}, "kind"),
    ({"belts": {"b1": {"faults": [{"kind": "gain"}]}}}, "needs gain"),
    ({"belts": {"b1": {"faults": [{"kind": "gain", "gain": 0.1, "channel": "displacement"}]}}}, "tension"),
    ({"belts": {"b1": {"faults": [{"kind": "nan", "fraction": 1.5}]}}}, "fraction"),
    ({"belts": {"b1": {"faults": [{"kind": "clip"}]}}}, "high and/or low"),
    ({"belts": {"b1": {"faults": [{"kind": "noise", "std": 1.0, "colour": "pink"}]}}}, "unknown key"),
    ({"belts": {"b1": {"faults": [{"kind": "jitter", "std_s": 0.01, "channel": "tension"}]}}}, "clock"),
    ({"belts": {"b1": {"faults": [{"kind": "clip", "high": 30.0, "channel": "temperature"}]}}}, "does not apply"),
]


@pytest.mark.parametrize("overrides, message", BAD, ids=[m for _, m in BAD])
def test_invalid_scenarios_raise_config_errors(overrides, message):
    with pytest.raises(ConfigError, match=message):
        scenario(overrides)


def test_from_toml_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        Scenario.from_toml(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Scenario.from_toml(bad)
    bad.write_text('duration = "1h"\n[[belts]]\nbelt_id = "b1"\n[belts.schedule]\nfrequency_Hz = "fast"\n')
    with pytest.raises(ConfigError, match="bad.toml.*frequency_Hz"):
        Scenario.from_toml(bad)


def test_overrides_by_belt_id_and_schedules():
    sc = scenario({"duration": "3h", "logging": {"every": "30min", "burst": "5min"}})
    sc = sc.with_overrides({"belts": {"b1": {"schedule": {
        "frequency_Hz": {"cycle": [0.02, 0.05, 0.1]},
        "amplitude_mm": {"random": [0.75, 1.5]},
        "offset_mm": {"steps": [["0s", 1.9], ["1h", 2.1]]},
        "temperature_C": {"daily": {"mean": 20.0, "amplitude": 20.0, "peak": "15:00"}},
    }}}})
    belt = sc.belts[0]
    assert sc.duration_s == 3 * 3600 and len(sc.intervals()) == 6
    key = (sc.seed, 0, 1)
    f = [belt.schedule["frequency_Hz"].value(0.0, k, sc.start_ns, key) for k in range(6)]
    assert f == [0.02, 0.05, 0.1, 0.02, 0.05, 0.1]
    amplitudes = [belt.schedule["amplitude_mm"].value(0.0, k, sc.start_ns, key) for k in range(6)]
    assert all(0.75 <= a <= 1.5 for a in amplitudes) and len(set(amplitudes)) == 6
    assert amplitudes == [belt.schedule["amplitude_mm"].value(99.0, k, sc.start_ns, key) for k in range(6)]
    assert belt.schedule["offset_mm"].value(3599.0, 0, sc.start_ns, key) == 1.9
    assert belt.schedule["offset_mm"].value(3600.0, 0, sc.start_ns, key) == 2.1
    peak = 15 * 3600.0  # the scenario starts at midnight
    temperature = belt.schedule["temperature_C"]
    assert temperature.value(peak, 0, sc.start_ns, key) == pytest.approx(40.0)
    assert temperature.value(peak + 12 * 3600, 0, sc.start_ns, key) == pytest.approx(0.0)
    # overrides compose: a later one keeps what the earlier ones set
    reseeded = sc.with_overrides({"seed": 9})
    assert reseeded.seed == 9 and reseeded.belts == sc.belts and reseeded.duration_s == sc.duration_s
    assert reseeded.belts != scenario().belts


@pytest.fixture(scope="module")
def degumming(tmp_path_factory):
    sc = scenario({
        "duration": "4d", "logging": {"every": "6h", "burst": "2min"}, "recording": {"sample_rate_hz": 10.0},
        "belts": {"b1": {"degumming": {"onset": "1d", "rate_per_day": 0.02, "max": 0.05, "dissipation_gain": 1.0}}},
    })
    return write_scenario(sc, tmp_path_factory.mktemp("degum") / "degum.mcap")


def test_degumming_model_in_the_truth(degumming):
    _, truth_path = degumming
    truth = pd.read_parquet(truth_path)
    days = (truth["time"] - T0).dt.total_seconds() / 86400
    expected = np.clip((days - 1.0) * 0.02, 0.0, 0.05)
    np.testing.assert_allclose(truth["stiffness_loss"], expected, atol=1e-12)
    law = CombinedLaw.from_paper().predict(truth["amplitude_mm"], truth["frequency_Hz"], truth["temperature_C"])
    d = truth["stiffness_loss"].to_numpy()
    np.testing.assert_allclose(truth["E_m1_MPa"], law.values["E_m1_MPa"] * (1 - d), rtol=1e-12)
    np.testing.assert_allclose(truth["E_m2_MPa"], law.values["E_m2_MPa"] * (1 - d), rtol=1e-12)
    np.testing.assert_allclose(truth["eta_m_MPa_s"], law.values["eta_m_MPa_s"] * (1 + d), rtol=1e-12)
    # relaxed modulus exactly, storage modulus nearly (its relaxation term grows with tau) fall by d
    healthy = truth[d == 0].iloc[0]
    late = truth[d == 0.05].iloc[0]
    assert late["relaxed_MPa"] / healthy["relaxed_MPa"] == pytest.approx(0.95, rel=1e-12)
    assert late["storage_MPa"] / healthy["storage_MPa"] == pytest.approx(0.95, rel=2e-3)
    assert late["tan_delta"] > healthy["tan_delta"]
    assert truth["faults"].eq("").all() and truth["gain_error"].eq(0).all()


def test_truth_table_columns_and_steps(degumming):
    recording, truth_path = degumming
    assert truth_path == truth_path_for(recording) and truth_path.name == "degum.truth.parquet"
    truth = pd.read_parquet(truth_path)
    for column in ("time", "t_start", "t_end", "belt_id", "amplitude_mm", "frequency_Hz", "offset_mm",
                   "temperature_C", "E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa",
                   "tan_delta", "stiffness_loss", "gain_error", "faults", "law_extrapolated"):
        assert column in truth, column
    for column in ("time", "t_start", "t_end"):
        assert str(truth[column].dtype) == "datetime64[ns, UTC]"
    length = (truth["t_end"] - truth["t_start"]).dt.total_seconds()
    assert length.max() <= 60.0 + 1e-9 and len(truth) == 16 * 2  # 16 bursts of 2 minutes
    assert not truth["law_extrapolated"].any()


def test_writing_is_deterministic(tmp_path):
    sc = scenario({"belts": {"b1": {"faults": [{"kind": "spikes", "start": "30s", "duration": "1min",
                                                "rate_per_min": 3, "magnitude": 500.0}]}}})
    a = write_scenario(sc, tmp_path / "a.mcap")
    b = write_scenario(sc, tmp_path / "b.mcap")
    assert a[0].read_bytes() == b[0].read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(a[1]), pd.read_parquet(b[1]))
    c = write_scenario(sc.with_overrides({"seed": 6}), tmp_path / "c.mcap")
    assert c[0].read_bytes() != a[0].read_bytes()


def test_continuous_logging_is_one_seamless_motion(tmp_path):
    sc = scenario({"duration": "2h10min", "logging": {"mode": "continuous"}, "recording": {"sample_rate_hz": 5.0}})
    path, truth_path = write_scenario(sc, tmp_path / "c.mcap")
    reader = read_recordings(path)
    chunks = list(reader)
    belt = reader.report.belts["b1"]
    assert belt.segments == 1 and belt.aligned_samples == 130 * 60 * 5
    assert sum(belt.repeated.values()) == sum(belt.conflicting.values()) == 0
    x = np.concatenate([c.displacement_mm for c in chunks])
    # no jump at the hour boundaries: the steps of x stay within those of a sinusoid (plus noise)
    assert np.max(np.abs(np.diff(x))) < 1.25 * 2 * np.pi * 0.1 / 5.0 + 0.02


def _tension(path):
    reader = read_recordings(path)
    chunks = list(reader)
    t = np.concatenate([c.times_ns() for c in chunks])
    return t, np.concatenate([c.tension_N for c in chunks]), reader.report


def test_faults_show_in_the_recording(tmp_path):
    base = scenario({"duration": "4min"})
    t_ref, f_ref, _ = _tension(write_scenario(base, tmp_path / "ref.mcap")[0])
    faults = [
        {"kind": "gain", "start": "20s", "duration": "20s", "gain": 0.03},
        {"kind": "clip", "start": "60s", "duration": "20s", "high": 4000.0},
        {"kind": "nan", "start": "100s", "duration": "20s", "fraction": 0.1},
        {"kind": "stuck", "start": "140s", "duration": "10s"},
    ]
    path, truth_path = write_scenario(base.with_overrides({"belts": {"b1": {"faults": faults}}}), tmp_path / "f.mcap")
    t, f, _ = _tension(path)
    assert np.array_equal(t, t_ref)
    seconds = (t - t[0]) / 1e9
    in_ = lambda a, b: (seconds >= a) & (seconds < b)
    # gain: the same noise draws, the signal scaled; (f - f_ref)/f_ref = 0.03 * true/measured
    np.testing.assert_allclose((f / f_ref)[in_(20, 40)], 1.03, atol=0.03 * 15 * 5 / 1000)
    assert np.nanmax(f[in_(60, 80)]) == 4000.0 and np.nanmax(f_ref[in_(60, 80)]) > 4000.0
    share = np.isnan(f[in_(100, 120)]).mean()
    assert 0.1 - 4 * math.sqrt(0.09 / 400) < share < 0.1 + 4 * math.sqrt(0.09 / 400)  # binomial, n = 400
    assert np.ptp(f[in_(140, 150)]) == 0.0
    truth = pd.read_parquet(truth_path)
    assert set().union(*(set(f.split(",")) for f in truth["faults"])) >= {"gain", "clip", "nan", "stuck"}
    gain_rows = truth[(truth["t_start"] <= T0 + pd.Timedelta("30s")) & (truth["t_end"] > T0 + pd.Timedelta("30s"))]
    assert (gain_rows["gain_error"] == 0.03).all()


def test_a_stuck_fault_keeps_its_value_through_every_burst(tmp_path):
    sc = scenario({"belts": {"b1": {"faults": [{"kind": "stuck", "start": "60s"},
                                               {"kind": "stuck", "channel": "temperature", "start": "60s"}]}}})
    path, _ = write_scenario(sc, tmp_path / "stuck.mcap")
    t, f, _ = _tension(path)
    seconds = (t - t[0]) / 1e9
    assert np.ptp(f[seconds >= 60]) == 0.0 and (seconds >= 600).any()  # both bursts, one value
    assert np.ptp(f[seconds < 60]) > 1000.0
    temperature = [float(d.split(b'"value":')[1].rstrip(b"}")) for topic, _, d in read_messages(path)
                   if topic == "/belt/b1/temperature"]
    assert len(temperature) == 6 and len(set(temperature[1:])) == 1  # samples at 0, 60, 120 s of each burst


def test_random_streams_have_distinct_seed_sequences():
    from monitor.datasets.schedule import measurement_key, schedule_key

    schedules = {(*schedule_key(5, belt, var), slot) for belt in range(3)
                 for var in ("amplitude_mm", "frequency_Hz", "offset_mm", "temperature_C") for slot in range(8)}
    measurements = {tuple(measurement_key(5, belt, burst, piece)) for belt in range(3) for burst in range(8)
                    for piece in range(8)}
    assert len(schedules) == 3 * 4 * 8 and len(measurements) == 3 * 8 * 8 and not schedules & measurements


def test_spikes_noise_and_jitter_faults(tmp_path):
    base = scenario({"duration": "4min", "recording": {"message": "scalar"}})
    faults = [
        {"kind": "spikes", "start": "0s", "duration": "2min", "rate_per_min": 5.0, "magnitude": 5000.0},
        {"kind": "noise", "channel": "displacement", "start": "2min", "std": 0.1},
        {"kind": "jitter", "start": "0s", "std_s": 0.002},
    ]
    path, _ = write_scenario(base.with_overrides({"belts": {"b1": {"faults": faults}}}), tmp_path / "s.mcap")
    messages = [m for m in read_messages(path) if m[0] == "/belt/b1/tension"]
    stamps = np.array(sorted(m[1] for m in messages))
    offsets = (stamps - stamps[0]) / 1e9 - np.round((stamps - stamps[0]) / 1e9 * 20) / 20
    # logged times off by white noise of 2 ms (the first stamp's own offset only shifts them all):
    # the sample standard deviation of n Gaussian values has a relative standard error 1/sqrt(2(n-1))
    n = offsets.size
    assert n == 180 * 20 and abs(np.std(offsets) / 0.002 - 1) < 5 / math.sqrt(2 * (n - 1))
    values = np.array([float(m[2].split(b'"value":')[1].rstrip(b"}")) for m in sorted(messages, key=lambda m: m[1])])
    jumps = np.abs(values - np.median(values)) > 6000.0  # spikes of 5000 N on a ~3300 +- 3700 N signal
    assert 3 <= jumps.sum() <= 20  # Poisson with mean 10


@pytest.mark.parametrize("belts", [["a"], ["a", "b"]])
def test_extra_topics_are_written_once_whatever_the_number_of_belts(tmp_path, belts):
    # regression: each belt wrote the logger's unrelated topics again (duplicates with 2 belts)
    sc = scenario({"duration": "4min", "recording": {"extra_topics": ["/diag/cpu"]},
                   "belts": [{"belt_id": b} for b in belts]})
    path, _ = write_scenario(sc, tmp_path / "extra.mcap")
    stamps = [log_time for topic, log_time, _ in read_messages(path) if topic == "/diag/cpu"]
    start = sc.start_ns
    assert sorted(stamps) == [start + k * 60 * 10**9 for k in range(3)]  # one a minute in the 3-minute burst


@pytest.mark.parametrize("overrides", [{"recording": {"message": "block", "compression": "lz4"}},
                                       {"recording": {"message": "packed", "dtype": "float64", "compression": "none"}}])
def test_shapes_and_compressions(tmp_path, overrides):
    path, _ = write_scenario(scenario(overrides), tmp_path / "x.mcap")
    reader = read_recordings(path)
    list(reader)
    assert reader.report.belts["b1"].aligned_samples == 2 * 180 * 20 and not reader.report.losses


def test_the_base_scenario_is_two_bursts_of_3600_samples(tmp_path):
    # the sizes the recording and replay tests count on
    reader = read_recordings(write_scenario(scenario(), tmp_path / "base.mcap")[0])
    chunks = list(reader)
    belt = reader.report.belts["b1"]
    assert belt.segments == 2 and belt.aligned_samples == 2 * 180 * 20 and {c.sample_rate_Hz for c in chunks} == {20.0}
    assert [c.start_ns for c in chunks if c.first_index == 0] == [T0.value, T0.value + 600 * 10**9]
