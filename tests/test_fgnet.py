"""FlightGear's native FDM (FGNetFDM v24): the layout, JSBSim's own C++ encoder received by FgnetSource,
the visual packet field by field against that encoder, bad packets, the loopback rule, the Euler-rate
map and the angular-acceleration filter against closed forms. Loopback UDP only."""

import ctypes
import dataclasses
import math
import select
import socket
import struct

import numpy as np
import pytest

from motionbridge.conventions import FT_TO_M, R_from_euler, T_euler
from motionbridge.errors import UserError
from motionbridge.flightmodel.model import FlightModel
from motionbridge.flightmodel.params import FlightModelParams
from motionbridge.io.fgnet import (
    FGNET_LAYOUT, FGNET_SIZE, FGNET_STRUCT, FGNetFDM, FgnetDecodeError, FgnetSizeError, FgnetSource,
    FgnetVersionError, FgnetVisualSender, SlopeFilter, UnauthenticatedSourceError, body_rates_from_euler_rates,
    check_listen_address, is_loopback_host, normal_gravity_mps2, pack_fgnet, parse_address, screen_fixed_euler,
    unpack_fgnet, visual_packet, visual_record,
)
from motionbridge.io.motion_input import FLAG_ON_GROUND

F32_REL = 2.0 ** -23          # float32's relative precision (one unit in the last place at 1.0)


# ---------------------------------------------------------------- the layout
class CFGNetFDM(ctypes.Structure):
    """net_fdm.hxx's struct FGNetFDM (v24), field for field, with the C compiler's natural alignment."""

    _fields_ = [
        ("version", ctypes.c_uint32), ("padding", ctypes.c_uint32),
        ("longitude", ctypes.c_double), ("latitude", ctypes.c_double), ("altitude", ctypes.c_double),
        *[(n, ctypes.c_float) for n in ("agl", "phi", "theta", "psi", "alpha", "beta", "phidot", "thetadot",
                                        "psidot", "vcas", "climb_rate", "v_north", "v_east", "v_down",
                                        "v_wind_body_north", "v_wind_body_east", "v_wind_body_down",
                                        "A_X_pilot", "A_Y_pilot", "A_Z_pilot", "stall_warning", "slip_deg")],
        ("num_engines", ctypes.c_uint32), ("eng_state", ctypes.c_uint32 * 4),
        *[(n, ctypes.c_float * 4) for n in ("rpm", "fuel_flow", "fuel_px", "egt", "cht", "mp_osi", "tit",
                                            "oil_temp", "oil_px")],
        ("num_tanks", ctypes.c_uint32), ("fuel_quantity", ctypes.c_float * 4),
        ("num_wheels", ctypes.c_uint32), ("wow", ctypes.c_uint32 * 3),
        ("gear_pos", ctypes.c_float * 3), ("gear_steer", ctypes.c_float * 3), ("gear_compression", ctypes.c_float * 3),
        ("cur_time", ctypes.c_uint32), ("warp", ctypes.c_int32), ("visibility", ctypes.c_float),
        *[(n, ctypes.c_float) for n in ("elevator", "elevator_trim_tab", "left_flap", "right_flap", "left_aileron",
                                        "right_aileron", "rudder", "nose_wheel", "speedbrake", "spoilers")],
    ]


def test_the_struct_is_the_headers_layout():
    assert ctypes.sizeof(CFGNetFDM) == FGNET_SIZE == FGNET_STRUCT.size == 408
    assert len(CFGNetFDM._fields_) == len(FGNET_LAYOUT) == len(FGNetFDM._fields)
    offset = 0
    for (cname, ctype), (name, code, count) in zip(CFGNetFDM._fields_, FGNET_LAYOUT):
        assert getattr(CFGNetFDM, cname).offset == offset, f"{name} at {offset}, the C struct has it elsewhere"
        assert ctypes.sizeof(ctype) == struct.calcsize("!" + code) * count, name
        offset += struct.calcsize("!" + code) * count


def _record(**kw) -> FGNetFDM:
    base = {n: (tuple([0] * k) if k > 1 else 0) for n, _, k in FGNET_LAYOUT}
    base.update(version=24, num_wheels=3, A_Z_pilot_fps2=-32.125, latitude_rad=0.9, altitude_m=1500.0)
    base.update(kw)
    return FGNetFDM(**base)


def test_pack_unpack_round_trip_in_network_order():
    r = _record(phi_rad=0.25, psidot_radps=-0.125, rpm=(2000.0, 2100.0, 0.0, 0.0), wow=(1, 0, 1), warp_s=-3,
                longitude_rad=0.1234567890123)
    b = pack_fgnet(r)
    assert len(b) == 408
    assert b[:4] == b"\x00\x00\x00\x18"                       # version 24, big-endian
    assert struct.unpack_from(">d", b, 8)[0] == r.longitude_rad  # the double, big-endian, full precision
    assert unpack_fgnet(b) == r


