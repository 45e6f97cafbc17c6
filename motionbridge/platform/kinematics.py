"""Kinematics of the platform: inverse kinematics, Jacobians and their derivatives, forward kinematics.

Paper section 2.3 and 4.1.4 (eqs 3, 5-8, 55-63). Pose ``x = (p, beta)`` with p the position of C's
origin in B and beta = (phi, theta, psi) ZYX Euler angles (see :mod:`motionbridge.conventions`).

Corrections to the printed equations (each is proved by a finite-difference test in
``tests/test_kinematics.py``):

* eq 6-7 multiply the rotational columns ``(R c_i x n_i)^T`` by beta_dot. That product is the
  angular velocity part only for omega_B (base-frame angular velocity); Euler rates need the map W:
  ``omega_B = W(beta) beta_dot``. Here :func:`jacobian_omega` is the paper's matrix (acting on the
  twist (p_dot, omega_B)) and :func:`jacobian` is ``J_x = J_omega diag(I, W)``, acting on x_dot.
* eq 58 and 61 print the first column as n_ddot_i in both and index 1 in every row: the rows of J_x'
  are ``[n_dot_i^T, d/dt((r_i x n_i)^T W)]`` and those of J_x'' use n_ddot_i, each with its own i;
  the W' and W'' terms that Euler rates bring are added.
* eq 62's first term prints p_dot where p_ddot belongs: n_ddot = (q l'' - q'' l)/q^2 - 2 q'(q l' - q' l)/q^3.
* eq 56 prints J_x(x, x') for the first term: it is J_x'(x, x') x' + J_x x''.

The cylinder references of eq 55-57 are computed in :func:`leg_references` directly from the
leg vectors l_i = p + R c_i - b_i and their time derivatives (q^2 = l.l differentiated three
times), which is exact and cheaper than forming J, J', J''; the test suite checks both routes
against each other and against finite differences.

The functions the servo tick runs (:func:`leg_references`, :func:`outer_leg_jacobian`,
:func:`solve_forward_kinematics`) are compiled with numba and are the one implementation: the
Python-facing :func:`cylinder_references`, :func:`jacobian`, :func:`jacobian_omega` and
:func:`forward_kinematics` check their arguments and call them. Under ``NUMBA_DISABLE_JIT=1`` the same
code runs as Python. :func:`jacobian_d1` and :func:`jacobian_d2` (the derivative route of eqs 58-63)
are numpy only: nothing in the tick forms J_x' or J_x''.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from motionbridge.conventions import (R_from_euler, W_base, W_base_d1, W_base_d2, euler_rate_maps, omega_base_derivatives,
                                      omega_base_rates, rotation_B_C_into)
from motionbridge.platform.linalg import cross3, dot3, factor_guarded, lu_solve, mat3_vec, readonly_array

if TYPE_CHECKING:
    from motionbridge.platform.geometry import PlatformGeometry


def _pose(x, name: str = "pose") -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (6,):
        raise ValueError(f"{name} must have 6 entries (x, y, z, phi, theta, psi), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    if abs(a[4]) > np.radians(80.0):
        raise ValueError(f"{name} pitch {np.degrees(a[4]):.1f} deg is beyond +-80 deg (Euler singularity at 90)")
    return a


@dataclass(frozen=True, eq=False)
class LegState:
    """The outer legs at one pose: vectors l_i (eq 3), lengths, unit vectors n_i (eq 8), r_i = R c_i."""

    R_B_C: np.ndarray  # (3, 3)
    l_B_m: np.ndarray  # (6, 3)
    length_m: np.ndarray  # (6,)
    n_B: np.ndarray  # (6, 3)
    r_B_m: np.ndarray  # (6, 3) top joints relative to C's origin, in B axes


def legs(geom: PlatformGeometry, pose) -> LegState:
    """Leg vectors, lengths and unit vectors at ``pose`` (eqs 3 and 8)."""
    x = _pose(pose)
    R = R_from_euler(x[3:])
    r = geom.top_joints_C_m @ R.T
    l = x[:3] + r - geom.base_joints_B_m
    q = np.sqrt(np.einsum("ij,ij->i", l, l))
    if np.any(q < 1e-6):
        raise ValueError(f"pose {x.tolist()} collapses a leg to zero length")
    return LegState(R, l, q, l / q[:, None], r)


def inverse_lengths(geom: PlatformGeometry, pose) -> np.ndarray:
    """Joint-to-joint lengths of the six outer cylinders at ``pose`` (eq 3: q_i = ||l_i||)."""
    return legs(geom, pose).length_m


def middle_vector(geom: PlatformGeometry, pose) -> np.ndarray:
    """The middle cylinder's vector from its floor joint to its top joint, in B (eq 64's p)."""
    x = _pose(pose)
    return x[:3] + R_from_euler(x[3:]) @ geom.mid_top_C_m - geom.mid_base_B_m


def middle_length(geom: PlatformGeometry, pose) -> float:
    """Joint-to-joint length of the middle cylinder."""
    return float(np.linalg.norm(middle_vector(geom, pose)))


def jacobian_omega(geom: PlatformGeometry, pose) -> np.ndarray:
    """The paper's J (eq 7) acting on the twist (p_dot, omega_B): rows [n_i^T, (r_i x n_i)^T]."""
    x = _pose(pose)
    return _outer_leg_jacobian_entry(tuple(leg_joints(geom)), x.copy())[1]


