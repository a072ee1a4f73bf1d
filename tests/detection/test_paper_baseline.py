"""The paper's laws as a baseline: the combined law through the belt model, its domain and spread; the fallback."""
import math

import numpy as np

from monitor.detection.observables import whole_belt_log
from monitor.detection.paper_baseline import PAPER_CAUTION, PaperBaseline, baseline_for
from monitor.physics import paper
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import ST1600_CORDS, ST1600_GEOMETRY, BeltGeometry, StandardLinearSolid


def test_paper_baseline_is_the_combined_law_through_the_belt_model():
    # at the reference point the combined law returns the median table values; the whole-belt
    # static stiffness is then (n S_f E_f + S_m q0) / L (docs/physics.md §1), by hand
    base = PaperBaseline.from_paper("refit")
    law = CombinedLaw.from_paper("refit")
    M, f, T = 1.25, 0.1, 20.0
    rubber = law.predict(M, f, T).rubber()
    g = ST1600_GEOMETRY
    k_static = (g.total_cord_area_mm2 * ST1600_CORDS.modulus_MPa + g.matrix_area_mm2 * rubber.q0) / g.gauge_length_mm
    w = 2 * math.pi * f
    k_dynamic = (g.total_cord_area_mm2 * ST1600_CORDS.modulus_MPa + g.matrix_area_mm2 * rubber.storage_modulus(w)) / g.gauge_length_mm
    damping = (g.total_cord_area_mm2 * ST1600_CORDS.damping_MPa_s + g.matrix_area_mm2 * rubber.loss_modulus(w) / w) / g.gauge_length_mm
    pred = base.predict(np.array([M]), np.array([f]), np.array([T]))
    np.testing.assert_allclose(pred.log_values[0], np.log([k_static, k_dynamic, damping]), rtol=0, atol=1e-12)
    assert not pred.extrapolated[0]


def test_paper_prediction_of_many_windows_is_the_belt_model_at_each_point():
    # the prediction is vectorised over windows: it must equal the scalar model point by point
    base = PaperBaseline.from_paper("refit")
    rng = np.random.default_rng(11)
    M, f, T = rng.uniform(0.75, 1.5, 40), rng.uniform(0.02, 0.12, 40), rng.uniform(0, 40, 40)
    law = CombinedLaw.from_paper("refit")
    by_point = [whole_belt_log(base.belt, law.predict(m, ff, t).rubber(), m, ff) for m, ff, t in zip(M, f, T)]
    np.testing.assert_allclose(base.predict(M, f, T).log_values, by_point, rtol=0, atol=1e-12)


def test_paper_baseline_marks_extrapolations_at_the_laws_domain():
    base = PaperBaseline.from_paper("printed")
    M = np.array([1.0, 1.6, 1.0, 1.0])
    f = np.array([0.05, 0.05, 0.15, 0.05])
    T = np.array([20.0, 20.0, 20.0, 45.0])
    assert base.predict(M, f, T).extrapolated.tolist() == [False, True, True, True]


def test_paper_spread_is_the_laws_misfit_on_the_tables():
    # the spread is the mean outer product, over the 15 rows of Tables 1, 3 and 4, of the log
    # whole-belt observables with the table's rubber minus those with the law's prediction at
    # that row; recomputed here by hand ((n S_f E_f + S_m E)/L for the stiffnesses,
    # (n S_f eta_f + S_m E''/w)/L for the damping), it must agree to rounding
    for source in ("refit", "printed"):
        law = CombinedLaw.from_paper(source)
        g, c = ST1600_GEOMETRY, ST1600_CORDS

        def logs(rubber, w):
            cords = g.total_cord_area_mm2 * c.modulus_MPa
            return np.log([(cords + g.matrix_area_mm2 * rubber.q0) / g.gauge_length_mm,
                           (cords + g.matrix_area_mm2 * rubber.storage_modulus(w)) / g.gauge_length_mm,
                           (g.total_cord_area_mm2 * c.damping_MPa_s + g.matrix_area_mm2 * rubber.loss_modulus(w) / w)
                           / g.gauge_length_mm])

        misfit = []
        for table in paper.LAW_TABLES.values():
            for row in table.itertuples(index=False):
                T = getattr(row, "temperature_C", 20.0)
                w = 2 * math.pi * row.frequency_Hz
                table_rubber = StandardLinearSolid(row.E_m1_MPa, row.E_m2_MPa, row.eta_m_MPa_s)
                misfit.append(logs(table_rubber, w) - logs(law.predict(row.amplitude_mm, row.frequency_Hz, T).rubber(), w))
        misfit = np.array(misfit)
        assert misfit.shape == (15, 3)
        expected = misfit.T @ misfit / 15 + 1e-10 * np.eye(3)  # plus the stated floor of (0.001 %)^2
        np.testing.assert_allclose(PaperBaseline.from_paper(source).spread, expected, rtol=1e-9, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(PaperBaseline.from_paper("refit").spread) > 0)


def test_missing_temperature_averages_over_the_domain_and_widens_the_spread():
    base = PaperBaseline.from_paper("refit")
    M, f = np.array([1.25, 1.25]), np.array([0.1, 0.1])
    pred = base.predict(M, f, np.array([np.nan, 20.0]))
    # Table 4: E_m1 and E_m2 move by 0.2 % and 0.07 % over 0-40 degC, so the averaged static
    # stiffness (rubber share 0.62) is within 0.62 * 0.2 % of its value at 20 degC
    assert abs(pred.log_values[0, 0] - pred.log_values[1, 0]) < 0.0062 * 0.2
    extra = np.diag(pred.covariance[0] - pred.covariance[1])
    assert np.all(extra >= 0) and extra[0] > 0


def test_a_belt_without_its_own_baseline_gets_the_paper_laws_for_its_cords_and_geometry(learned):
    # the one fallback: the belt's own baseline when there is one; else the default if given,
    # else the paper's laws made for the belt's description
    assert baseline_for("belt-c", {"belt-c": learned}) is learned
    wide = BeltDescription(belt_id="b2", geometry=BeltGeometry(width_mm=1200.0))
    fallback = baseline_for("b2", {"belt-c": learned}, wide)
    assert isinstance(fallback, PaperBaseline) and fallback.is_fallback and fallback.belt == wide
    assert fallback.describe()["caution"] == PAPER_CAUTION
    assert baseline_for("b2", None).belt == BeltDescription()
    default = PaperBaseline.from_paper("printed")
    assert baseline_for("b2", {}, wide, default=default) is default
