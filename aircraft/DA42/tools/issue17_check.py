"""Issue 17 flown again by an independent flight-test card: new manoeuvres, flown here with the public
API only (FlightModel, PilotCommand, the events; the CLI for ``fly --json``), not with the helpers of
``motionbridge.flightmodel.performance`` that the shipped card and the tests use.

Run from the repository root: ``python aircraft/DA42/tools/issue17_check.py [item ...]``; items
``cruise``, ``frame``, ``enginecut``, ``vmca``, ``takeoff``, ``touchdown``, ``turn``, ``limits``,
``gravity``, ``flyjson``; no item: all. Every line printed says ``PASS`` or ``FAIL`` against the
target it names. Simulated time, deterministic.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from motionbridge.config import load_config
from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel import FlightModel, FlightModelError, PilotCommand, flightmodel_params
from motionbridge.flightmodel.motion import gravity_direction_B, standard_gravity_correction_B_mps2
from motionbridge.flightmodel.params import AirStart

P = flightmodel_params(load_config())
DT = P.dt_s
FAILS: list[str] = []
DEBUG = False


def verdict(ok: bool, text: str) -> None:
    print(("PASS " if ok else "FAIL ") + text)
    if not ok:
        FAILS.append(text)


def clip(x: float, lo: float = -1.0, hi: float = 1.0) -> float:
    return min(hi, max(lo, x))


def deg(x: float) -> float:
    return math.degrees(x)


def wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def cruise() -> None:
    """Hands off for 60 s from the trimmed cruise: altitude, airspeed, bank, heading; the surge cue of
    the first second (the governor kick was -3.4 .. +2.1 m/s^2)."""
    fm = FlightModel(P)
    m0 = fm.start("cruise")
    c = fm.trim_command
    ms = [fm.step(c) for _ in range(int(60 / DT))]
    dh = max(abs(m.altitude_m - m0.altitude_m) for m in ms) / FT_TO_M
    dv = max(abs(m.ias_mps - m0.ias_mps) for m in ms) / KT_TO_MPS
    bank = max(abs(m.euler_rad[0]) for m in ms)
    dpsi = max(abs(wrap(m.euler_rad[2] - m0.euler_rad[2])) for m in ms)
    fx = np.array([m.f_pilot_B_mps2[0] for m in ms[:int(1 / DT)]]) - m0.f_pilot_B_mps2[0]
    verdict(dh < 10 and dv < 1.0 and deg(bank) < 0.5 and deg(dpsi) < 1.0,
            f"cruise hands off 60 s at {m0.ias_mps / KT_TO_MPS:.0f} KIAS: max |dh| {dh:.2f} ft, |dV| {dv:.3f} kt, "
            f"|bank| {deg(bank):.3f} deg, |dpsi| {deg(dpsi):.3f} deg (targets < 10 ft, 1 kt, 0.5 deg, 1 deg)")
    verdict(float(np.max(np.abs(fx))) < 0.05,
            f"cruise first second: surge cue change {fx.min():+.4f} .. {fx.max():+.4f} m/s^2 (target |.| < 0.05)")


def frame() -> None:
    """A stick step: the pitch acceleration and the specific force change in the same AircraftMotion."""
    fm = FlightModel(P)
    fm.start("cruise")
    c = fm.trim_command
    ms = [fm.step(c) for _ in range(60)] + [fm.step(replace(c, pitch=c.pitch + 0.3)) for _ in range(20)]
    qd = np.array([m.omega_d1_B_radps2[1] for m in ms])
    fz = np.array([m.f_pilot_B_mps2[2] for m in ms])
    k_q = int(np.argmax(np.abs(np.diff(qd)) > 1e-3)) + 1
    k_f = int(np.argmax(np.abs(np.diff(fz)) > 1e-3)) + 1
    verdict(k_q == k_f == 60, f"stick step at frame 60: q' jumps at frame {k_q}, f_z at frame {k_f} (target both 60)")


def _hold_heading_after_cut(side: str, feather_at_s: float | None, rudder: bool, t_end: float = 20.0):
    """Cut one engine at cruise (levers stay full), the ailerons hold the wings at 5 deg towards the live
    engine (if ``rudder``) or level, the rudder holds the heading (or stays free: hands off)."""
    fm = FlightModel(P)
    m0 = fm.start("cruise")
    c = replace(fm.trim_command, throttle=1.0)
    for _ in range(int(5 / DT)):
        m = fm.step(c)
    psi0, h0 = float(m.euler_rad[2]), m.altitude_m
    i = 0 if side == "left" else 1
    live = 1.0 if side == "left" else -1.0
    fm.fail_engine(side)
    t_fail = m.t_s
    r_i = a_i = p_i = 0.0
    out = {"max_r": 0.0, "max_phi": 0.0, "max_beta": 0.0, "pedal": 0.0, "rpm_end": 0.0, "yaw_sign": 0.0}
    cmd = c
    rec = []
    for k in range(int(t_end / DT)):
        t = k * DT
        if feather_at_s is not None and abs(t - feather_at_s) < DT / 2:
            fm.fail_engine(side, feather=True)
        if rudder:
            e_psi = wrap(psi0 - float(m.euler_rad[2]))
            r_i = clip(r_i + 0.5 * e_psi * DT)
            yaw = clip(r_i + 3.0 * e_psi - 2.0 * m.omega_B_radps[2])
            e_phi = live * math.radians(5.0) - m.euler_rad[0]
            a_i = clip(a_i + 0.3 * e_phi * DT)
            roll = clip(a_i + 1.5 * e_phi - 0.5 * m.omega_B_radps[0])
            e_h = h0 - m.altitude_m
            p_i = clip(p_i + 0.002 * e_h * DT, -0.5, 0.5)
            pitch = clip(c.pitch + p_i + 0.01 * e_h - 0.05 * m.climb_rate_mps - 0.5 * m.omega_B_radps[1])
            cmd = replace(c, yaw=yaw, roll=roll, pitch=pitch)
        m = fm.step(cmd)
        rec.append((t, m.omega_B_radps[2], m.euler_rad[0], m.beta_rad, cmd.yaw,
                    float(fm.fdm[f"propulsion/engine[{i}]/propeller-rpm"]), m.ias_mps))
    a = np.array(rec)
    early = a[a[:, 0] < 3.0]
    out["max_r"] = float(early[np.argmax(np.abs(early[:, 1])), 1])
    out["max_phi"] = float(early[np.argmax(np.abs(early[:, 2])), 2])
    out["max_beta"] = float(np.max(np.abs(a[:, 3])))
    out["pedal"] = float(np.mean(a[a[:, 0] > t_end - 3.0, 4]))
    out["rpm_end"] = float(a[-1, 5])
    out["ias_kt"] = float(a[-1, 6]) / KT_TO_MPS
    out["events"] = [e.kind for e in fm.events]
    out["t_fail"] = t_fail
    return out


def enginecut() -> None:
    """Engine cut at cruise, left and right: the first 3 s hands off (yaw and roll towards the dead
    engine), then held with rudder (pedal needed, windmilling against feathered)."""
    for side in ("left", "right"):
        dead = -1.0 if side == "left" else 1.0   # yaw/roll towards the dead engine: left = negative
        h = _hold_heading_after_cut(side, None, rudder=False, t_end=3.0)
        verdict(h["max_r"] * dead > 0 and h["max_phi"] * dead > 0 and "engine_failed" in h["events"],
                f"{side} engine cut at cruise, hands off 3 s: yaw rate {deg(h['max_r']):+.2f} deg/s, bank "
                f"{deg(h['max_phi']):+.2f} deg (target: both towards the {side}), events {h['events']}")
        w = _hold_heading_after_cut(side, None, rudder=True)
        f = _hold_heading_after_cut(side, 5.0, rudder=True)
        live_pedal = -dead
        verdict(w["pedal"] * live_pedal > 0 and abs(f["pedal"]) < abs(w["pedal"]) and f["rpm_end"] < 100
                and w["rpm_end"] > 1000,
                f"{side} engine cut, heading held at {w['ias_kt']:.0f} KIAS: pedal {w['pedal']:+.3f} windmilling "
                f"({w['rpm_end']:.0f} rpm), {f['pedal']:+.3f} feathered ({f['rpm_end']:.0f} rpm) (target: pedal "
                f"towards the live engine, less once feathered, feathered prop stopped < 100 rpm)")


def vmca() -> None:
    """V_MCA, my way: full power on the live engine, the dead one windmilling, 5 deg bank towards the
    live one, the heading held by the rudder while the stick slows the aircraft by 1 kt every 10 s in
    steps (each speed held 6 s); V_MCA is the lowest speed at which the heading stays within 10 deg
    with the pedal not saturated for the whole step. Light: one pilot, 30 kg of fuel a side."""
    res = {}
    for side in ("left", "right"):
        p = replace(P, payload_kg=(80, 0, 0, 0, 0, 0), fuel_kg=(30, 30),
                    cruise=AirStart(altitude_m=1000.0, ias_mps=46.0))
        fm = FlightModel(p)
        m = fm.start("cruise")
        c = replace(fm.trim_command, throttle=1.0)
        fm.fail_engine(side)
        live = 1.0 if side == "left" else -1.0
        psi0 = float(m.euler_rad[2])
        th_i, e_i, a_i, r_i = float(m.euler_rad[1]), 0.0, 0.0, 0.0
        v_tgt = 46.0
        lowest = None
        stalled = False
        sat_t = 0.0
        t = 0.0
        step_start = 15.0
        step_ok = True
        while t < 900.0:
            if t >= step_start + 6.0:
                if t > 15.0 and step_ok:
                    lowest = v_tgt
                if not step_ok:
                    break
                v_tgt -= 0.5 * KT_TO_MPS
                step_start = t
                step_ok = True
            e_v = v_tgt - m.ias_mps
            th_i = clip(th_i - 0.002 * e_v * DT, -0.5, 0.5)
            e_th = th_i - 0.01 * e_v - m.euler_rad[1]
            e_i = clip(e_i + 0.6 * e_th * DT)
            pitch = clip(e_i + 3.0 * e_th - 1.5 * m.omega_B_radps[1])
            e_phi = live * math.radians(5.0) - m.euler_rad[0]
            a_i = clip(a_i + 0.3 * e_phi * DT)
            roll = clip(a_i + 1.5 * e_phi - 0.5 * m.omega_B_radps[0])
            e_psi = wrap(psi0 - float(m.euler_rad[2]))
            r_i = clip(r_i + 0.5 * e_psi * DT)
            yaw = clip(r_i + 3.0 * e_psi - 2.0 * m.omega_B_radps[2])
            m = fm.step(replace(c, pitch=pitch, roll=roll, yaw=yaw))
            t += DT
            if t > step_start + 2.0:
                sat_t = sat_t + DT if abs(yaw) >= 0.999 else 0.0
                if abs(e_psi) > math.radians(10.0) or sat_t > 2.0:
                    step_ok = False
            if any(e.kind == "stall" for e in m.events):
                stalled = True
                break
        v = lowest / KT_TO_MPS if lowest else float("nan")
        res[side] = v
        note = " (stalled first: V_MCA below the stall)" if stalled else ""
        if side == "left":
            verdict(61.0 <= v <= 75.0 or stalled,
                    f"V_MCA left (critical: co-rotating propellers) engine windmilling, 5 deg bank, {fm.mass_kg:.0f} kg: "
                    f"{v:.1f} KIAS{note}, {100 * (v / 68.0 - 1):+.1f} % (target 68 KIAS published, +-10 %)")
        else:
            verdict(v < res["left"],
                    f"V_MC right engine windmilling: {v:.1f} KIAS{note} (target: below the critical engine's "
                    f"{res['left']:.1f} KIAS)")


def takeoff() -> None:
    """Runway start (T/O trim), full power, at 70 KIAS 0.3 of aft stick (moderate) and then hold 8 deg nose up;
    lift-off speed, ground roll, the climb with the gear up; at the default mass and at 1785 kg."""
    _takeoff("default")
    _takeoff("mtom")


def _takeoff(mass: str) -> None:
    payload = dict(default=(), mtom=(90, 90, 90, 90, 0, 14))[mass]
    fuel = dict(default=(), mtom=(79, 79))[mass]
    fm = FlightModel(replace(P, payload_kg=payload, fuel_kg=fuel))
    m = fm.start("runway")
    c = replace(fm.trim_command, throttle=1.0)
    x = 0.0
    rotate_at = liftoff = None
    stick_at_liftoff = 0.0
    e_i = 0.0
    climb = []
    for k in range(int(80 / DT)):
        t = k * DT
        if rotate_at is None and m.ias_mps >= 70 * KT_TO_MPS:
            rotate_at = t
        if rotate_at is None:
            cmd = replace(c, pitch=0.0)
        elif liftoff is None:
            cmd = replace(c, pitch=0.3)
        else:
            e = math.radians(8.0) - m.euler_rad[1]
            e_i = clip(e_i + 0.5 * e * DT)
            cmd = replace(c, pitch=clip(0.1 + e_i + 2.0 * e - 0.5 * m.omega_B_radps[1]),
                          roll=clip(-1.0 * m.euler_rad[0] - 0.3 * m.omega_B_radps[0]),
                          gear=0 if m.height_agl_m > 15 else 1)
        m = fm.step(cmd)
        if liftoff is None:
            x += m.tas_mps * DT
            if not m.on_ground:
                liftoff, stick_at_liftoff = m.ias_mps, cmd.pitch
                t_lo = t
        elif t - t_lo > 20:
            climb.append((m.climb_rate_mps, m.ias_mps))
    cr = np.mean([c_[0] for c_ in climb[-int(10 / DT):]]) / FPM_TO_MPS
    v = np.mean([c_[1] for c_ in climb[-int(10 / DT):]]) / KT_TO_MPS
    roll_ok = (350 * 0.8 <= x <= 420 * 1.2) if mass == "mtom" else (250 < x < 420)
    verdict(liftoff is not None and 68 <= liftoff / KT_TO_MPS <= 82 and roll_ok and cr > 900,
            f"takeoff: 0.3 aft stick from 70 KIAS lifts off at {liftoff / KT_TO_MPS:.1f} KIAS after a {x:.0f} m "
            f"ground roll ({fm.mass_kg:.0f} kg), then {cr:.0f} fpm at {v:.0f} KIAS, 8 deg nose up, gear up "
            f"(targets: lift-off 68-82 KIAS with moderate back pressure, ground roll 350-420 m +-20 % at MTOM "
            f"(less when lighter), climb > 900 fpm)")


def _touchdown(sink_fpm: float, mass: str):
    """My touchdown: from 31 m on the glide that gives the sink rate at 62 KIAS (flaps LDG), no flare:
    the stick holds the vertical speed to the ground (P + I on the climb rate, q damping: it cancels
    the ground effect, which at a held attitude turns a 170 fpm glide into a 40 fpm arrival), the power
    the airspeed; where idle cannot hold the glide it is trimmed on a 3 deg glide and the stick and
    idle make the rest. The aim is corrected until the rate at contact is within 5 fpm. At contact:
    idle, the stick frozen. Peaks over 3 s after the contact."""
    from motionbridge.flightmodel.errors import TrimError

    payload = dict(default=(), mtom=(90, 90, 90, 90, 0, 14))[mass]
    fuel = dict(default=(), mtom=(79, 79))[mass]
    aim = sink_fpm
    v = 62 * KT_TO_MPS
    best = None
    for _ in range(6):
        hold_vs = False
        gamma = -math.asin(aim * FPM_TO_MPS / v)
        for g_try in (gamma, math.radians(-3.0)):
            p = replace(P, payload_kg=payload, fuel_kg=fuel,
                        cruise=AirStart(altitude_m=31.0, ias_mps=v, gamma_rad=g_try, flaps=2, gear=1,
                                        terrain_elevation_m=0.0))
            fm = FlightModel(p)
            try:
                m = fm.start("cruise")
                break
            except TrimError:
                hold_vs = True
        c = fm.trim_command
        th0 = float(m.euler_rad[1])
        e_i = 0.0
        t_c = None
        rec = []
        cmd = c
        for _ in range(int(60 / DT)):
            if t_c is None:
                e = m.climb_rate_mps + aim * FPM_TO_MPS          # > 0: sinking slower than aimed
                e_i = clip(e_i - 0.08 * e * DT)
                pitch = clip(c.pitch + e_i - 0.12 * e - 0.6 * m.omega_B_radps[1])
                thr = 0.0 if hold_vs else clip(c.throttle + 0.1 * (v - m.ias_mps), 0.0, 1.0)
                cmd = replace(c, pitch=pitch, throttle=thr)
                cmd = replace(cmd, roll=clip(-m.euler_rad[0] - 0.3 * m.omega_B_radps[0]))
            else:
                cmd = replace(cmd, throttle=0.0)
            m = fm.step(cmd)
            if t_c is None and m.on_ground:
                t_c, vs = m.t_s, -m.climb_rate_mps / FPM_TO_MPS
            if t_c is not None:
                rec.append((m.load_factor, -m.f_pilot_B_mps2[2] / G0_MPS2, float(np.linalg.norm(m.f_pilot_B_mps2)),
                            m.on_ground))
                if m.t_s - t_c > 3.0:
                    break
        if t_c is None:
            continue
        if DEBUG:
            print(f"    aim {aim:.0f} fpm -> {vs:.0f} fpm ({'vs hold' if hold_vs else 'attitude'})")
        if best is None or abs(vs - sink_fpm) < abs(best[0] - sink_fpm):
            best = (vs, rec, fm.mass_kg, [e.kind for e in fm.events], hold_vs)
        if abs(vs - sink_fpm) <= 5.0:
            break
        aim = min(1.6 * sink_fpm, max(0.5 * sink_fpm, aim + 0.9 * (sink_fpm - vs)))
    vs, rec, mass_kg, events, hold_vs = best
    a = np.array(rec, dtype=float)
    return dict(sink=vs, n_cg=a[:, 0].max(), n_pilot=a[:, 1].max(), f_abs=a[:, 2].max(),
                bounce=bool((a[:, 3] < 0.5).any()), mass=mass_kg, events=events,
                technique="idle, trimmed 3 deg" if hold_vs else "trimmed on the glide")


def touchdown() -> None:
    """Touchdowns without a flare at 120-570 fpm at the default mass and at 1785 kg; the target is the
    oleo's energy figure n = 1 + v^2 / (2 g eta s), s = 0.30 m, eta = 0.8 (README "Landing gear"),
    1.2-1.5 g at 170-284 fpm, below 3.8 g, no bounce."""
    for mass in ("default", "mtom"):
        for fpm in (120, 170, 284, 400, 570):
            r = _touchdown(fpm, mass)
            if r is None:
                verdict(False, f"touchdown {fpm} fpm ({mass}): no touchdown flown")
                continue
            v = r["sink"] * FPM_TO_MPS
            target = 1.0 + v * v / (2 * G0_MPS2 * 0.8 * 0.30)
            band = (1.2 <= r["n_cg"] <= 1.5) if 165 <= r["sink"] <= 290 else True
            verdict(abs(r["n_cg"] - target) < 0.2 and abs(r["n_pilot"] - target) < 0.25 and band and not r["bounce"]
                    and r["n_cg"] < 3.8,
                    f"touchdown {r['sink']:.0f} fpm, {r['mass']:.0f} kg, no flare: n {r['n_cg']:.2f} at the CG, "
                    f"{r['n_pilot']:.2f} at the pilot, |f| {r['f_abs']:.1f} m/s^2, bounce {r['bounce']} "
                    f"(target n {target:.2f} +-0.2, 1.2-1.5 at 170-284 fpm), {r['technique']}, events {r['events']}")


def _R_BN(phi: float, th: float, psi: float) -> np.ndarray:
    """Body from north-east-down (ZYX Euler)."""
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th), math.cos(psi), math.sin(psi)
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


def turn() -> None:
    """A level 60 deg turn at 120 KIAS (power holds the speed, the stick the altitude, the rudder the
    ball). The specific force is checked against the flight path's own kinematics, f = R_BN (dv/dt -
    g_local e_down) from JSBSim's north-east-down velocity differentiated; its magnitude against
    g_local / cos(bank) (a level turn; the lift's bank differs from the Euler bank by the angle of
    attack's share, so within 0.03); n at the CG is -f_z / G0 (the issue measured 1.988)."""
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=1524.0, ias_mps=120 * KT_TO_MPS)))
    m = fm.start("cruise")
    c = fm.trim_command
    h0, v0 = m.altitude_m, m.ias_mps
    p_i = a_i = t_i = y_i = 0.0
    rec = []
    for k in range(int(90 / DT)):
        t = k * DT
        phi_t = math.radians(60.0) * min(1.0, t / 8.0)
        e_phi = phi_t - m.euler_rad[0]
        a_i = clip(a_i + 0.5 * e_phi * DT)
        roll = clip(a_i + 2.0 * e_phi - 0.5 * m.omega_B_radps[0])
        e_h = h0 - m.altitude_m
        p_i = clip(p_i + 0.004 * e_h * DT)
        pitch = clip(c.pitch + p_i + 0.01 * e_h - 0.06 * m.climb_rate_mps - 0.8 * m.omega_B_radps[1]
                     + 0.17 * (1 / math.cos(phi_t) - 1))
        e_v = v0 - m.ias_mps
        t_i = clip(t_i + 0.02 * e_v * DT, -1, 1)
        thr = clip(c.throttle + t_i + 0.05 * e_v, 0.0, 1.0)
        y_i = clip(y_i + 2.0 * m.beta_rad * DT)                 # the ball in the middle: no sideslip
        m = fm.step(replace(c, roll=roll, pitch=pitch, throttle=thr, yaw=clip(y_i + 4.0 * m.beta_rad)))
        v_ned = np.array([fm.fdm["velocities/v-north-fps"], fm.fdm["velocities/v-east-fps"],
                          fm.fdm["velocities/v-down-fps"]]) * FT_TO_M
        f_cg = np.array([m.f_pilot_B_mps2[0], m.f_pilot_B_mps2[1], -m.load_factor * G0_MPS2])
        rec.append((t, *v_ned, *m.euler_rad, *f_cg, m.load_factor, m.g_local_mps2, m.climb_rate_mps, m.ias_mps))
    a = np.array(rec)
    acc = np.gradient(a[:, 1:4], DT, axis=0)
    sel = np.where(a[:, 0] > 60)[0]
    f_kin = np.mean([_R_BN(*a[i, 4:7]) @ (acc[i] - np.array([0.0, 0.0, a[i, 11]])) for i in sel], axis=0)
    f_mod = np.mean([np.array([0.0, 0.0, a[i, 9]]) for i in sel], axis=0)
    n = float(a[sel, 10].mean())
    phi = float(a[sel, 4].mean())
    g = float(a[sel, 11].mean())
    f_mag = float(np.mean([np.linalg.norm(_R_BN(*a[i, 4:7]) @ (acc[i] - np.array([0, 0, a[i, 11]]))) for i in sel]))
    vs = float(a[sel, 12].mean())
    err_z = abs(f_kin[2] - f_mod[2])
    verdict(err_z < 0.02 and abs(f_mag / g - 1 / math.cos(phi)) < 0.03 and abs(vs) < 0.3,
            f"60 deg turn at {a[sel, 13].mean() / KT_TO_MPS:.1f} KIAS: bank {deg(phi):.2f} deg, n {n:.3f} at the CG, "
            f"body-z specific force {f_mod[2]:.3f} m/s^2 against the flight path's {f_kin[2]:.3f}, |f| / g_local "
            f"{f_mag / g:.3f} against 1/cos(bank) {1 / math.cos(phi):.3f}, climb {vs / FPM_TO_MPS:+.1f} fpm "
            f"(targets: f within 0.02 m/s^2 of the kinematics, |f|/g within 0.03)")


