"""The results store at scale: per-run bookkeeping against history, compaction, readers, engines.

(a) **Per-run cost against history.** A store is filled with the bookkeeping of N processed
    input files (N = 10, 1,000, 100,000; 20 belts whose loggers rotate hourly, so 480 files a
    day, each an empty file kept in the input folders with the size and time its ledger record
    holds), by one synthetic commit per day (ledger records, each belt's day of windows,
    rejects and bins drawn from a real run, the job's compaction every 24 parts). Then six real
    job runs process 20 new recordings each (one hour of one belt each, an hour later each
    time); the last five are measured: the wall and CPU time of its commit (from ``begin`` to the published head), of its
    bookkeeping (the whole run less the engine's file and detection tasks: listing the inputs,
    the ledger, the belts' states, the commit), the bytes it read outside those tasks
    (``rchar`` of ``/proc/self/io``: every file read, the inputs' ledger and states included,
    the recordings not), and the ledger days it read; medians of the five.
(b) **Compaction.** One belt-year of hourly part files (the job's layout: a part per input
    file, belt and month; windows, rejects and bins): ``status`` before, the compaction
    (files before and after, most files of a belt-month, time), ``status`` after.
(c) **Twenty belt-years** (written a part per belt and week, to be quick), compacted:
    ``status`` and ``report --since`` (the last 30 days).
(d) **Fleet throughput**: 20 belts x 1 day (10 Hz continuous) in one job run, on the local
    engine and on local dask clusters of 1 and 2 workers (as ``bench_jobs``).
(e) **Belts without data** (``--empty-belts N [N ...]``, alone): a run of one new file of one belt
    with N more belts in the spec, each with a learned baseline in one fleet file and no data.

Run: ``python -m benchmarks.bench_store [--quick]`` (or ``--empty-belts 0 100`` for (e) alone) (``--quick``: N up to 10,000, a belt-month,
20 belt-months, 4 belts x 2 h). Temporary stores go to ``--tmp`` (default the system's).
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

import pipelines.job as job_module
from monitor.datasets import Scenario, write_scenario
from monitor.store import FileRecord, InputFile, LedgerPlan, ResultsStore, StagedRun
from monitor.store.compaction import partition_files
from monitor.store.ledger import stage as stage_ledger
from pipelines.jobspec import load_job_spec

BELTS = 20
PER_DAY = 24
REPEAT = 5  # measured runs per history size (medians)
DAY = pd.Timedelta("1D")


def rchar() -> int:
    """Bytes this process has read so far (any file, page cache or not)."""
    with open("/proc/self/io") as fh:
        return int(next(line for line in fh if line.startswith("rchar:")).split()[1])


def hour_recording(belt: int, start: pd.Timestamp, path: Path) -> Path:
    """One hour of one belt: a 5-minute burst at 20 Hz, M, f random, T fixed."""
    spec = {"name": f"b{belt}", "start": start.isoformat().replace("+00:00", "Z"), "duration": "1h", "seed": 7 + belt,
            "recording": {"sample_rate_hz": 20.0, "message": "packed", "dtype": "float32", "block_s": 1.0,
                          "compression": "zstd", "chunk_kib": 64, "temperature_every_s": 30.0},
            "logging": {"mode": "bursts", "every": "1h", "burst": "5min"},
            "belts": [{"belt_id": f"belt-{belt:02d}", "noise": {"tension_N": 15.0, "displacement_mm": 0.002},
                       "schedule": {"amplitude_mm": {"random": [0.75, 1.5]}, "frequency_Hz": {"random": [0.04, 0.12]},
                                    "offset_mm": 1.9, "temperature_C": 20.0}}]}
    write_scenario(Scenario.from_mapping(spec), path)
    path.with_suffix(".truth.parquet").unlink(missing_ok=True)
    return path


class Phases:
    """Wraps an engine: time and bytes read of its tasks (to leave the bookkeeping)."""

    def __init__(self, inner):
        self.inner, self.seconds, self.cpu, self.bytes = inner, 0.0, 0.0, 0

    def map(self, func, *iterables, progress=None):
        t, c, b = time.perf_counter(), time.process_time(), rchar()
        out = self.inner.map(func, *iterables, progress=progress)
        self.seconds += time.perf_counter() - t
        self.cpu += time.process_time() - c
        self.bytes += rchar() - b
        return out

    def close(self):
        self.inner.close()


def measured_run(spec_path: Path) -> dict:
    """One job run with its commit timed (``begin`` to the end of ``commit``) and its bookkeeping measured."""
    from pipelines.engines import LocalEngine

    commit = {}
    begin, publish = ResultsStore.begin, StagedRun.commit

    def timed_begin(self, *a, **k):
        commit.setdefault("start", (time.perf_counter(), time.process_time()))
        return begin(self, *a, **k)

    def timed_commit(self, *a, **k):
        out = publish(self, *a, **k)
        commit.setdefault("end", (time.perf_counter(), time.process_time()))
        return out

    ResultsStore.begin, StagedRun.commit = timed_begin, timed_commit
    plans = []
    select = job_module.select_new_files

    def spy(*a, **k):
        out = select(*a, **k)
        plans.append(out.plan)
        return out

    job_module.select_new_files = spy
    try:
        engine = Phases(LocalEngine())
        spec = load_job_spec(spec_path)
        t, c, b = time.perf_counter(), time.process_time(), rchar()
        report = job_module.run_job(spec, engine=engine, progress=False)
        wall, cpu, read = time.perf_counter() - t, time.process_time() - c, rchar() - b
    finally:
        ResultsStore.begin, StagedRun.commit = begin, publish
        job_module.select_new_files = select
    return {"processed": len(report.processed), "commit_s": commit["end"][0] - commit["start"][0],
            "commit_cpu_s": commit["end"][1] - commit["start"][1], "bookkeeping_s": wall - engine.seconds,
            "bookkeeping_cpu_s": cpu - engine.cpu, "bytes": read - engine.bytes, "days_read": len(plans[0].days_read)}


class Template:
    """A real run's rows per belt and hour (windows, rejects, bins, the belt's state), to tile."""

    def __init__(self, store: ResultsStore):
        self.windows = {b: g.drop(columns="belt_id").reset_index(drop=True) for b, g in store.read("windows").groupby("belt_id")}
        self.rejects = {b: g.drop(columns="belt_id").reset_index(drop=True) for b, g in store.read("rejects").groupby("belt_id")}
        self.bins = {b: g.drop(columns="belt_id").iloc[:1].reset_index(drop=True) for b, g in store.bins().groupby("belt_id")}
        self.belts = store.belts()
        self.start = min(f["t_start"].min() for f in self.windows.values()).floor("1h")

    def rows(self, kind: str, belt: str, hours) -> pd.DataFrame:
        """The belt's rows of one hour, repeated at each start of ``hours``."""
        base = getattr(self, kind).get(belt)
        if base is None:
            return pd.DataFrame()
        columns = ["bin_start", "t_first", "t_last"] if kind == "bins" else ["t_start", "t_end"]
        frames = []
        for h in hours:
            shift = h - self.start
            frames.append(base.assign(**{c: base[c] + shift for c in columns}))
        return pd.concat(frames, ignore_index=True)


