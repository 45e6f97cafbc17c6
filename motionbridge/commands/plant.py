"""``motionbridge plant``: the simulated valves, cylinders and platform as a CAN node (the valve node)."""

from __future__ import annotations

import sys

from motionbridge.output import emit
from motionbridge.config import load_config
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser(
        "plant", help="run the simulated plant as a CAN valve node (answers commands with sensor frames)",
        description="Run the simulated plant as the valve node on a CAN bus, paced to the wall clock: every tick "
                    "it applies the latest valid valve command, steps the plant and sends a sensor frame; on a lost "
                    "command stream its valves go to the safe state (spool centred). See docs/can.md.")
    p.add_argument("--bus", choices=("virtual", "remote", "socketcan"), default=None,
                   help="bus kind (default: [can] kind, virtual)")
    p.add_argument("--channel", metavar="NAME", default=None,
                   help="virtual: a name; socketcan: an interface (can0); remote: ws://127.0.0.1:PORT/")
    p.add_argument("--duration", type=float, metavar="SECONDS", default=None,
                   help="run this long (default: until Ctrl-C)")
    p.add_argument("--seed", type=int, default=None, help="sensor noise seed (default: [can.node] seed)")
    p.add_argument("--ideal-plant", action="store_true", help="every non-ideal effect of the plant off")
    p.add_argument("--quiet", action="store_true", help="no status line every second")
    p.add_argument("--json", action="store_true", help="print the final summary as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--no-realtime", action="store_true",
                   help="leave the node at normal priority ([node_realtime] ignored)")
    p.set_defaults(func=run)


def _status(node) -> None:
    r = node.readings
    d = node.drops
    print(f"t {node.t_s:8.3f} s  state {node.state.name:<7}  stroke0 {r.stroke_m[0] * 1e3:8.2f} mm  "
          f"supply {r.p_supply_pa / 1e5:5.2f} bar  rx {node.frames_read}  tx {node.frames_sent}  "
          f"dropped {d.dropped}  lost {d.lost}  timeouts {d.timeouts}", file=sys.stderr, flush=True)


def run(args) -> int:
    from motionbridge.io.buses import BusConfig, BusError, open_bus
    from motionbridge.io.plant_node import NodeParams, PlantNode
    from motionbridge.platform.plant import Plant

    cfg = load_config(args.config)
    if args.duration is not None and not (args.duration > 0):
        raise UserError(f"--duration must be positive, got {args.duration!r}")
    params = NodeParams.from_config(cfg)
    seed = params.seed if args.seed is None else args.seed
    if seed < 0:
        raise UserError(f"--seed must be non-negative, got {seed}")
    try:
        bus_cfg = BusConfig.from_config(cfg).with_bus(args.bus, args.channel)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    plant = Plant.from_config(cfg, seed=seed, ideal=args.ideal_plant)
    try:
        bus = open_bus(config=bus_cfg)
    except (BusError, ValueError) as exc:
        raise UserError(str(exc)) from None
    try:
        from motionbridge.config import from_table, section
        from motionbridge.platform.kinematics import park_pose
        from motionbridge.supervisor import SupervisorParams

        sup = from_table(SupervisorParams, section(cfg, "supervisor"), "supervisor")
        # a platform powers up resting in its park position
        node = PlantNode(plant, bus, params, pose=park_pose(plant.geometry, sup.park_clearance_m))
        if not args.quiet:
            print(f"motionbridge plant: valve node on {bus_cfg.kind} {bus_cfg.channel!r}, tick {params.tick_s * 1e3:g} ms"
                  + (f", {args.duration:g} s" if args.duration else ", Ctrl-C to stop"), file=sys.stderr, flush=True)
        wait = None
        if not args.no_realtime:  # the valve node stands in for hardware: real-time, below the motion computer
            from motionbridge.pacing import make_waiter
            from motionbridge.realtime import apply_realtime, settings_from_config

            rt = settings_from_config(cfg, "node_realtime")
            for line in apply_realtime(rt).warnings:
                print(f"motionbridge plant: {line}", file=sys.stderr, flush=True)
            wait = make_waiter(rt.wait, int(rt.sleep_margin_us * 1e3), int(rt.sleep_min_us * 1e3))
        summary = node.run(args.duration, status=None if args.quiet else _status, wait=wait)
    finally:
        bus.shutdown()
    emit(summary.as_dict(), args.json)
    return 0
