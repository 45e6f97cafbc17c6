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
from dataclasses import dataclass, field, fields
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


# ====================================================================== compiled fast path (numba)
# The codec's per-tick work (pack/unpack of every signal, the CRC, the SI conversion of the two
# per-tick messages) on flat int64 layouts built from the DBC at load (``FrameLayout._np``). The
# pure-Python packer and codec are the reference; tests/test_can_fastpath.py checks the two against
# each other (and cantools) frame by frame. On any failure the fast path returns a status and the
# caller runs the reference, which raises the reference's error.
from numba import njit  # noqa: E402

from motionbridge._jit import NO_NRT  # noqa: E402

_CRC_TABLE_NP = np.array(_CRC_TABLE, dtype=np.int64)  # a compile-time constant of the kernels
_FAST_OK, _FAST_BAD_CRC, _FAST_OUT_OF_RANGE, _FAST_REJECTED = 0, 1, 2, 3
# rows of FrameLayout._np, the compiled layout (one column per signal, in signal order)
_L_START, _L_WIDTH, _L_SIGNBIT, _L_LO, _L_HI = 0, 1, 2, 3, 4


@njit(cache=True)
def _k_frame_crc(frame_id, data):
    """frame_crc: CRC8H2F over the id (2 bytes, little-endian) and data[1:]."""
    table = _CRC_TABLE_NP
    crc = table[CRC8H2F_INIT ^ (frame_id & 0xFF)]
    crc = table[crc ^ ((frame_id >> 8) & 0xFF)]
    for i in range(1, len(data)):
        crc = table[crc ^ data[i]]
    return crc ^ CRC8H2F_XOROUT


@njit(cache=True)
def _k_pack(raws, lay, frame_id, out):
    """FrameLayout.pack plus the CRC into byte 0 (Codec._finish) into ``out``; returns -1, or the index
    of the first raw value outside its range (``out`` is then not a frame)."""
    n = raws.shape[0]
    for i in range(n):
        if raws[i] < lay[_L_LO, i] or raws[i] > lay[_L_HI, i]:
            return i
    for b in range(len(out)):
        out[b] = 0
    for i in range(n):
        w = lay[_L_WIDTH, i]
        r = raws[i] & ((np.int64(1) << w) - 1)  # two's complement of signed values, as (r & mask)
        bit = lay[_L_START, i]
        while w > 0:
            off = bit & 7
            take = min(8 - off, w)
            out[bit >> 3] |= (r & ((np.int64(1) << take) - 1)) << off
            r >>= take
            bit += take
            w -= take
    out[0] = _k_frame_crc(frame_id, out)
    return -1


@njit(cache=True)
def _k_decode(data, frame_id, lay, gidx, gscale, raws, num, flags):
    """Check the CRC (_FAST_BAD_CRC: nothing unpacked), unpack every signal into ``raws`` (sign-extended,
    FrameLayout.unpack) and check its range (_FAST_OUT_OF_RANGE); then the typed gather of
    Codec.decode_raws: ``num[k] = raws[gidx[k]] * gscale[k]`` for the numeric signals, then
    ``flags[k] = raws[gidx[len(num) + k]] != 0``."""
    if _k_frame_crc(frame_id, data) != data[0]:
        return _FAST_BAD_CRC
    status = _FAST_OK
    for i in range(raws.shape[0]):
        w = lay[_L_WIDTH, i]
        bit = lay[_L_START, i]
        r = np.int64(0)
        got = 0
        while got < w:
            off = bit & 7
            take = min(8 - off, w - got)
            r |= ((np.int64(data[bit >> 3]) >> off) & ((np.int64(1) << take) - 1)) << got
            bit += take
            got += take
        sb = lay[_L_SIGNBIT, i]
        if sb != 0 and (r & sb) != 0:
            r -= sb << 1
        raws[i] = r
        if r < lay[_L_LO, i] or r > lay[_L_HI, i]:
            status = _FAST_OUT_OF_RANGE
    if status != _FAST_OK:
        return status
    nn = num.shape[0]
    for k in range(nn):
        num[k] = np.float64(raws[gidx[k]]) * gscale[k]
    for k in range(flags.shape[0]):
        flags[k] = raws[gidx[nn + k]] != 0
    return _FAST_OK


@njit(cache=True)
def _k_encode(raws, vals, flags, gidx, gscale, divide, v_abs_max, lay, frame_id, out):
    """The typed encoders' numeric part and the packer: ``raws`` holds the fixed signals (counter,
    mode ...); ``raws[gidx[k]] = rint(vals[k] / gscale[k])`` (``divide``: Codec._encode_vc's operation)
    or ``rint(vals[k] * gscale[k])`` (the inverse scale: _encode_sn's), then the flags as 0/1 at
    ``gidx[len(vals) + k]``. A value non-finite, beyond ``v_abs_max`` or outside its raw range:
    _FAST_REJECTED (the caller runs the reference, which raises)."""
    nv = vals.shape[0]
    for k in range(nv):
        v = vals[k]
        if not np.isfinite(v) or abs(v) > v_abs_max:
            return _FAST_REJECTED
        x = np.rint(v / gscale[k]) if divide else np.rint(v * gscale[k])
        i = gidx[k]
        if x < lay[_L_LO, i] or x > lay[_L_HI, i]:
            return _FAST_REJECTED
        raws[i] = np.int64(x)
    for k in range(flags.shape[0]):
        raws[gidx[nv + k]] = 1 if flags[k] else 0
    if _k_pack(raws, lay, frame_id, out) >= 0:
        return _FAST_REJECTED
    return _FAST_OK


@njit(cache=True)
def _k_encode_vc(u, counter, mode, mode_idx, isolate, iso_idx, iso_reset, reset_idx, gidx, gscale, lay, frame_id,
                 out):
    """Codec._encode_vc (|u| <= 1, ``rint(u / scale)``; the isolation mask and its reset bit) and the
    packer, for the bridge's per-tick frame."""
    raws = np.zeros(lay.shape[1], dtype=np.int64)
    raws[1] = counter
    raws[mode_idx] = mode
    raws[iso_idx] = isolate
    raws[reset_idx] = iso_reset
    return _k_encode(raws, u, np.zeros(0, dtype=np.bool_), gidx, gscale, True, 1.0, lay, frame_id, out)


@njit(cache=True)
def _k_encode_sensors(stroke, p1, p2, ps, p1c, p2c, sat, safe, iso, bounds, counter, cmd_echo, state, supply_low,
                      node_tick, ints_idx, gidx, inv_scale, lay, frame_id, out):
    """Codec.encode(Codec.sensors_from_si(...)) in one pass: clip the strokes, pressures and supply into
    the frame's ranges (``bounds`` = stroke lo, hi, pressure lo, hi, supply lo, hi, as np.clip: an
    infinite value clips, NaN is _FAST_REJECTED as the reference rejects it), flag the clipped
    pressures, put the integer signals (counter, cmd_echo, state, supply_low, node_tick) at ``ints_idx``,
    then _encode_sn's numeric part
    (``rint(value * 1/scale)``) and the packer."""
    n = stroke.shape[0]
    vals = np.empty(3 * n + 1)
    fl = np.empty(5 * n, dtype=np.bool_)
    s_lo, s_hi, p_lo, p_hi, ps_lo, ps_hi = bounds[0], bounds[1], bounds[2], bounds[3], bounds[4], bounds[5]
    for i in range(n):
        a, b, c = stroke[i], p1[i], p2[i]
        if np.isnan(a) or np.isnan(b) or np.isnan(c):
            return _FAST_REJECTED
        vals[i] = min(max(a, s_lo), s_hi)
        vals[n + i] = min(max(b, p_lo), p_hi)
        vals[2 * n + i] = min(max(c, p_lo), p_hi)
        fl[i] = p1c[i] or b < p_lo or b > p_hi
        fl[n + i] = p2c[i] or c < p_lo or c > p_hi
        fl[2 * n + i] = sat[i]
        fl[3 * n + i] = safe[i]
        fl[4 * n + i] = iso[i]
    if np.isnan(ps):
        return _FAST_REJECTED
    vals[3 * n] = min(max(ps, ps_lo), ps_hi)
    raws = np.zeros(lay.shape[1], dtype=np.int64)
    raws[ints_idx[0]] = counter
    raws[ints_idx[1]] = cmd_echo
    raws[ints_idx[2]] = state
    raws[ints_idx[3]] = supply_low
    raws[ints_idx[4]] = node_tick
    return _k_encode(raws, vals, fl, gidx, inv_scale, False, np.inf, lay, frame_id, out)


