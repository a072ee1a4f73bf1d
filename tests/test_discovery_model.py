"""The parts of the discovery workflow: relaxation branches, model extensions, fitting, evidence.

Tolerances: noise-free checks compare exact computations (the simulator integrates the
branch exactly between samples of a Hermite-interpolated motion: errors of the strain at most
``(w h)^4 / 384`` of its amplitude). Noisy checks use the standard errors of the fits or the
spread of the noise estimate.
"""
from __future__ import annotations

import numpy as np
import pytest

from monitor.discovery.effects import (
    LIBRARY, ChannelTimeSkew, CyclicSoftening, FrequencyDependence, StiffeningNonlinearity, TemperatureDependence,
)
from monitor.discovery.evidence import MIN_RELATIVE_REDUCTION, compare, noise_level, time_gap
from monitor.discovery.fitting import Nonlinear, minimise, solve_linear
from monitor.discovery.sweep import FittedSweepBase, SweepModel, SweepProblem, fit_sweep_model, pairwise_shifts
from monitor.discovery.synthetic import simulate_recording, simulate_sweep
from monitor.discovery.timedomain import FittedBase, TimeModel, TimeProblem, fit_time_model, parameter_table
from monitor.discovery.viscoelastic import branches_from_sls, maxwell_modulus, maxwell_stress, sls_from_branches
from monitor.model import ST1600_GEOMETRY, SECTION4_RUBBER, Belt
from monitor.simulate import SimulationState, simulate_force


def test_maxwell_branch_matches_its_complex_modulus_and_rebuilds_the_sls():
    t = np.arange(0, 300, 0.05)
    omega = 2 * np.pi * 0.1
    x = 1.9 + 1.4 * np.sin(omega * t)
    v = 1.4 * omega * np.cos(omega * t)
    q0, delta, tau = branches_from_sls(SECTION4_RUBBER)
    m = maxwell_stress(t, x, v, tau, ST1600_GEOMETRY)
    steady = t > 20 * tau  # the start-up transient has decayed by exp(-20)
    expected = (maxwell_modulus(omega, tau) * 1.4 / 1000 * np.exp(1j * omega * t)).imag
    # cubic Hermite interpolation of a sinusoid errs by at most (w h)^4 / 384 = 2.5e-9 of it
    bound = (omega * 0.05) ** 4 / 384
    assert np.max(np.abs(m[steady] - expected[steady])) < 4 * bound * np.max(np.abs(expected))
    belt = Belt(rubber=SECTION4_RUBBER)
    sls = simulate_force(belt, t, x, v, initial_state=SimulationState.relaxed(belt, x[0])).rubber_stress_MPa
    assert np.max(np.abs(q0 * x / 1000 + delta * m - sls)) < 1e-12
    rebuilt = sls_from_branches(q0, delta, tau)
    assert rebuilt.E_m2_MPa == pytest.approx(SECTION4_RUBBER.E_m2_MPa, rel=1e-12)


def test_solve_linear_keeps_bounds_and_minimise_finds_a_known_minimum():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(50, 2))
    y = X @ np.array([-1.0, 2.0])
    unbounded = solve_linear(X, y)
    np.testing.assert_allclose(unbounded.coefficients, [-1.0, 2.0], atol=1e-12)
    bounded = solve_linear(X, y, np.array([0.0, 0.0]))
    assert bounded.coefficients[0] == pytest.approx(0.0, abs=1e-12)
    t = np.linspace(0, 10, 200)
    data = np.exp(-t / 3.0)
    theta = minimise(lambda th: np.exp(-t / th["tau"]) - data, (Nonlinear("tau", 1.0, 0.01, 100.0, log=True, grid=(0.1, 1, 10)),))
    assert theta["tau"] == pytest.approx(3.0, rel=1e-6)


def test_base_fit_on_clean_data_recovers_the_rubber_with_its_standard_errors():
    case = simulate_recording(noise_N=15.0, seed=3)
    problem = TimeProblem(case.record)
    fit = fit_time_model(problem, TimeModel(FittedBase()), range(len(problem.runs)))
    noise = {r.index: 15.0 for r in problem.runs}
    table = {p["name"]: p for p in parameter_table(problem, fit, noise)}
    q0, delta, tau = branches_from_sls(SECTION4_RUBBER)
    for name, truth in (("relaxed_MPa", q0), ("branch_MPa", delta), ("relaxation_time_s", tau)):
        # 4 standard errors: a 6e-5 chance per parameter under the fit's own covariance
        assert abs(table[name]["value"] - truth) < 4 * table[name]["standard_error"], name


