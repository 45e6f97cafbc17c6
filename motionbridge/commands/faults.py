"""``motionbridge faults``: every fault scenario in closed loop, offline and seeded (issue 8, docs/safety.md)."""

from __future__ import annotations

from pathlib import Path

from motionbridge.output import emit, table
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("faults", help="run every fault scenario (offline, seeded) from an engaged, moving platform")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", metavar="DIR", help="write one PNG per scenario into this folder")
    p.add_argument("--only", metavar="NAME", action="append", help="run only this scenario (repeatable)")
    p.add_argument("--extra", action="store_true",
                   help="also the scenarios beyond the issue's list (reported under 'extra', e.g. the middle "
                        "cylinder's valve stuck open: not yet safe, docs/safety.md)")
    p.add_argument("--seed", type=int, default=1, help="seed of the plant's sensor noise (default 1)")
    p.add_argument("--processes", type=int, default=2, help="scenarios run in parallel (default 2)")
    p.set_defaults(func=run)


def run(args) -> int:
    from motionbridge.faults import EXTRA_SCENARIOS, SCENARIOS, plot_result, run_all

    names = {s.name for s in SCENARIOS + EXTRA_SCENARIOS}
    extra_names = {s.name for s in EXTRA_SCENARIOS}
    if args.only:
        bad = [n for n in args.only if n not in names]
        if bad:
            raise UserError(f"unknown scenario {bad[0]!r}; choose from {', '.join(sorted(names))}")
    if not 1 <= args.processes <= 16:
        raise UserError(f"--processes must be 1..16, got {args.processes}")
    plot_dir = None
    if args.plot:
        plot_dir = Path(args.plot)
        plot_dir.mkdir(parents=True, exist_ok=True)
    every = run_all(args.only, seed=args.seed, processes=args.processes, extra=args.extra)
    if plot_dir is not None:
        for r in every:
            plot_result(r, plot_dir / f"{r.name}.png")
    results = [r for r in every if r.name not in extra_names]
    extra = [r for r in every if r.name in extra_names]
    safe = lambda rs: all(r.limits_ok and r.final_state == "parked" for r in rs)  # noqa: E731
    all_safe = safe(results)
    data = {"scenarios": [r.as_dict() for r in results], "all_safe": all_safe}
    if extra:
        data["extra"] = [r.as_dict() for r in extra]
        data["extra_all_safe"] = safe(extra)
    rows = [{"scenario": r.name, "detected ms": "-" if r.detected_ms is None else f"{r.detected_ms:.0f}",
             "path": r.path, "peak a m/s^2": f"{r.peak_acceleration_m_s2:.2f}",
             "peak jerk m/s^3": f"{r.peak_jerk_m_s3:.1f}", "impact m/s": f"{r.impact_speed_m_s:.3f}",
             "final": r.final_state,
             "limits": "ok" if r.limits_ok else "EXCEEDED: " + "; ".join(r.limit_violations[:2])}
            for r in results + extra]
    text = table(rows) + f"\nall safe: {all_safe}"
    if extra:
        text += f"  (extra scenarios: {'all safe' if data['extra_all_safe'] else 'NOT all safe'})"
    emit(data, args.json, text)
    return 0 if all_safe and (not extra or data["extra_all_safe"]) else 1