# ---------------------------------------------------------------------- the per-tick kernels (one table each)
# A numba call costs ~50-80 ns per array argument (unboxing), more than the work of a frame: the per-tick
# kernels below take ONE int64 table (float values stored as their bits, read through ``.view(np.float64)``)
# holding the layout, gather indices, scales and a scratch block, and work on the frame as little-endian
# 64-bit words (a signal is one or two shifts, not a loop over its bytes) with a CRC sliced by 8 (eight
# independent table reads per word). They compute what the kernels above compute, the same arithmetic in the
# same order (tests/test_can_fastpath.py holds them to those kernels and the reference, frame by frame).
from numba import types as _nt  # noqa: E402


def _crc8_slices(table) -> np.ndarray:
    """Row k, x: the CRC register after byte x then k - 1 zero bytes from register 0 (row 1 = the table):
    CRC8H2F's step is linear, so eight bytes b0..b7 from register c give
    ``S[8, c ^ b0] ^ S[7, b1] ^ ... ^ S[1, b7]``."""
    s = np.zeros((9, 256), dtype=np.int64)
    s[0] = np.arange(256)
    for k in range(1, 9):
        s[k] = [table[int(v)] for v in s[k - 1]]
    return s


_CRC_SLICE_NP = _crc8_slices(_CRC_TABLE)  # a compile-time constant of the kernels


@njit(cache=True, **NO_NRT)
def _k_crc_at(frame_id, t, wo, length):
    """_k_frame_crc of the frame of ``length`` bytes held as little-endian 64-bit words at ``t[wo:]``.
    (The helpers take one array and offsets: a slice costs a reference count, ~15 ns, in numba.)"""
    tb = _CRC_TABLE_NP
    s = _CRC_SLICE_NP
    crc = tb[CRC8H2F_INIT ^ (frame_id & 0xFF)]
    crc = tb[crc ^ ((frame_id >> 8) & 0xFF)]
    w0 = t[wo]
    j = 1
    while j < length and j < 8:
        crc = tb[crc ^ ((w0 >> (8 * j)) & 0xFF)]
        j += 1
    while j + 8 <= length:
        w = t[wo + (j >> 3)]
        crc = (s[8, crc ^ (w & 0xFF)] ^ s[7, (w >> 8) & 0xFF] ^ s[6, (w >> 16) & 0xFF] ^ s[5, (w >> 24) & 0xFF]
               ^ s[4, (w >> 32) & 0xFF] ^ s[3, (w >> 40) & 0xFF] ^ s[2, (w >> 48) & 0xFF] ^ s[1, (w >> 56) & 0xFF])
        j += 8
    while j < length:
        crc = tb[crc ^ ((t[wo + (j >> 3)] >> (8 * (j & 7))) & 0xFF)]
        j += 1
    return crc ^ CRC8H2F_XOROUT


@njit(cache=True, **NO_NRT)
def _k_pack_at(t, lay, nsig, ro, wo):
    """FrameLayout.pack of the raw values ``t[ro:ro + nsig]`` (signal order; the layout, 5 x nsig
    row-major, at ``t[lay:]``) into the little-endian 64-bit words ``t[wo:wo + _N_WORDS]`` (zeroed here):
    False (the words are then no frame) if any raw value is outside its range."""
    for j in range(_N_WORDS):
        t[wo + j] = 0
    for i in range(nsig):
        r = t[ro + i]
        if r < t[lay + _L_LO * nsig + i] or r > t[lay + _L_HI * nsig + i]:
            return False
        w = t[lay + _L_WIDTH * nsig + i]
        bit = t[lay + _L_START * nsig + i]
        r &= (np.int64(1) << w) - 1  # two's complement of signed values, as (r & mask)
        k = wo + (bit >> 6)
        off = bit & 63
        t[k] |= r << off
        if off + w > 64:
            t[k + 1] |= r >> (64 - off)
    return True


@njit(cache=True, **NO_NRT)
def _k_unpack_at(t, lay, nsig, wo, ro):
    """FrameLayout.unpack of the frame's words ``t[wo:]`` into ``t[ro:ro + nsig]`` (sign-extended);
    returns whether every raw value is in its range (FrameLayout.first_out_of_range is None)."""
    ok = True
    for i in range(nsig):
        w = t[lay + _L_WIDTH * nsig + i]
        bit = t[lay + _L_START * nsig + i]
        k = wo + (bit >> 6)
        off = bit & 63
        r = t[k] >> off
        if off + w > 64:
            r = (r & ((np.int64(1) << (64 - off)) - 1)) | (t[k + 1] << (64 - off))
        r &= (np.int64(1) << w) - 1
        sb = t[lay + _L_SIGNBIT * nsig + i]
        if sb != 0 and (r & sb) != 0:
            r -= sb << 1
        t[ro + i] = r
        if r < t[lay + _L_LO * nsig + i] or r > t[lay + _L_HI * nsig + i]:
            ok = False
    return ok


@njit(cache=True, **NO_NRT)
def _k_out_at(frame_id, t, wo, out):
    """The frame of the words ``t[wo:]`` into ``out`` (its length), its CRC into byte 0."""
    n = len(out)
    for j in range(n):
        out[j] = (t[wo + (j >> 3)] >> (8 * (j & 7))) & 0xFF
    out[0] = _k_crc_at(frame_id, t, wo, n)


# Table of an encoder kernel (int64): header (_T_*), then the blocks it points at; _T_OK: 1 if every signal
# the encoder does not set may be raw 0 (else the fast path always defers to the reference, as _k_pack would
# reject it); _T_W: a scratch block: 9 words (the frame), then the raw values.
_T_FID, _T_NSIG, _T_LAY, _T_GIDX, _T_GSCALE, _T_NNUM, _T_NG, _T_X, _T_F, _T_W, _T_OK = 0, 1, 2, 3, 4, 5, 6, 7, 12, 13, 14
_T_HEAD = 16
_N_WORDS = 9  # a 64-byte frame and one word to spare (a signal's second word)


def _kernel_table(layout: FrameLayout, gidx, gscale, extra=(), floats=()) -> np.ndarray:
    """The int64 table of an encoder kernel: frame id, number of signals, the layout (5 x n, row-major),
    gather indices, scales (as float64 bits), up to 5 extra signal indices at _T_X (the integer signals
    the encoder sets) and a float block at _T_F."""
    gidx = np.asarray(gidx, dtype=np.int64)
    gscale = np.ascontiguousarray(gscale, dtype=np.float64)
    floats = np.ascontiguousarray(floats, dtype=np.float64)
    head = np.zeros(_T_HEAD, dtype=np.int64)
    blocks, pos = [head], _T_HEAD

    def add(block):
        nonlocal pos
        blocks.append(block)
        off, pos = pos, pos + len(block)
        return off

    if len(extra) > _T_F - _T_X or layout.length > 8 * (_N_WORDS - 1):
        raise ValueError(f"{layout.name}: no kernel table (more than 5 integer signals or 64 bytes)")
    head[_T_FID] = layout.frame_id
    head[_T_NSIG] = len(layout.signals)
    head[_T_LAY] = add(np.ascontiguousarray(layout._np).ravel())
    head[_T_GIDX] = add(gidx)
    head[_T_GSCALE] = add(gscale.view(np.int64))
    head[_T_NNUM] = gscale.shape[0]
    head[_T_NG] = gidx.shape[0]
    head[_T_X:_T_X + len(extra)] = extra
    head[_T_F] = add(floats.view(np.int64))
    head[_T_W] = add(np.zeros(_N_WORDS + len(layout.signals), dtype=np.int64))  # the words, the raw values
    unset = set(range(len(layout.signals))) - {0, 1} - set(gidx.tolist()) - set(int(x) for x in extra)
    head[_T_OK] = all(layout.signals[i].raw_min <= 0 <= layout.signals[i].raw_max for i in unset | {0})
    return np.concatenate(blocks)


_A_F8 = _nt.Array(_nt.float64, 1, "A", readonly=True)  # any 1-d float64 array (any strides, read-only or not)
_A_B1 = _nt.Array(_nt.boolean, 1, "A", readonly=True)
_C_I8 = _nt.Array(_nt.int64, 1, "C")
_BYTEARRAY = _nt.ByteArray(_nt.uint8, 1, "C")


@njit(cache=True, **NO_NRT)
def _k_put_raw(tab, lay, nsig, ro, i, r):
    """Store the rounded raw value ``r`` of signal ``i`` in the raw row at ``ro`` if it is within the
    signal's raw range (the encoders' numeric part); False if it is not."""
    if r < tab[lay + _L_LO * nsig + i] or r > tab[lay + _L_HI * nsig + i]:
        return False
    tab[ro + i] = np.int64(r)
    return True


