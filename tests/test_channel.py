"""The live system's threadless channels (motionbridge/io/channel.py): whole messages or none, never a
block, every drop counted, across a spawned process; and no helper thread in the motion computer."""

import dataclasses
import multiprocessing as mp
import threading
import time

import numpy as np

from motionbridge.config import load_config
from motionbridge.io.channel import MAX_MESSAGE_BYTES, Channel


def test_messages_arrive_whole_in_order_and_an_empty_channel_returns_none():
    ch = Channel("t")
    try:
        assert ch.recv() is None and ch.drain() == [] and ch.newest() is None
        for i in range(5):
            assert ch.send(("status", {"i": i, "a": np.arange(3.0) * i}))
        got = ch.drain()
        assert [m[1]["i"] for m in got] == list(range(5))
        np.testing.assert_array_equal(got[4][1]["a"], [0.0, 4.0, 8.0])
        for i in range(3):
            ch.send(i)
        assert ch.newest() == 2 and ch.recv() is None  # the older ones discarded
        assert ch.sent == 8 and ch.dropped == 0
    finally:
        ch.close()


def test_a_full_channel_drops_and_counts_without_blocking():
    ch = Channel("t")
    try:
        payload = b"x" * 20_000
        t0 = time.perf_counter()
        results = [ch.send(payload) for _ in range(2000)]
        assert time.perf_counter() - t0 < 5.0  # (a blocking send would hang here for ever)
        assert not all(results) and ch.dropped == results.count(False) > 0
        assert ch.sent == results.count(True) > 0
        assert len(ch.drain()) == ch.sent  # what was sent arrives whole; nothing half-written
    finally:
        ch.close()


def test_a_message_too_big_is_refused_and_counted():
    ch = Channel("t")
    try:
        assert not ch.send(b"y" * (MAX_MESSAGE_BYTES + 1))
        assert ch.too_big == 1 and ch.recv() is None
    finally:
        ch.close()


def test_wait_returns_at_its_timeout_when_nothing_comes():
    ch = Channel("t")
    try:
        t0 = time.monotonic()
        assert ch.wait(0.2) is None
        assert 0.15 < time.monotonic() - t0 < 2.0
    finally:
        ch.close()


def _echo(inbox, outbox):
    msg = inbox.wait(10.0)
    outbox.send(("echo", msg))


def test_a_spawned_process_gets_both_ends():
    ctx = mp.get_context("spawn")
    inbox, outbox = Channel("in"), Channel("out")
    p = ctx.Process(target=_echo, args=(inbox, outbox))
    try:
        p.start()
        assert inbox.send({"stick": 0.25})
        assert outbox.wait(30.0) == ("echo", {"stick": 0.25})
    finally:
        p.join(10.0)
        inbox.close()
        outbox.close()


def test_the_motion_computer_runs_without_a_helper_thread():
    """The live system's host and dashboard links add no thread to the loop's process (an ordinary-priority
    thread holding the interpreter's lock stalls a real-time loop: docs/runtime.md)."""
    from motionbridge.live import LiveSystem
    from motionbridge.snapshot import Command

    before = set(threading.enumerate())
    s = LiveSystem(load_config(), source="host", joystick=False, dashboard=("127.0.0.1", 0), realtime=False)
    try:
        s.start()
        b = s.bridge
        b.apply_command(Command("stick", {"pitch": 0.1, "roll": 0.0}), b.t_s)  # to the host
        b.run_live(1.0)  # publishes snapshots to the dashboard, polls the host's status
        assert s.dashboard.dropped == 0
        assert b.source.summary()["frames"] > 60
        new = [t.name for t in set(threading.enumerate()) - before]
        assert new == [], new
    finally:
        s.close()


def _snapshot_for_the_wire():
    from motionbridge.snapshot import AircraftView, DelayStats, Snapshot

    v = np.arange(7.0)
    aircraft = AircraftView(ias_mps=60.0, altitude_m=300.0, euler_rad=np.array([0.1, -0.2, 3.0]), load_factor=1.1,
                            stick=np.array([0.1, 0.0, -0.1]), throttle=0.8, f_pilot_B_mps2=np.array([0.5, 0.0, -9.8]),
                            omega_B_radps=np.array([0.01, 0.02, 0.03]), flight_events=("1.0 s gear up",))
    delay = DelayStats(delays_ms=(91.0, 95.5), running=True, last_report={"verdict": "PASS", "median_ms": 93.2})
    return Snapshot(t_s=12.5, wall_ns=123456789, state="engaged", faults=("warning: x",), events=("a", "b"),
                    motion_fade=0.5, intensity=1.0, cueing_algorithm="c3", aircraft=aircraft,
                    pose_ref=np.arange(6.0), pose_meas=np.arange(6.0) + 0.5, pose_limits_lo=-np.ones(6),
                    pose_limits_hi=np.ones(6), stroke_m=v, stroke_ref_m=v + 1, stroke_max_m=v + 2, p1_pa=v * 1e5,
                    p2_pa=v * 2e5, force_n=-v, force_ref_n=v * 3, valve_u=v / 10, p_supply_pa=7e5, overruns=3,
                    lateness_p99_us=12.0, bus_load_percent=20.0, bad_frames=1, delay=delay, joystick_connected=True,
                    source="host: 10 frames", source_warning="")


def _assert_same_snapshot(a, b):
    assert type(a) is type(b)
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and y.dtype == x.dtype, f.name
            np.testing.assert_array_equal(y, x, err_msg=f.name)
        elif dataclasses.is_dataclass(x):
            _assert_same_snapshot(x, y)
        else:
            assert y == x, f.name


def test_a_snapshot_crosses_a_channel_in_its_wire_form_field_by_field():
    from motionbridge.snapshot import snapshot_from_wire, snapshot_to_wire

    snap = _snapshot_for_the_wire()
    ch = Channel("t")
    try:
        assert ch.send(snapshot_to_wire(snap))
        _assert_same_snapshot(snap, snapshot_from_wire(ch.recv()))
        no_aircraft = dataclasses.replace(snap, aircraft=None)
        assert ch.send(snapshot_to_wire(no_aircraft))
        _assert_same_snapshot(no_aircraft, snapshot_from_wire(ch.recv()))
    finally:
        ch.close()
