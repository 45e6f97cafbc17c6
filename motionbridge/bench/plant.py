"""``plant_rtf``: simulated seconds per wall second of the whole seven-cylinder plant at its substep.

The plant (rigid body, seven cylinders with valves, tubes, friction, end stops, supply, sensors; every
non-ideal effect as configured) is stepped one 1 ms control tick per call, as the live loop does,
with valve commands that keep the platform moving (:func:`~motionbridge.platform.plant.excitation_commands`).
"""

from __future__ import annotations

import time

import numpy as np

from motionbridge.bench import time_calls_us
from motionbridge.config import load_config
from motionbridge.platform.plant import Plant, excitation_commands

TICK_S = 1e-3


def run(args) -> dict:
    cfg = load_config(getattr(args, "config", None))
    plant = Plant.from_config(cfg, seed=0)
    n = 1000 if getattr(args, "quick", False) else 5000
    u = excitation_commands(n + 50, TICK_S, seed=0, amplitude=0.3)
    def tick(i: int) -> None:
        plant.step(u[i % len(u)], TICK_S)

    plant.step(u[0], TICK_S)  # compile (or load the cached kernel) before timing
    plant.reset()
    t0 = time.perf_counter()
    per_tick = time_calls_us(tick, n, warmup=50)
    wall = time.perf_counter() - t0
    sim = (n + 50) * TICK_S
    return {
        "plant_rtf": round(sim / wall, 2),
        "plant_substep_s": plant.substep_s,
        "plant_tick_us_p50": round(float(np.percentile(per_tick, 50)), 2),
        "plant_tick_us_p99": round(float(np.percentile(per_tick, 99)), 2),
    }