def limits() -> None:
    """Over-g (full aft stick at 150 KIAS), overspeed (a dive at full power), a stall (power idle, the
    stick held aft), a crash (a dive into the ground), a gear-up landing: each a named event with
    the time since the start."""
    fm = FlightModel(P)
    fm.start("cruise")
    fm.run_for(3.0, replace(fm.trim_command, pitch=1.0))
    og = [e for e in fm.events if e.kind == "over_g"]
    verdict(bool(og) and og[0].data["load_factor"] > 3.8 and 0 < og[0].t_s < 3,
            f"over-g: {og[0].kind if og else 'none'} at t={og[0].t_s if og else float('nan'):.3f} s, "
            f"n {og[0].data.get('load_factor', float('nan')) if og else float('nan'):.2f} (target event above 3.8 g)")
    fm = FlightModel(P)
    fm.start("cruise")
    c = replace(fm.trim_command, pitch=-0.15, throttle=1.0)
    ov = None
    for _ in range(int(60 / DT)):
        m = fm.step(c)
        ov = next((e for e in m.events if e.kind == "overspeed"), None)
        if ov:
            break
    verdict(ov is not None and ov.data["ias_kt"] > 194 and m.ias_mps / KT_TO_MPS < 200,
            f"overspeed: {'event' if ov else 'none'} at t={ov.t_s if ov else float('nan'):.2f} s, "
            f"{ov.data['ias_kt'] if ov else float('nan'):.1f} KIAS (target: flagged on passing V_NE 194 KIAS)")
    # stall: trimmed at 80 KIAS, idle, the stick holds the altitude until the wing stalls (the FAR
    # 23.201 entry); the published 64 KIAS at 1785 kg (the model's 62.6) scales with sqrt(mass n)
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=1524.0, ias_mps=80 * KT_TO_MPS)))
    m = fm.start("cruise")
    c = replace(fm.trim_command, throttle=0.0)
    h0 = m.altitude_m
    p_i = 0.0
    st = None
    for _ in range(int(120 / DT)):
        e_h = h0 - m.altitude_m
        p_i = clip(p_i + 0.004 * e_h * DT)
        m = fm.step(replace(c, pitch=clip(c.pitch + p_i + 0.02 * e_h - 0.05 * m.climb_rate_mps
                                          - 0.5 * m.omega_B_radps[1]),
                            roll=clip(-m.euler_rad[0] - 0.3 * m.omega_B_radps[0])))
        st = next((e for e in m.events if e.kind == "stall"), None)
        if st:
            break
    v_1g = 62.6 * math.sqrt(fm.mass_kg / 1785.0 * max(m.load_factor, 0.1))
    v_ev = m.ias_mps / KT_TO_MPS
    verdict(st is not None and abs(v_ev - v_1g) < 3.0,
            f"stall (level, idle, {fm.mass_kg:.0f} kg): {'event' if st else 'none'} at t={st.t_s if st else float('nan'):.2f} s, "
            f"{v_ev:.1f} KIAS, n {m.load_factor:.2f}, alpha {deg(m.alpha_rad):.1f} deg (target: flagged within 3 kt of "
            f"the stall speed {v_1g:.1f} KIAS, 62.6 KIAS x sqrt(mass/1785 kg x n))")
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=300.0, ias_mps=70.0, terrain_elevation_m=0.0)))
    fm.start("cruise")
    c = replace(fm.trim_command, pitch=-0.4)
    err = None
    try:
        for _ in range(int(60 / DT)):
            fm.step(c)
    except FlightModelError as exc:
        err = exc
    kinds = [e.kind for e in fm.events]
    verdict(err is not None and err.reason == "crash" and kinds[-1] == "crash",
            f"crash: a 0.4 push into the ground from 1000 ft: FlightModelError reason "
            f"{err.reason if err else None!r} at t={err.t_s if err else float('nan'):.2f} s, events {kinds} "
            f"(target reason 'crash', last event crash)")
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=31.0, ias_mps=34.0, gamma_rad=-0.03, flaps=2, gear=0,
                                                terrain_elevation_m=0.0)))
    m = fm.start("cruise")
    c = fm.trim_command
    for _ in range(int(60 / DT)):
        m = fm.step(c)
        if m.on_ground:
            break
    gu = [e for e in fm.events if e.kind == "gear_up_contact"]
    verdict(bool(gu) and m.on_ground and not m.on_wheels,
            f"gear-up landing: {[(e.kind, e.data.get('contact'), round(e.t_s, 2)) for e in gu]}, on_ground "
            f"{m.on_ground}, on_wheels {m.on_wheels} (target gear_up_contact event, not on the wheels)")


