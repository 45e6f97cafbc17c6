"""``motionbridge bench``: speed measurements, one module per subsystem.

Each module here defines ``run(args) -> dict`` whose keys join the one JSON object that
``motionbridge bench --json`` prints. Speed is measured here and reported, never asserted in tests.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np


def time_calls_us(fn: Callable[[int], object], n: int, warmup: int = 50) -> np.ndarray:
    """Wall time of ``fn(i)`` for i in range(n), in microseconds, after ``warmup`` untimed calls."""
    for i in range(warmup):
        fn(i)
    out = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = (clock() - t0) * 1e-3
    return out
