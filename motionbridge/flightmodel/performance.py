"""Performance checks of a flight model against published figures (stall, cruise, climb).

Each function flies the model offline (simulated time) and returns a named result; the DA42 tests
compare them with the figures cited in ``aircraft/DA42/README.md``.

* :func:`stall_speed` - the FAR 23.201-style stall: trimmed at about 1.4 Vs, power idle, the stick
  is used to hold altitude while the speed bleeds off; the stall speed is the lowest calibrated
  airspeed reached before the aircraft can no longer hold altitude (it sinks more than 15 m).
* :func:`level_speed_at_power` - steady level flight speed at a fixed power lever (root search on
  the trim speed until the trimmed lever equals the given one).
* :func:`climb_rate_at_power` - steady climb rate at a fixed power lever and airspeed (root search
  on the flight path until the trimmed lever equals the given one); the altitude is held during the
  trim, so the figure is for the density of the given altitude.
"""

from __future__ import annotations

import math

import numpy as np
from dataclasses import dataclass, replace

from motionbridge.conventions import FT_TO_M, G0_MPS2
from motionbridge.flightmodel.errors import TrimError
from motionbridge.flightmodel.model import FlightModel
from motionbridge.flightmodel.params import AirStart, FlightModelParams
from motionbridge.flightmodel.pilot_input import PilotCommand


@dataclass(frozen=True)
class StallResult:
    stall_ias_mps: float
    mass_kg: float
    flaps: int
    alpha_at_stall_rad: float


@dataclass(frozen=True)
class LevelSpeedResult:
    ias_mps: float
    tas_mps: float
    throttle: float
    altitude_m: float
    mass_kg: float


@dataclass(frozen=True)
class ClimbResult:
    climb_rate_mps: float
    ias_mps: float
    throttle: float
    altitude_m: float
    mass_kg: float


def _model(params: FlightModelParams, payload_kg, fuel_kg, start: AirStart, name: str = "cruise") -> FlightModel:
    p = replace(params, payload_kg=tuple(payload_kg), fuel_kg=tuple(fuel_kg), **{name: start})
    return FlightModel(p)


def trim_throttle(params: FlightModelParams, start: AirStart, payload_kg=(), fuel_kg=()) -> tuple[float, FlightModel]:
    fm = _model(params, payload_kg, fuel_kg, start)
    fm.start("cruise")
    return fm.trim_command.throttle, fm


def _solve(f, lo: float, hi: float, target: float, xtol: float):
    """x in [lo, hi] where the trimmed power lever f(x) equals ``target`` (Brent's method).

    A trim that fails because it needs more than full power counts as lever 1.5, one that needs less
    than idle as -0.5, so the search brackets the root even where the model cannot trim.
    """
    from scipy.optimize import brentq

    def g(x):
        try:
            return f(x) - target
        except TrimError as exc:
            if "at full" in str(exc):
                return 1.5 - target
            if "at idle" in str(exc):
                return -0.5 - target
            raise

    return brentq(g, lo, hi, xtol=xtol)


def level_speed_at_power(params: FlightModelParams, altitude_m: float, throttle: float,
                         payload_kg=(), fuel_kg=(), ias_range_mps=(55.0, 100.0)) -> LevelSpeedResult:
    """Level-flight speed on the fast side of the power curve at lever ``throttle`` (< 1)."""
    models = {}

    def thr(ias):
        t, fm = trim_throttle(params, AirStart(altitude_m=altitude_m, ias_mps=ias), payload_kg, fuel_kg)
        models[ias] = fm
        return t

    ias = _solve(thr, ias_range_mps[0], ias_range_mps[1], throttle, xtol=0.01)
    fm = models.get(ias) or trim_throttle(params, AirStart(altitude_m=altitude_m, ias_mps=ias), payload_kg, fuel_kg)[1]
    m = fm.last
    return LevelSpeedResult(ias_mps=m.ias_mps, tas_mps=m.tas_mps, throttle=fm.trim_command.throttle,
                            altitude_m=m.altitude_m, mass_kg=fm.mass_kg)


