"""``motionbridge experiment NAME``: the offline experiments in :mod:`motionbridge.experiments`."""

from __future__ import annotations

import importlib
import pkgutil

from motionbridge import experiments
from motionbridge.output import emit


def _modules():
    for info in sorted(pkgutil.iter_modules(experiments.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            yield importlib.import_module(f"motionbridge.experiments.{info.name}")


def register(sub) -> None:
    p = sub.add_parser("experiment", help="run an offline experiment (workspace, roll-tracking, ...)")
    names = p.add_subparsers(dest="experiment", metavar="NAME")
    names.required = True
    for mod in _modules():
        ep = names.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        ep.add_argument("--json", action="store_true", help="print the result as JSON")
        ep.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
        mod.add_arguments(ep)
        ep.set_defaults(func=_runner(mod))


def _runner(mod):
    def run(args) -> int:
        result = mod.run(args)
        emit(result.data, args.json, result.text)
        return 0 if result.ok else 1

    return run