@pytest.mark.parametrize("n", [0, 4, 407, 409, 416])
def test_wrong_size_is_a_value_error_naming_the_size(n):
    with pytest.raises(FgnetSizeError, match=f"{n} bytes, expected 408") as e:
        unpack_fgnet(bytes(n))
    assert isinstance(e.value, ValueError) and isinstance(e.value, FgnetDecodeError)


def test_wrong_version_is_a_value_error_naming_the_version():
    with pytest.raises(FgnetVersionError, match="version 25, expected 24"):
        unpack_fgnet(pack_fgnet(_record(version=25)))


# ---------------------------------------------------------------- JSBSim's own encoder
class JSBSimRun:
    """The DA42 trimmed in cruise, JSBSim's FLIGHTGEAR output on 127.0.0.1, flown through a roll and
    pitch manoeuvre. A relay socket receives JSBSim's datagrams (kept raw) and forwards them to the
    FgnetSource; after every frame the JSBSim properties of that frame are recorded."""

    def __init__(self, tmp_path, start="cruise"):
        self.relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.relay.bind(("127.0.0.1", 0))
        self.relay.setblocking(False)
        port = self.relay.getsockname()[1]
        directive = tmp_path / "fgout.xml"
        directive.write_text('<?xml version="1.0"?>\n'
                             f'<output name="127.0.0.1" type="FLIGHTGEAR" port="{port}" protocol="UDP" rate="60"/>\n')
        self.fm = FlightModel(FlightModelParams(), output_directive=directive)
        self.fm.fdm.disable_output()                  # no packets while it trims
        self.fm.fdm["ic/lat-geod-deg"] = 52.0         # off the equator: geodetic and geocentric differ
        self.fm.fdm["ic/long-gc-deg"] = 5.0
        self.fm.start(start)
        self.fm.fdm.enable_output()
        self.source = FgnetSource(("127.0.0.1", 0), rate_hz=60.0)
        self.fwd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frames = []    # (raw packet, MotionInput, props, AircraftState, the previous frame's) per packet
        self.history = []   # props of every flight-model frame

    def props(self):
        f = self.fm.fdm
        g = lambda n: float(f[n])  # noqa: E731
        return {
            "t": g("simulation/sim-time-sec"),
            "euler": np.array([g("attitude/phi-rad"), g("attitude/theta-rad"), g("attitude/psi-rad")]),
            "pqr": np.array([g("velocities/p-rad_sec"), g("velocities/q-rad_sec"), g("velocities/r-rad_sec")]),
            "pqr_d1": np.array([g("accelerations/pdot-rad_sec2"), g("accelerations/qdot-rad_sec2"),
                                g("accelerations/rdot-rad_sec2")]),
            "a_pilot": np.array([g("accelerations/a-pilot-x-ft_sec2"), g("accelerations/a-pilot-y-ft_sec2"),
                                 g("accelerations/a-pilot-z-ft_sec2")]),
        }

    def fly(self, seconds=3.0, ground=False):
        cmd = self.fm.trim_command
        n = int(round(seconds * self.fm.params.rate_hz))
        state = self.fm.aircraft_state()
        for k in range(n):
            t = k / self.fm.params.rate_hz
            # smooth inputs (zero slope at the start: no step in p', q', r')
            roll = 0.6 * math.sin(2 * math.pi * 0.35 * t) ** 2
            pitch = -0.25 * math.sin(2 * math.pi * 0.25 * t) ** 2
            if ground:      # parked, brakes set: nose-wheel steering (the DA42's pedals do not drive
                # fcs/steer-cmd-norm, so it is set here) and a stick wiggle
                self.fm.fdm["fcs/steer-cmd-norm"] = 0.8 * math.sin(2 * math.pi * t)
                self.fm.step(dataclasses.replace(cmd, yaw=0.8 * math.sin(2 * math.pi * t), pitch=0.3 * roll))
            else:
                self.fm.step(dataclasses.replace(cmd, roll=roll, pitch=pitch, yaw=0.2 * roll))
            p = self.props()
            self.history.append(p)
            prev_state, state = state, self.fm.aircraft_state()
            raw = self._drain()
            if not raw:
                continue
            assert len(raw) == 1, f"{len(raw)} JSBSim packets in one frame"
            self.fwd.sendto(raw[0], self.source.listen)
            select.select([self.source], [], [], 1.0)
            m = self.source.poll(int(round(self.fm.t_s * 1e9)))   # arrival on the simulated clock
            assert m is not None, "the forwarded packet was not accepted: " + self.source.last_problem
            self.frames.append((raw[0], m, p, state, prev_state))

    def _drain(self):
        out = []
        while True:
            try:
                out.append(self.relay.recv(2048))
            except BlockingIOError:
                return out

    def close(self):
        self.source.close()
        self.relay.close()
        self.fwd.close()


