"""Waiting for an absolute ``perf_counter_ns`` deadline in the paced 1 kHz loops (bridge and valve node).

Measured on this 2-core VM: ``time.sleep(0.5 ms)`` takes 0.59 ms at the median and 5.6 ms at p99
(``time.sleep(0.2 ms)``: 0.28 / 0.38 ms), so a loop that slept until 150 us before each 1 ms deadline
started late again and again (300 overruns a second, ``motionbridge bench --live``). The loops therefore
sleep only when the deadline is more than :data:`SLEEP_MIN_NS` away, wake :data:`SLEEP_MARGIN_NS` early,
and spin the rest: at 1 kHz they spin (one core busy, the price of the deadline on this machine).

The spin yields the processor on each turn (``os.sched_yield``): alone on its core it comes straight
back, but a process that is ready to run (the other loop of a two-process run, python-can-remote's
websocket relay) runs in between. Without it, ``motionbridge run --bus remote --external-plant`` with
``motionbridge plant`` (three processes on two cores, two of them spinning) starved the relay: the node
received ~730 of 1000 commands a second and the raise ended in a ``forward_kinematics`` fault; with it
the same run raised, held neutral and parked (exit 0), and the single-process live loop kept its
figures (``motionbridge bench --live 5``, interleaved: 189-689 late ticks in 5 s either way, set by
the host's stalls).
"""

from __future__ import annotations

import os
import time

yield_cpu = getattr(os, "sched_yield", lambda: None)

SLEEP_MIN_NS = 2_000_000
SLEEP_MARGIN_NS = 1_500_000


def wait_until(deadline_ns: int) -> None:
    """Return at (or just after) ``deadline_ns`` on ``time.perf_counter_ns``'s clock."""
    clock = time.perf_counter_ns
    left = deadline_ns - clock()
    if left > SLEEP_MIN_NS:
        time.sleep((left - SLEEP_MARGIN_NS) * 1e-9)
    while clock() < deadline_ns:
        yield_cpu()  # a process that is ready (the other loop, a bus relay) runs now; else back at once


__all__ = ["SLEEP_MIN_NS", "SLEEP_MARGIN_NS", "wait_until"]
