"""Real-time operation of the motion computer's process: scheduling policy and priority, the CPU it is
pinned to, locked memory and the garbage collector kept out of the engaged loop.

Configured in ``[realtime]`` (``motionbridge/defaults/runtime.toml``); :func:`apply_realtime` asks the
kernel for each setting in turn and, where the system refuses (no privilege, no such CPU), records ONE
warning line for that setting and carries on at normal operation: the status says what was obtained,
never what was asked for.

The system interfaces (Linux man pages): ``sched_setscheduler(2)`` (``os.sched_setscheduler``, with
``SCHED_RESET_ON_FORK`` so that children, the host and the dashboard, start at normal priority),
``sched_setaffinity(2)`` (``os.sched_setaffinity``), ``mlockall(2)`` (``MCL_CURRENT | MCL_FUTURE``,
called through :mod:`ctypes` on the C library: the standard library has no wrapper), ``prctl(2)``
``PR_SET_TIMERSLACK`` (the slack the kernel may add to a normal-priority task's timed sleep; a real-time
task's is always 0) and Python's :func:`gc.freeze` / :func:`gc.disable` / :data:`gc.callbacks`.

This is a base layer: standard library only (and the configuration helpers, and motionbridge.pacing
for :func:`waiter`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Literal, Mapping

from motionbridge.config import check_range, from_table, require, section

# the waiting strategies of motionbridge.pacing (named here so that the settings validate them)
WAIT_STRATEGIES = ("busy", "busy_yield", "hybrid", "hybrid_yield", "sleep")

# <sys/mman.h> (Linux): mlockall flags
MCL_CURRENT = 1
MCL_FUTURE = 2
# <linux/prctl.h>
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30

_POLICIES = {"other": getattr(os, "SCHED_OTHER", 0), "fifo": getattr(os, "SCHED_FIFO", 1),
             "rr": getattr(os, "SCHED_RR", 2)}
_NAMES = {v: k for k, v in _POLICIES.items()}
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0)


@dataclass(frozen=True)
class RealtimeSettings:
    """The ``[realtime]`` table (comments there say what each field is for)."""

    policy: Literal["fifo", "rr", "other"] = "fifo"
    priority: int = 80            # 1..99 for fifo/rr (sched(7)); 0 for other
    cpu: int = 1                  # the CPU the motion computer is pinned to; -1: not pinned
    lock_memory: bool = True      # mlockall(MCL_CURRENT | MCL_FUTURE)
    freeze_gc: bool = True        # gc.collect() then gc.freeze() after start-up
    timer_slack_ns: int = 1       # PR_SET_TIMERSLACK for a normal-priority process (0: leave the kernel's)
    wait: Literal["busy", "busy_yield", "hybrid", "hybrid_yield", "sleep"] = "hybrid"
    sleep_margin_us: float = 50.0  # hybrid: sleep until this long before the deadline, then spin
    sleep_min_us: float = 100.0     # hybrid: spin only (no sleep) when the deadline is nearer than this

    def __post_init__(self) -> None:
        require(self.policy in _POLICIES, f"policy must be one of 'fifo', 'rr', 'other', got {self.policy!r}")
        if self.policy == "other":
            require(self.priority == 0, f"priority must be 0 with policy 'other', got {self.priority!r}")
        else:
            require(isinstance(self.priority, int) and 1 <= self.priority <= 99,
                    f"priority must be in [1, 99] with policy {self.policy!r}, got {self.priority!r}")
        require(isinstance(self.cpu, int) and self.cpu >= -1,
                f"cpu must be a CPU number (0, 1, ...) or -1 (not pinned), got {self.cpu!r}")
        require(isinstance(self.timer_slack_ns, int) and 0 <= self.timer_slack_ns <= 10_000_000,
                f"timer_slack_ns must be in [0, 10000000], got {self.timer_slack_ns!r}")
        require(self.wait in WAIT_STRATEGIES,
                f"wait must be one of {', '.join(map(repr, WAIT_STRATEGIES))}, got {self.wait!r}")
        check_range("sleep_margin_us", self.sleep_margin_us, 0.0, 100_000.0)
        check_range("sleep_min_us", self.sleep_min_us, self.sleep_margin_us, 100_000.0)


def settings_from_config(cfg: Mapping[str, Any], table: str = "realtime") -> RealtimeSettings:
    """The ``[realtime]`` table (or ``[host_realtime]``, the host process's) of a loaded configuration; a
    bad value is a ``ConfigError`` (one line)."""
    return from_table(RealtimeSettings, section(cfg, table), table)


@dataclass(frozen=True)
class RealtimeStatus:
    """What :func:`apply_realtime` obtained (read back from the kernel), and one line per refusal."""

    policy: str                   # "fifo" | "rr" | "other" (sched_getscheduler after the request)
    priority: int                 # sched_getparam().sched_priority
    cpu: int | None               # the one CPU the process runs on, or None if it may run on several
    memory_locked: bool
    gc_frozen: bool
    timer_slack_ns: int | None    # prctl PR_GET_TIMERSLACK (None where there is no prctl)
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"policy": self.policy, "priority": self.priority, "cpu": self.cpu,
                "memory_locked": self.memory_locked, "gc_frozen": self.gc_frozen,
                "timer_slack_ns": self.timer_slack_ns, "warnings": list(self.warnings)}


@dataclass(frozen=True)
class ProcessState:
    """The process's scheduling state before :func:`apply_realtime`, for :func:`restore`."""

    policy: int
    priority: int
    affinity: frozenset
    timer_slack_ns: int | None
    gc_enabled: bool


_libc_handle = None


def steal_ms(cpu: int) -> float | None:
    """The time the hypervisor has taken CPU ``cpu`` away from this machine since boot (ms), from
    ``/proc/stat`` (its ``steal`` column, in USER_HZ ticks); None where there is no such figure. A
    virtual machine's real-time loop is late while its CPU is stolen: the soak reports it beside the
    lateness, as the part no setting of this machine can remove."""
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith(f"cpu{cpu} "):
                    fields = line.split()
                    if len(fields) > 8:
                        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return None
    return None


def _libc():
    global _libc_handle
    if _libc_handle is None:
        _libc_handle = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    return _libc_handle


def _errno_text(e: int) -> str:
    return f"{errno.errorcode.get(e, e)}: {os.strerror(e)}"


def timer_slack_ns() -> int | None:
    """This thread's timer slack (prctl ``PR_GET_TIMERSLACK``), or None without prctl."""
    if not sys.platform.startswith("linux"):
        return None
    return int(_libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))


