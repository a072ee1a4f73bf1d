"""The maintenance report: self-contained, says what to do, shows the evidence."""
import pandas as pd
import pytest

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, Fault, generate
from monitor.detection import Detector, fit_baseline
from monitor.reports.maintenance import render_maintenance_report, write_maintenance_report
from monitor.reports.maintenance import recommendation

EXTERNAL = ("<script src", "<link", 'src="http', "src='http", "url(http", "@import", 'href="http')


@pytest.fixture(scope="module")
def results():
    com = generate(EvaluationScenario(belt_id="belt-r", start="2024-02-23T00:00:00+00:00", days=7, seed=8))
    baseline = fit_baseline(com.windows, rejects=com.rejects)
    out = {}
    for name, cond in (("degumming", {"degumming": Degumming(1.5 * DAY_S, 0.005, 0.05)}), ("gain", {"faults": (Fault.of("gain", start_s=1.5 * DAY_S, gain=0.03),)})):
        data = generate(EvaluationScenario(belt_id="belt-r", start="2024-03-01T00:00:00+00:00", days=4, seed=9, **cond))
        out[name] = (baseline, Detector({"belt-r": baseline}).process(data.windows, data.rejects))
    return out


def test_report_is_self_contained_and_leads_with_the_action(results, tmp_path):
    baseline, res = results["degumming"]
    path = write_maintenance_report(tmp_path / "report.html", res.bins, res.alerts, {"belt-r": baseline.describe()}, res.notes)
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    for needle in EXTERNAL:
        assert needle not in text
    assert text.count("<svg") == 4  # values, deviations, risk, data quality
    assert "ALARM" in text and recommendation("alarm", "degumming") in text
    # the alert table lists every episode with its cause
    table = text[text.index("<h3>Alerts</h3>"):text.index("<h3>Data quality</h3>")]
    assert table.count("<tr>") == len(res.alerts) + 1
    assert "degumming" in table and "Estimated loss of rubber stiffness" in text
    assert not list(tmp_path.glob(".*partial*"))


def test_a_gain_error_points_to_the_load_cell(results):
    baseline, res = results["gain"]
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()})
    assert recommendation("alarm", "calibration") in text
    table = text[text.index("<h3>Alerts</h3>"):text.index("<h3>Data quality</h3>")]
    assert "calibration" in table and "degumming" not in table


def test_paper_baseline_caution_and_empty_input_are_reported(results):
    _, res = results["degumming"]
    paper = Detector()
    r = paper.process(res.windows.head(200))
    text = render_maintenance_report(r.bins, r.alerts, {"belt-r": paper.default_baseline.describe()}, r.notes)
    assert "Caution" in text and "paper" in text
    empty = render_maintenance_report(pd.DataFrame(), [], {})
    assert "nothing to report" in empty and "<svg" not in empty


def test_recommendations_cover_every_level_and_cause():
    assert recommendation("ok", None).startswith("No action")
    for cause in ("degumming", "calibration", "data_quality", "unexplained"):
        texts = {recommendation(level, cause) for level in ("watch", "warning", "alarm")}
        assert len(texts) == 3
    assert "Recommission" in recommendation("watch", "out_of_domain")


# --- atomic writes (monitor.iotools.files, used by the report and the detection outputs) -------------

def test_atomic_write_replaces_the_file_whole(tmp_path):
    from monitor.iotools.files import atomic_write_bytes, atomic_write_text

    target = tmp_path / "out.txt"
    target.write_text("old")
    assert atomic_write_text(target, "new ✓") == target and target.read_text(encoding="utf-8") == "new ✓"
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path):
    from monitor.iotools.files import atomic_output

    target = tmp_path / "bins.parquet"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["bins.parquet"]
