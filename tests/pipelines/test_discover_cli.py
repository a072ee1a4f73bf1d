"""``belt-monitor discover``: end to end on a lab CSV, a sweep CSV and an MCAP recording; bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.writer import Writer

from monitor.datasets.discovery import simulate_recording, simulate_sweep
from pipelines.cli import main
from tests.helpers import DMA_SWEEP

CONTRACT_KEYS = {"effects", "gap_before", "gap_after", "gap_metric", "steps"}


def _write_lab_csv(path, record):
    lines = ["time_s,displacement_mm,tension_N,temperature_C,run", "s,mm,N,degC,-"]
    for run in record.runs:
        for t, x, f, T in zip(run.t_s, run.displacement_mm, run.force_N, run.temperature_C):
            lines.append(f"{t:.4f},{x:.6f},{f:.4f},{T:.2f},{run.run_id}")
    path.write_text("\n".join(lines) + "\n")


def _write_mcap(path, record, belt_id="b1", start_ns=1_700_000_000_000_000_000, described=True):
    """The contract's shapes: 1-s blocks of tension and displacement, temperature at 1 Hz; the
    ``belt`` metadata record when ``described``."""
    schema_text = json.dumps({"type": "object"}).encode()
    with open(path, "wb") as handle:
        writer = Writer(handle)
        writer.start()
        schema = writer.register_schema("belt.Any", "jsonschema", schema_text)
        channels = {c: writer.register_channel(f"/belt/{belt_id}/{c}", "json", schema)
                    for c in ("tension", "displacement", "temperature")}
        if described:
            writer.add_metadata("belt", {"belt_id": belt_id, "belt_type": "ST1600"})
        for run in record.runs:
            fs = run.sample_rate_Hz
            block = int(round(fs))
            for k in range(0, run.n_samples, block):
                t_ns = start_ns + int(round(run.t_s[k] * 1e9))
                stamp = {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}
                for name, values in (("tension", run.force_N), ("displacement", run.displacement_mm)):
                    payload = {"timestamp": stamp, "sample_rate_hz": fs, "values": [float(v) for v in values[k:k + block]]}
                    writer.add_message(channels[name], t_ns, json.dumps(payload).encode(), t_ns)
                payload = {"timestamp": stamp, "value": float(run.temperature_C[k])}
                writer.add_message(channels["temperature"], t_ns, json.dumps(payload).encode(), t_ns)
        writer.finish()


def test_discover_lab_csv_writes_contract_json_and_report(tmp_path, capsys):
    case = simulate_recording({"coulomb_friction": 20.0}, noise_N=15.0, seed=12)
    csv = tmp_path / "lab.csv"
    _write_lab_csv(csv, case.record)
    out = tmp_path / "out"
    assert main(["discover", str(csv), "--out", str(out)]) == 0
    data = json.loads((out / "discovery.json").read_text())
    assert CONTRACT_KEYS <= set(data)
    assert data["effects"] == ["coulomb_friction"]
    assert data["gap_after"] < data["gap_before"]
    page = (out / "report.html").read_text()
    assert "coulomb_friction" in page and page.count("<svg") >= 2
    # self-contained: nothing fetched (XML namespaces are names, not fetches)
    for needle in ("<script src", "<link", 'src="http', "url(http", "@import", 'href="http'):
        assert needle not in page
    assert "effects found: coulomb_friction" in capsys.readouterr().out


def test_discover_sweep_csv(tmp_path):
    case = simulate_sweep({"channel_time_skew": 0.001}, relative_noise=0.005, seed=4)
    rec = case.record
    csv = tmp_path / "sweep.csv"
    rows = ["frequency_Hz,temperature_C,storage_MPa,loss_MPa"] + [
        f"{f},{T},{s},{l}" for f, T, s, l in zip(rec.frequency_Hz, rec.temperature_C, rec.storage_MPa, rec.loss_MPa)]
    csv.write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    assert main(["discover", str(csv), "--out", str(out)]) == 0
    data = json.loads((out / "discovery.json").read_text())
    assert data["effects"] == ["channel_time_skew"]
    assert data["domain"] == "sweep"
    assert "held-out temperatures" in data["gap_metric"]["name"]


def test_discover_mcap_recording_end_to_end_with_the_given_belt(tmp_path, capsys):
    """A recording without belt metadata takes the belt of --belt (as replay does)."""
    case = simulate_recording({"channel_time_skew": 0.04}, noise_N=15.0, seed=13)
    path = tmp_path / "rec.mcap"
    _write_mcap(path, case.record, described=False)
    belt = tmp_path / "belt.toml"
    belt.write_text('[belt]\nbelt_type = "lab specimen"\ncord_count = 6\n')  # the simulated belt, named
    out = tmp_path / "out"
    assert main(["discover", str(path), "--out", str(out), "--belt", str(belt)]) == 0
    data = json.loads((out / "discovery.json").read_text())
    assert data["effects"] == ["channel_time_skew"]
    assert "belt given on the command line" in data["source"] and "belt given on the command line" in capsys.readouterr().out
    # one run per gap-free segment of the recording
    assert len(data["noise"]) == len(case.record.runs)


@pytest.mark.parametrize("content, status, message", [
    ("time_s,displacement_mm\n0,1\n", 3, "missing column"),
    ("frequency_Hz,temperature_C,storage_MPa,loss_MPa\n1,20,-5,1\n2,20,1,1\n3,20,1,1\n4,20,1,1\n5,20,1,1\n6,20,1,1\n", 3,
     "must be positive"),
])
def test_bad_input_is_exit_3_with_one_line(tmp_path, capsys, content, status, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["discover", str(path), "--out", str(tmp_path / "out")]) == status
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out" / "discovery.json").exists()


def test_bad_model_file_is_a_configuration_error(tmp_path, capsys):
    model = tmp_path / "model.json"
    model.write_text('{"something": 1}')
    path = tmp_path / "s.csv"
    path.write_text("frequency_Hz,temperature_C,storage_MPa,loss_MPa\n1,20,1,1\n")
    assert main(["discover", str(path), "--out", str(tmp_path / "out"), "--model", str(model)]) == 2
    assert "holds no combined law" in capsys.readouterr().err


def test_too_few_runs_is_rejected_with_its_reason(tmp_path, capsys):
    t = np.arange(0, 30, 0.1)
    x = 1.9 + np.sin(2 * np.pi * 0.1 * t)
    csv = tmp_path / "short.csv"
    csv.write_text("\n".join(["time_s,displacement_mm,tension_N"] + [f"{a:.2f},{b:.5f},{2000 * b:.2f}" for a, b in zip(t, x)]) + "\n")
    assert main(["discover", str(csv), "--out", str(tmp_path / "out")]) == 3
    assert "at least three runs" in capsys.readouterr().err


def test_runs_without_load_cycles_are_left_out_with_their_reason(tmp_path):
    """Held runs: one perfectly still, one with the ordinary noise of the sensors (1 um, 15 N)."""
    case = simulate_recording({"coulomb_friction": 20.0}, noise_N=15.0, seed=12)
    csv = tmp_path / "lab.csv"
    _write_lab_csv(csv, case.record)
    rng = np.random.default_rng(4)
    flat = [f"{1e5 + k / 10:.4f},1.900000,{2000.0 + k % 3:.4f},20.00,flat" for k in range(200)]
    noisy = [f"{2e5 + k / 10:.4f},{1.9 + rng.normal(0, 0.001):.6f},{3300 + rng.normal(0, 15):.4f},20.00,noisy"
             for k in range(400)]
    csv.write_text(csv.read_text() + "\n".join(flat + noisy) + "\n")
    out = tmp_path / "out"
    assert main(["discover", str(csv), "--out", str(out)]) == 0
    data = json.loads((out / "discovery.json").read_text())
    assert sorted(data["rejected_runs"]) == ["flat", "noisy"]
    assert "no load cycle" in data["rejected_runs"]["noisy"]
    assert data["effects"] == ["coulomb_friction"]


def test_dma_sweep_continued_from_its_model_finds_nothing_more_and_the_same_gap(tmp_path, capsys):
    """The real sweep: the model of a first discovery, given back with --model, is refitted to
    the same sweep from its parameters; nothing is missing any more, and its held-out gap is the
    first run's final one."""
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["discover", str(DMA_SWEEP), "--out", str(first)]) == 0
    one = json.loads((first / "discovery.json").read_text())
    model = json.loads((first / "model.json").read_text())
    assert model["kind"] == "belt-monitor discovered model" and model["schema_version"] == 1
    assert [e["name"] for e in model["effects"]] == one["effects"] == one["model_effects"]
    assert one["effects"][:2] == ["temperature_dependence", "frequency_dependence"]
    assert len(model["covariance"]) == len(model["parameters"]) and model["spectrum_s"]
    assert "--model model.json" in (first / "report.html").read_text()
    capsys.readouterr()
    assert main(["discover", str(DMA_SWEEP), "--model", str(first / "model.json"), "--out", str(second)]) == 0
    assert "started from temperature_dependence" in capsys.readouterr().out
    two = json.loads((second / "discovery.json").read_text())
    assert two["effects"] == [] and two["model_effects"] == one["effects"]
    assert two["started_from"]["effects"] == one["effects"]
    # the same model refitted to the same points from its own optimum (optimiser tolerance)
    assert two["gap_before"] == pytest.approx(one["gap_after"], rel=1e-4)
    assert two["gap_after"] == two["gap_before"]


