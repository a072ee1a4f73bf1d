"""The fleet page, a store's belt reports and ``status``, on a store written by a real job.

The store: belts b1 (degumming, its own baseline) and b2 (the paper's laws) over six days from
2024-02-26 (so two months of partitions), and a belt whose id needs encoding in a file name and
a link, ``b 3#x``, over the first two days only (stale when the others are not).
"""
import html
import json
import re
import shutil
from datetime import timedelta
from pathlib import Path
from urllib.parse import unquote

import pandas as pd
import pytest

import monitor.store.reading as reading
from monitor.datasets import Scenario, write_scenario
from monitor.reports.fleet import INDEX, belt_file_name
from monitor.store import ResultsStore
from pipelines import fleet
from pipelines.cli import main
from pipelines.job import run_job
from pipelines.jobspec import load_job_spec
from tests.pipelines.jobdata import WEEK, make_job, split_by_day

ODD = "b 3#x"


def write_fleet_job(root: Path) -> Path:
    """Daily recordings of the three belts (module docstring) in ``root/in``; the job spec (``make_job``'s: b1 with its
    own baseline) storing into ``root/store``."""
    inputs = root / "in"
    inputs.mkdir(parents=True)
    odd = dict(WEEK["belts"][1], belt_id=ODD)
    for name, mapping in (("week", dict(WEEK, start="2024-02-26T00:00:00Z", duration="6d")),
                          ("odd", dict(WEEK, name="odd", start="2024-02-26T00:00:00Z", duration="2d", belts=[odd]))):
        recording, _ = write_scenario(Scenario.from_mapping(mapping), root / "source" / f"{name}.mcap")
        for path in split_by_day(recording, root / "days" / name):
            shutil.copy2(path, inputs / f"{name}-{path.name}")
    return make_job(root, inputs)


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    spec = write_fleet_job(tmp_path_factory.mktemp("fleet"))
    run_job(load_job_spec(spec), progress=False)
    return spec.parent / "store"


def _last(store: Path) -> pd.Timestamp:
    """The end of the latest window of the whole store (accepted or rejected)."""
    return max(ResultsStore(store).read(kind)["t_end"].max() for kind in ("windows", "rejects"))


def _links(page: str) -> list[str]:
    table = page[page.index("<table class='fleet"):]
    return [html.unescape(h) for h in re.findall(r"<a href='([^']+)'>", table[:table.index("</table>")])]


def test_fleet_page_links_to_every_belt_page(store, tmp_path, capsys):
    out = tmp_path / "fleet"
    assert main(["report", str(store), "--out", str(out)]) == 0
    assert str(out / INDEX) in capsys.readouterr().err
    page = (out / INDEX).read_text()
    belts = sorted(ResultsStore(store).belts())
    assert belts == [ODD, "b1", "b2"]
    links = _links(page)
    assert len(links) == len(belts)
    assert sorted(p.name for p in out.iterdir()) == sorted([INDEX] + [belt_file_name(b) for b in belts])
    for belt_id, link in zip(belts, links):
        target = out / unquote(link)  # what a browser opens: the link, decoded once
        assert target.is_file() and target.name == belt_file_name(belt_id)
        assert f"<h1>Belt {html.escape(belt_id)}: condition report</h1>" in target.read_text()
        assert re.search(r"<p class='back'><a href='index\.html'>[^<]+</a></p>", target.read_text())
    assert belt_file_name(ODD) == "b%203%23x.html" and links[0] == "b%25203%2523x.html"


