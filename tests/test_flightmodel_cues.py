"""No false cues from the flight model: the governor at a start, the specific force's frame, gravity,
touchdowns, engine failures, rotation and the limits (docs/flightmodel.md, aircraft/DA42/README.md)."""

import math
import types
from dataclasses import replace

import numpy as np
import pytest

from motionbridge.config import load_config
from motionbridge.conventions import FPM_TO_MPS, FT_TO_M, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel import FlightModel, FlightModelError, PilotCommand, ScriptedInput, flightmodel_params
from motionbridge.flightmodel.motion import gravity_direction_B, local_gravity_mps2
from motionbridge.flightmodel.params import AirStart
from motionbridge.flightmodel.performance import oleo_load_factor, touchdown, vmc

P = flightmodel_params(load_config())


@pytest.fixture(scope="module")
def cruise_60s():
    fm = FlightModel(P)
    m0 = fm.start("cruise")
    c = fm.trim_command
    ms = [fm.step(c) for _ in range(int(60 * P.rate_hz))]
    return fm, m0, ms


def test_the_governor_follows_the_fadec_schedule_from_the_first_frame(cruise_60s):
    """The FADEC's rpm schedule (1300 rpm at idle to 2300 at full load, DA42.xml) holds in flight,
    not only in the trim: a host's propeller-lever command of 1 no longer drives it to 2300 rpm."""
    fm, m0, ms = cruise_60s
    lever = fm.trim_command.throttle
    for i in range(2):
        assert fm.fdm[f"propulsion/engine[{i}]/propeller-rpm"] == pytest.approx(1300 + 1000 * lever, abs=15)
    # the first second: no surge cue (it swung from -3.4 to +2.1 m/s^2 when the governor jumped)
    fx = np.array([m.f_pilot_B_mps2[0] for m in ms[:int(P.rate_hz)]])
    assert np.ptp(fx) < 0.02 and abs(fx.mean() - m0.f_pilot_B_mps2[0]) < 0.02


def test_a_trimmed_cruise_holds_hands_off_for_60_s(cruise_60s):
    fm, m0, ms = cruise_60s
    dh_ft = max(abs(m.altitude_m - m0.altitude_m) for m in ms) / FT_TO_M
    dv_kt = max(abs(m.ias_mps - m0.ias_mps) for m in ms) / KT_TO_MPS
    bank_deg = max(abs(m.euler_rad[0]) for m in ms) * 180 / math.pi
    dpsi_deg = abs(math.remainder(ms[-1].euler_rad[2] - m0.euler_rad[2], 2 * math.pi)) * 180 / math.pi
    assert dh_ft < 5.0 and dv_kt < 0.5 and bank_deg < 0.5 and dpsi_deg < 1.0, (dh_ft, dv_kt, bank_deg, dpsi_deg)


def test_every_field_of_a_motion_belongs_to_the_same_frame():
    """On a stick step the pitch acceleration and the specific force change in the same frame
    (JSBSim's own a-pilot and Nz follow one frame later: FGAuxiliary runs before FGAccelerations)."""
    fm = FlightModel(P)
    fm.start("cruise")
    c = fm.trim_command
    qd, fz, nz, jsb_fz = [], [], [], []
    for k in range(30):
        m = fm.step(c if k < 10 else replace(c, pitch=0.5))
        qd.append(m.omega_d1_B_radps2[1])
        fz.append(m.f_pilot_B_mps2[2])
        nz.append(m.load_factor)
        jsb_fz.append(fm.fdm["accelerations/a-pilot-z-ft_sec2"] * FT_TO_M)
    first = lambda x: int(np.argmax(np.abs(np.diff(x)) > 0.05)) + 1   # noqa: E731
    assert first(qd) == 10
    assert first(fz) == 10 and first(nz / np.float64(0.1)) == 10
    assert first(jsb_fz) == 11
    # the same numbers, one frame apart (the centripetal term differs by this frame's rate change)
    assert np.max(np.abs(np.array(fz[:-1]) - np.array(jsb_fz[1:]))) < 0.05


