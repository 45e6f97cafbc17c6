"""The seven-cylinder force distribution (paper section 4.2, eqs 64-70).

The middle cylinder pushes along its own axis n_m (eq 64: with its joints at the floor centre and
the plate centre n_m = p/||p||), so the platform's dynamics with all seven forces
``tau~ = (tau_1..tau_6, f_mid)`` read (eq 66, in twist form, moments about C's origin)

    M_w a + b - W_g = [J_w^T  j_m] tau~,   j_m = [n_m; r_m x n_m]

which has one force too many. The paper closes it with eq 67: the outer cylinders' forces have no
net component along the middle cylinder's axis, ``n_m^T L tau = 0`` with L = [n_1 .. n_6] (eq 68),
so the middle cylinder carries what acts along its axis (most of the weight). Stacking both gives
the square system Q(x) tau~ = [wrench; 0] (eq 69-70).

As in the paper, Q is evaluated at the *measured* pose and the accelerations come from the
reference, so that an infeasible reference cannot make Q singular; here Q is additionally guarded:
if its condition number exceeds ``cond_max`` the reference pose's Q is tried, and if both are bad a
least-squares solution is returned flagged ``ok = False`` (the supervisor treats it as a fault).

Forces are axial, positive when the cylinder pushes its joints apart (extends).

Compiled with numba: :func:`q_matrix_at`, :func:`distribute` and :func:`distribute_with_rate` are the
servo tick's and the one implementation (:func:`q_matrix`, :func:`force_distribution` and
:func:`force_reference` check their arguments and call them). A Q is accepted iff its 2-norm condition
number is at most ``cond_max`` (:func:`motionbridge.platform.linalg.factor_guarded`).
"""

from __future__ import annotations

from typing import NamedTuple

import math

import numpy as np
from numba import njit

from motionbridge.conventions import rotation_B_C_into
from motionbridge.platform.dynamics import RigidBody, rigid_body, wrench_for_motion
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import LegJoints, check_reference, leg_joints
from motionbridge.platform.linalg import cross3, dot3, factor_guarded, lu_solve, mat3_vec

# where a distribution's forces came from (ForceDistribution.source)
SOURCE_MEASURED, SOURCE_REFERENCE, SOURCE_LEAST_SQUARES = range(3)
SOURCES = ("measured", "reference", "least-squares")


class ForceDistribution(NamedTuple):
    """Seven axial forces (N, index 6 = middle) and how they were obtained."""

    force_n: np.ndarray  # (7,)
    condition_number: float
    ok: bool
    source: str  # "measured", "reference" or "least-squares"

    @property
    def outer_n(self) -> np.ndarray:
        return self.force_n[:6]

    @property
    def middle_n(self) -> float:
        return float(self.force_n[6])


@njit(cache=True, error_model="numpy")
def q_matrix_at(legs: LegJoints, pose):
    """Q(x) of eq 69 (twist form), (7, 7): [[J_w^T, j_m], [n_m^T L, 0]] with the columns
    [n_i; r_i x n_i] of the outer legs, j_m = [n_m; r_m x n_m], and the last row n_i . n_m (eq 67)."""
    R = np.empty((3, 3))
    rotation_B_C_into(pose[3], pose[4], pose[5], R)
    Q = np.zeros((7, 7))
    r = np.empty(3)  # R c_i
    n = np.empty((7, 3))  # the unit vectors n_i
    for i in range(7):
        c, b = legs.top_C_m[i], legs.base_B_m[i]
        for k in range(3):
            r[k] = R[k, 0] * c[0] + R[k, 1] * c[1] + R[k, 2] * c[2]
            n[i, k] = pose[k] + r[k] - b[k]
        n[i] /= math.sqrt(dot3(n[i], n[i]))
        Q[0, i], Q[1, i], Q[2, i] = n[i, 0], n[i, 1], n[i, 2]
        Q[3, i] = r[1] * n[i, 2] - r[2] * n[i, 1]  # r x n_i
        Q[4, i] = r[2] * n[i, 0] - r[0] * n[i, 2]
        Q[5, i] = r[0] * n[i, 1] - r[1] * n[i, 0]
    for i in range(6):
        Q[6, i] = dot3(n[i], n[6])
    return Q


