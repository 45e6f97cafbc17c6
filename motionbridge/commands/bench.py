"""``motionbridge bench``: how fast each stage runs on this machine (one JSON object)."""

from __future__ import annotations

import importlib
import pkgutil

from motionbridge import bench
from motionbridge.output import emit


def register(sub) -> None:
    p = sub.add_parser("bench", help="measure the speed of each stage on this machine")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a rough figure)")
    p.add_argument("--live", type=float, metavar="SECONDS", default=None,
                   help="also run the live loop this long and report overruns")
    p.add_argument("--stages", action="store_true",
                   help="also time each stage of the engaged closed-loop tick (stage_us: p50 and mean per tick)")
    p.add_argument("--pacing", type=float, metavar="SECONDS", default=None,
                   help="only the waiting strategies: a plain 1 kHz loop, SECONDS per strategy x priority "
                        "(normal, SCHED_FIFO pinned), each in its own process; prints a table")
    p.add_argument("--load", type=int, metavar="N", default=0,
                   help="with --pacing: N CPU-burning processes (they stop by themselves) during the bench")
    p.add_argument("--rounds", type=int, metavar="R", default=1,
                   help="with --pacing: run every cell R times, interleaved (median and spread)")
    p.add_argument("--strategies", metavar="LIST", default=None,
                   help="with --pacing: comma-separated name[:margin_us] (default "
                        "busy,busy_yield,hybrid:100,hybrid:300,hybrid_yield:300,sleep)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.pacing is not None:
        return _pacing(args)
    result: dict = {}
    for info in sorted(pkgutil.iter_modules(bench.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"motionbridge.bench.{info.name}")
        if not hasattr(mod, "run"):
            continue  # a helper (bench/load.py: the burners)
        result.update(mod.run(args))
    emit(result, args.json)
    return 0


def _pacing(args) -> int:
    from motionbridge.bench import pacing
    from motionbridge.errors import UserError
    from motionbridge.output import table

    if not args.pacing > 0 or args.load < 0 or args.rounds < 1:
        raise UserError("bench --pacing: need SECONDS > 0, --load N >= 0 and --rounds R >= 1")
    try:
        result = pacing.run(args)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        emit(result, True)
    else:
        meta = result["pacing"]
        head = ", ".join(f"{k} {v}" for k, v in meta.items())
        print(f"{head}\n\n{table(result['pacing_table'])}")
    return 0