def climb_rate_at_power(params: FlightModelParams, altitude_m: float, ias_mps: float, throttle: float,
                        payload_kg=(), fuel_kg=(), gamma_range_rad=(0.0, 0.25),
                        terrain_elevation_m: float | None = None) -> ClimbResult:
    """Steady climb rate at airspeed ``ias_mps`` and lever ``throttle`` (< 1), altitude held."""
    models = {}
    terrain = min(0.0, altitude_m - 300.0) if terrain_elevation_m is None else terrain_elevation_m

    def thr(gamma):
        t, fm = trim_throttle(params, AirStart(altitude_m=altitude_m, ias_mps=ias_mps, gamma_rad=gamma,
                                               terrain_elevation_m=terrain), payload_kg, fuel_kg)
        models[gamma] = fm
        return t

    gamma = _solve(thr, gamma_range_rad[0], gamma_range_rad[1], throttle, xtol=1e-4)
    fm = models.get(gamma) or trim_throttle(params, AirStart(altitude_m=altitude_m, ias_mps=ias_mps, gamma_rad=gamma,
                                                             terrain_elevation_m=terrain), payload_kg, fuel_kg)[1]
    m = fm.last
    return ClimbResult(climb_rate_mps=m.climb_rate_mps, ias_mps=m.ias_mps, throttle=fm.trim_command.throttle,
                       altitude_m=m.altitude_m, mass_kg=fm.mass_kg)


def stall_speed(params: FlightModelParams, flaps: int, payload_kg=(), fuel_kg=(), gear: int | None = None,
                entry_ias_mps: float = 45.0, altitude_m: float = 1524.0, max_time_s: float = 90.0) -> StallResult:
    gear = (1 if flaps == 2 else 0) if gear is None else gear
    fm = _model(params, payload_kg, fuel_kg, AirStart(altitude_m=altitude_m, ias_mps=entry_ias_mps,
                                                       flaps=flaps, gear=gear))
    m = fm.start("cruise")
    h0 = m.altitude_m
    trim = fm.trim_command
    pitch_i = 0.0
    v_min, alpha_at = m.ias_mps, m.alpha_rad
    dt = fm.params.dt_s
    for _ in range(int(max_time_s / dt)):
        # altitude hold with the stick (pitch +1 = aft): PI on altitude, damping on climb rate and q
        e = h0 - m.altitude_m
        pitch_i = min(1.0, max(-1.0, pitch_i + 0.004 * e * dt))
        pitch = min(1.0, max(-1.0, pitch_i + 0.02 * e - 0.05 * m.climb_rate_mps - 0.5 * m.omega_B_radps[1]))
        m = fm.step(PilotCommand(pitch=pitch, throttle=0.0, flaps=flaps, gear=gear,
                                 roll=min(1.0, max(-1.0, -1.0 * m.euler_rad[0] - 0.3 * m.omega_B_radps[0]))))
        if m.ias_mps < v_min:
            v_min, alpha_at = m.ias_mps, m.alpha_rad
        if h0 - m.altitude_m > 15.0:
            break
    else:
        raise RuntimeError("stall not reached: the aircraft held altitude for the whole run")
    return StallResult(stall_ias_mps=v_min, mass_kg=fm.mass_kg, flaps=flaps, alpha_at_stall_rad=alpha_at)


@dataclass(frozen=True)
class TouchdownResult:
    sink_rate_mps: float          # descent rate when the first wheel touched
    ias_mps: float                # airspeed then
    peak_load_factor: float       # normal load factor at the CG, peak during the first 3 s on the wheels
    peak_f_pilot_mps2: float      # largest |specific force| at the pilot then
    peak_f_pilot_z_mps2: float    # most negative body-z specific force at the pilot (upward push)
    mass_kg: float
    events: tuple = ()            # the flight events of the run (kinds)
    bounced: bool = False         # every wheel off the ground again after the first contact
    max_compression_m: tuple = () # largest compression of each gear leg (JSBSim's order) in the 3 s
    max_f_pilot_z_step_mps2: float = 0.0  # largest change of body-z f at the pilot from one frame to the next

    @property
    def peak_load_factor_pilot(self) -> float:
        """Peak normal load factor at the pilot's seat (-f_z / g0)."""
        return -self.peak_f_pilot_z_mps2 / G0_MPS2


