"""Synthetic DA42 manoeuvres for tuning and testing the cueing (no flight model needed).

Each profile is physically consistent at the pilot station: Euler angles are integrated from the body
rates (``beta' = T(beta) omega``), angular accelerations are the rates' exact derivatives, and the
specific force is ``f = a_B - R(beta)^T g`` for a stated kinematic acceleration a_B. Figures are DA42
typical (FACTS.md: 172 KTAS cruise, about 80 m/s at the speeds used here): take-off acceleration
about 2.5 m/s^2 falling with speed, rotation to 8 deg, a 1.8 g pull-up, a 30 deg banked turn
entered at 15 deg/s, and moderate turbulence (seeded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import DEG_TO_RAD, G0_MPS2, GRAVITY_B_MPS2, R_from_euler, T_euler


@dataclass(frozen=True, eq=False)
class Profile:
    """Input arrays, each (N, 3), sampled every ``dt_s``."""

    name: str
    dt_s: float
    f_pilot_B_mps2: np.ndarray
    omega_B_radps: np.ndarray
    omega_d1_B_radps2: np.ndarray
    euler_rad: np.ndarray

    def __len__(self) -> int:
        return int(self.f_pilot_B_mps2.shape[0])

    def sample(self, k: int) -> dict:
        return {"f_pilot_B_mps2": self.f_pilot_B_mps2[k], "omega_B_radps": self.omega_B_radps[k],
                "omega_d1_B_radps2": self.omega_d1_B_radps2[k], "euler_rad": self.euler_rad[k]}


def smooth_step(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    """Septic smoothstep from 0 (t <= t0) to 1 (t >= t0 + duration); C3."""
    u = np.clip((t - t0) / duration, 0.0, 1.0)
    return u**4 * (35.0 - 84.0 * u + 70.0 * u**2 - 20.0 * u**3)


def _assemble(name: str, dt: float, t: np.ndarray, omega: np.ndarray, a_B: np.ndarray,
              euler: np.ndarray | None = None) -> Profile:
    n = t.size
    if euler is None:
        euler = np.zeros((n, 3))
        for k in range(n - 1):  # midpoint (RK2) integration of the Euler angles
            b = euler[k]
            mid = b + 0.5 * dt * (T_euler(b) @ omega[k])
            euler[k + 1] = b + dt * (T_euler(mid) @ (0.5 * (omega[k] + omega[k + 1])))
    omega_d1 = np.gradient(omega, dt, axis=0)
    f = np.array([a_B[k] - R_from_euler(euler[k]).T @ GRAVITY_B_MPS2 for k in range(n)])
    return Profile(name, dt, f, omega, omega_d1, euler)


def takeoff(dt_s: float = 0.001, duration_s: float = 40.0) -> Profile:
    """Brake release, ground roll (2.5 m/s^2 falling to 1.6 m/s^2), rotation to 8 deg at 20 s, climb."""
    t = np.arange(0.0, duration_s, dt_s)
    acc = smooth_step(t, 2.0, 1.0) * (2.5 - 0.9 * np.clip((t - 3.0) / 17.0, 0.0, 1.0))
    acc = acc * (1.0 - 0.5 * smooth_step(t, 20.0, 6.0))
    theta_target = 8.0 * DEG_TO_RAD * smooth_step(t, 20.0, 3.0)
    q = np.gradient(theta_target, dt_s)
    omega = np.column_stack([np.zeros_like(t), q, np.zeros_like(t)])
    a_B = np.column_stack([acc, np.zeros_like(t), np.zeros_like(t)])
    return _assemble("takeoff", dt_s, t, omega, a_B)


def pull_up(dt_s: float = 0.001, duration_s: float = 15.0, load_factor: float = 1.8,
            speed_mps: float = 80.0) -> Profile:
    """A symmetric pull-up: load factor up over 1 s, held 3 s, back over 1 s, from 2 s."""
    t = np.arange(0.0, duration_s, dt_s)
    dn = (load_factor - 1.0) * (smooth_step(t, 2.0, 1.0) - smooth_step(t, 6.0, 1.0))
    q = dn * G0_MPS2 / speed_mps
    omega = np.column_stack([np.zeros_like(t), q, np.zeros_like(t)])
    a_B = np.column_stack([np.zeros_like(t), np.zeros_like(t), -dn * G0_MPS2])
    return _assemble("pull_up", dt_s, t, omega, a_B)


def banked_turn(dt_s: float = 0.001, duration_s: float = 25.0, bank_deg: float = 30.0,
                speed_mps: float = 80.0) -> Profile:
    """Roll into a coordinated 30 deg turn (about 15 deg/s), hold, roll out from 14 s."""
    t = np.arange(0.0, duration_s, dt_s)
    phi = bank_deg * DEG_TO_RAD * (smooth_step(t, 2.0, 3.5) - smooth_step(t, 14.0, 3.5))
    p = np.gradient(phi, dt_s)
    psi_d1 = G0_MPS2 * np.tan(phi) / speed_mps
    # body rates of a level coordinated turn (theta = 0): q = psi' sin(phi), r = psi' cos(phi)
    omega = np.column_stack([p, psi_d1 * np.sin(phi), psi_d1 * np.cos(phi)])
    # coordinated: no side force; the kinematic acceleration is the centripetal one, f = (0, 0, -g/cos(phi))
    a_B = np.column_stack([np.zeros_like(t), G0_MPS2 * np.sin(phi),
                           G0_MPS2 * np.cos(phi) - G0_MPS2 / np.cos(phi)])
    return _assemble("banked_turn", dt_s, t, omega, a_B)


def turbulence(dt_s: float = 0.001, duration_s: float = 30.0, seed: int = 42,
               sigma_acc_mps2=(0.4, 0.4, 1.2), sigma_angle_rad=(0.035, 0.02, 0.015),
               omega_lp_rad_s: float = 3.0) -> Profile:
    """Moderate cruise turbulence: accelerations and attitude perturbations are white noise through a
    critically damped 2nd-order low-pass (so attitude stays near level, as in trimmed cruise); body
    rates follow from the attitude, ``omega = E(beta) beta'``."""
    from motionbridge.conventions import E_body

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, dt_s)
    n = t.size
    w = omega_lp_rad_s

    def coloured(sigma):
        x = np.zeros(n)
        xd = np.zeros(n)
        xi = rng.standard_normal(n) / math.sqrt(dt_s)
        for k in range(n - 1):
            acc = w * w * (xi[k] - x[k]) - 2.0 * w * xd[k]
            xd[k + 1] = xd[k] + dt_s * acc
            x[k + 1] = x[k] + dt_s * xd[k + 1]
        s = float(np.std(x)) or 1.0
        return sigma * x / s, sigma * xd / s

    ramp = smooth_step(t, 1.0, 2.0)
    a_B = np.column_stack([coloured(s)[0] for s in sigma_acc_mps2]) * ramp[:, None]
    angles = [coloured(s) for s in sigma_angle_rad]
    beta = np.column_stack([a for a, _ in angles]) * ramp[:, None]
    beta_d1 = np.gradient(beta, dt_s, axis=0)
    omega = np.array([E_body(beta[k]) @ beta_d1[k] for k in range(n)])
    return _assemble("turbulence", dt_s, t, omega, a_B, euler=beta)


ALL = {"takeoff": takeoff, "pull_up": pull_up, "banked_turn": banked_turn, "turbulence": turbulence}
