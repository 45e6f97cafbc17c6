"""Generate ``web/da42_cockpit.obj``: a simple, recognisable DA42-like cockpit shell for the dashboard.

Run from the repository root: ``python web/make_cockpit.py`` (deterministic; the OBJ is committed).

Frame: ``C_up``, the z-up twin of the top-plate frame C (x forward, y LEFT, z up, metres, origin at
the top-plate centre; see ``motionbridge/dashboard/scene_math.py``). Parts (one OBJ object each; the
dashboard colours them by name):

* ``tub``: the cockpit floor and side walls of the fuselage section (DA42: about 1.2 m wide inside);
* ``glareshield`` and ``panel``: the instrument panel with its coaming;
* ``display_pfd``, ``display_mfd``: the two G1000 screens (PFD left, MFD centre-right);
* ``seat_left``, ``seat_right``: two pilot seats (cushion and back);
* ``stick_left``, ``stick_right``: the two control sticks; ``throttle``: the power-lever quadrant;
* ``canopy``: the forward-hinged bubble canopy (a half ellipsoid, drawn translucent);
* ``screen``: the cylindrical projection screen arc ahead of the cockpit (the paper's D-SIM-42 has a
  wrap-around visual).

Dimensions are approximate (DA42 cabin about 1.2 m wide, seats side by side, 8.56 m aircraft; the
platform's top plate has a 1.0 m joint radius), chosen to read well at a glance, not for accuracy.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def box(c, s):
    cx, cy, cz = c
    sx, sy, sz = (0.5 * v for v in s)
    v = np.array([[cx + i * sx, cy + j * sy, cz + k * sz] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
    # vertex index = 4*(i>0) + 2*(j>0) + (k>0); faces outward, counter-clockwise
    f = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
         (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    return v, np.array(f)


def merge(*parts):
    vs, fs, n = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def rotated_box(c, s, pitch_rad):
    """A box rotated about its own y axis (positive pitch tilts its top backwards)."""
    v, f = box((0.0, 0.0, 0.0), s)
    c_, s_ = math.cos(pitch_rad), math.sin(pitch_rad)
    R = np.array([[c_, 0, s_], [0, 1, 0], [-s_, 0, c_]])
    return v @ R.T + np.asarray(c), f


def half_ellipsoid(c, r, n_u=28, n_v=10):
    """Upper half of an ellipsoid with centre c and semi-axes r (z >= c_z)."""
    verts = [[c[0], c[1], c[2] + r[2]]]
    for j in range(1, n_v + 1):
        el = math.pi / 2 * (1 - j / n_v)
        for i in range(n_u):
            az = 2 * math.pi * i / n_u
            verts.append([c[0] + r[0] * math.cos(el) * math.cos(az), c[1] + r[1] * math.cos(el) * math.sin(az),
                          c[2] + r[2] * math.sin(el)])
    faces = []
    for i in range(n_u):
        faces.append((0, 1 + i, 1 + (i + 1) % n_u))
    for j in range(1, n_v):
        a0, b0 = 1 + (j - 1) * n_u, 1 + j * n_u
        for i in range(n_u):
            i1 = (i + 1) % n_u
            faces.append((a0 + i, b0 + i, b0 + i1))
            faces.append((a0 + i, b0 + i1, a0 + i1))
    return np.array(verts), np.array(faces)


def arc_surface(centre_xy, radius, az0, az1, z0, z1, n=40):
    """A vertical cylindrical strip (the projection screen), azimuth from +x towards +y (left)."""
    verts, faces = [], []
    for i in range(n + 1):
        a = az0 + (az1 - az0) * i / n
        x, y = centre_xy[0] + radius * math.cos(a), centre_xy[1] + radius * math.sin(a)
        verts += [[x, y, z0], [x, y, z1]]
    for i in range(n):
        a, b = 2 * i, 2 * i + 2
        faces += [(a, a + 1, b + 1), (a, b + 1, b)]
    return np.array(verts), np.array(faces)


def cockpit() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    parts = {}
    parts["tub"] = merge(
        box((0.0, 0.0, 0.04), (1.9, 1.25, 0.08)),  # floor
        box((0.0, 0.62, 0.30), (1.9, 0.05, 0.52)),  # left wall
        box((0.0, -0.62, 0.30), (1.9, 0.05, 0.52)),  # right wall
        box((-0.93, 0.0, 0.35), (0.05, 1.25, 0.62)),  # rear bulkhead
        box((0.88, 0.0, 0.28), (0.16, 1.25, 0.48)),  # nose section under the panel
    )
    parts["panel"] = rotated_box((0.70, 0.0, 0.72), (0.05, 1.15, 0.36), -0.25)
    parts["glareshield"] = rotated_box((0.64, 0.0, 0.92), (0.22, 1.15, 0.04), 0.15)
    parts["display_pfd"] = rotated_box((0.672, 0.27, 0.74), (0.01, 0.30, 0.22), -0.25)
    parts["display_mfd"] = rotated_box((0.672, -0.12, 0.74), (0.01, 0.30, 0.22), -0.25)
    for name, y in (("seat_left", 0.30), ("seat_right", -0.30)):
        parts[name] = merge(box((-0.15, y, 0.20), (0.50, 0.44, 0.14)),
                            rotated_box((-0.44, y, 0.55), (0.10, 0.44, 0.62), -0.22))
    for name, y in (("stick_left", 0.30), ("stick_right", -0.30)):
        parts[name] = merge(box((0.18, y, 0.30), (0.03, 0.03, 0.40)), box((0.18, y, 0.52), (0.06, 0.05, 0.08)))
    parts["throttle"] = merge(box((0.30, 0.0, 0.36), (0.30, 0.14, 0.12)), box((0.34, 0.0, 0.48), (0.03, 0.04, 0.14)))
    parts["canopy"] = half_ellipsoid((-0.05, 0.0, 0.56), (0.95, 0.64, 0.62))
    parts["screen"] = arc_surface((-0.15, 0.0), 1.65, -1.25, 1.25, 0.25, 1.75)
    return parts


def write_obj(parts, path: Path) -> None:
    lines = ["# DA42-like cockpit shell for the motionbridge dashboard; generated by web/make_cockpit.py",
             "# frame C_up: x forward, y left, z up, metres, origin at the top-plate centre"]
    n = 0
    for name, (v, f) in parts.items():
        lines.append(f"o {name}")
        lines += [f"v {a:.4f} {b:.4f} {c:.4f}" for a, b, c in v]
        lines += [f"f {a + 1 + n} {b + 1 + n} {c + 1 + n}" for a, b, c in f]
        n += len(v)
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    write_obj(cockpit(), Path(__file__).resolve().parent / "da42_cockpit.obj")