@pytest.fixture(scope="module")
def jsbsim_run(tmp_path_factory):
    run = JSBSimRun(tmp_path_factory.mktemp("fgnet"))
    run.fly(3.0)
    yield run
    run.close()


@pytest.fixture(scope="module")
def jsbsim_ground(tmp_path_factory):
    run = JSBSimRun(tmp_path_factory.mktemp("fgnet_ground"), start="runway")
    run.fly(1.0, ground=True)
    yield run
    run.close()


def test_jsbsim_sends_408_byte_version_24_packets_at_60_hz(jsbsim_run):
    frames = jsbsim_run.frames
    assert 170 <= len(frames) <= 182                       # 3 s at 60 Hz
    assert all(len(raw) == 408 and raw[:4] == b"\x00\x00\x00\x18" for raw, *_ in frames)
    st = jsbsim_run.source.status()
    assert (st.frames, st.bad, st.lost) == (len(frames), 0, 0)
    assert st.rate_measured_hz == pytest.approx(60.0, rel=1e-6)   # 120 Hz model, every second frame
    assert st.max_gap_ms == pytest.approx(1000 / 60, abs=1e-3)
    seqs = [m.seq for _, m, *_ in frames]
    assert seqs == list(range(len(frames)))
    assert [m.t_s for _, m, *_ in frames] == [k / 60.0 for k in range(len(frames))]


def test_source_attitude_and_pilot_force_are_jsbsims_properties_of_the_same_frame(jsbsim_run):
    for _, m, p, *_ in jsbsim_run.frames:
        np.testing.assert_allclose(m.euler_rad, p["euler"], rtol=F32_REL, atol=1e-7)
        # A_*_pilot are accelerations/a-pilot-*-ft_sec2 (specific force, z down), converted to m/s^2
        np.testing.assert_allclose(m.f_pilot_B_mps2, p["a_pilot"] * FT_TO_M, rtol=F32_REL, atol=1e-6)
    first = jsbsim_run.frames[0][1]
    assert -10.5 < first.f_pilot_B_mps2[2] < -9.0            # trimmed level flight: about (0, 0, -g)
    assert abs(first.f_pilot_B_mps2[0]) < 1.0 and abs(first.f_pilot_B_mps2[1]) < 0.5


def test_body_rates_from_the_euler_rates_match_jsbsims_pqr(jsbsim_run):
    errs = []
    peak = 0.0
    for _, m, p, *_ in jsbsim_run.frames:
        errs.append(np.max(np.abs(m.omega_B_radps - p["pqr"])))
        peak = max(peak, np.max(np.abs(p["pqr"])))
    assert peak > 0.2          # the manoeuvre really rolls (rad/s)
    # JSBSim computes its Euler rates from these p, q, r (FGAuxiliary, T(beta) omega): what is left is
    # the float32 rounding of the packet's angles and rates (measured: 3e-8 rad/s)
    assert max(errs) < 1e-6, max(errs)
    print(f"\nfgnet body rates vs JSBSim p, q, r: max error {max(errs):.2e} rad/s (peak {peak:.2f})")


def test_jsbsim_integrates_its_rates_with_the_previous_frames_pdot(jsbsim_run):
    """The reference's own timing: JSBSim's p, q, r advance by dt times p', q', r' of the frame
    before (Propagate runs before Accelerations in a frame), so its central difference of p at 120 Hz
    is the mean of p' of two frames: p' belongs half a flight-model frame later than the rates."""
    H = jsbsim_run.history
    dt = H[1]["t"] - H[0]["t"]
    for k in range(1, len(H) - 1):
        cd = (H[k + 1]["pqr"] - H[k - 1]["pqr"]) / (2 * dt)
        np.testing.assert_allclose(cd, 0.5 * (H[k]["pqr_d1"] + H[k - 1]["pqr_d1"]), atol=1e-6)


def _pdot_at(history, t_s):
    ts = np.array([h["t"] for h in history])
    pd = np.array([h["pqr_d1"] for h in history])
    return np.array([np.interp(t_s, ts, pd[:, i]) for i in range(3)])


