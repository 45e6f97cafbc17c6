"""The plant as a CAN node and the bridge's port, interoperating offline over the virtual bus."""

from __future__ import annotations

import dataclasses
import itertools

import can
import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.io.bridge_port import BridgeCanPort, BridgePortParams
from motionbridge.io.buses import open_bus
from motionbridge.io.messages import (
    Codec,
    EStopReason,
    NodeState,
    SupervisorCode,
    ValveCommand,
    ValveMode,
    frame_crc,
)
from motionbridge.io.plant_node import NodeFaults, NodeParams, PlantNode
from motionbridge.platform.plant import Plant

_channels = itertools.count()
TICK = 1e-3


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config(), seed=4)


class Link:
    """A node and a bridge port on a fresh virtual channel, driven tick by tick in simulated time."""

    def __init__(self, plant, params: NodeParams | None = None):
        name = f"test-plant-node-{next(_channels)}"
        self.node_bus, self.bridge_bus = open_bus("virtual", name), open_bus("virtual", name)
        self.spy = open_bus("virtual", name)  # a third node that sees everything (to inject frames, too)
        self.node = PlantNode(plant, self.node_bus, params or NodeParams())
        self.port = BridgeCanPort(self.bridge_bus, BridgePortParams())
        self.k = 0

    @property
    def t(self) -> float:
        return self.k * TICK

    def step(self, u=None, enable=True, send=True, supervisor=SupervisorCode.ENGAGED):
        sent = self.port.send_commands(np.zeros(7) if u is None else u, enable, self.t, supervisor) if send else None
        nt = self.node.tick()
        ss = self.port.receive(self.t)
        self.k += 1
        return sent, nt, ss

    def close(self):
        for b in (self.node_bus, self.bridge_bus, self.spy):
            b.shutdown()


@pytest.fixture
def link(plant):
    lk = Link(plant)
    yield lk
    lk.close()


def test_interoperate_sensors_match_the_plant(link):
    u = np.array([0.3, -0.2, 0.0, 0.1, 0.0, 0.0, 0.05])
    states = []
    for _ in range(60):
        sent, nt, ss = link.step(u)
        states.append(nt.state)
        assert ss.new and ss.frames_new == 1 and not ss.stale
        r = nt.readings
        s = ss.sensors
        np.testing.assert_allclose(s.stroke_m, r.stroke_m, atol=0.5e-5 + 1e-12)  # 0.01 mm encoders
        np.testing.assert_allclose(s.p1_pa, r.p1_pa, atol=10.0 + 1e-9)  # 20 Pa per bit
        np.testing.assert_allclose(s.p2_pa, r.p2_pa, atol=10.0 + 1e-9)
        assert s.p_supply_pa == pytest.approx(r.p_supply_pa, abs=10.0)
        assert s.cmd_echo == sent.counter and s.node_state == nt.state and s.node_tick == nt.tick
        assert ss.round_trip_ns is not None and ss.round_trip_ns > 0
    # INIT until the first valid stream, ACTIVE after resume_frames (3) valid ENABLE commands
    assert states[:2] == [NodeState.INIT] * 2 and states[2] == NodeState.ACTIVE
    np.testing.assert_allclose(nt.u_applied, u, atol=0.5 / 32767)
    assert not ss.sensors.safe.any()
    assert ss.drops.dropped == 0 and link.node.drops.dropped == 0 and ss.lost_sensor_frames == 0
    # the node heartbeat arrives every 10 ms with the node's state
    assert ss.node is not None and ss.node.state == NodeState.ACTIVE and not ss.node_stale


def test_the_commands_move_the_platform_through_the_bus(plant):
    strokes = {}
    for sign in (+1, -1):
        lk = Link(plant)
        try:
            u = np.zeros(7)
            u[0] = 0.4 * sign
            for _ in range(150):
                _, _, ss = lk.step(u)
            strokes[sign] = ss.sensors.stroke_m[0]
        finally:
            lk.close()
    assert strokes[+1] > strokes[-1] + 1e-3  # +1 extends


