"""Frame transformations of the cueing (paper eqs 4 and 49-51), compiled so that the cueing tick can
call them: the rotation R_B_C(beta) and the Euler-rate transform T(beta) with its time derivative.

The same matrices as :func:`motionbridge.conventions.R_from_euler`, :func:`~motionbridge.conventions.T_euler`
and :func:`~motionbridge.conventions.T_euler_d1` (ZYX Euler angles beta = (phi, theta, psi);
``tests/test_cueing_behaviour.py`` checks them against those and against finite differences).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """R_B_C = Rz(psi) Ry(theta) Rx(phi) (eq 4)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    R[1, 0], R[1, 1], R[1, 2] = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    R[2, 0], R[2, 1], R[2, 2] = -st, sf * ct, cf * ct
    return R


@njit(cache=True, error_model="numpy")
def euler_rate_transform(phi: float, theta: float) -> np.ndarray:
    """T(beta): beta_d1 = T omega_C (eq 50). Singular at |theta| = 90 deg (the caller checks)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    T = np.empty((3, 3))
    T[0, 0], T[0, 1], T[0, 2] = 1.0, sf * tt, cf * tt
    T[1, 0], T[1, 1], T[1, 2] = 0.0, cf, -sf
    T[2, 0], T[2, 1], T[2, 2] = 0.0, sf / ct, cf / ct
    return T


@njit(cache=True, error_model="numpy")
def euler_rate_transform_d1(phi: float, theta: float, phi_d1: float, theta_d1: float) -> np.ndarray:
    """dT/dt (eq 51, with the dots the printed equation lost)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st, tt = math.cos(theta), math.sin(theta), math.tan(theta)
    sec2 = 1.0 + tt * tt
    Td = np.empty((3, 3))
    Td[0, 0] = 0.0
    Td[0, 1] = sf * sec2 * theta_d1 + cf * tt * phi_d1
    Td[0, 2] = cf * sec2 * theta_d1 - sf * tt * phi_d1
    Td[1, 0], Td[1, 1], Td[1, 2] = 0.0, -sf * phi_d1, -cf * phi_d1
    Td[2, 0] = 0.0
    Td[2, 1] = cf * phi_d1 / ct + sf * st * theta_d1 / ct**2
    Td[2, 2] = cf * st * theta_d1 / ct**2 - sf * phi_d1 / ct
    return Td


@njit(cache=True, error_model="numpy")
def pitch_is_singular(theta: float) -> bool:
    """True where T(beta) does not exist (|theta| = 90 deg, as conventions' check)."""
    return not math.isfinite(theta) or abs(math.cos(theta)) < 1e-6
