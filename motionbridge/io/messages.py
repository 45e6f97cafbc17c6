"""The CAN message set: typed messages in SI, their encoders and decoders, counters and the frame checker.

The frames, their layouts and the one packer/unpacker are :mod:`motionbridge.io.frames` (read from the
DBC ``motionbridge/io/motionbridge.dbc``), the CRC in byte 0 is :mod:`motionbridge.io.crc`. This module
adds what cantools does not do: typed SI messages, the rolling counter in byte 1, raw-range checks on
receive and the checker that drops bad frames (docs/can.md shows the layout and the budget).

The two per-tick messages (ValveCommand bridge -> node, Sensors node -> bridge, every millisecond) have
one compiled encoder each (:func:`encode_valve_command_frame`, :func:`encode_sensors_frame`: SI values
to raw values to the frame, one call); every other message goes through :func:`~motionbridge.io.frames.pack_frame`
with its raw values built here. Every received frame goes through
:func:`~motionbridge.io.frames.read_frame` (CRC, unpack, ranges) and the typed decode below.

:class:`FrameChecker` receives frames and drops, with one counter per reason (:class:`DropReason`),
wrong format or length, unknown or unexpected ids, bad CRC, repeated and stale (older) counters and
out-of-range values; it counts frames lost in counter gaps and resynchronises after a stream timeout.

SI at the API (metres, pascal, seconds, valve command in [-1, 1]); raw units only inside the frames.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np
from numba import njit

from motionbridge.io.crc import CRC8H2F_INIT, CRC8H2F_POLY, CRC8H2F_XOROUT, crc8h2f, frame_crc
from motionbridge.io.frames import (
    DBC_RESOURCE,
    READ_BAD_CRC,
    READ_OK,
    FrameLayout,
    MessageSet,
    OutOfRange,
    SignalSpec,
    dbc_path,
    layout_from_message,
    load_database,
    load_message_set,
    pack_frame,
    read_frame,
)

N_VALVES = 7


# ====================================================================== typed messages (SI)
class ValveMode(enum.IntEnum):
    """``VC_Mode``: SAFE = valves to their safe state (spool centred, all ports closed); ENABLE = apply."""

    SAFE = 0
    ENABLE = 1


class NodeState(enum.IntEnum):
    """The valve node's state (``SN_NodeState``/``NH_State``); see :mod:`motionbridge.io.plant_node`."""

    INIT = 0  # no valid command stream yet: valves safe
    SAFE = 1  # the bridge asks for the safe state (mode SAFE) or the enable stream is not yet confirmed
    ACTIVE = 2  # applying the bridge's commands
    TIMEOUT = 3  # command stream or bridge heartbeat lost: valves safe, latched until a valid enable stream
    ESTOP = 4  # emergency stop: valves safe, latched until released


_NODE_STATES = {int(m): m for m in NodeState}


_VALVE_MODES = {int(m): m for m in ValveMode}
_NODE_STATE_INT = {m: int(m) for m in NodeState}


class SupervisorCode(enum.IntEnum):
    """``BH_State``: the supervisor's state as the bridge heartbeat carries it (DESIGN.md section 5)."""

    OFF = 0
    PRESSURISING = 1
    PARKED = 2
    RAISING = 3
    NEUTRAL = 4
    ENGAGED = 5
    PARKING = 6
    DESCENT = 7
    ESTOP = 8
    FAULT = 9


_SUPERVISOR_CODES = {int(m): m for m in SupervisorCode}


class EStopReason(enum.IntEnum):
    NONE = 0
    OPERATOR = 1
    SUPERVISOR = 2
    WATCHDOG = 3
    TEST = 4


def _vec7(name: str, v, dtype=float) -> np.ndarray:
    a = np.array(v, dtype=dtype)
    if a.shape != (N_VALVES,):
        raise ValueError(f"{name} must have {N_VALVES} entries, got shape {a.shape}")
    a.setflags(write=False)
    return a


_NO_ISOLATION = np.zeros(N_VALVES, dtype=bool)
_NO_ISOLATION.setflags(write=False)


def isolation_mask(bits) -> int:
    """The 7-bit ``VC_Isolate`` value of 7 booleans (bit i = valve i)."""
    b = np.asarray(bits, dtype=bool)
    if b.shape != (N_VALVES,):
        raise ValueError(f"isolation flags must have {N_VALVES} entries, got shape {b.shape}")
    return int(sum(1 << i for i in range(N_VALVES) if b[i]))


def isolation_bits(mask: int) -> np.ndarray:
    """The 7 booleans (read-only) of a 7-bit ``VC_Isolate`` value."""
    if mask == 0:
        return _NO_ISOLATION
    a = np.array([(int(mask) >> i) & 1 == 1 for i in range(N_VALVES)])
    a.setflags(write=False)
    return a


