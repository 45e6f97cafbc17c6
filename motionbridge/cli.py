"""The ``motionbridge`` command line.

Subcommands are discovered from :mod:`motionbridge.commands`: each module there defines
``register(subparsers)`` and sets ``func`` on its parser. A user mistake (:class:`UserError`, a
:class:`ConfigError`, a ``ValueError`` from validation) prints one line on stderr and exits 2.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from motionbridge import __version__, commands
from motionbridge.config import ConfigError
from motionbridge.errors import UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="motionbridge",
        description="Bridge a JSBSim DA42 flight model to a pneumatic 7-cylinder motion platform.",
    )
    parser.add_argument("--version", action="version", version=f"motionbridge {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"motionbridge.commands.{info.name}")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ConfigError) as exc:
        print(f"motionbridge: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("motionbridge: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a reader that closed early (| head)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
