"""Whole-belt observables: their covariance from the windows, and the loss-factor rise of a degumming."""
import numpy as np
import pytest

from monitor.detection.observables import degumming_loss_factor_ratio, observe
from monitor.detection.paper_baseline import PaperBaseline
from monitor.physics.description import BeltDescription
from monitor.physics.model import ST1600_GEOMETRY
from tests.detection.signatures import POINTS, healthy_logs, signature


def test_window_covariance_matches_the_exact_delta_method_for_the_static_stiffness(commissioning):
    # k_s = a0/x0 with a0 (force fit) and x0 (displacement fit) independent, so
    # var(log k_s) = (se_a0/a0)^2 + (se_x0/x0)^2 exactly; observe() gets it through q0's se
    w = commissioning.windows
    obs = observe(w, ST1600_GEOMETRY)
    exact = np.sqrt((w.a0_N_se / w.a0_N) ** 2 + (w.offset_mm_se / w.offset_mm) ** 2).to_numpy()
    np.testing.assert_allclose(np.sqrt(obs.covariance[:, 0, 0]), exact, rtol=1e-6)
    np.testing.assert_allclose(obs.log_values[:, 0], np.log(w.a0_N / w.offset_mm), rtol=1e-12)


@pytest.mark.parametrize("M,f", POINTS)
@pytest.mark.parametrize("g", [0.0, 1.0])
def test_the_degumming_ratio_is_the_first_order_change_of_the_belt_model(M, f, g):
    # the exact change of the model at a finite d differs from the first-order ratio by O(d)
    # relative: at d = 5 % by up to 2.5 % for g = 0 and 6 % for g = 1 (slope <= 1.2 per unit d),
    # so ~1.2e-5 at d = 1e-5; the logs' rounding (1e-15 on changes of 1e-5) is negligible
    d = 1e-5
    exact = signature(d=d, g=g, M=M, f=f)
    ratio = degumming_loss_factor_ratio(healthy_logs(M, f), f, BeltDescription(), damping_gain=g)
    assert float(ratio) == pytest.approx(exact[1] / -exact[0], rel=3e-5)


def test_the_degumming_ratio_spans_the_stated_range_over_the_domain():
    M, f, T = (a.ravel() for a in np.meshgrid(np.linspace(0.75, 1.5, 6), np.linspace(0.02, 0.12, 11), [0.0, 20.0, 40.0]))
    logs = PaperBaseline.from_paper().predict(M, f, T).log_values
    g0 = degumming_loss_factor_ratio(logs, f, BeltDescription())
    g1 = degumming_loss_factor_ratio(logs, f, BeltDescription(), damping_gain=1.0)
    assert g0.min() == pytest.approx(0.70, abs=0.005) and g0.max() == pytest.approx(1.00, abs=0.005)
    assert g0[(M == 0.75) & (f == 0.12)].min() == g0.min()  # lowest where w tau is largest
    assert g1.min() > 1.1 and g1.max() < 1.65