def jacobian(geom: PlatformGeometry, pose) -> np.ndarray:
    """J_x with q_dot = J_x x_dot for Euler-rate pose derivatives: J_x = J_omega diag(I, W)."""
    x = _pose(pose)
    return _outer_leg_jacobian_entry(tuple(leg_joints(geom)), x.copy())[2]


def _S(beta) -> np.ndarray:
    S = np.eye(6)
    S[3:, 3:] = W_base(beta)
    return S


@dataclass(frozen=True, eq=False)
class LegRates:
    """Time derivatives of the leg quantities along a pose trajectory (inputs of J', J'')."""

    state: LegState
    omega_B: np.ndarray
    omega_B_d1: np.ndarray
    omega_B_d2: np.ndarray
    l_d1: np.ndarray
    l_d2: np.ndarray
    l_d3: np.ndarray
    q_d1: np.ndarray
    q_d2: np.ndarray
    q_d3: np.ndarray
    r_d1: np.ndarray
    r_d2: np.ndarray


def leg_rates(geom: PlatformGeometry, x, x_d1, x_d2, x_d3=None) -> LegRates:
    """l_i and q_i = ||l_i|| with three time derivatives (the core of eqs 55-57).

    l = p + r - b, r = R c; r' = w x r, r'' = w' x r + w x r', r''' = w'' x r + 2 w' x r' + w x r'';
    q q' = l.l'; q'' = (l'.l' + l.l'' - q'^2)/q; q''' = (3 l'.l'' + l.l''' - 3 q' q'')/q.
    """
    x = _pose(x, "x")
    v1 = _finite(x_d1, "x_d1")
    v2 = _finite(x_d2, "x_d2")
    v3 = np.zeros(6) if x_d3 is None else _finite(x_d3, "x_d3")
    s = legs(geom, x)
    w, w1, w2 = omega_base_derivatives(x[3:], v1[3:], v2[3:], v3[3:])
    r = s.r_B_m
    r1 = np.cross(w, r)
    r2 = np.cross(w1, r) + np.cross(w, r1)
    r3 = np.cross(w2, r) + 2.0 * np.cross(w1, r1) + np.cross(w, r2)
    l, q = s.l_B_m, s.length_m
    l1 = v1[:3] + r1
    l2 = v2[:3] + r2
    l3 = v3[:3] + r3
    q1 = np.einsum("ij,ij->i", l, l1) / q
    q2 = (np.einsum("ij,ij->i", l1, l1) + np.einsum("ij,ij->i", l, l2) - q1 * q1) / q
    q3 = (3.0 * np.einsum("ij,ij->i", l1, l2) + np.einsum("ij,ij->i", l, l3) - 3.0 * q1 * q2) / q
    return LegRates(s, w, w1, w2, l1, l2, l3, q1, q2, q3, r1, r2)


