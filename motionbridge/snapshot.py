"""What the runtime publishes and what the operator may ask of it.

The control loop publishes a :class:`Snapshot` (immutable) a few dozen times a second; readers
(dashboard, status line, recorder) take the latest one and never touch the loop's state. Operator
requests are :class:`Command` objects posted to a queue that the loop drains at the start of a tick.
Units are SI; the dashboard converts at its edge.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np

SupervisorStateName = Literal[
    "off", "pressurising", "parked", "raising", "neutral", "engaged", "parking", "fault_descent", "estop"
]


@dataclass(frozen=True, eq=False)
class AircraftView:
    ias_mps: float
    altitude_m: float
    euler_rad: np.ndarray  # (3,) roll, pitch, yaw of the aircraft
    load_factor: float
    stick: np.ndarray  # (3,) pitch, roll, yaw in [-1, 1]
    throttle: float
    f_pilot_B_mps2: np.ndarray  # (3,) cueing input: specific force at the pilot
    omega_B_radps: np.ndarray  # (3,) cueing input: body rates
    flight_events: tuple = ()  # the flight model's latest flight events ("t s message")


@dataclass(frozen=True, eq=False)
class DelayStats:
    """Transport-delay measurements so far (ms) and the limit they are judged against."""

    delays_ms: tuple[float, ...] = ()
    limit_ms: float = 150.0
    running: bool = False
    last_report: dict | None = None

    @property
    def median_ms(self) -> float:
        return float(np.median(self.delays_ms)) if self.delays_ms else float("nan")

    @property
    def max_ms(self) -> float:
        return float(np.max(self.delays_ms)) if self.delays_ms else float("nan")


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One published view of the running bridge."""

    t_s: float  # simulation time
    wall_ns: int  # perf_counter_ns when published
    state: str  # supervisor state name
    faults: tuple[str, ...]  # active faults and warnings, human readable
    events: tuple[str, ...]  # the last few supervisor transitions with reasons
    motion_fade: float  # 0 .. 1, cueing output weight
    intensity: float  # operator's motion intensity 0 .. 1
    cueing_algorithm: str
    aircraft: AircraftView | None
    pose_ref: np.ndarray  # (6,) reference pose (x, y, z, roll, pitch, yaw), z down
    pose_meas: np.ndarray  # (6,) measured pose (forward kinematics of the encoders)
    pose_limits_lo: np.ndarray  # (6,) Table 1
    pose_limits_hi: np.ndarray  # (6,)
    stroke_m: np.ndarray  # (7,) measured strokes
    stroke_ref_m: np.ndarray  # (7,)
    stroke_max_m: np.ndarray  # (7,) usable strokes
    p1_pa: np.ndarray  # (7,)
    p2_pa: np.ndarray  # (7,)
    force_n: np.ndarray  # (7,) measured cylinder forces
    force_ref_n: np.ndarray  # (7,) force distribution
    valve_u: np.ndarray  # (7,) valve commands
    p_supply_pa: float
    overruns: int
    lateness_p99_us: float
    bus_load_percent: float
    bad_frames: int
    delay: DelayStats = field(default_factory=DelayStats)
    joystick_connected: bool = False
    source: str = "jsbsim in process"   # where the motion comes from, with its link's counters (one line)
    source_warning: str = ""            # e.g. an unauthenticated source beyond loopback, a lost host


# ---------------------------------------------------------------------- to another process
# A snapshot crosses to the dashboard's process a few dozen times a second, written in the control loop's
# own thread. Pickled as it is, its 18 numpy arrays cost most of it (each array pickles through its
# ``__reduce__``: 58 us for a whole snapshot here, measured, against 16 us for the wire form below, and
# about 2.4 times that on a loaded machine, in the middle of a 1 kHz tick). The wire form is plain Python
# values: each array as a list of its numbers, the nested records the same way.
_WIRE_RECORDS = (AircraftView, DelayStats)  # the records a snapshot holds (Snapshot's own fields)
_FIELD_NAMES: dict = {}


def _field_names(cls) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in fields(cls))
    return names


def _to_wire(record) -> tuple:
    """(values, arrays, records): the field values in order, an array as the list of its numbers and a
    record as its own wire form; ``arrays`` the (index, dtype) of each array, ``records`` the (index,
    class name) of each record."""
    values, arrays, records = [], [], []
    for i, name in enumerate(_field_names(type(record))):
        v = getattr(record, name)
        t = type(v)
        if t is np.ndarray:
            arrays.append((i, v.dtype.str))
            v = v.tolist()
        elif t in _WIRE_RECORDS:
            records.append((i, t.__name__))
            v = _to_wire(v)
        values.append(v)
    return values, arrays, records


def _from_wire(cls, wire: tuple):
    values, arrays, records = wire
    for i, dtype in arrays:
        values[i] = np.array(values[i], dtype=dtype)
    for i, name in records:
        values[i] = _from_wire(_WIRE_RECORD_CLASSES[name], values[i])
    return cls(*values)


_WIRE_RECORD_CLASSES = {cls.__name__: cls for cls in _WIRE_RECORDS}


def snapshot_to_wire(snap: Snapshot) -> tuple:
    """``snap`` as plain Python values (tuples, lists, numbers, strings): cheap to pickle. The inverse is
    :func:`snapshot_from_wire`."""
    return _to_wire(snap)


def snapshot_from_wire(values: tuple) -> Snapshot:
    """The :class:`Snapshot` of :func:`snapshot_to_wire`'s values: equal field by field, arrays with
    their dtypes."""
    return _from_wire(Snapshot, values)


@dataclass(frozen=True)
class Command:
    """An operator request. ``kind``: raise, engage, park, estop, reset, intensity, algorithm,
    stick, latency_test. ``value`` carries the argument where one is needed; ``token`` is the
    client's operator token (checked by the runtime where access control applies)."""

    kind: Literal["raise", "engage", "park", "estop", "reset", "intensity", "algorithm", "stick", "latency_test",
                  "engine"]
    value: object = None
    token: str | None = None
    client: str = ""


class SnapshotBox:
    """The latest snapshot, shared between the loop (writer) and any number of readers."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._snap: Snapshot | None = None
        self._seq = 0

    def publish(self, snap: Snapshot) -> None:
        with self._lock:
            self._snap = snap
            self._seq += 1

    def latest(self) -> tuple[int, Snapshot | None]:
        with self._lock:
            return self._seq, self._snap


class CommandQueue:
    """Operator commands posted from any thread, drained by the loop (never blocks the loop)."""

    def __init__(self, maxsize: int = 256) -> None:
        self._q: queue.Queue[Command] = queue.Queue(maxsize=maxsize)
        self.dropped = 0

    def post(self, cmd: Command) -> bool:
        try:
            self._q.put_nowait(cmd)
            return True
        except queue.Full:
            self.dropped += 1
            return False

    def drain(self) -> list[Command]:
        out = []
        if self._q.empty():  # every tick, nearly always empty (a command posted meanwhile is taken next tick)
            return out
        while True:
            try:
                out.append(self._q.get_nowait())
            except queue.Empty:
                return out
