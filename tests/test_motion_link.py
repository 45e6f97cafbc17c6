"""The motion-input link over real UDP on loopback, and HeldMotion against closed forms.

Every socket binds a 127.x.y.z address (Linux routes all of 127/8 to the loopback interface), so no
network is needed. Clocks are passed in (``now_ns``): nothing here asserts a speed.
"""

import hashlib
import hmac
import math
import re
import select
import socket
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motionbridge.conventions import G0_MPS2
from motionbridge.io.motion_hold import LATE, LOST, OK, WAITING, HeldMotion, HoldParams
from motionbridge.io.motion_input import FLAG_ON_GROUND, FLAG_PAUSED, MotionInput
from motionbridge.io.motion_link import (
    BODY_SIZE, MAC_SIZE, SIZE_WITH_MAC, BadPacket, LinkRefused, MotionLinkReceiver,
    MotionLinkSender, check_listen, decode, encode, read_key,
)

KEY = b"0123456789abcdef-shared-key"
DOC = Path(__file__).resolve().parents[1] / "docs" / "motion-link.md"


def frame(seq=1, t_s=None, **kw) -> MotionInput:
    base = dict(t_s=0.01 * seq if t_s is None else t_s, seq=seq,
                f_pilot_B_mps2=np.array([0.5, -0.25, -9.7]), omega_B_radps=np.array([0.1, -0.02, 0.03]),
                omega_d1_B_radps2=np.array([0.4, 0.2, -0.1]), euler_rad=np.array([0.2, 0.05, 1.5]),
                g_local_mps2=9.79, flags=FLAG_ON_GROUND, input_stamp_ns=123456789012)
    base.update(kw)
    return MotionInput(**base)


@pytest.fixture
def rx():
    with MotionLinkReceiver(("127.0.0.1", 0)) as r:
        yield r


@pytest.fixture
def rx_keyed():
    with MotionLinkReceiver(("127.0.0.1", 0), key=KEY) as r:
        yield r


@pytest.fixture
def raw():
    """A plain UDP socket on 127.0.0.1 to send hand-made datagrams."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    yield s
    s.close()


def deliver(r: MotionLinkReceiver, expected: int, now_ns: int = 0):
    """Poll until ``expected`` datagrams were handled (loopback delivery is immediate, but a poll
    that runs before the kernel queued a datagram must not make the test flaky)."""
    got = []
    for _ in range(50):
        m = r.poll(now_ns)
        if m is not None:
            got.append(m)
        if r.frames + r.bad >= expected:
            return got
        select.select([r.sock], [], [], 0.1)
    raise AssertionError(f"only {r.frames + r.bad} of {expected} datagrams arrived")


def same_frame(a: MotionInput, b: MotionInput):
    assert a.t_s == b.t_s and a.seq == b.seq and a.flags == b.flags
    assert a.g_local_mps2 == b.g_local_mps2 and a.input_stamp_ns == b.input_stamp_ns
    for name in ("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# ---------------------------------------------------------------------------- the message
def test_the_layout_is_the_documented_one():
    """Offsets and byte order from docs/motion-link.md's table, read independently of LAYOUT."""
    m = frame(seq=0x0102030405060708, t_s=1.5)
    b = encode(m)
    assert len(b) == BODY_SIZE == 144
    assert b[0:4] == b"MBMI"
    assert b[4:6] == b"\x00\x01"                      # version 1, big-endian
    assert b[6:8] == b"\x00\x00"                      # no MAC
    assert b[8:16] == bytes([1, 2, 3, 4, 5, 6, 7, 8])  # seq, big-endian u64
    assert struct.unpack(">d", b[16:24])[0] == 1.5
    assert int.from_bytes(b[24:32], "big") == m.input_stamp_ns
    assert int.from_bytes(b[32:36], "big") == FLAG_ON_GROUND
    assert b[36:40] == b"\x00" * 4
    vals = struct.unpack(">13d", b[40:144])
    assert vals[0:3] == tuple(m.f_pilot_B_mps2) and vals[3:6] == tuple(m.omega_B_radps)
    assert vals[6:9] == tuple(m.omega_d1_B_radps2) and vals[9:12] == tuple(m.euler_rad)
    assert vals[12] == m.g_local_mps2
    k = encode(m, KEY)
    assert len(k) == SIZE_WITH_MAC == 176 and k[6:8] == b"\x00\x01"
    assert k[144:] == hmac.new(KEY, k[:144], hashlib.sha256).digest()


