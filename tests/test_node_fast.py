"""The valve node's fused tick (motionbridge.io._node_kernel) against its general path, frame for frame.

Two nodes on two plants built alike (same seed) get the same frames every tick; one may take the fused
tick, the other never does. Everything they do must agree to the bit: the frames they send, their
NodeTicks, their counters and drops, and the plants' states. The script makes the fused tick decline
every way it can (every frame kind and fault it does not take) and take the rest.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.faults import PlantFault
from motionbridge.io.buses import fd_frame, open_bus
from motionbridge.io.messages import BridgeHeartbeat, Codec, EStop, EStopReason, NodeState, SupervisorCode, ValveMode
from motionbridge.io.plant_node import NodeParams, PlantNode
from motionbridge.platform.plant import Plant

_channels = itertools.count()
_CODEC = Codec()
_FID_VC = _CODEC.message_set["ValveCommand"].frame_id


class Side:
    """A node on its own channel and plant, with a sender that injects the frames and reads the node's."""

    def __init__(self, fast: bool, seed: int = 7):
        name = f"test-node-fast-{next(_channels)}"
        self.node_bus, self.peer = open_bus("virtual", name), open_bus("virtual", name)
        self.plant = Plant.from_config(load_config(), seed=seed)
        self.node = PlantNode(self.plant, self.node_bus, NodeParams())
        if not fast:
            self.node._fast = False
        self.fused = 0
        real = self.node._tick_fast

        def counted(msg, t, *counts):
            nt = real(msg, t, *counts)
            self.fused += nt is not None
            return nt

        self.node._tick_fast = counted

    def tick(self, frames):
        for fid, data in frames:
            self.peer.send(fd_frame(fid, bytearray(data)))
        nt = self.node.tick()
        sent = []
        while (m := self.peer.recv(0.0)) is not None:
            sent.append((m.arbitration_id, bytes(m.data)))
        return nt, sent

    def close(self):
        self.node_bus.shutdown()
        self.peer.shutdown()


class Script:
    """The bridge's frames, by hand: commands and heartbeats with their own counters."""

    def __init__(self):
        self.c_vc = 0
        self.c_hb = 0
        self.c_es = 0

    def vc(self, u, mode=ValveMode.ENABLE, isolate=0, reset=False, counter=None):
        c = self.c_vc if counter is None else counter
        if counter is None:
            self.c_vc = (self.c_vc + 1) & 0xFF
        return _CODEC.encode_valve_command(np.asarray(u, dtype=float), mode, c, isolate, reset)

    def hb(self):
        fid, data = _CODEC.encode(BridgeHeartbeat(SupervisorCode.ENGAGED, False, 0), self.c_hb)
        self.c_hb = (self.c_hb + 1) & 0xFF
        return fid, data

    def estop(self, active: bool):
        fid, data = _CODEC.encode(EStop(active, EStopReason.OPERATOR if active else EStopReason.NONE), self.c_es)
        self.c_es = (self.c_es + 1) & 0xFF
        return fid, data


def _u(k: int) -> np.ndarray:
    return 0.3 * np.sin(0.05 * k + np.arange(7))


def _script():
    """Per tick, the frames the bridge side sends (a list of (fid, data)); with what each part tests."""
    s = Script()
    ticks = []
    k = 0

    def cmd(n, hb_every=10, **kw):
        nonlocal k
        for _ in range(n):
            frames = [s.hb()] if k % hb_every == 0 else []
            frames.append(s.vc(_u(k), **kw))
            ticks.append(frames)
            k += 1

    cmd(40)  # INIT -> SAFE -> ACTIVE (resume_frames), then fused ticks (heartbeat ticks: two frames)
    ticks.append([])  # a tick without a frame: the last command held
    cmd(5)
    s.c_vc = (s.c_vc + 1) & 0xFF  # a frame lost on the bus: the next one has lost = 1, the fused tick counts it
    cmd(5)
    bad = bytearray(s.vc(_u(k))[1])
    bad[5] ^= 0x40  # a CRC error, alone in its tick: declined, dropped by the general path
    ticks.append([(_FID_VC, bytes(bad))])
    cmd(5)
    last = ticks[-1][-1]
    ticks.append([last])  # the same frame again: a repeated counter, declined
    cmd(3)
    ticks.append([s.vc(_u(k), counter=(s.c_vc + 200) & 0xFF)])  # a stale counter
    cmd(3)
    cmd(3, mode=ValveMode.SAFE)  # mode SAFE: declined, the node goes SAFE
    cmd(15)  # enabled again: ACTIVE after resume_frames, fused again
    ticks.append([s.vc(_u(k)), s.vc(_u(k + 1))])  # two commands in one tick: the general path
    cmd(5)
    cmd(1, reset=True)  # VC_IsoReset with nothing isolated: declined, handled by the general path
    cmd(10)
    cmd(25, hb_every=1000)  # the heartbeat stops: fused while it is fresh, then declined (100 ms)
    cmd(130)  # heartbeats again: the node resumes after its timeout and hold
    ticks.append([s.estop(True)])  # an e-stop, then its release and the stream again
    cmd(3)
    ticks.append([s.estop(False)])
    cmd(30)
    cmd(1, isolate=0b0000100)  # an isolation bit: declined; the node isolates valve 2 and descends
    cmd(40)
    return ticks


