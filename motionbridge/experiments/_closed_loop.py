"""Offline closed loop of servo and simulated plant, for the tracking experiments and tests.

Simulated time, 1 kHz, deterministic (seeded sensor noise). The loop is the platform part of the
bridge's tick: plant sensor readings -> :class:`~motionbridge.platform.servo.PlatformServo`
(forward kinematics, references, force distribution, dual controller) -> valve commands -> plant.
The plant's true state is recorded beside the servo's view for the figures; the servo never sees it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from motionbridge.platform.control import ControlGains, build_controller, control_settings
from motionbridge.platform.geometry import geometry_from_config
from motionbridge.platform.plant import Plant, PlantParams
from motionbridge.platform.servo import PlatformServo

TICK_S = 1e-3


@dataclass(frozen=True, eq=False)
class ClosedLoopRecord:
    """Arrays over ticks (first axis): references, truth and what the servo computed."""

    t_s: np.ndarray
    x_ref: np.ndarray  # (n, 6)
    pose_true: np.ndarray  # (n, 6)
    pose_meas: np.ndarray  # (n, 6) forward kinematics of the encoders
    stroke_ref_m: np.ndarray  # (n, 7)
    stroke_true_m: np.ndarray  # (n, 7)
    force_ref_n: np.ndarray  # (n, 7) the force distribution
    force_true_n: np.ndarray  # (n, 7) pneumatic force, truth
    force_sensed_n: np.ndarray  # (n, 7) from the sensed pressures
    u: np.ndarray  # (n, 7)
    saturated: np.ndarray  # (n, 7) bool
    fk_failures: int


def run_closed_loop(cfg, reference: Callable[[float], tuple], duration_s: float, *,
                    mismatch_scale: float = 1.0, ideal_plant: bool = False, seed: int = 1,
                    gains: ControlGains | None = None) -> ClosedLoopRecord:
    """Run ``duration_s`` of closed loop; ``reference(t)`` gives (x, x', x'', x''')."""
    geom = geometry_from_config(cfg)
    params = PlantParams.from_config(cfg)
    if ideal_plant:
        params = params.ideal()
    cfg_gains, mismatch = control_settings(cfg)
    controller = build_controller(geom, params, gains or cfg_gains, mismatch, mismatch_scale, TICK_S)
    plant = Plant(params, geom, seed=seed)
    servo = PlatformServo(geom, controller)
    x0 = reference(0.0)[0]
    r = plant.reset(pose=x0, middle_share=1.0)
    servo.reset(x0)
    n = int(round(duration_s / TICK_S))
    rec = {k: np.empty((n, d)) for k, d in (("x_ref", 6), ("pose_true", 6), ("pose_meas", 6), ("stroke_ref", 7),
                                             ("stroke_true", 7), ("force_ref", 7), ("force_true", 7),
                                             ("force_sensed", 7), ("u", 7))}
    sat = np.zeros((n, 7), dtype=bool)
    t = np.arange(n) * TICK_S
    for k in range(n):
        x, v1, v2, v3 = reference(t[k])
        out = servo.step(r.stroke_m, r.p1_pa, r.p2_pa, x, v1, v2, v3)
        r = plant.step(out.u, TICK_S)
        tr = plant.truth()
        rec["x_ref"][k] = x
        rec["pose_true"][k] = tr.pose
        rec["pose_meas"][k] = out.pose_meas
        rec["stroke_ref"][k] = out.references.stroke_m
        rec["stroke_true"][k] = tr.stroke_m
        rec["force_ref"][k] = out.forces.force_n
        rec["force_true"][k] = tr.force_pneumatic_n
        rec["force_sensed"][k] = out.control.force_n
        rec["u"][k] = out.u
        sat[k] = out.control.saturated
    return ClosedLoopRecord(t, rec["x_ref"], rec["pose_true"], rec["pose_meas"], rec["stroke_ref"],
                            rec["stroke_true"], rec["force_ref"], rec["force_true"], rec["force_sensed"],
                            rec["u"], sat, servo.fk_failures)


def onset_delay_ms(t, ref, meas, threshold: float) -> float:
    """Time from the reference first exceeding ``threshold`` (away from its start) to the measured
    signal doing the same: the paper's Figure 11 delay "from the beginning of the motion"."""
    r0, m0 = ref[0], meas[0]
    ir = np.flatnonzero(np.abs(ref - r0) > threshold)
    im = np.flatnonzero(np.abs(meas - m0) > threshold)
    if ir.size == 0 or im.size == 0:
        return float("nan")
    return float((t[im[0]] - t[ir[0]]) * 1e3)


def lag_ms(t, ref, meas, max_lag_s: float = 0.3) -> float:
    """The time shift of the reference that best matches the measurement (least squares), in ms."""
    dt = t[1] - t[0]
    best, best_k = np.inf, 0
    for k in range(int(max_lag_s / dt) + 1):
        e = meas[k:] - ref[: len(ref) - k]
        v = float(np.mean(e * e))
        if v < best:
            best, best_k = v, k
    return best_k * dt * 1e3


__all__ = ["ClosedLoopRecord", "run_closed_loop", "onset_delay_ms", "lag_ms"]