def _set_timer_slack(ns: int) -> int:
    """0 on success, else errno."""
    libc = _libc()
    if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
        return ctypes.get_errno()
    return 0


def _policy_priority() -> tuple[int, int]:
    pol = os.sched_getscheduler(0) & ~_RESET_ON_FORK
    return pol, os.sched_getparam(0).sched_priority


def process_state() -> ProcessState:
    """The current scheduling state (what :func:`restore` goes back to)."""
    pol, prio = _policy_priority()
    return ProcessState(pol, prio, frozenset(os.sched_getaffinity(0)), timer_slack_ns(), gc.isenabled())


def apply_realtime(settings: RealtimeSettings) -> RealtimeStatus:
    """Ask for each setting of ``settings``; where refused, one warning line and normal operation."""
    warnings: list[str] = []
    # 1. the CPU (first: a real-time task should not start spinning on a CPU it is about to leave)
    if settings.cpu >= 0:
        allowed = sorted(os.sched_getaffinity(0))
        if settings.cpu >= (os.cpu_count() or 1):
            warnings.append(f"realtime: cpu {settings.cpu} refused: this machine has CPUs "
                            f"0..{(os.cpu_count() or 1) - 1}; left on CPUs {allowed}")
        else:
            try:
                os.sched_setaffinity(0, {settings.cpu})
            except OSError as exc:
                warnings.append(f"realtime: cpu {settings.cpu} refused ({_errno_text(exc.errno)}); "
                                f"left on CPUs {allowed}")
    # 2. the scheduling policy (children reset to normal priority where the flag exists)
    if settings.policy != "other":
        want = _POLICIES[settings.policy]
        try:
            os.sched_setscheduler(0, want | _RESET_ON_FORK, os.sched_param(settings.priority))
        except OSError as exc:
            hint = " (needs root or CAP_SYS_NICE, or RLIMIT_RTPRIO)" if exc.errno == errno.EPERM else ""
            warnings.append(f"realtime: policy {settings.policy} priority {settings.priority} refused "
                            f"({_errno_text(exc.errno)}){hint}; running at normal priority")
    # 3. timer slack: only a normal-priority task has one (a real-time task's timed sleeps get none)
    if settings.timer_slack_ns > 0 and sys.platform.startswith("linux"):
        e = _set_timer_slack(settings.timer_slack_ns)
        if e:
            warnings.append(f"realtime: timer_slack_ns {settings.timer_slack_ns} refused ({_errno_text(e)})")
    # 4. locked memory: no page of the process is paged out, and none faults in later (MCL_FUTURE)
    locked = False
    if settings.lock_memory:
        if not sys.platform.startswith("linux"):
            warnings.append("realtime: lock_memory refused (mlockall is Linux-only here)")
        elif _libc().mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            e = ctypes.get_errno()
            hint = " (raise the locked-memory limit: ulimit -l / limits.conf memlock)" \
                if e in (errno.ENOMEM, errno.EPERM) else ""
            warnings.append(f"realtime: lock_memory refused ({_errno_text(e)}){hint}")
        else:
            locked = True
    # 5. the collector: everything built so far is long-lived; move it out of the generations
    frozen = False
    if settings.freeze_gc:
        gc.collect()
        gc.freeze()
        frozen = True
    pol, prio = _policy_priority()
    aff = os.sched_getaffinity(0)
    return RealtimeStatus(policy=_NAMES.get(pol, str(pol)), priority=prio,
                          cpu=next(iter(aff)) if len(aff) == 1 else None, memory_locked=locked,
                          gc_frozen=frozen, timer_slack_ns=timer_slack_ns(), warnings=warnings)


