"""The cueing pipeline: signs, washout, C3 continuity, limits and strokes under aggressive inputs,
rejected inputs, fade, configuration."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionbridge.config import ConfigError, load_config
from motionbridge.conventions import G0_MPS2, GRAVITY_B_MPS2, R_from_euler
from motionbridge.cueing import CueingInput, MotionCueing, PoseReference, build_cueing, params_from_config
from motionbridge.cueing import profiles
from motionbridge.cueing.limiter import StrokeGuard
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import cylinder_references
from motionbridge.platform.limits import TABLE1

GEOM = servoflight()
CFG = load_config()
PARAMS = params_from_config(CFG)
LEVEL_F = np.array([0.0, 0.0, -G0_MPS2])
Z3 = np.zeros(3)


def _cueing(params=PARAMS, engaged=True):
    return MotionCueing(params, GEOM.neutral_pose, StrokeGuard(GEOM, params.limits.stroke_margin_m), engaged=engaged)


def _run(m, f=None, w=None, w1=None, e=None, n=1000):
    refs = []
    for k in range(n):
        refs.append(m.step(f_pilot_B_mps2=LEVEL_F if f is None else f(k), omega_B_radps=Z3 if w is None else w(k),
                           omega_d1_B_radps2=Z3 if w1 is None else w1(k), euler_rad=Z3 if e is None else e(k)))
    return np.array([np.concatenate([r.x, r.x_d1, r.x_d2, r.x_d3]) for r in refs])


def _cab_specific_force(row):
    """Specific force the pilot feels in the cab: R^T (x'' - g), from the reference (small rotation rates)."""
    R = R_from_euler(row[3:6])
    return R.T @ (row[12:15] - GRAVITY_B_MPS2)


def test_level_flight_keeps_the_platform_at_neutral():
    out = _run(_cueing(), n=500)
    assert np.allclose(out[:, :6], GEOM.neutral_pose, atol=1e-12)
    assert np.allclose(out[:, 6:], 0.0, atol=1e-12)


def test_forward_specific_force_tilts_nose_up_and_the_cab_force_points_forward():
    out = _run(_cueing(), f=lambda k: np.array([1.5, 0.0, -G0_MPS2]), n=12000)
    assert out[-1, 4] > 0.05  # nose-up
    assert out[200, 12] > 0  # onset: the platform accelerates forward
    f_cab = _cab_specific_force(out[-1])
    assert f_cab[0] > 0.5 * PARAMS.c3.tilt.gain * 1.5  # sustained: gravity in the cab presses the pilot back
    assert abs(out[-1, 0] - GEOM.neutral_pose[0]) < 0.01  # translation washed out


def test_rightward_specific_force_rolls_left_so_the_seat_pushes_the_pilot_right():
    out = _run(_cueing(), f=lambda k: np.array([0.0, 1.5, -G0_MPS2]), n=12000)
    assert out[-1, 3] < -0.05  # left wing down
    f_cab = _cab_specific_force(out[-1])
    assert f_cab[1] > 0.5 * PARAMS.c3.tilt.gain * 1.5  # the same sign as the aircraft's f_y
    assert out[200, 13] > 0  # onset: the platform accelerates right


def test_pitch_up_rate_pitches_the_platform_up():
    q = 0.1
    out = _run(_cueing(), w=lambda k: np.array([0.0, q, 0.0]),
               w1=lambda k: np.array([0.0, q / 0.2 if k < 200 else 0.0, 0.0]), n=600)
    assert out[-1, 4] > 0.0 and out[-1, 10] > 0.0


def test_washout_returns_to_neutral_after_a_sustained_acceleration():
    f = lambda k: np.array([0.0, 0.0, -G0_MPS2 - (2.0 if k > 100 else 0.0)])  # sustained 0.2 g up
    out = _run(_cueing(), f=f, n=15000)
    assert np.max(np.abs(out[:, 2] - GEOM.neutral_pose[2])) > 0.02
    assert np.allclose(out[-1, :6], GEOM.neutral_pose, atol=2e-3)
    assert np.allclose(out[-1, 6:12], 0.0, atol=2e-3)


def test_pipeline_matches_the_continuous_heave_filter():
    """Small heave step through the whole pipeline = the eq 52 closed form (scipy) to the scaling's cubic."""
    from scipy import signal

    from motionbridge.cueing.filters import c3_highpass

    amp = 0.05
    out = _run(_cueing(), f=lambda k: np.array([0.0, 0.0, -G0_MPS2 + amp]), n=3000)
    ch = PARAMS.c3.heave
    chain = c3_highpass(ch.gain, ch.omega_hp_rad_s, ch.omega_c_rad_s)
    t = np.arange(3000) * PARAMS.dt_s
    _, y = signal.step(signal.lti(chain.num, chain.den), T=t)
    gain = PARAMS.scaling.heave(amp) / amp
    assert np.max(np.abs((out[:, 2] - GEOM.neutral_pose[2]) - gain * amp * y)) < 1e-6 * np.max(np.abs(y)) + 1e-9


