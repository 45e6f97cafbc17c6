"""Monitors, the readings that replace a failed sensor's, the supervisor's open-loop descent and the valve
node's two-stage timeout (valves centred, then its own descent), one at a time."""

from types import SimpleNamespace

import numpy as np
import pytest

from motionbridge.config import ConfigError, from_table, load_config
from motionbridge.faults import BusFault
from motionbridge.io.messages import NodeState
from motionbridge.monitors import MonitorParams, Monitors
from motionbridge.platform.geometry import servoflight
from motionbridge.supervisor import State, Supervisor

CFG = load_config()


def test_params_come_from_the_config_and_errors_name_the_field():
    p = MonitorParams.from_config(CFG)
    assert p.sensor_lost_s == pytest.approx(0.1) and p.valve_model_rel_error == pytest.approx(0.3)
    assert p == MonitorParams()  # the shipped table and the dataclass agree
    with pytest.raises(ConfigError, match=r"monitors: valve_model_rel_error must be in \[0\.0, 2\.0\], got 3\.0"):
        from_table(MonitorParams, {"valve_model_rel_error": 3.0}, "monitors")
    with pytest.raises(ConfigError, match=r"monitors: supply_low_ticks"):
        from_table(MonitorParams, {"supply_low_ticks": 0}, "monitors")


def _engaged_supervisor():
    sup = Supervisor(servoflight())
    sup.start(0.0)
    sup.step(0.0, supply_gauge_pa=7e5)
    sup.step(1.0, supply_gauge_pa=7e5)
    assert sup.state is State.PARKED
    assert sup.command("raise", 1.0) is None
    t = 1.0
    while sup.state is not State.NEUTRAL:
        t += 0.01
        sup.step(t)
    assert sup.command("engage", t) is None
    return sup, t


def test_open_loop_descent_lands_then_waits_for_a_rehome():
    sup, t = _engaged_supervisor()
    sup.fault("encoder_stuck", "cylinder 0", t, open_loop=True)
    assert sup.state is State.FAULT_DESCENT and sup.open_loop and not sup.at_rest
    assert "open-loop" in sup.log[-1].reason
    assert sup.command("reset", t) is not None  # refused: estop/reset not allowed in descent
    sup.step(t + 1.0)
    assert sup.state is State.FAULT_DESCENT  # no planned move: it waits for the landing
    sup.open_loop_landed(t + 5.0, "landed")
    assert sup.state is State.PARKED and not sup.open_loop and sup.at_rest and sup.rehome_pending
    assert sup.command("reset", t + 6.0) is None
    assert "pose unknown" in sup.command("raise", t + 6.0)
    low = sup.park + np.array([0, 0, 0.03, 0, 0, 0])
    sup.rehome(low)
    assert not sup.rehome_pending
    out = sup.step(t + 6.1)
    np.testing.assert_allclose(out.x, low)  # the reference starts where the platform is
    assert sup.command("raise", t + 6.2) is None


def test_open_loop_descent_ends_after_its_time_bound_and_estop_keeps_it_open_loop():
    sup, t = _engaged_supervisor()
    sup.open_loop_max_s = 3.0
    sup.fault("sensors_lost", "gone", t, open_loop=True)
    assert sup.command("estop", t + 0.1) is None
    assert sup.state is State.ESTOP and sup.open_loop and not sup.at_rest
    sup.step(t + 2.9)
    assert sup.open_loop
    sup.step(t + 3.0)
    assert not sup.open_loop and sup.at_rest and sup.state is State.ESTOP


def test_a_fault_during_a_closed_loop_descent_switches_it_to_open_loop():
    sup, t = _engaged_supervisor()
    sup.fault("flight_model", "NaN", t)
    assert sup.state is State.FAULT_DESCENT and not sup.open_loop
    sup.fault("sensors_lost", "gone", t + 0.5, open_loop=True)
    assert sup.state is State.FAULT_DESCENT and sup.open_loop
    assert "continues open loop" in sup.log[-1].reason


def _fake_bridge(bus=None, pilot=None):
    sup = Supervisor(servoflight())
    return SimpleNamespace(supervisor=sup, port=SimpleNamespace(bus=bus), pilot=pilot, k=100, _last_out=None,
                           _last_sup=None, servo=None, t_s=0.0)


def _ss(stale=False, age=0.001, lost=0, sensors=None, new=True):
    return SimpleNamespace(stale=stale, age_s=age, lost_sensor_frames=lost, sensors=sensors, new=new)