def test_level_flight_gives_zero_sustained_cue(cruise_60s):
    """The cueing removes standard gravity; the runtime re-references the specific force to it
    with the flight model's own gravity (AircraftMotion.g_local_mps2), so level flight is exactly
    (0, 0, -G0) in the cueing's frame and the platform stays at neutral."""
    from motionbridge.cueing import MotionCueing, params_from_config
    from motionbridge.cueing.limiter import StrokeGuard
    from motionbridge.platform.geometry import servoflight
    from motionbridge.runtime import Bridge

    fm, m0, ms = cruise_60s
    m = ms[-1]
    # JSBSim's gravitation and the Earth's rotation: g_local is what level flight shows
    g = local_gravity_mps2(fm.fdm["accelerations/gravity-ft_sec2"], fm.fdm["position/radius-to-vehicle-ft"],
                           fm.fdm["position/lat-gc-rad"])
    assert m.g_local_mps2 == g and abs(g - G0_MPS2) > 0.02    # the bias the issue measured exists
    level = m.f_pilot_B_mps2 + m.g_local_mps2 * gravity_direction_B(m.euler_rad)
    # what is left is real: v^2/r of the flight over the Earth (1e-3) and the side force of the
    # sideslip that trims the propellers' torque (7e-3), both below perception (0.035 m/s^2)
    assert np.max(np.abs(level)) < 0.01
    # the consumer: the runtime's cueing block. Tilted as this frame, it is the kinematic
    # acceleration under standard gravity: exactly zero for an exactly level f = -g_local e_g
    exact = replace(m, f_pilot_B_mps2=-m.g_local_mps2 * gravity_direction_B(m.euler_rad))
    ns = types.SimpleNamespace(_blk_motion=(None, None), _blk_motion_prev=(None, None))
    blk = Bridge._motion_block(ns, exact)
    assert np.max(np.abs(blk[0] + G0_MPS2 * gravity_direction_B(m.euler_rad))) < 1e-12
    # wings level, nose level (the cueing's own start): the platform does not move at all
    flat = replace(exact, euler_rad=np.array([0.0, 0.0, m.euler_rad[2]]),
                   f_pilot_B_mps2=np.array([0.0, 0.0, -m.g_local_mps2]))
    blk = Bridge._motion_block(types.SimpleNamespace(_blk_motion=(None, None), _blk_motion_prev=(None, None)), flat)
    geom = servoflight()
    params = params_from_config(load_config())

    def excursion(f):
        mc = MotionCueing(params, geom.neutral_pose, StrokeGuard(geom, params.limits.stroke_margin_m), engaged=True)
        xs = [mc.step(f_pilot_B_mps2=f, omega_B_radps=np.zeros(3), omega_d1_B_radps2=np.zeros(3),
                      euler_rad=flat.euler_rad).x for _ in range(20000)]
        return float(np.max(np.abs(np.array(xs) - geom.neutral_pose)))

    assert excursion(blk[0]) < 1e-9
    # the flight model's level flight fed as it is: the (G0 - g_local) bias moves the platform
    assert excursion(flat.f_pilot_B_mps2) > 1e-5


# The oleo's target (aircraft/DA42/README.md "Landing gear"): 0.30 m of wheel travel before the air
# spring passes twice the static load, efficiency 0.8, n = 1 + v^2 / (2 g eta s).
OLEO_STROKE_M, OLEO_EFFICIENCY = 0.30, 0.8


