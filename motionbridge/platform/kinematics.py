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

The cylinder references of eq 55-57 are computed in :func:`cylinder_references` directly from the
leg vectors l_i = p + R c_i - b_i and their time derivatives (q^2 = l.l differentiated three
times), which is exact and cheaper than forming J, J', J''; the test suite checks both routes
against each other and against finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import R_from_euler, W_base, W_base_d1, W_base_d2, omega_base_derivatives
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


def jacobian_omega(geom: PlatformGeometry, pose, state: LegState | None = None) -> np.ndarray:
    """The paper's J (eq 7) acting on the twist (p_dot, omega_B): rows [n_i^T, (r_i x n_i)^T]."""
    s = state or legs(geom, pose)
    return np.hstack([s.n_B, np.cross(s.r_B_m, s.n_B)])


def _S(beta) -> np.ndarray:
    S = np.eye(6)
    S[3:, 3:] = W_base(beta)
    return S


def jacobian(geom: PlatformGeometry, pose) -> np.ndarray:
    """J_x with q_dot = J_x x_dot for Euler-rate pose derivatives: J_x = J_omega diag(I, W)."""
    x = _pose(pose)
    return jacobian_omega(geom, x) @ _S(x[3:])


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


@dataclass(frozen=True, eq=False)
class CylinderReferences:
    """Cylinder references for one tick (eqs 55-57): joint-to-joint length and three derivatives.

    Arrays have 7 entries: the six outer cylinders, then the middle one (which is force-controlled:
    its length is what the pose implies, for supervision and the force controller's q, q').
    ``stroke_m`` is length minus retracted length; ``within_strokes`` flags each cylinder's stroke
    against its ends less the geometry's margin.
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


def cylinder_references(geom: PlatformGeometry, x, x_d1, x_d2, x_d3) -> CylinderReferences:
    """q, q', q'', q''' of all seven cylinders for a C3 pose trajectory sample (eqs 55-57)."""
    lr = leg_rates(geom, x, x_d1, x_d2, x_d3)
    # middle cylinder: the same formulas on its single leg
    x = np.asarray(x, dtype=float)
    v1, v2, v3 = (np.asarray(v, dtype=float) for v in (x_d1, x_d2, x_d3))
    R = lr.state.R_B_C
    rm = R @ geom.mid_top_C_m
    w, w1, w2 = lr.omega_B, lr.omega_B_d1, lr.omega_B_d2
    rm1 = np.cross(w, rm)
    rm2 = np.cross(w1, rm) + np.cross(w, rm1)
    rm3 = np.cross(w2, rm) + 2.0 * np.cross(w1, rm1) + np.cross(w, rm2)
    lm = x[:3] + rm - geom.mid_base_B_m
    lm1, lm2, lm3 = v1[:3] + rm1, v2[:3] + rm2, v3[:3] + rm3
    qm = float(np.sqrt(lm @ lm))
    qm1 = float(lm @ lm1) / qm
    qm2 = (float(lm1 @ lm1) + float(lm @ lm2) - qm1 * qm1) / qm
    qm3 = (3.0 * float(lm1 @ lm2) + float(lm @ lm3) - 3.0 * qm1 * qm2) / qm
    length = np.append(lr.state.length_m, qm)
    stroke = length - geom.retracted_length_m
    margin = geom.stroke_margin_m
    within = (stroke >= margin) & (stroke <= geom.stroke_m - margin)
    return CylinderReferences(
        length, np.append(lr.q_d1, qm1), np.append(lr.q_d2, qm2), np.append(lr.q_d3, qm3), stroke, within
    )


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
    """Pose from the six measured outer lengths by Newton-Raphson from ``x0`` (eq 5).

    x_{k+1} = x_k - J_x^{-1} (q(x_k) - q_meas), stopped when max |q(x_k) - q_meas| < ``tol_m``.
    Failure is reported (``ok`` False with a reason), never a silent wrong pose: lengths outside the
    cylinders' range, a Jacobian whose condition number exceeds ``cond_max`` (near a singularity),
    no convergence within ``max_iter`` iterations, or a non-finite step.
    From the previous tick's pose the iteration converges quadratically: 2-3 iterations in the
    workspace (see ``tests/test_kinematics.py``).
    """
    q_meas = np.asarray(lengths_m, dtype=float)
    if q_meas.shape != (6,) or not np.all(np.isfinite(q_meas)):
        return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"),
                                       f"lengths must be 6 finite numbers, got {np.asarray(lengths_m).tolist()}")
    lo, hi = geom.min_length_m[:6], geom.max_length_m[:6]
    slack = 1e-3
    if np.any(q_meas < lo - slack) or np.any(q_meas > hi + slack):
        i = int(np.flatnonzero((q_meas < lo - slack) | (q_meas > hi + slack))[0])
        return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"),
                                       f"length {i} = {q_meas[i]:.4f} m is outside [{lo[i]:.4f}, {hi[i]:.4f}] m")
    try:
        x = _pose(x0, "x0").copy()
    except ValueError as exc:
        return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"), str(exc))
    cond = float("nan")
    res = float("inf")
    for k in range(max_iter + 1):
        s = legs(geom, x)
        err = s.length_m - q_meas
        res = float(np.max(np.abs(err)))
        if res < tol_m:
            J = jacobian_omega(geom, x, s) @ _S(x[3:])
            cond = float(np.linalg.cond(J))
            if cond > cond_max:
                return ForwardKinematicsResult(False, None, k, res, cond, f"near a singularity (cond {cond:.3g})")
            return ForwardKinematicsResult(True, x, k, res, cond)
        if k == max_iter:
            break
        J = jacobian_omega(geom, x, s) @ _S(x[3:])
        cond = float(np.linalg.cond(J))
        if not np.isfinite(cond) or cond > cond_max:
            return ForwardKinematicsResult(False, None, k, res, cond, f"near a singularity (cond {cond:.3g})")
        dx = np.linalg.solve(J, err)
        x = x - dx
        if not np.all(np.isfinite(x)) or abs(x[4]) > np.radians(80.0):
            return ForwardKinematicsResult(False, None, k + 1, res, cond, "iteration diverged")
    return ForwardKinematicsResult(False, None, max_iter, res, cond,
                                   f"no convergence in {max_iter} iterations (residual {res:.3g} m)")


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
