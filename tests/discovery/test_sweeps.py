"""The discovery workflow on sweeps: synthetic sweeps with hidden effects, and the real DMA sweep.

The real sweep (fixtures/data/dma-sweep/freq_user_raw.csv, a polymer through its glass
transition, -50..100 degC, 0.1..100 Hz) cannot be described by one standard linear solid at
one temperature: the workflow must find ``temperature_dependence`` and
``frequency_dependence`` and shrink the gap on held-out temperatures.
"""
from __future__ import annotations

import numpy as np
import pytest

from monitor.datasets.discovery import SWEEP_TYPICAL_MAGNITUDES, simulate_sweep
from monitor.discovery import Discovery, SweepRecord
from monitor.discovery.sweep import LawSweepBase, SweepProblem
from monitor.iotools.discovery import load_sweep_csv
from monitor.physics.laws import CombinedLaw
from monitor.reports.discovery import report_html
from tests.helpers import DMA_SWEEP

DMA = DMA_SWEEP


@pytest.mark.parametrize("noise, seed", [(0.005, 1), (0.02, 2)])
def test_clean_sweep_names_nothing(noise, seed):
    result = Discovery().fit(simulate_sweep(relative_noise=noise, seed=seed).record)
    assert result.effects == ()
    # raw RMS relative error of a right model: the noise, plus the held-out fit's own error
    assert result.gap_before < 1.5 * noise


@pytest.mark.parametrize("effect", sorted(SWEEP_TYPICAL_MAGNITUDES))
def test_hidden_effect_in_a_sweep_is_named(effect):
    amplitudes = (0.75, 1.1, 1.5) if effect == "amplitude_dependence" else None
    case = simulate_sweep({effect: SWEEP_TYPICAL_MAGNITUDES[effect][1]}, relative_noise=0.005, seed=3,
                          amplitudes_mm=amplitudes)
    result = Discovery().fit(case.record)
    assert result.effects == (effect,)
    # the sweep's gap includes the noise (0.5 %): at these magnitudes the effect dominates it
    assert result.gap_after <= 0.5 * result.gap_before


def test_real_dma_sweep_needs_temperature_and_frequency_dependence():
    record = load_sweep_csv(DMA)
    result = Discovery().fit(record)
    assert result.domain == "sweep" and len(result.groups) == 21
    assert result.effects[:2] == ("temperature_dependence", "frequency_dependence")
    steps = {s.effect: s for s in result.steps}
    assert steps["temperature_dependence"].gap_after < steps["temperature_dependence"].gap_before
    assert steps["frequency_dependence"].gap_after < steps["frequency_dependence"].gap_before
    # one standard linear solid at one set of constants misses the moduli by tens of per cent on
    # held-out temperatures; the master curve with a relaxation spectrum by a few per cent
    assert result.gap_before > 0.5
    assert result.gap_after < 0.2 * result.gap_before


def test_a_sweep_at_two_temperatures_is_held_out_by_frequency_groups_and_says_so(tmp_path):
    record = simulate_sweep(relative_noise=0.005, seed=1, temperatures_C=(20.0, 30.0)).record
    result = Discovery().fit(record)
    assert result.effects == ()
    assert set(result.groups.values()) == {f"frequency group {k}" for k in range(1, 6)}
    metric = result.gap_metric
    assert metric["name"] == "RMS relative modulus error on held-out frequency groups"
    assert "interleaved groups of frequencies" in metric["definition"] and "temperature level out" not in metric["definition"]
    page = report_html(result, record)
    assert "Disagreement on held-out frequency groups" in page
    assert result.not_applicable["temperature_dependence"] == "fewer than three temperature levels"


def _law_sweep(law, relative_noise, seed, skew_s=0.0):
    """A sweep of the law's standard linear solid at 1.2 mm (docs/physics.md §1 moduli)."""
    rng = np.random.default_rng(seed)
    f, T = (a.ravel() for a in np.meshgrid(np.geomspace(0.02, 0.12, 8), (0.0, 10.0, 20.0, 30.0, 40.0)))
    storage, loss = _sls_moduli(law, f, T)
    modulus = (storage + 1j * loss) * np.exp(-1j * 2 * np.pi * f * skew_s)
    noise = np.exp(rng.normal(0.0, relative_noise, (2, f.size)))
    return SweepRecord(f, T, modulus.real * noise[0], modulus.imag * noise[1], np.full(f.size, 1.2))


def _sls_moduli(law, f, T):
    values = law.predict(np.full(f.size, 1.2), f, T).values
    e1, e2, eta = (np.asarray(values[k]) for k in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s"))
    p1, q0, q1 = eta / (e1 + e2), e1 * e2 / (e1 + e2), eta * e1 / (e1 + e2)
    w = 2 * np.pi * f
    return (q0 + q1 * w**2 * p1) / (1 + w**2 * p1**2), w * (q1 - q0 * p1) / (1 + w**2 * p1**2)


def test_a_law_base_predicts_the_moduli_of_its_standard_linear_solid_and_finds_what_is_added():
    law = CombinedLaw.from_paper()
    record = _law_sweep(law, 0.005, seed=6)
    problem = SweepProblem(record)
    storage, loss = _sls_moduli(law, record.frequency_Hz, record.temperature_C)
    known = LawSweepBase(law).known(problem, problem.all_points, problem.omega)
    # the same standard linear solid by the closed forms of docs/physics.md §1: equal to rounding
    np.testing.assert_allclose(known.real, storage, rtol=1e-12)
    np.testing.assert_allclose(known.imag, loss, rtol=1e-12)
    clean = Discovery(law=law).fit(record)
    assert clean.effects == () and clean.base == "standard linear solid from the baseline law"
    # the law explains its own sweep to the noise: gap about 0.5 %
    assert clean.gap_before < 1.5 * 0.005
    skewed = Discovery(law=law).fit(_law_sweep(law, 0.005, seed=6, skew_s=0.002))  # loss 8 % low
    assert skewed.effects == ("channel_time_skew",)
