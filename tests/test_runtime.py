"""The bridge runtime end to end: offline ticks through the CAN bus, recording, replay, report, `run`."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from motionbridge.commands.report import write_report
from motionbridge.commands.run import DelayedScript, resolve_script
from motionbridge.config import load_config
from motionbridge.flightmodel.pilot_input import ScriptedInput
from motionbridge.io.recording import Recorder, read_can_log, read_telemetry
from motionbridge.platform.limits import TABLE1
from motionbridge.runtime import Bridge
from motionbridge.snapshot import Command
from motionbridge.supervisor import State

CFG = load_config()


def _bridge(channel, **kw):
    return Bridge(CFG, channel=channel, **kw)


def _run_until(b, pred, limit_s):
    n = int(limit_s / b.dt_s)
    for _ in range(n):
        b.tick()
        if pred(b):
            return True
    return False


def test_offline_raise_engage_park_through_the_bus(tmp_path):
    b = _bridge("rt-offline", recorder=None)
    try:
        script = DelayedScript(ScriptedInput.from_csv(resolve_script("pull_aft"), b.fm.trim_command),
                               b.fm.trim_command)
        b.pilot = script
        assert _run_until(b, lambda b: b.supervisor.state is State.PARKED, 1.0)
        b.commands.post(Command("raise"))
        assert _run_until(b, lambda b: b.supervisor.state is State.NEUTRAL, 15.0)
        np.testing.assert_allclose(b.servo.pose_meas, b.geom.neutral_pose, atol=2e-3)
        b.commands.post(Command("engage"))
        b.tick()
        script.start(b.t_s)
        pitch = []
        for _ in range(4000):
            b.tick()
            pitch.append(b.servo.pose_meas[4])
        assert max(pitch) > np.radians(0.2)  # the pull aft pitches the cab up
        b.commands.post(Command("park"))
        assert _run_until(b, lambda b: b.supervisor.state is State.PARKED, 20.0)
        np.testing.assert_allclose(b.servo.pose_meas, b.supervisor.park, atol=3e-3)
        assert not b.supervisor.faults
        # the bridge talked to the plant only through frames
        assert b.port.frames_sent >= b.k and b.node.frames_read >= b.k and b.port.frames_read >= b.k
        assert b.port.checker.drops.dropped == 0
    finally:
        b.close()


def test_the_snapshot_has_every_field_of_its_dataclasses():
    """snapshot() fills the frozen dataclasses' dicts directly: every field, nothing else, the values
    of the bridge now (before the first sensor frame too)."""
    import dataclasses

    from motionbridge.snapshot import AircraftView, Snapshot

    b = _bridge("rt-snapshot")
    try:
        for _ in range(2):
            snap = b.snapshot()
            assert set(vars(snap)) == {f.name for f in dataclasses.fields(Snapshot)}
            assert set(vars(snap.aircraft)) == {f.name for f in dataclasses.fields(AircraftView)}
            assert snap.t_s == b.t_s and snap.state == b.supervisor.state.value
            np.testing.assert_array_equal(snap.pose_limits_lo, TABLE1.lo)
            np.testing.assert_array_equal(snap.pose_limits_hi, TABLE1.hi)
            assert snap.aircraft.ias_mps == b.motion.ias_mps
            with pytest.raises(dataclasses.FrozenInstanceError):
                snap.t_s = 0.0
            for _ in range(50):
                b.tick()
        snap = b.snapshot()
        np.testing.assert_array_equal(snap.stroke_m, b._sensors.stroke_m)
        np.testing.assert_array_equal(snap.valve_u, b._last_u)
    finally:
        b.close()


def test_offline_runs_are_deterministic():
    def run():
        b = _bridge("rt-det")
        try:
            b.run_offline(3.0, [(0.5, Command("raise"))])
            return b.servo.pose_meas.copy(), b._last_u.copy()
        finally:
            b.close()

    (p1, u1), (p2, u2) = run(), run()
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(u1, u2)


def test_lost_sensor_stream_is_a_fault():
    b = _bridge("rt-stale")
    try:
        b.run_offline(2.0, [(0.3, Command("raise"))])
        assert b.supervisor.state is State.RAISING
        b.node = None  # the valve node goes silent
        b.run_offline(0.05)
        assert "sensors_stale" in b.supervisor.faults
        assert b.supervisor.state is State.FAULT_DESCENT
    finally:
        b.close()


def test_operator_token_is_required_when_configured():
    b = _bridge("rt-token", operator_token="s3cret")
    try:
        b.run_offline(0.5)
        assert b.supervisor.state is State.PARKED
        assert "token" in b.apply_command(Command("raise", token="wrong"), b.t_s)
        assert b.supervisor.state is State.PARKED
        assert b.apply_command(Command("raise", token="s3cret"), b.t_s) is None
        assert b.supervisor.state is State.RAISING
        assert b.apply_command(Command("estop"), b.t_s) is None  # e-stop is open to every client
        assert b.supervisor.state is State.ESTOP
    finally:
        b.close()


def test_recording_round_trip_and_a_cut_off_recording_still_opens(tmp_path):
    from motionbridge.io.buses import open_bus

    b = _bridge("rt-rec")
    rec = Recorder(tmp_path / "run", {"test": True}, can_bus=open_bus("virtual", "rt-rec"), part_ticks=500)
    b.recorder = rec
    try:
        b.run_offline(2.2, [(0.3, Command("raise"))])
    finally:
        b.close()
    tel = read_telemetry(tmp_path / "run")
    assert tel.n == 2200 and tel.unreadable_parts == ()
    assert tel.vector("pose_meas").shape == (2200, 6)
    frames = read_can_log(tmp_path / "run")
    assert len(frames) > 2 * 2200  # commands one way, sensors the other, heartbeats
    # cut the CAN log in the middle and truncate the last telemetry part as a crash mid-write would
    blf = tmp_path / "run" / "can.blf"
    data = blf.read_bytes()
    blf.write_bytes(data[: len(data) // 2])
    parts = sorted((tmp_path / "run" / "telemetry").glob("part-*.parquet"))
    last = parts[-1]
    last.write_bytes(last.read_bytes()[:100])
    tel2 = read_telemetry(tmp_path / "run")
    assert tel2.n == 2000 and len(tel2.unreadable_parts) == 1
    cut = read_can_log(tmp_path / "run")
    assert 0 < len(cut) < len(frames)
    summary = write_report(tmp_path / "run")
    assert all(os.path.getsize(f) > 10_000 for f in summary["files"])


def test_run_command_raises_engages_parks_and_leaves_a_recording(tmp_path):
    """The issue's end-to-end check: `motionbridge run --duration 20 --no-dashboard`, here in simulated
    time (--offline: the same tick, unpaced, so a loaded test machine cannot make it overrun)."""
    rec = tmp_path / "rec"
    r = subprocess.run([sys.executable, "-m", "motionbridge", "run", "--duration", "20", "--no-dashboard",
                        "--engage", "--script", "pull_aft", "--record", str(rec), "--channel", "rt-cli",
                        "--offline"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert any("engaged" in line for line in lines) and "exit in state parked" in lines[-1]
    check = subprocess.run([sys.executable, "-m", "motionbridge", "replay", str(rec), "--check", "--json"],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    data = json.loads(check.stdout)
    assert data["final_state"] == "parked" and data["ticks"] > 20000
    rep = subprocess.run([sys.executable, "-m", "motionbridge", "report", str(rec), "--json"],
                         capture_output=True, text=True, timeout=180)
    assert rep.returncode == 0, rep.stderr
    states = [s for _, s in json.loads(rep.stdout)["states"]]
    assert {"raising", "neutral", "engaged", "parking", "parked"} <= set(states)


def test_run_rejects_a_bad_host_without_token():
    r = subprocess.run([sys.executable, "-m", "motionbridge", "run", "--host", "0.0.0.0", "--no-dashboard"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "operator-token" in r.stderr and "Traceback" not in r.stderr


def test_overrun_faults_are_what_endangers_the_valves_or_the_cues():
    """docs/safety.md "Overruns": late ticks are counted, and only these are faults: one episode (late
    ticks in a row) lasting ``overrun_episode_max_s``; more than ``overrun_fraction_max`` of the ticks of
    the last window late; with the valve node outside the process, commands ``overrun_gap_fault_s``
    apart. Scheduling jitter (separate late ticks, a few % of them) and one 80 ms stall are not."""

    def ticks(b, pattern, gap_s=0.0):
        for late in pattern:
            b._pace(2000.0 if late else 10.0, gap_s)
            b.k += 1
            b.t_s = b.k * b.dt_s

    b = _bridge("ovr-1")
    try:
        p = b.params
        n_win = int(round(p.overrun_window_s / b.dt_s))
        ticks(b, [False] * n_win)
        ticks(b, [True] * 80 + [False] * 10)  # one 80 ms stall: one short episode
        assert b.overruns == 80 and "overruns" not in b.supervisor.faults
        ticks(b, ([True] + [False] * 9) * 60)  # jitter: every tenth tick late (10 %), 60 separate episodes
        assert "overruns" not in b.supervisor.faults
        ticks(b, ([True, True] + [False] * 2) * 150)  # half the ticks late: sustained lateness
        assert "overruns" in b.supervisor.faults and "ticks late" in b.supervisor.faults["overruns"]
        assert "does not hold its rate" in b.supervisor.faults["overruns"]
    finally:
        b.close()
    b = _bridge("ovr-2")
    try:
        n = int(round(b.params.overrun_episode_max_s / b.dt_s))
        ticks(b, [True] * (n - 1))
        assert "overruns" not in b.supervisor.faults
        ticks(b, [True] * 2)
        assert "in a row" in b.supervisor.faults["overruns"]
    finally:
        b.close()


def test_a_command_gap_is_a_fault_only_for_a_valve_node_outside_the_process():
    """The gap rule: an external node times out at can.command_timeout_s (20 ms), so commands 15 ms apart
    are a fault there; with the plant in this process the node stalls with the loop (no gap it sees)."""
    b = _bridge("gap-in")
    try:
        b._pace(10.0, 0.030)
        assert "overruns" not in b.supervisor.faults
    finally:
        b.close()
    b = Bridge(load_config(None), plant_in_process=False, channel="gap-out")
    try:
        b._pace(10.0, 0.014)
        assert "overruns" not in b.supervisor.faults
        b._pace(10.0, 0.016)
        assert "commands 16.0 ms apart" in b.supervisor.faults["overruns"]
    finally:
        b.close()


def test_the_gap_limit_must_be_below_the_nodes_command_timeout(tmp_path):
    from motionbridge.config import ConfigError

    cfg = load_config(None)
    cfg["runtime"]["overrun_gap_fault_s"] = 0.025
    with pytest.raises(ConfigError, match="must be below the valve node's command timeout"):
        Bridge(cfg, channel="gap-cfg")


def test_lateness_p99_is_over_the_last_seconds_and_cheap_to_read():
    """The status line's and every snapshot's "lateness p99": over the last LATENESS_WINDOW_TICKS live
    ticks, recomputed at most once a second (over every tick of a long run it cost a snapshot 2 ms)."""
    from motionbridge.runtime import LATENESS_WINDOW_TICKS

    b = _bridge("late-p99")
    try:
        assert b.lateness_p99_us() == 0.0
        for _ in range(LATENESS_WINDOW_TICKS):
            b.tick_log.push(5000.0, 100.0)  # an old stall
        assert b.lateness_p99_us() == 5000.0
        for _ in range(LATENESS_WINDOW_TICKS):
            b.tick_log.push(2.0, 100.0)
        assert b.lateness_p99_us() == 5000.0  # cached: not recomputed within the second
        b.k += 1000
        assert b.lateness_p99_us() == 2.0  # the window holds only the recent ticks
    finally:
        b.close()


def test_after_a_stall_the_in_process_world_resumes_on_a_fresh_time_base():
    """A 40 ms stall of the process (a VM's hold-up, the kernel's real-time throttling): with the plant in
    this process the simulated world paused with it; the loop resumes on a fresh time base instead of
    racing through 40 back-to-back ticks (counted: one late tick, one resync, no fault)."""
    import time as _time

    b = _bridge("resync")
    try:
        def stall(bb, done=[]):
            if bb.k == 100 and not done:
                done.append(1)
                _time.sleep(0.040)
        b.hooks.append(stall)
        b.run_live(0.4)
        assert b.resyncs >= 1
        assert b.late_max_us > 30_000.0  # the stalled tick's lateness is recorded as it was
        assert "overruns" not in b.supervisor.faults
        assert b.k == 400  # every tick of the duration ran; the bridge's time paused with the stall
    finally:
        b.close()


def test_the_tick_log_keeps_the_newest_ticks_in_order_in_fixed_arrays():
    from motionbridge.runtime import TickLog

    log = TickLog(capacity=5)
    for i in range(7):
        log.push(float(i), 10.0 * i)
    assert log.count == 7
    assert log.lateness_us().tolist() == [2.0, 3.0, 4.0, 5.0, 6.0]  # the newest five, oldest first
    assert log.lateness_us(3).tolist() == [4.0, 5.0, 6.0]
    assert log.tick_us(2).tolist() == [50.0, 60.0]
    log.clear()
    assert log.count == 0 and log.lateness_us().tolist() == []
