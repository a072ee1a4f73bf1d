"""Richer forms of an effect within its family, chosen by held-out error.

The forms hidden here are written out in the test (a force added to a clean recording of the
generator), not taken from the library: a friction smooth in the velocity, a Stribeck friction,
a friction that grows with the displacement. The library's ``F_c sign(v)`` names each of them
but leaves part of it (the first step's gap); a richer form within the family must take the
rest. Data in the library's own form must keep it: the richer forms then fit the noise only,
which held-out runs do not reward.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from monitor.datasets.discovery import simulate_recording
from monitor.discovery import DiscoveredModel, Discovery, Run, TimeSeriesRecord
from monitor.discovery.effects import LIBRARY, CoulombFriction, effect_by_name
from monitor.discovery.runs import TimeProblem
from monitor.reports.discovery import discovery_json

NOISE_N = 15.0


def _with_force(record: TimeSeriesRecord, force) -> TimeSeriesRecord:
    """``record`` with ``force(x, v)`` added to every run's force (``v`` from the samples)."""
    runs = []
    for r in record.runs:
        v = np.gradient(r.displacement_mm, r.t_s)
        runs.append(Run(r.run_id, r.t_s, r.displacement_mm, r.force_N + force(r.displacement_mm, v), r.temperature_C))
    return TimeSeriesRecord(tuple(runs), record.belt, source=record.source)


FORMS = {
    "smooth": lambda x, v: 20.0 * np.tanh(v / 0.3),
    "stribeck": lambda x, v: 12.0 * (1 + np.exp(-(v / 0.2) ** 2)) * np.tanh(v / 0.01),
    "load": lambda x, v: 15.0 * np.sign(v) * x / 1.9,
}


@pytest.fixture(scope="module")
def clean():
    return simulate_recording(noise_N=NOISE_N, seed=41).record


@pytest.mark.parametrize("form", sorted(FORMS))
def test_a_friction_in_a_form_of_its_own_is_refined_until_nothing_is_left(clean, form):
    result = Discovery().fit(_with_force(clean, FORMS[form]))
    assert result.effects == ("coulomb_friction",)
    actions = [s.action for s in result.steps]
    assert actions[0] == "added" and "refined" in actions and "removed" not in actions
    first = result.steps[0]
    # the library's form leaves a systematic misfit of several N; the refined one leaves what a
    # model that is right leaves: well under a tenth of the noise (the pruning's threshold)
    assert first.gap_after > 0.1 * NOISE_N
    assert result.gap_after < 0.1 * NOISE_N
    for step in result.steps[1:]:
        assert step.comparison.significant and step.gap_after < step.gap_before
        assert step.form != first.form and step.form.startswith(("sign(v) m(|v|)", "F_c sign(v), + c x"))


def test_the_load_term_is_what_a_load_dependent_friction_needs(clean):
    result = Discovery().fit(_with_force(clean, FORMS["load"]))
    final = result.steps[-1]
    assert "+ c x sign(v)" in final.form
    per_mm = next(p for p in final.parameters if p["name"] == "friction_N_per_mm")
    # 15 N at 1.9 mm: 7.9 N per mm, within four standard errors
    assert abs(per_mm["value"] - 15.0 / 1.9) < 4 * per_mm["standard_error"]


def test_a_friction_in_the_library_form_keeps_it():
    case = simulate_recording({"coulomb_friction": 12.0}, noise_N=NOISE_N, seed=43, forms="extension")
    result = Discovery().fit(case.record)
    assert result.effects == ("coulomb_friction",)
    assert [s.action for s in result.steps] == ["added"]
    assert result.steps[0].form == "F_c sign(v)"


def test_a_refined_model_keeps_its_form_through_plain_data(clean):
    result = Discovery().fit(_with_force(clean, FORMS["smooth"]))
    # discovery.json (strict JSON: no NaN) holds the path with each step's form
    steps = json.loads(discovery_json(result))["steps"]
    assert [s["action"] for s in steps] == [s.action for s in result.steps] and "refined" in [s["action"] for s in steps]
    assert [s["form"] for s in steps] == [s.form for s in result.steps]
    refined = next(s for s in steps if s["action"] == "refined")
    assert refined["evidence"]["candidates"][0]["signature_F"] is None and refined["evidence"]["significant"]
    model = result.model
    knots = model.settings["coulomb_friction"]["speed_knots_mm_s"]
    assert len(knots) >= 1 and knots == sorted(knots)
    again = DiscoveredModel.from_dict(json.loads(json.dumps(model.to_dict(), allow_nan=False)))
    assert again.settings == model.settings
    run = clean.runs[4]
    np.testing.assert_array_equal(again.predict_force(run.t_s, run.displacement_mm, run.temperature_C).force_N,
                                  model.predict_force(run.t_s, run.displacement_mm, run.temperature_C).force_N)
    # and the model predicts the friction it was fitted to: the smooth force at every sample
    # but the few near a velocity reversal, where the measured velocity's sign is noise
    friction = model.with_values({k: 0.0 for k in model.names if k.startswith("friction_N")})
    t, x = run.t_s, run.displacement_mm
    extra = model.predict_force(t, x, run.temperature_C).force_N - friction.predict_force(t, x, run.temperature_C).force_N
    v = np.gradient(x, t)
    moving = np.abs(v) > 0.1 * np.abs(v).max()
    # the standard error of a knot's magnitude is about a newton: 3 N bounds it
    assert np.max(np.abs(extra[moving] - FORMS["smooth"](x, v)[moving])) < 3.0


