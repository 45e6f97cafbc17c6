"""The compiled monitor kernels against the readable numpy statements in :mod:`motionbridge.monitors`."""

from collections import deque
from types import SimpleNamespace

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


# ------------------------------------------------------------------ the fused kernels of the per-tick path
def _monitors(**kw):
    from motionbridge.monitors import MonitorParams, Monitors

    m = Monitors(MonitorParams(**kw))
    m._F[MK.F_C:MK.F_C + MK.N_CONST] = CONSTS
    m._stroke_max_m[:] = 1.15
    m._packed = MK.ENC | MK.VALVES
    return m


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.lists(st.floats(0.0, 15e5), min_size=14, max_size=14),
                          st.lists(st.booleans(), min_size=14, max_size=14),
                          st.one_of(st.floats(0.5e5, 12e5), st.just(float("nan")))), min_size=1, max_size=6))
def test_pressure_step_is_bad_pressures_with_the_highest_supply_seen(frames):
    """MK.pressure_step = the supply's running max (Python's max(seen, reading)) + MK.bad_pressures, and it
    keeps the frame's pressures for MK.frame_step."""
    m = _monitors()
    F = m._F
    seen = 0.0
    for p, clip, ps in frames:
        p1, p2 = np.array(p[:7]), np.array(p[7:])
        c1, c2 = np.array(clip[:7]), np.array(clip[7:])
        anyb = MK.pressure_step(p1, p2, c1, c2, ps, F)
        seen = max(seen, float(ps))
        ref = np.zeros((7, 2), np.bool_)
        ref_any = MK.bad_pressures(p1, p2, c1, c2, CLIP_TOP_MIN_PA, 5e4, seen + 1.5e5, ref)
        assert anyb == ref_any
        np.testing.assert_array_equal(m._bad_p, ref)
        assert m._supply_max_seen == seen or (np.isnan(seen) and np.isnan(m._supply_max_seen))
        np.testing.assert_array_equal(F[MK.F_P1], p1)
        np.testing.assert_array_equal(F[MK.F_P2], p2)
        assert F[MK.F_PRESS, MK.Q_SUPPLY] == ps or np.isnan(ps)


class _SeparateKernels:
    """The stuck-encoder and valve-residual monitors as they were before the fused kernel: the separate
    compiled windows and the numpy statements around them (monitors._encoders / _valves / command_sent)."""

    def __init__(self, W, n, dt, tick_s, delay, rmax, rel, ratio, slow, fast):
        self.W, self.n, self.dt, self.tick_s, self.delay = W, n, dt, tick_s, delay
        self.rmax, self.rel, self.ratio, self.slow, self.fast = rmax, rel, ratio, slow, fast
        self.ring, self.fring = np.zeros((W, 3, 7)), np.zeros((W + 1, 7))
        self.terms, self.r, self.allowed = np.zeros((3, 7)), np.zeros(7), np.zeros(7)
        self.k, self.last_tick = 0, None
        self.vb, self.vf = np.zeros(7, int), np.zeros(7, int)
        self.last_residual, self.last_allowed = np.zeros(7), np.full(7, rmax)
        self.u_by, self.known = np.zeros((256, 7)), np.zeros(256, bool)
        self.enc_last, self.eq, self.mov = np.zeros(7), np.zeros(7, np.int64), np.zeros(7, np.int64)
        self.stuck, self.enc_frame = np.zeros(7, np.bool_), 0

    def sent(self, counter, u, enable):
        c = int(counter) & 0xFF
        self.u_by[c] = u if enable else 0.0
        self.known[c] = True
        self.known[(c + 128) & 0xFF] = False

    def interrupted(self):
        self.k = 0
        self.eq[:] = 0
        self.mov[:] = 0
        self.last_tick = None

    def frame(self, stroke, rate, v, p1, p2, force, ps, echo, tick, enabled):
        self.enc_frame += 1
        any_stuck = MK.stuck_encoder_step(stroke, rate, self.enc_last, self.eq, self.mov, self.n, 0.01,
                                          np.full(7, 1.15), 0.002, self.stuck)
        j = (int(echo) - self.delay) & 0xFF
        u = self.u_by[j] if self.known[j] else np.zeros(7)
        dt = self.dt
        last, self.last_tick = self.last_tick, int(tick)
        if last is not None:
            dt = min(max((int(tick) - last) & 0xFFFFFFFF, 1), self.W) * self.tick_s
        full = MK.valve_residual_step(CONSTS, stroke, v, p1, p2, ps, u, force, self.ring, self.fring, self.k, dt,
                                      self.rmax, self.rel, self.terms, self.r, self.allowed)
        self.k += 1
        if not full or not enabled:
            self.vb[:] = 0
            self.vf[:] = 0
            return bool(any_stuck), False
        r, allowed = self.r.copy(), self.allowed.copy()
        self.last_residual, self.last_allowed = r, allowed
        self.vb = np.where(np.abs(r) > allowed, self.vb + 1, 0)
        self.vf = np.where(np.abs(r) > self.ratio * allowed, self.vf + 1, 0)
        hit = (self.vb >= self.slow) | (self.vf >= self.fast)
        return bool(any_stuck), bool(hit.any())


