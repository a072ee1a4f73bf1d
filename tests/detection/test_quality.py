"""Data quality of a bin: the missing fraction from the median cadence, the score's parts."""
import math

import numpy as np

from monitor.detection.quality import BinCounts, DataQualityParameters, assess_data_quality, recent_counts


def test_the_missing_fraction_follows_the_median_interval_between_bins_with_data():
    p = DataQualityParameters()
    rng = np.random.default_rng(8)
    for n in (5, 6, 11, 24):  # odd and even numbers of intervals
        bins = np.cumsum(rng.choice([1, 1, 2, 3, 7], n)).tolist()
        recent = ()
        for b in bins:
            recent = recent_counts(recent, BinCounts(b, 10, 1, 0.1, 10), p.history_bins)
        quality = assess_data_quality(recent, 0.05, p)
        kept = [c.bin for c in recent]
        expected = (kept[-1] - kept[0]) / float(np.median(np.diff(kept)))
        missing = max(0.0, 1.0 - (len(kept) - 1) / expected)
        gaps = min(max((missing - 0.2) / (0.7 - 0.2), 0.0), 1.0)
        assert quality.parts["gaps"] == gaps
    assert "gaps" not in assess_data_quality(recent[:4], 0.05, p).parts  # too few bins to tell


def test_the_parts_are_clipped_ramps_and_the_score_their_worst():
    p = DataQualityParameters()
    recent = tuple(BinCounts(b, 10, 10, 10 * math.log(3.0), 10) for b in range(6))
    quality = assess_data_quality(recent, 0.05, p)
    assert quality.parts["rejects"] == ((0.5 - 0.05) / 0.95 - 0.2) / (0.7 - 0.2) and quality.reject_fraction == 0.5
    assert 0.0 < quality.parts["noise"] < 1.0 and quality.parts["gaps"] == 0.0
    assert quality.score == max(quality.parts.values())
    clean = assess_data_quality(tuple(BinCounts(b, 100, 0, 0.0, 100) for b in range(6)), 0.05, p)
    assert clean.score == 0.0 and clean.parts["rejects"] == 0.0
