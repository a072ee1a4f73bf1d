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