def test_fleet_page_rows_summary_and_stale_belt(store, tmp_path):
    last = _last(store)
    now = last + pd.Timedelta("2h")  # b1 and b2 fresh; the odd belt's data ended four days before
    path = fleet.fleet_report(store, tmp_path, now=now, stale_after=timedelta(hours=6))
    page = path.read_text()
    states = {b.belt_id: b for b in fleet.latest_states(store)}
    stale = sorted(b for b, s in states.items() if now - pd.Timestamp(s.last_window) > pd.Timedelta("6h"))
    assert stale == [ODD]
    levels = pd.Series([s.level for s in states.values()]).value_counts()
    order = [lv for lv in ("alarm", "warning", "watch", "ok") if lv in levels]
    expected = f"3 belts: {', '.join(f'{levels[lv]} {lv}' for lv in order)}; 1 stale"
    assert re.search(r"<p class='headline'>([^<]+)</p>", page).group(1) == expected
    assert states["b1"].level == "alarm" and "Look first at: b1 (alarm, degumming); b 3#x (no data for 4" in page
    rows = re.findall(r"<tr>(.*?)</tr>", page[page.index("<tbody>"):page.index("</table>")])
    by_belt = dict(zip(sorted(states), rows))
    assert "stale: no data for" in by_belt[ODD] and not any("stale" in by_belt[b] for b in ("b1", "b2"))
    assert ">own<" in by_belt["b1"] and ">paper (not this belt)<" in by_belt["b2"]
    assert ">1</td>" in by_belt["b1"] and ">0</td>" in by_belt["b2"]  # open alerts
    assert all("<svg class='spark'" in r and "<path d='M" in r for r in rows)
    later = fleet.fleet_report(store, tmp_path / "later", now=now + pd.Timedelta("1D"), stale_after=timedelta(hours=6))
    assert "; 3 stale</p>" in later.read_text()


def test_belt_pages_carry_verdict_range_and_provenance(store, tmp_path):
    now = pd.Timestamp("2024-03-10T12:00:00Z")
    out = fleet.belt_report(store, "b1", since="2024-03-01", out=tmp_path / "b1.html", now=now)
    page = out.read_text()
    assert "class='verdict level-alarm' data-source='verdict'" in page
    bins = ResultsStore(store).bins("b1", since=pd.Timestamp("2024-03-01", tz="UTC"))
    assert len(bins) < len(ResultsStore(store).bins("b1"))  # the range is a part of the data
    rejects = ResultsStore(store).read("rejects", "b1", since=pd.Timestamp("2024-03-01", tz="UTC"))
    assert f"{int(bins['n_windows'].sum())} windows accepted, {len(rejects)} rejected" in page
    assert "Evidence: sufficient" in page and "Judged against its commissioning" in page
    drift = ResultsStore(store).drift("b1", since=pd.Timestamp("2024-03-01", tz="UTC"))
    assert len(drift) and "<h3>The rubber's parameters</h3>" in page  # the store's daily ratios, plotted
    assert drift["period_end"].min() >= pd.Timestamp("2024-03-01", tz="UTC")
    prov = page[page.index("id='provenance'"):]
    assert "<td>2024-03-10 12:00</td>" in prov and f"<td>{store.resolve()}</td>" in prov
    from monitor import __version__

    assert f"<td>{__version__}</td>" in prov and "<td>2024-03-01</td>" in prov


def test_since_reads_only_the_months_it_shows(store, tmp_path, monkeypatch):
    read = []
    for name in ("read_partition", "read_log_partition"):
        original = getattr(reading, name)

        def spy(snap, partition, *args, _original=original, **kwargs):
            read.append(partition)
            return _original(snap, partition, *args, **kwargs)

        monkeypatch.setattr(reading, name, spy)
    assert main(["report", str(store), "--belt", "b1", "--out", str(tmp_path / "all.html")]) == 0
    assert any("month=2024-02" in p for p in read)  # the spy sees what a report without --since reads
    read.clear()
    # a day after the month's start: not even a record of a day that began in February can be shown
    assert main(["report", str(store), "--belt", "b1", "--since", "2024-03-02", "--out", str(tmp_path / "b1.html")]) == 0
    assert read and not any("month=2024-02" in p for p in read)
    assert all("belt_id=b1/" in p or p == "alerts/belt_id=b1" for p in read)
    read.clear()
    assert main(["report", str(store), "--since", "2024-03-02", "--out", str(tmp_path / "fleet")]) == 0
    assert any("month=2024-03" in p for p in read) and not any("month=2024-02" in p for p in read)
    assert not any(p.startswith("windows/") for p in read)  # the pages need no window rows


