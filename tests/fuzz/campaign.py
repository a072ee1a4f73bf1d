"""The fuzz campaign: hundreds of mutants through the real command line, counted by outcome.

Run it with ``make fuzz`` or::

    python -m tests.fuzz.campaign [--n 640] [--seed 20240301] [--jobs 2] [--keep DIR] [--family NAME ...]

Each mutant (:mod:`tests.fuzz.mutants`) is written to a temporary directory, run by
``belt-monitor`` in a subprocess (:func:`tests.fuzz.oracle.run`: timeout, memory limit, peak
memory measured) and judged (:func:`tests.fuzz.oracle.judge`). The counts by outcome are
printed: exit status, loss reported, time, peak memory, per family; then every violation with
its mutant's name and what it damaged. A mutant that breaks a property is kept under
``--keep`` (default ``reports/fuzz-failures/``) with its command line, to reproduce it. The exit status
is 1 when any mutant broke a property.

:class:`Campaign` is also what the fast subset of the test suite (``tests/fuzz/test_fuzz.py``)
runs.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tests.fuzz import mutants as mut
from tests.fuzz.oracle import MAX_RSS_BYTES, TIMEOUT_S, Outcome, Reference, close_spawners, judge, run

DEFAULT_SEED = 20240301
DEFAULT_N = 640


@dataclass
class Result:
    """One mutant's run and verdict."""

    spec: mut.Spec
    mutant: mut.Mutant
    outcome: Outcome
    violations: list
    argv: list


class Campaign:
    """Mutants run in a work directory, the intact recordings' replays made once."""

    def __init__(self, work: Path, keep: Path | None = None):
        self.work = Path(work)
        self.keep = keep
        self._references: dict[str, Reference] = {}
        self._lock = threading.Lock()

    def reference(self, source: str) -> Reference:
        with self._lock:
            if source not in self._references:
                directory = self.work / f"intact-{source}"
                directory.mkdir(parents=True, exist_ok=True)
                blob = mut.recording(source)
                (directory / "intact.mcap").write_bytes(blob)
                out = directory / "out"
                outcome = run(["replay", str(directory / "intact.mcap"), "--out", str(out), "--quiet"], out, directory)
                self._references[source] = Reference.of(outcome)
            return self._references[source]

    def run_one(self, spec: mut.Spec) -> Result:
        mutant = mut.build(spec)
        reference = self.reference(spec.source) if mutant.command == "replay" else None
        directory = Path(tempfile.mkdtemp(prefix=f"{spec.name}-", dir=self.work))
        argv, out = mut.write(mutant, directory)
        outcome = run(argv, out if mutant.command == "replay" else None, directory)
        violations = judge(mutant, outcome, reference)
        if violations and self.keep is not None:
            self._keep(spec, mutant, argv, violations, directory)
        shutil.rmtree(directory, ignore_errors=True)
        return Result(spec, mutant, outcome, violations, argv)

    def _keep(self, spec, mutant, argv, violations, directory: Path) -> None:
        target = self.keep / spec.name
        target.mkdir(parents=True, exist_ok=True)
        for name in mutant.files:
            shutil.copy(directory / name, target / name)
        shown = [a.replace(str(directory), str(target)) for a in argv]
        (target / "README.txt").write_text(
            f"{mutant.what}\nexpect: {mutant.expect}\n\nbelt-monitor {' '.join(shown)}\n\n" + "\n".join(violations) + "\n")

    def run_all(self, specs: list[mut.Spec], jobs: int = 2, progress=None) -> list[Result]:
        results = []
        with ThreadPoolExecutor(max_workers=max(jobs, 1)) as pool:
            for result in pool.map(self.run_one, specs):
                results.append(result)
                if progress is not None:
                    progress(result)
        return results


_TIMES = (2, 5, 10, 30, 60)
_MEMORY = (200, 300, 400, 600)


def _bucket(seconds: float) -> int:
    """The index of the first of :data:`_TIMES` above ``seconds``."""
    return next((i for i, limit in enumerate(_TIMES) if seconds < limit), len(_TIMES))


def _memory(rss: int) -> int:
    return next((i for i, limit in enumerate(_MEMORY) if rss < limit * 2**20), len(_MEMORY))


def _bucket_name(i: int, limits: tuple, unit: str) -> str:
    return f"< {limits[i]} {unit}" if i < len(limits) else f">= {limits[-1]} {unit}"


