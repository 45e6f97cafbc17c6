"""Rigid-body dynamics (eqs 9-12) and the seven-force distribution (eqs 64-70)."""

import numpy as np
from hypothesis import given, settings, strategies as st

from motionbridge.conventions import G0_MPS2, R_from_euler, W_base
from motionbridge.platform import dynamics as dyn
from motionbridge.platform import forces as frc
from motionbridge.platform import kinematics as kin
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.limits import TABLE1

GEOM = servoflight()
N0 = GEOM.neutral_pose
_half = 0.35 * np.minimum(TABLE1.hi - N0, N0 - TABLE1.lo)
poses = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(lambda u: N0 + _half * np.array(u))
rates = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(lambda u: np.array(u) * [0.4, 0.3, 0.3, 0.5, 0.45, 0.67])
accs = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(lambda u: np.array(u) * TABLE1.acc)


def _momenta(x, v):
    """Linear momentum and angular momentum about B's origin, from first principles (no M matrix)."""
    R = R_from_euler(x[3:])
    w = W_base(x[3:]) @ v[3:]
    r = R @ GEOM.cg_C_m
    p_cg = x[:3] + r
    v_cg = v[:3] + np.cross(w, r)
    I_cg = R @ GEOM.inertia_cg_C_kgm2 @ R.T
    P = GEOM.mass_kg * v_cg
    H = np.cross(p_cg, P) + I_cg @ w
    return P, H, p_cg