def test_the_speed_knots_hold_the_constant_magnitude_exactly(clean):
    """``sign(v)`` is the sum of the hat columns (a partition of unity): every richer form holds
    the library's, which held-out refits then cannot do worse than by chance."""
    problem = TimeProblem(clean)
    run = problem.runs[0]
    x, v = run.displacement_mm, run.velocity_mm_s
    L = problem.geometry.gauge_length_mm
    for richer in CoulombFriction().time_refinements(problem):
        columns = dict(richer.additive_columns(problem, run, x / L, v / L, {}))
        hats = sum(c for k, c in columns.items() if k.startswith("friction_N_at_"))
        if richer.speed_knots_mm_s:
            np.testing.assert_allclose(hats, np.sign(v), rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(columns["friction_N"], np.sign(v))
        if richer.load:
            np.testing.assert_allclose(columns["friction_N_per_mm"], np.sign(v) * x, rtol=1e-12)


@pytest.mark.parametrize("effect", LIBRARY, ids=lambda e: e.name)
def test_every_richer_form_is_stored_and_restored_by_its_settings(clean, effect):
    problem = TimeProblem(clean)
    for richer in effect.time_refinements(problem):
        assert richer.name == effect.name and richer.form != effect.form
        settings = richer.time_settings(problem)
        restored = effect_by_name(effect.name).configured(json.loads(json.dumps(settings)))
        assert restored.time_settings(problem) == settings
        assert [p.name for p in restored.time_parameters(problem)] == [p.name for p in richer.time_parameters(problem)]


def test_the_local_drift_holds_a_line_exactly_and_is_one_at_its_knot():
    from monitor.discovery.effects.forces import _linear_pieces

    knots = np.array([100.0, 250.0, 400.0, 900.0])
    t = np.linspace(0.0, 1200.0, 241)
    pieces = np.column_stack(_linear_pieces(t, knots))
    np.testing.assert_allclose(pieces.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    # a line a + b t is held exactly by its values at the knots, beyond the end knots too
    np.testing.assert_allclose(pieces @ (3.0 - 0.01 * knots), 3.0 - 0.01 * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.column_stack(_linear_pieces(knots, knots)), np.eye(knots.size), atol=1e-12)


def test_a_drifting_delay_is_the_constant_one_at_the_recording_middle(clean):
    from monitor.discovery.effects import ChannelTimeSkew

    problem = TimeProblem(clean)
    drifting = ChannelTimeSkew(drifting=True)
    t0, t1 = problem.time_span_s
    theta = {"skew_s": 0.01, "skew_drift_s": 0.004}
    shifts = []
    for run in problem.runs:
        u = (run.t_s[0] + run.t_s[-1] - t0 - t1) / (t1 - t0)
        shifts.append(drifting.time_shift_s(problem, run, theta))
        assert shifts[-1] == pytest.approx(0.01 + 0.004 * u, rel=1e-12)
        assert ChannelTimeSkew().time_shift_s(problem, run, theta) == 0.01
    assert shifts == sorted(shifts)  # later runs, later force


#: (effect, form, magnitude, least held-out gap shrink): the benchmark's target (85 %), but for a
#: wandering zero, whose held-out runs are at best lines between their neighbours' (half of its
#: gap stays in the benchmark's median)
OUT_OF_FAMILY = [("channel_time_skew", "clock_drift", 0.02, 0.85), ("cyclic_softening", "strain_travel", 0.08, 0.85),
                 ("sensor_offset_drift", "random_walk", 40.0, 0.5), ("coulomb_friction", "stribeck", 12.0, 0.85)]


@pytest.mark.parametrize("effect, form, magnitude, shrink", OUT_OF_FAMILY, ids=[f for _, f, _, _ in OUT_OF_FAMILY])
def test_an_effect_in_a_form_the_library_lacks_is_named_alone_and_explained(effect, form, magnitude, shrink):
    """Forms from the independent generator (no library formula): without the richer forms the
    first three named a spurious extra effect or nothing, and the fourth kept a fifth of its gap."""
    from monitor.datasets.out_of_family import simulate_out_of_family

    case = simulate_out_of_family(effect, form, magnitude, noise_N=NOISE_N, seed=7050)
    result = Discovery().fit(case.record)
    assert result.effects == (effect,)
    assert result.gap_shrink >= shrink


def test_an_effect_of_a_model_started_from_keeps_its_form(clean):
    from monitor.discovery.pinned import PinnedEffect

    problem = TimeProblem(clean)
    richer = CoulombFriction().time_refinements(problem)[-1]
    pinned = PinnedEffect(CoulombFriction(), richer.time_parameters(problem), richer.time_settings(problem))
    assert pinned.form == richer.form and pinned.time_refinements(problem) == ()
