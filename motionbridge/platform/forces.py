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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbridge.platform.dynamics import required_wrench
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import jacobian_omega, legs


@dataclass(frozen=True, eq=False)
class ForceDistribution:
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


def q_matrix(geom: PlatformGeometry, pose) -> np.ndarray:
    """Q(x) of eq 69 (twist form): [[J_w^T, j_m], [n_m^T L, 0]]."""
    x = np.asarray(pose, dtype=float)
    s = legs(geom, x)
    Jw = jacobian_omega(geom, x, s)
    R = s.R_B_C
    r_m = R @ geom.mid_top_C_m
    l_m = x[:3] + r_m - geom.mid_base_B_m
    n_m = l_m / np.linalg.norm(l_m)
    Q = np.zeros((7, 7))
    Q[:6, :6] = Jw.T
    Q[:3, 6] = n_m
    Q[3:6, 6] = np.cross(r_m, n_m)
    Q[6, :6] = s.n_B @ n_m
    return Q


def _solve(Q: np.ndarray, rhs: np.ndarray, cond_max: float):
    cond = float(np.linalg.cond(Q))
    if np.isfinite(cond) and cond <= cond_max:
        return np.linalg.solve(Q, rhs), cond
    return None, cond


def force_distribution(geom: PlatformGeometry, pose_meas, x_ref, x_ref_d1, x_ref_d2,
                       cond_max: float = 1e4) -> ForceDistribution:
    """The seven forces for the reference's motion at the measured pose (eq 70, guarded)."""
    xm = np.asarray(pose_meas, dtype=float)
    wrench = required_wrench(geom, xm, x_ref_d1, x_ref_d2)
    rhs = np.append(wrench, 0.0)
    tau, cond = _solve(q_matrix(geom, xm), rhs, cond_max)
    if tau is not None:
        return ForceDistribution(tau, cond, True, "measured")
    tau, cond_ref = _solve(q_matrix(geom, x_ref), rhs, cond_max)
    if tau is not None:
        return ForceDistribution(tau, cond_ref, True, "reference")
    tau = np.linalg.lstsq(q_matrix(geom, xm), rhs, rcond=1.0 / cond_max)[0]
    return ForceDistribution(tau, cond, False, "least-squares")


@dataclass(frozen=True, eq=False)
class ForceReference:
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


def _taylor(xm, x, v1, v2, v3, h):
    """The measured pose and the reference h seconds ahead along the reference's Taylor expansion."""
    return xm + h * v1, x + h * v1 + 0.5 * h * h * v2, v1 + h * v2 + 0.5 * h * h * v3, v2 + h * v3


def force_reference(geom: PlatformGeometry, pose_meas, x_ref, x_ref_d1, x_ref_d2, x_ref_d3,
                    h_s: float = 1e-3, cond_max: float = 1e4) -> ForceReference:
    """The seven forces (eq 70) and their rates along the reference.

    The rates are a central difference over +-h_s of the distribution evaluated on the reference's
    Taylor expansion (x, x', x'' advanced with x', x'', x'''), the measured pose advanced with the
    reference's rate. The error is O(h^2 x''''): checked against a fine difference in the tests.
    """
    x, v1, v2, v3 = (np.asarray(a, dtype=float) for a in (x_ref, x_ref_d1, x_ref_d2, x_ref_d3))
    xm = np.asarray(pose_meas, dtype=float)
    now = force_distribution(geom, xm, x, v1, v2, cond_max)
    fwd = force_distribution(geom, *_taylor(xm, x, v1, v2, v3, h_s), cond_max)
    bwd = force_distribution(geom, *_taylor(xm, x, v1, v2, v3, -h_s), cond_max)
    return ForceReference(now.force_n, (fwd.force_n - bwd.force_n) / (2.0 * h_s), now)


__all__ = ["ForceDistribution", "ForceReference", "force_distribution", "force_reference", "q_matrix"]
