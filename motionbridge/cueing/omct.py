"""Objective motion cueing test (OMCT) after the structure of ICAO Doc 9625's frequency-domain test.

Structure (FACTS.md; from Stroosma et al. AIAA 2013-4834 and Hosman & Advani 2016, not from the
standard's text itself): sinusoidal inputs at 12 frequencies 10^(-1 + 0.2 k) rad/s, k = 0..11
(0.1 to 15.85 rad/s), ten responses. Each response is measured on the platform's pose, against a
reference quantity of the simulated aircraft, as a complex gain:

====================  =============================  ==================================  =============
channel               input (aircraft, small)        platform output                     reference
====================  =============================  ==================================  =============
pitch/roll/yaw        angle A sin(w t) about the     same Euler angle                    aircraft angle
                      pilot station (rates E beta',
                      gravity rotating with it)
surge/sway/heave      specific force A sin(w t)      linear acceleration (-w^2 x fit)    input
surge_to_pitch        surge specific force           pitch angle                         f_x / g
sway_to_roll          sway specific force            roll angle                          -f_y / g
pitch_to_surge        pitch angle (as above)         surge acceleration                  g theta_A
roll_to_sway          roll angle (as above)          sway acceleration                   -g phi_A
====================  =============================  ==================================  =============

The references are chosen so that gain 1 and phase 0 mean the platform reproduces the aircraft's
cue: for the tilt channels, the gravity component of the tilt equals the input specific force
(eq 53); for the rotation-to-translation channels, the pure rotation's own surge/sway specific force
g sin(theta_A) / -g sin(phi_A). Gain and phase come from a least-squares sinusoid (with offset and
drift) fitted over whole periods after the transient; the input is sampled and held at each tick,
which lags it by dt/2 (the step size is chosen per frequency so that w dt <= 0.005, 0.14 deg).

:func:`run_omct` takes a generic *system under test*: a factory returning a callable that maps one
input sample (:class:`~motionbridge.cueing.mca.CueingInput`) to the measured pose (6,), so the same
runner measures the cueing chain alone or the whole platform loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from motionbridge.conventions import E_body, G0_MPS2, GRAVITY_B_MPS2, R_from_euler
from motionbridge.cueing.mca import CueingInput

FREQUENCIES_RAD_S = tuple(10.0 ** (-1.0 + 0.2 * k) for k in range(12))


@dataclass(frozen=True)
class OmctChannel:
    """One response: ``kind`` "rotation" (input an aircraft angle on ``in_axis`` 0..2 = roll, pitch,
    yaw) or "force" (specific force on ``in_axis`` 0..2 = x, y, z); ``out_axis`` 0..5 of the pose;
    ``ref_scale`` multiplies the input amplitude to give the reference amplitude (see the table)."""

    name: str
    kind: str
    in_axis: int
    out_axis: int
    ref_scale: float
    description: str


CHANNELS = (
    OmctChannel("pitch", "rotation", 1, 4, 1.0, "pitch rate to pitch: platform pitch / aircraft pitch"),
    OmctChannel("roll", "rotation", 0, 3, 1.0, "roll rate to roll: platform roll / aircraft roll"),
    OmctChannel("yaw", "rotation", 2, 5, 1.0, "yaw rate to yaw: platform yaw / aircraft yaw"),
    OmctChannel("surge", "force", 0, 0, 1.0, "surge specific force to surge: platform x'' / f_x"),
    OmctChannel("sway", "force", 1, 1, 1.0, "sway specific force to sway: platform y'' / f_y"),
    OmctChannel("heave", "force", 2, 2, 1.0, "heave specific force to heave: platform z'' / f_z"),
    OmctChannel("surge_to_pitch", "force", 0, 4, 1.0 / G0_MPS2,
                "surge specific force to pitch: platform pitch / (f_x / g)"),
    OmctChannel("sway_to_roll", "force", 1, 3, -1.0 / G0_MPS2,
                "sway specific force to roll: platform roll / (-f_y / g)"),
    OmctChannel("pitch_to_surge", "rotation", 1, 0, G0_MPS2,
                "pitch rate to surge: platform x'' / (g theta_A)"),
    OmctChannel("roll_to_sway", "rotation", 0, 1, -G0_MPS2,
                "roll rate to sway: platform y'' / (-g phi_A)"),
)


@dataclass(frozen=True, eq=False)
class SineFit:
    """Amplitude and phase (rad) of ``amp sin(w t + phase)`` fitted with offset and linear drift."""

    amplitude: float
    phase_rad: float
    residual_rms: float


def fit_sine(t_s: np.ndarray, y: np.ndarray, w_rad_s: float) -> SineFit:
    """Least-squares fit of y = a sin(w t) + b cos(w t) + c + d t (use whole periods of samples)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    t0 = t - t[0]
    M = np.column_stack([np.sin(w_rad_s * t), np.cos(w_rad_s * t), np.ones_like(t), t0])
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    a, b = float(coef[0]), float(coef[1])
    res = y - M @ coef
    return SineFit(math.hypot(a, b), math.atan2(b, a), float(np.sqrt(np.mean(res * res))))


