"""``motionbridge bench --pacing SECONDS [--load N] [--rounds R]``: which waiting strategy keeps a plain
1 kHz loop on time on this machine, at normal priority and real-time.

Each cell of strategy x priority is its own child process (``python -c``, so the bench's own process
stays at normal priority): the child applies the settings through :func:`motionbridge.realtime.apply_realtime`
(the row shows what the kernel granted, and its warnings), keeps the collector out of the loop
(:func:`~motionbridge.realtime.gc_paused`), and runs ``SECONDS`` of a 1 kHz loop on absolute
``perf_counter_ns`` deadlines that does 100-300 us of arithmetic per tick (a fixed pattern, the same in
every cell). A tick that starts late is counted; late ticks are not skipped (the next deadline stays
on the schedule, as in the bridge's loop with the plant in-process), so one 40 ms stall counts ~40.

Rounds interleave the cells (each round runs every cell once, in a rotated order) so that the load
other users put on the machine falls on all of them alike; a cell's figures are the median over rounds
with the spread (min-max) beside it. ``--load N`` runs N CPU-burning processes
(:mod:`motionbridge.bench.load`) for the whole bench.

Figures per run: ``late_over_1ms`` / ``late_over_2ms`` (ticks), ``late_p99_us`` / ``late_max_ms`` (lateness
of a tick's start against its deadline), ``cpu_pct`` (user+system time of the loop over wall time: a
SCHED_FIFO task above the bandwidth limit, ``sched_rt_runtime_us`` / ``sched_rt_period_us``, is throttled),
``gc_collections`` and ``blocks_per_tick`` (growth of ``sys.getallocatedblocks``) inside the loop.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

# strategy specs: name[:margin_us] (the margin of the hybrids; the sleep threshold is margin + 50 us)
DEFAULT_STRATEGIES = ("busy", "busy_yield", "hybrid:100", "hybrid:300", "hybrid_yield:300", "sleep")
PERIOD_NS = 1_000_000


def parse_strategy(spec: str) -> tuple[str, float]:
    """``"hybrid:300"`` -> ("hybrid", 300.0); a strategy without a margin gets 200 us (unused)."""
    from motionbridge.pacing import STRATEGIES

    name, _, margin = spec.partition(":")
    if name not in STRATEGIES:
        raise ValueError(f"--strategies: {spec!r}: strategy must be one of {', '.join(STRATEGIES)}")
    try:
        m = float(margin) if margin else 200.0
    except ValueError:
        raise ValueError(f"--strategies: {spec!r}: the margin after ':' must be microseconds") from None
    if not 0.0 <= m <= 900.0:
        raise ValueError(f"--strategies: {spec!r}: margin must be in [0, 900] us")
    return name, m


def work_ns(k: int) -> int:
    """The tick's work: 100-300 us, a fixed pseudo-random pattern (the same in every cell)."""
    return 100_000 + (k * 7919 % 201) * 1000


def child_main(spec_json: str) -> None:
    """Run one cell (in the child process) and print its figures as one JSON line."""
    import resource
    import time

    from motionbridge.pacing import SLEEP_CALL, make_waiter
    from motionbridge.realtime import AllocationMeter, RealtimeSettings, apply_realtime, gc_paused

    spec = json.loads(spec_json)
    margin_us = float(spec["margin_us"])
    settings = RealtimeSettings(policy=spec["policy"], priority=int(spec["priority"]), cpu=int(spec["cpu"]),
                                lock_memory=True, freeze_gc=True, wait=spec["strategy"],
                                sleep_margin_us=margin_us, sleep_min_us=margin_us + 50.0)
    status = apply_realtime(settings)
    wait = make_waiter(settings.wait, int(margin_us * 1000), int(settings.sleep_min_us * 1000))
    n = int(round(float(spec["seconds"]) * 1000))
    late = np.zeros(n, dtype=np.int64)
    work = np.array([work_ns(k) for k in range(n)], dtype=np.int64).tolist()
    clock = time.perf_counter_ns
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    with gc_paused(), AllocationMeter() as meter:
        t_wall0 = clock()
        start = t_wall0 + 10 * PERIOD_NS
        x = 1.0
        k = 0
        while k < n:
            deadline = start + k * PERIOD_NS
            wait(deadline)
            began = clock()
            late[k] = began - deadline
            end = began + work[k]
            while clock() < end:
                x = x * 1.000001 + 1e-9
            if x > 1e6:
                x = 1.0
            k += 1
        t_wall1 = clock()
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu_s = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    late_us = late * 1e-3
    over1 = late_us > 1000.0
    episodes = int(np.count_nonzero(over1[1:] & ~over1[:-1]) + (1 if n and over1[0] else 0))
    out = {
        "ticks": n,
        "late_over_1ms": int(np.count_nonzero(over1)),
        "late_over_2ms": int(np.count_nonzero(late_us > 2000.0)),
        "late_episodes": episodes,
        "late_p50_us": float(np.percentile(late_us, 50)),
        "late_p99_us": float(np.percentile(late_us, 99)),
        "late_max_ms": float(late_us.max() * 1e-3),
        "cpu_pct": 100.0 * cpu_s / max(1e-9, (t_wall1 - t_wall0) * 1e-9),
        "involuntary_switches": int(ru1.ru_nivcsw - ru0.ru_nivcsw),
        "gc_collections": meter.collections,
        "blocks_per_tick": meter.blocks_per_tick(n),
        "sleep_call": SLEEP_CALL,
        "realtime": status.as_dict(),
    }
    print(json.dumps(out))