def test_lost_command_stream_puts_valves_in_safe_state_and_latches(link):
    p = link.node.params
    u = np.full(7, 0.2)
    for _ in range(30):
        link.step(u)
    assert link.node.state == NodeState.ACTIVE
    states = []
    for _ in range(40):
        _, nt, ss = link.step(send=False)
        states.append(nt.state)
        if nt.state == NodeState.TIMEOUT:
            assert not nt.u_applied.any() and ss.sensors.safe.all()
        else:
            np.testing.assert_allclose(nt.u_applied, u, atol=1e-4)  # a lost frame holds the last command
    first = states.index(NodeState.TIMEOUT)
    # the last command was accepted one tick before the first silent one; silent tick `first` is the
    # first more than 20 ms after it: (first + 1) ticks > 20 ms
    timeout_ticks = round(p.command_timeout_s / TICK)
    assert first == timeout_ticks
    assert all(s == NodeState.TIMEOUT for s in states[first:])
    assert link.node.drops.timeouts >= 1
    # one valid ENABLE frame is not enough to resume, resume_frames consecutive ones are
    _, nt, _ = link.step(u)
    assert nt.state == NodeState.TIMEOUT and not nt.u_applied.any()
    for _ in range(p.resume_frames - 1):
        _, nt, _ = link.step(u)
    assert nt.state == NodeState.ACTIVE


def test_a_gap_in_the_stream_shorter_than_the_timeout_is_ridden_through(link):
    for _ in range(10):
        link.step(np.full(7, 0.1))
    for _ in range(5):
        link.step(send=False)
    _, nt, ss = link.step(np.full(7, 0.1))
    assert nt.state == NodeState.ACTIVE
    assert link.node.drops.lost == 0  # nothing was sent, so the counter did not jump


def test_lost_frames_are_counted_by_the_node(link):
    for _ in range(5):
        link.step()
    # drop two command frames "on the wire": send with the port's counter advanced past them
    link.port._counter["ValveCommand"] = (link.port._counter["ValveCommand"] + 2) & 0xFF
    link.step()
    assert link.node.drops.lost == 2
    _, nt, _ = link.step()
    assert nt.state == NodeState.ACTIVE


def test_heartbeat_loss_times_out_even_with_commands(link):
    for _ in range(10):
        link.step()
    assert link.node.state == NodeState.ACTIVE
    link.port._next_hb_t = 1e9  # the bridge stops its heartbeat, commands continue
    states = [link.step()[1].state for _ in range(150)]
    assert NodeState.TIMEOUT in states
    first = states.index(NodeState.TIMEOUT)
    assert 90 <= first <= 110  # heartbeat_timeout_s = 100 ms, last heartbeat within the first 10 ticks


def test_safe_mode_from_the_bridge(link):
    for _ in range(10):
        link.step(np.full(7, 0.5))
    _, nt, ss = link.step(np.full(7, 0.5), enable=False)
    assert nt.state == NodeState.SAFE and not nt.u_applied.any()
    _, nt, ss = link.step(np.full(7, 0.5), enable=False)
    assert ss.sensors.safe.all() and ss.sensors.node_state == NodeState.SAFE
    for _ in range(3):
        _, nt, _ = link.step(np.full(7, 0.5))
    assert nt.state == NodeState.ACTIVE


def test_estop_latches_until_released(link):
    for _ in range(10):
        link.step(np.full(7, 0.3))
    link.port.assert_estop(EStopReason.TEST)
    _, nt, ss = link.step(np.full(7, 0.3))
    assert nt.state == NodeState.ESTOP and not nt.u_applied.any()
    # even a well-formed ENABLE stream (bypassing the port's forcing to SAFE) does not leave ESTOP
    codec = Codec()
    for c in range(200, 210):
        fid, data = codec.encode(ValveCommand(np.full(7, 0.3), ValveMode.ENABLE), c)
        link.spy.send(can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False))
        _, nt, _ = link.step(send=False)
        assert nt.state == NodeState.ESTOP
    link.port.release_estop()
    _, nt, _ = link.step(np.full(7, 0.3))
    assert nt.state == NodeState.SAFE
    for _ in range(3):
        _, nt, _ = link.step(np.full(7, 0.3))
    assert nt.state == NodeState.ACTIVE


