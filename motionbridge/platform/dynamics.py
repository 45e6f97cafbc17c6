"""Rigid-body dynamics of the moving platform (paper section 2.4, eqs 9-12).

The paper's model ``M(x) x'' + C(x, x') + G = J_x^T tau`` (eq 9) with eq 10-12 assumes the centre of
gravity at C's origin and mixes Euler rates with angular velocity. Here the model is derived from
Newton-Euler about C's origin O with the CG at r = R c_cg (the cockpit sits well above the plate):

    m (p'' + w' x r + w x (w x r))              = F + m g
    I_O w' + w x I_O w + m r x p''              = tau_O + r x m g

with w = omega_B, I_O = R I_O^C R^T. In twist coordinates (p'', w') that is
``M_w [p''; w'] + b = wrench + W_g``. Euler coordinates follow with S = diag(I, W(beta))
(w = W beta', w' = W beta'' + W' beta'):

    M(x) = S^T M_w S,   C(x, x') = S^T (M_w [0; W' beta'] + b),   G = -S^T W_g,

and the legs' generalized force is ``S^T J_w^T tau = J_x^T tau``. With c_cg = 0 and beta = 0 this
is eq 10-12; eq 12's ``G = (0, 0, m g, 0, 0, 0)`` is written z-up: here (z down) G = (0, 0, -m g, ...)
at the CG-free limit, i.e. the legs must push up (negative z) to hold the weight.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.conventions import G0_MPS2, R_from_euler, W_base, W_base_d1, omega_base_rates, rotation_B_C_into, skew
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.linalg import cross3, mat3_vec, readonly_array, rotate_tensor


@dataclass(frozen=True, eq=False)
class TwistDynamics:
    """Newton-Euler terms about C's origin in twist coordinates: M_w a + bias = wrench + gravity."""

    M: np.ndarray  # (6, 6)
    bias: np.ndarray  # (6,) velocity-dependent terms
    gravity: np.ndarray  # (6,) gravity wrench (force, moment about O) in B


@dataclass(frozen=True, eq=False)
class GeneralizedDynamics:
    """Eq 9 in the project's Euler coordinates: M x'' + C + G = J_x^T tau."""

    M: np.ndarray  # (6, 6)
    C: np.ndarray  # (6,)
    G: np.ndarray  # (6,)


def twist_dynamics(geom: PlatformGeometry, pose, omega_B) -> TwistDynamics:
    """Mass matrix, velocity terms and gravity wrench about C's origin, B axes."""
    x = np.asarray(pose, dtype=float)
    w = np.asarray(omega_B, dtype=float)
    R = R_from_euler(x[3:])
    m = geom.mass_kg
    r = R @ geom.cg_C_m
    I_O = R @ geom.inertia_origin_C_kgm2 @ R.T
    Sr = skew(r)
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * Sr
    M[3:, :3] = m * Sr
    M[3:, 3:] = I_O
    bias = np.concatenate([m * np.cross(w, np.cross(w, r)), np.cross(w, I_O @ w)])
    f_g = m * np.array([0.0, 0.0, G0_MPS2])
    gravity = np.concatenate([f_g, np.cross(r, f_g)])
    return TwistDynamics(M, bias, gravity)


def twist_acceleration(pose, x_d1, x_d2) -> tuple[np.ndarray, np.ndarray]:
    """(omega_B, [p''; omega_B']) from Euler-coordinate pose derivatives."""
    b = np.asarray(pose, dtype=float)[3:]
    v1 = np.asarray(x_d1, dtype=float)
    v2 = np.asarray(x_d2, dtype=float)
    W = W_base(b)
    w = W @ v1[3:]
    w1 = W @ v2[3:] + W_base_d1(b, v1[3:]) @ v1[3:]
    return w, np.concatenate([v2[:3], w1])


def generalized_dynamics(geom: PlatformGeometry, pose, x_d1) -> GeneralizedDynamics:
    """M(x), C(x, x') and G of eq 9 for Euler-rate coordinates (see the module docstring)."""
    x = np.asarray(pose, dtype=float)
    v1 = np.asarray(x_d1, dtype=float)
    b = x[3:]
    W = W_base(b)
    W1 = W_base_d1(b, v1[3:])
    td = twist_dynamics(geom, x, W @ v1[3:])
    S = np.eye(6)
    S[3:, 3:] = W
    extra = np.concatenate([np.zeros(3), W1 @ v1[3:]])
    return GeneralizedDynamics(S.T @ td.M @ S, S.T @ (td.M @ extra + td.bias), -S.T @ td.gravity)


class RigidBody(NamedTuple):
    """The moving platform's mass properties as the compiled tick takes them (C axes)."""

    mass_kg: float
    cg_C_m: np.ndarray  # (3,) centre of gravity
    inertia_origin_C_kgm2: np.ndarray  # (3, 3) inertia about C's origin


@functools.lru_cache(maxsize=16)
def rigid_body(geom: PlatformGeometry) -> RigidBody:
    """The :class:`RigidBody` of a geometry (built once per geometry)."""
    c = readonly_array

    return RigidBody(float(geom.mass_kg), c(geom.cg_C_m), c(geom.inertia_origin_C_kgm2))


@njit(cache=True, error_model="numpy")
def wrench_for_motion(body: RigidBody, pose, x_d1, x_d2):
    """The wrench (force; moment about C's origin, in B; (6,)) the actuators must apply for x'' at x'
    (the module docstring's Newton-Euler equations solved for F and tau_O):

        F     = m (p'' + w' x r + w x (w x r)) - m g
        tau_O = I_O w' + w x I_O w + m r x p'' - r x m g

    with r = R c_cg, I_O = R I_O^C R^T, (w, w') from the Euler rates (conventions.omega_base_rates)."""
    R = np.empty((3, 3))
    rotation_B_C_into(pose[3], pose[4], pose[5], R)
    w, wd, _ = omega_base_rates(pose[3:], x_d1[3:], x_d2[3:], np.zeros(3))
    m = body.mass_kg
    r = mat3_vec(R, body.cg_C_m)
    I_O = rotate_tensor(R, body.inertia_origin_C_kgm2)
    p_dd = x_d2[:3].copy()
    g = np.zeros(3)
    g[2] = G0_MPS2
    out = np.empty(6)
    out[:3] = m * (p_dd + cross3(wd, r) + cross3(w, cross3(w, r))) - m * g
    out[3:] = mat3_vec(I_O, wd) + cross3(w, mat3_vec(I_O, w)) + m * cross3(r, p_dd) - cross3(r, m * g)
    return out


@njit(cache=True, error_model="numpy")
def _wrench_entry(body, pose, x_d1, x_d2):
    return wrench_for_motion(RigidBody(*body), pose, x_d1, x_d2)


def required_wrench(geom: PlatformGeometry, pose, x_d1, x_d2) -> np.ndarray:
    """The wrench (force; moment about C's origin, in B) the actuators must apply for x'' at x'
    (:func:`wrench_for_motion`)."""
    f = lambda v: np.array(v, dtype=np.float64).ravel()  # noqa: E731
    return _wrench_entry(tuple(rigid_body(geom)), f(pose), f(x_d1), f(x_d2))
