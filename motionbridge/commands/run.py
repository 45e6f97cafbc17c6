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
from motionbridge.flightmodel.pilot_input import PilotCommand, PilotInput, PilotSelector, ScriptedInput  # noqa: F401
from motionbridge.flightmodel.scripted import DelayedScript, resolve_script  # noqa: F401 (also for tests)
from motionbridge.snapshot import Command
from motionbridge.supervisor import State

PARK_TIMEOUT_S = 60.0


def register(sub) -> None:
    p = sub.add_parser("run", help="run the bridge: flight model, cueing, control, CAN, plant, dashboard")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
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
    p.add_argument("--offline", action="store_true", help="run as fast as possible in simulated time (no pacing)")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated plant's sensor noise")
    p.set_defaults(func=run)


def _check_host(host: str, token: str | None) -> None:
    if host not in ("127.0.0.1", "localhost", "::1") and not token:
        raise UserError(f"--host {host}: serving the dashboard beyond loopback needs --operator-token")


def run(args) -> int:
    from motionbridge.runtime import Bridge, status_line

    _check_host(args.host, args.operator_token)
    cfg = load_config(args.config)
    recorder = None
    bridge = None
    dashboard = None
    try:
        bridge = Bridge(cfg, bus_kind=args.bus, channel=args.channel, start=args.start,
                        plant_in_process=not args.external_plant, seed=args.seed,
                        operator_token=args.operator_token)
        script = None
        if args.script:
            script = DelayedScript(ScriptedInput.from_csv(resolve_script(args.script), bridge.fm.trim_command),
                                   bridge.fm.trim_command)
            bridge.pilot = script
        else:
            joystick = None
            try:
                from motionbridge.flightmodel.joystick import JoystickInput
                from motionbridge.flightmodel.params import pilot_input_params

                joystick = JoystickInput(pilot_input_params(cfg).joystick, initial=bridge.fm.trim_command)
            except Exception as exc:  # no SDL joystick subsystem here: the virtual stick remains
                print(f"motionbridge: joystick unavailable ({exc}); using the dashboard's virtual stick",
                      file=sys.stderr)
            bridge.pilot = PilotSelector(joystick, bridge.virtual_stick)
        if args.record:
            from motionbridge.io.buses import open_bus
            from motionbridge.io.recording import Recorder

            meta = {"command": "run", "argv": sys.argv[1:], "config": cfg, "bus": bridge.bus_cfg.kind,
                    "channel": bridge.bus_cfg.channel, "dt_s": bridge.dt_s}
            recorder = Recorder(args.record, meta, can_bus=open_bus(config=bridge.bus_cfg))
            bridge.recorder = recorder
        if not args.no_dashboard:
            from motionbridge.dashboard.process import DashboardProcess

            dashboard = DashboardProcess(cfg, host=args.host, port=args.port, operator_token=args.operator_token)
            dashboard.start()
            bridge.publishers.append(dashboard.publish)
            bridge.command_sources.append(dashboard.drain)
            print(f"motionbridge: dashboard on http://{args.host}:{args.port}", flush=True)
        return _drive(bridge, args, script, status_line)
    finally:
        if dashboard is not None:
            dashboard.stop()
        if bridge is not None:
            bridge.close()
        elif recorder is not None:
            recorder.close()


def _drive(bridge, args, script, status_line) -> int:
    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set()) if threading.current_thread() is threading.main_thread() else None
    token = args.operator_token

    class Operator:
        """Start-up raise, optional auto-engage, scripted input from the engage."""

        def __init__(self):
            self.raised = False
            self.engaged = False

        def __call__(self, b):
            st = b.supervisor.state
            if st is State.PARKED and not self.raised and not b.supervisor.faults:
                self.raised = True
                b.commands.post(Command("raise", token=token, client="run"))
            if args.engage and st is State.NEUTRAL and not self.engaged:
                self.engaged = True
                b.commands.post(Command("engage", token=token, client="run"))
            if st is State.ENGAGED and script is not None:
                script.start(b.t_s)

    bridge.hooks.append(Operator())
    status = lambda b: print(status_line(b), flush=True)  # noqa: E731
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
            bridge.run_live(args.duration, stop=stop, status=status)
        # shutdown: park first
        stop.clear()
        if not bridge.supervisor.at_rest:
            print("motionbridge: parking before exit", flush=True)
            if bridge.supervisor.state in (State.RAISING, State.NEUTRAL, State.ENGAGED):
                bridge.apply_command(Command("park", token=token, client="run"), bridge.t_s)
            t_end = bridge.t_s + PARK_TIMEOUT_S
            while not bridge.supervisor.at_rest and bridge.t_s < t_end and not stop.is_set():
                if args.offline:
                    bridge.run_offline(0.1)
                else:
                    bridge.run_live(0.1, stop=stop, status=status)
        final = bridge.supervisor.state
        status(bridge)
        print(f"motionbridge: exit in state {final.value}; overruns {bridge.overruns}; "
              f"faults: {', '.join(bridge.supervisor.faults) or 'none'}", flush=True)
        if final not in (State.PARKED, State.ESTOP, State.OFF, State.PRESSURISING):
            return 1
        return 1 if bridge.supervisor.faults else 0
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        time.sleep(0)
