"""Alert levels with hysteresis: no flapping, persistence to raise and to leave."""
from dataclasses import replace

import numpy as np
import pytest

from monitor.detection.hysteresis import Hysteresis, LevelState, step_level, step_levels


def levels_of(scores, hysteresis=Hysteresis()):
    state, out = LevelState(), []
    for s in scores:
        state = step_level(state, s, hysteresis)
        out.append(state.level)
    return out


def test_a_noisy_risk_near_a_threshold_does_not_flap():
    # risk 0.5 +- 0.06: a bare threshold at 0.5 changes state on about half the bins; the
    # hysteresis (exit at 0.4, i.e. 1.7 sd below) must change level at most twice (up to
    # watch, then to warning) and never come down
    risk = 0.5 + np.random.default_rng(2).normal(0, 0.06, 300)
    bare = np.sum(np.diff((risk >= 0.5).astype(int)) != 0)
    assert bare > 50
    lv = levels_of(risk)
    changes = np.sum(np.diff(lv) != 0)
    assert changes <= 2 and lv[-1] == 2 and min(lv[10:]) == 2


def test_one_bad_bin_raises_nothing_and_two_raise_the_level_reached():
    assert levels_of([0.9, 0.0, 0.0]) == [0, 0, 0]
    assert levels_of([0.3, 0.9]) == [0, 3]


def test_a_level_is_left_only_after_persistent_low_risk():
    lv = levels_of([0.8, 0.8, 0.1, 0.1, 0.8, 0.1, 0.1, 0.1, 0.5])
    assert lv == [0, 3, 3, 3, 3, 3, 3, 0, 0]


def test_hysteresis_validates_its_thresholds():
    with pytest.raises(ValueError):
        Hysteresis(enter=(0.3, 0.2, 0.9), leave=(0.1, 0.1, 0.5))
    with pytest.raises(ValueError):
        Hysteresis(enter=(0.3,), leave=(0.4,))


@pytest.mark.parametrize("hysteresis", [Hysteresis(), Hysteresis((0.4, 0.7), (0.25, 0.55), 3, 12, 3),
                                        Hysteresis((0.5,), (0.3,), 2, 24)])
@pytest.mark.parametrize("highest", [None, 1])
def test_a_run_of_bins_steps_as_bin_by_bin(hysteresis, highest):
    rng = np.random.default_rng(2)
    wave = 0.45 + 0.5 * np.sin(np.arange(400) / 20)  # long spells high and low, with noise
    scores = np.clip(wave + rng.normal(0, 0.1, 400), 0, 1).tolist() + [float("nan"), 0.9, 0.9]
    start = LevelState(1, (1,) * hysteresis.max_level, 1, 3)
    state, expected = start, []
    for score in scores:
        state = step_level(state, score, hysteresis)
        if highest is not None:
            state = replace(state, level=min(state.level, highest))
        expected.append(state.level)
    levels, final = step_levels(start, scores, hysteresis, highest)
    assert levels == expected and final == state
    assert len(set(levels)) > 1  # the run went through levels
    assert step_levels(start, [], hysteresis) == ([], start)