def touchdown(params: FlightModelParams, sink_rate_mps: float, ias_mps: float = 31.0, flaps: int = 2,
              payload_kg=(), fuel_kg=(), height_m: float = 31.0, max_time_s: float = 90.0,
              sink_tolerance_mps: float | None = 0.02, attempts: int = 4) -> TouchdownResult:
    """A touchdown at a stated sink rate, flown as a test pilot flies it.

    Trimmed on the glide that gives ``sink_rate_mps`` at ``ias_mps`` (flaps, gear down) ``height_m``
    above the runway, the stick holds that sink rate (PI on the climb rate, damping on q: it cancels
    the ground effect's flare) and the power lever holds the airspeed, down to the first wheel
    contact; from then the power is at idle and the stick holds the touchdown attitude (the back
    pressure that keeps the nose wheel off). The peaks are taken over 3 s on the wheels (the impact
    and the rebound).

    The ground effect still eases the sink rate in the last metres, so the aimed rate is corrected
    and the approach flown again (up to ``attempts`` times) until the rate at contact is within
    ``sink_tolerance_mps`` of the stated one (``None``: fly once, as aimed)."""
    aim = sink_rate_mps
    best = None
    for _ in range(1 if sink_tolerance_mps is None else max(1, attempts)):
        r = _touchdown_once(params, aim, ias_mps, flaps, payload_kg, fuel_kg, height_m, max_time_s)
        if best is None or abs(r.sink_rate_mps - sink_rate_mps) < abs(best.sink_rate_mps - sink_rate_mps):
            best = r
        if sink_tolerance_mps is None or abs(r.sink_rate_mps - sink_rate_mps) <= sink_tolerance_mps:
            break
        aim = aim * sink_rate_mps / max(r.sink_rate_mps, 0.05)
    return best


def _touchdown_once(params: FlightModelParams, sink_rate_mps: float, ias_mps: float, flaps: int,
                    payload_kg, fuel_kg, height_m: float, max_time_s: float) -> TouchdownResult:
    # trimmed on the glide (at most the one idle power holds: steeper, the stick makes the rest)
    gamma = -math.asin(min(1.8, sink_rate_mps) / ias_mps)
    fm = _model(params, payload_kg, fuel_kg, AirStart(altitude_m=height_m, ias_mps=ias_mps, gamma_rad=gamma,
                                                       flaps=flaps, gear=1, terrain_elevation_m=0.0))
    m = fm.start("cruise")
    trim = fm.trim_command
    dt = fm.params.dt_s
    e_i = 0.0
    cmd = trim
    contact_at = None
    sink = ias = 0.0
    nz, f_abs, f_z = [], [], []
    legs = [i for i, (_, is_wheel, _) in enumerate(fm._contact_points(fm.fdm.get_property_manager())) if is_wheel]
    comp = {i: 0.0 for i in legs}
    bounced = False
    for _ in range(int(max_time_s / dt)):
        if contact_at is None:
            e = m.climb_rate_mps + sink_rate_mps          # > 0: sinking slower than wanted
            e_i = min(2.0, max(-2.0, e_i + e * dt))
            pitch = min(1.0, max(-1.0, -0.15 * e - 0.10 * e_i - 0.3 * m.omega_B_radps[1]))
            thr = min(1.0, max(0.0, trim.throttle + 0.08 * (ias_mps - m.ias_mps)))
            cmd = replace(trim, pitch=pitch, throttle=thr)
        else:
            # on the wheels the pilot holds the attitude of the touchdown (back pressure keeps the
            # nose wheel off): PD on pitch attitude around the stick at contact
            e_th = theta_c - m.euler_rad[1]
            cmd = replace(cmd, pitch=min(1.0, max(-1.0, pitch_c + 4.0 * e_th - 0.5 * m.omega_B_radps[1])),
                          throttle=0.0)
        m = fm.step(cmd)
        if contact_at is None and m.on_ground:
            contact_at, sink, ias = m.t_s, -m.climb_rate_mps, m.ias_mps
            theta_c, pitch_c = float(m.euler_rad[1]), cmd.pitch
        if contact_at is not None:
            nz.append(m.load_factor)
            f = m.f_pilot_B_mps2
            f_abs.append(float(math.sqrt(f @ f)))
            f_z.append(float(f[2]))
            for i in legs:
                comp[i] = max(comp[i], float(fm.fdm[f"gear/unit[{i}]/compression-ft"]) * FT_TO_M)
            bounced = bounced or not m.on_ground
            if m.t_s - contact_at > 3.0:
                break
    if contact_at is None:
        raise RuntimeError(f"no touchdown within {max_time_s:g} s")
    return TouchdownResult(sink_rate_mps=sink, ias_mps=ias, peak_load_factor=max(nz), peak_f_pilot_mps2=max(f_abs),
                           peak_f_pilot_z_mps2=min(f_z), mass_kg=fm.mass_kg,
                           events=tuple(e.kind for e in fm.events), bounced=bounced,
                           max_compression_m=tuple(comp[i] for i in legs),
                           max_f_pilot_z_step_mps2=float(np.max(np.abs(np.diff(f_z)))) if len(f_z) > 1 else 0.0)