def fill_history(root: Path, inputs: Path, n_files: int, template: Template, end: pd.Timestamp) -> None:
    """Commit the bookkeeping of ``n_files`` hourly inputs of 20 belts, one commit per day ending before ``end``."""
    store = ResultsStore(root)
    belts = sorted(template.windows)
    days = -(-n_files // (len(belts) * PER_DAY))
    made = 0
    with store.lock("fill"):
        for d in range(days):
            day = end - (days - d) * DAY
            listing, records = [], []
            run = store.begin()
            for b in belts:
                folder = inputs / b
                folder.mkdir(parents=True, exist_ok=True)
                hours = [day + pd.Timedelta(hours=h) for h in range(PER_DAY)][: max(0, min(PER_DAY, n_files - made))]
                if not hours:
                    break
                made += len(hours)
                key = f"fill-{b}-{day:%Y%m%d}"
                parts = run.write_parts("windows", b, template.rows("windows", b, hours), key)
                parts += run.write_parts("rejects", b, template.rows("rejects", b, hours), key)
                run.append_log("bins", b, template.rows("bins", b, hours))
                run.put_json(f"_belts/{b}.json", template.belts[b])
                for h in hours:
                    path = folder / f"{h:%Y%m%dT%H}.mcap"
                    path.touch()
                    mtime = int((h + pd.Timedelta(minutes=59)).value)
                    os.utime(path, ns=(mtime, mtime))
                    f = InputFile(str(path.resolve()), 0, mtime)
                    listing.append(f)
                    records.append(FileRecord(f.path, key, 0, mtime, "e3b0c442", parts=tuple(parts), windows=20))
            plan = LedgerPlan(tuple(listing), (), tuple(listing), (), (listing[0].day,), {listing[0].day: ()},
                              _summary(store))
            stage_ledger(run, store.snapshot(), plan, records)
            run.commit()
            store.compact(24, candidates=run.partitions)


def _summary(store: ResultsStore) -> dict:
    from monitor.store.ledger import read_summary

    return read_summary(store.snapshot())


def job_spec(root: Path, inputs: Path) -> Path:
    spec = root / "job.toml"
    spec.write_text(f'[job]\nname = "bench"\ninputs = ["{inputs}"]\nstore = "store"\n[compaction]\nparts = 0\n')
    return spec


def bench_history(tmp: Path, sizes, now: pd.Timestamp) -> list[dict]:
    """(a): real runs of 20 new files each (one hour later each time) after N processed files."""
    rec = tmp / "recordings"
    batches = [[hour_recording(b, now - pd.Timedelta(hours=REPEAT + 2 - k), rec / str(k) / f"belt-{b:02d}.mcap")
                for b in range(BELTS)] for k in range(1 + REPEAT)]
    scratch = tmp / "template"
    (scratch / "in").mkdir(parents=True)
    for p in batches[0]:
        shutil.copy(p, scratch / "in" / p.name)
    job_module.run_job(load_job_spec(job_spec(scratch, scratch / "in")), progress=False)
    template = Template(ResultsStore(scratch / "store"))
    rows = []
    for n in sizes:
        root = tmp / f"history-{n}"
        inputs = root / "in"
        started = time.perf_counter()
        fill_history(root / "store", inputs / "history", n, template, now.floor("1D"))
        filled = time.perf_counter() - started
        spec = job_spec(root, inputs)
        measured = []
        for batch, files in enumerate(batches):  # the first run makes the belts' states real; the others are measured
            for p in files:
                shutil.copy(p, inputs / f"{p.stem}-{batch}.mcap")
            measured.append(measured_run(spec))
        assert all(m["processed"] == BELTS for m in measured)
        result = {k: float(np.median([m[k] for m in measured[1:]]))
                  for k in ("commit_s", "commit_cpu_s", "bookkeeping_s", "bookkeeping_cpu_s", "bytes")}
        result.update(n=n, fill_s=filled, files=sum(1 for _ in inputs.rglob("*.mcap")),
                      days_read=max(m["days_read"] for m in measured[1:]))
        rows.append(result)
        shutil.rmtree(root)
    return rows


def fill_year(root: Path, template: Template, belts: list[str], days: int, hours_per_part: int,
              end: pd.Timestamp) -> None:
    """``days`` of each belt ending before ``end``, a part file per ``hours_per_part`` hours (1: the job's
    layout with hourly files), one commit per part period (at most a day)."""
    store = ResultsStore(root)
    step = pd.Timedelta(hours=hours_per_part)
    hours = [end - days * DAY + pd.Timedelta(hours=h) for h in range(days * PER_DAY)]
    per_commit = max(1, PER_DAY // hours_per_part)
    with store.lock("fill"):
        for c in range(0, len(hours), per_commit * hours_per_part):
            run = store.begin()
            for i, b in enumerate(belts):
                tb = sorted(template.windows)[i % len(template.windows)]
                span = hours[c:c + per_commit * hours_per_part]
                for k in range(0, len(span), hours_per_part):
                    hs = span[k:k + hours_per_part]
                    key = f"{b}-{hs[0]:%Y%m%dT%H}"
                    run.write_parts("windows", b, template.rows("windows", tb, hs), key)
                    run.write_parts("rejects", b, template.rows("rejects", tb, hs), key)
                run.append_log("bins", b, template.rows("bins", tb, span))
                run.put_json(f"_belts/{b}.json", dict(template.belts[tb], last_data=(span[-1] + step).isoformat()))
            run.commit()


def timed(func, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t)
    return best


def store_files(root: Path) -> tuple[int, int]:
    """Data files in the store, and the most any belt-month (of one kind) holds."""
    total, most = 0, 0
    for kind in ("windows", "rejects", "bins"):
        for month in (root / kind).glob("belt_id=*/month=*"):
            n = len(partition_files(root, str(month.relative_to(root))))
            total, most = total + n, max(most, n)
    return total, most


def bench_readers(tmp: Path, template: Template, days: int, end: pd.Timestamp) -> list[tuple]:
    """(b) and (c)."""
    from pipelines.fleet import belt_report, fleet_status

    out = []
    one = tmp / "one-belt"
    t = time.perf_counter()
    fill_year(one, template, ["belt-00"], days, 1, end)
    out.append(("one belt, hourly parts", "fill", f"{time.perf_counter() - t:.1f} s", ""))
    before = store_files(one)
    out.append(("one belt, hourly parts", "status", f"{timed(lambda: fleet_status(one)):.3f} s",
                f"{before[0]} files, <= {before[1]} per belt-month"))
    store = ResultsStore(one)
    t = time.perf_counter()
    with store.lock():
        report = store.compact()
    after = store_files(one)
    out.append(("one belt, hourly parts", "compact", f"{time.perf_counter() - t:.1f} s",
                f"{report.files_before} files into {report.files_after}; {after[0]} files, <= {after[1]} per belt-month"))
    out.append(("one belt, compacted", "status", f"{timed(lambda: fleet_status(one)):.3f} s", ""))
    fleet = tmp / "fleet"
    belts = [f"belt-{b:02d}" for b in range(BELTS)]
    t = time.perf_counter()
    fill_year(fleet, template, belts, days, 7 * PER_DAY, end)  # a part a week: fewer to write, as many to merge
    store = ResultsStore(fleet)
    with store.lock():
        report = store.compact()
    after = store_files(fleet)
    out.append((f"{BELTS} belts, compacted", "fill + compact", f"{time.perf_counter() - t:.1f} s",
                f"{report.files_before} files into {report.files_after}; <= {after[1]} per belt-month"))
    out.append((f"{BELTS} belts, compacted", "status", f"{timed(lambda: fleet_status(fleet)):.3f} s", ""))
    since = (end - 30 * DAY).strftime("%Y-%m-%d")
    report_s = timed(lambda: belt_report(fleet, "belt-00", since=since, out=tmp / "report.html"))
    out.append((f"{BELTS} belts, compacted", "report --since 30 d", f"{report_s:.3f} s", ""))
    shutil.rmtree(one)
    shutil.rmtree(fleet)
    return out


def bench_fleet(tmp: Path, n_belts: int, duration: str) -> list[tuple]:
    """(d): as bench_jobs, on 20 belts."""
    from benchmarks.bench_jobs import TimedEngine, belt_day
    from pipelines.engines import DaskEngine, LocalEngine

    inputs = tmp / "fleet-in"
    for b in range(n_belts):
        write_scenario(Scenario.from_mapping(belt_day(b, duration)), inputs / f"belt-{b:02d}.mcap")
    for p in inputs.glob("*.truth.parquet"):
        p.unlink()
    rows, reference = [], None
    for label, make in (("local", LocalEngine), ("dask, 1 worker", lambda: DaskEngine(workers=1)),
                        ("dask, 2 workers", lambda: DaskEngine(workers=2))):
        root = tmp / label.replace(" ", "").replace(",", "-")
        root.mkdir()
        engine = TimedEngine(make())
        t = time.perf_counter()
        report = job_module.run_job(load_job_spec(job_spec(root, inputs)), engine=engine, progress=False)
        wall = time.perf_counter() - t
        engine.close()
        windows = ResultsStore(root / "store").read("windows")
        reference = windows if reference is None else reference
        pd.testing.assert_frame_equal(reference, windows)
        rows.append((label, wall, engine.map_s, engine.detect_s, wall - engine.map_s - engine.detect_s, report.windows))
    return rows


def bench_empty_belts(tmp: Path, n_belts: int) -> float:
    """(e): one job run of one new file (one belt, 20 minutes) with ``n_belts`` more belts in the spec, all
    with learned baselines in one fleet baseline file and none with data; wall seconds."""
    import json

    from tests.helpers import BASELINE_B1, scenario

    root = tmp / f"empty-{n_belts}"
    (root / "in").mkdir(parents=True)
    write_scenario(scenario(), root / "in" / "a.mcap")
    doc = json.loads(BASELINE_B1.read_text())
    ids = ["b1"] + [f"e{i:03d}" for i in range(n_belts)]
    doc["belts"] = {b: doc["belts"]["b1"] for b in ids}
    (root / "fleet.json").write_text(json.dumps(doc))
    spec = root / "job.toml"
    spec.write_text(f'[job]\nname = "e"\ninputs = ["{root / "in"}"]\nstore = "store"\n'
                    + "".join(f'[belts.{b}]\nbaseline = "fleet.json"\n' for b in ids))
    t = time.perf_counter()
    job_module.run_job(load_job_spec(spec), progress=False)
    return time.perf_counter() - t


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tmp", type=Path, default=None, help="where the temporary stores go")
    ap.add_argument("--history-only", action="store_true", help="only (a)")
    ap.add_argument("--empty-belts", type=int, nargs="+", metavar="N",
                    help="only (e): a job run with N belts in the spec that have no data (one run per N)")
    args = ap.parse_args(argv)
    if args.empty_belts:
        with tempfile.TemporaryDirectory(prefix="bench-store-", dir=args.tmp) as tmp:
            print("(e) belts in the spec without data: one run of one new file (one belt, 20 min)")
            for n in args.empty_belts:
                print(f"{n:>5} belts without data: {bench_empty_belts(Path(tmp), n):6.2f} s")
        return
    sizes = (10, 1_000, 10_000) if args.quick else (10, 1_000, 100_000)
    days, fleet = (31, (4, "2h")) if args.quick else (365, (BELTS, "1d"))
    now = pd.Timestamp.now(tz="UTC").floor("1h")
    with tempfile.TemporaryDirectory(prefix="bench-store-", dir=args.tmp) as tmp:
        tmp = Path(tmp)
        print(f"(a) per-run bookkeeping against history: {BELTS} belts, hourly files; runs of {BELTS} new files, "
              f"median of {REPEAT} after a first ({os.cpu_count()} cores)")
        rows = bench_history(tmp, sizes, now)
        print("commit: begin to published head; bookkeeping: the run less its engine tasks; wall and CPU seconds")
        print(f"{'processed files':>16}{'input files':>13}{'fill s':>8}{'commit s':>10}{'CPU s':>7}"
              f"{'bookkeeping s':>15}{'CPU s':>7}{'kB read':>9}{'days read':>11}")
        for r in rows:
            print(f"{r['n']:>16,}{r['files']:>13,}{r['fill_s']:>8.1f}{r['commit_s']:>10.3f}{r['commit_cpu_s']:>7.3f}"
                  f"{r['bookkeeping_s']:>15.3f}{r['bookkeeping_cpu_s']:>7.3f}{r['bytes'] / 1e3:>9.1f}{r['days_read']:>11}")
        a, b = rows[1], rows[-1]
        print(f"from {a['n']:,} to {b['n']:,} files: commit time x{b['commit_s'] / a['commit_s']:.2f} "
              f"(CPU x{b['commit_cpu_s'] / a['commit_cpu_s']:.2f}), bytes read x{b['bytes'] / a['bytes']:.2f} "
              "(target within 20 %)")
        if args.history_only:
            return
        template = Template(ResultsStore(tmp / "template" / "store"))
        print(f"\n(b, c) readers and compaction: {days} days per belt")
        print(f"{'store':<26}{'what':<22}{'figure':>10}  detail")
        for store, what, figure, detail in bench_readers(tmp, template, days, now.floor("1D")):
            print(f"{store:<26}{what:<22}{figure:>10}  {detail}")
        print(f"\n(d) fleet throughput: {fleet[0]} belts x {fleet[1]} (10 Hz continuous), one job run")
        rows = bench_fleet(tmp, *fleet)
        base = rows[0][1]
        print("files: identification, one task per file; detect: one task per belt; rest: listing, commit, in this process")
        print(f"{'engine':<17}{'wall s':>8}{'speed-up':>10}{'files s':>9}{'detect s':>10}{'rest s':>8}{'windows':>9}")
        for label, wall, files_s, detect_s, rest_s, windows in rows:
            print(f"{label:<17}{wall:>8.1f}{base / wall:>10.2f}{files_s:>9.1f}{detect_s:>10.1f}{rest_s:>8.1f}{windows:>9}")
        print("stores identical across engines: yes")


if __name__ == "__main__":
    main()
