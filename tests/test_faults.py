"""Fault scenarios in closed loop (offline, seeded, through the virtual CAN bus): detection within each
scenario's bound, the path taken, the end state and the bounds on the platform's true motion.

Every scenario of the issue's list is asserted here (thirteen). The valve stuck fully open is detected,
isolated (its supply shut off and vented: the node's own descent on the other six starts at once) and
lands parked within every bound; it has its own test for the isolation path. The middle cylinder's valve
stuck open (``EXTRA_SCENARIOS``) is not yet safe (docs/safety.md): its test asserts what holds today.
"""

import math

import numpy as np
import pytest

from motionbridge.faults import (DESCENT_ACC_MAX_MPS2, DESCENT_JERK_MAX_MPS3, IMPACT_SPEED_MAX_MPS, SCENARIOS,
                                 BusFault, run_all, run_scenario)

SAFE_NOW = tuple(s.name for s in SCENARIOS if s.name != "valve_stuck_open")
EXPECTED_FAULT = {"sensor_burst_20ms": "sensors_stale", "supply_falls_to_4bar": "supply_low",
                  "flight_model_nan": "flight_model", "jsbsim_raises": "flight_model", "overrun_storm": "overruns",
                  "sensor_stream_lost": "sensors_stale", "encoder_stuck": "encoder_stuck",
                  "pressure_full_scale": "pressure_sensor", "can_bus_off": "can_bus_off",
                  "node_command_stream_lost": "node_timeout"}
#: only these faults may follow the injected one (a second monitor must not fire on the descent itself)
ALLOWED_FAULTS = {"sensor_stream_lost": {"sensors_stale", "sensors_lost"},
                  "can_bus_off": {"can_bus_off", "sensors_stale", "sensors_lost"}}


@pytest.fixture(scope="module")
def results():
    return {r.name: r for r in run_all(SAFE_NOW + ("valve_stuck_open", "valve_stuck_open_middle"), seed=1,
                                       processes=2)}


def test_valve_stuck_open_is_isolated_and_lands_on_the_other_six(results):
    """Isolated from the first frame carrying it, then the node's own descent without cylinder 2 at
    once: parked, no impact, acceleration and jerk within the bounds, Table 1 kept (the heave velocity
    was 0.288 m/s, the manoeuvre's, when the valve stuck)."""
    sc = next(s for s in SCENARIOS if s.name == "valve_stuck_open")
    r = results["valve_stuck_open"]
    assert r.path == sc.expect and r.faults[:2] == ("valve_residual", "valve_isolated")
    assert any("supply isolation of valve(s) [2] requested" in x for x in r.transitions)
    assert r.final_state == "parked"
    assert r.impact_speed_m_s <= IMPACT_SPEED_MAX_MPS
    assert r.peak_acceleration_m_s2 <= DESCENT_ACC_MAX_MPS2
    assert r.peak_jerk_m_s3 <= DESCENT_JERK_MAX_MPS3
    assert r.detected_ms is not None and r.detected_ms <= sc.detect_ms_max
    assert r.limits_ok and r.limit_violations == ()


def test_middle_valve_stuck_open_is_isolated_and_lands_without_impact(results):
    """The extra scenario (docs/safety.md, known limitation): detected, isolated, landed on the six outer
    cylinders without impact. What is not yet met, Table 1's heave velocity during the venting, is the
    strict xfail below: a change that makes it safe shows up there (then move the scenario into SCENARIOS)."""
    r = results["valve_stuck_open_middle"]
    assert r.detected_ms is not None and r.detected_ms <= 100.0
    assert r.faults[:2] == ("valve_residual", "valve_isolated")
    assert any("supply isolation of valve(s) [6] requested" in x for x in r.transitions)
    assert r.final_state == "parked" and r.impact_speed_m_s <= IMPACT_SPEED_MAX_MPS


@pytest.mark.xfail(strict=True, reason="known defect (docs/safety.md): venting the middle cylinder's stuck-open "
                   "valve exceeds Table 1's heave velocity (0.347 m/s against 0.300 m/s)")
def test_middle_valve_stuck_open_lands_within_table1(results):
    r = results["valve_stuck_open_middle"]
    assert r.limits_ok, r.limit_violations


