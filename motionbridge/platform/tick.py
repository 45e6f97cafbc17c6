"""The platform's per-tick computations on the compiled kernels: references, forces, forward kinematics.

:class:`PlatformTick` gives the same results as :func:`kinematics.cylinder_references`,
:func:`forces.force_reference` and :func:`kinematics.forward_kinematics` (the readable references,
checked against each other in ``tests/test_kernels.py``) at a few microseconds a call, for the 1 kHz
loop. One difference is documented in :mod:`motionbridge.platform._kernels`: an accepted matrix's
``condition_number`` is the bound ||A||_F ||A^-1||_F >= cond_2 (a rejected one's is cond_2 itself);
accept/reject is decided as in the references.

Each method makes one compiled call that also checks its inputs; only when that call reports a bad
input (or gets arguments that are not float64 C-contiguous writable arrays) does Python look at them,
to raise the references' ValueError or to convert and retry.
"""

from __future__ import annotations

import numpy as np

from motionbridge.platform import _kernels as K
from motionbridge.platform.forces import ForceDistribution, ForceReference, force_reference
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import CylinderReferences, ForwardKinematicsResult
from motionbridge.platform.kinematics import forward_kinematics as kinematics_forward_kinematics

_PITCH_MAX = float(np.radians(80.0))
_F64 = np.float64


def _vec(v, name: str) -> np.ndarray:
    """6 finite numbers as a fresh writable float64 array, or ValueError naming the argument."""
    a = np.array(v, dtype=_F64)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 6 finite numbers, got {np.asarray(v).tolist()}")
    return a


