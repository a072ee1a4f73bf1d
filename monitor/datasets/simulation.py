"""Simulating a scenario into a recording with its truth.

:func:`write_scenario` simulates every belt of a :class:`monitor.datasets.scenario.Scenario`
with the exact time-domain model (:func:`monitor.physics.simulate.simulate_force`, the model of
docs/physics.md §1), measures it (noise and faults, :func:`monitor.datasets.faults.measure`)
and writes an MCAP recording in the format of docs/contract.md
(:class:`monitor.iotools.recording.writer.RecordingWriter`) with ``<stem>.truth.parquet`` beside
it (:func:`truth_path_for`).

The rubber's parameters follow the paper's combined law P(M, f, T)
(:meth:`monitor.physics.laws.CombinedLaw.predict`) at the current amplitude, frequency and
temperature, evaluated once per simulation step of at most ``truth_step_s`` (60 s) and at each
schedule step, degummed by :class:`monitor.datasets.degumming.Degumming`; the internal state of
the matrix carries over from step to step. Each burst starts from the matrix relaxed at the
offset ``x0`` (the belt held at its pretension), so it begins with a start-up transient;
continuous logging is one motion, simulated an hour at a time.

Truth (``<stem>.truth.parquet``): one row per simulation step (at most a minute of logged
time): ``time`` (midpoint), ``t_start``, ``t_end``, ``belt_id``, ``burst``, ``amplitude_mm``,
``frequency_Hz``, ``offset_mm``, ``temperature_C``, ``E_m1_MPa``, ``E_m2_MPa``,
``eta_m_MPa_s``, ``relaxed_MPa`` (q0), ``storage_MPa`` (E'), ``loss_MPa`` (E''),
``tan_delta``, ``stiffness_loss`` (the debonded fraction d), ``gain_error``, ``faults`` (the
kinds of the faults whose span overlaps the step, comma separated), ``law_extrapolated``.

A belt given a discovered model (:meth:`monitor.datasets.scenario.Scenario.with_model`,
``simulate --model``) is simulated by it instead: each burst is one run of the model
(:func:`monitor.discovery.prediction.predict_force`, the rubber relaxed at the burst's first
displacement), driven by the scheduled displacement at the step's temperature. Its truth rows
give the model's linear rubber at the step (every branch and stiffness factor;
``E_m1_MPa, E_m2_MPa, eta_m_MPa_s`` the standard linear solid with the same ``q0, E', E''``
at the step's frequency), ``law_extrapolated`` true outside the data the model was fitted on,
and two more columns name it: ``model`` (the model file) and ``model_effects`` (its effects,
comma separated). Recordings of scenarios without a model are unchanged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from monitor.datasets.faults import Measured, apply_temperature_faults, measure
from monitor.datasets.parsing import NS
from monitor.datasets.scenario import BeltScenario, Scenario
from monitor.datasets.schedule import measurement_key, schedule_key
from monitor.discovery.prediction import predict_force, time_model_moduli
from monitor.errors import ConfigError
from monitor.iotools.files import atomic_output
from monitor.iotools.recording.payload import encode_block, encode_packed, encode_scalar
from monitor.iotools.recording.writer import RecordingWriter
from monitor.physics.laws import CombinedLaw
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["write_scenario", "truth_path_for"]

#: Longest piece of a continuous recording simulated at once (s).
_PIECE_S = 3600.0
#: Named in the header of the recordings written.
_LIBRARY = "belt-monitor simulate"


def truth_path_for(recording_path: str | Path) -> Path:
    """Where :func:`write_scenario` puts the truth of a recording: ``<stem>.truth.parquet``."""
    path = Path(recording_path)
    return path.with_name(f"{path.stem}.truth.parquet")


def write_scenario(scenario: Scenario, out_path: str | Path) -> tuple[Path, Path]:
    """Simulate a scenario; write the recording and its truth.

    Both files are written through :func:`monitor.iotools.files.atomic_output`: if the
    simulation fails or is interrupted, neither is left half-written and files already at those
    paths are kept. The recording is renamed into place first, then the truth.

    Parameters
    ----------
    scenario : Scenario
    out_path : path
        The MCAP file to write; the truth goes to ``<stem>.truth.parquet`` beside it.

    Returns
    -------
    (recording path, truth path)

    Raises
    ------
    ConfigError
        The scenario logs nothing, or its schedules leave the model's domain.
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    truth_path = truth_path_for(out_path)
    fmt = scenario.recording
    laws = {source: CombinedLaw.from_paper(source) for source in {b.rubber_law for b in scenario.belts} if source}
    rows = []
    with atomic_output(truth_path) as truth_tmp:
        with RecordingWriter(out_path, fmt.shape, compression=fmt.compression, chunk_bytes=fmt.chunk_bytes,
                             library=_LIBRARY) as out:
            channels = {}
            for belt in scenario.belts:
                for channel, cid in out.add_belt(belt.description).items():
                    channels[belt.belt_id, channel] = cid
            for topic in fmt.extra_topics:
                channels[None, topic] = out.add_topic(topic)
            for messages, belt_rows in _simulate(scenario, laws, channels):
                out.add_messages(messages)
                rows.extend(belt_rows)
            _truth_frame(rows, scenario).to_parquet(truth_tmp, index=False)
    return out_path, truth_path


