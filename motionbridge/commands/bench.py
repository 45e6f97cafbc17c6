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
    p.set_defaults(func=run)


def run(args) -> int:
    result: dict = {}
    for info in sorted(pkgutil.iter_modules(bench.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"motionbridge.bench.{info.name}")
        result.update(mod.run(args))
    emit(result, args.json)
    return 0
