"""The aircraft's state as an out-the-window picture generator needs it (SI), read from JSBSim.

:class:`AircraftState` is what :func:`motionbridge.io.fgnet.visual_packet` turns into a FlightGear
native-FDM packet. Its fields are the quantities JSBSim's own FlightGear encoder
(``src/input_output/FGOutputFG.cpp``, ``FGOutputFG::SocketDataFill``) puts in each field of
``FGNetFDM`` (``src/input_output/net_fdm.hxx``), read here from the property tree of the same frame and
converted to SI once. Where JSBSim 1.3.3's encoder differs from the older source text, the property
below is the one its packets were measured to carry (``tests/test_fgnet.py`` compares every field):
latitude is geodetic, ``vcas`` is in knots (as FlightGear's ``native_fdm.cxx`` sends it), the
``v_wind_body_*`` fields carry the body-axis velocities u, v, w over the ground, the engine rpm is sent
for every engine type and ``gear_pos`` is 1 only when the gear is down. One difference remains:
JSBSim's packet carries the rpm its engine model took at the start of the frame (the propeller's rpm
of the frame before, measured); :attr:`AircraftState.engine_rpm` is the current one.
"""

from __future__ import annotations

from typing import NamedTuple

from motionbridge.conventions import FT_TO_M, KT_TO_MPS

LB_TO_KG = 0.45359237          # exact (international pound)
MAX_ENGINES, MAX_TANKS, MAX_WHEELS = 4, 4, 3   # FGNetFDM::FG_MAX_ENGINES, FG_MAX_TANKS, FG_MAX_WHEELS


class AircraftState(NamedTuple):
    """One frame of the aircraft for the visuals. Angles ZYX (motionbridge.conventions), body axes
    x forward, y right, z down; tuples are per engine / tank / gear unit (at most 4 / 4 / 3)."""

    longitude_rad: float            # position/long-gc-rad
    latitude_geod_rad: float        # position/lat-geod-rad
    altitude_m: float               # position/h-sl-ft, above mean sea level
    agl_m: float                    # position/h-agl-ft
    euler_rad: tuple                # attitude/phi-rad, theta-rad, psi-rad
    alpha_rad: float                # aero/alpha-rad
    beta_rad: float                 # aero/beta-rad
    euler_d1_radps: tuple           # velocities/phidot-rad_sec, thetadot-rad_sec, psidot-rad_sec
    vcas_mps: float                 # velocities/vc-kts
    climb_rate_mps: float           # velocities/h-dot-fps
    v_ned_mps: tuple                # velocities/v-north-fps, v-east-fps, v-down-fps
    v_body_mps: tuple               # velocities/u-fps, v-fps, w-fps
    a_pilot_B_mps2: tuple           # accelerations/a-pilot-{x,y,z}-ft_sec2 (specific force at the eye)
    slip_rad: float                 # aero/beta-rad (the encoder sends beta in degrees as slip_deg)
    engine_running: tuple           # propulsion/engine[i]/set-running
    engine_rpm: tuple               # propulsion/engine[i]/engine-rpm
    fuel_kg: tuple                  # propulsion/tank[i]/contents-lbs
    wow: tuple                      # gear/unit[i]/WOW (the first three contact points)
    gear_down: bool                 # gear/gear-pos-norm > 0.99 (FGLGear::GetGearUnitDown)
    gear_steer_norm: tuple          # FGLGear::GetSteerNorm (no property carries it)
    gear_compression_m: tuple       # gear/unit[i]/compression-ft
    elevator_norm: float            # fcs/elevator-pos-norm
    pitch_trim_norm: float          # fcs/pitch-trim-cmd-norm (sent as elevator_trim_tab)
    flap_norm: float                # fcs/flap-pos-norm
    left_aileron_norm: float        # fcs/left-aileron-pos-norm
    right_aileron_norm: float       # fcs/right-aileron-pos-norm
    rudder_norm: float              # fcs/rudder-pos-norm (also sent as nose_wheel)
    speedbrake_norm: float          # fcs/speedbrake-pos-norm
    spoiler_norm: float             # fcs/spoiler-pos-norm