class ValveCommand(NamedTuple):
    """Bridge -> valve node, every tick: ``u`` (7) spool commands in [-1, 1] (+1 extends), ``mode``;
    ``isolate`` (7 bool): valves whose supply shut-off the node must latch (``VC_Isolate``, sent
    with the command stream in any mode); ``iso_reset``: clear the latched isolations (the node obeys
    only at rest, ``VC_IsoReset``). A NamedTuple (one is decoded every tick, from values the frame's
    checks passed); :meth:`checked` builds one of anything array-like, with read-only copies. The
    encoder checks what it encodes either way."""

    u: np.ndarray
    mode: ValveMode = ValveMode.ENABLE
    isolate: np.ndarray = _NO_ISOLATION
    iso_reset: bool = False

    @classmethod
    def checked(cls, u, mode: ValveMode | int = ValveMode.ENABLE, isolate=_NO_ISOLATION,
                iso_reset: bool = False) -> "ValveCommand":
        """The command of these values: ``u`` 7 finite numbers, ``mode`` a ValveMode, ``isolate`` 7
        booleans (read-only copies); ValueError otherwise."""
        u = _vec7("u", u)
        if not np.isfinite(u).all():
            raise ValueError(f"u must be finite, got {u.tolist()}")
        isolate = isolate if isolate is _NO_ISOLATION else _vec7("isolate", isolate, dtype=bool)
        return cls(u, ValveMode(mode), isolate, bool(iso_reset))


@dataclass(eq=False, slots=True)
class Sensors:
    """Valve node -> bridge, every tick: all seven cylinders and the supply, SI.

    ``stroke_m`` (7) encoders (0.01 mm); ``p1_pa``/``p2_pa`` (7) absolute chamber pressures (20 Pa);
    ``p_supply_pa``; per cylinder flags ``p1_clipped``, ``p2_clipped``, ``saturated`` (command
    clipped), ``safe`` (valve in the safe state); ``cmd_echo`` = counter of the last valid command the
    node applied; ``node_state``; ``supply_low``; ``node_tick`` = the node's clock in ticks;
    ``isolated`` (7): the node latched the valve's isolation (its supply shut-off de-energised).
    (A plain slotted dataclass, built every tick: treat it as immutable.)
    """

    stroke_m: np.ndarray
    p1_pa: np.ndarray
    p2_pa: np.ndarray
    p_supply_pa: float
    p1_clipped: np.ndarray
    p2_clipped: np.ndarray
    saturated: np.ndarray
    safe: np.ndarray
    cmd_echo: int
    node_state: NodeState
    supply_low: bool
    node_tick: int
    isolated: np.ndarray = field(default_factory=lambda: _NO_ISOLATION)


@dataclass(frozen=True)
class EStop:
    """Bridge -> valve node: ``active`` asserts (node latches ESTOP), ``active=False`` releases."""

    active: bool
    reason: EStopReason = EStopReason.OPERATOR


@dataclass(frozen=True)
class BridgeHeartbeat:
    """Bridge -> valve node every 10 ms: the supervisor state, a fault flag, the overrun count."""

    state: SupervisorCode
    fault: bool = False
    overruns: int = 0


class DropReason(enum.IntEnum):
    """Why a frame was dropped (or, for LOST and TIMEOUTS, what was missed). Order = ``NH_Drop*``."""

    BAD_FORMAT = 0  # wrong length (DLC), not FD, extended id, remote or error frame
    UNKNOWN_ID = 1  # an id not in the DBC, or one this side does not receive
    BAD_CRC = 2
    REPEATED = 3  # the same counter as the last accepted frame
    STALE = 4  # a counter behind the last accepted one (an old, delayed frame)
    OUT_OF_RANGE = 5  # a signal outside its DBC range (an invalid enum value, raw -32768 ...)
    LOST = 6  # frames missing in counter gaps (counted, the frame that reveals the gap is kept)
    TIMEOUTS = 7  # stream timeouts (no valid frame of a supervised id within its timeout)


DROP_SIGNALS = ("NH_DropBadFormat", "NH_DropUnknownId", "NH_DropBadCrc", "NH_DropRepeated", "NH_DropStale",
                "NH_DropOutOfRange", "NH_DropLost", "NH_DropTimeouts")


@dataclass(frozen=True)
class DropCounts:
    """Counts per :class:`DropReason` (a snapshot)."""

    bad_format: int = 0
    unknown_id: int = 0
    bad_crc: int = 0
    repeated: int = 0
    stale: int = 0
    out_of_range: int = 0
    lost: int = 0
    timeouts: int = 0

    @classmethod
    def from_list(cls, counts: Sequence[int]) -> "DropCounts":
        """The counts in the order of :meth:`as_list` (= DropReason's)."""
        return cls(*(int(c) for c in counts))

    def as_list(self) -> list[int]:
        return [self.bad_format, self.unknown_id, self.bad_crc, self.repeated, self.stale, self.out_of_range,
                self.lost, self.timeouts]

    @property
    def dropped(self) -> int:
        """Frames received and dropped (LOST and TIMEOUTS excluded: they are frames never seen)."""
        return sum(self.as_list()[:6])

    def as_dict(self) -> dict[str, int]:
        return {r.name.lower(): c for r, c in zip(DropReason, self.as_list())}


