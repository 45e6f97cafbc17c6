"""``motionbridge soak``: the live system (host, motion computer, plant) flown for a while, and its timing.

The platform is raised, engaged and flown: the host's virtual stick makes pitch and roll doublets
around the trim (4 s per axis, a step every second), so the cueing, the servo and the valves work the
whole time. ``--dashboard`` also serves the dashboard and opens it in a headless Chromium (its own
process, kept off the motion computer's CPU, as an operator's browser would be); ``--load N`` starts N
CPU-burning processes that stop by themselves. At the end the platform parks and one summary is
printed (``--json``: one object): the live loop's lateness over every tick of the soak, the real-time
settings obtained, the host link's counters, the faults and the final state. Exit 1 on a fault.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time

import numpy as np

from motionbridge.config import check_range, load_config
from motionbridge.errors import UserError
from motionbridge.realtime import steal_ms
from motionbridge.snapshot import Command
from motionbridge.supervisor import State

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
PARK_TIMEOUT_S = 60.0


def register(sub) -> None:
    p = sub.add_parser("soak", help="fly the live system (host, motion computer, plant) for a while; report lateness")
    p.add_argument("--duration", type=float, required=True, metavar="S", help="engaged flight this long (s)")
    p.add_argument("--load", type=int, default=0, metavar="N", help="N CPU-burning processes alongside")
    p.add_argument("--dashboard", action="store_true", help="serve the dashboard and open it in headless Chromium")
    p.add_argument("--port", type=int, default=8091, help="the dashboard's port (default 8091)")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--no-realtime", action="store_true", help="leave the motion computer at normal priority")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _browser(url: str, avoid_cpu: int, ready, stop, error_q) -> None:
    """A headless Chromium on the dashboard until ``stop`` (an operator's browser, off the loop's CPU)."""
    try:
        from motionbridge.live import pin_elsewhere

        pin_elsewhere(0, avoid_cpu)
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.goto(url)
            page.locator("[data-mb-state]").first.wait_for(timeout=60000)
            ready.set()
            while not stop.wait(0.5):
                page.locator("[data-mb-state]").first.get_attribute("data-mb-state")
            browser.close()
    except Exception as exc:  # one line to the parent
        error_q.put(f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")


class _Flight:
    """A bridge hook: raise, engage, fly doublets on the host's stick for ``duration_s``, then stop."""

    def __init__(self, system, duration_s: float, browser_ready=None, browser_timeout_s: float = 90.0):
        self.system = system
        self.duration_s = duration_s
        self.browser_ready = browser_ready  # the page must show the loop's state before the platform moves
        self.browser_timeout_s = browser_timeout_s
        self.browser_failed = False
        self.phase = "browser" if browser_ready is not None else "raise"
        self.t_engaged = None
        self.t_done = None
        self.k_engaged = 0
        self._last_step = -1
        self.trim = None
        self.stolen_ms = [None, None]  # the motion computer's CPU stolen by the hypervisor: at engage, at the end

    def __call__(self, b) -> None:
        st = b.supervisor.state
        if self.phase == "browser":
            if b.k % 100 == 0:  # (ten times a second)
                if self.browser_ready.is_set():
                    self.phase = "raise"
                elif b.t_s > self.browser_timeout_s:
                    self.browser_failed = True
                    self.phase, self.t_done = "done", b.t_s
            return
        if b.supervisor.faults and self.phase != "done":
            self.phase = "done"
            self.t_done = b.t_s
            return
        if self.phase == "raise" and st is State.PARKED:
            b.commands.post(Command("raise", client="soak"))
            self.phase = "raising"
        elif self.phase == "raising" and st is State.NEUTRAL:
            b.commands.post(Command("engage", client="soak"))
            self.phase = "engaging"
        elif self.phase == "engaging" and st is State.ENGAGED:
            self.phase, self.t_engaged, self.k_engaged = "flying", b.t_s, b.k
            self.stolen_ms[0] = steal_ms(self.system.rt_settings.cpu)
            host = self.system.host
            self.trim = host.status.trim_pitch if host is not None and host.status is not None else 0.0
        elif self.phase == "flying":
            t_rel = b.t_s - self.t_engaged
            step = int(t_rel)
            if step != self._last_step:  # a doublet step every second, pitch for 4 s then roll for 4 s
                self._last_step = step
                sign = 0.15 if step % 2 == 0 else -0.15
                stick = {"pitch": self.trim + sign, "roll": 0.0} if step % 8 < 4 else {"pitch": self.trim, "roll": sign}
                b.apply_command(Command("stick", stick), b.t_s)
            if t_rel >= self.duration_s:
                b.apply_command(Command("stick", {"pitch": self.trim, "roll": 0.0}), b.t_s)
                self.phase, self.t_done = "done", b.t_s
                self.stolen_ms[1] = steal_ms(self.system.rt_settings.cpu)