def report(results: list[Result], elapsed: float) -> str:
    """The counts by outcome, and the violations."""
    lines = [f"{len(results)} mutants in {elapsed:.0f} s (timeout {TIMEOUT_S:.0f} s, memory {MAX_RSS_BYTES >> 20} MB)"]

    def table(title, counter):
        lines.append(f"{title}: " + ", ".join(f"{k}: {v}" for k, v in sorted(counter.items(), key=lambda kv: str(kv[0]))))

    table("exit status", Counter("killed" if r.outcome.status is None else r.outcome.status for r in results))
    replays = [r for r in results if r.mutant.command == "replay" and r.outcome.status == 0]
    table("replays with exit 0, loss reported", Counter("yes" if r.outcome.loss_reported else "no" for r in replays))
    times = Counter(_bucket(r.outcome.seconds) for r in results)
    lines.append("time: " + ", ".join(f"{_bucket_name(i, _TIMES, 's')}: {n}" for i, n in sorted(times.items())))
    memory = Counter(_memory(r.outcome.peak_rss) for r in results)
    lines.append("peak memory: " + ", ".join(f"{_bucket_name(i, _MEMORY, 'MB')}: {n}" for i, n in sorted(memory.items())))
    table("expectation", Counter(r.mutant.expect for r in results))
    worst = max(results, key=lambda r: r.outcome.peak_rss)
    slowest = max(results, key=lambda r: r.outcome.seconds)
    lines.append(f"largest peak memory {worst.outcome.peak_rss / 2**20:.0f} MB ({worst.spec.name}: {worst.mutant.what}); "
                 f"slowest {slowest.outcome.seconds:.1f} s ({slowest.spec.name})")
    lines.append("per family (mutants, exit 0/2/3, loss reported of exit 0, violations):")
    families = defaultdict(list)
    for r in results:
        families[r.spec.family].append(r)
    for family in sorted(families):
        rs = families[family]
        status = Counter(r.outcome.status for r in rs)
        ok = [r for r in rs if r.outcome.status == 0]
        lost = sum(r.outcome.loss_reported for r in ok) if rs[0].mutant.command == "replay" else "-"
        lines.append(f"  {family:16s} {len(rs):4d}   {status.get(0, 0):3d}/{status.get(2, 0):3d}/{status.get(3, 0):3d}   "
                     f"{lost!s:>4}   {sum(bool(r.violations) for r in rs)}")
    bad = [r for r in results if r.violations]
    lines.append(f"violations: {len(bad)}")
    for r in bad:
        lines.append(f"  {r.spec.name} ({r.mutant.what}): {'; '.join(r.violations)}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.fuzz.campaign", description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=DEFAULT_N, help=f"mutants (default {DEFAULT_N})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--jobs", type=int, default=2, help="mutants run at once (default 2)")
    parser.add_argument("--keep", type=Path, default=Path("reports/fuzz-failures"),
                        help="where failing mutants are kept (default reports/fuzz-failures)")
    parser.add_argument("--family", action="append", help="only these families (repeatable)")
    parser.add_argument("--mutant", action="append", metavar="FAMILY-SOURCE-SEED",
                        help="run these mutants only (names as printed; repeatable)")
    args = parser.parse_args(argv)
    families = {k: v for k, v in mut.FAMILIES.items() if not args.family or k in args.family}
    if args.mutant:
        specs = [mut.Spec(*name.rsplit("-", 2)[:2], int(name.rsplit("-", 1)[1])) for name in args.mutant]
    else:
        specs = mut.plan(args.seed, args.n, families)
    started = time.monotonic()
    done = [0]

    def progress(result: Result) -> None:
        done[0] += 1
        if result.violations:
            print(f"[{done[0]}/{len(specs)}] VIOLATION {result.spec.name}: {'; '.join(result.violations)}", flush=True)
        elif done[0] % 50 == 0:
            print(f"[{done[0]}/{len(specs)}] {time.monotonic() - started:.0f} s", flush=True)

    with tempfile.TemporaryDirectory(prefix="belt-fuzz-") as work:
        campaign = Campaign(Path(work), args.keep)
        try:
            results = campaign.run_all(specs, args.jobs, progress)
        finally:
            close_spawners()
    print(report(results, time.monotonic() - started))
    return 1 if any(r.violations for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
