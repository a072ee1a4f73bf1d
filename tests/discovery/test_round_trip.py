"""A discovered model in the loop: simulated, rediscovered, continued and closed.

* Round trip: data simulated from a model holding an effect, discovered from the base model,
  name that effect, and the refitted parameters agree with the model's within their standard
  errors (a few seeds through the whole workflow; a campaign of seeds through its final refit,
  where the 95 % intervals must cover the truth 90-98 % of the time and the mean z of every
  parameter must stay within 3/sqrt(seeds) of zero).
* Continuation: with two effects hidden, one discovery limited to one effect and a second one
  started from its model find both, and end with the held-out gap of a single discovery.
* Closure: data simulated from a model, discovered starting from that model, name nothing.

The campaign over hundreds of seeds and every effect is ``benchmarks/bench_discovery_model.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from monitor.datasets.discovery import TYPICAL_MAGNITUDES, simulate_recording
from monitor.discovery import Discovery
from monitor.discovery.capture import time_model_of
from monitor.discovery.effects import effect_by_name
from monitor.discovery.evidence import GapEstimate, band_limit_Hz, noise_level
from monitor.discovery.runs import TimeProblem
from monitor.discovery.timedomain import FittedBase, TimeFit, TimeModel, fit_time_model, parameter_estimates

NOISE_N = 15.0


@pytest.fixture(scope="module")
def truths() -> dict:
    """Discovered models of one effect each, from data in the extension's own form."""
    out = {}
    for name, seed in (("temperature_dependence", 3), ("frequency_dependence", 4)):
        case = simulate_recording({name: TYPICAL_MAGNITUDES[name][1]}, noise_N=NOISE_N, seed=seed, forms="extension")
        result = Discovery().fit(case.record)
        assert result.effects == (name,)
        out[name] = result.model
    return out


def _refit(record, effect_name: str, start: dict):
    """The workflow's final refit of the base and one effect: fit, noise level, estimates."""
    problem = TimeProblem(record)
    model = TimeModel(FittedBase(), (effect_by_name(effect_name),))
    runs = tuple(range(len(problem.runs)))
    fit = fit_time_model(problem, model, runs, start=start)
    fit = TimeFit(model.with_initial_states(problem, fit.theta), fit.theta, fit.coefficients, runs)
    noise = noise_level([fit.residual(problem, r) for r in problem.runs], [r.frequency_Hz for r in problem.runs],
                        [r.sample_rate_Hz for r in problem.runs])
    estimates = parameter_estimates(problem, fit, {i: noise for i in runs})
    return problem, fit, noise, estimates


@pytest.mark.parametrize("name", ["temperature_dependence", "frequency_dependence"])
def test_data_of_a_model_name_its_effect_and_give_back_its_parameters(truths, name):
    truth = truths[name]
    for seed in (201, 202):
        data = simulate_recording(model=truth, noise_N=NOISE_N, seed=seed)
        result = Discovery().fit(data.record)
        assert result.effects == (name,)
        found = result.model
        assert set(found.names) == set(truth.names)
        z = {p.name: (p.value - truth.parameter(p.name).value) / p.standard_error for p in found.parameters}
        # each |z| < 3 has probability 0.997 under the model's own covariance
        assert max(abs(v) for v in z.values()) < 3, z


@pytest.mark.parametrize("name", ["temperature_dependence", "frequency_dependence"])
def test_standard_errors_of_the_refit_cover_the_truth(truths, name):
    """40 seeds through the final refit: 95 % intervals of every parameter and of the predicted
    force (at 20 instants of one run) cover the model's values."""
    truth = truths[name]
    seeds = 40
    z_params, z_force = [], []
    for seed in range(seeds):
        data = simulate_recording(model=truth, noise_N=NOISE_N, seed=1000 + seed)
        problem, fit, noise, estimates = _refit(data.record, name, truth.theta)
        se = np.sqrt(np.diag(estimates.covariance))
        z_params.append([(v - truth.parameter(n).value) / s for n, v, s in zip(estimates.names, estimates.values, se)])
        fitted = time_model_of(problem, fit, estimates, noise, GapEstimate(0.0, 0.0), problem.gap_metric, "seed")
        run = data.record.runs[4]
        picks = np.linspace(0, run.n_samples - 1, 20).astype(int)
        predicted = fitted.predict_force(run.t_s, run.displacement_mm, run.temperature_C, uncertainty=True)
        exact = truth.predict_force(run.t_s, run.displacement_mm, run.temperature_C).force_N
        z_force.append(((predicted.force_N - exact) / predicted.force_se_N)[picks])
    z_params, z_force = np.array(z_params), np.array(z_force)
    coverage = np.mean(np.abs(z_params) < 1.96)
    # 40 seeds x 5-6 parameters: binomial sd of the coverage about 1.5 %, seeds correlated within
    assert 0.90 <= coverage <= 0.98, coverage
    assert np.all(np.abs(z_params.mean(axis=0)) < 3 / np.sqrt(seeds)), z_params.mean(axis=0)
    assert 0.90 <= np.mean(np.abs(z_force) < 1.96) <= 0.98


def _gap_sd_mean_square(record, noise_N: float) -> float:
    """Standard deviation of a held-out gap's square under noise alone: s^2 sqrt(2 n_low) / n
    (``n_low`` low-band coefficients of ``n`` samples, docs of monitor.discovery.evidence)."""
    problem = TimeProblem(record)
    n_low = sum(int(np.floor(2 * r.n_samples * band_limit_Hz(r.frequency_Hz, r.sample_rate_Hz) / r.sample_rate_Hz)) + 1
                for r in problem.runs)
    n = sum(r.n_samples for r in problem.runs)
    return noise_N**2 * np.sqrt(2 * n_low) / n


def test_a_discovery_continued_from_its_model_finds_the_other_effect_and_the_same_gap():
    pair = ("coulomb_friction", "channel_time_skew")
    hidden = {name: TYPICAL_MAGNITUDES[name][1] for name in pair}
    record = simulate_recording(hidden, noise_N=NOISE_N, seed=41, forms="extension").record
    single = Discovery().fit(record)
    assert set(single.effects) == set(pair)
    first = Discovery(max_effects=1).fit(record)
    assert len(first.effects) == 1 and first.effects[0] in pair
    second = Discovery(start=first.model).fit(record)
    assert second.effects == tuple(e for e in pair if e not in first.effects)
    assert second.model.effects == first.effects + second.effects
    assert "coulomb_friction" not in second.not_applicable and all(
        c.name not in first.effects for c in second.steps[0].candidates)
    sd = _gap_sd_mean_square(record, NOISE_N)
    # the model started from is the first discovery's final one: the same held-out gap
    assert abs(second.mean_square_before - first.mean_square_after) < sd
    # and the final model is the single discovery's: its held-out gap within the noise of a gap
    assert abs(second.mean_square_after - single.mean_square_after) < sd


def test_data_of_a_model_discovered_from_that_model_name_nothing(truths):
    truth = truths["frequency_dependence"]
    for seed in (301, 302):
        data = simulate_recording(model=truth, noise_N=NOISE_N, seed=seed)
        result = Discovery(start=truth).fit(data.record)
        assert result.effects == ()
        assert result.model.effects == truth.effects
        assert result.started_from is truth and result.base.startswith("discovered model")
