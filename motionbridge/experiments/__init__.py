"""Offline experiments (``motionbridge experiment NAME``).

Each module here defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args)`` returning an
:class:`ExperimentResult`. Experiments run in simulated time and are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ExperimentResult:
    """What an experiment reports: the JSON object, whether it met its targets, a table for people."""

    data: dict[str, Any]
    ok: bool
    text: str | None = None
    artifacts: tuple[str, ...] = field(default_factory=tuple)
