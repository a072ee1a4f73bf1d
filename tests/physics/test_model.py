"""The composite model against docs/physics.md §1-3 numbers (recomputed from the paper)."""
import numpy as np
import pytest

from monitor.physics.inversion import paper_eq_4_8, rubber_from_observables
from monitor.physics.model import (
    SECTION4_RUBBER,
    ST1600_GEOMETRY,
    Belt,
    BeltGeometry,
    KelvinCords,
    StandardLinearSolid,
)

SECTION4 = dict(amplitude_mm=1.4, frequency_Hz=0.1, offset_mm=1.9)


def test_specimen_areas_match_physics_notes():
    g = ST1600_GEOMETRY
    assert g.cord_area_mm2 == pytest.approx(19.635, abs=5e-4)
    assert g.section_area_mm2 == 1275.0
    assert g.matrix_area_mm2 == pytest.approx(1157.19, abs=5e-3)


def test_section4_rubber_coefficients_to_printed_precision():
    c = Belt().rubber_coefficients(**SECTION4)
    assert (c.a0_N, c.a1_N, c.b1_N) == pytest.approx((1129.71, 134.81, 1001.79), abs=0.005)


def test_section4_whole_belt_coefficients_to_printed_precision():
    c = Belt().steady_state(**SECTION4)
    assert (c.a0_N, c.a1_N, c.b1_N) == pytest.approx((3308.85, 205.69, 2607.47), abs=0.005)


def test_complex_modulus_limits_and_parts():
    r = SECTION4_RUBBER
    w = np.logspace(-4, 4, 50)
    e = r.complex_modulus(w)
    np.testing.assert_allclose(e.real, r.storage_modulus(w), rtol=1e-12)
    np.testing.assert_allclose(e.imag, r.loss_modulus(w), rtol=1e-12)
    assert r.complex_modulus(1e-9).real == pytest.approx(r.q0, rel=1e-9)
    assert r.complex_modulus(1e9).real == pytest.approx(r.E_m1_MPa, rel=1e-6)
    # E* = E_m1 - (E_m1 - q0)/(1 + i w tau), the second form of docs/physics.md §1
    np.testing.assert_allclose(e, r.E_m1_MPa - (r.E_m1_MPa - r.q0) / (1 + 1j * w * r.relaxation_time_s), rtol=1e-12)


@pytest.mark.parametrize("rubber", [SECTION4_RUBBER, StandardLinearSolid(1741, 19332, 5727), StandardLinearSolid(500.0, 800.0, 5e4)])  # w tau from 0.1 to 700
@pytest.mark.parametrize("f", [0.02, 0.1, 3.0])
def test_closed_form_inversion_returns_parameters(rubber, f):
    w = 2 * np.pi * f
    e1, e2, eta = rubber_from_observables(rubber.q0, rubber.storage_modulus(w), rubber.loss_modulus(w), w)
    assert (e1, e2, eta) == pytest.approx((rubber.E_m1_MPa, rubber.E_m2_MPa, rubber.eta_m_MPa_s), rel=1e-9)


def test_paper_eq_4_8_is_not_the_inverse():
    """Erratum (docs/physics.md §3): the printed closed forms give 6762.7, 2523.2, 6.68e6."""
    c = Belt().rubber_coefficients(**SECTION4)
    e1, e2, eta = paper_eq_4_8(c.a0_N, c.a1_N, c.b1_N, 1.4, 1.9, ST1600_GEOMETRY)
    assert e1 == pytest.approx(6762.7, abs=0.05)
    assert e2 == pytest.approx(2523.2, abs=0.05)
    assert eta == pytest.approx(6.68e6, rel=5e-3)
    assert abs(e1 / SECTION4_RUBBER.E_m1_MPa - 1) > 1  # an order of magnitude off


def test_paper_eq_4_6_cosine_term_is_wrong():
    """Erratum: eq. 4.6 prints the cosine coefficient as w times the sine one."""
    r, w = SECTION4_RUBBER, 2 * np.pi * 0.1
    c = Belt().rubber_coefficients(**SECTION4)
    printed_cos = w * c.b1_N  # "w M S_m (q1 w^2 p1 + q0)/(L(1 + w^2 p1^2))"
    correct_cos = w * 1.4 * ST1600_GEOMETRY.matrix_area_mm2 * (r.q1 - r.q0 * r.p1) / (1000 * (1 + w**2 * r.p1**2))
    assert c.a1_N == pytest.approx(correct_cos, rel=1e-12)
    assert printed_cos / c.a1_N == pytest.approx(4.67, abs=0.01)


def test_invalid_parameters_are_refused():
    with pytest.raises(ValueError):
        StandardLinearSolid(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        BeltGeometry(width_mm=float("nan"))
    with pytest.raises(ValueError):
        BeltGeometry(cord_count=100)  # cords larger than the section
    with pytest.raises(ValueError):
        KelvinCords(modulus_MPa=-5)