def test_angular_acceleration_is_jsbsims_pdot_at_the_windows_middle(jsbsim_run):
    """The slope over three 60 Hz frames belongs to the middle one (the filter's delay, one frame):
    it is JSBSim's p', q', r' there, taken half a flight-model frame earlier (the test above)."""
    fr, H = jsbsim_run.frames, jsbsim_run.history
    dt = H[1]["t"] - H[0]["t"]
    peak = max(np.max(np.abs(h["pqr_d1"])) for h in H)
    assert peak > 0.5                                   # rad/s^2: the manoeuvre accelerates
    err, err_no_delay = 0.0, 0.0
    for k in range(2, len(fr)):
        est = fr[k][1].omega_d1_B_radps2
        t_mid = fr[k - 1][2]["t"]
        err = max(err, np.max(np.abs(est - _pdot_at(H, t_mid - dt / 2))))
        err_no_delay = max(err_no_delay, np.max(np.abs(est - _pdot_at(H, fr[k][2]["t"] - dt / 2))))
    # what is left: the central difference's curvature error at 0.35-0.5 Hz manoeuvres, float32
    assert err < 0.005 * peak, (err, peak)
    assert err_no_delay > 5 * err          # the delay is real: without it the match is much worse
    print(f"\nfgnet p',q',r' vs JSBSim: max error {err:.2e} rad/s^2 (peak {peak:.2f}); "
          f"taken as undelayed: {err_no_delay:.2e}")


def test_g_local_from_the_packets_position_is_jsbsims_gravity(jsbsim_run):
    m = jsbsim_run.frames[-1][1]
    assert m.g_local_mps2 == pytest.approx(jsbsim_run.fm.last.g_local_mps2, abs=2e-3)
    assert m.flags & FLAG_ON_GROUND == 0


def _fields_equal(mine: FGNetFDM, theirs: FGNetFDM):
    bad = []
    for (name, code, count), a, b in zip(FGNET_LAYOUT, mine, theirs):
        a = a if count > 1 else (a,)
        b = b if count > 1 else (b,)
        for x, y in zip(a, b):
            if code in "Ii":
                ok = x == y
            elif code == "d":
                ok = math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-12)
            else:   # float32: the same double rounded once may differ by one unit in the last place
                ok = math.isclose(x, y, rel_tol=2 * F32_REL, abs_tol=1e-30)
            if not ok:
                bad.append(f"{name}: ours {x!r}, JSBSim's {y!r}")
    return bad


def test_visual_packet_is_jsbsims_own_packet_field_by_field(jsbsim_run):
    """Every field equal (float32), except that JSBSim's encoder sends the rpm its engine model took
    at the start of the frame (the propeller's of the frame before); ours is the current one."""
    for raw, _, _, state, prev in jsbsim_run.frames:
        theirs = unpack_fgnet(raw)
        ours = unpack_fgnet(visual_packet(state))
        bad = _fields_equal(ours._replace(rpm=theirs.rpm), theirs)
        assert not bad, "\n".join(bad)
        np.testing.assert_allclose(theirs.rpm[:2], prev.engine_rpm, rtol=2 * F32_REL)
        np.testing.assert_allclose(ours.rpm[:2], state.engine_rpm, rtol=2 * F32_REL)
    # the comparison covered moving numbers, not zeros
    last = unpack_fgnet(jsbsim_run.frames[-1][0])
    assert last.num_engines == 2 and last.eng_state[:2] == (2, 2) and min(last.rpm[:2]) > 1000
    assert last.num_tanks == 2 and last.fuel_quantity[0] > 0 and last.num_wheels == 3
    assert abs(last.phi_rad) > 0.01 and abs(last.left_aileron) > 0.01 and last.vcas_kt > 100
    # latitude: geodetic (52 deg north at the start, some km further after the trim), not geocentric
    lat_geod, lat_gc = jsbsim_run.fm.fdm["position/lat-geod-rad"], jsbsim_run.fm.fdm["position/lat-gc-rad"]
    assert last.latitude_rad == pytest.approx(lat_geod, abs=1e-5) and abs(last.latitude_rad - lat_gc) > 1e-3
    assert last.latitude_rad == pytest.approx(52.0 * math.pi / 180, abs=0.2 * math.pi / 180)