def _wrap_deg(x: float) -> float:
    return (x + 180.0) % 360.0 - 180.0


def omct_input(channel: OmctChannel, t_s: float, w: float, amp: float, ramp_s: float = 0.0) -> CueingInput:
    """The aircraft motion sample of a channel's sinusoid at time ``t_s`` (level flight baseline).

    Over the first ``ramp_s`` the amplitude rises with a septic smoothstep (so the slow filter modes
    are hardly excited and the transient is short); the rate and acceleration include the ramp's
    derivatives (the product rule), so the input stays physically consistent."""
    if ramp_s > 0.0 and t_s < ramp_s:
        u = t_s / ramp_s
        e0 = u**4 * (35.0 - 84.0 * u + 70.0 * u * u - 20.0 * u**3)
        e1 = 140.0 * u**3 * (1.0 - u) ** 3 / ramp_s
        e2 = 420.0 * u**2 * (1.0 - u) ** 2 * (1.0 - 2.0 * u) / ramp_s**2
    else:
        e0, e1, e2 = 1.0, 0.0, 0.0
    s0, c0 = math.sin(w * t_s), math.cos(w * t_s)
    # y = e sin: y' = e' sin + e w cos; y'' = e'' sin + 2 e' w cos - e w^2 sin
    s = e0 * s0
    c = (e1 * s0 + e0 * w * c0) / w
    s2 = -(e2 * s0 + 2.0 * e1 * w * c0 - e0 * w * w * s0) / (w * w)
    if channel.kind == "rotation":
        beta = np.zeros(3)
        beta_d1 = np.zeros(3)
        beta_d2 = np.zeros(3)
        beta[channel.in_axis] = amp * s
        beta_d1[channel.in_axis] = amp * w * c
        beta_d2[channel.in_axis] = -amp * w * w * s2
        E = E_body(beta)
        omega = E @ beta_d1
        # d/dt (E beta') by a central difference of E (E is smooth; exact rates are not needed here)
        h = 1e-6
        E1 = (E_body(beta + h * beta_d1) - E_body(beta - h * beta_d1)) / (2 * h)
        omega_d1 = E1 @ beta_d1 + E @ beta_d2
        f = -R_from_euler(beta).T @ GRAVITY_B_MPS2
        return CueingInput(f, omega, omega_d1, beta)
    f = np.array([0.0, 0.0, -G0_MPS2])
    f[channel.in_axis] += amp * s
    return CueingInput(f, np.zeros(3), np.zeros(3), np.zeros(3))


