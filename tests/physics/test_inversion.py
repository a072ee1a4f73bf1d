"""Round trips simulate -> fit -> identify, and Monte Carlo checks of the reported uncertainty.

Noise model: white Gaussian noise on the force (15 N, docs/physics.md §5) and on the
displacement (1 um). Least squares then attains the Cramer-Rao bound for the Fourier
coefficients, and the delta method carries it through the inversion: reported standard errors
must match the Monte Carlo scatter and 95 % intervals must cover the truth 95 % of the time.
"""
import numpy as np
import pytest

from monitor.physics.fourier import HarmonicBasis
from monitor.physics.inversion import REASONS, identify
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import SECTION4_RUBBER, Belt, StandardLinearSolid
from monitor.physics.simulate import SimulationState, simulate_force

FORCE_NOISE_N = 15.0
DISPLACEMENT_NOISE_MM = 1e-3
FS = 20.0
OBSERVABLES = ("a0_N", "a1_N", "b1_N", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta")
PARAMETERS = ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")


def truth_of(belt, M, f, x0):
    r, w = belt.rubber, 2 * np.pi * f
    c = belt.steady_state(M, f, x0)
    return {
        "a0_N": c.a0_N, "a1_N": c.a1_N, "b1_N": c.b1_N, "relaxed_MPa": r.q0,
        "storage_MPa": r.storage_modulus(w), "loss_MPa": r.loss_modulus(w), "tan_delta": r.loss_factor(w),
        "E_m1_MPa": r.E_m1_MPa, "E_m2_MPa": r.E_m2_MPa, "eta_m_MPa_s": r.eta_m_MPa_s,
    }


def simulated_window(belt, M, f, x0, periods, rng, phase):
    """One window from the time-domain simulator, after the start-up transient has died out."""
    tau = belt.rubber.relaxation_time_s
    settle = np.ceil(30 * tau * f) / f  # whole periods lasting at least 30 tau
    n_win = int(round(periods * FS / f))
    t = np.arange(int(round(settle * FS)) + n_win) / FS
    w = 2 * np.pi * f
    x = M * np.sin(w * t + phase) + x0
    v = M * w * np.cos(w * t + phase)
    force = simulate_force(belt, t, x, v, SimulationState.relaxed(belt, x0)).force_N
    sl = slice(t.size - n_win, t.size)
    return (x[sl] + rng.normal(0, DISPLACEMENT_NOISE_MM, n_win), force[sl] + rng.normal(0, FORCE_NOISE_N, n_win))


def identify_one(belt, x, force, f):
    basis = HarmonicBasis(x.size, FS, f)
    return identify(basis.fit(x), basis.fit(force), belt.geometry, belt.cords)


def _sweep_points(n, seed):
    """Operating points across the law domain, in both regimes of docs/physics.md §5.

    Even draws: rubber from the paper's combined law at (M, f, T) (tau ~ 0.25 s, mostly ill
    conditioned). Odd draws: section-4-like rubber (tau 1-5 s, well conditioned)."""
    rng = np.random.default_rng(seed)
    law = CombinedLaw.from_paper()
    for i in range(n):
        M, f, T = rng.uniform(0.75, 1.5), rng.uniform(0.02, 0.12), rng.uniform(0, 40)
        if i % 2 == 0:
            rubber = law.predict(M, f, T).rubber()
        else:
            rubber = StandardLinearSolid(rng.uniform(500, 900), rng.uniform(1500, 3000), rng.uniform(3000, 12000))
        yield rubber, M, f, M + rng.uniform(0.3, 0.8), rng


@pytest.mark.parametrize("seed", [1, 2])
def test_round_trip_across_the_law_domain(seed):
    """Every accepted window within 4.5 standard errors of the truth for the observables, and
    for E_m1, E_m2, eta_m wherever the delta method applies: where ``E' - q0`` (which sets
    ``w tau`` and enters the inversion nonlinearly) is determined to better than 10 %.

    Gaussian tails beyond 4.5 sigma have probability 7e-6: over the ~300 checks here a
    false failure is improbable (< 0.3 %)."""
    rejected = checked = 0
    for rubber, M, f, x0, rng in _sweep_points(30, seed):
        belt = Belt(rubber=rubber)
        x, force = simulated_window(belt, M, f, x0, 3, rng, rng.uniform(0, 2 * np.pi))
        ident = identify_one(belt, x, force, f)
        truth = truth_of(belt, M, f, x0)
        if not ident.accepted[0]:
            assert ident.reason[0] in REASONS
            rejected += 1
            continue
        for name in OBSERVABLES:
            z = (ident[name][0] - truth[name]) / ident.standard_error(name)[0]
            assert abs(z) < 4.5, (name, M, f, z)
        cov = ident.covariance_of(("storage_MPa", "relaxed_MPa"))[0]
        gap = ident["storage_MPa"][0] - ident["relaxed_MPa"][0]
        gap_se = np.sqrt(cov[0, 0] + cov[1, 1] - 2 * cov[0, 1])
        if gap_se < 0.1 * gap:
            checked += 1
            for name in PARAMETERS:
                z = (ident[name][0] - truth[name]) / ident.standard_error(name)[0]
                assert abs(z) < 4.5, (name, M, f, z)
    assert rejected < 12 and checked >= 10  # the sweep exercises both regimes


def test_well_conditioned_round_trip_section4():
    rng = np.random.default_rng(4)
    belt = Belt(rubber=SECTION4_RUBBER)
    x, force = simulated_window(belt, 1.4, 0.1, 1.9, 3, rng, 0.3)
    ident = identify_one(belt, x, force, 0.1)
    assert ident.accepted[0]
    truth = truth_of(belt, 1.4, 0.1, 1.9)
    for name in OBSERVABLES + PARAMETERS:
        assert abs(ident[name][0] - truth[name]) < 4.5 * ident.standard_error(name)[0], name
    # well conditioned: sub-percent relative errors on all three parameters (docs/physics.md §5)
    assert np.all(np.array([ident.standard_error(p)[0] / ident[p][0] for p in PARAMETERS]) < 0.015)


def test_ill_conditioned_windows_are_rejected_with_a_reason_never_nan():
    """At 0.02 Hz and table-level values E' - q0 is ~0.2 MPa against se ~0.3 MPa: a large share
    of single windows is inadmissible, each rejected with its reason."""
    rng = np.random.default_rng(8)
    belt = Belt(rubber=StandardLinearSolid(1741, 19332, 5727))
    f, M, x0, n = 0.02, 1.25, 1.75, 300
    m = int(3 * FS / f)
    t = np.arange(m) / FS
    x = M * np.sin(2 * np.pi * f * t) + x0
    force = belt.steady_state_force(t, M, f, x0)
    X = x + rng.normal(0, DISPLACEMENT_NOISE_MM, (n, m))
    Y = force + rng.normal(0, FORCE_NOISE_N, (n, m))
    basis = HarmonicBasis(m, FS, f)
    ident = identify(basis.fit(X), basis.fit(Y), belt.geometry, belt.cords)
    frame, rejects = ident.to_frame(), ident.rejections()
    assert 0.1 < len(rejects) / n < 0.6
    assert set(rejects.reason) <= {"storage_not_above_relaxed", "loss_not_positive"}
    assert not frame.isna().any().any()
    assert np.isfinite(frame.select_dtypes("number").to_numpy()).all()


def _monte_carlo(rubber, M, f, x0, trials, seed):
    rng = np.random.default_rng(seed)
    belt = Belt(rubber=rubber)
    m = int(round(3 * FS / f))
    t = np.arange(m) / FS
    phase = 0.9
    w = 2 * np.pi * f
    x = M * np.sin(w * t + phase) + x0
    c = belt.steady_state(M, f, x0)
    force = c.a0_N + c.a1_N * np.cos(w * t + phase) + c.b1_N * np.sin(w * t + phase)
    X = x + rng.normal(0, DISPLACEMENT_NOISE_MM, (trials, m))
    Y = force + rng.normal(0, FORCE_NOISE_N, (trials, m))
    basis = HarmonicBasis(m, FS, f)
    return identify(basis.fit(X), basis.fit(Y), belt.geometry, belt.cords), truth_of(belt, M, f, x0)


TRIALS = 4000  # se of a 95 % coverage: 0.34 %; relative se of a sample sd: 1.1 %


@pytest.mark.parametrize(
    "case,names",
    [
        ((SECTION4_RUBBER, 1.4, 0.1, 1.9), OBSERVABLES + PARAMETERS),
        ((StandardLinearSolid(1741, 19332, 5727), 1.25, 0.1, 1.75), OBSERVABLES),
        ((StandardLinearSolid(1741, 19332, 5727), 1.25, 0.02, 1.75), OBSERVABLES),
    ],
    ids=["section4", "table-0.1Hz", "table-0.02Hz"],
)
def test_monte_carlo_standard_errors_and_coverage(case, names):
    ident, truth = _monte_carlo(*case, trials=TRIALS, seed=13)
    for name in names:
        est, se = ident[name], ident.standard_error(name)
        ratio = np.median(se) / np.std(est)
        assert 0.9 < ratio < 1.1, (name, ratio)
        coverage = np.mean(np.abs(est - truth[name]) < 1.959964 * se)
        assert 0.93 < coverage < 0.97, (name, coverage)


@pytest.mark.parametrize(
    "case,expected",
    [
        ((StandardLinearSolid(1741, 19332, 5727), 1.25, 0.1, 1.75), (1.6, 15.0, 30.0)),
        ((SECTION4_RUBBER, 1.4, 0.1, 1.9), (0.13, 0.4, 1.0)),
    ],
    ids=["table-level", "section4"],
)
def test_relative_scatter_matches_physics_notes(case, expected):
    """docs/physics.md §5 quotes Monte Carlo relative sds of (E_m1, E_m2, eta_m) to two
    significant digits (trial count unstated): agree within 10 %."""
    ident, truth = _monte_carlo(*case, trials=TRIALS, seed=17)
    ok = ident.accepted
    got = [100 * np.std(ident[p][ok]) / truth[p] for p in PARAMETERS]
    np.testing.assert_allclose(got, expected, rtol=0.1)


def test_cord_uncertainty_moves_rubber_as_physics_notes_say():
    """A 1 % error in E_f moves E_m1 by -0.6 % and E_m2 by -1.2 % at table-level values, and
    by -1.4 % and -3.4 % at the section-4 values (docs/physics.md §5): the linear
    sensitivity, taken here as the central difference of +1 % and -1 % errors."""
    from monitor.physics.model import KelvinCords

    for rubber, M, x0, expected in [
        (StandardLinearSolid(1741, 19332, 5727), 1.25, 1.75, (-0.6, -1.2)),
        (SECTION4_RUBBER, 1.4, 1.9, (-1.4, -3.4)),
    ]:
        belt = Belt(rubber=rubber)
        m = int(3 * FS / 0.1)
        t = np.arange(m) / FS
        x = M * np.sin(2 * np.pi * 0.1 * t) + x0
        force = belt.steady_state_force(t, M, 0.1, x0)
        basis = HarmonicBasis(m, FS, 0.1)
        moved = []
        for factor in (1.01, 0.99):
            wrong = KelvinCords(belt.cords.modulus_MPa * factor, belt.cords.damping_MPa_s)
            ident = identify(basis.fit(x), basis.fit(force), belt.geometry, wrong)
            moved.append([100 * (ident[p][0] / getattr(rubber, p) - 1) for p in ("E_m1_MPa", "E_m2_MPa")])
        sensitivity = (np.array(moved[0]) - np.array(moved[1])) / 2
        np.testing.assert_allclose(sensitivity, expected, atol=0.05)  # two significant digits


def test_cord_uncertainty_is_propagated_into_the_rubber():
    """With a 1 % standard deviation on E_f, the variance of E_m1 grows by exactly the square of
    its sensitivity to E_f times that sd (first order; the sensitivity taken by central difference)."""
    from monitor.physics.model import KelvinCords

    belt = Belt(rubber=SECTION4_RUBBER)
    m = int(3 * FS / 0.1)
    t = np.arange(m) / FS
    x = 1.4 * np.sin(2 * np.pi * 0.1 * t) + 1.9
    rng = np.random.default_rng(31)
    basis = HarmonicBasis(m, FS, 0.1)
    dfit = basis.fit(x + rng.normal(0, DISPLACEMENT_NOISE_MM, m))
    ffit = basis.fit(belt.steady_state_force(t, 1.4, 0.1, 1.9) + rng.normal(0, FORCE_NOISE_N, m))
    sd = 0.01 * belt.cords.modulus_MPa
    known = identify(dfit, ffit, belt.geometry, belt.cords)
    uncertain = identify(dfit, ffit, belt.geometry, belt.cords, cord_covariance=np.diag([sd**2, 0.0]))
    h = 1e-4 * belt.cords.modulus_MPa
    shifted = [identify(dfit, ffit, belt.geometry, KelvinCords(belt.cords.modulus_MPa + s, belt.cords.damping_MPa_s))
               for s in (h, -h)]
    slope = (shifted[0]["E_m1_MPa"][0] - shifted[1]["E_m1_MPa"][0]) / (2 * h)
    added = uncertain.standard_error("E_m1_MPa")[0] ** 2 - known.standard_error("E_m1_MPa")[0] ** 2
    assert added == pytest.approx((slope * sd) ** 2, rel=1e-6)
    np.testing.assert_allclose(uncertain.values, known.values, rtol=1e-14)


def test_noiseless_window_gives_a_finite_frame():
    """Exact data (RSS at round-off, possibly zero): every column of the frame is finite."""
    belt = Belt(rubber=SECTION4_RUBBER)
    t = np.arange(600) / FS
    x = 1.4 * np.sin(2 * np.pi * 0.1 * t) + 1.9
    basis = HarmonicBasis(600, FS, 0.1)
    ident = identify(basis.fit(x), basis.fit(belt.steady_state_force(t, 1.4, 0.1, 1.9)), belt.geometry, belt.cords)
    frame = ident.to_frame()
    assert len(frame) == 1 and np.isfinite(frame.select_dtypes("number").to_numpy()).all()