@dataclass(frozen=True)
class NodeHeartbeat:
    """Valve node -> bridge every 10 ms: its state, supply flag, clock and its own drop counters."""

    state: NodeState
    supply_low: bool
    node_tick: int
    drops: DropCounts


Message = ValveCommand | Sensors | EStop | BridgeHeartbeat | NodeHeartbeat


# ====================================================================== the per-tick encoders (compiled)
WRONG_LENGTH = -2  # (an encoder's status: a vector of another length than its signals')


class ValveCommandSignals(NamedTuple):
    """Where the ValveCommand's fields go in its frame (from the DBC): the arguments of
    :func:`encode_valve_command_frame` after the message's own."""

    frame_id: int
    start_bit: np.ndarray  # the layout (LayoutArrays without ``signed``: the packer's)
    length_bits: np.ndarray
    raw_min: np.ndarray
    raw_max: np.ndarray
    u_at: np.ndarray  # signal index of VC_U0..6
    u_scale: float  # valve command per raw unit
    mode_at: int
    isolate_at: int
    reset_at: int


@njit(cache=True)
def encode_valve_command_frame(u, counter, mode, isolate, iso_reset, out, frame_id, start_bit, length_bits, raw_min,
                               raw_max, u_at, u_scale, mode_at, isolate_at, reset_at):
    """The ValveCommand frame into ``out``: the counter, mode, isolation mask and reset as raw values,
    ``rint(u / scale)`` for each command (finite, |u| <= 1), packed, the CRC in byte 0. Returns -1, or
    the index of the first signal whose value was refused, or WRONG_LENGTH (``out`` is then no frame)."""
    if len(u) != len(u_at):
        return WRONG_LENGTH
    raws = np.zeros(len(start_bit), dtype=np.int64)
    raws[1] = counter
    raws[mode_at] = mode
    raws[isolate_at] = isolate
    raws[reset_at] = iso_reset
    for k in range(len(u_at)):
        if not abs(u[k]) <= 1.0:  # (NaN too)
            return u_at[k]
        raws[u_at[k]] = np.int64(np.rint(u[k] / u_scale))
    return pack_frame(frame_id, raws, start_bit, length_bits, raw_min, raw_max, out)


class SensorsSignals(NamedTuple):
    """Where the Sensors' fields go in its frame (from the DBC): the arguments of
    :func:`encode_sensors_frame` after the message's own. ``*_at``: signal indices, per valve (7) or
    one; ``*_scale``: SI per raw unit (metres, pascal)."""

    frame_id: int
    start_bit: np.ndarray
    length_bits: np.ndarray
    raw_min: np.ndarray
    raw_max: np.ndarray
    stroke_at: np.ndarray
    p1_at: np.ndarray
    p2_at: np.ndarray
    p1_clipped_at: np.ndarray
    p2_clipped_at: np.ndarray
    saturated_at: np.ndarray
    safe_at: np.ndarray
    isolated_at: np.ndarray
    supply_at: int
    cmd_echo_at: int
    node_state_at: int
    supply_low_at: int
    node_tick_at: int
    stroke_scale: float
    p_scale: float
    supply_scale: float


@njit(cache=True)
def _raw_of(v, inv_scale, lo, hi, clip):
    """``rint(v / scale)`` as ``rint(v * (1 / scale))``; with ``clip`` the value is first clipped into
    [lo, hi] (SI). None for NaN, or (without ``clip``) a value whose raw value is outside the range."""
    if np.isnan(v):
        return None
    if clip:
        v = min(max(v, lo), hi)
    x = np.rint(v * inv_scale)
    if not lo * inv_scale - 0.5 <= x <= hi * inv_scale + 0.5:  # (inf too; the packer checks the raw range)
        return None
    return np.int64(x)


