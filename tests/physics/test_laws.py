"""The paper's checkable numbers (docs/physics.md §4), and its errata."""
import numpy as np
import pytest

from monitor.physics import paper
from monitor.physics.laws import CombinedLaw, printed_laws, refit_laws

# docs/physics.md §4: refits of the tables (units 1e3, highest power first) and R^2
REFITS = {
    ("amplitude_mm", "eta_m_MPa_s"): ((11.111, -26.382, 20.862), 0.813),
    ("amplitude_mm", "E_m1_MPa"): ((-0.259, 0.466, 1.607), 0.994),
    ("amplitude_mm", "E_m2_MPa"): ((38.386, -69.541, 46.925), 0.993),
    ("frequency_Hz", "eta_m_MPa_s"): ((-25.135, -5.326, 6.427), 0.979),
    ("frequency_Hz", "E_m1_MPa"): ((-1.281, -0.328, 1.782), 0.970),
    ("frequency_Hz", "E_m2_MPa"): ((980.50, -442.83, 54.772), 0.970),
}


@pytest.mark.parametrize("key", sorted(REFITS))
def test_refit_of_tables_1_and_3(key):
    var, par = key
    coefs, r2 = REFITS[key]
    law = refit_laws()[var][par]
    for got, printed in zip(law.coefficients, coefs):
        digits = len(f"{printed:.5g}".split(".")[-1]) if "." in f"{printed}" else 0
        assert got / 1e3 == pytest.approx(printed, abs=0.5 * 10.0**-digits + 1e-12)
    table = paper.LAW_TABLES[var]
    assert law.r2(table[var], table[par]) == pytest.approx(r2, abs=5e-4)


def test_refit_of_table_4():
    """The cubic eta_m(T) refit is -8.350e-4, 3.27714e-2, -0.385357, 5728.99429: the exact
    least-squares solution (rational arithmetic on Table 4, docs/physics.md §3-4). A leading
    coefficient of -8.40e-4, as sometimes quoted, is 0.6 % off; the E_m1(T) and E_m2(T) refits
    agree with docs/physics.md §4 to their printed digits."""
    laws = refit_laws()["temperature_C"]
    np.testing.assert_allclose(laws["eta_m_MPa_s"].coefficients, (-8.35e-4, 3.2771429e-2, -0.38535714, 5728.9942857), rtol=1e-7)
    np.testing.assert_allclose(laws["E_m1_MPa"].coefficients, (3.54e-3, -0.2207, 1743.89), rtol=2e-3)
    np.testing.assert_allclose(laws["E_m2_MPa"].coefficients, (-0.318, 19339.96), rtol=2e-4)


def test_printed_eq_5_1_is_not_the_least_squares_fit():
    """Erratum: on Table 1 the printed E_m1(M) law has R^2 below zero, not the printed 0.88."""
    law = printed_laws()["amplitude_mm"]["E_m1_MPa"]
    t = paper.TABLE1
    assert law.r2(t.amplitude_mm, t.E_m1_MPa) < 0 < paper.PRINTED_R2["amplitude_mm"]["E_m1_MPa"]
    assert refit_laws()["amplitude_mm"]["E_m1_MPa"].r2(t.amplitude_mm, t.E_m1_MPa) > 0.99


def test_printed_eq_5_2_E_m1_is_about_100_MPa_low():
    printed = printed_laws()["frequency_Hz"]["E_m1_MPa"]
    t = paper.TABLE3
    offset = np.mean(t.E_m1_MPa - printed(t.frequency_Hz))
    assert 90 < offset < 120


def test_table2_forecast_follows_printed_eq_5_1():
    """Table 2's forecast at M = 1.45 mm from the printed eq. 5.1: 5598.40, 1692.90, 24586.00.

    The coefficients are printed to 0.01e3, so the forecast is known only to about
    0.005e3 * (M^2 + M + 1) = 23 MPa: the printed forecast agrees within that.
    """
    laws = printed_laws()["amplitude_mm"]
    M = paper.TABLE2_POINT["amplitude_mm"]
    resolution = 5.0 * (M**2 + M + 1)
    for par in ("eta_m_MPa_s", "E_m1_MPa", "E_m2_MPa"):
        assert float(laws[par](M)) == pytest.approx(paper.TABLE2.loc["forecast", par], abs=resolution)
    # E_m1's terms happen to reproduce the printed value exactly
    assert float(laws["E_m1_MPa"](M)) == pytest.approx(1692.90, abs=5e-3)


def test_table2_relative_errors():
    """3.76 %, 0.50 %, 1.24 % between the printed forecast and the identification."""
    ident, forecast = paper.TABLE2.loc["identification"], paper.TABLE2.loc["forecast"]
    rel = 100 * np.abs(forecast - ident) / ident
    np.testing.assert_allclose(rel.to_numpy(), [3.76, 0.50, 1.24], atol=0.005)


def test_table2_forecast_from_the_refit_is_different():
    """The refit law does not give Table 2's forecast: the forecast came from eq. 5.1."""
    refit = refit_laws()["amplitude_mm"]
    got = float(refit["E_m2_MPa"](1.45))
    assert abs(got - 24586.0) > 1000


def test_combined_law_reproduces_the_reference_point_and_flags_extrapolation():
    law = CombinedLaw.from_paper()
    ref = law.predict(1.25, 0.1, 20.0)
    for par, value in law.reference_values.items():
        assert float(ref.values[par]) == pytest.approx(value, rel=1e-12)
    assert law.reference_values["E_m1_MPa"] == pytest.approx(1740.84)  # median of 1789.69, 1740.69, 1740.84
    pred = law.predict([1.25, 1.6, 1.25, 1.25], [0.1, 0.1, 0.2, 0.1], [20, 20, 20, -5])
    assert pred.extrapolated.tolist() == [False, True, True, True]
    # each 1-D law keeps its shape: at the Table 3 frequencies the ratio follows the refit
    f = paper.TABLE3.frequency_Hz.to_numpy()
    got = law.predict(1.25, f, 20.0).values["E_m2_MPa"]
    shape = refit_laws()["frequency_Hz"]["E_m2_MPa"]
    np.testing.assert_allclose(got / got[3], shape(f) / shape(0.1), rtol=1e-12)
    assert CombinedLaw.from_dict(law.to_dict()) == law
