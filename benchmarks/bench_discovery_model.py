"""Campaigns of the discovered model in the loop: round trip, coverage and closure.

For every effect of the contract a truth model is discovered on data holding that effect in the
extension's own form (:func:`monitor.datasets.discovery.simulate_recording`, medium magnitude,
15 N of force noise); then, over seeded recordings simulated from that model
(``simulate_recording(model=...)``, 1 um of displacement noise as in every generated recording):

* **round trip**: discovery from the base model; the rate at which exactly that effect is named,
  and the z of every refitted parameter against the model's value;
* **coverage**: the workflow's final refit of the base and the effect (cheap, so many seeds):
  the fraction of 95 % intervals that cover the model's values (target 90-98 %), and the mean
  and standard deviation of z per parameter (unbiased and calibrated: mean within
  3/sqrt(seeds) of 0, sd near 1);
* **closure**: discovery started from the truth model names nothing (false discoveries).

Prints one line per effect and the totals. Run: ``python -m benchmarks.bench_discovery_model
[--quick] [--jobs N]``.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.parallel import map_cases
from monitor.datasets.discovery import TYPICAL_MAGNITUDES, simulate_recording
from monitor.discovery import EFFECT_NAMES, Discovery
from monitor.discovery.effects import effect_by_name
from monitor.discovery.evidence import noise_level
from monitor.discovery.runs import TimeProblem
from monitor.discovery.timedomain import FittedBase, TimeFit, TimeModel, fit_time_model, parameter_estimates

NOISE_N = 15.0
TRUTH_SEED = 3


def truth_model(name: str):
    case = simulate_recording({name: TYPICAL_MAGNITUDES[name][1]}, noise_N=NOISE_N, seed=TRUTH_SEED, forms="extension")
    result = Discovery().fit(case.record)
    if result.effects != (name,):
        raise RuntimeError(f"the truth of {name} could not be discovered: named {result.effects}")
    return result.model


def refit_z(truth, name: str, seed: int) -> tuple[list[str], list[float]]:
    """z of every parameter of the final refit (base and ``name``) on data of ``truth``."""
    record = simulate_recording(model=truth, noise_N=NOISE_N, seed=seed).record
    problem = TimeProblem(record)
    model = TimeModel(FittedBase(), (effect_by_name(name),))
    runs = tuple(range(len(problem.runs)))
    fit = fit_time_model(problem, model, runs, start=truth.theta)
    fit = TimeFit(model.with_initial_states(problem, fit.theta), fit.theta, fit.coefficients, runs)
    noise = noise_level([fit.residual(problem, r) for r in problem.runs], [r.frequency_Hz for r in problem.runs],
                        [r.sample_rate_Hz for r in problem.runs])
    est = parameter_estimates(problem, fit, {i: noise for i in runs})
    se = np.sqrt(np.diag(est.covariance))
    return list(est.names), [(v - truth.parameter(n).value) / s for n, v, s in zip(est.names, est.values, se)]


def campaign(args: tuple) -> dict:
    name, seeds_refit, seeds_full, seeds_closure = args
    start = time.perf_counter()
    truth = truth_model(name)
    names, zs = [], []
    for seed in range(seeds_refit):
        names, z = refit_z(truth, name, 10_000 + seed)
        zs.append(z)
    zs = np.array(zs)
    named, full_z = 0, []
    for seed in range(seeds_full):
        result = Discovery().fit(simulate_recording(model=truth, noise_N=NOISE_N, seed=20_000 + seed).record)
        named += result.effects == (name,)
        if result.effects == (name,):
            full_z += [(p.value - truth.parameter(p.name).value) / p.standard_error for p in result.model.parameters]
    false = 0
    for seed in range(seeds_closure):
        result = Discovery(start=truth).fit(simulate_recording(model=truth, noise_N=NOISE_N, seed=30_000 + seed).record)
        false += bool(result.effects)
    return {"effect": name, "parameters": names, "z": zs, "named": named, "full": seeds_full, "full_z": np.array(full_z),
            "false": false, "closure": seeds_closure, "seconds": time.perf_counter() - start}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer seeds (40 refits, 3 discoveries, 3 closures)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    args = parser.parse_args(argv)
    counts = (40, 3, 3) if args.quick else (200, 10, 10)
    tasks = [(name, *counts) for name in EFFECT_NAMES]
    start = time.perf_counter()
    results = map_cases(campaign, tasks, args.jobs)
    print(f"{counts[0]} refits, {counts[1]} discoveries from the base model and {counts[2]} from the truth per effect "
          f"(force noise {NOISE_N:g} N, 1 um displacement noise)\n")
    print(f"{'effect':<24} {'named':>6} {'|z|max':>7} {'cover95':>8}  {'largest |mean z|':<24} {'sd z':<10} {'false':>6}")
    all_z, named, full, false, closure = [], 0, 0, 0, 0
    for r in results:
        z = r["z"]
        means, sds = z.mean(axis=0), z.std(axis=0, ddof=1)
        worst = int(np.argmax(np.abs(means)))
        print(f"{r['effect']:<24} {r['named']:>3}/{r['full']:<2} {np.abs(r['full_z']).max() if r['full_z'].size else np.nan:>7.2f} "
              f"{100 * np.mean(np.abs(z) < 1.96):>7.1f}%  {means[worst]:>+6.2f} {r['parameters'][worst][:17]:<17} "
              f"{sds.min():.2f}-{sds.max():.2f}  {r['false']:>3}/{r['closure']}")
        all_z.append(z.ravel())
        named, full, false, closure = named + r["named"], full + r["full"], false + r["false"], closure + r["closure"]
    all_z = np.concatenate(all_z)
    print(f"\nnamed correctly in the round trip: {named}/{full}; coverage of the 95 % intervals over every parameter: "
          f"{100 * np.mean(np.abs(all_z) < 1.96):.1f} % (target 90-98 %); false discoveries from the truth: "
          f"{false}/{closure} (target 0)")
    print(f"bias bound per parameter: |mean z| < 3/sqrt({counts[0]}) = {3 / np.sqrt(counts[0]):.2f}")
    print(f"wall time {time.perf_counter() - start:.0f} s with {args.jobs} process(es)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