@pytest.mark.parametrize("fpm", [120, 170, 284, 400, 570])
def test_touchdowns_load_the_cockpit_like_an_oleo(fpm):
    """Flared touchdowns at stated sink rates: the peak load factor at the CG and at the pilot's seat
    within 0.15 g (pilot 0.2 g) of the oleo's energy figure, 1.2-1.5 g in FACTS.md's band (170-284
    fpm), below the 3.8 g limit at the CS-23.473 limit descent velocity, no bounce, no bottoming and
    no force step at contact. The blow-off
    damper before gave 1.69 g at 282 fpm and 4.5 g (bottomed) at 569 fpm; the linear gear before it
    2.5 g at 170 fpm."""
    r = touchdown(P, fpm * FPM_TO_MPS)
    assert abs(r.sink_rate_mps / FPM_TO_MPS - fpm) < 6.0, r.sink_rate_mps / FPM_TO_MPS
    target = oleo_load_factor(r.sink_rate_mps, OLEO_STROKE_M, OLEO_EFFICIENCY)
    assert abs(r.peak_load_factor - target) < 0.15, (r.peak_load_factor, target)
    assert abs(r.peak_load_factor_pilot - target) < 0.2, (r.peak_load_factor_pilot, target)
    if 170 <= fpm <= 284:
        assert 1.2 <= r.peak_load_factor <= 1.5, r.peak_load_factor
    assert r.peak_load_factor < 3.8 and r.peak_f_pilot_mps2 < 3.8 * G0_MPS2
    assert not r.bounced
    assert max(r.max_compression_m) < 0.35          # the main legs never bottom
    # the push builds up through the tyre: no step at the instant of contact. A square-law damper's
    # onset grows as v^2; the blow-off damper before stepped 0.79 m/s^2 in one frame at 171 fpm and
    # 7.65 at 569 fpm (this gear: 0.38 and 4.4)
    v = r.sink_rate_mps
    assert r.max_f_pilot_z_step_mps2 < 1.6 * (v / 1.45) ** 2 + 0.05, (r.max_f_pilot_z_step_mps2, v)
    assert "crash" not in r.events


def test_the_gear_sits_at_a_sane_static_deflection():
    """At rest at the default loading the main legs use about 70 % of their 0.35 m travel (reserve for
    the hard landing above), the nose leg 70 % of its 0.22 m, and the CG sits at the published ride
    height (0.89 m: wheels about 0.97 m below the CG datum line) with the nose level."""
    fm = FlightModel(P)
    fm.start("runway")
    m = fm.run_for(5.0, replace(fm.trim_command, throttle=0.0))
    nose, left, right = (float(fm.fdm[f"gear/unit[{i}]/compression-ft"]) * FT_TO_M for i in range(3))
    assert 0.22 < left < 0.28 and abs(left - right) < 1e-3, (left, right)
    assert 0.12 < nose < 0.17, nose
    assert 0.85 < m.height_agl_m < 0.93, m.height_agl_m
    assert abs(m.euler_rad[1]) < math.radians(2.0), m.euler_rad[1]
    assert abs(m.climb_rate_mps) < 0.01                # settled: no oscillation left after 5 s


def test_a_throttle_per_engine_and_an_engine_failure_from_a_script(tmp_path):
    script = tmp_path / "cut.csv"
    script.write_text("t_s,throttle,throttle_right,fail_left\n0,0.7,0.7,0\n2,0.7,0.7,0\n2.01,0.7,1.0,1\n"
                      "20,0.7,1.0,1\n20.01,0.7,1.0,2\n40,0.7,1.0,2\n")
    fm = FlightModel(P)
    fm.start("cruise")
    pilot = ScriptedInput.from_csv(script, defaults=fm.trim_command)
    fdm = fm.fdm
    ms = []
    for k in range(int(40 * P.rate_hz)):
        ms.append(fm.step(pilot.read((k + 1) / P.rate_hz)))
        if k == int(1 * P.rate_hz):
            assert fdm["fcs/throttle-cmd-norm[0]"] == fdm["fcs/throttle-cmd-norm[1]"] == pytest.approx(0.7)
        if k == int(5 * P.rate_hz):
            assert fdm["fcs/throttle-cmd-norm[1]"] == pytest.approx(1.0)
            assert fdm["fcs/throttle-pos-norm[0]"] < 0.0               # dead: its friction only
            assert fdm["propulsion/engine[0]/thrust-lbs"] < 0.0         # windmilling: drag
            assert fdm["propulsion/engine[0]/propeller-rpm"] > 1000      # the governor holds it
    # the failed left engine yaws and rolls the aircraft left
    i = int(4 * P.rate_hz)
    assert ms[i].euler_rad[2] - ms[int(2 * P.rate_hz)].euler_rad[2] < -0.01
    assert fdm["propulsion/engine[0]/propeller-rpm"] < 100                # feathered: stopped
    kinds = [(e.kind, round(e.t_s, 2)) for e in fm.events]
    assert ("engine_failed", 2.01) in kinds and ("propeller_feathered", 20.01) in kinds, kinds


