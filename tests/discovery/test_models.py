"""The parts of the discovery workflow: relaxation branches, model extensions, fitting, evidence.

Tolerances: noise-free checks compare exact computations (the simulator integrates the
branch exactly between samples of a Hermite-interpolated motion: errors of the strain at most
``(w h)^4 / 384`` of its amplitude). Noisy checks use the standard errors of the fits or the
spread of the noise estimate.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from monitor.datasets.discovery import simulate_recording, simulate_sweep
from monitor.discovery.data import Run, TimeSeriesRecord
from monitor.discovery.diagnostics import time_signature
from monitor.discovery.effects import (
    LIBRARY,
    ChannelTimeSkew,
    CyclicSoftening,
    Effect,
    FrequencyDependence,
    StiffeningNonlinearity,
    TemperatureDependence,
)
from monitor.discovery.evidence import MIN_RELATIVE_REDUCTION, compare, noise_level, time_gap
from monitor.discovery.fitting import Nonlinear, minimise, solve_linear, standard_error_rows
from monitor.discovery.sweep import FittedSweepBase, SweepModel, SweepProblem, fit_sweep_model, pairwise_shifts
from monitor.discovery.timedomain import FittedBase, TimeModel, TimeProblem, fit_time_model, parameter_table
from monitor.discovery.viscoelastic import (
    branches_from_sls,
    maxwell_modulus,
    maxwell_stress,
    sls_from_branches,
    sls_rows,
)
from monitor.physics.model import SECTION4_RUBBER, ST1600_GEOMETRY, Belt
from monitor.physics.simulate import SimulationState, simulate_force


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
    """Fitted on noise-free data with the effect in the extension's own form, the extended model
    leaves almost nothing."""
    case = simulate_recording({effect.name: magnitude}, noise_N=0.0, seed=4, displacement_noise_mm=0.0, forms="extension")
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
    # trimmed mean of m = 3 x 3199 high-band coefficients: relative sd of s 0.76 % (300 seeded
    # repeats; 1/sqrt(2 m) = 0.72 % for the plain mean); 4 of them: 3 %
    rel_sd = 0.0076
    assert level == pytest.approx(15.0, rel=4 * rel_sd)
    noise = dict.fromkeys(residuals, level)
    gap = time_gap(residuals, dict.fromkeys(range(3), f), dict.fromkeys(range(3), fs), noise)
    # gap^2 = (sum of n_low squared low-band coefficients - n_low s_est^2) / n, n_low = 3 x 801:
    # sd (in s^2) of sqrt(2 n_low + (2 n_low rel_sd)^2) / n = 0.0065; 4 of them allow |gap^2| <
    # 0.026 s^2, gap < 0.16 s (300 repeats: largest 0.134 s)
    n_low, n_all = 3 * 801, 3 * n
    sd_ms = np.sqrt(2 * n_low + (2 * n_low * rel_sd) ** 2) / n_all
    assert abs(gap.mean_square) < 4 * sd_ms * 15.0**2
    assert gap.gap < np.sqrt(4 * sd_ms) * 15.0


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
        gaps = [time_gap(r, {0: 0.1}, {0: 10.0}, {0: 1.0}) for r in (before, after)]
        z_real.append(compare(before, after, {0: 1.0}, *gaps))
    z_null = np.array(z_null)
    # mean -|e|/(2 s) = -0.05 sqrt(n)/2 = -1.37, unit variance: the mean of 200 within 4/sqrt(200),
    # their sd within 4 sd of a sample sd, 4/sqrt(2 x 199) = 0.2
    assert abs(z_null.mean() + 0.05 * np.sqrt(n) / 2) < 4 / np.sqrt(200)
    assert abs(z_null.std() - 1.0) < 4 / np.sqrt(2 * 199)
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


def test_every_run_starts_relaxed_whatever_the_runs_before_and_its_sample_rate():
    """Each run's branch is its own simulation from rest, for a branch slower than any run too.

    The runs' sample rates, ``(n - 1)/(t_end - t_0)``, differ in the last bits (10 Hz and
    9.999999999999986 Hz); that must not string runs together.
    """
    problem = TimeProblem(simulate_recording(noise_N=15.0, seed=3).record)
    for tau in (0.5, 40.0):  # with and without an initial-state column in every run
        for run in problem.runs:
            alone = maxwell_stress(run.t_s, run.displacement_mm, run.velocity_mm_s, tau, problem.geometry)
            # the same computation on the same samples: equal to rounding
            np.testing.assert_allclose(problem.maxwell(run, tau, 0.0), alone, rtol=0, atol=1e-12 * np.abs(alone).max())


def test_time_blocks_of_a_single_run_continue_one_another():
    from monitor.datasets.discovery import RunPlan

    case = simulate_recording(noise_N=10.0, seed=5, programme=(RunPlan(0.08, 1.2, 20.0, cycles=16),))
    problem = TimeProblem(case.record)
    assert len(problem.runs) == 4
    run = case.record.runs[0]
    velocity = CubicSpline(run.t_s, run.displacement_mm)(run.t_s, 1)
    for tau in (2.0, 20.0):
        whole = maxwell_stress(run.t_s, run.displacement_mm, velocity, tau, problem.geometry)
        blocks = np.concatenate([problem.maxwell(b, tau, 0.0) for b in problem.runs])
        np.testing.assert_allclose(blocks, whole, rtol=0, atol=1e-12 * np.abs(whole).max())


def _hold(run_id, t0, n, rng, force_N=3300.0, amplitude_mm=0.0, frequency_Hz=0.1):
    """A run held at 1.9 mm (or cycled by ``amplitude_mm``) with 1 um and 15 N sensor noise, at 10 Hz."""
    t = t0 + np.arange(n) / 10.0
    x = 1.9 + amplitude_mm * np.sin(2 * np.pi * frequency_Hz * t) + rng.normal(0, 0.001, n)
    return Run(run_id, t, x, force_N + rng.normal(0, 15.0, n), np.full(n, 20.0))


def test_a_held_run_with_sensor_noise_is_left_out_and_a_small_cycle_is_kept():
    case = simulate_recording(noise_N=15.0, seed=3)
    rng = np.random.default_rng(0)
    hold = _hold("hold", 2e4, 400, rng)
    small = _hold("small", 3e4, 400, rng, amplitude_mm=0.02)  # 0.02 mm: 280 standard errors
    problem = TimeProblem(TimeSeriesRecord(case.record.runs + (hold, small), case.record.belt))
    assert list(problem.rejected) == ["hold"] and "no load cycle" in problem.rejected["hold"]
    kept = {r.run_id: r for r in problem.runs}
    assert "small" in kept and kept["small"].frequency_Hz == pytest.approx(0.1, rel=1e-3)
    # the held run no longer stretches the frequency span (0.04-0.16 Hz) nor the skew limit
    assert problem.frequencies_Hz.max() / problem.frequencies_Hz.min() == pytest.approx(4.0, rel=1e-3)


def test_few_pure_noise_runs_pass_for_load_cycles():
    """The search-corrected threshold keeps about 2 % of held runs (1.5 % in 400 seeded runs)."""
    rng = np.random.default_rng(1)
    runs = tuple(_hold(f"hold{k}", 100.0 * k, 400, rng) for k in range(200))
    problem = TimeProblem(TimeSeriesRecord(runs))
    # binomial(200, 0.02): mean 4, P(more than 12) < 1e-3
    assert len(problem.runs) <= 12
    assert len(problem.rejected) == 200 - len(problem.runs)


def test_a_still_block_of_a_single_run_is_left_out_under_its_own_id():
    rng = np.random.default_rng(2)
    t = np.arange(0, 200, 0.1)
    x = 1.9 + 1.2 * np.sin(2 * np.pi * 0.08 * t) * (t < 150) + rng.normal(0, 0.001, t.size)
    problem = TimeProblem(TimeSeriesRecord((Run("run01", t, x, 2000 * x + rng.normal(0, 10, t.size)),)))
    assert [r.run_id for r in problem.runs] == ["run01#1", "run01#2", "run01#3"]
    assert list(problem.rejected) == ["run01#4"]


def test_signature_columns_stay_aligned_when_one_is_zero_in_some_runs():
    """A column that vanishes in one run (a temperature at the reference, say) keeps its place."""

    class TwoColumns(Effect):
        name = "two_columns"

        def additive_columns(self, problem, run, strain, strain_rate, theta):
            first = np.zeros(run.n_samples) if run.index == 0 else np.ones(run.n_samples)
            return [("first_N", first), ("second_N", np.cos(2 * np.pi * run.frequency_Hz * (run.t_s - run.t_s[0])))]

    problem = TimeProblem(simulate_recording(noise_N=15.0, seed=3).record)
    fit = fit_time_model(problem, TimeModel(FittedBase()), range(len(problem.runs)))
    effect = TwoColumns()
    residuals = {r.index: 3.0 * effect.additive_columns(problem, r, None, None, {})[1][1] for r in problem.runs}
    noise = dict.fromkeys(residuals, 1.0)
    total = sum(float(r @ r) for r in residuals.values())
    # the residual is exactly 3 x the second column: the score test explains all of it (F = |r|^2 / 2)
    assert time_signature(problem, fit, effect, residuals, noise) == pytest.approx(total / 2, rel=1e-9)


def test_standard_errors_widen_by_the_lack_of_fit():
    """A model that leaves more than the noise: its errors follow the residual, not the assumed noise."""
    case = simulate_recording({"coulomb_friction": 24.0}, noise_N=5.0, seed=3)
    problem = TimeProblem(case.record)
    fit = fit_time_model(problem, TimeModel(FittedBase()), range(len(problem.runs)))

    def errors(noise):
        rows = parameter_table(problem, fit, {r.index: noise for r in problem.runs})
        return np.array([row["standard_error"] for row in rows])

    # RSS/(n - p) of the base fit is about (18 N)^2: for an assumed noise of 5 N or 2.5 N the
    # errors are those of the residual level; for 100 N (above it), of the assumed noise
    np.testing.assert_allclose(errors(2.5), errors(5.0), rtol=1e-6)
    np.testing.assert_allclose(errors(100.0), 2 * errors(50.0), rtol=1e-6)
    assert np.all(errors(100.0) > errors(5.0))


def test_no_standard_linear_solid_or_no_covariance_is_a_reason_not_a_crash():
    rows = sls_rows(0.0, 250.0, 2.0)
    assert [r["name"] for r in rows] == ["E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"]
    assert all(r["value"] is None and "relaxed modulus is zero" in r["reason"] for r in rows)
    assert all("branch modulus is zero" in r["reason"] for r in sls_rows(500.0, 0.0, 2.0))
    q0, delta, tau = branches_from_sls(SECTION4_RUBBER)
    assert "relaxed modulus is zero" in FittedBase().describe({"relaxation_time_s": tau}, {"relaxed_MPa": 0.0, "branch_MPa": delta})[1]["reason"]
    rows = FittedBase().describe({"relaxation_time_s": tau}, {"relaxed_MPa": q0, "branch_MPa": delta})
    assert rows[1]["value"] == pytest.approx(SECTION4_RUBBER.E_m2_MPa, rel=1e-12)
    bad = standard_error_rows(["a", "b"], [1.0, 2.0], np.array([[np.nan, 1.0], [0.0, 1.0]]), 1.0)
    assert all(r["standard_error"] is None and r["reason"] for r in bad)
    json.dumps(rows + bad, allow_nan=False)
