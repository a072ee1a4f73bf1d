"""Windows of whole periods, the start-up transient, epochs, every quality gate, temperature."""
import math

import numpy as np
import pandas as pd
import pytest

from monitor.errors import ConfigError
from monitor.identification.frames import concat_tables, rejects_schema, to_pandas, windows_schema
from monitor.identification.gates import GATE_REASONS
from monitor.identification.settings import WindowSettings
from monitor.identification.windower import BeltWindower
from monitor.iotools.recording import AlignedChunk, TemperatureSamples
from monitor.physics.description import BeltDescription
from monitor.physics.model import SECTION4_RUBBER, TABLE_RUBBER
from monitor.physics.simulate import SimulationState, simulate_force

T0 = 1_709_251_200_000_000_000
FS = 20.0
DESCRIPTION = BeltDescription("b1")


def signals(duration_s, f=0.1, M=1.25, x0=1.9, rubber=TABLE_RUBBER, noise_N=15.0, noise_mm=0.002, seed=0,
            steps=()):
    """Displacement and force from rest at x0; ``steps`` = [(time_s, f, M)] changes in the motion."""
    n = int(duration_s * FS)
    t = np.arange(n) / FS
    freq = np.full(n, f)
    amp = np.full(n, M)
    for ts, fs_, Ms in steps:
        freq[t >= ts] = fs_
        amp[t >= ts] = Ms
    phase = np.concatenate([[0.0], np.cumsum(2 * np.pi * freq[:-1] / FS)])
    x = x0 + amp * np.sin(phase)
    v = amp * 2 * np.pi * freq * np.cos(phase)
    belt = DESCRIPTION.belt(rubber)
    force = simulate_force(belt, t, x, v, SimulationState.relaxed(belt, x0)).force_N
    rng = np.random.default_rng(seed)
    return x + rng.normal(0, noise_mm, n), force + rng.normal(0, noise_N, n), belt


def chunks(x, force, size=None, jitter=None, temperature=None, segment=0):
    size = size or x.size
    temp = TemperatureSamples(np.array([T0], np.int64), np.array([20.0])) if temperature is None else temperature
    out = []
    for a in range(0, x.size, size):
        b = min(a + size, x.size)
        out.append(AlignedChunk("b1", segment, T0, a, FS, force[a:b], x[a:b],
                                None if jitter is None else jitter[a:b].astype(np.float32), temp, b == x.size))
    return out


def run(parts, settings=None):
    windower = BeltWindower(DESCRIPTION, settings)
    batches = [windower.process(c) for c in parts] + [windower.finish()]
    windows = to_pandas(concat_tables([b.windows for b in batches], windows_schema()))
    rejects = to_pandas(concat_tables([b.rejects for b in batches], rejects_schema()))
    return windows, rejects


def truth(belt, f):
    w = 2 * np.pi * f
    r = belt.rubber
    return {"relaxed_MPa": r.q0, "storage_MPa": float(r.storage_modulus(w)), "loss_MPa": float(r.loss_modulus(w)),
            "E_m1_MPa": r.E_m1_MPa}


def test_clean_windows_count_skip_and_accuracy():
    x, force, belt = signals(400.0)
    windows, rejects = run(chunks(x, force))
    L = 200  # 20 Hz / 0.1 Hz
    skip = max(int(10 * FS), L)  # transient_s = 10 s, one period: 10 s
    assert rejects.empty
    assert len(windows) == (x.size - skip) // L - 3 + 1
    first = (windows["t_start"].iloc[0].value - T0) / 1e9
    assert first == pytest.approx(skip / FS, abs=1 / FS)
    assert np.max(np.abs(windows["frequency_Hz"] - 0.1) / windows["frequency_se_Hz"]) < 5
    n = len(windows)
    for name, value in truth(belt, 0.1).items():
        z = (windows[name] - value) / windows[f"{name}_se"]
        # Gaussian standard errors: no |z| above 5; the mean of n windows overlapping by 2/3 has a
        # standard error of about sqrt(3/n)
        assert np.max(np.abs(z)) < 5, name
        assert abs(z.mean()) < 4 * math.sqrt(3 / n), name


