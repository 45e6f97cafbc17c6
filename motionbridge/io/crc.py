"""CRC-8 of AUTOSAR's ``Crc_CalculateCRC8H2F`` (AUTOSAR SWS CRC Library, section 7.2.1.2): polynomial
0x2F, initial value 0xFF, no reflection, final XOR 0xFF; check value 0xDF for ``b"123456789"``.

Every frame of the message set carries it in byte 0 (:func:`frame_crc`): computed over the frame's 11-bit
id as two bytes little-endian (the "data id" of AUTOSAR E2E profile 1/11, so a payload under another id
fails) followed by bytes 1..end of the payload. Compiled (numba) because both loops receive and send a
frame of up to 64 bytes every millisecond; under ``NUMBA_DISABLE_JIT=1`` the same code runs as Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

CRC8H2F_POLY = 0x2F
CRC8H2F_INIT = 0xFF
CRC8H2F_XOROUT = 0xFF


def _crc8_table(poly: int) -> np.ndarray:
    """The register after one byte, for every register ^ byte value (MSB first, no reflection)."""
    table = np.zeros(256, dtype=np.int64)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return table


CRC8H2F_TABLE = _crc8_table(CRC8H2F_POLY)  # (a compile-time constant of the functions below)


@njit(cache=True)
def crc8h2f(data, crc=CRC8H2F_INIT, final_xor=True):
    """CRC8H2F of the bytes ``data`` (bytes, bytearray or a uint8 array) from the register ``crc``.

    ``final_xor=False`` returns the register before the final XOR (to continue a computation, pass it
    back as ``crc``)."""
    for i in range(len(data)):
        crc = CRC8H2F_TABLE[crc ^ data[i]]
    return int(crc ^ CRC8H2F_XOROUT) if final_xor else int(crc)


@njit(cache=True)
def frame_crc(frame_id, data):
    """The CRC in byte 0 of a frame: CRC8H2F over the id (2 bytes, little-endian) and ``data[1:]``."""
    crc = CRC8H2F_TABLE[CRC8H2F_INIT ^ (frame_id & 0xFF)]
    crc = CRC8H2F_TABLE[crc ^ ((frame_id >> 8) & 0xFF)]
    for i in range(1, len(data)):
        crc = CRC8H2F_TABLE[crc ^ data[i]]
    return int(crc ^ CRC8H2F_XOROUT)


__all__ = ["CRC8H2F_POLY", "CRC8H2F_INIT", "CRC8H2F_XOROUT", "CRC8H2F_TABLE", "crc8h2f", "frame_crc"]
