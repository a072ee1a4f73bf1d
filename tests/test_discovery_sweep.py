"""The discovery workflow on sweeps: synthetic sweeps with hidden effects, and the real DMA sweep.

The real sweep (../shared/data/dma-sweep/freq_user_raw.csv, a polymer through its glass
transition, -50..100 degC, 0.1..100 Hz) cannot be described by one standard linear solid at
one temperature: the workflow must find ``temperature_dependence`` and
``frequency_dependence`` and shrink the gap on held-out temperatures.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from monitor.discovery import Discovery
from monitor.discovery.io import load_sweep_csv
from monitor.discovery.synthetic import SWEEP_TYPICAL_MAGNITUDES, simulate_sweep

DMA = Path(__file__).resolve().parents[2] / "shared" / "data" / "dma-sweep" / "freq_user_raw.csv"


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
