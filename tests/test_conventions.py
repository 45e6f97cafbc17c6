"""Conventions: rotations and Euler-rate transforms against independent references."""

import numpy as np
from hypothesis import given, settings, strategies as st

from motionbridge import conventions as cv
from scipy.spatial.transform import Rotation

angles = st.tuples(
    st.floats(-3.0, 3.0), st.floats(-1.4, 1.4), st.floats(-3.0, 3.0)
)
rates = st.tuples(*[st.floats(-2.0, 2.0)] * 3)


@given(angles)
def test_R_matches_scipy_intrinsic_zyx(beta):
    ref = Rotation.from_euler("ZYX", [beta[2], beta[1], beta[0]]).as_matrix()
    np.testing.assert_allclose(cv.R_from_euler(beta), ref, atol=1e-12)
    np.testing.assert_allclose(cv.R_from_euler(beta), cv.rot_z(beta[2]) @ cv.rot_y(beta[1]) @ cv.rot_x(beta[0]), atol=1e-12)


@given(angles)
def test_euler_round_trip(beta):
    np.testing.assert_allclose(cv.euler_from_R(cv.R_from_euler(beta)), beta, atol=1e-9)


def test_signs_follow_aerospace_axes():
    # roll right-wing-down: the right wing (+y) moves down (+z)
    assert (cv.R_from_euler((0.1, 0, 0)) @ [0, 1, 0])[2] > 0
    # pitch nose-up: the nose (+x) moves up (-z)
    assert (cv.R_from_euler((0, 0.1, 0)) @ [1, 0, 0])[2] < 0
    # yaw nose-right: the nose moves to +y
    assert (cv.R_from_euler((0, 0, 0.1)) @ [1, 0, 0])[1] > 0


@settings(max_examples=50)
@given(angles, rates)
def test_angular_velocity_matrices_against_finite_differences(beta, beta_d1):
    beta, b1 = np.array(beta), np.array(beta_d1)
    h = 1e-6
    R = cv.R_from_euler(beta)
    R_d1 = (cv.R_from_euler(beta + h * b1) - cv.R_from_euler(beta - h * b1)) / (2 * h)
    omega_B_skew = R_d1 @ R.T
    omega_C_skew = R.T @ R_d1
    w_B = np.array([omega_B_skew[2, 1], omega_B_skew[0, 2], omega_B_skew[1, 0]])
    w_C = np.array([omega_C_skew[2, 1], omega_C_skew[0, 2], omega_C_skew[1, 0]])
    np.testing.assert_allclose(cv.W_base(beta) @ b1, w_B, atol=1e-7)
    np.testing.assert_allclose(cv.E_body(beta) @ b1, w_C, atol=1e-7)
    np.testing.assert_allclose(cv.T_euler(beta) @ cv.E_body(beta), np.eye(3), atol=1e-9)


@settings(max_examples=50)
@given(angles, rates, rates)
def test_transform_derivatives_against_finite_differences(beta, b1, b2):
    beta, b1, b2 = np.array(beta), np.array(b1), np.array(b2)
    h = 1e-6

    def path(t):  # beta(t) with beta'(0) = b1, beta''(0) = b2
        return beta + b1 * t + 0.5 * b2 * t * t

    def fd(f):
        return (f(h) - f(-h)) / (2 * h)

    np.testing.assert_allclose(cv.T_euler_d1(beta, b1), fd(lambda t: cv.T_euler(path(t))), atol=1e-5, rtol=1e-6)
    np.testing.assert_allclose(cv.W_base_d1(beta, b1), fd(lambda t: cv.W_base(path(t))), atol=1e-6)
    np.testing.assert_allclose(
        cv.W_base_d2(beta, b1, b2),
        fd(lambda t: cv.W_base_d1(path(t), b1 + b2 * t)), atol=1e-5,
    )


def test_T_singular_pitch_is_rejected():
    import pytest

    with pytest.raises(ValueError, match="pitch"):
        cv.T_euler((0.0, np.pi / 2, 0.0))


def test_units():
    assert cv.FT_TO_M * 3.28084 == __import__("pytest").approx(1.0, rel=1e-6)
    assert cv.KT_TO_MPS == __import__("pytest").approx(0.514444, rel=1e-5)
    assert cv.height_from_z(-1.5) == 1.5
