"""Alert episodes: the one key of an episode, for alerts and their records alike."""
from monitor.detection.alerts import (
    Alert,
    EpisodeTracker,
    alert_key,
    alerts_from_jsonl,
    alerts_to_jsonl,
    merge_alert_records,
)
from monitor.detection.hysteresis import LEVELS
from monitor.times import iso_utc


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


def test_the_episode_tracker_gives_what_extending_alerts_bin_by_bin_gives():
    # bins (level, cause, risk): an episode from before the run goes on, changes cause, falls to ok, comes back
    bins = [(2, "degumming", 0.55), (2, "degumming", 0.6), (2, "calibration", 0.58), (0, None, 0.1),
            (1, "data_quality", 0.3), (1, "data_quality", 0.2), (3, "degumming", 0.8)]
    t0 = 1709251200 * 10**9
    made = []

    def ev(i):
        made.append(i)
        return {"risk": bins[i][2], "bin": i}

    start = episode()
    tracker, closed_fast = EpisodeTracker("b1", start, ev), []
    current, closed_slow = start, []
    for i, (level, cause, risk) in enumerate(bins):
        t_first, t_last = t0 + i * 3600 * 10**9, t0 + i * 3600 * 10**9 + 300 * 10**9
        closed_fast += tracker.step(level, cause, t_first, t_last, risk, i)
        if current is not None and (level == 0 or (LEVELS[level], cause) != (current.level, current.cause)):
            closed_slow.append(current.closed())
            current = None
        if level > 0:
            e = {"risk": risk, "bin": i}
            current = (Alert("b1", LEVELS[level], cause, iso_utc(t_first), iso_utc(t_last), iso_utc(t_last), 1, risk, True,
                             {"raised": e, "latest": e}) if current is None
                       else current.extended(iso_utc(t_last), risk, e))
    assert tracker.episode == current and closed_fast == closed_slow
    assert [a.n_bins for a in closed_fast] == [4, 1, 2] and current.level == "alarm"
    assert sorted(set(made)) == [1, 2, 4, 5, 6]  # evidence only of the bins that raised an episode or were its latest
