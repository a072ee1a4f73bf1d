"""Alert episodes: the one key of an episode, for alerts and their records alike."""
from monitor.detection.alerts import Alert, alert_key, alerts_from_jsonl, alerts_to_jsonl, merge_alert_records


def episode(**changes) -> Alert:
    values = dict(belt_id="b1", level="warning", cause="degumming", t_first="2024-03-05T18:00:18.600000Z",
                  t_raised="2024-03-05T18:03:43.200000Z", t_last="2024-03-05T19:03:00.000000Z", n_bins=2,
                  peak_risk=0.61, open=True, evidence={"raised": {"risk": 0.6}, "latest": {"risk": 0.61}})
    return Alert(**(values | changes))


def test_an_alert_and_its_record_have_the_same_key():
    a = episode()
    assert alert_key(a) == a.key == ("b1", "warning", "degumming", "2024-03-05T18:00:18.600000Z")
    assert alert_key(a.to_record()) == a.key
    assert alert_key(Alert.from_record(a.to_record())) == a.key


def test_a_resumed_run_writes_an_episode_again_and_the_merge_keeps_the_last():
    first = episode()
    later = first.extended("2024-03-05T20:03:00.000000Z", 0.7, {"risk": 0.7}).closed()
    other = episode(level="alarm", t_first="2024-03-05T20:00:00.000000Z")
    merged = merge_alert_records(alerts_from_jsonl(alerts_to_jsonl([first, other, later])))
    assert [alert_key(a) for a in merged] == [first.key, other.key]
    assert merged[0] == later and not merged[0].open