@njit(cache=True, **NO_NRT)
def _k_finish(tab, lay, nsig, ro, wo, out):
    """Pack the raw row into the frame's words (CRC included) and write the bytes: the encoders' end."""
    if not _k_pack_at(tab, lay, nsig, ro, wo):
        return _FAST_REJECTED
    _k_out_at(tab[_T_FID], tab, wo, out)
    return _FAST_OK


@njit([_nt.int64(_A_F8, _nt.int64, _nt.int64, _nt.int64, _nt.int64, _C_I8, _BYTEARRAY)], cache=True, **NO_NRT)
def _k_enc_vc(u, counter, mode, isolate, iso_reset, tab, out):
    """= _k_encode_vc (the ValveCommand's fixed signals, then ``rint(u / scale)`` for |u| <= 1, finite, in
    range) on the table ``tab`` (_kernel_table; extra = mode, isolate, reset signal indices): _FAST_OK
    or _FAST_REJECTED (also for a ``u`` of another length than the table's). Explicit signature: any
    other argument type is a TypeError (the caller runs the reference), never a new compilation."""
    nsig, nn = tab[_T_NSIG], tab[_T_NNUM]
    if u.shape[0] != nn or tab[_T_OK] == 0:
        return _FAST_REJECTED
    tf = tab.view(np.float64)
    lay, g, gs = tab[_T_LAY], tab[_T_GIDX], tab[_T_GSCALE]
    wo = tab[_T_W]
    ro = wo + _N_WORDS
    for i in range(nsig):
        tab[ro + i] = 0
    x = _T_X
    tab[ro + 1] = counter
    tab[ro + tab[x]] = mode
    tab[ro + tab[x + 1]] = isolate
    tab[ro + tab[x + 2]] = iso_reset
    for k in range(nn):
        v = u[k]
        if not np.isfinite(v) or abs(v) > 1.0:
            return _FAST_REJECTED
        if not _k_put_raw(tab, lay, nsig, ro, tab[g + k], np.rint(v / tf[gs + k])):
            return _FAST_REJECTED
    return _k_finish(tab, lay, nsig, ro, wo, out)


@njit([_nt.int64(_A_F8, _A_F8, _A_F8, _nt.float64, _A_B1, _A_B1, _A_B1, _A_B1, _A_B1, _nt.int64, _nt.int64, _nt.int64,
                 _nt.int64, _nt.int64, _C_I8, _BYTEARRAY)], cache=True, **NO_NRT)
def _k_enc_sn(stroke, p1, p2, ps, p1c, p2c, sat, safe, iso, counter, cmd_echo, state, supply_low, node_tick, tab,
              out):
    """= _k_encode_sensors (clip, flag the clipped pressures, NaN rejected, ``rint(value * 1/scale)``) with
    Codec.encode_sensors_si's gate (every vector of the table's length) and masks (``cmd_echo & 0xFF``,
    ``node_tick & 0xFFFFFFFF``) on the table ``tab`` (_kernel_table; extra = the five integer signals'
    indices, floats = the six clip bounds): _FAST_OK or _FAST_REJECTED."""
    n = stroke.shape[0]
    nsig, nn, ng = tab[_T_NSIG], tab[_T_NNUM], tab[_T_NG]
    if (n != (nn - 1) // 3 or p1.shape[0] != n or p2.shape[0] != n or p1c.shape[0] != n or p2c.shape[0] != n
            or sat.shape[0] != n or safe.shape[0] != n or iso.shape[0] != n or ng != nn + 5 * n or tab[_T_OK] == 0):
        return _FAST_REJECTED
    tf = tab.view(np.float64)
    lay, g, isc, b = tab[_T_LAY], tab[_T_GIDX], tab[_T_GSCALE], tab[_T_F]
    s_lo, s_hi, p_lo, p_hi, ps_lo, ps_hi = tf[b], tf[b + 1], tf[b + 2], tf[b + 3], tf[b + 4], tf[b + 5]
    wo = tab[_T_W]
    ro = wo + _N_WORDS
    for i in range(nsig):
        tab[ro + i] = 0
    x = _T_X
    tab[ro + tab[x]] = counter
    tab[ro + tab[x + 1]] = cmd_echo & 0xFF
    tab[ro + tab[x + 2]] = state
    tab[ro + tab[x + 3]] = supply_low
    tab[ro + tab[x + 4]] = node_tick & 0xFFFFFFFF
    f = g + nn
    for i in range(n):
        a, bb, c = stroke[i], p1[i], p2[i]
        if np.isnan(a) or np.isnan(bb) or np.isnan(c):
            return _FAST_REJECTED
        tab[ro + tab[f + i]] = 1 if (p1c[i] or bb < p_lo or bb > p_hi) else 0
        tab[ro + tab[f + n + i]] = 1 if (p2c[i] or c < p_lo or c > p_hi) else 0
        tab[ro + tab[f + 2 * n + i]] = 1 if sat[i] else 0
        tab[ro + tab[f + 3 * n + i]] = 1 if safe[i] else 0
        tab[ro + tab[f + 4 * n + i]] = 1 if iso[i] else 0
    if np.isnan(ps):
        return _FAST_REJECTED
    for k in range(nn):  # _k_encode's numeric part: rint(value * 1/scale), finite and in range
        if k < n:
            v = min(max(stroke[k], s_lo), s_hi)
        elif k < 2 * n:
            v = min(max(p1[k - n], p_lo), p_hi)
        elif k < 3 * n:
            v = min(max(p2[k - 2 * n], p_lo), p_hi)
        else:
            v = min(max(ps, ps_lo), ps_hi)
        if not np.isfinite(v):
            return _FAST_REJECTED
        if not _k_put_raw(tab, lay, nsig, ro, tab[g + k], np.rint(v * tf[isc + k])):
            return _FAST_REJECTED
    return _k_finish(tab, lay, nsig, ro, wo, out)


# The checker's table (FrameChecker._mem, int64): a header (_M_*), one row of _SW words per accepted id
# (_S_*: its frame's constants, then its state: the last accepted counter, -1 for none, and the timed-out
# flag), the layouts' blocks, a scratch row for the raw values and one for the frame's words, then the pool:
# float rows of 7 (each Sensors takes 3, each ValveCommand 1; plus one spare float) and bool rows of 7 bytes
# (each Sensors 5). A row is handed out to one message only (the cursors only advance; a full pool is
# replaced by a new one), so every message owns its arrays. Status of _k_check: a DropReason (the frame is
# dropped for it), or _CK_* (< 0).
_M_SLOTS, _M_RAWS, _M_FPOOL, _M_FROWS, _M_FCUR, _M_BPOOL, _M_BROWS, _M_BCUR, _M_STALE, _M_WORDS = range(10)
_M_HEAD = 16
(_S_LEN, _S_FID, _S_KIND, _S_NSIG, _S_LAY, _S_GIDX, _S_GSCALE, _S_NNUM, _S_NG, _S_ENUM, _S_EMASK, _S_X, _S_FX,
 _S_LAST, _S_TMO) = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 15, 16, 17
_SW = 18
_KIND_OTHER, _KIND_VC, _KIND_SN = 0, 1, 2
_CK_OK, _CK_OTHER, _CK_POOL, _CK_ENUM = -1, -2, -3, -4
_DR_BAD_FORMAT, _DR_BAD_CRC, _DR_REPEATED, _DR_STALE, _DR_OUT_OF_RANGE = 0, 2, 3, 4, 5  # = DropReason


