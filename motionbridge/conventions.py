"""The project's one statement of axes, Euler order and units, as code.

Everything in motionbridge uses these definitions (see ``docs/architecture.md``):

* SI inside: m, s, rad, N, kg, Pa (absolute). Feet, slugs, degrees, bar and millimetres appear only
  at the edges (JSBSim boundary, CLI, JSON, dashboard) and are converted with the constants here.
* Axes: aerospace, right-handed, x forward, y right, z down, for the aircraft body frame, the motion
  cueing frame and the platform's inertial frame B. The platform's height above the floor is -z.
* Euler angles ZYX: beta = (phi, theta, psi) = (roll, pitch, yaw);
  ``R_B_C = Rz(psi) @ Ry(theta) @ Rx(phi)`` maps vectors from the moving frame C to B (paper eq 4;
  the paper's text writes the product in the other order, its printed matrix is this one).
* Angular velocity: ``omega_C = E(beta) beta_d1`` in the moving frame, ``omega_B = W(beta) beta_d1``
  in the base frame; ``beta_d1 = T(beta) omega_C`` with ``T = E^-1`` (the paper's T_IB, eq 50).
  The paper's eq 6 multiplies the rotational Jacobian columns by beta_dot: that is only right for the
  angular velocity omega_B, not for Euler rates; :mod:`motionbridge.platform.kinematics` keeps both.
* Derivative order in names: ``x``, ``x_d1``, ``x_d2``, ``x_d3``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# ---------------------------------------------------------------- units (exact or standard values)
FT_TO_M = 0.3048
SLUG_TO_KG = 14.593902937206364
LBF_TO_N = 4.4482216152605
SLUGFT2_TO_KGM2 = SLUG_TO_KG * FT_TO_M**2
KT_TO_MPS = 1852.0 / 3600.0
FPM_TO_MPS = FT_TO_M / 60.0
DEG_TO_RAD = math.pi / 180.0
RAD_TO_DEG = 180.0 / math.pi
BAR_TO_PA = 1.0e5
MM_TO_M = 1.0e-3
HP_TO_W = 745.69987158227022
PSF_TO_PA = LBF_TO_N / FT_TO_M**2

G0_MPS2 = 9.80665  # standard gravity
P_ATM_PA = 101325.0  # standard atmosphere at sea level
GRAVITY_B_MPS2 = np.array([0.0, 0.0, G0_MPS2])  # gravity acceleration in B (z down)


def deg(x_rad):
    """Radians to degrees (for the edges only); scalars stay scalars, sequences become arrays."""
    return np.multiply(x_rad, RAD_TO_DEG)


def rad(x_deg):
    """Degrees to radians (for the edges only)."""
    return np.multiply(x_deg, DEG_TO_RAD)


def height_from_z(z_m: float) -> float:
    """Height above the floor (positive up, shown at the edges) from the z-down coordinate."""
    return -z_m


def z_from_height(height_m: float) -> float:
    """z-down coordinate from a height above the floor."""
    return -height_m


# ---------------------------------------------------------------- rotations
def rot_x(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@njit(cache=True, error_model="numpy")
def rotation_B_C_into(phi: float, theta: float, psi: float, R: np.ndarray) -> None:
    """R_B_C = Rz(psi) Ry(theta) Rx(phi) (paper eq 4's matrix) into the (3, 3) array ``R``: the one
    statement of the matrix, for compiled code (no allocation) and, through :func:`R_from_euler`, Python."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R[0, 0] = ct * cp
    R[0, 1] = sf * st * cp - cf * sp
    R[0, 2] = cf * st * cp + sf * sp
    R[1, 0] = ct * sp
    R[1, 1] = sf * st * sp + cf * cp
    R[1, 2] = cf * st * sp - sf * cp
    R[2, 0] = -st
    R[2, 1] = sf * ct
    R[2, 2] = cf * ct


def R_from_euler(beta) -> np.ndarray:
    """R_B_C = Rz(psi) Ry(theta) Rx(phi) for beta = (phi, theta, psi) (paper eq 4's matrix)."""
    R = np.empty((3, 3))
    rotation_B_C_into(float(beta[0]), float(beta[1]), float(beta[2]), R)
    return R


def euler_from_R(R_B_C: np.ndarray) -> np.ndarray:
    """Inverse of :func:`R_from_euler` for |theta| < 90 deg; returns (phi, theta, psi)."""
    R = np.asarray(R_B_C, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"rotation matrix must be 3x3, got shape {R.shape}")
    theta = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    phi = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    return np.array([phi, theta, psi])


def skew(v) -> np.ndarray:
    """Cross-product matrix: skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _check_pitch(theta: float) -> None:
    if not math.isfinite(theta) or abs(math.cos(theta)) < 1e-6:
        raise ValueError(f"Euler-rate transform is singular at pitch {theta!r} rad (|theta| = 90 deg)")


# ---------------------------------------------------------------- Euler-rate transforms
def E_body(beta) -> np.ndarray:
    """omega_C = E(beta) @ beta_d1: body (moving-frame) angular velocity from ZYX Euler rates."""
    phi, theta = float(beta[0]), float(beta[1])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def T_euler(beta) -> np.ndarray:
    """beta_d1 = T(beta) @ omega_C, the paper's T_IB (eq 50); T = E_body^-1."""
    phi, theta = float(beta[0]), float(beta[1])
    _check_pitch(theta)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def T_euler_d1(beta, beta_d1) -> np.ndarray:
    """Time derivative of :func:`T_euler` (the paper's eq 51, whose printed rates lost their dots)."""
    phi, theta = float(beta[0]), float(beta[1])
    _check_pitch(theta)
    dphi, dtheta = float(beta_d1[0]), float(beta_d1[1])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st, tt = math.cos(theta), math.sin(theta), math.tan(theta)
    sec2 = 1.0 + tt * tt
    return np.array(
        [
            [0.0, sf * sec2 * dtheta + cf * tt * dphi, cf * sec2 * dtheta - sf * tt * dphi],
            [0.0, -sf * dphi, -cf * dphi],
            [0.0, cf * dphi / ct + sf * st * dtheta / ct**2, cf * st * dtheta / ct**2 - sf * dphi / ct],
        ]
    )


@njit(cache=True, error_model="numpy")
def euler_rate_maps(theta: float, psi: float, dtheta: float, dpsi: float, ddtheta: float, ddpsi: float):
    """(W, W_d1, W_d2) as (3, 3) arrays: omega_B = W(beta) beta_d1 (W = R E) and the first two time
    derivatives of W, from pitch and yaw and their first two derivatives (roll does not enter W)."""
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    dt, dp, ddt, ddp = dtheta, dpsi, ddtheta, ddpsi
    W = np.zeros((3, 3))
    W[0, 0], W[0, 1] = cp * ct, -sp
    W[1, 0], W[1, 1] = sp * ct, cp
    W[2, 0], W[2, 2] = -st, 1.0
    W1 = np.zeros((3, 3))
    W1[0, 0], W1[0, 1] = -sp * ct * dp - cp * st * dt, -cp * dp
    W1[1, 0], W1[1, 1] = cp * ct * dp - sp * st * dt, -sp * dp
    W1[2, 0] = -ct * dt
    W2 = np.zeros((3, 3))
    # d/dt(-sp ct dp - cp st dt) and d/dt(cp ct dp - sp st dt)
    W2[0, 0] = (-cp * ct * dp * dp + sp * st * dt * dp - sp * ct * ddp
                + sp * st * dp * dt - cp * ct * dt * dt - cp * st * ddt)
    W2[1, 0] = (-sp * ct * dp * dp - cp * st * dt * dp + cp * ct * ddp
                - cp * st * dp * dt - sp * ct * dt * dt - sp * st * ddt)
    W2[2, 0] = st * dt * dt - ct * ddt
    W2[0, 1] = sp * dp * dp - cp * ddp
    W2[1, 1] = -cp * dp * dp - sp * ddp
    return W, W1, W2


@njit(cache=True, error_model="numpy")
def omega_base_rates(beta, beta_d1, beta_d2, beta_d3):
    """omega_B and its first two time derivatives (three (3,) arrays) from the Euler angles and their
    first three derivatives: omega_B = W b1, omega_B_d1 = W_d1 b1 + W b2,
    omega_B_d2 = W_d2 b1 + 2 W_d1 b2 + W b3 (b1..b3 the derivatives of beta)."""
    W, W1, W2 = euler_rate_maps(beta[1], beta[2], beta_d1[1], beta_d1[2], beta_d2[1], beta_d2[2])
    w = np.zeros(3)
    w1 = np.zeros(3)
    w2 = np.zeros(3)
    for i in range(3):
        for j in range(3):
            w[i] += W[i, j] * beta_d1[j]
            w1[i] += W1[i, j] * beta_d1[j] + W[i, j] * beta_d2[j]
            w2[i] += W2[i, j] * beta_d1[j] + 2.0 * W1[i, j] * beta_d2[j] + W[i, j] * beta_d3[j]
    return w, w1, w2


def W_base(beta) -> np.ndarray:
    """omega_B = W(beta) @ beta_d1: base-frame angular velocity from ZYX Euler rates (W = R E)."""
    return euler_rate_maps(float(beta[1]), float(beta[2]), 0.0, 0.0, 0.0, 0.0)[0]


def W_base_d1(beta, beta_d1) -> np.ndarray:
    """Time derivative of :func:`W_base`."""
    return euler_rate_maps(float(beta[1]), float(beta[2]), float(beta_d1[1]), float(beta_d1[2]), 0.0, 0.0)[1]


def W_base_d2(beta, beta_d1, beta_d2) -> np.ndarray:
    """Second time derivative of :func:`W_base`."""
    return euler_rate_maps(float(beta[1]), float(beta[2]), float(beta_d1[1]), float(beta_d1[2]),
                           float(beta_d2[1]), float(beta_d2[2]))[2]


def omega_base_derivatives(beta, beta_d1, beta_d2, beta_d3):
    """omega_B and its first two time derivatives from Euler angles and their first three
    (:func:`omega_base_rates` for any sequences of three numbers)."""
    def f(v):
        return np.array(v, dtype=np.float64)[:3].copy()

    return omega_base_rates(f(beta), f(beta_d1), f(beta_d2), f(beta_d3))
