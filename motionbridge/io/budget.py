"""Bus load from the DBC at the control rate: frames per tick, worst-case bits per frame, load per bus.

Worst-case frame lengths (bit stuffing at its worst, one stuff bit per 4 bits after the first 5):

* Classic CAN, base format (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability
  analysis: refuted, revisited and revised", Real-Time Systems 35, 2007, eq. 4):
  ``g + 8n + 13 + floor((g + 8n - 1) / 4)`` bits, g = 34 (11-bit id) or 54 (29-bit id): 135 bits for
  8 bytes. The 13 are CRC delimiter, ACK slot and delimiter, EOF (7) and intermission (3).
* CAN FD (ISO 11898-1:2015), base format. Arbitration (nominal) phase: SOF, 11-bit id, RRS, IDE,
  FDF, res, BRS = 17 bits (29-bit id: 36), with their dynamic stuff bits; at the end, CRC delimiter,
  ACK slot, ACK delimiter, EOF (7), intermission (3) = 13 bits. Data phase (at the data bit rate
  when BRS is set): ESI, DLC (4), the data (8n), their dynamic stuff bits, the stuff count (4: 3
  Gray-coded bits and parity), the CRC (17 bits up to 16 data bytes, 21 above) and the fixed stuff bits
  of the CRC field (one before the stuff count and one after every 4 bits of stuff count + CRC:
  ``ceil((4 + L_crc) / 4)``, 6 or 7). Dynamic stuffing covers SOF to the end of the data, at most
  ``floor((N - 1) / 4)`` for N bits; the bound here puts as many of them as fit (``floor((17 - 1) / 4)
  = 4``) in the slower arbitration phase and the rest in the data phase, and counts BRS and the CRC
  delimiter (whose sample points switch the rate) entirely at the nominal rate: an upper bound.

The load of a bus is the busy time of every frame per control tick divided by the tick. Messages
whose DBC cycle time (``GenMsgCycleTime``) is 0 are sent on events: the budget counts them in every
tick (the e-stop is repeated every tick while asserted). docs/can.md shows the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from motionbridge.io.buses import BusConfig
from motionbridge.io.messages import MessageSet, load_message_set

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class FrameBits:
    """Worst-case length of one frame: bits at the nominal rate, bits at the data rate, stuff bits."""

    nominal_bits: int
    data_bits: int
    stuff_bits: int  # dynamic + fixed stuff bits included in the two counts above

    @property
    def total_bits(self) -> int:
        return self.nominal_bits + self.data_bits

    def time_s(self, bitrate: float, data_bitrate: float) -> float:
        return self.nominal_bits / bitrate + self.data_bits / data_bitrate


def max_stuff_bits(n_bits: int) -> int:
    """Most stuff bits a stuffed region of ``n_bits`` can need: ``floor((n - 1) / 4)``."""
    return max(0, (n_bits - 1) // 4)


def classic_frame_bits(n_bytes: int, extended: bool = False) -> FrameBits:
    """Worst case of a classic CAN data frame (Davis et al. 2007); all at the nominal rate."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0 to 8 bytes, got {n_bytes}")
    g = 54 if extended else 34
    stuff = max_stuff_bits(g + 8 * n_bytes)
    return FrameBits(g + 8 * n_bytes + 13 + stuff, 0, stuff)


def fd_crc_bits(n_bytes: int) -> int:
    """CRC length of a CAN FD frame: 17 up to 16 data bytes, 21 above (ISO 11898-1:2015)."""
    return 17 if n_bytes <= 16 else 21


def fd_frame_bits(n_bytes: int, brs: bool = True, extended: bool = False) -> FrameBits:
    """Worst case of a CAN FD data frame (see the module docstring); ``brs=False``: all nominal."""
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"a CAN FD frame carries one of {FD_LENGTHS} bytes, got {n_bytes}")
    arb = 36 if extended else 17  # SOF .. BRS
    tail = 13  # CRC delimiter, ACK slot, ACK delimiter, EOF, IFS
    dyn_data = 5 + 8 * n_bytes  # ESI, DLC, data
    stuff_total = max_stuff_bits(arb + dyn_data)
    stuff_arb = min(max_stuff_bits(arb), stuff_total)
    stuff_data = stuff_total - stuff_arb
    crc = fd_crc_bits(n_bytes)
    fixed = math.ceil((4 + crc) / 4)
    nominal = arb + stuff_arb + tail
    data = dyn_data + stuff_data + 4 + crc + fixed
    if not brs:
        return FrameBits(nominal + data, 0, stuff_total + fixed)
    return FrameBits(nominal, data, stuff_total + fixed)


@dataclass(frozen=True)
class MessageLoad:
    """One message's share of a bus in one control tick."""

    name: str
    frame_id: int
    bytes: int
    fd: bool
    brs: bool
    event: bool  # sent on events: counted every tick
    per_tick: float
    nominal_bits: int
    data_bits: int
    frame_us: float
    us_per_tick: float

    def as_dict(self) -> dict:
        return {"message": self.name, "id": f"0x{self.frame_id:03X}", "bytes": self.bytes,
                "format": ("FD+BRS" if self.brs else "FD") if self.fd else "classic",
                "per_tick": self.per_tick, "event": self.event, "nominal_bits": self.nominal_bits,
                "data_bits": self.data_bits, "frame_us": round(self.frame_us, 2),
                "us_per_tick": round(self.us_per_tick, 2)}


