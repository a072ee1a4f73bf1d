"""The out-of-family generator: its own integrator agrees with the library's exact simulator, and its forms do what they claim."""
import ast

import numpy as np
import pytest

import monitor.datasets.out_of_family as out_of_family
from monitor.datasets.discovery import latin_square_programme
from monitor.datasets.out_of_family import (
    FORM_MAGNITUDE_UNITS,
    FORM_TYPICAL_MAGNITUDES,
    FORMS,
    RTOL,
    simulate_out_of_family,
)
from monitor.discovery import EFFECT_NAMES
from monitor.physics.model import Belt
from monitor.physics.simulate import SimulationState, simulate_force

#: Modules the generator may import from the project: containers, the programme, the belt's numbers.
ALLOWED_IMPORTS = {"monitor.datasets.discovery", "monitor.discovery.data", "monitor.physics.description",
                   "monitor.physics.model"}


def _clean(**kwargs):
    return simulate_out_of_family(kwargs.pop("effect", None), noise_N=0.0, displacement_noise_mm=0.0, **kwargs).record


@pytest.fixture(scope="module")
def base():
    return _clean()


def _extra_force(record, base):
    return np.concatenate([a.force_N - b.force_N for a, b in zip(record.runs, base.runs)])


def test_the_generator_imports_no_formula_of_the_library():
    tree = ast.parse(open(out_of_family.__file__, encoding="utf-8").read())
    used = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    used |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert {name for name in used if name.startswith("monitor")} <= ALLOWED_IMPORTS


def test_without_effects_the_integrator_agrees_with_the_exact_simulator(base):
    belt = Belt()
    scale = max(np.max(np.abs(run.force_N)) for run in base.runs)
    for run, plan in zip(base.runs, latin_square_programme()):
        omega = 2 * np.pi * plan.frequency_Hz
        phase = omega * (run.t_s - run.t_s[0])
        x = plan.offset_mm + plan.amplitude_mm * np.sin(phase)
        v = plan.amplitude_mm * omega * np.cos(phase)
        exact = simulate_force(belt, run.t_s, x, v, initial_state=SimulationState.relaxed(belt, float(x[0])))
        assert np.max(np.abs(run.force_N - exact.force_N)) < 100 * RTOL * scale  # about 4 mN against 15 N noise
        assert np.allclose(run.displacement_mm, x, atol=1e-12)


def test_the_fine_grid_and_its_interpolation_change_nothing_without_a_delay(base):
    record = _clean(effect="channel_time_skew", form="clock_drift", magnitude=0.0)
    assert np.max(np.abs(_extra_force(record, base))) < 1e-3


def test_the_tables_cover_every_effect_and_form():
    assert set(FORMS) == set(EFFECT_NAMES)
    for table in (FORM_MAGNITUDE_UNITS, FORM_TYPICAL_MAGNITUDES):
        assert {e: set(f) for e, f in table.items()} == {e: set(f) for e, f in FORMS.items()}
    assert all(len(forms) >= 2 for forms in FORMS.values())


@pytest.mark.parametrize("effect,form", [(e, f) for e, forms in FORMS.items() for f in forms])
def test_each_form_at_its_medium_magnitude_adds_tens_of_newtons(base, effect, form):
    magnitude = FORM_TYPICAL_MAGNITUDES[effect][form][1]
    record = _clean(effect=effect, form=form, magnitude=magnitude, seed=3)
    peak = np.max(np.abs(_extra_force(record, base)))
    if FORM_MAGNITUDE_UNITS[effect][form].endswith(", N"):
        # a force: friction up to twice it (static friction, load at 3.4 mm), a drift at most it
        assert 0.5 * magnitude <= peak <= 2.0 * magnitude + 1e-9
    else:
        assert 15.0 <= peak <= 300.0


def test_the_exponential_stiffening_is_the_force_it_claims(base):
    synthetic = simulate_out_of_family("stiffening_nonlinearity", "tension_exponential", 0.01, noise_N=0.0,
                                       displacement_noise_mm=0.0)
    truth = synthetic.truth["effects"]["stiffening_nonlinearity"]
    x = np.concatenate([run.displacement_mm for run in base.runs]) / truth["scale_mm"]
    assert np.allclose(_extra_force(synthetic.record, base), truth["a_N"] * (np.expm1(x) - x), atol=1e-6)


def test_two_effects_at_once_add_their_forces(base):
    friction = ("coulomb_friction", "smooth_tanh", 16.0)
    drift = ("sensor_offset_drift", "warm_up", 20.0)
    both = simulate_out_of_family({friction[0]: friction[1:], drift[0]: drift[1:]}, noise_N=0.0, displacement_noise_mm=0.0)
    assert both.hidden == {"coulomb_friction": 16.0, "sensor_offset_drift": 20.0}
    assert {e: t["form"] for e, t in both.truth["effects"].items()} == {"coulomb_friction": "smooth_tanh",
                                                                         "sensor_offset_drift": "warm_up"}
    singles = _extra_force(_clean(effect=friction[0], form=friction[1], magnitude=friction[2]), base) + _extra_force(
        _clean(effect=drift[0], form=drift[1], magnitude=drift[2]), base)
    assert np.allclose(_extra_force(both.record, base), singles, atol=1e-6)


def test_a_seed_reproduces_its_recording():
    def forces(seed):
        synthetic = simulate_out_of_family("frequency_dependence", "lognormal_spectrum", 0.3, seed=seed)
        return np.concatenate([run.force_N for run in synthetic.record.runs]), synthetic.truth

    (a, truth_a), (b, truth_b), (c, truth_c) = forces(4), forces(4), forces(5)
    assert np.array_equal(a, b) and truth_a == truth_b
    assert not np.allclose(a, c)
    spread = [t["effects"]["frequency_dependence"]["second_relaxation_time_s"] for t in (truth_a, truth_c)]
    assert spread[0] != spread[1]


@pytest.mark.parametrize("args,message", [
    (("no_such_effect", "warm_up", 1.0), "unknown effect 'no_such_effect'"),
    (("sensor_offset_drift", "sine", 1.0), "unknown form 'sine' of sensor_offset_drift"),
    (("coulomb_friction", None, None), "needs a form and a magnitude"),
    ((None, "warm_up", None), "need an effect"),
    (({"coulomb_friction": ("stribeck", 1.0)}, "stribeck", None), "in the mapping"),
    (("coulomb_friction", "stribeck", float("nan")), "must be finite"),
])
def test_bad_names_are_a_clear_error(args, message):
    with pytest.raises(ValueError, match=message):
        simulate_out_of_family(*args)


def test_the_channel_filter_is_exact_for_a_ramp():
    t = np.arange(0.0, 2.0, 0.01)
    filtered = out_of_family._low_pass_filter(t, 0.01, 0.3)
    assert np.allclose(filtered, t - 0.3 * -np.expm1(-t / 0.3), atol=1e-12)