def gravity() -> None:
    """Level flight: |f_pilot| equals the model's own gravity; with the correction a cueing that removes
    standard gravity sees zero sustained kinematic acceleration."""
    fm = FlightModel(P)
    fm.start("cruise")
    raw, cue = [], []
    for _ in range(int(60 / DT)):
        m = fm.step(fm.trim_command)
        e_g = gravity_direction_B(m.euler_rad)
        raw.append(m.f_pilot_B_mps2 + G0_MPS2 * e_g)
        cue.append(m.f_pilot_B_mps2 + standard_gravity_correction_B_mps2(m) + G0_MPS2 * e_g)
    raw, cue = np.mean(raw, axis=0), np.mean(cue, axis=0)
    along = float(cue @ gravity_direction_B(m.euler_rad))
    print(f"  (gravity: mean cue {np.array2string(cue, precision=5)} m/s^2, along gravity {along:+.5f})")
    verdict(abs(along) < 2e-3 and float(np.linalg.norm(cue)) < 0.035,
            f"gravity: g_local {m.g_local_mps2:.4f} m/s^2; level flight hands off, 60 s mean kinematic acceleration "
            f"seen by a cueing removing G0: {np.linalg.norm(raw):.4f} m/s^2 uncorrected, {np.linalg.norm(cue):.5f} m/s^2 "
            f"with the flight model's gravity (target: along gravity < 0.002, all of it below perception, 0.035)")


