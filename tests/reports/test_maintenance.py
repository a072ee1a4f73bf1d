"""The maintenance report: self-contained, leads with the verdict, shows the evidence, names its provenance."""
import re

import pandas as pd
import pytest

from monitor.datasets import DAY_S, Degumming, EvaluationScenario, Fault, generate
from monitor.detection import Detector, fit_baseline
from monitor.reports.maintenance import (
    ci95_text,
    fallback_verdict,
    recommendation,
    render_maintenance_report,
    write_maintenance_report,
)
from monitor.reports.reasons import PIPELINE_REASONS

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


def verdict(**changes) -> dict:
    """A verdict in the shape monitor.detection.verdict produces."""
    v = {"level": "warning", "cause": "degumming", "evidence": "sufficient", "evidence_hours": 96.0,
         "required_hours": 48.0, "baseline": "own",
         "commissioning": {"from": "2024-02-23T00:00:00Z", "to": "2024-02-29T23:00:00Z", "windows": 2360, "bins": 168},
         "headline": "WARNING — degumming", "action": "Inspect the belt at the next planned stop <soon>.",
         "statements": ["Stiffness now 1.20 % below the baseline (95 % interval 1.15 to 1.25 %).",
                        "At the present rate the stiffness loss reaches 5 % between 2024-03-20 and 2024-03-28."],
         "projection": {"target_loss_percent": 5.0, "earliest": "2024-03-20T00:00:00Z", "latest": "2024-03-28T00:00:00Z",
                        "rate_percent_per_day": 0.31, "rate_se_percent_per_day": 0.02},
         "data": {"windows": 900, "rejects": 100, "reject_fraction": 0.1, "lost": True,
                  "lost_lines": ["log.mcap: the file is cut inside a chunk record [data from 03:30 to 03:32 lost]"],
                  "reject_reasons": [{"reason": "storage_not_above_relaxed", "count": 70, "fraction": 0.07, "meaning": ""},
                                     {"reason": "clipping", "count": 30, "fraction": 0.03, "meaning": ""}]}}
    v.update(changes)
    return v


def section(text: str, belt: str) -> str:
    start = text.index(f"<section class='belt' id='belt-{belt}'>")
    return text[start:text.index("</section>", start)]


def alert_rows(text: str) -> list[list[str]]:
    table = text[text.index("<table class='alerts stack'>"):]
    table = table[:table.index("</table>")]
    body = table[table.index("<tbody>"):]
    return [re.findall(r"<td[^>]*>(.*?)</td>", row) for row in re.findall(r"<tr>(.*?)</tr>", body)]


def test_report_is_self_contained_and_leads_with_the_verdict(results, tmp_path):
    baseline, res = results["degumming"]
    path = write_maintenance_report(tmp_path / "report.html", res.bins, res.alerts, {"belt-r": baseline.describe()}, res.notes)
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in text
    for needle in EXTERNAL:
        assert needle not in text
    assert text.count("<svg") == 4  # values, deviations, risk, data quality
    belt = section(text, "belt-r")
    # the verdict block is the first thing of the belt's section, before any figure
    assert belt.index("<div class='verdict level-alarm' data-source='bins'") < belt.index("<svg")
    assert "<p class='headline'>ALARM — degumming</p>" in belt
    assert recommendation("alarm", "degumming") in belt
    assert "Estimated loss of rubber stiffness" in belt
    # the alert table lists every episode with its cause
    rows = alert_rows(text)
    assert len(rows) == len(res.alerts) and all("degumming" in r[0] for r in rows)
    assert not list(tmp_path.glob(".*partial*"))


def test_an_alert_row_has_one_reference_time_and_95_percent_intervals(results):
    baseline, res = results["degumming"]
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()})
    header = text[text.index("<table class='alerts stack'>"):text.index("<tbody>", text.index("<table class='alerts stack'>"))]
    assert "at raise" in header and "95 %" in header and "latest" not in header
    for alert, row in zip(res.alerts, alert_rows(text)):
        raised = alert.evidence["raised"]
        stiffness = raised["stiffness_change_percent"]
        # the figures are those at raise, with 95 % intervals; the why column gives the reasoning, not other figures
        assert row[4].startswith(f"{stiffness:+.3f} ± {1.959964 * raised['stiffness_change_se_percent']:.3f}")
        assert "(se " not in row[6] and not row[6].startswith("stiffness")
        assert raised["cause_reason"].split("; ")[1][:20].lower() in row[6].lower()
        latest = alert.evidence["latest"]["stiffness_change_percent"]
        if round(latest, 3) != round(stiffness, 3):
            assert f"{latest:.3f}" not in row[4] + row[6]


