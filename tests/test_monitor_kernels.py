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


def echo_reference(pairs, t, now):
    """The readable form of MK.echo_at: ``pairs``: the (node tick, echo) of the frames seen, oldest first
    (the last MK.H_N), ``now``: this frame's; the echo the node had at tick ``t`` or None (unknown)."""
    seq = list(pairs[-MK.H_N:]) + [now]
    same = [e for tk, e in seq if tk == t]
    if same:
        return same[-1]
    before = [i for i, (tk, _) in enumerate(seq) if tk < t]
    if not before:
        return None
    (t1, e1), (t2, e2) = seq[before[-1]], seq[before[-1] + 1]
    gap, de = t2 - t1, (e2 - e1) % 256
    if de == 0 and gap < 128:
        return e1  # no command between: the last one held
    if de == gap and gap < 128:
        return (e1 + t - t1) % 256  # one command a node tick
    return None


class _SeparateKernels:
    """The stuck-encoder and valve-residual monitors in readable form: the compiled stuck-encoder window,
    the valve window in numpy (each node tick a frame covers predicts with the command in force
    ``delay`` node ticks before it, :func:`echo_reference`, or where that is not known the one ``delay``
    counters before the echoed one), the counters in numpy."""

    def __init__(self, W, n, dt, tick_s, delay, rmax, rel, ratio, slow, fast):
        self.W, self.n, self.dt, self.tick_s, self.delay = W, n, dt, tick_s, delay
        self.rmax, self.rel, self.ratio, self.slow, self.fast = rmax, rel, ratio, slow, fast
        self.ring, self.fring = np.zeros((W, 3, 7)), np.zeros((W + 1, 7))
        self.terms = np.zeros((3, 7))
        self.k, self.last_tick = 0, None
        self.vb, self.vf = np.zeros(7, int), np.zeros(7, int)
        self.last_residual, self.last_allowed = np.zeros(7), np.full(7, rmax)
        self.u_by, self.known = np.zeros((256, 7)), np.zeros(256, bool)
        self.enc_last, self.eq, self.mov = np.zeros(7), np.zeros(7, np.int64), np.zeros(7, np.int64)
        self.stuck, self.enc_frame = np.zeros(7, np.bool_), 0
        self.pairs, self.unknown = [], 0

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
        """``tick``: the node's clock, unwrapped (the kernel gets it modulo 2**32)."""
        self.enc_frame += 1
        any_stuck = MK.stuck_encoder_step(stroke, rate, self.enc_last, self.eq, self.mov, self.n, 0.01,
                                          np.full(7, 1.15), 0.002, self.stuck)
        nt, dt = 1, self.dt
        last, self.last_tick = self.last_tick, int(tick)
        if last is not None:
            nt = min(max(int(tick) - last, 1), self.W)
            dt = nt * self.tick_s
        f3, gp, gn = _reference_terms(stroke, v, p1, p2, ps)
        self.terms = np.array([f3, gp, gn])
        pred, size = np.zeros(7), np.zeros(7)
        for q in range(nt):
            t = int(tick) - nt + 1 + q - self.delay
            e = echo_reference(self.pairs, t, (int(tick), int(echo)))
            if e is None:
                self.unknown += 1
                e = (int(echo) - (nt - 1 - q) - self.delay) & 0xFF
            u = self.u_by[e] if self.known[e] else np.zeros(7)
            gu = np.where(u >= 0, gp, gn) * u
            pred += f3 + gu
            size += np.abs(f3) + np.abs(gu)
        self.ring[self.k % self.W] = (pred * (dt if nt == 1 else self.tick_s), np.maximum(gp, gn) * dt,
                                      size * (dt if nt == 1 else self.tick_s))
        self.fring[self.k % (self.W + 1)] = force
        self.pairs.append((int(tick), int(echo)))
        full = self.k >= self.W
        self.k += 1
        if not full or not enabled:
            self.vb[:] = 0
            self.vf[:] = 0
            return bool(any_stuck), False
        g_int = np.maximum(self.ring[:, 1].sum(axis=0), 1e-9)
        newest, oldest = self.fring[(self.k - 1) % (self.W + 1)], self.fring[self.k % (self.W + 1)]
        r = (newest - oldest - self.ring[:, 0].sum(axis=0)) / g_int
        allowed = self.rmax + self.rel * self.ring[:, 2].sum(axis=0) / g_int
        self.last_residual, self.last_allowed = r, allowed
        self.vb = np.where(np.abs(r) > allowed, self.vb + 1, 0)
        self.vf = np.where(np.abs(r) > self.ratio * allowed, self.vf + 1, 0)
        hit = (self.vb >= self.slow) | (self.vf >= self.fast)
        return bool(any_stuck), bool(hit.any())