def _finite(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 6 finite numbers, got {np.asarray(v).tolist()}")
    return a


def _unit_vector_rates(lr: LegRates):
    s = lr.state
    q = s.length_m[:, None]
    n = s.n_B
    n1 = (lr.l_d1 - n * lr.q_d1[:, None]) / q  # eq 59: (q l' - q' l)/q^2
    n2 = (lr.l_d2 - 2.0 * n1 * lr.q_d1[:, None] - n * lr.q_d2[:, None]) / q  # eq 62, corrected
    return n1, n2


def jacobian_d1(geom: PlatformGeometry, x, x_d1) -> np.ndarray:
    """J_x' (eq 58, corrected): rows [n_i'^T, (r_i x n_i)'^T W + (r_i x n_i)^T W']."""
    x = _pose(x, "x")
    v1 = _finite(x_d1, "x_d1")
    lr = leg_rates(geom, x, v1, np.zeros(6))
    n1, _ = _unit_vector_rates(lr)
    s = lr.state
    rn = np.cross(s.r_B_m, s.n_B)
    rn1 = np.cross(lr.r_d1, s.n_B) + np.cross(s.r_B_m, n1)  # eq 60
    W, W1 = W_base(x[3:]), W_base_d1(x[3:], v1[3:])
    return np.hstack([n1, rn1 @ W + rn @ W1])


def jacobian_d2(geom: PlatformGeometry, x, x_d1, x_d2) -> np.ndarray:
    """J_x'' (eq 61, corrected): rows [n_i''^T, (r x n)''^T W + 2 (r x n)'^T W' + (r x n)^T W'']."""
    x = _pose(x, "x")
    v1, v2 = _finite(x_d1, "x_d1"), _finite(x_d2, "x_d2")
    lr = leg_rates(geom, x, v1, v2)
    n1, n2 = _unit_vector_rates(lr)
    s = lr.state
    r, n = s.r_B_m, s.n_B
    rn = np.cross(r, n)
    rn1 = np.cross(lr.r_d1, n) + np.cross(r, n1)
    rn2 = np.cross(lr.r_d2, n) + 2.0 * np.cross(lr.r_d1, n1) + np.cross(r, n2)  # eq 63
    b = x[3:]
    W, W1, W2 = W_base(b), W_base_d1(b, v1[3:]), W_base_d2(b, v1[3:], v2[3:])
    return np.hstack([n2, rn2 @ W + 2.0 * (rn1 @ W1) + rn @ W2])


# ---------------------------------------------------------------- the compiled kinematics (the servo tick's)
PITCH_MAX_RAD = math.radians(80.0)  # references and poses beyond +-80 deg pitch are refused (Euler singularity)
LENGTH_SLACK_M = 1e-3  # forward kinematics takes measured lengths up to this far outside the strokes


class LegJoints(NamedTuple):
    """The seven legs as the compiled kinematics take them: index 0-5 the outer cylinders, 6 the middle one."""

    base_B_m: np.ndarray  # (7, 3) floor joints, in B
    top_C_m: np.ndarray  # (7, 3) top-plate joints, in C
    retracted_length_m: np.ndarray  # (7,) joint-to-joint length at zero stroke
    stroke_lo_m: np.ndarray  # (7,) a reference's stroke is within its cylinder's if in [lo, hi] (the margins)
    stroke_hi_m: np.ndarray  # (7,)
    length_lo_m: np.ndarray  # (7,) forward kinematics takes measured lengths in [lo, hi] (LENGTH_SLACK_M outside)
    length_hi_m: np.ndarray  # (7,)


@functools.lru_cache(maxsize=16)
def leg_joints(geom: PlatformGeometry) -> LegJoints:
    """The :class:`LegJoints` of a geometry (geometries are immutable: built once per geometry)."""
    c = readonly_array

    return LegJoints(c(np.vstack([geom.base_joints_B_m, geom.mid_base_B_m])),
                     c(np.vstack([geom.top_joints_C_m, geom.mid_top_C_m])), c(geom.retracted_length_m),
                     c(np.full(7, geom.stroke_margin_m)), c(geom.stroke_m - geom.stroke_margin_m),
                     c(geom.min_length_m - LENGTH_SLACK_M), c(geom.max_length_m + LENGTH_SLACK_M))


@njit(cache=True, error_model="numpy")
def all_finite(a) -> bool:
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True, error_model="numpy")
def pose_ok(x) -> bool:
    """6 finite numbers with the pitch within +-PITCH_MAX_RAD."""
    return x.shape[0] == 6 and all_finite(x) and abs(x[4]) <= PITCH_MAX_RAD


