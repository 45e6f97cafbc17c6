"""The JSBSim boundary: :class:`AircraftMotion` out, controls and initial conditions in, all in SI.

This module is the only code in motionbridge that converts between JSBSim's feet, knots, pounds and
degrees and SI: :func:`motion_from_properties` (outputs), :func:`jsbsim_controls` (pilot command to
JSBSim's control properties, with JSBSim's signs) and :func:`air_start_properties` /
:func:`loading_properties` (initial conditions and mass). Frames: body axes (x forward, y right, z down), Euler ZYX (phi, theta, psi), as in
:mod:`motionbridge.conventions`. ``f_pilot_B_mps2`` is the specific force at the pilot's eye point
(the non-gravitational acceleration, CG value plus the lever-arm
terms omega' x r + omega x (omega x r), computed from this frame's forces: see
:func:`motion_from_properties`); in steady level flight it is (0, 0, -g_local) rotated by the attitude.
"""

from __future__ import annotations

import functools

import math
from dataclasses import dataclass, fields

import numpy as np

from motionbridge.conventions import DEG_TO_RAD, FT_TO_M, FPM_TO_MPS, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel.pilot_input import PilotCommand

# JSBSim properties read every step, in the order :func:`motion_from_properties` expects them.
PROPERTIES = (
    "simulation/sim-time-sec",
    # total force on the body without gravity, friction included (FGAccelerations::GetForces), and
    # the mass: the specific force at the CG of this frame (see motion_from_properties)
    "forces/fbx-total-lbs", "forces/fby-total-lbs", "forces/fbz-total-lbs", "inertia/mass-slugs",
    "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
    "accelerations/pdot-rad_sec2", "accelerations/qdot-rad_sec2", "accelerations/rdot-rad_sec2",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
    "velocities/vc-kts", "velocities/vtrue-kts", "position/h-sl-ft", "position/h-agl-ft",
    "velocities/h-dot-fps", "aero/alpha-rad", "aero/beta-rad",
    "fcs/elevator-pos-rad", "fcs/left-aileron-pos-rad", "fcs/rudder-pos-rad", "fcs/flap-pos-deg",
    "gear/gear-pos-norm", "fcs/throttle-pos-norm[0]",
    # eye point and CG (structural frame, inches: x aft, y right, z up)
    "metrics/eyepoint-x-in", "metrics/eyepoint-y-in", "metrics/eyepoint-z-in",
    "inertia/cg-x-in", "inertia/cg-y-in", "inertia/cg-z-in",
    # gravitation magnitude, geocentric radius and latitude: the local (apparent) gravity
    "accelerations/gravity-ft_sec2", "position/radius-to-vehicle-ft", "position/lat-gc-rad",
)

# Earth's rotation rate (WGS84, rad/s), as JSBSim's FGInertial uses it
OMEGA_EARTH_RADPS = 7.292115e-5


@dataclass(frozen=True)
class ControlPositions:
    """Surface and lever positions as the model sees them (after trim, limits and actuators)."""

    elevator_rad: float   # JSBSim sign: trailing edge down positive (stick aft -> negative)
    aileron_rad: float    # left aileron, trailing edge down positive (stick right -> positive)
    rudder_rad: float     # trailing edge left positive (right pedal -> negative)
    flap_rad: float
    gear_pos: float       # 0 up .. 1 down
    throttle_pos: float   # engine 0 load 0..1 (after the FADEC's altitude limit)