def test_on_the_ground_too_visual_packet_is_jsbsims_field_by_field(jsbsim_ground):
    """Parked on the runway: weight on wheels, gear compression and nose-wheel steering move."""
    for raw, m, _, state, _ in jsbsim_ground.frames:
        theirs = unpack_fgnet(raw)
        bad = _fields_equal(unpack_fgnet(visual_packet(state))._replace(rpm=theirs.rpm), theirs)
        assert not bad, "\n".join(bad)
        assert m.flags & FLAG_ON_GROUND
    last = unpack_fgnet(jsbsim_ground.frames[-1][0])
    assert last.wow == (1, 1, 1) and last.gear_pos_norm == (1.0, 1.0, 1.0)
    assert min(last.gear_compression) > 0.01                  # ft
    assert max(abs(unpack_fgnet(r).gear_steer_norm[0]) for r, *_ in jsbsim_ground.frames) > 0.1
    assert jsbsim_ground.source.status().bad == 0


def test_visual_sender_puts_the_packet_on_the_wire(jsbsim_run):
    state = jsbsim_run.frames[-1][3]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        with FgnetVisualSender(rx.getsockname()) as tx:
            tx.send(state, platform_euler_rad=(0.0, 0.05, 0.0))
            data = rx.recv(2048)
        assert tx.sent == 1 and tx.dropped == 0
    assert data == visual_packet(state, (0.0, 0.05, 0.0))


# ---------------------------------------------------------------- world-fixed screen
@pytest.mark.parametrize("d", [0.05, -0.1, 0.3])
def test_level_aircraft_platform_pitched_up_gives_a_picture_pitched_down(d):
    np.testing.assert_allclose(screen_fixed_euler((0.0, 0.0, 0.0), (0.0, d, 0.0)), (0.0, -d, 0.0), atol=1e-15)


def test_zero_platform_pose_leaves_the_picture_unchanged():
    a = np.array([0.3, -0.2, 2.5])
    np.testing.assert_allclose(screen_fixed_euler(a, (0.0, 0.0, 0.0)), a, atol=1e-14)


def test_picture_composed_with_the_platform_is_the_aircraft():
    rng = np.random.default_rng(7)
    for _ in range(50):
        a = rng.uniform([-1, -0.7, -3], [1, 0.7, 3])
        p = rng.uniform(-0.3, 0.3, 3)
        pic = screen_fixed_euler(a, p)
        np.testing.assert_allclose(R_from_euler(pic) @ R_from_euler(p), R_from_euler(a), atol=1e-12)


def test_visual_packet_with_a_pose_changes_only_the_attitude(jsbsim_run):
    state = jsbsim_run.frames[-1][3]
    plain, posed = visual_record(state), visual_record(state, (0.02, -0.04, 0.01))
    changed = [n for n, a, b in zip(FGNetFDM._fields, plain, posed) if a != b]
    assert changed == ["phi_rad", "theta_rad", "psi_rad"]
    np.testing.assert_allclose(visual_record(state, (0.0, 0.0, 0.0))[6:9], plain[6:9], atol=1e-14)


# ---------------------------------------------------------------- bad packets
class Feeder:
    def __init__(self, **kw):
        self.source = FgnetSource("127.0.0.1:0", **kw)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.k = 0

    def send(self, data: bytes, now_ns=None):
        self.tx.sendto(data, self.source.listen)
        select.select([self.source], [], [], 1.0)
        self.k += 1
        return self.source.poll(int(round(self.k * 1e9 / 60)) if now_ns is None else now_ns)

    def close(self):
        self.source.close()
        self.tx.close()


def _good(k: int) -> bytes:
    t = k / 60.0
    return pack_fgnet(_record(phi_rad=0.1 * math.sin(t), phidot_radps=0.1 * math.cos(t), theta_rad=0.05))


def test_bad_packets_are_counted_by_reason_and_never_applied():
    fed, ref = Feeder(), Feeder()
    try:
        outs, refs = [], []
        bad = {
            "size": [bytes(407), _good(0) + b"\x00", bytes(416)],
            "version": [pack_fgnet(_record(version=23))],
            "non_finite": [pack_fgnet(_record(phi_rad=math.nan)), pack_fgnet(_record(A_Y_pilot_fps2=math.inf))],
            "out_of_range": [pack_fgnet(_record(A_Z_pilot_fps2=-1000.0)),     # 30 g
                             pack_fgnet(_record(theta_rad=math.pi / 2)),       # Euler rates singular
                             pack_fgnet(_record(psidot_radps=40.0))],          # 40 rad/s yaw
        }
        for k in range(6):
            outs.append(fed.send(_good(k)))
            refs.append(ref.send(_good(k)))
            if k == 2:
                newest = fed.source.newest
                for packets in bad.values():
                    for p in packets:
                        assert fed.source.poll(0) is None
                        fed.tx.sendto(p, fed.source.listen)
                        select.select([fed.source], [], [], 1.0)
                        assert fed.source.poll(int(round(fed.k * 1e9 / 60))) is None
                        assert fed.source.newest is newest
        st = fed.source.status()
        assert st.bad_by_reason == {"sender": 0, **{r: len(p) for r, p in bad.items()}}
        assert st.bad == sum(len(p) for p in bad.values()) and st.frames == 6
        # one line naming the last one, the 40 rad/s yaw
        assert st.last_problem.startswith("FGNetFDM frame: body rates") and "beyond +-10" in st.last_problem
        # the good frames came out exactly as from a source that never saw the bad ones
        for a, b in zip(outs, refs):
            assert a.t_s == b.t_s and a.seq == b.seq
            np.testing.assert_array_equal(a.omega_d1_B_radps2, b.omega_d1_B_radps2)
            np.testing.assert_array_equal(a.euler_rad, b.euler_rad)
    finally:
        fed.close()
        ref.close()


