"""``belt-monitor reproduce-paper``: the report exists and carries the paper's numbers."""
import json

import pytest

from pipelines.cli import main


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["reproduce-paper", "--out", str(out)]) == 0
    return out, json.loads((out / "paper.json").read_text())


def test_report_is_self_contained_html(reproduction):
    out, _ = reproduction
    text = (out / "report.html").read_text()
    assert text.startswith("<!DOCTYPE html>") and text.count("<svg") == 3
    # nothing is fetched: no external scripts, styles, images or fonts (XML namespaces are names)
    for needle in ("<script src", "<link", 'src="http', "src='http", "url(http", "@import", 'href="http'):
        assert needle not in text, needle


def test_section4_round_trip_and_errata(reproduction):
    _, data = reproduction
    assert data["section4_round_trip"]["max_relative_error"] < 1e-9
    c = data["section4_round_trip"]["belt_coefficients_N"]
    assert (c["a0"], c["a1"], c["b1"]) == pytest.approx((3308.85, 205.69, 2607.47), abs=0.005)
    printed = data["errata"]["eq_4_8"]["printed_closed_forms"]
    assert printed["E_m1_MPa"] == pytest.approx(6762.7, abs=0.05)
    assert printed["E_m2_MPa"] == pytest.approx(2523.2, abs=0.05)
    assert printed["eta_m_MPa_s"] == pytest.approx(6.68e6, rel=5e-3)


def test_simulated_test_identifies_within_its_uncertainty(reproduction):
    _, data = reproduction
    ident = data["simulated_test"]["identified"]
    for name, truth in (("E_m1_MPa", 684.6), ("E_m2_MPa", 2059.7), ("eta_m_MPa_s", 5487.4)):
        assert abs(ident[name] - truth) < 4.5 * ident[f"{name}_se"]


def test_table2_and_refits(reproduction):
    _, data = reproduction
    t2 = data["table2"]
    assert t2["relative_error_percent_from_printed_forecast"] == pytest.approx(
        {"eta_m_MPa_s": 3.76, "E_m1_MPa": 0.50, "E_m2_MPa": 1.24}, abs=0.005
    )
    assert t2["forecast_from_printed_eq_5_1"]["E_m1_MPa"] == pytest.approx(1692.90, abs=0.005)
    r2 = {(v, p): e["refit"]["r2"] for v, laws in data["laws"].items() for p, e in laws.items()}
    assert r2[("amplitude_mm", "E_m1_MPa")] == pytest.approx(0.994, abs=5e-4)
    assert r2[("frequency_Hz", "E_m2_MPa")] == pytest.approx(0.970, abs=5e-4)


def test_joint_fit_narrows_intervals_in_the_report(reproduction):
    _, data = reproduction
    d = data["identifiability"]
    at_01 = next(r for r in d["single_windows"] if r["frequency_Hz"] == 0.1)["relative_se"]
    joint = d["joint_50_windows"]["relative_se"]
    assert all(j < s / 3 for j, s in zip(joint, at_01))