@njit(cache=True, error_model="numpy")
def rates_ok(v) -> bool:
    return v.shape[0] == 6 and all_finite(v)


@njit(cache=True, error_model="numpy")
def leg_references(legs: LegJoints, x, x_d1, x_d2, x_d3):
    """Eqs 55-57 for the seven legs: a (4, 7) array of the lengths q and their first three time
    derivatives (row k the k-th derivative), from the leg vectors l = p + R c - b:
    r' = w x r, r'' = w' x r + w x r', r''' = w'' x r + 2 w' x r' + w x r'', l^(k) = p^(k) + r^(k);
    q q' = l.l'; q'' = (l'.l' + l.l'' - q'^2)/q; q''' = (3 l'.l'' + l.l''' - 3 q' q'')/q."""
    R = np.empty((3, 3))
    rotation_B_C_into(x[3], x[4], x[5], R)
    w, wd, wdd = omega_base_rates(x[3:], x_d1[3:], x_d2[3:], x_d3[3:])
    out = np.empty((4, 7))
    for i in range(7):
        r = mat3_vec(R, legs.top_C_m[i])
        r1 = cross3(w, r)
        r2 = cross3(wd, r) + cross3(w, r1)
        r3 = cross3(wdd, r) + 2.0 * cross3(wd, r1) + cross3(w, r2)
        l0 = x[:3] + r - legs.base_B_m[i]
        l1 = x_d1[:3] + r1
        l2 = x_d2[:3] + r2
        l3 = x_d3[:3] + r3
        q = math.sqrt(dot3(l0, l0))
        q1 = dot3(l0, l1) / q
        q2 = (dot3(l1, l1) + dot3(l0, l2) - q1 * q1) / q
        q3 = (3.0 * dot3(l1, l2) + dot3(l0, l3) - 3.0 * q1 * q2) / q
        out[0, i], out[1, i], out[2, i], out[3, i] = q, q1, q2, q3
    return out


@njit(cache=True, error_model="numpy")
def outer_leg_jacobian(legs: LegJoints, x):
    """(q, J_omega, J_x) of the six outer legs at pose x: lengths (eq 3), the paper's J on the twist
    (rows [n_i^T, (r_i x n_i)^T], eq 7) and J_x = J_omega diag(I, W) on the Euler-rate x' (eq 6 corrected)."""
    R = np.empty((3, 3))
    rotation_B_C_into(x[3], x[4], x[5], R)
    W = euler_rate_maps(x[4], x[5], 0.0, 0.0, 0.0, 0.0)[0]
    q = np.empty(6)
    J_omega = np.empty((6, 6))
    J_x = np.empty((6, 6))
    for i in range(6):
        r = mat3_vec(R, legs.top_C_m[i])
        leg = x[:3] + r - legs.base_B_m[i]
        q[i] = math.sqrt(dot3(leg, leg))
        n = leg / q[i]
        rn = cross3(r, n)
        J_omega[i, :3] = n
        J_omega[i, 3:] = rn
        J_x[i, :3] = n
        for j in range(3):
            J_x[i, 3 + j] = rn[0] * W[0, j] + rn[1] * W[1, j] + rn[2] * W[2, j]
    return q, J_omega, J_x


