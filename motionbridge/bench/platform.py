"""Bench rows of the platform model's Python-facing functions (off the tick's path, which is one compiled
call, ``servo_step_us_*``): references + force distribution with rates, forward kinematics."""

from __future__ import annotations

import numpy as np

from motionbridge.bench import time_calls_us
from motionbridge.config import load_config
from motionbridge.platform.forces import force_reference
from motionbridge.platform.geometry import geometry_from_config
from motionbridge.platform.kinematics import cylinder_references, forward_kinematics, inverse_lengths


def _trajectory(geom, n: int):
    """A smooth 0.5 Hz roll/pitch/heave motion sampled at 1 kHz, with analytic derivatives."""
    t = np.arange(n) * 1e-3
    w = 2 * np.pi * 0.5
    amp = np.array([0.05, 0.04, 0.05, 0.08, 0.06, 0.05])
    phase = np.arange(6) * 0.7
    s, c = np.sin(w * t[:, None] + phase), np.cos(w * t[:, None] + phase)
    x = geom.neutral_pose + amp * s
    return x, amp * w * c, -amp * w * w * s, -amp * w**3 * c


def run(args) -> dict:
    geom = geometry_from_config(load_config(getattr(args, "config", None)))
    n = 2000 if args.quick else 20000
    x, v1, v2, v3 = _trajectory(geom, n + 50)
    rng = np.random.default_rng(0)
    xm = x + rng.normal(0.0, 1e-4, x.shape)

    def one_tick(i: int) -> None:
        cylinder_references(geom, x[i], v1[i], v2[i], v3[i])
        force_reference(geom, xm[i], x[i], v1[i], v2[i], v3[i])

    ref_us = time_calls_us(one_tick, n)
    lengths = np.array([inverse_lengths(geom, xi) for xi in x[: n // 10 + 50]])
    fk_us = time_calls_us(lambda i: forward_kinematics(geom, lengths[i + 1], x[i]), n // 10)
    return {
        "references_us_median": float(np.median(ref_us)),
        "references_us_p99": float(np.percentile(ref_us, 99)),
        "forward_kinematics_us_median": float(np.median(fk_us)),
        "forward_kinematics_us_p99": float(np.percentile(fk_us, 99)),
    }