def restore(state: ProcessState) -> None:
    """Back to ``state`` (from :func:`process_state`): policy, CPUs, timer slack, memory unlocked, gc."""
    os.sched_setscheduler(0, state.policy, os.sched_param(state.priority))
    os.sched_setaffinity(0, state.affinity)
    if state.timer_slack_ns is not None:
        _set_timer_slack(state.timer_slack_ns)
    if sys.platform.startswith("linux"):
        _libc().munlockall()
    gc.unfreeze()
    if state.gc_enabled:
        gc.enable()


@contextmanager
def realtime(settings: RealtimeSettings) -> Iterator[RealtimeStatus]:
    """``with realtime(settings) as status:`` applied inside, restored after (for tests and benches)."""
    before = process_state()
    try:
        yield apply_realtime(settings)
    finally:
        restore(before)


def waiter(settings: RealtimeSettings) -> Callable[[int], None]:
    """The loop's ``wait(deadline_ns)`` for ``settings.wait`` (:func:`motionbridge.pacing.make_waiter`)."""
    from motionbridge.pacing import make_waiter

    return make_waiter(settings.wait, int(round(settings.sleep_margin_us * 1000)),
                       int(round(settings.sleep_min_us * 1000)))


# ---------------------------------------------------------------- the collector and the engaged loop
@contextmanager
def gc_paused() -> Iterator[None]:
    """The collector off for the stretch (the engaged loop), back on after if it was on before.

    Objects the loop leaves behind are not freed until then: the loop must not allocate per tick
    (measure it with :class:`AllocationMeter`)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class AllocationMeter:
    """Garbage collections and the growth of the interpreter's allocated blocks over a stretch.

    ``with AllocationMeter() as m: <n ticks>`` then ``m.collections`` (collections that started
    inside, counted through :data:`gc.callbacks`), ``m.blocks_growth`` (``sys.getallocatedblocks()``
    after minus before) and ``m.blocks_per_tick(n)``. Entering and leaving allocate nothing inside the
    stretch itself (the counter is one preallocated list cell)."""

    def __init__(self) -> None:
        self.collections = 0
        self.blocks_growth = 0
        self._count = [0]
        self._blocks0 = 0

    def _callback(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._count[0] += 1

    def __enter__(self) -> "AllocationMeter":
        gc.callbacks.append(self._callback)
        self._blocks0 = sys.getallocatedblocks()
        return self

    def __exit__(self, *exc) -> None:
        blocks1 = sys.getallocatedblocks()
        gc.callbacks.remove(self._callback)
        self.collections = self._count[0]
        self.blocks_growth = blocks1 - self._blocks0

    def blocks_per_tick(self, ticks: int) -> float:
        return self.blocks_growth / max(1, ticks)


__all__ = ["WAIT_STRATEGIES", "RealtimeSettings", "RealtimeStatus", "ProcessState", "settings_from_config",
           "apply_realtime", "process_state", "restore", "realtime", "timer_slack_ns", "waiter", "gc_paused",
           "AllocationMeter"]
