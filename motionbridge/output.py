"""Printing results: JSON for machines (``--json``), aligned tables for people."""

from __future__ import annotations

import json
import math
from typing import Any, Mapping, Sequence

import numpy as np


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v) for v in obj.tolist()]
    if isinstance(obj, (np.floating,)):
        obj = float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no NaN/inf
    return obj


def to_json(data: Mapping[str, Any]) -> str:
    return json.dumps(_plain(data), indent=2, allow_nan=False)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)) and len(v) <= 8 and all(isinstance(x, (int, float)) for x in v):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    """Rows of dicts as an aligned text table."""
    if not rows:
        return "(no rows)"
    cols = list(columns or rows[0].keys())
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(x.ljust(w) for x, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def key_values(data: Mapping[str, Any]) -> str:
    """Scalar entries of a dict as ``key: value`` lines; lists of dicts as tables below."""
    width = max((len(k) for k in data), default=0)
    lines, tables = [], []
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], Mapping):
            tables.append(f"\n{k}:\n" + table(v))
        elif isinstance(v, Mapping):
            tables.append(f"\n{k}:\n" + "\n".join(f"  {kk}: {_fmt(vv)}" for kk, vv in v.items()))
        else:
            lines.append(f"{k.ljust(width)}  {_fmt(v)}")
    return "\n".join(lines + tables)


def emit(data: Mapping[str, Any], as_json: bool, text: str | None = None) -> None:
    print(to_json(data) if as_json else (text if text is not None else key_values(data)))