def test_malformed_frames_are_dropped_counted_and_reported(link):
    codec = Codec()
    for _ in range(5):
        link.step()
    fid, good = codec.encode(ValveCommand(np.full(7, 0.9)), 99)
    bad_crc = bytearray(good)
    bad_crc[7] ^= 0x01
    bad_mode = bytearray(good)
    bad_mode[2] = 0x03
    bad_mode[0] = frame_crc(fid, bad_mode)
    injected = [
        can.Message(arbitration_id=fid, data=good[:16], is_fd=True, is_extended_id=False),  # wrong length
        can.Message(arbitration_id=0x7FF, data=good, is_fd=True, is_extended_id=False),  # unknown id
        can.Message(arbitration_id=fid, data=bytes(bad_crc), is_fd=True, is_extended_id=False),
        can.Message(arbitration_id=fid, data=bytes(bad_mode), is_fd=True, is_extended_id=False),
    ]
    for m in injected:
        link.spy.send(m)
    _, nt, _ = link.step()
    d = link.node.drops
    assert (d.bad_format, d.unknown_id, d.bad_crc, d.out_of_range) == (1, 1, 1, 1)
    assert not np.any(nt.u_applied > 0.5)  # none of the 0.9 commands got through
    for _ in range(10):
        _, _, ss = link.step()
    assert ss.node.drops.dropped == 4  # the node reports them in its heartbeat
    # the bridge side drops garbage too
    link.spy.send(can.Message(arbitration_id=codec.sn.frame_id, data=bytes(64), is_fd=True, is_extended_id=False))
    _, _, ss = link.step()
    assert ss.drops.bad_crc == 1 and ss.sensors is not None


def test_bridge_sees_staleness_when_the_node_stops(link):
    for _ in range(5):
        link.step()
    for i in range(10):
        link.port.send_commands(np.zeros(7), True, link.t)
        ss = link.port.receive(link.t)
        link.k += 1
    assert not ss.new and ss.stale and ss.age_s == pytest.approx(10 * TICK)


def test_offline_runs_are_deterministic(plant):
    def run():
        lk = Link(plant)
        try:
            rows = []
            for k in range(80):
                u = np.full(7, 0.3 * np.sin(0.1 * k))
                _, _, ss = lk.step(u)
                rows.append(np.concatenate([ss.sensors.stroke_m, ss.sensors.p1_pa, ss.sensors.p2_pa]))
            return np.array(rows)
        finally:
            lk.close()

    np.testing.assert_array_equal(run(), run())


def test_bad_commands_never_reach_the_bus(link):
    link.step()
    sent_before = link.port.frames_sent
    with pytest.raises(ValueError):
        link.port.send_commands(np.full(7, 1.2), True, link.t)
    with pytest.raises(ValueError):
        link.port.send_commands(np.full(7, np.nan), True, link.t)
    assert link.port.frames_sent == sent_before


def test_node_params_validation():
    with pytest.raises(ValueError, match="command_timeout_s"):
        NodeParams(command_timeout_s=0.001)
    with pytest.raises(ValueError, match="resume_frames"):
        NodeParams(resume_frames=0)
    assert NodeParams.from_config(load_config()) == NodeParams()


