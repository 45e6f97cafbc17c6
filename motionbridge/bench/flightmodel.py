"""Flight-model speed: JSBSim alone and one FlightModel.step (with checks and SI conversion)."""

from __future__ import annotations

import time

import numpy as np

from motionbridge.bench import time_calls_us


def run(args) -> dict:
    from motionbridge.config import load_config
    from motionbridge.flightmodel import FlightModel, flightmodel_params

    cfg = load_config(getattr(args, "config", None))
    params = flightmodel_params(cfg)
    from dataclasses import replace

    params = replace(params, rate_hz=120.0)
    fm = FlightModel(params)
    fm.start("cruise")
    n = 2000 if getattr(args, "quick", False) else 20000
    fdm = fm.fdm
    t0 = time.perf_counter()
    for _ in range(n):
        fdm.run()
    wall = time.perf_counter() - t0
    jsbsim_rtf = n * params.dt_s / wall
    fm2 = FlightModel(params)
    fm2.start("cruise")
    cmd = fm2.trim_command
    us = time_calls_us(lambda i: fm2.step(cmd), n)
    return {
        "jsbsim_rtf": jsbsim_rtf,
        "jsbsim_step_us_mean": wall / n * 1e6,
        "flightmodel_step_us_median": float(np.median(us)),
        "flightmodel_step_us_p99": float(np.percentile(us, 99)),
    }
