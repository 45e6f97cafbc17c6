"""The platform servo: pose reference and sensor readings in, seven valve commands out.

One call of :meth:`PlatformServo.step` is the platform part of the 1 kHz tick (DESIGN section 1):
measured strokes -> lengths -> forward kinematics (eq 5, from the previous pose) -> measured pose;
reference pose and its derivatives -> cylinder references (eqs 55-57) and the seven-force
distribution at the measured pose (eq 70) -> the dual controller (eqs 39, 46) -> valve commands.
It holds the controller's state and the previous pose estimate; it knows nothing of buses or clocks.

The tick is ONE compiled call, :func:`servo_tick`, made of the stages' own compiled functions
(:mod:`~motionbridge.platform.kinematics`, :mod:`~motionbridge.platform.forces`,
:mod:`~motionbridge.platform.control`); under ``NUMBA_DISABLE_JIT=1`` the same code runs as Python.
A reference that is not four times 6 finite numbers, or whose pitch is beyond +-80 deg, raises
ValueError before anything changes: the servo is left as it was. A forward kinematics that fails keeps
the previous pose (and counts the failure); an ill-conditioned Q takes the distribution's fallbacks
(the reference pose's Q, then least squares, flagged not ok).

Every tick's results are fresh arrays: an output keeps its values after later ticks (the runtime hands
them to the dashboard and the recorder).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.platform.control import ControlLaw, Controller, ControlOutput, ControllerState, control_tick
from motionbridge.platform.control import initial_state
from motionbridge.platform.dynamics import RigidBody, rigid_body
from motionbridge.platform.forces import ForceReference, distribute_with_rate, distribution_from
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import (FK_OK, CylinderReferences, LegJoints, check_reference, leg_joints,
                                              leg_references, pose_ok, rates_ok, references_from_lengths,
                                              solve_forward_kinematics)


class ServoSettings(NamedTuple):
    """The tick's numerical settings."""

    cond_max: float = 1e4  # the force distribution's guard of Q (eq 69)
    force_rate_h_s: float = 1e-3  # step of the forces' rate (a central difference)
    fk_tol_m: float = 1e-9  # forward kinematics: residual of the lengths
    fk_max_iter: int = 12
    fk_cond_max: float = 1e4  # forward kinematics: guard of J_x


class ServoParams(NamedTuple):
    """Everything :func:`servo_tick` needs besides the inputs and the state."""

    legs: LegJoints
    body: RigidBody
    law: ControlLaw
    settings: ServoSettings


class TickResult(NamedTuple):
    """What :func:`servo_tick` returns."""

    references_ok: bool  # False: the reference was refused (nothing else is meaningful)
    fk_status: int  # kinematics.FK_*
    fk_iterations: int
    pose: np.ndarray  # (6,) the pose estimate after the tick (forward kinematics, or the previous one)
    references: CylinderReferences  # eqs 55-57
    force: np.ndarray  # (7,) eq 70
    force_d1: np.ndarray  # (7,)
    force_cond: float
    force_source: int  # forces.SOURCE_*
    control: ControlOutput  # the controller's tick, its next state included


@njit(cache=True, error_model="numpy")
def servo_tick(p: ServoParams, stroke, p1, p2, x, x_d1, x_d2, x_d3, pose_prev, theta, integral, s_hat, v_hat,
               initialised) -> TickResult:
    """One platform tick: measured strokes -> forward kinematics of the outer lengths from ``pose_prev``
    -> pose estimate (the previous one if it fails); the reference -> cylinder references and the force
    distribution with rates at the estimate; the controller's tick. The arguments are not written."""
    if not (pose_ok(x) and rates_ok(x_d1) and rates_ok(x_d2) and rates_ok(x_d3)):
        z = np.zeros(7)
        no = np.zeros(7, np.bool_)
        refs = CylinderReferences(z, z, z, z, z, no)
        control = ControlOutput(z, ControllerState(theta.copy(), integral, s_hat.copy(), v_hat.copy(), True), z, z,
                                z[:6], z, no)
        return TickResult(False, 0, 0, pose_prev.copy(), refs, z, z, 0.0, 0, control)
    st = p.settings
    status, iterations, _, _, pose = solve_forward_kinematics(p.legs, stroke[:6] + p.legs.retracted_length_m[:6],
                                                              pose_prev, st.fk_tol_m, st.fk_max_iter, st.fk_cond_max)
    if status != FK_OK:
        pose = pose_prev.copy()
    refs = references_from_lengths(p.legs, leg_references(p.legs, x, x_d1, x_d2, x_d3))
    force, force_d1, cond, source = distribute_with_rate(p.legs, p.body, pose, x, x_d1, x_d2, x_d3,
                                                         st.force_rate_h_s, st.cond_max)
    u, sat, force_meas, target, friction, theta_next, integral_next, s_hat_next, v_hat_next = control_tick(
        p.law, stroke, p1, p2, refs.stroke_m, refs.length_d1, refs.length_d2, refs.length_d3, force, force_d1, theta,
        integral, s_hat, v_hat, initialised)
    control = ControlOutput(u, ControllerState(theta_next, integral_next, s_hat_next, v_hat_next, True), force_meas,
                            target, friction, stroke - refs.stroke_m, sat)
    return TickResult(True, status, iterations, pose, refs, force, force_d1, cond, source, control)