class PlatformTick:
    """Cylinder references, the seven-force distribution and forward kinematics for one geometry,
    compiled. ``cond_max`` guards the force distribution's Q (eq 69) and ``force_rate_h_s`` is the
    step of the forces' rate, as in :func:`forces.force_reference`."""

    def __init__(self, geom: PlatformGeometry, cond_max: float = 1e4, force_rate_h_s: float = 1e-3) -> None:
        if not (np.isfinite(cond_max) and cond_max >= 1.0):
            raise ValueError(f"cond_max must be a finite number >= 1, got {cond_max!r}")
        if not (np.isfinite(force_rate_h_s) and 0.0 < force_rate_h_s <= 0.1):
            raise ValueError(f"force_rate_h_s must be in (0, 0.1] s, got {force_rate_h_s!r}")
        self.geom = geom
        self.cond_max = float(cond_max)
        self.h_s = float(force_rate_h_s)
        c = lambda a: np.array(a, dtype=_F64, order="C")  # noqa: E731  (fresh, writable: the kernels' types)
        self._base7 = c(np.vstack([geom.base_joints_B_m, geom.mid_base_B_m]))
        self._top7 = c(np.vstack([geom.top_joints_C_m, geom.mid_top_C_m]))
        self._cg = c(geom.cg_C_m)
        self._I_O = c(geom.inertia_origin_C_kgm2)
        lim = np.empty((K.N_LIM, 7))
        lim[K.L_RETR] = geom.retracted_length_m
        lim[K.L_SLO] = geom.stroke_margin_m
        lim[K.L_SHI] = geom.stroke_m - geom.stroke_margin_m
        lim[K.L_QMIN] = geom.min_length_m - 1e-3
        lim[K.L_QMAX] = geom.max_length_m + 1e-3
        self._lim = lim
        sc = np.zeros(K.N_SC)
        sc[K.S_MASS], sc[K.S_COND], sc[K.S_H] = geom.mass_kg, self.cond_max, self.h_s
        sc[K.S_FKTOL], sc[K.S_FKITER], sc[K.S_FKCOND], sc[K.S_PITCH] = 1e-9, 12, 1e4, _PITCH_MAX
        self._sc = sc
        self._wk = np.zeros(K.N_WK)  # kernel scratch (never handed out)
        self._piv = np.zeros(K.N_IWK, dtype=np.int64)
        # calls decided by the readable numpy path instead of the kernel (an ill-conditioned Q for the
        # forces, a condition number within rounding of the limit for forward kinematics): the tests that
        # compare the kernel with the reference assert which one ran
        self.reference_decisions = 0

    def references(self, x, x_d1, x_d2, x_d3) -> CylinderReferences:
        """Eqs 55-57 for all seven cylinders (index 6 = middle)."""
        out = np.empty((5, 7))
        within = np.empty(7, dtype=np.bool_)
        try:
            code = K.references_checked(self._base7, self._top7, x, x_d1, x_d2, x_d3, self._lim, self._sc,
                                        out[:4], out[4], within, self._wk)
        except TypeError:  # not float64 arrays (lists, integers, 2-d): convert (and check) first
            x, x_d1, x_d2, x_d3 = _vec(x, "x"), _vec(x_d1, "x_d1"), _vec(x_d2, "x_d2"), _vec(x_d3, "x_d3")
            code = K.references_checked(self._base7, self._top7, x, x_d1, x_d2, x_d3, self._lim, self._sc,
                                        out[:4], out[4], within, self._wk)
        if code != 0:
            self._raise_reference(x, x_d1, x_d2, x_d3)
        return CylinderReferences(out[0], out[1], out[2], out[3], out[4], within)

    @staticmethod
    def _raise_reference(x, x_d1, x_d2, x_d3):
        a = _vec(x, "x")
        _vec(x_d1, "x_d1"), _vec(x_d2, "x_d2"), _vec(x_d3, "x_d3")
        if abs(a[4]) > _PITCH_MAX:
            raise ValueError(f"x pitch {np.degrees(a[4]):.1f} deg is beyond +-80 deg")
        # the kernel checks exactly the above; should the two ever disagree, the tick still must not pass
        raise ValueError(f"reference rejected by the compiled check: x={np.asarray(x).tolist()}")

    def forces(self, pose_meas, x, x_d1, x_d2, x_d3) -> ForceReference:
        """Eq 70 and the forces' rates (as :func:`forces.force_reference`)."""
        fr = np.empty((2, 7))
        try:
            cond = K.forces_checked(self._base7, self._top7, self._cg, self._I_O, self._sc, pose_meas, x, x_d1,
                                    x_d2, x_d3, fr[0], fr[1], self._wk, self._piv)
        except TypeError:
            pose_meas, x, x_d1, x_d2, x_d3 = (_vec(a, n) for a, n in ((pose_meas, "pose_meas"), (x, "x"),
                                              (x_d1, "x_d1"), (x_d2, "x_d2"), (x_d3, "x_d3")))
            cond = K.forces_checked(self._base7, self._top7, self._cg, self._I_O, self._sc, pose_meas, x, x_d1,
                                    x_d2, x_d3, fr[0], fr[1], self._wk, self._piv)
        if cond <= self.cond_max:
            f = fr[0]
            return ForceReference(f, fr[1], ForceDistribution(f, cond, True, "measured"))
        xm, x, v1, v2, v3 = (_vec(a, n) for a, n in ((pose_meas, "pose_meas"), (x, "x"), (x_d1, "x_d1"),
                                                     (x_d2, "x_d2"), (x_d3, "x_d3")))
        # rare: an ill-conditioned Q somewhere along the difference; the guarded numpy path decides
        self.reference_decisions += 1
        return force_reference(self.geom, xm, x, v1, v2, v3, self.h_s, self.cond_max)

    def forward_kinematics(self, lengths_m, x0, tol_m: float = 1e-9, max_iter: int = 12,
                           cond_max: float = 1e4) -> ForwardKinematicsResult:
        """Compiled :func:`kinematics.forward_kinematics` (same checks, same result)."""
        out = np.empty(6)
        try:
            res = K.forward_kinematics(self._base7, self._top7, lengths_m, x0, tol_m, max_iter, cond_max, _PITCH_MAX,
                                       self._lim, out, self._wk, self._piv)
        except TypeError:  # lists, integer arrays, other shapes: converted; a wrong shape is reported by the kernel
            q, x = np.array(lengths_m, dtype=_F64), np.array(x0, dtype=_F64)
            q, x = (a if a.shape == (6,) else np.full(1, np.nan) for a in (q, x))
            res = K.forward_kinematics(self._base7, self._top7, q, x, float(tol_m), int(max_iter), float(cond_max),
                                       _PITCH_MAX, self._lim, out, self._wk, self._piv)
        status = int(res[0])
        if status == 7:  # J_x's condition within rounding of cond_max: decided by the reference (np.linalg.cond)
            self.reference_decisions += 1
            return kinematics_forward_kinematics(self.geom, lengths_m, x0, tol_m, max_iter, cond_max)
        if status < 4:
            return fk_result(status, int(res[1]), res[2], res[3], out, int(max_iter))
        inf = float("inf")
        if status == 4:
            i, lim = int(res[1]), self._lim
            reason = (f"length {i} = {float(np.asarray(lengths_m)[i]):.4f} m is outside "
                      f"[{lim[K.L_QMIN, i] + 1e-3:.4f}, {lim[K.L_QMAX, i] - 1e-3:.4f}] m")
        elif status == 5:
            reason = f"lengths must be 6 finite numbers, got {np.asarray(lengths_m).tolist()}"
        else:
            reason = f"x0 must be 6 finite numbers, got {np.asarray(x0).tolist()}"
        return ForwardKinematicsResult(False, None, 0, inf, inf, reason)


def fk_result(status: int, it: int, res: float, cond: float, pose, max_iter: int) -> ForwardKinematicsResult:
    """The :class:`ForwardKinematicsResult` of a compiled Newton-Raphson's status (see ``_kernels``)."""
    if status == 0:
        return ForwardKinematicsResult(True, pose, it, float(res), float(cond))
    reason = {1: f"near a singularity (cond {cond:.3g})",
              2: f"no convergence in {max_iter} iterations (residual {res:.3g} m)",
              3: "iteration diverged"}[status]
    return ForwardKinematicsResult(False, None, it, float(res), float(cond), reason)
