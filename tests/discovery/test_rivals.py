"""Each effect added is told from its nearest rival, and effects that stop earning their place are removed.

The rival is fitted in the effect's place on the same held-out data: both gaps, the difference
of their squares and its standard error. A channel skew also shows the residual's phase against
frequency before it is added, which a delay makes linear in f. After each addition the earlier
effects are re-tested: one whose removal, given the others, no longer raises the held-out gap
significantly is removed, and the path is in ``steps``.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.datasets.discovery import simulate_recording, simulate_sweep
from monitor.discovery import Discovery, effect_by_name
from monitor.discovery.domains import SweepDomain
from monitor.iotools.discovery import load_sweep_csv
from monitor.reports.discovery import discovery_json
from tests.helpers import DMA_SWEEP


@pytest.fixture(scope="module")
def dma():
    return Discovery().fit(load_sweep_csv(DMA_SWEEP))


def test_every_added_effect_carries_its_rivals_gap_and_the_difference(dma):
    data = json.loads(discovery_json(dma))
    assert [s["effect"] for s in data["steps"]] == ["temperature_dependence", "frequency_dependence", "channel_time_skew"]
    assert data["removed"] == []
    for step, s in zip(data["steps"], dma.steps):
        rival = step["evidence"]["rival"]
        assert step["action"] == "added" and rival["effect"] != step["effect"]
        assert rival["gap_effect"] == pytest.approx(step["gap_after"])
        # the difference is that of the squared gaps, and the effect beats its rival well beyond its error
        assert rival["difference"] == pytest.approx(rival["gap_rival"] ** 2 - rival["gap_effect"] ** 2, rel=1e-9)
        assert rival["standard_error"] > 0 and rival["z"] > 4
    skew = dma.steps[2].rival
    # the spectrum is already in the model: fitted in the skew's place it is the model before the step
    assert skew["effect"] == "frequency_dependence" and skew["fitted"].startswith("already in the model")
    assert skew["gap_rival"] == pytest.approx(dma.steps[2].gap_before)
    assert dma.steps[1].rival["effect"] == "channel_time_skew"  # and the skew, in the spectrum's place, does worse


def test_the_skews_phase_is_linear_in_frequency_before_it_is_added(dma):
    phase = dma.steps[2].phase
    f, before, line = (np.array(phase[k]) for k in ("frequency_Hz", "before_rad", "skew_rad"))
    assert np.allclose(line, 2 * np.pi * f * phase["skew_s"])  # a sweep's loss angle: + 2 pi f tau
    # the delay read off the phase agrees with the fitted one (to the scatter of the phase, ~15 %)
    assert phase["skew_from_phase_s"] == pytest.approx(phase["skew_s"], rel=0.25)
    # the line explains most of the phase error, and the skew leaves little of it
    assert phase["rms_before_about_line_rad"] < 0.3 * phase["rms_before_rad"]
    assert phase["rms_after_rad"] < 0.5 * phase["rms_before_rad"]


def test_a_recorded_skew_is_told_from_a_second_relaxation_time():
    case = simulate_recording({"channel_time_skew": 0.04}, noise_N=15.0, seed=7)
    result = Discovery().fit(case.record)
    assert result.effects == ("channel_time_skew",)
    step = result.steps[0]
    assert step.rival["effect"] == "frequency_dependence"
    assert step.rival["gap_rival"] > step.rival["gap_effect"] and step.rival["z"] > 4
    phase = step.phase
    f, line = np.array(phase["frequency_Hz"]), np.array(phase["skew_rad"])
    assert np.allclose(line, -2 * np.pi * f * phase["skew_s"])  # quadrature over in-phase: - 2 pi f tau
    assert len(f) == 3  # one row per load frequency of the programme
    # the phase before has the delay's sign and less than its size (the base's dashpot takes up part
    # of it at the lower frequencies); the skew removes it, the second relaxation time does not
    assert 0 < phase["skew_from_phase_s"] < case.truth["skew_s"]
    assert phase["rms_after_rad"] < 0.3 * phase["rms_before_rad"]
    assert phase["rms_rival_rad"] > 0.8 * phase["rms_before_rad"]


def test_an_effect_made_redundant_is_removed_and_a_needed_one_kept():
    """A model holding a temperature dependence the sweep does not have, beside the skew it has:
    re-tested, the temperature dependence goes; the skew stays."""
    case = simulate_sweep({"channel_time_skew": 0.001}, relative_noise=0.005, seed=4)
    domain = SweepDomain(case.record, None)
    base = domain.fit(domain.base_model())
    temperature, skew = effect_by_name("temperature_dependence"), effect_by_name("channel_time_skew")
    model = domain.base_model().with_effect(temperature).with_effect(skew)
    full = domain.fit(model, start=base.theta)
    residuals = domain.heldout(model, full)
    gap = domain.gap(residuals)
    weakest = Discovery._weakest(domain, model, full, residuals, gap, [temperature, skew])
    assert weakest is not None and weakest[0] is temperature
    assert not weakest[-1].significant and weakest[4].gap < gap.gap * 1.2  # removing it costs nothing material
    kept = Discovery._weakest(domain, weakest[1], weakest[2], weakest[3], weakest[4], [skew])
    assert kept is None


def test_removals_are_steps_of_the_path():
    """The workflow's path: a removal is a step with its action, and ``effects`` holds only those kept."""
    from monitor.discovery.evidence import Comparison
    from monitor.discovery.workflow import DiscoveryResult, Step

    comparison = Comparison(1.0, 0.16, 0.05, 0.2, False, "held-out z")
    steps = (Step("a", 2.0, 1.0, comparison, (), ()), Step("b", 1.0, 0.5, comparison, (), ()),
             Step("a", 0.5, 0.52, comparison, (), (), action="removed"))
    result = DiscoveryResult("time", ("b",), 2.0, 0.52, 4.0, 0.27, {"unit": "N"}, steps, (), {}, {}, "base", (), {},
                             {}, {}, {}, {}, {}, {})
    data = result.as_dict()
    assert data["effects"] == ["b"] and data["removed"] == ["a"]
    assert [s["action"] for s in data["steps"]] == ["added", "added", "removed"]


def test_a_rival_that_does_better_in_its_place_is_added_instead():
    """On the healthy fixture (a rubber that follows the paper's laws in temperature, amplitude and
    frequency), the strongest candidate fitted first is a cyclic softening; the temperature
    dependence, fitted in its place, does better on the same held-out runs and is added instead.
    No effect added is beaten by its rival."""
    from monitor.iotools.discovery import load_mcap
    from tests.helpers import RECORDINGS

    result = Discovery().fit(load_mcap(RECORDINGS / "healthy.mcap"))
    first = result.steps[0]
    assert first.effect == "temperature_dependence" and first.rival["effect"] == "cyclic_softening"
    assert first.rival["fitted"].startswith("first chosen") and first.rival["z"] > 2
    assert first.comparison.significant
    for step in result.steps:
        if step.action == "added" and step.rival.get("z") is not None:
            assert step.rival["z"] > -2
