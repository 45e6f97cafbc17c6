"""Delivery jitter of a process bus (python-can-remote between two processes), reproduced in-process.

:class:`JitterBus` wraps a node's or the bridge's python-can virtual bus: every frame it receives is held
back a seeded random 0..``max_hold`` bridge ticks (with probability ``p_hold``), in order (a frame never
overtakes an earlier one, so a held frame bunches the ones behind it), none dropped; a bridge tick is
skipped now and then (the node runs a tick without a new command). Before the valve-residual monitor
mapped the node's echoed command to the node tick it was applied at (``Monitors._applied_command``,
``monitors.echo_at``), this flight's residual reached 1.07 times its allowance on a healthy plant
(0.67 with the mapping). Measured on pitch_doublet engaged, peak |residual| / allowance, before -> after:
no jitter 0.38 -> 0.38; both sides 0-3 ms 20 %: 1.10 -> 0.58; 0-6 ms 10 % and 1 % skipped: 1.19 -> 0.70;
every frame held
0-6 ms: a ``valve_residual`` fault (then ``valve_isolated``) after 4 s. (Every frame held 0-4 ms or more
also degrades the closed loop itself: ``supply_low`` and ``forward_kinematics`` faults, not the
monitors' doing.)"""

from collections import deque

import numpy as np

from motionbridge.commands.run import DelayedScript, resolve_script
from motionbridge.config import load_config
from motionbridge.faults import _start_at_neutral
from motionbridge.flightmodel.pilot_input import ScriptedInput
from motionbridge.runtime import Bridge
from motionbridge.snapshot import Command
from motionbridge.supervisor import State


class JitterBus:
    """A python-can bus whose received frames arrive 0..``max_hold`` ticks of ``clock()`` late (seeded,
    with probability ``p_hold`` each), in order, none dropped; everything else is the wrapped bus's."""

    def __init__(self, inner, clock, max_hold: int, seed: int, p_hold: float = 1.0):
        self.inner, self.clock, self.max_hold, self.p_hold = inner, clock, max_hold, p_hold
        self.rng = np.random.default_rng(seed)
        self.queue: deque = deque()
        self.last_release = -1
        self.held = 0

    def recv(self, timeout=None):
        now = self.clock()
        while (m := self.inner.recv(0.0)) is not None:
            hold = int(self.rng.integers(0, self.max_hold + 1)) if self.rng.uniform() < self.p_hold else 0
            release = max(self.last_release, now + hold)
            self.held += release > now
            self.last_release = release
            self.queue.append((release, m))
        if self.queue and self.queue[0][0] <= now:
            return self.queue.popleft()[1]
        return None

    def send(self, msg, timeout=None):
        return self.inner.send(msg, timeout)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def fly_with_jitter(max_hold: int, p_hold: float, skip_p: float, seed: int = 1, engaged_s: float = 6.0,
                    script: str = "pitch_doublet"):
    """Raise, engage and fly ``script`` for ``engaged_s`` with both buses jittered; returns (faults,
    state, peak |residual| / allowance, frames held)."""
    b = Bridge(load_config(), channel=f"jitter-{max_hold}-{p_hold}-{seed}", seed=1)
    rng = np.random.default_rng(seed + 100)
    try:
        clock = lambda: b.k  # noqa: E731
        b.node.bus = JitterBus(b.node.bus, clock, max_hold, seed, p_hold)  # commands to the node
        b.port.bus = JitterBus(b.port.bus, clock, max_hold, seed + 1, p_hold)  # sensors to the bridge
        _start_at_neutral(b)
        sc = ScriptedInput.from_csv(resolve_script(script), b.fm.trim_command)
        pilot = DelayedScript(sc, b.fm.trim_command)
        b.pilot = pilot
        sup = b.supervisor

        def tick():
            if skip_p and rng.uniform() < skip_p:
                b.node.tick()  # a bridge deadline missed: the node ticks without a new command
            b.tick()

        while sup.state is not State.NEUTRAL and b.t_s < 2.0:
            tick()
        b.apply_command(Command("engage", client="test"), b.t_s)
        pilot.start(b.t_s)
        t_end = b.t_s + engaged_s
        ratio = 0.0
        m = b.monitors
        while b.t_s < t_end and not sup.faults:
            tick()
            ratio = max(ratio, float(np.max(np.abs(m.last_residual) / m.last_residual_allowed)))
        return tuple(sup.faults), sup.state.value, ratio, b.node.bus.held + b.port.bus.held
    finally:
        b.close()


def test_jitter_bus_without_holds_is_the_plain_bus():
    a, b = deque([1, 2, 3]), []

    class Inner:
        state = "ok"

        def recv(self, timeout=None):
            return a.popleft() if a else None

    j = JitterBus(Inner(), lambda: 0, 0, 1)
    while (m := j.recv(0.0)) is not None:
        b.append(m)
    assert b == [1, 2, 3] and j.state == "ok" and j.held == 0


def test_process_bus_jitter_raises_no_valve_residual_false_alarm():
    faults, state, ratio, held = fly_with_jitter(max_hold=4, p_hold=0.3, skip_p=0.01)
    assert held > 1000  # the jitter is there
    assert faults == (), faults
    assert state == "engaged"
    assert 0.0 < ratio < 0.9, ratio  # before the fix: 1.07