def test_a_gain_error_points_to_the_load_cell(results):
    baseline, res = results["gain"]
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()})
    assert recommendation("alarm", "calibration") in text
    rows = alert_rows(text)
    assert rows and all("calibration" in r[0] and "degumming" not in r[0] for r in rows)


def test_the_verdict_block_shows_the_given_verdict_and_its_data(results):
    baseline, res = results["degumming"]
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()}, verdicts={"belt-r": verdict()})
    belt = section(text, "belt-r")
    block = belt[belt.index("<div class='verdict"):belt.index("</div>", belt.index("<div class='verdict"))]
    assert "data-source='verdict'" in block and "level-warning" in block
    assert "<p class='headline'>WARNING — degumming</p>" in block
    assert "Inspect the belt at the next planned stop &lt;soon&gt;." in block  # escaped, verbatim
    assert "Stiffness now 1.20 % below the baseline" in block
    assert "Evidence: sufficient (96 h of data, 48 h needed)." in block
    assert "the belt's own baseline, commissioned 2024-02-23 to 2024-02-29 (2360 windows in 168 hourly bins)" in block
    assert block.count("2024-03-20") == 1  # the projection is in the statements: not repeated
    # the verdict replaces the last bin's level and action
    assert "ALARM" not in block and recommendation("alarm", "degumming") not in block
    # the data block: lost data in red, rejects with their share, reasons with counts and meaning
    data = belt[belt.index("<div class='data-block'>"):]
    assert re.search(r"<p class='lost'>Data lost: log\.mcap: the file is cut inside a chunk record", data)
    assert "900 windows accepted, 100 rejected (10.0 % of the 1000 windows analysed)" in data
    reasons = data[data.index("<ul class='reasons'>"):data.index("</ul>", data.index("<ul class='reasons'>"))]
    assert reasons.index("storage_not_above_relaxed") < reasons.index("clipping")  # most frequent first
    assert "70 windows (7.0 % of all)" in reasons and "expected, not a fault" in reasons
    assert "ω·τ much below 1" in reasons and "saturated" in reasons


def test_not_enough_evidence_and_the_paper_baseline_are_said_plainly(results):
    baseline, res = results["degumming"]
    v = verdict(level="ok", cause=None, evidence="insufficient", evidence_hours=10.0, headline="NOT ENOUGH DATA",
                action="Keep logging: two more days are needed for a verdict.", baseline="paper", commissioning=None,
                projection=None, statements=[])
    v["data"] = dict(v["data"], lost=False, lost_lines=[])
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()}, verdicts={"belt-r": v})
    belt = section(text, "belt-r")
    assert "<div class='verdict level-none' data-source='verdict'" in belt
    assert "NOT ENOUGH DATA" in belt and "Evidence: not enough data yet for a verdict (10 h of data, 48 h needed)." in belt
    assert "the paper's ST1600 laws, not this belt" in belt
    assert "class='lost'" not in belt and "nothing was lost reading the input" in belt


def test_without_a_verdict_ok_is_neutral(results):
    _, res = results["degumming"]
    paper = Detector()
    r = paper.process(res.windows.head(200))
    text = render_maintenance_report(r.bins, r.alerts, {"belt-r": paper.default_baseline.describe()}, r.notes)
    assert "paper" in text and "the paper's ST1600 laws" in section(text, "belt-r")
    v = fallback_verdict("belt-r", r.bins, r.alerts, paper.default_baseline.describe())
    assert v["evidence"] is None and v["baseline"] == "paper"
    if v["level"] == "ok":
        assert v["action"] == "No alert raised." and v["headline"] == "OK"
    assert "behaves as it did at commissioning" not in text
    empty = render_maintenance_report(pd.DataFrame(), [], {})
    assert "nothing to report" in empty and "<svg" not in empty


