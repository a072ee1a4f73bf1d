"""Recordings with hidden effects in forms out of the candidate library's family, from code of their own.

:func:`monitor.datasets.discovery.simulate_recording` generates its effects with the library's
own simulator and Maxwell branches. This module shares no formula with the library or with that
generator: it takes only the belt's numbers (geometry, cords, rubber), the programme of runs and
the record containers, and integrates the model itself. Per run, the rubber's Kelvin strain
``e2`` (with extra Maxwell branch stresses ``s_k`` when a form adds them) obeys

    eta_m de2/dt = g(eps) (E_m1 (eps - e2) - E_m2 e2),   ds_k/dt = D_k deps/dt - s_k / tau_k,
    sigma_m = g(eps) E_m1 (eps - e2) + sum_k s_k,

(``g = 1`` unless a form stiffens the rubber), integrated by ``scipy.integrate.solve_ivp``
(LSODA, :data:`RTOL`) from the fully relaxed state at the run's first displacement, driven by the
exact motion ``x = x0 + M sin(w (t - t_run))``; the force is ``A_c (E_c eps + eta_c deps/dt) +
A_m sigma_m`` plus the forms' added forces. A springpot, a force-channel filter or a channel delay
work on a fine grid (:data:`FINE_STEPS` per sample), then the force channel is sampled.

Every effect has at least two forms (:data:`FORMS`), each unlike both the library's extension
and the physical form of :data:`monitor.datasets.discovery.RECORDING_FORMS`; magnitudes are in
each form's unit (:data:`FORM_MAGNITUDE_UNITS`), three typical levels in
:data:`FORM_TYPICAL_MAGNITUDES` (medium: a peak extra force of tens of N to about 150 N).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d
from scipy.signal import fftconvolve, lfilter

from monitor.datasets.discovery import RunPlan, SyntheticRecording, latin_square_programme
from monitor.discovery.data import Run, TimeSeriesRecord
from monitor.physics.description import BeltDescription
from monitor.physics.model import Belt

__all__ = ["FORMS", "FORM_MAGNITUDE_UNITS", "FORM_TYPICAL_MAGNITUDES", "RTOL", "FINE_STEPS",
           "simulate_out_of_family"]

#: Relative tolerance of the integration of the rubber.
RTOL = 1e-8
#: Steps of the fine grid per sample interval (springpot, channel filter and delay).
FINE_STEPS = 10
#: Reference temperature (degC) and amplitude (mm) of the condition-dependent forms.
REFERENCE_TEMPERATURE_C, REFERENCE_AMPLITUDE_MM = 20.0, 1.1

#: Forms of each effect: ``{effect: {form: description}}``.
FORMS: dict[str, dict[str, str]] = {
    "temperature_dependence": {
        "glass_transition": "logistic step in T (centre 30 degC, width 6 degC): E_m1 x exp(-a d), E_m2 x exp(-a d/2), "
                            "eta_m x exp(-2 a d), d the step's rise from 20 degC",
        "viscosity_wlf": "WLF shift of eta_m alone, x 10^(-C1 (T - 20)/(60 degC + T - 20)), moduli fixed",
    },
    "amplitude_dependence": {
        "payne_threshold": "E_m1 flat up to 1.0 mm amplitude, then falling linearly (E_m2, eta_m unchanged)",
        "storage_down_loss_up": "E_m1, E_m2 x (1 - a (M - 1.1 mm)) while eta_m x (1 + a (M - 1.1 mm))",
    },
    "frequency_dependence": {
        "lognormal_spectrum": "20 Maxwell branches over +-1 decade around tau_2 (seeded, 4-12 tau), log-normal "
                              "weights of width 0.4 decade",
        "springpot": "a springpot K D^0.3 (eps - eps_start) in parallel (Grunwald-Letnikov on the fine grid)",
    },
    "stiffening_nonlinearity": {
        "strain_stiffened_rubber": "E_m1 and E_m2 x (1 + beta eps^2): the stiffening acts on the viscous branch too",
        "tension_exponential": "a (exp(x/s) - 1 - x/s) for x > 0, s = 0.8 mm",
    },
    "coulomb_friction": {
        "stribeck": "(F_c + F_c exp(-(v/0.1 mm/s)^2)) tanh(v / 5 um/s): static friction twice the sliding one",
        "smooth_tanh": "F_c tanh(v / 0.25 mm/s): a width of 15-130 % of the runs' peak velocities",
        "load_dependent": "mu x tanh(v / 1 um/s): friction in proportion to the normal load (the displacement)",
    },
    "channel_time_skew": {
        "low_pass": "first-order low-pass filter on the force channel (its ODE on the fine grid)",
        "clock_drift": "force channel delay growing linearly from 0 to twice the magnitude over the recording "
                       "(sign seeded), read from the fine grid by cubic interpolation",
    },
    "cyclic_softening": {
        "logarithmic": "rubber stress x (1 - s ln(1 + N) / ln(1 + N_run)), N the cycles since the run's start",
        "strain_travel": "rubber stress x (1 + s exp(-S / 4 mm)), S the displacement travelled in the run "
                         "(softening faster at larger amplitude)",
    },
    "sensor_offset_drift": {
        "warm_up": "d (1 - exp(-t / tau_w)), tau_w 8 % of the recording: an exponential warm-up",
        "random_walk": "a seeded random walk smoothed over 60 s, scaled to a largest excursion d",
        "step_between_runs": "a linear drift to d/2 over the recording plus a step of d/2 in a rest (seeded)",
    },
}

#: Unit of each form's magnitude.
FORM_MAGNITUDE_UNITS: dict[str, dict[str, str]] = {
    "temperature_dependence": {"glass_transition": "a, log fall of E_m1 across the whole step",
                               "viscosity_wlf": "C1, decades"},
    "amplitude_dependence": {"payne_threshold": "relative fall of E_m1 per mm above 1.0 mm",
                             "storage_down_loss_up": "relative change per mm"},
    "frequency_dependence": {"lognormal_spectrum": "moduli of the branches together relative to E_m1 - q0",
                             "springpot": "K (MPa s^0.3) relative to E_m1 - q0 (MPa)"},
    "stiffening_nonlinearity": {"strain_stiffened_rubber": "beta eps^2 at 3 mm",
                                "tension_exponential": "extra force at 3 mm relative to the linear elastic force"},
    "coulomb_friction": {"stribeck": "sliding friction F_c, N", "smooth_tanh": "F_c, N",
                         "load_dependent": "friction at the offset 1.9 mm, N"},
    "channel_time_skew": {"low_pass": "filter time constant, s", "clock_drift": "mean delay, s"},
    "cyclic_softening": {"logarithmic": "relative fall of the rubber stress over a run",
                         "strain_travel": "extra rubber stiffness at the start of a run, relative"},
    "sensor_offset_drift": {"warm_up": "final drift, N", "random_walk": "largest excursion, N",
                            "step_between_runs": "drift at the end, N"},
}

#: Three magnitudes per form (small, medium, large).
FORM_TYPICAL_MAGNITUDES: dict[str, dict[str, tuple[float, float, float]]] = {
    "temperature_dependence": {"glass_transition": (0.08, 0.16, 0.32), "viscosity_wlf": (0.25, 0.5, 1.0)},
    "amplitude_dependence": {"payne_threshold": (0.06, 0.12, 0.24), "storage_down_loss_up": (0.06, 0.12, 0.24)},
    "frequency_dependence": {"lognormal_spectrum": (0.15, 0.3, 0.6), "springpot": (0.1, 0.2, 0.4)},
    "stiffening_nonlinearity": {"strain_stiffened_rubber": (0.02, 0.04, 0.08),
                                "tension_exponential": (0.005, 0.01, 0.02)},
    "coulomb_friction": {"stribeck": (6.0, 12.0, 24.0), "smooth_tanh": (8.0, 16.0, 32.0),
                         "load_dependent": (6.0, 12.0, 24.0)},
    "channel_time_skew": {"low_pass": (0.02, 0.04, 0.08), "clock_drift": (0.01, 0.02, 0.04)},
    "cyclic_softening": {"logarithmic": (0.04, 0.08, 0.16), "strain_travel": (0.04, 0.08, 0.16)},
    "sensor_offset_drift": {"warm_up": (10.0, 20.0, 40.0), "random_walk": (10.0, 20.0, 40.0),
                            "step_between_runs": (10.0, 20.0, 40.0)},
}


@dataclass
class _Physics:
    """What the hidden effects do to the model, filled in by the forms."""

    rubber_factors: list = field(default_factory=list)  # plan -> (E_m1, E_m2, eta_m factors)
    stiffening_beta: float = 0.0  # moduli x (1 + beta eps^2)
    branches: tuple = ()  # (modulus MPa, relaxation time s) of extra Maxwell branches
    springpot: tuple | None = None  # (K MPa s^alpha, alpha)
    softening: list = field(default_factory=list)  # (plan, time in run s) -> rubber stress factor
    forces: list = field(default_factory=list)  # (x mm, v mm/s) -> N
    delay: Callable | None = None  # recording time s -> delay of the force channel s
    low_pass_s: float = 0.0
    drift: Callable | None = None  # recording time s -> N

    @property
    def fine(self) -> bool:
        return self.springpot is not None or self.delay is not None or self.low_pass_s > 0


@dataclass(frozen=True)
class _Context:
    belt: Belt
    rng: np.random.Generator
    starts: tuple  # run start times, s
    programme: tuple
    duration_s: float

    @property
    def linear_stiffness_N_per_mm(self) -> float:
        g, r = self.belt.geometry, self.belt.rubber
        relaxed = r.E_m1_MPa * r.E_m2_MPa / (r.E_m1_MPa + r.E_m2_MPa)
        return (g.total_cord_area_mm2 * self.belt.cords.modulus_MPa + g.matrix_area_mm2 * relaxed) / g.gauge_length_mm

    @property
    def viscous_modulus_MPa(self) -> float:
        """``E_m1 - q0``, the modulus that relaxes."""
        r = self.belt.rubber
        return r.E_m1_MPa - r.E_m1_MPa * r.E_m2_MPa / (r.E_m1_MPa + r.E_m2_MPa)


# -- the forms: each fills in _Physics and returns its parameters for the truth --------------

def _logistic(T):
    return 1.0 / (1.0 + np.exp(-(T - 30.0) / 6.0))


def _glass_transition(p: _Physics, a: float, ctx: _Context) -> dict:
    def factors(plan):
        d = _logistic(plan.temperature_C) - _logistic(REFERENCE_TEMPERATURE_C)
        return np.exp(-a * d), np.exp(-a * d / 2), np.exp(-2 * a * d)
    p.rubber_factors.append(factors)
    return {"centre_C": 30.0, "width_C": 6.0}


def _viscosity_wlf(p: _Physics, c1: float, ctx: _Context) -> dict:
    def factors(plan):
        dT = plan.temperature_C - REFERENCE_TEMPERATURE_C
        return 1.0, 1.0, 10.0 ** (-c1 * dT / (60.0 + dT))
    p.rubber_factors.append(factors)
    return {"C2_C": 60.0}


def _payne_threshold(p: _Physics, a: float, ctx: _Context) -> dict:
    p.rubber_factors.append(lambda plan: (1.0 - a * max(plan.amplitude_mm - 1.0, 0.0), 1.0, 1.0))
    return {"threshold_mm": 1.0}


def _storage_down_loss_up(p: _Physics, a: float, ctx: _Context) -> dict:
    def factors(plan):
        dm = plan.amplitude_mm - REFERENCE_AMPLITUDE_MM
        return 1.0 - a * dm, 1.0 - a * dm, 1.0 + a * dm
    p.rubber_factors.append(factors)
    return {}


def _lognormal_spectrum(p: _Physics, m: float, ctx: _Context) -> dict:
    r = ctx.belt.rubber
    tau = r.eta_m_MPa_s / (r.E_m1_MPa + r.E_m2_MPa)
    tau2 = float(tau * 10 ** ctx.rng.uniform(0.6, 1.1))
    logs = np.linspace(-1.0, 1.0, 20)
    weights = np.exp(-0.5 * (logs / 0.4) ** 2)
    moduli = m * ctx.viscous_modulus_MPa * weights / weights.sum()
    p.branches = p.branches + tuple(zip(moduli, tau2 * 10.0**logs))
    return {"second_relaxation_time_s": tau2, "spread_decades": 1.0, "width_decades": 0.4}


def _springpot(p: _Physics, m: float, ctx: _Context) -> dict:
    p.springpot = (m * ctx.viscous_modulus_MPa, 0.3)
    return {"K_MPa_s_alpha": p.springpot[0], "order": 0.3}


def _strain_stiffened_rubber(p: _Physics, m: float, ctx: _Context) -> dict:
    p.stiffening_beta = m / (3.0 / ctx.belt.geometry.gauge_length_mm) ** 2
    return {"beta": p.stiffening_beta}


def _tension_exponential(p: _Physics, m: float, ctx: _Context) -> dict:
    scale = 0.8

    def shape(x):
        u = np.maximum(x, 0.0) / scale
        return np.expm1(u) - u
    a = m * ctx.linear_stiffness_N_per_mm * 3.0 / shape(3.0)
    p.forces.append(lambda x, v: a * shape(x))
    return {"a_N": float(a), "scale_mm": scale}


def _stribeck(p: _Physics, fc: float, ctx: _Context) -> dict:
    p.forces.append(lambda x, v: (fc + fc * np.exp(-(v / 0.1) ** 2)) * np.tanh(v / 0.005))
    return {"static_N": 2 * fc, "stribeck_velocity_mm_s": 0.1, "smoothing_mm_s": 0.005}


def _smooth_tanh(p: _Physics, fc: float, ctx: _Context) -> dict:
    p.forces.append(lambda x, v: fc * np.tanh(v / 0.25))
    return {"velocity_scale_mm_s": 0.25}


def _load_dependent(p: _Physics, f19: float, ctx: _Context) -> dict:
    mu = f19 / 1.9
    p.forces.append(lambda x, v: mu * x * np.tanh(v / 0.001))
    return {"N_per_mm": mu}


def _low_pass(p: _Physics, tau_f: float, ctx: _Context) -> dict:
    p.low_pass_s = tau_f
    return {}


def _clock_drift(p: _Physics, mean_delay: float, ctx: _Context) -> dict:
    sign = float(ctx.rng.choice([-1.0, 1.0]))
    rate = sign * 2 * mean_delay / ctx.duration_s
    p.delay = lambda t: rate * t
    return {"delay_at_end_s": rate * ctx.duration_s}


def _logarithmic(p: _Physics, s: float, ctx: _Context) -> dict:
    def factor(plan, tau):
        cycles = np.maximum(tau, 0.0) * plan.frequency_Hz
        return 1.0 - s * np.log1p(cycles) / np.log1p(plan.cycles)
    p.softening.append(factor)
    return {}


def _travel(plan: RunPlan, tau):
    """Displacement travelled ``integral |dx|`` since the run's start, mm."""
    phase = 2 * np.pi * plan.frequency_Hz * np.maximum(tau, 0.0)
    k, rest = np.divmod(phase, np.pi)
    return plan.amplitude_mm * (2 * k + np.where(rest <= np.pi / 2, np.sin(rest), 2 - np.sin(rest)))