@pytest.fixture(scope="module")
def friction_model_data() -> dict:
    from monitor.discovery import Discovery

    return Discovery().fit(simulate_recording({"coulomb_friction": 20.0}, noise_N=15.0, seed=12).record).model.to_dict()


@pytest.mark.parametrize("change, message", [
    ({"schema_version": 2}, "schema version 2; this belt-monitor reads version 1"),
    ({"effects": [{"name": "creep", "settings": {}}]}, "unknown effect 'creep'"),
    ({"data": "sweep", "belt": None}, "the model describes a sweep of moduli over frequency and temperature"),
])
def test_a_model_file_that_cannot_be_used_is_exit_3_with_one_line(tmp_path, capsys, friction_model_data, change, message):
    path = tmp_path / "model.json"
    path.write_text(json.dumps({**friction_model_data, **change}))
    csv = tmp_path / "lab.csv"
    _write_lab_csv(csv, simulate_recording({}, noise_N=15.0, seed=2).record)
    assert main(["discover", str(csv), "--model", str(path), "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out" / "discovery.json").exists()


LAB_HEADER = "time_s,displacement_mm,tension_N,temperature_C\n"


def _lab_rows(n=400, bad=None):
    """A lab CSV's rows at 10 Hz, 0.1 Hz cycling; ``bad = (row, column, text)`` replaces one value."""
    t = np.arange(n) / 10.0
    rows = [[f"{a:.2f}", f"{1.9 + 1.25 * np.sin(0.2 * np.pi * a):.5f}", f"{3000 + 1500 * np.sin(0.2 * np.pi * a):.3f}",
             "20.0"] for a in t]
    if bad is not None:
        rows[bad[0]][bad[1]] = bad[2]
    return "".join(",".join(r) + "\n" for r in rows)


@pytest.mark.parametrize("content, message", [
    (LAB_HEADER, "no data rows below the header"),
    (LAB_HEADER + "s,mm,N,degC\n", "no data rows below the header"),
    ("frequency_Hz,temperature_C,storage_MPa,loss_MPa\n", "no data rows below the header"),
    (LAB_HEADER + _lab_rows(bad=(99, 1, "1e308")), "1 value(s) of displacement_mm outside [-1e+08, 1e+08] mm"),
    (LAB_HEADER + _lab_rows(bad=(199, 2, "inf")), "1 empty or non-finite value(s) in tension_N, first at line 201"),
    (LAB_HEADER + _lab_rows(bad=(5, 2, "-1e300")), "outside [-1e+09, 1e+09] N"),
    (LAB_HEADER + _lab_rows(bad=(7, 3, "1e308")), "value(s) of temperature_C outside [-100, 400] degC"),
    (LAB_HEADER + _lab_rows(bad=(9, 0, "1e308")), "value(s) of time_s outside"),
    (LAB_HEADER + _lab_rows(bad=(300, 2, "abc")), "non-numeric value 'abc' in tension_N at line 302"),
    ("frequency_Hz,temperature_C,storage_MPa,loss_MPa\n" + "".join(f"{f},20,1e308,1\n" for f in range(1, 8)),
     "7 value(s) of storage_MPa outside"),
    ("frequency_Hz,temperature_C,storage_MPa,loss_MPa\n" + "".join(f"{f},20,100,-inf\n" for f in range(1, 8)),
     "7 empty or non-finite value(s) in loss_MPa"),
])
def test_hostile_csv_is_one_line_and_exit_3(tmp_path, capsys, content, message):
    path = tmp_path / "hostile.csv"
    path.write_text(content)
    assert main(["discover", str(path), "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err and "unexpected error" not in err
    assert not (tmp_path / "out").exists()


def test_values_are_read_as_float64_columns(tmp_path):
    """The lab reader keeps no column of Python strings: the values are float64, the run ids categories."""
    from monitor.iotools.discovery import _read_values

    path = tmp_path / "lab.csv"
    path.write_text("time_s,displacement_mm,tension_N,run\n" + "".join(f"{k / 10},{k % 7},{k % 5},r{k // 50}\n"
                                                                   for k in range(200)))
    values = _read_values(path, ["time_s", "displacement_mm", "tension_N"], 1, ("run",))
    assert all(values[c].dtype == np.float64 for c in ("time_s", "displacement_mm", "tension_N"))
    assert str(values["run"].dtype) == "category" and list(values["run"].cat.categories) == ["r0", "r1", "r2", "r3"]


@pytest.mark.parametrize("damage, message", [
    (b"1.0,abc,3000\n", "non-numeric value 'abc' in displacement_mm at line 15002"),
    (b"1.0,\xff\xfe,3000\n", "not a readable CSV of numbers"),
])
def test_damage_past_the_rows_probed_is_still_one_line_and_exit_3(tmp_path, capsys, damage, message):
    """The columns and units are learned from the first 10,000 rows; what lies further is read as
    float64 and still reported in one line."""
    t = np.arange(20_000) / 10.0
    rows = "".join(f"{a:.2f},{1.9 + 1.25 * np.sin(0.2 * np.pi * a):.5f},{3000.0:.1f}\n" for a in t).encode()
    cut = sum(len(r) + 1 for r in rows.split(b"\n")[:15_000])  # after 15,000 data rows
    path = tmp_path / "damaged.csv"
    path.write_bytes(b"time_s,displacement_mm,tension_N\n" + rows[:cut] + damage + rows[cut:])
    assert main(["discover", str(path), "--out", str(tmp_path / "out")]) == 3
    err = capsys.readouterr().err
    assert message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