@dataclass(frozen=True, eq=False)
class OmctResult:
    """Gain and phase per frequency of one channel; ``limited`` counts ticks where the system under
    test reported limiting (if it reports it), ``fit_residual`` the worst relative fit residual."""

    channel: OmctChannel
    frequencies_rad_s: np.ndarray
    gain: np.ndarray
    phase_deg: np.ndarray
    limited: np.ndarray
    fit_residual: np.ndarray

    def as_dict(self) -> dict:
        return {"name": self.channel.name, "description": self.channel.description,
                "frequencies_rad_s": self.frequencies_rad_s.tolist(), "gain": self.gain.tolist(),
                "phase_deg": self.phase_deg.tolist(), "limited_ticks": self.limited.astype(int).tolist(),
                "fit_residual": self.fit_residual.tolist()}


def default_amplitude(channel: OmctChannel, w: float) -> float:
    """Input amplitude at ``w``: small enough that scaling stays linear and no limiter acts.

    Rotations: min(1 deg, (10 deg/s)/w, (20 deg/s^2)/w^2). Forces: 0.2 m/s^2 (tilt 0.7 deg, below
    the 3 deg/s tilt-rate limit at every frequency).
    """
    if channel.kind == "rotation":
        d = math.pi / 180.0
        return min(1.0 * d, 10.0 * d / w, 20.0 * d / (w * w))
    return 0.2


SystemFactory = Callable[[float], Callable[[CueingInput], np.ndarray]]


def run_channel(channel: OmctChannel, make_system: SystemFactory, neutral_pose, settle_s: float,
                frequencies=FREQUENCIES_RAD_S, periods: int = 2, dt_max_s: float = 0.02,
                limited_count: Callable[[object], int] | None = None) -> OmctResult:
    """Measure one channel. ``make_system(dt_s)`` returns a fresh system under test for that step."""
    neutral = np.asarray(neutral_pose, dtype=float)
    freqs = np.asarray(frequencies, dtype=float)
    gains, phases, limited, resid = [], [], [], []
    for w in freqs:
        dt = min(dt_max_s, max(1e-3, 0.005 / w))
        period = 2.0 * math.pi / w
        ramp = min(2.0 * period, settle_s)
        n_settle = int(math.ceil((ramp + settle_s) / dt))
        n_fit = int(round(periods * period / dt))
        amp = default_amplitude(channel, w)
        system = make_system(dt)
        n = n_settle + n_fit
        out = np.empty(n_fit)
        for k in range(n):
            pose = system(omct_input(channel, k * dt, w, amp, ramp))
            if k >= n_settle:
                out[k - n_settle] = pose[channel.out_axis] - neutral[channel.out_axis]
        t = np.arange(n_settle, n) * dt
        fit = fit_sine(t, out, w)
        amp_out = fit.amplitude
        ph = fit.phase_rad
        if channel.out_axis < 3:
            # translational outputs are accelerations: x'' of a sinusoid = -w^2 x
            amp_out *= w * w
            ph += math.pi
        ref = amp * abs(channel.ref_scale)
        if channel.ref_scale < 0:
            ph += math.pi
        gains.append(amp_out / ref)
        # the phase of a response that is numerically zero means nothing: reported as NaN (null)
        phases.append(_wrap_deg(math.degrees(ph)) if amp_out / ref > 1e-9 else math.nan)
        limited.append(limited_count(system) if limited_count else 0)
        resid.append(fit.residual_rms / max(fit.amplitude, 1e-300))
    return OmctResult(channel, freqs, np.array(gains), np.array(phases), np.array(limited), np.array(resid))


def run_omct(make_system: SystemFactory, neutral_pose, settle_s: float, channels=CHANNELS,
             frequencies=FREQUENCIES_RAD_S, periods: int = 2,
             limited_count: Callable[[object], int] | None = None) -> list[OmctResult]:
    """All channels (see the module docstring)."""
    return [run_channel(c, make_system, neutral_pose, settle_s, frequencies, periods,
                        limited_count=limited_count) for c in channels]


class CueingUnderTest:
    """The cueing chain alone as a system under test: input sample -> reference pose."""

    def __init__(self, cueing) -> None:
        self.cueing = cueing

    def __call__(self, inp: CueingInput) -> np.ndarray:
        return self.cueing.step(inp).x

    @property
    def limited_ticks(self) -> int:
        c = self.cueing.counters
        return int(c.any_limited + sum(c.tilt_rate_limited))