_SCALARS = (
    "position/long-gc-rad", "position/lat-geod-rad", "position/h-sl-ft", "position/h-agl-ft",
    "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad", "aero/alpha-rad", "aero/beta-rad",
    "velocities/phidot-rad_sec", "velocities/thetadot-rad_sec", "velocities/psidot-rad_sec",
    "velocities/vc-kts", "velocities/h-dot-fps",
    "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
    "velocities/u-fps", "velocities/v-fps", "velocities/w-fps",
    "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2", "accelerations/a-pilot-z-ft_sec2",
    "gear/gear-pos-norm", "fcs/elevator-pos-norm", "fcs/pitch-trim-cmd-norm", "fcs/flap-pos-norm",
    "fcs/left-aileron-pos-norm", "fcs/right-aileron-pos-norm", "fcs/rudder-pos-norm",
    "fcs/speedbrake-pos-norm", "fcs/spoiler-pos-norm",
)


class AircraftStateReader:
    """Reads :class:`AircraftState` from one ``jsbsim.FGFDMExec`` (property nodes looked up once)."""

    def __init__(self, fdm):
        pm = fdm.get_property_manager()
        self._gr = fdm.get_ground_reactions()
        n_eng = min(MAX_ENGINES, fdm.get_propulsion().get_num_engines())
        n_tank = 0      # the binding has no tank count: the tanks are the nodes that exist
        while n_tank < MAX_TANKS and pm.hasNode(f"propulsion/tank[{n_tank}]/contents-lbs"):
            n_tank += 1
        n_gear = min(MAX_WHEELS, self._gr.get_num_gear_units())
        self._n_gear = n_gear
        self._scalars = [pm.get_node(p, True) for p in _SCALARS]
        self._running = [pm.get_node(f"propulsion/engine[{i}]/set-running", True) for i in range(n_eng)]
        self._rpm = [pm.get_node(f"propulsion/engine[{i}]/engine-rpm", True) for i in range(n_eng)]
        self._fuel = [pm.get_node(f"propulsion/tank[{i}]/contents-lbs", True) for i in range(n_tank)]
        self._wow = [pm.get_node(f"gear/unit[{i}]/WOW", True) for i in range(n_gear)]
        self._comp = [pm.get_node(f"gear/unit[{i}]/compression-ft", True) for i in range(n_gear)]

    def read(self) -> AircraftState:
        v = [n.get_double_value() for n in self._scalars]
        return AircraftState(
            longitude_rad=v[0], latitude_geod_rad=v[1], altitude_m=v[2] * FT_TO_M, agl_m=v[3] * FT_TO_M,
            euler_rad=(v[4], v[5], v[6]), alpha_rad=v[7], beta_rad=v[8], euler_d1_radps=(v[9], v[10], v[11]),
            vcas_mps=v[12] * KT_TO_MPS, climb_rate_mps=v[13] * FT_TO_M,
            v_ned_mps=(v[14] * FT_TO_M, v[15] * FT_TO_M, v[16] * FT_TO_M),
            v_body_mps=(v[17] * FT_TO_M, v[18] * FT_TO_M, v[19] * FT_TO_M),
            a_pilot_B_mps2=(v[20] * FT_TO_M, v[21] * FT_TO_M, v[22] * FT_TO_M),
            slip_rad=v[8],
            engine_running=tuple(n.get_double_value() > 0.5 for n in self._running),
            engine_rpm=tuple(n.get_double_value() for n in self._rpm),
            fuel_kg=tuple(n.get_double_value() * LB_TO_KG for n in self._fuel),
            wow=tuple(n.get_double_value() > 0.5 for n in self._wow),
            gear_down=v[23] > 0.99,
            gear_steer_norm=tuple(self._gr.get_gear_unit(i).get_steer_norm() for i in range(self._n_gear)),
            gear_compression_m=tuple(n.get_double_value() * FT_TO_M for n in self._comp),
            elevator_norm=v[24], pitch_trim_norm=v[25], flap_norm=v[26], left_aileron_norm=v[27],
            right_aileron_norm=v[28], rudder_norm=v[29], speedbrake_norm=v[30], spoiler_norm=v[31],
        )
