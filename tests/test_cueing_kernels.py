"""The compiled cueing tick (motionbridge/cueing/_kernels.py) against the readable implementation it ports
(MotionCueing(compiled=False)): same references, counters and internal state over long seeded random,
aggressive, fading, stroke-braking and rejected-input sequences; the scalar pieces one by one.

The port repeats the reference's arithmetic operation for operation (its matrix products are np.dot,
numpy's BLAS, as the reference's ``@``), so the two agree to rounding; the tolerance is 1e-12 relative
and absolute (1e-12 of a jerk of 10 m/s^3 is far below the limiter's 40-step bisection resolution)."""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionbridge.config import load_config
from motionbridge.conventions import G0_MPS2
from motionbridge.cueing import CueingInput, MotionCueing, params_from_config, profiles
from motionbridge.cueing import _kernels as K
from motionbridge.cueing import limiter as L
from motionbridge.cueing.fade import Fade
from motionbridge.cueing.scaling import ChannelScaling
from motionbridge.platform.geometry import servoflight

GEOM = servoflight()
PARAMS = params_from_config(load_config())
LEVEL_F = np.array([0.0, 0.0, -G0_MPS2])
FIELDS = ("x", "x_d1", "x_d2", "x_d3")


def _pair(params=PARAMS, engaged=True, guard=True):
    g = L.StrokeGuard(GEOM, params.limits.stroke_margin_m) if guard else None
    c = MotionCueing(params, GEOM.neutral_pose, g, engaged=engaged, compiled=True)
    r = MotionCueing(params, GEOM.neutral_pose, g, engaged=engaged, compiled=False)
    assert c._k is not None and r._k is None  # the comparison is between the kernel and the readable path
    return c, r


