"""motionbridge.realtime (the [realtime] settings, apply_realtime, the gc helpers), the waiting
strategies of motionbridge.pacing and the bounded burners of ``bench --load``.

No timing asserts: the strategies are checked to return at or after their deadlines (never before) and
to sleep where they should; their lateness is measured by ``motionbridge bench --pacing``, not here."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import motionbridge.pacing as pacing
from motionbridge.config import ConfigError, default_config, from_table, load_config
from motionbridge.realtime import (AllocationMeter, RealtimeSettings, cpuset_root, gc_paused,
                                   process_state, realtime, settings_from_config, waiter)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _py(code: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


# ---------------------------------------------------------------- settings
def test_the_shipped_realtime_table_is_valid_and_names_a_known_strategy():
    s = settings_from_config(default_config())
    assert s.policy in ("fifo", "rr", "other")
    assert s.wait in pacing.STRATEGIES
    wait = waiter(s)
    deadline = time.perf_counter_ns() + 2_000_000
    wait(deadline)
    assert time.perf_counter_ns() >= deadline


@pytest.mark.parametrize("field, value, words", [
    ("policy", "deadline", "realtime.policy: must be one of 'fifo', 'rr', 'other'"),
    ("priority", 0, "priority must be in [1, 99] with policy 'fifo', got 0"),
    ("priority", 100, "priority must be in [1, 99] with policy 'fifo', got 100"),
    ("priority", 1.5, "realtime.priority: must be an integer"),
    ("cpu", -2, "cpu must be a CPU number (0, 1, ...) or -1 (not pinned), got -2"),
    ("cpu", "1", "realtime.cpu: must be an integer"),
    ("wait", "spin", "realtime.wait: must be one of"),
    ("sleep_margin_us", -5.0, "sleep_margin_us must be in [0.0, 100000.0]"),
    ("lock_memory", "yes", "realtime.lock_memory: must be true or false"),
    ("nice", 5, "realtime.nice: unknown field"),
])
def test_a_bad_setting_is_one_line_naming_the_field(field, value, words):
    table = dict(default_config()["realtime"])
    table[field] = value
    with pytest.raises(ConfigError) as exc:
        from_table(RealtimeSettings, table, "realtime")
    msg = str(exc.value)
    assert words in msg and "\n" not in msg and msg.startswith("realtime")


def test_priority_must_be_zero_for_the_normal_policy():
    with pytest.raises(ConfigError, match=r"priority must be 0 with policy 'other', got 5"):
        from_table(RealtimeSettings, {"policy": "other", "priority": 5}, "realtime")
    assert from_table(RealtimeSettings, {"policy": "other", "priority": 0}, "realtime").policy == "other"


def test_a_user_file_overrides_the_table(tmp_path):
    p = tmp_path / "rt.toml"
    p.write_text('[realtime]\npolicy = "rr"\npriority = 40\ncpu = -1\nwait = "sleep"\n')
    s = settings_from_config(load_config(p))
    assert (s.policy, s.priority, s.cpu, s.wait) == ("rr", 40, -1, "sleep")
    p.write_text('[realtime]\npolicy = "rr"\npriority = 400\n')
    with pytest.raises(ConfigError, match=r"^realtime: priority must be in \[1, 99\]"):
        settings_from_config(load_config(p))


# ---------------------------------------------------------------- applying them
@pytest.mark.skipif(not IS_ROOT, reason="needs root (or CAP_SYS_NICE) to set a real-time policy")
def test_apply_realtime_sets_policy_and_affinity_seen_from_another_process_and_restore_undoes_it():
    cpu = min(os.sched_getaffinity(0))  # CPU 0: the bench and the motion computer default to CPU 1
    pid = os.getpid()
    probe = ("import os, sys; p = int(sys.argv[1]); "
             "print(os.sched_getscheduler(p) & ~os.SCHED_RESET_ON_FORK, os.sched_getparam(p).sched_priority, "
             "sorted(os.sched_getaffinity(p)), os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)")

    def look():
        out = subprocess.run([sys.executable, "-c", probe, str(pid)], capture_output=True, text=True,
                             check=True, timeout=30).stdout.split(maxsplit=2)
        return out

    before = process_state()
    settings = RealtimeSettings(policy="fifo", priority=10, cpu=cpu, lock_memory=False, freeze_gc=False)
    with realtime(settings) as status:
        assert status.warnings == []
        assert (status.policy, status.priority, status.cpu) == ("fifo", 10, cpu)
        pol, prio, rest = look()
        aff, child_pol, child_prio = rest.rsplit(maxsplit=2)
        assert int(pol) == os.SCHED_FIFO and int(prio) == 10
        assert aff == str([cpu])
        # SCHED_RESET_ON_FORK: the probe (a child of this process) started at normal priority
        assert int(child_pol) == os.SCHED_OTHER and int(child_prio) == 0
    pol, prio, rest = look()
    assert int(pol) == before.policy and int(prio) == before.priority
    assert rest.rsplit(maxsplit=2)[0] == str(sorted(before.affinity))


@pytest.mark.skipif(not IS_ROOT, reason="needs root to lock all memory")
def test_lock_memory_and_freeze_gc_take_effect_in_a_process():
    out = _py("""
        import gc, json
        from motionbridge.realtime import RealtimeSettings, apply_realtime
        st = apply_realtime(RealtimeSettings(policy="other", priority=0, cpu=-1, lock_memory=True, freeze_gc=True))
        vmlck = [l.split()[1] for l in open("/proc/self/status") if l.startswith("VmLck:")][0]
        print(json.dumps({"status": st.as_dict(), "vmlck_kb": int(vmlck), "frozen": gc.get_freeze_count()}))
    """)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["status"]["memory_locked"] and r["status"]["gc_frozen"] and r["status"]["warnings"] == []
    assert r["status"]["timer_slack_ns"] == 1  # the shipped default, read back with PR_GET_TIMERSLACK
    assert r["vmlck_kb"] > 1000 and r["frozen"] > 1000  # the interpreter and numpy locked and frozen


@pytest.mark.skipif(not IS_ROOT, reason="needs root to drop privileges to nobody")
def test_refused_settings_give_one_warning_line_each_and_the_loop_still_runs():
    # the child imports everything as root, then gives up real-time priority and locked memory
    # (RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK 64 KiB) and becomes nobody; then asks for all of it
    out = _py("""
        import json, os, resource, time
        import numpy as np
        from motionbridge.pacing import make_waiter
        from motionbridge.realtime import RealtimeSettings, apply_realtime, process_state
        process_state()  # loads the C library before the privileges go
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))
        os.setgroups([]); os.setgid(65534); os.setuid(65534)
        s = RealtimeSettings(policy="fifo", priority=80, cpu=64, lock_memory=True, freeze_gc=True, wait="hybrid")
        st = apply_realtime(s)
        wait = make_waiter(s.wait, int(s.sleep_margin_us * 1000), int(s.sleep_min_us * 1000))
        clock = time.perf_counter_ns
        start = clock() + 1_000_000
        early = 0
        for k in range(200):
            d = start + k * 1_000_000
            wait(d)
            early += clock() < d
        print(json.dumps({"uid": os.getuid(), "status": st.as_dict(), "ticks": 200, "early": early,
                          "sched": os.sched_getscheduler(0)}))
    """)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    st = r["status"]
    assert r["uid"] == 65534
    assert (st["policy"], st["priority"], st["memory_locked"]) == ("other", 0, False)
    assert r["sched"] == os.SCHED_OTHER
    w = st["warnings"]
    assert len(w) == 3, w
    assert all("\n" not in line and line.startswith("realtime: ") for line in w)
    assert "cpu 64 refused" in w[0]
    assert "policy fifo priority 80 refused (EPERM" in w[1] and "normal priority" in w[1]
    assert "lock_memory refused" in w[2]
    assert st["gc_frozen"] is True  # nothing to refuse there
    assert r["early"] == 0  # every one of the 200 ticks waited until its deadline


# ---------------------------------------------------------------- the CPU shield
HAS_CPUSET = IS_ROOT and (os.cpu_count() or 1) >= 2 and cpuset_root() is not None


def _affinity(pid: int) -> set:
    return set(os.sched_getaffinity(pid))


def _no_shield_left() -> bool:
    from motionbridge.realtime import SHIELD_PREFIX

    return not any(n.startswith(SHIELD_PREFIX) for n in os.listdir(cpuset_root()))


@pytest.mark.skipif(not HAS_CPUSET, reason="needs root, two CPUs and a cgroup v1 cpuset hierarchy")
def test_the_shield_keeps_every_other_process_off_the_cpu_and_gives_it_back():
    cpu = max(os.sched_getaffinity(0))
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert cpu in _affinity(sleeper.pid)
        out = _py(f"""
            import os, json
            from motionbridge.realtime import RealtimeSettings, apply_realtime, lift_shield
            st = apply_realtime(RealtimeSettings(policy="other", priority=0, cpu={cpu}, lock_memory=False,
                                                 freeze_gc=False, shield=True))
            during = sorted(os.sched_getaffinity({sleeper.pid}))
            own = sorted(os.sched_getaffinity(0))
            lift_shield(st.shield)
            print(json.dumps({{"status": st.as_dict(), "during": during, "own": own,
                              "after": sorted(os.sched_getaffinity({sleeper.pid}))}}))
        """)
        assert out.returncode == 0, out.stderr
        r = json.loads(out.stdout)
        assert r["status"]["shielded"] and r["status"]["warnings"] == [] and r["status"]["shield_moved"] > 0
        assert cpu not in r["during"] and r["own"] == [cpu]  # the other process off the CPU, the shielded one on it
        assert cpu in r["after"] and cpu in _affinity(sleeper.pid)
        assert _no_shield_left()
    finally:
        sleeper.kill()
        sleeper.wait()


@pytest.mark.skipif(not HAS_CPUSET, reason="needs root, two CPUs and a cgroup v1 cpuset hierarchy")
def test_a_shield_left_by_a_killed_motion_computer_is_lifted_by_the_next_one():
    from motionbridge.realtime import lift_shield, shield_cpu

    cpu = max(os.sched_getaffinity(0))
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    killed = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time
        from motionbridge.realtime import shield_cpu
        shield, why = shield_cpu({cpu})
        print("shielded" if why is None else why, flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert killed.stdout.readline().strip() == "shielded"
        killed.kill()  # SIGKILL: no chance to lift it
        killed.wait()
        assert cpu not in _affinity(sleeper.pid) and not _no_shield_left()  # left behind
        shield, why = shield_cpu(cpu)  # the next motion computer
        assert why is None
        lift_shield(shield)
        assert cpu in _affinity(sleeper.pid) and _no_shield_left()
    finally:
        sleeper.kill()
        sleeper.wait()
        if killed.poll() is None:
            killed.kill()


@pytest.mark.skipif(not HAS_CPUSET, reason="needs root, two CPUs and a cgroup v1 cpuset hierarchy")
def test_a_second_motion_computer_is_refused_the_shield_of_a_running_one():
    from motionbridge.realtime import SHIELD_PREFIX, shield_cpu

    cpu = max(os.sched_getaffinity(0))
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    path = os.path.join(cpuset_root(), f"{SHIELD_PREFIX}{holder.pid}")
    os.mkdir(path)  # (an empty shield of a live process)
    try:
        shield, why = shield_cpu(cpu)
        assert shield is None and "\n" not in why
        assert why.startswith("realtime: shield refused: motion computer ") and str(holder.pid) in why
    finally:
        os.rmdir(path)
        holder.kill()
        holder.wait()


def test_without_a_cpuset_hierarchy_the_shield_is_one_warning_line(tmp_path):
    from motionbridge.realtime import shield_cpu

    mounts = tmp_path / "mounts"
    mounts.write_text("proc /proc proc rw 0 0\ncgroup2 /sys/fs/cgroup cgroup2 rw 0 0\n")
    assert cpuset_root(str(mounts)) is None
    shield, why = shield_cpu(1, root=str(tmp_path / "no-cpuset-here"))
    assert shield is None and "\n" not in why and why.startswith("realtime: shield refused (ENOENT")
    assert "other processes may run on CPU 1" in why


@pytest.mark.skipif(not HAS_CPUSET, reason="needs root (to become nobody) and a cgroup v1 cpuset hierarchy")
def test_without_privilege_the_shield_is_refused_in_one_line_and_nothing_moves():
    out = _py("""
        import json, os
        from motionbridge.realtime import shield_cpu
        os.setgroups([]); os.setgid(65534); os.setuid(65534)
        shield, why = shield_cpu(1)
        print(json.dumps({"shield": shield is not None, "why": why}))
    """)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert not r["shield"] and "needs root" in r["why"] and "\n" not in r["why"]
    assert _no_shield_left()


# ---------------------------------------------------------------- the collector
def _make_cycles(n: int) -> None:
    for _ in range(n):
        a: list = []
        a.append(a)


def test_no_collection_inside_the_guarded_stretch_and_the_meter_would_see_one():
    assert gc.isenabled()
    with gc_paused(), AllocationMeter() as inside:
        assert not gc.isenabled()
        _make_cycles(20_000)  # 20 000 container allocations: generation 0 (700) would collect many times
    assert gc.isenabled()
    assert inside.collections == 0
    with AllocationMeter() as outside:
        _make_cycles(20_000)
    assert outside.collections > 0  # the meter counts what the guard keeps out
    gc.collect()


def test_gc_paused_leaves_a_disabled_collector_disabled():
    gc.disable()
    try:
        with gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_allocated_blocks_do_not_grow_for_a_loop_that_does_not_allocate_and_do_for_one_that_does():
    buf = np.zeros(8)
    n = 20_000
    with gc_paused(), AllocationMeter() as quiet:
        x = 1.0
        for k in range(n):
            x = x * 1.000001 + 1e-9
            buf[k & 7] = x
    assert quiet.blocks_per_tick(n) < 0.01, quiet.blocks_growth
    kept = []
    with gc_paused(), AllocationMeter() as leaky:
        for k in range(n):
            kept.append([k])
    assert leaky.blocks_per_tick(n) >= 1.0


@pytest.mark.parametrize("strategy", pacing.STRATEGIES)
def test_a_paced_loop_on_each_strategy_does_not_allocate(strategy):
    wait = pacing.make_waiter(strategy, 100_000, 150_000)
    late = np.zeros(100, dtype=np.int64)
    clock = time.perf_counter_ns
    with gc_paused(), AllocationMeter() as m:
        start = clock() + 1_000_000
        for k in range(100):
            d = start + k * 1_000_000
            wait(d)
            late[k] = clock() - d
    assert m.collections == 0
    assert m.blocks_growth < 10, m.blocks_growth
    assert late.min() >= 0


# ---------------------------------------------------------------- the waiting strategies
@pytest.mark.parametrize("strategy", pacing.STRATEGIES)
def test_each_strategy_waits_until_at_least_its_deadline_and_returns(strategy):
    wait = pacing.make_waiter(strategy, 200_000, 250_000)
    clock = time.perf_counter_ns
    for ahead_ns in (-1_000_000, 0, 100_000, 300_000, 1_000_000, 3_000_000):
        deadline = clock() + ahead_ns
        wait(deadline)
        assert clock() >= deadline
    # a paced 1 kHz run: never ahead of the schedule, and it ends (on average one period per tick)
    n = 50
    start = clock()
    for k in range(1, n + 1):
        d = start + k * 1_000_000
        wait(d)
        assert clock() >= d
    assert clock() - start >= n * 1_000_000


@pytest.mark.parametrize("strategy", ["hybrid", "hybrid_yield", "sleep"])
def test_the_sleeping_strategies_give_the_processor_up(strategy):
    import resource

    wait = pacing.make_waiter(strategy, 200_000, 250_000)
    clock = time.perf_counter_ns
    before = resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw
    for _ in range(20):
        wait(clock() + 2_000_000)  # 2 ms away: beyond the sleep threshold every time
    assert resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw - before >= 20


def test_the_yielding_spin_yields_and_the_plain_one_does_not(monkeypatch):
    calls = []
    monkeypatch.setattr(pacing, "yield_cpu", lambda: calls.append(1))
    pacing.make_waiter("busy_yield")(time.perf_counter_ns() + 300_000)
    assert len(calls) > 0
    calls.clear()
    pacing.make_waiter("busy")(time.perf_counter_ns() + 300_000)
    assert calls == []


def test_an_unknown_strategy_or_margin_is_refused():
    with pytest.raises(ValueError, match="wait strategy must be one of"):
        pacing.make_waiter("spin")
    with pytest.raises(ValueError, match="sleep_margin_ns <= sleep_min_ns"):
        pacing.make_waiter("hybrid", 500_000, 100_000)


def test_the_sleep_is_the_absolute_clock_nanosleep_on_linux():
    if sys.platform.startswith("linux"):
        assert pacing.SLEEP_CALL == "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)"
        assert time.get_clock_info("perf_counter").implementation == "clock_gettime(CLOCK_MONOTONIC)"


# ---------------------------------------------------------------- the burners and the bench
def test_a_burner_stops_by_itself_at_its_deadline():
    import multiprocessing

    from motionbridge.bench.load import burn

    ctx = multiprocessing.get_context("spawn")
    p = ctx.Process(target=burn, args=(time.monotonic() + 0.5, os.getpid()))
    p.start()
    p.join(timeout=30.0)
    alive = p.is_alive()
    if alive:
        p.terminate()
    assert not alive and p.exitcode == 0


def test_a_burner_ends_when_its_parent_dies():
    # the parent starts a burner with a 10-minute deadline, prints its pid and dies without stopping it
    out = _py("""
        import os, time
        from motionbridge.bench.load import burners
        with burners(1, 600.0) as procs:
            print(procs[0].pid, flush=True)
            os._exit(0)
    """)
    pid = int(out.stdout.split()[0])
    gone = False
    for _ in range(200):
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
            gone = state in ("Z", "X")
        except FileNotFoundError:
            gone = True
        if gone:
            break
        time.sleep(0.05)
    if not gone:
        os.kill(pid, 9)
    assert gone


def test_bench_pacing_prints_every_strategy_by_priority_cell(tmp_path):
    cfg = tmp_path / "rt.toml"  # CPU 0 and a low priority: a soak on CPU 1 may be running beside the tests
    cfg.write_text("[realtime]\ncpu = 0\npriority = 10\n")
    out = subprocess.run([sys.executable, "-m", "motionbridge", "bench", "--pacing", "0.2", "--config", str(cfg),
                          "--strategies", "busy,hybrid:300", "--json"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    rows = r["pacing_table"]
    assert [(x["priority"].split("@")[0], x["strategy"]) for x in rows] == [
        ("normal", "busy"), ("normal", "hybrid:300"), ("fifo10", "busy"), ("fifo10", "hybrid:300")]
    for cell in r["pacing_runs"]:
        (run,) = cell["runs"]
        assert run["ticks"] == 200 and run["gc_collections"] == 0
        assert 0 <= run["late_over_2ms"] <= run["late_over_1ms"] <= 200
    got = {x["priority"].split("@")[0]: x["got"] for x in rows}
    assert got["normal"].startswith("other/0")
    if IS_ROOT:
        assert got["fifo10"] == "fifo/10@cpu0"


_ONE_SPECIALISATION = textwrap.dedent("""
    import sys
    from numba.core.registry import CPUDispatcher
    from motionbridge.config import load_config
    from motionbridge.live import LiveSystem
    from motionbridge.snapshot import Command
    from motionbridge.supervisor import State

    s = LiveSystem(load_config(), source="host", joystick=False, dashboard=None, realtime=False).start()
    b = s.bridge
    try:
        def until(state, kind, limit_s):
            reason = None
            for i in range(int(limit_s / 0.1)):
                if b.supervisor.state is state:
                    return
                if i % 5 == 0:  # (refused while the host's first frames are on their way)
                    reason = b.apply_command(Command(kind), b.t_s)
                b.run_live(0.1)
            raise SystemExit(f"never reached {state.value}: {b.supervisor.state.value} {reason} "
                             f"{dict(b.supervisor.faults)}")
        until(State.NEUTRAL, "raise", 30.0)
        until(State.ENGAGED, "engage", 10.0)
        b.apply_command(Command("stick", {"pitch": 0.2, "roll": 0.1}), b.t_s)
        b.run_live(1.0)
        until(State.PARKED, "park", 30.0)
    finally:
        s.close()
    multi = []
    for name, mod in list(sys.modules.items()):
        if name.startswith("motionbridge"):
            for attr, f in vars(mod).items():
                if isinstance(f, CPUDispatcher) and f.__module__ == name and len(f.signatures) > 1:
                    multi.append(f"{name}.{attr}: {len(f.signatures)}")
    print(";".join(multi))
""")


def test_a_live_session_compiles_one_specialisation_of_each_kernel():
    """Raise, engage, fly and park through the live system: each compiled function ends with one
    specialisation. A second one (a read-only array where a writable one came before) is loaded from
    numba's cache at its first call, in the middle of the live loop: measured 110-170 ms for the servo's
    tick at the first engaged tick, 5-8 ms for the plant's at the node's first active one."""
    r = subprocess.run([sys.executable, "-c", _ONE_SPECIALISATION], capture_output=True, text=True, timeout=240,
                       env=dict(os.environ, SDL_JOYSTICK_DEVICE="", SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy"))
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1:] in ([], [""]), r.stdout[-2000:]
