"""``motionbridge fly --script FILE``: fly a manoeuvre script offline and summarise the flight."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from motionbridge.output import emit
from motionbridge.config import load_config
from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, RAD_TO_DEG
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("fly", help="fly a manoeuvre script offline (simulated time) and summarise it",
                       description="Fly a manoeuvre script (CSV: t_s and any of pitch, roll, yaw, throttle, "
                                   "throttle_left, throttle_right, flaps, gear, fail_left, fail_right) from a "
                                   "trimmed start, as fast as possible, and print a summary.")
    p.add_argument("--script", required=True, metavar="FILE",
                   help="manoeuvre CSV, or the name of a shipped script (e.g. pull_aft)")
    p.add_argument("--start", choices=("runway", "cruise", "approach"), default=None,
                   help="initial condition (default: flightmodel.start, cruise)")
    p.add_argument("--record", metavar="FILE", help="write the pilot input actually flown (replayable CSV)")
    p.add_argument("--duration", type=float, metavar="SECONDS", default=None,
                   help="fly this long (default: to the script's last row, at least 1 s)")
    p.add_argument("--fgnet-out", metavar="HOST:PORT",
                   help="JSBSim's own FGNetFDM output (an output directive of type FLIGHTGEAR, UDP, 60 Hz) to this "
                        "address: a source for 'motionbridge run --source fgnet'")
    p.add_argument("--realtime", action="store_true", help="fly at the wall clock's pace (with --fgnet-out: live)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.set_defaults(func=run)


def shipped_script(name: str) -> Path | None:
    from importlib import resources

    folder = resources.files("motionbridge") / "scripts"
    for cand in (name, f"{name}.csv"):
        entry = folder / cand
        if entry.is_file():
            return Path(str(entry))
    return None


def _state(m) -> dict:
    s = m.summary()
    return {k: float(s[k]) for k in ("airspeed_kias", "altitude_ft", "pitch_deg", "roll_deg")}


# the gear's limit descent velocity (CS-23.473(d)) lives with the flight events
from motionbridge.flightmodel.events import NOT_OK_KINDS, gear_limit_sink_mps  # noqa: E402,F401


def script_expectations(path: Path) -> dict:
    """What a script is for, from its ``# expect: key=value ...`` comment line: ``liftoff_by_s`` (the
    wheels leave the ground by then, script time) and ``climb_ft`` (the final altitude at least this much
    above the start). A script without the line expects only a flight without error or bad contact."""
    allowed = {"liftoff_by_s", "climb_ft"}
    out: dict = {}
    for line in path.read_text().splitlines():
        text = line.strip()
        if not text.startswith("#"):
            continue
        body = text.lstrip("#").strip()
        if not body.lower().startswith("expect:"):
            continue
        for item in body[len("expect:"):].split():
            key, _, value = item.partition("=")
            if key not in allowed:
                raise UserError(f"script {path.name}: unknown expectation {key!r} (known: {', '.join(sorted(allowed))})")
            try:
                out[key] = float(value)
            except ValueError:
                raise UserError(f"script {path.name}: expectation {key} needs a number, got {value!r}") from None
    return out


def fly(cfg, script: str, start: str | None = None, record: str | None = None,
        duration_s: float | None = None, fgnet_out: str | None = None, realtime: bool = False) -> dict:
    """Fly ``script`` and return the summary dict (see docs/flightmodel.md)."""
    from motionbridge.flightmodel import (FlightModel, FlightModelError, InputRecorder, RecordingInput,
                                          ScriptedInput, flightmodel_params)

    params = flightmodel_params(cfg)
    path = Path(script)
    if not path.is_file():
        found = shipped_script(script)
        if found is None:
            raise UserError(f"script {script!r}: no such file (and no shipped script of that name)")
        path = found
    script_in = ScriptedInput.from_csv(path, defaults=_placeholder())
    if duration_s is not None and not (duration_s > 0):
        raise UserError(f"--duration must be positive, got {duration_s!r}")
    directive = None
    if fgnet_out:  # JSBSim's own C++ encoder (FGOutputFG), not ours: docs/fgnet.md
        import tempfile

        from motionbridge.io.fgnet import parse_address

        host, port = parse_address(fgnet_out, 5500)
        directive = Path(tempfile.mkdtemp(prefix="motionbridge-fgout-")) / "fgout.xml"
        directive.write_text('<?xml version="1.0"?>\n'
                             f'<output name="{host}" type="FLIGHTGEAR" port="{port}" protocol="UDP" rate="60"/>\n')
    fm = FlightModel(params, output_directive=directive)
    if directive is not None:
        fm.fdm.disable_output()  # no packets while it trims
    start_motion = fm.start(start)
    if directive is not None:
        fm.fdm.enable_output()
    pilot = script_in.with_defaults(fm.trim_command)
    recorder = InputRecorder(record) if record else None
    source = RecordingInput(pilot, recorder) if recorder else pilot
    duration = duration_s if duration_s is not None else max(1.0, pilot.end_s)
    n = int(round(duration * params.rate_hz))
    nz = [start_motion.load_factor]
    pitch = [start_motion.euler_rad[1]]
    result = {"start": {**_state(start_motion), "throttle": fm.trim_command.throttle,
                        "condition": fm.start_name, "aircraft": params.aircraft, "mass_kg": fm.mass_kg}}
    m = start_motion
    error = None
    expect = script_expectations(path)
    f_lo = start_motion.f_pilot_B_mps2.copy()
    f_hi = start_motion.f_pilot_B_mps2.copy()
    t_wall0 = time.perf_counter()
    try:
        for k in range(n):
            t_rel = (k + 1) / params.rate_hz
            if realtime:
                ahead = t_wall0 + t_rel - time.perf_counter()
                if ahead > 0:
                    time.sleep(ahead)
            m = fm.step(source.read(t_rel))
            nz.append(m.load_factor)
            pitch.append(m.euler_rad[1])
            f = m.f_pilot_B_mps2
            np.minimum(f_lo, f, out=f_lo)
            np.maximum(f_hi, f, out=f_hi)
    except FlightModelError as exc:
        error = {"reason": exc.reason, "message": str(exc), "t_s": exc.t_s}
    finally:
        if recorder:
            recorder.close()
    # the flight events (times from the script's start): ground contacts, limits, engine failures
    events = fm.event_log()
    failures = [e["message"] for e in events if e["event"] in NOT_OK_KINDS and e["event"] != "crash"]
    if error:
        failures.insert(0, f"flight model error: {error['message']}")
    climb_ft = (m.altitude_m - start_motion.altitude_m) / FT_TO_M
    liftoff_s = fm.monitor.liftoff_s
    if "liftoff_by_s" in expect and (liftoff_s is None or liftoff_s > expect["liftoff_by_s"]):
        when = "never" if liftoff_s is None else f"only at t={liftoff_s:.2f} s"
        failures.append(f"the script expects lift-off by t={expect['liftoff_by_s']:g} s; it lifted off {when}")
    if "climb_ft" in expect and climb_ft < expect["climb_ft"]:
        failures.append(f"the script expects a climb of at least {expect['climb_ft']:g} ft; it climbed {climb_ft:.0f} ft")
    result.update({
        "min_load_factor": min(nz), "max_load_factor": max(nz), "peak_load_factor": max(nz, key=lambda v: abs(v - 1.0)),
        "f_pilot_min_mps2": f_lo.tolist(), "f_pilot_max_mps2": f_hi.tolist(),
        "max_pitch_deg": max(pitch) * RAD_TO_DEG, "min_pitch_deg": min(pitch) * RAD_TO_DEG,
        "final": {**_state(m), "t_s": m.t_s, "on_ground": bool(m.on_ground), "on_wheels": bool(m.on_wheels)},
        "climb_ft": climb_ft, "liftoff_t_s": liftoff_s,
        "max_touchdown_sink_fpm": fm.monitor.max_touchdown_sink_mps / FPM_TO_MPS,
        "gear_limit_sink_fpm": fm.monitor.limit_sink_mps / FPM_TO_MPS,
        "events": events, "expect": expect,
        "ok": not failures, "failures": failures,
        "steps": len(nz) - 1, "rate_hz": params.rate_hz, "script": str(path),
    })
    if error:
        result["error"] = error
    if record:
        result["recorded"] = str(record)
    return result


def _placeholder():
    from motionbridge.flightmodel import PilotCommand

    return PilotCommand()


def run(args) -> int:
    cfg = load_config(args.config)
    result = fly(cfg, args.script, args.start, args.record, args.duration, args.fgnet_out, args.realtime)
    emit(result, args.json)
    return 0 if result["ok"] else 1
