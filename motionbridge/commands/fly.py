"""``motionbridge fly --script FILE``: fly a manoeuvre script offline and summarise the flight."""

from __future__ import annotations

from pathlib import Path

from motionbridge.commands._output import emit
from motionbridge.config import load_config
from motionbridge.conventions import RAD_TO_DEG
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("fly", help="fly a manoeuvre script offline (simulated time) and summarise it",
                       description="Fly a manoeuvre script (CSV: t_s and any of pitch, roll, yaw, throttle, "
                                   "flaps, gear) from a trimmed start, as fast as possible, and print a summary.")
    p.add_argument("--script", required=True, metavar="FILE",
                   help="manoeuvre CSV, or the name of a shipped script (e.g. pull_aft)")
    p.add_argument("--start", choices=("runway", "cruise", "approach"), default=None,
                   help="initial condition (default: flightmodel.start, cruise)")
    p.add_argument("--record", metavar="FILE", help="write the pilot input actually flown (replayable CSV)")
    p.add_argument("--duration", type=float, metavar="SECONDS", default=None,
                   help="fly this long (default: to the script's last row, at least 1 s)")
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


def fly(cfg, script: str, start: str | None = None, record: str | None = None,
        duration_s: float | None = None) -> dict:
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
    fm = FlightModel(params)
    start_motion = fm.start(start)
    pilot = script_in.with_defaults(fm.trim_command)
    recorder = InputRecorder(record) if record else None
    source = RecordingInput(pilot, recorder) if recorder else pilot
    t0 = fm.t_s
    duration = duration_s if duration_s is not None else max(1.0, pilot.end_s)
    n = int(round(duration * params.rate_hz))
    nz = [start_motion.load_factor]
    pitch = [start_motion.euler_rad[1]]
    result = {"start": {**_state(start_motion), "throttle": fm.trim_command.throttle,
                        "condition": fm.start_name, "aircraft": params.aircraft, "mass_kg": fm.mass_kg}}
    m = start_motion
    error = None
    try:
        for k in range(n):
            t_rel = (k + 1) / params.rate_hz
            m = fm.step(source.read(t_rel))
            nz.append(m.load_factor)
            pitch.append(m.euler_rad[1])
    except FlightModelError as exc:
        error = {"reason": exc.reason, "message": str(exc), "t_s": None if exc.t_s is None else exc.t_s - t0}
    finally:
        if recorder:
            recorder.close()
    result.update({
        "min_load_factor": min(nz), "max_load_factor": max(nz),
        "max_pitch_deg": max(pitch) * RAD_TO_DEG, "min_pitch_deg": min(pitch) * RAD_TO_DEG,
        "final": {**_state(m), "t_s": m.t_s - t0},
        "ok": error is None,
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
    result = fly(cfg, args.script, args.start, args.record, args.duration)
    emit(result, args.json)
    return 0 if result["ok"] else 1