def _check_reference(out, dt, strict=True):
    off = out[:, :6]
    assert np.all(off <= TABLE1.hi + 1e-9) and np.all(off >= TABLE1.lo - 1e-9)
    assert np.all(np.abs(out[:, 6:12]) <= TABLE1.vel + 1e-9)
    assert np.all(np.abs(out[:, 12:18]) <= TABLE1.acc + 1e-9)
    # C3: x, x', x'' continuous (increments bounded by the next derivative), x''' finite and bounded
    j = out[:-1, 18:24]
    assert np.all(np.isfinite(j))
    jb = np.max(np.abs(j), axis=0) + 1e-9
    # the reported jerk is the tick-mean jerk: the acceleration sequence is its exact integral
    assert np.allclose(np.diff(out[:, 12:18], axis=0), dt * j, atol=1e-9)
    assert np.all(np.abs(np.diff(out[:, 12:18], axis=0)) <= dt * jb + 1e-9)
    amax = np.max(np.abs(out[:, 12:18]), axis=0)
    if strict:  # the classical washout's acceleration steps leave its velocity half a tick ahead
        assert np.all(np.abs(np.diff(out[:, 6:12], axis=0)) <= dt * (amax + dt * jb) + 1e-12)
    vmax = np.max(np.abs(out[:, 6:12]), axis=0)
    assert np.all(np.abs(np.diff(out[:, :6], axis=0)) <= dt * (vmax + dt * amax) + 1e-12)
    for row in out[::25]:
        cr = cylinder_references(GEOM, row[:6], row[6:12], row[12:18], row[18:24])
        assert cr.ok, cr.stroke_m


@given(seed=st.integers(0, 100_000), amp=st.sampled_from([5.0, 20.0, 60.0]),
       algorithm=st.sampled_from(["c3", "classical"]))
