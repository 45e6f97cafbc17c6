"""The motion computer: the bridge's tick with its input only from a motion link (docs/runtime.md).

The bridge here never steps a flight model. Its input comes from real UDP datagrams on 127.0.0.1:
the project's own host (:class:`~motionbridge.host.HostLoop`, the host process's frame, JSBSim and the
pilot) or JSBSim's own C++ FGNetFDM encoder (an output directive of type FLIGHTGEAR). The tests tick
the bridge offline and time the link on the bridge's simulated clock (``Bridge.clock_ns``), so the
frame arrivals, the hold between frames and the host-lost window are exact multiples of the tick.
"""

import dataclasses
import socket

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.flightmodel.model import FlightModel
from motionbridge.flightmodel.params import FlightModelParams
from motionbridge.host import HostLoop
from motionbridge.host_link import LinkedSource
from motionbridge.io.fgnet import FgnetSource
from motionbridge.io.motion_input import MotionInput
from motionbridge.io.motion_link import MotionLinkReceiver, MotionLinkSender, encode
from motionbridge.latency import LIMIT_MS, passes
from motionbridge.runtime import Bridge
from motionbridge.snapshot import Command
from motionbridge.supervisor import State

CFG = load_config()


def _sim_clock(b):
    return lambda: int(round(b.t_s * 1e9))


def _raise_and_engage(b, max_s=20.0):
    b.run_offline(0.3, [(b.t_s + 0.25, Command("raise"))])
    t_end = b.t_s + max_s
    while b.supervisor.state is not State.NEUTRAL and b.t_s < t_end:
        b.run_offline(0.1)
    assert b.supervisor.state is State.NEUTRAL, b.supervisor.fault_lines()
    b.run_offline(b.supervisor.params.fade_s + 0.5, [(b.t_s, Command("engage"))])
    assert b.supervisor.state is State.ENGAGED, b.supervisor.fault_lines()


class _HostFrames:
    """A bridge hook: the host's frame whenever the bridge's clock passes the host's next frame time."""

    def __init__(self, host: HostLoop):
        self.host = host
        self.next_t = 0.0
        self.sending = True
        self.last_sent_t = None

    def __call__(self, b):
        if self.sending and b.t_s >= self.next_t - 1e-9:
            self.host.frame()
            self.last_sent_t = b.t_s
            self.next_t += self.host.dt_s


@pytest.fixture
def host_link():
    receiver = MotionLinkReceiver(("127.0.0.1", 0))
    host = HostLoop(CFG, MotionLinkSender(receiver.address), joystick=False)
    src = LinkedSource("host", receiver, host.dt_s)
    b = Bridge(CFG, channel="mc-host", source=src)
    b.clock_ns = _sim_clock(b)
    frames = _HostFrames(host)
    b.hooks.insert(0, frames)
    yield b, host, frames
    b.close()
    host.close()


def test_the_motion_computer_has_no_flight_model_and_moves_with_the_hosts_stick(host_link):
    b, host, frames = host_link
    assert b.fm is None and b.pilot is None  # it never steps a flight model
    _raise_and_engage(b)
    b.run_offline(2.0)
    pitch0 = float(b.servo.pose_meas[4])
    host.virtual_stick.set(pitch=min(1.0, host.fm.trim_command.pitch + 0.4))  # pull
    b.run_offline(1.0)
    assert float(b.servo.pose_meas[4]) - pitch0 > np.radians(0.5), "the pull did not pitch the platform up"
    s = b.source.summary()
    assert s["kind"] == "host" and s["lost"] == 0 and s["bad"] == 0
    assert s["frames"] == host.frames_sent  # every frame the host sent was applied
    assert not b.supervisor.faults, b.supervisor.fault_lines()
    assert b.max_abs_pose[4] > np.radians(0.5)


def test_a_lost_host_is_a_fault_within_three_frames_and_the_platform_parks(host_link):
    b, host, frames = host_link
    _raise_and_engage(b)
    b.run_offline(1.0)
    frames.sending = False
    t_last = frames.last_sent_t
    while "host_lost" not in b.supervisor.faults and b.t_s < t_last + 0.2:
        b.run_offline(0.001)
    assert "host_lost" in b.supervisor.faults
    assert b.t_s - t_last <= 3 * host.dt_s + 1e-9, f"detected {1e3 * (b.t_s - t_last):.1f} ms after the last frame"
    assert b.supervisor.state is State.FAULT_DESCENT
    # the descent is the supervisor's jerk-bounded one: no jump of the pose on the way down
    poses = []
    b.hooks.append(lambda bb: poses.append(bb.servo.pose_meas.copy()))
    b.run_offline(25.0)
    assert b.supervisor.state is State.PARKED
    step = np.max(np.abs(np.diff(np.array(poses), axis=0)), axis=0)
    assert step[2] < 0.15 * 1e-3 * 1.5 and np.all(step[3:] < np.radians(0.05)), step


