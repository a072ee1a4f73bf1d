"""Pooled bin deviations and signature contrasts: many bins at once equal each on its own, to the last bit."""
import numpy as np

from monitor.detection.deviations import DeviationSums, many_signature_contrasts, pooled_sums, signature_contrasts


def _sums(rng, n):
    a = rng.normal(size=(n, 3, 3))
    cov = (a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(3)) * 10.0 ** rng.integers(-8, -2)
    ts = np.sort(rng.uniform(0, 3600, n))
    return DeviationSums().added(rng.normal(0, 1e-3, (n, 3)), cov, cov / 5, ts, ts + rng.uniform(1, 600, n))


def test_many_bins_pool_as_each_alone_to_the_last_bit():
    rng = np.random.default_rng(5)
    sums = [_sums(rng, n) for n in (12, 0, 1, 40, 7)]
    many = pooled_sums(sums)
    assert many[1] is None
    for s, p in zip(sums, many):
        if s.n_windows:
            assert all(np.array_equal(x, y) for x, y in zip(p, s.pooled()))
    assert pooled_sums([DeviationSums()]) == [None]


def test_the_contrasts_of_many_deviations_are_those_of_each_to_the_last_bit():
    rng = np.random.default_rng(6)
    pooled = [_sums(rng, n).pooled() for n in (3, 17, 18, 60)]
    residual, covariance = np.array([p.residual for p in pooled]), np.array([p.covariance for p in pooled])
    values, cov = many_signature_contrasts(residual, covariance)
    for k, p in enumerate(pooled):
        x, V = signature_contrasts(p.residual, p.covariance)
        assert np.array_equal(values[k], x) and np.array_equal(cov[k], V)
    assert values.shape == (4, 2) and cov.shape == (4, 2, 2)