def test_bus_state_monitor():
    import can

    bus = BusFault(can.Bus(interface="virtual", channel="mon-bus", protocol=can.CanProtocol.CAN_FD))
    try:
        m = Monitors()
        b = _fake_bridge(bus)
        assert m.check(b, 0.0, _ss()) == []
        bus.bus_state = "PASSIVE"
        ev = m.check(b, 0.001, _ss())
        assert [(e.name, e.open_loop) for e in ev] == [("can_error_passive", False)]
        bus.bus_state = "ERROR"
        ev = m.check(b, 0.002, _ss())
        assert [(e.name, e.open_loop) for e in ev] == [("can_bus_off", True)]
    finally:
        bus.shutdown()


def test_sensor_stream_single_loss_warns_permanent_loss_is_an_open_loop_fault():
    m = Monitors()
    b = _fake_bridge()
    assert m.check(b, 0.0, _ss(lost=1)) == []
    assert "sensor_frame_lost" in b.supervisor.warnings and not b.supervisor.faults
    m.check(b, 3.0, _ss(lost=1))
    assert "sensor_frame_lost" not in b.supervisor.warnings  # the warning clears after 2 s
    assert m.check(b, 3.1, _ss(stale=True, age=0.099)) == []
    ev = m.check(b, 3.2, _ss(stale=True, age=0.101))
    assert [(e.name, e.open_loop) for e in ev] == [("sensors_lost", True)]


def test_joystick_lost_is_a_warning_only():
    pilot = SimpleNamespace(connected=True)
    m = Monitors()
    b = _fake_bridge(pilot=pilot)
    m.check(b, 0.0, _ss())
    pilot.connected = False
    assert m.check(b, 0.001, _ss()) == []
    assert "joystick_lost" in b.supervisor.warnings and not b.supervisor.faults
    pilot.connected = True
    m.check(b, 0.002, _ss())
    assert "joystick_lost" not in b.supervisor.warnings


def _sensors(**kw):
    base = dict(stroke_m=np.full(7, 0.4), p1_pa=np.full(7, 4e5), p2_pa=np.full(7, 5e5), p_supply_pa=9e5,
                p1_clipped=np.zeros(7, bool), p2_clipped=np.zeros(7, bool), node_state=NodeState.ACTIVE)
    base.update(kw)
    return SimpleNamespace(**base)


def test_pressure_and_supply_monitors_thresholds():
    p = MonitorParams()
    m = Monitors(p)
    b = _fake_bridge()
    clipped = np.zeros(7, bool)
    clipped[3] = True
    for k in range(p.pressure_bad_ticks - 1):
        assert m.check(b, k * 1e-3, _ss(sensors=_sensors(p2_clipped=clipped))) == []
    ev = m.check(b, 0.01, _ss(sensors=_sensors(p2_clipped=clipped)))
    assert ev[0].name == "pressure_sensor" and "cylinder 3" in ev[0].detail and not ev[0].open_loop
    m = Monitors(p)
    over = np.full(7, 5e5)
    over[1] = 9e5 + p.pressure_over_supply_pa + 1e3
    evs = [m.check(b, k * 1e-3, _ss(sensors=_sensors(p1_pa=over))) for k in range(p.pressure_bad_ticks)]
    assert evs[-1] and evs[-1][0].name == "pressure_sensor" and all(not e for e in evs[:-1])
    m = Monitors(p)
    low = 101325.0 + p.supply_low_gauge_pa - 1e3
    assert m.check(b, 0.0, _ss(sensors=_sensors(p_supply_pa=low))) == []  # never up yet: pressurising
    m.check(b, 0.001, _ss(sensors=_sensors()))
    evs = [m.check(b, 0.002 + k * 1e-3, _ss(sensors=_sensors(p_supply_pa=low))) for k in range(p.supply_low_ticks)]
    assert all(not e for e in evs[:-1]) and evs[-1][0].name == "supply_low"


def test_node_timeout_is_seen_by_the_bridge():
    m = Monitors()
    b = _fake_bridge()
    b._last_sup = SimpleNamespace(valves_enabled=True)
    for k in range(60):
        m.check(b, k * 1e-3, _ss(sensors=_sensors()))
    evs = [m.check(b, 0.1 + k * 1e-3, _ss(sensors=_sensors(node_state=NodeState.TIMEOUT))) for k in range(3)]
    assert not evs[0] and not evs[1] and evs[2][0].name == "node_timeout" and evs[2][0].open_loop


