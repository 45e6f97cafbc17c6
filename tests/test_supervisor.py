"""The supervisor's transition table, its C3 transitions, and the Hermite7 moves they use."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import cylinder_references
from motionbridge.platform.trajectory import Hermite7
from motionbridge.platform.kinematics import park_pose
from motionbridge.supervisor import ALLOWED, State, Supervisor, SupervisorParams

GEOM = servoflight()
DT = 1e-3
z = np.zeros(6)


def test_hermite7_meets_its_boundary_conditions_and_derivatives():
    rng = np.random.default_rng(3)
    x0, v0, a0, j0, x1 = rng.normal(size=(5, 6))
    h = Hermite7.plan(1.0, x0, v0, a0, j0, x1, 2.5)
    for got, want in zip(h.sample(1.0), (x0, v0, a0, j0)):
        np.testing.assert_allclose(got, want, atol=1e-12)
    end = h.sample(1.0 + 2.5 - 1e-12)
    np.testing.assert_allclose(end[0], x1, atol=1e-9)
    for d in end[1:]:
        np.testing.assert_allclose(d, 0.0, atol=1e-6)
    e = 1e-6
    for t in (1.3, 2.0, 3.1):
        hp, hm, h0 = h.sample(t + e), h.sample(t - e), h.sample(t)
        for k in range(3):
            np.testing.assert_allclose((hp[k] - hm[k]) / (2 * e), h0[k + 1], rtol=1e-6, atol=1e-6)


@settings(max_examples=30)
@given(st.floats(-0.2, 0.2), st.floats(-0.5, 0.5), st.floats(-2.0, 2.0), st.floats(-0.5, 0.5))
def test_bounded_plan_keeps_the_bounds_when_the_start_allows(v0, a0, j0, x1):
    v_max, a_max = np.full(1, 0.3), np.full(1, 1.0)
    h = Hermite7.plan_bounded(0.0, [0.0], [v0], [a0], [j0], [x1], v_max, a_max)
    assert h.peak_excess(v_max, a_max) <= 1.0 + 1e-9 or abs(a0) > 0.4 or abs(v0) > 0.15


def test_park_pose_keeps_the_clearance():
    p = park_pose(GEOM, 0.03)
    strokes = cylinder_references(GEOM, p, z, z, z).stroke_m
    assert np.min(strokes) == pytest.approx(0.03, abs=1e-6)
    assert p[2] > GEOM.neutral_pose[2]  # lower than neutral (z down)


def _sup():
    s = Supervisor(GEOM, SupervisorParams(pressurise_settle_s=0.0))
    s.start(0.0)
    s.step(0.0, supply_gauge_pa=7e5)
    s.step(DT, supply_gauge_pa=7e5)
    assert s.state is State.PARKED
    return s


def _run(s, t0, seconds, ref=None, faded=True):
    t, outs = t0, []
    for _ in range(int(seconds / DT)):
        outs.append(s.step(t, ref(t) if ref else None, faded, 7e5))
        t += DT
    return t, outs


def _drive_to(state: State):
    """A supervisor in ``state`` (and the time)."""
    s = _sup()
    t = 2 * DT
    if state is State.PARKED:
        return s, t
    s.command("raise", t)
    if state is State.RAISING:
        return s, t
    t, _ = _run(s, t, 15.0)
    assert s.state is State.NEUTRAL
    if state is State.NEUTRAL:
        return s, t
    s.command("engage", t)
    if state is State.ENGAGED:
        return s, t
    if state is State.PARKING:
        s.command("park", t)
        return s, t
    if state is State.FAULT_DESCENT:
        s.fault("test", "injected", t)
        return s, t
    if state is State.ESTOP:
        s.command("estop", t)
        return s, t
    raise AssertionError(state)


COMMANDS = ("raise", "engage", "park", "estop", "reset")
EXPECT = {("parked", "raise"): State.RAISING, ("raising", "park"): State.PARKING,
          ("neutral", "engage"): State.ENGAGED, ("neutral", "park"): State.PARKING,
          ("engaged", "park"): State.PARKING, ("estop", "reset"): State.PARKED, ("parked", "reset"): State.PARKED}


@pytest.mark.parametrize("state", [State.PARKED, State.RAISING, State.NEUTRAL, State.ENGAGED, State.PARKING,
                                   State.FAULT_DESCENT, State.ESTOP])
@pytest.mark.parametrize("cmd", COMMANDS)
def test_transition_table(state, cmd):
    s, t = _drive_to(state)
    refused = s.command(cmd, t)
    if cmd in ALLOWED[state]:
        assert refused is None
        expected = State.ESTOP if cmd == "estop" else EXPECT[(state.value, cmd)]
        assert s.state is expected
        assert s.log[-1].reason  # logged with a reason
    else:
        assert refused is not None and state.value in refused
        assert s.state is state


def test_raise_is_refused_while_a_fault_is_latched_until_reset():
    s, t = _drive_to(State.NEUTRAL)
    s.fault("supply_low", "4 bar", t)
    t, _ = _run(s, t, 20.0)
    assert s.state is State.PARKED and "supply_low" in s.faults
    assert "reset first" in s.command("raise", t)
    assert s.command("reset", t) is None and not s.faults
    assert s.command("raise", t) is None and s.state is State.RAISING


@pytest.mark.parametrize("when", [0.37, 1.91, 3.33])
def test_a_fault_during_motion_departs_c3_and_ends_parked(when):
    s, t = _drive_to(State.NEUTRAL)
    s.command("engage", t)
    n0 = GEOM.neutral_pose
    w = 2 * np.pi * 0.6
    amp = np.array([0.05, 0.03, 0.04, 0.06, 0.05, 0.04])

    def ref(tt):  # a moving cueing reference
        c, sn = np.cos(w * tt), np.sin(w * tt)
        return n0 + amp * sn, amp * w * c, -amp * w * w * sn, -amp * w**3 * c

    t, outs = _run(s, t, when, ref)
    k_fault = len(outs)
    s.fault("sensors_stale", "injected", t)
    assert s.state is State.FAULT_DESCENT
    t, more = _run(s, t, 25.0, ref)
    outs += more
    assert s.state is State.PARKED
    x = np.array([o.x for o in outs])
    v = np.array([o.x_d1 for o in outs])
    a = np.array([o.x_d2 for o in outs])
    j = np.array([o.x_d3 for o in outs])
    # continuity: per-tick changes are what a bounded derivative allows
    assert np.max(np.abs(np.diff(x, axis=0))) < 1e-3
    assert np.max(np.abs(np.diff(v, axis=0))) < 5e-3
    assert np.max(np.abs(np.diff(a, axis=0))) < 0.05
    assert np.max(np.abs(j[k_fault:])) <= max(4.0, np.max(np.abs(j[k_fault - 1]))) + 1e-6
    np.testing.assert_allclose(x[-1], s.park, atol=1e-9)
    v_max, a_max = s.params.bounds("descent")
    k0 = int(round(when / DT))
    # the descent never goes faster, nor accelerates harder, than its bounds or the state it left
    assert np.all(np.abs(v[k0:]) <= np.maximum(v_max, np.abs(v[k0 - 1])) + 1e-3)
    assert np.all(np.abs(a[k0:]) <= np.maximum(a_max, np.abs(a[k0 - 1])) + 1e-2)


def test_estop_from_engaged_descends_and_holds_until_reset():
    s, t = _drive_to(State.ENGAGED)
    s.command("estop", t)
    t, outs = _run(s, t, 20.0)
    assert s.state is State.ESTOP and s.at_rest
    np.testing.assert_allclose(outs[-1].x, s.park, atol=1e-9)
    assert s.command("raise", t) is not None
    assert s.command("reset", t) is None and s.state is State.PARKED
