"""The discovery workflow on recordings with hidden effects (the truth from the generator).

Each effect of the contract is hidden (not told to the workflow) at a small magnitude in
moderate noise and at a larger one in high noise; the workflow must name exactly that effect
and shrink the held-out gap by at least half. Clean recordings, at every noise level, must
name nothing; two hidden effects must both be found. The full grid (three magnitudes, three
noise levels, more pairs) is the benchmark ``benchmarks/bench_discovery.py``.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.datasets.discovery import TYPICAL_MAGNITUDES, simulate_recording
from monitor.discovery import EFFECT_NAMES, Discovery, Run, TimeSeriesRecord
from monitor.physics.laws import CombinedLaw
from monitor.reports.discovery import discovery_json

CONTRACT_KEYS = {"effects", "gap_before", "gap_after", "gap_metric", "steps"}


@pytest.mark.parametrize("noise_N, seed", [(5.0, 31), (15.0, 32), (30.0, 33)])
def test_clean_recording_names_nothing(noise_N, seed):
    result = Discovery().fit(simulate_recording(noise_N=noise_N, seed=seed).record)
    assert result.effects == ()
    assert result.steps == ()
    # nothing is left to explain. The gap squared estimates the systematic mean square with
    # standard deviation about s^2 sqrt(2 n_low) / n (n_low ~ n/10 low-band coefficients of
    # n = 6570 samples: 0.0055 s^2); 4 of them allow gap < sqrt(0.022) s = 0.15 s
    assert result.gap_before < 0.15 * noise_N


CASES = [(name, 0, 15.0) for name in EFFECT_NAMES] + [(name, 2, 30.0) for name in EFFECT_NAMES]


@pytest.mark.parametrize("effect, level, noise_N", CASES, ids=[f"{e}-m{lv}-n{n:g}" for e, lv, n in CASES])
def test_hidden_effect_is_named_and_the_gap_shrinks(effect, level, noise_N):
    case = simulate_recording({effect: TYPICAL_MAGNITUDES[effect][level]}, noise_N=noise_N, seed=100 + 10 * level + len(effect))
    result = Discovery().fit(case.record)
    assert result.effects == (effect,)
    assert result.gap_after <= 0.5 * result.gap_before
    step = result.steps[0]
    assert step.comparison.significant and step.gap_after < step.gap_before


def test_recovered_skew_matches_the_truth_within_its_standard_error():
    case = simulate_recording({"channel_time_skew": 0.04}, noise_N=15.0, seed=7)
    result = Discovery().fit(case.record)
    assert result.effects == ("channel_time_skew",)
    skew = next(p for p in result.steps[0].parameters if p["name"] == "skew_s")
    assert abs(skew["value"] - case.truth["skew_s"]) < 4 * skew["standard_error"]


@pytest.mark.parametrize("pair", [("coulomb_friction", "channel_time_skew"), ("frequency_dependence", "cyclic_softening"),
                                  ("temperature_dependence", "sensor_offset_drift")])
def test_two_hidden_effects_are_both_found(pair):
    """In the extensions' own forms: a power-law softening (the physical form) beside a spread of
    relaxation times leaves a tail no extension holds, which others then take (the benchmark
    measures the physical forms)."""
    hidden = {name: TYPICAL_MAGNITUDES[name][1] for name in pair}
    result = Discovery().fit(simulate_recording(hidden, noise_N=15.0, seed=41, forms="extension").record)
    assert set(result.effects) == set(pair)
    assert result.gap_after <= 0.5 * result.gap_before


def test_result_json_has_the_contract_keys_and_is_immutable():
    result = Discovery().fit(simulate_recording({"coulomb_friction": 20.0}, noise_N=15.0, seed=9).record)
    data = json.loads(discovery_json(result))
    assert CONTRACT_KEYS <= set(data)
    assert data["effects"] == ["coulomb_friction"]
    assert data["gap_metric"]["unit"] == "N"
    step = data["steps"][0]
    assert step["effect"] == "coulomb_friction"
    friction = next(p for p in step["parameters"] if p["name"] == "friction_N")
    # 20 N hidden; its standard error from the fit (about 0.3 N at 15 N noise and 6500 samples)
    assert abs(friction["value"] - 20.0) < 4 * friction["standard_error"] + 0.5
    assert {"test", "statistic", "p_value", "relative_reduction", "candidates"} <= set(step["evidence"])
    with pytest.raises(AttributeError):
        result.effects = ()


def test_starting_from_a_law_explains_data_of_that_law_and_finds_what_is_added():
    law = CombinedLaw.from_paper()
    clean = Discovery(law=law).fit(simulate_recording(noise_N=15.0, seed=21, law=law).record)
    assert clean.effects == ()
    assert clean.base == "standard linear solid from the baseline law"
    with_friction = Discovery(law=law).fit(simulate_recording({"coulomb_friction": 12.0}, noise_N=15.0, seed=21, law=law).record)
    assert with_friction.effects == ("coulomb_friction",)


def test_a_single_long_run_is_cut_into_held_out_time_blocks():
    from monitor.datasets.discovery import RunPlan

    programme = (RunPlan(0.08, 1.2, 20.0, cycles=16),)
    case = simulate_recording({"coulomb_friction": 20.0}, noise_N=10.0, seed=5, programme=programme)
    result = Discovery().fit(case.record)
    assert len(result.groups) == 4
    assert result.effects == ("coulomb_friction",)
    assert "temperature_dependence" in result.not_applicable and "frequency_dependence" in result.not_applicable
    assert np.isfinite(result.gap_after)
    assert "time blocks of the recording's single run" in result.gap_metric["definition"]


def test_temperature_varying_within_runs_is_found():
    """A measured temperature is never constant: +-0.5 degC ramps in every run (three runs'
    means then sit exactly at the reference temperature)."""
    case = simulate_recording({"temperature_dependence": TYPICAL_MAGNITUDES["temperature_dependence"][0]},
                              noise_N=15.0, seed=3)
    runs = tuple(Run(r.run_id, r.t_s, r.displacement_mm, r.force_N, r.temperature_C + np.linspace(-0.5, 0.5, r.n_samples))
                 for r in case.record.runs)
    result = Discovery().fit(TimeSeriesRecord(runs, case.record.belt))
    assert result.effects == ("temperature_dependence",)
    assert result.gap_after <= 0.5 * result.gap_before
