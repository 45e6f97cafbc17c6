"""Fault detection between the sensors and the supervisor (issue 8, docs/safety.md).

:class:`Monitors` runs once per control tick, after the servo (the runtime calls
:meth:`Monitors.check`), and returns the faults it found as :class:`MonitorEvent` objects; warnings
(joystick lost, a single lost sensor frame) go to :meth:`Supervisor.warn` and never change the state.
Each monitor has one documented threshold in the ``[monitors]`` table (``motionbridge/defaults/runtime.toml``);
the runtime's own monitors (sensor frames stale ``sensor_fault_ticks``, forward kinematics failing
``fk_fault_ticks``, overruns, the flight model failing) stay where they are (``motionbridge/runtime.py``).

Monitors here (name: what, threshold, the descent it asks for):

* ``sensor_frame_lost`` (warning): a gap in the Sensors counter; a single frame is tolerated (the
  last one is held, the next one arrives 1 ms later). A *burst* makes the frames stale: the runtime's
  ``sensors_stale`` fault after ``[runtime] sensor_fault_ticks`` ticks beyond ``[can.bridge]
  sensor_timeout_s`` (5 ms + 3 ticks: about 8 ms); closed-loop descent on the frames when they return.
* ``sensors_lost``: no valid Sensors frame for ``sensor_lost_s`` (0.1 s): the stream is gone for good;
  the bridge goes silent and the valve node runs its own descent.
* ``encoder_stuck``: a cylinder's encoder reading exactly unchanged (0.01 mm resolution) for
  ``stuck_window_s`` (18 ms: 18 counts at the 10 mm/s threshold; 15 ms tripped at the abrupt onset of
  a full-aft pull, where stiction and the tube delay hold a cylinder; 20 ms and more let the
  stuck-encoder scenario exceed Table 1's heave velocity before detection) while its stroke reference moved
  faster than ``stuck_min_rate_mps`` during the whole window (a moving reference is tracked within
  millimetres, so a constant reading is impossible), unless the reading is within ``landed_stroke_m``
  of a stroke end (a cylinder held on its end stop cannot follow: the encoder is fine). ONE stuck
  encoder: closed-loop descent, its stroke replaced by the one of the pose that the six other lengths
  give (:func:`pose_from_lengths`, :meth:`Monitors.trusted_readings`); more than one: open loop.
* ``pressure_sensor``: a chamber reading clipped at the top of the sensor's span (a clip at its
  bottom, 0 bar gauge, is what a vented chamber reads), below ``pressure_min_pa``, or more than
  ``pressure_over_supply_pa`` above the highest supply reading seen (a chamber keeps its air when the
  supply falls), for ``pressure_bad_ticks`` ticks in a row; closed-loop descent, the bad reading
  replaced from its first implausible frame on by a model estimate (:meth:`Monitors.trusted_readings`).
* ``supply_low``: supply reading below ``supply_low_gauge_pa`` (gauge) for ``supply_low_ticks``
  ticks in a row once the supply was up; closed-loop descent while air is left.
* ``valve_residual``: a valve not following its command. Model-based: the controller's force-rate
  model (eq 42-47: F' = f3 + g(sign u) u at the measured state and the MEASURED supply pressure,
  :func:`_force_rate_at_supply`), integrated over ``valve_window_s`` with the commands actually sent
  (delayed by ``valve_delay_ticks`` for the tube and the spool), predicts the change of the measured
  force; the residual is the difference divided by the full-opening force rate over the window
  (``g_max W``, a dimensionless "equivalent opening"). A fault when it exceeds ``valve_residual_max``
  PLUS ``valve_model_rel_error`` times the model's own terms (|f3| + |g u|, integrated, in the same
  unit) for ``valve_residual_ticks`` ticks in a row; closed-loop descent. Why the second term: the
  model is known only to about 30 % (the controller's conductance error of 15 %, the tubes' pressure
  drop at full flow, heat transfer against kappa = 1.4), and in aggressive legitimate motion the
  terms are large: the latency test's full-aft pull at 150 KIAS saturates the valves at +1 while the
  cylinders still retract at 0.6 m/s, and with the nominal supply (9.0 bar against the 8.2 bar
  measured) and no allowance the residual reached -0.61 for 20 ms, a false fault that ended the
  test. Now: largest residual 0.66 of the allowance in that pull, 0.21 to 0.45 in the shipped
  scripts (``tests/test_no_false_alarm.py``). Far beyond the allowance (more than
  ``valve_residual_fast_ratio`` = 1.5 times it) ``valve_residual_fast_ticks`` = 5 ticks in a row are
  enough: a valve stuck fully open is caught in 26 ms (+1.34 against 0.69 after 9 ms beyond it;
  20 ticks: 37 ms). The valves found go to :attr:`Monitors.faulty_valves`: the runtime has their
  supply isolated (docs/safety.md). The residual counts FRAMES and integrates each over the time it
  covers on the node's clock (a lost or bunched frame is not a frozen force), each NODE tick of it with
  the command the node had in force ``valve_delay_ticks`` node ticks before (:func:`MK.echo_at`: the
  (``node_tick``, ``cmd_echo``) pairs of the frames seen; over a process bus the node gets 0, 1 or 2
  commands a tick, and the bridge sees only the newest of bunched frames); where that is not known
  (the echo advanced by neither 0 nor the ticks between two frames seen) the tick predicts with the
  command ``valve_delay_ticks`` counters before (one command a tick) and the window is judged all the
  same (skipping such windows left the monitor blind 98 % of the time under the jitter of
  ``tests/test_bus_jitter.py``). Its window restarts when the bridge commands again after a silence.
* ``node_timeout``: the valve node reports TIMEOUT (or ESTOP) in ``node_timeout_frames`` Sensors
  frames in a row while the bridge enables the valves (once per episode): its command stream is
  lost, the node runs its own descent; the supervisor follows it as an open-loop descent.
* ``can_bus_off`` / ``can_error_passive``: python-can's ``bus.state`` of the bridge's bus
  (``BusState.ERROR`` / ``BusState.PASSIVE``); bus-off means nothing gets through (open loop: the
  node times out and runs its own descent), error-passive a closed-loop descent while it still works.
* ``joystick_lost`` (warning): the pilot input's ``connected`` went from true to false; the selector
  falls back to the virtual stick (trim: controls centred); no fault. The dashboard being lost has
  no effect at all (it only reads snapshots; e-stop does not depend on it).

Without feedback (open loop): while the supervisor's ``open_loop`` flag is set, while the pose is
unknown after an open-loop descent (``rehome_pending``), and on every tick whose sensor frames are
stale, :meth:`Monitors.valve_override` makes the bridge SILENT (:attr:`Monitors.silent`: no
ValveCommand at all): after ``[can.node] command_timeout_s`` the valve node's watchdog takes over and
runs its own descent on its own encoders (:class:`~motionbridge.io.plant_node.LocalDescent`: a C3
joint-space stop-then-move to the landed strokes, a force loop inside a PID per cylinder). The
bridge never sends blind openings. The landing is detected on the encoders still trusted (``landed_*``)
when the node's frames still arrive; otherwise the descent is declared over after the node's own
path duration from the last strokes seen (:meth:`Monitors.node_descent_bound_s`), at most
``open_loop_max_s``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from motionbridge import _monitor_kernels as MK
from motionbridge.config import check_range, from_table, section
from motionbridge.platform.control import ForceRateModel, mass_flow_per_opening
from motionbridge.platform.kinematics import landed_strokes_m, pose_from_lengths


#: a clipped reading above this (absolute) is at the top of the sensor's span: implausible; a clip at the
#: bottom (ambient, 0 bar gauge) is what a chamber vented to atmosphere reads, and is not a fault
CLIP_TOP_MIN_PA = 101325.0 + 2.0e5


_NODE_STATE = None
_NODE_ACTIVE = None  # NodeState.ACTIVE once imported: Monitors.check's common case
_NO_STATE = object()  # no bus state seen yet


def _node_state_enum():
    """``io.messages.NodeState``, imported once on first use (monitors stay importable without python-can)."""
    global _NODE_STATE, _NODE_ACTIVE
    if _NODE_STATE is None:
        from motionbridge.io.messages import NodeState

        _NODE_STATE = NodeState
        _NODE_ACTIVE = NodeState.ACTIVE
    return _NODE_STATE


def _force_rate_at_supply(model, s_m, v_mps, p1_pa, p2_pa, p_supply_pa: float) -> ForceRateModel:
    """The controller's force-rate model (eq 42-47, :func:`~motionbridge.platform.control.force_rate_model`)
    with the MEASURED supply pressure instead of the nominal one: under a full opening of every valve the
    supply line sags by about a bar (the latency test's pull: 8.2 bar absolute against the model's 9.0),
    and the filling flow with it."""
    s = np.clip(s_m, 0.0, model.stroke_m)
    len2 = model.dead_length2_m + s
    len1 = model.dead_length1_m + model.stroke_m - s
    k = model.kappa
    f3 = -k * v_mps * (model.area2_m2 * p2_pa / len2 + model.area1_m2 * p1_pa / len1)
    krt = k * model.r_j_per_kgk * model.t_k
    p0 = model.p_ambient_pa
    ps = max(float(p_supply_pa), p0 + 1.0)
    w_fill2 = mass_flow_per_opening(model, ps, np.minimum(p2_pa, ps))
    w_fill1 = mass_flow_per_opening(model, ps, np.minimum(p1_pa, ps))
    w_ex2 = mass_flow_per_opening(model, np.maximum(p2_pa, p0), p0)
    w_ex1 = mass_flow_per_opening(model, np.maximum(p1_pa, p0), p0)
    return ForceRateModel(f3, krt * (w_fill2 / len2 + w_ex1 / len1), krt * (w_ex2 / len2 + w_fill1 / len1))


@dataclass(frozen=True)
class MonitorParams:
    """The ``[monitors]`` table: one threshold per monitor (see the module docstring)."""

    sensor_lost_s: float = 0.1
    stuck_window_s: float = 0.018
    stuck_min_rate_mps: float = 0.01
    stuck_consistency_m: float = 1.0e-4
    pressure_min_pa: float = 5.0e4
    pressure_over_supply_pa: float = 1.5e5
    pressure_bad_ticks: int = 3
    pressure_estimate_tau_s: float = 0.5
    supply_low_gauge_pa: float = 5.0e5
    supply_low_ticks: int = 20
    valve_window_s: float = 0.02
    valve_delay_ticks: int = 3
    valve_residual_max: float = 0.5
    valve_residual_ticks: int = 20
    valve_residual_fast_ratio: float = 1.5
    valve_residual_fast_ticks: int = 5
    valve_model_rel_error: float = 0.3
    node_timeout_frames: int = 3
    open_loop_max_s: float = 30.0
    landed_window_s: float = 0.5
    landed_motion_m: float = 2.0e-4
    landed_stroke_m: float = 0.002

    def __post_init__(self) -> None:
        check_range("sensor_lost_s", self.sensor_lost_s, 0.01, 5.0)
        check_range("stuck_window_s", self.stuck_window_s, 0.005, 1.0)
        check_range("stuck_min_rate_mps", self.stuck_min_rate_mps, 0.001, 1.0)
        check_range("stuck_consistency_m", self.stuck_consistency_m, 1.0e-6, 0.01)
        check_range("pressure_min_pa", self.pressure_min_pa, 0.0, 1.0e5)
        check_range("pressure_over_supply_pa", self.pressure_over_supply_pa, 1.0e4, 1.0e6)
        check_range("pressure_bad_ticks", self.pressure_bad_ticks, 1, 1000)
        check_range("pressure_estimate_tau_s", self.pressure_estimate_tau_s, 0.001, 1.0)
        check_range("supply_low_gauge_pa", self.supply_low_gauge_pa, 1.0e5, 1.0e6)
        check_range("supply_low_ticks", self.supply_low_ticks, 1, 10000)
        check_range("valve_window_s", self.valve_window_s, 0.005, 0.5)
        check_range("valve_delay_ticks", self.valve_delay_ticks, 0, 50)
        check_range("valve_residual_max", self.valve_residual_max, 0.05, 5.0)
        check_range("valve_residual_ticks", self.valve_residual_ticks, 1, 10000)
        check_range("valve_residual_fast_ratio", self.valve_residual_fast_ratio, 1.0, 10.0)
        check_range("valve_residual_fast_ticks", self.valve_residual_fast_ticks, 1, 10000)
        check_range("valve_model_rel_error", self.valve_model_rel_error, 0.0, 2.0)
        check_range("node_timeout_frames", self.node_timeout_frames, 1, 1000)
        check_range("open_loop_max_s", self.open_loop_max_s, 1.0, 120.0)
        check_range("landed_window_s", self.landed_window_s, 0.05, 10.0)
        check_range("landed_motion_m", self.landed_motion_m, 1e-5, 0.01)
        check_range("landed_stroke_m", self.landed_stroke_m, 1e-4, 0.05)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "MonitorParams":
        if "monitors" not in cfg:
            return cls()
        return from_table(cls, section(cfg, "monitors"), "monitors")


@dataclass(frozen=True)
class MonitorEvent:
    """A fault found this tick: ``name``, ``detail`` (with the measured value), and whether position
    feedback is lost so that the descent must be open loop (the valve node's own descent)."""

    name: str
    detail: str
    open_loop: bool = False


class Monitors:
    """All of this module's monitors for one bridge (pure logic over the bridge's readings).

    The per-frame windows and counters live in two preallocated arrays (``_F`` float64, ``_I`` int64,
    layouts in :mod:`motionbridge._monitor_kernels`) that the compiled kernels update in place; the
    attributes below (``_enc_eq_run``, ``_valve_bad``, ``last_residual``, ...) are numpy views of them.
    The parameters are read once, here (:class:`MonitorParams` is frozen)."""

    def __init__(self, params: MonitorParams | None = None, dt_s: float = 1e-3, node_params=None) -> None:
        self.params = params or MonitorParams()
        self.dt_s = float(dt_s)
        p = self.params
        self._stuck_n = max(2, int(round(p.stuck_window_s / dt_s)))
        self._valve_n = max(2, int(round(p.valve_window_s / dt_s)))
        self._landed_n = max(2, int(round(p.landed_window_s / dt_s)))
        from motionbridge.io.plant_node import NodeParams

        self.node_params = node_params or NodeParams()
        W = self._valve_n
        F, I = MK.state_arrays(W)
        self._F, self._I = F, I
        F[MK.F_PAR, MK.P_RES_MAX] = p.valve_residual_max
        F[MK.F_PAR, MK.P_REL_ERR] = p.valve_model_rel_error
        F[MK.F_PAR, MK.P_FAST_RATIO] = p.valve_residual_fast_ratio
        F[MK.F_PAR, MK.P_MIN_RATE] = p.stuck_min_rate_mps
        F[MK.F_PAR, MK.P_END_MARGIN] = p.landed_stroke_m
        F[MK.F_PAR, MK.P_DT] = self.dt_s
        F[MK.F_PAR, MK.P_NODE_TICK] = self.node_params.tick_s
        F[MK.F_PRESS, MK.Q_CLIP_TOP] = CLIP_TOP_MIN_PA
        F[MK.F_PRESS, MK.Q_P_MIN] = p.pressure_min_pa
        F[MK.F_PRESS, MK.Q_OVER_SUPPLY] = p.pressure_over_supply_pa
        F[MK.F_PRESS, MK.Q_SUPPLY_MAX] = 0.0  # the highest supply reading seen (_supply_max_seen)
        I[MK.I_STUCK_N] = self._stuck_n
        I[MK.I_DELAY] = p.valve_delay_ticks
        I[MK.I_RES_TICKS] = p.valve_residual_ticks
        I[MK.I_FAST_TICKS] = p.valve_residual_fast_ticks
        self._packed = 0  # MK.ENC: the strokes' end stops, MK.VALVES: the controller's models (first bridge seen)
        self._lost_frames = 0
        self._lost_warn_until = -1.0
        self._sensor_lost_s = p.sensor_lost_s
        self._supply_low_gauge_pa = p.supply_low_gauge_pa
        # stuck-encoder window as run lengths (MK.frame_step, as MK.stuck_encoder_step); the frames seen
        # (I[I_ENC_FRAME]) and the frame at which a candidate was last found consistent
        self._enc_last = F[MK.F_ENC_LAST]
        self._enc_eq_run = I[MK.I_EQ:MK.I_EQ + 7]
        self._enc_mov_run = I[MK.I_MOV:MK.I_MOV + 7]
        self._enc_stuck = I[MK.I_STUCK:MK.I_STUCK + 7]  # 0/1
        self._enc_ok_frame = I[MK.I_OK_FRAME:MK.I_OK_FRAME + 7]
        self._enc_ok_frame[:] = -10**9
        self._stroke_max_m = F[MK.F_STROKE_MAX]
        self._pressure_bad = 0
        self._supply_seen_ok = False
        self._supply_bad = 0
        # the valve-residual window (MK.frame_step, as MK.valve_residual_step): ring buffers and their fill
        # count (I[I_VALVE_K]); the node tick of the previous frame (I[I_LAST_TICK], NO_TICK: none)
        self._valve_ring = F[MK.F_RING:MK.F_RING + 3 * W].reshape(W, 3, 7)
        self._force_ring = F[MK.F_RING + 3 * W:MK.F_RING + 4 * W + 1]
        self._terms = F[MK.F_TERMS:MK.F_TERMS + 3]
        self._valve_bad = I[MK.I_VBAD:MK.I_VBAD + 7]
        self._valve_bad_fast = I[MK.I_VFAST:MK.I_VFAST + 7]
        self._was_silent = False
        self._step_flags = 0  # of the last MK.frame_step
        self._valve_for = None  # the frame whose valve step _encoders already ran (with its own, one call)
        #: valves the ``valve_residual`` monitor found not following their command (filled when it fires)
        self.faulty_valves: set[int] = set()
        self._bad_p = F[MK.F_BADP:MK.F_BADP + 2].reshape(7, 2)  # 0/1
        self._bad_p_for = None  # the Sensors object _bad_p was computed for
        self._bad_p_any = False
        self._node_bad = 0
        self._enabled_ticks = 0
        self._joystick_was = None
        self._bus_quiet = _NO_STATE  # the last bus state seen that is neither bus-off nor error-passive
        self.untrusted_encoders: set[int] = set()
        self.untrusted_pressures: set[tuple[int, int]] = set()  # (cylinder, chamber 1|2), latched by the fault
        self._p_good = None  # the last frame with no pressure reading replaced
        self._p_est: dict = {}
        self.silent = False
        self._bound_set = False
        self._last_strokes = None
        self._landed_hist: deque = deque(maxlen=self._landed_n)
        self._landed_m = None  # the node descent's landed strokes (prepare())
        #: the valve monitor's last residual and allowance (while its window is full and the valves are
        #: enabled), per cylinder; views updated in place
        self.last_residual = F[MK.F_RES]
        self.last_residual_allowed = F[MK.F_ALLOWED]
        self.last_residual_allowed[:] = self.params.valve_residual_max
        self._zeros7 = np.zeros(7)
        self.last_stuck_mismatch_m = None  # of the last stuck-encoder candidate checked
        # the commands sent, by their rolling counter: the residual predicts with the one the node
        # reports it applied (SN_CmdEcho), whatever the bus delay (a process bus adds milliseconds)
        self._u_by_counter = F[MK.F_U:MK.F_U + 256]
        self._u_known = F[MK.F_U_KNOWN:MK.F_U_KNOWN + 37].reshape(-1)[:256]  # 0/1

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], dt_s: float) -> "Monitors":
        from motionbridge.io.plant_node import NodeParams

        node = NodeParams.from_config(cfg) if "can" in cfg else None
        return cls(MonitorParams.from_config(cfg), dt_s, node)

    @property
    def _supply_max_seen(self) -> float:
        return float(self._F[MK.F_PRESS, MK.Q_SUPPLY_MAX])

    # ------------------------------------------------------------------ the tick
    def check(self, bridge, t_s: float, ss) -> list[MonitorEvent]:
        """Run every monitor on this tick's readings (``ss``: the port's SensorSet); returns the faults.

        Each monitor's common case (nothing lost, the bus active, the node active, plausible readings,
        no window full of anomalies) is decided inline from scalars; its method runs only when the case
        may give a warning or an event (the same decisions, in the same order)."""
        ev: list[MonitorEvent] = []
        sup = bridge.supervisor
        if ss.lost_sensor_frames > self._lost_frames or self._lost_warn_until >= 0.0 \
                or ss.age_s > self._sensor_lost_s:
            self._sensor_stream(bridge, t_s, ss, ev)
        state = getattr(bridge.port.bus, "state", None)
        if state is not self._bus_quiet:
            self._bus_state(state, ev)
        connected = getattr(bridge.pilot, "connected", None)
        if connected is not None:
            self._joystick(bridge, connected)
        s = ss.sensors
        fresh = s is not None and not ss.stale
        if not fresh:
            self._frames_interrupted()
        # the frame-based monitors count FRAMES: a tick without a new one (a lost frame held, or frames
        # bunched by a process bus) is not a second reading of the same frame
        elif ss.new:
            self._last_strokes = s.stroke_m  # as float when used (node_descent_bound_s)
            if s.node_state is _NODE_ACTIVE:  # neither TIMEOUT nor ESTOP
                self._node_bad = 0
            else:
                self._node_state(bridge, s, ev)
            if s is not self._bad_p_for:
                self._bad_pressures_now(s)
            if self._bad_p_any:
                self._pressures(s, ev)
            else:
                self._pressure_bad = 0
            if s.p_supply_pa - 101325.0 >= self._supply_low_gauge_pa:
                self._supply_seen_ok = True
                self._supply_bad = 0
            elif self._supply_seen_ok:
                self._supply(sup, s, ev)
            out = bridge._last_out
            if out is not None:
                self._encoders(bridge, s, out, ev, MK.ENC | MK.VALVES)  # one compiled call: both windows
                self._valves(bridge, s, out, ev)
        if sup.open_loop:
            if not fresh or ss.new:
                self._landing(bridge, t_s, s if fresh else None)
        elif sup.rehome_pending and fresh and bridge._last_out is not None and bridge._last_out.fk_ok \
                and not self.untrusted_encoders:
            sup.rehome(bridge.servo.pose_meas)
        ls = bridge._last_sup
        if ls is not None and ls.valves_enabled and not self.silent:
            self._enabled_ticks += 1
        else:
            self._enabled_ticks = 0
        return ev

    def _frames_interrupted(self) -> None:
        """No fresh frame this tick: the frame windows start afresh with the next one."""
        I = self._I
        I[MK.I_VALVE_K] = 0
        self._enc_eq_run[:] = 0
        self._enc_mov_run[:] = 0
        I[MK.I_LAST_TICK] = MK.NO_TICK

    def valve_override(self, bridge, ss, u: np.ndarray, enable: bool) -> tuple[np.ndarray, bool]:
        """The commands to send: the servo's while its feedback is fresh. Without feedback (the descent
        is open loop, the pose is unknown after one (``rehome_pending``), or this tick's sensor frames
        are stale once the valves are enabled) the bridge sends NOTHING (:attr:`silent`): its command
        stream stops on purpose, so the valve node's watchdog hands the valves to the node's own
        descent on its own encoders (:class:`~motionbridge.io.plant_node.LocalDescent`); the bridge
        never drives on stale feedback and never sends blind openings."""
        sup = bridge.supervisor
        open_loop = sup.open_loop
        if open_loop:
            if not self._bound_set:
                self._bound_set = True
                sup.bound_open_loop(bridge.t_s + self.node_descent_bound_s(bridge))
        elif self._bound_set:
            self._bound_set = False
        silent = self.silent = bool(open_loop or (enable and (sup.rehome_pending or ss.stale)))
        if silent:
            self._was_silent = True
            return np.zeros(7), False
        if self._was_silent:
            # the bridge commands again: the residual's window starts afresh (it held the silent ticks)
            self._was_silent = False
            self._I[MK.I_VALVE_K] = 0
            self._valve_bad[:] = 0
            self._valve_bad_fast[:] = 0
        return u, enable

    def command_sent(self, counter: int, u, enable: bool) -> None:
        """The runtime's report of the ValveCommand just sent (its counter, the openings, mode)."""
        MK.record_command(self._F, counter, u, enable)

    def _applied_command(self, s) -> np.ndarray:
        """The openings the valves now follow: the command the node had applied ``valve_delay_ticks`` of
        ITS ticks before this Sensors frame's (the tube and the spool; :func:`MK.echo_at` from the
        (``node_tick``, ``cmd_echo``) pairs of the frames seen, as :func:`MK.frame_step` does for the
        residual); where that is not known, the command ``valve_delay_ticks`` counters before the echoed
        one (one command a tick); zeros if that command is not known."""
        d = self.params.valve_delay_ticks
        e = int(s.cmd_echo)
        j = MK.echo_at(self._I, (int(s.node_tick) - d) & 0xFFFFFFFF, int(s.node_tick), e)
        if j == MK.NO_ECHO:
            j = (e - d) & 0xFF
        return self._u_by_counter[j] if self._u_known[j] else self._zeros7

    def prepare(self, bridge) -> None:
        """Work done once, before the loop runs, that a fault must not pay for inside a tick: the landed
        strokes of the node's descent (a root search over the inverse kinematics, ~16 ms)."""

        self._landed_m = landed_strokes_m(bridge.geom, self.node_params.descent_clearance_m)

    def node_descent_bound_s(self, bridge) -> float:
        """How long the valve node's own descent can take from the last strokes the bridge saw (the
        node's path planned as the node plans it, :class:`~motionbridge.io.plant_node.LocalDescent`,
        from rest, plus the command timeout, the hold and one second for the stop); at most
        ``open_loop_max_s``. The supervisor ends an open-loop descent it cannot watch after this."""
        from motionbridge.io.plant_node import LocalDescent

        np_ = self.node_params
        p = self.params
        if self._last_strokes is None:
            return p.open_loop_max_s
        if self._landed_m is None:
            self.prepare(bridge)
        d = LocalDescent(self._landed_m, np_, np.ones(7), np.ones(7))
        d.start(0.0, np.asarray(self._last_strokes, dtype=float), np.zeros(7), np.full(7, 1e5), np.full(7, 1e5))
        t = np_.command_timeout_s + np_.timeout_hold_s + d._plan.duration_s + 1.0 + p.landed_window_s
        return float(min(t, p.open_loop_max_s))

    def trusted_readings(self, bridge, s):
        """(stroke_m, p1_pa, p2_pa) for the servo: the Sensors frame's, with the readings of a sensor
        found bad replaced by an estimate. A stuck encoder: its stroke from the pose of the six other
        lengths (:func:`pose_from_lengths`: five outer cylinders and the middle one), so the servo keeps
        closed-loop control on the trusted encoders. An implausible pressure reading (from its first
        implausible frame on, latched once the ``pressure_sensor`` fault fired): the chamber pressure
        that gives the cylinder its reference force (the force distribution's F, eq 70) with the other
        chamber's reading, low-passed with ``pressure_estimate_tau_s`` from the last good reading (the
        replacement must not jump)."""
        if s is not self._bad_p_for:  # = self._bad_pressures_now(s), inline: the first to see a new frame
            self._bad_p_any = MK.pressure_step(s.p1_pa, s.p2_pa, s.p1_clipped, s.p2_clipped, s.p_supply_pa, self._F)
            self._bad_p_for = s
        if not (self._bad_p_any or self.untrusted_pressures or self.untrusted_encoders):
            self._p_good = s  # the frame's own arrays: a new frame brings new arrays
            if self._p_est:
                self._p_est.clear()
            return s.stroke_m, s.p1_pa, s.p2_pa
        stroke, p1, p2 = s.stroke_m, s.p1_pa, s.p2_pa
        chambers = self.untrusted_pressures
        if self._bad_p_any:
            chambers = chambers | {(int(i), int(c) + 1) for i, c in zip(*np.nonzero(self._bad_p))}
        if chambers:
            p1, p2 = self._estimate_pressures(bridge, np.asarray(p1, dtype=float), np.asarray(p2, dtype=float),
                                              s, chambers)
        else:
            self._p_good = s
            if self._p_est:
                self._p_est.clear()
        if self.untrusted_encoders:
            stroke = self._estimate_strokes(bridge, np.asarray(stroke, dtype=float))
        return stroke, p1, p2

    def _bad_pressures_now(self, s) -> np.ndarray:
        """(7, 2) 0/1: this frame's implausible chamber readings (the ``pressure_sensor`` criteria): a
        reading clipped at the TOP of the span (``CLIP_TOP_MIN_PA``; at its bottom, 0 bar gauge, a vented
        chamber reads the same), below ``pressure_min_pa``, or above the highest supply seen (a chamber
        keeps its air when the supply falls, the supply-falls scenario) plus ``pressure_over_supply_pa``.
        Compiled (:func:`MK.pressure_step`, which keeps the highest supply), once per Sensors frame."""
        self._bad_p_any = MK.pressure_step(s.p1_pa, s.p2_pa, s.p1_clipped, s.p2_clipped, s.p_supply_pa, self._F)
        self._bad_p_for = s
        return self._bad_p

    def _estimate_pressures(self, bridge, p1: np.ndarray, p2: np.ndarray, s, chambers):
        """Replace the bad chamber readings: the cylinder's force is estimated by integrating the
        controller's force-rate model (eq 42-47 at the measured supply, the command the valve now
        follows) from the last good reading, pulled towards the force distribution's reference with the
        time constant ``pressure_estimate_tau_s`` (the model's error would drift), and the bad chamber's
        pressure follows from that force and the good chamber's reading (eq 43)."""
        ctl = bridge.servo.controller
        out = bridge._last_out
        if out is None:
            return p1, p2
        a1 = np.concatenate([ctl.outer.area1_m2, ctl.middle.area1_m2])
        a2 = np.concatenate([ctl.outer.area2_m2, ctl.middle.area2_m2])
        p0 = ctl.outer.p_ambient_pa
        f_ref = np.asarray(out.forces.force_n, dtype=float)
        p1, p2 = p1.copy(), p2.copy()
        cyl = sorted({i for i, _ in chambers if (i, 1) not in chambers or (i, 2) not in chambers})
        if not cyl:
            return p1, p2
        # the last estimate stands in for the bad chamber in the model's state
        for (i, ch), val in self._p_est.items():
            if (i, ch) in chambers:
                (p1 if ch == 1 else p2)[i] = val
        good = self._p_good  # the last frame with no reading replaced
        for i, ch in chambers:
            if (i, ch) not in self._p_est and good is not None:
                (p1 if ch == 1 else p2)[i] = (good.p1_pa if ch == 1 else good.p2_pa)[i]
        stroke = np.asarray(s.stroke_m, dtype=float)
        v = np.asarray(out.control.state.v_hat_mps, dtype=float)
        frs = [_force_rate_at_supply(m, stroke[sl], v[sl], p1[sl], p2[sl], float(s.p_supply_pa)) for m, sl in
               ((ctl.outer, slice(0, 6)), (ctl.middle, slice(6, 7)))]
        f3 = np.concatenate([f.f3_n_s for f in frs])
        gp = np.concatenate([f.g_pos for f in frs])
        gn = np.concatenate([f.g_neg for f in frs])
        u = self._applied_command(s)
        rate = f3 + np.where(u >= 0.0, gp, gn) * u
        force_now = a2 * p2 - a1 * p1 - p0 * (a2 - a1)
        tau = self.params.pressure_estimate_tau_s
        for i in cyl:
            f = force_now[i] + self.dt_s * rate[i] + self.dt_s / tau * (f_ref[i] - force_now[i])
            if (i, 2) in chambers:
                est = (f + a1[i] * p1[i] + p0 * (a2[i] - a1[i])) / a2[i]
                ch = 2
            else:
                est = (a2[i] * p2[i] - p0 * (a2[i] - a1[i]) - f) / a1[i]
                ch = 1
            est = float(np.clip(est, p0, max(float(s.p_supply_pa), p0)))
            self._p_est[(i, ch)] = est
            (p1 if ch == 1 else p2)[i] = est
        return p1, p2

    def _estimate_strokes(self, bridge, stroke: np.ndarray) -> np.ndarray:
        geom = bridge.geom
        bad = sorted(self.untrusted_encoders)
        if len(bad) > 1:
            return stroke  # more than one: the open-loop path (the node's descent) handles it
        lengths = stroke + geom.retracted_length_m
        fk = pose_from_lengths(geom, lengths, bad[0], bridge.servo.pose_meas)
        if fk is None:
            return stroke
        out = stroke.copy()
        out[bad[0]] = fk[1][bad[0]] - geom.retracted_length_m[bad[0]]
        return out

    # ------------------------------------------------------------------ monitors
    # (check decides each one's common case inline; these run when it may warn or fire)
    def _sensor_stream(self, bridge, t_s, ss, ev) -> None:
        p = self.params
        if ss.lost_sensor_frames > self._lost_frames:
            n = ss.lost_sensor_frames - self._lost_frames
            self._lost_frames = ss.lost_sensor_frames
            bridge.supervisor.warn("sensor_frame_lost", f"{n} sensor frame(s) lost at t = {t_s:.3f} s (held the last)")
            self._lost_warn_until = t_s + 2.0
        elif self._lost_warn_until >= 0 and t_s > self._lost_warn_until:
            bridge.supervisor.warn("sensor_frame_lost", None)
            self._lost_warn_until = -1.0
        if bridge.k > 5 and ss.age_s > p.sensor_lost_s:
            age = "never" if ss.sensors is None else f"{ss.age_s * 1e3:.0f} ms"
            ev.append(MonitorEvent("sensors_lost", f"no valid sensor frame for {age} (> {p.sensor_lost_s * 1e3:.0f} ms)", True))

    def _bus_state(self, state, ev) -> None:
        """``state``: the bridge's ``bus.state`` this tick (a BusState, or None without one)."""
        name = getattr(state, "name", None)
        if name == "ERROR":
            ev.append(MonitorEvent("can_bus_off", "the bridge's CAN controller is bus-off", True))
        elif name == "PASSIVE":
            ev.append(MonitorEvent("can_error_passive", "the bridge's CAN controller is error-passive"))
        else:
            self._bus_quiet = state  # the same state object next tick: nothing to do

    def _joystick(self, bridge, connected) -> None:
        """``connected``: the pilot input's (not None)."""
        if self._joystick_was and not connected:
            bridge.supervisor.warn("joystick_lost", "joystick disconnected: controls centred (virtual stick)")
        elif connected and not self._joystick_was:
            bridge.supervisor.warn("joystick_lost", None)
        self._joystick_was = bool(connected)

    def _node_state(self, bridge, s, ev) -> None:
        NodeState = _node_state_enum()
        if self._enabled_ticks > 50 and s.node_state in (NodeState.TIMEOUT, NodeState.ESTOP):
            self._node_bad += 1
            if self._node_bad == self.params.node_timeout_frames:  # once per episode (the node stays in it)
                ev.append(MonitorEvent("node_timeout", f"valve node reports {s.node_state.name} while enabled "
                                       f"({self._node_bad} frames): command stream lost", True))
        elif s.node_state not in (NodeState.TIMEOUT, NodeState.ESTOP):
            self._node_bad = 0

    def _pressures(self, s, ev) -> None:
        """This frame has an implausible reading (``_bad_p_any``): count it, fire after
        ``pressure_bad_ticks`` frames in a row (check resets the count on a plausible frame)."""
        p = self.params
        b2 = self._bad_pressures_now(s) if s is not self._bad_p_for else self._bad_p
        if not self._bad_p_any:
            self._pressure_bad = 0
            return
        p1, p2 = np.asarray(s.p1_pa), np.asarray(s.p2_pa)
        bad = b2.any(axis=1)
        self._pressure_bad += 1
        if self._pressure_bad >= p.pressure_bad_ticks:
            i = int(np.flatnonzero(bad)[0])
            self.untrusted_pressures.update((int(j), int(c) + 1) for j, c in zip(*np.nonzero(b2)))
            ev.append(MonitorEvent("pressure_sensor", f"cylinder {i}: p1 {p1[i] / 1e5:.2f} bar, p2 {p2[i] / 1e5:.2f} bar "
                                   f"(supply {s.p_supply_pa / 1e5:.2f} bar, absolute) out of range or clipped"))

    def _supply(self, sup, s, ev) -> None:
        p = self.params
        gauge = s.p_supply_pa - 101325.0
        if gauge >= p.supply_low_gauge_pa:
            self._supply_seen_ok = True
            self._supply_bad = 0
            return
        if not self._supply_seen_ok:
            return
        self._supply_bad += 1
        if self._supply_bad >= p.supply_low_ticks:
            ev.append(MonitorEvent("supply_low", f"supply {gauge / 1e5:.2f} bar gauge below {p.supply_low_gauge_pa / 1e5:.2f} bar"))

    def _frame_step(self, bridge, s, out, mode: int) -> int:
        """One compiled call (:func:`MK.frame_step`) for this frame's windows: ``MK.ENC`` the stuck-encoder
        window, ``MK.VALVES`` the valve residual's (``MK.ENC | MK.VALVES``: both, what check does). The
        controller's models and the end stops are packed from the first bridge seen."""
        if mode & ~self._packed:
            self._pack(bridge, mode)
        if mode & MK.VALVES:
            if s is not self._bad_p_for:  # the frame's pressures, kept by MK.pressure_step
                self._bad_pressures_now(s)
            ctl = out.control
            ls = bridge._last_sup
            flags = MK.frame_step(self._F, self._I, mode, s.stroke_m, out.references.length_d1, ctl.state.v_hat_mps,
                                  ctl.force_n, s.cmd_echo, s.node_tick, ls is not None and ls.valves_enabled)
            self._valve_for = s if mode & MK.ENC else None
        else:
            st = s.stroke_m
            flags = MK.frame_step(self._F, self._I, mode, st, out.references.length_d1, st, st, 0, 0, False)
        self._step_flags = flags
        return flags

    def _pack(self, bridge, mode: int) -> None:
        if mode & MK.ENC and not self._packed & MK.ENC:
            self._stroke_max_m[:] = np.asarray(bridge.geom.stroke_m, dtype=np.float64)
            self._packed |= MK.ENC
        if mode & MK.VALVES and not self._packed & MK.VALVES:
            ctl = bridge.servo.controller
            self._F[MK.F_C:MK.F_C + MK.N_CONST] = MK.pack_models(ctl.outer, ctl.middle)
            self._packed |= MK.VALVES

    def _encoders(self, bridge, s, out, ev, mode: int = MK.ENC) -> None:
        """The ``encoder_stuck`` window for this frame (``mode``: check runs the valve window in the same
        compiled call, :meth:`_frame_step`), then the candidates' model-based confirmation."""
        if not self._frame_step(bridge, s, out, mode) & MK.STUCK:
            return
        p = self.params
        stuck = self._enc_stuck
        # model-based confirmation: the pose of the OTHER six lengths predicts this cylinder's length.
        # A cylinder held by stiction or the tube delay really did not move: consistent, no fault
        # (the full-aft pull of the latency test holds one for ~20 ms); a stuck encoder on a moving
        # cylinder reads a length the platform no longer has
        # (one six-length pose a frame at most, ~0.25 ms: candidates wait their turn; one found
        # consistent is checked again only after another window, as the reading stays frozen)
        lengths = np.asarray(s.stroke_m, dtype=float) + bridge.geom.retracted_length_m
        enc_frame = int(self._I[MK.I_ENC_FRAME])
        checked = False
        for j in np.flatnonzero(stuck):
            due = enc_frame - self._enc_ok_frame[j] >= self._stuck_n
            if checked or not due:
                stuck[j] = False
                continue
            checked = True
            fk = pose_from_lengths(bridge.geom, lengths, int(j), bridge.servo.pose_meas)
            self.last_stuck_mismatch_m = None if fk is None else float(abs(fk[1][j] - lengths[j]))
            if fk is not None and self.last_stuck_mismatch_m <= p.stuck_consistency_m:
                stuck[j] = False
                self._enc_ok_frame[j] = enc_frame
        if not stuck.any():
            return
        i = int(np.flatnonzero(stuck)[0])
        self.untrusted_encoders.update(int(j) for j in np.flatnonzero(stuck))
        # one bad encoder of seven: the other six still give the pose (closed loop); more: open loop
        ev.append(MonitorEvent("encoder_stuck", f"cylinder {i}: encoder reads {self._enc_last[i] * 1e3:.2f} mm for "
                               f"{self._stuck_n} ms while its reference moves > {p.stuck_min_rate_mps * 1e3:.0f} mm/s",
                               len(self.untrusted_encoders) > 1))

    def _valves(self, bridge, s, out, ev) -> None:
        """The force-rate residual (see the module docstring), compiled: :func:`MK.frame_step` evaluates
        ``_force_rate_at_supply`` for the seven cylinders, keeps the window's sums and the persistence
        counters (``_valve_bad``: beyond the allowance, ``_valve_bad_fast``: beyond
        ``valve_residual_fast_ratio`` times it, a valve jammed open: a shorter persistence); the
        residual and its allowance in :attr:`last_residual` / :attr:`last_residual_allowed`. Run with
        the stuck-encoder window by check (:meth:`_encoders`), on its own otherwise."""
        if self._valve_for is s:
            self._valve_for = None
            flags = self._step_flags
        else:
            flags = self._frame_step(bridge, s, out, MK.VALVES)
        if not flags & MK.VALVE_HIT:
            return
        p = self.params
        r, allowed = self.last_residual, self.last_residual_allowed
        hit = (self._valve_bad >= p.valve_residual_ticks) | (self._valve_bad_fast >= p.valve_residual_fast_ticks)
        i = int(np.flatnonzero(hit)[0])
        self.faulty_valves.update(int(j) for j in np.flatnonzero(hit))
        ev.append(MonitorEvent("valve_residual", f"valve {i} not following its command: force-rate residual "
                               f"{r[i]:+.2f} of full opening (allowed {allowed[i]:.2f}) for {self._valve_bad[i]} ms"))

    def _landing(self, bridge, t_s, s) -> None:
        p = self.params
        sup = bridge.supervisor
        if s is None:
            self._landed_hist.clear()
            return
        trusted = [i for i in range(7) if i not in self.untrusted_encoders]
        if not trusted:  # no encoder left to see the landing: the time bound ends the descent
            self._landed_hist.clear()
            return
        st = np.asarray(s.stroke_m, dtype=float)[trusted]
        self._landed_hist.append(st)
        if len(self._landed_hist) < self._landed_n:
            return
        h = np.array(self._landed_hist)
        still = float(np.max(h.max(axis=0) - h.min(axis=0))) <= p.landed_motion_m
        on_stop = float(np.min(st)) <= p.landed_stroke_m
        if still and on_stop:
            sup.open_loop_landed(t_s, f"landed on the end stops (trusted encoders still for "
                                      f"{p.landed_window_s:.1f} s, shortest stroke {np.min(st) * 1e3:.1f} mm)")
            self._landed_hist.clear()


__all__ = ["MonitorParams", "MonitorEvent", "Monitors"]
