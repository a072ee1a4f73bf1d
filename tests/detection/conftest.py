"""Shared data of the detection tests: a commissioning week of a synthetic belt and its learned baseline.

Synthetic commissioning data come from :mod:`monitor.datasets.evaluation` (bursts simulated through
the physics core, 15 N force noise).
"""
import pytest

from monitor.datasets import EvaluationScenario, generate
from monitor.detection.commissioning import fit_baseline


@pytest.fixture(scope="session")
def commissioning():
    return generate(EvaluationScenario(belt_id="belt-c", start="2024-02-23T00:00:00+00:00", days=7, seed=5))


@pytest.fixture(scope="session")
def learned(commissioning):
    return fit_baseline(commissioning.windows, rejects=commissioning.rejects, created_utc="2024-03-01T00:00:00+00:00")
