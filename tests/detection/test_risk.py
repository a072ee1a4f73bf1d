"""Drift risk from the CUSUM, and its fusion with the isolation risk."""
import pytest

from monitor.detection.risk import ThresholdDetector, fuse_risk


def test_threshold_detector_maps_the_cusum_to_the_level_thresholds():
    t = ThresholdDetector()
    assert [t.risk(v) for v in (0.0, 4.0, 5.0, 7.0, 14.0, 100.0)] == [0.0, 0.25, 0.5, 0.75, 1.0, 1.0]


def test_isolation_forest_alone_can_reach_watch_but_not_warning():
    assert fuse_risk(0.0, 1.0, 0.3) == pytest.approx(0.3)
    assert 0.25 <= fuse_risk(0.0, 1.0, 0.3) < 0.5
    assert fuse_risk(0.6, 1.0, 0.3) == pytest.approx(1 - 0.4 * 0.7)


def test_the_risks_of_many_sums_are_those_of_each():
    t = ThresholdDetector((3.0, 4.5, 8.0))
    sums = [0.0, 1e-9, 2.9999, 3.0, 4.2, 6.0, 8.0, 12.3, 16.0, 40.0, float("nan")]
    many = t.risks(sums)
    assert many[:-1] == [t.risk(s) for s in sums[:-1]] and many[-1] != many[-1]
    assert 0.25 < many[4] < 0.5
