"""Flight model wrapper: loading, starts, SI boundary, control signs, failure detection, `fly` CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from motionbridge.cli import main
from motionbridge.config import ConfigError, load_config
from motionbridge.conventions import FT_TO_M, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel import (
    AircraftNotFoundError, FlightModel, FlightModelError, FlightModelParams, PilotCommand, TrimError,
    find_aircraft, flightmodel_params, jsbsim_controls,
)
from motionbridge.flightmodel.motion import PROPERTIES, motion_from_properties


@pytest.fixture(scope="module")
def cruise():
    fm = FlightModel(FlightModelParams())
    m = fm.start("cruise")
    return fm, m


def test_defaults_build_and_bad_values_are_config_errors(tmp_path):
    p = flightmodel_params(load_config())
    assert p.aircraft == "DA42" and p.rate_hz == 120.0 and p.start == "cruise"
    bad = tmp_path / "bad.toml"
    bad.write_text("[flightmodel]\nrate_hz = 5000.0\n")
    with pytest.raises(ConfigError, match="rate_hz"):
        flightmodel_params(load_config(bad))
    bad.write_text("[flightmodel.cruise]\nias_mps = -3.0\n")
    with pytest.raises(ConfigError, match="ias_mps"):
        flightmodel_params(load_config(bad))


def test_aircraft_lookup_project_then_jsbsim():
    assert find_aircraft("DA42").source == "project"
    assert find_aircraft("c310").source == "jsbsim"
    with pytest.raises(AircraftNotFoundError, match="'NoSuchPlane' not found"):
        find_aircraft("NoSuchPlane")
    with pytest.raises(AircraftNotFoundError):
        FlightModel(FlightModelParams(aircraft="NoSuchPlane"))


def test_broken_aircraft_file_is_a_load_error(tmp_path):
    (tmp_path / "Broken").mkdir()
    (tmp_path / "Broken" / "Broken.xml").write_text("<fdm_config name='x'><metrics></fdm_config>")
    with pytest.raises(FlightModelError) as info:
        FlightModel(FlightModelParams(aircraft="Broken", aircraft_dir=str(tmp_path)))
    assert info.value.reason == "load"


def test_trimmed_cruise_state_and_specific_force(cruise):
    fm, m = cruise
    assert abs(m.ias_mps - 150 * KT_TO_MPS) < 0.1
    assert abs(m.altitude_m - 5000 * FT_TO_M) < 1.0
    assert abs(m.climb_rate_mps) < 0.1
    # steady level flight: the pilot feels about (0, 0, -g) in body axes (x gets g sin(theta))
    f = m.f_pilot_B_mps2
    assert abs(f[2] + G0_MPS2) < 0.1
    assert abs(f[0] - G0_MPS2 * math.sin(m.euler_rad[1])) < 0.05
    assert abs(f[1]) < 0.05
    assert np.max(np.abs(m.omega_B_radps)) < 2e-3
    assert abs(m.load_factor - 1.0) < 0.01
    # and it stays trimmed with the stick centred
    fm2 = FlightModel(FlightModelParams())
    fm2.start("cruise")
    m2 = fm2.run_for(10.0, fm2.trim_command)
    assert abs(m2.ias_mps - m.ias_mps) < 0.5 and abs(m2.altitude_m - m.altitude_m) < 5.0
    assert abs(m2.euler_rad[0]) < 0.035   # the spiral mode drifts slowly, as in the aircraft


def test_si_conversion_in_one_place_matches_jsbsim(cruise):
    fm, m = cruise
    fdm = fm.fdm
    assert m.tas_mps == pytest.approx(fdm["velocities/vtrue-fps"] * FT_TO_M, rel=1e-9)
    assert m.altitude_m == pytest.approx(fdm["position/h-sl-meters"], rel=1e-9)
    # the specific force at the CG is this frame's total force over the mass (no gravity); in steady
    # flight JSBSim's own (one frame late) a-pilot agrees with the eye-point value
    f_cg_z = fdm["forces/fbz-total-lbs"] / fdm["inertia/mass-slugs"] * FT_TO_M
    assert m.load_factor == pytest.approx(-f_cg_z / G0_MPS2, rel=1e-12)
    assert m.f_pilot_B_mps2[2] == pytest.approx(fdm["accelerations/a-pilot-z-ft_sec2"] * FT_TO_M, rel=1e-4)
    assert m.euler_rad[1] == pytest.approx(math.radians(fdm["attitude/theta-deg"]), abs=1e-12)


def test_motion_rejects_wrong_length_and_reports_nan():
    with pytest.raises(ValueError, match="property values"):
        motion_from_properties([0.0] * 3, PilotCommand())
    values = [0.0] * len(PROPERTIES)
    values[PROPERTIES.index("inertia/mass-slugs")] = 100.0
    assert motion_from_properties(values, PilotCommand()).finite() == (True, "")
    values[PROPERTIES.index("velocities/vc-kts")] = float("nan")
    assert motion_from_properties(values, PilotCommand()).finite() == (False, "ias_mps")
    values[PROPERTIES.index("accelerations/qdot-rad_sec2")] = float("nan")
    # q' enters the eye-point specific force (q' x r), which is reported first
    assert motion_from_properties(values, PilotCommand()).finite() == (False, "f_pilot_B_mps2")


def test_sign_mapping_is_one_function():
    c = jsbsim_controls(PilotCommand(pitch=1.0, roll=0.5, yaw=0.25, throttle=0.3, flaps=2, gear=0),
                        (0.0, 0.5, 1.0), 2)
    assert c["fcs/elevator-cmd-norm"] == -1.0      # stick aft -> JSBSim nose-up command
    assert c["fcs/aileron-cmd-norm"] == 0.5
    assert c["fcs/rudder-cmd-norm"] == -0.25        # right pedal -> JSBSim nose-right (negative)
    assert c["fcs/throttle-cmd-norm[1]"] == 0.3 and c["fcs/flap-cmd-norm"] == 1.0 and c["gear/gear-cmd-norm"] == 0.0


def _response(cmd_kw, seconds=0.25):
    fm = FlightModel(FlightModelParams())
    m0 = fm.start("cruise")
    cmd = replace(fm.trim_command, **cmd_kw)
    ms = [fm.step(cmd) for _ in range(int(seconds * 120))]
    return m0, ms


def test_stick_aft_pitches_nose_up_and_loads_up():
    m0, ms = _response({"pitch": 0.5})
    # conventions: pitch nose-up positive: q' > 0 at once, q > 0, and the normal load factor grows
    assert max(m.omega_d1_B_radps2[1] for m in ms[:10]) > 0.5
    assert ms[-1].omega_B_radps[1] > 0.05
    assert max(m.load_factor for m in ms) > m0.load_factor + 0.5
    # the pilot is pressed into the seat: specific force z more negative
    assert min(m.f_pilot_B_mps2[2] for m in ms) < m0.f_pilot_B_mps2[2] - 4.0
    m0, ms = _response({"pitch": -0.3})
    assert ms[-1].omega_B_radps[1] < -0.03 and min(m.load_factor for m in ms) < m0.load_factor - 0.3


def test_stick_right_rolls_right_and_right_pedal_yaws_right():
    _, ms = _response({"roll": 0.5})
    assert ms[-1].omega_B_radps[0] > 0.1
    _, ms = _response({"yaw": 0.5}, seconds=0.5)
    assert ms[-1].omega_B_radps[2] > 0.01


def test_approach_and_runway_starts():
    fm = FlightModel(FlightModelParams())
    m = fm.start("approach")
    assert abs(m.ias_mps - 90 * KT_TO_MPS) < 0.1
    assert m.climb_rate_mps == pytest.approx(-m.tas_mps * math.sin(0.05236), abs=0.1)
    assert fm.trim_command.flaps == 1 and fm.trim_command.gear == 1
    with pytest.raises(FlightModelError, match="once per FlightModel"):
        fm.start("runway")
    fm = FlightModel(FlightModelParams())
    m = fm.start("runway")
    assert abs(m.height_agl_m) < 2.0 and m.ias_mps < 0.5
    assert m.f_pilot_B_mps2[2] == pytest.approx(-G0_MPS2, abs=0.1)
    # parking brake holds at idle; full power releases it and the aircraft rolls
    m1 = fm.run_for(2.0, fm.trim_command)
    assert m1.ias_mps < 0.5
    m2 = fm.run_for(5.0, replace(fm.trim_command, throttle=1.0))
    assert m2.ias_mps > 5.0


def test_jsbsim_own_aircraft_loads_and_steps():
    fm = FlightModel(FlightModelParams(aircraft="c310", flap_detents_norm=(0.0, 0.333, 1.0)))
    m = fm.start("runway")
    assert fm.n_engines == 2 and m.f_pilot_B_mps2[2] == pytest.approx(-G0_MPS2, abs=0.2)
    m = fm.run_for(1.0, fm.trim_command)
    assert m.finite()[0]


def test_trim_failure_is_a_clear_error():
    params = FlightModelParams(trim=replace(FlightModelParams().trim, max_time_s=2.0))
    with pytest.raises(TrimError, match="did not settle"):
        FlightModel(params).start("cruise")


def test_nan_inside_jsbsim_is_detected_not_passed_on(cruise):
    fm = FlightModel(FlightModelParams())
    fm.start("cruise")
    fm.fdm["fcs/elevator-cmd-norm"] = float("nan")
    fm.fdm["fcs/pitch-trim-cmd-norm"] = float("nan")
    with pytest.raises(FlightModelError) as info:
        for _ in range(240):
            fm._run()
            fm.check(fm._read(fm.trim_command))
    assert info.value.reason in ("non_finite", "divergence", "jsbsim")


def test_divergence_limits_trip():
    params = FlightModelParams(limits=replace(FlightModelParams().limits, max_rate_radps=0.05))
    fm = FlightModel(params)
    fm.start("cruise")
    with pytest.raises(FlightModelError, match="body rate") as info:
        fm.run_for(2.0, replace(fm.trim_command, pitch=1.0))
    assert info.value.reason == "divergence" and info.value.t_s is not None


def test_step_before_start_is_an_error():
    with pytest.raises(FlightModelError, match="before start"):
        FlightModel(FlightModelParams()).step(PilotCommand())


@pytest.mark.parametrize("rate", [60.0, 1000.0])
def test_configurable_rate(rate):
    fm = FlightModel(FlightModelParams(rate_hz=rate))
    fm.start("cruise")
    t0 = fm.t_s
    fm.step(fm.trim_command)
    assert fm.t_s - t0 == pytest.approx(1.0 / rate, rel=1e-9)


def test_fly_cli_pull_aft_json_and_record_replay(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    assert main(["fly", "--script", "pull_aft", "--json", "--record", str(rec)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("start", "min_load_factor", "max_load_factor", "max_pitch_deg", "min_pitch_deg", "final", "ok"):
        assert key in out
    assert out["ok"] is True
    assert out["max_load_factor"] > 2.0 and out["max_pitch_deg"] > out["start"]["pitch_deg"] + 5.0
    assert set(out["final"]) == {"airspeed_kias", "altitude_ft", "pitch_deg", "roll_deg", "t_s", "on_ground",
                                 "on_wheels"}
    # the recording replays to the same flight
    assert main(["fly", "--script", str(rec), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["max_load_factor"] == pytest.approx(out["max_load_factor"], rel=1e-6)
    assert again["final"]["altitude_ft"] == pytest.approx(out["final"]["altitude_ft"], rel=1e-6)


def test_fly_cli_user_errors(tmp_path, capsys):
    assert main(["fly", "--script", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,elevator\n0,0\n")
    assert main(["fly", "--script", str(bad)]) == 2
    assert "unknown column 'elevator'" in capsys.readouterr().err
    cfg = tmp_path / "c.toml"
    cfg.write_text('[flightmodel]\naircraft = "NoSuchPlane"\n')
    assert main(["fly", "--script", "pull_aft", "--config", str(cfg)]) == 2
    assert "not found" in capsys.readouterr().err


def test_fly_cli_runway_takeoff_text(capsys):
    assert main(["fly", "--script", "takeoff", "--start", "runway"]) == 0
    out = capsys.readouterr().out
    assert "max_load_factor" in out and "ok" in out