def _strain_travel(p: _Physics, s: float, ctx: _Context) -> dict:
    p.softening.append(lambda plan, tau: 1.0 + s * np.exp(-_travel(plan, tau) / 4.0))
    return {"travel_scale_mm": 4.0}


def _warm_up(p: _Physics, d: float, ctx: _Context) -> dict:
    tau_w = 0.08 * ctx.duration_s
    p.drift = lambda t: d * -np.expm1(-t / tau_w)
    return {"time_constant_s": tau_w}


def _random_walk(p: _Physics, d: float, ctx: _Context) -> dict:
    grid = np.arange(0.0, ctx.duration_s + 2.0)
    walk = gaussian_filter1d(np.cumsum(ctx.rng.normal(size=grid.size)), 60.0, mode="nearest")
    walk -= walk[0]
    walk *= d / np.max(np.abs(walk))
    p.drift = lambda t: np.interp(t, grid, walk)
    return {"smoothing_s": 60.0}


def _step_between_runs(p: _Physics, d: float, ctx: _Context) -> dict:
    k = int(ctx.rng.integers(len(ctx.starts) // 3, len(ctx.starts) - len(ctx.starts) // 3)) if len(ctx.starts) > 1 else 0
    plan = ctx.programme[k]
    t_step = ctx.starts[k] + plan.cycles / plan.frequency_Hz + 1.0  # in the rest after run k
    p.drift = lambda t: 0.5 * d * t / ctx.duration_s + 0.5 * d * (np.asarray(t) > t_step)
    return {"step_time_s": t_step}


_BUILDERS = {
    "temperature_dependence": {"glass_transition": _glass_transition, "viscosity_wlf": _viscosity_wlf},
    "amplitude_dependence": {"payne_threshold": _payne_threshold, "storage_down_loss_up": _storage_down_loss_up},
    "frequency_dependence": {"lognormal_spectrum": _lognormal_spectrum, "springpot": _springpot},
    "stiffening_nonlinearity": {"strain_stiffened_rubber": _strain_stiffened_rubber,
                                "tension_exponential": _tension_exponential},
    "coulomb_friction": {"stribeck": _stribeck, "smooth_tanh": _smooth_tanh, "load_dependent": _load_dependent},
    "channel_time_skew": {"low_pass": _low_pass, "clock_drift": _clock_drift},
    "cyclic_softening": {"logarithmic": _logarithmic, "strain_travel": _strain_travel},
    "sensor_offset_drift": {"warm_up": _warm_up, "random_walk": _random_walk, "step_between_runs": _step_between_runs},
}


# -- the integrator ----------------------------------------------------------------------------

def _grunwald_letnikov(y: np.ndarray, order: float, step: float) -> np.ndarray:
    """Fractional derivative of order ``order`` of ``y`` sampled at ``step``, ``y`` zero before its start."""
    k = np.arange(1, y.size)
    weights = np.concatenate([[1.0], np.cumprod(1.0 - (order + 1.0) / k)])
    return fftconvolve(y, weights)[: y.size] / step**order


def _low_pass_filter(u: np.ndarray, step: float, tau: float) -> np.ndarray:
    """``tau dy/dt = u - y`` solved exactly for ``u`` linear between grid points, ``y`` starting at ``u[0]``."""
    a = np.exp(-step / tau)
    c1 = 1.0 - tau * (1.0 - a) / step
    c0 = (1.0 - a) - c1
    return u[0] + lfilter([c1, c0], [1.0, -a], u - u[0])


def _run_force(physics: _Physics, belt: Belt, plan: RunPlan, t_start: float, times: np.ndarray) -> np.ndarray:
    """Force of the belt (N) at ``times`` (increasing, the first where the run starts relaxed)."""
    g, r, c = belt.geometry, belt.rubber, belt.cords
    L, area = g.gauge_length_mm, g.matrix_area_mm2
    e1, e2, eta = r.E_m1_MPa, r.E_m2_MPa, r.eta_m_MPa_s
    for factors in physics.rubber_factors:
        f1, f2, f_eta = factors(plan)
        e1, e2, eta = e1 * f1, e2 * f2, eta * f_eta
    omega = 2 * np.pi * plan.frequency_Hz
    beta = physics.stiffening_beta
    moduli = np.array([b[0] for b in physics.branches], dtype=float)
    rates = np.array([1.0 / b[1] for b in physics.branches], dtype=float)

    def motion(t):
        phase = omega * (t - t_start)
        return plan.offset_mm + plan.amplitude_mm * np.sin(phase), plan.amplitude_mm * omega * np.cos(phase)

    def rhs(t, y):
        x, v = motion(t)
        eps = x / L
        kelvin = y[0] / L
        gain = 1.0 + beta * eps**2
        out = np.empty_like(y)
        out[0] = L * gain * (e1 * (eps - kelvin) - e2 * kelvin) / eta
        out[1:] = moduli * v / L - rates * y[1:]
        return out

    x_first, _ = motion(times[0])
    y0 = np.zeros(1 + moduli.size)
    y0[0] = x_first * e1 / (e1 + e2)  # relaxed: the Kelvin unit carries the whole strain's share
    atol = np.concatenate([[1e-10], np.full(moduli.size, 1e-9)])
    sol = solve_ivp(rhs, (times[0], times[-1]), y0, method="LSODA", t_eval=times, rtol=RTOL, atol=atol)
    if not sol.success:
        raise RuntimeError(f"integration of the rubber failed: {sol.message}")
    x, v = motion(times)
    eps = x / L
    stress = (1.0 + beta * eps**2) * e1 * (eps - sol.y[0] / L) + sol.y[1:].sum(axis=0)
    if physics.springpot is not None:
        K, order = physics.springpot
        stress = stress + K * _grunwald_letnikov(eps - eps[0], order, times[1] - times[0])
    for factor in physics.softening:
        stress = stress * factor(plan, times - t_start)
    force = g.total_cord_area_mm2 * (c.modulus_MPa * eps + c.damping_MPa_s * v / L) + area * stress
    for added in physics.forces:
        force = force + added(x, v)
    return force


def _channel(physics: _Physics, belt: Belt, plan: RunPlan, t_start: float, t_s: np.ndarray) -> np.ndarray:
    """What the force channel records at the sample times ``t_s``."""
    if not physics.fine:
        return _run_force(physics, belt, plan, t_start, t_s)
    step = (t_s[1] - t_s[0]) / FINE_STEPS
    read = t_s - (physics.delay(t_s) if physics.delay is not None else 0.0)
    fine = read[0] + step * np.arange(int(np.ceil((read[-1] - read[0]) / step)) + 3)
    force = _run_force(physics, belt, plan, t_start, fine)
    if physics.low_pass_s > 0:
        force = _low_pass_filter(force, step, physics.low_pass_s)
    if physics.delay is None:
        return force[: FINE_STEPS * (t_s.size - 1) + 1: FINE_STEPS]
    return CubicSpline(fine, force)(read)


# -- the recording -----------------------------------------------------------------------------

def _hidden_effects(effect, form, magnitude) -> dict[str, tuple[str, float]]:
    if effect is None:
        if form is not None or magnitude is not None:
            raise ValueError("a form and a magnitude need an effect")
        return {}
    if isinstance(effect, str):
        if form is None or magnitude is None:
            raise ValueError(f"effect {effect!r} needs a form and a magnitude")
        effects = {effect: (form, magnitude)}
    else:
        if form is not None or magnitude is not None:
            raise ValueError("give forms and magnitudes in the mapping {effect: (form, magnitude)}")
        effects = {name: tuple(spec) for name, spec in dict(effect).items()}
    for name, (form_name, value) in effects.items():
        if name not in FORMS:
            raise ValueError(f"unknown effect {name!r}; known: {', '.join(FORMS)}")
        if form_name not in FORMS[name]:
            raise ValueError(f"unknown form {form_name!r} of {name}; known: {', '.join(FORMS[name])}")
        if not np.isfinite(value):
            raise ValueError(f"magnitude of {name} must be finite, got {value!r}")
    return {name: (form_name, float(value)) for name, (form_name, value) in effects.items()}


def simulate_out_of_family(
    effect: str | Mapping[str, tuple[str, float]] | None,
    form: str | None = None,
    magnitude: float | None = None,
    noise_N: float = 15.0,
    seed: int = 0,
    programme: tuple[RunPlan, ...] | None = None,
    belt: Belt | None = None,
    sample_rate_Hz: float = 10.0,
    displacement_noise_mm: float = 0.001,
    rest_s: float = 60.0,
) -> SyntheticRecording:
    """A lab recording of ``belt`` with hidden effects in forms of their own, and white force noise.

    Parameters
    ----------
    effect : str, mapping or None
        An effect name (with ``form`` and ``magnitude``), or ``{effect: (form, magnitude)}`` for
        several at once, or ``None`` for none.
    form : str, optional
        A form of :data:`FORMS` ``[effect]``.
    magnitude : float, optional
        In the form's unit (:data:`FORM_MAGNITUDE_UNITS`).
    noise_N : float
        Standard deviation of the force noise.
    seed : int
        Seeds the forms' random choices and, apart, the noise.
    programme : tuple of RunPlan, optional
        Default :func:`~monitor.datasets.discovery.latin_square_programme`.
    belt : Belt, optional
        Default ``Belt()``; only its numbers are used.
    sample_rate_Hz, displacement_noise_mm, rest_s : float

    Returns
    -------
    SyntheticRecording
        ``hidden`` is ``{effect: magnitude}``; ``truth["effects"]`` gives each effect's form,
        magnitude and parameters.

    Raises
    ------
    ValueError
        An unknown effect or form, or a form or magnitude without an effect.
    """
    effects = _hidden_effects(effect, form, magnitude)
    programme = tuple(programme or latin_square_programme())
    belt = belt or Belt()
    form_seed, noise_seed = np.random.SeedSequence(seed).spawn(2)
    starts, t = [], 0.0
    for plan in programme:
        starts.append(t)
        t += plan.cycles / plan.frequency_Hz + rest_s
    ctx = _Context(belt, np.random.default_rng(form_seed), tuple(starts), programme, t - rest_s)
    physics = _Physics()
    truth: dict = {"noise_N": noise_N, "sample_rate_Hz": sample_rate_Hz, "rubber": belt.rubber,
                   "integrator": f"solve_ivp LSODA rtol {RTOL:g}", "effects": {}}
    for name, (form_name, value) in effects.items():
        params = _BUILDERS[name][form_name](physics, value, ctx)
        truth["effects"][name] = {"form": form_name, "magnitude": value, "description": FORMS[name][form_name],
                                  "unit": FORM_MAGNITUDE_UNITS[name][form_name], **params}
    noise = np.random.default_rng(noise_seed)
    runs = []
    for k, (plan, t_start) in enumerate(zip(programme, starts)):
        n = int(round(plan.cycles / plan.frequency_Hz * sample_rate_Hz)) + 1
        t_s = t_start + np.arange(n) / sample_rate_Hz
        force = _channel(physics, belt, plan, t_start, t_s)
        if physics.drift is not None:
            force = force + physics.drift(t_s)
        force = force + noise.normal(0.0, noise_N, n)
        x = plan.offset_mm + plan.amplitude_mm * np.sin(2 * np.pi * plan.frequency_Hz * (t_s - t_start))
        x = x + noise.normal(0.0, displacement_noise_mm, n)
        runs.append(Run(f"run{k + 1:02d}", t_s, x, force, np.full(n, plan.temperature_C)))
    description = BeltDescription(geometry=belt.geometry, cords=belt.cords)
    record = TimeSeriesRecord(tuple(runs), description, source=f"out-of-family synthetic seed {seed}")
    return SyntheticRecording(record, {name: value for name, (_, value) in effects.items()}, truth)