def test_each_reason_line_names_what_is_wrong():
    f = Feeder()
    try:
        for data, words in [(bytes(100), "100 bytes, expected 408"), (pack_fgnet(_record(version=7)), "version 7"),
                            (pack_fgnet(_record(phi_rad=math.nan)), "phi_rad is nan"),
                            (pack_fgnet(_record(A_Z_pilot_fps2=-1000.0)), "specific force")]:
            assert f.send(data) is None
            assert words in f.source.status().last_problem
    finally:
        f.close()


def test_an_empty_poll_returns_none_and_changes_nothing():
    f = Feeder()
    try:
        assert f.source.poll(123) is None
        st = f.source.status()
        assert (st.frames, st.bad, st.newest) == (0, 0, None)
    finally:
        f.close()


def test_a_flood_is_taken_a_bounded_number_per_poll():
    f = Feeder(max_per_poll=8)
    try:
        for k in range(20):
            f.tx.sendto(_good(k), f.source.listen)
        select.select([f.source], [], [], 1.0)
        taken = []
        for i in range(4):
            m = f.source.poll(10**9 + i)
            taken.append(f.source.frames)
            assert m is not None or taken[-1] == 20
        assert taken == [8, 16, 20, 20]
        assert f.source.status().last_arrival_ns == 10**9 + 2
    finally:
        f.close()


def test_frame_time_is_the_nominal_clock_through_jitter_and_a_lost_packet():
    f = Feeder()
    try:
        T = 1e9 / 60
        jitter_ms = [0, 3, -4, 6, -7, 2]
        ms = [f.send(_good(k), int(k * T + j * 1e6)) for k, j in enumerate(jitter_ms)]
        assert [m.t_s for m in ms] == [k / 60 for k in range(6)]
        m = f.send(_good(7), int(7 * T + 1e6))    # frame 6 never came: one lost
        assert m.seq == 7 and m.t_s == 7 / 60 and f.source.lost == 1
        m = f.send(_good(8), int(7 * T + 1e6))    # together with the last (a burst): one period on
        assert m.seq == 8 and f.source.lost == 1
    finally:
        f.close()


def test_a_restarted_gap_clock_skips_the_callers_pause_and_forget_clears_the_start_up():
    f = Feeder()
    try:
        T = 1e9 / 60
        f.send(_good(0), 0)
        f.send(_good(1), int(20 * T))              # the caller was busy for 20 frames: a gap, 19 lost
        assert f.source.max_gap_ms == pytest.approx(20 * T / 1e6) and f.source.lost == 19
        f.source.restart_gap_clock(forget=True)
        assert f.source.max_gap_ms == 0.0 and f.source.lost == 0
        f.send(_good(2), int(60 * T))              # the first packet after the pause ends no gap
        assert f.source.max_gap_ms == 0.0
        f.send(_good(3), int(61 * T))
        assert f.source.max_gap_ms == pytest.approx(T / 1e6)
    finally:
        f.close()


# ---------------------------------------------------------------- who may listen
@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "::1", "localhost"])
def test_loopback_addresses_need_no_consent(host):
    assert is_loopback_host(host)
    assert check_listen_address(host, allow_unauthenticated=False) is False


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.1", "10.1.2.3", "2001:db8::1", "sim-host.lab"])
def test_other_addresses_are_refused_unless_allowed(host):
    assert not is_loopback_host(host)
    with pytest.raises(UnauthenticatedSourceError, match="no authentication.*--allow-unauthenticated-source"):
        check_listen_address(host, allow_unauthenticated=False)
    assert check_listen_address(host, allow_unauthenticated=True) is True


def test_the_source_refuses_before_it_binds():
    # 192.0.2.1 (TEST-NET-1) is on no interface here: binding would fail with another error
    with pytest.raises(UnauthenticatedSourceError):
        FgnetSource("192.0.2.1:5500")


