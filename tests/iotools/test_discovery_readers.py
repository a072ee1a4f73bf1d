"""Readers of the discovery workflow: lab CSV runs (rounded times), sweep CSV (mapping, units, known export),
recordings (which belt), model files."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.writer import Writer

from monitor.discovery import SweepRecord, TimeSeriesRecord
from monitor.errors import ConfigError, InputDataError
from monitor.iotools.discovery import load_input, load_lab_csv, load_model, load_sweep_csv, parse_column_mapping
from monitor.iotools.lab_csv import read_lab_csv
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import BeltGeometry
from tests.helpers import DMA_SWEEP

DMA = DMA_SWEEP


def _lab_rows(n=200, t0=0.0, fs=10.0, run=None, temperature=None):
    t = t0 + np.arange(n) / fs
    x = 1.9 + 1.1 * np.sin(2 * np.pi * 0.1 * t)
    f = 2000 * x
    rows = []
    for k in range(n):
        row = [f"{t[k]:.3f}", f"{x[k]:.6f}", f"{f[k]:.3f}"]
        if temperature is not None:
            row.append(f"{temperature:.1f}")
        if run is not None:
            row.append(run)
        rows.append(",".join(row))
    return rows


def test_lab_csv_runs_units_row_and_gaps(tmp_path):
    path = tmp_path / "lab.csv"
    header = "time_s,displacement_mm,tension_N,temperature_C,run"
    units = "s,mm,N,degC,-"
    rows = _lab_rows(run="A", temperature=20) + _lab_rows(t0=0.0, run="B", temperature=30)
    path.write_text("\n".join([header, units] + rows) + "\n")
    record = load_lab_csv(path)
    assert [r.run_id for r in record.runs] == ["A", "B"]
    assert record.runs[1].temperature_C[0] == 30.0
    assert record.has_temperature

    # without a run column, a gap longer than two sample intervals ends a run
    gapped = tmp_path / "gapped.csv"
    rows = _lab_rows(n=100) + _lab_rows(n=100, t0=50.0)
    gapped.write_text("\n".join(["time_s,displacement_mm,tension_N"] + rows) + "\n")
    record = load_lab_csv(gapped)
    assert [r.n_samples for r in record.runs] == [100, 100]
    assert not record.has_temperature


@pytest.mark.parametrize(
    "text, message",
    [
        ("time_s,displacement_mm\n0,1\n", "missing column"),
        ("time_s,displacement_mm,tension_N\n0,1,2\n0.1,x,3\n", "non-numeric"),
        ("", "empty"),
    ],
)
def test_lab_csv_bad_input_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputDataError, match=message):
        load_lab_csv(path)


def test_sweep_csv_contract_columns_with_units_row_converted(tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text(
        "frequency_Hz,temperature_C,storage_MPa,loss_MPa,amplitude_mm\n"
        "Hz,K,GPa,GPa,mm\n"
        + "\n".join(f"{f},{293.15},{1.0 + f},{0.1},{1.2}" for f in (0.1, 0.2, 0.5, 1, 2, 5)) + "\n"
    )
    record = load_sweep_csv(path)
    assert isinstance(record, SweepRecord)
    np.testing.assert_allclose(record.temperature_C, 20.0)
    np.testing.assert_allclose(record.storage_MPa[0], 1100.0)
    np.testing.assert_allclose(record.loss_MPa, 100.0)
    assert record.amplitude_mm is not None


def test_dma_export_is_recognised_and_mapping_gives_the_same():
    auto = load_sweep_csv(DMA)
    assert len(auto) == 210 and auto.n_levels == 21
    assert "EPLEXOR" in auto.source and "Set" in auto.source
    mapped = load_sweep_csv(DMA, parse_column_mapping("frequency_Hz=f,storage_MPa=E_stor,loss_MPa=E_loss,temperature_C=T"))
    np.testing.assert_array_equal(auto.storage_MPa, mapped.storage_MPa)
    assert auto.temperatures_C.min() < -49 and auto.temperatures_C.max() > 99
    assert isinstance(load_input(DMA), SweepRecord)


def test_sweep_errors(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(InputDataError, match="missing sweep column"):
        load_sweep_csv(path)
    path.write_text("frequency_Hz,temperature_C,storage_MPa,loss_MPa\nHz,C,psi,MPa\n1,20,1,1\n")
    with pytest.raises(InputDataError, match="unknown unit"):
        load_sweep_csv(path)
    with pytest.raises(ConfigError):
        parse_column_mapping("frequency=f")


def test_lab_csv_dispatch(tmp_path):
    path = tmp_path / "lab.csv"
    path.write_text("\n".join(["time_s,displacement_mm,tension_N"] + _lab_rows()) + "\n")
    assert isinstance(load_input(path), TimeSeriesRecord)


def test_model_files(tmp_path):
    paper = load_model("paper")
    assert isinstance(paper, CombinedLaw)
    path = tmp_path / "law.json"
    path.write_text(json.dumps({"law": paper.to_dict()}))
    again = load_model(str(path))
    assert again.reference_values == paper.reference_values
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_model(str(path))
    path.write_text(json.dumps({"kind": "belt-monitor baseline", "belts": {}}))
    with pytest.raises(ConfigError, match="whole-belt"):
        load_model(str(path))
    with pytest.raises(ConfigError, match="not found"):
        load_model(str(tmp_path / "missing.json"))


def _write_times(path, t, decimals):
    x = 1.9 + np.sin(2 * np.pi * 0.1 * t)
    rows = [f"{a:.{decimals}f},{b:.5f},{2000 * b:.2f}" for a, b in zip(t, x)]
    path.write_text("\n".join(["time_s,displacement_mm,tension_N"] + rows) + "\n")


@pytest.mark.parametrize("rate_Hz, decimals", [(30.0, 4), (300.0, 4)])
def test_rounded_times_that_identify_reads_are_read_on_their_uniform_grid(tmp_path, rate_Hz, decimals):
    """Times printed to 0.1 ms at 30 Hz (up to 0.15 % of a step off) and at 300 Hz (1.5 %): jitter, not gaps."""
    t = 3.0 + np.arange(600) / rate_Hz
    path = tmp_path / "lab.csv"
    _write_times(path, t, decimals)
    assert read_lab_csv(path).time_s.size == 600  # identify's reader takes it
    run, = load_lab_csv(path).runs
    # replaced by the least-squares grid: uniform to rounding, the truth within half the
    # printed resolution r, the step within 4 sd of a slope fitted to times rounded to r:
    # (r / sqrt(12)) sqrt(12 / n^3) = r / n^1.5
    steps = np.diff(run.t_s)
    assert np.ptp(steps) < 1e-9 * steps.mean()
    assert np.max(np.abs(run.t_s - t)) <= 0.5 * 10.0**-decimals
    assert steps.mean() == pytest.approx(1 / rate_Hz, abs=4 * 10.0**-decimals / 600**1.5)


def test_times_off_their_grid_are_refused_with_the_file_name(tmp_path):
    t = np.arange(600) / 30.0
    t[300:] += 0.25 / 30.0  # a quarter-step jump: no timestamp rounding does that
    path = tmp_path / "jumpy.csv"
    _write_times(path, t, 6)
    with pytest.raises(InputDataError, match=r"jumpy\.csv: run 'run': sample times are not uniform"):
        load_lab_csv(path)


def test_a_model_path_that_cannot_be_read_is_a_configuration_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the model file"):
        load_model(str(tmp_path))  # a directory


def _write_recording(path, described: bool, belt_id: str = "b1", fs: float = 10.0):
    """A short recording of one belt: 1-s blocks of tension and displacement, with or without ``belt`` metadata."""
    schema_text = json.dumps({"type": "object"}).encode()
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("belt.Any", "jsonschema", schema_text)
        channels = {c: writer.register_channel(f"/belt/{belt_id}/{c}", "json", schema) for c in ("tension", "displacement")}
        if described:
            writer.add_metadata("belt", {"belt_id": belt_id, "cord_count": "7"})
        for second in range(60):
            t_ns = 1_700_000_000_000_000_000 + second * 1_000_000_000
            stamp = {"sec": t_ns // 1_000_000_000, "nsec": 0}
            t = second + np.arange(int(fs)) / fs
            x = 1.9 + np.sin(2 * np.pi * 0.1 * t)
            for name, values in (("tension", 2000 * x), ("displacement", x)):
                payload = {"timestamp": stamp, "sample_rate_hz": fs, "values": [float(v) for v in values]}
                writer.add_message(channels[name], t_ns, json.dumps(payload).encode(), t_ns)
        writer.finish()


def test_a_recording_takes_the_given_belt_only_when_it_does_not_describe_its_own(tmp_path):
    """As replay: recorded metadata first, then the given default; [belts.<id>] overrides both."""
    given = BeltDescription(belt_type="lab", geometry=BeltGeometry(cord_count=5))
    bare, described = tmp_path / "bare.mcap", tmp_path / "described.mcap"
    _write_recording(bare, described=False)
    _write_recording(described, described=True)
    record = load_input(bare, belt=given)
    assert record.belt.geometry.cord_count == 5 and record.belt.belt_id == "b1"
    assert "belt given on the command line" in record.source
    assert load_input(bare).belt.geometry.cord_count == BeltGeometry().cord_count
    record = load_input(described, belt=given)
    assert record.belt.geometry.cord_count == 7 and "recording's belt metadata" in record.source
    record = load_input(described, belt=given, belt_overrides={"b1": {"cord_count": 4}})
    assert record.belt.geometry.cord_count == 4
