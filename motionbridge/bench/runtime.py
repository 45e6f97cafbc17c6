"""Bench rows of the runtime: one bridge tick, the whole closed loop offline, and a live run.

Measured in flight, with motion ENGAGED: the platform is raised to neutral and engaged (offline,
not timed), then the pilot flies pitch and roll doublets on the virtual stick around the trim while
the ticks are timed: JSBSim, the C3 cueing, the servo, the monitors, the supervisor, both CAN sides
over the virtual bus and the simulated plant (the valve node, in-process).

* ``tick_us_p50``/``tick_us_p99``: the bridge's own tick as the issue defines it (cueing, receive
  and decode, supervisor, servo (references, force distribution, control), monitors, encode and
  send: ``TickTiming.compute_ns - flight_model_ns``); the valve node and the plant excluded, and the
  JSBSim frame (every 8 or 9 ticks at 120 Hz) too: it is ``flightmodel_step_us_*`` and counts in
  ``closed_loop_rtf``. ``tick_with_fm_us_p99``: the same with the flight-model frames left in.
* ``closed_loop_rtf``: simulated seconds per wall second of all of it (bridge, node, plant, JSBSim).
* ``--stages``: ``stage_us``, each stage's p50 per call and mean per tick in another engaged run.
* ``--live SECONDS``: the same bridge paced to the wall clock (``Bridge.run_live``): overruns and the
  p99 lateness of a tick's start against its deadline.
"""

from __future__ import annotations

import time

import numpy as np

from motionbridge.config import load_config
from motionbridge.snapshot import Command


def _fly_engaged(b, max_raise_s: float = 15.0) -> None:
    """Raise to neutral, engage, wait out the fade (offline)."""
    from motionbridge.supervisor import State

    b.run_offline(0.3, [(0.25, Command("raise"))])
    t_end = b.t_s + max_raise_s
    while b.supervisor.state is not State.NEUTRAL and b.t_s < t_end:
        b.run_offline(0.1)
    if b.supervisor.state is not State.NEUTRAL:
        raise RuntimeError(f"bench: the platform did not reach neutral (state {b.supervisor.state.value})")
    b.run_offline(b.supervisor.params.fade_s + 0.5, [(b.t_s, Command("engage"))])
    if b.supervisor.state is not State.ENGAGED:
        raise RuntimeError(f"bench: motion did not engage (state {b.supervisor.state.value})")


def _doublets(b, trim, t_rel: float) -> None:
    """Pitch and roll doublets of +-0.15 around the trim, 1 s per half, alternating axes every 4 s."""
    phase = int(t_rel) % 4
    sign = 1.0 if int(t_rel * 2.0) % 2 == 0 else -1.0
    if phase < 2:
        b.virtual_stick.set(pitch=min(1.0, max(-1.0, trim.pitch + 0.15 * sign)), roll=trim.roll)
    else:
        b.virtual_stick.set(pitch=trim.pitch, roll=min(1.0, max(-1.0, trim.roll + 0.15 * sign)))


# (label, owner of the method, method name) of the stages ``--stages`` times, in the tick's order
_STAGES = (
    ("operator_commands", "bridge", "_apply_commands"),
    ("flight_model", "bridge", "_flight_model"),
    ("cueing_input", "bridge", "_cueing_block"),
    ("cueing", "cueing", "step_block"),
    ("receive", "port", "receive"),
    ("supervisor", "supervisor", "step"),
    ("trusted_readings", "monitors", "trusted_readings"),
    ("servo", "servo", "step"),
    ("monitors", "monitors", "check"),
    ("valve_override", "monitors", "valve_override"),
    ("send", "port", "send_commands"),
    ("node", "node", "tick"),
    ("node_read_bus", "node", "_read_bus"),
    ("plant", "plant", "step"),
    ("snapshot", "bridge", "snapshot"),
)


def _stage_costs(b, trim, n: int) -> dict:
    """Each stage's cost per call (p50) and per tick (mean over the ticks: a stage called every few
    ticks, as the flight model at 120 Hz, counts at its share), timed by wrapping the stage's method
    on the instance for another ``n`` engaged ticks (the wrappers add ~0.2 us a call; ``tick`` is the
    whole tick with them)."""
    owners = {"bridge": b, "cueing": b.cueing, "port": b.port, "supervisor": b.supervisor, "monitors": b.monitors,
              "servo": b.servo, "node": b.node, "plant": b.node.plant if b.node is not None else None}
    acc: dict[str, list] = {}
    clock = time.perf_counter_ns

    def wrap(obj, name, label):
        f = getattr(obj, name)
        rec = acc.setdefault(label, [])

        def timed(*a, **k):
            t0 = clock()
            r = f(*a, **k)
            rec.append(clock() - t0)
            return r
        setattr(obj, name, timed)

    for label, owner, name in _STAGES:
        if owners[owner] is not None:
            wrap(owners[owner], name, label)
    wrap(b, "tick", "tick")
    try:
        for i in range(n):
            if i % 100 == 0:
                _doublets(b, trim, i * b.dt_s)
            b.tick()
    finally:
        for label, owner, name in _STAGES + (("tick", "bridge", "tick"),):
            if owners[owner] is not None:
                owners[owner].__dict__.pop(name, None)
    out = {}
    for label, v in acc.items():
        us = np.asarray(v, dtype=float) * 1e-3
        out[label] = {"p50": round(float(np.median(us)), 2) if len(us) else 0.0,
                      "per_tick": round(float(us.sum() / n), 2)}
    return out


def run(args) -> dict:
    from motionbridge.runtime import Bridge

    cfg = load_config(getattr(args, "config", None))
    seconds = 2.0 if args.quick else 8.0
    b = Bridge(cfg, channel="bench-runtime")
    try:
        _fly_engaged(b)
        trim = b.fm.trim_command
        b.last_timing = None
        b.settle_memory()  # as run_live does before its loop
        compute, with_fm = [], []
        n = int(round(seconds / b.dt_s))
        t0 = time.perf_counter()
        for i in range(n):
            if i % 100 == 0:
                _doublets(b, trim, i * b.dt_s)
            b.tick()
            lt = b.last_timing
            compute.append((lt.compute_ns - lt.flight_model_ns) * 1e-3)
            with_fm.append(lt.compute_ns * 1e-3)
        wall = time.perf_counter() - t0
        out = {
            "tick_us_p50": float(np.percentile(compute, 50)),
            "tick_us_p99": float(np.percentile(compute, 99)),
            "tick_with_fm_us_p99": float(np.percentile(with_fm, 99)),
            "closed_loop_rtf": seconds / wall,
            "closed_loop_state": b.supervisor.state.value,
        }
        if getattr(args, "stages", False):
            out["stage_us"] = _stage_costs(b, trim, n)
        live = getattr(args, "live", None)
        if live:
            b.overruns = 0
            b.tick_log.clear()
            b.run_live(float(live))
            out["live_seconds"] = float(live)
            out["live_overruns"] = int(b.overruns)
            log = b.tick_log
            out["live_lateness_us_p99"] = float(np.percentile(log.lateness_us(), 99)) if log.count else 0.0
            out["live_tick_us_p99"] = float(np.percentile(log.tick_us(), 99)) if log.count else 0.0
            out["live_state"] = b.supervisor.state.value
        return out
    finally:
        b.close()
