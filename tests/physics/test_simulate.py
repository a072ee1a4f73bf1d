"""The exact time-domain simulator: steady state, transients, step response, chunking."""
import numpy as np
import pytest
from scipy import integrate

from monitor.physics.model import SECTION4_RUBBER, TABLE_RUBBER, Belt, StandardLinearSolid
from monitor.physics.simulate import SimulationState, exponential_moments, simulate_force


@pytest.mark.parametrize("a", [0.0, 1e-6, 0.01, 0.3, 1.0, 3.999, 4.0, 4.001, 12.0, 200.0])
def test_exponential_moments_match_quadrature(a):
    got = exponential_moments(a)
    for j in range(4):
        ref, _ = integrate.quad(lambda s: np.exp(-a * (1 - s)) * s**j, 0, 1, epsabs=1e-15, epsrel=1e-13)
        assert got[j] == pytest.approx(ref, rel=1e-11, abs=1e-300)


def _sine(t, M, f, x0):
    w = 2 * np.pi * f
    return M * np.sin(w * t) + x0, M * w * np.cos(w * t)


@pytest.mark.parametrize("rubber", [SECTION4_RUBBER, TABLE_RUBBER])
@pytest.mark.parametrize("f,fs", [(0.1, 20.0), (0.02, 20.0), (0.12, 5.0)])
def test_steady_state_matches_analytic_coefficients(rubber, f, fs):
    belt = Belt(rubber=rubber)
    M, x0 = 1.25, 1.75
    t = np.arange(0, 12 / f + 30 * rubber.relaxation_time_s, 1 / fs)
    x, v = _sine(t, M, f, x0)
    sim = simulate_force(belt, t, x, v, SimulationState.relaxed(belt, x0))
    tail = t > t[-1] - 2 / f
    expected = belt.steady_state_force(t[tail], M, f, x0)
    scale = np.max(np.abs(expected))
    assert np.max(np.abs(sim.force_N[tail] - expected)) / scale < 1e-6


def test_steady_state_without_velocity_uses_spline_and_stays_close():
    belt = Belt()
    t = np.arange(0, 200, 0.05)
    x, _ = _sine(t, 1.4, 0.1, 1.9)
    sim = simulate_force(belt, t, x, None, SimulationState.relaxed(belt, 1.9))
    tail = (t > 100) & (t < 190)  # away from the spline's end conditions
    expected = belt.steady_state_force(t[tail], 1.4, 0.1, 1.9)
    assert np.max(np.abs(sim.force_N[tail] - expected)) / np.max(expected) < 1e-6


def test_step_response_relaxes_with_tau_exactly():
    """Held step x0 from rest: sigma_m = eps0 (q0 + (E_m1 - q0) exp(-t/tau))."""
    belt = Belt()
    r, g = belt.rubber, belt.geometry
    t = np.arange(0, 20, 0.01)
    x0 = 1.9
    sim = simulate_force(belt, t, np.full_like(t, x0), np.zeros_like(t), SimulationState.at_rest())
    eps0 = x0 / g.gauge_length_mm
    sigma = eps0 * (r.q0 + (r.E_m1_MPa - r.q0) * np.exp(-t / r.relaxation_time_s))
    np.testing.assert_allclose(sim.rubber_stress_MPa, sigma, rtol=1e-10)
    cords = g.total_cord_area_mm2 * belt.cords.modulus_MPa * eps0
    np.testing.assert_allclose(sim.force_N, cords + g.matrix_area_mm2 * sigma, rtol=1e-10)


def test_start_from_rest_transient_decays_with_tau():
    belt = Belt()  # tau ~ 2 s
    tau = belt.rubber.relaxation_time_s
    t = np.arange(0, 40, 0.01)
    x, v = _sine(t, 1.4, 0.1, 1.9)
    sim = simulate_force(belt, t, x, v, SimulationState.at_rest())
    transient = sim.force_N - belt.steady_state_force(t, 1.4, 0.1, 1.9)
    sel = (t > 1) & (t < 15)
    slope = np.polyfit(t[sel], np.log(np.abs(transient[sel])), 1)[0]
    assert -1 / slope == pytest.approx(tau, rel=1e-6)


def test_chunked_simulation_equals_one_pass():
    belt = Belt(rubber=StandardLinearSolid(900, 3000, 1500))
    rng = np.random.default_rng(7)
    t = np.arange(0, 300, 0.05)
    x = np.cumsum(rng.normal(0, 0.01, t.size)) + 1.5  # an arbitrary, non-sinusoidal history
    whole = simulate_force(belt, t, x, np.gradient(x, t))
    v = np.gradient(x, t)
    state, parts = SimulationState.at_rest(), []
    for lo, hi in [(0, 1000), (999, 3500), (3499, t.size)]:  # chunks share their edge sample
        sim = simulate_force(belt, t[lo:hi], x[lo:hi], v[lo:hi], state)
        parts.append(sim.force_N if lo == 0 else sim.force_N[1:])
        state = sim.final_state
    np.testing.assert_allclose(np.concatenate(parts), whole.force_N, rtol=1e-12)


def test_non_uniform_sampling_is_refused():
    t = np.array([0.0, 0.1, 0.25, 0.3])
    with pytest.raises(ValueError, match="uniformly"):
        simulate_force(Belt(), t, np.ones(4))
