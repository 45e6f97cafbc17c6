"""The CAN message set: typed messages in SI, frames as the DBC says, counters, CRC and the frame checker.

The DBC file ``motionbridge/io/motionbridge.dbc`` is the single source of truth: ids, lengths, every
signal's start bit, width, sign, scale, offset and range are read from it with cantools, and the codec
here is compiled from those definitions at load (a shift-and-mask packer over the frame as one
little-endian integer, checked against cantools' own ``encode``/``decode`` signal by signal in the
tests): it adds what cantools does not do (CRC, counters, raw-range checks on receive, typed SI
messages) at about the cost of cantools' bare encode and decode (``motionbridge bench``:
``can_codec_us_median`` against ``can_cantools_us_median``). docs/can.md shows the layout and the budget.

Every frame carries, in the same place (the load checks it):

* byte 0: a CRC-8, AUTOSAR ``CRC8H2F`` (polynomial 0x2F, initial value 0xFF, no reflection, final
  XOR 0xFF; check value 0xDF for ``b"123456789"``), computed over the frame's 11-bit id as two bytes
  little-endian (the "data id" of AUTOSAR E2E, so a payload under the wrong id fails) followed by
  bytes 1..end of the payload;
* byte 1: a rolling counter, +1 per frame of that id, modulo 256.

:class:`FrameChecker` receives frames and drops, with one counter per reason (:class:`DropReason`),
wrong format or length, unknown or unexpected ids, bad CRC, repeated and stale (older) counters and
out-of-range values; it counts frames lost in counter gaps and resynchronises after a stream timeout.

SI at the API (metres, pascal, seconds, valve command in [-1, 1]); raw units only inside the frames.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

N_VALVES = 7

# ====================================================================== CRC-8 (AUTOSAR CRC8H2F)
CRC8H2F_POLY = 0x2F
CRC8H2F_INIT = 0xFF
CRC8H2F_XOROUT = 0xFF


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc8_table(CRC8H2F_POLY)


def crc8h2f(data: bytes | bytearray | memoryview, crc: int = CRC8H2F_INIT, final_xor: bool = True) -> int:
    """CRC-8 of AUTOSAR's ``Crc_CalculateCRC8H2F`` (poly 0x2F, init 0xFF, xorout 0xFF).

    ``crc8h2f(b"123456789") == 0xDF`` (the AUTOSAR check value). ``final_xor=False`` returns the
    register before the final XOR (to continue a computation, pass it back as ``crc``).
    """
    t = _CRC_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ CRC8H2F_XOROUT if final_xor else crc


def frame_crc(frame_id: int, data: bytes | bytearray | memoryview) -> int:
    """The CRC of byte 0 of a frame: CRC8H2F over the id (2 bytes, little-endian) and ``data[1:]``."""
    t = _CRC_TABLE
    crc = t[CRC8H2F_INIT ^ (frame_id & 0xFF)]
    crc = t[crc ^ ((frame_id >> 8) & 0xFF)]
    for b in memoryview(data)[1:]:
        crc = t[crc ^ b]
    return crc ^ CRC8H2F_XOROUT


# ====================================================================== the DBC, compiled
DBC_RESOURCE = "motionbridge.dbc"


def dbc_path() -> Path:
    """Path of the shipped DBC file."""
    return Path(str(resources.files("motionbridge.io") / DBC_RESOURCE))


@dataclass(frozen=True)
class SignalSpec:
    """One signal as the DBC defines it (little-endian only), with its raw range.

    physical = raw * scale + offset; ``raw_min``/``raw_max`` are the DBC's [minimum|maximum] in raw
    units (the codec rejects anything outside them).
    """

    name: str
    start_bit: int
    length_bits: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int
    raw_max: int
    unit: str = ""
    comment: str = ""

    @property
    def mask(self) -> int:
        return (1 << self.length_bits) - 1


def _signal_spec(sig) -> SignalSpec:
    if sig.byte_order != "little_endian":
        raise ValueError(f"signal {sig.name}: only little-endian (Intel) signals are supported, got {sig.byte_order}")
    n = sig.length
    lo_rep = -(1 << (n - 1)) if sig.is_signed else 0
    hi_rep = (1 << (n - 1)) - 1 if sig.is_signed else (1 << n) - 1
    scale, offset = float(sig.scale), float(sig.offset)
    if scale <= 0:
        raise ValueError(f"signal {sig.name}: scale must be positive, got {scale}")
    mn = sig.minimum if sig.minimum is not None else lo_rep * scale + offset
    mx = sig.maximum if sig.maximum is not None else hi_rep * scale + offset
    raw_min = max(lo_rep, math.ceil(round((mn - offset) / scale, 6)))
    raw_max = min(hi_rep, math.floor(round((mx - offset) / scale, 6)))
    if raw_min > raw_max:
        raise ValueError(f"signal {sig.name}: empty range [{mn}, {mx}]")
    return SignalSpec(sig.name, int(sig.start), n, bool(sig.is_signed), scale, offset, float(mn), float(mx),
                      int(raw_min), int(raw_max), sig.unit or "", sig.comment or "")


class OutOfRange(ValueError):
    """A value outside its signal's range (at encode: the caller's mistake; at decode: a bad frame)."""


@dataclass(frozen=True, eq=False)
class FrameLayout:
    """One message of the DBC: id, length, FD flags, cycle time and its signals, with a packer.

    ``pack(raws)`` takes raw values in ``signals`` order (the CRC and counter included) and returns the
    payload; ``unpack(data)`` returns the raw values (signed ones sign-extended) in the same order.
    """

    name: str
    frame_id: int
    length: int
    is_fd: bool
    brs: bool
    cycle_time_s: float | None  # None: sent on event (the budget counts it every tick)
    bus: str
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    signals: tuple[SignalSpec, ...]
    comment: str = ""
    _index: Mapping[str, int] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {s.name: i for i, s in enumerate(self.signals)})
        object.__setattr__(self, "_shift", tuple(s.start_bit for s in self.signals))
        object.__setattr__(self, "_mask", tuple(s.mask for s in self.signals))
        object.__setattr__(self, "_signbit", tuple((1 << (s.length_bits - 1)) if s.signed else 0 for s in self.signals))
        object.__setattr__(self, "_full", tuple(1 << s.length_bits for s in self.signals))
        object.__setattr__(self, "_lo", tuple(s.raw_min for s in self.signals))
        object.__setattr__(self, "_hi", tuple(s.raw_max for s in self.signals))
        object.__setattr__(self, "_unpack_spec", tuple(zip(self._shift, self._mask, self._signbit, self._full,
                                                           self._lo, self._hi)))
        s0, s1 = self.signals[0], self.signals[1]
        if not (s0.name.endswith("_CRC") and s0.start_bit == 0 and s0.length_bits == 8):
            raise ValueError(f"message {self.name}: the first signal must be the 8-bit CRC at bit 0, got {s0.name}")
        if not (s1.name.endswith("_Counter") and s1.start_bit == 8 and s1.length_bits == 8):
            raise ValueError(f"message {self.name}: the second signal must be the 8-bit counter at bit 8, got {s1.name}")
        used = 0
        for s in self.signals:
            m = s.mask << s.start_bit
            if used & m:
                raise ValueError(f"message {self.name}: signal {s.name} overlaps another")
            if s.start_bit + s.length_bits > 8 * self.length:
                raise ValueError(f"message {self.name}: signal {s.name} runs past the frame's {self.length} bytes")
            used |= m

    def index(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> SignalSpec:
        return self.signals[self._index[name]]

    def pack(self, raws: Sequence[int]) -> bytes:
        """Payload from raw values in signal order; raises :class:`OutOfRange` naming the signal."""
        if len(raws) != len(self.signals):
            raise ValueError(f"{self.name}: {len(raws)} raw values for {len(self.signals)} signals")
        x = 0
        for r, sh, m, lo, hi in zip(raws, self._shift, self._mask, self._lo, self._hi):
            if not lo <= r <= hi:
                i = [int(v) for v in raws].index(int(r))
                s = self.signals[i]
                raise OutOfRange(f"{self.name}.{s.name}: raw value {r} (physical {r * s.scale + s.offset:g} {s.unit}) "
                                 f"outside [{s.minimum:g}, {s.maximum:g}]")
            x |= (r & m) << sh
        return x.to_bytes(self.length, "little")

    def unpack(self, data: bytes | bytearray) -> list[int]:
        """Raw values of every signal (no range check: :meth:`first_out_of_range` does that)."""
        x = int.from_bytes(data, "little")
        out = []
        for sh, m, sb, full in zip(self._shift, self._mask, self._signbit, self._full):
            r = (x >> sh) & m
            if r & sb:
                r -= full
            out.append(r)
        return out

    def first_out_of_range(self, raws: Sequence[int]) -> int | None:
        """Index of the first raw value outside its range, or None."""
        for i, (r, lo, hi) in enumerate(zip(raws, self._lo, self._hi)):
            if not lo <= r <= hi:
                return i
        return None

    def unpack_checked(self, data: bytes | bytearray) -> list[int] | None:
        """:meth:`unpack`, or None if any raw value is outside its range."""
        x = int.from_bytes(data, "little")
        out = []
        for sh, m, sb, full, lo, hi in self._unpack_spec:
            r = (x >> sh) & m
            if r & sb:
                r -= full
            if not lo <= r <= hi:
                return None
            out.append(r)
        return out


def _attr(msg, name, default=None):
    a = msg.dbc.attributes.get(name) if msg.dbc is not None else None
    return default if a is None else a.value


def layout_from_message(msg) -> FrameLayout:
    """A :class:`FrameLayout` from a cantools ``Message``."""
    if msg.is_extended_frame:
        raise ValueError(f"message {msg.name}: extended (29-bit) ids are not used in this message set")
    cyc = msg.cycle_time
    brs = _attr(msg, "CANFD_BRS", "1")
    return FrameLayout(
        name=msg.name, frame_id=int(msg.frame_id), length=int(msg.length), is_fd=bool(msg.is_fd),
        brs=bool(msg.is_fd) and str(brs) in ("1", "True"),
        cycle_time_s=(cyc / 1000.0) if cyc else None, bus=str(_attr(msg, "MbBus", "motion")),
        senders=tuple(msg.senders), receivers=tuple(sorted({r for s in msg.signals for r in s.receivers})),
        signals=tuple(_signal_spec(s) for s in msg.signals), comment=msg.comment or "",
    )


@dataclass(frozen=True, eq=False)
class MessageSet:
    """All layouts of a DBC, by name and by id."""

    layouts: tuple[FrameLayout, ...]
    source: str

    def __post_init__(self) -> None:
        by_name = {m.name: m for m in self.layouts}
        by_id = {m.frame_id: m for m in self.layouts}
        if len(by_id) != len(self.layouts):
            raise ValueError("DBC: duplicate frame ids")
        object.__setattr__(self, "_by_name", by_name)
        object.__setattr__(self, "_by_id", by_id)

    def __getitem__(self, name: str) -> FrameLayout:
        return self._by_name[name]

    def by_id(self, frame_id: int) -> FrameLayout | None:
        return self._by_id.get(frame_id)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.layouts)


def load_database(path: str | Path | None = None):
    """The cantools database of ``path`` (default: the shipped DBC), loaded strictly."""
    import cantools

    return cantools.database.load_file(str(path or dbc_path()), strict=True)


def load_message_set(path: str | Path | None = None) -> MessageSet:
    """Compile a DBC (default: the shipped one) into a :class:`MessageSet`."""
    if path is None:
        return _shipped_message_set()
    db = load_database(path)
    return MessageSet(tuple(layout_from_message(m) for m in db.messages), str(path))


@lru_cache(maxsize=1)
def _shipped_message_set() -> MessageSet:
    db = load_database(None)
    return MessageSet(tuple(layout_from_message(m) for m in db.messages), str(dbc_path()))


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


@dataclass(frozen=True, eq=False)
class ValveCommand:
    """Bridge -> valve node, every tick: ``u`` (7) spool commands in [-1, 1] (+1 extends), ``mode``."""

    u: np.ndarray
    mode: ValveMode = ValveMode.ENABLE

    def __post_init__(self) -> None:
        u = _vec7("u", self.u)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"u must be finite, got {u.tolist()}")
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "mode", ValveMode(self.mode))


@dataclass(frozen=True, eq=False)
class Sensors:
    """Valve node -> bridge, every tick: all seven cylinders and the supply, SI.

    ``stroke_m`` (7) encoders (0.01 mm); ``p1_pa``/``p2_pa`` (7) absolute chamber pressures (20 Pa);
    ``p_supply_pa``; per cylinder flags ``p1_clipped``, ``p2_clipped``, ``saturated`` (command
    clipped), ``safe`` (valve in the safe state); ``cmd_echo`` = counter of the last valid command the
    node applied; ``node_state``; ``supply_low``; ``node_tick`` = the node's clock in ticks.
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


