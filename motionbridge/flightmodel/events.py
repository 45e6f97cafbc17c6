"""Flight events: the named things a flight-test engineer (and the instructor) wants flagged.

:class:`EventMonitor` watches every frame of the flight model and records, with the time since the
trimmed start:

* ``overspeed`` - indicated airspeed above V_NE;
* ``over_g`` - in flight, the normal load factor at the CG above the positive limit (a lower one with
  the flaps extended) or below the negative limit;
* ``stall`` - in flight, the angle of attack above the model's stall angle for the flap position;
* ``ground_contact`` - a contact point other than a wheel (belly, nose, tail, a wing tip) touches the
  ground: a gear-up landing, a tail strike, a wing-tip strike;
* ``hard_landing`` - the wheels touch the ground sinking faster than the landing gear's design limit
  descent velocity;
* ``engine_failed`` / ``propeller_feathered`` / ``engine_restored`` - the instructor's engine failures;
* ``crash`` - the aircraft strikes the ground beyond what the airframe survives (the flight model
  then stops with :class:`FlightModelError` reason ``"crash"``).

Each event is recorded once at its onset (:class:`FlightEvent`, also handed out in the
:class:`AircraftMotion` of that frame) and its record (:meth:`EventMonitor.log`) keeps the time it
ended and its peak value. The limits are :class:`motionbridge.flightmodel.params.EnvelopeParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from motionbridge.conventions import FPM_TO_MPS, KT_TO_MPS, RAD_TO_DEG

KINDS = ("overspeed", "over_g", "stall", "ground_contact", "hard_landing", "engine_failed",
         "propeller_feathered", "engine_restored", "crash")


@dataclass(frozen=True)
class FlightEvent:
    """One flight event at its onset: ``kind`` (one of :data:`KINDS`), time since the start, the value
    that crossed the limit and the limit (in ``unit``, an edge unit: kt, g, deg, fpm), a message."""

    kind: str
    t_s: float
    value: float
    limit: float
    unit: str
    message: str

    def as_dict(self) -> dict:
        return {"kind": self.kind, "t_s": self.t_s, "value": self.value, "limit": self.limit,
                "unit": self.unit, "message": self.message}


class _Episode:
    __slots__ = ("event", "t_end_s", "peak", "sign")

    def __init__(self, event: FlightEvent, sign: float = 1.0):
        self.event, self.t_end_s, self.peak, self.sign = event, None, event.value, sign

    def as_dict(self) -> dict:
        return {**self.event.as_dict(), "t_end_s": self.t_end_s, "peak": self.peak}


class EventMonitor:
    """Watches a flight (:meth:`update` once per frame) and keeps the log of its events."""

    def __init__(self, envelope):
        self.envelope = envelope
        self._open: dict[str, _Episode] = {}
        self._log: list[_Episode] = []
        self._airborne_since_contact = False
        self._new: list[FlightEvent] = []

    # ----------------------------------------------------------------- recording
    def _begin(self, kind: str, t_s: float, value: float, limit: float, unit: str, message: str,
               sign: float = 1.0) -> FlightEvent:
        ev = FlightEvent(kind, t_s, value, limit, unit, message)
        ep = _Episode(ev, sign)
        self._log.append(ep)
        self._new.append(ev)
        return ep

    def _state(self, kind: str, active: bool, t_s: float, value: float, limit: float, unit: str,
               message: str, sign: float = 1.0) -> None:
        """An event that lasts while ``active``: begin, track the peak, end."""
        ep = self._open.get(kind)
        if active:
            if ep is None:
                self._open[kind] = self._begin(kind, t_s, value, limit, unit, message, sign)
            elif (value - ep.peak) * ep.sign > 0.0:
                ep.peak = value
        elif ep is not None:
            ep.t_end_s = t_s
            del self._open[kind]

    def instant(self, kind: str, t_s: float, value: float, limit: float, unit: str, message: str) -> FlightEvent:
        """Record an event with no duration (an engine failure, a touchdown, a crash)."""
        ep = self._begin(kind, t_s, value, limit, unit, message)
        ep.t_end_s = t_s
        return ep.event

    def take_new(self) -> tuple[FlightEvent, ...]:
        """The events that began since the last call (the flight model hands them to the motion)."""
        new, self._new = tuple(self._new), []
        return new

    def log(self) -> list[dict]:
        """Every event so far, in order of onset, with ``t_end_s`` (None while it lasts) and ``peak``."""
        return [ep.as_dict() for ep in self._log]

    @property
    def events(self) -> list[FlightEvent]:
        return [ep.event for ep in self._log]

    # ----------------------------------------------------------------- the checks
    def update(self, m, flap_norm: float, structure_contacts: tuple[str, ...], wheels_touching: bool) -> None:
        """Check one frame (an :class:`AircraftMotion` with ``on_ground`` filled in)."""
        e = self.envelope
        t = m.t_s
        ias_kt = m.ias_mps / KT_TO_MPS
        vne_kt = e.vne_mps / KT_TO_MPS
        self._state("overspeed", m.ias_mps > e.vne_mps, t, ias_kt, vne_kt, "kt",
                    f"overspeed: {ias_kt:.0f} KIAS above V_NE {vne_kt:.0f} KIAS")
        airborne = not m.on_ground
        n = m.load_factor
        n_max = e.n_max if flap_norm <= 0.01 else e.n_max_flaps
        if airborne and n > n_max:
            self._state("over_g", True, t, n, n_max, "g",
                        f"over-g: {n:.2f} g above the {n_max:.2f} g limit"
                        + (" (flaps extended)" if flap_norm > 0.01 else ""))
        elif airborne and n < e.n_min:
            self._state("over_g", True, t, n, e.n_min, "g", f"over-g: {n:.2f} g below the {e.n_min:.2f} g limit",
                        sign=-1.0)
        else:
            self._state("over_g", False, t, n, n_max, "g", "")
        a_stall = e.stall_alpha(flap_norm)
        stalled = self._open.get("stall") is not None
        # hysteresis of 1 deg so that buffeting around the angle gives one event
        in_stall = airborne and (m.alpha_rad > a_stall or (stalled and m.alpha_rad > a_stall - math.radians(1.0)))
        self._state("stall", in_stall, t, m.alpha_rad * RAD_TO_DEG, a_stall * RAD_TO_DEG, "deg",
                    f"stall: angle of attack {m.alpha_rad * RAD_TO_DEG:.1f} deg above "
                    f"{a_stall * RAD_TO_DEG:.1f} deg")
        sink_fpm = -m.climb_rate_mps / FPM_TO_MPS
        self._state("ground_contact", bool(structure_contacts), t, sink_fpm, 0.0, "fpm",
                    f"ground contact other than the wheels: {', '.join(structure_contacts)} "
                    f"at {sink_fpm:.0f} fpm sink, {ias_kt:.0f} KIAS")
        if wheels_touching and self._airborne_since_contact:
            limit_fpm = e.limit_sink_mps / FPM_TO_MPS
            if -m.climb_rate_mps > e.limit_sink_mps:
                self.instant("hard_landing", t, sink_fpm, limit_fpm, "fpm",
                             f"hard landing: touchdown at {sink_fpm:.0f} fpm, above the gear's limit "
                             f"descent velocity {limit_fpm:.0f} fpm")
        if m.on_ground:
            self._airborne_since_contact = False
        elif m.height_agl_m > e.airborne_height_m:
            self._airborne_since_contact = True

    def crash_reason(self, m, structure_contacts: tuple[str, ...]) -> str:
        """Why this ground contact is a crash ("" if it is not): beyond the ultimate load factor, or a
        structure striking the ground faster than the gear's limit descent velocity."""
        if not m.on_ground:
            return ""
        e = self.envelope
        f = m.f_pilot_B_mps2
        n = abs(m.load_factor)
        if n > e.crash_load_factor:
            return f"{n:.1f} g at the centre of gravity on ground contact (ultimate {e.crash_load_factor:.1f} g)"
        sink = -m.climb_rate_mps
        if structure_contacts and sink > e.limit_sink_mps:
            return (f"{', '.join(structure_contacts)} struck the ground at {sink / FPM_TO_MPS:.0f} fpm "
                    f"(|f| {math.sqrt(float(f @ f)):.0f} m/s^2 at the pilot)")
        return ""