def test_a_packet_from_an_unexpected_sender_is_dropped():
    with FgnetSource("127.0.0.1:0", senders=["127.0.0.1"]) as src, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sim:
        stranger.bind(("127.0.0.2", 0))       # another loopback address: another "host"
        sim.bind(("127.0.0.1", 0))
        stranger.sendto(_good(0), src.listen)
        select.select([src], [], [], 1.0)
        assert src.poll(0) is None
        st = src.status()
        assert st.bad_by_reason["sender"] == 1 and st.frames == 0 and "127.0.0.2" in st.last_problem
        sim.sendto(_good(0), src.listen)
        select.select([src], [], [], 1.0)
        assert src.poll(1) is not None and src.status().frames == 1


@pytest.mark.parametrize("text, expect", [("127.0.0.1:5500", ("127.0.0.1", 5500)), ("127.0.0.1", ("127.0.0.1", 5500)),
                                          ("[::1]:5600", ("::1", 5600)), ("::1", ("::1", 5500)),
                                          ("localhost:7", ("localhost", 7))])
def test_listen_addresses_parse(text, expect):
    assert parse_address(text, 5500) == expect


@pytest.mark.parametrize("text", ["127.0.0.1:port", "127.0.0.1:70000"])
def test_a_bad_port_is_one_clear_line(text):
    with pytest.raises(UserError, match="port"):
        parse_address(text, 5500)


def test_an_ipv6_loopback_source_receives():
    with FgnetSource("[::1]:0") as src, socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as tx:
        tx.sendto(_good(0), src.listen[:2])
        select.select([src], [], [], 1.0)
        assert src.poll(0) is not None


def test_the_source_reports_whether_it_is_exposed():
    with FgnetSource("127.0.0.1:0", allow_unauthenticated=True) as s:
        assert s.status().unauthenticated_exposed is False
        assert s.status().listen[0] == "127.0.0.1"


# ---------------------------------------------------------------- the rate map and the filter
def test_body_rates_from_euler_rates_against_the_rotations_derivative():
    """omega from R(t): skew(omega) = R^T dR/dt, central differences of the ZYX rotation matrix."""
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(40):
        beta = rng.uniform([-3, -1.4, -3], [3, 1.4, 3])
        beta_d1 = rng.uniform(-1, 1, 3)
        dR = (R_from_euler(beta + h * beta_d1) - R_from_euler(beta - h * beta_d1)) / (2 * h)
        W = R_from_euler(beta).T @ dR
        omega_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(body_rates_from_euler_rates(beta, beta_d1), omega_fd, atol=1e-8)
        np.testing.assert_allclose(T_euler(beta) @ body_rates_from_euler_rates(beta, beta_d1), beta_d1, atol=1e-12)


def _gain(w, T, n):
    j = np.arange(n) - (n - 1) / 2
    return float(np.sum(j * np.sin(w * j * T)) / (w * T * np.sum(j * j)))


@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("f_hz", [0.3, 1.0, 4.0])
def test_slope_filter_on_a_sinusoid_is_the_closed_form(n, f_hz):
    T, w = 1 / 60, 2 * math.pi * f_hz
    filt = SlopeFilter(n, 1)
    for k in range(200):
        t = k * T
        x = math.sin(w * t)
        slope, delay = filt.slope_with(t, [x])
        filt.push(t, [x])
        if k >= n - 1:
            assert delay == pytest.approx((n - 1) * T / 2, abs=1e-12)
            expect = w * math.cos(w * (t - delay)) * _gain(w, T, n)
            assert slope[0] == pytest.approx(expect, abs=1e-9 * w)
    if n == 3:
        assert _gain(w, T, 3) == pytest.approx(math.sin(w * T) / (w * T), rel=1e-12)


def test_source_angular_acceleration_on_a_sinusoid_and_its_measured_delay():
    """Roll-rate sinusoid sent as packets: the source's p' is the closed form one frame late, and the
    delay fitted to its output (least squares over sin/cos) is one frame, 16.7 ms."""
    f, w, A = Feeder(), 2 * math.pi * 1.0, 0.3
    try:
        ts, outs = [], []
        for k in range(120):
            t = k / 60
            m = f.send(pack_fgnet(_record(phi_rad=A / w * math.sin(w * t), phidot_radps=A * math.cos(w * t))),
                       int(round(k * 1e9 / 60)))
            ts.append(m.t_s)
            outs.append(m.omega_d1_B_radps2[0])
        ts, outs = np.array(ts[2:]), np.array(outs[2:])
        expect = -A * w * np.sin(w * (ts - 1 / 60)) * math.sin(w / 60) / (w / 60)
        np.testing.assert_allclose(outs, expect, atol=2e-6)       # float32 of the packet
        c, s = np.linalg.lstsq(np.c_[np.cos(w * ts), np.sin(w * ts)], outs, rcond=None)[0]
        delay_s = math.atan2(c, -s) / w     # outs = -A w G sin(w (t - delay))
        assert delay_s == pytest.approx(1 / 60, abs=1e-5)
        assert f.source.slope_delay_s == pytest.approx(1 / 60)
        print(f"\nfgnet angular-acceleration delay: fitted {delay_s * 1e3:.3f} ms, nominal "
              f"{f.source.slope_delay_s * 1e3:.3f} ms; gain at 1 Hz {math.hypot(c, s) / (A * w):.5f}")
    finally:
        f.close()


