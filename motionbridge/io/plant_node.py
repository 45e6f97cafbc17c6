"""The simulated plant as a CAN node: valves, cylinders and platform behind the bus, like the hardware.

:class:`PlantNode` owns a :class:`~motionbridge.platform.plant.Plant` and a python-can bus. Each tick of
its own clock (``[can.node] tick_s``, 1 ms) it reads every frame waiting on the bus through a
:class:`~motionbridge.io.messages.FrameChecker` (bad frames are counted and dropped), decides its state,
steps the plant one tick with the valve commands it applies, and sends a ``Sensors`` frame; every
``heartbeat_period_s`` it also sends a ``NodeHeartbeat`` with its state and drop counters.
:meth:`PlantNode.tick` is driven by the caller (offline, simulated time); :meth:`PlantNode.run` paces
ticks on absolute ``perf_counter_ns`` deadlines (the process mode of ``motionbridge plant``).

States (:class:`~motionbridge.io.messages.NodeState`):

* INIT: no valid command stream yet. SAFE: the bridge asks for the safe state (mode SAFE), or the
  enable stream is not yet confirmed. ACTIVE: the bridge's commands are applied. TIMEOUT: no valid
  ValveCommand for ``command_timeout_s`` (20 ms) or no valid BridgeHeartbeat for
  ``heartbeat_timeout_s`` (100 ms). ESTOP: a valid EStop frame asserted it; latched until an EStop
  release frame, after which the node is SAFE.
* To become ACTIVE (from INIT, SAFE or TIMEOUT): ``resume_frames`` consecutive valid ENABLE commands
  (no counter gap between them) and a live bridge heartbeat. A lost frame while ACTIVE holds the last
  command (as a valve driver holds its output) until the timeout.
* Safe state of a valve, in every state but ACTIVE: command 0, the spool centred. On a Festo MPYE
  proportional valve (the paper's valve class) the 0-10 V set-point has its closed mid position at
  5 V, while 0 V (a broken wire) means fully open in one direction; a valve-driver module therefore
  holds the mid position itself when its command stream stops, rather than leaving the analogue
  output at 0 V. Mid position = all working ports closed (only the spool's leakage flows): the
  cylinders hold roughly where they are (a slow sag through leakage). The controlled descent to
  the park position is the bridge supervisor's job, with a live stream; the node only makes sure
  nothing moves on stale commands. Each valve's ``Safe`` bit in the Sensors frame is set.
* TIMEOUT is two-staged, like the substitute behaviour of a real I/O module's watchdog (issue 8,
  docs/safety.md): valves centred for ``timeout_hold_s`` (20 ms: a short dropout rides through and
  the bridge may resume), then the node's OWN descent on its own encoders and pressure sensors
  (:class:`LocalDescent`: a C3 joint-space stop-then-move from the measured strokes and stroke rates
  to the landed strokes, a force loop inside a PID per cylinder), so that an abandoned platform
  comes down smoothly onto its stops instead of hanging in the air. The bridge hands over to it on
  purpose whenever it has no feedback (it stops its command stream, :mod:`motionbridge.monitors`).
* Supply isolation (issue 8, docs/safety.md): each valve has a supply shut-off (a 3/2 solenoid valve in
  its supply branch, :meth:`~motionbridge.platform.plant.Plant.set_isolation`). A valid ValveCommand
  (one the frame checker accepts) whose ``VC_Isolate`` bit i is set, in any mode and any node state,
  LATCHES valve i's isolation: its solenoid is de-energised (supply seat shut, branch
  vented: a spool stuck open leaves the cylinder passive) and the Sensors frame's ``SN_Iso{i}`` bit is
  set from then on. Only ``VC_IsoReset`` (or an e-stop release) clears the latch, and only while the
  node's own encoders show the platform at rest (every stroke rate below
  ``isolation_reset_rate_max_mps``). The node's own descent leaves isolated cylinders out
  (:class:`LocalDescent` ``exclude``): the other six (five outer and the middle one) still define
  the pose, the passive one follows. A new isolation latched while ACTIVE ends the bridge's control
  AT ONCE: the bridge's controller assumes seven working legs, so the node goes to its substitute
  behaviour (TIMEOUT, its own descent on the other cylinders) in the same tick instead of after the
  watchdog's 20 ms + 20 ms (measured on ``valve_stuck_open``: those 40 ms of centred valves against
  the venting cylinder's push took the heave velocity over Table 1's bound). While any valve is
  isolated the node never becomes ACTIVE, and a mode-SAFE frame does not stop its descent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from motionbridge.config import check_range, from_table, require, section
from motionbridge.io.buses import send_fd_frame
from motionbridge.io.messages import (
    N_VALVES,
    BridgeHeartbeat,
    Codec,
    DropCounts,
    EStop,
    FrameChecker,
    NodeState,
    ValveCommand,
    ValveMode,
    isolation_bits,
)
from motionbridge.pacing import wait_until
from motionbridge.platform.kinematics import landed_strokes_m, pose_from_lengths


# the states and the valve mode as module constants (no class attribute lookups in the per-tick path)
_INIT, _SAFE, _ACTIVE, _TIMEOUT, _ESTOP = (NodeState.INIT, NodeState.SAFE, NodeState.ACTIVE, NodeState.TIMEOUT,
                                           NodeState.ESTOP)
_RESUMABLE = (_INIT, _SAFE, _TIMEOUT)  # the states an enable stream takes to ACTIVE
_UNSUPERVISED = (_ESTOP, _INIT)  # the states the stream timeouts do not touch
_MODE_SAFE = ValveMode.SAFE
_INF = math.inf
_NO_ISOLATION = isolation_bits(0)  # (a ValveCommand without isolation bits usually holds this very array)


class NodeFaults:
    """The valve node's fault-injection seam: :meth:`PlantNode.tick` calls these hooks on every tick,
    so an injected fault runs exactly the node's and the plant's own code (the fault scenarios,
    :mod:`motionbridge.faults`). This base class injects nothing.

    * ``on_frame(msg)``: each frame read from the bus, before the frame checker: the frame, or None
      (lost on the way: the node never sees it);
    * ``on_tick(plant, t_s, dt_s)``: before the plant's step; may act on the plant through its public
      API (e.g. ``plant.set_reservoir_pressure``);
    * ``on_command(u)``: the valve commands the node applies -> those the valves follow (the NodeTick
      keeps the node's own);
    * ``on_readings(r)``: the plant's readings -> those the node's sensors report (kept by the node,
      sent in the Sensors frame, used by its own descent).
    """

    def on_frame(self, msg):
        return msg

    def on_tick(self, plant, t_s: float, dt_s: float) -> None:
        pass

    def on_command(self, u):
        return u

    def on_readings(self, r):
        return r


NO_FAULTS = NodeFaults()


@dataclass(frozen=True)
class NodeParams:
    """The ``[can.node]`` table (defaults in ``motionbridge/defaults/can.toml``)."""

    tick_s: float = 1e-3
    command_timeout_s: float = 0.02
    heartbeat_timeout_s: float = 0.1
    heartbeat_period_s: float = 0.01
    resume_frames: int = 3
    seed: int = 0
    timeout_hold_s: float = 0.02
    descent_v_max_mps: float = 0.12
    descent_a_max_mps2: float = 0.25
    descent_j_max_mps3: float = 3.0
    descent_stop_a_max_mps2: float = 1.0
    descent_stop_j_max_mps3: float = 10.0
    descent_kp_n_per_m: float = 2.0e4
    descent_kd_n_s_per_m: float = 5.0e3
    descent_ki_n_per_m_s: float = 2.0e4
    descent_integral_max_n: float = 2000.0
    descent_kf_outer_per_n: float = 4.0e-4
    descent_kf_middle_per_n: float = 1.0e-4
    descent_u_max: float = 0.5
    descent_clearance_m: float = 0.0
    descent_velocity_window_s: float = 0.01
    isolation_reset_rate_max_mps: float = 0.002

    def __post_init__(self) -> None:
        check_range("tick_s", self.tick_s, 1e-4, 0.01)
        check_range("command_timeout_s", self.command_timeout_s, 2 * self.tick_s, 1.0)
        check_range("heartbeat_timeout_s", self.heartbeat_timeout_s, 2 * self.tick_s, 5.0)
        check_range("heartbeat_period_s", self.heartbeat_period_s, self.tick_s, 1.0)
        check_range("resume_frames", self.resume_frames, 1, 1000)
        check_range("timeout_hold_s", self.timeout_hold_s, 0.0, 10.0)
        check_range("descent_v_max_mps", self.descent_v_max_mps, 0.01, 0.5)
        check_range("descent_a_max_mps2", self.descent_a_max_mps2, 0.01, 5.0)
        check_range("descent_j_max_mps3", self.descent_j_max_mps3, 0.1, 100.0)
        check_range("descent_stop_a_max_mps2", self.descent_stop_a_max_mps2, 0.01, 10.0)
        check_range("descent_stop_j_max_mps3", self.descent_stop_j_max_mps3, 0.1, 1000.0)
        check_range("descent_kp_n_per_m", self.descent_kp_n_per_m, 0.0, 1.0e7, lo_open=True)
        check_range("descent_kd_n_s_per_m", self.descent_kd_n_s_per_m, 0.0, 1.0e6)
        check_range("descent_ki_n_per_m_s", self.descent_ki_n_per_m_s, 0.0, 1.0e7)
        check_range("descent_integral_max_n", self.descent_integral_max_n, 0.0, 1.0e5)
        check_range("descent_kf_outer_per_n", self.descent_kf_outer_per_n, 0.0, 0.1, lo_open=True)
        check_range("descent_kf_middle_per_n", self.descent_kf_middle_per_n, 0.0, 0.1, lo_open=True)
        check_range("descent_u_max", self.descent_u_max, 0.01, 1.0)
        check_range("descent_clearance_m", self.descent_clearance_m, 0.0, 0.2)
        check_range("descent_velocity_window_s", self.descent_velocity_window_s, 2 * self.tick_s, 0.2)
        check_range("isolation_reset_rate_max_mps", self.isolation_reset_rate_max_mps, 1e-4, 0.05)
        require(isinstance(self.seed, int) and self.seed >= 0, f"seed must be a non-negative integer, got {self.seed!r}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "NodeParams":
        return from_table(cls, section(cfg, "can.node"), "can.node")


class LocalDescent:
    """The valve node's own descent on its own sensors (issue 8, docs/safety.md), for when the bridge
    has no feedback at all (its command stream is lost): pure logic, no I/O.

    Reference: a C3 joint-space path (:func:`~motionbridge.platform.trajectory.plan_stop_then_move`
    on the seven strokes): a stop from the measured strokes and stroke rates at the hand-over (the
    reference neither jumps nor changes its velocity at once; bounds ``descent_stop_*``), then, from
    rest, one septic move of all seven strokes together (a common duration: a straight line in joint
    space) to ``target_m`` (the landed strokes) with every stroke rate <= ``descent_v_max_mps``,
    acceleration <= ``descent_a_max_mps2`` and jerk <= ``descent_j_max_mps3``; then it holds the target.

    Control, per cylinder (the node knows nothing of the platform's kinematics): a force loop inside a
    joint-space PID. F_des,i = F_hold,i + Kp e_i + Kd e_i' + Ki int(e_i) (e = s_ref - s, the integral
    clamped to ``descent_integral_max_n``), with F_hold the cylinder's force at the hand-over (its share
    of the load); u_i = kf_i (F_des,i - F_i), F from the two chamber readings (eq 43), |u| <=
    ``descent_u_max``. A proportional valve drives the force RATE (eq 42), so the force loop makes each
    cylinder a force source; a PD law in joint space on a rigid body with its load compensated is stable
    for any positive gains (the joint-space inertia is positive definite), so the seven decentralised
    loops cannot excite the platform's coupled modes the way position-only loops on a flow valve do
    (measured: a pitch-rate hand-over drove those into a growing 0.4 Hz oscillation). Kp = 4e4 N/m and
    (defaults Kp = 2e4 N/m, Kd = 5e3 N s/m: the per-cylinder modes of 120 to 980 kg of joint-space
    inertia at 0.7 to 2 Hz, well damped; tuned on the plant from rest and from a 0.2-0.3 rad/s pitch
    rate or a 0.25 m/s heave rate at the hand-over: peak 10 Hz acceleration 0.4 to 2.1 m/s^2; half the
    gain lets a pitch-rate hand-over diverge, twice the damping excites the valves' stick-slip)
    and the integral (Ki = 2e4 N/(m s)) removes the offset of the load share.

    Without an isolated cylinder (``exclude`` at :meth:`start`; needs ``geometry`` and the pistons'
    masses): six legs define the pose, but five outer and the middle one are far worse conditioned
    than the full set (at neutral, without an outer leg: condition number 9.9 against 2.2, smallest
    singular value 0.22: decentralised per-leg gains leave one pose direction about 20 times softer,
    and the passive cylinder, pushed by gravity and the other legs' held forces, runs from stop to
    stop: measured). The gains then act through the coupling matrix K6 = J6^-T (J7^T J7) J6^-1 at the
    hand-over pose (J rows: stroke rates per twist, :func:`~motionbridge.platform.plant.leg_kinematics`;
    the pose from the six trusted lengths, :func:`~motionbridge.platform.kinematics.pose_from_lengths`):
    F_des = F_hold + K6 (Kp e + Kd e' + Ki int e), the pose stiffness and damping the seven legs give
    with the per-leg gains (so the same modes, the same tuning), and F_hold = the six legs' static forces
    holding the platform's weight at that pose (J6^T F_hold = -gravity wrench), not the forces at the
    hand-over, which include the fight against the isolated cylinder.
    """

    def __init__(self, target_m, params: NodeParams, area1_m2, area2_m2, p_ambient_pa: float = 101325.0,
                 geometry=None, piston_mass_kg=None) -> None:
        self.target_m = np.asarray(target_m, dtype=float).copy()
        require(self.target_m.shape == (N_VALVES,) and np.all(np.isfinite(self.target_m)),
                f"target strokes must be {N_VALVES} finite values, got {self.target_m.tolist()}")
        self.area1_m2 = np.asarray(area1_m2, dtype=float).copy()
        self.area2_m2 = np.asarray(area2_m2, dtype=float).copy()
        require(self.area1_m2.shape == (N_VALVES,) and self.area2_m2.shape == (N_VALVES,),
                "areas must have one value per cylinder")
        self.p_ambient_pa = float(p_ambient_pa)
        self.params = params
        self.kf = np.array([params.descent_kf_outer_per_n] * 6 + [params.descent_kf_middle_per_n])
        self.force_hold_n = np.zeros(N_VALVES)
        self._integral = np.zeros(N_VALVES)
        self._plan = None
        self._t_last: float | None = None
        self._zero = np.zeros(N_VALVES)
        self.exclude = np.zeros(N_VALVES, dtype=bool)
        self.geometry = geometry
        self.piston_mass_kg = None if piston_mass_kg is None else np.asarray(piston_mass_kg, dtype=float).copy()
        self.coupling = None  # K6 (7x7, zero rows/columns for the excluded) while a cylinder is excluded

    @property
    def active(self) -> bool:
        return self._plan is not None

    @property
    def duration_s(self) -> float:
        """The planned path's duration from the hand-over (the stop, then the move to the target)."""
        return self._plan.duration_s

    def force_n(self, p1_pa, p2_pa) -> np.ndarray:
        """The seven cylinder forces from the chamber readings (eq 43)."""
        a1, a2 = self.area1_m2, self.area2_m2
        return a2 * np.asarray(p2_pa, dtype=float) - a1 * np.asarray(p1_pa, dtype=float) - self.p_ambient_pa * (a2 - a1)

    def start(self, t_s: float, stroke_m, stroke_d1_mps, p1_pa, p2_pa, exclude=None) -> None:
        """Plan from the measured strokes and rates at ``t_s`` (the hand-over); take the forces now as
        each cylinder's load share. ``exclude`` (7 bool): cylinders left out (their supply isolated:
        passive, they follow the pose the others define); their valves get 0 (centred)."""
        from motionbridge.platform.trajectory import Hermite7, MoveSequence, plan_stop_then_move

        p = self.params
        s0 = np.asarray(stroke_m, dtype=float)
        v0 = np.asarray(stroke_d1_mps, dtype=float)
        f0 = self.force_n(p1_pa, p2_pa)
        require(np.all(np.isfinite(s0)) and np.all(np.isfinite(v0)) and np.all(np.isfinite(f0)),
                "local descent: non-finite strokes, rates or forces at the hand-over")
        n = N_VALVES
        v_max = np.full(n, p.descent_v_max_mps)
        seq = plan_stop_then_move(t_s, s0, v0, self._zero, self._zero, self.target_m, v_max,
                                  np.full(n, p.descent_stop_a_max_mps2), np.full(n, p.descent_stop_j_max_mps3))
        stop = seq.moves[0] if len(seq.moves) == 2 else None
        t1, x1 = (stop.t0_s + stop.duration_s, stop.x1) if stop is not None else (t_s, s0)
        move = Hermite7.plan_bounded(t1, x1, self._zero, self._zero, self._zero, self.target_m, v_max,
                                     np.full(n, p.descent_a_max_mps2), j_max=np.full(n, p.descent_j_max_mps3))
        self._plan = MoveSequence((stop, move) if stop is not None else (move,))
        self.force_hold_n = f0
        self._integral = np.zeros(n)
        self._t_last = t_s
        self.exclude = np.zeros(n, dtype=bool) if exclude is None else np.asarray(exclude, dtype=bool).copy()
        require(self.exclude.shape == (n,), f"exclude must have {n} entries, got shape {self.exclude.shape}")
        self.coupling = None
        if self.exclude.any():
            self._couple(s0)

    def _couple(self, stroke_m) -> None:
        """The coupling matrix and the static forces of the legs left (see the class docstring)."""
        ex = np.flatnonzero(self.exclude)
        require(self.geometry is not None and self.piston_mass_kg is not None,
                "local descent: excluding a cylinder needs the geometry and the pistons' masses")
        require(len(ex) == 1, f"local descent: six legs must define the pose, {len(ex)} excluded")
        from motionbridge.conventions import G0_MPS2, R_from_euler
        from motionbridge.platform.plant import leg_kinematics

        g = self.geometry
        fk = pose_from_lengths(g, np.asarray(stroke_m, dtype=float) + g.retracted_length_m, int(ex[0]), g.neutral_pose)
        require(fk is not None, "local descent: no pose from the six trusted lengths")
        pose = fk[0]
        R = R_from_euler(pose[3:])
        J7 = leg_kinematics(g, pose[:3], np.zeros(3), R, np.zeros(3)).J
        keep = np.flatnonzero(~self.exclude)
        J6inv = np.linalg.inv(J7[keep])
        K = np.zeros((N_VALVES, N_VALVES))
        K[np.ix_(keep, keep)] = J6inv.T @ (J7.T @ J7) @ J6inv
        self.coupling = K
        mp = self.piston_mass_kg
        top = np.vstack([g.top_joints_C_m, g.mid_top_C_m])
        g_B = np.array([0.0, 0.0, G0_MPS2])
        wrench = np.zeros(6)
        wrench[:3] = (g.mass_kg + mp.sum()) * g_B
        wrench[3:] = g.mass_kg * np.cross(g.cg_C_m, R.T @ g_B) + np.cross(top, (R.T @ g_B)[None, :] * mp[:, None]).sum(0)
        f = np.zeros(N_VALVES)
        f[keep] = np.linalg.solve(J7[keep].T, -wrench)
        self.force_hold_n = f

    def stop(self) -> None:
        self._plan = None
        self._t_last = None

    def reference(self, t_s: float):
        """(s_ref, s_ref') at ``t_s``."""
        x, v, _, _ = self._plan.sample(t_s)
        return x, v

    def done(self, t_s: float) -> bool:
        return self._plan is not None and self._plan.done(t_s)

    def command(self, t_s: float, stroke_m, stroke_d1_mps, p1_pa, p2_pa) -> np.ndarray:
        """The seven valve openings for the measured strokes, stroke rates and pressures at ``t_s``."""
        p = self.params
        s_ref, v_ref = self.reference(t_s)
        e = s_ref - np.asarray(stroke_m, dtype=float)
        e_d1 = v_ref - np.asarray(stroke_d1_mps, dtype=float)
        dt = 0.0 if self._t_last is None else max(t_s - self._t_last, 0.0)
        self._t_last = t_s
        lim = p.descent_integral_max_n
        K = self.coupling
        if K is not None:  # a cylinder excluded: the gains through the coupling matrix
            e, e_d1 = K @ e, K @ e_d1
        self._integral = np.clip(self._integral + p.descent_ki_n_per_m_s * e * dt, -lim, lim)
        f_des = self.force_hold_n + p.descent_kp_n_per_m * e + p.descent_kd_n_s_per_m * e_d1 + self._integral
        u = np.clip(self.kf * (f_des - self.force_n(p1_pa, p2_pa)), -p.descent_u_max, p.descent_u_max)
        if self.exclude.any():
            u[self.exclude] = 0.0
            self._integral[self.exclude] = 0.0
        return u


@dataclass(eq=False, slots=True)
class NodeTick:
    """What one :meth:`PlantNode.tick` did: its tick number and time, the state after it, the valve
    commands the node applied, the readings (as sent), frames read and accepted. (A record made every
    tick, read by the caller: not frozen, so that making it costs no ``object.__setattr__`` per field.)"""

    tick: int
    t_s: float
    state: NodeState
    u_applied: np.ndarray
    readings: Any  # motionbridge.platform.plant.SensorReadings
    frames_read: int
    frames_accepted: int


@dataclass(frozen=True)
class NodeRunSummary:
    """The result of :meth:`PlantNode.run`: ticks, wall time, lateness and the node's counters."""

    ticks: int
    wall_s: float
    overruns: int  # ticks started more than one tick late
    late_us_p99: float
    late_us_max: float
    state: NodeState
    drops: DropCounts
    frames_read: int
    frames_sent: int
    state_changes: int

    def as_dict(self) -> dict:
        return {"ticks": self.ticks, "wall_s": self.wall_s, "overruns": self.overruns,
                "late_us_p99": self.late_us_p99, "late_us_max": self.late_us_max, "state": self.state.name,
                "drops": self.drops.as_dict(), "frames_read": self.frames_read, "frames_sent": self.frames_sent,
                "state_changes": self.state_changes}


class PlantNode:
    """The valve node: ``tick()`` offline, ``run(duration_s)`` paced to the wall clock.

    ``plant``: a :class:`~motionbridge.platform.plant.Plant` (reset here, at ``pose`` if given, after one
    warm-up step that compiles its kernels);
    ``bus``: a python-can bus (:func:`motionbridge.io.buses.open_bus`);
    ``faults``: the fault-injection seam (:class:`NodeFaults`; default: none injected), called every
    tick; the attribute ``faults`` may be replaced between ticks.
    """

    def __init__(self, plant, bus, params: NodeParams | None = None, codec: Codec | None = None, pose=None,
                 faults: NodeFaults | None = None):
        self.plant = plant
        self.faults = NO_FAULTS if faults is None else faults
        self.bus = bus
        self.params = params or NodeParams()
        self.codec = codec or Codec()
        p = self.params
        self.checker = FrameChecker(self.codec, ("ValveCommand", "EStop", "BridgeHeartbeat"),
                                    timeouts_s={"ValveCommand": p.command_timeout_s,
                                                "BridgeHeartbeat": p.heartbeat_timeout_s})
        self._hb_every = max(1, int(round(p.heartbeat_period_s / p.tick_s)))
        # one warm-up step (compiles the plant's kernels now, not at the first deadline), then reset
        plant.reset(pose)
        plant.step(np.zeros(N_VALVES), p.tick_s)
        self.readings = plant.reset(pose)
        self.tick_count = 0
        self.state = NodeState.INIT
        self.state_changes = 0
        self.frames_read = 0
        self.frames_sent = 0
        self._u_cmd = np.zeros(N_VALVES)  # the latest accepted ENABLE command
        self._cmd_echo = 0
        self._enable_run = 0
        self._zero = np.zeros(N_VALVES)
        self._zero.setflags(write=False)  # (shared: handed out as NodeTick.u_applied)
        self._safe_yes = np.ones(N_VALVES, dtype=bool)  # every valve's Safe bit (constants, never handed out)
        self._safe_no = np.zeros(N_VALVES, dtype=bool)
        self._hb_counter = 0  # the NodeHeartbeat's rolling counter (Sensors: _sn_counter)
        self._sn_counter = 0
        ms = self.codec.message_set
        self._fid_vc = ms["ValveCommand"].frame_id
        self._fid_hb = ms["BridgeHeartbeat"].frame_id
        self._timeout_since: float | None = None
        cyl = plant.cylinders
        self.descent = LocalDescent(landed_strokes_m(plant.geometry, p.descent_clearance_m), p,
                                    [c.area_1_m2 for c in cyl], [c.area_2_m2 for c in cyl],
                                    plant.params.gas.p_ambient_pa, plant.geometry, [c.piston_mass_kg for c in cyl])
        self._vel_n = max(2, int(round(p.descent_velocity_window_s / p.tick_s)))
        self._stroke_hist: list[np.ndarray] = []
        self.isolated = np.zeros(N_VALVES, dtype=bool)  # latched supply isolations (VC_Isolate)
        self.isolation_log: list[tuple[float, str]] = []
        self._tick_s = p.tick_s

    # ------------------------------------------------------------------ helpers
    @property
    def t_s(self) -> float:
        """The node's clock (its ticks times ``tick_s``)."""
        return self.tick_count * self.params.tick_s

    @property
    def drops(self) -> DropCounts:
        return self.checker.drops

    def _set_state(self, s: NodeState) -> None:
        if s != self.state:
            self.state = s
            self.state_changes += 1

    def _hb_live(self, t: float) -> bool:
        # = checker.age_s("BridgeHeartbeat", t) <= heartbeat_timeout_s (inf for none yet), by frame id
        last = self.checker.last_times[self._fid_hb]
        return last is not None and t - last <= self.params.heartbeat_timeout_s

    def _stroke_rate(self) -> np.ndarray:
        """The stroke rates from the encoders: least-squares slope over ``descent_velocity_window_s``
        (the 0.01 mm resolution makes a one-tick difference a 10 mm/s staircase)."""
        h = self._stroke_hist
        if len(h) < 2:
            return np.zeros(N_VALVES)
        y = np.array(h)
        k = np.arange(len(h), dtype=float)
        k -= k.mean()
        return (k @ (y - y.mean(axis=0))) / (k @ k) / self.params.tick_s

    def at_rest(self) -> bool:
        """Every stroke rate from the node's own encoders below ``isolation_reset_rate_max_mps`` (a full window)."""
        if len(self._stroke_hist) < self._vel_n:
            return False
        return bool(np.max(np.abs(self._stroke_rate())) <= self.params.isolation_reset_rate_max_mps)

    def _isolate(self, bits, t: float) -> None:
        new = self.isolated | bits
        if np.any(new != self.isolated):
            added = [int(i) for i in np.flatnonzero(new & ~self.isolated)]
            self.isolated = new
            self.plant.set_isolation(new)
            if self.descent.active:  # the descent under way leaves them out from now on
                if int(new.sum()) > 1:  # six legs no longer define the pose: hold (valves centred)
                    self.descent.stop()
                else:
                    self.descent.exclude = self.descent.exclude | new
                    self.descent._couple(self.readings.stroke_m)
            self.isolation_log.append((t, f"isolated valve(s) {added}: supply shut off, branch vented"))
            if self.state == NodeState.ACTIVE:  # the bridge's seven-leg control ends now: own descent
                self._set_state(NodeState.TIMEOUT)
                self._enable_run = 0
                self._timeout_since = t - self.params.timeout_hold_s
                self.isolation_log.append((t, "own descent on the other cylinders at once"))

    def _clear_isolation(self, t: float, why: str) -> None:
        if self.isolated.any():
            if not self.at_rest():
                self.isolation_log.append((t, f"{why} refused: the platform is not at rest"))
                return
            self.isolated = np.zeros(N_VALVES, dtype=bool)
            self.plant.set_isolation(self.isolated)
            self.isolation_log.append((t, f"{why}: isolations cleared, supply restored"))

    # ------------------------------------------------------------------ frames
    def _handle(self, acc, t: float) -> None:
        m = acc.message
        if isinstance(m, ValveCommand):
            self._cmd_echo = acc.counter
            iso = m.isolate
            if iso is not _NO_ISOLATION and iso.any():  # latched in any mode, from the first valid frame
                self._isolate(iso, t)
            if m.iso_reset:
                self._clear_isolation(t, "VC_IsoReset")
            if m.mode == _MODE_SAFE:
                self._enable_run = 0
                if self.state != NodeState.ESTOP and not (self.state == NodeState.TIMEOUT and self.isolated.any()):
                    self._set_state(NodeState.SAFE)
                return
            self._enable_run = self._enable_run + 1 if acc.lost == 0 else 1
            self._u_cmd = m.u
            if (self.state in _RESUMABLE and not self.isolated.any()
                    and self._enable_run >= self.params.resume_frames and self._hb_live(t)):
                self._set_state(NodeState.ACTIVE)
        elif isinstance(m, EStop):
            if m.active:
                self._enable_run = 0
                self._set_state(NodeState.ESTOP)
            elif self.state == NodeState.ESTOP:
                self._enable_run = 0
                self._set_state(NodeState.SAFE)
                self._clear_isolation(t, "e-stop release")
        elif isinstance(m, BridgeHeartbeat):
            pass  # its arrival time is what counts (FrameChecker keeps it)

    def _read_bus(self, t: float) -> tuple[int, int]:
        """Check and handle every frame waiting (each first through the fault seam's ``on_frame``);
        returns (frames read, frames accepted)."""
        n = acc_n = 0
        recv = self.bus.recv
        on_frame = self.faults.on_frame
        check = self.checker.check  # (frame_id, data, t_s, is_fd, is_extended, is_remote, is_error)
        handle = self._handle
        while (msg := recv(0.0)) is not None:  # (most ticks: one frame or two; none on a quiet bus)
            msg = on_frame(msg)
            if msg is None:  # lost before the node's controller saw it (an injected fault)
                continue
            n += 1
            acc = check(msg.arbitration_id, msg.data, t, msg.is_fd, msg.is_extended_id, msg.is_remote_frame,
                        msg.is_error_frame)
            if acc is not None:
                acc_n += 1
                handle(acc, t)
        self.frames_read += n
        return n, acc_n

    # ------------------------------------------------------------------ one tick
    def tick(self) -> NodeTick:
        """Read the bus, update the state, step the plant one tick with the valve commands the state
        calls for, send Sensors (and the heartbeat). The fault seam (:class:`NodeFaults`) is called on
        every tick: ``on_tick`` before the plant's step, ``on_command`` on the commands the valves get,
        ``on_readings`` on the readings the node's sensors report."""
        p = self.params
        tick_s = self._tick_s
        t = self.tick_count * tick_s  # = self.t_s
        n, acc_n = self._read_bus(t)
        checker = self.checker
        timed_out = checker.poll_timeouts(t)
        if self.state not in _UNSUPERVISED:
            last = checker.last_times[self._fid_vc]  # = checker.age_s("ValveCommand", t), by frame id
            cmd_age = _INF if last is None else t - last
            if timed_out or cmd_age > p.command_timeout_s or not self._hb_live(t):
                if self.state != _TIMEOUT:
                    self._set_state(_TIMEOUT)
                self._enable_run = 0
        state = self.state
        active = state == _ACTIVE
        u = self._u_cmd if active else self._zero
        if state == _TIMEOUT:
            if self._timeout_since is None:
                self._timeout_since = t
            if t - self._timeout_since >= p.timeout_hold_s - 1e-12:
                # the watchdog's substitute behaviour: the node's own descent on its own encoders
                rd = self.readings
                s_now = np.asarray(rd.stroke_m, dtype=float)
                v_now = self._stroke_rate()
                if int(self.isolated.sum()) > 1:
                    # two or more cylinders passive: the others no longer define the pose, no descent
                    # can be planned; every valve centred (the cylinders hold, sagging through leakage)
                    u = self._zero
                else:
                    if not self.descent.active:
                        self.descent.start(t, s_now, v_now, rd.p1_pa, rd.p2_pa, exclude=self.isolated)
                    u = self.descent.command(t, s_now, v_now, rd.p1_pa, rd.p2_pa)
        else:
            self._timeout_since = None
            if self.descent.active:
                self.descent.stop()
        faults = self.faults
        faults.on_tick(self.plant, t, tick_s)
        r = faults.on_readings(self.plant.step(faults.on_command(u), tick_s))
        return self._finish(r, u, state, active, n, acc_n)

    def _finish(self, r, u, state: NodeState, active: bool, n: int, acc_n: int) -> NodeTick:
        """After the plant's step: the readings kept, the Sensors frame and the heartbeat sent, the NodeTick."""
        self.readings = r
        hist = self._stroke_hist
        hist.append(np.asarray(r.stroke_m, dtype=float))
        if len(hist) > self._vel_n:
            del hist[0]
        k = self.tick_count = self.tick_count + 1
        c = self._sn_counter
        # = codec.encode(codec.sensors_from_si(...)), compiled, as the bytearray python-can keeps as is
        fid, data = self.codec.encode_sensors_si(
            r.stroke_m, r.p1_pa, r.p2_pa, r.p_supply_pa, r.p1_clipped, r.p2_clipped, r.command_saturated,
            self._safe_no if active else self._safe_yes, self._cmd_echo, state, r.supply_low, k, c,
            self.isolated)
        self._sn_counter = (c + 1) & 0xFF
        send_fd_frame(self.bus, fid, data)
        self.frames_sent += 1
        if k % self._hb_every == 0:  # = codec.encode(NodeHeartbeat(...)), without the message objects
            c = self._hb_counter
            fid, data = self.codec.encode_node_heartbeat(state, r.supply_low, k & 0xFFFFFFFF,
                                                         [min(x, 0xFFFF) for x in self.checker.drops.as_list()], c)
            self._hb_counter = (c + 1) & 0xFF
            send_fd_frame(self.bus, fid, data)
            self.frames_sent += 1
        # u: never written after this (a command's row, a descent's fresh array, _zero)
        return NodeTick(k, k * self._tick_s, state, u, r, n, acc_n)

    # ------------------------------------------------------------------ paced
    def run(self, duration_s: float | None, status: Callable[["PlantNode"], None] | None = None,
            status_period_s: float = 1.0, should_stop: Callable[[], bool] | None = None, wait=None) -> NodeRunSummary:
        """Tick on absolute deadlines (``perf_counter_ns``) for ``duration_s`` wall seconds (None: until
        ``should_stop()`` is true or KeyboardInterrupt). Late ticks run back to back to catch up (the
        plant's time stays the wall clock's); a tick started more than one tick late is an overrun.
        ``status(node)`` is called every ``status_period_s``."""
        if duration_s is not None:
            check_range("duration_s", duration_s, 0.0, 1e7, lo_open=True)
        wait = wait if wait is not None else wait_until
        clock = time.perf_counter_ns
        period_ns = int(round(self.params.tick_s * 1e9))
        n_total = None if duration_s is None else int(round(duration_s / self.params.tick_s))
        status_every = max(1, int(round(status_period_s / self.params.tick_s)))
        late = []
        overruns = 0
        t0 = clock()
        k = 0
        try:
            while n_total is None or k < n_total:
                deadline = t0 + k * period_ns
                wait(deadline)  # motionbridge.pacing (``[realtime] wait`` from the command; default: spin)
                lateness = clock() - deadline
                late.append(lateness)
                if lateness > period_ns:
                    overruns += 1
                self.tick()
                k += 1
                if status is not None and k % status_every == 0:
                    status(self)
                if should_stop is not None and should_stop():
                    break
        except KeyboardInterrupt:
            pass
        wall = (clock() - t0) * 1e-9
        lat = np.array(late, dtype=float) * 1e-3 if late else np.zeros(1)
        return NodeRunSummary(ticks=k, wall_s=wall, overruns=overruns, late_us_p99=float(np.percentile(lat, 99)),
                              late_us_max=float(lat.max()), state=self.state, drops=self.drops,
                              frames_read=self.frames_read, frames_sent=self.frames_sent,
                              state_changes=self.state_changes)


__all__ = ["NodeParams", "NodeTick", "NodeRunSummary", "PlantNode"]