@njit(cache=True)
def encode_sensors_frame(stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe, isolated,
                         counter, cmd_echo, node_state, supply_low, node_tick, clip, out,
                         frame_id, start_bit, length_bits, raw_min, raw_max, stroke_at, p1_at, p2_at, p1_clipped_at,
                         p2_clipped_at, saturated_at, safe_at, isolated_at, supply_at, cmd_echo_at, node_state_at,
                         supply_low_at, node_tick_at, stroke_scale, p_scale, supply_scale):
    """The Sensors frame into ``out``: per valve the stroke, both pressures and the five flags, then the
    supply and the node's fields, as raw values (``rint(value / scale)``), packed, the CRC in byte 0.

    ``clip`` (what a sensor node does with a reading its frame cannot carry): strokes, pressures and
    supply are clipped into their signals' ranges first, a clipped pressure flagged as clipped; infinite
    values clip, NaN is refused. Without ``clip`` any value outside its range is refused. Returns -1, the
    index of the first signal whose value was refused, or WRONG_LENGTH for a vector of another length
    than the valves' (``out`` is then no frame)."""
    n = len(stroke_at)
    if not (len(stroke_m) == len(p1_pa) == len(p2_pa) == len(p1_clipped) == len(p2_clipped) == len(saturated)
            == len(safe) == len(isolated) == n):
        return WRONG_LENGTH
    raws = np.zeros(len(start_bit), dtype=np.int64)
    raws[1] = counter
    raws[cmd_echo_at] = cmd_echo
    raws[node_state_at] = node_state
    raws[supply_low_at] = supply_low
    raws[node_tick_at] = node_tick
    s_lo, s_hi = raw_min[stroke_at[0]] * stroke_scale, raw_max[stroke_at[0]] * stroke_scale
    p_lo, p_hi = raw_min[p1_at[0]] * p_scale, raw_max[p1_at[0]] * p_scale
    for i in range(n):
        for at, v, inv, lo, hi in ((stroke_at[i], stroke_m[i], 1.0 / stroke_scale, s_lo, s_hi),
                                   (p1_at[i], p1_pa[i], 1.0 / p_scale, p_lo, p_hi),
                                   (p2_at[i], p2_pa[i], 1.0 / p_scale, p_lo, p_hi)):
            r = _raw_of(v, inv, lo, hi, clip)
            if r is None:
                return at
            raws[at] = r
        raws[p1_clipped_at[i]] = p1_clipped[i] or (clip and not p_lo <= p1_pa[i] <= p_hi)
        raws[p2_clipped_at[i]] = p2_clipped[i] or (clip and not p_lo <= p2_pa[i] <= p_hi)
        raws[saturated_at[i]] = saturated[i]
        raws[safe_at[i]] = safe[i]
        raws[isolated_at[i]] = isolated[i]
    r = _raw_of(p_supply_pa, 1.0 / supply_scale, raw_min[supply_at] * supply_scale, raw_max[supply_at] * supply_scale,
                clip)
    if r is None:
        return supply_at
    raws[supply_at] = r
    return pack_frame(frame_id, raws, start_bit, length_bits, raw_min, raw_max, out)


# ====================================================================== codec
def _check_counter(counter) -> int:
    counter = int(counter)
    if not 0 <= counter <= 255:
        raise ValueError(f"counter must be in [0, 255], got {counter}")
    return counter


