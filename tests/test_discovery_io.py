"""Readers of the discovery workflow: lab CSV runs, sweep CSV (mapping, units, known export), model files."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from monitor.discovery import SweepRecord, TimeSeriesRecord
from monitor.discovery.io import load_input, load_lab_csv, load_model, load_sweep_csv, parse_column_mapping
from monitor.errors import ConfigError, InputDataError
from monitor.laws import CombinedLaw

DMA = Path(__file__).resolve().parents[2] / "shared" / "data" / "dma-sweep" / "freq_user_raw.csv"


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
