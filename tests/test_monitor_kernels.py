"""The compiled monitor kernels against the readable numpy statements in :mod:`motionbridge.monitors`."""

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from motionbridge import _monitor_kernels as MK
from motionbridge.config import load_config
from motionbridge.monitors import CLIP_TOP_MIN_PA, _force_rate_at_supply



def _models():
    from motionbridge.runtime import Bridge

    b = Bridge(load_config(), channel="test_monitor_kernels")
    try:
        return b.servo.controller.outer, b.servo.controller.middle
    finally:
        b.close()


OUTER, MIDDLE = _models()
CONSTS = MK.pack_models(OUTER, MIDDLE)


def _reference_terms(stroke, v, p1, p2, ps):
    frs = [_force_rate_at_supply(m, stroke[sl], v[sl], p1[sl], p2[sl], ps) for m, sl in
           ((OUTER, slice(0, 6)), (MIDDLE, slice(6, 7)))]
    return (np.concatenate([f.f3_n_s for f in frs]), np.concatenate([f.g_pos for f in frs]),
            np.concatenate([f.g_neg for f in frs]))


state = st.tuples(
    st.lists(st.floats(-0.05, 1.2), min_size=7, max_size=7),
    st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7),
    st.lists(st.floats(0.5e5, 12e5), min_size=7, max_size=7),
    st.lists(st.floats(0.5e5, 12e5), min_size=7, max_size=7),
    st.floats(0.5e5, 12e5),
)


@settings(max_examples=200, deadline=None)
@given(state)
def test_force_rate_terms_match_the_numpy_model(x):
    stroke, v, p1, p2, ps = (np.array(a, dtype=float) if isinstance(a, list) else a for a in x)
    out = np.zeros((3, 7))
    MK.force_rate_terms(CONSTS, stroke, v, p1, p2, ps, out)
    f3, gp, gn = _reference_terms(stroke, v, p1, p2, ps)
    np.testing.assert_allclose(out[0], f3, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(out[1], gp, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(out[2], gn, rtol=1e-12, atol=1e-6)


def test_valve_residual_window_matches_deque_sums():
    """The ring buffers give the residual of the deque formulation (monitors' earlier readable form)."""
    rng = np.random.default_rng(3)
    W, dt = 20, 1e-3
    ring, fring = np.zeros((W, 3, 7)), np.zeros((W + 1, 7))
    terms, r, allowed = np.zeros((3, 7)), np.zeros(7), np.zeros(7)
    fh, ph = deque(maxlen=W + 1), deque(maxlen=W)
    n_full = 0
    for k in range(120):
        stroke = rng.uniform(0.05, 1.0, 7)
        v = rng.normal(0, 0.3, 7)
        p1, p2 = rng.uniform(2e5, 8e5, 7), rng.uniform(2e5, 8e5, 7)
        ps = 8.5e5
        u = rng.uniform(-1, 1, 7)
        force = rng.normal(0, 2000, 7)
        full = MK.valve_residual_step(CONSTS, stroke, v, p1, p2, ps, u, force, ring, fring, k, dt, 0.5, 0.3,
                                      terms, r, allowed)
        f3, gp, gn = _reference_terms(stroke, v, p1, p2, ps)
        gu = np.where(u >= 0, gp, gn) * u
        fh.append(force.copy())
        ph.append((f3 + gu, np.maximum(gp, gn), np.abs(f3) + np.abs(gu)))
        assert full == (len(fh) > W)
        if full:
            n_full += 1
            g_int = np.maximum(sum(x[1] for x in ph) * dt, 1e-9)
            r_ref = (fh[-1] - fh[0] - sum(x[0] for x in ph) * dt) / g_int
            allowed_ref = 0.5 + 0.3 * sum(x[2] for x in ph) * dt / g_int
            np.testing.assert_allclose(r, r_ref, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(allowed, allowed_ref, rtol=1e-9)
    assert n_full == 120 - W


def test_stuck_encoder_run_lengths_match_the_window():
    """Run lengths give the window's answer: all n readings equal and all n reference rates fast."""
    rng = np.random.default_rng(4)
    n = 18
    last, eq, mov, stuck = np.zeros(7), np.zeros(7, np.int64), np.zeros(7, np.int64), np.zeros(7, np.bool_)
    smax = np.full(7, 1.15)
    hist_s, hist_r = deque(maxlen=n), deque(maxlen=n)
    seen_stuck = 0
    s = rng.uniform(0.1, 1.0, 7).round(5)
    for k in range(600):
        change = rng.uniform(size=7) < 0.05  # readings mostly frozen: long runs happen
        s = np.where(change, (s + rng.normal(0, 1e-4, 7)).round(5), s)
        s[6] = 0.001  # at the stroke end: never stuck
        rate = np.where(rng.uniform(size=7) < 0.98, 0.05, 0.0)
        MK.stuck_encoder_step(s.copy(), rate, last, eq, mov, n, 0.01, smax, 0.002, stuck)
        hist_s.append(s.copy())
        hist_r.append(rate.copy())
        if len(hist_s) == n:
            a = np.array(hist_s)
            ref = np.all(a == a[-1], axis=0) & np.all(np.array(hist_r) > 0.01, axis=0) & \
                ~((a[-1] <= 0.002) | (a[-1] >= smax - 0.002))
        else:
            ref = np.zeros(7, bool)
        np.testing.assert_array_equal(stuck, ref)
        seen_stuck += int(ref.any())
    assert seen_stuck > 0 and not stuck[6]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 15e5), min_size=14, max_size=14), st.lists(st.booleans(), min_size=14, max_size=14),
       st.floats(2e5, 12e5))
def test_bad_pressures_match_the_criteria(p, clip, hi):
    p1, p2 = np.array(p[:7]), np.array(p[7:])
    c1, c2 = np.array(clip[:7]), np.array(clip[7:])
    out = np.zeros((7, 2), np.bool_)
    anyb = MK.bad_pressures(p1, p2, c1, c2, CLIP_TOP_MIN_PA, 5e4, hi, out)
    b1 = (c1 & (p1 > CLIP_TOP_MIN_PA)) | (p1 < 5e4) | (p1 > hi)
    b2 = (c2 & (p2 > CLIP_TOP_MIN_PA)) | (p2 < 5e4) | (p2 > hi)
    np.testing.assert_array_equal(out, np.stack([b1, b2], axis=1))
    assert anyb == bool(b1.any() or b2.any())
