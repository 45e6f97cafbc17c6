"""``motionbridge replay DIR``: play a recorded run on the dashboard (at its own pace, or faster)."""

from __future__ import annotations

import threading
import time

import numpy as np

from motionbridge.output import emit
from motionbridge.io.recording import Telemetry, read_telemetry
from motionbridge.platform.limits import TABLE1
from motionbridge.snapshot import AircraftView, CommandQueue, Snapshot, SnapshotBox


def register(sub) -> None:
    p = sub.add_parser("replay", help="play a recorded run on the dashboard")
    p.add_argument("recording", metavar="DIR", help="a folder written by 'motionbridge run --record'")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (default 1)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--check", action="store_true", help="read and summarise the recording; serve nothing")
    p.add_argument("--json", action="store_true", help="with --check: print the summary as JSON")
    p.set_defaults(func=run)


def snapshot_at(tel: Telemetry, i: int, stroke_max) -> Snapshot:
    c = tel.columns

    def vec(name, n):
        try:
            return tel.vector(name)[i]
        except KeyError:
            return np.zeros(n)

    aircraft = AircraftView(float(c["ias_mps"][i]), float(c["altitude_m"][i]), vec("euler_rad", 3), 1.0,
                            np.array([float(c.get("stick_pitch", np.zeros(tel.n))[i]), 0.0, 0.0]), 0.0,
                            vec("f_pilot_B_mps2", 3), vec("omega_B_radps", 3))
    return Snapshot(
        t_s=float(c["t_s"][i]), wall_ns=time.perf_counter_ns(), state=str(c["state"][i]), faults=(),
        events=("replay",), motion_fade=float(c["fade"][i]), intensity=1.0, cueing_algorithm="(recorded)",
        aircraft=aircraft, pose_ref=vec("x_ref", 6), pose_meas=vec("pose_meas", 6), pose_limits_lo=TABLE1.lo,
        pose_limits_hi=TABLE1.hi, stroke_m=vec("stroke_m", 7), stroke_ref_m=vec("stroke_ref_m", 7),
        stroke_max_m=np.asarray(stroke_max), p1_pa=vec("p1_pa", 7), p2_pa=vec("p2_pa", 7),
        force_n=vec("force_n", 7), force_ref_n=vec("force_ref_n", 7), valve_u=vec("u", 7),
        p_supply_pa=float(c["p_supply_pa"][i]), overruns=int(c["overruns"][i]), lateness_p99_us=0.0,
        bus_load_percent=float("nan"), bad_frames=0,
    )


def run(args) -> int:
    from motionbridge.config import load_config
    from motionbridge.platform.geometry import geometry_from_config

    tel = read_telemetry(args.recording)
    cfg = tel.meta.get("config") or load_config()
    geom = geometry_from_config(cfg)
    t = tel.columns["t_s"]
    if args.check:
        snap = snapshot_at(tel, tel.n - 1, geom.stroke_m)
        emit({"recording": args.recording, "ticks": tel.n, "duration_s": float(t[-1] - t[0]),
              "final_state": snap.state, "unreadable_parts": list(tel.unreadable_parts)}, args.json)
        return 0
    from motionbridge.dashboard.app import Dashboard

    box = SnapshotBox()
    dash = Dashboard(box, CommandQueue(), geom, host=args.host, port=args.port)
    dash.start()
    print(f"motionbridge: replaying {tel.n} ticks on http://{args.host}:{args.port} (Ctrl-C to stop)", flush=True)
    stop = threading.Event()
    try:
        while True:
            start = time.perf_counter()
            step = max(1, int(round(0.02 / max(float(t[1] - t[0]), 1e-6)))) if tel.n > 1 else 1
            for i in range(0, tel.n, step):
                due = start + (t[i] - t[0]) / args.speed
                delay = due - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                box.publish(snapshot_at(tel, i, geom.stroke_m))
            if not args.loop or stop.is_set():
                break
    except KeyboardInterrupt:
        pass
    finally:
        dash.stop()
    return 0
