"""Causes from the physics: the degumming and gain-error signatures named across the laws' domain."""
import numpy as np
import pytest

from monitor.detection.cause import CauseRule, classify_cause, diagnose, systematic_covariance
from monitor.detection.deviations import MEAN_CONTRASTS, PooledBin, signature_contrasts
from monitor.detection.drift import ChangeEvidence, DriftState, DriftStep
from monitor.detection.paper_baseline import PaperBaseline
from tests.detection.signatures import POINTS, ratio_at, signature

SMALL = np.diag([1e-8, 1e-6])  # se 0.01 % on the stiffness, 0.1 % on the loss factor


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("d,g", [(0.005, 0.0), (0.02, 0.0), (0.05, 0.0), (0.02, 1.0), (0.05, 2.0)])
def test_degumming_signature_is_named_degumming_across_the_domain(M, f, d, g):
    change = signature(d=d, g=g, M=M, f=f)
    assert change[0] < 0 and change[1] > 0
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(M, f)).cause == "degumming"


def test_at_the_corner_a_domain_wide_constant_ratio_would_miss_the_degumming():
    # f 0.12 Hz, M 0.75 mm, g = 0: the loss factor rises by only 0.69 x the stiffness loss; with
    # the ratio of the middle of the domain (~0.99) the rule called this 'unexplained'
    change = signature(d=0.02, g=0.0, M=0.75, f=0.12)
    assert ratio_at(0.75, 0.12) < 0.72
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(1.1, 0.07)).cause == "unexplained"
    assert classify_cause(change, SMALL, "softening", 0.0, CauseRule(), degumming_ratio=ratio_at(0.75, 0.12)).cause == "degumming"


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("gain,direction", [(0.03, "stiffening"), (-0.03, "softening")])
def test_gain_error_signature_is_named_calibration(M, f, gain, direction):
    change = signature(gain=gain, M=M, f=f)
    assert abs(change[1]) < 1e-12  # a gain scales a1 and b1 alike
    assert classify_cause(change, SMALL, direction, 0.0, CauseRule(), degumming_ratio=ratio_at(M, f)).cause == "calibration"


def test_a_falling_loss_factor_fits_no_signature_and_bad_data_takes_precedence():
    rule, ratio = CauseRule(), ratio_at(1.1, 0.07)
    assert classify_cause(np.array([-0.01, -0.02]), SMALL, "softening", 0.0, rule, degumming_ratio=ratio).cause == "unexplained"
    assert classify_cause(signature(d=0.02), SMALL, "softening", 0.6, rule, degumming_ratio=ratio).cause == "data_quality"


def test_a_softening_too_small_to_tell_the_signatures_apart_is_degumming_flagged():
    # the benchmark's first alarm: stiffness -0.027 % (se 0.0045), loss factor -0.68 % (se
    # 0.27): 2.5 se below zero and 2.6 se below the degumming minimum (0.024 %), which itself
    # lies only 0.09 se above the gain error's zero: no evidence for either signature
    cov = np.diag([0.000045**2, 0.0027**2])
    diag = classify_cause(np.array([-0.00027, -0.0068]), cov, "softening", 0.0, CauseRule(), degumming_ratio=0.94)
    assert diag.cause == "degumming" and diag.ambiguous
    # once the stiffness loss makes the degumming minimum stand 2 se clear of zero, the same
    # loss factor (consistent with zero, far below degumming) is a gain error
    later = classify_cause(np.array([-0.0075, -0.0068]), cov, "softening", 0.0, CauseRule(), degumming_ratio=0.94)
    assert later.cause == "calibration"


def test_an_undecided_softening_is_called_degumming_and_flagged():
    # loss factor se 1 %: both 0 and the degumming minimum (0.9 x 0.99 x 1 %) are within reach
    diag = classify_cause(np.array([-0.01, 0.0]), np.diag([1e-8, 1e-4]), "softening", 0.0, CauseRule(),
                          degumming_ratio=ratio_at(1.1, 0.07))
    assert diag.cause == "degumming" and diag.ambiguous


def test_a_diagnosis_with_the_systematic_covariance_given_is_the_one_without():
    baseline = PaperBaseline.from_paper()
    rule = CauseRule()
    systematic = systematic_covariance(baseline, rule)
    explicit = MEAN_CONTRASTS @ (baseline.level_covariance + baseline.spread / 24) @ MEAN_CONTRASTS.T
    assert np.array_equal(systematic, explicit) and systematic.shape == (2, 2) and systematic[0, 0] > 0
    change = ChangeEvidence().added(np.array([-0.004, 0.004]), np.diag([1e-6, 1e-5]), 0.1, "2024-03-01T00:00:00Z", 0.9)
    drift = DriftState(softening=3.0, softening_change=change)
    given = diagnose(drift, None, None, 0.1, 0.9, baseline, rule, systematic=systematic)
    assert given == diagnose(drift, None, None, 0.1, 0.9, baseline, rule) and given.cause == "degumming"


def test_a_diagnosis_is_the_classification_of_the_change_or_of_the_bin_with_the_systematic_covariance():
    baseline, rule = PaperBaseline.from_paper(), CauseRule()
    systematic = systematic_covariance(baseline, rule)
    rng = np.random.default_rng(12)
    for _ in range(50):
        change = ChangeEvidence()
        for _ in range(int(rng.integers(1, 6))):
            a = rng.normal(size=(2, 2))
            change = change.added(rng.normal(-0.003, 0.002, 2), (a @ a.T + 0.1 * np.eye(2)) * 1e-6, 0.1, "t", 0.9)
        under_way = DriftState(softening=2.0, softening_change=change)
        x, V = change.estimate()
        assert diagnose(under_way, None, None, 0.0, 0.8, baseline, rule) == classify_cause(
            x, V + systematic, "softening", change.mean_data_quality, rule, degumming_ratio=change.degumming_ratio)
        a = rng.normal(size=(3, 3))
        pooled = PooledBin(rng.normal(0, 2e-3, 3), (a @ a.T + 0.1 * np.eye(3)) * 1e-6, np.eye(3) * 1e-7)
        x, V = signature_contrasts(pooled.residual, pooled.covariance)
        step = DriftStep(0.0, float(x[0]), 0.0, float(x[1]), 0.0)
        direction = "softening" if x[0] <= 0 else "stiffening"
        assert diagnose(DriftState(), pooled, step, 0.3, 0.8, baseline, rule) == classify_cause(
            x, V + systematic, direction, 0.3, rule, degumming_ratio=0.8)
    assert diagnose(DriftState(), None, None, 0.0, 0.8, baseline, rule) is None
