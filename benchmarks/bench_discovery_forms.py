"""Benchmark of the discovery workflow on effects in forms out of the candidate library's family.

The recordings come from :func:`monitor.datasets.out_of_family.simulate_out_of_family`, an
integrator of its own that shares no formula with the library: every effect in every form of
:data:`~monitor.datasets.out_of_family.FORMS` at three magnitudes
(:data:`~monitor.datasets.out_of_family.FORM_TYPICAL_MAGNITUDES`; ``--quick``: the medium one),
force noise 15 N, clean recordings for false discoveries and, in the full run, a few pairs of
effects in such forms.

Prints a line per case (effect, form, magnitude, named effects, held-out gap before and after,
shrink ``1 - gap_after / gap_before``), a table per effect and form (``+`` named right, ``-``
missed, ``x`` a spurious extra effect, ``?`` missed and something else named; the median
shrink), and the totals over the single effects: named right (the named set equals the hidden
one), cases with a spurious extra effect, the median held-out gap shrink; then the clean and
the paired cases. Targets: named right >= 95 %, no spurious extra effect (none on clean data),
median shrink >= 85 %.

Run: ``python -m benchmarks.bench_discovery_forms [--quick] [--jobs N] [--seed S]``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.parallel import map_cases
from monitor.datasets.out_of_family import FORM_TYPICAL_MAGNITUDES, simulate_out_of_family
from monitor.discovery import Discovery

NOISE_N = 15.0
LEVELS = ("small", "medium", "large")
#: Pairs of effects in out-of-family forms (full run only).
PAIRS = (
    {"temperature_dependence": ("glass_transition", 0.16), "coulomb_friction": ("smooth_tanh", 16.0)},
    {"amplitude_dependence": ("payne_threshold", 0.12), "frequency_dependence": ("lognormal_spectrum", 0.3)},
    {"stiffening_nonlinearity": ("tension_exponential", 0.01), "sensor_offset_drift": ("warm_up", 20.0)},
    {"cyclic_softening": ("strain_travel", 0.08), "channel_time_skew": ("low_pass", 0.04)},
)


#: First seed of the cases (``--seed``): another one draws new noise, runs of the random walk,
#: step times, skew signs and spectra, a check that the figures are not those of one draw.
FIRST_SEED = 7000


def cases(quick: bool, first_seed: int = FIRST_SEED) -> list[dict]:
    """The seeded cases: ``{"hidden": {effect: (form, magnitude)}, "level", "seed"}``."""
    levels = (1,) if quick else (0, 1, 2)
    out, seed = [], first_seed
    for effect, forms in FORM_TYPICAL_MAGNITUDES.items():
        for form, magnitudes in forms.items():
            for level in levels:
                out.append({"hidden": {effect: (form, magnitudes[level])}, "level": LEVELS[level], "seed": seed})
                seed += 1
    for _ in range(2 if quick else 6):
        out.append({"hidden": {}, "level": "", "seed": seed})
        seed += 1
    for pair in () if quick else PAIRS:
        out.append({"hidden": dict(pair), "level": "medium", "seed": seed})
        seed += 1
    return out


def run_case(case: dict) -> dict:
    """Generate one case, run the workflow, return what it named and the held-out gaps."""
    start = time.perf_counter()
    data = simulate_out_of_family(case["hidden"] or None, noise_N=NOISE_N, seed=case["seed"]).record
    result = Discovery().fit(data)
    return {**case, "found": list(result.effects), "gap_before": result.gap_before, "gap_after": result.gap_after,
            "seconds": time.perf_counter() - start}


def _shrink(r: dict) -> float:
    return 1.0 - r["gap_after"] / r["gap_before"] if r["gap_before"] > 0 else float("nan")


def _mark(r: dict) -> str:
    hidden, found = set(r["hidden"]), set(r["found"])
    if found == hidden:
        return "+"
    if hidden <= found:
        return "x"
    return "-" if found <= hidden else "?"


def _label(hidden: dict) -> str:
    return " + ".join(f"{e} / {f} {m:g}" for e, (f, m) in hidden.items()) or "(clean)"


def summarise(results: list[dict]) -> None:
    """Print the case lines, the table per effect and form and the totals."""
    print(f"{'hidden (effect / form magnitude)':<58} {'named':<48} {'gap before':>10} {'after':>7} {'shrink':>7}")
    for r in results:
        shrink = f"{100 * _shrink(r):6.1f}%" if r["gap_before"] > 0 else "      -"
        print(f"{_label(r['hidden']):<58} {', '.join(r['found']) or '-':<48} {r['gap_before']:10.2f} "
              f"{r['gap_after']:7.2f} {shrink}")
    singles = [r for r in results if len(r["hidden"]) == 1]
    print(f"\n{'effect':<24} {'form':<24} {'named':<6} shrink (median)")
    for effect, forms in FORM_TYPICAL_MAGNITUDES.items():
        for form in forms:
            rs = [r for r in singles if r["hidden"].get(effect, ("",))[0] == form]
            rs.sort(key=lambda r: r["hidden"][effect][1])
            print(f"{effect:<24} {form:<24} {''.join(_mark(r) for r in rs):<6} "
                  f"{100 * np.median([_shrink(r) for r in rs]):6.1f} %")
    right = [set(r["found"]) == set(r["hidden"]) for r in singles]
    extra = [bool(set(r["found"]) - set(r["hidden"])) for r in singles]
    shrink = [_shrink(r) for r in singles]
    print(f"\nsingle effects        : {len(singles)} cases")
    print(f"named right           : {sum(right)}/{len(singles)} = {100 * np.mean(right):.1f} %  (target >= 95 %)")
    print(f"spurious extra effect : {sum(extra)} case(s)  (target 0)")
    print(f"held-out gap shrink   : median {100 * np.nanmedian(shrink):.1f} %, minimum {100 * np.nanmin(shrink):.1f} %  "
          f"(target median >= 85 %)")
    for level in LEVELS:
        rs = [r for r in singles if r["level"] == level]
        if rs:
            print(f"  {level:<7}: named right {sum(set(r['found']) == set(r['hidden']) for r in rs)}/{len(rs)}, "
                  f"median shrink {100 * np.nanmedian([_shrink(r) for r in rs]):.1f} %")
    clean = [r for r in results if not r["hidden"]]
    print(f"clean                 : {sum(bool(r['found']) for r in clean)}/{len(clean)} name an effect  (target 0)")
    pairs = [r for r in results if len(r["hidden"]) == 2]
    if pairs:
        print(f"pairs                 : named right {sum(set(r['found']) == set(r['hidden']) for r in pairs)}/{len(pairs)}, "
              f"median shrink {100 * np.nanmedian([_shrink(r) for r in pairs]):.1f} %")
    print(f"time per case         : median {np.median([r['seconds'] for r in results]):.1f} s, "
          f"max {np.max([r['seconds'] for r in results]):.1f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the medium magnitude only")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--seed", type=int, default=FIRST_SEED, help=f"first seed of the cases (default {FIRST_SEED})")
    args = parser.parse_args(argv)
    todo = cases(args.quick, args.seed)
    start = time.perf_counter()
    results = map_cases(run_case, todo, args.jobs)
    summarise(results)
    print(f"\nwall time {time.perf_counter() - start:.0f} s with {args.jobs} process(es), {len(results)} cases")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
