"""``belt-monitor simulate``, and the fixtures it rebuilds deterministically."""
import importlib.util
import json
import math
import sys

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import Scenario
from pipelines.cli import main
from pipelines.replay import replay
from tests.helpers import REPO, read_messages, read_metadata

ROOT = REPO
FIXTURES = ROOT / "fixtures"


def _make_fixtures():
    spec = importlib.util.spec_from_file_location("make_fixtures", FIXTURES / "make_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_fixtures", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_simulate_writes_recording_and_truth(tmp_path, capsys):
    out = tmp_path / "rec" / "healthy.mcap"
    code = main(["simulate", str(FIXTURES / "scenarios" / "healthy.toml"), "--out", str(out), "--duration", "6h",
                 "--seed", "9"])
    err = capsys.readouterr().err
    assert code == 0 and str(out) in err
    truth = pd.read_parquet(out.with_name("healthy.truth.parquet"))
    assert truth["time"].max() < pd.Timestamp("2024-03-01T06:00:00Z") and set(truth["burst"]) == {0, 1, 2}
    assert sorted(p.name for p in out.parent.iterdir()) == ["healthy.mcap", "healthy.truth.parquet"]


def test_simulate_bad_scenarios_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration = "1h"\n[[belts]]\nbelt_id = "b1"\nrubber = { law = "magic" }\n')
    for path in (bad, tmp_path / "missing.toml"):
        code = main(["simulate", str(path), "--out", str(tmp_path / "x.mcap")])
        err = capsys.readouterr().err
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("name", ["healthy", "sensor_fault"])
def test_fixtures_rebuild_to_the_same_messages(tmp_path, name):
    """The generator is deterministic: rebuilt recordings hold the committed messages exactly
    (compared decoded, so that another zstandard or mcap version, which may compress the same
    messages into other bytes, does not matter)."""
    builder = {b.name: b for b in _make_fixtures().BUILDERS}[name]
    for path in builder.build(tmp_path):
        committed = FIXTURES / "recordings" / path.name
        if path.suffix == ".parquet":
            pd.testing.assert_frame_equal(pd.read_parquet(path), pd.read_parquet(committed))
        else:
            assert read_messages(path) == read_messages(committed), path.name
            assert read_metadata(path) == read_metadata(committed), path.name


def test_truncated_fixture_rebuilds_cut_recording(tmp_path):
    """The cut lands where 60 % of the compressed bytes end (which depends on the compressor's
    version), so compare what matters: the truth table, the cut, and that a replay recovers the
    data before it and reports the loss."""
    builder = {b.name: b for b in _make_fixtures().BUILDERS}["truncated"]
    rebuilt = {p.suffix: p for p in builder.build(tmp_path)}
    committed = FIXTURES / "recordings"
    pd.testing.assert_frame_equal(pd.read_parquet(rebuilt[".parquet"]), pd.read_parquet(committed / "truncated.truth.parquet"))
    truth = pd.read_parquet(committed / "truncated.truth.parquet")
    for path in (rebuilt[".mcap"], committed / "truncated.mcap"):
        result = replay(path, tmp_path / path.parent.name / "out", results_mcap=False)
        windows = pd.read_parquet(result.outputs["windows"])
        assert result.summary["data_lost"] and len(windows) > 0
        # what survives is the start of the recording: the last bursts are lost with the cut
        assert windows["t_end"].max() < truth["t_end"].max() and windows["t_start"].min() < truth["t_start"].quantile(0.2)


def test_every_builder_writes_where_it_is_told(tmp_path):
    """main() builds each fixture in its own directory; given another one (as here), the
    baseline builder too writes there and leaves the committed b1.json alone."""
    builders = {b.name: b for b in _make_fixtures().BUILDERS}
    assert {n: b.directory.name for n, b in builders.items()} == {
        "healthy": "recordings", "degumming": "recordings", "sensor_fault": "recordings", "truncated": "recordings",
        "baseline_b1": "baselines"}
    committed = FIXTURES / "baselines" / "b1.json"
    before = committed.read_bytes()
    written = builders["baseline_b1"].build(tmp_path)
    assert written == [tmp_path / "b1.json"] and committed.read_bytes() == before
    rebuilt = json.loads(written[0].read_text())
    assert rebuilt["kind"] == "belt-monitor baseline" and list(rebuilt["belts"]) == ["b1"]


def test_fixtures_are_small():
    sizes = [p.stat().st_size for p in (FIXTURES / "recordings").iterdir()]
    assert len(sizes) >= 8 and sum(sizes) < 2.5 * 2**20


def test_every_fixture_scenario_parses():
    for path in (FIXTURES / "scenarios").glob("*.toml"):
        assert Scenario.from_toml(path).belts


def test_degumming_fixture_is_identified_through_the_loss(tmp_path):
    result = replay(FIXTURES / "recordings" / "degumming.mcap", tmp_path / "out")
    windows = pd.read_parquet(result.outputs["windows"])
    truth = pd.read_parquet(FIXTURES / "recordings" / "degumming.truth.parquet")
    mid = windows["t_start"] + (windows["t_end"] - windows["t_start"]) / 2
    merged = pd.merge_asof(windows.assign(time=mid).sort_values("time"),
                           truth[["time", "relaxed_MPa", "stiffness_loss"]].rename(columns={"relaxed_MPa": "true"}),
                           on="time", direction="nearest")
    z = (merged["relaxed_MPa"] - merged["true"]) / merged["relaxed_MPa_se"]
    assert np.max(np.abs(z)) < 5 and abs(z.mean()) < 4 * math.sqrt(3 / len(z))
    assert merged["stiffness_loss"].max() == pytest.approx(0.06)
    assert (merged["stiffness_loss"] == 0).sum() > 100 and (merged["stiffness_loss"] > 0.05).sum() > 50


MODEL_SCENARIO = """\
name = "modelled"
start = "2024-03-01T00:00:00Z"
duration = "2h"
seed = 3

[recording]
sample_rate_hz = 10.0
message = "packed"
dtype = "float64"

[logging]
mode = "bursts"
every = "20min"
burst = "5min"

[[belts]]
belt_id = "b1"
noise = { tension_N = 15.0, displacement_mm = 0.001, temperature_C = 0.0 }

[belts.schedule]
amplitude_mm = { cycle = [0.8, 1.1, 1.5] }
frequency_Hz = { cycle = [0.05, 0.1, 0.15] }
offset_mm = 1.9
temperature_C = 20.0
"""


def _write_model(tmp_path, record):
    from monitor.discovery import Discovery
    from monitor.iotools.discovery import write_model

    return write_model(Discovery().fit(record).model, tmp_path / "model.json")


def test_simulate_with_a_discovered_model_carries_its_effect_and_names_it(tmp_path, capsys):
    """A model holding a friction, simulated over a scenario's bursts, then discovered from the
    base model: the friction is found again, and the truth names the model."""
    from monitor.datasets.discovery import simulate_recording

    model = _write_model(tmp_path, simulate_recording({"coulomb_friction": 20.0}, noise_N=15.0, seed=12).record)
    toml = tmp_path / "modelled.toml"
    toml.write_text(MODEL_SCENARIO)
    out = tmp_path / "sim.mcap"
    assert main(["simulate", str(toml), "--out", str(out), "--model", str(model)]) == 0
    truth = pd.read_parquet(out.with_name("sim.truth.parquet"))
    assert truth["model"].eq(str(model)).all() and truth["model_effects"].eq("coulomb_friction").all()
    assert set(truth["burst"]) == set(range(6))
    capsys.readouterr()
    assert main(["discover", str(out), "--out", str(tmp_path / "found")]) == 0
    found = json.loads((tmp_path / "found" / "discovery.json").read_text())
    assert found["effects"] == ["coulomb_friction"]


def test_simulate_refuses_a_model_it_cannot_simulate(tmp_path, capsys):
    from monitor.datasets.discovery import simulate_recording, simulate_sweep

    toml = tmp_path / "modelled.toml"
    toml.write_text(MODEL_SCENARIO)
    sweep = _write_model(tmp_path, simulate_sweep(relative_noise=0.005, seed=1).record)
    assert main(["simulate", str(toml), "--out", str(tmp_path / "a.mcap"), "--model", str(sweep)]) == 3
    err = capsys.readouterr().err
    assert "describes a sweep" in err and err.count("\n") == 1
    recording = _write_model(tmp_path, simulate_recording(noise_N=15.0, seed=2).record)
    continuous = tmp_path / "continuous.toml"
    continuous.write_text(MODEL_SCENARIO.replace('mode = "bursts"', 'mode = "continuous"'))
    assert main(["simulate", str(continuous), "--out", str(tmp_path / "b.mcap"), "--model", str(recording)]) == 2
    assert "bursts" in capsys.readouterr().err
    recording.write_text(recording.read_text().replace('"schema_version": 1', '"schema_version": 7'))
    assert main(["simulate", str(toml), "--out", str(tmp_path / "c.mcap"), "--model", str(recording)]) == 3
    assert "schema version 7" in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in ("a.mcap", "b.mcap", "c.mcap"))


