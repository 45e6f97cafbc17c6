"""What a motion source gives the motion computer: one frame of the aircraft's motion at the pilot.

Every source (the project's own host link, FlightGear's native FDM, the in-process flight model)
produces :class:`MotionInput` frames. The motion computer only reads these; it never steps a flight
model itself. SI units, body axes of the aircraft (x forward, y right, z down; see
``motionbridge/conventions.py``).

:func:`input_problem` is the one plausibility check every source applies before a frame is used:
a frame it names is counted as bad and dropped, never applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import G0_MPS2

# flags (a bit set)
FLAG_ON_GROUND = 1 << 0   # some contact point of the aircraft touches the ground
FLAG_PAUSED = 1 << 1      # the host's simulation is paused or frozen: the motion is held, not moving
FLAG_FM_FAILED = 1 << 2   # the host's flight model failed: the motion computer faults (controlled descent)
FLAGS_KNOWN = FLAG_ON_GROUND | FLAG_PAUSED | FLAG_FM_FAILED

# plausibility bounds: beyond these a frame is not an aircraft's motion but a broken source
F_MAX_MPS2 = 10.0 * G0_MPS2          # specific force, per axis
OMEGA_MAX_RADPS = 10.0               # body rates, per axis
OMEGA_D1_MAX_RADPS2 = 100.0          # body angular accelerations, per axis
G_LOCAL_RANGE_MPS2 = (9.0, 10.5)     # apparent gravity the source's model used


@dataclass(frozen=True)
class MotionInput:
    """One frame of a motion source."""

    t_s: float                      # the source's simulation time of this frame
    seq: int                        # the source's frame counter (rising)
    f_pilot_B_mps2: np.ndarray      # (3,) specific force at the pilot's eye point
    omega_B_radps: np.ndarray       # (3,) body rates p, q, r
    omega_d1_B_radps2: np.ndarray   # (3,) body angular accelerations
    euler_rad: np.ndarray           # (3,) phi, theta, psi (ZYX)
    g_local_mps2: float = G0_MPS2   # the gravity the source's model used (the cueing removes G0)
    flags: int = 0
    input_stamp_ns: int = 0         # the pilot input this frame answers, on the host's monotonic clock (0: unknown)


def input_problem(m: MotionInput) -> str | None:
    """None if the frame is plausible, else one line naming what is wrong."""
    if not (math.isfinite(m.t_s) and m.t_s >= 0.0):
        return f"time {m.t_s!r} is not a finite non-negative number"
    for name, v, bound in (("specific force", m.f_pilot_B_mps2, F_MAX_MPS2),
                           ("body rates", m.omega_B_radps, OMEGA_MAX_RADPS),
                           ("angular accelerations", m.omega_d1_B_radps2, OMEGA_D1_MAX_RADPS2)):
        a = np.asarray(v, dtype=float)
        if a.shape != (3,) or not all(map(math.isfinite, a.tolist())):   # floats: a few us, not numpy's 20
            return f"{name} {a.tolist()} is not three finite numbers"
        if max(map(abs, a.tolist())) > bound:
            return f"{name} {a.tolist()} beyond +-{bound:g}"
    e = np.asarray(m.euler_rad, dtype=float)
    if e.shape != (3,) or not all(map(math.isfinite, e.tolist())):
        return f"attitude {e.tolist()} is not three finite numbers"
    if abs(e[0]) > math.pi + 1e-9 or abs(e[1]) > math.pi / 2 + 1e-9 or abs(e[2]) > 2 * math.pi + 1e-9:
        return f"attitude {e.tolist()} rad out of range (|roll| <= pi, |pitch| <= pi/2, |heading| <= 2 pi)"
    lo, hi = G_LOCAL_RANGE_MPS2
    if not (lo <= m.g_local_mps2 <= hi):
        return f"gravity {m.g_local_mps2!r} m/s^2 outside {lo}..{hi}"
    if m.flags & ~FLAGS_KNOWN:
        return f"unknown flags 0x{m.flags:x}"
    return None
