"""The live system's threadless channels (motionbridge/io/channel.py): whole messages or none, never a
block, every drop counted, across a spawned process; and no helper thread in the motion computer."""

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