def _simulate(scenario: Scenario, laws: dict, channels: dict):
    """``(messages, truth rows)`` of each simulated piece, messages in time order."""
    fs = scenario.recording.sample_rate_Hz
    continuous = scenario.logging.mode == "continuous"
    stuck = {b.belt_id: {} for b in scenario.belts}  # values of stuck faults, kept across bursts
    for burst_index, t0, t1 in scenario.intervals():
        carries = {b.belt_id: None for b in scenario.belts}
        pieces = _pieces(scenario, t0, t1)
        for piece_index, (p0, p1) in enumerate(pieces):
            extra = continuous and piece_index < len(pieces) - 1
            messages, rows = [], []
            for belt_index, belt in enumerate(scenario.belts):
                piece, carries[belt.belt_id] = _simulate_piece(
                    scenario, belt, belt_index, burst_index, p0, p1, laws.get(belt.rubber_law),
                    carries[belt.belt_id], extra)
                if piece is None:
                    continue
                rng = np.random.default_rng(measurement_key(scenario.seed, belt_index, burst_index, piece_index))
                measured = measure(belt.faults, piece.t_s, piece.tension, piece.displacement, rng, fs,
                                   stuck[belt.belt_id], belt.noise.tension_N, belt.noise.displacement_mm)
                temperature = _temperature_samples(scenario, belt, belt_index, burst_index, p0, p1, rng,
                                                   stuck[belt.belt_id])
                messages.extend(_messages(piece.t_s, measured, belt.belt_id, scenario, channels, temperature))
                rows.extend(_truth_rows(piece, belt))
            messages.extend(_extra_topic_messages(scenario, channels, p0, p1))
            messages.sort(key=lambda m: m[0])
            yield messages, rows


@dataclass
class _Piece:
    """True samples of one logged interval (or piece of one) of one belt, and its truth rows."""

    t_s: np.ndarray  # s from scenario start, true sampling instants
    displacement: np.ndarray
    tension: np.ndarray
    truth: list


