"""Kinematics against finite differences and round trips (paper eqs 3, 5-8, 55-63)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.conventions import W_base
from motionbridge.platform import kinematics as kin
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.limits import TABLE1

GEOM = servoflight()
N0 = GEOM.neutral_pose

# poses well inside the envelope: a fraction of each Table 1 axis range around neutral
_half = 0.35 * np.minimum(TABLE1.hi - N0, N0 - TABLE1.lo)
poses = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(lambda u: N0 + _half * np.array(u))
rates = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(lambda u: np.array(u) * [0.4, 0.3, 0.3, 0.5, 0.45, 0.67])


def _traj(x, v1, v2, v3):
    """x(t) and its derivatives for the cubic x + v1 t + v2 t^2/2 + v3 t^3/6."""
    def at(t):
        return (x + v1 * t + v2 * t * t / 2 + v3 * t**3 / 6, v1 + v2 * t + v3 * t * t / 2, v2 + v3 * t, v3)
    return at


def _fd(f, h):
    return (f(h) - f(-h)) / (2 * h)


@settings(max_examples=60, deadline=None)
@given(poses)
def test_jacobian_against_finite_differences(x):
    J = kin.jacobian(GEOM, x)
    h = 1e-6
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        col = (kin.inverse_lengths(GEOM, x + e) - kin.inverse_lengths(GEOM, x - e)) / (2 * h)
        np.testing.assert_allclose(J[:, j], col, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(poses, rates)
def test_paper_jacobian_acts_on_base_angular_velocity(x, v):
    """Eq 6 holds with omega_B = W(beta) beta_dot in place of beta_dot (the paper's mix-up)."""
    q_d1 = kin.jacobian(GEOM, x) @ v
    twist = np.concatenate([v[:3], W_base(x[3:]) @ v[3:]])
    np.testing.assert_allclose(kin.jacobian_omega(GEOM, x) @ twist, q_d1, atol=1e-12)


def test_literal_eq_6_is_wrong_away_from_zero_attitude():
    """beta_dot in place of omega_B (eq 6 as printed) misses W: at 15 deg pitch a roll rate differs."""
    x = N0 + [0, 0, 0, 0.0, np.radians(15), np.radians(10)]
    v = np.array([0, 0, 0, 0.5, 0.0, 0.0])
    literal = kin.jacobian_omega(GEOM, x) @ v
    exact = (kin.inverse_lengths(GEOM, x + 1e-7 * v) - kin.inverse_lengths(GEOM, x - 1e-7 * v)) / 2e-7
    np.testing.assert_allclose(kin.jacobian(GEOM, x) @ v, exact, atol=1e-7)
    assert np.max(np.abs(literal - exact)) > 1e-3


@settings(max_examples=40, deadline=None)
@given(poses, rates, rates)
def test_jacobian_derivatives_against_finite_differences(x, v1, v2):
    at = _traj(x, v1, v2, np.zeros(6))
    h = 1e-5
    J1_fd = _fd(lambda t: kin.jacobian(GEOM, at(t)[0]), h)
    np.testing.assert_allclose(kin.jacobian_d1(GEOM, x, v1), J1_fd, atol=1e-7)
    J2_fd = _fd(lambda t: kin.jacobian_d1(GEOM, at(t)[0], at(t)[1]), h)
    np.testing.assert_allclose(kin.jacobian_d2(GEOM, x, v1, v2), J2_fd, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(poses, rates, rates, rates)
def test_cylinder_references_against_finite_differences(x, v1, v2, v3):
    at = _traj(x, v1, v2, v3)
    ref = kin.cylinder_references(GEOM, x, v1, v2, v3)
    h = 1e-5
    q = lambda t: kin.cylinder_references(GEOM, *at(t))  # noqa: E731
    np.testing.assert_allclose(ref.length_d1, _fd(lambda t: q(t).length_m, h), atol=1e-8)
    np.testing.assert_allclose(ref.length_d2, _fd(lambda t: q(t).length_d1, h), atol=1e-7)
    np.testing.assert_allclose(ref.length_d3, _fd(lambda t: q(t).length_d2, h), atol=1e-6)
    np.testing.assert_allclose(ref.length_m[6], kin.middle_length(GEOM, x), atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(poses, rates, rates, rates)
def test_references_match_the_jacobian_route_of_eqs_55_57(x, v1, v2, v3):
    ref = kin.cylinder_references(GEOM, x, v1, v2, v3)
    J, J1, J2 = kin.jacobian(GEOM, x), kin.jacobian_d1(GEOM, x, v1), kin.jacobian_d2(GEOM, x, v1, v2)
    np.testing.assert_allclose(ref.length_d1[:6], J @ v1, atol=1e-10)
    np.testing.assert_allclose(ref.length_d2[:6], J1 @ v1 + J @ v2, atol=1e-9)
    np.testing.assert_allclose(ref.length_d3[:6], J2 @ v1 + 2 * J1 @ v2 + J @ v3, atol=1e-8)


@settings(max_examples=80, deadline=None)
@given(poses, st.tuples(*[st.floats(-1, 1)] * 6))
def test_forward_kinematics_inverts_inverse_kinematics(x, d):
    """From the previous tick's pose (1 ms of motion at Table 1 velocities) in 3 iterations or fewer."""
    q = kin.inverse_lengths(GEOM, x)
    x_prev = x - 1e-3 * np.array(d) * TABLE1.vel
    res = kin.forward_kinematics(GEOM, q, x_prev)
    assert res.ok, res.reason
    assert res.residual_m < 1e-9
    assert res.iterations <= 3
    np.testing.assert_allclose(res.pose, x, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(poses)
def test_forward_kinematics_from_neutral_converges_within_six(x):
    res = kin.forward_kinematics(GEOM, kin.inverse_lengths(GEOM, x), N0)
    assert res.ok and res.iterations <= 6
    np.testing.assert_allclose(res.pose, x, atol=1e-8)


def test_forward_kinematics_reports_infeasible_lengths():
    q = kin.inverse_lengths(GEOM, N0)
    q[2] = GEOM.max_length_m[2] + 0.1
    res = kin.forward_kinematics(GEOM, q, N0)
    assert not res.ok and res.pose is None and "length 2" in res.reason
    res = kin.forward_kinematics(GEOM, [np.nan] * 6, N0)
    assert not res.ok and "finite" in res.reason


def _most_singular_yaw():
    """Yaw of the top against the base where the 3-3 layout's Jacobian is worst (near +-90 deg)."""
    yaws = np.radians(np.linspace(0.0, 120.0, 241))
    conds = [np.linalg.cond(kin.jacobian_omega(GEOM, N0 + [0, 0, 0, 0, 0, y])) for y in yaws]
    return yaws[int(np.argmax(conds))], max(conds)


def test_singular_configuration_is_reported_not_solved():
    yaw, cond = _most_singular_yaw()
    assert cond > 1e4, "the octahedral layout has a yaw singularity"
    # lengths of that singular pose, solved from a nearby start: reported, never a silent wrong pose
    pose = N0 + [0, 0, 0, 0, 0, yaw]
    s = kin.legs(GEOM, pose)
    big = type(GEOM)(**{**{f: getattr(GEOM, f) for f in GEOM.__dataclass_fields__},
                        "retracted_length_m": np.full(7, 0.5), "stroke_m": np.full(7, 3.0),
                        "neutral_pose": N0})
    res = kin.forward_kinematics(big, s.length_m, pose + [0, 0, 0, 0, 0, -0.02])
    assert not res.ok and "singularity" in res.reason


def test_bad_poses_are_rejected():
    with pytest.raises(ValueError, match="finite"):
        kin.inverse_lengths(GEOM, [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="pitch"):
        kin.inverse_lengths(GEOM, N0 + [0, 0, 0, 0, np.radians(85), 0])
    with pytest.raises(ValueError, match="6 entries"):
        kin.inverse_lengths(GEOM, [0, 0, -1.5])


def test_out_of_stroke_reference_is_flagged():
    far = N0 + [1.6, 0, 0, 0, 0, 0]
    ref = kin.cylinder_references(GEOM, far, np.zeros(6), np.zeros(6), np.zeros(6))
    assert not ref.ok and not np.all(ref.within_strokes)
    ref = kin.cylinder_references(GEOM, N0, np.zeros(6), np.zeros(6), np.zeros(6))
    assert ref.ok