class Codec:
    """Typed messages <-> payloads of the DBC's frames (SI at the API, raw units inside).

    ``encode(msg, counter) -> (frame_id, payload)``; the two per-tick frames also without a message
    object (:meth:`encode_valve_command`, :meth:`encode_sensors_si`; the valve node's heartbeat:
    :meth:`encode_node_heartbeat`). ``decode_raws(layout, raws)`` builds the typed message of already
    unpacked and checked raw values (used by :class:`FrameChecker`, which checks first). Encoding
    rejects any value outside its signal's range (:class:`OutOfRange`) and any NaN.
    """

    def __init__(self, message_set: MessageSet | None = None):
        ms = message_set or load_message_set()
        self.message_set = ms
        self.vc, self.sn, self.es = ms["ValveCommand"], ms["Sensors"], ms["EStop"]
        self.bh, self.nh = ms["BridgeHeartbeat"], ms["NodeHeartbeat"]
        vc, sn = self.vc, self.sn
        for name in ("Pos", "P1_", "P2_"):  # one scale per group (the encoder takes one)
            specs = [sn.spec(f"SN_{name}{i}") for i in range(N_VALVES)]
            if len({(s.scale, s.offset, s.raw_min, s.raw_max) for s in specs}) != 1 or specs[0].offset != 0.0:
                raise ValueError(f"Sensors: signals SN_{name}* must share one scale, range and zero offset")
        p1, p2 = sn.spec("SN_P1_0"), sn.spec("SN_P2_0")
        if (p1.scale, p1.raw_min, p1.raw_max) != (p2.scale, p2.raw_min, p2.raw_max):
            raise ValueError("Sensors: SN_P1_* and SN_P2_* must share one scale and range")
        if len({vc.spec(f"VC_U{i}").scale for i in range(N_VALVES)}) != 1 or any(
                vc.spec(f"VC_U{i}").offset != 0.0 for i in range(N_VALVES)):
            raise ValueError("ValveCommand: VC_U* must share one scale and have zero offset")
        if sn.spec("SN_PSupply").offset != 0.0:
            raise ValueError("Sensors: SN_PSupply must have zero offset")

        def at(layout, prefix):
            return np.array([layout.index(f"{prefix}{i}") for i in range(N_VALVES)], dtype=np.int64)

        def packer(layout):
            a = layout.arrays
            return layout.frame_id, a.start_bit, a.length_bits, a.raw_min, a.raw_max

        self.vc_signals = ValveCommandSignals(*packer(vc), at(vc, "VC_U"), vc.spec("VC_U0").scale,
                                              vc.index("VC_Mode"), vc.index("VC_Isolate"), vc.index("VC_IsoReset"))
        self.sn_signals = SensorsSignals(
            *packer(sn), at(sn, "SN_Pos"), at(sn, "SN_P1_"), at(sn, "SN_P2_"), at(sn, "SN_P1Clip"),
            at(sn, "SN_P2Clip"), at(sn, "SN_Sat"), at(sn, "SN_Safe"), at(sn, "SN_Iso"), sn.index("SN_PSupply"),
            sn.index("SN_CmdEcho"), sn.index("SN_NodeState"), sn.index("SN_SupplyLow"), sn.index("SN_NodeTick"),
            sn.spec("SN_Pos0").scale, p1.scale, sn.spec("SN_PSupply").scale)
        s = self.sn_signals
        # the typed decode's gathers: numeric signals stroke (7), p1 (7), p2 (7), supply; the 35 flags
        self._sn_num_at = np.concatenate((s.stroke_at, s.p1_at, s.p2_at, [s.supply_at]))
        self._sn_num_scale = np.array([sn.signals[i].scale for i in self._sn_num_at])
        self._sn_flag_at = np.concatenate((s.p1_clipped_at, s.p2_clipped_at, s.saturated_at, s.safe_at,
                                           s.isolated_at))
        self._nh_drop = [self.nh.index(n) for n in DROP_SIGNALS]
        self._nh_fixed = (self.nh.index("NH_State"), self.nh.index("NH_SupplyLow"), self.nh.index("NH_NodeTick"))

    # ------------------------------------------------------------------ encode
    def _finish(self, layout: FrameLayout, raws: Sequence[int]) -> bytearray:
        """The frame of ``layout`` with the raw values ``raws`` (signal order) and its CRC."""
        a = layout.raw_array(raws)
        out = bytearray(layout.length)
        lay = layout.arrays
        bad = pack_frame(layout.frame_id, a, lay.start_bit, lay.length_bits, lay.raw_min, lay.raw_max, out)
        if bad >= 0:
            raise layout.out_of_range(bad, int(a[bad]))
        return out

    def encode_valve_command(self, u, mode: ValveMode | int, counter: int, isolate_mask: int = 0,
                             iso_reset: bool = False) -> tuple[int, bytearray]:
        """``encode(ValveCommand(u, mode, isolation_bits(isolate_mask), iso_reset), counter)`` as a
        bytearray (the bus's own type: python-can keeps it without a copy), without the message object.
        ``isolate_mask``: the 7-bit ``VC_Isolate``. Raises ValueError (:class:`OutOfRange` for a value)."""
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (N_VALVES,):
            raise ValueError(f"u must have {N_VALVES} entries, got shape {u.shape}")
        counter = _check_counter(counter)
        mode = _VALVE_MODES.get(mode) if type(mode) is int else ValveMode(mode)
        if mode is None:
            raise OutOfRange("ValveCommand.VC_Mode: not a ValveMode")
        isolate_mask = int(isolate_mask)
        if not 0 <= isolate_mask <= 127:
            raise OutOfRange(f"ValveCommand.VC_Isolate: {isolate_mask} outside [0, 127]")
        out = bytearray(self.vc.length)
        bad = encode_valve_command_frame(u, counter, int(mode), isolate_mask, 1 if iso_reset else 0, out,
                                         *self.vc_signals)
        if bad >= 0:
            k = self.vc_signals.u_at.tolist().index(bad)
            raise OutOfRange(f"ValveCommand.VC_U{k}: {float(u[k]):g} outside [-1, 1]")
        return self.vc.frame_id, out

    def encode_sensors_si(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                          cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int,
                          counter: int, isolated=None) -> tuple[int, bytearray]:
        """``encode(sensors_from_si(...), counter)`` as a bytearray (the valve node's per-tick frame):
        values clipped into the frame's ranges, clipped pressures flagged, ``cmd_echo`` and
        ``node_tick`` wrapped to their widths. ``isolated`` (7 bool, default none): the valves whose
        isolation the node latched."""
        return self._encode_sensors(stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                                    int(cmd_echo) & 0xFF, node_state, supply_low, int(node_tick) & 0xFFFFFFFF,
                                    counter, _NO_ISOLATION if isolated is None else isolated, True)

    def _encode_sensors(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                        cmd_echo, node_state, supply_low, node_tick, counter, isolated, clip) -> tuple[int, bytearray]:
        counter = _check_counter(counter)
        state = _NODE_STATE_INT.get(node_state)
        if state is None:
            state = int(NodeState(node_state))
        cmd_echo, node_tick = int(cmd_echo), int(node_tick)
        if not (0 <= cmd_echo < 2**62 and 0 <= node_tick < 2**62):  # (the packer checks the signals' ranges)
            raise OutOfRange(f"Sensors: cmd_echo {cmd_echo} or node_tick {node_tick} outside its signal's range")
        asarray, f8, b1 = np.asarray, np.float64, np.bool_
        out = bytearray(self.sn.length)
        bad = encode_sensors_frame(asarray(stroke_m, f8), asarray(p1_pa, f8), asarray(p2_pa, f8), float(p_supply_pa),
                                   asarray(p1_clipped, b1), asarray(p2_clipped, b1), asarray(saturated, b1),
                                   asarray(safe, b1), asarray(isolated, b1), counter, cmd_echo, state,
                                   1 if supply_low else 0, node_tick, clip, out, *self.sn_signals)
        if bad == WRONG_LENGTH:
            raise ValueError(f"Sensors: every vector must have {N_VALVES} entries")
        if bad >= 0:
            s = self.sn.signals[bad]
            raise OutOfRange(f"Sensors.{s.name}: must be finite and within [{s.minimum:g}, {s.maximum:g}] {s.unit}")
        return self.sn.frame_id, out

    def encode(self, msg: Message, counter: int) -> tuple[int, bytes]:
        """(frame id, payload) of ``msg`` with rolling ``counter`` (0..255) and its CRC."""
        counter = _check_counter(counter)
        if isinstance(msg, ValveCommand):
            fid, data = self.encode_valve_command(msg.u, msg.mode, counter, isolation_mask(msg.isolate),
                                                  msg.iso_reset)
            return fid, bytes(data)
        if isinstance(msg, Sensors):
            fid, data = self._encode_sensors(msg.stroke_m, msg.p1_pa, msg.p2_pa, msg.p_supply_pa, msg.p1_clipped,
                                             msg.p2_clipped, msg.saturated, msg.safe, msg.cmd_echo, msg.node_state,
                                             msg.supply_low, msg.node_tick, counter, msg.isolated, False)
            return fid, bytes(data)
        if isinstance(msg, EStop):
            return self.es.frame_id, bytes(self._finish(self.es, [0, counter, int(bool(msg.active)), int(msg.reason)]))
        if isinstance(msg, BridgeHeartbeat):
            raws = [0, counter, int(msg.state), int(bool(msg.fault)), int(msg.overruns)]
            return self.bh.frame_id, bytes(self._finish(self.bh, raws))
        if isinstance(msg, NodeHeartbeat):
            return self.encode_node_heartbeat(msg.state, msg.supply_low, msg.node_tick, msg.drops.as_list(), counter)
        raise TypeError(f"not a message of this set: {type(msg).__name__}")

    def encode_node_heartbeat(self, state, supply_low, node_tick: int, drops, counter: int) -> tuple[int, bytes]:
        """= ``encode(NodeHeartbeat(state, supply_low, node_tick, DropCounts.from_list(drops)), counter)``
        without the two message objects (the valve node sends one every 10 ms); ``drops`` in the order of
        :meth:`DropCounts.as_list`."""
        counter = _check_counter(counter)
        if len(drops) > len(self._nh_drop):
            raise ValueError(f"NodeHeartbeat has {len(self._nh_drop)} drop counters, got {len(drops)}")
        raws = [0] * len(self.nh.signals)
        raws[1] = counter
        i_state, i_low, i_tick = self._nh_fixed
        raws[i_state] = int(state)
        raws[i_low] = 1 if supply_low else 0
        raws[i_tick] = int(node_tick)
        for i, c in zip(self._nh_drop, drops):
            raws[i] = int(c)
        return self.nh.frame_id, bytes(self._finish(self.nh, raws))

    def sensors_from_si(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                        cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int,
                        isolated=None) -> Sensors:
        """A :class:`Sensors` whose values are clipped into the frame's ranges, the clipped pressures
        flagged as clipped (what a sensor node does with a reading its frame cannot carry; the frame of
        :meth:`encode_sensors_si`)."""
        s = self.sn_signals
        spec = self.sn.signals
        stroke = np.clip(np.asarray(stroke_m, dtype=float), spec[s.stroke_at[0]].raw_min * s.stroke_scale,
                         spec[s.stroke_at[0]].raw_max * s.stroke_scale)
        plo, phi = spec[s.p1_at[0]].raw_min * s.p_scale, spec[s.p1_at[0]].raw_max * s.p_scale
        p1 = np.asarray(p1_pa, dtype=float)
        p2 = np.asarray(p2_pa, dtype=float)
        c1 = np.asarray(p1_clipped, dtype=bool) | (p1 < plo) | (p1 > phi)
        c2 = np.asarray(p2_clipped, dtype=bool) | (p2 < plo) | (p2 > phi)
        ps = float(np.clip(p_supply_pa, spec[s.supply_at].raw_min * s.supply_scale,
                           spec[s.supply_at].raw_max * s.supply_scale))
        return Sensors(stroke, np.clip(p1, plo, phi), np.clip(p2, plo, phi), ps, c1, c2,
                       np.asarray(saturated, dtype=bool), np.asarray(safe, dtype=bool), int(cmd_echo) & 0xFF,
                       NodeState(node_state), bool(supply_low), int(node_tick) & 0xFFFFFFFF,
                       _NO_ISOLATION if isolated is None else np.asarray(isolated, dtype=bool))

    # ------------------------------------------------------------------ decode
    def decode_raws(self, layout: FrameLayout, raws) -> Message:
        """The typed message of checked raw values of ``layout`` (a list or an int64 array, signal
        order). A value the DBC's range allows but its enum does not raises ValueError."""
        raws = np.asarray(raws, dtype=np.int64)
        if layout is self.sn:
            num = raws[self._sn_num_at] * self._sn_num_scale
            f = raws[self._sn_flag_at] != 0
            s = self.sn_signals
            n = N_VALVES
            return Sensors(num[:n], num[n:2 * n], num[2 * n:3 * n], float(num[3 * n]), f[:n], f[n:2 * n],
                           f[2 * n:3 * n], f[3 * n:4 * n], raws.item(s.cmd_echo_at),
                           _member(NodeState, _NODE_STATES, raws.item(s.node_state_at)),
                           bool(raws.item(s.supply_low_at)), raws.item(s.node_tick_at), f[4 * n:])
        if layout is self.vc:
            s = self.vc_signals
            u = raws[s.u_at] * s.u_scale  # (finite: raw integers the range check passed)
            u.setflags(write=False)
            return ValveCommand(u, _member(ValveMode, _VALVE_MODES, raws.item(s.mode_at)),
                                isolation_bits(raws.item(s.isolate_at)), bool(raws.item(s.reset_at)))
        r = raws.tolist()
        if layout is self.es:
            return EStop(bool(r[2]), EStopReason(r[3]))
        if layout is self.bh:
            return BridgeHeartbeat(_member(SupervisorCode, _SUPERVISOR_CODES, r[2]), bool(r[3]), r[4])
        if layout is self.nh:
            i_state, i_low, i_tick = self._nh_fixed
            return NodeHeartbeat(_member(NodeState, _NODE_STATES, r[i_state]), bool(r[i_low]), r[i_tick],
                                 DropCounts.from_list([r[i] for i in self._nh_drop]))
        raise KeyError(f"no typed message for {layout.name}")

    def decode(self, frame_id: int, data: bytes) -> Message:
        """Decode one payload, checking length, CRC and ranges (raises ValueError): for tools and
        tests. Receivers use :class:`FrameChecker`, which also checks the counter and counts drops."""
        layout = self.message_set.by_id(frame_id)
        if layout is None:
            raise ValueError(f"unknown frame id 0x{frame_id:03X}")
        if len(data) != layout.length:
            raise ValueError(f"{layout.name}: length {len(data)} bytes, expected {layout.length}")
        raws = np.empty(len(layout.signals), dtype=np.int64)
        status = read_frame(frame_id, bytes(data), *layout.arrays, raws)
        if status == READ_BAD_CRC:
            raise ValueError(f"{layout.name}: bad CRC")
        if status != READ_OK:
            s = layout.signals[status]
            raise OutOfRange(f"{layout.name}.{s.name}: raw {int(raws[status])} outside [{s.raw_min}, {s.raw_max}]")
        return self.decode_raws(layout, raws)