def _simulate_piece(scenario: Scenario, belt: BeltScenario, belt_index: int, burst: int, t0: float, t1: float,
                    law: CombinedLaw | None, carry: tuple | None, extra_sample: bool):
    """Simulate samples in ``[t0, t1)`` of one belt.

    ``carry`` is ``(state, phase)`` at ``t0`` (``None``: start relaxed at the offset, phase 0).
    With ``extra_sample`` one more sample is simulated at ``t1`` to hand the state and phase
    over to the next piece; it is not returned.
    """
    fs = scenario.recording.sample_rate_Hz
    n_own = int(math.floor((t1 - t0) * fs + 1e-9))
    n = n_own + (1 if extra_sample else 0)
    if n < 2:
        return None, carry
    t = t0 + np.arange(n) / fs
    # simulation steps: at most truth_step_s, and at every schedule step
    cuts = set(range(0, n, max(int(round(scenario.truth_step_s * fs)), 1)))
    for sched in belt.schedule.values():
        for ts in sched.step_times():
            if t0 < ts < t1:
                cuts.add(int(math.ceil((ts - t0) * fs - 1e-9)))
    cuts = sorted(c for c in cuts if c < n - 1) + [n - 1]
    x = np.empty(n)
    force = np.empty(n)
    state, phase = carry if carry is not None else (None, 0.0)
    truth = []
    steps = []  # a discovered model's: (a, truth row without the rubber) of each step

    def at(var: str, when: float) -> float:
        return belt.schedule[var].value(when, burst, scenario.start_ns, schedule_key(scenario.seed, belt_index, var))

    for a, b in zip(cuts[:-1], cuts[1:]):
        ta, tb = float(t[a]), float(t[b])
        # the step's truth covers [ta, tb); the last one owned runs to the end of the piece
        t_end = t0 + n_own / fs if b >= n_own else tb
        M, f, x0 = at("amplitude_mm", ta), at("frequency_Hz", ta), at("offset_mm", ta)
        mid = 0.5 * (ta + t_end)
        T = at("temperature_C", mid)
        if not (M > 0 and f > 0):
            raise ConfigError(f"belt {belt.belt_id}: amplitude and frequency must be > 0 (got M={M}, f={f})")
        if belt.model is not None:
            ph = phase + 2 * np.pi * f * (t[a : b + 1] - ta)
            x[a : b + 1] = x0 + M * np.sin(ph)
            phase = float(ph[-1])
            steps.append((a, b, {"t_start_s": ta, "t_end_s": t_end, "burst": burst, "amplitude_mm": M,
                                 "frequency_Hz": f, "offset_mm": x0, "temperature_C": T}))
            continue
        if law is not None:
            prediction = law.predict(M, f, T)
            try:
                rubber = prediction.rubber()
            except ValueError:
                raise ConfigError(
                    f"belt {belt.belt_id}: the law gives no valid rubber at M={M}, f={f}, T={T}") from None
            extrapolated = bool(np.asarray(prediction.extrapolated))
        else:
            rubber, extrapolated = belt.rubber, False
        d = float(belt.degumming.fraction(mid)) if belt.degumming is not None else 0.0
        if d > 0:
            rubber = belt.degumming.apply(rubber, d)
        model = belt.description.belt(rubber)
        seg_t = t[a : b + 1]
        omega = 2 * np.pi * f
        ph = phase + omega * (seg_t - ta)
        xs = x0 + M * np.sin(ph)
        vs = M * omega * np.cos(ph)
        if state is None:
            state = SimulationState.relaxed(model, xs[0])
        sim = simulate_force(model, seg_t, xs, vs, state)
        state = sim.final_state
        x[a : b + 1] = xs
        force[a : b + 1] = sim.force_N
        phase = float(ph[-1])
        if a < n_own:
            truth.append({
                "t_start_s": ta, "t_end_s": t_end,
                "burst": burst, "amplitude_mm": M, "frequency_Hz": f, "offset_mm": x0, "temperature_C": T,
                "E_m1_MPa": rubber.E_m1_MPa, "E_m2_MPa": rubber.E_m2_MPa, "eta_m_MPa_s": rubber.eta_m_MPa_s,
                "relaxed_MPa": rubber.q0, "storage_MPa": float(rubber.storage_modulus(omega)),
                "loss_MPa": float(rubber.loss_modulus(omega)), "tan_delta": float(rubber.loss_factor(omega)),
                "stiffness_loss": d, "law_extrapolated": extrapolated,
            })
    if belt.model is not None:
        force[:], truth = _model_force(belt, t, x, steps, n_own)
    own = slice(0, n_own)
    return _Piece(t[own], x[own], force[own], truth), (state, phase)


