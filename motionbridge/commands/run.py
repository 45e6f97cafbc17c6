"""``motionbridge run``: the whole bridge, live, on the embedded default or a configuration.

Default: the DA42 in JSBSim (cruise), the joystick if one is connected (else the dashboard's
virtual stick), C3 cueing, the controllers, the simulated plant as a CAN node on the in-process
virtual bus, the dashboard on http://127.0.0.1:8080. Start-up pressurises and raises the platform
to neutral; motion is engaged (with a fade) only when the operator engages (dashboard, or
``--engage`` for scripted runs). At the end (``--duration`` or Ctrl-C) the platform parks first, then
the program exits. One status line a second.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

from motionbridge.config import load_config
from motionbridge.errors import UserError
from motionbridge.flightmodel.scripted import DelayedScript, resolve_script  # noqa: F401 (also for tests)
from motionbridge.live import SOURCE_KINDS, LiveSystem
from motionbridge.snapshot import Command
from motionbridge.supervisor import State

PARK_TIMEOUT_S = 60.0


def register(sub) -> None:
    p = sub.add_parser("run", help="run the bridge: flight model, cueing, control, CAN, plant, dashboard")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--source", choices=SOURCE_KINDS,
                   help="the motion's source: the host process (JSBSim + pilot, default), FlightGear's native FDM "
                        "(fgnet), or the flight model in this process (inprocess)")
    p.add_argument("--listen", metavar="HOST:PORT",
                   help="the motion source's UDP address (default: [source] listen, 127.0.0.1:5502; fgnet 127.0.0.1:5500)")
    p.add_argument("--source-key", metavar="FILE",
                   help="shared key of the motion link (HMAC-SHA256; required to listen beyond loopback)")
    p.add_argument("--allow-unauthenticated-source", action="store_true",
                   help="accept FGNetFDM (no authentication) on a non-loopback address")
    p.add_argument("--visual", metavar="HOST:PORT",
                   help="the host also sends FGNetFDM to a FlightGear visual slave (fgfs --fdm=null --native-fdm=socket,in,60,,PORT,udp)")
    p.add_argument("--bus", choices=("virtual", "socketcan", "remote"), help="CAN bus kind (default: config)")
    p.add_argument("--channel", help="CAN channel (virtual name, socketcan interface, remote ws:// URL)")
    p.add_argument("--external-plant", action="store_true",
                   help="do not run the simulated plant here: a valve node (real, or 'motionbridge plant') is on the bus")
    p.add_argument("--start", choices=("runway", "cruise", "approach"), help="initial condition (default: config)")
    p.add_argument("--duration", type=float, metavar="S", help="run this long, then park and exit")
    p.add_argument("--record", metavar="DIR", help="record CAN traffic and telemetry into this new folder")
    p.add_argument("--no-dashboard", action="store_true", help="do not serve the dashboard")
    p.add_argument("--host", default="127.0.0.1", help="dashboard address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="dashboard port (default 8080)")
    p.add_argument("--operator-token", metavar="TOKEN",
                   help="token a dashboard client must give to raise, engage or park (required off loopback)")
    p.add_argument("--script", metavar="CSV", help="scripted pilot input (a file or a shipped script name)")
    p.add_argument("--engage", action="store_true", help="engage motion as soon as the platform is at neutral")
    p.add_argument("--offline", action="store_true",
                   help="run as fast as possible in simulated time (no pacing; the flight model in this process)")
    p.add_argument("--no-realtime", action="store_true", help="leave the process at normal priority ([realtime] ignored)")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated plant's sensor noise")
    p.add_argument("--json", action="store_true", help="print one summary object at exit (docs/runtime.md)")
    p.set_defaults(func=run)


def _check_host(host: str, token: str | None) -> None:
    if host not in ("127.0.0.1", "localhost", "::1") and not token:
        raise UserError(f"--host {host}: serving the dashboard beyond loopback needs --operator-token")


def system_from_args(args, cfg, *, dashboard: bool | None = None) -> LiveSystem:
    """The :class:`LiveSystem` the arguments describe (not started)."""
    source = args.source
    if args.offline:
        if source not in (None, "inprocess"):
            raise UserError(f"--offline runs the flight model in this process; --source {source} needs the live loop")
        source = "inprocess"
    key = None
    if args.source_key:
        from motionbridge.io.motion_link import read_key

        key = read_key(args.source_key)
    show = not args.no_dashboard if dashboard is None else dashboard
    return LiveSystem(cfg, source=source, listen=args.listen, key=key,
                      allow_unauthenticated=args.allow_unauthenticated_source, start=args.start, script=args.script,
                      bus_kind=args.bus, channel=args.channel, external_plant=args.external_plant, seed=args.seed,
                      operator_token=args.operator_token, dashboard=(args.host, args.port) if show else None,
                      visual=args.visual, realtime=not (args.offline or args.no_realtime))


def run(args) -> int:
    from motionbridge.runtime import status_line

    _check_host(args.host, args.operator_token)
    cfg = load_config(args.config)
    system = system_from_args(args, cfg)
    recorder = None
    try:
        system.start()
        bridge = system.bridge
        if args.record:
            from motionbridge.io.buses import open_bus
            from motionbridge.io.recording import Recorder

            meta = {"command": "run", "argv": sys.argv[1:], "config": cfg, "bus": bridge.bus_cfg.kind,
                    "channel": bridge.bus_cfg.channel, "dt_s": bridge.dt_s, "source": system.kind}
            recorder = Recorder(args.record, meta, can_bus=open_bus(config=bridge.bus_cfg))
            bridge.recorder = recorder
        info = sys.stderr if args.json else sys.stdout  # --json: stdout carries the summary object only
        if system.dashboard is not None:
            print(f"motionbridge: dashboard on http://{args.host}:{args.port}", file=info, flush=True)
        if system.kind != "inprocess":
            src = bridge.source.receiver
            where = getattr(src, "address", None) or getattr(src, "listen", None)
            print(f"motionbridge: motion from {system.kind} on {where[0]}:{where[1]}", file=info, flush=True)
        return _drive(system, args, status_line)
    finally:
        system.close()


def _drive(system, args, status_line) -> int:
    bridge = system.bridge
    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set()) if threading.current_thread() is threading.main_thread() else None
    token = args.operator_token

    class Operator:
        """Start-up raise, optional auto-engage, scripted input from the engage."""

        def __init__(self):
            self.raised = False
            self.engaged = False
            self.engaged_once = False

        def __call__(self, b):
            st = b.supervisor.state
            if st is State.PARKED and not self.raised and not b.supervisor.faults:
                # the start-up raise, once the motion source is there (a lost host refuses it: retried)
                if b.source is None or not b.source.hold.host_lost:
                    self.raised = True
                    b.commands.post(Command("raise", token=token, client="run"))
            if args.engage and st is State.NEUTRAL and not self.engaged:
                self.engaged = True
                b.commands.post(Command("engage", token=token, client="run"))
            if st is State.ENGAGED and not self.engaged_once:
                self.engaged_once = True
                system.start_script()

    bridge.hooks.append(Operator())
    out = sys.stderr if args.json else sys.stdout  # --json: stdout carries the summary object only
    status = lambda b: print(status_line(b), file=out, flush=True)  # noqa: E731
    wait = None if args.offline else system.waiter()
    try:
        if args.offline:
            duration = args.duration if args.duration is not None else 60.0
            n = int(round(duration / bridge.dt_s))
            bridge.settle_memory()  # as run_live does
            for k in range(n):
                if stop.is_set():
                    break
                bridge.tick()
                if k % int(round(1.0 / bridge.dt_s)) == 0:
                    status(bridge)
        else:
            from motionbridge.realtime import gc_paused

            with gc_paused():  # the collector out of the loop (frozen after start-up, [realtime] freeze_gc)
                bridge.run_live(args.duration, stop=stop, status=status, wait=wait)
        # shutdown: park first
        stop.clear()
        if not bridge.supervisor.at_rest:
            print("motionbridge: parking before exit", file=out, flush=True)
            if bridge.supervisor.state in (State.RAISING, State.NEUTRAL, State.ENGAGED):
                bridge.apply_command(Command("park", token=token, client="run"), bridge.t_s)
            t_end = bridge.t_s + PARK_TIMEOUT_S
            while not bridge.supervisor.at_rest and bridge.t_s < t_end and not stop.is_set():
                if args.offline:
                    bridge.run_offline(0.1)
                else:
                    bridge.run_live(0.1, stop=stop, status=status, wait=wait)
        final = bridge.supervisor.state
        status(bridge)
        print(f"motionbridge: exit in state {final.value}; overruns {bridge.overruns}; "
              f"faults: {', '.join(bridge.supervisor.faults) or 'none'}", file=out, flush=True)
        if args.json:
            from motionbridge.output import to_json

            print(to_json(system.summary(final.value)), flush=True)
        if final not in (State.PARKED, State.ESTOP, State.OFF, State.PRESSURISING):
            return 1
        return 1 if bridge.supervisor.faults else 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        time.sleep(0)