def test_the_api_fails_an_engine_at_a_time_and_set_running_0_stops_it():
    fm = FlightModel(P)
    fm.start("cruise")
    fm.fail_engine("right", at_t_s=1.0)
    fm.run_for(0.5, fm.trim_command)
    assert fm.engine_states == (0, 0) and fm.fdm["fcs/throttle-pos-norm[1]"] > 0.5
    fm.run_for(1.0, fm.trim_command)
    assert fm.engine_states == (0, 1) and fm.fdm["fcs/throttle-pos-norm[1]"] <= 0.0
    fm.restore_engine("right")
    fm.run_for(2.0, fm.trim_command)
    assert fm.engine_states == (0, 0) and fm.fdm["fcs/throttle-pos-norm[1]"] > 0.5
    fm.fdm["propulsion/engine[0]/set-running"] = 0     # JSBSim's own switch now stops the engine
    fm.run_for(0.1, fm.trim_command)
    assert fm.fdm["fcs/throttle-pos-norm[0]"] <= 0.0
    with pytest.raises(ValueError, match="left' or 'right"):
        fm.fail_engine("centre")


def test_vmca_matches_the_published_68_kias():
    """14 CFR 23.149 conditions: the critical (left) engine windmilling, full power on the other, 5 deg
    of bank towards it, light weight. The DA42 AFM's VMCA is 68 KIAS (FACTS.md; +-10 %)."""
    r = vmc(P, failed="left", payload_kg=(80, 0, 0, 0, 0, 0), fuel_kg=(30, 30))
    assert 61.0 < r.vmc_ias_mps / KT_TO_MPS < 75.0, r.vmc_ias_mps / KT_TO_MPS
    stall = P.envelope.stall_alpha(0.0)
    assert stall > 0


def test_rotation_at_70_kias_with_moderate_back_pressure():
    """With the pitch trim at T/O, 0.3 of aft stick at 70 KIAS lifts the DA42 off below 82 KIAS; the
    T/O trim is the trim that flies V_Y (85 KIAS) hands off."""
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=300.0, ias_mps=85 * KT_TO_MPS)))
    fm.start("cruise")
    assert fm.fdm["fcs/pitch-trim-cmd-norm"] == pytest.approx(P.runway.pitch_trim_norm, abs=0.05)
    fm = FlightModel(P)
    m = fm.start("runway")
    c = replace(fm.trim_command, throttle=1.0)
    liftoff = None
    for _ in range(int(40 * P.rate_hz)):
        m = fm.step(replace(c, pitch=0.3 if m.ias_mps >= 70 * KT_TO_MPS else 0.0))
        if not m.on_ground and m.height_agl_m > 0.9:
            liftoff = m.ias_mps / KT_TO_MPS
            break
    assert liftoff is not None and liftoff < 82.0, liftoff