def test_plant_command_runs_and_reports(capsys):
    import json

    from motionbridge.cli import main

    # (--no-realtime: in this process, the test run itself would become a real-time task)
    assert main(["plant", "--duration", "0.2", "--quiet", "--json", "--channel", "test-plant-cli", "--no-realtime"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ticks"] == 200 and out["state"] == "INIT" and out["frames_sent"] == 220


@pytest.mark.parametrize("argv, msg", [
    (["--bus", "remote", "--channel", "ws://192.168.1.2:8000/"], "loopback"),
    (["--bus", "socketcan", "--channel", "mbnosuchcan0"], "socketcan"),
    (["--duration", "-1"], "--duration"),
])
def test_plant_command_user_errors(argv, msg, capsys):
    from motionbridge.cli import main

    assert main(["plant", "--quiet", *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


class _Recorder(NodeFaults):
    """A fault seam that records what passes through it; ``stuck``: (valve, opening) the valves get;
    ``stroke0``: what the node's first encoder reports; ``deaf``: the node's receiver gets nothing."""

    def __init__(self, stuck=None, stroke0=None, deaf=False):
        self.stuck, self.stroke0, self.deaf = stuck, stroke0, deaf
        self.ticks, self.frames, self.commands, self.plants = [], 0, [], set()

    def on_frame(self, msg):
        self.frames += 1
        return None if self.deaf else msg

    def on_tick(self, plant, t_s, dt_s):
        self.ticks.append((t_s, dt_s))
        self.plants.add(id(plant))

    def on_command(self, u):
        self.commands.append(np.array(u))
        if self.stuck is None:
            return u
        v = np.array(u)
        v[self.stuck[0]] = self.stuck[1]
        return v

    def on_readings(self, r):
        if self.stroke0 is None:
            return r
        s = r.stroke_m.copy()
        s[0] = self.stroke0
        return dataclasses.replace(r, stroke_m=s)


def test_the_fault_seam_is_called_every_tick_and_injects_nothing_by_default(plant):
    """Every tick calls the seam once (on_tick before the step with the node's clock, on_command, on_readings)
    and each frame read passes on_frame; the default seam changes nothing (same frames as a node without it)."""
    rec = _Recorder()
    a, b = Link(plant), None
    try:
        a.node.faults = rec
        out_a = [a.step(np.full(7, 0.05))[1] for _ in range(30)]
        assert [t for t, _ in rec.ticks] == pytest.approx([k * TICK for k in range(30)])
        assert all(dt == TICK for _, dt in rec.ticks) and rec.plants == {id(plant)}
        assert len(rec.commands) == 30 and rec.frames == a.node.frames_read >= 30
        b = Link(plant)
        assert isinstance(b.node.faults, NodeFaults)
        out_b = [b.step(np.full(7, 0.05))[1] for _ in range(30)]
        assert [x.state for x in out_a] == [x.state for x in out_b]
        for x, y in zip(out_a, out_b):
            np.testing.assert_array_equal(x.u_applied, y.u_applied)
    finally:
        a.close()
        if b is not None:
            b.close()


def test_the_fault_seam_changes_what_the_valves_get_and_what_the_sensors_report(plant):
    """A valve stuck open reaches the plant (its cylinder moves) while the NodeTick keeps the node's
    command; a stuck encoder reading is what the node keeps and sends; a deaf receiver reads no frame
    (the node times out on its own watchdog)."""
    link = Link(plant)
    try:
        link.node.faults = _Recorder(stuck=(2, 0.6), stroke0=0.123)
        s0 = plant.truth().stroke_m.copy()
        for _ in range(80):
            _, nt, ss = link.step(np.zeros(7))
        assert nt.state is NodeState.ACTIVE and not nt.u_applied.any()
        assert plant.truth().stroke_m[2] - s0[2] > 1e-3  # the stuck valve extended it
        assert nt.readings.stroke_m[0] == 0.123 and abs(ss.sensors.stroke_m[0] - 0.123) < 1e-5
        link.node.faults = _Recorder(deaf=True)
        n_read = link.node.frames_read
        for _ in range(30):
            _, nt, _ = link.step(np.zeros(7))
        assert link.node.frames_read == n_read and link.node.faults.frames >= 30
        assert nt.state is NodeState.TIMEOUT  # command_timeout_s = 20 ms
    finally:
        link.close()


def test_the_node_builds_and_ticks_without_the_jit():
    """Under numba's debugging mode (NUMBA_DISABLE_JIT=1: the kernels run as Python) the node builds and
    ticks, the same code."""
    import os
    import subprocess
    import sys

    code = ("from motionbridge.config import load_config\n"
            "from motionbridge.platform.plant import Plant\n"
            "from motionbridge.io.plant_node import PlantNode\n"
            "from motionbridge.io.buses import open_bus\n"
            "b = open_bus('virtual', 'no-jit')\n"
            "n = PlantNode(Plant.from_config(load_config(), seed=1), b)\n"
            "for _ in range(3):\n"
            "    nt = n.tick()\n"
            "print(nt.tick, nt.state.name)\n"
            "b.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["3", "INIT"]
