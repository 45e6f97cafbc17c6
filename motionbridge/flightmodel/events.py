"""Flight events: the named things a flight-test engineer (and the instructor) wants flagged.

:class:`EventMonitor` watches every frame of the flight model and records, with the time since the
trimmed start:

* ``overspeed`` - indicated airspeed above V_NE;
* ``over_g`` - in flight, the normal load factor at the CG above the positive limit (a lower one with
  the flaps extended) or below the negative limit;
* ``stall`` - in flight, the angle of attack above the model's stall angle for the flap position;
* ``liftoff`` / ``touchdown`` - the wheels leave / touch the ground (with the airspeed / sink rate);
* ``hard_touchdown`` - the wheels touch the ground sinking faster than the landing gear's limit
  descent velocity (CS-23.473(d), :func:`gear_limit_sink_mps`);
* ``gear_up_contact`` / ``structure_contact`` - a contact point other than a wheel (belly, nose, tail,
  a wing tip) touches the ground, with the gear not down (a gear-up landing) or down (a tail or
  wing-tip strike);
* ``engine_failed`` / ``propeller_feathered`` / ``engine_restored`` - the instructor's engine failures;
* ``crash`` - the aircraft strikes the ground beyond what the airframe survives (the flight model
  then stops with :class:`FlightModelError` reason ``"crash"``).

Each event is recorded once at its onset (:class:`FlightEvent`, also handed out in the
:class:`AircraftMotion` of that frame) and its record (:meth:`EventMonitor.log`) keeps the time it
ended and its peak value. The limits are :class:`motionbridge.flightmodel.params.EnvelopeParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, G0_MPS2, KT_TO_MPS, PSF_TO_PA, RAD_TO_DEG

KINDS = ("liftoff", "touchdown", "hard_touchdown", "gear_up_contact", "structure_contact", "overspeed",
         "over_g", "stall", "engine_failed", "propeller_feathered", "engine_restored", "crash")
# the kinds that mean a flight did not do what it was meant to (``fly``'s ``ok``)
NOT_OK_KINDS = ("hard_touchdown", "gear_up_contact", "structure_contact", "crash")

def gear_limit_sink_mps(mass_kg: float, wing_area_m2: float) -> float:
    """CS-23.473(d) (and 14 CFR 23.473(d)): the landing gear's limit descent velocity,
    V = 4.4 (W/S)^(1/4) ft/s with W/S the wing loading in lbf/ft^2, at least 7 and at most 10 ft/s.
    A touchdown faster than that is beyond what the gear is designed for."""
    w_over_s_psf = mass_kg * G0_MPS2 / wing_area_m2 / PSF_TO_PA
    v_fps = min(10.0, max(7.0, 4.4 * w_over_s_psf ** 0.25))
    return v_fps * FT_TO_M


@dataclass(frozen=True)
class FlightEvent:
    """One flight event at its onset: ``kind`` (one of :data:`KINDS`), time since the start, a message
    and the figures that go with it (``data``: edge units in the names, e.g. ``sink_fpm``, ``ias_kt``)."""

    kind: str
    t_s: float
    message: str
    data: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"t_s": self.t_s, "event": self.kind, **self.data, "message": self.message}


class _Episode:
    __slots__ = ("event", "t_end_s", "peak", "sign", "lasting")

    def __init__(self, event: FlightEvent, sign: float = 1.0, peak: float | None = None, lasting: bool = False):
        self.event, self.t_end_s, self.peak, self.sign, self.lasting = event, None, peak, sign, lasting

    def as_dict(self) -> dict:
        d = self.event.as_dict()
        if self.lasting:
            d["t_end_s"] = self.t_end_s
            d["peak"] = self.peak
        return d


class EventMonitor:
    """Watches a flight (:meth:`update` once per frame) and keeps the log of its events."""

    def __init__(self, envelope):
        self.envelope = envelope
        self.limit_sink_mps = 3.0
        self._open: dict[str, _Episode] = {}
        self._log: list[_Episode] = []
        self._new: list[FlightEvent] = []
        self._wheels = None           # wheels touching at the last frame (None before the first)
        self._touching: set[str] = set()
        self.liftoff_s: float | None = None
        self.max_touchdown_sink_mps = 0.0

    # ----------------------------------------------------------------- recording
    def _begin(self, kind: str, t_s: float, message: str, data: dict, sign: float = 1.0,
               peak: float | None = None, lasting: bool = False) -> _Episode:
        ev = FlightEvent(kind, t_s, message, data)
        ep = _Episode(ev, sign, peak, lasting)
        self._log.append(ep)
        self._new.append(ev)
        return ep

    def _state(self, kind: str, active: bool, t_s: float, value: float, make, sign: float = 1.0) -> None:
        """An event that lasts while ``active`` (``make()`` -> (message, data) at its onset)."""
        ep = self._open.get(kind)
        if active:
            if ep is None:
                message, data = make()
                self._open[kind] = self._begin(kind, t_s, message, data, sign, value, lasting=True)
            elif (value - ep.peak) * ep.sign > 0.0:
                ep.peak = value
        elif ep is not None:
            ep.t_end_s = t_s
            del self._open[kind]

    def instant(self, kind: str, t_s: float, message: str, **data) -> FlightEvent:
        """Record an event with no duration (a touchdown, an engine failure, a crash)."""
        return self._begin(kind, t_s, message, data).event

    def take_new(self) -> tuple[FlightEvent, ...]:
        """The events that began since the last call (the flight model hands them to the motion)."""
        new, self._new = tuple(self._new), []
        return new

    def log(self) -> list[dict]:
        """Every event so far, in order of onset; lasting ones (overspeed, over_g, stall) with
        ``t_end_s`` (None while it lasts) and ``peak``."""
        return [ep.as_dict() for ep in self._log]

    @property
    def events(self) -> list[FlightEvent]:
        return [ep.event for ep in self._log]

    @property
    def count(self) -> int:
        return len(self._log)

    @property
    def last(self) -> FlightEvent | None:
        return self._log[-1].event if self._log else None

    # ----------------------------------------------------------------- the checks
    def update(self, m, flap_norm: float, structure_contacts: tuple[str, ...], wheels_touching: bool) -> None:
        """Check one frame (an :class:`AircraftMotion` with ``on_ground`` filled in)."""
        e = self.envelope
        t = m.t_s
        ias_kt = m.ias_mps / KT_TO_MPS
        vne_kt = e.vne_mps / KT_TO_MPS
        self._state("overspeed", m.ias_mps > e.vne_mps, t, ias_kt,
                    lambda: (f"overspeed: {ias_kt:.0f} KIAS above V_NE {vne_kt:.0f} KIAS",
                             {"ias_kt": ias_kt, "limit_kt": vne_kt}))
        airborne = not m.on_ground
        n = m.load_factor
        flaps_out = flap_norm > 0.01
        n_max = e.n_max_flaps if flaps_out else e.n_max
        if airborne and n > n_max:
            self._state("over_g", True, t, n,
                        lambda: (f"over-g: {n:.2f} g above the {n_max:.2f} g limit" + (" (flaps extended)" if flaps_out else ""),
                                 {"load_factor": n, "limit": n_max}))
        elif airborne and n < e.n_min:
            self._state("over_g", True, t, n,
                        lambda: (f"over-g: {n:.2f} g below the {e.n_min:.2f} g limit", {"load_factor": n, "limit": e.n_min}),
                        sign=-1.0)
        else:
            self._state("over_g", False, t, n, None)
        a_stall = e.stall_alpha(flap_norm)
        stalled = self._open.get("stall") is not None
        # 1 deg of hysteresis, so that buffeting about the stall angle is one event
        in_stall = airborne and (m.alpha_rad > a_stall or (stalled and m.alpha_rad > a_stall - math.radians(1.0)))
        alpha_deg = m.alpha_rad * RAD_TO_DEG
        self._state("stall", in_stall, t, alpha_deg,
                    lambda: (f"stall: angle of attack {alpha_deg:.1f} deg above {a_stall * RAD_TO_DEG:.1f} deg "
                             f"at {ias_kt:.0f} KIAS", {"alpha_deg": alpha_deg, "limit_deg": a_stall * RAD_TO_DEG,
                                                      "ias_kt": ias_kt}))
        # the wheels: lift-off, touchdown (and beyond the gear's limit descent velocity)
        if self._wheels is not None and self._wheels and not wheels_touching:
            self.instant("liftoff", t, f"lift-off at {ias_kt:.0f} KIAS", ias_kt=ias_kt)
            if self.liftoff_s is None:
                self.liftoff_s = t
        elif self._wheels is not None and wheels_touching and not self._wheels:
            sink = max(0.0, -m.climb_rate_mps)
            sink_fpm = sink / FPM_TO_MPS
            self.max_touchdown_sink_mps = max(self.max_touchdown_sink_mps, sink)
            self.instant("touchdown", t, f"touchdown at {sink_fpm:.0f} fpm, {ias_kt:.0f} KIAS",
                         sink_fpm=sink_fpm, ias_kt=ias_kt)
            if sink > self.limit_sink_mps:
                limit_fpm = self.limit_sink_mps / FPM_TO_MPS
                self.instant("hard_touchdown", t,
                             f"touchdown at {sink_fpm:.0f} fpm beyond the gear's limit descent velocity "
                             f"{limit_fpm:.0f} fpm (CS-23.473) at t={t:.2f} s", sink_fpm=sink_fpm, limit_fpm=limit_fpm)
        self._wheels = wheels_touching
        # the structure: belly, tail, nose, wing tips (a gear-up landing when the gear is not down)
        for name in structure_contacts:
            if name not in self._touching:
                gear_pos = m.controls.gear_pos
                gear_up = m.command.gear < 1 or gear_pos < 1.0
                sink_fpm = -m.climb_rate_mps / FPM_TO_MPS
                if gear_up:
                    msg = f"{name} touched the ground with the gear not down at t={t:.2f} s"
                else:
                    msg = f"{name} touched the ground at t={t:.2f} s"
                self.instant("gear_up_contact" if gear_up else "structure_contact", t, msg, contact=name,
                             gear_pos=gear_pos, sink_fpm=sink_fpm, ias_kt=ias_kt)
        self._touching = set(structure_contacts)

    def crash_reason(self, m, structure_contacts: tuple[str, ...]) -> str:
        """Why this ground contact is a crash ("" if it is not): beyond the ultimate load factor, or a
        structure striking the ground faster than the gear's limit descent velocity."""
        if not m.on_ground:
            return ""
        e = self.envelope
        n = abs(m.load_factor)
        if n > e.crash_load_factor:
            return f"{n:.1f} g at the centre of gravity on ground contact (ultimate {e.crash_load_factor:.1f} g)"
        sink = -m.climb_rate_mps
        if structure_contacts and sink > self.limit_sink_mps:
            f = m.f_pilot_B_mps2
            return (f"{', '.join(structure_contacts)} struck the ground at {sink / FPM_TO_MPS:.0f} fpm "
                    f"(|f| {math.sqrt(float(f @ f)):.0f} m/s^2 at the pilot)")
        return ""