@njit(cache=True, error_model="numpy")
def _guarded_q(legs: LegJoints, pose_meas, x_ref, cond_max):
    """The Q a distribution uses (the guard of eq 70): (Q, LU, piv, cond, source, pose of Q). Q at the
    measured pose if its condition is at most ``cond_max``; else Q at the reference pose
    (SOURCE_REFERENCE); else the measured one again, to be solved in least squares
    (SOURCE_LEAST_SQUARES, ``cond`` the measured one's)."""
    Q = q_matrix_at(legs, pose_meas)
    LU, piv, cond = factor_guarded(Q, cond_max)
    if cond <= cond_max:
        return Q, LU, piv, cond, SOURCE_MEASURED, pose_meas
    Q_ref = q_matrix_at(legs, x_ref)
    LU_ref, piv_ref, cond_ref = factor_guarded(Q_ref, cond_max)
    if cond_ref <= cond_max:
        return Q_ref, LU_ref, piv_ref, cond_ref, SOURCE_REFERENCE, x_ref
    return Q, LU, piv, cond, SOURCE_LEAST_SQUARES, pose_meas


@njit(cache=True, error_model="numpy")
def _solve_q(Q, LU, piv, source, rhs, cond_max):
    """Q tau = rhs with the factors of :func:`_guarded_q` (least squares when its source says so:
    singular values below s_max / cond_max ignored)."""
    if source == SOURCE_LEAST_SQUARES:
        return np.linalg.lstsq(Q, rhs, 1.0 / cond_max)[0]
    return lu_solve(LU, piv, rhs)


@njit(cache=True, error_model="numpy")
def _rhs(body: RigidBody, pose_meas, x_d1, x_d2):
    """The right-hand side [wrench; 0] of eq 70 for x', x'' at the measured pose."""
    rhs = np.zeros(7)
    rhs[:6] = wrench_for_motion(body, pose_meas, x_d1, x_d2)
    return rhs


@njit(cache=True, error_model="numpy")
def distribute(legs: LegJoints, body: RigidBody, pose_meas, x_ref, x_d1, x_d2, cond_max):
    """Eq 70, guarded: the seven forces for the reference's x', x'' at the measured pose. Returns
    (forces (7,), cond, source): Q at the measured pose if its condition is at most ``cond_max``, else Q
    at the reference pose (SOURCE_REFERENCE), else the least-squares solution at the measured pose
    (SOURCE_LEAST_SQUARES, singular values below s_max / cond_max ignored; the supervisor treats it as a
    fault). ``cond`` is the condition of the Q used (of the measured one for least squares)."""
    Q, LU, piv, cond, source, _ = _guarded_q(legs, pose_meas, x_ref, cond_max)
    return _solve_q(Q, LU, piv, source, _rhs(body, pose_meas, x_d1, x_d2), cond_max), cond, source


@njit(cache=True, error_model="numpy")
def distribute_with_rate(legs: LegJoints, body: RigidBody, pose_meas, x, x_d1, x_d2, x_d3, h_s, cond_max):
    """The forces of :func:`distribute` and their rates: (forces, rates, cond, source).

    The rate is the time derivative of tau = Q^-1 rhs along the reference: the measured pose advanced
    with the reference's rate, the reference's pose and first two derivatives with the next ones.
    Differentiating Q tau = rhs gives

        Q tau' = rhs' - Q' tau

    solved with the factors of the Q the forces used (one factorisation a tick). Q' (of the Q used, at
    the measured or the reference pose) and rhs' are central differences over +-h_s along that path:
    both are smooth, so the error is O(h_s^2) (checked against a fine difference of the whole
    distribution in ``tests/test_dynamics.py``)."""
    Q, LU, piv, cond, source, _ = _guarded_q(legs, pose_meas, x, cond_max)
    now = _solve_q(Q, LU, piv, source, _rhs(body, pose_meas, x_d1, x_d2), cond_max)
    d_rhs = np.zeros(7)
    d_q = np.zeros((7, 7))
    for sign in (1.0, -1.0):
        h = sign * h_s
        pose_h = pose_meas + h * x_d1
        d_rhs += sign * _rhs(body, pose_h, x_d1 + h * x_d2 + 0.5 * h * h * x_d3, x_d2 + h * x_d3)
        at = x + h * x_d1 + 0.5 * h * h * x_d2 if source == SOURCE_REFERENCE else pose_h
        d_q += sign * q_matrix_at(legs, at)
    b = np.empty(7)  # rhs' - Q' tau
    for i in range(7):
        acc = d_rhs[i]
        for j in range(7):
            acc -= d_q[i, j] * now[j]
        b[i] = acc / (2.0 * h_s)
    rate = _solve_q(Q, LU, piv, source, b, cond_max)
    return now, rate, cond, source


