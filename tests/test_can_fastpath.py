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


# ---------------------------------------------------------------- the one-table kernels (_k_enc_vc, _k_enc_sn,
# _k_check): held to the kernels before them (_k_encode_vc, _k_encode_sensors, _k_decode), to the reference
# codec and to the reference checker, over random signals, corruptions and counter sequences
def _result(f, *args, **kw):
    """What a call gives: ("ok", bytes of the frame / the value) or ("raise", type, message)."""
    try:
        out = f(*args, **kw)
    except Exception as e:  # noqa: BLE001 - the exceptions themselves are compared
        return ("raise", type(e), str(e))
    if isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], (bytes, bytearray)):
        return ("ok", out[0], bytes(out[1]), type(out[1]))
    return ("ok", out)


def test_the_sliced_crc_equals_the_reference_crc():
    rng = np.random.default_rng(21)
    t = np.zeros(M._N_WORDS + 2, dtype=np.int64)
    for n in list(range(1, 65)) * 8:
        data = bytearray(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
        t[:] = 0
        for j, b in enumerate(data):
            t[1 + (j >> 3)] |= b << (8 * (j & 7)) if j % 8 != 7 or b < 128 else (b - 256) << 56
        fid = int(rng.integers(0, 0x800))
        assert M._k_crc_at(fid, t, 1, n) == frame_crc(fid, data) == M._k_frame_crc(fid, np.frombuffer(bytes(data), np.uint8))


@pytest.mark.parametrize("name", NAMES)
def test_the_word_packer_and_unpacker_equal_the_reference(name):
    lay = MS[name]
    rng = np.random.default_rng(31 + len(name))
    nsig = len(lay.signals)
    t = np.zeros(5 * nsig + M._N_WORDS + nsig + 1, dtype=np.int64)
    t[:5 * nsig] = lay._np.ravel()
    wo, ro = 5 * nsig, 5 * nsig + M._N_WORDS
    for i in range(300):
        raws = _raws(lay, rng)
        if i < nsig:
            raws[i] = lay.signals[i].raw_min if i % 2 else lay.signals[i].raw_max
        t[ro:ro + nsig] = raws
        assert M._k_pack_at(t, 0, nsig, ro, wo)
        out = bytearray(lay.length)
        M._k_out_at(lay.frame_id, t, wo, out)
        assert bytes(out) == _ref_frame(lay, raws)
        t[ro:ro + nsig] = 0
        assert M._k_unpack_at(t, 0, nsig, wo, ro)
        assert t[ro:ro + nsig].tolist()[1:] == raws[1:]
        bad = list(raws)  # one raw value beyond its range: the packer refuses
        k = int(rng.integers(0, nsig))
        bad[k] = lay.signals[k].raw_max + 1
        t[ro:ro + nsig] = bad
        assert not M._k_pack_at(t, 0, nsig, ro, wo)


_FLOATS = st.one_of(st.floats(-1.5, 1.5), st.sampled_from([np.nan, np.inf, -np.inf, 1.0, -1.0, 0.0, 5e-324]),
                    st.floats(allow_nan=True, allow_infinity=True))


@given(u=st.lists(_FLOATS, min_size=7, max_size=7), counter=st.integers(-2, 258), mode=st.integers(-1, 3),
       iso=st.integers(-1, 129), reset=st.sampled_from([False, True, 0, 1, 2, np.bool_(True)]),
       variant=st.sampled_from(["c", "readonly", "strided", "list", "float32", "short", "2d"]))
@settings(max_examples=400, deadline=None, derandomize=True)
def test_encode_valve_command_equals_the_reference_for_any_input(u, counter, mode, iso, reset, variant):
    a = np.array(u)
    if variant == "readonly":
        a.setflags(write=False)
    elif variant == "strided":
        a = np.repeat(a, 2)[::2]
    elif variant == "list":
        a = list(u)
    elif variant == "float32":
        with np.errstate(over="ignore", invalid="ignore"):
            a = a.astype(np.float32)
    elif variant == "short":
        a = a[:6]
    elif variant == "2d":
        a = a.reshape(1, 7)
    m = ValveMode(mode) if mode in (0, 1) and counter % 2 else mode
    fast = _result(FAST.encode_valve_command, a, m, counter, iso, reset)
    # the general path = the previous release's encode_valve_command, verbatim: the same bytes, the same
    # error for every input (with several faults at once, its first; the pure reference may name another)
    assert fast == _result(FAST._encode_valve_command_ref, a, m, counter, iso, reset)
    ref = _result(REF.encode_valve_command, a, m, counter, iso, reset)
    assert fast[0] == ref[0] and (fast[0] == "raise" or fast == ref)
    if fast[0] == "ok":
        assert fast[3] is bytearray
        expected = REF.encode(ValveCommand(np.asarray(a, dtype=float), m, M.isolation_bits(iso), reset), counter)
        assert fast[1:3] == expected


def test_the_valve_command_kernel_equals_the_previous_kernel():
    rng = np.random.default_rng(41)
    vc = FAST.vc
    for i in range(2000):
        u = rng.uniform(-1.2, 1.2, 7)
        if i % 5 == 0:
            u[int(rng.integers(0, 7))] = rng.choice([np.nan, np.inf, 1.0, -1.0])
        c, mode, iso, reset = int(rng.integers(0, 256)), int(rng.integers(0, 2)), int(rng.integers(0, 128)), i % 2
        a, b = bytearray(vc.length), bytearray(vc.length)
        sa = M._k_enc_vc(u, c, mode, iso, reset, FAST._vc_tab, a)
        sb = M._k_encode_vc(u, c, mode, FAST._vc_mode, iso, FAST._vc_iso, reset, FAST._vc_reset, FAST._vc_gidx,
                            FAST._vc_gscale, vc._np, vc.frame_id, b)
        assert sa == sb and (sa != M._FAST_OK or a == b), i


def test_the_sensor_kernel_equals_the_previous_kernel():
    rng = np.random.default_rng(43)
    sn = FAST.sn
    for i in range(2000):
        kw = _si(rng, wide=i % 2 == 1)
        if i % 9 == 0:
            kw[["stroke_m", "p1_pa", "p2_pa"][i % 3]][i % 7] = rng.choice([np.nan, np.inf, -np.inf])
        ps = float(rng.choice([kw["p_supply_pa"], np.nan, np.inf, -1.0])) if i % 11 == 0 else kw["p_supply_pa"]
        iso = rng.random(7) < 0.2
        c, ce, state, sl, tick = i & 0xFF, kw["cmd_echo"], int(kw["node_state"]), int(kw["supply_low"]), kw["node_tick"]
        a, b = bytearray(sn.length), bytearray(sn.length)
        args = (kw["stroke_m"], kw["p1_pa"], kw["p2_pa"], ps, kw["p1_clipped"], kw["p2_clipped"], kw["saturated"],
                kw["safe"], iso)
        sa = M._k_enc_sn(*args, c, ce, state, sl, tick, FAST._sn_tab, a)
        sb = M._k_encode_sensors(*args, FAST._sn_bounds, c, ce & 0xFF, state, sl, tick & 0xFFFFFFFF, FAST._sn_ints_idx,
                                 FAST._sn_gidx, FAST._sn_num_inv_scale, sn._np, sn.frame_id, b)
        assert sa == sb and (sa != M._FAST_OK or a == b), i


_VEC = st.lists(st.one_of(st.floats(-0.5, 2e6), st.sampled_from([np.nan, np.inf, -np.inf, -1e9, 1e9])),
                min_size=7, max_size=7)
_FLAGS = st.lists(st.booleans(), min_size=7, max_size=7)


@given(stroke=_VEC, p1=_VEC, p2=_VEC, ps=st.one_of(st.floats(-1e6, 3e6), st.sampled_from([np.nan, np.inf])),
       f1=_FLAGS, f2=_FLAGS, sat=_FLAGS, safe=_FLAGS, iso=st.one_of(st.none(), _FLAGS),
       cmd_echo=st.one_of(st.integers(-300, 600), st.sampled_from([2**70, 3.7, True])),
       state=st.sampled_from([0, 2, 4, 5, NodeState.ACTIVE, 2.0, np.int64(3), "x"]),
       supply_low=st.sampled_from([False, True, 0, 3, np.bool_(True)]),
       tick=st.one_of(st.integers(-5, 2**34), st.sampled_from([2**70, 12.9])), counter=st.integers(-1, 256),
       variant=st.sampled_from(["c", "c", "readonly", "strided", "list", "int_flags", "float32", "short"]))
@settings(max_examples=500, deadline=None, derandomize=True)
def test_encode_sensors_si_equals_the_reference_for_any_input(stroke, p1, p2, ps, f1, f2, sat, safe, iso, cmd_echo,
                                                             state, supply_low, tick, counter, variant):
    vecs = [np.array(v) for v in (stroke, p1, p2)]
    flags = [np.array(v, dtype=bool) for v in (f1, f2, sat, safe)] + [None if iso is None else np.array(iso)]
    if variant == "readonly":
        for v in vecs + [f for f in flags if f is not None]:
            v.setflags(write=False)
    elif variant == "strided":
        vecs = [np.repeat(v, 2)[::2] for v in vecs]
        flags = [None if f is None else np.repeat(f, 2)[::2] for f in flags]
    elif variant == "list":
        vecs[1] = list(p1)
        flags[2] = list(sat)
    elif variant == "int_flags":
        flags[0] = flags[0].astype(np.int8)
    elif variant == "float32":
        vecs[0] = vecs[0].astype(np.float32)
    elif variant == "short":
        flags[3] = flags[3][:6]
    args = (*vecs, ps, *flags[:4], cmd_echo, state, supply_low, tick, counter)
    fast = _result(FAST.encode_sensors_si, *args, isolated=flags[4])
    assert fast == _result(FAST._encode_sensors_si_ref, *args, isolated=flags[4])  # the previous release's code
    ref = _result(REF.encode_sensors_si, *args, isolated=flags[4])
    assert fast[0] == ref[0] and (fast[0] == "raise" or fast == ref)
    if fast[0] == "ok":
        assert fast[3] is bytearray


def _ops_stream(rng, n, names=("ValveCommand", "Sensors", "EStop", "BridgeHeartbeat", "NodeHeartbeat")):
    """Frames (fid, data, fd, ext, remote, t) with losses, repetitions, stale frames, bad CRCs, bad lengths,
    bad formats, out-of-range values and silences (the timeouts), and resyncs (data None)."""
    lays = [MS[nm] for nm in names]
    counters = {lay.frame_id: 0 for lay in lays}
    sent = {lay.frame_id: [] for lay in lays}
    t = 0.0
    out = []
    for i in range(n):
        t += float(rng.choice([1e-3, 1e-3, 1e-3, 0.05]))
        lay = lays[int(rng.integers(0, len(lays)))]
        kind = rng.random()
        if kind < 0.02:
            out.append((lay.frame_id, None, True, False, False, t))  # resync
            continue
        if kind < 0.08 and sent[lay.frame_id]:  # an old frame again: repeated or stale
            back = sent[lay.frame_id][-int(rng.integers(1, min(len(sent[lay.frame_id]), 200) + 1))]
            out.append((lay.frame_id, back, True, False, False, t))
            continue
        raws = _raws(lay, rng)
        c = counters[lay.frame_id]
        raws[1] = c
        counters[lay.frame_id] = (c + int(rng.choice([1, 1, 1, 1, 1, 2, 3, 0, 130]))) & 0xFF
        data = bytearray(_ref_frame(lay, raws))
        sent[lay.frame_id].append(bytes(data))
        fd, ext, remote = True, False, False
        k2 = rng.random()
        if k2 < 0.05:
            data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
        elif k2 < 0.07:
            data = data + b"\x00" if rng.random() < 0.5 else data[:-1]
        elif k2 < 0.08:
            fd = False
        elif k2 < 0.09:
            ext = True
        elif k2 < 0.10:
            remote = True
        elif k2 < 0.16 and lay.name in ("ValveCommand", "Sensors"):  # a valid CRC over an invalid value
            data[2 if lay.name == "ValveCommand" else 3] |= 0x07
            data[0] = frame_crc(lay.frame_id, data)
        buf = [bytes(data), data, memoryview(bytes(data)), np.frombuffer(bytes(data), np.uint8)][int(rng.integers(0, 4))]
        if rng.random() < 0.02:
            out.append((0x7FF, bytes(data), True, False, False, t))  # an unknown id
        out.append((lay.frame_id, buf, fd, ext, remote, t))
    return out


class _SmallPool(FrameChecker):
    _POOL_FRAMES = 2  # a new pool every 2 Sensors / 6 ValveCommand frames


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("cls", [FrameChecker, _SmallPool])
def test_checker_counters_and_drops_equal_the_reference_over_random_streams(seed, cls):
    rng = np.random.default_rng(1000 + seed)
    accept = ("ValveCommand", "Sensors", "EStop", "BridgeHeartbeat", "NodeHeartbeat")
    tmo = {"ValveCommand": 0.02, "Sensors": 0.03}
    fast, ref = cls(FAST, accept, timeouts_s=tmo), FrameChecker(REF, accept, timeouts_s=tmo)
    kept = []
    for k, (fid, data, fd, ext, remote, t) in enumerate(_ops_stream(rng, 3000)):
        if data is None:
            name = MS.by_id(fid).name
            fast.resync(name)
            ref.resync(name)
            continue
        a = fast.check(fid, data, t, fd, ext, remote, False)
        b = ref.check(fid, data, t, fd, ext, remote, False)  # the same buffer (bytes, memoryview, numpy)
        assert (a is None) == (b is None), k
        if a is not None:
            assert (a.counter, a.lost, a.frame_id, a.name) == (b.counter, b.lost, b.frame_id, b.name), k
            assert type(a.counter) is int and type(a.lost) is int
            _same_message(a.message, b.message)
            kept.append((a.message, b.message))
        assert fast.poll_timeouts(t) == ref.poll_timeouts(t)
        assert fast.drops == ref.drops, k
        assert fast._last_counter == ref._last_counter and fast._timed_out == ref._timed_out, k
        assert fast._last_t == ref._last_t
    assert fast.accepted == ref.accepted > 500
    d = fast.drops
    assert d.bad_crc and d.bad_format and d.out_of_range and d.repeated and d.stale and d.lost and d.timeouts
    assert d.unknown_id
    for a, b in kept:  # every message still holds what it decoded (pool rows are never handed out twice)
        _same_message(a, b)
    ms = [m for m, _ in kept if isinstance(m, Sensors)]
    assert len({id(m.stroke_m.base) for m in ms}) > (1 if cls is _SmallPool else 0)


@given(frames=st.lists(st.tuples(st.sampled_from(["ValveCommand", "Sensors"]), st.integers(0, 255),
                                 st.sampled_from(["ok", "ok", "ok", "crc", "range", "short", "nofd", "silence"])),
                       min_size=1, max_size=60))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_checker_counter_sequences_equal_the_reference(frames):
    rng = np.random.default_rng(len(frames))
    fast = _SmallPool(FAST, ("ValveCommand", "Sensors"), timeouts_s={"ValveCommand": 0.005})
    ref = FrameChecker(REF, ("ValveCommand", "Sensors"), timeouts_s={"ValveCommand": 0.005})
    t = 0.0
    for name, counter, kind in frames:
        lay = MS[name]
        raws = _raws(lay, rng)
        raws[1] = counter
        data = bytearray(_ref_frame(lay, raws))
        fd = True
        t += 1e-3
        if kind == "crc":
            data[0] ^= 0x10
        elif kind == "range":
            data[2 if name == "ValveCommand" else 3] |= 0x07
            data[0] = frame_crc(lay.frame_id, data)
        elif kind == "short":
            data = data[:-2]
        elif kind == "nofd":
            fd = False
        elif kind == "silence":
            t += 0.01
        a, b = fast.check(lay.frame_id, data, t, fd), ref.check(lay.frame_id, data, t, fd)
        assert (a is None) == (b is None)
        if a is not None:
            assert (a.counter, a.lost) == (b.counter, b.lost)
            _same_message(a.message, b.message)
        assert fast.poll_timeouts(t) == ref.poll_timeouts(t)
        assert fast.drops == ref.drops and fast.accepted == ref.accepted


def test_checker_enum_values_outside_the_enum_raise_as_the_reference(tmp_path):
    """A DBC whose SN_NodeState / VC_Mode ranges allow raw values the enums do not have: the compiled
    check raises the codec's error and commits nothing (the next valid frame decides as the reference)."""
    text = M.dbc_path().read_text()
    text = text.replace("SN_NodeState : 24|3@1+ (1,0) [0|4]", "SN_NodeState : 24|3@1+ (1,0) [0|7]")
    text = text.replace("VC_Mode : 16|2@1+ (1,0) [0|1]", "VC_Mode : 16|2@1+ (1,0) [0|3]")
    assert "[0|7]" in text and "[0|3]" in text
    path = tmp_path / "wide.dbc"
    path.write_text(text)
    ms = M.load_message_set(path)
    fast, ref = Codec(ms), Codec(ms)
    ref._fast = False
    cf, cr = FrameChecker(fast, ("ValveCommand", "Sensors")), FrameChecker(ref, ("ValveCommand", "Sensors"))
    rng = np.random.default_rng(3)
    for name, sig, bad in (("Sensors", "SN_NodeState", 6), ("ValveCommand", "VC_Mode", 3)):
        lay = ms[name]
        for c, value in ((5, 1), (6, bad), (7, 1)):
            raws = _raws(lay, rng)
            raws[1] = c
            raws[lay.index(sig)] = value
            data = _ref_frame(lay, raws)
            got = [_result(ch.check, lay.frame_id, bytearray(data), c * 1e-3) for ch in (cf, cr)]
            assert got[0][0] == got[1][0] and (got[0][0] == "ok" or got[0] == got[1])
            assert cf.drops == cr.drops and cf.accepted == cr.accepted and cf._last_counter == cr._last_counter


def test_the_pool_hands_every_row_out_once():
    chk = _SmallPool(FAST, ("ValveCommand", "Sensors"))
    rng = np.random.default_rng(5)
    kept = []
    for c in range(40):
        fid, data = FAST.encode_sensors_si(**_si(rng), counter=c)
        kept.append(chk.check(fid, data, c * 1e-3).message)
        fid, data = FAST.encode_valve_command(rng.uniform(-1, 1, 7), ValveMode.ENABLE, c)
        kept.append(chk.check(fid, data, c * 1e-3).message)
    rows = []
    for m in kept:
        arrays = [m.u] if isinstance(m, ValveCommand) else [getattr(m, f) for f in (
            "stroke_m", "p1_pa", "p2_pa", "p1_clipped", "p2_clipped", "saturated", "safe", "isolated")]
        for a in arrays:
            assert a.shape == (7,) and a.flags.c_contiguous
            rows.append((a.__array_interface__["data"][0], a.dtype.kind))
        assert not isinstance(m, ValveCommand) or not m.u.flags.writeable
        assert isinstance(m, ValveCommand) or m.stroke_m.flags.writeable  # as the dataclass' decode
    assert len(set(rows)) == len(rows)