def test_bad_datagrams_at_the_motion_computer_are_counted_and_never_applied(host_link):
    b, host, frames = host_link
    _raise_and_engage(b)
    b.run_offline(0.5)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = b.source.receiver.address
    good = MotionInput(b.t_s, host.seq + 1000, np.array([0.0, 0.0, -9.8]), np.zeros(3), np.zeros(3), np.zeros(3))
    wild = MotionInput(b.t_s, host.seq + 2000, np.array([50.0, 0.0, -9.8]), np.zeros(3), np.zeros(3), np.zeros(3))
    raw = bytearray(encode(wild))
    raw[40:48] = np.array([np.nan]).astype(">f8").tobytes()  # a NaN specific force
    for data in (b"short", bytes(raw), encode(good)[:-1]):
        sock.sendto(data, addr)
    b.run_offline(0.5)
    s = b.source.summary()
    assert s["bad"] == 3 and s["bad_by_reason"].get("size", 0) == 2 and s["bad_by_reason"].get("implausible") == 1
    assert not b.supervisor.faults and b.supervisor.state is State.ENGAGED
    sock.close()


class _JsbsimFgOutput:
    """JSBSim with the DA42 and an output directive FLIGHTGEAR/UDP/60 Hz to the bridge's FgnetSource: its
    own C++ encoder. A bridge hook steps it at its 120 Hz on the bridge's clock."""

    def __init__(self, tmp_path, port: int):
        directive = tmp_path / "fgout.xml"
        directive.write_text('<?xml version="1.0"?>\n'
                             f'<output name="127.0.0.1" type="FLIGHTGEAR" port="{port}" protocol="UDP" rate="60"/>\n')
        self.fm = FlightModel(FlightModelParams(), output_directive=directive)
        self.fm.fdm.disable_output()  # no packets while it trims
        self.fm.start("cruise")
        self.fm.fdm.enable_output()
        self.cmd = self.fm.trim_command
        self.next_t = 0.0

    def __call__(self, b):
        if b.t_s >= self.next_t - 1e-9:
            self.fm.step(self.cmd)
            self.next_t += self.fm.params.dt_s


def test_fgnet_from_jsbsims_own_encoder_moves_the_platform_and_the_regulatory_delay_passes(tmp_path):
    receiver = FgnetSource(("127.0.0.1", 0), rate_hz=60.0)
    src = LinkedSource("fgnet", receiver, 1.0 / 60.0)
    b = Bridge(CFG, channel="mc-fgnet", source=src)
    b.clock_ns = _sim_clock(b)
    jsb = _JsbsimFgOutput(tmp_path, receiver.port)
    b.hooks.insert(0, jsb)
    try:
        assert b.apply_command(Command("stick", {"roll": 0.3}), 0.0).startswith("'stick' refused")
        _raise_and_engage(b)
        b.run_offline(1.0)
        roll0 = float(b.servo.pose_meas[3])
        jsb.cmd = dataclasses.replace(jsb.cmd, roll=0.5)  # the pilot rolls right in JSBSim
        b.run_offline(1.5)
        assert float(b.servo.pose_meas[3]) - roll0 > np.radians(0.3), "the roll did not reach the platform"
        s = b.source.summary()
        assert s["kind"] == "fgnet" and s["bad"] == 0 and s["frames"] > 100
        # the regulatory transport-delay test (a step at the cueing input) through the same motion computer
        jsb.cmd = jsb.fm.trim_command
        b.run_offline(3.0)
        assert b.apply_command(Command("latency_test", {"runs": 2}), b.t_s) is None
        t_end = b.t_s + 60.0
        while b.latency_probe.phase != "idle" and b.t_s < t_end:
            b.run_offline(0.5)
        results = b.latency_probe.results
        assert [r.style for r in results] == ["regulatory", "regulatory"]
        assert passes(results) and max(r.delay_ms for r in results) < LIMIT_MS
        assert not b.supervisor.faults, b.supervisor.fault_lines()
    finally:
        b.close()
        jsb.fm.fdm.disable_output()


