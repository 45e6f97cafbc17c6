"""The platform's per-tick computations on the compiled kernels: references and forces.

:class:`PlatformTick` gives the same results as :func:`kinematics.cylinder_references` and
:func:`forces.force_reference` (the readable references, checked against each other in
``tests/test_kernels.py``) at a few microseconds a call, for the 1 kHz loop.
"""

from __future__ import annotations

import numpy as np

from motionbridge.platform import _kernels as K
from motionbridge.platform.forces import ForceDistribution, ForceReference, force_reference
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import CylinderReferences, ForwardKinematicsResult

_PITCH_MAX = float(np.radians(80.0))


class PlatformTick:
    """Cylinder references and the seven-force distribution for one geometry, compiled."""

    def __init__(self, geom: PlatformGeometry, cond_max: float = 1e4, force_rate_h_s: float = 1e-3) -> None:
        self.geom = geom
        self.cond_max = float(cond_max)
        self.h_s = float(force_rate_h_s)
        self._base7 = np.ascontiguousarray(np.vstack([geom.base_joints_B_m, geom.mid_base_B_m]))
        self._top7 = np.ascontiguousarray(np.vstack([geom.top_joints_C_m, geom.mid_top_C_m]))
        self._base = np.ascontiguousarray(geom.base_joints_B_m)
        self._top = np.ascontiguousarray(geom.top_joints_C_m)
        self._midb = np.ascontiguousarray(geom.mid_base_B_m)
        self._midt = np.ascontiguousarray(geom.mid_top_C_m)
        self._cg = np.ascontiguousarray(geom.cg_C_m)
        self._I_O = np.ascontiguousarray(geom.inertia_origin_C_kgm2)
        self._lo = geom.stroke_margin_m
        self._hi = geom.stroke_m - geom.stroke_margin_m
        self._f = np.empty(7)

    @staticmethod
    def _vec(v, name: str) -> np.ndarray:
        a = np.ascontiguousarray(v, dtype=np.float64)
        if a.shape != (6,) or not K.all_finite(a):
            raise ValueError(f"{name} must be 6 finite numbers, got {np.asarray(v).tolist()}")
        return a

    def references(self, x, x_d1, x_d2, x_d3) -> CylinderReferences:
        """Eqs 55-57 for all seven cylinders (index 6 = middle)."""
        x = self._vec(x, "x")
        if abs(x[4]) > _PITCH_MAX:
            raise ValueError(f"x pitch {np.degrees(x[4]):.1f} deg is beyond +-80 deg")
        out = np.empty((4, 7))
        K.references(self._base7, self._top7, x, self._vec(x_d1, "x_d1"), self._vec(x_d2, "x_d2"),
                     self._vec(x_d3, "x_d3"), out)
        stroke = out[0] - self.geom.retracted_length_m
        within = (stroke >= self._lo) & (stroke <= self._hi)
        return CylinderReferences(out[0], out[1], out[2], out[3], stroke, within)

    def forces(self, pose_meas, x, x_d1, x_d2, x_d3) -> ForceReference:
        """Eq 70 and the forces' rates (as :func:`forces.force_reference`)."""
        xm = self._vec(pose_meas, "pose_meas")
        x, v1, v2, v3 = (self._vec(a, n) for a, n in ((x, "x"), (x_d1, "x_d1"), (x_d2, "x_d2"), (x_d3, "x_d3")))
        f = np.empty(7)
        rate = np.empty(7)
        cond = K.forces_with_rate(self._base, self._top, self._midb, self._midt, self.geom.mass_kg,
                                  self._cg, self._I_O, xm, x, v1, v2, v3, self.h_s, self.cond_max,
                                  f, rate, self._f)
        if np.isfinite(cond):
            return ForceReference(f, rate, ForceDistribution(f, float(cond), True, "measured"))
        # rare: an ill-conditioned Q somewhere along the difference; the guarded numpy path decides
        return force_reference(self.geom, xm, x, v1, v2, v3, self.h_s, self.cond_max)

    def forward_kinematics(self, lengths_m, x0, tol_m: float = 1e-9, max_iter: int = 12,
                           cond_max: float = 1e4) -> ForwardKinematicsResult:
        """Compiled :func:`kinematics.forward_kinematics` (same checks, same result)."""
        q = np.ascontiguousarray(lengths_m, dtype=np.float64)
        if q.shape != (6,) or not K.all_finite(q):
            return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"),
                                           f"lengths must be 6 finite numbers, got {np.asarray(lengths_m).tolist()}")
        lo, hi = self.geom.min_length_m[:6] - 1e-3, self.geom.max_length_m[:6] + 1e-3
        bad = (q < lo) | (q > hi)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"),
                                           f"length {i} = {q[i]:.4f} m is outside [{lo[i] + 1e-3:.4f}, "
                                           f"{hi[i] - 1e-3:.4f}] m")
        try:
            x0 = self._vec(x0, "x0")
        except ValueError as exc:
            return ForwardKinematicsResult(False, None, 0, float("inf"), float("inf"), str(exc))
        out = np.empty(6)
        status, it, res, cond = K.forward_kinematics(self._base, self._top, q, x0, tol_m, max_iter,
                                                     cond_max, _PITCH_MAX, out)
        if status == 0:
            return ForwardKinematicsResult(True, out, int(it), float(res), float(cond))
        reason = {1: f"near a singularity (cond {cond:.3g})", 2: f"no convergence in {max_iter} iterations "
                  f"(residual {res:.3g} m)", 3: "iteration diverged"}[int(status)]
        return ForwardKinematicsResult(False, None, int(it), float(res), float(cond), reason)
