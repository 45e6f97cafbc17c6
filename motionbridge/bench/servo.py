"""Speed of one platform servo tick (``servo_step_us_p50/p99``): :meth:`PlatformServo.step`, one compiled
call (forward kinematics + references + force distribution with rates + control).

Inputs follow a smooth 0.5 Hz motion of all six axes at 1 kHz: strokes of a pose 0.1 mm off the
reference, quantised to the encoders' 0.01 mm, chamber pressures wandering over the working range.
"""

from __future__ import annotations

import numpy as np

from motionbridge.bench import time_calls_us


def _inputs(geom, n: int):
    from motionbridge.bench.platform import _trajectory
    from motionbridge.conventions import R_from_euler
    from motionbridge.platform.kinematics import inverse_lengths

    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    x, v1, v2, v3 = _trajectory(geom, n)  # the references bench's 0.5 Hz motion
    xt = x + rng.normal(0.0, 1e-4, x.shape)
    strokes = np.empty((n, 7))
    for k in range(n):
        mid = xt[k, :3] + R_from_euler(xt[k, 3:]) @ geom.mid_top_C_m - geom.mid_base_B_m
        lengths = np.append(inverse_lengths(geom, xt[k]), np.linalg.norm(mid))
        strokes[k] = np.round((lengths - geom.retracted_length_m) / 1e-5) * 1e-5
    p1 = 3.0e5 + 1e5 * np.sin(3 * t[:, None] + np.arange(7)) + rng.normal(0, 500, (n, 7))
    p2 = 4.5e5 + 1e5 * np.cos(2 * t[:, None] + np.arange(7)) + rng.normal(0, 500, (n, 7))
    return [(strokes[k], p1[k], p2[k], x[k], v1[k], v2[k], v3[k]) for k in range(n)]


def run(args) -> dict:
    from motionbridge.config import load_config
    from motionbridge.experiments._closed_loop import TICK_S
    from motionbridge.platform.control import build_controller, control_settings
    from motionbridge.platform.geometry import geometry_from_config
    from motionbridge.platform.plant import PlantParams
    from motionbridge.platform.servo import PlatformServo

    cfg = load_config(getattr(args, "config", None))
    geom = geometry_from_config(cfg)
    gains, mismatch = control_settings(cfg)
    controller = build_controller(geom, PlantParams.from_config(cfg), gains, mismatch, 1.0, TICK_S)
    n = 2000 if getattr(args, "quick", False) else 20000
    inputs = _inputs(geom, n + 50)
    servo = PlatformServo(geom, controller)
    servo.reset(inputs[0][3])
    us = time_calls_us(lambda i: servo.step(*inputs[i]), n)
    return {
        "servo_step_us_p50": float(np.median(us)),
        "servo_step_us_p99": float(np.percentile(us, 99)),
    }
