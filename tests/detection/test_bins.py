"""Evidence bins: sums that do not depend on how the windows and rejects were split into batches."""
import numpy as np

from monitor.detection.bins import BinAccumulator, BinBatch


def test_a_bin_of_rejects_alone_keeps_their_times_to_the_nanosecond():
    # 1709485239050000000 ns is not a float64 (its neighbours are 128 ns apart): the times of a
    # bin that so far holds only rejects must stay integers
    start, end = np.array([1709485239050000000]), np.array([1709485419050000000])
    acc = BinAccumulator(474857).added(BinBatch.empty().part(slice(0, 0), start, end))
    assert (acc.t_first, acc.t_last) == (1709485239050000000, 1709485419050000000)
    assert (acc.accepted, acc.rejected) == (0, 1)


def test_a_bin_split_into_parts_sums_as_one():
    rng = np.random.default_rng(1)
    n = 12
    cov = np.tile(np.diag([1e-6, 1e-6, 1e-4]), (n, 1, 1))
    batch = BinBatch(rng.normal(0, 1e-3, (n, 3)), cov, cov / 10, np.arange(n) * 10**9, np.arange(n) * 10**9 + 5 * 10**8,
                     np.r_[[True] * 10, [False] * 2], np.r_[[True] * 8, [False] * 4], rng.uniform(0, 1, n),
                     np.full(n, 0.6), np.r_[rng.normal(0, 0.1, 6), [np.nan] * 6], rng.uniform(0.8, 1.2, (n, 3)),
                     np.full((n, 3), 8.0), np.full(n, 0.9), np.zeros(0, np.int64), np.zeros(0, np.int64))
    rejects = np.array([3 * 10**9]), np.array([4 * 10**9])
    whole = BinAccumulator(0).added(batch.part(slice(0, n), *rejects))
    none = np.zeros(0, np.int64)
    split = BinAccumulator(0).added(batch.part(slice(0, 5), *rejects)).added(batch.part(slice(5, n), none, none))
    assert (split.accepted, split.rejected, split.out_of_domain) == (whole.accepted, whole.rejected, whole.out_of_domain)
    assert (whole.accepted, whole.rejected, whole.out_of_domain, whole.noise_count) == (10, 3, 2, 6)
    assert split.ranges == whole.ranges and (split.t_first, split.t_last) == (whole.t_first, whole.t_last)
    np.testing.assert_allclose(split.deviations.pooled().residual, whole.deviations.pooled().residual, rtol=1e-12)
    np.testing.assert_allclose([split.isolation_sum, split.log_noise_sum, split.degumming_ratio_sum],
                               [whole.isolation_sum, whole.log_noise_sum, whole.degumming_ratio_sum], rtol=1e-12)
