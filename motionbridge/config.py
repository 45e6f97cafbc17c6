"""Run configuration: one TOML file named on the command line, merged over the shipped defaults.

The shipped defaults live in ``motionbridge/defaults/*.toml`` (one file per subsystem, so that every
section is documented next to its siblings); the user's file may override any key that the defaults
define and nothing else (an empty table in the defaults, such as ``[platform.custom]``, is open: the
subsystem that reads it validates every field). Nothing is read from environment variables or home directories.

Each subsystem turns its table into a frozen dataclass with :func:`from_table`, which checks field
names and types and lets the dataclass's own ``__post_init__`` check ranges; every error is a
:class:`ConfigError` naming the dotted field (``platform.stroke_m``), what was wrong and what is
allowed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from importlib import resources
from pathlib import Path
from typing import Any, Mapping


class ConfigError(ValueError):
    """A configuration value is wrong; the message names the field."""


def _defaults_tables() -> dict[str, Any]:
    merged: dict[str, Any] = {}
    folder = resources.files("motionbridge") / "defaults"
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if not entry.name.endswith(".toml"):
            continue
        data = tomllib.loads(entry.read_text(encoding="utf-8"))
        for key, value in data.items():
            if key in merged:
                raise ConfigError(f"defaults: section {key!r} defined twice (in {entry.name})")
            merged[key] = value
    return merged


def default_config() -> dict[str, Any]:
    """The shipped defaults as one nested dict (a fresh copy)."""
    return _defaults_tables()


def _merge(base: dict[str, Any], override: Mapping[str, Any], where: str) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        path = f"{where}.{key}" if where else key
        if key not in base:
            allowed = ", ".join(sorted(base)) or "(none)"
            raise ConfigError(f"{path}: unknown field; allowed here: {allowed}")
        if isinstance(base[key], dict):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{path}: must be a table, got {type(value).__name__}")
            # An empty table in the defaults is open: its owner validates it with from_table.
            out[key] = _merge(base[key], value, path) if base[key] else dict(value)
        else:
            out[key] = value
    return out


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """Defaults merged with the TOML file at ``path`` (if given). Raises :class:`ConfigError`."""
    cfg = default_config()
    if path is None:
        return cfg
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config file {str(p)!r}: cannot read ({exc.strerror or exc})") from None
    try:
        user = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r}: not valid TOML ({exc})") from None
    return _merge(cfg, user, "")


def section(cfg: Mapping[str, Any], name: str) -> Mapping[str, Any]:
    """The table ``name`` (dotted for nesting) of a loaded configuration."""
    node: Any = cfg
    for part in name.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"{name}: section missing from the configuration")
        node = node[part]
    return node


# ---------------------------------------------------------------- dataclasses from tables
def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: must be a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
        return v
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: must be a string, got {value!r}")
        return value
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: must be one of {', '.join(map(repr, allowed))}, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: must have {len(args)} entries, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: must be a table, got {value!r}")
        return from_table(tp, value, where)
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    return value


def from_table(cls: type, table: Mapping[str, Any], where: str):
    """Build the frozen dataclass ``cls`` from a TOML table, naming ``where.field`` in any error."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown field; allowed: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        path = f"{where}.{name}"
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{path}: required field missing")
            continue
        kwargs[name] = _convert(table[name], hints[name], path)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def require(cond: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``cond``: for dataclass ``__post_init__`` checks."""
    if not cond:
        raise ValueError(message)


def check_range(name: str, value: float, lo: float | None = None, hi: float | None = None,
                *, lo_open: bool = False, hi_open: bool = False) -> None:
    """Raise ``ValueError`` naming ``name``, the bad value and the allowed range."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        lo_s = "-inf" if lo is None else repr(lo)
        hi_s = "inf" if hi is None else repr(hi)
        lb = "(" if lo_open or lo is None else "["
        rb = ")" if hi_open or hi is None else "]"
        raise ValueError(f"{name} must be in {lb}{lo_s}, {hi_s}{rb}, got {value!r}")