def test_normal_gravity_closed_form():
    assert normal_gravity_mps2(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)        # equator
    assert normal_gravity_mps2(math.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)  # pole (TR8350.2)
    assert normal_gravity_mps2(0.9, 1000.0) - normal_gravity_mps2(0.9, 0.0) == pytest.approx(-3.086e-3, rel=2e-3)


def test_poll_cost_is_reported_and_empty_polls_do_not_grow_memory():
    """Speed is reported, not asserted (-s prints it); memory: 10 000 empty polls keep nothing."""
    import statistics
    import time
    import tracemalloc

    f = Feeder()
    try:
        empty = []
        for i in range(2000):
            t0 = time.perf_counter_ns()
            f.source.poll(i)
            empty.append(time.perf_counter_ns() - t0)
        tracemalloc.start()
        for i in range(1000):
            f.source.poll(i)
        before = tracemalloc.take_snapshot()
        for i in range(10000):
            f.source.poll(i)
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
        assert growth < 10000, f"{growth} bytes kept by 10000 empty polls"
        full = []
        for k in range(2000):
            f.tx.sendto(_good(k), f.source.listen)
            select.select([f.source], [], [], 1.0)
            t0 = time.perf_counter_ns()
            m = f.source.poll(int(round(k * 1e9 / 60)))
            full.append(time.perf_counter_ns() - t0)
            assert m is not None
        p99_us = sorted(full)[int(0.99 * len(full))] / 1e3
        print(f"\nfgnet poll: empty {statistics.median(empty) / 1e3:.1f} us median, with one packet "
              f"{statistics.median(full) / 1e3:.1f} us median (p99 {p99_us:.1f} us); "
              f"memory kept by 10000 empty polls: {growth} bytes")
    finally:
        f.close()


def test_jsbsim_paced_to_the_wall_clock_is_received_on_its_own_clock(tmp_path):
    """JSBSim stepped in real time (120 Hz, FLIGHTGEAR output at 60 Hz), the source polled about every
    millisecond on the monotonic clock: every packet arrives good, and the frame time it gets follows
    JSBSim's simulation time. Lost frames, gaps and the clock's drift are printed, not asserted (they
    depend on how loaded the machine is: a frame later than T/2 would be taken for the next one)."""
    import time

    with FgnetSource("127.0.0.1:0") as src:
        directive = tmp_path / "paced.xml"
        directive.write_text('<?xml version="1.0"?>\n<output name="127.0.0.1" type="FLIGHTGEAR" '
                             f'port="{src.port}" protocol="UDP" rate="60"/>\n')
        fm = FlightModel(FlightModelParams(), output_directive=directive)
        fm.fdm.disable_output()
        fm.start("cruise")
        fm.fdm.enable_output()
        cmd, sim0 = fm.trim_command, fm.t_s
        offsets = []
        next_ns = time.perf_counter_ns()
        while fm.t_s - sim0 < 2.0:
            if time.perf_counter_ns() >= next_ns:
                fm.step(dataclasses.replace(cmd, roll=0.3 * math.sin(math.pi * (fm.t_s - sim0))))
                next_ns += int(1e9 / fm.params.rate_hz)
            m = src.poll(time.perf_counter_ns())
            if m is not None:
                offsets.append((fm.t_s - sim0) - m.t_s)
            time.sleep(0.0005)
        st = src.status()
    assert st.bad == 0 and st.frames == len(offsets) and st.frames >= 100
    drift_ms = (max(offsets) - min(offsets)) * 1e3
    print(f"\nfgnet paced JSBSim, 2 s: frames {st.frames}, lost {st.lost}, max gap {st.max_gap_ms:.1f} ms, "
          f"measured rate {st.rate_measured_hz:.2f} Hz, frame clock vs JSBSim's time: spread {drift_ms:.2f} ms")
