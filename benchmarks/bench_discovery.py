"""Benchmark of the discovery workflow on seeded synthetic data with hidden effects.

Recordings (the main suite): every effect of the contract at three magnitudes
(:data:`monitor.datasets.discovery.TYPICAL_MAGNITUDES`) and three force-noise levels, clean
recordings at every noise level, and pairs of effects at once. Sweeps (a second, smaller
suite): the four effects a sweep can show, at three magnitudes and two noise levels, and
clean sweeps; every sweep has an amplitude column (three amplitudes), so that
``amplitude_dependence`` can be falsely named in any of them.

The effects are generated in their physical forms (:data:`~monitor.datasets.discovery.RECORDING_FORMS`),
which differ from the candidate extensions' except where noted in :data:`IN_FAMILY`; the rate
of correct naming is printed for the two groups apart.

Prints, per suite: the confusion table of named against hidden effects, the rate of correct
naming (the named set equals the hidden set), false discoveries (cases naming an effect that
was not hidden; on clean data separately), and for the cases with a hidden effect the median
held-out gap shrink ``1 - gap_after / gap_before`` (``gap_after`` is clipped at zero when the
noise-corrected mean square is negative), the same shrink unclipped (``gap_after`` taken as
``sign(ms) sqrt(|ms|)``) and the median ``gap_after / noise``. Targets: at least
95 % correct, no false discovery on clean data, median shrink at least 80 %.

Run: ``python -m benchmarks.bench_discovery [--quick] [--jobs N]``.
"""
from __future__ import annotations

import argparse
import itertools
import time
from collections import Counter

import numpy as np

from benchmarks.parallel import map_cases
from monitor.datasets import (
    SWEEP_TYPICAL_MAGNITUDES,
    TYPICAL_MAGNITUDES,
    simulate_recording,
    simulate_sweep,
)
from monitor.discovery import EFFECT_NAMES, Discovery

NOISE_N = (5.0, 15.0, 30.0)
SWEEP_NOISE = (0.005, 0.02)
SWEEP_AMPLITUDES_MM = (0.75, 1.1, 1.5)
#: Effects generated in a form the candidate extension contains exactly, by suite.
IN_FAMILY = {
    # the effect is a delay; three amplitude levels: the extension's quadratic factor passes
    # through any three values of the Kraus-type factor
    "time": ("channel_time_skew", "amplitude_dependence"),
    # the effect is a delay
    "sweep": ("channel_time_skew",),
}
PAIRS = (
    ("temperature_dependence", "coulomb_friction"),
    ("amplitude_dependence", "channel_time_skew"),
    ("frequency_dependence", "cyclic_softening"),
    ("stiffening_nonlinearity", "sensor_offset_drift"),
    ("coulomb_friction", "channel_time_skew"),
    ("temperature_dependence", "frequency_dependence"),
    ("amplitude_dependence", "stiffening_nonlinearity"),
    ("cyclic_softening", "sensor_offset_drift"),
    ("frequency_dependence", "channel_time_skew"),
    ("temperature_dependence", "sensor_offset_drift"),
    ("coulomb_friction", "cyclic_softening"),
    ("amplitude_dependence", "frequency_dependence"),
)


def recording_cases(quick: bool) -> list[dict]:
    """The seeded recording cases: ``{"domain", "hidden", "noise", "seed"}``."""
    levels = (1,) if quick else (0, 1, 2)
    noises = (15.0,) if quick else NOISE_N
    cases, seed = [], 1000
    for effect, level, noise in itertools.product(EFFECT_NAMES, levels, noises):
        cases.append({"domain": "time", "hidden": {effect: TYPICAL_MAGNITUDES[effect][level]}, "noise": noise, "seed": seed})
        seed += 1
    for noise, rep in itertools.product(noises, range(2 if quick else 6)):
        cases.append({"domain": "time", "hidden": {}, "noise": noise, "seed": seed})
        seed += 1
    for a, b in PAIRS[: 4 if quick else None]:
        cases.append({"domain": "time", "hidden": {a: TYPICAL_MAGNITUDES[a][1], b: TYPICAL_MAGNITUDES[b][1]},
                      "noise": 15.0, "seed": seed})
        seed += 1
    return cases


