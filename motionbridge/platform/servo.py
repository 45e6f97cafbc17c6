"""The platform servo: pose reference and sensor readings in, seven valve commands out.

One call of :meth:`PlatformServo.step` is the platform part of the 1 kHz tick (DESIGN section 1):
measured strokes -> lengths -> forward kinematics (eq 5, from the previous pose) -> measured pose;
reference pose and its derivatives -> cylinder references (eq 55-57) and the seven-force
distribution at the measured pose (eq 70) -> the dual controller (eq 39, 46) -> valve commands.
It holds the controller's state and the previous pose estimate; it knows nothing of buses or clocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbridge.platform.control import Controller, ControlOutput, ControllerState, initial_state
from motionbridge.platform.forces import ForceReference
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import CylinderReferences
from motionbridge.platform.tick import PlatformTick


@dataclass(frozen=True, eq=False)
class ServoOutput:
    """One servo tick: commands, what they were computed from, and the estimates."""

    u: np.ndarray  # (7,)
    pose_meas: np.ndarray  # (6,) forward kinematics of the measured strokes (last good if it failed)
    fk_ok: bool
    fk_iterations: int
    references: CylinderReferences
    forces: ForceReference
    control: ControlOutput


class PlatformServo:
    """References, force distribution, estimation and control for one platform."""

    def __init__(self, geom: PlatformGeometry, controller: Controller) -> None:
        self.geom = geom
        self.controller = controller
        self.tick = PlatformTick(geom)
        self.state: ControllerState = initial_state()
        self.pose_meas = geom.neutral_pose.copy()
        self.fk_failures = 0

    def reset(self, pose=None) -> None:
        self.state = initial_state()
        self.pose_meas = (self.geom.neutral_pose if pose is None else np.asarray(pose, dtype=float)).copy()
        self.fk_failures = 0

    def step(self, stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3) -> ServoOutput:
        stroke = np.asarray(stroke_m, dtype=float)
        lengths = stroke[:6] + self.geom.retracted_length_m[:6]
        fk = self.tick.forward_kinematics(lengths, self.pose_meas)
        if fk.ok:
            self.pose_meas = fk.pose
        else:
            self.fk_failures += 1
        refs = self.tick.references(x, x_d1, x_d2, x_d3)
        forces = self.tick.forces(self.pose_meas, x, x_d1, x_d2, x_d3)
        out = self.controller.step(self.state, stroke, p1_pa, p2_pa, refs, forces)
        self.state = out.state
        return ServoOutput(out.u, self.pose_meas.copy(), fk.ok, fk.iterations, refs, forces, out)