def test_valve_override_goes_silent_when_blind():
    m = Monitors()
    b = _fake_bridge()
    u = np.full(7, 0.3)
    out, en = m.valve_override(b, _ss(), u, True)
    np.testing.assert_array_equal(out, u)
    assert en and not m.silent
    out, en = m.valve_override(b, _ss(stale=True), u, True)  # never drive on stale feedback
    assert m.silent and not en and not out.any()
    out, en = m.valve_override(b, _ss(stale=True), np.zeros(7), False)  # valves off: the stream goes on
    assert not m.silent and not en
    b.supervisor.open_loop = True
    out, en = m.valve_override(b, _ss(), u, True)
    assert m.silent and not en
    b.supervisor.open_loop = False
    b.supervisor.rehome_pending = True  # pose unknown after an open-loop descent
    m.valve_override(b, _ss(), u, True)
    assert m.silent


def test_pose_from_six_of_seven_lengths_matches_the_inverse_kinematics():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from motionbridge.platform.kinematics import pose_from_lengths
    from motionbridge.platform.kinematics import cylinder_references

    geom = servoflight()
    z = np.zeros(6)

    @settings(max_examples=40, deadline=None, derandomize=True)
    @given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.integers(0, 6))
    def check(frac, exclude):
        x = geom.neutral_pose + np.array([0.1, 0.1, 0.1, 0.15, 0.15, 0.2]) * np.array(frac)
        q = cylinder_references(geom, x, z, z, z).stroke_m + geom.retracted_length_m
        r = pose_from_lengths(geom, q, exclude, geom.neutral_pose)
        assert r is not None
        np.testing.assert_allclose(r[0], x, atol=1e-7)
        np.testing.assert_allclose(r[1], q, atol=1e-7)  # the excluded cylinder's length, recovered

    check()
    bad = geom.neutral_pose.copy()
    q = cylinder_references(geom, bad, z, z, z).stroke_m + geom.retracted_length_m
    assert pose_from_lengths(geom, q * np.nan, 0, geom.neutral_pose) is None


def _servo_bridge():
    from motionbridge.runtime import Bridge

    return Bridge(CFG, channel="mon-servo-bridge", seed=1)


def test_a_stuck_encoder_is_replaced_by_the_pose_of_the_other_six():
    from motionbridge.platform.kinematics import cylinder_references

    b = _servo_bridge()
    try:
        geom = b.geom
        z = np.zeros(6)
        x = geom.neutral_pose + np.array([0.02, -0.03, 0.05, 0.04, -0.05, 0.03])
        true = cylinder_references(geom, x, z, z, z).stroke_m
        b.servo.pose_meas = geom.neutral_pose.copy()
        m = b.monitors
        reading = true.copy()
        reading[2] = 0.123  # what the stuck encoder still says
        s = _sensors(stroke_m=reading)
        st, p1, p2 = m.trusted_readings(b, s)
        np.testing.assert_array_equal(st, reading)  # nothing known bad yet: the readings as they are
        m.untrusted_encoders.add(2)
        st, p1, p2 = m.trusted_readings(b, s)
        np.testing.assert_allclose(st, true, atol=1e-7)
        assert p1 is s.p1_pa and p2 is s.p2_pa
    finally:
        b.close()


def test_an_implausible_pressure_is_replaced_at_once_by_a_bounded_estimate():
    from motionbridge.faults import run_scenario, SCENARIOS

    # through the whole loop: the full-scale reading never reaches the servo
    seen = []
    orig = Monitors.trusted_readings

    def spy(self, bridge, s):
        out = orig(self, bridge, s)
        if np.asarray(s.p2_clipped)[1]:
            seen.append((float(s.p2_pa[1]), float(out[2][1]), float(s.p_supply_pa)))
        return out

    Monitors.trusted_readings = spy
    try:
        sc = next(x for x in SCENARIOS if x.name == "pressure_full_scale")
        run_scenario(sc, limit_s=0.3, channel="mon-pfs")
    finally:
        Monitors.trusted_readings = orig
    assert len(seen) > 250
    raw, est, sup = np.array(seen).T
    assert np.all(raw > sup + 1e5)  # the reading is at full scale, above the supply
    assert np.all((est >= 101325.0) & (est <= sup))
    assert np.max(np.abs(np.diff(est))) < 0.05e5  # no jump: < 0.05 bar per tick


