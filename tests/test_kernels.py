"""The compiled per-tick kernels give the numpy reference implementations' results."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.config import load_config
from motionbridge.platform import _kernels as K
from motionbridge.platform.control import build_controller
from motionbridge.platform.forces import force_reference, q_matrix
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import cylinder_references, forward_kinematics, inverse_lengths, jacobian
from motionbridge.platform.limits import TABLE1
from motionbridge.platform.plant import PlantParams
from motionbridge.platform.servo import PlatformServo, ServoOutput
from motionbridge.platform.tick import PlatformTick

GEOM = servoflight()
TICK = PlatformTick(GEOM)
N0 = GEOM.neutral_pose
_half = 0.6 * np.minimum(TABLE1.hi - N0, N0 - TABLE1.lo)
vec = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]).map(np.array)
CONTROLLER = build_controller(GEOM, PlantParams.from_config(load_config()))


@settings(max_examples=60, deadline=None)
@given(vec, vec, vec, vec, vec)
def test_compiled_references_and_forces_match_numpy(u, a, b, c, d):
    x = N0 + _half * u
    v1, v2, v3 = a * TABLE1.vel, b * TABLE1.acc, c * 20.0
    xm = x + 1e-3 * d
    fast, ref = TICK.references(x, v1, v2, v3), cylinder_references(GEOM, x, v1, v2, v3)
    for name in ("length_m", "length_d1", "length_d2", "length_d3", "stroke_m"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fast.within_strokes, ref.within_strokes)
    before = TICK.reference_decisions
    ff, fr = TICK.forces(xm, x, v1, v2, v3), force_reference(GEOM, xm, x, v1, v2, v3)
    assert TICK.reference_decisions == before  # the kernel decided, not the reference it is compared with
    scale = np.max(np.abs(fr.force_n))
    np.testing.assert_allclose(ff.distribution.force_n, fr.distribution.force_n, rtol=1e-12, atol=1e-12 * scale)
    # the rate is a difference quotient: rounding of the forces (~1e-16 of them) over 2 h = 2 ms
    np.testing.assert_allclose(ff.force_d1_n_s, fr.force_d1_n_s, rtol=1e-9, atol=1e-9 * scale)
    assert ff.distribution.ok and ff.distribution.source == "measured"
    # the reported condition number bounds the 2-norm one (and is at most 7 times it)
    c2 = np.linalg.cond(q_matrix(GEOM, xm))
    assert c2 * (1 - 1e-12) <= ff.distribution.condition_number <= 7 * c2


def test_compiled_path_rejects_bad_input():
    z = np.zeros(6)
    with pytest.raises(ValueError, match="x_d2 must be 6 finite"):
        TICK.references(N0, z, [0, 0, np.inf, 0, 0, 0], z)
    with pytest.raises(ValueError, match="x must be 6 finite"):
        TICK.references(np.append(N0, 0.0), z, z, z)
    with pytest.raises(ValueError, match="pitch 85.0 deg"):
        TICK.references(N0 + [0, 0, 0, 0, np.radians(85.0), 0], z, z, z)
    with pytest.raises(ValueError, match="pose_meas"):
        TICK.forces([np.nan] * 6, N0, z, z, z)
    with pytest.raises(ValueError, match="x_d3"):
        TICK.forces(N0, N0, z, z, np.zeros((2, 3)))


def test_compiled_path_takes_lists_integer_readonly_and_strided_arrays_alike():
    x = N0 + 0.3 * _half
    v1 = 0.5 * np.asarray(TABLE1.vel)
    z = np.zeros(6)
    base = TICK.references(x, v1, z, z)
    ro = x.copy()
    ro.setflags(write=False)
    strided = np.repeat(x, 2)[::2]
    for xx in (list(x), ro, strided):
        np.testing.assert_array_equal(TICK.references(xx, v1, z, z).length_d1, base.length_d1)
    np.testing.assert_array_equal(TICK.references(x, v1, [0, 0, 0, 0, 0, 0], np.zeros(6, dtype=int)).length_m,
                                  base.length_m)
    f = TICK.forces(x, x, v1, z, z)
    np.testing.assert_array_equal(TICK.forces(list(x), ro, v1, z, [0] * 6).force_d1_n_s, f.force_d1_n_s)
    # one compiled version each: other array kinds did not compile new ones mid-run
    for kern in (K.references_checked, K.forces_checked, K.forward_kinematics, K.servo_tick):
        assert len(kern.signatures) == 1, kern


def test_kernels_are_cached_on_disk():
    for kern in (K.references_checked, K.forces_checked, K.forward_kinematics, K.servo_tick):
        assert kern._cache.__class__.__name__ == "FunctionCache", kern


@settings(max_examples=60, deadline=None)
@given(vec, vec)
def test_compiled_forward_kinematics_matches_numpy(u, d):
    x = N0 + 0.5 * _half * u
    q = inverse_lengths(GEOM, x)
    x0 = x - 1e-3 * d * TABLE1.vel
    before = TICK.reference_decisions
    fast, ref = TICK.forward_kinematics(q, x0), forward_kinematics(GEOM, q, x0)
    assert TICK.reference_decisions == before  # the kernel's result, not the reference's
    assert fast.ok and ref.ok and fast.iterations == ref.iterations
    np.testing.assert_allclose(fast.pose, ref.pose, atol=1e-12)
    c2 = np.linalg.cond(jacobian(GEOM, fast.pose))
    assert c2 * (1 - 1e-9) <= fast.condition_number <= 6 * c2 * 1.01


def test_compiled_forward_kinematics_reports_failures():
    q = inverse_lengths(GEOM, N0)
    bad = q.copy()
    bad[4] = 0.2
    for fast, ref in ((TICK.forward_kinematics(bad, N0), forward_kinematics(GEOM, bad, N0)),
                      (TICK.forward_kinematics(q, N0, cond_max=1.0), forward_kinematics(GEOM, q, N0, cond_max=1.0)),
                      (TICK.forward_kinematics(q + 0.3, N0, max_iter=1),
                       forward_kinematics(GEOM, q + 0.3, N0, max_iter=1)),
                      (TICK.forward_kinematics(q[:5], N0), forward_kinematics(GEOM, q[:5], N0)),
                      (TICK.forward_kinematics(q, [np.nan] * 6), forward_kinematics(GEOM, q, [np.nan] * 6))):
        assert not fast.ok and not ref.ok and fast.pose is None
        assert fast.iterations == ref.iterations
        assert fast.reason.split()[:2] == ref.reason.split()[:2]
    assert "length 4" in TICK.forward_kinematics(bad, N0).reason
    res = TICK.forward_kinematics(q, N0, cond_max=1.0)
    assert "singularity" in res.reason and res.condition_number == pytest.approx(np.linalg.cond(jacobian(GEOM, N0)))
    assert "no convergence" in TICK.forward_kinematics(q + 0.3, N0, max_iter=1).reason
    assert "lengths must be 6" in TICK.forward_kinematics(q[:5], N0).reason
    assert "x0 must be 6" in TICK.forward_kinematics(q, [np.nan] * 6).reason


# ---------------------------------------------------------------- the small dense solves and their guard
def _matrix_with_singular_values(rng, s):
    n = len(s)
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    v, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return np.ascontiguousarray(u @ np.diag(s) @ v.T)


def _guard(A, cond_max, A0=None, beta0=0.0):
    n = A.shape[0]
    LU, X, piv = np.empty((n, n)), np.empty((n, n)), np.zeros(n, dtype=np.int64)
    near = A0 is not None
    cond, beta = K.factor_guarded(A, LU, piv, X, cond_max, A if A0 is None else A0, beta0, near)
    return cond, beta, LU, piv


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(0.0, 6.0))
def test_lu_solve_matches_lapack(seed, n, log_cond):
    rng = np.random.default_rng(seed)
    A = _matrix_with_singular_values(rng, np.logspace(0, -log_cond, n)) * rng.uniform(0.1, 10)
    A[[0, n - 1]] = A[[n - 1, 0]]  # make pivoting matter
    b = rng.standard_normal(n)
    LU, piv = A.copy(), np.zeros(n, dtype=np.int64)
    assert K.lu_factor(LU, n, piv)
    x = b.copy()
    K.lu_solve(LU, n, piv, x)
    ref = np.linalg.solve(A, b)
    assert np.linalg.norm(x - ref) <= 1e-13 * 10**log_cond * np.linalg.norm(ref) + 1e-300
    np.testing.assert_allclose(A @ x, b, atol=1e-12 * np.linalg.norm(A) * np.linalg.norm(x))


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(-1.5, 1.5))
def test_condition_guard_decides_as_the_two_norm_condition_number(seed, n, log_ratio):
    """Matrices with cond_2 from 1/30 to 30 times the limit: accepted exactly when cond_2 <= limit;
    the value reported on acceptance bounds cond_2 from above (at most n times it), on rejection
    it is cond_2."""
    rng = np.random.default_rng(seed)
    cond_max = 1e4
    c2_target = cond_max * 10**log_ratio
    s = np.sort(np.concatenate([[1.0, 1.0 / c2_target], rng.uniform(1.0 / c2_target, 1.0, n - 2)]))[::-1]
    A = _matrix_with_singular_values(rng, s * rng.uniform(0.01, 100))
    c2 = np.linalg.cond(A)
    cond, beta, _, _ = _guard(A, cond_max)
    if np.isnan(cond):  # undecided: only within rounding of the limit, where the callers run the reference
        assert abs(c2 - cond_max) <= 2 * K._COND_BAND * cond_max
        return
    assert (cond <= cond_max) == (c2 <= cond_max)
    if cond <= cond_max:
        assert c2 * (1 - 1e-9) <= cond <= n * c2 * (1 + 1e-9)
    else:
        assert cond == pytest.approx(c2, rel=1e-9)
    assert beta >= np.linalg.norm(np.linalg.inv(A), 2) * (1 - 1e-9)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(-6.0, -1.0), st.floats(0.0, 4.5))
def test_condition_guard_near_a_known_matrix_is_a_true_bound(seed, n, log_eps, log_cond):
    """The perturbation bound (A judged against a nearby A0 with a known ||A0^-1|| bound) never
    accepts a matrix the 2-norm condition number rejects, and its beta bounds ||A^-1||_2."""
    rng = np.random.default_rng(seed)
    A0 = _matrix_with_singular_values(rng, np.logspace(0, -log_cond, n))
    _, beta0, _, _ = _guard(A0, 1e12)
    A = np.ascontiguousarray(A0 + 10**log_eps * rng.standard_normal((n, n)))
    c2 = np.linalg.cond(A)
    for cond_max in (0.5 * c2, 0.99 * c2, 1.01 * c2, 2 * c2, 100 * c2):
        cond, beta, _, _ = _guard(A, cond_max, A0, beta0)
        assert not np.isnan(cond)  # (1 % from the limit: always decided)
        assert (cond <= cond_max) == (c2 <= cond_max), cond_max / c2
        if cond <= cond_max:
            assert cond >= c2 * (1 - 1e-9)
            assert beta >= np.linalg.norm(np.linalg.inv(A), 2) * (1 - 1e-9)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(0.0, 8.0), st.booleans())
def test_cond2_matches_lapack_svd(seed, n, log_cond, dense):
    """cond2 (one-sided Jacobi, no allocation) = np.linalg.cond (LAPACK's SVD) to about n eps cond_2
    relative, over cond_2 from 1 to 1e8: random dense matrices and ones with set singular values."""
    rng = np.random.default_rng(seed)
    if dense:
        A = rng.standard_normal((n, n))
    else:
        A = _matrix_with_singular_values(rng, np.logspace(0, -log_cond, n)) * rng.uniform(0.01, 100)
    ref = np.linalg.cond(A)
    got = K.cond2(A, n, np.empty((n, n)))
    # both are backward stable: each singular value within about n eps s_max, so cond_2 within n eps cond_2^2
    assert abs(got - ref) <= 8 * n * np.finfo(float).eps * ref * ref
    assert abs(got - ref) <= K._COND_BAND * ref or ref > 1e5  # at the guard's limit (1e4): well inside the band


def test_the_guard_decides_as_lapack_or_not_at_all_for_a_large_cond_max():
    """At cond_2 ~ 1e8 cond2 and LAPACK are ~1e-8 apart: a cond_max between the two must not be decided by
    the kernel against the reference (the band widens with cond_max)."""
    rng = np.random.default_rng(11)
    decided = 0
    for _ in range(60):
        n = int(rng.choice([6, 7]))
        A = _matrix_with_singular_values(rng, np.logspace(0, -8, n))
        ref = np.linalg.cond(A)
        got = K.cond2(A, n, np.empty((n, n)))
        for cond_max in (0.5 * (ref + got), ref * (1 + 1e-7), ref * (1 - 1e-7), ref * 1.01, ref * 0.99):
            cond, _, _, _ = _guard(A, cond_max)
            if not np.isnan(cond):
                decided += 1
                assert (cond <= cond_max) == (ref <= cond_max), (ref, got, cond_max)
    assert decided >= 120  # (1 % from the limit: always decided)


def test_cond2_of_singular_non_finite_and_orthogonal_matrices():
    U = np.empty((7, 7))
    assert K.cond2(np.ones((7, 7)), 7, U) > 1e15 or K.cond2(np.ones((7, 7)), 7, U) == np.inf
    assert K.cond2(np.zeros((6, 6)), 6, U[:6, :6].copy()) == np.inf
    B = np.eye(6)
    B[2, 3] = np.nan
    assert K.cond2(B, 6, np.empty((6, 6))) == np.inf
    Q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((7, 7)))
    assert K.cond2(Q, 7, U) == pytest.approx(1.0, abs=1e-13)
    assert K.cond2(np.diag([4.0, 2.0, 1.0, 0.5, 3.0, 1.5]), 6, np.empty((6, 6))) == pytest.approx(8.0, rel=1e-15)


def test_a_condition_at_the_limit_within_rounding_is_decided_by_the_reference():
    """factor_guarded reports NaN (undecided) for cond_2 within _COND_BAND of cond_max; the compiled
    forward kinematics then returns status 7 and PlatformTick runs the reference's Newton-Raphson, whose
    np.linalg.cond decides: the same result as kinematics.forward_kinematics, reason included."""
    from motionbridge.platform.tick import PlatformTick

    tick = PlatformTick(GEOM)
    x = GEOM.neutral_pose + np.array([0.02, -0.01, 0.03, 0.02, -0.01, 0.05])
    q = inverse_lengths(GEOM, x)
    c = forward_kinematics(GEOM, q, x).condition_number  # at the solution, from the solution: one check
    statuses, undecided = set(), 0
    for cond_max in (c * (1 + 1e-12), c * (1 - 1e-12), c * (1 + 1e-3), c * (1 - 1e-3)):
        got = tick.forward_kinematics(q, x, cond_max=cond_max)
        want = forward_kinematics(GEOM, q, x, cond_max=cond_max)
        assert got.ok == want.ok and got.reason == want.reason, cond_max / c
        assert got.ok == (cond_max >= c)
        res = K.forward_kinematics(tick._base7, tick._top7, q, x, 1e-9, 12, cond_max, float(np.radians(80.0)),
                                   tick._lim, np.empty(6), tick._wk, tick._piv)
        statuses.add((round(cond_max / c - 1, 6), int(res[0])))
        undecided += int(res[0]) == 7
    assert statuses == {(0.0, 7), (0.001, 0), (-0.001, 1)}
    assert undecided == 2 and tick.reference_decisions == undecided  # exactly the undecided calls went there


def test_condition_guard_rejects_singular_and_non_finite_matrices():
    A = np.ones((7, 7))
    assert _guard(A, 1e4)[0] == np.inf
    B = np.eye(6)
    B[2, 3] = np.nan
    assert _guard(B, 1e4)[0] == np.inf
    Z = np.zeros((6, 6))
    assert _guard(Z, 1e4)[0] == np.inf


# ---------------------------------------------------------------- the fused servo tick
def _numpy_step(servo: PlatformServo, stroke, p1, p2, x, v1, v2, v3) -> ServoOutput:
    """The tick from the readable numpy references only (kinematics, forces, Controller.step_reference)."""
    stroke = np.asarray(stroke, dtype=float)
    fk = forward_kinematics(GEOM, stroke[:6] + GEOM.retracted_length_m[:6], servo.pose_meas)
    pose = fk.pose if fk.ok else servo.pose_meas
    refs = cylinder_references(GEOM, x, v1, v2, v3)
    forces = force_reference(GEOM, pose, x, v1, v2, v3, servo.tick.h_s, servo.tick.cond_max)
    out = servo.controller.step_reference(servo.state, stroke, p1, p2, refs, forces)
    return ServoOutput(out.u, pose.copy(), fk.ok, fk.iterations, refs, forces, out)


def _close(a, b, rtol, name):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(1e-300, float(np.max(np.abs(b)))), err_msg=name)


def _assert_same(a: ServoOutput, b: ServoOutput, rtol=1e-10):
    assert a.fk_ok == b.fk_ok and a.fk_iterations == b.fk_iterations
    _close(a.pose_meas, b.pose_meas, 1e-13, "pose_meas")
    for name in ("length_m", "length_d1", "length_d2", "length_d3", "stroke_m"):
        _close(getattr(a.references, name), getattr(b.references, name), 1e-13, name)
    np.testing.assert_array_equal(a.references.within_strokes, b.references.within_strokes)
    _close(a.forces.force_n, b.forces.force_n, 1e-12, "force_n")
    _close(a.forces.force_d1_n_s, b.forces.force_d1_n_s, 1e-8, "force_d1_n_s")  # a difference quotient
    assert a.forces.distribution.ok and a.forces.distribution.source == b.forces.distribution.source
    for name in ("u", "force_n", "force_target_n", "friction_estimate_n", "position_error_m"):
        _close(getattr(a.control, name), getattr(b.control, name), rtol, name)
    np.testing.assert_array_equal(a.control.saturated, b.control.saturated)
    assert a.u is a.control.u
    for name in ("theta_n", "s_hat_m", "v_hat_mps"):
        _close(getattr(a.control.state, name), getattr(b.control.state, name), rtol, name)
    assert a.control.state.force_integral_n_s == pytest.approx(b.control.state.force_integral_n_s, rel=rtol, abs=1e-12)
    assert a.control.state.initialised


def _sensor_walk(n, seed):
    """Reference samples along a smooth motion and sensor readings around it (encoder-quantised strokes
    of a pose near the reference, chamber pressures wandering over the working range)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    w = 2 * np.pi * 0.7
    amp = 0.5 * _half
    ph = rng.uniform(0, 2 * np.pi, 6)
    for k in range(n):
        s, c = np.sin(w * t[k] + ph), np.cos(w * t[k] + ph)
        x = N0 + amp * s
        xt = x + rng.normal(0, 1e-4, 6)
        lengths = np.append(inverse_lengths(GEOM, xt), np.linalg.norm(
            xt[:3] + _R(xt) @ GEOM.mid_top_C_m - GEOM.mid_base_B_m))
        stroke = np.round((lengths - GEOM.retracted_length_m) / 1e-5) * 1e-5
        p1 = 2.0e5 + 4e5 * rng.random(7)
        p2 = 2.0e5 + 5e5 * rng.random(7)
        yield stroke, p1, p2, x, amp * w * c, -amp * w * w * s, -amp * w**3 * c


def _R(x):
    from motionbridge.conventions import R_from_euler

    return R_from_euler(x[3:])


def test_fused_servo_tick_matches_the_numpy_references_tick_by_tick():
    fused = PlatformServo(GEOM, CONTROLLER)
    fused.reset(N0)
    for k, (stroke, p1, p2, x, v1, v2, v3) in enumerate(_sensor_walk(300, 3)):
        twin = PlatformServo(GEOM, CONTROLLER)
        twin.state, twin.pose_meas = fused.state, fused.pose_meas.copy()
        ref = _numpy_step(twin, stroke, p1, p2, x, v1, v2, v3)
        out = fused.step(stroke, p1, p2, x, v1, v2, v3)
        _assert_same(out, ref)
        np.testing.assert_array_equal(fused.pose_meas, out.pose_meas)
    assert fused.fk_failures == 0
    assert fused.reference_ticks == 0 and fused.tick.reference_decisions == 0  # every tick on the kernel


def test_fused_and_readable_servo_paths_agree_along_a_run():
    a, b = PlatformServo(GEOM, CONTROLLER), PlatformServo(GEOM, CONTROLLER)
    for k, inputs in enumerate(_sensor_walk(200, 5)):
        _assert_same(a.step(*inputs), b.step_reference(*inputs), rtol=1e-9)
        np.testing.assert_allclose(a.pose_meas, b.pose_meas, atol=1e-13)
    assert a.reference_ticks == 0 and a.tick.reference_decisions == 0  # a ran the kernel, b the readable path


def test_fused_servo_keeps_the_last_pose_when_forward_kinematics_fails():
    servo = PlatformServo(GEOM, CONTROLLER)
    stroke, p1, p2, x, v1, v2, v3 = next(_sensor_walk(1, 9))
    servo.step(stroke, p1, p2, x, v1, v2, v3)
    before = servo.pose_meas.copy()
    bad = stroke.copy()
    bad[2] = -0.5  # far below the retracted end
    twin = PlatformServo(GEOM, CONTROLLER)
    twin.state, twin.pose_meas = servo.state, servo.pose_meas.copy()
    ref = _numpy_step(twin, bad, p1, p2, x, v1, v2, v3)
    out = servo.step(bad, p1, p2, x, v1, v2, v3)
    assert not out.fk_ok and out.fk_iterations == 0 and servo.fk_failures == 1
    assert servo.reference_ticks == 0  # the kernel reported the failure itself
    np.testing.assert_array_equal(servo.pose_meas, before)
    _assert_same(out, ref)


def test_fused_servo_outputs_are_not_overwritten_by_later_ticks():
    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(3, 11)
    first = servo.step(*next(walk))
    kept = {n: np.array(getattr(first.control, n)) for n in ("u", "force_n", "force_target_n")}
    kept_pose, kept_stroke = first.pose_meas.copy(), first.references.stroke_m.copy()
    kept_theta = first.control.state.theta_n.copy()
    for inputs in walk:
        servo.step(*inputs)
    for n, v in kept.items():
        np.testing.assert_array_equal(getattr(first.control, n), v)
    np.testing.assert_array_equal(first.pose_meas, kept_pose)
    np.testing.assert_array_equal(first.references.stroke_m, kept_stroke)
    np.testing.assert_array_equal(first.control.state.theta_n, kept_theta)
    first.pose_meas[:] = 0.0  # the output's pose is a copy: the servo's estimate is untouched
    assert np.all(servo.pose_meas != 0.0)


def test_fused_servo_rejects_bad_references_and_leaves_its_state_unchanged():
    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(2, 13)
    servo.step(*next(walk))
    stroke, p1, p2, x, v1, v2, v3 = next(walk)
    state, pose = servo.state, servo.pose_meas.copy()
    cases = (((x, v1, [0, np.nan, 0, 0, 0, 0], v3), "x_d2 must be 6 finite"),
             ((x[:5], v1, v2, v3), "x must be 6 finite"),
             ((x + [0, 0, 0, 0, 1.5, 0], v1, v2, v3), "pitch"))
    for refs, msg in cases:
        with pytest.raises(ValueError, match=msg):
            servo.step(stroke, p1, p2, *refs)
        assert servo.state is state and servo.fk_failures == 0
        np.testing.assert_array_equal(servo.pose_meas, pose)


def test_fused_servo_falls_back_to_the_guarded_path_on_an_ill_conditioned_q():
    """With a limit below Q's condition number the kernel hands the tick to the readable path, whose
    guarded distribution (numpy) decides: the reference pose's Q, then least squares."""
    servo = PlatformServo(GEOM, CONTROLLER)
    servo.tick = PlatformTick(GEOM, cond_max=2.0)
    stroke, p1, p2, x, v1, v2, v3 = next(_sensor_walk(1, 17))
    twin = PlatformServo(GEOM, CONTROLLER)
    twin.tick = servo.tick
    ref = _numpy_step(twin, stroke, p1, p2, x, v1, v2, v3)
    out = servo.step(stroke, p1, p2, x, v1, v2, v3)
    assert out.forces.distribution.source == ref.forces.distribution.source == "least-squares"
    assert servo.reference_ticks == 1  # the kernel declined and the readable path ran
    assert not out.forces.distribution.ok
    np.testing.assert_allclose(out.u, ref.u, rtol=1e-9, atol=1e-12)


def test_fused_servo_takes_lists_and_readonly_arrays():
    walk = list(_sensor_walk(2, 19))
    a, b = PlatformServo(GEOM, CONTROLLER), PlatformServo(GEOM, CONTROLLER)
    for inputs in walk:
        ro = []
        for v in inputs:
            v = np.array(v)
            v.setflags(write=False)
            ro.append(v)
        oa = a.step(*ro)
        ob = b.step(*[list(v) for v in inputs])
        np.testing.assert_array_equal(oa.u, ob.u)
    assert len(K.servo_tick.signatures) == 1
    assert a.reference_ticks == 0  # read-only arrays stay on the kernel (lists take the readable path)


def test_servo_tick_packs_its_parameters_and_repacks_for_a_new_tick():
    servo = PlatformServo(GEOM, CONTROLLER)
    inputs = next(_sensor_walk(1, 13))
    servo.step(*inputs)
    par, tk = servo._par, servo.tick
    assert par.shape == (K.N_PAR, 7, K.PAR_W) and not par.flags.writeable
    for k, a in ((K.PAR_BASE, tk._base7), (K.PAR_TOP, tk._top7), (K.PAR_IO, tk._I_O), (K.PAR_LIM, tk._lim),
                 (K.PAR_P, servo._P), (K.PAR_M, servo._M)):
        np.testing.assert_array_equal(par[k, :a.shape[0], :a.shape[1]], a)
    for k, a in ((K.PAR_CG, tk._cg), (K.PAR_SC, tk._sc), (K.PAR_G, servo._G)):
        np.testing.assert_array_equal(par[k, 0, :a.size], a)
    servo.step(*inputs)
    assert servo._par is par  # packed once per tick object
    servo.tick = PlatformTick(GEOM, cond_max=5e3)
    servo.step(*inputs)
    assert servo._par is not par and servo._par[K.PAR_SC, 0, K.S_COND] == 5e3
    with pytest.raises(ValueError, match="does not fit"):
        K.pack_params(np.zeros((8, 3)), tk._top7, tk._cg, tk._I_O, tk._lim, tk._sc, servo._P, servo._M, servo._G)


def test_servo_tick_refuses_scratch_or_parameters_of_the_wrong_size():
    servo = PlatformServo(GEOM, CONTROLLER)
    stroke, p1, p2, x, v1, v2, v3 = next(_sensor_walk(1, 13))
    st = servo.state
    par = servo._pack()
    o7, o6, fl = np.empty((K.N_R7, 7)), np.empty((K.N_R6, 6)), np.empty((2, 7), dtype=np.bool_)
    args = (stroke, p1, p2, x, v1, v2, v3, servo.pose_meas, st.theta_n, st.s_hat_m, st.v_hat_mps,
            st.force_integral_n_s, st.initialised)
    assert K.servo_tick(*args, par, o7, o6, fl, servo._wk, servo._piv) == K.SERVO_OK
    assert K.servo_tick(*args, par, o7, o6, fl, np.zeros(K.N_WK), servo._piv) == K.SERVO_SLOW
    small = np.zeros((K.N_PAR - 1, 7, K.PAR_W))
    small.setflags(write=False)
    assert K.servo_tick(*args, small, o7, o6, fl, servo._wk, servo._piv) == K.SERVO_SLOW
