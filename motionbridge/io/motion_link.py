"""The project's own motion-input link: one UDP datagram per flight-model frame, host -> motion computer.

The host (JSBSim and the pilot input, at the flight-model rate) sends every frame's
:class:`~motionbridge.io.motion_input.MotionInput` as one datagram; the motion computer (1 kHz) polls a
non-blocking socket once per tick. docs/motion-link.md describes the message byte by byte so another
host can send it.

- :func:`encode` / :func:`decode`: the fixed binary layout (network byte order, :data:`LAYOUT`), with an
  HMAC-SHA256 (RFC 2104, FIPS 180-4; stdlib ``hmac``/``hashlib``) over the message's bytes when a
  shared key is used. :func:`decode` raises :class:`BadPacket` (one line, and a short ``reason``).
- :class:`MotionLinkSender`: the host side; ``sendto`` on a non-blocking socket, so a full socket buffer
  drops the frame (counted) instead of stalling the host's frame.
- :class:`MotionLinkReceiver`: the motion computer's side; :meth:`MotionLinkReceiver.poll` drains the
  waiting datagrams without blocking and keeps the newest valid frame. Every datagram is checked:
  sender address, size, magic, version, MAC, sequence (a repeated or older sequence is a replay and
  is dropped) and plausibility (:func:`~motionbridge.io.motion_input.input_problem`). Bad ones are
  counted by reason and dropped, never applied.
- :func:`check_listen`: the rule that a receiver on a non-loopback address needs a shared key.

What the motion computer does between frames (hold / extrapolation, late and lost frames) is
:mod:`motionbridge.io.motion_hold`.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import socket
import struct
from pathlib import Path
from typing import Iterable

import numpy as np

from motionbridge.errors import UserError
from motionbridge.io.motion_input import MotionInput, input_problem
from motionbridge.io.net import is_loopback

MAGIC = b"MBMI"            # motionbridge motion input
VERSION = 1
HDR_MAC = 1 << 0           # header flag: an HMAC-SHA256 of bytes [0, BODY_SIZE) follows the body
HDR_FLAGS_KNOWN = HDR_MAC

# The body, network byte order (big-endian, no padding): see docs/motion-link.md for the table.
#   0 magic 4s | 4 version u16 | 6 header flags u16 | 8 seq u64 | 16 t_s f64 | 24 input_stamp_ns u64
#  32 motion flags u32 | 36 reserved u32 (0) | 40 f_pilot_B_mps2 3 x f64 | 64 omega_B_radps 3 x f64
#  88 omega_d1_B_radps2 3 x f64 | 112 euler_rad 3 x f64 | 136 g_local_mps2 f64 | 144 end
LAYOUT = struct.Struct("!4sHHQdQII13d")
BODY_SIZE = LAYOUT.size                     # 144
MAC_SIZE = hashlib.sha256().digest_size     # 32
SIZE_WITH_MAC = BODY_SIZE + MAC_SIZE        # 176
MIN_KEY_BYTES = 16                          # RFC 2104 section 3: a key shorter than the hash's output (32) weakens it; 16 is the floor
SEQ_MAX = (1 << 64) - 1
_RECV_BYTES = 2048                          # larger than any valid message: an oversized datagram still reads as "size"

# reasons a datagram is dropped (the receiver's counters use these names)
REASONS = ("receive", "sender", "size", "magic", "version", "header", "no_mac", "unexpected_mac", "mac",
           "seq_repeated", "seq_backwards", "implausible")


class BadPacket(ValueError):
    """A datagram that is not a valid motion-input message; ``str()`` is one line, ``reason`` a short name."""

    def __init__(self, reason: str, line: str):
        super().__init__(f"motion link: {line}")
        self.reason = reason


class LinkRefused(UserError, ValueError):
    """A link configuration the safety rules refuse (one line for the operator)."""


def check_key(key: bytes | None) -> None:
    """Raise :class:`LinkRefused` if ``key`` is given but too short to be a shared secret."""
    if key is not None:
        if not isinstance(key, (bytes, bytearray)):
            raise LinkRefused(f"motion link: the shared key must be bytes, got {type(key).__name__}")
        if len(key) < MIN_KEY_BYTES:
            raise LinkRefused(f"motion link: the shared key has {len(key)} bytes, at least {MIN_KEY_BYTES} needed")


def read_key(path: str | Path) -> bytes:
    """The shared key from a file: its bytes, leading and trailing whitespace (a final newline) removed."""
    try:
        key = Path(path).read_bytes().strip()
    except OSError as exc:
        raise LinkRefused(f"motion link: cannot read the key file {path}: {exc.strerror}") from None
    check_key(key)
    return key


def check_listen(host: str, key: bytes | None) -> None:
    """The listening rule: a loopback address may listen without a key; any other address needs one.

    Raises :class:`LinkRefused` (one line) when the rule refuses. Only IP literals and ``localhost`` are
    recognised as loopback: a name that resolves elsewhere is never trusted as local.
    """
    check_key(key)
    if key is None and not is_loopback(host):
        raise LinkRefused(f"motion link: listening on {host} (not loopback) needs a shared key "
                          f"(--source-key FILE); without one only a loopback address (127.x.y.z) is allowed")


def encode_into(m: MotionInput, key: bytes | None, buf: bytearray) -> int:
    """Write ``m`` as one message into ``buf`` (at least :data:`SIZE_WITH_MAC` bytes); return its length."""
    if not 0 <= m.seq <= SEQ_MAX:
        raise ValueError(f"sequence {m.seq} outside 0..2^64-1")
    f, w, wd, e = m.f_pilot_B_mps2, m.omega_B_radps, m.omega_d1_B_radps2, m.euler_rad
    try:
        LAYOUT.pack_into(buf, 0, MAGIC, VERSION, HDR_MAC if key is not None else 0, m.seq, m.t_s,
                         m.input_stamp_ns, m.flags, 0,
                         f[0], f[1], f[2], w[0], w[1], w[2], wd[0], wd[1], wd[2], e[0], e[1], e[2], m.g_local_mps2)
    except struct.error as exc:   # a stamp or flags word outside its unsigned field
        raise ValueError(f"seq {m.seq}: cannot encode (input_stamp_ns {m.input_stamp_ns}, flags {m.flags}): {exc}") from None
    if key is None:
        return BODY_SIZE
    buf[BODY_SIZE:SIZE_WITH_MAC] = hmac.new(key, memoryview(buf)[:BODY_SIZE], hashlib.sha256).digest()
    return SIZE_WITH_MAC


def encode(m: MotionInput, key: bytes | None = None) -> bytes:
    """``m`` as one message (:data:`BODY_SIZE` bytes, or :data:`SIZE_WITH_MAC` with a key)."""
    check_key(key)
    buf = bytearray(SIZE_WITH_MAC)
    return bytes(buf[:encode_into(m, key, buf)])


def decode(buf, key: bytes | None = None) -> MotionInput:
    """The :class:`MotionInput` a message carries; :class:`BadPacket` (one line) if it is not valid.

    Checked in this order: size, magic, version, header flags, the MAC rule (with a key every message
    must carry a valid MAC; without a key a message carrying one is refused: it was meant for a keyed
    receiver), then :func:`input_problem`. The MAC is compared with ``hmac.compare_digest``.
    """
    mv = memoryview(buf)
    n = len(mv)
    if n not in (BODY_SIZE, SIZE_WITH_MAC):
        raise BadPacket("size", f"{n} bytes, expected {BODY_SIZE} (no MAC) or {SIZE_WITH_MAC} (with MAC)")
    v = LAYOUT.unpack_from(mv, 0)
    if v[0] != MAGIC:
        raise BadPacket("magic", f"magic {bytes(v[0])!r}, expected {MAGIC!r}")
    if v[1] != VERSION:
        raise BadPacket("version", f"version {v[1]}, expected {VERSION}")
    hdr = v[2]
    if hdr & ~HDR_FLAGS_KNOWN or v[7] != 0:
        raise BadPacket("header", f"unknown header flags 0x{hdr:04x} or reserved word 0x{v[7]:08x} (must be 0)")
    has_mac = bool(hdr & HDR_MAC)
    if has_mac != (n == SIZE_WITH_MAC):
        raise BadPacket("size", f"{n} bytes but the header says {'a' if has_mac else 'no'} MAC follows")
    if key is not None:
        if not has_mac:
            raise BadPacket("no_mac", "message carries no MAC, this receiver requires one (shared key)")
        want = hmac.new(key, mv[:BODY_SIZE], hashlib.sha256).digest()
        if not hmac.compare_digest(want, mv[BODY_SIZE:SIZE_WITH_MAC]):
            raise BadPacket("mac", "MAC does not match (wrong key or altered bytes)")
    elif has_mac:
        raise BadPacket("unexpected_mac", "message carries a MAC but this receiver has no key to check it")
    m = MotionInput(t_s=v[4], seq=v[3], f_pilot_B_mps2=np.array(v[8:11]), omega_B_radps=np.array(v[11:14]),
                    omega_d1_B_radps2=np.array(v[14:17]), euler_rad=np.array(v[17:20]), g_local_mps2=v[20],
                    flags=v[6], input_stamp_ns=v[5])
    why = input_problem(m)
    if why is not None:
        raise BadPacket("implausible", f"seq {m.seq}: {why}")
    return m


def _ipv4(address) -> tuple[str, int]:
    host, port = address
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise LinkRefused(f"motion link: port {port!r} is not 0..65535")
    return str(host), port


class MotionLinkSender:
    """The host's side: one datagram per :meth:`send`, never blocking the host's frame.

    A send the kernel refuses (socket buffer full, no route) is counted in ``send_errors`` with the
    reason in ``last_error``; the host's frame goes on. Sequences must rise: :meth:`send` refuses (a
    ValueError) a frame whose ``seq`` is not above the last one sent, since the receiver would drop it.
    """

    def __init__(self, address: tuple[str, int], key: bytes | None = None):
        check_key(key)
        self.address = _ipv4(address)
        self.key = None if key is None else bytes(key)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self._buf = bytearray(SIZE_WITH_MAC)
        self._view = memoryview(self._buf)
        self.sent = 0
        self.send_errors = 0
        self.last_error = ""
        self.last_seq: int | None = None

    def send(self, m: MotionInput) -> bool:
        """Send ``m``; True if the kernel took the datagram."""
        if self.last_seq is not None and m.seq <= self.last_seq:
            raise ValueError(f"motion link: seq {m.seq} not above the last sent {self.last_seq}")
        n = encode_into(m, self.key, self._buf)
        self.last_seq = m.seq
        try:
            self.sock.sendto(self._view[:n], self.address)
        except OSError as exc:  # BlockingIOError (buffer full), ENOBUFS, EHOSTUNREACH ...
            self.send_errors += 1
            self.last_error = f"seq {m.seq}: {exc.strerror or exc}"
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _sender_rule(allowed: Iterable | None):
    """allowed_senders -> (hosts allowed on any port, (host, port) pairs), or None (any sender)."""
    if allowed is None:
        return None
    hosts, pairs = set(), set()
    for a in allowed:
        if isinstance(a, str):
            hosts.add(str(ipaddress.ip_address(a)))
        else:
            h, p = _ipv4(a)
            pairs.add((str(ipaddress.ip_address(h)), p))
    return frozenset(hosts), frozenset(pairs)


class MotionLinkReceiver:
    """The motion computer's side: a non-blocking UDP socket, polled once per tick.

    ``listen``: the (address, port) to bind (port 0: the kernel picks one, see :attr:`address`).
    ``key``: the shared key; required on a non-loopback address (:func:`check_listen`); with it every
    message must carry a valid MAC. ``allowed_senders``: None (any sender), or IP strings (any port)
    and (IP, port) pairs; a datagram from another address is dropped (reason ``sender``).

    :meth:`poll` returns the newest valid frame of this call (or None); :attr:`latest` and
    :attr:`latest_arrival_ns` keep the newest one. Counters: ``frames`` (accepted), ``lost`` (frames
    missing from the sequence: the gaps between accepted sequence numbers), ``bad`` (dropped, all
    reasons) with ``bad_by_reason``, ``max_gap_ms`` (the largest time between two accepted frames, on
    the poll's clock), ``last_problem`` (the last drop's line).

    Sequence rule: an accepted frame's ``seq`` is strictly above the last accepted one. A repeated
    seq (``seq_repeated``) or an older one (``seq_backwards``) is a replay or a reordered datagram and
    is dropped. A host that restarts its count is therefore refused until :meth:`reset_sequence`.
    """

    def __init__(self, listen: tuple[str, int] = ("127.0.0.1", 0), key: bytes | None = None,
                 allowed_senders: Iterable | None = None, max_per_poll: int = 256):
        host, port = _ipv4(listen)
        check_listen(host, key)
        self.key = None if key is None else bytes(key)
        self._rule = _sender_rule(allowed_senders)
        self.max_per_poll = int(max_per_poll)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise LinkRefused(f"motion link: cannot listen on {host}:{port}: {exc.strerror}") from None
        self.address: tuple[str, int] = self.sock.getsockname()
        self._buf = bytearray(_RECV_BYTES)
        self._view = memoryview(self._buf)
        self.latest: MotionInput | None = None
        self.latest_arrival_ns = 0
        self.frames = 0
        self.lost = 0
        self.bad = 0
        self.bad_by_reason = dict.fromkeys(REASONS, 0)
        self.max_gap_ms = 0.0
        self.last_problem = ""
        self._last_seq: int | None = None
        self._gap_open = False  # the next accepted frame ends a gap measured since the previous one

    def _drop(self, reason: str, line: str) -> None:
        self.bad += 1
        self.bad_by_reason[reason] += 1
        self.last_problem = line

    def _sender_ok(self, peer) -> bool:
        rule = self._rule
        if rule is None:
            return True
        hosts, pairs = rule
        return peer[0] in hosts or (peer[0], peer[1]) in pairs

    def poll(self, now_ns: int) -> MotionInput | None:
        """Drain the waiting datagrams (at most ``max_per_poll``: a flood cannot stretch a tick without
        bound; the rest wait for the next poll) without blocking; return the newest accepted frame."""
        newest = None
        sock, buf, view = self.sock, self._buf, self._view
        for _ in range(self.max_per_poll):
            try:
                n, peer = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ECONNREFUSED reported late by the kernel: nothing to read
                self._drop("receive", f"motion link: receive failed: {exc.strerror or exc}")
                continue
            if not self._sender_ok(peer):
                self._drop("sender", f"motion link: datagram from {peer[0]}:{peer[1]}, not an allowed sender")
                continue
            try:
                m = decode(view[:n], self.key)
            except BadPacket as exc:
                self._drop(exc.reason, str(exc))
                continue
            last = self._last_seq
            if last is not None and m.seq <= last:
                if m.seq == last:
                    self._drop("seq_repeated", f"motion link: seq {m.seq} repeated (a replay), dropped")
                else:
                    self._drop("seq_backwards", f"motion link: seq {m.seq} below the last accepted {last}, dropped")
                continue
            if last is not None:
                self.lost += m.seq - last - 1
            if self._gap_open:
                gap_ms = (now_ns - self.latest_arrival_ns) * 1e-6
                if gap_ms > self.max_gap_ms:
                    self.max_gap_ms = gap_ms
            self._last_seq = m.seq
            self.frames += 1
            self.latest = newest = m
            self.latest_arrival_ns = now_ns
            self._gap_open = True
        return newest

    def restart_gap_clock(self, forget: bool = False) -> None:
        """The next accepted frame starts a new gap measurement (``max_gap_ms`` keeps the largest so
        far): the caller was not polling (start-up, the collection before a live loop), which is no gap of
        the host's."""
        self._gap_open = False
        if forget:  # the start-up's: gaps, and frames the socket's buffer dropped before the loop read it
            self.max_gap_ms = 0.0
            self.lost = 0

    def reset_sequence(self) -> None:
        """Accept the next valid frame whatever its sequence (a host restarted on purpose; an operator's act)."""
        self._last_seq = None

    def counters(self) -> dict:
        """{frames, lost, bad, max_gap_ms, bad_by_reason} for the summary and the dashboard."""
        return {"frames": self.frames, "lost": self.lost, "bad": self.bad, "max_gap_ms": self.max_gap_ms,
                "bad_by_reason": {k: v for k, v in self.bad_by_reason.items() if v}}

    def close(self) -> None:
        self.sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