def test_the_node_descent_bound_follows_the_last_strokes():
    b = _servo_bridge()
    try:
        m = b.monitors
        assert m.node_descent_bound_s(b) == m.params.open_loop_max_s  # nothing seen yet
        from motionbridge.platform.kinematics import landed_strokes_m

        target = landed_strokes_m(b.geom, m.node_params.descent_clearance_m)
        m._last_strokes = target + 0.3
        t_high = m.node_descent_bound_s(b)
        m._last_strokes = target + 0.01
        t_low = m.node_descent_bound_s(b)
        # a septic move of 0.3 m at <= 0.12 m/s lasts at least 35/16 * 0.3 / 0.12 s
        assert t_high >= 35 / 16 * 0.3 / m.node_params.descent_v_max_mps and t_low < t_high
        assert t_high <= m.params.open_loop_max_s
    finally:
        b.close()


def test_the_bridge_has_no_false_alarm_while_engaged():
    """A normal engaged run (pitch doublet) raises no fault at all (the thresholds leave margin)."""
    from motionbridge.faults import Scenario, run_scenario

    r = run_scenario(Scenario("none", lambda b, t: None, "", 0.0, tolerated=True), engaged_s=1.5, limit_s=0.6)
    assert r.faults == ()


def test_valve_node_timeout_centres_the_valves_then_runs_its_own_descent():
    from motionbridge.io.bridge_port import BridgeCanPort
    from motionbridge.io.buses import open_bus
    from motionbridge.io.plant_node import NodeParams, PlantNode
    from motionbridge.platform.plant import Plant

    plant = Plant.from_config(CFG, seed=1, geometry=servoflight())
    p = NodeParams()
    node = PlantNode(plant, open_bus("virtual", "mon-node2"), p)
    port = BridgeCanPort(open_bus("virtual", "mon-node2"))
    try:
        t = 0.0
        for _ in range(10):
            port.send_commands(np.zeros(7), True, t)
            node.tick()
            t += p.tick_s
        s0 = np.array(node.readings.stroke_m)
        seq = [node.tick() for _ in range(2500)]
        k0 = next(i for i, nt in enumerate(seq) if nt.state == NodeState.TIMEOUT)
        hold = int(round(p.timeout_hold_s / p.tick_s))
        assert all(not nt.u_applied.any() for nt in seq[k0:k0 + hold])
        assert node.descent.active
        after = np.array([nt.u_applied for nt in seq[k0 + hold + 1:]])
        assert np.abs(after).max() <= p.descent_u_max and np.abs(after).max() > 0.0
        s_ref, v_ref = node.descent.reference(node.t_s)
        s1 = np.array(seq[-1].readings.stroke_m)
        assert np.all(s1[:6] < s0[:6] - 0.01)  # it is on its way down ...
        np.testing.assert_allclose(s1[:6], s_ref[:6], atol=0.01)  # ... along its own path
    finally:
        node.bus.shutdown()
        port.close()


def test_a_frozen_encoder_is_stuck_mid_stroke_but_not_on_an_end_stop():
    b = _servo_bridge()
    try:
        m = b.monitors
        n = m._stuck_n
        out = SimpleNamespace(references=SimpleNamespace(length_d1=np.full(7, 0.05)))
        mid = np.full(7, 0.4)
        ev = []
        for k in range(n):
            st = mid + 0.001 * k
            st[3] = 0.4  # frozen mid-stroke while its reference moves at 50 mm/s
            m._encoders(b, _sensors(stroke_m=st), out, ev)
        assert [e.name for e in ev][-1:] == ["encoder_stuck"] and "cylinder 3" in ev[-1].detail
        assert not ev[-1].open_loop and m.untrusted_encoders == {3}  # one of seven: closed loop goes on
        m2 = Monitors.from_config(CFG, b.dt_s)
        ev = []
        for k in range(2 * n):
            st = mid + 0.001 * k
            st[3] = float(b.geom.stroke_m[3]) + 0.001  # held on its extended end stop
            m2._encoders(b, _sensors(stroke_m=st), out, ev)
        assert ev == [] and not m2.untrusted_encoders
    finally:
        b.close()


def test_the_open_loop_time_bound_can_only_be_shortened():
    sup, t = _engaged_supervisor()
    sup.fault("sensors_lost", "gone", t, open_loop=True)
    sup.bound_open_loop(t + 5.0)
    sup.bound_open_loop(t + 50.0)  # never lengthened
    sup.step(t + 4.99)
    assert sup.open_loop
    sup.step(t + 5.0)
    assert not sup.open_loop and sup.state is State.PARKED and sup.rehome_pending


