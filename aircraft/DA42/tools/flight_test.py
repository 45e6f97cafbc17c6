"""Fly the DA42 model's flight-test card and print the figures aircraft/DA42/README.md quotes.

Run from the repository root: ``python aircraft/DA42/tools/flight_test.py [item ...]`` with items
``handsoff`` (60 s hands-off cruise and the first second's surge cue), ``gravity`` (the level-flight
specific force against standard gravity), ``touchdown`` (peak load factor at several sink rates),
``vmc``, ``rotation``, ``limits`` (full aft stick at 150 KIAS, a dive past V_NE); no item: all.
Everything is simulated time, deterministic.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np

from motionbridge.config import load_config
from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel import FlightModel, flightmodel_params
from motionbridge.flightmodel.motion import gravity_direction_B, standard_gravity_correction_B_mps2
from motionbridge.flightmodel.performance import oleo_load_factor, touchdown, vmc

P = flightmodel_params(load_config())


def handsoff() -> None:
    fm = FlightModel(P)
    m0 = fm.start("cruise")
    c = fm.trim_command
    ms = [fm.step(c) for _ in range(int(60 * P.rate_hz))]
    first = np.array([m.f_pilot_B_mps2[0] for m in ms[:int(P.rate_hz)]])
    m = ms[-1]
    print(f"hands-off cruise, 60 s: altitude {(m.altitude_m - m0.altitude_m) / FT_TO_M:+.1f} ft (max "
          f"{max(abs(x.altitude_m - m0.altitude_m) for x in ms) / FT_TO_M:.1f}), airspeed "
          f"{(m.ias_mps - m0.ias_mps) / KT_TO_MPS:+.2f} kt, bank {math.degrees(m.euler_rad[0]):+.2f} deg, heading "
          f"{math.degrees(math.remainder(m.euler_rad[2] - m0.euler_rad[2], 2 * math.pi)):+.2f} deg")
    print(f"first second: fore-aft specific force at the pilot {first.min():+.3f} .. {first.max():+.3f} m/s^2 "
          f"(trimmed {m0.f_pilot_B_mps2[0]:+.3f}); propeller rpm {fm.fdm['propulsion/engine[0]/propeller-rpm']:.0f}")


def gravity() -> None:
    fm = FlightModel(P)
    m = fm.start("cruise")
    m = fm.run_for(10.0, fm.trim_command)
    e_g = gravity_direction_B(m.euler_rad)
    raw = m.f_pilot_B_mps2 + G0_MPS2 * e_g
    cue = m.f_pilot_B_mps2 + standard_gravity_correction_B_mps2(m) + G0_MPS2 * e_g
    print(f"gravity: g_local {m.g_local_mps2:.4f} m/s^2, level-flight kinematic acceleration seen by a cueing "
          f"removing G0: raw {np.array2string(raw, precision=4)} m/s^2, corrected "
          f"{np.array2string(cue, precision=4)} m/s^2")


def touchdowns() -> None:
    for fpm in (120, 170, 284, 400, 570):
        r = touchdown(P, fpm * FPM_TO_MPS)
        target = oleo_load_factor(r.sink_rate_mps, 0.30, 0.8)
        print(f"touchdown: {r.sink_rate_mps / FPM_TO_MPS:.0f} fpm at {r.ias_mps / KT_TO_MPS:.0f} KIAS, {r.mass_kg:.0f} kg: "
              f"peak n {r.peak_load_factor:.2f} at the CG, {r.peak_load_factor_pilot:.2f} at the pilot "
              f"(target {target:.2f}: s 0.30 m, eta 0.8), |f| {r.peak_f_pilot_mps2:.1f} m/s^2 at the pilot, "
              f"stroke {' / '.join(f'{c:.3f}' for c in r.max_compression_m)} m, bounce {'yes' if r.bounced else 'no'}")


def vmcs() -> None:
    for side in ("left", "right"):
        r = vmc(P, failed=side, payload_kg=(80, 0, 0, 0, 0, 0), fuel_kg=(30, 30))
        print(f"V_MC, {side} engine windmilling, 5 deg bank, {r.mass_kg:.0f} kg: {r.vmc_ias_mps / KT_TO_MPS:.1f} KIAS"
              f"{' (extrapolated: stalled first)' if r.extrapolated else ''}")
    r = vmc(P, failed="left")
    print(f"V_MC, left engine, {r.mass_kg:.0f} kg: {r.vmc_ias_mps / KT_TO_MPS:.1f} KIAS"
          f"{' (extrapolated: stalled first)' if r.extrapolated else ''}")


def rotation() -> None:
    for trim in (P.runway.pitch_trim_norm, 0.0):
        for stick in (0.3, 0.45):
            fm = FlightModel(replace(P, runway=replace(P.runway, pitch_trim_norm=trim)))
            m = fm.start("runway")
            c = replace(fm.trim_command, throttle=1.0)
            out = "no lift-off in 60 s"
            for _ in range(int(60 * P.rate_hz)):
                m = fm.step(replace(c, pitch=stick if m.ias_mps >= 70 * KT_TO_MPS else 0.0))
                if not m.on_ground and m.height_agl_m > 0.9:
                    out = f"lift-off at {m.ias_mps / KT_TO_MPS:.0f} KIAS"
                    break
            print(f"rotation at 70 KIAS, pitch trim {trim:+.2f}, stick {stick:.2f}: {out}")


def limits() -> None:
    fm = FlightModel(P)
    fm.start("cruise")
    fm.run_for(3.0, replace(fm.trim_command, pitch=1.0))
    for e in fm.event_log():
        print(f"full aft stick at 150 KIAS: {e['event']} at t={e['t_s']:.3f} s, peak {e.get('peak', float('nan')):.2f}: "
              f"{e['message']}")
    fm = FlightModel(P)
    fm.start("cruise")
    c = replace(fm.trim_command, pitch=-0.12, throttle=1.0)
    for _ in range(int(15 * P.rate_hz)):
        fm.step(c)
    for e in fm.event_log():
        print(f"dive at full power: {e['event']} at t={e['t_s']:.2f} s, peak {e.get('peak', float('nan')):.0f}: {e['message']}")


ITEMS = {"handsoff": handsoff, "gravity": gravity, "touchdown": touchdowns, "vmc": vmcs, "rotation": rotation,
         "limits": limits}

if __name__ == "__main__":
    for name in sys.argv[1:] or list(ITEMS):
        ITEMS[name]()
