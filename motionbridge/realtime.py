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

import atexit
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
    shield: bool = False          # keep every other process off ``cpu`` while this one runs (:func:`shield_cpu`)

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
        require(isinstance(self.shield, bool), f"shield must be true or false, got {self.shield!r}")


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
    shield: "CpuShield | None" = None  # the other processes kept off ``cpu`` (None: no shield)

    def as_dict(self) -> dict:
        return {"policy": self.policy, "priority": self.priority, "cpu": self.cpu,
                "memory_locked": self.memory_locked, "gc_frozen": self.gc_frozen,
                "timer_slack_ns": self.timer_slack_ns, "shielded": self.shield is not None,
                "shield_moved": self.shield.moved if self.shield is not None else 0,
                "warnings": list(self.warnings)}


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
    # 1b. the other processes off that CPU (only once this process is on it alone)
    shield = None
    if settings.shield and settings.cpu >= 0 and os.sched_getaffinity(0) == {settings.cpu}:
        shield, why = shield_cpu(settings.cpu)
        if why is not None:
            warnings.append(why)
        else:
            atexit.register(lift_shield, shield)  # (lifted earlier by whoever ends the run)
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
                          gc_frozen=frozen, timer_slack_ns=timer_slack_ns(), warnings=warnings, shield=shield)


# ---------------------------------------------------------------- the CPU shield
# Pinning the motion computer to a CPU does not keep other processes off that CPU: the kernel still
# places any ordinary process there (on this VM, measured: a soak's CPU burner ran 66 % of its time on
# the motion computer's CPU; the loop was late 1525 times in 24 s and faulted on overruns). With the
# burner kept off that CPU the same soak was late 4 times in 60 s. A lab PC isolates the CPU at boot
# (``isolcpus=``, docs/runtime.md); at run time the shield does it with the kernel's cpusets (cgroup v1,
# Documentation/admin-guide/cgroup-v1/cpusets.rst; what ``cset shield`` does): every other process of the
# top cpuset moves into a cpuset of the other CPUs while the motion computer runs, and back after. Kernel
# threads bound to a CPU cannot move (counted, left). Processes started meanwhile stay with their parent's
# cpuset: those of other processes are in the shield's, this process's children are pinned off its CPU
# by the live system (``live.pin_elsewhere``).
SHIELD_PREFIX = "motionbridge-shield-"


@dataclass(frozen=True)
class CpuShield:
    """A shield in place: the cpuset ``path`` (the other CPUs) holding the processes moved off ``cpu``."""

    root: str           # the cpuset hierarchy's top directory (its mount point)
    path: str           # root / SHIELD_PREFIX + the motion computer's pid
    cpu: int
    moved: int          # processes moved off the CPU
    left: int           # processes that could not move (kernel threads bound to a CPU)


def cpuset_root(mounts: str = "/proc/mounts") -> str | None:
    """The mount point of the cgroup v1 cpuset hierarchy, or None."""
    try:
        with open(mounts) as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 4 and parts[2] == "cgroup" and "cpuset" in parts[3].split(","):
                    return parts[1]
    except OSError:
        return None
    return None


def _read(path: str) -> str:
    with open(path) as f:
        return f.read().strip()


def _write(path: str, text: str) -> None:
    """One write(2) of ``text`` (a cgroup file takes one value per write)."""
    fd = os.open(path, os.O_WRONLY)
    try:
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def _pids(path: str) -> list[int]:
    return [int(x) for x in _read(os.path.join(path, "cgroup.procs")).split()]


def _move(pids, dest: str, keep=()) -> tuple[int, int]:
    """Each pid into the cpuset ``dest`` (``keep`` excepted): (moved, refused)."""
    moved = refused = 0
    procs = os.path.join(dest, "cgroup.procs")
    for pid in pids:
        if pid in keep:
            continue
        try:
            _write(procs, str(pid))
            moved += 1
        except ProcessLookupError:  # it exited meanwhile
            pass
        except OSError:  # EINVAL: a kernel thread bound to its CPU
            refused += 1
    return moved, refused


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _dissolve(root: str, path: str) -> None:
    """Every process of the cpuset ``path`` back into the top one, then ``path`` removed."""
    _move(_pids(path), root)
    os.rmdir(path)


def shield_cpu(cpu: int, root: str | None = None) -> tuple[CpuShield | None, str | None]:
    """Keep every other process off ``cpu`` (see above): (the shield, None), or (None, one warning line).

    A shield left by a motion computer that is gone (killed before it could lift it) is lifted first.
    ``root``: the cpuset hierarchy (default: found in /proc/mounts)."""
    root = root if root is not None else cpuset_root()
    if root is None:
        return None, ("realtime: shield refused (no cgroup v1 cpuset hierarchy mounted; on cgroup v2 isolate the "
                      "CPU at boot, docs/runtime.md); other processes may run on CPU %d" % cpu)
    try:
        for name in os.listdir(root):
            if name.startswith(SHIELD_PREFIX):
                owner = int(name[len(SHIELD_PREFIX):]) if name[len(SHIELD_PREFIX):].isdigit() else -1
                if owner != os.getpid() and _pid_alive(owner):
                    return None, (f"realtime: shield refused: motion computer {owner} already shields a CPU "
                                  f"({os.path.join(root, name)})")
                _dissolve(root, os.path.join(root, name))
        cpus = _parse_cpu_list(_read(os.path.join(root, "cpuset.cpus")))
        others = sorted(cpus - {cpu})
        if cpu not in cpus or not others:
            return None, f"realtime: shield refused: the cpuset's CPUs are {sorted(cpus)}; CPU {cpu} needs another beside it"
        path = os.path.join(root, f"{SHIELD_PREFIX}{os.getpid()}")
        os.mkdir(path)
        try:
            _write(os.path.join(path, "cpuset.cpus"), ",".join(map(str, others)))
            _write(os.path.join(path, "cpuset.mems"), _read(os.path.join(root, "cpuset.mems")))
            moved, left = _move(_pids(root), path, keep={os.getpid()})
        except BaseException:
            _dissolve(root, path)
            raise
    except OSError as exc:
        hint = " (needs root)" if exc.errno in (errno.EACCES, errno.EPERM) else ""
        return None, f"realtime: shield refused ({_errno_text(exc.errno)}){hint}; other processes may run on CPU {cpu}"
    return CpuShield(root, path, cpu, moved, left), None


def lift_shield(shield: CpuShield) -> None:
    """Every process the shield holds back into the top cpuset (children started meanwhile too)."""
    try:
        _dissolve(shield.root, shield.path)
    except FileNotFoundError:  # lifted already
        pass


def _parse_cpu_list(text: str) -> set[int]:
    """A cpuset CPU list ("0-3,6") as a set."""
    out: set[int] = set()
    for part in text.split(","):
        if not part:
            continue
        lo, _, hi = part.partition("-")
        out.update(range(int(lo), int(hi or lo) + 1))
    return out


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
    status = None
    try:
        status = apply_realtime(settings)
        yield status
    finally:
        if status is not None and status.shield is not None:
            lift_shield(status.shield)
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
           "AllocationMeter", "CpuShield", "SHIELD_PREFIX", "cpuset_root", "shield_cpu", "lift_shield"]