@settings(max_examples=40, deadline=None)
@given(poses, rates, accs)
def test_required_wrench_against_momentum_rates(x, v1, v2):
    """F = dP/dt - m g; moment about C's origin from dH_B/dt (finite differences of momenta)."""
    h = 1e-5

    def at(t):
        return x + v1 * t + v2 * t * t / 2, v1 + v2 * t

    (P1, H1, _), (P0, H0, _) = _momenta(*at(h)), _momenta(*at(-h))
    dP, dH = (P1 - P0) / (2 * h), (H1 - H0) / (2 * h)
    _, _, p_cg = _momenta(x, v1)
    g = GEOM.mass_kg * np.array([0, 0, G0_MPS2])
    F = dP - g  # actuator force
    M_B = dH - np.cross(p_cg, g)  # actuator moment about B's origin
    M_O = M_B - np.cross(x[:3], F)  # ... about C's origin
    wrench = dyn.required_wrench(GEOM, x, v1, v2)
    np.testing.assert_allclose(wrench[:3], F, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(wrench[3:], M_O, rtol=1e-6, atol=1e-3)


@settings(max_examples=40, deadline=None)
@given(poses, rates, accs)
def test_generalized_form_is_the_twist_form_in_euler_coordinates(x, v1, v2):
    """M x'' + C + G = S^T wrench, and legs' forces map by J_x^T (eq 9)."""
    gd = dyn.generalized_dynamics(GEOM, x, v1)
    S = np.eye(6)
    S[3:, 3:] = W_base(x[3:])
    wrench = dyn.required_wrench(GEOM, x, v1, v2)
    np.testing.assert_allclose(gd.M @ v2 + gd.C + gd.G, S.T @ wrench, rtol=1e-9, atol=1e-6)
    tau = np.linalg.solve(kin.jacobian_omega(GEOM, x).T, wrench)
    np.testing.assert_allclose(kin.jacobian(GEOM, x).T @ tau, gd.M @ v2 + gd.C + gd.G, rtol=1e-9, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(poses, rates, accs)
def test_power_balance(x, v1, v2):
    """x'.(M x'' + C + G) = d/dt (kinetic + potential energy), energies from first principles."""
    gd = dyn.generalized_dynamics(GEOM, x, v1)

    def energy(t):
        xt, vt = x + v1 * t + v2 * t * t / 2, v1 + v2 * t
        R = R_from_euler(xt[3:])
        w = W_base(xt[3:]) @ vt[3:]
        r = R @ GEOM.cg_C_m
        v_cg = vt[:3] + np.cross(w, r)
        I_cg = R @ GEOM.inertia_cg_C_kgm2 @ R.T
        height = -(xt[2] + r[2])
        return 0.5 * GEOM.mass_kg * v_cg @ v_cg + 0.5 * w @ I_cg @ w + GEOM.mass_kg * G0_MPS2 * height

    h = 1e-5
    np.testing.assert_allclose(v1 @ (gd.M @ v2 + gd.C + gd.G), (energy(h) - energy(-h)) / (2 * h), rtol=1e-6, atol=1e-3)


def test_paper_eq_10_to_12_in_the_cg_free_limit():
    """With the CG at C's origin and zero attitude: M = diag(m I, I_p), C = (0, w x I w), G = (0,0,-m g,0,0,0)."""
    fields = {f: getattr(GEOM, f) for f in GEOM.__dataclass_fields__}
    g0 = type(GEOM)(**{**fields, "cg_C_m": np.zeros(3)})
    x = g0.neutral_pose
    v1 = np.array([0.1, 0.0, 0.0, 0.2, -0.1, 0.3])
    gd = dyn.generalized_dynamics(g0, x, v1)
    M = np.zeros((6, 6))
    M[:3, :3] = g0.mass_kg * np.eye(3)
    M[3:, 3:] = g0.inertia_cg_C_kgm2
    np.testing.assert_allclose(gd.M, M, atol=1e-9)
    w = W_base(x[3:]) @ v1[3:]
    td = dyn.twist_dynamics(g0, x, w)
    np.testing.assert_allclose(td.bias[3:], np.cross(w, g0.inertia_cg_C_kgm2 @ w), atol=1e-9)
    np.testing.assert_allclose(gd.G, [0, 0, -g0.mass_kg * G0_MPS2, 0, 0, 0], atol=1e-9)


def test_at_neutral_and_rest_the_middle_cylinder_carries_the_weight():
    z = np.zeros(6)
    fd = frc.force_distribution(GEOM, N0, N0, z, z)
    assert fd.ok and fd.source == "measured"
    weight = GEOM.mass_kg * G0_MPS2
    # symmetric layout, CG above the plate centre: eq 67 leaves nothing for the outer cylinders
    np.testing.assert_allclose(fd.outer_n, 0.0, atol=1e-6)
    np.testing.assert_allclose(fd.middle_n, weight, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(poses, rates, accs)
def test_seven_forces_produce_the_required_wrench_and_satisfy_eq_67(x, v1, v2):
    fd = frc.force_distribution(GEOM, x, x, v1, v2)
    assert fd.ok
    s = kin.legs(GEOM, x)
    n_m = kin.middle_vector(GEOM, x) / kin.middle_length(GEOM, x)
    F = s.n_B.T @ fd.outer_n + fd.middle_n * n_m
    M_O = np.cross(s.r_B_m, s.n_B).T @ fd.outer_n  # the middle joint is at C's origin: no moment
    wrench = dyn.required_wrench(GEOM, x, v1, v2)
    np.testing.assert_allclose(np.concatenate([F, M_O]), wrench, rtol=1e-8, atol=1e-6)
    assert abs(n_m @ (s.n_B.T @ fd.outer_n)) < 1e-6  # eq 67


def test_q_guard_falls_back_to_reference_then_least_squares():
    z = np.zeros(6)
    bad = N0 + [0, 0, 0, 0, 0, np.radians(90)]  # the octahedral yaw singularity
    fields = {f: getattr(GEOM, f) for f in GEOM.__dataclass_fields__}
    big = type(GEOM)(**{**fields, "retracted_length_m": np.full(7, 0.5), "stroke_m": np.full(7, 3.0)})
    cond_bad = np.linalg.cond(frc.q_matrix(big, bad))
    assert cond_bad > 1e3
    fd = frc.force_distribution(big, bad, N0, z, z, cond_max=1e3)
    assert fd.ok and fd.source == "reference"
    fd = frc.force_distribution(big, bad, bad, z, z, cond_max=1e3)
    assert not fd.ok and fd.source == "least-squares" and np.all(np.isfinite(fd.force_n))


@settings(max_examples=20, deadline=None)
@given(poses, rates, accs, accs)
def test_force_rates_against_a_fine_difference(x, v1, v2, a3):
    v3 = a3 * 5.0
    ref = frc.force_reference(GEOM, x, x, v1, v2, v3)

    def f(t):
        xt = x + v1 * t + v2 * t * t / 2 + v3 * t**3 / 6
        return frc.force_distribution(GEOM, xt, xt, v1 + v2 * t + v3 * t * t / 2, v2 + v3 * t).force_n

    h = 1e-6
    np.testing.assert_allclose(ref.force_d1_n_s, (f(h) - f(-h)) / (2 * h), rtol=1e-4, atol=0.1)
    assert ref.middle_d1_n_s == ref.force_d1_n_s[6]
