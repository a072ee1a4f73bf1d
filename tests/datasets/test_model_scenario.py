"""Scenarios simulated by a discovered model (``simulate --model``).

A model without effects is its standard linear solid: a scenario simulated by it and the same
scenario with that rubber given as constants must hold the same samples (the same noise, the
forces to the simulators' interpolation error, far below a millinewton) and the same truth,
apart from the two columns that name the model.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import write_scenario
from monitor.datasets.discovery import simulate_recording, simulate_sweep
from monitor.discovery import Discovery
from monitor.discovery.viscoelastic import sls_from_branches
from monitor.errors import ConfigError, InputDataError
from monitor.iotools.discovery import load_mcap
from tests.helpers import scenario

OVERRIDES = {
    "duration": "40min",
    "recording": {"sample_rate_hz": 10.0, "dtype": "float64"},
    "logging": {"mode": "bursts", "every": "10min", "burst": "4min"},
    "belts": {"b1": {"schedule": {"amplitude_mm": {"cycle": [0.8, 1.2, 1.5]}, "frequency_Hz": {"cycle": [0.05, 0.1, 0.2]},
                                  "temperature_C": 20.0}}},
}


@pytest.fixture(scope="module")
def base_model():
    result = Discovery().fit(simulate_recording(noise_N=15.0, seed=31).record)
    assert result.effects == ()
    return result.model


def test_a_model_without_effects_simulates_as_its_standard_linear_solid(tmp_path, base_model):
    c = base_model.values
    rubber = sls_from_branches(c["relaxed_MPa"], c["branch_MPa"], c["relaxation_time_s"])
    constants = {"E_m1_MPa": rubber.E_m1_MPa, "E_m2_MPa": rubber.E_m2_MPa, "eta_m_MPa_s": rubber.eta_m_MPa_s}
    sc = scenario({**OVERRIDES, "belts": {"b1": {**OVERRIDES["belts"]["b1"], "rubber": constants}}})
    plain = write_scenario(sc, tmp_path / "plain.mcap")
    modelled = write_scenario(sc.with_model(base_model, "model.json"), tmp_path / "model.mcap")
    a, b = load_mcap(plain[0]), load_mcap(modelled[0])
    assert len(a.runs) == len(b.runs) == 4
    for ra, rb in zip(a.runs, b.runs):
        np.testing.assert_array_equal(ra.displacement_mm, rb.displacement_mm)
        # the simulator is driven by the exact velocity, the model by its samples' cubic spline (as
        # discovery drives it): the spline's slope errs by about (w h)^3 w M / 24, some 1e-6 N of
        # the cords' damping force inside a run, and most at the two ends of its not-a-knot
        # conditions (0.013 N at 0.2 Hz, 10 Hz); the noise is 15 N
        inside = slice(3, -3)
        np.testing.assert_allclose(rb.force_N[inside], ra.force_N[inside], rtol=0, atol=1e-3)
        np.testing.assert_allclose(rb.force_N, ra.force_N, rtol=0, atol=0.05)
    ta, tb = pd.read_parquet(plain[1]), pd.read_parquet(modelled[1])
    assert list(tb.columns) == list(ta.columns) + ["model", "model_effects"]
    assert tb["model"].eq("model.json").all() and tb["model_effects"].eq("").all()
    for column in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta"):
        np.testing.assert_allclose(tb[column], ta[column], rtol=1e-9, err_msg=column)
    pd.testing.assert_frame_equal(tb[ta.columns].drop(columns=["E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa",
                                                               "storage_MPa", "loss_MPa", "tan_delta",
                                                               "law_extrapolated"]),
                                  ta.drop(columns=["E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s", "relaxed_MPa", "storage_MPa",
                                                   "loss_MPa", "tan_delta", "law_extrapolated"]))
    # the model was fitted on 0.04-0.16 Hz and 0.75-1.5 mm: the bursts at 0.2 Hz lie outside
    assert tb.loc[tb["frequency_Hz"] == 0.2, "law_extrapolated"].all()
    assert not tb.loc[tb["frequency_Hz"] == 0.1, "law_extrapolated"].any()


def test_a_model_is_refused_where_it_cannot_simulate(base_model):
    sweep_model = Discovery().fit(simulate_sweep(relative_noise=0.005, seed=1).record).model
    with pytest.raises(InputDataError, match="describes a sweep"):
        scenario(OVERRIDES).with_model(sweep_model)
    with pytest.raises(ConfigError, match="bursts"):
        scenario({**OVERRIDES, "logging": {"mode": "continuous"}}).with_model(base_model)
    with pytest.raises(ConfigError, match="holds no degumming"):
        scenario({**OVERRIDES, "belts": {"b1": {"degumming": {"onset": "1min", "rate_per_day": 0.1}}}}).with_model(base_model)
