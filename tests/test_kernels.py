"""The servo tick's linear algebra against LAPACK, and the tick's behaviour: forward kinematics inverts the
measured lengths, a failed one keeps the last pose, a bad reference raises and leaves the servo unchanged,
an ill-conditioned Q takes the least-squares fallback, outputs are not reused, and the same code runs
without the jit."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.config import load_config
from motionbridge.platform import linalg
from motionbridge.platform.control import build_controller
from motionbridge.platform.forces import q_matrix
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import inverse_lengths, middle_length
from motionbridge.platform.limits import TABLE1
from motionbridge.platform.plant import PlantParams
from motionbridge.platform.servo import PlatformServo, ServoSettings

GEOM = servoflight()
N0 = GEOM.neutral_pose
_half = 0.6 * np.minimum(TABLE1.hi - N0, N0 - TABLE1.lo)
CONTROLLER = build_controller(GEOM, PlantParams.from_config(load_config()))


# ---------------------------------------------------------------- the small dense solves and their guard
def _matrix_with_singular_values(rng, s):
    n = len(s)
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    v, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return np.ascontiguousarray(u @ np.diag(s) @ v.T)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(0.0, 6.0))
def test_lu_solve_matches_lapack(seed, n, log_cond):
    rng = np.random.default_rng(seed)
    A = _matrix_with_singular_values(rng, np.logspace(0, -log_cond, n)) * rng.uniform(0.1, 10)
    A[[0, n - 1]] = A[[n - 1, 0]]  # make pivoting matter
    b = rng.standard_normal(n)
    LU, piv, ok = linalg.lu_factor(A)
    assert ok
    x = linalg.lu_solve(LU, piv, b)
    ref = np.linalg.solve(A, b)
    assert np.linalg.norm(x - ref) <= 1e-13 * 10**log_cond * np.linalg.norm(ref) + 1e-300
    np.testing.assert_allclose(A @ x, b, atol=1e-12 * np.linalg.norm(A) * np.linalg.norm(x))


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(-1.5, 1.5))
def test_condition_guard_decides_as_the_two_norm_condition_number(seed, n, log_ratio):
    """Matrices with cond_2 from 1/30 to 30 times the limit: accepted exactly when LAPACK's cond_2 <= limit
    (away from the limit by more than the two SVDs' rounding); the value reported on acceptance bounds
    cond_2 from above (at most n times it), on rejection it is cond_2."""
    rng = np.random.default_rng(seed)
    cond_max = 1e4
    c2_target = cond_max * 10**log_ratio
    s = np.sort(np.concatenate([[1.0, 1.0 / c2_target], rng.uniform(1.0 / c2_target, 1.0, n - 2)]))[::-1]
    A = _matrix_with_singular_values(rng, s * rng.uniform(0.01, 100))
    c2 = np.linalg.cond(A)
    _, _, cond = linalg.factor_guarded(A, cond_max)
    if abs(c2 - cond_max) > 1e-9 * cond_max:
        assert (cond <= cond_max) == (c2 <= cond_max)
    if cond <= cond_max:
        assert c2 * (1 - 1e-9) <= cond <= n * c2 * (1 + 1e-9)
    else:
        assert cond == pytest.approx(c2, rel=1e-9)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31), st.sampled_from([6, 7]), st.floats(0.0, 8.0), st.booleans())
def test_cond2_matches_lapack_svd(seed, n, log_cond, dense):
    """cond2 (one-sided Jacobi) = np.linalg.cond (LAPACK's SVD) to about n eps cond_2^2, over cond_2 from
    1 to 1e8: random dense matrices and ones with set singular values."""
    rng = np.random.default_rng(seed)
    if dense:
        A = rng.standard_normal((n, n))
    else:
        A = _matrix_with_singular_values(rng, np.logspace(0, -log_cond, n)) * rng.uniform(0.01, 100)
    ref = np.linalg.cond(A)
    got = linalg.cond2(A)
    # both are backward stable: each singular value within about n eps s_max, so cond_2 within n eps cond_2^2
    assert abs(got - ref) <= 8 * n * np.finfo(float).eps * ref * ref


def test_cond2_of_singular_non_finite_and_orthogonal_matrices():
    assert linalg.cond2(np.ones((7, 7))) > 1e15
    assert linalg.cond2(np.zeros((6, 6))) == np.inf
    B = np.eye(6)
    B[2, 3] = np.nan
    assert linalg.cond2(B) == np.inf
    Q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((7, 7)))
    assert linalg.cond2(Q) == pytest.approx(1.0, abs=1e-13)
    assert linalg.cond2(np.diag([4.0, 2.0, 1.0, 0.5, 3.0, 1.5])) == pytest.approx(8.0, rel=1e-15)


def test_condition_guard_rejects_singular_and_non_finite_matrices():
    assert linalg.factor_guarded(np.ones((7, 7)), 1e4)[2] == np.inf
    B = np.eye(6)
    B[2, 3] = np.nan
    assert linalg.factor_guarded(B, 1e4)[2] == np.inf
    assert linalg.factor_guarded(np.zeros((6, 6)), 1e4)[2] == np.inf


# ---------------------------------------------------------------- the servo tick
def _lengths7(x):
    return np.append(inverse_lengths(GEOM, x), middle_length(GEOM, x))


def _sensor_walk(n, seed, quantise=True):
    """Reference samples along a smooth motion and sensor readings around it (strokes of a pose near the
    reference, encoder-quantised unless told otherwise; chamber pressures wandering over the working range),
    with the true pose."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    w = 2 * np.pi * 0.7
    amp = 0.5 * _half
    ph = rng.uniform(0, 2 * np.pi, 6)
    for k in range(n):
        s, c = np.sin(w * t[k] + ph), np.cos(w * t[k] + ph)
        x = N0 + amp * s
        xt = x + rng.normal(0, 1e-4, 6)
        stroke = _lengths7(xt) - GEOM.retracted_length_m
        if quantise:
            stroke = np.round(stroke / 1e-5) * 1e-5
        p1 = 2.0e5 + 4e5 * rng.random(7)
        p2 = 2.0e5 + 5e5 * rng.random(7)
        yield (stroke, p1, p2, x, amp * w * c, -amp * w * w * s, -amp * w**3 * c), xt


def test_the_pose_estimate_inverts_the_measured_lengths_tick_by_tick():
    """Forward kinematics (eq 5) from the previous tick's estimate: the true pose to 1e-9, in at most 3
    Newton iterations after the first tick (from neutral); the commands are finite and within [-1, 1]."""
    servo = PlatformServo(GEOM, CONTROLLER)
    servo.reset(N0)
    for k, (inputs, x_true) in enumerate(_sensor_walk(200, 3, quantise=False)):
        out = servo.step(*inputs)
        assert out.fk_ok and (k == 0 or out.fk_iterations <= 3)
        np.testing.assert_allclose(out.pose_meas, x_true, atol=1e-9)
        np.testing.assert_array_equal(servo.pose_meas, out.pose_meas)
        assert np.all(np.isfinite(out.u)) and np.all(np.abs(out.u) <= 1.0)
        assert out.forces.distribution.ok and out.forces.distribution.source == "measured"
    assert servo.fk_failures == 0


def test_the_servo_keeps_the_last_pose_when_forward_kinematics_fails():
    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(2, 9)
    (stroke, p1, p2, x, v1, v2, v3), _ = next(walk)
    servo.step(stroke, p1, p2, x, v1, v2, v3)
    before = servo.pose_meas.copy()
    bad = stroke.copy()
    bad[2] = -0.5  # far below the retracted end
    out = servo.step(bad, p1, p2, x, v1, v2, v3)
    assert not out.fk_ok and out.fk_iterations == 0 and servo.fk_failures == 1
    np.testing.assert_array_equal(servo.pose_meas, before)
    np.testing.assert_array_equal(out.pose_meas, before)
    assert out.control.state.initialised and np.all(np.isfinite(out.u))


def test_the_servo_outputs_are_not_overwritten_by_later_ticks():
    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(3, 11)
    first = servo.step(*next(walk)[0])
    kept = {n: np.array(getattr(first.control, n)) for n in ("u", "force_n", "force_target_n")}
    kept_pose, kept_stroke = first.pose_meas.copy(), first.references.stroke_m.copy()
    kept_theta = first.control.state.theta_n.copy()
    for inputs, _ in walk:
        servo.step(*inputs)
    for n, v in kept.items():
        np.testing.assert_array_equal(getattr(first.control, n), v)
    np.testing.assert_array_equal(first.pose_meas, kept_pose)
    np.testing.assert_array_equal(first.references.stroke_m, kept_stroke)
    np.testing.assert_array_equal(first.control.state.theta_n, kept_theta)
    first.pose_meas[:] = 0.0  # the output's pose is a copy: the servo's estimate is untouched
    assert np.all(servo.pose_meas != 0.0)


def test_the_servo_rejects_bad_references_and_leaves_its_state_unchanged():
    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(2, 13)
    servo.step(*next(walk)[0])
    (stroke, p1, p2, x, v1, v2, v3), _ = next(walk)
    state, pose = servo.state, servo.pose_meas.copy()
    cases = (((x, v1, [0, np.nan, 0, 0, 0, 0], v3), "x_d2 must be 6 finite"),
             ((x[:5], v1, v2, v3), "x must be 6 finite"),
             ((x, v1, v2, np.zeros((2, 3))), "x_d3 must be 6 finite"),
             ((x + [0, 0, 0, 0, 1.5, 0], v1, v2, v3), "pitch"))
    for refs, msg in cases:
        with pytest.raises(ValueError, match=msg):
            servo.step(stroke, p1, p2, *refs)
        assert servo.state is state and servo.fk_failures == 0
        np.testing.assert_array_equal(servo.pose_meas, pose)
    with pytest.raises(ValueError, match="stroke_m must be 7"):
        servo.step(stroke[:6], p1, p2, x, v1, v2, v3)
    assert servo.state is state


def test_an_ill_conditioned_q_takes_the_least_squares_distribution():
    """With a limit below Q's condition number at both the measured and the reference pose the forces are
    the least-squares solution of Q f = [wrench; 0] (flagged not ok), and the tick still commands."""
    servo = PlatformServo(GEOM, CONTROLLER, ServoSettings(cond_max=2.0))
    (stroke, p1, p2, x, v1, v2, v3), _ = next(_sensor_walk(1, 17))
    out = servo.step(stroke, p1, p2, x, v1, v2, v3)
    dist = out.forces.distribution
    assert dist.source == "least-squares" and not dist.ok
    assert dist.condition_number == pytest.approx(np.linalg.cond(q_matrix(GEOM, out.pose_meas)), rel=1e-9)
    from motionbridge.platform.dynamics import required_wrench

    rhs = np.append(required_wrench(GEOM, out.pose_meas, v1, v2), 0.0)
    want = np.linalg.lstsq(q_matrix(GEOM, out.pose_meas), rhs, rcond=1.0 / 2.0)[0]
    np.testing.assert_allclose(out.forces.force_n, want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)))
    assert np.all(np.isfinite(out.u))


