"""Workspace limiter: braking manoeuvre vs brute force, limits never exceeded, C3 continuity, strokes."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionbridge.cueing.limiter import (
    AxisLimiter,
    AxisLimits,
    StrokeGuard,
    TrackingGains,
    braking_peak,
    viable_lower,
    viable_upper,
)
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import inverse_lengths, middle_length

DT = 0.001


def _brute_peak(p, v, a, jb, ab, h=1e-5):
    """Simulate the to-rest manoeuvre (bang-bang on sigma, accel held at -ab) with a tiny step."""
    peak = p
    for _ in range(2_000_000):
        sigma = v + a * abs(a) / (2 * jb)
        if abs(v) < 1e-7 and abs(a) < 1e-5:
            break
        j = -jb if sigma > 0 else jb
        if a <= -ab and j < 0:
            j = 0.0
        if a >= ab and j > 0:
            j = 0.0
        p += h * v + 0.5 * h * h * a + h**3 / 6 * j
        v += h * a + 0.5 * h * h * j
        a += h * j
        peak = max(peak, p)
        if v < 0 and sigma <= 0 and a >= -1e-9:
            break
    return peak


@given(v=st.floats(-0.4, 0.4), a=st.floats(-2.0, 2.0))
@settings(max_examples=25, deadline=None, derandomize=True)
def test_braking_peak_matches_a_brute_force_simulation(v, a):
    jb, ab = 20.0, 2.0
    exact = braking_peak(0.0, v, a, jb, ab)
    brute = _brute_peak(0.0, v, a, jb, ab)
    assert abs(exact - brute) <= 2e-4


def test_axis_limits_validation():
    with pytest.raises(ValueError, match="a_max\\^2 / j_max"):
        AxisLimits(-1.0, 1.0, 0.1, 3.0, 10.0)
    with pytest.raises(ValueError, match="bracket the neutral"):
        AxisLimits(0.1, 1.0, 0.4, 2.0, 40.0)


def _drive(lim, desired, dt=DT):
    """Run an AxisLimiter along desired (N, 4) rows (p, v, a, j); return the reference (N, 4)."""
    ax = AxisLimiter(lim, TrackingGains(), dt)
    out = np.zeros((len(desired), 4))
    s = np.zeros(3)
    for k in range(len(desired) - 1):
        prop = ax.propose(desired[k + 1, :3], desired[k, 3])
        out[k, :3] = s
        out[k, 3] = ax.tick_jerk(prop, desired[k + 1, 2])
        ax.commit(prop)
        s = np.array([prop.p, prop.v, prop.a])
    out[-1, :3] = s
    return out, ax


def _random_desired(seed, n, scale):
    """An aggressive C2 desired trajectory: random jerk steps, integrated (p, v, a, j)."""
    rng = np.random.default_rng(seed)
    j = np.repeat(rng.normal(0, scale, n // 50 + 1), 50)[:n]
    out = np.zeros((n, 4))
    for k in range(n - 1):  # exact constant-jerk steps, so the desired itself is consistent
        p, v, a = out[k, :3]
        out[k, 3] = j[k]
        out[k + 1, :3] = (p + DT * v + DT**2 / 2 * a + DT**3 / 6 * j[k], v + DT * a + DT**2 / 2 * j[k], a + DT * j[k])
    return out


@given(seed=st.integers(0, 10_000), scale=st.sampled_from([20.0, 100.0, 500.0]))
@settings(max_examples=10, deadline=None, derandomize=True)
def test_axis_limiter_never_exceeds_limits_and_stays_c3(seed, scale):
    lim = AxisLimits(-0.5, 0.6, 0.38, 2.7, 40.0)
    desired = _random_desired(seed, 4000, scale)
    out, ax = _drive(lim, desired)
    # the limiter's own bounds, up to its documented discretisation allowance (1e-5 m, 1e-6 m/s)
    assert np.all(out[:, 0] <= lim.p_hi + 1e-5) and np.all(out[:, 0] >= lim.p_lo - 1e-5)
    assert np.all(np.abs(out[:, 1]) <= lim.v_max + 1e-6)
    assert np.all(np.abs(out[:, 2]) <= lim.a_max + 1e-9)
    jmax = np.max(np.abs(out[:-1, 3]))
    assert np.isfinite(jmax)
    # continuity: every tick is the exact constant-jerk step of the reported jerk (to the filter's
    # within-tick jerk variation, absent here: the desired jerk is piecewise constant)
    p, v, a, j = out[:-1].T
    assert np.allclose(out[1:, 2], a + DT * j, atol=1e-9)
    assert np.allclose(out[1:, 1], v + DT * a + DT**2 / 2 * j, atol=1e-12)
    assert np.allclose(out[1:, 0], p + DT * v + DT**2 / 2 * a + DT**3 / 6 * j, atol=1e-12)
    assert ax.infeasible == 0


def test_limiter_is_transparent_inside_and_returns_to_the_desired_after_limiting():
    lim = AxisLimits(-0.2, 0.2, 0.38, 2.7, 40.0)
    t = np.arange(12000) * DT
    # desired: a smooth excursion to 0.35 m (beyond the bound) and back to 0, then rest
    bump = 0.35 * np.exp(-((t - 3.0) / 0.8) ** 2)
    d1 = np.gradient(bump, DT)
    d2 = np.gradient(d1, DT)
    d3 = np.gradient(d2, DT)
    out, ax = _drive(lim, np.column_stack([bump, d1, d2, d3]))
    assert ax.acted > 0
    assert np.max(out[:, 0]) <= 0.2 + 1e-9
    assert np.all(np.abs(out[1:1000, 0] - bump[1:1000]) < 1e-12)  # transparent while far from the limit
    assert abs(out[-1, 0] - bump[-1]) < 1e-5 and abs(out[-1, 1]) < 1e-5


@given(v=st.floats(-0.38, 0.38), a=st.floats(-2.7, 2.7), p=st.floats(-0.5, 0.6))
@settings(max_examples=100, deadline=None, derandomize=True)
def test_viability_implies_a_viable_successor_exists(p, v, a):
    """From a viable state the braking jerk keeps the next state viable (the invariant the proof uses)."""
    lim = AxisLimits(-0.5, 0.6, 0.38, 2.7, 40.0)
    jb = lim.j_brake
    up = viable_upper(lim.p_hi, lim.v_max, lim.a_max, jb, p, v, a)
    lo = viable_lower(lim.p_lo, lim.v_max, lim.a_max, jb, p, v, a)
    if not (up and lo):
        return
    ax = AxisLimiter(lim, TrackingGains(), DT)
    # put the limiter in that state with a desired that flies away upwards at full jerk
    ax.set_error(p, v, a, d_a=0.0)
    assert ax.propose((0.0, 0.0, 0.0), 0.0).feasible


# ---------------------------------------------------------------- strokes
def test_stroke_guard_bound_holds_for_random_poses_in_random_boxes():
    geom = servoflight()
    guard = StrokeGuard(geom, 0.0)
    rng = np.random.default_rng(7)
    n = geom.neutral_pose
    for _ in range(60):
        c = n + rng.uniform(-1, 1, 6) * np.array([0.3, 0.3, 0.15, 0.2, 0.2, 0.2])
        w = rng.uniform(0, 1, 6) * np.array([0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
        margin = guard.box_margin_m(c - w, c + w)
        for _ in range(20):
            x = c + rng.uniform(-1, 1, 6) * w
            L = np.append(inverse_lengths(geom, x), middle_length(geom, x))
            dist = min(np.min(L - geom.min_length_m), np.min(geom.max_length_m - L))
            assert dist >= margin - 1e-12