@njit(cache=True, **NO_NRT)
def _k_check(data, slot, mem):
    """FrameChecker.check's decisions for one frame of the right format, in its order: the length
    (_DR_BAD_FORMAT), the CRC, a repeated or stale counter, a raw value out of range (the decisions of
    _k_decode and the reference). Returns (status, lost, counter, float row, bool row, x0, x1, x2 != 0, x3,
    fx): x* the raw values of the message's integer signals (_S_X), fx its numeric value _S_FX (-1: none).
    An accepted ValveCommand or Sensors (_CK_OK) has its values in the pool's next rows (Codec's typed
    gather: ``raw * scale``, flags ``raw != 0``) and is committed here: counter, timed-out flag, pool
    cursors. Decided but not committed (the caller builds the message, then commits): one whose enum value
    is no member (_CK_ENUM, x0 = the value), one that finds the pool full (_CK_POOL, nothing decided yet)
    and any other message (_CK_OTHER, raw values in the scratch row)."""
    s = mem[_M_SLOTS] + slot * _SW
    n = len(data)
    if n != mem[s + _S_LEN]:
        return _DR_BAD_FORMAT, 0, 0, 0, 0, 0, 0, False, 0, 0.0
    nsig, nn, ng = mem[s + _S_NSIG], mem[s + _S_NNUM], mem[s + _S_NG]
    kind = mem[s + _S_KIND]
    fr, br = mem[_M_FCUR], mem[_M_BCUR]
    nfr = nn // 7  # rows taken (Sensors: 3, its 22nd value, the supply, in the next row or the spare float)
    nbr = (ng - nn) // 7
    if kind != _KIND_OTHER and (fr + nfr > mem[_M_FROWS] or br + nbr > mem[_M_BROWS]):
        return _CK_POOL, 0, 0, 0, 0, 0, 0, False, 0, 0.0
    wo = mem[_M_WORDS]
    for j in range(_N_WORDS):
        mem[wo + j] = 0
    for j in range(n):
        mem[wo + (j >> 3)] |= np.int64(data[j]) << (8 * (j & 7))
    if _k_crc_at(mem[s + _S_FID], mem, wo, n) != data[0]:
        return _DR_BAD_CRC, 0, 0, 0, 0, 0, 0, False, 0, 0.0
    ro = mem[_M_RAWS]
    ok = _k_unpack_at(mem, mem[s + _S_LAY], nsig, wo, ro)
    c = np.int64(data[1])
    last = mem[s + _S_LAST]
    lost = 0
    if last >= 0:
        d = (c - last) & 0xFF
        if d == 0:
            return _DR_REPEATED, 0, 0, 0, 0, 0, 0, False, 0, 0.0
        if d >= mem[_M_STALE]:
            return _DR_STALE, 0, 0, 0, 0, 0, 0, False, 0, 0.0
        lost = d - 1
    if not ok:
        return _DR_OUT_OF_RANGE, 0, 0, 0, 0, 0, 0, False, 0, 0.0
    if kind == _KIND_OTHER:
        return _CK_OTHER, lost, c, 0, 0, 0, 0, False, 0, 0.0
    e = mem[ro + mem[s + _S_ENUM]]
    if e < 0 or e > 62 or (mem[s + _S_EMASK] >> e) & 1 == 0:
        return _CK_ENUM, lost, c, 0, 0, e, 0, False, 0, 0.0
    g, sc = mem[s + _S_GIDX], mem[s + _S_GSCALE]
    mf = mem.view(np.float64)
    f0 = mem[_M_FPOOL] + fr * 7
    for k in range(nn):  # Codec's typed gather: raw * scale, then the flags raw != 0
        mf[f0 + k] = np.float64(mem[ro + mem[g + k]]) * mf[sc + k]
    mb = mem.view(np.uint8)
    b0 = mem[_M_BPOOL] * 8 + br * 7
    for k in range(ng - nn):
        mb[b0 + k] = 1 if mem[ro + mem[g + nn + k]] != 0 else 0
    x = s + _S_X
    fx = mem[s + _S_FX]
    fv = mf[f0 + fx] if fx >= 0 else 0.0
    mem[s + _S_LAST] = c
    mem[s + _S_TMO] = 0
    mem[_M_FCUR] = fr + nfr
    mem[_M_BCUR] = br + nbr
    return (_CK_OK, lost, c, fr, br, mem[ro + mem[x]], mem[ro + mem[x + 1]], mem[ro + mem[x + 2]] != 0,
            mem[ro + mem[x + 3]], fv)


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
        # the compiled codec's layout: rows start bit, width, sign bit, raw min, raw max (_L_*)
        object.__setattr__(self, "_np", np.array([self._shift, [s.length_bits for s in self.signals],
                                                  self._signbit, self._lo, self._hi], dtype=np.int64))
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


_NODE_STATES = {int(m): m for m in NodeState}


_VALVE_MODES = {int(m): m for m in ValveMode}
_VALVE_MODE_INT = {m: int(m) for m in ValveMode}  # (any key equal to a member: an int, a bool ...)
_NODE_STATE_INT = {m: int(m) for m in NodeState}
_NDARRAY = np.ndarray
_F8 = np.dtype(np.float64)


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
_SHAPE7 = (N_VALVES,)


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


@dataclass(frozen=True, eq=False)
class ValveCommand:
    """Bridge -> valve node, every tick: ``u`` (7) spool commands in [-1, 1] (+1 extends), ``mode``;
    ``isolate`` (7 bool): valves whose supply shut-off the node must latch (``VC_Isolate``, sent
    with the command stream in any mode); ``iso_reset``: clear the latched isolations (the node obeys
    only at rest, ``VC_IsoReset``)."""

    u: np.ndarray
    mode: ValveMode = ValveMode.ENABLE
    isolate: np.ndarray = field(default_factory=lambda: _NO_ISOLATION)
    iso_reset: bool = False

    def __post_init__(self) -> None:
        u = _vec7("u", self.u)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"u must be finite, got {u.tolist()}")
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "mode", ValveMode(self.mode))
        object.__setattr__(self, "isolate", _vec7("isolate", self.isolate, dtype=bool))
        object.__setattr__(self, "iso_reset", bool(self.iso_reset))

    @classmethod
    def _from_checked(cls, u: np.ndarray, mode: ValveMode, isolate: np.ndarray = _NO_ISOLATION,
                      iso_reset: bool = False) -> "ValveCommand":
        """``ValveCommand(u, mode, isolate, iso_reset)`` for a fresh float (7,) array of finite values that
        nobody else holds (a decoded frame: raw integers times the scale), a ValveMode, a read-only (7,)
        bool array and a bool: made read-only, not copied."""
        u.setflags(write=False)
        o = object.__new__(cls)
        d = o.__dict__
        d["u"] = u
        d["mode"] = mode
        d["isolate"] = isolate
        d["iso_reset"] = iso_reset
        return o


