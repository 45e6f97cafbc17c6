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

import ctypes
import ctypes.util
import os
import sys
import time
from typing import Callable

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


# ---------------------------------------------------------------- selectable waiting strategies
# ``[realtime] wait`` (motionbridge.realtime): each strategy returns at or after an absolute
# ``perf_counter_ns`` deadline; what differs is how the time before it is spent.
#   busy          spin on the clock (the CPU is never given up; under SCHED_FIFO the kernel's
#                 real-time bandwidth limit, sched_rt_runtime_us, takes it away for whole slices)
#   busy_yield    spin, calling sched_yield(2) each turn (a ready task of the same priority runs)
#   hybrid        sleep on an absolute deadline until ``sleep_margin_ns`` before it, then spin
#   hybrid_yield  the same, yielding while it spins
#   sleep         sleep on the absolute deadline itself, no spin (the wake-up latency is the lateness)
# The sleep is clock_nanosleep(2) on CLOCK_MONOTONIC with TIMER_ABSTIME (through ctypes: the standard
# library has no wrapper), the clock ``time.perf_counter_ns`` reads on Linux; an absolute deadline does
# not drift by the time spent computing the sleep. Where either is missing, ``time.sleep`` of the
# remaining time (relative); :data:`SLEEP_CALL` names which one this process uses.
STRATEGIES = ("busy", "busy_yield", "hybrid", "hybrid_yield", "sleep")

_CLOCK_MONOTONIC = 1  # <linux/time.h>
_TIMER_ABSTIME = 1
_EINTR = 4


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _clock_nanosleep():
    if not sys.platform.startswith("linux"):
        return None
    if time.get_clock_info("perf_counter").implementation != "clock_gettime(CLOCK_MONOTONIC)":
        return None
    try:
        fn = ctypes.CDLL(ctypes.util.find_library("c") or None).clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


_NANOSLEEP = _clock_nanosleep()
SLEEP_CALL = ("clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)" if _NANOSLEEP is not None
              else "time.sleep (relative)")


def _sleeper() -> Callable[[int], None]:
    """A sleep until an absolute ``perf_counter_ns`` instant, with its own preallocated timespec."""
    if _NANOSLEEP is None:
        clock = time.perf_counter_ns

        def sleep_until(t_ns: int) -> None:
            left = t_ns - clock()
            if left > 0:
                time.sleep(left * 1e-9)
        return sleep_until
    ts = _Timespec()
    p = ctypes.pointer(ts)
    call = _NANOSLEEP

    def sleep_until(t_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
        while call(_CLOCK_MONOTONIC, _TIMER_ABSTIME, p, None) == _EINTR:
            pass
    return sleep_until


def make_waiter(strategy: str, sleep_margin_ns: int = 200_000, sleep_min_ns: int = 250_000
                ) -> Callable[[int], None]:
    """``wait(deadline_ns)`` for one of :data:`STRATEGIES` (hybrid: sleep until ``sleep_margin_ns``
    before the deadline when it is more than ``sleep_min_ns`` away, then spin)."""
    if strategy not in STRATEGIES:
        raise ValueError(f"wait strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    if not 0 <= sleep_margin_ns <= sleep_min_ns:
        raise ValueError(f"need 0 <= sleep_margin_ns <= sleep_min_ns, got {sleep_margin_ns}, {sleep_min_ns}")
    clock = time.perf_counter_ns
    sleep_until = _sleeper()
    yield_ = yield_cpu

    if strategy == "busy":
        def wait(deadline_ns: int) -> None:
            while clock() < deadline_ns:
                pass
    elif strategy == "busy_yield":
        def wait(deadline_ns: int) -> None:
            while clock() < deadline_ns:
                yield_()
    elif strategy == "hybrid":
        def wait(deadline_ns: int) -> None:
            if deadline_ns - clock() > sleep_min_ns:
                sleep_until(deadline_ns - sleep_margin_ns)
            while clock() < deadline_ns:
                pass
    elif strategy == "hybrid_yield":
        def wait(deadline_ns: int) -> None:
            if deadline_ns - clock() > sleep_min_ns:
                sleep_until(deadline_ns - sleep_margin_ns)
            while clock() < deadline_ns:
                yield_()
    else:  # sleep
        def wait(deadline_ns: int) -> None:
            if deadline_ns > clock():
                sleep_until(deadline_ns)
    return wait


__all__ = ["SLEEP_MIN_NS", "SLEEP_MARGIN_NS", "wait_until", "STRATEGIES", "SLEEP_CALL", "make_waiter"]