def _member(cls, members: Mapping[int, enum.IntEnum], value: int):
    """The member of the int enum ``cls`` of ``value`` (its ValueError if none)."""
    m = members.get(value)
    return cls(value) if m is None else m


# ====================================================================== receiving: counters and checks
@dataclass(eq=False, slots=True)
class Accepted:
    """A frame that passed every check: its message, counter, frames lost before it, its id (a plain
    slotted dataclass, one per accepted frame: treat it as immutable)."""

    message: Message
    counter: int
    lost: int
    frame_id: int
    name: str


class FrameChecker:
    """Checks received frames and drops the bad ones, counting a reason for each (:class:`DropReason`).

    ``accept`` names the messages this side receives (others are UNKNOWN_ID). ``check(frame_id, data,
    t_s, is_fd=True, is_extended=False, is_remote=False, is_error=False)`` returns an
    :class:`Accepted` or None. The checks, in order: the format (error, remote or extended frame; an id
    not accepted; the length and FD flag of its layout), the CRC, the counter, the raw ranges. Per id,
    the counter must advance: equal to the last accepted = REPEATED; 128..255 behind = STALE (both
    dropped); a jump of d > 1 counts d - 1 LOST frames and keeps the frame. ``timeouts_s`` maps message
    names to stream timeouts: :meth:`poll_timeouts` counts a TIMEOUTS event when a stream goes silent
    and resynchronises its counter (the next frame is accepted whatever its counter, as after a restart
    of the sender).
    """

    STALE_WINDOW = 128

    def __init__(self, codec: Codec, accept: Iterable[str], timeouts_s: Mapping[str, float] | None = None):
        self.codec = codec
        ms = codec.message_set
        self._accept = {ms[n].frame_id: ms[n] for n in accept}
        self.timeouts_s = {ms[n].frame_id: float(t) for n, t in (timeouts_s or {}).items()}
        for n, t in (timeouts_s or {}).items():
            if not (t > 0 and math.isfinite(t)):
                raise ValueError(f"timeout of {n} must be positive, got {t!r}")
        self._counts = [0] * len(DropReason)
        self._drops: DropCounts | None = None
        self._last_t: dict[int, float | None] = {fid: None for fid in self._accept}
        self._last_counter: dict[int, int | None] = {fid: None for fid in self._accept}
        self._timed_out: dict[int, bool] = {fid: False for fid in self._accept}
        self.accepted = 0

    # -------------------------------------------------------------- counts
    def _drop(self, reason: DropReason, n: int = 1) -> None:
        self._counts[reason] += n
        self._drops = None

    @property
    def drops(self) -> DropCounts:
        if self._drops is None:  # a snapshot, rebuilt only after a count changed (read every tick)
            self._drops = DropCounts.from_list(self._counts)
        return self._drops

    @property
    def last_times(self) -> dict[int, float | None]:
        """Frame id -> when its last valid frame was accepted (the caller's clock; None: none yet): the
        checker's own dict, for the 1 kHz loops' stream ages by frame id (read it, never change it)."""
        return self._last_t

    def last_time(self, name: str) -> float | None:
        """When the last valid frame of ``name`` was accepted (the caller's clock), or None."""
        return self._last_t[self.codec.message_set[name].frame_id]

    def age_s(self, name: str, t_s: float) -> float:
        """Time since the last valid frame of ``name`` (inf if none yet)."""
        last = self.last_time(name)
        return math.inf if last is None else t_s - last

    def resync(self, name: str) -> None:
        """Forget the last counter of ``name``: its next valid frame is accepted whatever its counter."""
        fid = self.codec.message_set[name].frame_id
        if fid in self._last_counter:  # (an id this side does not receive has no counter)
            self._last_counter[fid] = None

    def poll_timeouts(self, t_s: float) -> list[str]:
        """Names of supervised streams that went silent now (each counted once per silence)."""
        out = []
        for fid, tmo in self.timeouts_s.items():
            last = self._last_t[fid]
            if last is not None and t_s - last > tmo and not self._timed_out[fid]:
                self._timed_out[fid] = True
                self._last_counter[fid] = None
                self._drop(DropReason.TIMEOUTS)
                out.append(self._accept[fid].name)
        return out

    # -------------------------------------------------------------- the check
    def check(self, frame_id: int, data: bytes | bytearray, t_s: float, is_fd: bool = True,
              is_extended: bool = False, is_remote: bool = False, is_error: bool = False) -> Accepted | None:
        if is_error or is_remote or is_extended:
            return self._drop(DropReason.BAD_FORMAT)
        layout = self._accept.get(frame_id)
        if layout is None:
            return self._drop(DropReason.UNKNOWN_ID)
        if len(data) != layout.length or bool(is_fd) != layout.is_fd:
            return self._drop(DropReason.BAD_FORMAT)
        if type(data) is not bytearray and type(data) is not bytes:
            data = bytes(data)  # (e.g. a numpy uint8 buffer: Python ints from here)
        raws = np.empty(len(layout.signals), dtype=np.int64)
        status = read_frame(frame_id, data, *layout.arrays, raws)
        if status == READ_BAD_CRC:
            return self._drop(DropReason.BAD_CRC)
        c = data[1]
        last = self._last_counter[frame_id]
        lost = 0
        if last is not None:
            d = (c - last) & 0xFF
            if d == 0:
                return self._drop(DropReason.REPEATED)
            if d >= self.STALE_WINDOW:
                return self._drop(DropReason.STALE)
            lost = d - 1
        if status != READ_OK:
            return self._drop(DropReason.OUT_OF_RANGE)
        msg = self.codec.decode_raws(layout, raws)
        if lost:
            self._drop(DropReason.LOST, lost)
        self._last_counter[frame_id] = c
        self._timed_out[frame_id] = False
        self._last_t[frame_id] = t_s
        self.accepted += 1
        return Accepted(msg, c, lost, frame_id, layout.name)


__all__ = [
    "N_VALVES", "CRC8H2F_POLY", "CRC8H2F_INIT", "CRC8H2F_XOROUT", "crc8h2f", "frame_crc", "DBC_RESOURCE", "dbc_path",
    "SignalSpec", "OutOfRange", "FrameLayout", "layout_from_message", "MessageSet", "load_database",
    "load_message_set", "ValveMode", "NodeState", "SupervisorCode", "EStopReason", "ValveCommand", "isolation_mask",
    "isolation_bits", "Sensors", "EStop", "BridgeHeartbeat", "DropReason", "DROP_SIGNALS", "DropCounts",
    "NodeHeartbeat", "ValveCommandSignals", "encode_valve_command_frame", "SensorsSignals", "encode_sensors_frame",
    "Codec", "Accepted", "FrameChecker",
]