@pytest.mark.parametrize("key", [None, KEY])
def test_round_trip_over_udp_field_by_field(key):
    with MotionLinkReceiver(("127.0.0.1", 0), key=key) as r, MotionLinkSender(r.address, key=key) as tx:
        sent = [frame(seq=s, t_s=0.25 * s, flags=s % 2, input_stamp_ns=10**12 + s) for s in (1, 2, 3)]
        for m in sent:
            assert tx.send(m)
        deliver(r, 3, now_ns=5)
        assert (r.frames, r.bad, r.lost) == (3, 0, 0)
        same_frame(r.latest, sent[-1])
        assert r.latest_arrival_ns == 5
        assert tx.sent == 3 and tx.send_errors == 0


def test_poll_drains_every_waiting_datagram_and_returns_the_newest(rx):
    with MotionLinkSender(rx.address) as tx:
        for s in range(1, 11):
            tx.send(frame(seq=s))
    deliver(rx, 10)
    assert rx.frames == 10 and rx.latest.seq == 10
    assert rx.poll(0) is None            # nothing waiting: returns at once
    assert rx.sock.getblocking() is False


def test_a_frame_that_does_not_fit_the_layout_is_refused_by_the_encoder():
    with pytest.raises(ValueError, match="cannot encode"):
        encode(frame(input_stamp_ns=-1))
    with pytest.raises(ValueError, match="outside 0..2\\^64-1"):
        encode(frame(seq=-1))


def test_the_sender_never_blocks_and_refuses_a_falling_sequence(rx):
    with MotionLinkSender(rx.address) as tx:
        assert tx.sock.getblocking() is False
        tx.send(frame(seq=7))
        with pytest.raises(ValueError, match="seq 7 not above the last sent 7"):
            tx.send(frame(seq=7))


@pytest.mark.parametrize("data, reason, words", [
    (encode(frame())[:-1], "size", "143 bytes"),
    (encode(frame()) + b"\x00", "size", "145 bytes"),
    (b"", "size", "0 bytes"),
    (b"x" * 3000, "size", "bytes, expected 144"),
    (b"MBMX" + encode(frame())[4:], "magic", "magic b'MBMX'"),
    (encode(frame())[:4] + b"\x00\x02" + encode(frame())[6:], "version", "version 2, expected 1"),
    (encode(frame())[:6] + b"\x00\x04" + encode(frame())[8:], "header", "header flags 0x0004"),
    (encode(frame())[:36] + b"\x00\x00\x00\x01" + encode(frame())[40:], "header", "reserved"),
    (encode(frame())[:6] + b"\x00\x01" + encode(frame())[8:], "size", "header says a MAC follows"),
    (encode(frame(), KEY), "unexpected_mac", "carries a MAC but this receiver has no key"),
])
def test_a_malformed_datagram_is_dropped_and_counted_under_its_reason(rx, raw, data, reason, words):
    with pytest.raises(BadPacket) as e:
        decode(data, None)
    assert e.value.reason == reason and words in str(e.value) and "\n" not in str(e.value)
    raw.sendto(data, rx.address)
    deliver(rx, 1)
    assert rx.frames == 0 and rx.bad == 1 and rx.bad_by_reason[reason] == 1
    assert rx.latest is None and words in rx.last_problem


@pytest.mark.parametrize("change, words", [
    (dict(omega_B_radps=np.array([0.0, math.nan, 0.0])), "body rates"),
    (dict(f_pilot_B_mps2=np.array([0.0, 0.0, -200.0])), "specific force"),
    (dict(omega_d1_B_radps2=np.array([math.inf, 0.0, 0.0])), "angular accelerations"),
    (dict(euler_rad=np.array([0.0, 2.0, 0.0])), "attitude"),
    (dict(t_s=math.nan), "time"),
    (dict(g_local_mps2=3.0), "gravity"),
    (dict(flags=1 << 7), "unknown flags"),
])
def test_nan_and_out_of_range_values_are_dropped(rx, change, words):
    bad = frame(seq=2, **change)
    with MotionLinkSender(rx.address) as tx:
        tx.send(frame(seq=1))
        tx.send(bad)
    deliver(rx, 2)
    assert rx.frames == 1 and rx.bad_by_reason["implausible"] == 1
    assert rx.latest.seq == 1                      # the bad frame was never applied
    assert "seq 2" in rx.last_problem and words in rx.last_problem