def cueing_factory(params, neutral_pose, guard) -> SystemFactory:
    """A :data:`SystemFactory` building the configured cueing (engaged) at the requested step."""
    from dataclasses import replace

    from motionbridge.cueing.mca import MotionCueing

    def make(dt_s: float) -> CueingUnderTest:
        return CueingUnderTest(MotionCueing(replace(params, dt_s=dt_s), neutral_pose, guard, engaged=True))

    return make


def settle_time_s(params) -> float:
    """Transient allowance after the ramp-in: 6 time constants of the slowest filter pole."""
    if params.algorithm == "c3":
        p = params.c3
        slow = min(min(getattr(p, c).omega_hp_rad_s for c in ("surge", "sway", "heave", "roll", "pitch", "yaw")),
                   p.tilt.omega_rad_s)
    else:
        p = params.classical
        ws = [getattr(p, c).omega_rad_s * getattr(p, c).zeta for c in ("roll", "pitch", "yaw")]
        ws += [min(getattr(p, c).omega_b_rad_s, getattr(p, c).omega_rad_s) for c in ("surge", "sway", "heave")]
        slow = min(min(ws), p.tilt.omega_rad_s * p.tilt.zeta)
    return 6.0 / slow


class PlatformUnderTest:
    """The whole cueing system under test (the OMCT's scope): cueing, kinematics, force distribution,
    controllers and the simulated plant, closed loop at 1 ms; the output is the plant's *true* pose.

    ``make(dt_s)`` holds each OMCT input sample for dt_s (a whole number of 1 ms ticks) and returns
    the pose after it. The platform starts at rest at neutral in equilibrium.
    """

    def __init__(self, cueing, servo, plant, tick_s: float = 1e-3) -> None:
        self.cueing, self.servo, self.plant, self.tick_s = cueing, servo, plant, tick_s
        self.readings = plant.reset(pose=servo.geom.neutral_pose, middle_share=1.0)
        servo.reset(servo.geom.neutral_pose)
        self.n = 1

    def __call__(self, inp: CueingInput) -> np.ndarray:
        r = self.readings
        for _ in range(self.n):
            ref = self.cueing.step(inp)
            out = self.servo.step(r.stroke_m, r.p1_pa, r.p2_pa, ref.x, ref.x_d1, ref.x_d2, ref.x_d3)
            r = self.plant.step(out.u, self.tick_s)
        self.readings = r
        return self.plant.truth().pose

    @property
    def limited_ticks(self) -> int:
        c = self.cueing.counters
        return int(c.any_limited + sum(c.tilt_rate_limited))


def platform_factory(cfg, params, geom, seed: int = 1) -> SystemFactory:
    """A :data:`SystemFactory` for :class:`PlatformUnderTest` (cueing at 1 ms, inputs held per sample)."""
    from dataclasses import replace

    from motionbridge.cueing.limiter import StrokeGuard
    from motionbridge.cueing.mca import MotionCueing
    from motionbridge.platform.control import control_settings
    from motionbridge.platform.control import build_controller
    from motionbridge.platform.plant import Plant, PlantParams
    from motionbridge.platform.servo import PlatformServo

    plant_params = PlantParams.from_config(cfg)
    gains, mismatch = control_settings(cfg)

    def make(dt_s: float) -> PlatformUnderTest:
        n = max(1, int(round(dt_s / 1e-3)))
        cue = MotionCueing(replace(params, dt_s=1e-3), geom.neutral_pose,
                           StrokeGuard(geom, params.limits.stroke_margin_m), engaged=True)
        servo = PlatformServo(geom, build_controller(geom, plant_params, gains, mismatch, 1.0, 1e-3))
        sut = PlatformUnderTest(cue, servo, Plant(plant_params, geom, seed=seed))
        sut.n = n
        return sut

    return make