def test_the_transient_skip_is_needed():
    # section-4 rubber, tau = 2 s: a window that starts with the motion is biased
    x, force, belt = signals(200.0, rubber=SECTION4_RUBBER, noise_N=1.0, noise_mm=1e-4)
    no_skip = WindowSettings(transient_s=0.0, transient_periods=0.0)
    windows, _ = run(chunks(x, force), no_skip)
    skipped, _ = run(chunks(x, force))
    value = truth(belt, 0.1)["relaxed_MPa"]
    z_first = abs(windows["relaxed_MPa"].iloc[0] - value) / windows["relaxed_MPa_se"].iloc[0]
    z_skipped = abs(skipped["relaxed_MPa"].iloc[0] - value) / skipped["relaxed_MPa_se"].iloc[0]
    assert z_first > 5 and z_skipped < 5


def test_chunking_does_not_change_the_result():
    x, force, _ = signals(300.0, steps=[(150.0, 0.12, 1.25)])
    whole, whole_rejects = run(chunks(x, force))
    parts, parts_rejects = run(chunks(x, force, size=333))
    pd.testing.assert_frame_equal(whole, parts)
    pd.testing.assert_frame_equal(whole_rejects, parts_rejects)


def _rejected(rejects, reason):
    return rejects[rejects["reason"] == reason]


def _time(i):
    return pd.Timestamp(T0 + int(round(i / FS * 1e9)), unit="ns", tz="UTC")


@pytest.mark.parametrize("fault", ["nan", "inf", "spike"])
def test_single_bad_sample_rejects_the_windows_containing_it(fault):
    x, force, _ = signals(300.0)
    i = 3000
    force[i] = {"nan": np.nan, "inf": np.inf, "spike": force[i] + 2000.0}[fault]
    windows, rejects = run(chunks(x, force))
    reason = "spike" if fault == "spike" else "non_finite_samples"
    bad = _rejected(rejects, reason)
    assert len(bad) == 3  # K = 3 windows contain the sample
    assert all((bad["t_start"] <= _time(i)) & (bad["t_end"] > _time(i)))
    assert len(rejects) == 3 and not windows.empty


def test_flat_line_and_clipping():
    x, force, _ = signals(400.0)
    stuck = slice(3000, 3400)  # two periods stuck at one value
    force[stuck] = force[3000]
    windows, rejects = run(chunks(x, force))
    assert len(_rejected(rejects, "flat_line")) >= 2 and set(rejects["reason"]) <= {"flat_line", "clipping"}
    x, force, _ = signals(400.0)
    peak = np.percentile(force, 99)
    clip = slice(4000, 4600)
    force[clip] = np.minimum(force[clip], peak - 0.05 * (peak - force.mean()))  # saturation near the top
    windows, rejects = run(chunks(x, force))
    assert len(_rejected(rejects, "clipping")) >= 3
    assert all(_rejected(rejects, "clipping")["t_end"] > _time(4000))


def test_timing_jitter_gate():
    x, force, _ = signals(300.0)
    jitter = np.zeros(x.size)
    jitter[2500:2520] = 0.3  # intervals 30 % off where samples were interpolated
    windows, rejects = run(chunks(x, force, jitter=jitter))
    assert len(_rejected(rejects, "timing_jitter")) == 3
    assert windows["timing_jitter"].max() == 0.0


def test_noise_gates_low_r2_then_low_snr():
    x, force, _ = signals(400.0)
    amplitude = 0.5 * (np.percentile(force, 99.5) - np.percentile(force, 0.5))
    rng = np.random.default_rng(4)
    noisy = force.copy()
    noisy[3000:4000] += rng.normal(0, amplitude / 5, 1000)  # R2 ~ 1 - 1/(1 + 25/2) = 0.93
    _, rejects = run(chunks(x, noisy))
    assert len(_rejected(rejects, "low_r2")) >= 5
    weak = force.copy()
    weak[3000:4000] += rng.normal(0, amplitude / 17, 1000)  # R2 ~ 0.993 passes, SNR ~ 17 < 20
    _, rejects = run(chunks(x, weak))
    assert len(_rejected(rejects, "low_snr")) >= 3 and len(_rejected(rejects, "low_r2")) == 0


def test_harmonic_distortion_gate():
    x, force, _ = signals(300.0)
    t = np.arange(x.size) / FS
    amplitude = 0.5 * (force.max() - force.min())
    # 7 % second harmonic: above max_harmonic (5 %); it is the cause named, before the poorer SNR it brings
    force[2000:] += 0.07 * amplitude * np.sin(2 * 2 * np.pi * 0.1 * t[2000:])
    windows, rejects = run(chunks(x, force))
    assert len(_rejected(rejects, "harmonic_distortion")) > 10 and set(rejects["reason"]) == {"harmonic_distortion"}
    assert windows["force_harmonic2"].max() < 0.05


