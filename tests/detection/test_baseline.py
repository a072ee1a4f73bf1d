"""The baseline interface: both kinds of baseline honour the contract detection relies on."""
import json

import numpy as np
import pytest

from monitor.detection.baseline import Baseline, CommissioningSummary, OperatingDomain
from monitor.detection.learned_baseline import baselines_from_json
from monitor.detection.paper_baseline import PaperBaseline
from monitor.physics.model import BeltGeometry
from tests.helpers import BASELINE_B1

#: The committed baseline of the demonstration belt b1.
B1_BASELINE = BASELINE_B1


@pytest.fixture(scope="module", params=["paper", "learned"])
def baseline(request) -> Baseline:
    """The paper's refit laws, and belt b1's learned baseline as committed (read back from its file)."""
    if request.param == "paper":
        return PaperBaseline.from_paper()
    return baselines_from_json(B1_BASELINE.read_text())["b1"]


def inside_points(domain: OperatingDomain, n: int = 25) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` operating points spread over the inside of the domain (5 % clear of its faces)."""
    rng = np.random.default_rng(0)
    return tuple(rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), n) for lo, hi in domain.ranges())


def test_it_satisfies_the_protocol(baseline):
    assert isinstance(baseline, Baseline)
    assert baseline.kind in ("paper", "learned")
    assert baseline.is_fallback == (baseline.kind == "paper")
    assert isinstance(baseline.geometry, BeltGeometry) and baseline.geometry == baseline.belt.geometry
    assert isinstance(baseline.domain, OperatingDomain)
    for matrix in (baseline.spread, baseline.level_covariance):
        assert matrix.shape == (3, 3) and np.all(np.linalg.eigvalsh(matrix) > 0)
    # the paper's laws know no commissioning and train no isolation forest; a learned baseline does both
    if baseline.is_fallback:
        assert baseline.commissioning is None and baseline.isolation_training is None
    else:
        assert isinstance(baseline.commissioning, CommissioningSummary) and baseline.commissioning.bin_s > 0
        assert baseline.isolation_training.ndim == 2 and baseline.isolation_training.shape[1] == 3


def test_a_prediction_has_the_stated_shapes_and_a_positive_definite_covariance(baseline):
    M, f, T = inside_points(baseline.domain)
    pred = baseline.predict(M, f, T)
    assert pred.log_values.shape == (25, 3) and np.all(np.isfinite(pred.log_values))
    assert pred.covariance.shape == (25, 3, 3)
    assert pred.extrapolated.shape == (25,) and pred.extrapolated.dtype == bool
    assert np.all(np.linalg.eigvalsh(pred.covariance) > 0)
    np.testing.assert_allclose(pred.covariance, np.swapaxes(pred.covariance, 1, 2), rtol=0, atol=1e-18)
    assert not pred.extrapolated.any()


def test_points_outside_the_domain_are_extrapolations(baseline):
    (m0, m1), (f0, f1), (t0, t1) = baseline.domain.ranges()
    M, f, T = (np.full(6, (lo + hi) / 2) for lo, hi in baseline.domain.ranges())
    # beyond each end of each range by a fifth of the range (far beyond any tolerance)
    M[0], M[1] = m0 - 0.2 * (m1 - m0), m1 + 0.2 * (m1 - m0)
    f[2], f[3] = f0 - 0.2 * (f1 - f0), f1 + 0.2 * (f1 - f0)
    T[4], T[5] = t0 - 0.2 * (t1 - t0) - 1.0, t1 + 0.2 * (t1 - t0) + 1.0
    f = np.maximum(f, 1e-3)  # a frequency stays positive
    assert baseline.predict(M, f, T).extrapolated.tolist() == [True] * 6


def test_a_missing_temperature_gives_a_finite_prediction_with_a_larger_covariance(baseline):
    # known at the middle of the temperature range (where a learned spread takes a missing one),
    # so the difference is only the spread of the prediction over the range: positive semi-definite
    M, f, _ = inside_points(baseline.domain, 10)
    middle = np.full(10, np.mean(baseline.domain.temperature_C))
    missing = baseline.predict(M, f, np.full(10, np.nan))
    known = baseline.predict(M, f, middle)
    assert np.all(np.isfinite(missing.log_values)) and np.all(np.isfinite(missing.covariance))
    assert not missing.extrapolated.any()
    extra = missing.covariance - known.covariance
    assert np.all(np.linalg.eigvalsh(extra) > -1e-15)
    assert np.all(np.trace(extra, axis1=1, axis2=2) > 0)


def test_its_description_is_json_and_names_its_kind(baseline):
    described = json.loads(json.dumps(baseline.describe(), allow_nan=False))
    assert described["kind"] == baseline.kind
    assert ("caution" in described) == baseline.is_fallback
