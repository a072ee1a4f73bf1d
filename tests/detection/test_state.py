"""The detector's state as JSON: the generic (de)serialisation of every state value, and the state file."""
import json
import math

import numpy as np
import pytest

from monitor.detection.alerts import Alert
from monitor.detection.bins import BinAccumulator
from monitor.detection.codec import PlainData, from_plain, to_plain
from monitor.detection.deviations import DeviationSums
from monitor.detection.drift import ChangeEvidence, DriftState
from monitor.detection.hysteresis import LevelState
from monitor.detection.quality import BinCounts
from monitor.detection.state import STATE_SCHEMA_VERSION, BeltState, DetectorState
from monitor.errors import InputDataError

SUMS = DeviationSums(tuple(np.linspace(1e6, 9e6, 9).tolist()), (0.1, -0.2, 3e-7), tuple(np.eye(3).ravel().tolist()),
                     17, 3600.5, 1800.25, 1.7e9 + 0.125)
CHANGE = ChangeEvidence((1.8e9, 1.2e5), (-4.4e7, 4271.4), -2.8e6, 30, "2024-03-05T06:00:11.200000Z", 0.25, 1.1e5)
DRIFT = DriftState(9.0, 0.0, CHANGE, ChangeEvidence(), (-0.03, -0.031, 0.017), tuple(np.arange(9) * 1e-9), 47)
OPEN_BIN = BinAccumulator(474930, SUMS, 19, 2, 1, 3.5, 11.7, 19, -0.011, 19, 1709251212700000000, 1709251513200000000,
                          (1.07, 1.08, math.inf, -math.inf, 30.3, 30.6), (8.0, 8.0, 4.8), 18.3)
EMPTY_BIN = BinAccumulator(474931, t_first=None, t_last=None)  # every range end infinite, no times
EPISODE = Alert("b1", "alarm", "degumming", "2024-03-05T18:00:18.600000Z", "2024-03-05T18:03:43.200000Z",
                "2024-03-12T12:03:59.400000Z", 28, 0.9999999999, True,
                {"raised": {"risk": 0.875, "operating_range": {"amplitude_mm": [0.81, 0.82]}}, "latest": {"risk": 1.0}})
BELT = BeltState(DRIFT, LevelState(3, (30, 29, 28), 0, 30), LevelState(1, (2, 0), 1, 4), LevelState(), "degumming",
                 EPISODE, 474880, 474929, (BinCounts(474928, 5, 4, -0.01, 5), BinCounts(474929, 6, 0, 0.02, 6)), OPEN_BIN)

#: One value of every kind the detector keeps, with infinities and None where a field allows them.
VALUES = [SUMS, DeviationSums(), CHANGE, ChangeEvidence(), DRIFT, DriftState(), LevelState(3, (30, 29, 28), 0, 30),
          LevelState(), BinCounts(474929, 6, 0, 0.02, 6), OPEN_BIN, EMPTY_BIN, EPISODE, BELT, BeltState()]


@pytest.mark.parametrize("value", VALUES, ids=lambda v: type(v).__name__)
def test_every_state_value_round_trips_through_strict_json(value):
    text = json.dumps(to_plain(value), allow_nan=False)  # strict JSON: no Infinity or NaN literals
    back = from_plain(type(value), json.loads(text))
    assert back == value and type(back) is type(value)
    if isinstance(value, PlainData):  # all but the alert, whose own record is that of alerts.jsonl
        assert value.to_dict() == to_plain(value) and type(value).from_dict(json.loads(text)) == value


def test_infinities_and_none_are_kept_apart():
    data = to_plain(EMPTY_BIN)
    assert data["ranges"] == ["inf", "-inf"] * 3
    assert data["t_first"] is None and data["deviations"]["reach_s"] is None
    back = from_plain(BinAccumulator, json.loads(json.dumps(data)))
    assert back.ranges == (math.inf, -math.inf) * 3 and back.t_first is None
    nan = from_plain(DeviationSums, to_plain(DeviationSums(duration_s=math.nan)))
    assert math.isnan(nan.duration_s)


def test_a_layout_follows_the_fields_in_order():
    assert list(to_plain(BELT)) == ["drift", "condition", "data_quality", "domain", "cause", "episode", "first_bin",
                                    "last_bin", "recent", "open_bin"]
    assert to_plain(BELT)["recent"][0] == {"bin": 474928, "accepted": 5, "rejected": 4, "log_noise_sum": -0.01,
                                           "noise_count": 5}
    assert list(to_plain(EPISODE)) == list(EPISODE.to_record())


def test_the_detector_state_round_trips_and_refuses_other_schemas():
    state = DetectorState({"b1": BELT, "b2": BeltState()}, {"isolation_weight": 0.3})
    data = json.loads(json.dumps(state.to_dict(), allow_nan=False))
    assert data["schema_version"] == STATE_SCHEMA_VERSION == 3
    assert DetectorState.from_dict(data) == state
    with pytest.raises(InputDataError, match="schema"):
        DetectorState.from_dict(dict(data, schema_version=2))
    with pytest.raises(InputDataError, match="malformed"):
        DetectorState.from_dict(dict(data, belts={"b1": {"drift": {}}}))