def test_the_servo_takes_lists_and_readonly_arrays_alike():
    walk = [inputs for inputs, _ in _sensor_walk(2, 19)]
    a, b = PlatformServo(GEOM, CONTROLLER), PlatformServo(GEOM, CONTROLLER)
    for inputs in walk:
        ro = []
        for v in inputs:
            v = np.array(v)
            v.setflags(write=False)
            ro.append(v)
        np.testing.assert_array_equal(a.step(*ro).u, b.step(*[list(v) for v in inputs]).u)


def test_the_tick_is_cached_on_disk():
    """Plain ``cache=True``: numba's index of the tick's compiled code sits beside the module."""
    cache = Path(__file__).resolve().parents[1] / "motionbridge" / "platform" / "__pycache__"
    assert list(cache.glob("servo.servo_tick-*.nbi")), sorted(p.name for p in cache.glob("servo.*"))


def test_the_servo_runs_without_the_jit():
    """Under NUMBA_DISABLE_JIT=1 the same code runs as Python and gives the compiled tick's numbers."""
    code = (
        "import numpy as np\n"
        "from motionbridge.config import load_config\n"
        "from motionbridge.platform.control import build_controller\n"
        "from motionbridge.platform.geometry import servoflight\n"
        "from motionbridge.platform.kinematics import cylinder_references\n"
        "from motionbridge.platform.plant import PlantParams\n"
        "from motionbridge.platform.servo import PlatformServo\n"
        "g = servoflight(); z = np.zeros(6); x = g.neutral_pose + [0.01, 0, 0, 0.02, 0, 0]\n"
        "s = PlatformServo(g, build_controller(g, PlantParams.from_config(load_config())))\n"
        "ref = cylinder_references(g, x, z, z, z)\n"
        "for _ in range(3):\n"
        "    out = s.step(ref.stroke_m, np.full(7, 3e5), np.full(7, 4.5e5), g.neutral_pose, z, z, z)\n"
        "print(json.dumps({'u': out.u.tolist(), 'pose': out.pose_meas.tolist()}))\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    runs = [subprocess.run([sys.executable, "-c", "import json\n" + code], env=e, capture_output=True, text=True,
                           timeout=600) for e in (env, dict(os.environ))]
    for r in runs:
        assert r.returncode == 0, r.stderr
    plain, jit = (json.loads(r.stdout.strip().splitlines()[-1]) for r in runs)
    np.testing.assert_allclose(plain["pose"], jit["pose"], atol=1e-12)
    np.testing.assert_allclose(plain["u"], jit["u"], rtol=1e-9, atol=1e-12)


def test_read_only_references_take_the_same_compiled_tick():
    """A record's read-only arrays (the cueing's checked reference) and fresh ones reach the same
    specialisation of the compiled tick: a second one would be loaded from numba's cache at its first
    call, ~100 ms inside the live loop (measured: the first engaged tick of a live run)."""
    from motionbridge.platform import servo as servo_module

    servo = PlatformServo(GEOM, CONTROLLER)
    walk = _sensor_walk(3, 5)
    stroke, p1, p2, x, v1, v2, v3 = next(walk)[0]
    servo.step(stroke, p1, p2, x, v1, v2, v3)
    n = len(servo_module._servo_tick_entry.signatures)
    frozen = []
    for a in (x, v1, v2, v3):
        a = np.array(a, dtype=float)
        a.setflags(write=False)
        frozen.append(a)
    servo.step(stroke, p1, p2, *frozen)
    assert len(servo_module._servo_tick_entry.signatures) == n