@njit(cache=True, error_model="numpy")
def _servo_tick_entry(legs, body, law, settings, stroke, p1, p2, x, x_d1, x_d2, x_d3, pose_prev, theta, integral,
                      s_hat, v_hat, initialised):
    """:func:`servo_tick` from Python. numba types a NamedTuple argument in Python (~100 us a call,
    measured) but a plain tuple in C: the servo hands over its records as plain tuples, named again here."""
    p = ServoParams(LegJoints(*legs), RigidBody(*body), ControlLaw(*law), ServoSettings(*settings))
    return servo_tick(p, stroke, p1, p2, x, x_d1, x_d2, x_d3, pose_prev, theta, integral, s_hat, v_hat, initialised)


class ServoOutput(NamedTuple):
    """One servo tick: commands, what they were computed from, and the estimates."""

    u: np.ndarray  # (7,)
    pose_meas: np.ndarray  # (6,) forward kinematics of the measured strokes (last good if it failed)
    fk_ok: bool
    fk_iterations: int
    references: CylinderReferences
    forces: ForceReference
    control: ControlOutput


def _vector(v) -> np.ndarray:
    """A reference vector as the compiled tick takes it: a writable C-contiguous float64 copy (one type
    for every caller: a read-only record would be another specialisation of the tick, loaded from
    numba's cache at its first call, ~100 ms in the middle of the live loop); not 1-d: [nan], refused."""
    a = np.array(v, dtype=np.float64)
    return a if a.ndim == 1 else np.full(1, np.nan)


def _array(v, name: str, n: int) -> np.ndarray:
    a = np.ascontiguousarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must be {n} numbers, got {np.asarray(v).tolist()}")
    return a


class PlatformServo:
    """References, force distribution, estimation and control for one platform."""

    def __init__(self, geom: PlatformGeometry, controller: Controller,
                 settings: ServoSettings = ServoSettings()) -> None:
        self.geom = geom
        self.controller = controller
        self.params = ServoParams(leg_joints(geom), rigid_body(geom), controller.law(), settings)
        self._args = tuple(tuple(record) for record in self.params)
        self.state: ControllerState = initial_state()
        self.pose_meas = geom.neutral_pose.copy()
        self.fk_failures = 0

    def reset(self, pose=None) -> None:
        self.state = initial_state()
        self.pose_meas = (self.geom.neutral_pose if pose is None else np.asarray(pose, dtype=float)).copy()
        self.fk_failures = 0

    def step(self, stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3) -> ServoOutput:
        """One tick (:func:`servo_tick`); a ValueError for a bad reference leaves the servo unchanged."""
        st = self.state
        stroke = _array(stroke_m, "stroke_m", 7)
        r = _servo_tick_entry(*self._args, stroke, _array(p1_pa, "p1_pa", 7), _array(p2_pa, "p2_pa", 7), _vector(x),
                              _vector(x_d1), _vector(x_d2), _vector(x_d3), self.pose_meas, st.theta_n,
                              float(st.force_integral_n_s), st.s_hat_m, st.v_hat_mps, bool(st.initialised))
        if not r.references_ok:
            check_reference(x, x_d1, x_d2, x_d3)  # raises, naming what is wrong
            raise ValueError(f"reference refused: x={np.asarray(x).tolist()}")
        fk_ok = r.fk_status == FK_OK
        if fk_ok:
            self.pose_meas = r.pose
        else:
            self.fk_failures += 1
        control = r.control
        self.state = control.state
        forces = ForceReference(r.force, r.force_d1, distribution_from(r.force, r.force_cond, r.force_source))
        return ServoOutput(control.u, r.pose.copy(), fk_ok, r.fk_iterations, r.references, forces, control)
