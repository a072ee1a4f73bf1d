"""Joint multi-frequency identification: it conditions E_m2 and eta_m (docs/physics.md §5)."""
import numpy as np
import pytest

from monitor.errors import InputDataError
from monitor.physics.fourier import HarmonicBasis
from monitor.physics.inversion import Identification, identify
from monitor.physics.joint import identify_jointly
from monitor.physics.model import Belt, StandardLinearSolid

FS, M, X0 = 20.0, 1.25, 1.75
RUBBER = StandardLinearSolid(1741.0, 19332.0, 5727.0)  # table level, tau ~ 0.27 s
FREQUENCIES = (0.02, 0.05, 0.08, 0.1, 0.12)


def windows_at(frequencies, per_frequency, rng, rubber=RUBBER):
    belt = Belt(rubber=rubber)
    parts = []
    for f in frequencies:
        m = int(round(3 * FS / f))
        t = np.arange(m) / FS
        x = M * np.sin(2 * np.pi * f * t) + X0
        force = belt.steady_state_force(t, M, f, X0)
        X = x + rng.normal(0, 1e-3, (per_frequency, m))
        Y = force + rng.normal(0, 15.0, (per_frequency, m))
        basis = HarmonicBasis(m, FS, f)
        parts.append(identify(basis.fit(X), basis.fit(Y), belt.geometry, belt.cords))
    return Identification.concat(parts)


def test_joint_fit_recovers_truth_and_narrows_intervals():
    rng = np.random.default_rng(5)
    ident = windows_at(FREQUENCIES, 10, rng)
    joint = identify_jointly(ident)
    truth = np.array([RUBBER.E_m1_MPa, RUBBER.E_m2_MPa, RUBBER.eta_m_MPa_s])
    assert np.all(np.abs(joint.values - truth) < 4 * joint.standard_errors)
    # single windows at 0.1 Hz: relative se about (1.5 %, 15 %, 30 %)
    single = ident.take(np.isclose(ident.frequency_Hz, 0.1))
    single_rel = np.array([np.median(single.standard_error(p) / single[p]) for p in ("E_m1_MPa", "E_m2_MPa", "eta_m_MPa_s")])
    joint_rel = joint.standard_errors / joint.values
    # 50 windows pooled across frequencies: about 6x narrower (sqrt(50) = 7 if all were at
    # 0.1 Hz; the low-frequency windows tell less about E_m2 and eta_m, more about q0)
    assert np.all(joint_rel < single_rel / 5)
    assert joint.dof == 3 * 50 - 3
    assert 1e-3 < joint.p_value  # the model is right: chi2 is typical


def test_joint_fit_coverage_monte_carlo():
    """200 seeded repetitions of a 15-window pool: 95 % intervals cover 95 % of the time
    (binomial se 1.5 %: accept 90.5-99.5 %)."""
    rng = np.random.default_rng(9)
    truth = np.array([RUBBER.E_m1_MPa, RUBBER.E_m2_MPa, RUBBER.eta_m_MPa_s])
    hits = np.zeros(3)
    n = 200
    for _ in range(n):
        joint = identify_jointly(windows_at(FREQUENCIES, 3, rng))
        hits += np.abs(joint.values - truth) < 1.959964 * joint.standard_errors
    coverage = hits / n
    assert np.all((coverage > 0.905) & (coverage < 0.995)), coverage


def test_single_frequency_is_refused():
    rng = np.random.default_rng(1)
    with pytest.raises(InputDataError, match="too narrow"):
        identify_jointly(windows_at((0.1,), 10, rng))
