"""Drift tracker: CUSUM recursion, clipping, change evidence, EWMA, and a state that survives JSON."""
import json

import numpy as np
import pytest

from monitor.detection.deviations import signature_contrasts
from monitor.detection.drift import ChangeEvidence, DriftParameters, DriftState, advance_drift, update_drift
from monitor.times import iso_utc

# a bin whose stiffness deviations are independent with sd 0.1 % each and damping sd 1 %:
# the GLS stiffness change then has se 0.1 %/sqrt(2)
COV = np.diag([1e-6, 1e-6, 1e-4])
SE = np.sqrt(1e-6 / 2)


def bin_with_z(z: float) -> np.ndarray:
    """A deviation whose standardised stiffness change is ``z`` (loss factor unchanged)."""
    return np.array([z * SE, z * SE, z * SE])


def run(zs, params=DriftParameters(), state=None, first_hour=0):
    state = state or DriftState()
    steps = []
    for i, z in enumerate(zs, start=first_hour):
        state, step = update_drift(state, bin_with_z(z), COV, 0.0, f"2024-01-{1 + i // 24:02d}T{i % 24:02d}:00:00+00:00", params,
                                   degumming_ratio=1.0)
        steps.append(step)
    return state, steps


def test_cusum_follows_its_recursion():
    zs = [0.3, -1.2, -2.0, 0.4, -0.9, 1.5, 2.5, -0.1]
    state, steps = run(zs)
    soft = stiff = 0.0
    for z, step in zip(zs, steps):
        soft, stiff = max(0.0, soft - z - 1.0), max(0.0, stiff + z - 1.0)
        assert step.z == pytest.approx(z, abs=1e-9)
    assert state.softening == pytest.approx(soft, abs=1e-9)
    assert state.stiffening == pytest.approx(stiff, abs=1e-9)
    assert state.n_bins == len(zs)


def test_one_corrupted_bin_adds_at_most_clip_minus_allowance():
    state, _ = run([-1000.0])
    assert state.softening == pytest.approx(4.0 - 1.0)
    assert state.direction == "softening"


def test_change_evidence_restarts_when_the_cusum_returns_to_zero():
    # two softening bins (sums 1, then 3), then a stiffening one (3 - 4 - 1 once clipped: back to 0)
    state, _ = run([-2.0, -3.0, 6.0])
    assert state.softening == 0.0 and state.softening_change == ChangeEvidence()
    assert state.stiffening == pytest.approx(3.0) and state.stiffening_change.n_bins == 1
    # the same state goes on: a new change starts at hour 3 and knows nothing of hours 0-1
    state, _ = run([-3.5, -3.0], state=state, first_hour=3)
    assert state.softening == pytest.approx(2.5 + 2.0) and state.stiffening == 0.0
    change = state.softening_change
    assert change.n_bins == 2 and change.t_start == "2024-01-01T03:00:00+00:00"
    assert change.estimate()[0][0] == pytest.approx(-3.25 * SE, rel=1e-12)  # equal weights: the plain mean
    assert state.stiffening_change == ChangeEvidence()


def test_change_estimate_is_the_inverse_variance_mean_of_the_contrasts():
    ev = ChangeEvidence()
    rng = np.random.default_rng(0)
    xs, Vs, ratios = [], [], rng.uniform(0.7, 1.0, 5)
    for ratio in ratios:
        r = rng.normal(0, 1e-3, 3)
        C = COV * rng.uniform(0.5, 2.0)
        x, V = signature_contrasts(r, C)
        xs.append(x)
        Vs.append(V)
        ev = ev.added(x, V, 0.2, "t", ratio)
    mean, cov = ev.estimate()
    w = np.array([1 / np.diag(V) for V in Vs])
    np.testing.assert_allclose(mean, (w * np.array(xs)).sum(0) / w.sum(0), rtol=1e-12)
    np.testing.assert_allclose(np.diag(cov), 1 / w.sum(0), rtol=1e-12)
    assert ev.mean_data_quality == pytest.approx(0.2)
    # the degumming ratio is averaged with the weights of the loss-factor mean
    assert ev.degumming_ratio == pytest.approx(np.sum(w[:, 1] * ratios) / w[:, 1].sum(), rel=1e-12)


def test_ewma_converges_geometrically_to_a_constant_deviation():
    lam = 0.1
    state = DriftState()
    r = np.array([-0.01, -0.01, 0.02])
    for _ in range(30):
        state, _ = update_drift(state, r, COV, 0.0, "t", DriftParameters(ewma_lambda=lam), degumming_ratio=1.0)
    np.testing.assert_allclose(state.ewma, r * (1 - (1 - lam) ** 30), rtol=1e-12)
    # variance of an EWMA of independent bins: lam^2 sum (1-lam)^(2i) C
    expected = lam**2 * sum((1 - lam) ** (2 * i) for i in range(30)) * COV
    np.testing.assert_allclose(np.asarray(state.ewma_covariance).reshape(3, 3), expected, rtol=1e-12)


def test_state_round_trips_through_json_and_resumes_exactly():
    zs = np.random.default_rng(1).normal(-0.8, 1.0, 40)
    whole, _ = run(zs)
    first, _ = run(zs[:17])
    resumed = DriftState.from_dict(json.loads(json.dumps(first.to_dict())))
    assert resumed == first
    split, _ = run(zs[17:], state=resumed, first_hour=17)
    assert split == whole


@pytest.mark.parametrize("kwargs", [{"bin_s": 0}, {"allowance": -1}, {"clip": 0.4}, {"ewma_lambda": 0}])
def test_parameters_are_validated(kwargs):
    with pytest.raises(ValueError):
        DriftParameters(**kwargs)


def test_tracking_from_the_contrasts_in_plain_floats_equals_update_drift_to_the_last_bit():
    rng = np.random.default_rng(11)
    params = DriftParameters()
    slow = fast = DriftState()
    t0 = 1709251200 * 10**9
    for i in range(200):
        a = rng.normal(size=(3, 3))
        cov = (a @ a.T + 0.2 * np.eye(3)) * 1e-6
        # a drift that softens, recovers and stiffens: both sides leave zero and return
        residual = rng.normal(-3e-3 * np.sin(i / 30), 1e-3, 3)
        dq, ratio, t_ns = float(rng.uniform()), float(rng.uniform(0.7, 1.0)), t0 + i * 3600 * 10**9
        slow, slow_step = update_drift(slow, residual, cov, dq, iso_utc(t_ns), params, degumming_ratio=ratio)
        x, V = signature_contrasts(residual, cov)
        fast, fast_step = advance_drift(fast, x, V, residual, cov, dq, t_ns, params, degumming_ratio=ratio)
        assert fast == slow and fast_step == slow_step
    assert slow.n_bins == 200 and slow.stiffening_change.n_bins + slow.softening_change.n_bins > 0
