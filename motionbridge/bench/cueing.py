"""Speed of one cueing tick (``cueing_step_us_median``): the configured algorithm, engaged, on the
seeded turbulence profile, with the stroke guard of the configured platform."""

from __future__ import annotations

import numpy as np

from motionbridge.bench import time_calls_us


def run(args) -> dict:
    from motionbridge.config import load_config
    from motionbridge.cueing import build_cueing
    from motionbridge.cueing.profiles import turbulence

    cfg = load_config(getattr(args, "config", None))
    m = build_cueing(cfg, engaged=True)
    n = 2000 if getattr(args, "quick", False) else 20000
    prof = turbulence(dt_s=m.dt_s, duration_s=(n + 100) * m.dt_s)
    samples = [prof.sample(k) for k in range(len(prof))]
    us = time_calls_us(lambda i: m.step(**samples[i]), n, warmup=50)
    return {"cueing_step_us_median": float(np.median(us)), "cueing_step_us_p99": float(np.percentile(us, 99)),
            "cueing_algorithm": m.params.algorithm}
