"""Synthetic recordings and sweeps with hidden effects, returned with the truth.

The data are generated here, apart from the candidate library, from the physics of each
effect: the exact simulator (:func:`monitor.physics.simulate.simulate_force`) with rubber parameters
changed per run, extra Maxwell branches, a delayed force channel, added forces and a drifting
sensor zero. Magnitudes are in each effect's own unit (:data:`MAGNITUDE_UNITS`).

Forms (:data:`RECORDING_FORMS`): by default (``forms="physical"``) an effect is generated in a
form of its own, not the candidate extension's, wherever the physics offers one (a spread of
relaxation times, a power-law softening, an exponential stiffening, a Kraus-type amplitude
dependence); ``forms="extension"`` generates the extensions' own forms, to check that an
extension explains its effect exactly. A channel delay is a delay in both.

A recording follows a lab programme: runs on a Latin square of frequency, amplitude and
temperature (each pair of levels once), each run starting relaxed at its first displacement
and cycled ``x = x0 + M sin(w (t - t_run))``; runs are separated by rests. The same programme
can be run on a discovered model (``simulate_recording(model=...)``): the data of a model whose
truth is its parameters.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from monitor.discovery.data import Run, SweepRecord, TimeSeriesRecord
from monitor.discovery.effects import EFFECT_NAMES
from monitor.discovery.model import DiscoveredModel
from monitor.discovery.prediction import predict_force
from monitor.discovery.viscoelastic import maxwell_modulus, maxwell_stress
from monitor.physics.description import BeltDescription
from monitor.physics.laws import CombinedLaw
from monitor.physics.model import Belt, StandardLinearSolid
from monitor.physics.simulate import SimulationState, simulate_force

__all__ = ["RunPlan", "latin_square_programme", "SyntheticRecording", "simulate_recording",
           "SyntheticSweep", "simulate_sweep", "MAGNITUDE_UNITS", "TYPICAL_MAGNITUDES",
           "SWEEP_MAGNITUDE_UNITS", "SWEEP_TYPICAL_MAGNITUDES", "RECORDING_FORMS", "SWEEP_FORMS"]

#: How each effect is generated in a recording with ``forms="physical"``, against the
#: candidate extension's form (:mod:`monitor.discovery.effects`).
RECORDING_FORMS = {
    "temperature_dependence": "moduli x exp(-a (T - 20 degC)), eta_m x exp(-2 a (T - 20 degC)) "
                              "(extension: a quadratic factor and an Arrhenius-like time shift)",
    "amplitude_dependence": "Kraus-type factor 1 + a (K(M) - K(1.1 mm)) / S, K = 1/(1 + (M/1 mm)^1.2), S its mean "
                            "fall per mm over 0.75-1.5 mm (extension: quadratic in M, exact through three levels)",
    "frequency_dependence": "five Maxwell branches spread over +-0.3 decade around tau_2 (extension: one branch)",
    "stiffening_nonlinearity": "force ~ x (cosh(x / 2 mm) - 1) (extension: strain^2 and strain^3)",
    "coulomb_friction": "F_c tanh(v / 1 um/s) (extension: F_c sign(v))",
    "channel_time_skew": "force sampled skew late (the extension's own form: the effect is a delay)",
    "cyclic_softening": "1 + s (1 + N/2)^-2 over the cycles N of a run (extension: 1 + s exp(-N/N_s))",
    "sensor_offset_drift": "a sine of period 2-4 times the recording (extension: Legendre polynomials, degree 3)",
}
#: The same for sweeps.
SWEEP_FORMS = {
    "temperature_dependence": "WLF shift (extension: a polynomial shift)",
    "frequency_dependence": "two extra Maxwell branches (extension: a Prony spectrum, four branches per decade)",
    "channel_time_skew": "E* exp(-i w skew) (the extension's own form)",
    "amplitude_dependence": "the Kraus-type factor of RECORDING_FORMS (extension: linear in M)",
}
_FORMS = ("physical", "extension")
#: Kraus-type amplitude dependence: critical amplitude (mm) and exponent 2m.
_KRAUS_AMPLITUDE_MM, _KRAUS_EXPONENT = 1.0, 1.2
#: Spread of the relaxation times of the physical frequency dependence (decades either side).
_SPECTRUM_SPREAD = 0.3
#: Cycles of the physical (power-law) softening, and the scale of the physical stiffening (mm).
_POWER_LAW_CYCLES, _STIFFENING_SCALE_MM = 2.0, 2.0

#: Unit of the magnitude of each hidden effect in a recording.
MAGNITUDE_UNITS = {
    "temperature_dependence": "relative change of the rubber moduli per degC (eta_m changes twice as fast)",
    "amplitude_dependence": "relative fall of the rubber stiffness per mm of amplitude (mean over 0.75-1.5 mm)",
    "frequency_dependence": "modulus of the extra Maxwell branches (together) relative to the first",
    "stiffening_nonlinearity": "extra force at 3 mm relative to the linear elastic force",
    "coulomb_friction": "friction force, N",
    "channel_time_skew": "delay of the force channel, s",
    "cyclic_softening": "extra rubber stiffness at the start of a run, relative",
    "sensor_offset_drift": "peak drift of the force zero, N",
}

#: Three magnitudes per effect (small, medium, large) used by tests and the benchmark.
TYPICAL_MAGNITUDES = {
    "temperature_dependence": (0.004, 0.008, 0.016),
    "amplitude_dependence": (0.06, 0.12, 0.24),
    "frequency_dependence": (0.15, 0.3, 0.6),
    "stiffening_nonlinearity": (0.01, 0.02, 0.04),
    "coulomb_friction": (6.0, 12.0, 24.0),
    "channel_time_skew": (0.02, 0.04, 0.08),
    "cyclic_softening": (0.04, 0.08, 0.16),
    "sensor_offset_drift": (10.0, 20.0, 40.0),
}


@dataclass(frozen=True)
class RunPlan:
    """One run of a lab programme."""

    frequency_Hz: float
    amplitude_mm: float
    temperature_C: float
    offset_mm: float = 1.9
    cycles: float = 5.0


def latin_square_programme(
    frequencies_Hz=(0.04, 0.08, 0.16), amplitudes_mm=(0.75, 1.1, 1.5), temperatures_C=(0.0, 20.0, 40.0),
    cycles: float = 5.0,
) -> tuple[RunPlan, ...]:
    """Runs ``(f_i, M_j, T_(i+j) mod n)``: every pair of levels once, ``n^2`` runs."""
    n = len(frequencies_Hz)
    if not (len(amplitudes_mm) == len(temperatures_C) == n):
        raise ValueError("a Latin square needs as many levels of each factor")
    return tuple(
        RunPlan(frequencies_Hz[i], amplitudes_mm[j], temperatures_C[(i + j) % n], cycles=cycles)
        for i in range(n) for j in range(n)
    )


@dataclass(frozen=True)
class SyntheticRecording:
    """A generated recording and what was hidden in it.

    Attributes
    ----------
    record : TimeSeriesRecord
    hidden : dict
        ``{effect name: magnitude}`` (``None`` for the effects of a simulated discovered model).
    truth : dict
        Every generating parameter (noise, rubber, effect details; for a discovered model, the
        model and its parameter values).
    """

    record: TimeSeriesRecord
    hidden: dict
    truth: dict = field(default_factory=dict)


def _check_names(effects: Mapping[str, float], known) -> None:
    unknown = set(effects) - set(known)
    if unknown:
        raise ValueError(f"unknown effect(s) {', '.join(sorted(unknown))}")


def simulate_recording(
    effects: Mapping[str, float] | None = None,
    noise_N: float = 15.0,
    seed: int = 0,
    programme: tuple[RunPlan, ...] | None = None,
    belt: Belt | None = None,
    sample_rate_Hz: float = 10.0,
    displacement_noise_mm: float = 0.001,
    rest_s: float = 60.0,
    law: CombinedLaw | None = None,
    forms: str = "physical",
    model: DiscoveredModel | None = None,
) -> SyntheticRecording:
    """A lab recording of ``belt`` with hidden ``effects`` and white force noise.

    Parameters
    ----------
    effects : mapping, optional
        ``{name: magnitude}`` (units :data:`MAGNITUDE_UNITS`); none by default.
    noise_N : float
        Standard deviation of the force noise.
    seed : int
        Seeds every random choice (noise, drift shape, skew sign, second relaxation time).
    programme : tuple of RunPlan, optional
        Default :func:`latin_square_programme`.
    belt : Belt, optional
        Default ``Belt()`` (section-4 rubber, ``tau`` about 2 s).
    sample_rate_Hz, displacement_noise_mm, rest_s : float
    law : CombinedLaw, optional
        Take each run's rubber from this law at the run's amplitude, frequency and temperature
        (the effects then act on top of it) instead of ``belt.rubber``.
    forms : {"physical", "extension"}
        Forms of the effects (module notes, :data:`RECORDING_FORMS`).
    model : DiscoveredModel, optional
        Simulate this discovered model of a recording instead (its base and its effects, each
        run one run of it, :func:`monitor.discovery.prediction.predict_force`); ``effects``,
        ``law`` and ``belt.rubber`` are then not used (``belt`` gives the geometry and cords).
        The truth is the model (``truth["model"]``) and its parameter values.

    Returns
    -------
    SyntheticRecording
    """
    effects = dict(effects or {})
    _check_names(effects, EFFECT_NAMES)
    if forms not in _FORMS:
        raise ValueError(f"forms must be one of {', '.join(_FORMS)}")
    if model is not None:
        if effects or law is not None:
            raise ValueError("simulate a model, or hide effects in a rubber (or a law), not both")
        return _simulate_model(model, noise_N, seed, programme or latin_square_programme(), belt or Belt(),
                               sample_rate_Hz, displacement_noise_mm, rest_s)
    physical = forms == "physical"
    rng = np.random.default_rng(seed)
    programme = programme or latin_square_programme()
    belt = belt or Belt()
    g = belt.geometry
    L = g.gauge_length_mm
    rubber0 = belt.rubber
    truth: dict = {"noise_N": noise_N, "rubber": rubber0, "sample_rate_Hz": sample_rate_Hz}

    skew = 0.0
    if "channel_time_skew" in effects:
        skew = effects["channel_time_skew"] * rng.choice([-1.0, 1.0])
        truth["skew_s"] = skew
    extra_taus = ()
    if "frequency_dependence" in effects:
        tau2 = float(rubber0.relaxation_time_s * 10 ** rng.uniform(0.6, 1.1))
        truth["second_relaxation_time_s"] = tau2
        spread = np.linspace(-_SPECTRUM_SPREAD, _SPECTRUM_SPREAD, 5) if physical else np.zeros(1)
        extra_taus = tuple(tau2 * 10.0**spread)
    softening_cycles = 1.5
    k_linear = (g.total_cord_area_mm2 * belt.cords.modulus_MPa + g.matrix_area_mm2 * rubber0.q0) / L

    # time layout
    starts, t = [], 0.0
    for plan in programme:
        starts.append(t)
        t += plan.cycles / plan.frequency_Hz + rest_s
    total = t - rest_s
    drift_period = total * rng.uniform(2.0, 4.0)
    drift_phase = rng.uniform(0, 2 * np.pi)

    runs = []
    for k, (plan, t_start) in enumerate(zip(programme, starts)):
        n = int(round(plan.cycles / plan.frequency_Hz * sample_rate_Hz)) + 1
        t_s = t_start + np.arange(n) / sample_rate_Hz
        omega = 2 * np.pi * plan.frequency_Hz

        def motion(times):
            phase = omega * (times - t_start)
            return plan.offset_mm + plan.amplitude_mm * np.sin(phase), plan.amplitude_mm * omega * np.cos(phase)

        x_true, _ = motion(t_s)
        # force at the instants the force channel really sampled: t - skew
        xs, vs = motion(t_s - skew)
        nominal = rubber0 if law is None else law.predict(plan.amplitude_mm, plan.frequency_Hz, plan.temperature_C).rubber()
        rubber = _rubber_of_run(nominal, plan, effects, physical)
        run_belt = replace(belt, rubber=rubber)
        sim = simulate_force(run_belt, t_s, xs, vs, initial_state=SimulationState.relaxed(run_belt, float(xs[0])))
        eps, deps = xs / L, vs / L
        cord_force = g.total_cord_area_mm2 * (belt.cords.modulus_MPa * eps + belt.cords.damping_MPa_s * deps)
        rubber_force = g.matrix_area_mm2 * sim.rubber_stress_MPa
        if extra_taus:
            delta = effects["frequency_dependence"] * (rubber.E_m1_MPa - rubber.q0) / len(extra_taus)
            for tau_k in extra_taus:
                rubber_force = rubber_force + g.matrix_area_mm2 * delta * maxwell_stress(t_s, xs, vs, tau_k, g)
        if "cyclic_softening" in effects:
            cycles = np.maximum(t_s - skew - t_start, 0.0) * plan.frequency_Hz
            decay = (1 + cycles / _POWER_LAW_CYCLES) ** -2.0 if physical else np.exp(-cycles / softening_cycles)
            rubber_force = rubber_force * (1 + effects["cyclic_softening"] * decay)
        force = cord_force + rubber_force
        if "stiffening_nonlinearity" in effects:
            # extra force at 3 mm: magnitude x the linear elastic force there
            shape = (lambda x: x * (np.cosh(x / _STIFFENING_SCALE_MM) - 1)) if physical else (lambda x: x**3)
            force = force + effects["stiffening_nonlinearity"] * k_linear * 3.0 * shape(xs) / shape(3.0)
        if "coulomb_friction" in effects:
            force = force + effects["coulomb_friction"] * np.tanh(vs / 1e-3)
        if "sensor_offset_drift" in effects:
            force = force + effects["sensor_offset_drift"] * np.sin(2 * np.pi * t_s / drift_period + drift_phase)
        force = force + rng.normal(0.0, noise_N, n)
        x_meas = x_true + rng.normal(0.0, displacement_noise_mm, n)
        temperature = np.full(n, plan.temperature_C)
        runs.append(Run(f"run{k + 1:02d}", t_s, x_meas, force, temperature))
    if "cyclic_softening" in effects and not physical:
        truth["softening_cycles"] = softening_cycles
    if "sensor_offset_drift" in effects:
        truth["drift_period_s"] = drift_period
    record = TimeSeriesRecord(tuple(runs), BeltDescription(geometry=g, cords=belt.cords), source=f"synthetic seed {seed}")
    return SyntheticRecording(record, effects, truth)


def _simulate_model(model: DiscoveredModel, noise_N: float, seed: int, programme: tuple[RunPlan, ...], belt: Belt,
                    sample_rate_Hz: float, displacement_noise_mm: float, rest_s: float) -> SyntheticRecording:
    """The programme run on a discovered model: each run relaxed at its first displacement,
    cycled ``x = x0 + M sin(w (t - t_run))`` at its temperature, force from the model plus noise."""
    rng = np.random.default_rng(seed)
    description = BeltDescription(geometry=belt.geometry, cords=belt.cords)
    runs, t = [], 0.0
    for k, plan in enumerate(programme):
        n = int(round(plan.cycles / plan.frequency_Hz * sample_rate_Hz)) + 1
        t_s = t + np.arange(n) / sample_rate_Hz
        x_true = plan.offset_mm + plan.amplitude_mm * np.sin(2 * np.pi * plan.frequency_Hz * (t_s - t))
        temperature = np.full(n, plan.temperature_C)
        force = predict_force(model, t_s, x_true, temperature, belt=description).force_N
        force = force + rng.normal(0.0, noise_N, n)
        x_meas = x_true + rng.normal(0.0, displacement_noise_mm, n)
        runs.append(Run(f"run{k + 1:02d}", t_s, x_meas, force, temperature))
        t += plan.cycles / plan.frequency_Hz + rest_s
    record = TimeSeriesRecord(tuple(runs), description, source=f"synthetic seed {seed} of a discovered model")
    truth = {"noise_N": noise_N, "sample_rate_Hz": sample_rate_Hz, "model": model, "parameters": model.values}
    return SyntheticRecording(record, {name: None for name in model.effects}, truth)


def _rubber_of_run(rubber: StandardLinearSolid, plan: RunPlan, effects: Mapping[str, float],
                   physical: bool) -> StandardLinearSolid:
    stiffness, damping = 1.0, 1.0
    if "temperature_dependence" in effects:
        alpha = effects["temperature_dependence"]
        stiffness *= np.exp(-alpha * (plan.temperature_C - 20.0))
        damping *= np.exp(-2 * alpha * (plan.temperature_C - 20.0))
    if "amplitude_dependence" in effects:
        factor = _amplitude_factor(effects["amplitude_dependence"], plan.amplitude_mm, 1.1, physical)
        stiffness *= factor
        damping *= factor
    return rubber.scaled(stiffness=float(stiffness), damping=float(damping))


def _amplitude_factor(fall_per_mm: float, amplitude_mm, reference_mm: float, physical: bool):
    """Stiffness factor falling with amplitude by ``fall_per_mm`` on average over 0.75-1.5 mm:
    Kraus-type (``physical``) or linear."""
    if not physical:
        return 1.0 - fall_per_mm * (np.asarray(amplitude_mm) - reference_mm)

    def kraus(m):
        return 1.0 / (1.0 + (np.asarray(m) / _KRAUS_AMPLITUDE_MM) ** _KRAUS_EXPONENT)

    mean_fall = (kraus(0.75) - kraus(1.5)) / 0.75
    return 1.0 + fall_per_mm * (kraus(amplitude_mm) - kraus(reference_mm)) / mean_fall


# -- sweeps -------------------------------------------------------------------------------

SWEEP_MAGNITUDE_UNITS = {
    "temperature_dependence": "WLF constant C1 (C2 = 100 degC, T_ref = 20 degC)",
    "frequency_dependence": "modulus of each of two extra Maxwell branches relative to the first",
    "channel_time_skew": "delay of the force channel, s",
    "amplitude_dependence": "relative fall of the complex modulus per mm of amplitude",
}

SWEEP_TYPICAL_MAGNITUDES = {
    "temperature_dependence": (1.0, 2.0, 4.0),
    "frequency_dependence": (0.1, 0.2, 0.4),
    "channel_time_skew": (0.0005, 0.001, 0.002),
    "amplitude_dependence": (0.05, 0.1, 0.2),
}


@dataclass(frozen=True)
class SyntheticSweep:
    """A generated sweep and what was hidden in it."""

    record: SweepRecord
    hidden: dict
    truth: dict = field(default_factory=dict)


def simulate_sweep(
    effects: Mapping[str, float] | None = None,
    relative_noise: float = 0.01,
    seed: int = 0,
    rubber: StandardLinearSolid | None = None,
    frequencies_Hz=tuple(np.round(np.geomspace(0.01, 1.0, 9), 5)),
    temperatures_C=(0.0, 10.0, 20.0, 30.0, 40.0),
    amplitudes_mm=None,
    forms: str = "physical",
) -> SyntheticSweep:
    """A frequency-temperature sweep of ``rubber`` with hidden effects and relative noise.

    Parameters
    ----------
    effects : mapping, optional
        ``{name: magnitude}``, names of :data:`SWEEP_MAGNITUDE_UNITS`.
    relative_noise : float
        Standard deviation of the multiplicative noise on storage and loss.
    seed : int
    rubber : StandardLinearSolid, optional
        Default: section-4 values (``tau`` about 2 s).
    frequencies_Hz, temperatures_C : sequences
    amplitudes_mm : sequence, optional
        Repeat the grid at each amplitude (an amplitude column is then written).
    forms : {"physical", "extension"}
        Forms of the effects (:data:`SWEEP_FORMS`; only the amplitude dependence has two).

    Returns
    -------
    SyntheticSweep
    """
    effects = dict(effects or {})
    _check_names(effects, SWEEP_MAGNITUDE_UNITS)
    if forms not in _FORMS:
        raise ValueError(f"forms must be one of {', '.join(_FORMS)}")
    rng = np.random.default_rng(seed)
    rubber = rubber or Belt().rubber
    q0, delta, tau = rubber.q0, rubber.E_m1_MPa - rubber.q0, rubber.relaxation_time_s
    amps = (None,) if amplitudes_mm is None else tuple(amplitudes_mm)
    grid = [(f, T, m) for m in amps for T in temperatures_C for f in frequencies_Hz]
    f = np.array([p[0] for p in grid], dtype=float)
    T = np.array([p[1] for p in grid], dtype=float)
    M = None if amplitudes_mm is None else np.array([p[2] for p in grid], dtype=float)
    omega = 2 * np.pi * f
    truth: dict = {"relative_noise": relative_noise, "rubber": rubber}
    shift = np.ones_like(f)
    if "temperature_dependence" in effects:
        c1 = effects["temperature_dependence"]
        shift = 10.0 ** (-c1 * (T - 20.0) / (100.0 + T - 20.0))
    wr = omega * shift
    modulus = q0 + delta * maxwell_modulus(wr, tau)
    if "frequency_dependence" in effects:
        extra = tuple(float(tau * 10 ** s) for s in (rng.uniform(-1.6, -1.0), rng.uniform(1.0, 1.6)))
        truth["extra_relaxation_times_s"] = extra
        for tau_k in extra:
            modulus = modulus + effects["frequency_dependence"] * delta * maxwell_modulus(wr, tau_k)
    if "amplitude_dependence" in effects:
        if M is None:
            raise ValueError("amplitude_dependence needs amplitudes_mm")
        modulus = modulus * _amplitude_factor(effects["amplitude_dependence"], M, float(np.median(M)), forms == "physical")
    if "channel_time_skew" in effects:
        skew = effects["channel_time_skew"] * rng.choice([-1.0, 1.0])
        truth["skew_s"] = skew
        modulus = modulus * np.exp(-1j * omega * skew)
    storage = modulus.real * np.exp(rng.normal(0.0, relative_noise, f.size))
    loss = modulus.imag * np.exp(rng.normal(0.0, relative_noise, f.size))
    record = SweepRecord(f, T, storage, loss, M, source=f"synthetic sweep seed {seed}")
    return SyntheticSweep(record, effects, truth)