def test_frame_step_is_the_separate_kernels_and_their_numpy_counters_bit_for_bit():
    rng = np.random.default_rng(7)
    kw = dict(valve_residual_max=0.05, valve_residual_ticks=6, valve_residual_fast_ticks=3, valve_delay_ticks=3)
    m = _monitors(**kw)
    p = m.params
    ref = _SeparateKernels(m._valve_n, m._stuck_n, m.dt_s, m.node_params.tick_s, p.valve_delay_ticks,
                           p.valve_residual_max, p.valve_model_rel_error, p.valve_residual_fast_ratio,
                           p.valve_residual_ticks, p.valve_residual_fast_ticks)
    F, I = m._F, m._I
    s = rng.uniform(0.1, 1.0, 7).round(5)
    tick, counter = 2**32 - 40, 0  # the node's clock wraps during the run
    seen = {"stuck": 0, "hit": 0, "full": 0}
    for k in range(1500):
        for _ in range(int(rng.integers(0, 3))):  # commands sent (0 to 2 a frame, some disabled)
            u, en = rng.uniform(-1, 1, 7), bool(rng.uniform() < 0.9)
            ref.sent(counter, u, en)
            MK.record_command(F, counter, u, en)
            counter += 1
        if rng.uniform() < 0.01:
            ref.interrupted()
            m._frames_interrupted()
        change = rng.uniform(size=7) < 0.1
        s = np.where(change, (s + rng.normal(0, 1e-3, 7)).round(5), s)
        rate = np.where(rng.uniform(size=7) < 0.97, 0.05, 0.0)
        v, force = rng.normal(0, 0.3, 7), rng.normal(0, 3000, 7)
        p1, p2 = rng.uniform(2e5, 8e5, 7), rng.uniform(2e5, 8e5, 7)
        ps = float(rng.uniform(7e5, 9.5e5))
        tick = (tick + int(rng.choice([1, 1, 1, 1, 2, 0, 5, 30]))) & 0xFFFFFFFF
        echo = int(rng.integers(0, 256))
        enabled = bool(rng.uniform() < 0.95)
        stuck_ref, hit_ref = ref.frame(s, rate, v, p1, p2, force, ps, echo, tick, enabled)
        MK.pressure_step(p1, p2, np.zeros(7, np.bool_), np.zeros(7, np.bool_), ps, F)
        flags = MK.frame_step(F, I, MK.ENC | MK.VALVES, s, rate, v, force, echo, tick, enabled)
        assert bool(flags & MK.STUCK) == stuck_ref and bool(flags & MK.VALVE_HIT) == hit_ref
        np.testing.assert_array_equal(m._enc_stuck, ref.stuck)
        np.testing.assert_array_equal(m._enc_eq_run, ref.eq)
        np.testing.assert_array_equal(m._enc_mov_run, ref.mov)
        np.testing.assert_array_equal(m._enc_last, ref.enc_last)
        assert I[MK.I_ENC_FRAME] == ref.enc_frame and I[MK.I_VALVE_K] == ref.k
        assert I[MK.I_LAST_TICK] == (MK.NO_TICK if ref.last_tick is None else ref.last_tick)
        np.testing.assert_array_equal(m._valve_ring, ref.ring)
        np.testing.assert_array_equal(m._force_ring, ref.fring)
        np.testing.assert_array_equal(m._terms, ref.terms)
        np.testing.assert_array_equal(m.last_residual, ref.last_residual)  # bit for bit: the same sums
        np.testing.assert_array_equal(m.last_residual_allowed, ref.last_allowed)
        np.testing.assert_array_equal(m._valve_bad, ref.vb)
        np.testing.assert_array_equal(m._valve_bad_fast, ref.vf)
        np.testing.assert_array_equal(m._u_by_counter, ref.u_by)
        np.testing.assert_array_equal(m._u_known != 0, ref.known)
        np.testing.assert_array_equal(m._applied_command(SimpleNamespace(cmd_echo=echo)),
                                      ref.u_by[(echo - 3) & 0xFF] if ref.known[(echo - 3) & 0xFF] else np.zeros(7))
        seen["stuck"] += stuck_ref
        seen["hit"] += hit_ref
        seen["full"] += ref.k > ref.W
    assert seen["stuck"] > 0 and seen["hit"] > 0 and seen["full"] > 1000


def test_frame_step_modes_run_one_window_each():
    """MK.ENC alone leaves the valve window as it is, MK.VALVES alone the encoder window."""
    m = _monitors()
    F, I = m._F, m._I
    s, rate = np.full(7, 0.4), np.full(7, 0.05)
    MK.pressure_step(np.full(7, 4e5), np.full(7, 5e5), np.zeros(7, np.bool_), np.zeros(7, np.bool_), 9e5, F)
    before = F.copy(), I.copy()
    MK.frame_step(F, I, MK.ENC, s, rate, s, s, 0, 0, False)
    changed_f, changed_i = np.flatnonzero((F != before[0]).any(axis=1)), np.flatnonzero(I != before[1])
    assert set(changed_f) <= {MK.F_ENC_LAST}
    assert set(changed_i) <= set(range(MK.I_EQ, MK.I_STUCK + 7)) | {MK.I_ENC_FRAME}
    before = F.copy(), I.copy()
    MK.frame_step(F, I, MK.VALVES, s, rate, np.zeros(7), np.zeros(7), 5, 100, True)
    assert np.array_equal(F[MK.F_ENC_LAST], before[0][MK.F_ENC_LAST])
    assert np.array_equal(I[MK.I_EQ:MK.I_STUCK + 7], before[1][MK.I_EQ:MK.I_STUCK + 7])
    assert I[MK.I_VALVE_K] == 1 and I[MK.I_LAST_TICK] == 100 and I[MK.I_ENC_FRAME] == before[1][MK.I_ENC_FRAME]
