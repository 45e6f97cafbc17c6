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
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from motionbridge.config import check_range, from_table, require, section
from motionbridge.io.messages import (
    N_VALVES,
    BridgeHeartbeat,
    Codec,
    DropCounts,
    EStop,
    FrameChecker,
    NodeHeartbeat,
    NodeState,
    ValveCommand,
    ValveMode,
)


@dataclass(frozen=True)
class NodeParams:
    """The ``[can.node]`` table (defaults in ``motionbridge/defaults/can.toml``)."""

    tick_s: float = 1e-3
    command_timeout_s: float = 0.02
    heartbeat_timeout_s: float = 0.1
    heartbeat_period_s: float = 0.01
    resume_frames: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        check_range("tick_s", self.tick_s, 1e-4, 0.01)
        check_range("command_timeout_s", self.command_timeout_s, 2 * self.tick_s, 1.0)
        check_range("heartbeat_timeout_s", self.heartbeat_timeout_s, 2 * self.tick_s, 5.0)
        check_range("heartbeat_period_s", self.heartbeat_period_s, self.tick_s, 1.0)
        check_range("resume_frames", self.resume_frames, 1, 1000)
        require(isinstance(self.seed, int) and self.seed >= 0, f"seed must be a non-negative integer, got {self.seed!r}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "NodeParams":
        return from_table(cls, section(cfg, "can.node"), "can.node")


@dataclass(frozen=True, eq=False)
class NodeTick:
    """What one :meth:`PlantNode.tick` did: its tick number and time, the state after it, the valve
    commands applied to the plant, the plant's readings (as sent), frames read and accepted."""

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
    ``bus``: a python-can bus (:func:`motionbridge.io.buses.open_bus`).
    """

    def __init__(self, plant, bus, params: NodeParams | None = None, codec: Codec | None = None, pose=None):
        import can

        self._can = can
        self.plant = plant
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
        self._tx_counter = {"Sensors": 0, "NodeHeartbeat": 0}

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

    def _send(self, name: str, msg) -> None:
        c = self._tx_counter[name]
        fid, data = self.codec.encode(msg, c)
        self._tx_counter[name] = (c + 1) & 0xFF
        self.bus.send(self._can.Message(arbitration_id=fid, data=data, is_fd=True, bitrate_switch=True,
                                        is_extended_id=False))
        self.frames_sent += 1

    def _hb_live(self, t: float) -> bool:
        return self.checker.age_s("BridgeHeartbeat", t) <= self.params.heartbeat_timeout_s

    # ------------------------------------------------------------------ frames
    def _handle(self, acc, t: float) -> None:
        m = acc.message
        if isinstance(m, ValveCommand):
            self._cmd_echo = acc.counter
            if m.mode == ValveMode.SAFE:
                self._enable_run = 0
                if self.state != NodeState.ESTOP:
                    self._set_state(NodeState.SAFE)
                return
            self._enable_run = self._enable_run + 1 if acc.lost == 0 else 1
            self._u_cmd = m.u
            if (self.state in (NodeState.INIT, NodeState.SAFE, NodeState.TIMEOUT)
                    and self._enable_run >= self.params.resume_frames and self._hb_live(t)):
                self._set_state(NodeState.ACTIVE)
        elif isinstance(m, EStop):
            if m.active:
                self._enable_run = 0
                self._set_state(NodeState.ESTOP)
            elif self.state == NodeState.ESTOP:
                self._enable_run = 0
                self._set_state(NodeState.SAFE)
        elif isinstance(m, BridgeHeartbeat):
            pass  # its arrival time is what counts (FrameChecker keeps it)

    def _read_bus(self, t: float) -> tuple[int, int]:
        n = acc_n = 0
        recv = self.bus.recv
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            n += 1
            acc = self.checker.check(msg.arbitration_id, msg.data, t, is_fd=msg.is_fd,
                                     is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame,
                                     is_error=msg.is_error_frame)
            if acc is not None:
                acc_n += 1
                self._handle(acc, t)
        self.frames_read += n
        return n, acc_n

    # ------------------------------------------------------------------ one tick
    def tick(self) -> NodeTick:
        """Read the bus, update the state, step the plant one tick, send Sensors (and the heartbeat)."""
        p = self.params
        t = self.t_s
        n, acc_n = self._read_bus(t)
        timed_out = self.checker.poll_timeouts(t)
        if self.state not in (NodeState.ESTOP, NodeState.INIT):
            cmd_age = self.checker.age_s("ValveCommand", t)
            if timed_out or cmd_age > p.command_timeout_s or not self._hb_live(t):
                if self.state != NodeState.TIMEOUT:
                    self._set_state(NodeState.TIMEOUT)
                self._enable_run = 0
        active = self.state == NodeState.ACTIVE
        u = self._u_cmd if active else self._zero
        r = self.plant.step(u, p.tick_s)
        self.readings = r
        self.tick_count += 1
        safe = np.full(N_VALVES, not active)
        sensors = self.codec.sensors_from_si(
            r.stroke_m, r.p1_pa, r.p2_pa, r.p_supply_pa, r.p1_clipped, r.p2_clipped, r.command_saturated, safe,
            self._cmd_echo, self.state, r.supply_low, self.tick_count)
        self._send("Sensors", sensors)
        if self.tick_count % self._hb_every == 0:
            d = [min(c, 0xFFFF) for c in self.checker.drops.as_list()]
            self._send("NodeHeartbeat", NodeHeartbeat(self.state, bool(r.supply_low), self.tick_count & 0xFFFFFFFF,
                                                      DropCounts.from_list(d)))
        return NodeTick(self.tick_count, self.t_s, self.state, np.array(u), r, n, acc_n)

    # ------------------------------------------------------------------ paced
    def run(self, duration_s: float | None, status: Callable[["PlantNode"], None] | None = None,
            status_period_s: float = 1.0, should_stop: Callable[[], bool] | None = None) -> NodeRunSummary:
        """Tick on absolute deadlines (``perf_counter_ns``) for ``duration_s`` wall seconds (None: until
        ``should_stop()`` is true or KeyboardInterrupt). Late ticks run back to back to catch up (the
        plant's time stays the wall clock's); a tick started more than one tick late is an overrun.
        ``status(node)`` is called every ``status_period_s``."""
        if duration_s is not None:
            check_range("duration_s", duration_s, 0.0, 1e7, lo_open=True)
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
                now = clock()
                if deadline - now > 200_000:  # sleep the bulk, then spin (FACTS.md: ~2 us p99 when quiet)
                    time.sleep((deadline - now - 150_000) * 1e-9)
                while clock() < deadline:
                    pass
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