def test_the_page_shows_the_source_and_an_unauthenticated_source_in_red():
    from motionbridge.dashboard.panels import loop_html

    receiver = MotionLinkReceiver(("127.0.0.1", 0))
    b = Bridge(CFG, channel="mc-unauth", source=LinkedSource("fgnet", receiver, 1.0 / 60.0, unauthenticated=True))
    try:
        snap = b.snapshot()
        assert snap.source.startswith("fgnet: 0 frames, 0 lost, 0 bad")
        assert "UNAUTHENTICATED" in snap.source_warning
        page = loop_html(snap)
        assert "data-mb-source-warning" in page and "mb-bad" in page and "UNAUTHENTICATED" in page
    finally:
        b.close()
    b = Bridge(CFG, channel="mc-inproc")
    try:
        snap = b.snapshot()
        assert snap.source == "JSBSim in this process" and snap.source_warning == ""
        assert "data-mb-source-warning" not in loop_html(snap)
    finally:
        b.close()


def test_the_hosts_visual_packets_carry_the_aircraft_and_remove_the_platforms_rotation():
    """The host's frame also feeds a FlightGear visual slave: an FGNetFDM packet on the wire with the
    aircraft's position and attitude; with the platform's measured pose, the picture's attitude is the
    aircraft's without the platform's rotation (a world-fixed screen: platform pitched up, picture down)."""
    from motionbridge.io.fgnet import FgnetVisualSender, unpack_fgnet

    slave = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    slave.bind(("127.0.0.1", 0))
    slave.settimeout(5.0)
    receiver = MotionLinkReceiver(("127.0.0.1", 0))
    host = HostLoop(CFG, MotionLinkSender(receiver.address), joystick=False,
                    visual=FgnetVisualSender(slave.getsockname()))
    try:
        host.frame()
        rec = unpack_fgnet(slave.recv(2048))
        st = host.fm.aircraft_state()
        assert rec.version == 24
        assert abs(rec.latitude_rad - st.latitude_geod_rad) < 1e-9 and abs(rec.longitude_rad - st.longitude_rad) < 1e-9
        assert abs(rec.theta_rad - st.euler_rad[1]) < 1e-6 and abs(rec.phi_rad - st.euler_rad[0]) < 1e-6
        pose = np.array([0.0, 0.0, -1.2, 0.0, np.radians(5.0), 0.0])
        host.frame(pose)
        rec2 = unpack_fgnet(slave.recv(2048))
        st2 = host.fm.aircraft_state()
        assert rec2.theta_rad == pytest.approx(st2.euler_rad[1] - np.radians(5.0), abs=2e-3)
        host.visual_remove_platform = False
        host.frame(pose)
        rec3 = unpack_fgnet(slave.recv(2048))
        assert rec3.theta_rad == pytest.approx(host.fm.aircraft_state().euler_rad[1], abs=1e-6)
    finally:
        host.close()
        receiver.close()
        slave.close()


def test_fly_fgnet_out_sends_jsbsims_own_packets_to_a_source():
    import subprocess
    import sys
    import time

    src = FgnetSource(("127.0.0.1", 0), rate_hz=60.0)
    try:
        r = subprocess.run([sys.executable, "-m", "motionbridge", "fly", "--script", "pitch_doublet", "--duration", "1",
                            "--fgnet-out", f"127.0.0.1:{src.port}"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        src.poll(time.perf_counter_ns())  # drains every datagram waiting
        st = src.status()
        # one second of JSBSim at 120 Hz with rate="60": 60 packets (the trim sent none), all valid
        assert st.frames == 60 and st.bad == 0, st
    finally:
        src.close()


def test_a_lost_host_at_rest_is_a_warning_and_raise_waits_for_it(host_link):
    """Parked, nothing moves: no frames for a while is a warning (no latched fault); raise is refused
    until frames come back, then the hold takes them again by itself."""
    b, host, frames = host_link
    b.run_offline(0.2)
    frames.sending = False
    b.run_offline(0.1)
    assert "host_lost" in b.supervisor.warnings and "host_lost" not in b.supervisor.faults
    assert b.supervisor.state is State.PARKED or b.supervisor.state is State.PRESSURISING
    assert "host lost" in b.apply_command(Command("raise"), b.t_s)
    frames.sending = True
    frames.next_t = b.t_s
    b.run_offline(0.1)
    assert "host_lost" not in b.supervisor.warnings and not b.supervisor.faults
    _raise_and_engage(b)
