"""Bench rows of the CAN codec: one tick's encode of the 7 valve commands and check and decode of the 7
cylinders' sensors (``can_codec_us_*``: the codec with CRC, counter and range checks, the typed messages
built), and the same with cantools' own ``encode``/``decode`` as the baseline (``can_cantools_us_median``)."""

from __future__ import annotations

import numpy as np

from motionbridge.bench import time_calls_us


def run(args) -> dict:
    from motionbridge.io.messages import Codec, FrameChecker, NodeState, ValveCommand, load_database

    codec = Codec()
    n = 2000 if args.quick else 20000
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (n + 100, 7))
    sensors = []
    for i in range(n + 100):
        s = codec.sensors_from_si(rng.uniform(0.0, 1.1, 7), rng.uniform(1e5, 1e6, 7), rng.uniform(1e5, 1e6, 7),
                                  9e5, np.zeros(7, bool), np.zeros(7, bool), np.zeros(7, bool), np.zeros(7, bool),
                                  i & 0xFF, NodeState.ACTIVE, False, i)
        sensors.append(codec.encode(s, i & 0xFF)[1])
    checker = FrameChecker(codec, ("Sensors",))
    sn_id = codec.sn.frame_id

    def one_tick(i: int) -> None:
        codec.encode(ValveCommand(u[i]), i & 0xFF)
        checker.check(sn_id, sensors[i], i * 1e-3)

    codec_us = time_calls_us(one_tick, n)
    db = load_database()
    vc, sn = db.get_message_by_name("ValveCommand"), db.get_message_by_name("Sensors")

    def one_tick_cantools(i: int) -> None:
        vals = {"VC_CRC": 0, "VC_Counter": i & 0xFF, "VC_Mode": 1, "VC_Isolate": 0, "VC_IsoReset": 0}
        vals.update({f"VC_U{k}": float(u[i, k]) for k in range(7)})
        vc.encode(vals)
        sn.decode(sensors[i])

    cantools_us = time_calls_us(one_tick_cantools, n // 4)
    return {
        "can_codec_us_median": float(np.median(codec_us)),
        "can_codec_us_p99": float(np.percentile(codec_us, 99)),
        "can_cantools_us_median": float(np.median(cantools_us)),
    }
