"""The plant node in its own process (``motionbridge plant --bus remote``) and a bridge side in this one,
over python-can-remote on loopback (the server listens on 127.0.0.1 only and is stopped at the end)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from motionbridge.io.bridge_port import BridgeCanPort
from motionbridge.io.buses import RemoteServer, open_bus
from motionbridge.io.messages import NodeState


@pytest.fixture
def server():
    srv = RemoteServer(channel="test-remote")
    yield srv
    srv.close()
    assert srv.proc.poll() is not None


def _wait_until(port, cond, t_s, timeout_s):
    """Receive until cond(sensor_set) or the timeout (wall); returns the last set."""
    end = time.monotonic() + timeout_s
    while True:
        ss = port.receive(t_s())
        if cond(ss) or time.monotonic() > end:
            return ss
        time.sleep(0.001)


def test_plant_process_and_bridge_interoperate_over_loopback(server):
    node = subprocess.Popen(
        [sys.executable, "-m", "motionbridge", "plant", "--bus", "remote", "--channel", server.url,
         "--duration", "6", "--quiet", "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    bus = None
    try:
        bus = open_bus("remote", server.url)
        port = BridgeCanPort(bus)
        t0 = time.monotonic()
        t_s = lambda: time.monotonic() - t0  # noqa: E731  (the bridge's clock: wall time, live)
        # the node process comes up and sends sensor frames on its own clock, valves safe
        ss = _wait_until(port, lambda s: s.sensors is not None, t_s, 30.0)
        assert ss.sensors is not None, node.stderr.read() if node.poll() is not None else "no sensor frames"
        assert ss.sensors.node_state == NodeState.INIT and ss.sensors.safe.all()
        stroke0 = ss.sensors.stroke_m[0]
        # a paced command stream (about 1 kHz) with the enable bit: the node goes ACTIVE and obeys
        u = np.zeros(7)
        u[0] = 0.4
        seen = set()
        rtt = []
        t_end = time.monotonic() + 1.0
        next_t = time.monotonic()
        while time.monotonic() < t_end:
            port.send_commands(u, True, t_s())
            ss = port.receive(t_s())
            if ss.new:
                seen.add(ss.sensors.node_state)
            if ss.round_trip_ns is not None:
                rtt.append(ss.round_trip_ns)
            next_t += 1e-3
            time.sleep(max(0.0, next_t - time.monotonic()))
        assert NodeState.ACTIVE in seen
        assert ss.sensors.stroke_m[0] > stroke0 + 1e-3  # the valve extended cylinder 0
        assert ss.drops.dropped == 0 and len(rtt) > 100
        # the bridge goes silent: the node's valves go to the safe state on its own clock
        ss = _wait_until(port, lambda s: s.sensors.node_state == NodeState.TIMEOUT, t_s, 2.0)
        assert ss.sensors.node_state == NodeState.TIMEOUT and ss.sensors.safe.all()
        ss = _wait_until(port, lambda s: s.node is not None and s.node.state == NodeState.TIMEOUT, t_s, 1.0)
        assert ss.node.drops.timeouts >= 1 and ss.node.drops.dropped == 0
        out, err = node.communicate(timeout=30)
        assert node.returncode == 0, err
        summary = json.loads(out)
        assert summary["state"] == "TIMEOUT" and summary["frames_read"] > 100
        assert summary["drops"]["bad_crc"] == 0
    finally:
        if bus is not None:
            bus.shutdown()
        if node.poll() is None:
            node.kill()
            node.communicate()