def test_over_g_overspeed_and_a_crash_are_named_events(tmp_path):
    fm = FlightModel(P)
    fm.start("cruise")
    m = fm.run_for(2.0, replace(fm.trim_command, pitch=1.0))
    over_g = [e for e in fm.events if e.kind == "over_g"]
    assert over_g and over_g[0].data["load_factor"] > 3.8 and 0.0 < over_g[0].t_s < 2.0
    fm = FlightModel(P)
    fm.start("cruise")
    c = replace(fm.trim_command, pitch=-0.12, throttle=1.0)
    for _ in range(int(40 * P.rate_hz)):
        m = fm.step(c)
        if any(e.kind == "overspeed" for e in m.events):
            break
    ev = [e for e in fm.events if e.kind == "overspeed"]
    assert ev and ev[0].data["ias_kt"] > 194.0 and m.ias_mps / KT_TO_MPS > 194.0
    # a dive into the ground: a crash, with the time since the start (not JSBSim's, trim included)
    with pytest.raises(FlightModelError) as info:
        for _ in range(int(120 * P.rate_hz)):
            fm.step(replace(c, pitch=-0.3))
    assert info.value.reason == "crash" and info.value.t_s < 160.0
    assert fm.events[-1].kind == "crash" and fm.events[-1].t_s == info.value.t_s


def test_a_gear_up_belly_landing_is_reported():
    fm = FlightModel(replace(P, cruise=AirStart(altitude_m=31.0, ias_mps=36.0, gamma_rad=-0.02, flaps=2, gear=0)))
    fm.start("cruise")
    c = fm.trim_command
    for _ in range(int(90 * P.rate_hz)):
        m = fm.step(c)
        if m.on_ground:
            break
    assert m.on_ground and not m.on_wheels
    assert any(e.kind == "gear_up_contact" and e.data["contact"] == "BELLY" for e in fm.events), fm.events


def test_fly_json_reports_the_cues_and_events(tmp_path, capsys):
    import json

    from motionbridge.cli import main

    script = tmp_path / "pull.csv"
    script.write_text("t_s,pitch\n0,0\n1,0\n1.05,1\n2.5,1\n2.6,0\n4,0\n")
    rc = main(["fly", "--script", str(script), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["ok"]
    lo, hi = out["f_pilot_min_mps2"], out["f_pilot_max_mps2"]
    assert len(lo) == len(hi) == 3 and lo[2] < -3.8 * G0_MPS2 < hi[2]
    assert out["peak_load_factor"] == out["max_load_factor"] > 3.8
    over = [e for e in out["events"] if e["event"] == "over_g"]
    assert over and 1.0 < over[0]["t_s"] < 2.6 and over[0]["t_end_s"] > over[0]["t_s"]
    assert over[0]["peak"] == pytest.approx(out["max_load_factor"], rel=1e-6)
    assert out["final"]["on_ground"] is False and out["final"]["on_wheels"] is False
    assert out["final"]["t_s"] == pytest.approx(4.0)


def test_script_columns_for_each_engine_replay_through_a_recording(tmp_path):
    from motionbridge.flightmodel import InputRecorder

    trim = PilotCommand(throttle=0.6)
    s = ScriptedInput(np.array([0.0, 1.0]), {"throttle_left": np.array([0.2, 0.4]), "fail_right": np.array([0, 2])},
                      trim)
    c = s.read(0.5)
    assert c.throttles == (pytest.approx(0.3), 0.6) and c.failures == (0, 0)
    assert s.read(1.0).failures == (0, 2)
    path = tmp_path / "rec.csv"
    with InputRecorder(path) as rec:
        for t in (0.0, 0.5, 1.0):
            rec.record(t, s.read(t))
    back = ScriptedInput.from_csv(path, defaults=PilotCommand())
    for t in (0.0, 0.5, 1.0):
        a, b = s.read(t), back.read(t)
        assert a.throttles == pytest.approx(b.throttles) and a.failures == b.failures
    with pytest.raises(ValueError, match="fail_left must be 0"):
        PilotCommand(fail_left=3)
    with pytest.raises(ValueError, match="throttle_right must be None"):
        PilotCommand(throttle_right=1.5)