def run(args) -> int:
    from motionbridge.bench.load import burners
    from motionbridge.live import LiveSystem
    from motionbridge.realtime import AllocationMeter, gc_paused
    from motionbridge.runtime import TickLog, status_line

    check_range("--duration", args.duration, 0.5, 86400.0)
    if args.load < 0:
        raise UserError(f"--load must be >= 0, got {args.load}")
    cfg = load_config(args.config)
    system = LiveSystem(cfg, source="host", joystick=False, realtime=not args.no_realtime,
                        dashboard=("127.0.0.1", args.port) if args.dashboard else None)
    out = sys.stderr if args.json else sys.stdout
    browser = None
    stop_browser = ready = err = None
    with burners(args.load, args.duration + 300.0):
        try:
            system.start()
            b = system.bridge
            if args.dashboard:
                ctx = mp.get_context("spawn")
                ready, stop_browser, err = ctx.Event(), ctx.Event(), ctx.Queue()
                browser = ctx.Process(target=_browser, daemon=True, name="motionbridge-soak-browser",
                                      args=(f"http://127.0.0.1:{args.port}", system.rt_settings.cpu, ready, stop_browser, err))
                browser.start()  # it opens the page while the loop runs (the page shows the loop's snapshots)
            n_max = int(round((args.duration + 210.0) / b.dt_s))
            b.lateness_log = np.zeros(n_max, dtype=np.float32)
            b.tick_log = TickLog(n_max)  # every tick's compute time as well (the loop's own share of lateness)
            k_logged = b.k  # the tick number of the log's first entry
            flight = _Flight(system, args.duration, browser_ready=ready if args.dashboard else None)
            b.hooks.append(flight)
            status = lambda bb: print(status_line(bb), file=out, flush=True)  # noqa: E731
            wait = system.waiter()

            class _Stop:
                def is_set(self):
                    return flight.phase == "done"

            # the collector stays out of the loop (gc.freeze after start-up, [realtime] freeze_gc); what the
            # loop leaves behind is measured: collections and the interpreter's allocated blocks per tick
            with gc_paused(), AllocationMeter() as meter:
                k_meter = b.k
                b.run_live(args.duration + 210.0, stop=_Stop(), status=status, wait=wait)
                k_meter = b.k - k_meter
            if flight.browser_failed:
                raise UserError(f"soak: the browser did not open the dashboard within {flight.browser_timeout_s:.0f} s: "
                                f"{err.get() if not err.empty() else 'timeout'}")
            # the soak's ticks: from the engage to the end of the flight
            k0 = flight.k_engaged if flight.t_engaged is not None else 0
            k1 = b.k if flight.t_done is None else int(round(flight.t_done / b.dt_s))
            late = b.lateness_log[k0:min(k1, b.lateness_log_n)].astype(float)
            tick_us = b.tick_log.tick_us()[max(0, k0 - k_logged):max(0, k1 - k_logged)]
            stolen = flight.stolen_ms
            if stolen[0] is not None and stolen[1] is None:  # the flight ended early (a fault): steal until now
                stolen[1] = steal_ms(system.rt_settings.cpu)
            # park
            if b.supervisor.state in (State.RAISING, State.NEUTRAL, State.ENGAGED):
                b.apply_command(Command("park", client="soak"), b.t_s)
            t_park = time.monotonic() + PARK_TIMEOUT_S
            while not b.supervisor.at_rest and time.monotonic() < t_park:
                b.run_live(0.2, status=status, wait=wait)
            final = b.supervisor.state.value
            rt = system.rt_status.as_dict() if system.rt_status is not None else {
                "policy": "other", "priority": 0, "cpu": None, "memory_locked": False}
            summary = {
                "duration_s": float(len(late) * b.dt_s),
                "ticks": int(len(late)),
                "late_over_1ms": int(np.sum(late > 1000.0)),
                "late_over_2ms": int(np.sum(late > 2000.0)),
                "late_p99_us": float(np.percentile(late, 99)) if len(late) else float("nan"),
                "late_max_ms": float(np.max(late) * 1e-3) if len(late) else float("nan"),
                # the tick's own compute time (its lateness comes from the wait and the machine)
                "tick_us": {"p50": float(np.percentile(tick_us, 50)) if len(tick_us) else float("nan"),
                            "p99": float(np.percentile(tick_us, 99)) if len(tick_us) else float("nan"),
                            "over_1ms": int(np.sum(tick_us > 1000.0))},
                # CPU time the hypervisor took from the motion computer's CPU during the soak (None: no figure)
                "machine": {"cpu_steal_ms": None if None in stolen else float(stolen[1] - stolen[0])},
                "realtime": {k: rt[k] for k in ("policy", "priority", "cpu", "memory_locked")},
                "host_link": {k: v for k, v in b.source.summary().items() if k != "kind"},
                "faults": [f"{k}: {v}" for k, v in b.supervisor.faults.items()],
                "final_state": final,
                "gc": {"collections": meter.collections, "blocks_per_tick": meter.blocks_per_tick(k_meter)},
                "load": args.load,
                "dashboard": bool(args.dashboard),
            }
        finally:
            if stop_browser is not None:
                stop_browser.set()
            if browser is not None:
                browser.join(10.0)
                if browser.is_alive():
                    browser.terminate()
            system.close()
    from motionbridge.output import emit

    emit(summary, args.json)
    return 1 if summary["faults"] or flight.t_engaged is None else 0
