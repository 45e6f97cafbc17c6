"""Drawing math for the operator dashboard: frames, cylinder transforms, colours, limit bars.

Pure functions over numpy arrays (no I/O, no clocks, no viser): :mod:`motionbridge.dashboard.app`
calls them and sends the results to the browser.

Frames. The project is aerospace z-down everywhere (frame B on the floor: x forward, y right, z down;
frame C on the top plate). Viser's world W is right-handed and z-up (viser's
``docs/source/conventions.rst``: world +Z up by default, poses given as ``wxyz`` quaternion and
``position`` of the local frame in its parent, ``T_parent_local``). The two differ by a half turn about
x: ``F = diag(1, -1, -1)``, so that x stays forward, y becomes left and z becomes up. The conversion
happens in one place, :func:`pose_to_world`, and every drawn thing goes through it:

* points: ``p_W = F p_B``;
* the moving plate: its drawn node is ``C_up``, the z-up twin of C (x forward, y left, z up, same
  origin). ``R_W_Cup = F R_B_C F`` (``F`` is its own inverse). Meshes of the plate and the cockpit
  (``web/da42_cockpit.obj``) are authored in ``C_up``.

Check: pitch theta > 0 is nose-up in the project (``R_B_C = Ry(theta)`` sends the nose (1, 0, 0) of C
to (cos theta, 0, -sin theta) in B, z negative = up). In W the nose becomes (cos theta, 0, +sin theta):
up, as a person looking at the page expects (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import R_from_euler

#: To viser's z-up world W from the project's z-down frame B (and to C_up from C): a half turn about x.
F_W_B = np.diag([1.0, -1.0, -1.0])
F_W_B.setflags(write=False)


@dataclass(frozen=True, eq=False)
class WorldPose:
    """A node pose in viser's world: ``position_W_m`` (3,) and unit quaternion ``wxyz`` (4,)."""

    position_W_m: np.ndarray
    wxyz: np.ndarray
    R_W_L: np.ndarray  # (3, 3) the same rotation as a matrix (to W from the node's local frame)


def _finite(v, shape, name) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


def quat_wxyz_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method, branch on the
    largest diagonal term so no division by a small number)."""
    R = _finite(R, (3, 3), "R")
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    d = (tr, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(d))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def points_to_world(points_B_m) -> np.ndarray:
    """Points (…, 3) in the z-down frame B to viser's z-up world W."""
    p = np.asarray(points_B_m, dtype=float)
    if p.shape[-1] != 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"points_B_m must be finite (..., 3), got shape {p.shape}")
    return p @ F_W_B.T


def pose_to_world(pose) -> WorldPose:
    """The one z-down -> z-up conversion: pose (x, y, z, roll, pitch, yaw) of C in B (z down) ->
    the pose of the drawn plate node ``C_up`` in viser's world (see the module docstring)."""
    x = _finite(pose, (6,), "pose")
    R_W_Cup = F_W_B @ R_from_euler(x[3:]) @ F_W_B
    return WorldPose(points_to_world(x[:3]), quat_wxyz_from_R(R_W_Cup), R_W_Cup)


def rotation_z_to(direction) -> np.ndarray:
    """A rotation matrix sending the local +z axis to the unit vector of ``direction`` (the shortest
    rotation; a half turn about x when the direction is -z)."""
    d = _finite(direction, (3,), "direction")
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise ValueError(f"direction must be non-zero, got {d.tolist()}")
    u = d / n
    z = np.array([0.0, 0.0, 1.0])
    c = float(u @ z)
    v = np.cross(z, u)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    # axis-angle form (well conditioned also near -z, where 1/(1 + c) of the short form is not)
    k = v / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


@dataclass(frozen=True, eq=False)
class CylinderDraw:
    """Where to draw one cylinder in W. The barrel mesh spans local z in [0, barrel_length_m] from its
    node at the floor joint; the rod mesh spans local z in [0, rod_length_m] from its node at the top
    joint, pointing back down the leg. Both keep their lengths; the telescoping shows the stroke."""

    base_W_m: np.ndarray  # (3,) floor joint
    top_W_m: np.ndarray  # (3,) top-plate joint
    length_m: float  # joint to joint
    barrel_wxyz: np.ndarray  # (4,) local +z along the leg, base -> top
    rod_wxyz: np.ndarray  # (4,) local +z along the leg, top -> base