def _aggressive(seed, n, amp, hold):
    rng = np.random.default_rng(seed)
    rep = lambda a: np.repeat(a, hold, axis=0)[:n]  # noqa: E731
    f = rep(rng.normal(0, amp, (n // hold + 1, 3))) + LEVEL_F
    w = rep(rng.normal(0, amp / 10, (n // hold + 1, 3)))
    w1 = rep(rng.normal(0, amp, (n // hold + 1, 3)))
    e = np.clip(rep(rng.normal(0, 0.5, (n // hold + 1, 3))), -1.2, 1.2)
    return f, w, w1, e


def _close(a, b):
    return np.allclose(a, b, rtol=1e-12, atol=1e-12)


def _assert_same_state(c, r):
    assert c.counters.as_dict() == r.counters.as_dict()
    assert _close(c._state, r._state) and _close(c._tilt, r._tilt)
    assert _close(c.filters.z, r.filters.z)
    axes = list(r.limiter.axes) + list(r.tilt_limiters)
    ref_err = np.array([[a.e, a.ev, a.ea, a._d_a] for a in axes])
    assert _close(c._k.lim_s[:, :4], ref_err)
    assert [int(v) for v in c._k.counts[K.C_ACTED:K.C_ACTED + 8]] == [a.acted for a in axes]
    if r.limiter.guard is not None:
        assert _close(c._k.box, np.vstack([r.limiter.box_lo, r.limiter.box_hi]))


def _run_both(c, r, f, w, w1, e, each=None):
    worst = 0.0
    for k in range(len(f)):
        kw = dict(f_pilot_B_mps2=f[k], omega_B_radps=w[k], omega_d1_B_radps2=w1[k], euler_rad=e[k])
        if each is not None:
            each(k, c, r)
        a, b = c.step(**kw), r.step(**kw)
        for n in FIELDS:
            x, y = getattr(a, n), getattr(b, n)
            assert _close(x, y), (k, n, x - y)
            worst = max(worst, float(np.max(np.abs(x - y))))
    _assert_same_state(c, r)
    return worst


@pytest.mark.parametrize("algorithm, transform, seed, amp, hold", [
    ("c3", "euler", 3, 60.0, 20), ("c3", "body", 11, 20.0, 7), ("classical", "euler", 3, 60.0, 20),
    ("classical", "body", 5, 5.0, 150)])
def test_long_aggressive_sequences_match_the_reference(algorithm, transform, seed, amp, hold):
    p = replace(PARAMS, algorithm=algorithm, rotation_transform=transform)
    c, r = _pair(p)
    _run_both(c, r, *_aggressive(seed, 4000, amp, hold))
    cnt = r.counters
    assert cnt.any_limited > 0 and sum(cnt.tilt_rate_limited) > 0  # the limiters' branches were exercised


def test_stroke_braking_matches_the_reference():
    """The classical washout under 6 g random steps drives the reference into stroke braking."""
    c, r = _pair(replace(PARAMS, algorithm="classical"))
    _run_both(c, r, *_aggressive(0, 3000, 30.0, 60))
    assert r.counters.stroke_braking > 0
    assert c.counters.stroke_braking == r.counters.stroke_braking


def test_without_a_stroke_guard_matches_the_reference():
    c, r = _pair(guard=False)
    _run_both(c, r, *_aggressive(7, 2000, 20.0, 30))


def test_fading_in_out_and_reversed_midway_matches_the_reference():
    c, r = _pair(engaged=False)
    f, w, w1, e = _aggressive(21, 6000, 3.0, 100)

    def each(k, c, r):
        for m in (c, r):
            if k == 500:
                m.engage(1.5)
            elif k == 1300:  # reversed half-way through the fade
                m.disengage(1.0)
            elif k == 1800:
                m.engage(0.7)
            elif k == 4000:
                m.disengage(1.2)

    _run_both(c, r, f, w, w1, e, each)
    assert c.fade_gain == r.fade_gain == 0.0


def test_da42_profiles_match_the_reference():
    for name in sorted(profiles.ALL):
        prof = profiles.ALL[name](dt_s=PARAMS.dt_s, duration_s=3.0)
        c, r = _pair()
        _run_both(c, r, prof.f_pilot_B_mps2, prof.omega_B_radps, prof.omega_d1_B_radps2, prof.euler_rad)


@given(seed=st.integers(0, 2**31), amp=st.floats(0.5, 80.0), hold=st.integers(1, 300),
       algorithm=st.sampled_from(["c3", "classical"]), transform=st.sampled_from(["euler", "body"]),
       engaged=st.booleans(), fade_at=st.integers(0, 300))
@settings(max_examples=25, deadline=None, derandomize=True)
def test_random_sequences_match_the_reference(seed, amp, hold, algorithm, transform, engaged, fade_at):
    c, r = _pair(replace(PARAMS, algorithm=algorithm, rotation_transform=transform), engaged=engaged)

    def each(k, c, r):
        if k == fade_at:
            for m in (c, r):
                (m.disengage if engaged else m.engage)(0.2)

    _run_both(c, r, *_aggressive(seed, 600, amp, hold), each)


def test_rejected_inputs_leave_both_unchanged_with_the_same_message():
    c, r = _pair()
    f, w, w1, e = _aggressive(2, 400, 10.0, 25)
    _run_both(c, r, f[:200], w[:200], w1[:200], e[:200])
    for field, bad, match in (("f_pilot_B_mps2", [np.nan, 0.0, 1.0], "f_pilot_B_mps2 must be finite"),
                              ("euler_rad", [0.0, 0.0], "euler_rad must have 3 entries"),
                              ("omega_B_radps", [0.0, np.inf, 0.0], "omega_B_radps must be finite"),
                              ("omega_d1_B_radps2", "abc", "could not convert")):
        good = dict(f_pilot_B_mps2=f[200], omega_B_radps=w[200], omega_d1_B_radps2=w1[200], euler_rad=e[200])
        msgs = []
        for m in (c, r):
            last = m.last_reference
            with pytest.raises(ValueError, match=match) as exc:
                m.step(**{**good, field: bad})
            assert m.last_reference is last
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1]
    assert c.counters.rejected_inputs == r.counters.rejected_inputs == 4
    _run_both(c, r, f[200:], w[200:], w1[200:], e[200:])


def test_a_singular_platform_pitch_is_rejected_by_both_alike():
    c, r = _pair()
    msgs = []
    for m in (c, r):
        m._state[0, 4] = math.pi / 2 - m.neutral[4]  # a corrupted state: the platform at 90 deg pitch
        before = (m._state.copy(), m.filters.z.copy())
        with pytest.raises(ValueError, match="singular at pitch") as exc:
            m.step(CueingInput.level())
        assert np.array_equal(m._state, before[0]) and np.array_equal(m.filters.z, before[1])
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]
    assert c.counters.rejected_inputs == r.counters.rejected_inputs == 1


def test_a_non_finite_reference_is_refused_by_both_alike():
    c, r = _pair()
    msgs = []
    for m in (c, r):
        m._state[1, 0] = np.inf  # a corrupted state: infinite surge velocity
        with pytest.raises(ValueError, match="PoseReference.x_d1") as exc:
            m.step(CueingInput.level())
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]


def test_compiled_references_are_read_only_finite_and_fresh():
    c, _ = _pair()
    a = c.step(CueingInput.level())
    b = c.step(CueingInput.level())
    for n in FIELDS:
        x = getattr(a, n)
        assert x.shape == (6,) and x.dtype == np.float64 and not x.flags.writeable and np.all(np.isfinite(x))
        with pytest.raises(ValueError):
            x[0] = 1.0
        assert not np.shares_memory(x, getattr(b, n))
    assert c.last_reference is b


def test_cueing_input_rows_are_one_read_only_copy():
    f = np.array([1.0, 2.0, -9.0])
    inp = CueingInput(f, [0, 0, 0], np.zeros(3, dtype=np.float32), (0.1, 0.2, 0.3))
    f[0] = 5.0
    assert inp.f_pilot_B_mps2[0] == 1.0 and inp.omega_B_radps.dtype == np.float64
    assert inp._block.shape == (4, 3) and not inp._block.flags.writeable
    for i, n in enumerate(("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad")):
        assert np.shares_memory(getattr(inp, n), inp._block) and np.array_equal(getattr(inp, n), inp._block[i])
    with pytest.raises(ValueError, match="omega_B_radps must be finite"):  # fields checked in order
        CueingInput(np.zeros(3), [0, np.nan, 0], np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="euler_rad must have 3 entries"):
        CueingInput(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(2))


# ---------------------------------------------------------------- the scalar pieces
finite = st.floats(-50.0, 50.0, allow_nan=False)


@given(p=finite, v=finite, a=finite, jb=st.floats(0.01, 100.0), ab=st.floats(0.01, 20.0))
@settings(max_examples=300, deadline=None, derandomize=True)
def test_braking_and_viability_equal_the_reference(p, v, a, jb, ab):
    assert K.braking_peak(p, v, a, jb, ab) == L.braking_peak(p, v, a, jb, ab)
    assert K.braking_trough(p, v, a, jb, ab) == L.braking_trough(p, v, a, jb, ab)
    for hi in (p + 0.1, math.inf):
        assert K.viable_upper(hi, abs(v), ab, jb, p, v, a) == L.viable_upper(hi, abs(v), ab, jb, p, v, a)
        assert K.viable_lower(-hi, abs(v), ab, jb, p, v, a) == L.viable_lower(-hi, abs(v), ab, jb, p, v, a)


@given(x=st.floats(-1e6, 1e6, allow_nan=False), gain=st.floats(0.1, 5.0), xmax=st.floats(0.1, 50.0),
       rho=st.floats(0.34, 1.0))
@settings(max_examples=200, deadline=None, derandomize=True)
def test_scaling_equals_the_reference(x, gain, xmax, rho):
    ch = ChannelScaling(gain, xmax, rho * gain * xmax)
    sc = np.array([[ch.input_max, ch.output_max, *ch.coefficients[1:]]])
    assert K.scale(sc, 0, x) == ch(x)
    assert K.scale(sc, 0, 0.0) == 0.0


def test_fade_state_equals_the_reference():
    fd = Fade(0.0)
    fd.start(0.2, 1.0, 1.3)
    fd.start(0.9, 0.0, 0.8)  # reversed mid-way: a general septic
    fact = K.factorial_table()
    g = np.empty(4)
    for t in np.linspace(-0.5, 2.5, 997):
        K.fade_state(fd._coef, fact, fd._t0, fd._T, fd._target, float(t), g)
        assert np.array_equal(g, fd.state(float(t)))


def test_stroke_box_margin_equals_the_reference():
    guard = L.StrokeGuard(GEOM, PARAMS.limits.stroke_margin_m)
    c, _ = _pair()
    rng = np.random.default_rng(4)
    for _ in range(500):
        lo = -np.abs(rng.normal(0, 0.05, 6))
        hi = np.abs(rng.normal(0, 0.05, 6))
        ref = guard.box_margin_m(GEOM.neutral_pose + lo, GEOM.neutral_pose + hi)
        assert math.isclose(K.box_margin(c._k.guard, c._k.neutral, lo, hi), ref, rel_tol=1e-13, abs_tol=1e-15)


def test_step_block_equals_step_and_leaves_the_block_alone():
    """The runtime's path (a reused (4, 3) buffer into the kernel, no CueingInput) gives the same
    references and state as ``step`` on the compiled and on the reference pipeline."""
    c, r = _pair()
    c2, r2 = _pair()
    f, w, w1, e = _aggressive(7, 1500, 20.0, 40)
    buf = np.empty((4, 3))
    for k in range(len(f)):
        buf[:] = (f[k], w[k], w1[k], e[k])
        before = buf.copy()
        a, b = c.step_block(buf), r2.step_block(buf)
        assert np.array_equal(buf, before)
        x, y = c2.step(CueingInput.from_block(buf)), r.step(CueingInput.from_block(buf))
        for n in FIELDS:
            assert np.array_equal(getattr(a, n), getattr(x, n)), (k, n)
            assert _close(getattr(a, n), getattr(y, n)) and np.array_equal(getattr(b, n), getattr(y, n)), (k, n)
    _assert_same_state(c, r)
    assert c.counters.as_dict() == c2.counters.as_dict() == r2.counters.as_dict()


def test_step_block_rejects_a_bad_block_as_step_does():
    c, r = _pair()
    good = np.array([LEVEL_F, np.zeros(3), np.zeros(3), np.zeros(3)])
    for bad, match in ((np.array([LEVEL_F, [0, np.nan, 0], np.zeros(3), np.zeros(3)]), "omega_B_radps must be finite"),
                       (np.array([LEVEL_F, np.zeros(3), np.zeros(3), [np.inf, 0, 0]]), "euler_rad must be finite"),
                       (np.zeros((3, 3)), r"shape \(4, 3\)"),
                       (np.zeros((4, 3), dtype=np.float32) + np.nan, "f_pilot_B_mps2 must be finite")):
        msgs = []
        for m in (c, r):
            last = m.last_reference
            with pytest.raises(ValueError, match=match) as exc:
                m.step_block(bad)
            assert m.last_reference is last
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1] and msgs[0].startswith("cueing input rejected, holding the last reference: ")
    assert c.counters.rejected_inputs == r.counters.rejected_inputs == 4
    a, b = c.step_block(good), r.step_block(good)
    assert _close(a.x, b.x)


@given(a=st.floats(0.0, 1.0), seed=st.integers(0, 2**31))
@settings(max_examples=100, deadline=None, derandomize=True)
def test_blend_equals_the_numpy_first_order_hold(a, seed):
    rng = np.random.default_rng(seed)
    b0, b1 = rng.normal(0, 10, (4, 3)), rng.normal(0, 10, (4, 3))
    out = np.empty((4, 3))
    K.blend(b0, b1, a, out)
    assert np.array_equal(out, (1.0 - a) * b0 + a * b1)


@pytest.mark.parametrize("algorithm", ["c3", "classical"])
def test_filter_input_products_are_one_term_per_entry_and_exact(algorithm):
    """Bd u and D u are written out (K.input_columns: one nonzero per row), which equals the dense
    product bit for bit; a row with two nonzeros falls back to the dense BLAS product."""
    c, _ = _pair(replace(PARAMS, algorithm=algorithm))
    f = c.filters
    cols = K.input_columns(f.Bd, f.D)
    n = f.Ad.shape[0]
    assert cols.shape == (n + f.D.shape[0],)
    rng = np.random.default_rng(4)
    for _ in range(200):
        u = rng.normal(0, rng.uniform(1e-3, 1e3), 8)
        for M, c0 in ((f.Bd, 0), (f.D, n)):
            out = np.empty(M.shape[0])
            K._one_term_product(M, cols, c0, u, out)
            assert np.array_equal(out, M @ u)
    two = f.Bd.copy()
    two[0, 1] = 1.0
    assert K.input_columns(two, f.D).shape == (0,)


def test_compiled_tick_equals_the_reference_bit_for_bit():
    """The kernel's remaining dense products are BLAS as the reference's @ (np.dot into scratch), the
    others are exact: on this machine the two paths agree to the bit, not only to 1e-12 (the
    limiter's bisection turns a last-bit difference into ~1e-10 of jerk now and then)."""
    c, r = _pair()
    f, w, w1, e = _aggressive(3, 1500, 60.0, 20)
    for k in range(len(f)):
        kw = dict(f_pilot_B_mps2=f[k], omega_B_radps=w[k], omega_d1_B_radps2=w1[k], euler_rad=e[k])
        a, b = c.step(**kw), r.step(**kw)
        for n in FIELDS:
            assert np.array_equal(getattr(a, n), getattr(b, n)), (k, n)
    assert np.array_equal(c.filters.z, r.filters.z)


def test_packed_kernel_arrays_are_views_of_the_pipeline_parameters():
    c, _ = _pair()
    k, f = c._k, c.filters
    n = f.Ad.shape[0]
    assert k.kp.shape == (K.kp_size(n),) and k.ks.shape == (K.KS_N,)
    for view, base in ((k.neutral, k.kp), (k.scaling, k.kp), (k.lim_p, k.kp), (k.guard, k.kp), (k.fact, k.kp),
                       (k.lim_s, k.ks), (k.box, k.ks), (k.wk, k.ks)):
        assert np.shares_memory(view, base)
    assert np.array_equal(k.neutral, GEOM.neutral_pose) and np.array_equal(k.fact, K.factorial_table())
    o = K.KP_MAT
    for M in (f.Ad, f.Bd, f.C, f.D):
        assert np.array_equal(k.kp[o:o + M.size].reshape(M.shape), M)
        o += M.size
    assert o == k.kp.size
    assert np.array_equal(k.kp[K.KP_GTOP:K.KP_GTOP + 21].reshape(7, 3), k.guard[:, 3:6])