HOSTILE = """name = "hostile"
start = "{start}"
duration = {duration}
[logging]
mode = "{mode}"
[[belts]]
belt_id = "b1"
{belt}
"""


@pytest.mark.parametrize("start, duration, mode, belt, message", [
    ("1900-01-01T00:00:00Z", '"1h"', "bursts", "", "start '1900-01-01T00:00:00Z' is outside 1970-01-01 to 2100-01-01"),
    ("3000-01-01T00:00:00Z", '"1h"', "bursts", "", "start '3000-01-01T00:00:00Z' is outside 1970-01-01 to 2100-01-01"),
    ("2024-01-01T00:00:00Z", "1e300", "bursts", "", "samples (about"),
    # a century from 1971 stays inside the time range: the estimate refuses it
    ("1971-01-01T00:00:00Z", '"36500d"', "continuous", "", "6.31e+10 samples"),
    ("2090-01-01T00:00:00Z", '"4000d"', "bursts", "", "ends after 2100-01-01"),
    ("2024-01-01T00:00:00Z", '"1h"', "bursts", "description = { cord_diameter_mm = 1e200 }",
     "cord_diameter_mm = 1e+200 is outside"),
])
def test_hostile_scenarios_are_one_line_and_exit_2(tmp_path, capsys, start, duration, mode, belt, message):
    path = tmp_path / "hostile.toml"
    path.write_text(HOSTILE.format(start=start, duration=duration, mode=mode, belt=belt))
    out = tmp_path / "out.mcap"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_the_preflight_estimate_counts_bursts_without_listing_them():
    """The logged time of bursts, counted arithmetically, is what listing the bursts gives."""
    from monitor.datasets.scenario import logged_seconds
    from tests.helpers import scenario

    for overrides in ({}, {"duration": "95min", "logging": {"every": "10min", "burst": "3min", "offset": "2min"}},
                      {"duration": "1h", "logging": {"mode": "continuous"}}):
        sc = scenario(overrides)
        logged, intervals = logged_seconds(sc.duration_s, sc.logging)
        listed = sc.intervals()
        assert logged == pytest.approx(sum(b - a for _, a, b in listed)) and intervals == len(listed)


def test_a_duration_override_beyond_the_bound_is_refused(tmp_path, capsys):
    assert main(["simulate", str(FIXTURES / "scenarios" / "healthy.toml"), "--out", str(tmp_path / "x.mcap"),
                 "--duration", "100000d"]) == 2
    err = capsys.readouterr().err
    assert "more than the 1e+09 a scenario may simulate" in err and err.count("\n") == 1


def test_a_fault_dated_after_the_range_is_read_and_one_beyond_any_calendar_refused():
    from monitor.errors import ConfigError
    from tests.helpers import scenario

    far = scenario({"belts": [{"belt_id": "b1", "faults": [{"kind": "gain", "start": "3000-01-01T00:00:00Z",
                                                             "gain": 0.03}]}]})
    assert far.belts[0].faults[0].start_s > far.duration_s  # never reached
    with pytest.raises(ConfigError, match="cannot read time"):
        scenario({"belts": [{"belt_id": "b1", "faults": [{"kind": "gain", "start": "30000-01-01T00:00:00Z",
                                                          "gain": 0.03}]}]})