# ====================================================================== codec
class Codec:
    """Typed messages <-> payloads of the DBC's frames (SI at the API, raw units inside).

    ``encode(msg, counter) -> (frame_id, payload)``; ``decode_payload(layout, raws)`` builds the typed
    message of already unpacked raw values (used by :class:`FrameChecker`, which checks first).
    Encoding rejects any value outside its signal's range (:class:`OutOfRange`) and any NaN.
    """

    def __init__(self, message_set: MessageSet | None = None):
        ms = message_set or load_message_set()
        self.message_set = ms
        self.vc, self.sn, self.es = ms["ValveCommand"], ms["Sensors"], ms["EStop"]
        self.bh, self.nh = ms["BridgeHeartbeat"], ms["NodeHeartbeat"]
        vc, sn = self.vc, self.sn
        self._vc_u = [vc.index(f"VC_U{i}") for i in range(N_VALVES)]
        self._vc_scale = vc.spec("VC_U0").scale
        self._vc_mode = vc.index("VC_Mode")
        self._sn = {k: np.array([sn.index(f"SN_{k}{i}") for i in range(N_VALVES)])
                    for k in ("Pos", "P1_", "P2_", "P1Clip", "P2Clip", "Sat", "Safe")}
        self._sn_pos_scale = sn.spec("SN_Pos0").scale
        self._sn_p_scale = sn.spec("SN_P1_0").scale
        self._sn_ps_scale = sn.spec("SN_PSupply").scale
        self._sn_one = {k: sn.index(f"SN_{k}") for k in ("CmdEcho", "NodeState", "SupplyLow", "NodeTick", "PSupply")}
        # numeric signals in the order stroke (7), p1 (7), p2 (7), supply; then the 28 flags
        self._sn_num_idx = [*self._sn["Pos"].tolist(), *self._sn["P1_"].tolist(), *self._sn["P2_"].tolist(),
                            self._sn_one["PSupply"]]
        self._sn_num_scale = np.array([sn.signals[i].scale for i in self._sn_num_idx])
        self._sn_num_inv_scale = 1.0 / self._sn_num_scale
        self._sn_flag_idx = [*self._sn["P1Clip"].tolist(), *self._sn["P2Clip"].tolist(), *self._sn["Sat"].tolist(),
                             *self._sn["Safe"].tolist()]
        self._sn_all_idx = np.array(self._sn_num_idx + self._sn_flag_idx)
        self._nh_drop = [self.nh.index(n) for n in DROP_SIGNALS]
        for name in ("Pos", "P1_", "P2_"):  # one scale per group, checked (the vector path needs it)
            specs = [sn.spec(f"SN_{name}{i}") for i in range(N_VALVES)]
            if len({(s.scale, s.offset) for s in specs}) != 1 or specs[0].offset != 0.0:
                raise ValueError(f"Sensors: signals SN_{name}* must share one scale and zero offset")
        if any(vc.spec(f"VC_U{i}").offset != 0.0 for i in range(N_VALVES)):
            raise ValueError("ValveCommand: VC_U* must have zero offset")
        self._pos_lim = (sn.spec("SN_Pos0").raw_min, sn.spec("SN_Pos0").raw_max)
        self._p_lim = (sn.spec("SN_P1_0").raw_min, sn.spec("SN_P1_0").raw_max)
        self._ps_lim = (sn.spec("SN_PSupply").raw_min, sn.spec("SN_PSupply").raw_max)

    # ------------------------------------------------------------------ encode
    def _finish(self, layout: FrameLayout, raws: list[int]) -> tuple[int, bytes]:
        data = bytearray(layout.pack(raws))
        data[0] = frame_crc(layout.frame_id, data)
        return layout.frame_id, bytes(data)

    def encode(self, msg: Message, counter: int) -> tuple[int, bytes]:
        """(frame id, payload) of ``msg`` with rolling ``counter`` (0..255) and its CRC."""
        counter = int(counter)
        if not 0 <= counter <= 255:
            raise ValueError(f"counter must be in [0, 255], got {counter}")
        if isinstance(msg, ValveCommand):
            return self._encode_vc(msg, counter)
        if isinstance(msg, Sensors):
            return self._encode_sn(msg, counter)
        if isinstance(msg, EStop):
            return self._finish(self.es, [0, counter, int(bool(msg.active)), int(msg.reason)])
        if isinstance(msg, BridgeHeartbeat):
            return self._finish(self.bh, [0, counter, int(msg.state), int(bool(msg.fault)), int(msg.overruns)])
        if isinstance(msg, NodeHeartbeat):
            raws = [0] * len(self.nh.signals)
            raws[1] = counter
            raws[self.nh.index("NH_State")] = int(msg.state)
            raws[self.nh.index("NH_SupplyLow")] = int(bool(msg.supply_low))
            raws[self.nh.index("NH_NodeTick")] = int(msg.node_tick)
            for i, c in zip(self._nh_drop, msg.drops.as_list()):
                raws[i] = c
            return self._finish(self.nh, raws)
        raise TypeError(f"not a message of this set: {type(msg).__name__}")

    def _encode_vc(self, msg: ValveCommand, counter: int) -> tuple[int, bytes]:
        u = msg.u
        if np.any(np.abs(u) > 1.0):
            i = int(np.argmax(np.abs(u)))
            raise OutOfRange(f"ValveCommand.VC_U{i}: {float(u[i]):g} outside [-1, 1]")
        raws = [0] * len(self.vc.signals)
        raws[1] = counter
        raws[self._vc_mode] = int(msg.mode)
        for i, r in zip(self._vc_u, np.rint(u / self._vc_scale).astype(np.int64).tolist()):
            raws[i] = r
        return self._finish(self.vc, raws)

    def _encode_sn(self, msg: Sensors, counter: int) -> tuple[int, bytes]:
        sn = self.sn
        raws = [0] * len(sn.signals)
        raws[1] = counter
        o = self._sn_one
        raws[o["CmdEcho"]] = int(msg.cmd_echo)
        raws[o["NodeState"]] = int(msg.node_state)
        raws[o["SupplyLow"]] = int(bool(msg.supply_low))
        raws[o["NodeTick"]] = int(msg.node_tick)
        vals = np.concatenate((np.asarray(msg.stroke_m, dtype=float), np.asarray(msg.p1_pa, dtype=float),
                               np.asarray(msg.p2_pa, dtype=float), (float(msg.p_supply_pa),)))
        if vals.shape != (3 * N_VALVES + 1,) or not np.all(np.isfinite(vals)):
            raise OutOfRange(f"Sensors: stroke_m, p1_pa, p2_pa (7 each) and p_supply_pa must be finite, got "
                             f"{vals.tolist()}")
        for i, r in zip(self._sn_num_idx, np.rint(vals * self._sn_num_inv_scale).astype(np.int64).tolist()):
            raws[i] = r
        flags = np.concatenate((msg.p1_clipped, msg.p2_clipped, msg.saturated, msg.safe)).astype(bool)
        if flags.shape != (4 * N_VALVES,):
            raise ValueError(f"Sensors: the four flag vectors must have {N_VALVES} entries each")
        for i, b in zip(self._sn_flag_idx, flags.tolist()):
            raws[i] = int(b)
        return self._finish(sn, raws)

    def sensors_from_si(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                        cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int) -> Sensors:
        """A :class:`Sensors` whose values are clamped into the frame's ranges, the clamped pressures
        flagged as clipped (what a sensor node does with a reading its frame cannot carry)."""
        stroke = np.clip(np.asarray(stroke_m, dtype=float), self._pos_lim[0] * self._sn_pos_scale,
                         self._pos_lim[1] * self._sn_pos_scale)
        plo, phi = self._p_lim[0] * self._sn_p_scale, self._p_lim[1] * self._sn_p_scale
        p1 = np.asarray(p1_pa, dtype=float)
        p2 = np.asarray(p2_pa, dtype=float)
        c1 = np.asarray(p1_clipped, dtype=bool) | (p1 < plo) | (p1 > phi)
        c2 = np.asarray(p2_clipped, dtype=bool) | (p2 < plo) | (p2 > phi)
        ps = float(np.clip(p_supply_pa, self._ps_lim[0] * self._sn_ps_scale, self._ps_lim[1] * self._sn_ps_scale))
        return Sensors(stroke, np.clip(p1, plo, phi), np.clip(p2, plo, phi), ps, c1, c2,
                       np.asarray(saturated, dtype=bool), np.asarray(safe, dtype=bool), int(cmd_echo) & 0xFF,
                       NodeState(node_state), bool(supply_low), int(node_tick) & 0xFFFFFFFF)

    # ------------------------------------------------------------------ decode
    def decode_raws(self, layout: FrameLayout, raws: list[int]) -> Message:
        """The typed message of checked raw values of ``layout``."""
        if layout is self.sn:
            a = np.asarray(raws, dtype=np.int64)[self._sn_all_idx]
            num = a[:3 * N_VALVES + 1] * self._sn_num_scale
            f = a[3 * N_VALVES + 1:] != 0
            n = N_VALVES
            o = self._sn_one
            return Sensors(
                stroke_m=num[:n], p1_pa=num[n:2 * n], p2_pa=num[2 * n:3 * n], p_supply_pa=float(num[3 * n]),
                p1_clipped=f[:n], p2_clipped=f[n:2 * n], saturated=f[2 * n:3 * n], safe=f[3 * n:],
                cmd_echo=int(raws[o["CmdEcho"]]), node_state=NodeState(int(raws[o["NodeState"]])),
                supply_low=bool(raws[o["SupplyLow"]]), node_tick=int(raws[o["NodeTick"]]),
            )
        if layout is self.vc:
            u = np.array([raws[i] for i in self._vc_u], dtype=float) * self._vc_scale
            return ValveCommand(u, ValveMode(raws[self._vc_mode]))
        if layout is self.es:
            return EStop(bool(raws[2]), EStopReason(raws[3]))
        if layout is self.bh:
            return BridgeHeartbeat(SupervisorCode(raws[2]), bool(raws[3]), raws[4])
        if layout is self.nh:
            return NodeHeartbeat(NodeState(raws[self.nh.index("NH_State")]), bool(raws[self.nh.index("NH_SupplyLow")]),
                                 raws[self.nh.index("NH_NodeTick")],
                                 DropCounts.from_list([raws[i] for i in self._nh_drop]))
        raise KeyError(f"no typed message for {layout.name}")

    def decode(self, frame_id: int, data: bytes) -> Message:
        """Decode one payload, checking length, CRC and ranges (raises ValueError): for tools and
        tests. Receivers use :class:`FrameChecker`, which also checks the counter and counts drops."""
        layout = self.message_set.by_id(frame_id)
        if layout is None:
            raise ValueError(f"unknown frame id 0x{frame_id:03X}")
        if len(data) != layout.length:
            raise ValueError(f"{layout.name}: length {len(data)} bytes, expected {layout.length}")
        if frame_crc(frame_id, data) != data[0]:
            raise ValueError(f"{layout.name}: bad CRC")
        raws = layout.unpack(data)
        bad = layout.first_out_of_range(raws)
        if bad is not None:
            s = layout.signals[bad]
            raise OutOfRange(f"{layout.name}.{s.name}: raw {raws[bad]} outside [{s.raw_min}, {s.raw_max}]")
        return self.decode_raws(layout, raws)


