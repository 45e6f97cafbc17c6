"""Bounded CPU-burning processes (``--load N`` of ``motionbridge bench --pacing`` and of the soak).

Each burner is a separate process (:mod:`multiprocessing`, spawned) at normal priority and not pinned,
spinning on arithmetic until a deadline on ``CLOCK_MONOTONIC`` (``time.monotonic``, one clock for the
whole machine) that the parent gives it: it stops by itself at that deadline even if the parent is
killed and never gets to stop it, and earlier if it sees that its parent is gone (``os.getppid``
changes when a process is re-parented). The parent stops them when it leaves the ``with`` block.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from contextlib import contextmanager
from typing import Iterator


def burn(deadline_monotonic_s: float, parent_pid: int) -> None:
    """Spin until ``deadline_monotonic_s`` or until the parent is gone (the burner's body)."""
    x = 1.0
    while time.monotonic() < deadline_monotonic_s:
        for _ in range(20_000):  # a few ms of arithmetic between checks
            x = x * 1.000001 + 1e-9
            if x > 1e6:
                x = 1.0
        if os.getppid() != parent_pid:
            return


@contextmanager
def burners(n: int, max_duration_s: float) -> Iterator[list]:
    """``n`` burner processes for at most ``max_duration_s`` (they end by themselves then)."""
    if n < 0:
        raise ValueError(f"load must be >= 0 burner processes, got {n}")
    ctx = multiprocessing.get_context("spawn")
    deadline = time.monotonic() + max_duration_s
    procs = [ctx.Process(target=burn, args=(deadline, os.getpid()), daemon=True, name=f"burner-{i}")
             for i in range(n)]
    for p in procs:
        p.start()
    try:
        yield procs
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=5.0)


__all__ = ["burn", "burners"]