def sweep_cases(quick: bool) -> list[dict]:
    """The seeded sweep cases."""
    levels = (1,) if quick else (0, 1, 2)
    cases, seed = [], 5000
    for effect, level, noise in itertools.product(SWEEP_TYPICAL_MAGNITUDES, levels, SWEEP_NOISE[: 1 if quick else None]):
        cases.append({"domain": "sweep", "hidden": {effect: SWEEP_TYPICAL_MAGNITUDES[effect][level]}, "noise": noise,
                      "seed": seed})
        seed += 1
    for noise, rep in itertools.product(SWEEP_NOISE, range(1 if quick else 3)):
        cases.append({"domain": "sweep", "hidden": {}, "noise": noise, "seed": seed})
        seed += 1
    return cases


def run_case(case: dict) -> dict:
    """Generate one case, run the workflow, return what it named, the gaps and the noise level.

    The noise level is the workflow's estimate for a recording (N) and the generated relative
    noise for a sweep (whose gap includes the noise).
    """
    start, start_cpu = time.perf_counter(), time.process_time()
    if case["domain"] == "time":
        data = simulate_recording(case["hidden"], noise_N=case["noise"], seed=case["seed"]).record
    else:
        data = simulate_sweep(case["hidden"], relative_noise=case["noise"], seed=case["seed"],
                              amplitudes_mm=SWEEP_AMPLITUDES_MM).record
    result = Discovery().fit(data)
    noise = float(np.median(list(result.noise.values()))) if case["domain"] == "time" else case["noise"]
    return {**case, "found": list(result.effects), "gap_before": result.gap_before, "gap_after": result.gap_after,
            "mean_square_after": result.mean_square_after, "noise_level": noise,
            "seconds": time.perf_counter() - start, "cpu_seconds": time.process_time() - start_cpu}


def confusion_table(results: list[dict], names) -> str:
    """Hidden effects (rows) against what was named (columns).

    A hidden effect that was named counts on the diagonal, one that was not in the ``(none)``
    column; a name that was not hidden counts in its column on the row of each hidden effect
    of the case (on the ``(none)`` row for clean data, whose ``(none)`` cell counts clean cases
    that named nothing).
    """
    confusion = Counter()
    for r in results:
        hidden, found = set(r["hidden"]), set(r["found"])
        for h in hidden:
            confusion[h, h if h in found else "(none)"] += 1
        for f in found - hidden:
            for h in hidden or {"(none)"}:
                confusion[h, f] += 1
        if not hidden and not found:
            confusion["(none)", "(none)"] += 1
    rows = list(names) + ["(none)"]
    cols = list(names) + ["(none)"]
    width = max(len(n) for n in rows) + 1
    lines = ["hidden \\ named".ljust(width) + " ".join(f"{c[:8]:>8}" for c in cols)]
    for h in rows:
        if any(confusion[h, c] for c in cols):
            lines.append(h.ljust(width) + " ".join(f"{confusion[h, c]:>8}" for c in cols))
    return "\n".join(lines)


def _rate(results) -> str:
    ok = [set(r["found"]) == set(r["hidden"]) for r in results]
    return f"{sum(ok)}/{len(ok)} = {100 * np.mean(ok):.1f} %" if ok else "-"