def test_a_sequence_going_backwards_and_a_replayed_packet_are_dropped(rx, raw):
    p5, p6, p4 = (encode(frame(seq=s)) for s in (5, 6, 4))
    for p in (p5, p6, p6, p4, p5):
        raw.sendto(p, rx.address)
    deliver(rx, 5)
    assert rx.frames == 2 and rx.latest.seq == 6
    assert rx.bad_by_reason["seq_repeated"] == 1 and rx.bad_by_reason["seq_backwards"] == 2
    assert rx.bad == 3
    rx.reset_sequence()                            # a deliberate host restart: the operator's act
    raw.sendto(encode(frame(seq=1)), rx.address)
    deliver(rx, 6)
    assert rx.latest.seq == 1


def test_lost_frames_are_counted_from_the_sequence_gaps_and_the_largest_gap_between_arrivals(rx, raw):
    arrivals = {1: 0, 2: 16_000_000, 5: 66_000_000, 6: 83_000_000, 10: 150_000_000}
    for seq, now in arrivals.items():
        raw.sendto(encode(frame(seq=seq)), rx.address)
        deliver(rx, rx.frames + 1, now_ns=now)
    assert rx.frames == 5 and rx.lost == (5 - 2 - 1) + (10 - 6 - 1)
    assert rx.max_gap_ms == pytest.approx(67.0)
    assert rx.counters() == {"frames": 5, "lost": 5, "bad": 0, "max_gap_ms": rx.max_gap_ms, "bad_by_reason": {}}


# ---------------------------------------------------------------------------- the shared key
def test_with_a_key_a_wrong_key_a_missing_mac_and_a_tampered_byte_are_dropped(rx_keyed, raw):
    good = encode(frame(seq=1), KEY)
    wrong = encode(frame(seq=2), b"another-key-of-16-bytes")
    no_mac = encode(frame(seq=3))
    tampered = bytearray(encode(frame(seq=4), KEY))
    tampered[50] ^= 0x01                           # one bit of the specific force
    for p in (good, wrong, no_mac, bytes(tampered)):
        raw.sendto(p, rx_keyed.address)
    deliver(rx_keyed, 4)
    assert rx_keyed.frames == 1 and rx_keyed.latest.seq == 1
    assert rx_keyed.bad_by_reason["mac"] == 2 and rx_keyed.bad_by_reason["no_mac"] == 1
    assert rx_keyed.bad == 3
    with pytest.raises(BadPacket, match="MAC does not match"):
        decode(bytes(tampered), KEY)
    with pytest.raises(BadPacket, match="carries no MAC"):
        decode(no_mac, KEY)
    # a MAC'd message stripped of its MAC and its header bit: still no MAC
    stripped = good[:6] + b"\x00\x00" + good[8:BODY_SIZE]
    with pytest.raises(BadPacket) as e:
        decode(stripped, KEY)
    assert e.value.reason == "no_mac"
    assert len(good) - len(stripped) == MAC_SIZE


def test_a_replayed_keyed_packet_is_dropped(rx_keyed, raw):
    p = encode(frame(seq=9), KEY)
    raw.sendto(p, rx_keyed.address)
    raw.sendto(p, rx_keyed.address)
    deliver(rx_keyed, 2)
    assert rx_keyed.frames == 1 and rx_keyed.bad_by_reason["seq_repeated"] == 1


