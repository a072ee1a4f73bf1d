"""``belt-monitor identify``: a lab CSV in, windows out; bad input is one line and exit 3."""
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from monitor.physics.model import SECTION4_RUBBER, Belt
from monitor.physics.simulate import SimulationState, simulate_force
from pipelines.cli import main

FS, F, M, X0 = 20.0, 0.1, 1.4, 1.9


def write_lab_csv(path, duration=150.0, seed=0, noise_N=15.0, units_row=False):
    """A test from rest (with its start-up transient) at the section-4 loading."""
    belt = Belt(rubber=SECTION4_RUBBER)
    t = np.arange(0, duration, 1 / FS)
    w = 2 * np.pi * F
    x = M * np.sin(w * t) + X0
    force = simulate_force(belt, t, x, M * w * np.cos(w * t), SimulationState.at_rest()).force_N
    rng = np.random.default_rng(seed)
    frame = pd.DataFrame(
        {"time_s": t, "displacement_mm": x + rng.normal(0, 1e-3, t.size),
         "tension_N": force + rng.normal(0, noise_N, t.size), "temperature_C": 25.0}
    )
    frame.to_csv(path, index=False)
    if units_row:
        lines = path.read_text().splitlines()
        path.write_text("\n".join([lines[0], "s,mm,N,C"] + lines[1:]) + "\n")
    return belt


def test_identify_json_recovers_section4_parameters(tmp_path, capsys):
    path = tmp_path / "lab.csv"
    belt = write_lab_csv(path)
    assert main(["identify", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rejects"] == [] and len(out["windows"]) == 4
    tau = belt.rubber.relaxation_time_s
    for win in out["windows"]:
        # start-up skipped by 10 tau, tau identified to ~1 % (3 se margin): transient < 1e-4 left
        assert win["t_start_s"] >= 0.97 * 10 * tau
        for name, truth in [("E_m1_MPa", 684.6), ("E_m2_MPa", 2059.7), ("eta_m_MPa_s", 5487.4)]:
            assert abs(win[name] - truth) < 4.5 * win[f"{name}_se"], name
        assert set(["belt_id", "t_start", "t_end", "relaxed_MPa_se", "storage_MPa_se", "loss_MPa_se"]) <= set(win)
        assert win["t_start"].endswith("Z")


def test_identify_table_is_readable(tmp_path, capsys):
    path = tmp_path / "lab.csv"
    write_lab_csv(path, units_row=True)
    assert main(["identify", str(path), "--periods", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "f = 0.1 Hz" in out[0] and "6 window(s) identified" in out[0]
    assert "E_m1 MPa" in out[1] and "±" in out[2]


def test_identify_cord_specimen_uses_eq_4_5(tmp_path, capsys):
    """A single cord of the paper (E_f 9735.3, eta_f 683.9): eq. 4.5 returns them."""
    from monitor.physics.model import KelvinCords

    t = np.arange(0, 90, 1 / FS)
    w = 2 * np.pi * F
    x, v = M * np.sin(w * t) + X0, M * w * np.cos(w * t)
    cord, area, L = KelvinCords(), np.pi * 2.5**2, 1000.0
    force = area * (cord.modulus_MPa * x / L + cord.damping_MPa_s * v / L)
    rng = np.random.default_rng(2)
    path = tmp_path / "cord.csv"
    pd.DataFrame({"time_s": t, "displacement_mm": x, "tension_N": force + rng.normal(0, 0.5, t.size)}).to_csv(path, index=False)
    assert main(["identify", str(path), "--specimen", "cord", "--json"]) == 0
    windows = json.loads(capsys.readouterr().out)["windows"]
    for win in windows:
        assert abs(win["cord_E_f_MPa"] - 9735.3) < 4.5 * win["cord_E_f_MPa_se"]
        assert abs(win["cord_eta_f_MPa_s"] - 683.9) < 4.5 * win["cord_eta_f_MPa_s_se"]


@pytest.mark.parametrize(
    "content,message",
    [
        ("time_s,displacement_mm\n0,1\n1,2\n", "missing column(s) tension_N"),
        ("time_s,displacement_mm,tension_N\n0,1,2\n0.1,1,2\n", "too short"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{i / 20},1.9,abc\n" for i in range(40)), "non-numeric value 'abc' in tension_N at line 2"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{i / 20},1.9,3000\n" for i in range(400)), "no oscillation"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{(i % 7) / 20},1.9,3000\n" for i in range(40)), "time_s must increase"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{i * 5e298},1.9,3000\n" for i in range(40)),
         "39 value(s) of time_s outside [-4.10244e+09, 4.10244e+09] s"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{i / 20},{'' if i == 5 else 1.9},3000\n" for i in range(40)), "non-finite value(s) in displacement_mm, first at line 7"),
        ("time_s,displacement_mm,tension_N\n" + "".join(f"{i / 20},1.9,{1e308 if i == 7 else 3000}\n" for i in range(40)),
         "1 value(s) of tension_N outside"),
        ("", "empty"),
    ],
    ids=["missing-column", "too-short", "non-numeric", "no-oscillation", "time-not-increasing", "time-beyond-any-record", "empty-cell", "tension-beyond-any-sensor", "empty-file"],
)
def test_bad_input_is_one_line_and_exit_3(tmp_path, capsys, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["identify", str(path)]) == 3
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_missing_file_and_usage_errors(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "nope.csv")]) == 3
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["identify"])
    assert exc.value.code == 2


def test_belt_file_and_options(tmp_path, capsys):
    """Belt geometry from a TOML file, overridden by an option; a bad key is a usage error."""
    path = tmp_path / "lab.csv"
    write_lab_csv(path, duration=90)
    toml = tmp_path / "belt.toml"
    toml.write_text('[belt]\nbelt_id = "B7"\nwidth_mm = 75\ncord_count = 6\n')
    assert main(["identify", str(path), "--json", "--belt", str(toml), "--cord-E-f", "9735.3"]) == 0
    assert json.loads(capsys.readouterr().out)["windows"][0]["belt_id"] == "B7"
    toml.write_text("[belt]\nwidht_mm = 75\n")
    assert main(["identify", str(path), "--belt", str(toml)]) == 2
    assert "unknown belt key(s) 'widht_mm'" in capsys.readouterr().err


def test_python_dash_m_and_console_script_agree(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("a,b\n1,2\n")
    for cmd in ([sys.executable, "-m", "monitor"], [str(__import__("pathlib").Path(sys.executable).with_name("belt-monitor"))]):
        proc = subprocess.run(cmd + ["identify", str(path)], capture_output=True, text=True)
        assert proc.returncode == 3 and "missing column(s)" in proc.stderr


@pytest.mark.parametrize("start", ["1600-01-01", "2200-01-01T00:00:00Z", "99999-01-01", "soon"])
def test_a_start_time_outside_what_a_recording_may_hold_is_a_usage_error(tmp_path, capsys, start):
    """1970-2100 only: pandas' nanosecond times overflow in 1677 and 2262, and windows' midpoints earlier."""
    path = tmp_path / "lab.csv"
    write_lab_csv(path, duration=30)
    with pytest.raises(SystemExit) as exc:
        main(["identify", str(path), "--start-time", start])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--start-time" in err[0] and "1970" in err[0]


def test_a_start_time_in_range_places_the_windows(tmp_path, capsys):
    path = tmp_path / "lab.csv"
    write_lab_csv(path, duration=90)
    assert main(["identify", str(path), "--json", "--start-time", "2099-06-01T00:00:00Z"]) == 0
    assert json.loads(capsys.readouterr().out)["windows"][0]["t_start"].startswith("2099-06-01T00:0")