def _run_cell(seconds: float, strategy: str, margin_us: float, prio: dict) -> dict:
    spec = json.dumps({"seconds": seconds, "strategy": strategy, "margin_us": margin_us, **prio})
    code = "import sys; from motionbridge.bench.pacing import child_main; child_main(sys.argv[1])"
    proc = subprocess.run([sys.executable, "-c", code, spec], capture_output=True, text=True,
                          timeout=seconds * 3 + 60)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"bench --pacing: the {strategy} child failed (exit {proc.returncode}): {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _spread(values: list[float], fmt: str) -> str:
    med = float(np.median(values))
    if len(values) == 1:
        return format(med, fmt)
    return f"{format(med, fmt)} [{format(min(values), fmt)}-{format(max(values), fmt)}]"


def measure(seconds: float, load: int, rounds: int, strategies: tuple[str, ...],
            rt_priority: int, rt_cpu: int, progress=None) -> dict:
    """Every strategy x priority cell ``rounds`` times (interleaved), with ``load`` burners running."""
    from motionbridge.bench.load import burners

    parsed = [(spec, *parse_strategy(spec)) for spec in strategies]
    prios = [("normal", {"policy": "other", "priority": 0, "cpu": -1}),
             (f"fifo{rt_priority}@cpu{rt_cpu}", {"policy": "fifo", "priority": rt_priority, "cpu": rt_cpu})]
    cells = [(p, s) for p in prios for s in parsed]
    runs: dict[tuple[str, str], list[dict]] = {(p[0], s[0]): [] for p, s in cells}
    total_s = seconds * len(cells) * rounds
    with burners(load, max_duration_s=total_s * 1.5 + 60.0):
        for r in range(rounds):
            shift = (r * len(cells)) // rounds  # each round starts elsewhere in the list
            for prio, (spec, name, margin) in cells[shift:] + cells[:shift]:
                res = _run_cell(seconds, name, margin, prio[1])
                runs[(prio[0], spec)].append(res)
                if progress is not None:
                    progress(f"round {r + 1}/{rounds} {prio[0]:>14} {spec:<16} late>1ms {res['late_over_1ms']:5d} "
                             f">2ms {res['late_over_2ms']:5d} p99 {res['late_p99_us']:8.1f} us "
                             f"max {res['late_max_ms']:6.2f} ms cpu {res['cpu_pct']:5.1f} %")
    rows, raw = [], []
    for (prio, spec), rs in runs.items():
        st = rs[0]["realtime"]
        rows.append({
            "priority": prio, "strategy": spec,
            "got": f"{st['policy']}/{st['priority']}" + (f"@cpu{st['cpu']}" if st["cpu"] is not None else ""),
            "late>1ms": _spread([x["late_over_1ms"] for x in rs], ".0f"),
            "late>2ms": _spread([x["late_over_2ms"] for x in rs], ".0f"),
            "p99_us": _spread([x["late_p99_us"] for x in rs], ".0f"),
            "max_ms": _spread([x["late_max_ms"] for x in rs], ".1f"),
            "cpu_pct": _spread([x["cpu_pct"] for x in rs], ".0f"),
            "gc": sum(x["gc_collections"] for x in rs),
            "blocks/tick": max(x["blocks_per_tick"] for x in rs),
        })
        raw.append({"priority": prio, "strategy": spec, "runs": rs})
    rt_runtime = _read_int("/proc/sys/kernel/sched_rt_runtime_us")
    rt_period = _read_int("/proc/sys/kernel/sched_rt_period_us")
    return {"pacing": {"seconds_per_run": seconds, "rounds": rounds, "load": load, "cpus": os.cpu_count(),
                       "kernel": os.uname().release, "sched_rt_runtime_us": rt_runtime,
                       "sched_rt_period_us": rt_period, "sleep_call": raw[0]["runs"][0]["sleep_call"],
                       "tick_work_us": "100-300", "figures": "median [min-max] over rounds"},
            "pacing_table": rows, "pacing_runs": raw}


def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            return int(f.read().strip())
    except (OSError, ValueError):
        return None


def run(args) -> dict:
    """The bench entry point: nothing unless ``--pacing SECONDS`` was given."""
    if getattr(args, "pacing", None) is None:
        return {}
    from motionbridge.config import load_config
    from motionbridge.realtime import settings_from_config

    rt = settings_from_config(load_config(args.config))
    strategies = tuple(s for s in (args.strategies.split(",") if args.strategies else DEFAULT_STRATEGIES) if s)
    progress = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731 (stderr: --json stays clean)
    return measure(args.pacing, args.load, args.rounds, strategies, rt_priority=rt.priority if rt.priority else 80,
                   rt_cpu=rt.cpu if rt.cpu >= 0 else 1, progress=progress)