def test_amplitude_step_rejects_straddling_windows_only():
    x, force, belt = signals(400.0, steps=[(200.0, 0.1, 1.0)])  # M 1.25 -> 1.0 mm, phase continuous
    windows, rejects = run(chunks(x, force))
    straddling = _rejected(rejects, "operating_point_change")
    change = _time(200.0 * FS)
    assert len(straddling) >= 2
    assert all((straddling["t_start"] < change) & (straddling["t_end"] > change))
    after = windows[windows["t_start"] > change]
    assert len(after) > 5 and np.max(np.abs(after["amplitude_mm"] - 1.0) / after["amplitude_mm_se"]) < 5
    assert not any((windows["t_start"] < change) & (windows["t_end"] > change))


def test_frequency_step_splits_the_segment():
    x, force, belt = signals(600.0, steps=[(250.0, 0.12, 1.25)])
    windows, rejects = run(chunks(x, force))
    change = _time(250.0 * FS)
    assert len(_rejected(rejects, "frequency_change")) == 3
    assert sorted(windows["epoch"].unique()) == [0, 1]
    late = windows[windows["epoch"] == 1]
    assert np.max(np.abs(late["frequency_Hz"] - 0.12) / late["frequency_se_Hz"]) < 5 and all(late["t_start"] > change)
    value = truth(belt, 0.12)["storage_MPa"]
    z = (late["storage_MPa"] - value) / late["storage_MPa_se"]
    assert np.max(np.abs(z)) < 5
    assert not any((windows["t_start"] < change) & (windows["t_end"] > change))


def test_segments_too_short_flat_or_undersampled():
    x, force, _ = signals(35.0)  # 25 s after the skip: 2.5 periods, not one window
    windows, rejects = run(chunks(x, force))
    assert windows.empty and list(rejects["reason"]) == ["segment_too_short"]
    flat = np.full(3000, 1.9)
    windows, rejects = run(chunks(flat, np.full(3000, 3000.0)))
    assert windows.empty and set(rejects["reason"]) == {"frequency_not_found"}
    assert rejects["t_end"].max() == _time(3000)
    # 1 Hz samples of a 0.1 Hz motion: 10 per period
    x, force, _ = signals(600.0)
    slow_x, slow_f = x[::20], force[::20]
    parts = [AlignedChunk("b1", 0, T0, 0, 1.0, slow_f, slow_x, None, TemperatureSamples.empty(), True)]
    windows, rejects = run(parts)
    assert windows.empty and set(rejects["reason"]) == {"undersampled"}


def test_temperature_joined_and_flagged():
    x, force, _ = signals(200.0)
    steady = TemperatureSamples(T0 + np.arange(0, 300, 60, dtype=np.int64) * 10**9, np.full(5, 25.0))
    windows, _ = run(chunks(x, force, temperature=steady))
    assert np.allclose(windows["temperature_C"], 25.0) and set(windows["temperature_flag"]) == {"ok"}
    windows, _ = run(chunks(x, force, temperature=TemperatureSamples.empty()))
    assert windows["temperature_C"].isna().all() and set(windows["temperature_flag"]) == {"absent"}
    old = TemperatureSamples(np.array([T0 - 3600 * 10**9], np.int64), np.array([5.0]))
    windows, _ = run(chunks(x, force, temperature=old))
    assert np.allclose(windows["temperature_C"], 5.0) and set(windows["temperature_flag"]) == {"stale"}
    assert windows["temperature_age_s"].min() > 3600


def test_every_gate_has_a_description_and_settings_are_validated():
    assert set(GATE_REASONS) >= {"non_finite_samples", "flat_line", "clipping", "spike", "timing_jitter",
                                 "operating_point_change", "low_r2", "low_snr", "harmonic_distortion"}
    with pytest.raises(ConfigError):
        WindowSettings(periods=0)
    with pytest.raises(ConfigError):
        WindowSettings(min_r2=float("nan"))
    with pytest.raises(ConfigError):
        WindowSettings.from_mapping({"window_length": 3})
    with pytest.raises(ConfigError):
        WindowSettings(periods=2.5)
    assert WindowSettings.from_mapping({"periods": 4.0}).periods == 4 and isinstance(WindowSettings(periods=4.0).periods, int)