@settings(max_examples=8, deadline=None, derandomize=True)
def test_aggressive_random_inputs_never_leave_the_workspace_and_stay_c3(seed, amp, algorithm):
    rng = np.random.default_rng(seed)
    n = 2500
    hold = rng.integers(5, 200)
    f = np.repeat(rng.normal(0, amp, (n // hold + 1, 3)), hold, axis=0)[:n] + LEVEL_F
    w = np.repeat(rng.normal(0, amp / 10, (n // hold + 1, 3)), hold, axis=0)[:n]
    w1 = np.repeat(rng.normal(0, amp, (n // hold + 1, 3)), hold, axis=0)[:n]
    e = np.clip(np.repeat(rng.normal(0, 0.5, (n // hold + 1, 3)), hold, axis=0)[:n], -1.2, 1.2)
    m = _cueing(replace(PARAMS, algorithm=algorithm))
    out = _run(m, f=lambda k: f[k], w=lambda k: w[k], w1=lambda k: w1[k], e=lambda k: e[k], n=n)
    _check_reference(out, PARAMS.dt_s)
    assert m.counters.infeasible == 0


def test_stroke_guard_brakes_where_table1_alone_would_break_a_stroke():
    """A desired pose inside Table 1 on every axis but beyond a cylinder's stroke: the reference stops
    short of it (stroke braking), stays C3 and keeps every cylinder inside its stroke."""
    from motionbridge.cueing.mca import ReferenceLimiter, workspace_axis_limits

    dt = PARAMS.dt_s
    target = np.array([0.45, 0.45, 0.25, 0.2, 0.3, 0.25])  # each inside 0.95 x Table 1 about neutral
    lim = ReferenceLimiter(workspace_axis_limits(PARAMS, GEOM.neutral_pose), PARAMS.tracking, dt,
                           GEOM.neutral_pose, StrokeGuard(GEOM, PARAMS.limits.stroke_margin_m))
    n = 5000
    t = np.arange(n + 1) * dt
    u = np.clip(t / 3.0, 0, 1)
    s = u**4 * (35 - 84 * u + 70 * u**2 - 20 * u**3)
    s1 = 140 * u**3 * (1 - u) ** 3 / 3.0
    s2 = 420 * u**2 * (1 - u) ** 2 * (1 - 2 * u) / 9.0
    s3 = 840 * u * (1 - u) * (1 - 5 * u + 5 * u**2) / 27.0
    rows = []
    state = np.zeros((3, 6))
    for k in range(n):
        d_next = np.outer([s[k + 1], s1[k + 1], s2[k + 1]], target)
        nxt, jerk, _ = lim.step(d_next, s3[k] * target, s2[k] * target)
        rows.append(np.concatenate([GEOM.neutral_pose + state[0], state[1], state[2], jerk]))
        state = nxt
    out = np.array(rows)
    assert lim.stroke_braking > 0
    assert lim.stroke_infeasible == 0
    _check_reference(out, dt)


@pytest.mark.parametrize("name", sorted(profiles.ALL))
def test_da42_profiles_stay_inside_with_the_workspace_limiter_rarely_acting(name):
    prof = profiles.ALL[name](dt_s=0.002, duration_s=12.0)
    m = _cueing(replace(PARAMS, dt_s=0.002))
    out = np.array([np.concatenate([(r := m.step(**prof.sample(k))).x, r.x_d1, r.x_d2, r.x_d3])
                    for k in range(len(prof))])
    _check_reference(out, 0.002)
    assert m.counters.stroke_braking == 0
    assert m.counters.any_limited <= 0.02 * len(prof)


@pytest.mark.parametrize("field, bad", [("f_pilot_B_mps2", np.array([np.nan, 0, -9.8])),
                                        ("omega_B_radps", np.array([0, np.inf, 0])),
                                        ("euler_rad", np.array([0.0, 0.0])),
                                        ("omega_d1_B_radps2", np.array([0, 0, -np.inf]))])
def test_bad_input_is_rejected_and_the_reference_holds(field, bad):
    m = _cueing()
    twin = _cueing()
    f = np.array([1.0, 0.5, -G0_MPS2])
    good = dict(f_pilot_B_mps2=f, omega_B_radps=np.array([0.01, 0.02, 0.0]), omega_d1_B_radps2=np.array([0.1, 0, 0]),
                euler_rad=np.array([0.01, 0.02, 0.3]))
    for _ in range(300):
        m.step(**good)
        twin.step(**good)
    last = m.last_reference
    with pytest.raises(ValueError, match=field):
        m.step(**{**good, field: bad})
    assert m.last_reference is last
    assert m.counters.rejected_inputs == 1
    a, b = m.step(**good), twin.step(**good)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.x_d3, b.x_d3)


def test_engage_and_disengage_fade_smoothly_and_end_at_neutral():
    m = _cueing(engaged=False)
    f = lambda k: np.array([1.0, -0.8, -G0_MPS2 - 0.5])
    pre = _run(m, f=f, n=2000)
    assert np.allclose(pre[:, :6], GEOM.neutral_pose, atol=1e-12)
    m.engage(1.5)
    mid = _run(m, f=f, n=3000)
    m.disengage(1.5)
    post = _run(m, f=f, n=8000)
    allrows = np.vstack([pre, mid, post])
    _check_reference(allrows, PARAMS.dt_s)
    assert np.max(np.abs(mid[:, 4])) > 0.02
    assert np.allclose(post[-1, :6], GEOM.neutral_pose, atol=1e-6)
    assert np.allclose(post[-1, 6:], 0.0, atol=1e-5)


def test_fade_is_c3_and_reversible_midway():
    from motionbridge.cueing.fade import Fade

    fd = Fade(0.0)
    fd.start(0.0, 1.0, 2.0)
    g = np.array([fd.state(t) for t in np.arange(0, 1.0, 0.001)])
    fd.start(1.0, 0.0, 2.0)
    g2 = np.array([fd.state(t) for t in np.arange(1.0, 3.5, 0.001)])
    allg = np.vstack([g, g2])
    assert np.max(np.abs(np.diff(allg[:, :3], axis=0))) < 0.01  # no steps in g, g', g''
    assert np.max(np.abs(np.diff(allg[:, 3]))) < 0.1  # third derivative continuous too (steps ~ dt g'''')
    assert math.isclose(allg[-1, 0], 0.0, abs_tol=1e-12)
    assert math.isclose(Fade(0.0).state(0.0)[0], 0.0)


def test_configuration_selects_the_algorithm_and_names_bad_fields(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text('[cueing]\nalgorithm = "classical"\n')
    m = build_cueing(load_config(f), GEOM)
    assert m.params.algorithm == "classical"
    f.write_text('[cueing.c3.surge]\nomega_c_rad_s = 0.5\n')
    with pytest.raises(ConfigError, match="cueing.c3.surge"):
        build_cueing(load_config(f), GEOM)
    f.write_text('[cueing]\nalgorithm = "fancy"\n')
    with pytest.raises(ConfigError, match="cueing.algorithm"):
        build_cueing(load_config(f), GEOM)


def test_pose_reference_is_frozen_and_validated():
    r = PoseReference.checked(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError):
        r.x[0] = 1.0
    with pytest.raises(ValueError, match="x_d2"):
        PoseReference.checked(np.zeros(6), np.zeros(6), np.full(6, np.nan), np.zeros(6))
    assert CueingInput.level().f_pilot_B_mps2[2] == -G0_MPS2
