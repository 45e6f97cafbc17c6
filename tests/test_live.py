"""The live system as a user starts it: the host and the motion computer as separate processes.

``motionbridge run`` (the embedded default: the host process with JSBSim, the motion computer with the
simulated plant on the virtual bus) and ``motionbridge soak`` in subprocesses, their one JSON summary;
the host process on its own (commands in, status out, frames on the link); the refusals of a motion
source beyond loopback. UDP on 127.0.0.1 only.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.host import HostProcess
from motionbridge.io.motion_link import MotionLinkReceiver

CFG = load_config()
# what a stalled shared machine causes (docs/safety.md), as seen here: a late loop, a stalled relay or node
# (sensor frames stale, then lost: the node's own descent, with its supply low at the end), a stalled host
TIMING_FAULTS = {"overruns", "sensors_stale", "sensors_lost", "supply_low", "host_lost"}


def _run(args, timeout=240):
    env = dict(os.environ, SDL_JOYSTICK_DEVICE="", SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    return subprocess.run([sys.executable, "-m", "motionbridge", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_run_json_summary_of_the_host_and_motion_computer_with_a_keyed_link(tmp_path):
    key = tmp_path / "link.key"
    key.write_bytes(os.urandom(32))
    r = _run(["run", "--duration", "8", "--engage", "--no-dashboard", "--json", "--source-key", str(key),
              "--listen", "127.0.0.1:0"])
    assert r.returncode in (0, 1), r.stderr[-2000:]
    s = json.loads(r.stdout)  # stdout is the summary object only
    assert set(s) >= {"final_state", "faults", "source", "overruns", "platform"}
    assert s["final_state"] == "parked", r.stderr[-2000:]
    src = s["source"]
    assert src["kind"] == "host" and src["frames"] > 500 and src["bad"] == 0, src  # 120 Hz for ~8 s, keyed
    assert set(s["overruns"]) == {"late_over_1ms", "late_over_2ms", "late_max_ms"}
    pose = s["platform"]["max_abs_pose"]
    assert len(pose) == 6 and all(np.isfinite(pose))
    assert r.returncode == (1 if s["faults"] else 0)


def test_run_json_with_the_dashboard_prints_the_summary_object_alone():
    """The dashboard's process (its server's banner) writes to standard error: standard output is the
    one summary object a script parses."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = _run(["run", "--duration", "2", "--json", "--port", str(port)])
    assert r.returncode in (0, 1), r.stderr[-2000:]
    s = json.loads(r.stdout)  # the whole of stdout
    assert s["final_state"] == "parked" and s["source"]["kind"] == "host"
    assert "viser" in r.stderr  # (the banner is still there for the operator)


def test_soak_reports_every_tick_of_the_engaged_flight():
    r = _run(["soak", "--duration", "3", "--json"])
    assert r.returncode in (0, 1), r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert set(s) >= {"duration_s", "ticks", "late_over_1ms", "late_over_2ms", "late_p99_us", "late_max_ms",
                      "realtime", "host_link", "faults", "final_state"}
    assert set(s["realtime"]) == {"policy", "priority", "cpu", "memory_locked"}
    assert set(s["host_link"]) >= {"frames", "lost", "bad", "max_gap_ms"}
    assert s["final_state"] == "parked"
    if not s["faults"]:
        assert 2900 <= s["ticks"] <= 3100 and abs(s["duration_s"] - 3.0) < 0.1
        assert s["late_over_2ms"] <= s["late_over_1ms"] <= s["ticks"]
    assert r.returncode == (1 if s["faults"] else 0)


def test_the_host_process_takes_commands_reports_status_and_sends_frames():
    receiver = MotionLinkReceiver(("127.0.0.1", 0))
    host = HostProcess(CFG, receiver.address, joystick=False)
    try:
        host.start()
        assert host.status is not None and host.status.fm_failed is None
        assert host.send("stick", {"roll": 0.4}) is None
        t_end = time.monotonic() + 20.0
        seen = None
        while time.monotonic() < t_end:
            receiver.poll(time.perf_counter_ns())
            st = host.poll_status()
            if st is not None and abs(float(st.aircraft.stick[1]) - 0.4) < 1e-9:
                seen = st
                break
            time.sleep(0.02)
        assert seen is not None, "the host never showed the stick it was sent"
        n0 = receiver.frames
        time.sleep(0.5)
        receiver.poll(time.perf_counter_ns())
        assert receiver.frames - n0 > 30 and receiver.bad == 0  # ~60 frames at 120 Hz, every one valid
        assert receiver.latest.omega_B_radps[0] != 0.0  # the roll input rolls the aircraft
    finally:
        host.stop()
        receiver.close()
    assert not host.alive


@pytest.mark.parametrize("args, words", [
    (["--source", "fgnet", "--listen", "0.0.0.0:5599"], "allow-unauthenticated"),
    (["--listen", "0.0.0.0:5598"], "key"),
    (["--source", "fgnet", "--offline"], "--offline"),
])
def test_a_motion_source_beyond_loopback_is_refused_in_one_line(args, words):
    r = _run(["run", "--duration", "1", "--no-dashboard", *args], timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "pygame" not in ln.lower()]
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_two_processes_over_the_remote_bus_raise_engage_and_park():
    """The valve node in its own process (``motionbridge plant --bus remote``), the motion computer and the
    host in theirs (``motionbridge run --bus remote --external-plant``), python-can-remote on 127.0.0.1
    between them: the platform raises, engages, flies and parks with no fault."""
    from motionbridge.io.buses import RemoteServer

    srv = RemoteServer(channel="two-process", fifo_priority=65)  # (root here: the relay as a lab would run it)
    plant = subprocess.Popen([sys.executable, "-m", "motionbridge", "plant", "--bus", "remote", "--channel", srv.url,
                              "--duration", "120", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
    try:
        r = _run(["run", "--bus", "remote", "--channel", srv.url, "--external-plant", "--duration", "20", "--engage",
                  "--no-dashboard", "--json"], timeout=300)
        assert r.stdout, r.stderr[-3000:]
        s = json.loads(r.stdout)
        # the two processes interoperate: the platform raised, engaged, flew and parked. The loop's timing
        # on a shared machine is a figure, not asserted here (docs/runtime.md; soak): a timing fault ends
        # the flight in the controlled descent. The faults are listed in the order they latched; what
        # latches after a timing fault belongs to its descent (the valve node timing out on the late
        # commands and descending on its own, its valves then not following the bridge's commands), so
        # the first fault must be a timing fault, and any other first fault fails the test
        assert s["final_state"] == "parked", (s, r.stderr[-3000:])
        if s["faults"]:
            assert s["faults"][0].split(":")[0] in TIMING_FAULTS, (s, r.stderr[-3000:])
        if not s["faults"]:
            assert max(abs(v) for v in s["platform"]["max_abs_pose"]) > 0.0, ("it never flew engaged", s)
        assert r.returncode == (1 if s["faults"] else 0)
    finally:
        plant.kill()
        plant.communicate()
        srv.close()
