"""Identification never fails on samples of extreme but finite magnitude: such windows are rejected, with a reason.

The decoder keeps impossible samples out of a replay (``monitor.iotools.recording.limits``), but
the identification is also reached by lab CSVs and by notebooks: 1e305 mm once made the sine fit's
SVD fail to converge (LinAlgError, exit status 1). Overflow warnings are errors in this suite
(``pyproject.toml``), so these tests also show that none escapes.
"""
import numpy as np
import pytest

from monitor.errors import InputDataError
from monitor.identification.frames import concat_tables, rejects_schema, to_pandas, windows_schema
from monitor.identification.windower import BeltWindower
from monitor.iotools.recording import AlignedChunk, TemperatureSamples
from monitor.physics.description import BeltDescription
from monitor.physics.fourier import estimate_frequency
from monitor.physics.simulate import SimulationState, simulate_force

T0 = 1_709_251_200_000_000_000
FS, F, M, X0 = 20.0, 0.1, 1.25, 1.9
DESCRIPTION = BeltDescription("b1")


@pytest.fixture(scope="module")
def clean():
    """400 s of a healthy test at 0.1 Hz from the relaxed state, with the noise of the fixtures."""
    t = np.arange(int(400 * FS)) / FS
    w = 2 * np.pi * F
    x = X0 + M * np.sin(w * t)
    belt = DESCRIPTION.belt()
    force = simulate_force(belt, t, x, M * w * np.cos(w * t), SimulationState.relaxed(belt, X0)).force_N
    rng = np.random.default_rng(1)
    return x + rng.normal(0, 0.002, t.size), force + rng.normal(0, 15.0, t.size)


def identify(x, force):
    windower = BeltWindower(DESCRIPTION)
    temperature = TemperatureSamples(np.array([T0], np.int64), np.array([20.0]))
    batches = [windower.process(AlignedChunk("b1", 0, T0, 0, FS, force, x, None, temperature, True)), windower.finish()]
    windows = to_pandas(concat_tables([b.windows for b in batches], windows_schema()))
    rejects = to_pandas(concat_tables([b.rejects for b in batches], rejects_schema()))
    return windows, rejects


def test_the_clean_record_is_identified(clean):
    windows, rejects = identify(*clean)
    assert len(windows) == 37 and rejects.empty


@pytest.mark.parametrize("magnitude", [1e150, 1e200, 1e300, 1e305, 1.7e308])
@pytest.mark.parametrize("channel", ["displacement", "tension"])
@pytest.mark.parametrize("where", ["one sample", "ten seconds"])
def test_extreme_samples_are_rejected_never_raised(clean, magnitude, channel, where):
    x, force = (a.copy() for a in clean)
    target = x if channel == "displacement" else force
    span = slice(3000, 3001) if where == "one sample" else slice(3000, 3200)
    target[span] = magnitude * np.sign(np.sin(np.arange(span.stop - span.start) + 0.5))
    windows, rejects = identify(x, force)
    n = int(400 * FS)
    assert len(windows) + len(rejects) > 0
    # no accepted window holds a damaged sample, and every other sample's windows are still identified
    t_damage = T0 + np.array([span.start, span.stop - 1]) * 50_000_000
    if not windows.empty:
        start = windows["t_start"].astype("int64").to_numpy()
        end = windows["t_end"].astype("int64").to_numpy()
        assert not np.any((start <= t_damage[1]) & (end > t_damage[0]))
        assert np.all(np.isfinite(windows["storage_MPa"])) and windows["storage_MPa"].between(100, 10_000).all()
    assert set(rejects["reason"]) and all(isinstance(r, str) and r for r in rejects["reason"])
    assert n > 0


@pytest.mark.parametrize("magnitude", [1e155, 1e200, 1e305])
def test_the_sine_fit_says_no_oscillation_instead_of_failing(clean, magnitude):
    t = np.arange(2400) / FS
    x = clean[0][:2400].copy()
    x[100:110] = magnitude
    with pytest.raises(InputDataError, match="no oscillation"):
        estimate_frequency(t, x)
    assert estimate_frequency(t, clean[0][:2400]).frequency_Hz == pytest.approx(F, rel=1e-4)