@pytest.mark.parametrize("name", SAFE_NOW)
def test_scenario_is_detected_and_ends_parked_within_the_bounds(results, name):
    sc = next(s for s in SCENARIOS if s.name == name)
    r = results[name]
    assert r.detected_ms is not None and 0.0 < r.detected_ms <= sc.detect_ms_max, (r.detected_ms, sc.detect_ms_max)
    assert r.path == sc.expect
    assert r.final_state == "parked"
    assert r.limits_ok, r.limit_violations
    assert r.impact_speed_m_s <= IMPACT_SPEED_MAX_MPS
    assert r.peak_acceleration_m_s2 <= DESCENT_ACC_MAX_MPS2
    assert r.peak_jerk_m_s3 <= DESCENT_JERK_MAX_MPS3
    if name in EXPECTED_FAULT:
        assert EXPECTED_FAULT[name] in r.faults  # the first fault is the injected one's
        assert r.faults[0] == EXPECTED_FAULT[name]
        assert set(r.faults) <= ALLOWED_FAULTS.get(name, {EXPECTED_FAULT[name]}), r.faults
    # the descent really ran from a moving platform: the true pose moved while engaged
    pose = r.series["pose"]
    t = r.series["t_s"]
    engaged = (t > r.t_fault_s - 1.0) & (t < r.t_fault_s)
    assert np.ptp(pose[engaged, 4]) > math.radians(0.1) or np.ptp(pose[engaged, 2]) > 1e-3


def test_a_single_lost_frame_is_tolerated_without_a_fault(results):
    r = results["sensor_frame_lost"]
    assert r.faults == ()
    assert not any("fault_descent" in x for x in r.transitions)


def test_without_feedback_the_bridge_goes_silent_and_the_node_descends_on_its_own(results):
    for name in ("sensor_stream_lost", "can_bus_off", "node_command_stream_lost"):
        r = results[name]
        assert any("open-loop" in x for x in r.transitions)
        assert any("open-loop descent complete" in x for x in r.transitions)
        # it ends low: the shortest true stroke within 5 mm of its retracted stop, nothing into the cushion
        s = r.series["stroke"][-1]
        assert -0.003 <= s.min() <= 0.005, s.min()
    # where the bridge still sees the node's frames, the landing is seen on the encoders, not a timer
    assert any("landed on the end stops" in x for x in results["node_command_stream_lost"].transitions)


def test_a_stuck_encoder_or_a_bad_pressure_reading_descends_in_closed_loop(results):
    for name in ("encoder_stuck", "pressure_full_scale"):
        r = results[name]
        assert not any("open-loop" in x for x in r.transitions), name
        assert any("descent complete" in x for x in r.transitions)


def test_valve_stuck_open_is_detected_by_the_valve_residual():
    sc = next(s for s in SCENARIOS if s.name == "valve_stuck_open")
    r = run_scenario(sc, seed=1, limit_s=0.2, channel="faults-vso-detect")
    assert r.detected_ms is not None and r.detected_ms <= sc.detect_ms_max
    assert r.faults[0] == "valve_residual" and "valve 2" in " ".join(r.transitions)


def test_estop_descends_to_the_park_pose_then_waits_for_reset(results):
    r = results["estop_fast_manoeuvre"]
    assert any("-> estop: operator e-stop" in x for x in r.transitions)
    assert any("e-stop descent complete" in x for x in r.transitions)
    assert any("estop -> parked: operator: reset" in x for x in r.transitions)


def test_bus_fault_wrapper_drops_what_it_is_told():
    import can

    a = can.Bus(interface="virtual", channel="bf-test", protocol=can.CanProtocol.CAN_FD)
    b = BusFault(can.Bus(interface="virtual", channel="bf-test", protocol=can.CanProtocol.CAN_FD))
    try:
        b.drop_id, b.drop_count = 0x10, 2
        for fid in (0x10, 0x11, 0x10, 0x10):
            a.send(can.Message(arbitration_id=fid, data=b"\x00", is_extended_id=False))
        got = [b.recv(0.1).arbitration_id for _ in range(2)]
        assert got == [0x11, 0x10] and b.recv(0.0) is None and b.dropped == 2
        b.bus_state = "ERROR"
        assert b.state == can.BusState.ERROR
        b.send(can.Message(arbitration_id=0x12, data=b"\x00", is_extended_id=False))
        assert a.recv(0.05) is None  # a bus-off controller transmits nothing
        b.bus_state = "PASSIVE"
        assert b.state == can.BusState.PASSIVE
    finally:
        a.shutdown()
        b.shutdown()