def test_the_node_descent_path_starts_from_the_measured_motion_and_ends_landed():
    from motionbridge.io.plant_node import LocalDescent, NodeParams
    from motionbridge.platform.kinematics import landed_strokes_m

    geom = servoflight()
    p = NodeParams()
    target = landed_strokes_m(geom, p.descent_clearance_m)
    assert abs(target.min()) < 1e-6  # the shortest cylinder touches its retracted stop
    d = LocalDescent(target, p, np.full(7, 2e-3), np.full(7, 3e-3))
    s0 = target + 0.35
    v0 = np.linspace(-0.3, 0.3, 7)
    d.start(1.0, s0, v0, np.full(7, 4e5), np.full(7, 6e5))
    x, v = d.reference(1.0)
    np.testing.assert_allclose(x, s0, atol=1e-12)
    np.testing.assert_allclose(v, v0, atol=1e-12)  # C1 at the hand-over (C3 of the path by construction)
    T = d._plan.duration_s
    ts = 1.0 + np.linspace(0.0, T, 800)
    V = np.array([d.reference(t)[1] for t in ts])
    assert np.abs(V).max() <= max(p.descent_v_max_mps, np.abs(v0).max()) * 1.001
    np.testing.assert_allclose(d.reference(1.0 + T + 0.1)[0], target, atol=1e-9)
    assert d.done(1.0 + T + 1e-6)
    # at the hand-over pressures the command is the force error only (F_hold = F): zero
    u0 = d.command(1.0, s0, v0, np.full(7, 4e5), np.full(7, 6e5))
    np.testing.assert_allclose(u0, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="non-finite"):
        d.start(0.0, s0 * np.nan, v0, np.full(7, 4e5), np.full(7, 6e5))


def test_a_held_frame_is_not_a_new_reading():
    """Ticks without a new Sensors frame (one lost and held, or frames bunched by a process bus) do not
    advance the frame-based monitors: a held reading would look frozen to the stuck-encoder window."""
    m = Monitors(MonitorParams())
    b = _fake_bridge()
    b._last_out = SimpleNamespace()
    calls = []
    for name in ("_encoders", "_valves"):
        setattr(m, name, lambda *a, _n=name: calls.append(_n))
    low = np.full(7, 4e5)
    low[2] = 1e4  # implausible: the pressure monitor counts its frames (pressure_bad_ticks = 3 in a row)
    s = _sensors(p1_pa=low)
    m.check(b, 0.0, _ss(sensors=s, new=True))
    assert calls == ["_encoders", "_valves"] and m._pressure_bad == 1
    for k in range(1, 30):
        assert m.check(b, k * 1e-3, _ss(sensors=s, new=False)) == []
    assert calls == ["_encoders", "_valves"] and m._pressure_bad == 1
    m.check(b, 0.031, _ss(sensors=_sensors(p1_pa=low.copy()), new=True))
    assert calls == ["_encoders", "_valves"] * 2 and m._pressure_bad == 2
    m.check(b, 0.032, _ss(sensors=_sensors(), new=True))  # a plausible frame resets the count
    assert calls == ["_encoders", "_valves"] * 3 and m._pressure_bad == 0


def test_a_cylinder_held_still_is_not_a_stuck_encoder():
    """Readings frozen while the references move, but consistent with the pose of the other six lengths
    (the platform really held, e.g. by stiction at a full-aft pull's onset): no encoder_stuck."""
    from motionbridge.platform.kinematics import cylinder_references

    b = _servo_bridge()
    try:
        m = b.monitors
        geom = b.geom
        z = np.zeros(6)
        x = geom.neutral_pose + np.array([0.01, -0.02, 0.03, 0.02, -0.03, 0.01])
        st = np.round(cylinder_references(geom, x, z, z, z).stroke_m / 1e-5) * 1e-5  # 0.01 mm counts
        b.servo.pose_meas = x.copy()
        out = SimpleNamespace(references=SimpleNamespace(length_d1=np.full(7, 0.05)))
        ev = []
        for _ in range(3 * m._stuck_n):
            m._encoders(b, _sensors(stroke_m=st.copy()), out, ev)
        assert ev == [] and not m.untrusted_encoders
        assert m.last_stuck_mismatch_m is not None and m.last_stuck_mismatch_m <= m.params.stuck_consistency_m
    finally:
        b.close()