# ====================================================================== receiving: counters and checks
@dataclass(frozen=True, eq=False)
class Accepted:
    """A frame that passed every check: its message, counter, frames lost before it, its id."""

    message: Message
    counter: int
    lost: int
    frame_id: int
    name: str


class FrameChecker:
    """Checks received frames and drops the bad ones, counting a reason for each (:class:`DropReason`).

    ``accept`` names the messages this side receives (others are UNKNOWN_ID). ``check(frame_id, data,
    t_s, is_fd=True, is_extended=False, is_remote=False, is_error=False)`` returns an
    :class:`Accepted` or None. Per id, the counter must advance: equal to the last accepted =
    REPEATED; 128..255 behind = STALE (both dropped); a jump of d > 1 counts d - 1 LOST frames and keeps
    the frame. ``timeouts_s`` maps message names to stream timeouts: :meth:`poll_timeouts` counts a
    TIMEOUTS event when a stream goes silent and resynchronises its counter (the next frame is
    accepted whatever its counter, as after a restart of the sender).
    """

    STALE_WINDOW = 128

    def __init__(self, codec: Codec, accept: Iterable[str], timeouts_s: Mapping[str, float] | None = None):
        self.codec = codec
        ms = codec.message_set
        self._accept = {ms[n].frame_id: ms[n] for n in accept}
        self._known = {m.frame_id for m in ms.layouts}
        self.timeouts_s = {ms[n].frame_id: float(t) for n, t in (timeouts_s or {}).items()}
        for n, t in (timeouts_s or {}).items():
            if not (t > 0 and math.isfinite(t)):
                raise ValueError(f"timeout of {n} must be positive, got {t!r}")
        self._counts = [0] * len(DropReason)
        self._last_counter: dict[int, int | None] = {fid: None for fid in self._accept}
        self._last_t: dict[int, float | None] = {fid: None for fid in self._accept}
        self._timed_out: dict[int, bool] = {fid: False for fid in self._accept}
        self.accepted = 0

    # -------------------------------------------------------------- counts
    def _drop(self, reason: DropReason, n: int = 1) -> None:
        self._counts[reason] += n

    @property
    def drops(self) -> DropCounts:
        return DropCounts.from_list(self._counts)

    def last_time(self, name: str) -> float | None:
        """When the last valid frame of ``name`` was accepted (the caller's clock), or None."""
        return self._last_t[self.codec.message_set[name].frame_id]

    def age_s(self, name: str, t_s: float) -> float:
        """Time since the last valid frame of ``name`` (inf if none yet)."""
        last = self.last_time(name)
        return math.inf if last is None else t_s - last

    def resync(self, name: str) -> None:
        """Forget the last counter of ``name``: its next valid frame is accepted whatever its counter."""
        self._last_counter[self.codec.message_set[name].frame_id] = None

    def poll_timeouts(self, t_s: float) -> list[str]:
        """Names of supervised streams that went silent now (each counted once per silence)."""
        out = []
        for fid, tmo in self.timeouts_s.items():
            last = self._last_t[fid]
            if last is not None and not self._timed_out[fid] and t_s - last > tmo:
                self._timed_out[fid] = True
                self._last_counter[fid] = None
                self._drop(DropReason.TIMEOUTS)
                out.append(self._accept[fid].name)
        return out

    # -------------------------------------------------------------- the check
    def check(self, frame_id: int, data: bytes | bytearray, t_s: float, is_fd: bool = True,
              is_extended: bool = False, is_remote: bool = False, is_error: bool = False) -> Accepted | None:
        if is_error or is_remote or is_extended:
            self._drop(DropReason.BAD_FORMAT)
            return None
        layout = self._accept.get(frame_id)
        if layout is None:
            self._drop(DropReason.UNKNOWN_ID)
            return None
        if len(data) != layout.length or bool(is_fd) != layout.is_fd:
            self._drop(DropReason.BAD_FORMAT)
            return None
        if frame_crc(frame_id, data) != data[0]:
            self._drop(DropReason.BAD_CRC)
            return None
        c = data[1]
        last = self._last_counter[frame_id]
        lost = 0
        if last is not None:
            d = (c - last) & 0xFF
            if d == 0:
                self._drop(DropReason.REPEATED)
                return None
            if d >= self.STALE_WINDOW:
                self._drop(DropReason.STALE)
                return None
            lost = d - 1
        raws = layout.unpack_checked(data)
        if raws is None:
            self._drop(DropReason.OUT_OF_RANGE)
            return None
        msg = self.codec.decode_raws(layout, raws)
        if lost:
            self._drop(DropReason.LOST, lost)
        self._last_counter[frame_id] = c
        self._last_t[frame_id] = t_s
        self._timed_out[frame_id] = False
        self.accepted += 1
        return Accepted(msg, c, lost, frame_id, layout.name)


__all__ = [
    "N_VALVES", "crc8h2f", "frame_crc", "dbc_path", "SignalSpec", "OutOfRange", "FrameLayout", "layout_from_message",
    "MessageSet", "load_database", "load_message_set", "ValveMode", "NodeState", "SupervisorCode", "EStopReason",
    "ValveCommand", "Sensors", "EStop", "BridgeHeartbeat", "DropReason", "DROP_SIGNALS", "DropCounts",
    "NodeHeartbeat", "Codec", "Accepted", "FrameChecker",
]
