"""The one fault vocabulary: scenarios and the window-level generator build the same Fault values."""

import numpy as np
import pandas as pd
import pytest

from monitor.datasets import (
    DAY_S,
    FAULT_KINDS,
    EvaluationScenario,
    Fault,
    generate,
    write_scenario,
)
from monitor.errors import ConfigError
from monitor.iotools.recording.payload import decode_payload
from tests.helpers import read_messages, scenario

T0 = pd.Timestamp("2024-03-01T00:00:00Z").value


def test_python_and_toml_faults_are_the_same_values():
    assert Fault.of("gain", start_s=3 * DAY_S, gain=0.03) == Fault.from_mapping({"kind": "gain", "start": "3d",
                                                                                 "gain": 0.03})
    noise = Fault.from_mapping({"kind": "noise", "start": "1h", "duration": "30min", "std": 40.0})
    assert noise == Fault.of("noise", 3600.0, 1800.0, std=40.0) and noise.channel == "tension"
    assert Fault.of("dropout", 0.0).channel == "both" and not Fault.of("dropout", 0.0).random_dropout
    assert set(FAULT_KINDS["dropout"]) == {"loss_probability", "gap_probability"}


@pytest.mark.parametrize("kind, kwargs, message", [
    ("gremlin", {}, "kind"),
    ("gain", {}, "needs gain"),
    ("gain", {"gain": 0.1, "channel": "displacement"}, "tension"),
    ("noise", {"std": 1.0, "colour": 3}, "unknown parameter"),
    ("dropout", {"loss_probability": 1.5}, "loss_probability"),
    ("dropout", {"gap_probability": 0.5, "channel": "temperature"}, "random dropout"),
])
def test_python_faults_are_validated_like_scenario_faults(kind, kwargs, message):
    with pytest.raises(ConfigError, match=message):
        Fault.of(kind, 0.0, **kwargs)


def test_evaluation_faults_are_the_scenarios_faults_and_enter_the_truth():
    faults = (Fault.of("gain", start_s=0.25 * DAY_S, gain=0.03),
              Fault.of("noise", 0.5 * DAY_S, 0.25 * DAY_S, "tension", std=150.0),
              Fault.of("dropout", 0.5 * DAY_S, 0.25 * DAY_S, "both", loss_probability=0.3, gap_probability=0.5))
    new = generate(EvaluationScenario(belt_id="b", start="2024-03-01T00:00:00Z", days=1.0, seed=3, faults=faults))
    truth = new.truth
    hours = (truth["t"] - truth["t"].iloc[0]).dt.total_seconds() / 3600
    assert (truth["gain_error"] == np.where(hours >= 6, 0.03, 0.0)).all()
    assert (truth["fault"].eq("bad_data") == ((hours >= 12) & (hours < 18))).all()
    assert not truth.loc[hours < 12, "lost"].any()


def test_evaluation_rejects_faults_it_does_not_simulate():
    with pytest.raises(ConfigError, match="window-level"):
        EvaluationScenario(faults=(Fault.of("clip", 0.0, high=1000.0),))
    with pytest.raises(ConfigError, match="window-level"):
        EvaluationScenario(faults=(Fault.of("noise", 0.0, channel="temperature", std=1.0),))


def _tension_counts(path):
    """Tension samples logged in each burst of the base scenario (bursts at 0 and 600 s)."""
    counts = [0, 0]
    for topic, log_time, payload in read_messages(path):
        if topic == "/belt/b1/tension":
            _, _, values = decode_payload(payload)
            counts[int(log_time - T0 >= 600 * 10**9)] += values.size
    return counts


def test_random_dropouts_in_a_scenario(tmp_path):
    full = 180 * 20
    plain = write_scenario(scenario(), tmp_path / "plain.mcap")[0]
    assert _tension_counts(plain) == [full, full]
    lost = scenario({"belts": {"b1": {"faults": [{"kind": "dropout", "start": "5min", "loss_probability": 1.0}]}}})
    assert _tension_counts(write_scenario(lost, tmp_path / "lost.mcap")[0]) == [full, 0]
    gap = scenario({"belts": {"b1": {"faults": [{"kind": "dropout", "gap_probability": 1.0}]}}})
    counts = _tension_counts(write_scenario(gap, tmp_path / "gap.mcap")[0])
    assert all(0.5 * full <= c <= 0.8 * full + 1 for c in counts) and counts[0] != counts[1]
    spared = scenario({"belts": {"b1": {"faults": [{"kind": "dropout", "loss_probability": 0.0}]}}})
    assert _tension_counts(write_scenario(spared, tmp_path / "spared.mcap")[0]) == [full, full]
