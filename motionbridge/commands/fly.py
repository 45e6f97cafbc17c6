"""``motionbridge fly --script FILE``: fly a manoeuvre script offline and summarise the flight."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from motionbridge.commands._output import emit
from motionbridge.config import load_config
from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, G0_MPS2, KT_TO_MPS, PSF_TO_PA, RAD_TO_DEG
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


# CS-23.473(d) (and FAR 23.473(d)): the landing gear's limit descent velocity, V = 4.4 (W/S)^(1/4) ft/s
# with W/S the wing loading in lbf/ft^2, at least 7 and at most 10 ft/s. A touchdown faster than
# that is beyond what the gear is designed for.
def gear_limit_sink_mps(mass_kg: float, wing_area_m2: float) -> float:
    w_over_s_psf = mass_kg * G0_MPS2 / wing_area_m2 / PSF_TO_PA
    v_fps = min(10.0, max(7.0, 4.4 * w_over_s_psf ** 0.25))
    return v_fps * FT_TO_M


def contact_names(aircraft_xml: Path) -> list[str]:
    """The aircraft's ground contacts in JSBSim's order: ``(name, type)``; JSBSim numbers the BOGEY units
    ``gear/unit[i]`` and the STRUCTURE ones ``contact/unit[i]``, in one sequence."""
    root = ET.parse(aircraft_xml).getroot()
    return [(c.get("name") or f"unit {i}", (c.get("type") or "").upper())
            for i, c in enumerate(root.iter("contact"))]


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


class GroundContacts:
    """Watches the wheels and the structure's contact points frame by frame and names what happened:
    lift-off, touchdown (with its sink rate), a touchdown beyond the gear's limit descent velocity, and
    any contact of the structure (belly, tail, wing tips, nose) with the ground, which with the gear up is
    a gear-up landing. Times are script time (from the script's start)."""

    def __init__(self, fdm, contacts: list[tuple[str, str]], limit_sink_mps: float):
        self.fdm = fdm
        self.limit_sink_mps = limit_sink_mps
        self.wheels = [(n, f"gear/unit[{i}]/WOW") for i, (n, kind) in enumerate(contacts) if kind == "BOGEY"]
        self.structure = [(n, f"contact/unit[{i}]/WOW") for i, (n, kind) in enumerate(contacts) if kind != "BOGEY"]
        self.events: list[dict] = []
        self.on_wheels = self._wheels_down()
        self.touching: set[str] = set()
        self.liftoff_s: float | None = None
        self.max_sink_mps = 0.0

    def _wheels_down(self) -> bool:
        return any(self.fdm[prop] > 0.5 for _, prop in self.wheels)

    def update(self, t_s: float, m) -> None:
        down = self._wheels_down()
        if self.on_wheels and not down:
            self.events.append({"t_s": t_s, "event": "liftoff", "ias_kt": m.ias_mps / KT_TO_MPS})
            if self.liftoff_s is None:
                self.liftoff_s = t_s
        elif down and not self.on_wheels:
            sink = max(0.0, -m.climb_rate_mps)
            self.max_sink_mps = max(self.max_sink_mps, sink)
            self.events.append({"t_s": t_s, "event": "touchdown", "sink_fpm": sink / FPM_TO_MPS})
            if sink > self.limit_sink_mps:
                self.events.append({"t_s": t_s, "event": "hard_touchdown", "sink_fpm": sink / FPM_TO_MPS,
                                    "limit_fpm": self.limit_sink_mps / FPM_TO_MPS})
        self.on_wheels = down
        for name, prop in self.structure:
            if self.fdm[prop] > 0.5:
                if name not in self.touching:
                    gear_up = m.command.gear < 1 or m.controls.gear_pos < 1.0
                    self.events.append({"t_s": t_s, "event": "gear_up_contact" if gear_up else "structure_contact",
                                        "contact": name, "gear_pos": m.controls.gear_pos})
                    self.touching.add(name)
            else:
                self.touching.discard(name)

    def failures(self) -> list[str]:
        """One reason per event that makes a flight not ok."""
        out = []
        for e in self.events:
            if e["event"] == "hard_touchdown":
                out.append(f"touchdown at {e['sink_fpm']:.0f} fpm beyond the gear's limit descent velocity "
                           f"{e['limit_fpm']:.0f} fpm (CS-23.473) at t={e['t_s']:.2f} s")
            elif e["event"] == "gear_up_contact":
                out.append(f"{e['contact']} touched the ground with the gear not down at t={e['t_s']:.2f} s")
            elif e["event"] == "structure_contact":
                out.append(f"{e['contact']} touched the ground at t={e['t_s']:.2f} s")
        return out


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
    expect = script_expectations(path)
    contacts = GroundContacts(fm.fdm, contact_names(fm.location.aircraft_dir / params.aircraft / f"{params.aircraft}.xml"),
                              gear_limit_sink_mps(fm.mass_kg, fm.fdm["metrics/Sw-sqft"] * FT_TO_M**2))
    try:
        for k in range(n):
            t_rel = (k + 1) / params.rate_hz
            m = fm.step(source.read(t_rel))
            nz.append(m.load_factor)
            pitch.append(m.euler_rad[1])
            contacts.update(t_rel, m)
    except FlightModelError as exc:
        error = {"reason": exc.reason, "message": str(exc), "t_s": None if exc.t_s is None else exc.t_s - t0}
    finally:
        if recorder:
            recorder.close()
    failures = contacts.failures()
    if error:
        failures.insert(0, f"flight model error: {error['message']}")
    climb_ft = (m.altitude_m - start_motion.altitude_m) / FT_TO_M
    if "liftoff_by_s" in expect and (contacts.liftoff_s is None or contacts.liftoff_s > expect["liftoff_by_s"]):
        when = "never" if contacts.liftoff_s is None else f"only at t={contacts.liftoff_s:.2f} s"
        failures.append(f"the script expects lift-off by t={expect['liftoff_by_s']:g} s; it lifted off {when}")
    if "climb_ft" in expect and climb_ft < expect["climb_ft"]:
        failures.append(f"the script expects a climb of at least {expect['climb_ft']:g} ft; it climbed {climb_ft:.0f} ft")
    result.update({
        "min_load_factor": min(nz), "max_load_factor": max(nz),
        "max_pitch_deg": max(pitch) * RAD_TO_DEG, "min_pitch_deg": min(pitch) * RAD_TO_DEG,
        "final": {**_state(m), "t_s": m.t_s - t0, "on_wheels": contacts.on_wheels},
        "climb_ft": climb_ft, "liftoff_t_s": contacts.liftoff_s,
        "max_touchdown_sink_fpm": contacts.max_sink_mps / FPM_TO_MPS,
        "gear_limit_sink_fpm": contacts.limit_sink_mps / FPM_TO_MPS,
        "events": contacts.events, "expect": expect,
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
    result = fly(cfg, args.script, args.start, args.record, args.duration)
    emit(result, args.json)
    return 0 if result["ok"] else 1
