"""The bridge's side of the CAN link to the valve node: the runtime never touches raw frames.

:class:`BridgeCanPort` sends ValveCommand frames (and, when due, the BridgeHeartbeat; while an e-stop is
asserted, an EStop frame every call) and receives the node's Sensors and NodeHeartbeat frames through
a :class:`~motionbridge.io.messages.FrameChecker`. It stamps ``perf_counter_ns`` on every command sent
and on every frame read, and matches the Sensors frame's command echo with the stamp of that command
(``round_trip_ns``: from handing the command to the bus to reading the sensors that followed it).

Time: the caller passes its clock ``t_s`` (simulated offline, wall-clock live) to every call; ages and
staleness are measured on it. Counters per message are kept here (modulo 256).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping

from motionbridge.config import check_range, from_table, section
from motionbridge.io.buses import send_fd_frame
from motionbridge.io.messages import (
    BridgeHeartbeat,
    Codec,
    DropCounts,
    EStop,
    EStopReason,
    FrameChecker,
    NodeHeartbeat,
    Sensors,
    SupervisorCode,
    ValveMode,
)


@dataclass(frozen=True)
class BridgePortParams:
    """The ``[can.bridge]`` table (defaults in ``motionbridge/defaults/can.toml``)."""

    sensor_timeout_s: float = 0.005
    node_timeout_s: float = 0.1
    heartbeat_period_s: float = 0.01

    def __post_init__(self) -> None:
        check_range("sensor_timeout_s", self.sensor_timeout_s, 1e-4, 1.0)
        check_range("node_timeout_s", self.node_timeout_s, 1e-3, 5.0)
        check_range("heartbeat_period_s", self.heartbeat_period_s, 1e-4, 1.0)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "BridgePortParams":
        return from_table(cls, section(cfg, "can.bridge"), "can.bridge")


@dataclass(slots=True)
class CommandSent:
    """What :meth:`BridgeCanPort.send_commands` put on the bus: the command's counter and stamp (a plain
    slotted dataclass, one per tick: treat it as immutable)."""

    counter: int
    sent_ns: int
    mode: ValveMode
    heartbeat_sent: bool
    estop_sent: bool


@dataclass(eq=False, slots=True)
class SensorSet:
    """The latest the bridge knows of the node after :meth:`BridgeCanPort.receive`.

    ``sensors``: the latest valid Sensors (None before the first); ``new``: at least one arrived in this
    call (``frames_new`` of them); ``age_s``/``stale``: since it was accepted, on the caller's clock,
    against ``sensor_timeout_s``; ``received_ns``: its ``perf_counter_ns`` stamp; ``round_trip_ns``:
    its stamp minus the send stamp of the command it echoes, for the first Sensors frame that echoes
    that command (None otherwise: no new command applied); ``node``, ``node_age_s``,
    ``node_stale``: the latest NodeHeartbeat likewise; ``drops``: the bridge's own drop counters;
    ``lost_sensor_frames``: Sensors frames missed in counter gaps since the port opened. (A plain
    slotted dataclass, one per tick: treat it as immutable.)
    """

    sensors: Sensors | None
    new: bool
    frames_new: int
    counter: int | None
    age_s: float
    stale: bool
    received_ns: int | None
    round_trip_ns: int | None
    node: NodeHeartbeat | None
    node_age_s: float
    node_stale: bool
    drops: DropCounts
    lost_sensor_frames: int


_INF = math.inf


class BridgeCanPort:
    """Bridge side of the link: ``send_commands(u, enable, t_s, ...)``, ``receive(t_s) -> SensorSet``."""

    def __init__(self, bus, params: BridgePortParams | None = None, codec: Codec | None = None):
        import can

        self._can = can
        self.bus = bus
        self.params = params or BridgePortParams()
        self.codec = codec or Codec()
        self.checker = FrameChecker(self.codec, ("Sensors", "NodeHeartbeat"))
        ms = self.codec.message_set
        self._fid_sn, self._fid_nh = ms["Sensors"].frame_id, ms["NodeHeartbeat"].frame_id
        self._counter = {"ValveCommand": 0, "BridgeHeartbeat": 0, "EStop": 0}
        self._sent_ns = [0] * 256  # send stamp per ValveCommand counter
        self._sent_valid = [False] * 256
        self._next_hb_t: float | None = None
        self._estop: EStopReason | None = None
        self._sensors: Sensors | None = None
        self._sensors_counter: int | None = None
        self._sensors_ns: int | None = None
        self._round_trip_ns: int | None = None
        self._node: NodeHeartbeat | None = None
        self._lost_sensors = 0
        self.frames_sent = 0
        self.frames_read = 0

    # ------------------------------------------------------------------ sending
    def _send(self, name: str, msg) -> int:
        c = self._counter[name]
        fid, data = self.codec.encode(msg, c)
        self._counter[name] = (c + 1) & 0xFF
        send_fd_frame(self.bus, fid, data)
        self.frames_sent += 1
        return c

    def send_heartbeat(self, state: SupervisorCode | int, t_s: float, fault: bool = False, overruns: int = 0) -> None:
        """Send the BridgeHeartbeat now (``send_commands`` does it when due)."""
        self._send("BridgeHeartbeat", BridgeHeartbeat(SupervisorCode(state), bool(fault), min(int(overruns), 0xFFFF)))
        self._next_hb_t = t_s + self.params.heartbeat_period_s

    def send_commands(self, u, enable: bool, t_s: float, supervisor: SupervisorCode | int = SupervisorCode.ENGAGED,
                      fault: bool = False, overruns: int = 0, isolate: int = 0, iso_reset: bool = False) -> CommandSent:
        """Send one ValveCommand (``u`` (7) in [-1, 1]; ``enable`` False = mode SAFE), preceded by the
        BridgeHeartbeat when it is due at ``t_s`` and by an EStop frame while one is asserted (which
        also forces mode SAFE). ``isolate``: the 7-bit ``VC_Isolate`` mask (bit i: latch valve i's supply
        isolation at the node), sent in any mode; ``iso_reset``: ``VC_IsoReset``. Raises ValueError for a
        bad ``u`` (shape, NaN, outside [-1, 1]) or mask."""
        hb = False
        if self._next_hb_t is None or t_s >= self._next_hb_t - 1e-12:
            self.send_heartbeat(supervisor, t_s, fault, overruns)
            hb = True
        es = False
        if self._estop is not None:
            self._send("EStop", EStop(True, self._estop))
            es = True
        mode = ValveMode.ENABLE if enable and self._estop is None else ValveMode.SAFE
        c = self._counter["ValveCommand"]
        # = codec.encode(ValveCommand(u, mode), c), as the bytearray python-can keeps without a copy;
        # raises (ValueError) before anything is counted or stamped
        fid, data = self.codec.encode_valve_command(u, mode, c, isolate, iso_reset)
        self._counter["ValveCommand"] = (c + 1) & 0xFF
        sent_ns = time.perf_counter_ns()
        send_fd_frame(self.bus, fid, data)
        self.frames_sent += 1
        self._sent_ns[c] = sent_ns
        self._sent_valid[c] = True
        return CommandSent(c, sent_ns, mode, hb, es)

    def assert_estop(self, reason: EStopReason = EStopReason.OPERATOR) -> None:
        """Assert the e-stop now; it is repeated with every ``send_commands`` until released."""
        self._estop = EStopReason(reason)
        self._send("EStop", EStop(True, self._estop))

    def release_estop(self) -> None:
        """Send the e-stop release (the node then waits in SAFE for a valid enable stream)."""
        self._estop = None
        self._send("EStop", EStop(False, EStopReason.NONE))

    @property
    def estop_asserted(self) -> bool:
        return self._estop is not None

    # ------------------------------------------------------------------ receiving
    def receive(self, t_s: float) -> SensorSet:
        """Read every frame waiting on the bus (never blocks) and return what is now known."""
        recv = self.bus.recv
        check = self.checker.check  # (frame_id, data, t_s, is_fd, is_extended, is_remote, is_error)
        clock = time.perf_counter_ns
        new = 0
        self._round_trip_ns = None
        while True:
            msg = recv(0.0)
            if msg is None:
                break
            stamp = clock()
            self.frames_read += 1
            acc = check(msg.arbitration_id, msg.data, t_s, msg.is_fd, msg.is_extended_id, msg.is_remote_frame,
                        msg.is_error_frame)
            if acc is None:
                continue
            m = acc.message
            if isinstance(m, Sensors):
                new += 1
                self._lost_sensors += acc.lost
                self._sensors, self._sensors_counter, self._sensors_ns = m, acc.counter, stamp
                e = m.cmd_echo
                if self._sent_valid[e]:  # the first sensors after the node applied command e
                    self._round_trip_ns = stamp - self._sent_ns[e]
                    self._sent_valid[e] = False
            elif isinstance(m, NodeHeartbeat):
                self._node = m
        # = checker.age_s("Sensors", t_s), checker.age_s("NodeHeartbeat", t_s), by frame id (every tick)
        last_t = self.checker.last_times
        last = last_t[self._fid_sn]
        age = _INF if last is None else t_s - last
        last = last_t[self._fid_nh]
        node_age = _INF if last is None else t_s - last
        return SensorSet(self._sensors, new > 0, new, self._sensors_counter, age,
                         not (age <= self.params.sensor_timeout_s), self._sensors_ns, self._round_trip_ns, self._node,
                         node_age, not (node_age <= self.params.node_timeout_s), self.checker.drops,
                         self._lost_sensors)

    def close(self) -> None:
        """Shut the bus down."""
        self.bus.shutdown()


__all__ = ["BridgePortParams", "CommandSent", "SensorSet", "BridgeCanPort"]
