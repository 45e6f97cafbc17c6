"""The CAN message set: the DBC, the codec against cantools (both directions), the CRC against AUTOSAR's check
values and a bitwise CRC, counters against a hand-written spec, malformed frames, the frame checker."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.io.messages import (
    DROP_SIGNALS,
    BridgeHeartbeat,
    Codec,
    DropCounts,
    DropReason,
    EStop,
    EStopReason,
    FrameChecker,
    NodeHeartbeat,
    NodeState,
    OutOfRange,
    Sensors,
    SupervisorCode,
    ValveCommand,
    ValveMode,
    crc8h2f,
    isolation_mask,
    frame_crc,
    load_database,
    load_message_set,
)

CODEC = Codec()
MS = CODEC.message_set
DB = load_database()


# ---------------------------------------------------------------- CRC
def crc8h2f_bitwise(data: bytes) -> int:
    """Independent bit-by-bit CRC8H2F (poly 0x2F, init 0xFF, xorout 0xFF, MSB first)."""
    crc = 0xFF
    for b in data:
        for i in range(7, -1, -1):
            bit = (b >> i) & 1
            top = (crc >> 7) & 1
            crc = (crc << 1) & 0xFF
            if top ^ bit:
                crc ^= 0x2F
    return crc ^ 0xFF


@pytest.mark.parametrize("hexdata, expected", [
    # AUTOSAR SWS CRC Library, CRC8H2F check values
    ("00000000", 0x12), ("F20183", 0xC2), ("0FAA0055", 0xC6), ("00FF5511", 0x77),
    ("332255AABBCCDDEEFF", 0x11), ("926B55", 0x33), ("FFFFFFFF", 0x6C),
])
def test_crc8h2f_autosar_vectors(hexdata, expected):
    assert crc8h2f(bytes.fromhex(hexdata)) == expected
    assert crc8h2f_bitwise(bytes.fromhex(hexdata)) == expected


def test_crc8h2f_check_value():
    # AUTOSAR's check value of CRC8H2F is for "123456789" 0xDF (0x12 is its value for 00 00 00 00, above)
    assert crc8h2f(b"123456789") == 0xDF == crc8h2f_bitwise(b"123456789")
    assert crc8h2f(b"12345", final_xor=False) ^ 0xFF == crc8h2f(b"12345")
    assert crc8h2f(b"6789", crc8h2f(b"12345", final_xor=False)) == 0xDF  # continued


@given(st.binary(min_size=0, max_size=80))
@settings(max_examples=200)
def test_crc_table_matches_bitwise(data):
    assert crc8h2f(data) == crc8h2f_bitwise(data)


@given(st.integers(0, 0x7FF), st.binary(min_size=2, max_size=64))
@settings(max_examples=100)
def test_frame_crc_covers_id_and_payload(fid, data):
    expected = crc8h2f_bitwise(bytes([fid & 0xFF, fid >> 8]) + data[1:])
    assert frame_crc(fid, data) == expected


# ---------------------------------------------------------------- the DBC
def test_dbc_layout_invariants():
    names = MS.names
    assert set(names) == {"EStop", "ValveCommand", "Sensors", "BridgeHeartbeat", "NodeHeartbeat"}
    ids = {m.name: m.frame_id for m in MS.layouts}
    # safety-relevant first: lower id = higher priority
    assert ids["EStop"] < ids["ValveCommand"] < ids["Sensors"] < ids["BridgeHeartbeat"] < ids["NodeHeartbeat"]
    for m in MS.layouts:
        assert m.is_fd and m.brs
        assert m.length in (8, 12, 16, 20, 24, 32, 48, 64)
        assert m.signals[0].name.endswith("_CRC") and m.signals[1].name.endswith("_Counter")
        used = sum(s.length_bits for s in m.signals)
        assert used <= 8 * m.length
    # the encoder resolution and the stroke range (1.15 m outer, 0.85 m middle) fit
    pos = MS["Sensors"].spec("SN_Pos0")
    assert pos.scale == pytest.approx(1e-5)
    assert pos.raw_max * pos.scale > 1.15 + 0.1 and pos.raw_min * pos.scale < -0.1
    p1 = MS["Sensors"].spec("SN_P1_0")
    assert p1.raw_max * p1.scale > 1.101e6  # 10 bar gauge sensors, absolute
    assert len(DROP_SIGNALS) == len(DropReason)


def test_message_set_matches_cantools_database():
    for msg in DB.messages:
        lay = MS[msg.name]
        assert lay.frame_id == msg.frame_id and lay.length == msg.length
        assert [s.name for s in lay.signals] == [s.name for s in msg.signals]
        for spec, sig in zip(lay.signals, msg.signals):
            assert (spec.start_bit, spec.length_bits, spec.signed) == (sig.start, sig.length, sig.is_signed)


def _raw_strategy(layout):
    return st.tuples(*(st.integers(s.raw_min, s.raw_max) for s in layout.signals))


@pytest.mark.parametrize("name", ["EStop", "ValveCommand", "Sensors", "BridgeHeartbeat", "NodeHeartbeat"])
def test_every_signal_at_its_limits_round_trips_against_cantools(name):
    lay = MS[name]
    msg = DB.get_message_by_name(name)
    for k, spec in enumerate(lay.signals):
        for raw in (spec.raw_min, spec.raw_max, (spec.raw_min + spec.raw_max) // 2):
            raws = [s.raw_min if i != k else raw for i, s in enumerate(lay.signals)]
            data = lay.pack(raws)
            assert lay.unpack(data) == raws
            dec = msg.decode(data, decode_choices=False, scaling=False)
            assert [dec[s.name] for s in lay.signals] == raws
            phys = msg.decode(data, decode_choices=False)
            assert phys[spec.name] == pytest.approx(raw * spec.scale + spec.offset, rel=1e-12, abs=1e-12)
            assert data == msg.encode({s.name: r for s, r in zip(lay.signals, raws)}, scaling=False)


@pytest.mark.parametrize("name", ["ValveCommand", "Sensors", "NodeHeartbeat"])
def test_random_raws_pack_like_cantools(name):
    lay = MS[name]
    msg = DB.get_message_by_name(name)

    @given(_raw_strategy(lay))
    @settings(max_examples=60)
    def check(raws):
        data = lay.pack(list(raws))
        assert data == msg.encode(dict(zip((s.name for s in lay.signals), raws)), scaling=False)
        assert lay.unpack(data) == list(raws)

    check()


def test_pack_rejects_raw_outside_range():
    lay = MS["ValveCommand"]
    raws = [0] * len(lay.signals)
    raws[lay.index("VC_Mode")] = 2
    with pytest.raises(OutOfRange, match="VC_Mode"):
        lay.pack(raws)


# ---------------------------------------------------------------- typed round trips
def _sensors(stroke=None, p1=None, p2=None, ps=9e5, flags=False, **kw):
    f = np.full(7, flags)
    return Sensors(
        stroke_m=np.zeros(7) if stroke is None else np.asarray(stroke, float),
        p1_pa=np.full(7, 5e5) if p1 is None else np.asarray(p1, float),
        p2_pa=np.full(7, 5e5) if p2 is None else np.asarray(p2, float),
        p_supply_pa=ps, p1_clipped=f, p2_clipped=~f, saturated=f, safe=~f,
        cmd_echo=kw.get("cmd_echo", 7), node_state=kw.get("node_state", NodeState.ACTIVE),
        supply_low=kw.get("supply_low", True), node_tick=kw.get("node_tick", 2**32 - 1))


def test_valve_command_limits_round_trip():
    for u in ([-1.0] * 7, [1.0] * 7, [0.0] * 7, np.linspace(-1, 1, 7)):
        for mode in ValveMode:
            fid, data = CODEC.encode(ValveCommand(np.array(u), mode), 255)
            back = CODEC.decode(fid, data)
            assert back.mode == mode
            np.testing.assert_allclose(back.u, u, atol=0.5 / 32767)
            assert abs(back.u).max() <= 1.0


def test_sensors_limits_round_trip():
    pos = MS["Sensors"].spec("SN_Pos0")
    p = MS["Sensors"].spec("SN_P1_0")
    lo, hi = pos.raw_min * pos.scale, pos.raw_max * pos.scale
    s = _sensors(stroke=[lo, hi, 0.0, 1.15, 0.85, 1e-5, -1e-5], p1=[0.0, p.raw_max * p.scale, 1e5, 2e5, 3e5, 4e5, 5e5],
                 p2=[p.raw_max * p.scale] * 7, ps=p.raw_max * p.scale)
    for flags in (False, True):
        s = _sensors(stroke=s.stroke_m, p1=s.p1_pa, p2=s.p2_pa, ps=s.p_supply_pa, flags=flags)
        fid, data = CODEC.encode(s, 0)
        back = CODEC.decode(fid, data)
        np.testing.assert_allclose(back.stroke_m, s.stroke_m, atol=0.5e-5)
        np.testing.assert_allclose(back.p1_pa, s.p1_pa, atol=10.0)
        np.testing.assert_allclose(back.p2_pa, s.p2_pa, atol=10.0)
        assert back.p_supply_pa == pytest.approx(s.p_supply_pa, abs=10.0)
        for a in ("p1_clipped", "p2_clipped", "saturated", "safe"):
            np.testing.assert_array_equal(getattr(back, a), getattr(s, a))
        assert (back.cmd_echo, back.node_state, back.supply_low, back.node_tick) == (7, NodeState.ACTIVE, True, 2**32 - 1)
        # and cantools reads the same physical values
        phys = DB.decode_message(fid, data, decode_choices=False)
        assert [phys[f"SN_Pos{i}"] for i in range(7)] == pytest.approx(list(back.stroke_m), abs=1e-12)


def test_heartbeats_and_estop_round_trip():
    for st_ in SupervisorCode:
        fid, data = CODEC.encode(BridgeHeartbeat(st_, True, 65535), 1)
        assert CODEC.decode(fid, data) == BridgeHeartbeat(st_, True, 65535)
    for r in EStopReason:
        for a in (False, True):
            fid, data = CODEC.encode(EStop(a, r), 2)
            assert CODEC.decode(fid, data) == EStop(a, r)
    drops = DropCounts(1, 2, 3, 4, 5, 6, 7, 65535)
    for ns in NodeState:
        fid, data = CODEC.encode(NodeHeartbeat(ns, True, 2**32 - 1, drops), 3)
        assert CODEC.decode(fid, data) == NodeHeartbeat(ns, True, 2**32 - 1, drops)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(list(NodeState)), st.booleans(), st.integers(0, 2**32 - 1),
       st.lists(st.integers(0, 65535), min_size=8, max_size=8), st.integers(0, 255))
def test_node_heartbeat_direct_encode_is_the_message_encode(state, low, tick, drops, counter):
    """The valve node's direct heartbeat encoder = encode(NodeHeartbeat(...)), byte for byte, and cantools
    reads the fields back from the payload."""
    fid, data = CODEC.encode_node_heartbeat(state, low, tick, drops, counter)
    fid2, data2 = CODEC.encode(NodeHeartbeat(state, low, tick, DropCounts(*drops)), counter)
    assert fid == fid2 and bytes(data) == bytes(data2)
    vals = DB.get_message_by_name("NodeHeartbeat").decode(bytes(data), decode_choices=False)
    assert (vals["NH_State"], vals["NH_SupplyLow"], vals["NH_NodeTick"]) == (int(state), int(low), tick)
    assert [vals[n] for n in DROP_SIGNALS] == drops


def test_node_heartbeat_direct_encode_rejects_what_the_message_encode_rejects():
    with pytest.raises(OutOfRange):
        CODEC.encode_node_heartbeat(NodeState.ACTIVE, False, 1, [0] * 7 + [65536], 0)
    with pytest.raises(OutOfRange):
        CODEC.encode(NodeHeartbeat(NodeState.ACTIVE, False, 1, DropCounts(*([0] * 7 + [65536]))), 0)
    with pytest.raises(ValueError, match="counter"):
        CODEC.encode_node_heartbeat(NodeState.ACTIVE, False, 1, [0] * 8, 256)
    with pytest.raises(ValueError, match="8 drop counters, got 9"):
        CODEC.encode_node_heartbeat(NodeState.ACTIVE, False, 1, [0] * 9, 0)


@pytest.mark.parametrize("u", [[1.0001] + [0.0] * 6, [0.0] * 6 + [-1.5]])
def test_encode_rejects_command_out_of_range(u):
    with pytest.raises(OutOfRange, match="VC_U"):
        CODEC.encode(ValveCommand(np.array(u)), 0)


def test_bad_values_rejected_at_construction_and_encode():
    with pytest.raises(ValueError, match="finite"):
        ValveCommand.checked(np.array([math.nan] + [0.0] * 6))
    with pytest.raises(ValueError, match="7 entries"):
        ValveCommand.checked(np.zeros(6))
    with pytest.raises(ValueError, match="counter"):
        CODEC.encode(ValveCommand(np.zeros(7)), 256)
    with pytest.raises(OutOfRange):
        CODEC.encode(_sensors(p1=[-100.0] + [5e5] * 6), 0)
    with pytest.raises(OutOfRange):
        CODEC.encode(_sensors(stroke=[6.0] + [0.0] * 6), 0)
    with pytest.raises(OutOfRange, match="finite"):
        CODEC.encode(_sensors(p2=[math.nan] + [5e5] * 6), 0)
    with pytest.raises(OutOfRange):
        CODEC.encode(BridgeHeartbeat(SupervisorCode.OFF, False, 70000), 0)


def test_sensors_from_si_clamps_and_flags():
    p = MS["Sensors"].spec("SN_P1_0")
    top = p.raw_max * p.scale
    s = CODEC.sensors_from_si(np.zeros(7), [top + 1e4] + [5e5] * 6, [-5.0] + [5e5] * 6, 2e7, np.zeros(7, bool),
                              np.zeros(7, bool), np.zeros(7, bool), np.zeros(7, bool), 300, NodeState.SAFE, False, 5)
    assert s.p1_pa[0] == top and s.p1_clipped[0] and not s.p1_clipped[1]
    assert s.p2_pa[0] == 0.0 and s.p2_clipped[0]
    assert s.cmd_echo == 300 & 0xFF
    CODEC.encode(s, 0)  # encodable


# ---------------------------------------------------------------- the checker
def _vc_frames(n, start=0, u=0.25):
    return [CODEC.encode(ValveCommand(np.full(7, u)), (start + i) & 0xFF) for i in range(n)]


def _checker():
    return FrameChecker(CODEC, ("ValveCommand", "EStop", "BridgeHeartbeat"), timeouts_s={"ValveCommand": 0.02})


def test_checker_accepts_a_clean_stream_through_the_wrap():
    ch = _checker()
    for i, (fid, data) in enumerate(_vc_frames(600, start=200)):
        acc = ch.check(fid, data, i * 1e-3)
        assert acc is not None and acc.lost == 0 and acc.counter == (200 + i) & 0xFF
    assert ch.drops == DropCounts() and ch.accepted == 600


def test_checker_counts_lost_frames_and_keeps_the_next():
    ch = _checker()
    frames = _vc_frames(20)
    kept = [f for i, f in enumerate(frames) if i not in (3, 7, 8, 9)]
    out = [ch.check(fid, d, 0.0) for fid, d in kept]
    assert all(a is not None for a in out)
    assert [a.lost for a in out if a.lost] == [1, 3]
    assert ch.drops.lost == 4 and ch.drops.dropped == 0


def test_checker_drops_repeated_and_stale():
    ch = _checker()
    frames = _vc_frames(10)
    for fid, d in frames[:6]:
        assert ch.check(fid, d, 0.0) is not None
    assert ch.check(*frames[5], 0.0) is None  # repeated
    assert ch.check(*frames[2], 0.0) is None  # older: stale
    assert ch.check(*frames[6], 0.0) is not None
    assert ch.drops.repeated == 1 and ch.drops.stale == 1 and ch.drops.lost == 0


def test_checker_drops_every_kind_of_malformed_frame():
    ch = _checker()
    fid, data = _vc_frames(1)[0]
    assert ch.check(fid, data[:-1], 0.0) is None  # wrong length
    assert ch.check(fid, data + b"\0\0\0\0", 0.0) is None
    assert ch.check(fid, data, 0.0, is_fd=False) is None  # classic frame with this id
    assert ch.check(fid, data, 0.0, is_extended=True) is None
    assert ch.check(fid, data, 0.0, is_remote=True) is None
    assert ch.check(fid, data, 0.0, is_error=True) is None
    assert ch.drops.bad_format == 6
    assert ch.check(0x555, data, 0.0) is None  # not in the DBC
    sid, sdata = CODEC.encode(_sensors(), 0)
    assert ch.check(sid, sdata, 0.0) is None  # in the DBC, but not received on this side
    assert ch.drops.unknown_id == 2
    bad = bytearray(data)
    bad[5] ^= 0x10
    assert ch.check(fid, bytes(bad), 0.0) is None
    # 8 bytes of this payload under the (8-byte) heartbeat's id: the id is in the CRC
    assert ch.check(MS["BridgeHeartbeat"].frame_id, data[:8], 0.0) is None
    assert ch.drops.bad_crc == 2 and ch.drops.bad_format == 6
    # a frame with a valid CRC but an invalid value (mode 2; raw -32768)
    for offset, value in ((2, b"\x02"), (4, b"\x00\x80")):  # VC_Mode = 2; VC_U0 raw = -32768
        raw = bytearray(data)
        raw[offset:offset + len(value)] = value
        raw[0] = frame_crc(fid, raw)
        assert ch.check(fid, bytes(raw), 0.0) is None
    assert ch.drops.out_of_range == 2
    assert ch.check(fid, data, 0.0) is not None  # the stream itself is fine
    assert ch.drops.dropped == 6 + 2 + 2 + 2


def test_every_single_byte_error_is_caught_by_the_crc():
    """A degree-8 CRC with a constant term detects every burst of length <= 8: exhaustively, every
    value of every byte of a 64-byte sensor frame."""
    fid, data = CODEC.encode(_sensors(stroke=np.linspace(0, 1, 7)), 77)
    for pos in range(len(data)):
        for x in range(1, 256):
            bad = bytearray(data)
            bad[pos] ^= x
            assert frame_crc(fid, bad) != bad[0], (pos, x)


def test_timeout_counts_once_and_resynchronises():
    ch = _checker()
    frames = _vc_frames(100)
    for i in range(10):
        ch.check(*frames[i], i * 1e-3)
    assert ch.poll_timeouts(0.025) == []  # 16 ms since the last: inside the 20 ms
    assert ch.poll_timeouts(0.031) == ["ValveCommand"]
    assert ch.poll_timeouts(0.040) == []  # once per silence
    assert ch.drops.timeouts == 1
    # after the timeout the next frame is accepted whatever its counter (a restarted sender)
    acc = ch.check(*frames[3], 0.05)
    assert acc is not None and acc.lost == 0
    assert ch.age_s("ValveCommand", 0.06) == pytest.approx(0.01)
    assert math.isinf(ch.age_s("EStop", 0.06))


@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=64), st.booleans(), st.booleans())
@settings(max_examples=400)
def test_fuzz_checker_never_raises_and_accepts_only_valid_values(fid, data, is_fd, ext):
    ch = FrameChecker(CODEC, MS.names)
    acc = ch.check(fid, data, 0.0, is_fd=is_fd, is_extended=ext)
    if acc is None:
        assert ch.drops.dropped == 1
    else:
        lay = MS.by_id(fid)
        assert len(data) == lay.length and frame_crc(fid, data) == data[0]
        fid2, data2 = CODEC.encode(acc.message, acc.counter)
        assert fid2 == fid


@given(st.sampled_from(["ValveCommand", "Sensors", "NodeHeartbeat", "EStop", "BridgeHeartbeat"]), st.data())
@settings(max_examples=300)
def test_fuzz_corrupted_valid_frames(name, data):
    """Valid frames with random corruption: dropped (nearly always, by the CRC) or, when the CRC collides,
    decoded to in-range values only; never an exception."""
    lay = MS[name]
    raws = data.draw(_raw_strategy(lay))
    payload = bytearray(lay.pack(list(raws)))
    payload[0] = frame_crc(lay.frame_id, payload)
    n = data.draw(st.integers(1, 8))
    for _ in range(n):
        pos = data.draw(st.integers(0, lay.length - 1))
        payload[pos] ^= data.draw(st.integers(1, 255))
    ch = FrameChecker(CODEC, MS.names)
    acc = ch.check(lay.frame_id, bytes(payload), 0.0)
    if acc is not None:
        assert lay.first_out_of_range(lay.unpack(payload)) is None


def test_fuzz_decoders_on_valid_frames_match_cantools():
    rng = np.random.default_rng(3)
    lay = MS["Sensors"]
    msg = DB.get_message_by_name("Sensors")
    for _ in range(200):
        raws = [int(rng.integers(s.raw_min, s.raw_max + 1)) for s in lay.signals]
        payload = bytearray(lay.pack(raws))
        payload[0] = frame_crc(lay.frame_id, payload)
        s = CODEC.decode(lay.frame_id, bytes(payload))
        ref = msg.decode(bytes(payload), decode_choices=False)
        np.testing.assert_allclose(s.stroke_m, [ref[f"SN_Pos{i}"] for i in range(7)], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.p1_pa, [ref[f"SN_P1_{i}"] for i in range(7)], rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.p2_pa, [ref[f"SN_P2_{i}"] for i in range(7)], rtol=0, atol=1e-9)
        assert s.node_tick == ref["SN_NodeTick"] and s.cmd_echo == ref["SN_CmdEcho"]
        np.testing.assert_array_equal(s.safe, [bool(ref[f"SN_Safe{i}"]) for i in range(7)])


def test_load_message_set_from_a_path_equals_shipped(tmp_path):
    from motionbridge.io.messages import dbc_path

    other = load_message_set(dbc_path())
    assert [m.name for m in other.layouts] == list(MS.names)


def test_a_valid_payload_under_another_id_of_the_same_length_fails_the_crc():
    fid, data = CODEC.encode(EStop(False, EStopReason.NONE), 0)
    bh = MS["BridgeHeartbeat"]
    assert bh.length == len(data) and bh.frame_id != fid
    ch = FrameChecker(CODEC, MS.names)
    assert ch.check(bh.frame_id, data, 0.0) is None and ch.drops.bad_crc == 1
    assert ch.check(fid, data, 0.0) is not None


# ---------------------------------------------------------------- every message against cantools, both ways
@pytest.mark.parametrize("name", ["EStop", "ValveCommand", "Sensors", "BridgeHeartbeat", "NodeHeartbeat"])
def test_every_message_decodes_cantools_frames_and_encodes_them_back(name):
    """cantools encodes random raw values (CRC and counter set here as the DBC's comments say) -> the codec
    decodes the typed message, whose physical values are cantools' decode; the codec encodes that message
    with the frame's counter -> the same bytes cantools encoded."""
    lay = MS[name]
    msg = DB.get_message_by_name(name)
    enum_of = {"VC_Mode": ValveMode, "SN_NodeState": NodeState, "NH_State": NodeState, "BH_State": SupervisorCode,
               "ES_Reason": EStopReason}

    def member_ok(raws):  # raw values the DBC's range allows but the enum does not are excluded
        return all(r in {int(m) for m in enum_of[s.name]} for s, r in zip(lay.signals, raws) if s.name in enum_of)

    @given(_raw_strategy(lay).filter(member_ok))
    @settings(max_examples=40, deadline=None)
    def check(raws):
        raws = list(raws)
        raws[0] = 0
        data = bytearray(msg.encode(dict(zip((s.name for s in lay.signals), raws)), scaling=False))
        data[0] = crc8h2f_bitwise(bytes([lay.frame_id & 0xFF, lay.frame_id >> 8]) + bytes(data[1:]))
        typed = CODEC.decode(lay.frame_id, bytes(data))
        phys = msg.decode(bytes(data), decode_choices=False)
        if name == "Sensors":
            for attr, sig in (("stroke_m", "SN_Pos"), ("p1_pa", "SN_P1_"), ("p2_pa", "SN_P2_")):
                np.testing.assert_allclose(getattr(typed, attr), [phys[f"{sig}{i}"] for i in range(7)], rtol=1e-15)
            for attr, sig in (("p1_clipped", "SN_P1Clip"), ("p2_clipped", "SN_P2Clip"), ("saturated", "SN_Sat"),
                              ("safe", "SN_Safe"), ("isolated", "SN_Iso")):
                assert getattr(typed, attr).tolist() == [bool(phys[f"{sig}{i}"]) for i in range(7)]
            assert typed.p_supply_pa == pytest.approx(phys["SN_PSupply"], rel=1e-15)
            assert (typed.cmd_echo, int(typed.node_state), typed.supply_low, typed.node_tick) == (
                phys["SN_CmdEcho"], phys["SN_NodeState"], bool(phys["SN_SupplyLow"]), phys["SN_NodeTick"])
        elif name == "ValveCommand":
            np.testing.assert_allclose(typed.u, [phys[f"VC_U{i}"] for i in range(7)], rtol=1e-15)
            assert (int(typed.mode), isolation_mask(typed.isolate), typed.iso_reset) == (
                phys["VC_Mode"], phys["VC_Isolate"], bool(phys["VC_IsoReset"]))
        fid, again = CODEC.encode(typed, raws[1])
        assert fid == lay.frame_id and again == bytes(data)

    check()


def test_valve_command_rounds_half_to_even_and_keeps_its_limits():
    """raw = rint(u / scale): ties go to the even raw value; +-1 are the raw range's ends (+-32767)."""
    vc = MS["ValveCommand"]
    scale = vc.spec("VC_U0").scale
    u = np.array([0.5 * scale, 1.5 * scale, -2.5 * scale, 1.0, -1.0, 0.0, 1e-9])
    fid, data = CODEC.encode_valve_command(u, ValveMode.ENABLE, 9)
    raws = DB.decode_message(fid, bytes(data), decode_choices=False, scaling=False)
    assert [raws[f"VC_U{i}"] for i in range(7)] == [0, 2, -2, 32767, -32767, 0, 0]


@pytest.mark.parametrize("make", [bytes, bytearray, memoryview, lambda d: np.frombuffer(d, dtype=np.uint8)])
def test_the_checker_takes_any_buffer(make):
    u = np.linspace(-1, 1, 7)
    fid, data = CODEC.encode(ValveCommand(u), 3)
    ch = FrameChecker(CODEC, ("ValveCommand",))
    acc = ch.check(fid, make(data), 0.0)
    assert acc is not None and acc.counter == 3
    np.testing.assert_allclose(acc.message.u, u, atol=0.5 * MS["ValveCommand"].spec("VC_U0").scale)
    _, later = CODEC.encode(ValveCommand(u), 5)  # counter arithmetic on Python ints: one frame lost
    assert ch.check(fid, make(later), 1e-3).lost == 1


def test_decoded_messages_own_their_arrays():
    ch = FrameChecker(CODEC, ("Sensors", "ValveCommand"))
    a = ch.check(*CODEC.encode(_sensors(stroke=np.full(7, 0.1)), 0), 0.0).message
    b = ch.check(*CODEC.encode(_sensors(stroke=np.full(7, 0.2)), 1), 0.0).message
    assert a.stroke_m.tolist() == [0.1] * 7 and b.stroke_m.tolist() == [0.2] * 7
    v = ch.check(*CODEC.encode(ValveCommand(np.full(7, 0.25)), 0), 0.0).message
    assert not v.u.flags.writeable and v.u.dtype == np.float64


# ---------------------------------------------------------------- counters against a hand-written spec
# Each row: the counters of a ValveCommand stream as received, and what the checker does with each
# (A = accepted with that many frames lost before it, R = repeated, S = stale), from the rules in
# FrameChecker's docstring: d = (c - last accepted) mod 256; d == 0 R; d >= 128 S; else accepted, d - 1 lost.
_COUNTER_SPEC = [
    ([0, 1, 2, 3], ["A0", "A0", "A0", "A0"]),
    ([254, 255, 0, 1], ["A0", "A0", "A0", "A0"]),  # the wrap
    ([10, 10, 11], ["A0", "R", "A0"]),
    ([10, 12, 17], ["A0", "A1", "A4"]),
    ([10, 9, 11], ["A0", "S", "A0"]),  # one behind: an old, delayed frame
    ([10, 137, 138], ["A0", "A126", "A0"]),  # 127 ahead: still a gap
    ([10, 138, 11], ["A0", "S", "A0"]),  # 128 ahead = 128 behind: stale
    ([200, 72, 201], ["A0", "S", "A0"]),
    ([5, 5, 5, 6], ["A0", "R", "R", "A0"]),
]


@pytest.mark.parametrize("counters, expected", _COUNTER_SPEC)
def test_counter_sequences_follow_the_spec(counters, expected):
    ch = FrameChecker(CODEC, ("ValveCommand",))
    got = []
    for c in counters:
        acc = ch.check(*CODEC.encode(ValveCommand(np.zeros(7)), c), 0.0)
        got.append(f"A{acc.lost}" if acc is not None else None)
    drops = ch.drops
    assert [g is not None for g in got] == [e.startswith("A") for e in expected]
    assert [g for g in got if g] == [e for e in expected if e.startswith("A")]
    assert drops.repeated == expected.count("R") and drops.stale == expected.count("S")
    assert drops.lost == sum(int(e[1:]) for e in expected if e.startswith("A"))


def test_a_resync_accepts_the_next_counter_whatever_it_is():
    ch = FrameChecker(CODEC, ("ValveCommand",))
    for c in (10, 11):
        assert ch.check(*CODEC.encode(ValveCommand(np.zeros(7)), c), 0.0) is not None
    ch.resync("ValveCommand")
    acc = ch.check(*CODEC.encode(ValveCommand(np.zeros(7)), 11), 0.0)  # would be REPEATED without it
    assert acc is not None and acc.lost == 0 and ch.drops == DropCounts()


def test_drop_counts_order_and_totals():
    d = DropCounts.from_list(range(8))
    assert d.as_list() == list(range(8)) and d.dropped == sum(range(6))
    assert d.as_dict() == {r.name.lower(): i for i, r in enumerate(DropReason)}


def test_out_of_range_raw_values_are_dropped_with_a_valid_crc():
    ch = FrameChecker(CODEC, ("Sensors",))
    lay = MS["Sensors"]
    raws = [s.raw_min for s in lay.signals]
    i = lay.index("SN_NodeState")
    raws[i] = lay.signals[i].raw_max + 1  # (a raw value the signal's width carries, beyond its range)
    x = 0
    for r, s in zip(raws, lay.signals):
        x |= (r & s.mask) << s.start_bit
    data = bytearray(x.to_bytes(lay.length, "little"))
    data[0] = frame_crc(lay.frame_id, data)
    assert ch.check(lay.frame_id, data, 0.0) is None and ch.drops.out_of_range == 1
    with pytest.raises(OutOfRange, match="SN_NodeState"):
        CODEC.decode(lay.frame_id, bytes(data))


def test_the_codec_runs_the_same_without_the_jit():
    """NUMBA_DISABLE_JIT=1: the same functions as Python give the same frames and decisions."""
    import json
    import os
    import subprocess
    import sys

    script = (
        "import json, numpy as np\n"
        "from motionbridge.io.messages import Codec, FrameChecker, NodeState, ValveMode, crc8h2f\n"
        "c = Codec(); b7 = np.zeros(7, bool)\n"
        "f1 = c.encode_valve_command(np.linspace(-1, 1, 7), ValveMode.ENABLE, 7, 5, True)\n"
        "f2 = c.encode_sensors_si(np.linspace(-1, 2, 7), np.full(7, 2e6), np.full(7, 5e5), 9e5, b7, b7, b7, b7, 3,"
        " NodeState.ACTIVE, True, 2**33, 4, b7)\n"
        "ch = FrameChecker(c, ('ValveCommand',))\n"
        "acc = ch.check(f1[0], f1[1], 0.0)\n"
        "print(json.dumps([bytes(f1[1]).hex(), bytes(f2[1]).hex(), crc8h2f(b'123456789'), acc.message.u.tolist()]))\n")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    vc_hex, sn_hex, check, u = json.loads(out.stdout.strip().splitlines()[-1])
    b7 = np.zeros(7, bool)
    assert vc_hex == bytes(CODEC.encode_valve_command(np.linspace(-1, 1, 7), ValveMode.ENABLE, 7, 5, True)[1]).hex()
    assert sn_hex == bytes(CODEC.encode_sensors_si(np.linspace(-1, 2, 7), np.full(7, 2e6), np.full(7, 5e5), 9e5, b7, b7,
                                                   b7, b7, 3, NodeState.ACTIVE, True, 2**33, 4, b7)[1]).hex()
    assert check == 0xDF
    assert u == CODEC.decode(*CODEC.encode_valve_command(np.linspace(-1, 1, 7), ValveMode.ENABLE, 7, 5, True)).u.tolist()