def _model_force(belt: BeltScenario, t: np.ndarray, x: np.ndarray, steps: list, n_own: int) -> tuple[np.ndarray, list]:
    """Force of one burst simulated by the belt's discovered model (one run of it,
    :func:`monitor.discovery.prediction.predict_force`), and the truth rows of its steps: the
    model's linear rubber at each step (:func:`monitor.discovery.prediction.time_model_moduli`)."""
    model = belt.model
    temperature = np.empty(t.size)
    for a, b, row in steps:
        temperature[a : b + 1] = row["temperature_C"]
    prediction = predict_force(model, t, x, temperature, belt=belt.description)
    domain = model.domain
    truth = []
    for a, b, row in steps:
        if a >= n_own:
            continue
        f, T = row["frequency_Hz"], row["temperature_C"]
        cycles = (0.5 * (row["t_start_s"] + row["t_end_s"]) - t[0]) * prediction.frequency_Hz
        rubber = time_model_moduli(model, f, prediction.amplitude_mm, T, cycles)
        outside = any(span is not None and not (span[0] - 1e-9 <= value <= span[1] + 1e-9) for value, span in (
            (f, domain.get("frequency_Hz")), (row["amplitude_mm"], domain.get("amplitude_mm")),
            (T, domain.get("temperature_C"))))
        truth.append({**row, "E_m1_MPa": rubber.E_m1_MPa, "E_m2_MPa": rubber.E_m2_MPa,
                      "eta_m_MPa_s": rubber.eta_m_MPa_s, "relaxed_MPa": rubber.relaxed_MPa,
                      "storage_MPa": rubber.storage_MPa, "loss_MPa": rubber.loss_MPa,
                      "tan_delta": rubber.loss_MPa / rubber.storage_MPa, "stiffness_loss": 0.0,
                      "law_extrapolated": bool(outside or prediction.extrapolated),
                      "model": belt.model_name, "model_effects": ",".join(model.effects)})
    return prediction.force_N, truth