def test_status_counts_back_from_now(store, capsys, monkeypatch):
    last = _last(store)
    now = last + pd.Timedelta("3h")
    monkeypatch.setattr(fleet, "utc_now", lambda: now)
    assert main(["status", str(store), "--stale-after", "6h"]) == 0
    lines = capsys.readouterr().out.splitlines()
    cells = [re.split(r"\s{2,}", line) for line in lines[1:-1]]
    assert re.split(r"\s{2,}", lines[0]) == ["belt", "last data", "stale", "level", "cause", "risk", "baseline",
                                           "windows 24h", "rejected 24h", "open alerts"]
    assert [c[0] for c in cells] == [ODD, "b1", "b2"]
    rows = {c[0]: dict(zip(re.split(r"\s{2,}", lines[0]), c)) for c in cells}
    assert rows[ODD]["stale"].startswith("yes, 4") and rows["b1"]["stale"] == rows["b2"]["stale"] == "no"
    assert (rows["b1"]["baseline"], rows["b2"]["baseline"]) == ("own", "paper")
    store_ = ResultsStore(store)
    for belt in ("b1", "b2", ODD):
        windows = store_.read("windows", belt)["t_end"]
        expected = int(((windows > now - pd.Timedelta("24h")) & (windows <= now)).sum())
        assert rows[belt]["windows 24h"] == str(expected)
    assert int(rows["b1"]["windows 24h"]) > 0 and rows[ODD]["windows 24h"] == "0"
    assert lines[-1] == f"24 h: before {now:%Y-%m-%d %H:%M} UTC; stale: no data for more than 6 h"
    monkeypatch.setattr(fleet, "utc_now", lambda: now + pd.Timedelta("30D"))  # a month on: nothing in 24 h, all stale
    assert main(["status", str(store), "--json"]) == 0
    later = json.loads(capsys.readouterr().out)
    assert all(r["stale"] and r["windows_24h"] == r["rejects_24h"] == 0 for r in later)
    assert {r["belt_id"]: r["baseline_source"] for r in later} == {ODD: "paper", "b1": "own", "b2": "paper"}


@pytest.mark.parametrize("argv, message", [
    (["status", "{store}", "--stale-after", "0h"], "above 0"),
    (["status", "{store}", "--stale-after", "soon"], "cannot read duration"),
    (["report", "{store}"], "needs --out DIR"),
    (["report", "{store}", "--belt", "b1", "--stale-after", "6h"], "for the fleet page"),
    (["report", "{store}", "--since", "yesterday-ish", "--out", "x"], "not a date"),
])
def test_bad_options_are_usage_errors(store, capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        main([a.replace("{store}", str(store)) for a in argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_fleet_out_must_not_be_a_file(store, tmp_path, capsys):
    existing = tmp_path / "file.html"
    existing.write_text("x")
    with pytest.raises(SystemExit) as exit_:
        main(["report", str(store), "--out", str(existing)])
    assert exit_.value.code == 2 and "not a directory" in capsys.readouterr().err


def test_a_self_commissioned_baseline_is_named_so(tmp_path, capsys, monkeypatch):
    from dataclasses import replace

    from monitor.iotools.detection_files import read_baselines, write_baselines
    from tests.helpers import BASELINE_B1

    own = read_baselines(BASELINE_B1)["b1"]
    learned = write_baselines(tmp_path / "self.json", [replace(own, origin="self-commissioning")])
    inputs = tmp_path / "in"
    inputs.mkdir()
    week = dict(WEEK, duration="1d", belts=[WEEK["belts"][0]])
    recording, _ = write_scenario(Scenario.from_mapping(week), tmp_path / "source" / "b1.mcap")
    shutil.copy2(recording, inputs / "b1.mcap")
    spec = make_job(tmp_path, inputs)
    spec.write_text(spec.read_text().replace(str(BASELINE_B1), str(learned)))
    run_job(load_job_spec(spec), progress=False)
    monkeypatch.setattr(fleet, "utc_now", lambda: _last(tmp_path / "store"))
    assert main(["status", str(tmp_path / "store")]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = dict(zip(re.split(r"\s{2,}", lines[0]), re.split(r"\s{2,}", lines[1])))
    assert (row["belt"], row["stale"], row["baseline"]) == ("b1", "no", "self-commissioned")
    page = fleet.fleet_report(tmp_path / "store", tmp_path / "fleet").read_text()
    assert ">self-commissioned</td>" in page
    assert "Judged against its own first days" in (tmp_path / "fleet" / "b1.html").read_text()  # the verdict says so
