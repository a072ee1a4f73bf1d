"""Isolation forest scored as a risk: only beyond the commissioning tail."""
import numpy as np

from monitor.detection.isolation import IsolationScorer


def test_isolation_scorer_counts_only_beyond_the_commissioning_tail():
    # on its own training data the risk is positive only in the top 1 % (by construction of
    # the empirical mapping), and a joint shift of both stiffnesses by 6 sd is beyond them all
    rng = np.random.default_rng(4)
    train = rng.normal(size=(500, 3))
    scorer = IsolationScorer(random_state=0).fit(train)
    assert np.mean(scorer.risk(train) > 0) <= 0.01 + 1 / 500
    assert scorer.risk(np.array([[-6.0, -6.0, 0.0], [-6.0, -6.0, -6.0]])).tolist() == [1.0, 1.0]
    fresh = rng.normal(size=(2000, 3))
    assert np.mean(scorer.risk(fresh) > 0) < 0.05
