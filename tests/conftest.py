"""Fixtures shared by every test (helpers are in :mod:`tests.helpers`)."""
import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20240301)