# forward kinematics' outcomes
FK_OK, FK_SINGULAR, FK_NO_CONVERGENCE, FK_DIVERGED, FK_OUT_OF_RANGE, FK_BAD_LENGTHS, FK_BAD_START = range(7)


@njit(cache=True, error_model="numpy")
def solve_forward_kinematics(legs: LegJoints, lengths_m, x0, tol_m, max_iter, cond_max):
    """Eq 5 by Newton-Raphson from x0 on the six outer legs: x_{k+1} = x_k - J_x^-1 (q(x_k) - q_meas),
    stopped when max |q(x_k) - q_meas| < tol_m. Returns (status FK_*, iterations, residual, cond, pose);
    J_x is judged at every iterate, the solution's too (linalg.factor_guarded); the pose means something
    only for FK_OK."""
    x = np.zeros(6)
    if not (lengths_m.shape[0] == 6 and all_finite(lengths_m)):
        return FK_BAD_LENGTHS, 0, np.inf, np.inf, x
    for i in range(6):
        if lengths_m[i] < legs.length_lo_m[i] or lengths_m[i] > legs.length_hi_m[i]:
            return FK_OUT_OF_RANGE, 0, np.inf, np.inf, x
    if not pose_ok(x0):
        return FK_BAD_START, 0, np.inf, np.inf, x
    x[:] = x0
    res = np.inf
    cond = np.nan
    for k in range(max_iter + 1):
        q, _, J = outer_leg_jacobian(legs, x)
        err = q - lengths_m
        res = np.max(np.abs(err))
        if res >= tol_m and k == max_iter:
            break
        LU, piv, cond = factor_guarded(J, cond_max)
        if not (cond <= cond_max):
            return FK_SINGULAR, k, res, cond, x
        if res < tol_m:
            return FK_OK, k, res, cond, x
        x -= lu_solve(LU, piv, err)
        if not all_finite(x) or abs(x[4]) > PITCH_MAX_RAD:
            return FK_DIVERGED, k + 1, res, cond, x
    return FK_NO_CONVERGENCE, max_iter, res, cond, x


# entry points from Python: numba types a NamedTuple argument in Python (~100 us a call, measured), a plain
# tuple in C, so Python hands over tuple(legs) and the kernel names the fields again
@njit(cache=True, error_model="numpy")
def _outer_leg_jacobian_entry(legs, x):
    return outer_leg_jacobian(LegJoints(*legs), x)


@njit(cache=True, error_model="numpy")
def _forward_kinematics_entry(legs, lengths_m, x0, tol_m, max_iter, cond_max):
    return solve_forward_kinematics(LegJoints(*legs), lengths_m, x0, tol_m, max_iter, cond_max)


def _vector(v, name: str) -> np.ndarray:
    """6 finite numbers as a contiguous float64 array, or ValueError naming the argument."""
    a = np.array(v, dtype=np.float64)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 6 finite numbers, got {np.asarray(v).tolist()}")
    return a


