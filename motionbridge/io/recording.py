"""Recording a run: CAN traffic as BLF, telemetry as Parquet parts, and reading them back.

A recording is a folder::

    RUN/meta.json                    what ran (configuration, versions, start time, schema)
    RUN/can.blf                      every CAN frame on the bus (python-can's BLF writer; Vector's format)
    RUN/telemetry/part-00000.parquet one part per second of ticks (columns: docs/recording.md)

Telemetry is buffered one second at a time and each part is written whole (a complete Parquet file),
so a crash or a kill loses at most the part being filled, and every part on disk opens. On Ctrl-C
or a stage's exception the runtime closes the recorder, which writes the partial part and closes the
BLF file. :func:`read_telemetry` reads all complete parts and reports a part it could not read
(a file cut off mid-write) instead of failing.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from motionbridge.errors import UserError

PART_TICKS = 1000
SCHEMA_VERSION = 1


class Recorder:
    """Writes one recording folder (see the module docstring)."""

    def __init__(self, path: str | Path, meta: Mapping[str, Any], can_bus=None, part_ticks: int = PART_TICKS):
        import can

        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            raise UserError(f"recording folder {str(self.path)!r} exists and is not empty")
        (self.path / "telemetry").mkdir(parents=True, exist_ok=True)
        meta = dict(meta)
        meta.update({"schema_version": SCHEMA_VERSION, "created_unix_s": time.time(), "part_ticks": part_ticks})
        (self.path / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
        self._can_bus = can_bus
        self._blf = can.BLFWriter(str(self.path / "can.blf")) if can_bus is not None else None
        self._layout = None
        self._n = 0
        self._part = 0
        self.part_ticks = int(part_ticks)
        self.frames = 0
        self.closed = False

    def drain_can(self) -> None:
        """Move every frame waiting on the recorder's own bus connection into the BLF file."""
        if self._can_bus is None:
            return
        while True:
            msg = self._can_bus.recv(0.0)
            if msg is None:
                return
            self._blf.on_message_received(msg)
            self.frames += 1

    def row(self, values: Mapping[str, Any]) -> None:
        """Append one tick; arrays become one column per element (``name_0``, ``name_1``, ...).

        The first row fixes the layout: numbers go into a preallocated float64 block, strings into
        their own columns (cheap enough for the 1 kHz loop)."""
        if self._layout is None:
            self._layout = []
            for k, v in values.items():
                if isinstance(v, str):
                    self._layout.append((k, None))
                else:
                    self._layout.append((k, int(np.asarray(v, dtype=float).size)))
            self._width = sum(n for _, n in self._layout if n is not None)
            self._block = np.empty((self.part_ticks, self._width))
            self._strings = {k: [] for k, n in self._layout if n is None}
        row = self._block[self._n]
        j = 0
        for k, n in self._layout:
            v = values[k]
            if n is None:
                self._strings[k].append(v)
            elif n == 1:
                row[j] = v
                j += 1
            else:
                row[j:j + n] = v
                j += n
        self._n += 1
        if self._n >= self.part_ticks:
            self.flush()

    def flush(self) -> None:
        if self._n == 0:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols, j = {}, 0
        for k, n in self._layout:
            if n is None:
                cols[k] = self._strings[k]
                self._strings[k] = []
            elif n == 1:
                cols[k] = self._block[: self._n, j].copy()
                j += 1
            else:
                for i in range(n):
                    cols[f"{k}_{i}"] = self._block[: self._n, j + i].copy()
                j += n
        table = pa.table(cols)
        tmp = self.path / "telemetry" / f".part-{self._part:05d}.tmp"
        pq.write_table(table, tmp)
        tmp.rename(self.path / "telemetry" / f"part-{self._part:05d}.parquet")  # whole parts only
        self._part += 1
        self._n = 0

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.drain_can()
            self.flush()
        finally:
            if self._blf is not None:
                self._blf.stop()
            if self._can_bus is not None:
                self._can_bus.shutdown()


@dataclass(frozen=True)
class Telemetry:
    """A recording's telemetry as columns (numpy arrays), its metadata, and what could not be read."""

    columns: dict[str, np.ndarray]
    meta: dict
    unreadable_parts: tuple[str, ...]

    def vector(self, name: str) -> np.ndarray:
        """Columns ``name_0 .. name_k`` stacked as (n, k+1)."""
        keys = sorted((k for k in self.columns if k.startswith(name + "_") and k[len(name) + 1:].isdigit()),
                      key=lambda k: int(k[len(name) + 1:]))
        if not keys:
            raise KeyError(f"telemetry has no column {name!r}")
        return np.column_stack([self.columns[k] for k in keys])

    @property
    def n(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0


def read_telemetry(path: str | Path) -> Telemetry:
    """Read a recording folder's telemetry (clear errors for a folder that is not a recording)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = Path(path)
    meta_file = p / "meta.json"
    if not p.is_dir() or not meta_file.is_file():
        raise UserError(f"{str(p)!r} is not a motionbridge recording (no meta.json)")
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{str(meta_file)!r}: unreadable metadata ({exc})") from None
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise UserError(f"{str(p)!r}: recording schema {meta.get('schema_version')!r}, this version reads "
                        f"{SCHEMA_VERSION}")
    parts = sorted((p / "telemetry").glob("part-*.parquet"))
    tables, bad = [], []
    for f in parts:
        try:
            tables.append(pq.read_table(f))
        except (pa.ArrowInvalid, OSError) as exc:
            bad.append(f"{f.name}: {exc}")
    if not tables:
        raise UserError(f"{str(p)!r}: no readable telemetry" + (f" ({bad[0]})" if bad else ""))
    table = pa.concat_tables(tables, promote_options="default")
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    return Telemetry(cols, meta, tuple(bad))


def read_can_log(path: str | Path):
    """The frames of a recording's ``can.blf`` (a list of python-can messages; a cut-off file reads to
    the cut)."""
    import can

    f = Path(path) / "can.blf"
    if not f.is_file():
        raise UserError(f"{str(path)!r}: no can.blf in the recording")
    return list(can.BLFReader(str(f)))
