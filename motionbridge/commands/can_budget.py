"""``motionbridge can-budget``: the CAN bus load at the control rate, computed from the DBC."""

from __future__ import annotations

from pathlib import Path

from motionbridge.output import emit, table
from motionbridge.config import load_config
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser(
        "can-budget", help="CAN bus load per control tick from the DBC (fails over the limit)",
        description="Frames per tick, worst-case bits per frame (bit stuffing at its worst, CAN FD arbitration "
                    "and data phases) and the load of each bus at the control rate, from the message set's DBC. "
                    "Exits 1 if a bus is over [can] max_load_percent (70 %).")
    p.add_argument("--dbc", metavar="FILE", help="another DBC file (default: the shipped message set)")
    p.add_argument("--tick-s", type=float, default=1e-3, metavar="S", help="control tick (default 0.001 s = 1 kHz)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.set_defaults(func=run)


def budget_data(budget) -> dict:
    return {
        "tick_s": budget.tick_s,
        "ok": budget.ok,
        "buses": [{
            "bus": b.bus, "bitrate": b.bitrate, "data_bitrate": b.data_bitrate,
            "frames_per_tick": round(b.frames_per_tick, 3), "busy_us_per_tick": round(b.busy_us_per_tick, 2),
            "load_percent": round(b.load_percent, 2), "limit_percent": b.limit_percent, "ok": b.ok,
            "messages": [m.as_dict() for m in b.messages],
        } for b in budget.buses],
        "alternatives": [{
            "layout": a.name, "frames_per_tick": a.frames_per_tick, "busy_us_per_tick": round(a.busy_us_per_tick, 1),
            "load_percent": round(a.load_percent, 1), "fits": a.fits, "note": a.note,
        } for a in budget.alternatives],
    }


def budget_text(budget) -> str:
    lines = []
    for b in budget.buses:
        lines.append(f"bus {b.bus}: CAN FD {b.bitrate / 1e6:g} Mbit/s arbitration, {b.data_bitrate / 1e6:g} Mbit/s data, "
                     f"tick {budget.tick_s * 1e3:g} ms")
        rows = [m.as_dict() for m in b.messages]
        lines.append(table(rows, ["message", "id", "bytes", "format", "per_tick", "event", "nominal_bits",
                                  "data_bits", "frame_us", "us_per_tick"]))
        verdict = "OK" if b.ok else "OVER THE LIMIT"
        lines.append(f"frames per tick {b.frames_per_tick:.2f}, busy {b.busy_us_per_tick:.1f} us per tick, "
                     f"load {b.load_percent:.1f} % (limit {b.limit_percent:g} %): {verdict}")
        lines.append("")
    lines.append("for comparison, classic CAN at 1 Mbit/s (not used):")
    for a in budget.alternatives:
        lines.append(f"  {a.name}: {a.frames_per_tick} frames per tick, {a.busy_us_per_tick:.0f} us, "
                     f"{a.load_percent:.0f} % ({'fits' if a.fits else 'does not fit'})")
    lines.append("event frames (e-stop) are counted in every tick; bits are worst-case stuffed.")
    return "\n".join(lines)


def run(args) -> int:
    from motionbridge.io.budget import bus_budget
    from motionbridge.io.buses import BusConfig
    from motionbridge.io.messages import load_message_set

    cfg = BusConfig.from_config(load_config(args.config))
    if args.dbc is not None and not Path(args.dbc).is_file():
        raise UserError(f"--dbc {args.dbc!r}: no such file")
    if not (args.tick_s > 0):
        raise UserError(f"--tick-s must be positive, got {args.tick_s!r}")
    try:
        ms = load_message_set(args.dbc)
        budget = bus_budget(ms, cfg, args.tick_s)
    except UserError:
        raise
    except Exception as exc:  # cantools parse errors and layout checks: one line for the user
        raise UserError(f"DBC {args.dbc or 'shipped'}: {exc}") from None
    emit(budget_data(budget), args.json, budget_text(budget))
    return 0 if budget.ok else 1