def _same_tick(a, b, k):
    (na, fa), (nb, fb) = a, b
    assert fa == fb, f"tick {k}: the frames sent differ"
    assert (na.tick, na.t_s, na.state, na.frames_read, na.frames_accepted) == \
        (nb.tick, nb.t_s, nb.state, nb.frames_read, nb.frames_accepted), f"tick {k}"
    assert np.array_equal(na.u_applied, nb.u_applied), f"tick {k}: u_applied"
    ra, rb = na.readings, nb.readings
    for f in ("stroke_m", "p1_pa", "p2_pa", "p1_clipped", "p2_clipped", "command_saturated"):
        assert np.array_equal(getattr(ra, f), getattr(rb, f)), f"tick {k}: readings.{f}"
    assert (ra.t_s, ra.p_supply_pa, ra.supply_low) == (rb.t_s, rb.p_supply_pa, rb.supply_low), f"tick {k}"


def _same_node(x: PlantNode, y: PlantNode):
    for f in ("state", "tick_count", "frames_read", "frames_sent", "state_changes", "_cmd_echo", "_enable_run",
              "_sn_counter", "_hb_counter", "_timeout_since"):
        assert getattr(x, f) == getattr(y, f), f
    assert np.array_equal(x._u_cmd, y._u_cmd)
    assert np.array_equal(x.isolated, y.isolated)
    assert x.drops == y.drops and x.checker.accepted == y.checker.accepted
    assert x.checker.last_times == y.checker.last_times
    assert np.array_equal(x.checker._mem[:x.checker._pool_at], y.checker._mem[:y.checker._pool_at])
    assert np.array_equal(x.plant.state_vector(), y.plant.state_vector())


def test_fused_tick_equals_the_general_path_frame_for_frame():
    fast, general = Side(True), Side(False)
    try:
        states = set()
        for k, frames in enumerate(_script()):
            a, b = fast.tick(frames), general.tick(frames)
            _same_tick(a, b, k)
            _same_node(fast.node, general.node)
            states.add(a[0].state)
        _same_node(fast.node, general.node)
        # the script went through every state, the fused tick took most ticks and the general path none
        assert states == {NodeState.INIT, NodeState.SAFE, NodeState.ACTIVE, NodeState.TIMEOUT, NodeState.ESTOP}
        assert general.fused == 0
        assert fast.fused > 250  # (the heartbeat ticks among them: heartbeat, then the fused command)
        assert fast.node.drops.as_dict()["lost"] >= 1 and fast.node.drops.as_dict()["bad_crc"] == 1
        assert fast.node.isolated[2]
    finally:
        fast.close()
        general.close()


def _committed(checker):
    """What a check commits: every stream's last counter and timed-out flag, the pool's cursors and the
    rows below them (the messages handed out); the rest of its table is the check's scratch."""
    from motionbridge.io import messages as M

    mem = checker._mem
    f, b = int(mem[M._M_FCUR]), int(mem[M._M_BCUR])
    return (checker._last_counter, checker._timed_out, f, b, checker._F[:f].tobytes(), checker._B[:b].tobytes(),
            checker.accepted, checker.drops)