# entry points from Python (plain tuples: see kinematics)
@njit(cache=True, error_model="numpy")
def _q_matrix_entry(legs, pose):
    return q_matrix_at(LegJoints(*legs), pose)


@njit(cache=True, error_model="numpy")
def _distribute_entry(legs, body, pose_meas, x_ref, x_d1, x_d2, cond_max):
    return distribute(LegJoints(*legs), RigidBody(*body), pose_meas, x_ref, x_d1, x_d2, cond_max)


@njit(cache=True, error_model="numpy")
def _distribute_with_rate_entry(legs, body, pose_meas, x, x_d1, x_d2, x_d3, h_s, cond_max):
    return distribute_with_rate(LegJoints(*legs), RigidBody(*body), pose_meas, x, x_d1, x_d2, x_d3, h_s, cond_max)


def _pose_meas(v) -> np.ndarray:
    a = np.array(v, dtype=np.float64)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"pose_meas must be 6 finite numbers, got {np.asarray(v).tolist()}")
    return a


def q_matrix(geom: PlatformGeometry, pose) -> np.ndarray:
    """Q(x) of eq 69 (twist form): [[J_w^T, j_m], [n_m^T L, 0]] (:func:`q_matrix_at`)."""
    return _q_matrix_entry(tuple(leg_joints(geom)), np.array(pose, dtype=np.float64))


def distribution_from(force, cond, source) -> ForceDistribution:
    """The :class:`ForceDistribution` of :func:`distribute`'s outcome."""
    return ForceDistribution(force, float(cond), source != SOURCE_LEAST_SQUARES, SOURCES[source])


def force_distribution(geom: PlatformGeometry, pose_meas, x_ref, x_ref_d1, x_ref_d2,
                       cond_max: float = 1e4) -> ForceDistribution:
    """The seven forces for the reference's motion at the measured pose (eq 70, guarded: :func:`distribute`)."""
    x, v1, v2, _ = check_reference(x_ref, x_ref_d1, x_ref_d2, np.zeros(6))
    f, cond, source = _distribute_entry(tuple(leg_joints(geom)), tuple(rigid_body(geom)), _pose_meas(pose_meas),
                                        x, v1, v2, float(cond_max))
    return distribution_from(f, cond, source)


class ForceReference(NamedTuple):
    """The seven force references and their time derivatives (the force controller's eq 47 needs
    the middle one's rate; the position controllers use the outer ones as load feed-forward)."""

    force_n: np.ndarray  # (7,)
    force_d1_n_s: np.ndarray  # (7,)
    distribution: ForceDistribution

    @property
    def middle_n(self) -> float:
        return float(self.force_n[6])

    @property
    def middle_d1_n_s(self) -> float:
        return float(self.force_d1_n_s[6])


def force_reference(geom: PlatformGeometry, pose_meas, x_ref, x_ref_d1, x_ref_d2, x_ref_d3,
                    h_s: float = 1e-3, cond_max: float = 1e4) -> ForceReference:
    """The seven forces (eq 70) and their rates along the reference (:func:`distribute_with_rate`)."""
    x, v1, v2, v3 = check_reference(x_ref, x_ref_d1, x_ref_d2, x_ref_d3)
    f, f_d1, cond, source = _distribute_with_rate_entry(tuple(leg_joints(geom)), tuple(rigid_body(geom)),
                                                        _pose_meas(pose_meas), x, v1, v2, v3, float(h_s),
                                                        float(cond_max))
    return ForceReference(f, f_d1, distribution_from(f, cond, source))


__all__ = ["ForceDistribution", "ForceReference", "force_distribution", "force_reference", "q_matrix"]
