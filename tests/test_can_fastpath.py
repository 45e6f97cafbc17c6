"""The compiled CAN codec (messages.py ``_k_*`` kernels, layouts built from the DBC at load) against the
pure-Python reference codec and cantools: the same bytes out, the same values and drop decisions in,
the same errors for bad input; the trusted constructors build the same objects as the dataclasses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.io import messages as M
from motionbridge.io.bridge_port import BridgeCanPort, CommandSent, SensorSet
from motionbridge.io.buses import open_bus
from motionbridge.io.messages import (
    BridgeHeartbeat,
    Codec,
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
    frame_crc,
    load_database,
)

FAST = Codec()
REF = Codec()
REF._fast = False  # every path of REF is the pure-Python reference
MS = FAST.message_set
DB = load_database()
NAMES = ["EStop", "ValveCommand", "Sensors", "BridgeHeartbeat", "NodeHeartbeat"]


def _raws(lay, rng):
    return [int(rng.integers(s.raw_min, s.raw_max + 1)) for s in lay.signals]


def _ref_frame(lay, raws) -> bytes:
    data = bytearray(lay.pack(raws))
    data[0] = frame_crc(lay.frame_id, data)
    return bytes(data)


def _same_message(a, b) -> None:
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def test_the_fast_path_is_on_and_its_layouts_come_from_the_dbc():
    assert FAST._fast and not REF._fast
    for lay in MS.layouts:
        msg = DB.get_message_by_name(lay.name)
        assert lay._np.shape == (5, len(msg.signals))
        assert list(lay._np[M._L_START]) == [s.start for s in msg.signals]
        assert list(lay._np[M._L_WIDTH]) == [s.length for s in msg.signals]
        assert list(lay._np[M._L_SIGNBIT]) == [(1 << (s.length - 1)) if s.is_signed else 0 for s in msg.signals]
        assert list(lay._np[M._L_LO]) == [s.raw_min for s in lay.signals]
        assert list(lay._np[M._L_HI]) == [s.raw_max for s in lay.signals]


@pytest.mark.parametrize("name", NAMES)
def test_compiled_pack_and_decode_equal_the_reference_and_cantools(name):
    lay = MS[name]
    msg = DB.get_message_by_name(name)
    rng = np.random.default_rng(len(name))
    for i in range(300):
        raws = _raws(lay, rng)
        if i < len(lay.signals):  # every signal at its limits once
            raws[i] = lay.signals[i].raw_min if i % 2 else lay.signals[i].raw_max
        ref = _ref_frame(lay, raws)
        out = bytearray(lay.length)
        assert M._k_pack(np.array(raws, dtype=np.int64), lay._np, lay.frame_id, out) == -1
        assert bytes(out) == ref
        body = dict(zip((s.name for s in lay.signals), raws))
        body[lay.signals[0].name] = 0
        assert bytes(out)[1:] == msg.encode(body, scaling=False)[1:]
        for data in (ref, bytearray(ref)):
            st_, got, num, flags = FAST.decode_fast(lay.frame_id, data)
            assert st_ == M._FAST_OK
            assert got.tolist()[1:] == raws[1:] and got[0] == ref[0]
        _same_message(FAST.decode(lay.frame_id, ref), REF.decode(lay.frame_id, ref))


@pytest.mark.parametrize("name", NAMES)
def test_compiled_decode_flags_crc_and_range_like_the_reference(name):
    lay = MS[name]
    rng = np.random.default_rng(100 + len(name))
    seen = set()
    for _ in range(400):
        data = bytearray(rng.integers(0, 256, lay.length, dtype=np.uint8).tobytes())
        if rng.random() < 0.7:  # mostly a valid CRC, so that the range check is reached
            data[0] = frame_crc(lay.frame_id, data)
        st_, raws, _, _ = FAST.decode_fast(lay.frame_id, bytes(data))
        if frame_crc(lay.frame_id, data) != data[0]:
            expected = M._FAST_BAD_CRC
        else:
            assert raws.tolist() == lay.unpack(data)
            expected = M._FAST_OK if lay.first_out_of_range(lay.unpack(data)) is None else M._FAST_OUT_OF_RANGE
        assert st_ == expected
        seen.add(expected)
    assert M._FAST_BAD_CRC in seen and M._FAST_OK in seen


@given(u=st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7), counter=st.integers(0, 255),
       mode=st.sampled_from(list(ValveMode)))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_valve_command_encoding_equals_the_reference(u, counter, mode):
    a = np.array(u)
    ref = REF.encode(ValveCommand(a, mode), counter)
    assert FAST.encode(ValveCommand(a, mode), counter) == ref
    fid, data = FAST.encode_valve_command(a, mode, counter)
    assert isinstance(data, bytearray) and (fid, bytes(data)) == ref


def test_valve_command_rounding_ties_and_limits_equal_the_reference():
    scale = FAST._vc_scale
    for k in (-32767, -32766.5, -1.5, -0.5, 0.5, 1.5, 2.5, 100.5, 32766.5, 32767):
        u = np.full(7, k * scale)
        u = np.clip(u, -1.0, 1.0)
        assert FAST.encode_valve_command(u, ValveMode.ENABLE, 9)[1] == bytearray(REF.encode(ValveCommand(u), 9)[1])


@pytest.mark.parametrize("u, exc, match", [
    (np.r_[np.zeros(6), 1.0 + 1e-12], OutOfRange, "VC_U6"), (np.r_[np.zeros(6), np.nan], ValueError, "finite"),
    (np.zeros(6), ValueError, "7 entries"), (np.r_[-np.inf, np.zeros(6)], ValueError, "finite")])
def test_bad_valve_commands_raise_the_reference_errors(u, exc, match):
    msgs = []
    for codec in (FAST, REF):
        with pytest.raises(exc, match=match) as e:
            codec.encode_valve_command(u, ValveMode.ENABLE, 0)
        msgs.append(str(e.value))
    assert msgs[0] == msgs[1]


def _si(rng, wide=False):
    span = 3.0 if wide else 1.0
    return dict(stroke_m=rng.uniform(-0.2 * span, 1.2 * span, 7), p1_pa=rng.uniform(-1e5, 1.2e6 * span, 7),
                p2_pa=rng.uniform(-1e5, 1.2e6 * span, 7), p_supply_pa=float(rng.uniform(0, 1.5e6 * span)),
                p1_clipped=rng.random(7) < 0.2, p2_clipped=rng.random(7) < 0.2, saturated=rng.random(7) < 0.5,
                safe=rng.random(7) < 0.5, cmd_echo=int(rng.integers(0, 600)),
                node_state=NodeState(int(rng.integers(0, 5))),
                supply_low=bool(rng.random() < 0.5), node_tick=int(rng.integers(0, 2**40)))


def test_sensor_encoding_from_si_equals_the_reference_with_clipping():
    rng = np.random.default_rng(5)
    for i in range(400):
        kw = _si(rng, wide=i % 2 == 1)
        if i % 7 == 0:  # infinities clip like np.clip
            kw["p1_pa"][i % 7] = np.inf
            kw["stroke_m"][(i + 3) % 7] = -np.inf
        counter = i & 0xFF
        ref = REF.encode(REF.sensors_from_si(**kw), counter)
        fid, data = FAST.encode_sensors_si(**kw, counter=counter)
        assert isinstance(data, bytearray) and (fid, bytes(data)) == ref, i


@pytest.mark.parametrize("field, value", [("stroke_m", np.nan), ("p2_pa", np.nan), ("p_supply_pa", np.nan),
                                          ("node_state", 9), ("stroke_m", "short")])
def test_bad_sensor_values_raise_the_reference_errors(field, value):
    kw = _si(np.random.default_rng(1))
    if field == "p_supply_pa" or field == "node_state":
        kw[field] = value
    elif value == "short":
        kw[field] = kw[field][:5]
    else:
        kw[field][2] = value
    errors = []
    for codec in (FAST, REF):
        with pytest.raises(ValueError) as e:
            codec.encode_sensors_si(**kw, counter=0)
        errors.append((type(e.value), str(e.value)))
    assert errors[0] == errors[1]


def test_other_messages_encode_like_the_reference():
    msgs = [EStop(True, EStopReason.WATCHDOG), EStop(False, EStopReason.NONE),
            BridgeHeartbeat(SupervisorCode.ENGAGED, True, 65535),
            NodeHeartbeat(NodeState.TIMEOUT, True, 2**32 - 1, M.DropCounts(1, 2, 3, 4, 5, 6, 7, 65535))]
    for c, m in enumerate(msgs):
        assert FAST.encode(m, c) == REF.encode(m, c)
    for codec in (FAST, REF):  # out of range: the reference's error
        with pytest.raises(OutOfRange, match="NH_NodeTick"):
            codec.encode(NodeHeartbeat(NodeState.INIT, False, 2**70, M.DropCounts()), 0)
        with pytest.raises(OutOfRange, match="BH_Overruns"):
            codec.encode(BridgeHeartbeat(SupervisorCode.OFF, False, 70000), 0)


def _stream(rng, n):
    """A stream of mostly valid frames of every id with the corruptions a receiver must drop."""
    out = []
    counters = {lay.frame_id: 0 for lay in MS.layouts}
    for i in range(n):
        lay = MS.layouts[int(rng.integers(0, len(MS.layouts)))]
        raws = _raws(lay, rng)
        c = counters[lay.frame_id]
        raws[1] = c
        counters[lay.frame_id] = (c + int(rng.choice([1, 1, 1, 1, 2, 0, 200]))) & 0xFF
        data = bytearray(_ref_frame(lay, raws))
        kind = rng.random()
        fd, ext = True, False
        if kind < 0.05:
            data[int(rng.integers(0, len(data)))] ^= int(rng.integers(1, 256))  # a bit error
        elif kind < 0.08:
            data = data[:-1]
        elif kind < 0.10:
            fd = False
        elif kind < 0.12:
            ext = True
        elif kind < 0.20 and lay.name in ("ValveCommand", "Sensors"):  # a valid CRC over an invalid value
            data[2 if lay.name == "ValveCommand" else 3] |= 0x07
            data[0] = frame_crc(lay.frame_id, data)
        out.append((lay.frame_id, bytes(data) if i % 2 else data, fd, ext))
    return out


def test_the_frame_checker_decides_and_decodes_like_the_reference():
    rng = np.random.default_rng(8)
    accept = ("ValveCommand", "Sensors", "EStop", "BridgeHeartbeat", "NodeHeartbeat")
    fast = FrameChecker(FAST, accept, timeouts_s={"ValveCommand": 0.02})
    ref = FrameChecker(REF, accept, timeouts_s={"ValveCommand": 0.02})
    for k, (fid, data, fd, ext) in enumerate(_stream(rng, 4000)):
        t = k * 1e-3
        a = fast.check(fid, data, t, is_fd=fd, is_extended=ext)
        b = ref.check(fid, data, t, is_fd=fd, is_extended=ext)
        assert (a is None) == (b is None), k
        if a is not None:
            assert (a.counter, a.lost, a.frame_id, a.name) == (b.counter, b.lost, b.frame_id, b.name)
            _same_message(a.message, b.message)
        assert fast.poll_timeouts(t) == ref.poll_timeouts(t)
    assert fast.drops == ref.drops
    d = fast.drops
    assert d.bad_crc and d.bad_format and d.out_of_range and d.repeated and d.stale and d.lost
    assert fast.accepted == ref.accepted > 1000


def test_the_checker_takes_any_buffer_like_the_reference():
    fid, data = FAST.encode(ValveCommand(np.linspace(-1, 1, 7)), 3)
    for buf in (data, bytearray(data), memoryview(data), np.frombuffer(data, dtype=np.uint8)):
        a = FrameChecker(FAST, ("ValveCommand",)).check(fid, buf, 0.0)
        b = FrameChecker(REF, ("ValveCommand",)).check(fid, buf, 0.0)
        _same_message(a.message, b.message)


def test_trusted_constructors_build_the_dataclasses_objects():
    assert "__post_init__" not in vars(Sensors)  # Sensors._from_checked relies on it
    fid, data = FAST.encode_sensors_si(**_si(np.random.default_rng(2)), counter=4)
    a = FrameChecker(FAST, ("Sensors",)).check(fid, data, 0.0)
    b = FrameChecker(REF, ("Sensors",)).check(fid, data, 0.0)
    for obj in (a, a.message):
        assert set(vars(obj)) == {f.name for f in dataclasses.fields(obj)}
    _same_message(a.message, b.message)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.message.cmd_echo = 1
    u = FAST.decode(*FAST.encode(ValveCommand(np.full(7, 0.25)), 0)).u
    assert not u.flags.writeable and u.dtype == np.float64


def test_the_bridge_port_objects_are_complete_dataclasses():
    port = BridgeCanPort(open_bus("virtual", "fastpath-port"))
    other = open_bus("virtual", "fastpath-port")
    try:
        sent = port.send_commands(np.zeros(7), True, 0.0)
        ss = port.receive(0.0)
        for obj, cls in ((sent, CommandSent), (ss, SensorSet)):
            assert type(obj) is cls and set(vars(obj)) == {f.name for f in dataclasses.fields(cls)}
        assert sent.counter == 0 and sent.heartbeat_sent and not sent.estop_sent and sent.mode is ValveMode.ENABLE
        assert ss.sensors is None and ss.stale and math.isinf(ss.age_s) and ss.frames_new == 0
        with pytest.raises(dataclasses.FrozenInstanceError):
            ss.stale = False
        frames = [other.recv(0.0) for _ in range(2)]
        assert [type(f.data) for f in frames] == [bytearray, bytearray]
        _same_message(FAST.decode(frames[1].arbitration_id, frames[1].data), ValveCommand(np.zeros(7)))
    finally:
        port.close()
        other.shutdown()


def test_checked_messages_own_their_arrays_across_frames():
    """The checker decodes into its own buffers where no message keeps them: every accepted message's
    arrays stay as decoded after later frames, and a ValveCommand is exactly codec.decode_checked's."""
    rng = np.random.default_rng(11)
    accept = ("ValveCommand", "Sensors", "EStop", "BridgeHeartbeat", "NodeHeartbeat")
    chk = FrameChecker(FAST, accept)
    kept = []
    for k, (fid, data, fd, ext) in enumerate(_stream(rng, 3000)):
        a = chk.check(fid, data, k * 1e-3, is_fd=fd, is_extended=ext)
        if a is not None:
            m = a.message
            arrays = {f.name: getattr(m, f.name) for f in dataclasses.fields(m)
                      if isinstance(getattr(m, f.name), np.ndarray)}
            kept.append((m, {n: v.copy() for n, v in arrays.items()}))
            if isinstance(m, ValveCommand):
                st, raws, num, flags = FAST.decode_fast(fid, data)
                ref = FAST.decode_checked(FAST.vc, raws, num, flags)
                _same_message(m, ref)
                assert not m.u.flags.writeable
    assert sum(isinstance(m, Sensors) for m, _ in kept) > 50 and sum(isinstance(m, ValveCommand) for m, _ in kept) > 50
    for m, arrays in kept:
        for n, v in arrays.items():
            assert getattr(m, n).tobytes() == v.tobytes(), n