@dataclass(frozen=True, eq=False)
class Sensors:
    """Valve node -> bridge, every tick: all seven cylinders and the supply, SI.

    ``stroke_m`` (7) encoders (0.01 mm); ``p1_pa``/``p2_pa`` (7) absolute chamber pressures (20 Pa);
    ``p_supply_pa``; per cylinder flags ``p1_clipped``, ``p2_clipped``, ``saturated`` (command
    clipped), ``safe`` (valve in the safe state); ``cmd_echo`` = counter of the last valid command the
    node applied; ``node_state``; ``supply_low``; ``node_tick`` = the node's clock in ticks;
    ``isolated`` (7): the node latched the valve's isolation (its supply shut-off de-energised).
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

    @classmethod
    def _from_checked(cls, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe, cmd_echo,
                      node_state, supply_low, node_tick, isolated=_NO_ISOLATION) -> "Sensors":
        """The same object as ``Sensors(...)`` (the class has no validation of its own), built without
        the frozen dataclass' per-field ``object.__setattr__``: the receive path's decoder."""
        o = object.__new__(cls)
        d = o.__dict__
        d["stroke_m"] = stroke_m
        d["p1_pa"] = p1_pa
        d["p2_pa"] = p2_pa
        d["p_supply_pa"] = p_supply_pa
        d["p1_clipped"] = p1_clipped
        d["p2_clipped"] = p2_clipped
        d["saturated"] = saturated
        d["safe"] = safe
        d["cmd_echo"] = cmd_echo
        d["node_state"] = node_state
        d["supply_low"] = supply_low
        d["node_tick"] = node_tick
        d["isolated"] = isolated
        return o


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
        if cls is DropCounts and type(counts) is list and len(counts) == len(_DROP_FIELDS):
            # = cls(*(int(c) for c in counts)) without the frozen dataclass' setattr per field (the
            # checkers' snapshot after a drop, every NodeHeartbeat decoded)
            d = object.__new__(cls)
            d.__dict__.update(zip(_DROP_FIELDS, map(int, counts)))
            return d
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


_DROP_FIELDS = tuple(f.name for f in fields(DropCounts))  # (from_list fills them in this order)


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
    """Typed messages <-> payloads of the DBC's frames (SI at the API, raw units inside). One codec per
    thread: the compiled encoders write into the codec's own scratch tables.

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
        self._vc_iso = vc.index("VC_Isolate")
        self._vc_reset = vc.index("VC_IsoReset")
        self._sn = {k: np.array([sn.index(f"SN_{k}{i}") for i in range(N_VALVES)])
                    for k in ("Pos", "P1_", "P2_", "P1Clip", "P2Clip", "Sat", "Safe", "Iso")}
        self._sn_pos_scale = sn.spec("SN_Pos0").scale
        self._sn_p_scale = sn.spec("SN_P1_0").scale
        self._sn_ps_scale = sn.spec("SN_PSupply").scale
        self._sn_one = {k: sn.index(f"SN_{k}") for k in ("CmdEcho", "NodeState", "SupplyLow", "NodeTick", "PSupply")}
        # numeric signals in the order stroke (7), p1 (7), p2 (7), supply; then the 35 flags
        self._sn_num_idx = [*self._sn["Pos"].tolist(), *self._sn["P1_"].tolist(), *self._sn["P2_"].tolist(),
                            self._sn_one["PSupply"]]
        self._sn_num_scale = np.array([sn.signals[i].scale for i in self._sn_num_idx])
        self._sn_num_inv_scale = 1.0 / self._sn_num_scale
        self._sn_flag_idx = [*self._sn["P1Clip"].tolist(), *self._sn["P2Clip"].tolist(), *self._sn["Sat"].tolist(),
                             *self._sn["Safe"].tolist(), *self._sn["Iso"].tolist()]
        self._sn_all_idx = np.array(self._sn_num_idx + self._sn_flag_idx)
        self._nh_drop = [self.nh.index(n) for n in DROP_SIGNALS]
        self._nh_fixed = (self.nh.index("NH_State"), self.nh.index("NH_SupplyLow"), self.nh.index("NH_NodeTick"))
        self._nh_n = len(self.nh.signals)
        for name in ("Pos", "P1_", "P2_"):  # one scale per group, checked (the vector path needs it)
            specs = [sn.spec(f"SN_{name}{i}") for i in range(N_VALVES)]
            if len({(s.scale, s.offset) for s in specs}) != 1 or specs[0].offset != 0.0:
                raise ValueError(f"Sensors: signals SN_{name}* must share one scale and zero offset")
        if any(vc.spec(f"VC_U{i}").offset != 0.0 for i in range(N_VALVES)):
            raise ValueError("ValveCommand: VC_U* must have zero offset")
        self._pos_lim = (sn.spec("SN_Pos0").raw_min, sn.spec("SN_Pos0").raw_max)
        self._p_lim = (sn.spec("SN_P1_0").raw_min, sn.spec("SN_P1_0").raw_max)
        self._ps_lim = (sn.spec("SN_PSupply").raw_min, sn.spec("SN_PSupply").raw_max)
        self._fast_setup()

    # ------------------------------------------------------------------ compiled fast path
    def _fast_setup(self) -> None:
        """Index arrays of the compiled codec (from the layouts, i.e. from the DBC) and a warm-up call
        of every kernel signature the bus path uses (so the first frame of a run costs microseconds)."""
        ms, vc, sn = self.message_set, self.vc, self.sn
        e64, ef = np.zeros(0, dtype=np.int64), np.zeros(0)
        self._fast = all(int(w) <= 62 for lay in ms.layouts for w in lay._np[_L_WIDTH])
        self._vc_gidx = np.array(self._vc_u, dtype=np.int64)
        self._vc_gscale = np.full(N_VALVES, self._vc_scale)
        self._sn_gidx = np.array(self._sn_num_idx + self._sn_flag_idx, dtype=np.int64)
        o = self._sn_one
        self._sn_ints_idx = np.array([1, o["CmdEcho"], o["NodeState"], o["SupplyLow"], o["NodeTick"]], dtype=np.int64)
        self._sn_bounds = np.array([self._pos_lim[0] * self._sn_pos_scale, self._pos_lim[1] * self._sn_pos_scale,
                                    self._p_lim[0] * self._sn_p_scale, self._p_lim[1] * self._sn_p_scale,
                                    self._ps_lim[0] * self._sn_ps_scale, self._ps_lim[1] * self._sn_ps_scale])
        self._sn_int_pos = (o["CmdEcho"], o["NodeState"], o["SupplyLow"], o["NodeTick"])
        # per id: (layout, gather indices, numeric scales, number of flags) of the typed decode
        self._dec = {lay.frame_id: (lay, e64, ef, 0) for lay in ms.layouts}
        self._dec[sn.frame_id] = (sn, self._sn_gidx, self._sn_num_scale, len(self._sn_flag_idx))
        self._dec[vc.frame_id] = (vc, self._vc_gidx, self._vc_gscale, 0)
        # the per-tick encoders' one-array tables (_k_enc_vc, _k_enc_sn)
        self._vc_fid, self._vc_len = vc.frame_id, vc.length
        self._sn_fid, self._sn_len = sn.frame_id, sn.length
        self._vc_tab = _kernel_table(vc, self._vc_gidx, self._vc_gscale, (self._vc_mode, self._vc_iso, self._vc_reset))
        self._sn_tab = _kernel_table(sn, self._sn_gidx, self._sn_num_inv_scale, tuple(self._sn_ints_idx.tolist()),
                                     self._sn_bounds)
        if not self._fast:
            return
        z7 = np.zeros(N_VALVES)
        b7 = np.zeros(N_VALVES, dtype=np.bool_)
        frames = [self.encode_valve_command(z7, ValveMode.ENABLE, 0), self.encode(ValveCommand(z7), 0),
                  self.encode_sensors_si(z7, np.full(N_VALVES, 1e5), np.full(N_VALVES, 1e5), 1e5, b7, b7, b7, b7,
                                         0, NodeState.INIT, False, 0, 0, isolated=b7),
                  self.encode(BridgeHeartbeat(SupervisorCode.OFF), 0)]
        for fid, data in frames:
            self.decode_fast(fid, bytearray(data))
            self.decode_fast(fid, bytes(data))
        chk = FrameChecker(self, ("ValveCommand", "Sensors", "BridgeHeartbeat"))  # _k_check, both buffer types
        for k, (fid, data) in enumerate(frames):
            chk.check(fid, bytearray(data) if k % 2 else bytes(data), 0.0)
            chk.check(fid, bytes(data) if k % 2 else bytearray(data), 0.0)

    def decode_fast(self, frame_id: int, data) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """Compiled CRC check, unpack, range check and typed gather of one payload of the right length:
        (status, raws, numeric values, flags); status 0 ok, 1 bad CRC, 2 a raw value out of range."""
        lay, gidx, gscale, n_flags = self._dec[frame_id]
        raws = np.empty(len(lay.signals), dtype=np.int64)
        num = np.empty(gscale.shape[0])
        flags = np.empty(n_flags, dtype=np.bool_)
        if not isinstance(data, (bytes, bytearray)):
            data = bytes(data)
        return _k_decode(data, frame_id, lay._np, gidx, gscale, raws, num, flags), raws, num, flags

    def encode_valve_command(self, u, mode: ValveMode | int, counter: int, isolate_mask: int = 0,
                             iso_reset: bool = False) -> tuple[int, bytearray]:
        """``encode(ValveCommand(u, mode, isolation_bits(isolate_mask), iso_reset), counter)`` as a
        bytearray (the bus's own type: python-can keeps it without a copy), compiled; any bad input goes
        through the reference and raises its error. ``isolate_mask``: the 7-bit ``VC_Isolate``."""
        # the common call (a float64 vector, int counter and mask, a ValveMode) in one one-table kernel
        # call; anything else, or anything the kernel rejects, runs _encode_valve_command_ref (the same
        # bytes, the reference's errors)
        if self._fast and type(u) is _NDARRAY and type(counter) is int and type(isolate_mask) is int:
            try:
                m = _VALVE_MODE_INT[mode]
                if u.dtype is _F8 and 0 <= counter <= 255 and 0 <= isolate_mask <= 127:
                    out = bytearray(self._vc_len)
                    if _k_enc_vc(u, counter, m, isolate_mask, 1 if iso_reset else 0, self._vc_tab, out) == _FAST_OK:
                        return self._vc_fid, out
            except Exception:  # (an unhashable mode, iso_reset without a truth value ...): the reference decides
                pass
        return self._encode_valve_command_ref(u, mode, counter, isolate_mask, iso_reset)

    def _encode_valve_command_ref(self, u, mode: ValveMode | int, counter: int, isolate_mask: int = 0,
                             iso_reset: bool = False) -> tuple[int, bytearray]:
        """encode_valve_command's general path (any array-like ``u``, mode, counter): the compiled
        kernel of the previous releases, then the reference."""
        a = np.asarray(u, dtype=float)
        vc = self.vc
        if self._fast and a.shape == (N_VALVES,) and 0 <= counter <= 255 and 0 <= isolate_mask <= 127:
            out = bytearray(vc.length)
            m = mode if type(mode) is ValveMode else ValveMode(mode)
            if _k_encode_vc(a, counter, int(m), self._vc_mode, int(isolate_mask), self._vc_iso, int(bool(iso_reset)),
                            self._vc_reset, self._vc_gidx, self._vc_gscale, vc._np, vc.frame_id, out) == _FAST_OK:
                return vc.frame_id, out
        if not 0 <= int(isolate_mask) <= 127:
            raise OutOfRange(f"ValveCommand.VC_Isolate: {isolate_mask} outside [0, 127]")
        fid, data = self.encode(ValveCommand(a, mode, isolation_bits(isolate_mask), iso_reset), counter)
        return fid, bytearray(data)

    def encode_sensors_si(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                          cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int,
                          counter: int, isolated=None) -> tuple[int, bytearray]:
        """``encode(sensors_from_si(...), counter)`` as a bytearray, compiled (the valve node's per-tick
        frame); any bad input goes through the reference and raises its error. ``isolated`` (7 bool,
        default none): the valves whose isolation the node latched."""
        # the common call (ndarrays, int counter) in one kernel call with one table: no np.asarray, the
        # dtypes checked by the kernel's explicit signature (float64 / bool vectors, any strides: a
        # TypeError otherwise), the lengths by the kernel; anything else, or anything the kernel
        # rejects, runs _encode_sensors_si_ref (the same bytes, the reference's errors)
        if self._fast and type(counter) is int and 0 <= counter <= 255:
            iso = _NO_ISOLATION if isolated is None else isolated
            nd = _NDARRAY
            if (type(stroke_m) is nd and type(p1_pa) is nd and type(p2_pa) is nd and type(p1_clipped) is nd
                    and type(p2_clipped) is nd and type(saturated) is nd and type(safe) is nd and type(iso) is nd):
                try:
                    state = _NODE_STATE_INT[node_state]
                    ps = p_supply_pa if type(p_supply_pa) is float else float(p_supply_pa)
                    ce = cmd_echo if type(cmd_echo) is int else int(cmd_echo)
                    tick = node_tick if type(node_tick) is int else int(node_tick)
                    out = bytearray(self._sn_len)
                    if _k_enc_sn(stroke_m, p1_pa, p2_pa, ps, p1_clipped, p2_clipped, saturated, safe, iso, counter, ce,
                                 state, 1 if supply_low else 0, tick, self._sn_tab, out) == _FAST_OK:
                        return self._sn_fid, out
                except Exception:  # (another dtype, an int beyond int64 ...): the reference path decides
                    pass
        return self._encode_sensors_si_ref(stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated,
                                           safe, cmd_echo, node_state, supply_low, node_tick, counter, isolated)

    def _encode_sensors_si_ref(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                          cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int,
                          counter: int, isolated=None) -> tuple[int, bytearray]:
        """encode_sensors_si's general path (any array-likes): np.asarray of every vector, the compiled
        kernel of the previous releases, then the reference."""
        sn = self.sn
        asarray, f64, b1 = np.asarray, np.float64, np.bool_
        st = asarray(stroke_m, dtype=f64)
        a1 = asarray(p1_pa, dtype=f64)
        a2 = asarray(p2_pa, dtype=f64)
        c1 = asarray(p1_clipped, dtype=b1)
        c2 = asarray(p2_clipped, dtype=b1)
        sa = asarray(saturated, dtype=b1)
        sf = asarray(safe, dtype=b1)
        iso = _NO_ISOLATION if isolated is None else asarray(isolated, dtype=b1)
        if (self._fast and 0 <= counter <= 255 and st.shape == a1.shape == a2.shape == c1.shape == c2.shape
                == sa.shape == sf.shape == iso.shape == _SHAPE7):
            out = bytearray(sn.length)
            state = int(node_state) if type(node_state) is NodeState else int(NodeState(node_state))
            if _k_encode_sensors(st, a1, a2, float(p_supply_pa), c1, c2, sa, sf, iso, self._sn_bounds, counter,
                                 int(cmd_echo) & 0xFF, state, int(bool(supply_low)),
                                 int(node_tick) & 0xFFFFFFFF, self._sn_ints_idx, self._sn_gidx,
                                 self._sn_num_inv_scale, sn._np, sn.frame_id, out) == _FAST_OK:
                return sn.frame_id, out
        msg = self.sensors_from_si(stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                                   cmd_echo, node_state, supply_low, node_tick, iso)
        fid, data = self.encode(msg, counter)
        return fid, bytearray(data)

    # ------------------------------------------------------------------ encode
    def _finish(self, layout: FrameLayout, raws: list[int]) -> tuple[int, bytes]:
        if self._fast and len(raws) == len(layout.signals):
            try:
                arr = np.array(raws, dtype=np.int64)
            except OverflowError:  # beyond int64: out of every range, the reference names it
                arr = None
            out = bytearray(layout.length)
            if arr is not None and _k_pack(arr, layout._np, layout.frame_id, out) < 0:
                return layout.frame_id, bytes(out)
        data = bytearray(layout.pack(raws))
        data[0] = frame_crc(layout.frame_id, data)
        return layout.frame_id, bytes(data)

    def encode(self, msg: Message, counter: int) -> tuple[int, bytes]:
        """(frame id, payload) of ``msg`` with rolling ``counter`` (0..255) and its CRC."""
        counter = int(counter)
        if not 0 <= counter <= 255:
            raise ValueError(f"counter must be in [0, 255], got {counter}")
        if isinstance(msg, ValveCommand):
            if self._fast:
                vc = self.vc
                out = bytearray(vc.length)
                if _k_encode_vc(msg.u, counter, int(msg.mode), self._vc_mode, isolation_mask(msg.isolate), self._vc_iso,
                                int(msg.iso_reset), self._vc_reset, self._vc_gidx, self._vc_gscale, vc._np,
                                vc.frame_id, out) == _FAST_OK:
                    return vc.frame_id, bytes(out)
            return self._encode_vc(msg, counter)
        if isinstance(msg, Sensors):
            return self._encode_sn(msg, counter)
        if isinstance(msg, EStop):
            return self._finish(self.es, [0, counter, int(bool(msg.active)), int(msg.reason)])
        if isinstance(msg, BridgeHeartbeat):
            return self._finish(self.bh, [0, counter, int(msg.state), int(bool(msg.fault)), int(msg.overruns)])
        if isinstance(msg, NodeHeartbeat):
            return self.encode_node_heartbeat(msg.state, msg.supply_low, msg.node_tick, msg.drops.as_list(), counter)
        raise TypeError(f"not a message of this set: {type(msg).__name__}")

    def encode_node_heartbeat(self, state, supply_low, node_tick: int, drops, counter: int) -> tuple[int, bytes]:
        """= ``encode(NodeHeartbeat(state, supply_low, node_tick, DropCounts.from_list(drops)), counter)``
        without the two message objects (the valve node sends one every 10 ms); ``drops`` in the order of
        :meth:`DropCounts.as_list`. The same bytes, the same OutOfRange for a value beyond its signal."""
        counter = int(counter)
        if not 0 <= counter <= 255:
            raise ValueError(f"counter must be in [0, 255], got {counter}")
        if len(drops) > len(self._nh_drop):
            raise ValueError(f"NodeHeartbeat has {len(self._nh_drop)} drop counters, got {len(drops)}")
        raws = [0] * self._nh_n
        raws[1] = counter
        i_state, i_low, i_tick = self._nh_fixed
        raws[i_state] = int(state)
        raws[i_low] = 1 if supply_low else 0
        raws[i_tick] = int(node_tick)
        for i, c in zip(self._nh_drop, drops):
            raws[i] = int(c)
        return self._finish(self.nh, raws)

    def _encode_vc(self, msg: ValveCommand, counter: int) -> tuple[int, bytes]:
        u = msg.u
        if np.any(np.abs(u) > 1.0):
            i = int(np.argmax(np.abs(u)))
            raise OutOfRange(f"ValveCommand.VC_U{i}: {float(u[i]):g} outside [-1, 1]")
        raws = [0] * len(self.vc.signals)
        raws[1] = counter
        raws[self._vc_mode] = int(msg.mode)
        raws[self._vc_iso] = isolation_mask(msg.isolate)
        raws[self._vc_reset] = int(msg.iso_reset)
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
        flags = np.concatenate((msg.p1_clipped, msg.p2_clipped, msg.saturated, msg.safe, msg.isolated)).astype(bool)
        if flags.shape != (5 * N_VALVES,):
            raise ValueError(f"Sensors: the five flag vectors must have {N_VALVES} entries each")
        for i, b in zip(self._sn_flag_idx, flags.tolist()):
            raws[i] = int(b)
        return self._finish(sn, raws)

    def sensors_from_si(self, stroke_m, p1_pa, p2_pa, p_supply_pa, p1_clipped, p2_clipped, saturated, safe,
                        cmd_echo: int, node_state: NodeState, supply_low: bool, node_tick: int,
                        isolated=None) -> Sensors:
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
                       NodeState(node_state), bool(supply_low), int(node_tick) & 0xFFFFFFFF,
                       _NO_ISOLATION if isolated is None else np.asarray(isolated, dtype=bool))

    # ------------------------------------------------------------------ decode
    def decode_checked(self, layout: FrameLayout, raws: np.ndarray, num: np.ndarray, flags: np.ndarray) -> Message:
        """:meth:`decode_raws` of :meth:`decode_fast`'s output (raws as int64, the typed gather done)."""
        if layout is self.sn:
            n = N_VALVES
            ce, ns, sl, nt = self._sn_int_pos
            state = _NODE_STATES.get(raws.item(ns))
            if state is None:  # a raw value the DBC allows but the enum does not: raise as the reference
                state = NodeState(raws.item(ns))
            return Sensors._from_checked(
                num[:n], num[n:2 * n], num[2 * n:3 * n], float(num[3 * n]), flags[:n], flags[n:2 * n],
                flags[2 * n:3 * n], flags[3 * n:4 * n], raws.item(ce), state, bool(raws.item(sl)), raws.item(nt),
                flags[4 * n:])
        if layout is self.vc:
            return ValveCommand._from_checked(num, ValveMode(raws.item(self._vc_mode)),
                                              isolation_bits(raws.item(self._vc_iso)), bool(raws.item(self._vc_reset)))
        return self.decode_raws(layout, raws.tolist())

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
                p1_clipped=f[:n], p2_clipped=f[n:2 * n], saturated=f[2 * n:3 * n], safe=f[3 * n:4 * n],
                cmd_echo=int(raws[o["CmdEcho"]]), node_state=NodeState(int(raws[o["NodeState"]])),
                supply_low=bool(raws[o["SupplyLow"]]), node_tick=int(raws[o["NodeTick"]]), isolated=f[4 * n:],
            )
        if layout is self.vc:
            u = np.array([raws[i] for i in self._vc_u], dtype=float) * self._vc_scale
            return ValveCommand(u, ValveMode(raws[self._vc_mode]), isolation_bits(raws[self._vc_iso]),
                                bool(raws[self._vc_reset]))
        if layout is self.es:
            return EStop(bool(raws[2]), EStopReason(raws[3]))
        if layout is self.bh:  # (every BridgeHeartbeat the node receives: 100 Hz)
            code = _SUPERVISOR_CODES.get(raws[2])
            if code is None:
                code = SupervisorCode(raws[2])  # (not a member: its ValueError)
            m = _new(BridgeHeartbeat)  # = BridgeHeartbeat(code, bool(...), raws[4]), no setattr per field
            m.__dict__.update(state=code, fault=bool(raws[3]), overruns=raws[4])
            return m
        if layout is self.nh:  # (every NodeHeartbeat the bridge receives: 100 Hz)
            i_state, i_low, i_tick = self._nh_fixed
            state = _NODE_STATES.get(raws[i_state])
            if state is None:
                state = NodeState(raws[i_state])  # (not a member: its ValueError)
            m = _new(NodeHeartbeat)  # = NodeHeartbeat(state, bool(...), ..., DropCounts.from_list(...))
            m.__dict__.update(state=state, supply_low=bool(raws[i_low]), node_tick=raws[i_tick],
                              drops=DropCounts.from_list([raws[i] for i in self._nh_drop]))
            return m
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
    One checker per receiving side and thread (its per-id state and buffers are one table, ``_mem``).

    ``accept`` names the messages this side receives (others are UNKNOWN_ID). ``check(frame_id, data,
    t_s, is_fd=True, is_extended=False, is_remote=False, is_error=False)`` returns an
    :class:`Accepted` or None. Per id, the counter must advance: equal to the last accepted =
    REPEATED; 128..255 behind = STALE (both dropped); a jump of d > 1 counts d - 1 LOST frames and keeps
    the frame. ``timeouts_s`` maps message names to stream timeouts: :meth:`poll_timeouts` counts a
    TIMEOUTS event when a stream goes silent and resynchronises its counter (the next frame is
    accepted whatever its counter, as after a restart of the sender).

    State: per accepted id, the last accepted counter and the timed-out flag live in the compiled
    checker's table ``_mem`` (see _k_check), the last arrival times in ``_last_t`` (by frame id, read
    by the valve node). The arrays of the accepted ValveCommand and Sensors messages are rows of a pool
    in ``_mem``, each row handed out once (a full pool is replaced, never reused).
    """

    STALE_WINDOW = 128
    _POOL_FRAMES = 256  # Sensors frames (or 3x ValveCommand frames) per pool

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
        self._drops: DropCounts | None = None
        self._last_t: dict[int, float | None] = {fid: None for fid in self._accept}
        self.accepted = 0
        self._build_table()

    # -------------------------------------------------------------- the compiled checker's table
    def _build_table(self) -> None:
        """``_mem`` (see _k_check): per accepted id (a slot) the frame's length, id, kind, layout and
        gather blocks (= Codec._dec's), the enum signal checked before a commit, the integer signals and
        the float returned, and the state (last counter -1 = none, timed out 0); then the pool."""
        codec = self.codec
        vc, sn = codec.vc, codec.sn
        n_slots = len(self._accept)
        blocks: list[np.ndarray] = []
        pos = _M_HEAD + n_slots * _SW

        def add(block) -> int:
            nonlocal pos
            block = np.ascontiguousarray(block).view(np.int64).ravel()
            blocks.append(block)
            off, pos = pos, pos + len(block)
            return off

        rows = np.zeros((n_slots, _SW), dtype=np.int64)
        self._slot_of: dict[int, tuple] = {}
        n_f = n_b = 0  # pool rows one frame of the accepted kinds takes
        max_sig = 1
        for slot, (fid, lay) in enumerate(self._accept.items()):
            dlay, gidx, gscale, n_flags = codec._dec[fid]
            kind = _KIND_VC if dlay is vc else _KIND_SN if dlay is sn else _KIND_OTHER
            r = rows[slot]
            r[_S_LEN], r[_S_FID], r[_S_KIND], r[_S_NSIG] = lay.length, fid, kind, len(dlay.signals)
            r[_S_LAY] = add(dlay._np)
            r[_S_GIDX] = add(np.asarray(gidx, dtype=np.int64))
            r[_S_GSCALE] = add(np.asarray(gscale, dtype=np.float64))
            r[_S_NNUM], r[_S_NG] = gscale.shape[0], gidx.shape[0]
            r[_S_FX] = -1
            r[_S_LAST] = -1
            max_sig = max(max_sig, len(dlay.signals))
            if kind == _KIND_VC:
                r[_S_ENUM], r[_S_EMASK] = codec._vc_mode, _enum_mask(ValveMode)
                r[_S_X:_S_X + 4] = (codec._vc_mode, codec._vc_iso, codec._vc_reset, codec._vc_reset)
            elif kind == _KIND_SN:
                ce, ns, sl, nt = codec._sn_int_pos
                r[_S_ENUM], r[_S_EMASK] = ns, _enum_mask(NodeState)
                r[_S_X:_S_X + 4] = (ce, ns, sl, nt)
                r[_S_FX] = 3 * N_VALVES
            if kind != _KIND_OTHER:
                nn, nf = int(r[_S_NNUM]), int(r[_S_NG] - r[_S_NNUM])
                if nn % N_VALVES > 1 or nf % N_VALVES:
                    raise ValueError(f"{lay.name}: the checker's pool takes rows of {N_VALVES} values")
                n_f, n_b = max(n_f, nn // N_VALVES), max(n_b, nf // N_VALVES)
            self._slot_of[fid] = (slot, kind, lay, lay.is_fd)
        raws_off = add(np.zeros(max_sig, dtype=np.int64))
        head = np.zeros(_M_HEAD, dtype=np.int64)
        head[_M_SLOTS], head[_M_RAWS], head[_M_STALE] = _M_HEAD, raws_off, self.STALE_WINDOW
        head[_M_WORDS] = add(np.zeros(_N_WORDS, dtype=np.int64))
        if max(lay.length for lay in self._accept.values()) > 8 * (_N_WORDS - 1):
            raise ValueError("FrameChecker: frames of more than 64 bytes")
        self._pool_at = pos  # the pool starts here: everything before it is copied into a new pool's table
        p = self._POOL_FRAMES
        self._pool_rows = (max(n_f * p, 1), -(-n_b * p // 8) * 8)  # bool rows: a whole number of words
        self._mem = np.concatenate([head, rows.ravel(), *blocks])
        self._raws_at = raws_off
        self._new_pool()

    def _new_pool(self) -> None:
        """A new table: the constants and state of the current one, a fresh pool; its views (float rows
        writable (Sensors), the same read-only (ValveCommand), bool rows)."""
        fr, br = self._pool_rows
        f_words = fr * N_VALVES + 1  # + the spare float (the Sensors' supply after the last rows)
        b_words = br * N_VALVES // 8
        at = self._pool_at
        mem = np.empty(at + f_words + b_words, dtype=np.int64)
        mem[:at] = self._mem[:at]
        mem[_M_FPOOL], mem[_M_FROWS], mem[_M_FCUR] = at, fr, 0
        mem[_M_BPOOL], mem[_M_BROWS], mem[_M_BCUR] = at + f_words, br, 0
        self._mem = mem
        f = mem[at:at + fr * N_VALVES].view(np.float64).reshape(fr, N_VALVES)
        ro = f.view()
        ro.flags.writeable = False
        self._F, self._FR = f, ro
        self._B = mem[at + f_words:].view(np.bool_).reshape(br, N_VALVES)

    def _slot_word(self, fid: int, field_: int) -> int | None:
        ent = self._slot_of.get(fid)
        return None if ent is None else _M_HEAD + ent[0] * _SW + field_

    @property
    def _last_counter(self) -> dict[int, int | None]:
        """The last accepted counter per accepted id (None: none yet or resynchronised), a snapshot."""
        mem = self._mem
        return {fid: (None if mem[w] < 0 else int(mem[w])) for fid in self._accept
                for w in (self._slot_word(fid, _S_LAST),)}

    @property
    def _timed_out(self) -> dict[int, bool]:
        """The timed-out flag per accepted id, a snapshot."""
        mem = self._mem
        return {fid: bool(mem[self._slot_word(fid, _S_TMO)]) for fid in self._accept}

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
        w = self._slot_word(self.codec.message_set[name].frame_id, _S_LAST)
        if w is not None:  # (an id this side does not receive has no counter)
            self._mem[w] = -1

    def poll_timeouts(self, t_s: float) -> list[str]:
        """Names of supervised streams that went silent now (each counted once per silence)."""
        out = []
        for fid, tmo in self.timeouts_s.items():
            last = self._last_t[fid]
            if last is not None and t_s - last > tmo:
                mem = self._mem
                w = _M_HEAD + self._slot_of[fid][0] * _SW
                if not mem[w + _S_TMO]:
                    mem[w + _S_TMO] = 1
                    mem[w + _S_LAST] = -1
                    self._drop(DropReason.TIMEOUTS)
                    out.append(self._accept[fid].name)
        return out

    # -------------------------------------------------------------- the check
    def check(self, frame_id: int, data: bytes | bytearray, t_s: float, is_fd: bool = True,
              is_extended: bool = False, is_remote: bool = False, is_error: bool = False) -> Accepted | None:
        if is_error or is_remote or is_extended:
            self._drop(DropReason.BAD_FORMAT)
            return None
        ent = self._slot_of.get(frame_id)
        if ent is None:
            self._drop(DropReason.UNKNOWN_ID)
            return None
        slot, kind, layout, fd = ent
        tp = type(data)
        if not (is_fd is True and fd and (tp is bytearray or tp is bytes) and self.codec._fast):
            # the general case (another buffer type, a non-bool is_fd, the reference codec): the format
            # here, in the reference's order; then the reference, or the compiled check on bytes
            if len(data) != layout.length or bool(is_fd) != layout.is_fd:
                self._drop(DropReason.BAD_FORMAT)
                return None
            if not self.codec._fast:
                return self._check_reference(frame_id, data, t_s, slot, layout)
            if tp is not bytearray and not isinstance(data, (bytes, bytearray)):
                data = bytes(data)
        # length, CRC, counter, ranges, the typed gather into the pool and the commit: one compiled call
        st, lost, c, fr, br, x0, x1, x2, x3, fx = _k_check(data, slot, self._mem)
        if st == _CK_OK:
            if kind == _KIND_SN:  # = codec.decode_checked(sn, ...): the rows this message owns
                msg = _new(Sensors)
                d = msg.__dict__
                f, b = self._F, self._B
                d["stroke_m"] = f[fr]
                d["p1_pa"] = f[fr + 1]
                d["p2_pa"] = f[fr + 2]
                d["p_supply_pa"] = fx
                d["p1_clipped"] = b[br]
                d["p2_clipped"] = b[br + 1]
                d["saturated"] = b[br + 2]
                d["safe"] = b[br + 3]
                d["cmd_echo"] = x0
                d["node_state"] = _NODE_STATES[x1]
                d["supply_low"] = x2
                d["node_tick"] = x3
                d["isolated"] = b[br + 4]
            else:  # = ValveCommand._from_checked(u, mode, isolation_bits(iso), reset): u a read-only row
                msg = _new(ValveCommand)
                d = msg.__dict__
                d["u"] = self._FR[fr]
                d["mode"] = _VALVE_MODES[x0]
                d["isolate"] = _NO_ISOLATION if x1 == 0 else isolation_bits(x1)
                d["iso_reset"] = x2
        elif st >= 0:  # a DropReason
            self._counts[st] += 1
            self._drops = None
            return None
        else:
            msg = self._uncommitted(st, frame_id, data, slot, kind, layout, x0)
            if msg is None:  # a new pool: decided again, from the start
                return self.check(frame_id, data, t_s, is_fd, is_extended, is_remote, is_error)
        if lost:
            self._drop(DropReason.LOST, lost)
        self._last_t[frame_id] = t_s
        self.accepted += 1
        # = Accepted(msg, c, lost, frame_id, layout.name), without the frozen dataclass' setattr per field
        acc = _new(Accepted)
        d = acc.__dict__
        d["message"] = msg
        d["counter"] = c
        d["lost"] = lost
        d["frame_id"] = frame_id
        d["name"] = layout.name
        return acc

    def _uncommitted(self, st: int, frame_id: int, data, slot: int, kind: int, layout: FrameLayout, value: int):
        """The frames _k_check decided but did not commit: a full pool (a new one, None: check again), an
        enum value that is no member (raises as the codec's typed decode), any other message (typed
        decode of the raw values, then the commit). Returns the message (committed) or None."""
        if st == _CK_POOL:
            self._new_pool()
            return None
        raws = self._mem[self._raws_at:self._raws_at + len(layout.signals)].tolist()
        if st == _CK_ENUM:
            (ValveMode if kind == _KIND_VC else NodeState)(value)  # raises the codec's ValueError
            msg = self.codec.decode_raws(layout, raws)  # (a member after all: the reference's message)
        else:  # _CK_OTHER: = codec.decode_checked(layout, ...) of a message that is no ValveCommand/Sensors
            msg = self.codec.decode_raws(layout, raws)
        w = _M_HEAD + slot * _SW
        mem = self._mem
        mem[w + _S_LAST] = data[1]
        mem[w + _S_TMO] = 0
        return msg

    def _check_reference(self, frame_id: int, data, t_s: float, slot: int, layout: FrameLayout) -> Accepted | None:
        """check() with the pure-Python reference codec (``codec._fast`` False), after the format."""
        if not isinstance(data, (bytes, bytearray)):  # e.g. a numpy uint8 buffer: Python ints from here
            data = bytes(data)  # (uint8 arithmetic wrapped the counter differences: LOST miscounted)
        if frame_crc(frame_id, data) != data[0]:
            self._drop(DropReason.BAD_CRC)
            return None
        w = _M_HEAD + slot * _SW
        mem = self._mem
        c = data[1]
        last = int(mem[w + _S_LAST])
        lost = 0
        if last >= 0:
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
        mem[w + _S_LAST] = c
        mem[w + _S_TMO] = 0
        self._last_t[frame_id] = t_s
        self.accepted += 1
        return Accepted(msg, c, lost, frame_id, layout.name)


def _enum_mask(cls) -> int:
    """Bit v set for every member value v in [0, 62] of an int enum (_k_check's member test)."""
    return sum(1 << int(m) for m in cls if 0 <= int(m) <= 62)


_new = object.__new__


__all__ = [
    "N_VALVES", "crc8h2f", "frame_crc", "dbc_path", "SignalSpec", "OutOfRange", "FrameLayout", "layout_from_message",
    "MessageSet", "load_database", "load_message_set", "ValveMode", "NodeState", "SupervisorCode", "EStopReason",
    "ValveCommand", "isolation_mask", "isolation_bits", "Sensors", "EStop", "BridgeHeartbeat", "DropReason", "DROP_SIGNALS", "DropCounts",
    "NodeHeartbeat", "Codec", "Accepted", "FrameChecker",
]