def test_a_packet_from_an_unexpected_sender_address_is_dropped():
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.2", 0))                   # Linux: all of 127/8 is loopback
    host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    host.bind(("127.0.0.1", 0))
    try:
        with MotionLinkReceiver(("127.0.0.1", 0), allowed_senders=["127.0.0.1"]) as r:
            other.sendto(encode(frame(seq=1)), r.address)
            host.sendto(encode(frame(seq=2)), r.address)
            deliver(r, 2)
            assert r.frames == 1 and r.latest.seq == 2 and r.bad_by_reason["sender"] == 1
            assert "127.0.0.2" in r.last_problem
        # an (address, port) pair: the same address from another port is not that sender
        with MotionLinkReceiver(("127.0.0.1", 0), allowed_senders=[host.getsockname()]) as r:
            other.sendto(encode(frame(seq=1)), r.address)
            host.sendto(encode(frame(seq=2)), r.address)
            deliver(r, 2)
            assert r.frames == 1 and r.bad_by_reason["sender"] == 1
    finally:
        other.close()
        host.close()


@pytest.mark.parametrize("host, allowed", [
    ("127.0.0.1", True), ("127.0.0.2", True), ("127.255.0.9", True), ("::1", True), ("localhost", True),
    ("0.0.0.0", False), ("192.168.1.20", False), ("10.0.0.5", False), ("::", False),
    ("example.com", False), ("", False),
])
def test_listening_off_loopback_needs_a_key(host, allowed):
    if allowed:
        check_listen(host, None)
    else:
        with pytest.raises(LinkRefused) as e:
            check_listen(host, None)
        assert isinstance(e.value, ValueError) and "needs a shared key" in str(e.value)
        assert "\n" not in str(e.value)
    check_listen(host, KEY)                        # with a key every address may listen


def test_the_receiver_refuses_before_binding_and_short_keys_are_refused(tmp_path):
    with pytest.raises(LinkRefused, match="0.0.0.0 .not loopback. needs a shared key"):
        MotionLinkReceiver(("0.0.0.0", 0))
    with pytest.raises(LinkRefused, match="at least 16"):
        MotionLinkReceiver(("127.0.0.1", 0), key=b"short")
    p = tmp_path / "key"
    p.write_bytes(KEY + b"\n")
    assert read_key(p) == KEY
    with pytest.raises(LinkRefused, match="cannot read the key file"):
        read_key(tmp_path / "missing")


# ---------------------------------------------------------------------------- HeldMotion
T60 = 1.0 / 60.0
MS = 1_000_000


def rows(m):
    return np.array([m.f_pilot_B_mps2, m.omega_B_radps, m.omega_d1_B_radps2, m.euler_rad])


def euler_rates_independent(euler, omega):
    """ZYX Euler rates from body rates, by a finite difference of rotations (scipy), not T_euler."""
    eps = 1e-7
    R0 = Rotation.from_euler("ZYX", euler[::-1])
    R1 = R0 * Rotation.from_rotvec(np.asarray(omega) * eps)   # body rates: right-multiplied increment
    e1 = R1.as_euler("ZYX")[::-1]
    return (e1 - euler) / eps


