"""``motionbridge latency-test``: transport delay, stick to platform, against the 150 ms limit.

See :mod:`motionbridge.latency` for the two styles, the threshold and the budget.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from motionbridge.output import emit, table
from motionbridge.config import load_config
from motionbridge.latency import LIMIT_MS, LatencyProbe, passes
from motionbridge.snapshot import Command
from motionbridge.supervisor import State


def register(sub) -> None:
    p = sub.add_parser("latency-test", help="measure the transport delay (stick to platform) against 150 ms")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--runs", type=int, default=3, help="runs of each style (default 3)")
    p.add_argument("--live", action="store_true", help="also run through the real-time loop (wall clock)")
    p.add_argument("--host-link", action="store_true",
                   help="also run through the live system: the host process (JSBSim, the stick), the motion link, "
                        "the motion computer (wall clock)")
    p.add_argument("--fgnet-listen", metavar="HOST:PORT",
                   help="also run the regulatory style through the live motion computer fed by FGNetFDM on this "
                        "address (e.g. from 'motionbridge fly --fgnet-out HOST:PORT --realtime')")
    p.add_argument("--report", metavar="DIR", help="write plots (like the paper's Figure 15) and the JSON here")
    p.add_argument("--threshold-deg", type=float, default=0.05, help="first discernible pitch (default 0.05 deg)")
    p.add_argument("--seed", type=int, default=1)
    p.set_defaults(func=run)


def measure(cfg, runs: int, live: bool, threshold_deg: float, seed: int, channel: str = "latency",
            host_link: bool = False, fgnet_listen: str | None = None) -> LatencyProbe:
    from motionbridge.runtime import Bridge

    system = None
    if fgnet_listen:
        host_link = True  # (the same live system, its motion from FGNetFDM: the regulatory style only)
    if host_link:  # the live system: the stick moves in the host process, the motion crosses the link
        from motionbridge.live import LiveSystem

        system = LiveSystem(cfg, source="fgnet" if fgnet_listen else "host", listen=fgnet_listen, joystick=False,
                            dashboard=None, seed=seed).start()
        b = system.bridge
        wait = system.waiter()
        live_advance = lambda s: b.run_live(s, wait=wait)  # noqa: E731
    else:
        b = Bridge(cfg, channel=channel, seed=seed)
        live_advance = b.run_live
    # sample the flight model's frame phase: successive runs start 1/runs of a frame later
    probe = LatencyProbe(runs=runs, threshold_deg=threshold_deg, phase_step_s=b.fm_dt_s / max(runs, 1),
                         styles=b.latency_probe.styles)
    b.hooks[b.hooks.index(b.latency_probe)] = probe
    b.latency_probe = probe
    try:
        advance = live_advance if live or host_link else b.run_offline
        if host_link:
            advance(0.5)
        else:
            b.run_offline(0.5)
        b.apply_command(Command("raise", token=b.operator_token), b.t_s)
        for _ in range(300):
            if b.supervisor.state is State.NEUTRAL:
                break
            (advance if host_link else b.run_offline)(0.1)
        b.apply_command(Command("engage", token=b.operator_token), b.t_s)
        probe.start_request(b.t_s)
        limit = b.t_s + 2 * runs * len(probe.styles) * (probe.settle_s + probe.recover_s + 2.0) + 10.0
        while not probe.done and b.t_s < limit:
            if b.supervisor.state is not State.ENGAGED:
                break
            advance(0.5)
        probe.faults = b.supervisor.fault_lines()
        return probe
    finally:
        if system is not None:
            system.close()
        else:
            b.close()


def _plot(probe: LatencyProbe, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, style in zip(axes, ("pilot", "regulatory")):
        rs = [r for r in probe.results if r.style == style]
        if not rs:
            continue
        r = rs[0]
        t = np.array(r.trace_t_s) * 1e3
        ax2 = ax.twinx()
        ax2.plot(t, r.trace_input, color="grey", lw=1, label="input")
        ax2.set_ylabel("stick pitch [-1..1]" if style == "pilot" else "injected pitch accel [rad/s^2]")
        ax.plot(t, r.trace_ref_deg, "k--", lw=1, label="reference pitch")
        ax.plot(t, r.trace_meas_deg, lw=1.2, label="measured pitch")
        ax.axvline(r.delay_ms, color="r", lw=0.8)
        ax.set(xlim=(-20, 250), xlabel="time after input [ms]", ylabel="pitch [deg]",
               title=f"{style}: {r.delay_ms:.0f} ms (limit {LIMIT_MS:.0f} ms)")
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(args) -> int:
    if args.runs < 1:
        from motionbridge.errors import UserError

        raise UserError(f"--runs must be at least 1, got {args.runs}")
    cfg = load_config(args.config)
    probe = measure(cfg, args.runs, False, args.threshold_deg, args.seed)
    results = list(probe.results)
    data = {
        "runs": [r.as_dict() for r in results],
        "pilot": probe.summary("pilot"),
        "regulatory": probe.summary("regulatory"),
        "limit_ms": LIMIT_MS,
        "threshold_deg": args.threshold_deg,
    }
    budget = {}
    for style in ("pilot", "regulatory"):
        rs = [r for r in results if r.style == style]
        if rs:
            budget[style] = {k: float(np.median([getattr(r, k) for r in rs]))
                             for k in ("flight_model_ms", "cueing_ms", "platform_ms")}
    data["budget_median_ms"] = budget
    ok = passes(results) and len(results) == 2 * args.runs
    if args.live:
        live = measure(cfg, args.runs, True, args.threshold_deg, args.seed, channel="latency-live")
        lr = list(live.results)
        walls = [r.wall_ms for r in lr if r.wall_ms is not None]
        data["live"] = {
            "pilot": live.summary("pilot"), "regulatory": live.summary("regulatory"),
            "wall_median_ms": float(np.median(walls)) if walls else None,
            "wall_max_ms": float(np.max(walls)) if walls else None,
            "runs": [r.as_dict() for r in lr],
        }
        ok = ok and passes(lr) and all(w <= LIMIT_MS for w in walls) and len(lr) == 2 * args.runs
        results_live = live
    for key, wanted, kw in (("host_link", args.host_link, {"host_link": True}),
                            ("fgnet", args.fgnet_listen, {"fgnet_listen": args.fgnet_listen})):
        if not wanted:
            continue  # through the live system: the host process (both styles) or an FGNetFDM source (regulatory)
        probe_live = measure(cfg, args.runs, True, args.threshold_deg, args.seed, **kw)
        rs = list(probe_live.results)
        walls = [r.wall_ms for r in rs if r.wall_ms is not None]
        data[key] = {**{style: probe_live.summary(style) for style in probe_live.styles},
                     "wall_median_ms": float(np.median(walls)) if walls else None,
                     "wall_max_ms": float(np.max(walls)) if walls else None,
                     "runs": [r.as_dict() for r in rs], "faults": list(probe_live.faults)}
        ok = ok and passes(rs) and all(w <= LIMIT_MS for w in walls) and len(rs) == args.runs * len(probe_live.styles)
    data["pass"] = bool(ok)
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        _plot(probe, out / "latency.png", "Transport delay, offline (cf. paper Figure 15)")
        if args.live:
            _plot(results_live, out / "latency_live.png", "Transport delay, live loop")
        (out / "latency.json").write_text(json.dumps(
            {**data, "traces": [r.as_dict(traces=True) for r in results]}, indent=2,
            default=lambda v: None if isinstance(v, float) and not math.isfinite(v) else v))
        data["report"] = str(out)
    text = table([{"style": r["style"], "delay_ms": r["delay_ms"], "wall_ms": r["wall_ms"],
                   **r["budget"]} for r in data["runs"]]) + (
        f"\n\npilot median {data['pilot']['median_ms']} ms, max {data['pilot']['max_ms']} ms; regulatory median "
        f"{data['regulatory']['median_ms']} ms, max {data['regulatory']['max_ms']} ms; limit {LIMIT_MS:.0f} ms; "
        f"pass: {data['pass']}")
    emit(data, args.json, text)
    return 0 if ok else 1