def flyjson() -> None:
    """``motionbridge fly --json`` on a script of my own: a pull, a left engine cut by the script; the
    fields the issue asks for."""
    with tempfile.TemporaryDirectory() as d:
        s = Path(d) / "mine.csv"
        s.write_text("t_s,pitch,throttle_left,throttle_right,fail_left\n0,0,0.7,0.7,0\n2,0,0.7,0.7,0\n"
                     "2.05,0.9,0.7,0.7,0\n3.5,0.9,0.7,0.7,0\n3.6,0,0.7,0.7,0\n6,0,1,1,0\n6.01,0,1,1,1\n12,0,1,1,1\n")
        out = subprocess.run([sys.executable, "-m", "motionbridge", "fly", "--script", str(s), "--json"],
                             capture_output=True, text=True)
        r = json.loads(out.stdout)
    kinds = {e["event"]: e["t_s"] for e in r["events"]}
    ok = (len(r["f_pilot_min_mps2"]) == 3 and len(r["f_pilot_max_mps2"]) == 3 and r["peak_load_factor"] > 3.0
          and "over_g" in kinds and 2.0 < kinds["over_g"] < 3.6 and "engine_failed" in kinds
          and abs(kinds["engine_failed"] - 6.01) < 0.02 and r["final"]["on_ground"] is False
          and r["final"]["on_wheels"] is False and abs(r["final"]["t_s"] - 12.0) < 0.01)
    verdict(ok, f"fly --json: f_pilot_min_mps2 {np.round(r['f_pilot_min_mps2'], 2).tolist()}, f_pilot_max_mps2 "
                f"{np.round(r['f_pilot_max_mps2'], 2).tolist()}, peak_load_factor {r['peak_load_factor']:.2f}, "
                f"events {[(e['event'], round(e['t_s'], 2)) for e in r['events']]}, final on_ground "
                f"{r['final']['on_ground']} on_wheels {r['final']['on_wheels']} t_s {r['final']['t_s']:.2f} "
                f"(targets: three numbers each, over-g in the pull 2-3.6 s, the failure at 6.01 s script time)")


ITEMS = {"cruise": cruise, "frame": frame, "enginecut": enginecut, "vmca": vmca, "takeoff": takeoff,
         "touchdown": touchdown, "turn": turn, "limits": limits, "gravity": gravity, "flyjson": flyjson}

if __name__ == "__main__":
    for name in sys.argv[1:] or list(ITEMS):
        ITEMS[name]()
    print(f"{len(FAILS)} failed" if FAILS else "all passed")
    sys.exit(1 if FAILS else 0)