@dataclass(frozen=True)
class BusLoad:
    """A bus's load: frames per tick, busy time per tick, load in percent, against the limit."""

    bus: str
    bitrate: int
    data_bitrate: int
    tick_s: float
    messages: tuple[MessageLoad, ...]
    frames_per_tick: float
    busy_us_per_tick: float
    load_percent: float
    limit_percent: float

    @property
    def ok(self) -> bool:
        return self.load_percent <= self.limit_percent


@dataclass(frozen=True)
class Budget:
    """The budget of every bus of a message set, and the classic-CAN alternatives for comparison."""

    buses: tuple[BusLoad, ...]
    tick_s: float
    alternatives: tuple["Alternative", ...]

    @property
    def ok(self) -> bool:
        return all(b.ok for b in self.buses)


def message_loads(ms: MessageSet, cfg: BusConfig, tick_s: float) -> dict[str, list[MessageLoad]]:
    out: dict[str, list[MessageLoad]] = {}
    for m in ms.layouts:
        if m.is_fd:
            fb = fd_frame_bits(m.length, m.brs)
        else:
            fb = classic_frame_bits(m.length)
        event = m.cycle_time_s is None
        per_tick = 1.0 if event else tick_s / m.cycle_time_s
        frame_s = fb.time_s(cfg.bitrate, cfg.data_bitrate)
        out.setdefault(m.bus, []).append(MessageLoad(
            m.name, m.frame_id, m.length, m.is_fd, m.brs, event, per_tick, fb.nominal_bits, fb.data_bits,
            frame_s * 1e6, frame_s * per_tick * 1e6))
    return out


def bus_budget(ms: MessageSet | None = None, cfg: BusConfig | None = None, tick_s: float = 1e-3) -> Budget:
    """The load of every bus (DBC attribute ``MbBus``) at one control tick of ``tick_s``."""
    if not (tick_s > 0 and math.isfinite(tick_s)):
        raise ValueError(f"tick_s must be positive, got {tick_s!r}")
    ms = ms or load_message_set()
    cfg = cfg or BusConfig()
    buses = []
    for bus, loads in message_loads(ms, cfg, tick_s).items():
        busy = sum(x.us_per_tick for x in loads)
        buses.append(BusLoad(bus, cfg.bitrate, cfg.data_bitrate, tick_s, tuple(loads),
                             sum(x.per_tick for x in loads), busy, 100.0 * busy * 1e-6 / tick_s, cfg.max_load_percent))
    return Budget(tuple(buses), tick_s, classic_alternatives(tick_s, cfg.max_load_percent))


# ====================================================================== classic CAN, for comparison
@dataclass(frozen=True)
class Alternative:
    """A message layout on classic CAN at 1 Mbit/s that is not used, with its load (why FD is)."""

    name: str
    frames_per_tick: int
    bytes_per_frame: tuple[int, ...]
    busy_us_per_tick: float
    load_percent: float
    fits: bool
    note: str


def classic_alternatives(tick_s: float = 1e-3, limit_percent: float = 70.0, bitrate: int = 1_000_000,
                         ) -> tuple[Alternative, ...]:
    """Two classic-CAN layouts of the same data at ``bitrate``, per control tick.

    Per cylinder the sensors are 20 + 16 + 16 + 4 = 56 bits, so with an 8-bit counter and CRC (72 bits)
    one cylinder does not fit an 8-byte frame; without them it just does.
    """

    def alt(name, sizes, note):
        us = sum(classic_frame_bits(n).total_bits for n in sizes) / bitrate * 1e6
        load = 100.0 * us * 1e-6 / tick_s
        return Alternative(name, len(sizes), tuple(sizes), us, load, load <= limit_percent, note)

    # one frame per cylinder each way, no counter/CRC in the sensor frames (they would not fit)
    a = alt("classic: one frame per cylinder each way", [8] * 7 + [4] * 7 + [4, 8],
            "7 sensor frames (8 B, no room for counter+CRC), 7 command frames (u16 + counter + CRC = 4 B), "
            "supply (4 B), e-stop (8 B); heartbeats (0.2 frames per tick) left out")
    # the tightest packing with counter+CRC in every frame: 6 data bytes per 8-byte frame
    b = alt("classic: packed, counter+CRC in every frame", [8] * 3 + [8] * 9 + [8],
            "commands 7 x 16 bit = 14 B in 3 frames of 6 B; sensors 7 x 56 bit = 49 B and supply 2 B in 9 "
            "frames of 6 B; e-stop; heartbeats left out")
    return a, b


__all__ = ["FD_LENGTHS", "FrameBits", "max_stuff_bits", "classic_frame_bits", "fd_crc_bits", "fd_frame_bits",
           "MessageLoad", "BusLoad", "Budget", "message_loads", "bus_budget", "Alternative", "classic_alternatives"]