def oleo_load_factor(sink_rate_mps: float, stroke_m: float, efficiency: float) -> float:
    """Touchdown load factor of an oleo from the energy balance, the wing still carrying the weight:
    the gear stops the sink rate v over the stroke s at a mean force eta times its peak, so
    n = 1 + v^2 / (2 g eta s) (Currey, *Aircraft Landing Gear Design: Principles and Practices*,
    ch. 5, the shock-absorber sizing equation)."""
    return 1.0 + sink_rate_mps ** 2 / (2.0 * G0_MPS2 * efficiency * stroke_m)


@dataclass(frozen=True)
class VmcResult:
    vmc_ias_mps: float            # where full rudder just holds the heading (extrapolated if below the stall)
    extrapolated: bool            # True: the aircraft stalled before the rudder ran out
    points: tuple                 # (ias_mps, pedal needed) along the deceleration, pedal 0..1
    failed: str                   # which engine was failed
    bank_rad: float
    mass_kg: float


def vmc(params: FlightModelParams, failed: str = "left", bank_rad: float = math.radians(5.0),
        start_ias_mps: float = 46.3, decel_mps2: float = 0.1, altitude_m: float = 1000.0,
        payload_kg=(), fuel_kg=(), feather: bool = False) -> VmcResult:
    """Minimum control speed in the air, flown as in 14 CFR 23.149 / FAA-H-8083-3 ch. 12 (the V_MC
    demonstration): one engine failed with its propeller windmilling (both power levers full: the
    failed engine's governor holds fine pitch, the most drag), the other at full power, gear up,
    flaps UP, bank ``bank_rad`` towards the live engine; the stick holds a slowly falling airspeed
    (``decel_mps2``), the ailerons the bank and the rudder the heading. The rudder needed grows as
    1/q; V_MC is where it reaches full travel: the lowest airspeed at which the heading was still
    held, or, if the aircraft stalls first, the speed where a straight line through the measured
    (1/V^2, rudder) points reaches full rudder."""
    fm = _model(params, payload_kg, fuel_kg, AirStart(altitude_m=altitude_m, ias_mps=start_ias_mps))
    m = fm.start("cruise")
    trim = fm.trim_command
    dt = fm.params.dt_s
    live_sign = 1.0 if failed == "left" else -1.0        # bank and rudder towards the live engine
    fm.fail_engine(failed, feather=feather)
    cmd = replace(trim, throttle=1.0)
    psi0 = float(m.euler_rad[2])
    th_i = float(m.euler_rad[1])
    e_i = a_i = r_i = 0.0
    v_tgt = start_ias_mps
    points = []
    stall_alpha = fm.params.envelope.stall_alpha(0.0)
    has_eff = fm.fdm.get_property_manager().hasNode("aero/function/rudder-effective-rad")
    last_held = None
    t_off = 0.0
    for k in range(int(600.0 / dt)):
        t = k * dt
        if t > 20.0:                                   # 20 s to settle after the failure, then slow down
            v_tgt = max(20.0, v_tgt - decel_mps2 * dt)
        # pitch for airspeed: PI to a pitch attitude, PD on it (stick + = aft)
        e_v = v_tgt - m.ias_mps
        th_i = min(0.5, max(-0.5, th_i - 0.002 * e_v * dt))
        e_th = th_i - 0.01 * e_v - m.euler_rad[1]
        e_i = min(1.0, max(-1.0, e_i + 0.6 * e_th * dt))
        pitch = min(1.0, max(-1.0, e_i + 3.0 * e_th - 1.5 * m.omega_B_radps[1]))
        # bank towards the live engine
        e_phi = live_sign * bank_rad - m.euler_rad[0]
        a_i = min(1.0, max(-1.0, a_i + 0.3 * e_phi * dt))
        roll = min(1.0, max(-1.0, a_i + 1.5 * e_phi - 0.5 * m.omega_B_radps[0]))
        # rudder holds the heading (pedal + = right)
        e_psi = math.remainder(psi0 - float(m.euler_rad[2]), 2.0 * math.pi)
        r_i = min(1.0, max(-1.0, r_i + 0.5 * e_psi * dt))
        yaw = min(1.0, max(-1.0, r_i + 3.0 * e_psi - 2.0 * m.omega_B_radps[2]))
        cmd = replace(cmd, pitch=pitch, roll=roll, yaw=yaw)
        m = fm.step(cmd)
        if t > 20.0 and k % 12 == 0:
            points.append((m.ias_mps, abs(fm.last.controls.rudder_rad) / math.radians(27.0), m.beta_rad,
                           float(fm.fdm["aero/function/rudder-effective-rad"]) if has_eff else float("nan")))
        if t > 20.0:
            if abs(e_psi) < math.radians(2.0) and abs(yaw) < 0.999:
                last_held = m.ias_mps
            if abs(e_psi) > math.radians(10.0):        # the heading is lost: below V_MC
                break
            if m.alpha_rad > stall_alpha - math.radians(1.0):
                t_off = t
                break
    stalled = t_off > 0.0
    # straight line through the rudder's effect (1/V^2) over the steady part, evaluated at full
    # rudder. The effect is the effective rudder angle where the aircraft models the loss of
    # effectiveness at large deflections (aero/function/rudder-effective-rad), else the travel used.
    if has_eff:
        full = abs(_effective_rudder_at_full(fm))
        pts = [(p[0], abs(p[3]) / full) for p in points if p[1] < 0.98]
    else:
        pts = [(p[0], p[1]) for p in points if p[1] < 0.98]
    x = np.array([1.0 / (v * v) for v, _ in pts])
    y = np.array([r for _, r in pts])
    slope, icpt = np.polyfit(x, y, 1)
    v_line = math.sqrt(slope / (1.0 - icpt)) if slope > 0 and icpt < 1.0 else float("nan")
    if stalled:
        v = v_line
    else:
        v = last_held if last_held is not None else v_line
    return VmcResult(vmc_ias_mps=v, extrapolated=stalled, points=tuple(points), failed=failed, bank_rad=bank_rad,
                     mass_kg=fm.mass_kg)


def _effective_rudder_at_full(fm: FlightModel) -> float:
    """The aircraft's effective rudder angle at full travel: its own table read at the stop."""
    import xml.etree.ElementTree as ET

    root = ET.parse(fm.location.aircraft_dir / fm.params.aircraft / f"{fm.params.aircraft}.xml").getroot()
    for f in root.iter("function"):
        if f.get("name") == "aero/function/rudder-effective-rad":
            rows = [[float(x) for x in line.split()] for line in f.find("table/tableData").text.strip().splitlines()]
            return max(abs(r[1]) for r in rows)
    raise ValueError("no aero/function/rudder-effective-rad table")