def check_reference(x, x_d1, x_d2, x_d3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A C3 reference sample as four float64 arrays, or ValueError naming what is wrong."""
    a = _vector(x, "x")
    if abs(a[4]) > PITCH_MAX_RAD:
        raise ValueError(f"x pitch {np.degrees(a[4]):.1f} deg is beyond +-80 deg")
    return a, _vector(x_d1, "x_d1"), _vector(x_d2, "x_d2"), _vector(x_d3, "x_d3")


class CylinderReferences(NamedTuple):
    """Cylinder references for one tick (eqs 55-57): joint-to-joint length and three derivatives.

    Arrays have 7 entries: the six outer cylinders, then the middle one (which is force-controlled:
    its length is what the pose implies, for supervision and the force controller's q, q').
    ``stroke_m`` is length minus retracted length; ``within_strokes`` flags each cylinder's stroke
    against its ends less the geometry's margin. (A NamedTuple: one is built every tick.)
    """

    length_m: np.ndarray
    length_d1: np.ndarray
    length_d2: np.ndarray
    length_d3: np.ndarray
    stroke_m: np.ndarray
    within_strokes: np.ndarray

    @property
    def ok(self) -> bool:
        return bool(np.all(self.within_strokes))


@njit(cache=True, error_model="numpy")
def references_from_lengths(legs: LegJoints, q) -> CylinderReferences:
    """The :class:`CylinderReferences` of the (4, 7) array of :func:`leg_references` (its rows, not copies)."""
    stroke = q[0] - legs.retracted_length_m
    within = (stroke >= legs.stroke_lo_m) & (stroke <= legs.stroke_hi_m)
    return CylinderReferences(q[0], q[1], q[2], q[3], stroke, within)


@njit(cache=True, error_model="numpy")
def _cylinder_references_entry(legs, x, x_d1, x_d2, x_d3):
    legs = LegJoints(*legs)
    return references_from_lengths(legs, leg_references(legs, x, x_d1, x_d2, x_d3))


def cylinder_references(geom: PlatformGeometry, x, x_d1, x_d2, x_d3) -> CylinderReferences:
    """q, q', q'', q''' of all seven cylinders for a C3 pose trajectory sample (eqs 55-57)."""
    x, v1, v2, v3 = check_reference(x, x_d1, x_d2, x_d3)
    return _cylinder_references_entry(tuple(leg_joints(geom)), x, v1, v2, v3)


@dataclass(frozen=True, eq=False)
class ForwardKinematicsResult:
    """Outcome of :func:`forward_kinematics`. ``pose`` is None unless ``ok``."""

    ok: bool
    pose: np.ndarray | None
    iterations: int
    residual_m: float
    condition_number: float
    reason: str = ""


def forward_kinematics(
    geom: PlatformGeometry,
    lengths_m,
    x0,
    tol_m: float = 1e-9,
    max_iter: int = 12,
    cond_max: float = 1e4,
) -> ForwardKinematicsResult:
    """Pose from the six measured outer lengths by Newton-Raphson from ``x0`` (eq 5,
    :func:`solve_forward_kinematics`).

    Failure is reported (``ok`` False with a reason), never a silent wrong pose: lengths outside the
    cylinders' range, a Jacobian whose condition number exceeds ``cond_max`` (near a singularity),
    no convergence within ``max_iter`` iterations, or a non-finite step.
    From the previous tick's pose the iteration converges quadratically: 2-3 iterations in the
    workspace (see ``tests/test_kinematics.py``). ``condition_number`` is the one that judged J_x
    (:mod:`motionbridge.platform.linalg`: a bound >= cond_2 when it certified acceptance).
    """
    q = np.array(lengths_m, dtype=np.float64).ravel()
    x = np.array(x0, dtype=np.float64).ravel()
    legs = leg_joints(geom)
    status, it, res, cond, pose = _forward_kinematics_entry(tuple(legs), q, x, float(tol_m), int(max_iter),
                                                            float(cond_max))
    return fk_result(legs, status, it, res, cond, pose, lengths_m, x0, int(max_iter))


def fk_result(legs: LegJoints, status, it, res, cond, pose, lengths_m, x0, max_iter: int) -> ForwardKinematicsResult:
    """The :class:`ForwardKinematicsResult` of :func:`solve_forward_kinematics`' outcome."""
    if status == FK_OK:
        return ForwardKinematicsResult(True, pose, int(it), float(res), float(cond))
    if status == FK_OUT_OF_RANGE:
        q = np.asarray(lengths_m, dtype=float)
        i = int(np.flatnonzero((q < legs.length_lo_m[:6]) | (q > legs.length_hi_m[:6]))[0])
        reason = (f"length {i} = {q[i]:.4f} m is outside "
                  f"[{legs.length_lo_m[i] + LENGTH_SLACK_M:.4f}, {legs.length_hi_m[i] - LENGTH_SLACK_M:.4f}] m")
    else:
        reason = {FK_SINGULAR: f"near a singularity (cond {cond:.3g})",
                  FK_NO_CONVERGENCE: f"no convergence in {max_iter} iterations (residual {res:.3g} m)",
                  FK_DIVERGED: "iteration diverged",
                  FK_BAD_LENGTHS: f"lengths must be 6 finite numbers, got {np.asarray(lengths_m).tolist()}",
                  FK_BAD_START: f"x0 must be 6 finite numbers with the pitch within +-80 deg, "
                                f"got {np.asarray(x0).tolist()}"}[int(status)]
    return ForwardKinematicsResult(False, None, int(it), float(res), float(cond), reason)


# ---------------------------------------------------------------- poses from a subset of lengths, park poses
def pose_from_lengths(geom, lengths_m, exclude: int, x0, tol_m: float = 1e-9, max_iter: int = 12,
                      cond_max: float = 1e4):
    """Forward kinematics from SIX of the SEVEN measured lengths (the six outer cylinders and the middle
    one, without cylinder ``exclude``): Newton-Raphson as eq 5 on the seven-leg model, the middle leg's
    row (eq 3 for its joints) standing in for the excluded one. Returns (pose, the seven lengths at that
    pose) or None (no convergence, near-singular, non-finite). The middle cylinder is nearly vertical
    under the platform's centre, so it replaces an outer leg well for heave, roll and pitch."""
    q_meas = np.asarray(lengths_m, dtype=float)
    rows = [k for k in range(7) if k != exclude]
    top = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m])
    base = np.vstack([geom.base_joints_B_m, geom.mid_base_B_m])
    x = np.asarray(x0, dtype=float).copy()
    if not (np.all(np.isfinite(q_meas)) and np.all(np.isfinite(x))):
        return None
    S = np.eye(6)
    for _ in range(max_iter + 1):
        R = R_from_euler(x[3:])
        r = top @ R.T
        leg = x[:3] + r - base
        q = np.sqrt(np.einsum("ij,ij->i", leg, leg))
        err = (q - q_meas)[rows]
        n = leg / q[:, None]
        S[3:, 3:] = W_base(x[3:])
        J = (np.hstack([n, np.cross(r, n)]) @ S)[rows]
        if float(np.max(np.abs(err))) < tol_m:
            if np.linalg.cond(J) > cond_max:
                return None
            return x, q
        try:
            step = np.linalg.solve(J, err)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        x = x - step
    return None


def park_pose(geom: PlatformGeometry, clearance_m: float) -> np.ndarray:
    """The neutral pose lowered until the shortest cylinder is ``clearance_m`` above its retracted stop."""
    z = np.zeros(6)

    def min_stroke(dz: float) -> float:
        x = geom.neutral_pose + np.array([0, 0, dz, 0, 0, 0])
        return float(np.min(cylinder_references(geom, x, z, z, z).stroke_m))

    if min_stroke(0.0) < clearance_m:
        raise ValueError(f"park clearance {clearance_m} m exceeds the neutral pose's shortest stroke")
    lo, hi = 0.0, 2.0  # dz > 0 lowers the platform (z down)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if min_stroke(mid) > clearance_m else (lo, mid)
    return geom.neutral_pose + np.array([0, 0, lo, 0, 0, 0])


def landed_strokes_m(geometry, clearance_m: float = 0.0) -> np.ndarray:
    """The seven strokes of the neutral pose lowered until its shortest cylinder is ``clearance_m`` above
    its retracted stop (0: touching it): where the node's local descent ends."""
    z = np.zeros(6)
    return np.asarray(cylinder_references(geometry, park_pose(geometry, clearance_m), z, z, z).stroke_m, dtype=float)