def barrel_rod_lengths_m(retracted_length_m, stroke_m) -> tuple[np.ndarray, np.ndarray]:
    """Fixed drawn lengths of barrel and rod for each cylinder, chosen so that the two overlap at every
    stroke (by 0.05 m at full extension) and the rod never pokes out of the barrel's floor end at full
    retraction: barrel = retracted - 0.05 m, rod = stroke + 0.10 m (both at least 0.05 m)."""
    L0 = np.asarray(retracted_length_m, dtype=float)
    s = np.asarray(stroke_m, dtype=float)
    if L0.shape != s.shape or np.any(L0 <= 0) or np.any(s <= 0):
        raise ValueError(f"retracted_length_m and stroke_m must be positive and alike, got {L0} {s}")
    return np.maximum(L0 - 0.05, 0.05), np.maximum(s + 0.10, 0.05)


def cylinder_draws(geom, pose) -> list[CylinderDraw]:
    """The seven cylinders (0-5 outer, 6 middle) between their joints for the pose (z down, in B)."""
    x = _finite(pose, (6,), "pose")
    R_B_C = R_from_euler(x[3:])
    base_B = np.vstack([geom.base_joints_B_m, geom.mid_base_B_m[None, :]])
    top_C = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m[None, :]])
    top_B = x[:3] + top_C @ R_B_C.T
    base_W, top_W = points_to_world(base_B), points_to_world(top_B)
    out = []
    for i in range(7):
        d = top_W[i] - base_W[i]
        R = rotation_z_to(d)
        out.append(CylinderDraw(base_W[i], top_W[i], float(np.linalg.norm(d)), quat_wxyz_from_R(R),
                                quat_wxyz_from_R(rotation_z_to(-d))))
    return out