def test_frame_step_is_the_readable_windows_and_their_numpy_counters():
    """Frames lost or bunched at the bridge (node-tick gaps), commands bunched or held at the node (echo
    steps of 0 to 2), the node's clock wrapping: the compiled path against :class:`_SeparateKernels`."""
    rng = np.random.default_rng(7)
    kw = dict(valve_residual_max=0.05, valve_residual_ticks=6, valve_residual_fast_ticks=3, valve_delay_ticks=3)
    m = _monitors(**kw)
    p = m.params
    ref = _SeparateKernels(m._valve_n, m._stuck_n, m.dt_s, m.node_params.tick_s, p.valve_delay_ticks,
                           p.valve_residual_max, p.valve_model_rel_error,
                           p.valve_residual_fast_ratio, p.valve_residual_ticks, p.valve_residual_fast_ticks)
    F, I = m._F, m._I
    s = rng.uniform(0.1, 1.0, 7).round(5)
    tick, counter, echo = 2**32 - 400, 0, 0  # the node's clock wraps during the run
    seen = {"stuck": 0, "hit": 0, "full": 0}
    for k in range(1500):
        if rng.uniform() < 0.01:
            ref.interrupted()
            m._frames_interrupted()
        step = int(rng.choice([1] * 12 + [2, 0, 3, 30]))  # node ticks since the last frame seen
        for _ in range(step):  # the node's ticks: 0 to 2 commands each (mostly 1), some disabled
            for _ in range(int(rng.choice([1] * 8 + [0, 2]))):
                u, en = rng.uniform(-1, 1, 7), bool(rng.uniform() < 0.9)
                ref.sent(counter, u, en)
                MK.record_command(F, counter, u, en)
                echo = counter & 0xFF
                counter += 1
        tick += step
        change = rng.uniform(size=7) < 0.1
        s = np.where(change, (s + rng.normal(0, 1e-3, 7)).round(5), s)
        rate = np.where(rng.uniform(size=7) < 0.97, 0.05, 0.0)
        v, force = rng.normal(0, 0.3, 7), rng.normal(0, 3000, 7)
        p1, p2 = rng.uniform(2e5, 8e5, 7), rng.uniform(2e5, 8e5, 7)
        ps = float(rng.uniform(7e5, 9.5e5))
        enabled = bool(rng.uniform() < 0.95)
        applied = m._applied_command(SimpleNamespace(cmd_echo=echo, node_tick=tick & 0xFFFFFFFF))
        e3 = echo_reference(ref.pairs, tick - 3, (tick, echo))
        e3 = (echo - 3) & 0xFF if e3 is None else e3
        np.testing.assert_array_equal(applied, ref.u_by[e3] if ref.known[e3] else np.zeros(7))
        stuck_ref, hit_ref = ref.frame(s, rate, v, p1, p2, force, ps, echo, tick, enabled)
        MK.pressure_step(p1, p2, np.zeros(7, np.bool_), np.zeros(7, np.bool_), ps, F)
        flags = MK.frame_step(F, I, MK.ENC | MK.VALVES, s, rate, v, force, echo, tick & 0xFFFFFFFF, enabled)
        assert bool(flags & MK.STUCK) == stuck_ref and bool(flags & MK.VALVE_HIT) == hit_ref
        np.testing.assert_array_equal(m._enc_stuck, ref.stuck)
        np.testing.assert_array_equal(m._enc_eq_run, ref.eq)
        np.testing.assert_array_equal(m._enc_mov_run, ref.mov)
        np.testing.assert_array_equal(m._enc_last, ref.enc_last)
        assert I[MK.I_ENC_FRAME] == ref.enc_frame and I[MK.I_VALVE_K] == ref.k
        assert I[MK.I_LAST_TICK] == (MK.NO_TICK if ref.last_tick is None else ref.last_tick & 0xFFFFFFFF)
        np.testing.assert_allclose(m._valve_ring, ref.ring, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(m._force_ring, ref.fring)
        np.testing.assert_allclose(m._terms, ref.terms, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(m.last_residual, ref.last_residual, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(m.last_residual_allowed, ref.last_allowed, rtol=1e-9)
        np.testing.assert_array_equal(m._valve_bad, ref.vb)
        np.testing.assert_array_equal(m._valve_bad_fast, ref.vf)
        np.testing.assert_array_equal(m._u_by_counter, ref.u_by)
        np.testing.assert_array_equal(m._u_known != 0, ref.known)
        seen["stuck"] += stuck_ref
        seen["hit"] += hit_ref
        seen["full"] += ref.k > ref.W
    assert seen["stuck"] > 0 and seen["hit"] > 0 and seen["full"] > 1000 and ref.unknown > 0


def test_frame_step_regular_stream_is_the_echo_minus_delay_bit_for_bit():
    """One command a node tick and every frame seen (the in-process bus): the residual is the one of
    ``cmd_echo - valve_delay_ticks`` with MK.valve_residual_step, bit for bit."""
    rng = np.random.default_rng(11)
    m = _monitors()
    F, I = m._F, m._I
    W = m._valve_n
    ring, fring = np.zeros((W, 3, 7)), np.zeros((W + 1, 7))
    terms, r, allowed = np.zeros((3, 7)), np.zeros(7), np.zeros(7)
    u_by = np.zeros((256, 7))
    for k in range(300):
        u = rng.uniform(-1, 1, 7)
        u_by[k & 0xFF] = u
        MK.record_command(F, k, u, True)
        stroke, v = rng.uniform(0.1, 1.0, 7), rng.normal(0, 0.3, 7)
        p1, p2, force = rng.uniform(2e5, 8e5, 7), rng.uniform(2e5, 8e5, 7), rng.normal(0, 3000, 7)
        MK.pressure_step(p1, p2, np.zeros(7, np.bool_), np.zeros(7, np.bool_), 8.5e5, F)
        ud = u_by[(k - 3) & 0xFF] if k >= 3 else np.zeros(7)
        dt = m.dt_s if k == 0 else m.node_params.tick_s
        full = MK.valve_residual_step(CONSTS, stroke, v, p1, p2, 8.5e5, ud, force, ring, fring, k, dt, 0.5, 0.3,
                                      terms, r, allowed)
        MK.frame_step(F, I, MK.VALVES, stroke, stroke, v, force, k & 0xFF, 1000 + k, True)
        np.testing.assert_array_equal(m._valve_ring, ring)
        if full:
            np.testing.assert_array_equal(m.last_residual, r)
            np.testing.assert_array_equal(m.last_residual_allowed, allowed)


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
