"""The OMCT through the whole chain (cueing, kinematics, controllers, simulated plant)."""

import numpy as np

from motionbridge.config import load_config
from motionbridge.cueing.limiter import StrokeGuard
from motionbridge.cueing.omct import CHANNELS, FREQUENCIES_RAD_S, cueing_factory, platform_factory, run_channel, settle_time_s
from motionbridge.cueing.params import params_from_config
from motionbridge.platform.geometry import servoflight


def test_platform_follows_the_cueing_with_a_small_extra_lag():
    cfg = load_config()
    params, geom = params_from_config(cfg), servoflight()
    roll = next(c for c in CHANNELS if c.name == "roll")
    w = (FREQUENCIES_RAD_S[9],)  # 6.3 rad/s
    settle = settle_time_s(params)
    alone = run_channel(roll, cueing_factory(params, geom.neutral_pose, StrokeGuard(geom, params.limits.stroke_margin_m)),
                        geom.neutral_pose, settle, w)
    through = run_channel(roll, platform_factory(cfg, params, geom), geom.neutral_pose, settle, w)
    assert abs(through.gain[0] / alone.gain[0] - 1.0) < 0.1
    lag_deg = alone.phase_deg[0] - through.phase_deg[0]
    lag_ms = np.radians(lag_deg) / w[0] * 1e3
    assert 0.0 < lag_ms < 60.0  # the platform adds a lag (tube delay, spool, force loop), below the paper's 60 ms
