"""Bench rows of the runtime: one bridge tick, the whole closed loop offline, and a live run."""

from __future__ import annotations

import time

import numpy as np

from motionbridge.config import load_config
from motionbridge.snapshot import Command


def run(args) -> dict:
    from motionbridge.runtime import Bridge

    cfg = load_config(getattr(args, "config", None))
    seconds = 2.0 if args.quick else 8.0
    b = Bridge(cfg, channel="bench-runtime")
    try:
        b.run_offline(1.0, [(0.3, Command("raise"))])  # compiles the kernels, starts moving
        b.last_timing = None
        compute = []
        t0 = time.perf_counter()
        n = int(round(seconds / b.dt_s))
        for _ in range(n):
            b.tick()
            compute.append(b.last_timing.compute_ns * 1e-3)
        wall = time.perf_counter() - t0
        out = {
            "tick_us_p50": float(np.percentile(compute, 50)),
            "tick_us_p99": float(np.percentile(compute, 99)),
            "closed_loop_rtf": seconds / wall,
        }
        live = getattr(args, "live", None)
        if live:
            b.overruns = 0
            b.lateness_us.clear()
            b.run_live(float(live))
            out["live_seconds"] = float(live)
            out["live_overruns"] = int(b.overruns)
            out["live_lateness_us_p99"] = b.lateness_p99_us()
            out["live_tick_us_p99"] = float(np.percentile(b.tick_us, 99)) if b.tick_us else 0.0
        return out
    finally:
        b.close()