def test_the_entry_point_gets_the_types_it_was_compiled_for():
    """The fused kernel is called through its entry point, without the dispatcher's type resolution:
    every argument of every call in a run (pool renewals, isolation, e-stop and timeouts included)
    must have the numba type of the signature it was taken for."""
    from motionbridge.io import plant_node as PN

    side = Side(True)
    try:
        node = side.node
        assert set(node._fast_entry) == {bytearray, bytes}
        assert all(node._fast_entry[t] is not PN._node_tick_fast for t in node._fast_entry)  # (this numba has them)
        calls = []
        for t, entry in list(node._fast_entry.items()):
            def checked(*args, _entry=entry, _sig=node._fast_sig[t]):
                calls.append(tuple(PN._node_tick_fast.typeof_pyval(a) for a in args) == _sig)
                return _entry(*args)

            node._fast_entry[t] = checked
        for frames in _script():
            side.tick(frames)
        assert len(calls) > 150 and all(calls)
    finally:
        side.close()


def test_fused_tick_declines_without_a_trace():
    """A declined call (here: every kind of frame it does not take) leaves the checker's words and the
    plant exactly as they were: the general path decides the frame as if it had not happened."""
    side = Side(True)
    try:
        s = Script()
        for k in range(30):
            side.tick([s.hb(), s.vc(_u(k))] if k % 10 == 0 else [s.vc(_u(k))])
        assert side.node.state is NodeState.ACTIVE
        node, plant = side.node, side.plant
        t = node.t_s
        for fid, data in [s.vc(_u(0), mode=ValveMode.SAFE), s.vc(_u(0), isolate=1), s.vc(_u(0), reset=True),
                          (fid := _FID_VC, bytes(len(s.vc(_u(0))[1]))), s.hb()]:
            before = _committed(node.checker)
            x = plant.state_vector().copy()
            assert node._tick_fast(fd_frame(fid, bytearray(data)), t) is None
            assert _committed(node.checker) == before
            assert np.array_equal(plant.state_vector(), x)
    finally:
        side.close()


def test_a_plant_failure_after_the_check_leaves_what_the_general_path_leaves():
    """The plant raising after the frame was accepted: the frame's effects stand on both paths."""
    fast, general = Side(True), Side(False)
    try:
        s = Script()
        script = [[s.hb(), s.vc(_u(k))] if k % 10 == 0 else [s.vc(_u(k))] for k in range(31)]
        for frames in script[:-1]:
            fast.tick(frames)
            general.tick(frames)
        for side, name in ((fast, "tick_with"), (general, "step")):
            real = getattr(side.plant, name)

            def failing(*a, _real=real):
                r = _real(*a)
                if r is not None:
                    raise FloatingPointError("plant state became non-physical (test)")
                return r

            setattr(side.plant, name, failing)
        accepted = []
        real_accept = fast.node._fast_accept
        fast.node._fast_accept = lambda *a: accepted.append(a) or real_accept(*a)
        for side in (fast, general):
            with pytest.raises(FloatingPointError):
                side.tick(script[-1])
        assert len(accepted) == 1  # the failing tick was the fused one: accepted, then the plant raised
        _same_node(fast.node, general.node)
        assert fast.node._cmd_echo == script[-1][-1][1][1]
    finally:
        fast.close()
        general.close()


def test_a_wrapped_plant_never_takes_the_fused_tick():
    """A fault wrapper around the plant (motionbridge.faults) sees every step: the fused tick runs on
    the plant class itself only."""
    side = Side(True)
    try:
        steps = []
        wrapped = PlantFault(side.plant)
        real = wrapped.step
        wrapped.step = lambda u, dt: steps.append(1) or real(u, dt)
        side.node.plant = wrapped
        s = Script()
        for k in range(40):
            side.tick([s.hb(), s.vc(_u(k))] if k % 10 == 0 else [s.vc(_u(k))])
        assert side.node.state is NodeState.ACTIVE
        assert side.fused == 0 and len(steps) == 40
    finally:
        side.close()


def test_the_node_builds_and_ticks_without_the_jit():
    """Under numba's debugging mode (NUMBA_DISABLE_JIT=1: the kernels run as Python) the node still
    builds, with the dispatcher itself in place of an entry point, and ticks."""
    import os
    import subprocess
    import sys

    code = ("from motionbridge.config import load_config\n"
            "from motionbridge.platform.plant import Plant\n"
            "from motionbridge.io.plant_node import PlantNode\n"
            "from motionbridge.io.buses import open_bus\n"
            "b = open_bus('virtual', 'no-jit')\n"
            "n = PlantNode(Plant.from_config(load_config(), seed=1), b)\n"
            "assert all(s is None for s in n._fast_sig.values())\n"
            "for _ in range(3):\n"
            "    nt = n.tick()\n"
            "print(nt.tick, nt.state.name)\n"
            "b.shutdown()\n")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["3", "INIT"]
