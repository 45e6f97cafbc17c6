"""The DBC's frames: layouts read from ``motionbridge/io/motionbridge.dbc`` with cantools, and the one
packer/unpacker of their signals.

The DBC file is the single source of truth: ids, lengths, every signal's start bit, width, sign, scale,
offset and range are read from it (:func:`load_message_set`). Signals are little-endian (Intel) bit
fields: bit ``b`` of the frame is bit ``b % 8`` of byte ``b // 8``, a signal of ``n`` bits starting at
bit ``s`` holds its raw value's bits 0..n-1 at frame bits s..s+n-1, signed ones in two's complement
(Vector's DBC format; cantools' ``encode``/``decode`` are the tests' oracle). The packer and unpacker
are compiled (numba: the 1 kHz loops pack or unpack a 64-byte frame of 63 signals every tick) and take
the layout's arrays (:class:`LayoutArrays`) as plain arguments; under ``NUMBA_DISABLE_JIT=1`` they run
as Python.

Every frame carries, in the same place (the load checks it): byte 0 a CRC-8 (:mod:`motionbridge.io.crc`),
byte 1 a rolling counter, +1 per frame of that id, modulo 256.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
from numba import njit

from motionbridge.io.crc import frame_crc

DBC_RESOURCE = "motionbridge.dbc"
MAX_SIGNAL_BITS = 62  # (a raw value and its bit mask fit an int64)


def dbc_path() -> Path:
    """Path of the shipped DBC file."""
    return Path(str(resources.files("motionbridge.io") / DBC_RESOURCE))


class OutOfRange(ValueError):
    """A value outside its signal's range (at encode: the caller's mistake; at decode: a bad frame)."""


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
    if n > MAX_SIGNAL_BITS:
        raise ValueError(f"signal {sig.name}: {n} bits, at most {MAX_SIGNAL_BITS} are supported")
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


class LayoutArrays(NamedTuple):
    """A frame's signals as arrays in signal order, the packer's and unpacker's arguments."""

    start_bit: np.ndarray  # int64
    length_bits: np.ndarray  # int64
    signed: np.ndarray  # bool: two's complement
    raw_min: np.ndarray  # int64
    raw_max: np.ndarray  # int64


# ---------------------------------------------------------------------- the packer and unpacker
@njit(cache=True)
def pack_signals(raws, start_bit, length_bits, raw_min, raw_max, out):
    """Write the raw values ``raws`` (signal order) into the frame ``out`` (zeroed first) as
    little-endian bit fields. Returns -1, or the index of the first raw value outside its range
    (``out`` is then untouched)."""
    for i in range(len(raws)):
        if raws[i] < raw_min[i] or raws[i] > raw_max[i]:
            return i
    for j in range(len(out)):
        out[j] = 0
    for i in range(len(raws)):
        bit = start_bit[i]
        left = length_bits[i]
        r = raws[i] & ((1 << left) - 1)  # (a negative value: its two's complement)
        while left > 0:  # the signal's bits, byte by byte
            offset = bit & 7
            take = min(8 - offset, left)
            out[bit >> 3] |= (r & ((1 << take) - 1)) << offset
            r >>= take
            bit += take
            left -= take
    return -1


@njit(cache=True)
def unpack_signals(data, start_bit, length_bits, signed, raw_min, raw_max, raws):
    """Read every signal's raw value of the frame ``data`` into ``raws`` (signed ones sign-extended).
    Returns -1, or the index of the first raw value outside its range."""
    first_bad = -1
    for i in range(len(raws)):
        bit = start_bit[i]
        n = length_bits[i]
        r = 0
        got = 0
        while got < n:
            offset = bit & 7
            take = min(8 - offset, n - got)
            r |= ((data[bit >> 3] >> offset) & ((1 << take) - 1)) << got
            bit += take
            got += take
        if signed[i] and (r >> (n - 1)) & 1:
            r -= 1 << n
        raws[i] = r
        if first_bad < 0 and (r < raw_min[i] or r > raw_max[i]):
            first_bad = i
    return first_bad


@njit(cache=True)
def pack_frame(frame_id, raws, start_bit, length_bits, raw_min, raw_max, out):
    """:func:`pack_signals`, then the frame's CRC into byte 0 (the CRC signal's raw value is ignored)."""
    bad = pack_signals(raws, start_bit, length_bits, raw_min, raw_max, out)
    if bad < 0:
        out[0] = frame_crc(frame_id, out)
    return bad