def test_several_belts_get_an_overview_first(results):
    baseline, res = results["degumming"]
    other = res.bins.assign(belt_id="belt-s")
    bins = pd.concat([res.bins, other], ignore_index=True)
    text = render_maintenance_report(bins, res.alerts, {"belt-r": baseline.describe()}, verdicts={"belt-s": verdict()})
    overview = text[text.index("<div class='overview'>"):text.index("<section class='belt'")]
    assert "href='#belt-belt-r'" in overview and "href='#belt-belt-s'" in overview
    assert "ALARM — degumming" in overview and "WARNING — degumming" in overview  # fallback and verdict
    assert "data-source='bins'" in section(text, "belt-r") and "data-source='verdict'" in section(text, "belt-s")


def test_provenance_is_named_at_the_top_and_given_in_full_at_the_end(results):
    baseline, res = results["degumming"]
    digest = "ab" * 32
    provenance = {"generated": "2024-03-05T10:11:12Z", "version": "9.8.7",
                  "inputs": [{"name": "log-2024-03.mcap", "bytes": 770785, "sha256": digest}],
                  "options": {"--baseline": "b1.json", "--periods": "3"}}
    text = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()}, provenance=provenance)
    lead = text[text.index("<p class='lead'>"):text.index("</p>", text.index("<p class='lead'>"))]
    assert "Generated 2024-03-05 10:11 UTC" in lead and "belt-monitor 9.8.7" in lead and "log-2024-03.mcap" in lead
    assert "belt-r: the belt's own" in lead
    block = text[text.index("<section class='provenance' id='provenance'>"):]
    assert text.index("<section class='glossary'>") < text.index("<section class='provenance'")
    assert digest in block and "752.7 KiB (770,785 bytes)" in block and "9.8.7" in block
    assert "--periods" in block and "b1.json" in block
    commissioning = baseline.describe()["commissioning_period"]
    assert f"{commissioning[0][:10]} " in block and "learned" not in block  # "own", with its period
    # without provenance, the version is still named and nothing is invented
    bare = render_maintenance_report(res.bins, res.alerts, {"belt-r": baseline.describe()})
    assert "not recorded" in bare and "Generated" not in bare


def test_every_reject_reason_is_explained_and_intervals_are_95_percent(results):
    _, res = results["degumming"]
    text = render_maintenance_report(res.bins, res.alerts)
    glossary = text[text.index("<h3 id='reasons'>"):]
    for reason in PIPELINE_REASONS:
        assert f"<dt><code>{reason}</code>" in glossary
    assert "(se " not in text and "2 sd" not in text and "2 se" not in text


def test_detection_standard_errors_are_rewritten_as_95_percent_intervals():
    text = "stiffness -0.252 % (se 0.009), loss factor +0.026 % (se 1.154); softening by at least 0.222 %"
    assert ci95_text(text) == ("stiffness -0.252 % ± 0.018 %, loss factor +0.026 % ± 2.262 %; softening by at "
                               "least 0.222 %")
    assert ci95_text(None) == ""


def test_the_time_range_reaches_every_figure(results):
    _, res = results["degumming"]
    text = render_maintenance_report(res.bins, res.alerts, t_range=("2024-03-03T00:00:00Z", None))
    labels = re.findall(r"<text [^>]*class=\"pl\">(time \(UTC\)[^<]*)</text>", text)
    assert len(labels) == 4
    ticks = re.findall(r"class=\"tk(?: alt)?\">(\d+ Mar)</text>", text)
    assert ticks and min(int(t.split()[0]) for t in ticks) >= 3  # nothing before the range


def test_recommendations_cover_every_level_and_cause():
    assert recommendation("ok", None) == "No alert raised."
    for cause in ("degumming", "calibration", "data_quality", "unexplained"):
        texts = {recommendation(level, cause) for level in ("watch", "warning", "alarm")}
        assert len(texts) == 3
    assert "Recommission" in recommendation("watch", "out_of_domain")
    assert "review" in recommendation("warning", None)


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