def _messages(t_s: np.ndarray, measured: Measured, belt_id: str, scenario: Scenario, channels: dict,
              temperature: tuple) -> list:
    """``(log_time_ns, channel_id, payload)`` of one piece of one belt."""
    fmt = scenario.recording
    fs = fmt.sample_rate_Hz
    start_ns = scenario.start_ns
    stamps = start_ns + np.round((t_s + measured.stamp_offset_s) * NS).astype(np.int64)
    out = []
    for channel, values in (("tension", measured.tension_N), ("displacement", measured.displacement_mm)):
        cid = channels[belt_id, channel]
        present = measured.present[channel]
        if fmt.message == "scalar":
            for i in np.flatnonzero(present):
                t = int(stamps[i])
                out.append((t, cid, encode_scalar(t, float(values[i]))))
            continue
        size = fmt.block_samples
        index = np.arange(values.size)
        # blocks: at most `size` samples, cut at multiples of `size` and where samples are missing
        before = np.concatenate([[False], present[:-1]])
        after = np.concatenate([present[1:], [False]])
        starts = np.flatnonzero(present & (~before | (index % size == 0)))
        run_ends = np.flatnonzero(present & ~after) + 1
        ends = np.minimum(run_ends[np.searchsorted(run_ends, starts, side="right")], (starts // size + 1) * size)
        for a, b in zip(starts.tolist(), ends.tolist()):
            t = int(stamps[a])
            chunk = values[a:b]
            payload = encode_packed(t, fs, chunk, fmt.dtype) if fmt.message == "packed" else encode_block(t, fs, chunk)
            out.append((t, cid, payload))
    temp_times, temp_values = temperature
    cid = channels[belt_id, "temperature"]
    for when, value in zip(temp_times, temp_values):
        t = start_ns + int(round(when * NS))
        out.append((t, cid, encode_scalar(t, float(value))))
    return out


def _extra_topic_messages(scenario: Scenario, channels: dict, t0: float, t1: float) -> list:
    """``(log_time_ns, channel_id, payload)`` of the unrelated topics in ``[t0, t1)``: the
    logger's own, written once whatever the number of belts, at the temperature's instants."""
    out = []
    for t_s in _slow_sample_times(scenario, t0, t1):
        t = scenario.start_ns + int(round(t_s * NS))
        out.extend((t, channels[None, topic], encode_scalar(t, 1.0)) for topic in scenario.recording.extra_topics)
    return out


def _pieces(scenario: Scenario, t0: float, t1: float) -> list[tuple[float, float]]:
    """Continuous logging is simulated an hour at a time (state carried); a burst at once."""
    if scenario.logging.mode != "continuous":
        return [(t0, t1)]
    fs = scenario.recording.sample_rate_Hz
    step = round(_PIECE_S * fs) / fs
    edges = [t0 + k * step for k in range(int(math.ceil((t1 - t0) / step - 1e-9)))] + [t1]
    return list(zip(edges[:-1], edges[1:]))


def _slow_sample_times(scenario: Scenario, t0: float, t1: float) -> np.ndarray:
    """Times (s from start) in ``[t0, t1)`` of the slow topics: every ``temperature_every_s``."""
    every = scenario.recording.temperature_every_s
    return np.arange(math.ceil(t0 / every - 1e-9) * every, t1, every)


def _temperature_samples(scenario: Scenario, belt: BeltScenario, belt_index: int, burst_index: int, t0: float,
                         t1: float, rng: np.random.Generator, stuck: dict) -> tuple[np.ndarray, np.ndarray]:
    """Measured temperature samples ``(times_s, values_C)`` of one piece of one belt."""
    times = _slow_sample_times(scenario, t0, t1)
    key = schedule_key(scenario.seed, belt_index, "temperature_C")
    sched = belt.schedule["temperature_C"]
    values = np.array([sched.value(ts, burst_index, scenario.start_ns, key) for ts in times])
    if belt.noise.temperature_C and values.size:
        values = values + rng.normal(0.0, belt.noise.temperature_C, values.size)
    return apply_temperature_faults(belt.faults, times, values, rng, stuck)


def _truth_rows(piece: _Piece, belt: BeltScenario) -> list:
    rows = []
    for row in piece.truth:
        a, b = row["t_start_s"], row["t_end_s"]
        mid = 0.5 * (a + b)
        active = sorted({f.kind for f in belt.faults if f.start_s < b and f.end_s > a})
        g = sum(f.param("gain") for f in belt.faults if f.kind == "gain" and f.start_s <= mid < f.end_s)
        rows.append({**row, "belt_id": belt.belt_id, "gain_error": float(g), "faults": ",".join(active)})
    return rows


def _truth_frame(rows: list, scenario: Scenario) -> pd.DataFrame:
    frame = pd.DataFrame(rows)
    if frame.empty:
        raise ConfigError("the scenario logs nothing (no burst long enough for two samples)")
    frame = frame.sort_values(["belt_id", "t_start_s"], kind="stable")

    def to_time(seconds) -> pd.DatetimeIndex:
        return pd.to_datetime(scenario.start_ns + np.round(np.asarray(seconds) * NS).astype(np.int64), unit="ns",
                              utc=True)

    out = pd.DataFrame({
        "time": to_time(0.5 * (frame["t_start_s"] + frame["t_end_s"])),
        "t_start": to_time(frame["t_start_s"]),
        "t_end": to_time(frame["t_end_s"]),
        "belt_id": frame["belt_id"].astype("string"),
        "burst": frame["burst"].astype("int64"),
    })
    for column in ("amplitude_mm", "frequency_Hz", "offset_mm", "temperature_C", "E_m1_MPa", "E_m2_MPa",
                   "eta_m_MPa_s", "relaxed_MPa", "storage_MPa", "loss_MPa", "tan_delta", "stiffness_loss",
                   "gain_error"):
        out[column] = frame[column].to_numpy(dtype=np.float64)
    out["faults"] = frame["faults"].astype("string").to_numpy()
    out["law_extrapolated"] = frame["law_extrapolated"].astype(bool).to_numpy()
    if "model" in frame.columns:  # belts simulated by a discovered model (the others: null)
        out["model"] = frame["model"].astype("string").to_numpy()
        out["model_effects"] = frame["model_effects"].astype("string").to_numpy()
    return out.sort_values(["time", "belt_id"], kind="stable", ignore_index=True)