def test_no_added_delay_the_block_right_after_a_frame_arrives_is_that_frame():
    held = HeldMotion(HoldParams(T60))
    assert held.status(0).state == WAITING
    np.testing.assert_array_equal(held.block(0), [[0, 0, -G0_MPS2], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    for j in range(1, 6):
        m = frame(seq=j, t_s=j * T60, omega_B_radps=np.array([0.1 * j, 0.0, -0.05]),
                  f_pilot_B_mps2=np.array([0.1 * j, 0.0, -9.8]))
        arrival = int(j * T60 * 1e9) + 123
        held.update(m, arrival)
        np.testing.assert_array_equal(held.block(arrival), rows(m))
        assert held.g_local_mps2 == m.g_local_mps2 and held.flags == m.flags
        assert held.status(arrival) == (OK, 0.0)


def test_extrapolation_matches_the_closed_forms_and_stops_at_the_limit():
    p = HoldParams(T60)                            # defaults: omega and euler extrapolated, limit 1 T
    held = HeldMotion(p)
    m = frame(seq=1)
    held.update(m, 0)
    r0 = rows(m)
    e_rate = euler_rates_independent(m.euler_rad, m.omega_B_radps)
    for age_ms in (1, 5, 10, 16, 25, 40):
        h = min(age_ms * 1e-3, p.horizon_limit_s)
        b = held.block(age_ms * MS)
        np.testing.assert_array_equal(b[0], r0[0])    # one frame: no difference yet (and on the ground)
        np.testing.assert_array_equal(b[2], r0[2])    # held
        np.testing.assert_allclose(b[1], m.omega_B_radps + m.omega_d1_B_radps2 * h, rtol=0, atol=1e-15)
        np.testing.assert_allclose(b[3], m.euler_rad + e_rate * h, rtol=0, atol=1e-8)


def test_finite_difference_rows_when_configured_and_never_across_a_gap():
    held = HeldMotion(HoldParams(T60, extrapolate=(True, True, True, True)))
    a = frame(seq=1, t_s=1.0, flags=0)
    b = frame(seq=2, t_s=1.0 + T60, flags=0, f_pilot_B_mps2=np.array([1.5, -0.25, -9.2]),
              omega_d1_B_radps2=np.array([0.1, 0.2, 0.5]))
    held.update(a, 0)
    held.update(b, 17 * MS)
    out = held.block(17 * MS + 8 * MS)
    np.testing.assert_allclose(out[0], b.f_pilot_B_mps2 + (b.f_pilot_B_mps2 - a.f_pilot_B_mps2) / T60 * 8e-3)
    np.testing.assert_allclose(out[2], b.omega_d1_B_radps2 + (b.omega_d1_B_radps2 - a.omega_d1_B_radps2) / T60 * 8e-3)
    c = frame(seq=4, t_s=1.0 + 3 * T60, flags=0)   # seq 3 lost: no difference across the gap
    held.update(c, 50 * MS)
    out = held.block(58 * MS)
    np.testing.assert_array_equal(out[0], c.f_pilot_B_mps2)
    np.testing.assert_array_equal(out[2], c.omega_d1_B_radps2)
    d = frame(seq=5, t_s=1.0 + 4 * T60, flags=FLAG_ON_GROUND, f_pilot_B_mps2=np.array([3.0, 0.0, -12.0]))
    held.update(d, 67 * MS)                        # on the ground: contact forces step, differences held
    out = held.block(75 * MS)
    np.testing.assert_array_equal(out[0], d.f_pilot_B_mps2)
    np.testing.assert_allclose(out[1], d.omega_B_radps + d.omega_d1_B_radps2 * 8e-3)   # rates still extrapolated


def test_the_default_extrapolates_the_specific_force_in_the_air_only():
    held = HeldMotion(HoldParams(T60))
    a = frame(seq=1, t_s=0.0, flags=0)
    b = frame(seq=2, t_s=T60, flags=0, f_pilot_B_mps2=np.array([0.8, -0.25, -9.9]))
    held.update(a, 0)
    held.update(b, 17 * MS)
    slope = (b.f_pilot_B_mps2 - a.f_pilot_B_mps2) / T60
    np.testing.assert_allclose(held.block(27 * MS)[0], b.f_pilot_B_mps2 + slope * 10e-3)
    np.testing.assert_allclose(held.block(60 * MS)[0], b.f_pilot_B_mps2 + slope * T60)   # the limit, 1 T
    np.testing.assert_array_equal(held.block(27 * MS)[2], b.omega_d1_B_radps2)         # held


def test_a_paused_host_is_held_not_extrapolated():
    held = HeldMotion(HoldParams(T60))
    m = frame(seq=1, flags=FLAG_PAUSED)
    held.update(m, 0)
    np.testing.assert_array_equal(held.block(10 * MS), rows(m))


@pytest.mark.parametrize("rate_hz", [60.0, 120.0])
def test_a_late_frame_is_tolerated_and_host_lost_is_detected_within_3_frames(rate_hz):
    T = 1.0 / rate_hz
    p = HoldParams(T)
    held = HeldMotion(p)
    held.update(frame(seq=1), 0)
    states = {}
    for tick in range(0, int(4 * T * 1e3)):       # 1 kHz ticks, no further frame
        st = held.status(tick * MS)
        held.block(tick * MS)
        states.setdefault(st.state, tick)
        assert st.age_s == pytest.approx(tick * 1e-3)
    assert held.host_lost
    assert states[LATE] * 1e-3 > 1.0 * T            # one frame period late is still ok
    assert states[LOST] * 1e-3 > 2.0 * T            # two periods without a frame: late, not lost
    assert states[LOST] * 1e-3 <= 3.0 * T           # detected within 3 frames of the last good one
    assert "host_lost" in held.lost_line and "last seq 1" in held.lost_line
    assert held.max_age_s <= p.lost_after_s


def test_after_host_lost_frames_that_come_back_are_not_applied_until_rearmed():
    held = HeldMotion(HoldParams(T60))
    last_good = frame(seq=1)
    held.update(last_good, 0)
    held.block(60 * MS)
    assert held.host_lost and held.status(60 * MS).state == LOST
    back = frame(seq=2, omega_B_radps=np.array([0.5, 0.5, 0.5]))
    held.update(back, 61 * MS)
    st = held.status(62 * MS)
    assert st.state == LOST and st.age_s == pytest.approx(1e-3)   # the age of the newest frame
    np.testing.assert_array_equal(held.block(62 * MS), rows(last_good))  # frozen: held, no extrapolation
    assert held.frames_while_lost == 1
    assert held.rearm()                             # the motion computer decides
    assert not held.host_lost and held.status(62 * MS).state == OK
    np.testing.assert_array_equal(held.block(61 * MS), rows(back))


def test_hold_params_refuse_a_window_that_detects_later_than_3_frames():
    with pytest.raises(ValueError, match="later than 3 frames"):
        HoldParams(1 / 120, lost_after_frames=2.95)
    with pytest.raises(ValueError, match="late_after_frames"):
        HoldParams(T60, late_after_frames=3.0, lost_after_frames=2.5)


def test_the_tick_writes_a_preallocated_block_and_allocates_nothing_that_stays():
    held = HeldMotion(HoldParams(1 / 120))
    held.update(frame(seq=1), 0)
    first = held.block(0)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for k in range(5000):
            assert held.block((k % 8) * MS) is first
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert grown < 1024, f"{grown} bytes retained over 5000 ticks"


# ---------------------------------------------------------------------------- the evidence
def test_on_real_jsbsim_the_chosen_method_beats_the_one_frame_late_path_and_hold_where_it_extrapolates():
    """The docs' claims, on a short 1 kHz DA42 pitch doublet sampled at 60 Hz (the experiment's code)."""
    from motionbridge.experiments.motion_hold import (
        frame_indices, held_errors, interp_late_errors, step_overshoot, truth_run,
    )

    t, blk, g, gnd = truth_run("pitch_doublet", 3.0)
    assert np.ptp(blk[:, 1, 1]) > 0.05              # the doublet really pitches (q in rad/s)
    idx = frame_indices(t, 60.0)
    assert abs(np.median(np.diff(t[idx])) - 1 / 60) < 1.5e-3
    hold = held_errors(t, blk, g, gnd, idx, HoldParams(T60, extrapolate=(False,) * 4))
    chosen = held_errors(t, blk, g, gnd, idx, HoldParams(T60))
    late = interp_late_errors(t, blk, idx)
    rms = lambda e: np.sqrt(np.mean(e ** 2, axis=0))  # noqa: E731
    assert np.all(rms(chosen) < rms(late))          # no frame of delay: better on every row
    assert rms(chosen)[1] < 0.2 * rms(hold)[1]      # body rates: extrapolation with the frame's own p', q', r'
    assert rms(chosen)[3] < 0.2 * rms(hold)[3]      # attitude: with the Euler rates
    assert rms(chosen)[0] < 0.3 * rms(hold)[0]      # specific force in the air: the two-frame slope
    np.testing.assert_array_equal(chosen[:, 2], hold[:, 2])   # angular acceleration: held
    s = step_overshoot(60.0, 1.0)
    assert s["overshoot_mps2"] == pytest.approx(s["closed_form_mps2"], abs=1e-9)


# ---------------------------------------------------------------------------- the docs' example
def test_the_documented_host_example_sends_frames_the_receiver_accepts(tmp_path):
    text = DOC.read_text()
    blocks = re.findall(r"<!-- host-example -->\n```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1, "docs/motion-link.md must hold one host example"
    code = blocks[0]
    assert len(code.splitlines()) <= 25
    script = tmp_path / "host.py"
    script.write_text(code)
    with MotionLinkReceiver(("127.0.0.1", 0)) as r:
        subprocess.run([sys.executable, str(script), str(r.address[1]), "12"], check=True, timeout=120)
        deliver(r, 12, now_ns=1)
        assert r.frames == 12 and r.bad == 0 and r.lost == 0
        m = r.latest
        assert m.seq == 12 and m.t_s > 0 and m.input_stamp_ns > 0
        assert -11.0 < m.f_pilot_B_mps2[2] < -8.5   # at rest on the runway: about 1 g up through the seat
        assert m.flags == FLAG_ON_GROUND


def test_jsbsim_frames_over_udp_into_held_motion_arrive_unchanged_and_without_delay():
    """The whole path the motion computer will run: a real 60 Hz DA42 frame, encoded with a key, sent
    over loopback, polled, handed to HeldMotion: at its arrival tick the block is the frame bit for bit;
    between frames the rates follow omega + omega' h."""
    from dataclasses import replace

    from motionbridge.flightmodel import FlightModel, FlightModelParams

    fm = FlightModel(replace(FlightModelParams(), rate_hz=30.0))   # the trim is quicker at 30 Hz
    fm.start("cruise")
    fm.fdm.set_dt(1 / 60)                                           # then a 60 Hz host
    held = HeldMotion(HoldParams(T60))
    cmd = replace(fm.trim_command, pitch=0.3)       # pull: the aircraft pitches up
    with MotionLinkReceiver(("127.0.0.1", 0), key=KEY, allowed_senders=["127.0.0.1"]) as r, \
            MotionLinkSender(r.address, key=KEY) as tx:
        for seq in range(1, 31):
            a = fm.step(cmd)
            sent = MotionInput(t_s=a.t_s, seq=seq, f_pilot_B_mps2=a.f_pilot_B_mps2, omega_B_radps=a.omega_B_radps,
                               omega_d1_B_radps2=a.omega_d1_B_radps2, euler_rad=a.euler_rad,
                               g_local_mps2=a.g_local_mps2)
            tx.send(sent)
            arrival = seq * 16_666_667
            got = deliver(r, seq, now_ns=arrival)
            held.update(got[-1], arrival)
            np.testing.assert_array_equal(held.block(arrival), rows(sent))
            b = held.block(arrival + 10 * MS)
            np.testing.assert_allclose(b[1], sent.omega_B_radps + sent.omega_d1_B_radps2 * 0.010, rtol=0, atol=1e-15)
        assert r.frames == 30 and r.bad == 0 and r.lost == 0
        assert sent.omega_B_radps[1] > 0.01             # it really pitched (q, rad/s)


def test_a_restarted_gap_clock_skips_the_pause_and_forgetting_clears_the_start_ups_counts(rx, raw):
    """Before a live loop the motion computer is not polling (its warm-up, a collection): that pause is
    no gap of the host's; the start-up's gaps and overflowed frames are forgotten once, at the loop."""
    for seq, now in ((1, 0), (3, 200_000_000)):                 # a start-up: a frame lost, 200 ms apart
        raw.sendto(encode(frame(seq=seq)), rx.address)
        deliver(rx, rx.frames + 1, now_ns=now)
    assert rx.lost == 1 and rx.max_gap_ms == pytest.approx(200.0)
    rx.restart_gap_clock(forget=True)
    assert rx.lost == 0 and rx.max_gap_ms == 0.0
    raw.sendto(encode(frame(seq=4)), rx.address)
    deliver(rx, rx.frames + 1, now_ns=900_000_000)              # the first frame after the pause: no gap
    assert rx.max_gap_ms == 0.0
    raw.sendto(encode(frame(seq=5)), rx.address)
    deliver(rx, rx.frames + 1, now_ns=912_000_000)
    assert rx.max_gap_ms == pytest.approx(12.0)
    rx.restart_gap_clock()                                      # another pause: the largest gap is kept
    raw.sendto(encode(frame(seq=6)), rx.address)
    deliver(rx, rx.frames + 1, now_ns=2_000_000_000)
    assert rx.max_gap_ms == pytest.approx(12.0) and rx.lost == 0
