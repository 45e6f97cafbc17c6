"""The bridge runtime: one tick of DESIGN section 1 at the control rate, offline or live.

Tick k (t = k dt, dt = 1 ms by default), in this order, one direction only:

1. operator commands (the dashboard's queue) -> supervisor;
2. pilot input and the flight model at its own rate (120 Hz: a step whenever its clock falls
   behind), its output held or linearly interpolated (first-order hold, one frame of delay);
3. cueing (C3 MCA) -> pose reference; the supervisor decides what the controllers get;
4. sensors (the latest frames from the valve node) -> the platform servo (forward kinematics,
   references, force distribution, dual controller) -> valve commands -> CAN;
5. the in-process valve node (if the plant runs here) reads the frames from the bus, steps the
   plant one tick and sends sensor frames back: the bridge talks to the plant only through CAN;
6. monitors (stale sensors, forward-kinematics failures, overruns, the flight model) -> faults;
7. recording and a snapshot for the dashboard (every few ticks).

Offline (as fast as possible, simulated time, deterministic) and live (paced on absolute
``perf_counter_ns`` deadlines with a final busy-wait; overruns counted and their lateness recorded)
run the same :meth:`Bridge.tick`.
"""

from __future__ import annotations

import functools
import gc
import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from motionbridge.config import ConfigError, check_range, from_table, section
from motionbridge.conventions import G0_MPS2
from motionbridge.cueing import blend
from motionbridge.cueing.mca import build_cueing
from motionbridge.platform.control import control_settings
from motionbridge.flightmodel.errors import FlightModelError
from motionbridge.flightmodel.model import FlightModel
from motionbridge.flightmodel.motion import standard_gravity_correction_B_mps2
from motionbridge.flightmodel.params import flightmodel_params
from motionbridge.flightmodel.pilot_input import PilotCommand, PilotInput, VirtualStick
from motionbridge.io.bridge_port import BridgeCanPort, BridgePortParams
from motionbridge.io.buses import BusConfig, open_bus
from motionbridge.io.messages import SupervisorCode, ValveMode
from motionbridge.monitors import MonitorInputs
from motionbridge.pacing import wait_until as wait_until_default
from motionbridge.platform.control import build_controller
from motionbridge.platform.geometry import geometry_from_config
from motionbridge.platform.limits import TABLE1
from motionbridge.platform.servo import PlatformServo
from motionbridge.snapshot import AircraftView, Command, CommandQueue, DelayStats, Snapshot, SnapshotBox
from motionbridge.supervisor import State, Supervisor, SupervisorParams, valves_to_isolate

LATENESS_WINDOW_TICKS = 5000  # the live figure "lateness p99" is over the last 5 s

_ZERO7 = np.zeros(7)  # (the snapshot's arrays before the first sensors: read-only, shared)
_ZERO7.setflags(write=False)
_LIMITS_LO, _LIMITS_HI = TABLE1.lo, TABLE1.hi  # (Table 1's bounds as arrays once: read-only, shared)
_LIMITS_LO.setflags(write=False)
_LIMITS_HI.setflags(write=False)
_CODES = {
    State.OFF: SupervisorCode.OFF, State.PRESSURISING: SupervisorCode.PRESSURISING, State.PARKED: SupervisorCode.PARKED,
    State.RAISING: SupervisorCode.RAISING, State.NEUTRAL: SupervisorCode.NEUTRAL, State.ENGAGED: SupervisorCode.ENGAGED,
    State.PARKING: SupervisorCode.PARKING, State.FAULT_DESCENT: SupervisorCode.DESCENT, State.ESTOP: SupervisorCode.ESTOP,
}
OPERATOR_KINDS = {"raise", "engage", "park", "reset"}
_AT_REST = (State.OFF, State.PRESSURISING, State.PARKED)  # the platform does not move: a lost host is a warning


@dataclass(frozen=True)
class RuntimeParams:
    """The ``[runtime]`` table. ``fm_interpolation``: "linear" (first-order hold of the flight model's
    output, one frame of delay, no staircase in the cueing's jerk) or "hold" (zero-order hold).
    Overruns (docs/safety.md "Overruns"): a tick that starts later than ``overrun_late_us`` after its
    deadline is counted; late ticks in a row are one episode. What is a fault is what endangers the
    valves or the cues: with the valve node outside this process, two ticks' commands more than
    ``overrun_gap_fault_s`` apart (the node times out at ``can.command_timeout_s``); one episode
    lasting ``overrun_episode_max_s`` (the loop does not get back on time); more than
    ``overrun_fraction_max`` of the ticks of the last ``overrun_window_s`` late (sustained lateness).
    ``fk_fault_ticks``: forward
    kinematics failing this many ticks in a row is a fault. ``snapshot_hz``: dashboard publishing rate.
    """

    control_rate_hz: float = 1000.0
    fm_interpolation: Literal["linear", "hold"] = "linear"
    snapshot_hz: float = 50.0
    overrun_late_us: float = 1000.0
    overrun_gap_fault_s: float = 0.015
    overrun_episode_max_s: float = 0.5
    overrun_window_s: float = 1.0
    overrun_fraction_max: float = 0.25
    resync_late_ms: float = 5.0
    fk_fault_ticks: int = 5
    sensor_fault_ticks: int = 3
    extra_reference_delay_ticks: int = 0  # an artificial lag in the chain (latency-test verification)

    def __post_init__(self) -> None:
        check_range("control_rate_hz", self.control_rate_hz, 100.0, 4000.0)
        check_range("snapshot_hz", self.snapshot_hz, 1.0, 200.0)
        check_range("overrun_late_us", self.overrun_late_us, 10.0, 1e6)
        check_range("overrun_gap_fault_s", self.overrun_gap_fault_s, 0.002, 10.0)
        check_range("overrun_episode_max_s", self.overrun_episode_max_s, 0.005, 60.0)
        check_range("overrun_window_s", self.overrun_window_s, 0.01, 60.0)
        check_range("overrun_fraction_max", self.overrun_fraction_max, 0.001, 1.0)
        check_range("resync_late_ms", self.resync_late_ms, 1.0, 1e4)
        check_range("fk_fault_ticks", self.fk_fault_ticks, 1, 10000)
        check_range("sensor_fault_ticks", self.sensor_fault_ticks, 1, 10000)
        check_range("extra_reference_delay_ticks", self.extra_reference_delay_ticks, 0, 1000)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz


class TickLog:
    """The live ticks' lateness and compute time (us), the newest ``capacity`` of them, in preallocated
    arrays: the loop writes two numbers a tick and allocates nothing it keeps (the collector stays out
    of the loop, docs/runtime.md)."""

    def __init__(self, capacity: int = 200_000) -> None:
        self._late = np.zeros(capacity)
        self._tick = np.zeros(capacity)
        self.count = 0  # ticks logged since the last clear (the arrays keep the newest capacity)

    def push(self, late_us: float, tick_us: float) -> None:
        i = self.count % len(self._late)
        self._late[i] = late_us
        self._tick[i] = tick_us
        self.count += 1

    def _last(self, a: np.ndarray, n: int | None) -> np.ndarray:
        cap = len(a)
        m = min(self.count, cap) if n is None else min(n, self.count, cap)
        end = self.count % cap
        if m <= end:
            return a[end - m:end].copy()
        return np.concatenate((a[cap - (m - end):], a[:end]))

    def lateness_us(self, n: int | None = None) -> np.ndarray:
        """The newest ``n`` ticks' lateness in order (all kept: None)."""
        return self._last(self._late, n)

    def tick_us(self, n: int | None = None) -> np.ndarray:
        return self._last(self._tick, n)

    def clear(self) -> None:
        self.count = 0


@dataclass(frozen=True, eq=False)
class TickTiming:
    """Wall-clock stamps of one tick (perf_counter_ns) for the live transport-delay measurement."""

    input_ns: int  # when the pilot input used by this tick was sampled
    sent_ns: int  # when the valve command frame went out
    received_ns: int | None  # when the sensor frames this tick used arrived
    compute_ns: int  # duration of the bridge's part of the tick
    flight_model_ns: int = 0  # of which the flight-model frame(s) stepped in this tick (JSBSim, 120 Hz)


