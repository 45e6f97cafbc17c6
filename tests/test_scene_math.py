"""Dashboard drawing math: the z-down -> z-up conversion, cylinder transforms, colours, bars, panels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from motionbridge.conventions import DEG_TO_RAD, R_from_euler
from motionbridge.dashboard import panels
from motionbridge.dashboard import scene_math as sm
from motionbridge.dashboard.app import load_obj, WEB_DIR, Dashboard
from motionbridge.dashboard.demo import DemoFeed
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import inverse_lengths, middle_length
from motionbridge.snapshot import CommandQueue, DelayStats, SnapshotBox

GEOM = servoflight()
angles = st.floats(-0.6, 0.6)


def rotate(wxyz, v):
    w, x, y, z = wxyz
    return Rotation.from_quat([x, y, z, w]).apply(v)


@given(st.tuples(angles, angles, angles))
def test_quaternion_matches_scipy(beta):
    R = R_from_euler(np.array(beta))
    q = sm.quat_wxyz_from_R(R)
    ref = Rotation.from_matrix(R).as_quat()  # x, y, z, w
    ref_wxyz = np.array([ref[3], *ref[:3]])
    ref_wxyz *= np.sign(ref_wxyz[0]) or 1.0
    np.testing.assert_allclose(q, ref_wxyz, atol=1e-12)


def test_quaternion_of_half_turns_is_unit_and_exact():
    for R in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        q = sm.quat_wxyz_from_R(R)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-14
        np.testing.assert_allclose(Rotation.from_quat([*q[1:], q[0]]).as_matrix(), R, atol=1e-14)


def test_positive_pitch_shows_the_nose_up_in_the_z_up_world():
    wp = sm.pose_to_world([0, 0, -1.5, 0, 10 * DEG_TO_RAD, 0])
    nose = rotate(wp.wxyz, [1.0, 0.0, 0.0])
    assert nose[2] == pytest.approx(math.sin(10 * DEG_TO_RAD), abs=1e-12)  # up
    assert wp.position_W_m[2] == pytest.approx(1.5)  # height above the floor, positive


def test_positive_roll_drops_the_right_wing_and_positive_yaw_turns_nose_right():
    wp = sm.pose_to_world([0, 0, -1.5, 10 * DEG_TO_RAD, 0, 0])
    right_wing_W = rotate(wp.wxyz, [0.0, -1.0, 0.0])  # in C_up the right wing is -y
    assert right_wing_W[2] < -0.1
    wp = sm.pose_to_world([0, 0, -1.5, 0, 0, 10 * DEG_TO_RAD])
    nose = rotate(wp.wxyz, [1.0, 0.0, 0.0])
    assert nose[1] < -0.1  # W's y is left, so a right turn has negative y


@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1.9, -1.1), angles, angles, angles),
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_pose_to_world_carries_points_of_the_plate_like_the_project_frames(pose, p_C):
    """A point p_C on the plate: B position x + R_B_C p_C, flipped to W, must equal the drawn node's
    transform applied to the same point expressed in C_up (F p_C)."""
    x = np.array(pose)
    p_B = x[:3] + R_from_euler(x[3:]) @ np.array(p_C)
    wp = sm.pose_to_world(x)
    drawn = wp.position_W_m + rotate(wp.wxyz, sm.F_W_B @ np.array(p_C))
    np.testing.assert_allclose(drawn, sm.points_to_world(p_B), atol=1e-12)
    np.testing.assert_allclose(wp.R_W_L, Rotation.from_quat([*wp.wxyz[1:], wp.wxyz[0]]).as_matrix(), atol=1e-12)


def test_pose_to_world_rejects_bad_input():
    with pytest.raises(ValueError, match="finite"):
        sm.pose_to_world([0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        sm.pose_to_world([0, 0, 1])


@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_rotation_z_to_sends_z_to_the_direction(d):
    R = sm.rotation_z_to(d)
    np.testing.assert_allclose(R @ [0, 0, 1], np.array(d) / np.linalg.norm(d), atol=1e-9)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_rotation_z_to_minus_z_and_zero():
    np.testing.assert_allclose(sm.rotation_z_to([0, 0, -2]) @ [0, 0, 1], [0, 0, -1], atol=1e-12)
    with pytest.raises(ValueError):
        sm.rotation_z_to([0, 0, 0])


@given(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-1.75, -1.35),
                 st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2)))
def test_cylinder_draws_join_the_joints_with_the_kinematic_lengths(pose):
    draws = sm.cylinder_draws(GEOM, pose)
    L = np.append(inverse_lengths(GEOM, pose), middle_length(GEOM, pose))
    for i, c in enumerate(draws):
        assert c.length_m == pytest.approx(L[i], abs=1e-9)
        # barrel: local +z from the base towards the top joint; rod: from the top joint back down
        np.testing.assert_allclose(c.base_W_m + c.length_m * rotate(c.barrel_wxyz, [0, 0, 1]), c.top_W_m, atol=1e-9)
        np.testing.assert_allclose(c.top_W_m + c.length_m * rotate(c.rod_wxyz, [0, 0, 1]), c.base_W_m, atol=1e-9)
        assert c.base_W_m[2] == pytest.approx(0.0, abs=1e-12)  # floor joints on the floor
        assert c.top_W_m[2] > 1.0  # top joints up in the air (z up)


def test_barrel_and_rod_overlap_over_the_whole_stroke():
    b, r = sm.barrel_rod_lengths_m(GEOM.retracted_length_m, GEOM.stroke_m)
    assert np.all(b + r >= GEOM.retracted_length_m + GEOM.stroke_m + 0.04)  # overlap at full extension
    assert np.all(r <= GEOM.retracted_length_m + 0.2)
    with pytest.raises(ValueError):
        sm.barrel_rod_lengths_m([1.0, -1.0], [0.5, 0.5])


def test_force_colour_zero_push_pull_and_nan():
    grey = sm.force_colour(0.0, 1000.0, 800.0)
    push = sm.force_colour(1000.0, 1000.0, 800.0)
    pull = sm.force_colour(-800.0, 1000.0, 800.0)
    assert grey == (150, 156, 164)
    assert push[0] > 200 and push[2] < 60  # red
    assert pull[2] > 200 and pull[0] < 60  # blue
    assert sm.force_colour(5000.0, 1000.0, 800.0) == push  # clipped
    half = sm.force_colour(500.0, 1000.0, 800.0)
    assert grey[0] < half[0] < push[0]
    assert sm.force_colour(float("nan"), 1000.0, 800.0) == (235, 30, 30)
    with pytest.raises(ValueError):
        sm.force_colour(1.0, 0.0, 1.0)


def test_stroke_end_colour_by_nearness():
    steel, alarm = (205, 210, 216), (235, 30, 30)
    assert sm.stroke_end_colour(0.5, 1.0, 0.02, 0.10) == steel
    assert sm.stroke_end_colour(0.01, 1.0, 0.02, 0.10) == alarm
    assert sm.stroke_end_colour(0.995, 1.0, 0.02, 0.10) == alarm
    assert sm.stroke_end_colour(1.05, 1.0, 0.02, 0.10) == alarm  # beyond the end
    assert sm.stroke_end_colour(float("nan"), 1.0, 0.02, 0.10) == alarm
    mid = sm.stroke_end_colour(0.06, 1.0, 0.02, 0.10)
    assert mid not in (steel, alarm) and mid[2] < steel[2]  # amber-ish
    assert sm.stroke_end_distance_m(0.9, 1.0) == pytest.approx(0.1)
    with pytest.raises(ValueError):
        sm.stroke_end_colour(0.5, 1.0, 0.1, 0.05)


def test_limit_bar_levels_and_fractions():
    b = sm.limit_bar(0.0, -1.0, 2.0)
    assert b.fraction == pytest.approx(1 / 3) and b.zero_fraction == pytest.approx(1 / 3) and b.level == "ok"
    assert sm.limit_bar(1.7, -1.0, 2.0).level == "warn"  # 85 % of the positive side
    assert sm.limit_bar(-1.0, -1.0, 2.0).level == "limit"
    assert sm.limit_bar(-0.5, -1.0, 2.0).use == pytest.approx(0.5)  # the negative side is 1.0 long
    assert sm.limit_bar(5.0, -1.0, 2.0).fraction == 1.0
    nan = sm.limit_bar(float("nan"), -1.0, 2.0)
    assert nan.level == "limit"
    with pytest.raises(ValueError):
        sm.limit_bar(0.0, 1.0, -1.0)


def test_workspace_box_has_twelve_unit_axis_edges_in_world():
    seg = sm.workspace_box_segments_W([-1, -2, -1.85], [1, 2, -1.2])
    assert seg.shape == (12, 2, 3)
    lengths = sorted(np.round(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1), 6))
    assert lengths == [0.65] * 4 + [2.0] * 4 + [4.0] * 4
    assert seg[..., 2].min() == pytest.approx(1.2) and seg[..., 2].max() == pytest.approx(1.85)


def test_pilot_eye_camera_pitches_with_the_plate():
    eye, look, up = sm.pilot_eye_camera([0, 0, -1.55, 0, 0.2, 0], (-0.1, 0.3, 1.05))
    d = look - eye
    assert d[2] > 0 and math.atan2(d[2], d[0]) == pytest.approx(0.2, abs=1e-9)
    assert up[0] < 0  # head tilts back with nose-up pitch
    assert eye[1] == pytest.approx(0.3)  # left seat: +y in W is left


def test_tube_and_deck_meshes_are_closed():
    for v, f in (sm.tube_mesh(0.05, 1.2), sm.deck_mesh_Cup(GEOM.top_joints_C_m)):
        edges = {}
        for tri in f:
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                edges[(a, b)] = edges.get((a, b), 0) + 1
        # closed and consistently oriented: every directed edge appears once and its reverse once
        assert all(edges.get((b, a)) == 1 for (a, b) in edges)
        assert v.shape[1] == 3 and f.max() < len(v)
    v, _ = sm.tube_mesh(0.05, 1.2)
    assert v[:, 2].min() == 0.0 and v[:, 2].max() == pytest.approx(1.2)


def test_cockpit_model_has_the_named_parts_and_sits_on_the_plate():
    parts = load_obj(WEB_DIR / "da42_cockpit.obj")
    for name in ("canopy", "panel", "seat_left", "seat_right", "screen", "display_pfd", "display_mfd"):
        assert name in parts, name
    for v, f in parts.values():
        assert f.min() >= 0 and f.max() < len(v)
    assert parts["seat_left"][0][:, 1].mean() > 0 > parts["seat_right"][0][:, 1].mean()  # y left, z up
    assert parts["panel"][0][:, 0].mean() > parts["seat_left"][0][:, 0].mean()  # panel ahead of the seats
    assert parts["tub"][0][:, 2].min() >= -1e-9  # on top of the plate


def test_panels_show_units_verdicts_and_flag_bad_values():
    box, q = SnapshotBox(), CommandQueue()
    feed = DemoFeed(box, q, GEOM, initial_state="neutral")
    feed.step()
    snap = box.latest()[1]
    s = panels.status_html(snap, token_required=True)
    assert 'data-mb-state="neutral"' in s and "operator token required" in s and "delay not measured" in s
    bars = panels.pose_bars_html(snap, float(GEOM.neutral_pose[2]))
    assert bars.count("mb-bar-row") == 6 and "heave (height)" in bars and "1550" in bars
    bad = DelayStats(delays_ms=(80.0, 151.0), limit_ms=150.0)
    d = panels.delay_html(bad)
    assert 'data-mb-delay="fail"' in d and "FAIL" in d and "151.0" in d
    good = panels.delay_html(DelayStats(delays_ms=(80.0, 90.0)))
    assert 'data-mb-delay="pass"' in good and "85.0" in good  # the median
    assert panels.num(float("nan")) == '<span class="mb-bad">—</span>'
    assert "no flight model" in panels.aircraft_html(None)
    cyl = panels.cylinders_html(snap, GEOM.stroke_margin_m)
    assert cyl.count("<tr data-mb-cyl=") == 7


def test_dashboard_refuses_unsafe_construction():
    box, q = SnapshotBox(), CommandQueue()
    with pytest.raises(ValueError, match="operator token"):
        Dashboard(box, q, GEOM, host="0.0.0.0")
    with pytest.raises(ValueError, match="8 characters"):
        Dashboard(box, q, GEOM, operator_token="short")
    with pytest.raises(ValueError, match="rate_hz"):
        Dashboard(box, q, GEOM, rate_hz=200.0)
    Dashboard(box, q, GEOM, host="0.0.0.0", operator_token="a-long-token")  # allowed with a token