@dataclass(frozen=True)
class AircraftMotion:
    """One step of the aircraft's motion at the pilot's seat, SI, body axes."""

    t_s: float
    f_pilot_B_mps2: np.ndarray       # specific force at the eye point (3,)
    omega_B_radps: np.ndarray        # body rates p, q, r (3,)
    omega_d1_B_radps2: np.ndarray    # body angular accelerations p', q', r' (3,)
    euler_rad: np.ndarray            # phi, theta, psi (3,)
    ias_mps: float                   # calibrated airspeed (the model has no position error: IAS = CAS)
    tas_mps: float
    altitude_m: float                # above mean sea level
    height_agl_m: float
    climb_rate_mps: float
    alpha_rad: float
    beta_rad: float
    load_factor: float               # normal load factor at the CG (1 in level flight, + when pulling)
    controls: ControlPositions
    command: PilotCommand            # the pilot command that was applied for this step
    g_local_mps2: float = G0_MPS2    # apparent gravity at the aircraft's position (see local_gravity_mps2)
    on_ground: bool = False          # some contact point (wheel or structure) touches the ground
    on_wheels: bool = False          # touching the ground, with the wheels only (gear down, no structure)
    events: tuple = ()               # FlightEvent(s) that began at this frame (flightmodel/events.py)

    def finite(self) -> tuple[bool, str]:
        """(True, "") if every number is finite, else (False, name of the first bad field)."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                if not np.all(np.isfinite(v)):
                    return False, f.name
            elif isinstance(v, float) and not math.isfinite(v):
                return False, f.name
        for f in fields(ControlPositions):
            if not math.isfinite(getattr(self.controls, f.name)):
                return False, f"controls.{f.name}"
        return True, ""

    def summary(self) -> dict:
        """Edge units (degrees, knots, feet) for people and JSON."""
        return {
            "t_s": self.t_s,
            "airspeed_kias": self.ias_mps / KT_TO_MPS,
            "tas_kt": self.tas_mps / KT_TO_MPS,
            "altitude_ft": self.altitude_m / FT_TO_M,
            "climb_fpm": self.climb_rate_mps / FPM_TO_MPS,
            "pitch_deg": float(self.euler_rad[1]) / DEG_TO_RAD,
            "roll_deg": float(self.euler_rad[0]) / DEG_TO_RAD,
            "heading_deg": (float(self.euler_rad[2]) / DEG_TO_RAD) % 360.0,
            "alpha_deg": self.alpha_rad / DEG_TO_RAD,
            "load_factor": self.load_factor,
            "throttle": self.command.throttle,
            "flaps": self.command.flaps,
            "gear": self.command.gear,
        }


def local_gravity_mps2(gravitation_fps2: float, radius_ft: float, lat_gc_rad: float) -> float:
    """The apparent gravity (what a plumb line at rest on the Earth feels) in m/s^2.

    JSBSim integrates the equations of motion in the inertial frame with its own gravitation model
    (``accelerations/gravity-ft_sec2``, a function of the position) and the Earth's rotation
    (FGAccelerations::CalculateUVWdot subtracts the centripetal term omega x (omega x r)). In steady
    level flight the specific force is therefore minus the vector sum of gravitation (radial, magnitude
    g) and the centrifugal acceleration (omega^2 r cos(lat), away from the Earth's axis):
    g_app^2 = (g - omega^2 r cos^2 lat)^2 + (omega^2 r cos lat sin lat)^2. Speed over the ground adds
    Coriolis and v^2/r terms of at most 2 omega v (0.012 m/s^2 at 160 m/s east), below perception.
    """
    g = gravitation_fps2 * FT_TO_M
    a = OMEGA_EARTH_RADPS * OMEGA_EARTH_RADPS * radius_ft * FT_TO_M * math.cos(lat_gc_rad)
    c, s_ = math.cos(lat_gc_rad), math.sin(lat_gc_rad)
    return math.hypot(g - a * c, a * s_)


def motion_from_properties(values, command: PilotCommand, t0_s: float = 0.0) -> AircraftMotion:
    """:class:`AircraftMotion` from the values of :data:`PROPERTIES` (JSBSim units), in that order.

    ``t_s`` is JSBSim's time minus ``t0_s`` (the flight model passes the time of its trimmed start).

    The specific force at the eye point is computed here from this frame's quantities:
    f_cg = F / m (``forces/fb*-total-lbs``: aerodynamic, propulsive, ground and friction forces, no
    gravity), then f_eye = f_cg + omega' x r + omega x (omega x r), r = eye point - CG in body axes
    (the rigid-body transfer, Stevens & Lewis 2nd ed. eq 1.4-10 with the CG as origin). JSBSim's own
    ``accelerations/a-pilot-*`` and ``Nz`` are computed in FGAuxiliary, which runs before
    FGAccelerations in a frame, so they are one frame (1 / rate) behind the rates, angular
    accelerations and attitude of the same frame; built from F / m and p', q', r' of this frame every
    field of one AircraftMotion belongs to the same instant. The load factor is -f_cg,z / g0 (JSBSim's
    Nz definition, with this frame's force).
    """
    v = [float(x) for x in values]
    if len(v) != len(PROPERTIES):
        raise ValueError(f"expected {len(PROPERTIES)} property values, got {len(v)}")
    (t, fx, fy, fz, mass, p, q, r, pd, qd, rd, phi, theta, psi, vc_kt, vt_kt, h_ft, agl_ft, hdot_fps,
     alpha, beta, de, da, dr, flap_deg, gear, thr, ex, ey, ez, cx, cy, cz, grav, radius, lat) = v
    # specific force at the CG (ft/s^2); structural (x aft, y right, z up, in) -> body (x fwd, y right, z down, ft)
    inv_m = 1.0 / mass if mass > 0.0 else float("nan")
    ax, ay, az = fx * inv_m, fy * inv_m, fz * inv_m
    rx, ry, rz = -(ex - cx) / 12.0, (ey - cy) / 12.0, -(ez - cz) / 12.0
    # omega' x r
    ax += qd * rz - rd * ry
    ay += rd * rx - pd * rz
    az += pd * ry - qd * rx
    # omega x (omega x r)
    wx, wy, wz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx
    ax += q * wz - r * wy
    ay += r * wx - p * wz
    az += p * wy - q * wx
    c = ControlPositions(elevator_rad=de, aileron_rad=da, rudder_rad=dr, flap_rad=flap_deg * DEG_TO_RAD,
                         gear_pos=gear, throttle_pos=thr)
    m = AircraftMotion(
        t_s=t - t0_s,
        f_pilot_B_mps2=np.array([ax * FT_TO_M, ay * FT_TO_M, az * FT_TO_M]),
        omega_B_radps=np.array([p, q, r]),
        omega_d1_B_radps2=np.array([pd, qd, rd]),
        euler_rad=np.array([phi, theta, psi]),
        ias_mps=vc_kt * KT_TO_MPS,
        tas_mps=vt_kt * KT_TO_MPS,
        altitude_m=h_ft * FT_TO_M,
        height_agl_m=agl_ft * FT_TO_M,
        climb_rate_mps=hdot_fps * FT_TO_M,
        alpha_rad=alpha,
        beta_rad=beta,
        load_factor=-fz * inv_m * FT_TO_M / G0_MPS2,
        controls=c,
        command=command,
        g_local_mps2=local_gravity_mps2(grav, radius, lat),
        on_ground=False,
        on_wheels=False,
        events=(),
    )
    return m


def gravity_direction_B(euler_rad) -> np.ndarray:
    """Unit vector of gravity (down) in body axes for Euler angles (phi, theta, psi): R_BC^T e_z."""
    phi, theta = float(euler_rad[0]), float(euler_rad[1])
    ct = math.cos(theta)
    return np.array([-math.sin(theta), math.sin(phi) * ct, math.cos(phi) * ct])


def standard_gravity_correction_B_mps2(m: AircraftMotion) -> np.ndarray:
    """What to add to ``m.f_pilot_B_mps2`` for a consumer that removes standard gravity (G0_MPS2).

    A motion-cueing algorithm recovers the kinematic acceleration as a = f + g e_g (e_g gravity's
    direction in body axes). JSBSim's gravity at the aircraft is ``m.g_local_mps2`` (9.776 m/s^2 at
    5000 ft on the equator, the default start), so a cueing that adds G0 would see a sustained
    (G0 - g_local) e_g = 0.030 m/s^2 in level flight. f + (g_local - G0) e_g is the specific force
    the same kinematic acceleration would give under standard gravity: exactly (0, 0, -G0) level.
    """
    return (m.g_local_mps2 - G0_MPS2) * gravity_direction_B(m.euler_rad)


LB_TO_KG = 0.45359237  # avoirdupois pound (exact)


def jsbsim_controls(cmd: PilotCommand, flap_detents_norm, n_engines: int) -> dict[str, float]:
    """JSBSim control properties for a pilot command: the ONE place where the signs are mapped.

    JSBSim (and FlightGear) conventions: ``fcs/elevator-cmd-norm`` -1 is nose up (trailing edge up),
    ``fcs/aileron-cmd-norm`` +1 rolls right, ``fcs/rudder-cmd-norm`` +1 yaws nose left (FlightGear
    passes -rudder). The project's command: pitch +1 = stick aft (nose up), roll +1 = right,
    yaw +1 = right pedal (nose right). Hence elevator = -pitch, aileron = +roll, rudder = -yaw;
    tests/test_flightmodel_da42.py checks each sign on the flying model. Engine failures are not
    controls: :meth:`FlightModel.apply` sets them when they change.
    """
    out = {
        "fcs/elevator-cmd-norm": -float(cmd.pitch),
        "fcs/aileron-cmd-norm": float(cmd.roll),
        "fcs/rudder-cmd-norm": -float(cmd.yaw),
        "fcs/flap-cmd-norm": float(flap_detents_norm[cmd.flaps]),
        "gear/gear-cmd-norm": float(cmd.gear),
    }
    # engines in the left half of the aircraft file's list (index < n / 2: the DA42's engine 0 at
    # y = -62 in) take the left lever, the others the right one
    left, right = cmd.throttles
    for i, (thr, mix, adv) in enumerate(_engine_keys(n_engines)):
        out[thr] = float(left if 2 * i < n_engines else right)
        # single-lever operation of aircraft without a FADEC: mixture rich, propeller lever forward
        # (an aircraft's own FCS, like the DA42's FADEC channel, may override these properties)
        out[mix] = 1.0
        out[adv] = 1.0
    return out


@functools.lru_cache(maxsize=8)
def _engine_keys(n_engines: int) -> tuple[tuple[str, str, str], ...]:
    """Each engine's throttle, mixture and propeller-lever property names (formatted once, not every frame)."""
    return tuple((f"fcs/throttle-cmd-norm[{i}]", f"fcs/mixture-cmd-norm[{i}]", f"fcs/advance-cmd-norm[{i}]")
                 for i in range(n_engines))


def air_start_properties(altitude_m: float, ias_mps: float, gamma_rad: float, heading_rad: float = 0.0,
                         terrain_elevation_m: float = 0.0) -> dict:
    """JSBSim ``ic/`` properties for an airborne start."""
    return {
        "ic/terrain-elevation-ft": terrain_elevation_m / FT_TO_M,
        "ic/h-sl-ft": altitude_m / FT_TO_M,
        "ic/vc-kts": ias_mps / KT_TO_MPS,
        "ic/gamma-deg": gamma_rad / DEG_TO_RAD,
        "ic/psi-true-deg": heading_rad / DEG_TO_RAD,
        "ic/phi-deg": 0.0,
        "ic/beta-deg": 0.0,
        "ic/p-rad_sec": 0.0,
        "ic/q-rad_sec": 0.0,
        "ic/r-rad_sec": 0.0,
    }


IN_TO_FT = 1.0 / 12.0


def ground_start_properties(elevation_m: float, heading_rad: float, cg_z_in: float, contact_z_in) -> dict:
    """JSBSim ``ic/`` properties for a start on the runway (at rest, the lowest contact just touching).

    ``cg_z_in`` and ``contact_z_in`` are structural-frame heights (JSBSim inches, z up).
    """
    return {
        "ic/terrain-elevation-ft": elevation_m / FT_TO_M,
        "ic/h-agl-ft": (cg_z_in - min(contact_z_in)) * IN_TO_FT + 0.01,
        "ic/vc-kts": 0.0,
        "ic/u-fps": 0.0, "ic/v-fps": 0.0, "ic/w-fps": 0.0,
        "ic/psi-true-deg": heading_rad / DEG_TO_RAD,
        "ic/phi-deg": 0.0, "ic/theta-deg": 0.0,
        "ic/p-rad_sec": 0.0, "ic/q-rad_sec": 0.0, "ic/r-rad_sec": 0.0,
    }


def loading_properties(payload_kg, fuel_kg) -> dict:
    """Point-mass weights and tank contents (JSBSim pounds) from kilograms."""
    out = {}
    for i, m in enumerate(payload_kg):
        out[f"inertia/pointmass-weight-lbs[{i}]"] = m / LB_TO_KG
    for i, m in enumerate(fuel_kg):
        out[f"propulsion/tank[{i}]/contents-lbs"] = m / LB_TO_KG
    return out


def mass_kg(weight_lbs: float) -> float:
    return weight_lbs * LB_TO_KG