class Bridge:
    """Everything of one run, wired together (see the module docstring)."""

    def __init__(self, cfg, *, bus_kind: str | None = None, channel: str | None = None, start: str | None = None,
                 pilot: PilotInput | None = None, plant_in_process: bool = True, seed: int = 1,
                 recorder=None, operator_token: str | None = None, mismatch_scale: float = 1.0,
                 ideal_plant: bool = False, source=None) -> None:
        self.cfg = cfg
        self.params = from_table(RuntimeParams, section(cfg, "runtime"), "runtime")
        self.dt_s = self.params.dt_s
        self.geom = geometry_from_config(cfg)
        # the motion's source: the flight model and the pilot here (offline runs, experiments, tests), or
        # frames from another process or machine (the motion computer: host_link.LinkedSource)
        self.source = source
        self._source_now_ns = 0
        # the clock the linked source's frames are timed on (arrivals, the hold, host_lost): the wall clock;
        # a test that ticks offline sets the bridge's simulated time instead
        self.clock_ns = time.perf_counter_ns
        self._blk_motion = self._blk_motion_prev = (None, None)
        self._blk_buf = np.empty((4, 3))  # the interpolated cueing input (reused every tick)
        self.fm_failed: str | None = None
        if source is None:
            self.fm = FlightModel(flightmodel_params(cfg))
            self.motion = self.fm.start(start)
            self._motion_prev = self.motion
            self.fm_dt_s = self.fm.params.dt_s
            self.virtual_stick = VirtualStick(self.fm.trim_command)
            self.pilot = pilot or self.virtual_stick
        else:  # the motion computer never steps a flight model
            self.fm = self.motion = self._motion_prev = self.virtual_stick = self.pilot = None
            self.fm_dt_s = source.hold.params.frame_period_s
        # cueing, supervisor, servo
        self.cueing = build_cueing(cfg, self.geom)
        self.supervisor = Supervisor(self.geom, from_table(SupervisorParams, section(cfg, "supervisor"), "supervisor"))
        from motionbridge.platform.plant import Plant, PlantParams

        plant_params = PlantParams.from_config(cfg)
        if ideal_plant:
            plant_params = plant_params.ideal()
        gains, mismatch = control_settings(cfg)
        self.servo = PlatformServo(self.geom, build_controller(self.geom, plant_params, gains, mismatch,
                                                               mismatch_scale, self.dt_s))
        self.servo.reset(self.supervisor.park)
        # CAN: the bridge's port, and the valve node when the plant runs in this process
        bus_cfg = BusConfig.from_config(cfg)
        self.bus_cfg = bus_cfg.with_bus(bus_kind, channel)
        self.port = BridgeCanPort(open_bus(config=self.bus_cfg), BridgePortParams.from_config(cfg))
        self.node = None
        if plant_in_process:
            from motionbridge.io.plant_node import NodeParams, PlantNode

            plant = Plant(plant_params, self.geom, seed=seed)
            self.node = PlantNode(plant, open_bus(config=self.bus_cfg), NodeParams.from_config(cfg),
                                  pose=self.supervisor.park)
        self.recorder = recorder
        self.snapshots = SnapshotBox()
        self.commands = CommandQueue()
        self.operator_token = operator_token
        self.intensity = 1.0
        # state of the loop
        self.k = 0
        self.t_s = 0.0
        self._fm_next_t = 0.0  # bridge time of the next flight-model step
        self._frame_t = 0.0  # bridge time of the latest frame
        self._sensors = None
        self._stale_ticks = 0
        self._fk_fail_ticks = 0
        self.overruns = 0
        self.late_over_1ms = 0  # live ticks that started more than 1 ms / 2 ms late, and the latest start
        self.late_over_2ms = 0
        self.late_max_us = 0.0
        self.resyncs = 0  # live stalls after which the in-process world resumed on a fresh time base
        self.lateness_log = None  # optional preallocated array: every live tick's lateness (us) at its tick number
        self.lateness_log_n = 0
        self.fm_frames = 0
        self.max_abs_pose = np.zeros(6)  # the measured pose's largest excursion from neutral while engaged
        n_win = max(1, int(round(self.params.overrun_window_s / self.dt_s)))
        self._late_ring = bytearray(n_win)  # 1 for each late tick of the last overrun_window_s
        self._late_ring_i = 0
        self._late_in_window = 0
        self._late_k: int | None = None  # the last tick that started late
        self._resync_clock = False  # set by retrim(): the live loop takes a fresh time base
        self._episode_t0 = 0.0
        self.tick_log = TickLog()  # every live tick's lateness and compute time (the newest 200k)
        self._late_p99_cache = (-1, 0.0)  # (tick it was computed at, value)
        self._snap_every = max(1, int(round(1.0 / (self.params.snapshot_hz * self.dt_s))))
        # the snapshot's tick falls half a heartbeat period after the heartbeats' (both sides send theirs on
        # the same tick): measured live, the ticks that built a snapshot were 93 % of those over 1 ms
        hb_ticks = max(1, int(round(self.port.params.heartbeat_period_s / self.dt_s)))
        self._snap_phase = (hb_ticks // 2) % self._snap_every
        # and the snapshot is built on one tick and sent on the next: under load, measured live, each of
        # the two took 130-150 us of the tick (the code runs cold, once in 20 ticks)
        self._snap_to_send = None
        self._last_u = np.zeros(7)
        self._last_out = None
        self._last_sup = None
        self.last_cueing_ref = None
        self._input_ns = time.perf_counter_ns()
        self.last_timing: TickTiming | None = None
        self.delay = DelayStats()
        self.hooks: list = []  # callables(bridge) run at the end of every tick (latency tests)
        self.cueing_injection = None  # callable(t) -> (df, dw, dwd) added to the cueing input (tests)
        self.cueing_freeze = False  # True: the cueing sees steady level flight (plus any injection)
        self.publishers: list = []  # callables(snapshot): e.g. the dashboard's process
        self.command_sources: list = []  # callables() -> [Command]: e.g. the dashboard's process
        from motionbridge.latency import LatencyProbe

        # the pilot style moves the pilot's stick: this process's, or the host's; a source without a host
        # (FlightGear: its pilot flies it) has the regulatory style only (a step injected at the cueing input)
        pilot_here = source is None or source.host is not None
        self.latency_probe = LatencyProbe(runs=3, styles=("pilot", "regulatory") if pilot_here else ("regulatory",))
        self.hooks.append(self.latency_probe)
        self._ref_delay: list = []
        from motionbridge.io.plant_node import NodeParams
        from motionbridge.monitors import Monitors, valve_cylinders  # fault detection: fault detection (docs/safety.md)

        ctl = self.servo.controller
        node_params = NodeParams.from_config(cfg) if "can" in cfg else NodeParams()
        self._node_timeout_s = node_params.command_timeout_s
        if self.params.overrun_gap_fault_s >= node_params.command_timeout_s:
            raise ConfigError(f"runtime.overrun_gap_fault_s ({self.params.overrun_gap_fault_s} s) must be below the "
                              f"valve node's command timeout can.command_timeout_s ({node_params.command_timeout_s} s)")
        self.monitors = Monitors.from_config(cfg, self.dt_s, self.supervisor, self.geom,
                                             valve_cylinders(ctl.outer, ctl.middle), node_params,
                                             functools.partial(_node_descent_path_s, node_params))
        self.monitors.prepare()
        self.supervisor.open_loop_max_s = self.monitors.params.open_loop_max_s
        self.supervisor.start(0.0)

    # ------------------------------------------------------------------ pieces of the tick
    def _apply_commands(self, t: float) -> None:
        for cmd in self.commands.drain():
            self.apply_command(cmd, t)
        for source in self.command_sources:
            for cmd in source():
                self.apply_command(cmd, t)

    def apply_command(self, cmd: Command, t: float) -> str | None:
        """Apply one operator command now (returns a refusal reason or None)."""
        if cmd.kind in OPERATOR_KINDS and self.operator_token is not None and cmd.token != self.operator_token:
            reason = f"'{cmd.kind}' refused: operator token missing or wrong"
            self.supervisor.refused.append((t, cmd.kind, reason))
            return reason
        if cmd.kind in ("raise", "engage") and self.source is not None and self.source.hold.host_lost:
            reason = f"'{cmd.kind}' refused: no motion from the {self.source.kind} source (host lost)"
            self.supervisor.refused.append((t, cmd.kind, reason))
            return reason
        if cmd.kind in ("raise", "engage", "park", "estop", "reset"):
            return self.supervisor.command(cmd.kind, t)
        if cmd.kind == "intensity":
            v = float(cmd.value)
            if not (0.0 <= v <= 1.0):
                return f"intensity must be in [0, 1], got {cmd.value!r}"
            self.intensity = v
            return None
        if cmd.kind in ("stick", "engine") and self.source is not None:  # the aircraft is the host's
            return self.source.command(cmd.kind, cmd.value)
        if cmd.kind == "stick":
            try:
                self.virtual_stick.set(**dict(cmd.value))
            except (TypeError, ValueError) as exc:
                return f"stick: {exc}"
            return None
        if cmd.kind == "engine":   # instructor: fail, feather or restore an engine (FlightModel API)
            try:
                side, action = cmd.value["side"], cmd.value["action"]
                if action not in ("fail", "feather", "restore"):
                    raise ValueError(f"action must be fail, feather or restore, got {action!r}")
                self.fm.restore_engine(side) if action == "restore" else self.fm.fail_engine(side, feather=action == "feather")
            except (KeyError, TypeError, ValueError) as exc:
                return f"engine: {exc}"
            return None
        if cmd.kind == "algorithm":
            if self.supervisor.state not in (State.PARKED, State.NEUTRAL, State.PRESSURISING):
                return "the cueing algorithm can only change while motion is not engaged"
            if cmd.value not in ("c3", "classical"):
                return f"algorithm must be 'c3' or 'classical', got {cmd.value!r}"
            from dataclasses import replace

            from motionbridge.cueing.mca import MotionCueing, StrokeGuard

            params = replace(self.cueing.params, algorithm=cmd.value)
            self.cueing = MotionCueing(params, self.geom.neutral_pose, StrokeGuard(self.geom, params.limits.stroke_margin_m))
            return None
        if cmd.kind == "latency_test":
            if self.supervisor.state is not State.ENGAGED:
                return "a latency test needs motion engaged"
            runs = 3
            if isinstance(cmd.value, dict) and "runs" in cmd.value:
                runs = int(cmd.value["runs"])
            if not 1 <= runs <= 20:
                return f"latency test runs must be 1..20, got {runs}"
            self.latency_probe.runs = runs
            self.latency_probe.start_request(t)
            return None
        return f"unknown command {cmd.kind!r}"

    def _flight_model(self, t: float) -> None:
        if self.fm_failed is not None:
            return
        while self._fm_next_t <= t + 1e-12:
            cmd = self.pilot.read(self._fm_next_t)
            self._input_ns = cmd.stamp_ns or time.perf_counter_ns()
            try:
                motion = self.fm.step(cmd)
            except FlightModelError as exc:
                self.fm_failed = str(exc)
                self.supervisor.fault("flight_model", str(exc), t)
                return
            self._motion_prev, self.motion = self.motion, motion
            self.fm_frames += 1
            self._frame_t = self._fm_next_t
            self._fm_next_t += self.fm_dt_s

    def _poll_source(self, t: float) -> None:
        """The linked source's frames that arrived; its faults (a lost host, a failed flight model)."""
        now = self._source_now_ns = self.clock_ns()
        src = self.source
        if src.poll(now) is not None:
            self._frame_t = t  # the bridge time of the newest frame
        self._input_ns = src.input_ns or self._input_ns
        f = src.fault(now)
        if f is None:
            return
        sup = self.supervisor
        if f[0] == "host_lost" and sup.state in _AT_REST:
            # nothing moves: a warning, not a latched fault; when frames come back the hold takes them
            # again (raise and engage are refused meanwhile)
            if src.hold.pending is not None:
                src.hold.rearm()
                sup.warn("host_lost", None)
            else:
                sup.warn("host_lost", f[1])
        elif f[0] not in sup.faults:
            sup.fault(f[0], f[1], t)

    # ------------------------------------------------------------------ the pilot, for the delay test
    def start_pilot_ramp(self, t_in: float, ramp_s: float) -> None:
        """The stick pulled from its trim to full aft in ``ramp_s`` from bridge time ``t_in`` (the
        pilot-style delay test): this process's pilot, or the host's (told the wall-clock moment)."""
        if self.source is None:
            from motionbridge.latency import RampInput

            self._pilot_before_ramp = self.pilot
            self.pilot = RampInput(self.pilot, self.fm.trim_command, t_in, ramp_s)
        else:
            start_ns = self.clock_ns() + int(round((t_in - self.t_s) * 1e9))
            self.source.command("pilot_ramp", {"start_ns": start_ns, "ramp_s": ramp_s})

    def end_pilot_ramp(self) -> None:
        if self.source is None:
            self.pilot = self._pilot_before_ramp
        else:
            self.source.command("pilot_ramp_end")

    def pitch_rate_radps(self) -> float:
        """The aircraft's pitch rate in the newest flight-model frame."""
        if self.source is None:
            return float(self.motion.omega_B_radps[1])
        m = self.source.hold.frame
        return 0.0 if m is None else float(m.omega_B_radps[1])

    def stick_pitch(self, t: float) -> float:
        """The pilot's pitch stick now (the host's latest status with a linked source)."""
        if self.source is None:
            return float(self.pilot.read(t).pitch)
        return float(self.source.aircraft().stick[0])

    def retrim(self) -> None:
        """Start the flight model again from its trimmed initial condition (between delay tests). With a
        linked source the host's stick returns to its trim instead (a re-trim would stop the host's frames
        for the trim's few hundred ms: a lost host); the settle time lets the aircraft come back."""
        if self.source is not None:
            self.source.command("trim_stick")
            return
        self.fm = FlightModel(self.fm.params)
        self.motion = self.fm.start(self.fm.start_name)
        self._motion_prev = self.motion
        self.virtual_stick.set(pitch=self.fm.trim_command.pitch, roll=self.fm.trim_command.roll,
                               yaw=self.fm.trim_command.yaw, throttle=self.fm.trim_command.throttle)
        self._fm_next_t = self.t_s
        self._frame_t = self.t_s
        # loading and trimming JSBSim takes a few hundred ms of wall clock inside this tick; with the
        # plant in this process the simulated world paused with it: the live loop resumes on a fresh
        # time base instead of catching up (or counting) the pause
        self._resync_clock = True

    def _motion_block(self, m) -> np.ndarray:
        """The (4, 3) block (f, omega, omega_d1, euler) of a flight-model frame, built once per frame."""
        if m is self._blk_motion[0]:
            return self._blk_motion[1]
        if m is self._blk_motion_prev[0]:
            return self._blk_motion_prev[1]
        blk = np.array([m.f_pilot_B_mps2, m.omega_B_radps, m.omega_d1_B_radps2, m.euler_rad], dtype=float)
        blk[0] += standard_gravity_correction_B_mps2(m)   # the cueing removes G0; JSBSim's gravity is m.g_local_mps2
        self._blk_motion_prev, self._blk_motion = self._blk_motion, (m, blk)
        return blk

    def _cueing_block(self, t: float) -> np.ndarray:
        """This tick's cueing input as a (4, 3) block (rows f, omega, omega_d1, euler; see
        :meth:`MotionCueing.step_block`): the flight-model frames interpolated, then the tests' and the
        operator's modifications. It may be a reused buffer or a frame's cached block: read, never kept."""
        if self.source is not None:  # held or extrapolated from the newest frame: no frame of delay
            blk = self.source.block(self._source_now_ns)
        else:
            m1, m0 = self.motion, self._motion_prev
            blk = self._motion_block(m1)
            if self.params.fm_interpolation == "linear" and m1 is not m0:
                # first-order hold, one frame late: at t, the value of time t - dt_fm, between the last
                # two frames (m0 at frame_t - dt_fm, m1 at frame_t)
                a = min(max((t - self._frame_t) / self.fm_dt_s, 0.0), 1.0)
                b1, blk = blk, self._blk_buf
                blend(self._motion_block(m0), b1, a, blk)  # = (1 - a) * b0 + a * b1
        if self.cueing_freeze:  # the regulatory delay test: the aircraft's own motion excluded
            blk = np.zeros((4, 3))
            blk[0, 2] = -G0_MPS2
        if self.cueing_injection is not None:
            df, dw, dwd = self.cueing_injection(t)
            blk = blk.copy()
            blk[0] += df
            blk[1] += dw
            blk[2] += dwd
        if self.intensity < 1.0:  # motion intensity scales the cues around level flight
            blk = blk.copy()
            g = np.array([0.0, 0.0, -G0_MPS2])
            blk[0] = g + self.intensity * (blk[0] - g)
            blk[1:3] *= self.intensity
        return blk

    def tick(self) -> None:
        """One control tick (see the module docstring)."""
        clock = time.perf_counter_ns
        t0 = clock()
        t = self.t_s
        self._apply_commands(t)
        t_fm = clock()
        if self.source is None:
            self._flight_model(t)
        else:
            self._poll_source(t)
        fm_ns = clock() - t_fm
        supervisor, cueing = self.supervisor, self.cueing
        # cueing: fade follows the supervisor's wish
        engaged = supervisor.state is State.ENGAGED
        fade_target = cueing.fade.target
        if engaged and fade_target < 0.5:
            cueing.engage(supervisor.params.fade_s)
        elif not engaged and fade_target > 0.5:
            cueing.disengage(supervisor.params.fade_s)
        try:
            ref = cueing.step_block(self._cueing_block(t))
        except ValueError as exc:
            supervisor.fault("cueing_input", str(exc), t)
            ref = cueing.last_reference
        faded_out = cueing.fade.target < 0.5 and cueing.fade_gain == 0.0 and cueing.fade.done(t + 1e-9)
        # sensors from the node
        ss = self.port.receive(t)
        if ss.sensors is not None:
            self._sensors = ss.sensors
        if ss.stale and self.k > 5:
            self._stale_ticks += 1
            if self._stale_ticks >= self.params.sensor_fault_ticks:
                supervisor.fault("sensors_stale", f"no valid sensor frame for {ss.age_s * 1e3:.1f} ms", t)
        else:
            self._stale_ticks = 0
        s = self._sensors
        supply_gauge = None if s is None else s.p_supply_pa - 101325.0
        sup = supervisor.step(t, ref, faded_out, supply_gauge, s is not None and not ss.stale)
        if self.params.extra_reference_delay_ticks:
            self._ref_delay.append(sup)
            if len(self._ref_delay) > self.params.extra_reference_delay_ticks:
                sup = self._ref_delay.pop(0)
            else:
                sup = self._ref_delay[0]
        self._last_sup = sup
        self.last_cueing_ref = ref
        u = None
        enable = False
        monitors = self.monitors
        if s is not None:
            # issue 8: failed sensors' readings replaced
            st, p1, p2 = monitors.trusted_readings(s, self._last_out, self.servo.pose_meas)
            out = self.servo.step(st, p1, p2, sup.x, sup.x_d1, sup.x_d2, sup.x_d3)
            if sup.state is State.PRESSURISING and out.fk_ok:
                supervisor.found_at(out.pose_meas)
            elif sup.state is State.ENGAGED:
                excursion = np.abs(out.pose_meas - self.geom.neutral_pose)
                np.maximum(self.max_abs_pose, excursion, out=self.max_abs_pose)
            self._last_out = out
            if out.fk_ok:
                self._fk_fail_ticks = 0
            else:
                self._fk_fail_ticks += 1
                if self._fk_fail_ticks >= self.params.fk_fault_ticks:
                    supervisor.fault("forward_kinematics", f"failed {self._fk_fail_ticks} ticks in a row", t)
            if sup.valves_enabled:
                u, enable = out.u, True
        if u is None:  # the idle command: a fresh writable array, as the servo's (one type for the kernels)
            u = np.zeros(7)
        inputs = MonitorInputs(self._last_out, sup, self.servo.pose_meas, getattr(self.port.bus, "state", None),
                               getattr(self.pilot, "connected", None), self.k)
        for ev in monitors.check(inputs, t, ss):  # issue 8: monitors -> faults; no feedback: silent
            supervisor.fault(ev.name, ev.detail, t, open_loop=ev.open_loop)
            if ev.name == "valve_residual" and not monitors.silent:
                # a valve not following: shut off and vent its supply (sent with this tick's command)
                supervisor.isolate(valves_to_isolate(monitors), t)
        if ss.new and ss.sensors is not None:
            supervisor.node_isolation(ss.sensors.isolated, t)
        u, enable = monitors.valve_override(t, ss, u, enable)
        self._last_u = u
        if monitors.silent:  # issue 8: no feedback: silent on purpose, the node's own descent takes over
            sent_ns = clock()
        else:
            sent = self.port.send_commands(u, enable, t, _CODES[sup.state], bool(supervisor.faults), self.overruns,
                                           supervisor.isolation_mask, supervisor.isolation_reset_request)
            sent_ns = sent.sent_ns
            monitors.command_sent(sent.counter, u, enable and sent.mode == ValveMode.ENABLE)
        compute_ns = clock() - t0
        self.last_timing = TickTiming(self._input_ns, sent_ns, ss.received_ns, compute_ns, fm_ns)
        if self.node is not None:
            self.node.tick()
        if self.recorder is not None:
            self.recorder.drain_can()
            self.recorder.row(self._telemetry_row(t, ref, sup))
        for h in tuple(self.hooks):  # (a copy: a hook may remove itself)
            h(self)
        if self._snap_to_send is not None:  # built on the previous tick, sent to the other processes now
            for publish in self.publishers:
                publish(self._snap_to_send)
            self._snap_to_send = None
        if self.k % self._snap_every == self._snap_phase:
            snap = self.snapshot()
            self.snapshots.publish(snap)
            if self.publishers:
                self._snap_to_send = snap
        self.k += 1
        self.t_s = self.k * self.dt_s

    # ------------------------------------------------------------------ running
    def run_offline(self, duration_s: float, events=()) -> None:
        """Run ``duration_s`` of simulated time as fast as possible. ``events``: (t_s, Command) pairs."""
        pending = sorted(events, key=lambda e: e[0])
        n = int(round(duration_s / self.dt_s))
        i = 0
        for _ in range(n):
            while i < len(pending) and pending[i][0] <= self.t_s + 1e-12:
                self.commands.post(pending[i][1])
                i += 1
            self.tick()

    def settle_memory(self) -> None:
        """Before a long run (live, or an offline run that is timed): everything built so far (JSBSim,
        the compiled kernels, the dashboard's link) is long-lived, so it is collected once and moved out
        of the garbage collector's generations (``gc.freeze``): the collections the loop's own
        short-lived objects trigger then stay short (measured, engaged offline: tick p50 158 -> 111 us)."""
        gc.collect()
        gc.freeze()

    def run_live(self, duration_s: float | None, stop=None, status=None, status_period_s: float = 1.0,
                 wait=None) -> None:
        """Paced to the wall clock on absolute deadlines until ``duration_s`` or ``stop.is_set()``;
        ``wait(deadline_ns)`` is the waiting strategy (``motionbridge.pacing.make_waiter``, from
        ``[realtime] wait``), by default ``pacing.wait_until``."""
        wait_until = wait if wait is not None else wait_until_default
        period_ns = int(round(self.dt_s * 1e9))
        self.settle_memory()
        if self.source is not None:  # the set-up above was no gap of the host's frames
            self.source.restart_gap_clock()
        start = time.perf_counter_ns()
        next_status = start
        prev_began = 0
        resync_ns = int(self.params.resync_late_ms * 1e6)
        carry_late_us = 0.0
        tick_log = self.tick_log
        n_max = None if duration_s is None else int(round(duration_s / self.dt_s))
        k = 0
        while (n_max is None or k < n_max) and not (stop is not None and stop.is_set()):
            deadline = start + k * period_ns
            wait_until(deadline)  # motionbridge.pacing (the default spins at 1 kHz)
            began = time.perf_counter_ns()
            late_us = (began - deadline) * 1e-3
            if carry_late_us:
                late_us, carry_late_us = max(late_us, carry_late_us), 0.0
            if late_us > 1000.0:
                self.late_over_1ms += 1
                if late_us > 2000.0:
                    self.late_over_2ms += 1
                if late_us > self.late_max_us:
                    self.late_max_us = late_us
            log = self.lateness_log
            if log is not None and self.k < len(log):
                log[self.k] = late_us
                self.lateness_log_n = self.k + 1
            self._pace(late_us, (began - prev_began) * 1e-9 if prev_began else 0.0)
            prev_began = began
            self.tick()
            tick_log.push(late_us, (time.perf_counter_ns() - began) * 1e-3)
            if status is not None and began >= next_status:
                status(self)
                next_status = began + int(status_period_s * 1e9)
            k += 1
            if self._resync_clock:
                self._resync_clock = False
                if self.node is not None:
                    start = time.perf_counter_ns() - k * period_ns
                    self._late_k = None
                    continue
            if self.node is not None:
                # the plant simulated in this process runs on the bridge's ticks: the simulated world
                # (plant, JSBSim) cannot run while the process is held up. A short delay is caught up
                # (late ticks back to back, each counted late; nothing skipped); after a stall longer
                # than resync_late_ms the world resumes on a fresh time base, as if it had paused with
                # the process (racing through tens of ms of back-to-back ticks would hold the CPU at
                # 100 %, which a real-time task pays for with the kernel's throttling)
                behind_ns = time.perf_counter_ns() - (start + k * period_ns)
                if behind_ns > resync_ns:
                    start += behind_ns
                    carry_late_us = behind_ns * 1e-3  # the next tick is this late: counted as it was
                    self.resyncs += 1
                continue
            # a bridge in front of an external plant (hardware, another process) skips the deadlines
            # it missed (counted as overruns, one episode), never bunching commands up
            behind = (time.perf_counter_ns() - start) // period_ns - k
            if behind > 0:
                k += int(behind)
                self.k += int(behind)
                self.t_s = self.k * self.dt_s
                self.overruns += int(behind)
                self._late_k = self.k - 1  # the skipped periods belong to the episode under way

    def report_overrun(self, late_us: float) -> None:
        """Count a tick that started ``late_us`` late, as the live loop does (the overrun fault scenario)."""
        self._pace(late_us, 0.0)

    def _pace(self, late_us: float, gap_s: float) -> None:
        """Judge this tick's start: ``late_us`` behind its deadline, ``gap_s`` after the previous tick's
        start (0: not measured). The rules are :class:`RuntimeParams`' (docs/safety.md "Overruns")."""
        p = self.params
        late = late_us > p.overrun_late_us
        ring, i = self._late_ring, self._late_ring_i
        self._late_in_window += late - ring[i]
        ring[i] = late
        self._late_ring_i = i + 1 if i + 1 < len(ring) else 0
        if late:
            self._overrun(late_us)
        if self.node is None and gap_s > p.overrun_gap_fault_s:
            # a valve node outside this process saw no command for this long (it holds, then descends, at
            # its command timeout): the loop stalled
            self.supervisor.fault("overruns", f"commands {gap_s * 1e3:.1f} ms apart (limit "
                                  f"{p.overrun_gap_fault_s * 1e3:.0f} ms; the valve node times out at "
                                  f"{self._node_timeout_s * 1e3:.0f} ms)", self.t_s)
        elif self._late_in_window > p.overrun_fraction_max * len(ring) and self.k >= len(ring):
            self.supervisor.fault("overruns", f"{self._late_in_window} of the last {len(ring)} ticks late "
                                  f"(> {p.overrun_fraction_max:.0%}): the loop does not hold its rate", self.t_s)

    def _overrun(self, late_us: float) -> None:
        """A tick that started late. Late ticks in a row are ONE episode; one lasting more than
        ``overrun_episode_max_s`` is a fault (the loop did not get back on time). An isolated stall of
        the machine (this 2-core VM holds a process for 10-76 ms now and then) is one short episode."""
        self.overruns += 1
        t = self.t_s
        p = self.params
        if self._late_k is None or self.k > self._late_k + 1:  # a new episode
            self._episode_t0 = t
        self._late_k = self.k
        if t - self._episode_t0 >= p.overrun_episode_max_s - 1e-9:
            self.supervisor.fault("overruns", f"ticks late for {(t - self._episode_t0) * 1e3:.0f} ms in a row "
                                  f"(> {p.overrun_episode_max_s * 1e3:.0f} ms)", t)

    def close(self) -> None:
        try:
            if self.recorder is not None:
                self.recorder.close()
        finally:
            self.port.close()
            if self.node is not None:
                self.node.bus.shutdown()
            if self.source is not None:
                self.source.close()

    # ------------------------------------------------------------------ views
    @property
    def frame_t_s(self) -> float:
        """Bridge time of the latest flight-model frame (the frame the cueing's input comes from)."""
        return self._frame_t

    def lateness_p99_us(self) -> float:
        """p99 of the live ticks' lateness over the last ``LATENESS_WINDOW_TICKS`` (5 s), recomputed once
        a second: the status line and every snapshot read it (a percentile over every tick of a long
        run cost a snapshot 2 ms at 50 s: a late tick every 20 ms, an overrun fault)."""
        if not self.tick_log.count:
            return 0.0
        k, v = self._late_p99_cache
        if k < 0 or self.k - k >= 1000 or self.k < k:
            v = float(np.percentile(self.tick_log.lateness_us(LATENESS_WINDOW_TICKS), 99))
            self._late_p99_cache = (self.k, v)
        return v

    def snapshot(self) -> Snapshot:
        """The dashboard's view now (every ``1 / snapshot_hz``)."""
        s, out, sup, m = self._sensors, self._last_out, self._last_sup, self.motion
        z7 = _ZERO7
        if self.source is not None:
            aircraft = self.source.aircraft()
            joystick = self.source.joystick_connected
        else:
            cmd = self.pilot.read(self.t_s) if self.pilot is not None else PilotCommand()
            aircraft = AircraftView(
                ias_mps=m.ias_mps, altitude_m=m.altitude_m, euler_rad=np.asarray(m.euler_rad),
                load_factor=m.load_factor, stick=np.array([cmd.pitch, cmd.roll, cmd.yaw]), throttle=cmd.throttle,
                f_pilot_B_mps2=np.asarray(m.f_pilot_B_mps2), omega_B_radps=np.asarray(m.omega_B_radps),
                flight_events=tuple(f"{e.t_s:.1f} s {e.message}" for e in self.fm.events[-6:]))
            joystick = getattr(self.pilot, "connected", False)
        snap = Snapshot(
            t_s=self.t_s, wall_ns=time.perf_counter_ns(), state=self.supervisor.state.value,
            faults=self.supervisor.fault_lines(), events=self.supervisor.events(),
            motion_fade=self.cueing.fade_gain, intensity=self.intensity,
            cueing_algorithm=self.cueing.params.algorithm, aircraft=aircraft,
            pose_ref=sup.x if sup is not None else self.supervisor.park,
            pose_meas=self.servo.pose_meas.copy(),
            pose_limits_lo=_LIMITS_LO, pose_limits_hi=_LIMITS_HI,
            stroke_m=s.stroke_m if s is not None else z7,
            stroke_ref_m=out.references.stroke_m if out is not None else z7,
            stroke_max_m=self.geom.stroke_m,
            p1_pa=s.p1_pa if s is not None else z7, p2_pa=s.p2_pa if s is not None else z7,
            force_n=out.control.force_n if out is not None else z7,
            force_ref_n=out.forces.force_n if out is not None else z7,
            valve_u=self._last_u.copy(), p_supply_pa=s.p_supply_pa if s is not None else float("nan"),
            overruns=self.overruns, lateness_p99_us=self.lateness_p99_us(),
            bus_load_percent=self.bus_load_percent(), bad_frames=self.port.checker.drops.dropped,
            delay=self.delay, joystick_connected=joystick, **self._source_view(),
        )
        return snap

    def _source_view(self) -> dict:
        """The snapshot's line about the motion's source, and a warning the page shows in red."""
        if self.source is None:
            return {"source": "JSBSim in this process", "source_warning": ""}
        c = self.source.summary()
        line = (f"{c['kind']}: {c['frames']} frames, {c['lost']} lost, {c['bad']} bad, "
                f"longest gap {c['max_gap_ms']:.0f} ms")
        warn = []
        if self.source.unauthenticated:
            warn.append("UNAUTHENTICATED source beyond loopback (--allow-unauthenticated-source)")
        if "host_lost" in self.supervisor.faults:
            warn.append(f"host lost: {self.supervisor.faults['host_lost']}")
        return {"source": line, "source_warning": "; ".join(warn)}

    def bus_load_percent(self) -> float:
        if not hasattr(self, "_bus_load"):
            from motionbridge.io.budget import bus_budget

            b = bus_budget(cfg=self.bus_cfg, tick_s=self.dt_s)
            self._bus_load = float(max(x.load_percent for x in b.buses))
        return self._bus_load

    def _telemetry_row(self, t: float, ref, sup) -> dict:
        s, out = self._sensors, self._last_out
        m = self.motion if self.source is None else self.source.aircraft()
        z7 = np.zeros(7)
        row = {
            "t_s": t, "state": sup.state.value, "fade": self.cueing.fade_gain,
            "f_pilot_B_mps2": m.f_pilot_B_mps2, "omega_B_radps": m.omega_B_radps, "euler_rad": m.euler_rad,
            "ias_mps": m.ias_mps, "altitude_m": m.altitude_m, "cueing_x": ref.x, "x_ref": sup.x,
            "x_ref_d1": sup.x_d1, "pose_meas": self.servo.pose_meas,
            "stroke_m": s.stroke_m if s is not None else z7,
            "p1_pa": s.p1_pa if s is not None else z7, "p2_pa": s.p2_pa if s is not None else z7,
            "p_supply_pa": s.p_supply_pa if s is not None else float("nan"),
            "stroke_ref_m": out.references.stroke_m if out is not None else z7,
            "force_n": out.control.force_n if out is not None else z7,
            "force_ref_n": out.forces.force_n if out is not None else z7,
            "u": self._last_u, "overruns": self.overruns,
            "compute_us": (self.last_timing.compute_ns * 1e-3) if self.last_timing else 0.0,
            "stick_pitch": (self.pilot.read(t).pitch if self.pilot is not None else
                            float(m.stick[0]) if self.source is not None else 0.0),
            "flight_event": self._new_flight_event(),
        }
        if self.node is not None:
            tr = self.node.plant.truth()
            row["pose_true"] = tr.pose
        return row

    def _new_flight_event(self) -> str:
        """The latest flight event (FlightModel.events) if one began since the last telemetry row, else ""."""
        if self.source is not None:
            status = self.source.host.status if self.source.host is not None else None
            if status is None:
                return ""
            seen = getattr(self, "_events_seen", (None, 0))
            self._events_seen = (None, status.event_count)
            return status.last_event if status.event_count > seen[1] else ""
        n, seen = self.fm.event_count, getattr(self, "_events_seen", (None, 0))
        self._events_seen = (self.fm, n)
        return self.fm.last_event.message if n > (seen[1] if seen[0] is self.fm else 0) else ""


def _node_descent_path_s(node_params, target_m, strokes_m) -> float:
    """How long the valve node's own descent path takes from rest at ``strokes_m`` to ``target_m`` (as the
    node plans it, :class:`~motionbridge.io.plant_node.LocalDescent`): the monitors' open-loop bound."""
    from motionbridge.io.plant_node import LocalDescent

    d = LocalDescent(target_m, node_params, np.ones(7), np.ones(7))
    d.start(0.0, strokes_m, np.zeros(7), np.full(7, 1e5), np.full(7, 1e5))
    return d.duration_s


def status_line(b: Bridge) -> str:
    """One line a second for the console: state, pose, overruns, delay."""
    x = b.servo.pose_meas
    h = -x[2]
    d = b.delay
    delay = f"{d.median_ms:.0f} ms median" if d.delays_ms else "-"
    faults = f"  faults: {', '.join(b.supervisor.faults)}" if b.supervisor.faults else ""
    return (f"t {b.t_s:7.1f} s  {b.supervisor.state.value:<13} height {h:5.3f} m  roll {math.degrees(x[3]):6.2f}  "
            f"pitch {math.degrees(x[4]):6.2f}  yaw {math.degrees(x[5]):6.2f} deg  overruns {b.overruns}  "
            f"late p99 {b.lateness_p99_us():.0f} us  delay {delay}{faults}")