def summarise(title: str, results: list[dict], names, unit: str | None) -> None:
    """Print the confusion table and the figures of one suite (``unit`` of its noise levels,
    ``None`` for a summary over suites, which prints no per-noise table)."""
    print(f"\n== {title}: {len(results)} cases ==")
    print(confusion_table(results, names))
    correct = [set(r["found"]) == set(r["hidden"]) for r in results]
    false = [bool(set(r["found"]) - set(r["hidden"])) for r in results]
    clean = [r for r in results if not r["hidden"]]
    clean_false = sum(bool(r["found"]) for r in clean)
    print(f"correct naming        : {sum(correct)}/{len(results)} = {100 * np.mean(correct):.1f} %  (target >= 95 %)")
    singles = [r for r in results if len(r["hidden"]) == 1]
    in_family = [r for r in singles if next(iter(r["hidden"])) in IN_FAMILY[r["domain"]]]
    out_family = [r for r in singles if next(iter(r["hidden"])) not in IN_FAMILY[r["domain"]]]
    print(f"  single effects in the extension's own form : {_rate(in_family)}")
    print(f"  single effects in a form of their own      : {_rate(out_family)}")
    print(f"  pairs                                      : {_rate([r for r in results if len(r['hidden']) == 2])}")
    print(f"  clean                                      : {_rate(clean)}")
    print(f"false discoveries     : {sum(false)} case(s) name an effect that was not hidden")
    print(f"false on clean data   : {clean_false}/{len(clean)}  (target 0)")
    hidden = [r for r in results if r["hidden"] and r["gap_before"] > 0]
    if hidden:
        shrink = [1 - r["gap_after"] / r["gap_before"] for r in hidden]
        signed = [1 - np.sign(r["mean_square_after"]) * np.sqrt(abs(r["mean_square_after"])) / r["gap_before"]
                  for r in hidden]
        clipped = sum(r["mean_square_after"] < 0 for r in hidden)
        print(f"held-out gap shrink   : median {100 * np.median(shrink):.1f} %, minimum {100 * np.min(shrink):.1f} %  "
              f"(target median >= 80 %; {clipped}/{len(hidden)} gaps after clipped at 0)")
        print(f"  unclipped           : median {100 * np.median(signed):.1f} %, minimum {100 * np.min(signed):.1f} %")
        if unit is not None:
            ratio = [r["gap_after"] / r["noise_level"] for r in hidden]
            print(f"  gap after / noise   : median {np.median(ratio):.3f}, maximum {np.max(ratio):.3f}")
    print(f"time per case         : median {np.median([r['seconds'] for r in results]):.1f} s, "
          f"max {np.max([r['seconds'] for r in results]):.1f} s; CPU {sum(r['cpu_seconds'] for r in results):.0f} s "
          f"in all (median {np.median([r['cpu_seconds'] for r in results]):.2f} s)")
    if singles and unit is not None:
        noises = sorted({r["noise"] for r in singles})
        print(f"correct, single effects, by magnitude (small, medium, large) and noise ({unit}) "
              + ", ".join(f"{n:g}" for n in noises))
        for name in names:
            cells = []
            for noise in noises:
                rs = sorted((r for r in singles if name in r["hidden"] and r["noise"] == noise),
                            key=lambda r: r["hidden"][name])
                cells.append("".join("+" if set(r["found"]) == {name} else "-" for r in rs))
            print(f"  {name:<24} " + "  ".join(f"{c:<3}" for c in cells))
    wrong = [r for r, ok in zip(results, correct) if not ok]
    for r in wrong:
        print(f"  miss: hidden {r['hidden']} noise {r['noise']} seed {r['seed']} -> named {r['found']}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one magnitude and noise level per effect")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--suite", choices=("all", "time", "sweep"), default="all")
    args = parser.parse_args(argv)
    cases = []
    if args.suite in ("all", "time"):
        cases += recording_cases(args.quick)
    if args.suite in ("all", "sweep"):
        cases += sweep_cases(args.quick)
    start = time.perf_counter()
    results = map_cases(run_case, cases, args.jobs)
    wall = time.perf_counter() - start
    time_results = [r for r in results if r["domain"] == "time"]
    sweep_results = [r for r in results if r["domain"] == "sweep"]
    if time_results:
        summarise("recordings", time_results, EFFECT_NAMES, "force noise, N")
    if sweep_results:
        summarise("sweeps", sweep_results, SWEEP_TYPICAL_MAGNITUDES, "relative noise")
    if time_results and sweep_results:
        summarise("all cases", results, EFFECT_NAMES, None)
    print(f"\nwall time {wall:.0f} s with {args.jobs} process(es), {len(results)} cases, "
          f"CPU {sum(r['cpu_seconds'] for r in results):.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