READ_OK = -1
READ_BAD_CRC = -2


@njit(cache=True)
def read_frame(frame_id, data, start_bit, length_bits, signed, raw_min, raw_max, raws):
    """Check the CRC of a frame of the right length, then :func:`unpack_signals`. Returns READ_BAD_CRC
    (nothing unpacked), READ_OK, or the index of the first raw value outside its range."""
    if frame_crc(frame_id, data) != data[0]:
        return READ_BAD_CRC
    return unpack_signals(data, start_bit, length_bits, signed, raw_min, raw_max, raws)


# ---------------------------------------------------------------------- layouts
@dataclass(frozen=True, eq=False)
class FrameLayout:
    """One message of the DBC: id, length, FD flags, cycle time and its signals.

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

    def __post_init__(self) -> None:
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

    @cached_property
    def arrays(self) -> LayoutArrays:
        s = self.signals
        return LayoutArrays(np.array([x.start_bit for x in s], dtype=np.int64),
                            np.array([x.length_bits for x in s], dtype=np.int64),
                            np.array([x.signed for x in s], dtype=np.bool_),
                            np.array([x.raw_min for x in s], dtype=np.int64),
                            np.array([x.raw_max for x in s], dtype=np.int64))

    @cached_property
    def _index(self) -> dict[str, int]:
        return {s.name: i for i, s in enumerate(self.signals)}

    def index(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> SignalSpec:
        return self.signals[self._index[name]]

    def out_of_range(self, i: int, raw) -> OutOfRange:
        """The error naming signal ``i`` and its raw value ``raw``."""
        s = self.signals[i]
        return OutOfRange(f"{self.name}.{s.name}: raw value {raw} (physical {raw * s.scale + s.offset:g} {s.unit}) "
                          f"outside [{s.minimum:g}, {s.maximum:g}]")

    def raw_array(self, raws: Sequence[int]) -> np.ndarray:
        """``raws`` as int64 (one per signal); a value beyond int64 is :class:`OutOfRange`."""
        if len(raws) != len(self.signals):
            raise ValueError(f"{self.name}: {len(raws)} raw values for {len(self.signals)} signals")
        try:
            return np.array(raws, dtype=np.int64)
        except OverflowError:
            i = next(k for k, r in enumerate(raws) if not -2**63 <= int(r) < 2**63)
            raise self.out_of_range(i, raws[i]) from None

    def pack(self, raws: Sequence[int]) -> bytes:
        """Payload from raw values in signal order; raises :class:`OutOfRange` naming the signal."""
        a = self.raw_array(raws)
        out = bytearray(self.length)
        lay = self.arrays
        bad = pack_signals(a, lay.start_bit, lay.length_bits, lay.raw_min, lay.raw_max, out)
        if bad >= 0:
            raise self.out_of_range(bad, int(a[bad]))
        return bytes(out)

    def unpack(self, data: bytes | bytearray) -> list[int]:
        """Raw values of every signal (no range check: :meth:`first_out_of_range` does that)."""
        if len(data) != self.length:
            raise ValueError(f"{self.name}: length {len(data)} bytes, expected {self.length}")
        raws = np.empty(len(self.signals), dtype=np.int64)
        unpack_signals(bytes(data), *self.arrays, raws)
        return raws.tolist()

    def first_out_of_range(self, raws: Sequence[int]) -> int | None:
        """Index of the first raw value outside its range, or None."""
        for i, (r, s) in enumerate(zip(raws, self.signals)):
            if not s.raw_min <= r <= s.raw_max:
                return i
        return None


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
        if len({m.frame_id for m in self.layouts}) != len(self.layouts):
            raise ValueError("DBC: duplicate frame ids")

    @cached_property
    def _by_name(self) -> dict[str, FrameLayout]:
        return {m.name: m for m in self.layouts}

    @cached_property
    def _by_id(self) -> dict[int, FrameLayout]:
        return {m.frame_id: m for m in self.layouts}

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


__all__ = ["DBC_RESOURCE", "MAX_SIGNAL_BITS", "dbc_path", "OutOfRange", "SignalSpec", "LayoutArrays", "pack_signals",
           "unpack_signals", "pack_frame", "READ_OK", "READ_BAD_CRC", "read_frame", "FrameLayout",
           "layout_from_message", "MessageSet", "load_database", "load_message_set"]