def tube_mesh(radius_m: float, length_m: float, segments: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder mesh along local +z from z = 0 to ``length_m`` (vertices (V, 3), faces (F, 3),
    counter-clockwise seen from outside)."""
    if not (radius_m > 0 and length_m > 0 and segments >= 3):
        raise ValueError(f"need radius_m > 0, length_m > 0, segments >= 3, got {radius_m}, {length_m}, {segments}")
    a = 2.0 * np.pi * np.arange(segments) / segments
    ring = np.stack([radius_m * np.cos(a), radius_m * np.sin(a), np.zeros(segments)], axis=1)
    top = ring + np.array([0.0, 0.0, length_m])
    v = np.vstack([ring, top, [[0.0, 0.0, 0.0], [0.0, 0.0, length_m]]])
    c0, c1 = 2 * segments, 2 * segments + 1
    f = []
    for i in range(segments):
        j = (i + 1) % segments
        f += [(i, j, segments + j), (i, segments + j, segments + i), (c0, j, i), (c1, segments + i, segments + j)]
    return v, np.array(f, dtype=np.int64)


def deck_mesh_Cup(top_joints_C_m, thickness_m: float = 0.06) -> tuple[np.ndarray, np.ndarray]:
    """The top plate as a slab through the convex hull of its joints (ordered by angle), in ``C_up``,
    its upper face at z = 0 (the plate centre C) and ``thickness_m`` below."""
    p = points_to_world(np.asarray(top_joints_C_m, dtype=float))  # C -> C_up is the same flip as B -> W
    order = np.argsort(np.arctan2(p[:, 1], p[:, 0]))
    ring = p[order, :2]
    n = len(ring)
    up = np.column_stack([ring, np.zeros(n)])
    lo = np.column_stack([ring, np.full(n, -thickness_m)])
    v = np.vstack([up, lo, [[0.0, 0.0, 0.0], [0.0, 0.0, -thickness_m]]])
    cu, cl = 2 * n, 2 * n + 1
    f = []
    for i in range(n):
        j = (i + 1) % n
        f += [(cu, i, j), (cl, n + j, n + i), (i, n + i, n + j), (i, n + j, j)]
    return v, np.array(f, dtype=np.int64)


# ---------------------------------------------------------------- colours (RGB 0-255)
_GREY = np.array([150.0, 156.0, 164.0])
_BLUE = np.array([40.0, 110.0, 235.0])  # pulling
_RED = np.array([230.0, 60.0, 40.0])  # pushing
_STEEL = np.array([205.0, 210.0, 216.0])
_AMBER = np.array([245.0, 170.0, 20.0])
_ALARM = np.array([235.0, 30.0, 30.0])


def _mix(a: np.ndarray, b: np.ndarray, t: float) -> tuple[int, int, int]:
    c = a + (b - a) * min(max(t, 0.0), 1.0)
    return int(round(c[0])), int(round(c[1])), int(round(c[2]))


def force_colour(force_n: float, max_push_n: float, max_pull_n: float) -> tuple[int, int, int]:
    """Barrel colour by force: grey at zero, towards red as the push nears ``max_push_n``, towards blue
    as the pull nears ``max_pull_n`` (both positive magnitudes). A non-finite force is shown as the
    alarm colour, never silently as grey."""
    if not (max_push_n > 0 and max_pull_n > 0):
        raise ValueError(f"max_push_n and max_pull_n must be positive, got {max_push_n}, {max_pull_n}")
    if not math.isfinite(force_n):
        return _mix(_ALARM, _ALARM, 0.0)
    if force_n >= 0:
        return _mix(_GREY, _RED, force_n / max_push_n)
    return _mix(_GREY, _BLUE, -force_n / max_pull_n)


def stroke_end_distance_m(stroke_m: float, stroke_max_m: float) -> float:
    """Distance (m) from the nearer stroke end (0 or ``stroke_max_m``); negative beyond an end."""
    if not stroke_max_m > 0:
        raise ValueError(f"stroke_max_m must be positive, got {stroke_max_m}")
    return float(min(stroke_m, stroke_max_m - stroke_m))


def stroke_end_colour(stroke_m: float, stroke_max_m: float, margin_m: float, warn_m: float) -> tuple[int, int, int]:
    """Rod colour by nearness to a stroke end: steel while farther than ``warn_m``, fading to amber at
    ``margin_m`` (the references' keep-out), alarm red inside the margin or beyond the ends, and for a
    non-finite stroke."""
    if not (0 <= margin_m < warn_m):
        raise ValueError(f"need 0 <= margin_m < warn_m, got margin_m={margin_m}, warn_m={warn_m}")
    if not math.isfinite(stroke_m):
        return _mix(_ALARM, _ALARM, 0.0)
    d = stroke_end_distance_m(stroke_m, stroke_max_m)
    if d <= margin_m:
        return _mix(_ALARM, _ALARM, 0.0)
    if d >= warn_m:
        return _mix(_STEEL, _STEEL, 0.0)
    return _mix(_AMBER, _STEEL, (d - margin_m) / (warn_m - margin_m))


@dataclass(frozen=True)
class LimitBar:
    """A value against its range for the pose panel: ``fraction`` 0..1 of the range (clipped),
    ``zero_fraction`` where zero (or the neutral) sits, ``use`` = |value - centre| / half-range on the
    side of the value (1 = at the limit, > 1 = beyond), ``level`` ok | warn | limit."""

    fraction: float
    zero_fraction: float
    use: float
    level: str


def limit_bar(value: float, lo: float, hi: float, centre: float = 0.0, warn_use: float = 0.8) -> LimitBar:
    """Place ``value`` in [lo, hi] (Table 1) with ``centre`` (0, or the neutral heave) as reference."""
    if not (lo < hi) or not (lo <= centre <= hi):
        raise ValueError(f"need lo < hi and lo <= centre <= hi, got lo={lo}, hi={hi}, centre={centre}")
    if not math.isfinite(value):
        return LimitBar(0.0, (centre - lo) / (hi - lo), float("inf"), "limit")
    span = hi - lo
    frac = min(max((value - lo) / span, 0.0), 1.0)
    side = (hi - centre) if value >= centre else (centre - lo)
    use = abs(value - centre) / side if side > 0 else float("inf")
    level = "limit" if use >= 1.0 else ("warn" if use >= warn_use else "ok")
    return LimitBar(frac, (centre - lo) / span, use, level)


def workspace_box_segments_W(lo_B, hi_B) -> np.ndarray:
    """The 12 edges (12, 2, 3) of the box of translational limits (x, y, z in B, z down) in W."""
    lo = _finite(lo_B, (3,), "lo_B")
    hi = _finite(hi_B, (3,), "hi_B")
    if np.any(lo >= hi):
        raise ValueError(f"lo_B must be below hi_B, got {lo.tolist()} / {hi.tolist()}")
    c = np.array([[(hi if (k >> j) & 1 else lo)[j] for j in range(3)] for k in range(8)])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return points_to_world(np.array([[c[a], c[b]] for a, b in edges]))


def pilot_eye_camera(pose, eye_Cup_m, look_ahead_m: float = 3.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera (position, look_at, up) in W for the pilot's eye preset: the eye point in ``C_up``
    (z-up plate frame) carried by the pose, looking along the cockpit's nose, up along its z."""
    wp = pose_to_world(pose)
    eye = wp.position_W_m + wp.R_W_L @ _finite(eye_Cup_m, (3,), "eye_Cup_m")
    return eye, eye + look_ahead_m * wp.R_W_L[:, 0], wp.R_W_L[:, 2].copy()


__all__ = [
    "F_W_B", "WorldPose", "CylinderDraw", "LimitBar", "quat_wxyz_from_R", "points_to_world", "pose_to_world",
    "rotation_z_to", "barrel_rod_lengths_m", "tube_mesh", "deck_mesh_Cup", "cylinder_draws", "force_colour", "stroke_end_distance_m",
    "stroke_end_colour", "limit_bar", "workspace_box_segments_W", "pilot_eye_camera",
]