@pytest.mark.parametrize("effect, magnitude", [
    (ChannelTimeSkew(), 0.05), (FrequencyDependence(), 0.4), (CyclicSoftening(), 0.1),
    (TemperatureDependence(), 0.01), (StiffeningNonlinearity(), 0.03),
])
def test_each_extension_explains_noise_free_data_of_its_effect(effect, magnitude):
    """Fitted on noise-free data with the effect, the extended model leaves almost nothing."""
    case = simulate_recording({effect.name: magnitude}, noise_N=0.0, seed=4, displacement_noise_mm=0.0)
    problem = TimeProblem(case.record)
    runs = range(len(problem.runs))
    base = fit_time_model(problem, TimeModel(FittedBase()), runs)
    extended = fit_time_model(problem, TimeModel(FittedBase(), (effect,)), runs, start=base.theta)
    before = np.concatenate([base.residual(problem, r) for r in problem.runs])
    after = np.concatenate([extended.residual(problem, r) for r in problem.runs])
    # the temperature extension is a quadratic in T for an exponential law: 1e-3 of the effect
    assert np.sqrt(np.mean(after**2)) < 2e-3 * np.sqrt(np.mean(before**2))
    if effect.name == "channel_time_skew":
        assert extended.theta["skew_s"] == pytest.approx(case.truth["skew_s"], rel=1e-4)


def test_every_effect_reports_a_reason_when_the_data_cannot_show_it():
    sweep = SweepProblem(simulate_sweep(seed=1).record)
    reasons = {e.name: e.sweep_applicable(sweep) for e in LIBRARY}
    assert reasons["amplitude_dependence"] == "the sweep has no amplitude column"
    assert reasons["temperature_dependence"] is None and reasons["frequency_dependence"] is None
    assert all(isinstance(reasons[n], str) for n in ("coulomb_friction", "cyclic_softening", "sensor_offset_drift"))


def test_noise_level_and_gap_of_pure_noise():
    rng = np.random.default_rng(7)
    n, fs, f = 4000, 10.0, 0.1
    residuals = {k: rng.normal(0, 15.0, n) for k in range(3)}
    level = noise_level(list(residuals.values()), [f] * 3, [fs] * 3)
    # median of 9600 chi-square(1) coefficients: relative sd of s about 1.2/sqrt(9600) = 1.2 %
    assert level == pytest.approx(15.0, rel=0.05)
    noise = dict.fromkeys(residuals, level)
    gap = time_gap(residuals, dict.fromkeys(range(3), f), dict.fromkeys(range(3), fs), noise)
    # low band: 800 coefficients per run, the noise power subtracted with its estimate
    assert gap.gap < 0.4 * 15.0
    assert gap.raw_rms == pytest.approx(15.0, rel=0.05)


def test_z_test_is_at_most_standard_normal_on_noise_and_large_on_a_real_effect():
    rng = np.random.default_rng(11)
    n = 3000
    signal = 3.0 * np.sin(np.linspace(0, 60, n))
    z_null, z_real = [], []
    for _ in range(200):
        noise = rng.normal(0, 1.0, n)
        spurious = 0.05 * rng.normal(size=n)  # an extension's change fitted elsewhere
        before, after = {0: noise}, {0: noise - spurious}
        gb = time_gap(before, {0: 0.1}, {0: 10.0}, {0: 1.0})
        ga = time_gap(after, {0: 0.1}, {0: 10.0}, {0: 1.0})
        z_null.append(compare(before, after, {0: 1.0}, gb, ga).statistic)
        before, after = {0: noise + signal}, {0: noise}
        z_real.append(compare(before, after, {0: 1.0}, time_gap(before, {0: 0.1}, {0: 10.0}, {0: 1.0}), ga))
    z_null = np.array(z_null)
    # mean -|e|/(2 s) = -0.05 sqrt(n)/2 = -1.37, unit variance
    assert abs(z_null.mean() + 0.05 * np.sqrt(n) / 2) < 4 / np.sqrt(200)
    assert 0.7 < z_null.std() < 1.3
    assert all(c.significant for c in z_real)
    assert all(c.relative_reduction > MIN_RELATIVE_REDUCTION for c in z_real)


def test_sweep_base_fit_and_pairwise_shifts_recover_the_truth():
    clean = simulate_sweep(relative_noise=0.0, seed=2)
    problem = SweepProblem(clean.record)
    fit = fit_sweep_model(problem, SweepModel(FittedSweepBase()), problem.all_points)
    assert fit.theta["relaxation_time_s"] == pytest.approx(SECTION4_RUBBER.relaxation_time_s, rel=1e-6)
    r = fit.relative_residual(problem, problem.all_points)
    assert np.max(np.abs(r)) < 1e-8

    shifted = simulate_sweep({"temperature_dependence": 4.0}, relative_noise=0.0, seed=2,
                             frequencies_Hz=tuple(np.geomspace(0.01, 1.0, 21)))
    temps, shifts = pairwise_shifts(shifted.record, np.arange(len(shifted.record)))
    wlf = -4.0 * (temps - 20.0) / (100.0 + temps - 20.0)
    # grid step 0.02 decade per pair, linear interpolation on 0.1-decade spacing: 0.02 per pair
    np.testing.assert_allclose(shifts, wlf - wlf[0], atol=0.02 * len(temps))


def test_prony_spectrum_fits_three_relaxation_times_to_the_noise():
    case = simulate_sweep({"frequency_dependence": 0.3}, relative_noise=0.0, seed=5)
    problem = SweepProblem(case.record)
    fit = fit_sweep_model(problem, SweepModel(FittedSweepBase(), (FrequencyDependence(),)), problem.all_points)
    r = fit.relative_residual(problem, problem.all_points)
    # four branches per decade leave ripples well below 1 %
    assert np.sqrt(np.mean(r**2)) < 0.005
