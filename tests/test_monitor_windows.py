"""Each monitor window on its own (motionbridge/monitors.py), against sequences computed by hand: a stuck
encoder found after n frames of motion, a valve residual beyond its allowance for K frames, implausible
chamber readings, the node's command echo mapped back to the node tick it was applied at."""

import numpy as np
import pytest

from motionbridge.monitors import (COMMAND_LOG, ECHO_HISTORY, NO_ECHO, NO_TICK, STUCK_WINDOW, VALVE_SETTINGS,
                                   bad_pressures, cylinder_force_rates, cylinder_table, echo_at, new_record,
                                   push_echo, stuck_encoder_step, valve_residual_step, valve_window_dtype)
from motionbridge.platform.iso6358 import ValveCylinder, flow_per_opening, force_rate_terms

STROKE_MAX = np.full(7, 0.8)
CYL = ValveCylinder(area1_m2=1.6e-3, area2_m2=2.0e-3, dead_length1_m=0.03, dead_length2_m=0.03, stroke_max_m=0.8,
                    c_valve_m3_per_spa=2.0e-8, b_critical=0.3, kappa=1.4, rt_j_per_kg=287.058 * 293.15,
                    p_ambient_pa=101325.0)
CYLINDERS = cylinder_table([CYL] * 7)


# ------------------------------------------------------------------------------------------ stuck encoder
def _stuck_run(readings, rates, n=5, margin=0.002):
    w = new_record(STUCK_WINDOW)
    return [bool(stuck_encoder_step(w, np.full(7, r), np.full(7, v), n, 0.01, STROKE_MAX, margin))
            for r, v in zip(readings, rates)], w


def test_a_frozen_reading_under_a_moving_reference_is_stuck_after_n_equal_frames():
    # three moving readings, then frozen: equal runs 1, 1, 1, 2, 3, 4, 5 -> a candidate at the 7th frame
    readings = [0.40, 0.41, 0.42] + [0.42] * 6
    flags, w = _stuck_run(readings, [0.05] * 9)
    assert flags == [False] * 6 + [True] * 3
    assert w.equal_run[0].tolist() == [7] * 7 and w.moving_run[0].tolist() == [9] * 7 and w.frames[0] == 9
    # one count of change restarts the run: 5 more equal frames needed
    flags, _ = _stuck_run([0.42] * 4 + [0.42001] + [0.42001] * 4, [0.05] * 9)
    assert flags == [False] * 8 + [True]


def test_the_reference_must_move_during_the_whole_window():
    # a still reference at frame 3 restarts the motion run: 5 moving frames from frame 4 on, the 9th frame
    rates = [0.05] * 3 + [0.005] + [0.05] * 6
    flags, _ = _stuck_run([0.42] * 10, rates)
    assert flags == [False] * 8 + [True] * 2
    flags, _ = _stuck_run([0.42] * 10, [-0.05] * 10)  # either direction
    assert flags == [False] * 4 + [True] * 6


def test_a_reading_on_an_end_stop_is_never_stuck():
    for r in (0.001, 0.002, 0.799, 0.8):
        flags, _ = _stuck_run([r] * 10, [0.05] * 10)
        assert not any(flags), r
    flags, _ = _stuck_run([0.0021] * 10, [0.05] * 10)
    assert flags[4]


# ------------------------------------------------------------------------------------------ pressures
def test_bad_pressures_criteria_one_by_one():
    top, p_min, p_high = 3.0e5, 5.0e4, 10.0e5
    p1 = np.array([4e5, 4e5, 4.9e4, 5e4, 10.0e5, 10.01e5, 1.01325e5])
    p2 = np.array([3.01e5, 2.9e5, 4e5, 4e5, 4e5, 4e5, 4e5])
    clip1 = np.array([0, 0, 0, 0, 0, 0, 1], bool)  # cylinder 6: clipped at the bottom (vented): plausible
    clip2 = np.array([1, 1, 0, 0, 0, 0, 0], bool)  # cylinder 0: clipped above the top; 1: below it
    bad = np.zeros((7, 2), bool)
    assert bad_pressures(p1, p2, clip1, clip2, p_high, top, p_min, bad)
    assert bad.tolist() == [[False, True], [False, False], [True, False], [False, False], [False, False],
                            [True, False], [False, False]]
    ok = np.full(7, 4e5)
    assert not bad_pressures(ok, ok, clip1 & False, clip2 & False, p_high, top, p_min, bad) and not bad.any()


# ------------------------------------------------------------------------------------------ force rates
def test_the_force_rates_are_the_iso6358_model_with_the_pressures_clamped_at_supply_and_ambient():
    """cylinder_force_rates = force_rate_terms at the measured supply (>= ambient + 1 Pa); a chamber above
    the supply or below ambient gets the gain of a chamber clamped to those (no reverse flow)."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        s, v = rng.uniform(-0.05, 0.85, 7), rng.uniform(-0.5, 0.5, 7)
        p1, p2 = rng.uniform(0.5e5, 11e5, 7), rng.uniform(0.5e5, 11e5, 7)
        ps = float(rng.choice([rng.uniform(0.5e5, 10e5), 0.0]))
        f3, gp, gn = np.empty(7), np.empty(7), np.empty(7)
        cylinder_force_rates(CYLINDERS, s, v, p1, p2, ps, f3, gp, gn)
        for i in range(7):
            p0 = CYL.p_ambient_pa
            pss = max(ps, p0 + 1.0)
            assert (f3[i], gp[i], gn[i]) == force_rate_terms(CYL, s[i], v[i], p1[i], p2[i], pss)
            si = min(max(s[i], 0.0), CYL.stroke_max_m)
            len2, len1 = CYL.dead_length2_m + si, CYL.dead_length1_m + CYL.stroke_max_m - si
            krt = CYL.kappa * CYL.rt_j_per_kg
            fill2, fill1 = flow_per_opening(CYL, pss, min(p2[i], pss)), flow_per_opening(CYL, pss, min(p1[i], pss))
            ex2, ex1 = flow_per_opening(CYL, max(p2[i], p0), p0), flow_per_opening(CYL, max(p1[i], p0), p0)
            assert gp[i] == pytest.approx(krt * (fill2 / len2 + ex1 / len1), rel=1e-12, abs=1e-9)
            assert gn[i] == pytest.approx(krt * (ex2 / len2 + fill1 / len1), rel=1e-12, abs=1e-9)


# ------------------------------------------------------------------------------------------ echo delay line
def test_a_regular_stream_echoes_one_command_a_tick():
    h = new_record(ECHO_HISTORY)
    t0 = 0xFFFFFFFF - 5  # the node clock wraps on the way
    for q in range(20):
        push_echo(h, (t0 + q) & 0xFFFFFFFF, (250 + q) & 0xFF)
    t_now, e_now = (t0 + 20) & 0xFFFFFFFF, (250 + 20) & 0xFF
    for d in range(0, 20):
        assert echo_at(h, (t_now - d) & 0xFFFFFFFF, t_now, e_now) == (e_now - d) & 0xFF
    assert echo_at(h, (t_now - 21) & 0xFFFFFFFF, t_now, e_now) == NO_ECHO  # before the oldest pair


def test_unseen_node_ticks_are_known_only_when_the_echo_explains_them():
    h = new_record(ECHO_HISTORY)
    push_echo(h, 10, 40)
    # frames of ticks 11 and 12 not seen; the echo advanced by the 3 ticks: one command a tick
    assert [echo_at(h, t, 13, 43) for t in (10, 11, 12, 13)] == [40, 41, 42, 43]
    # no command in between: the same one in force
    assert [echo_at(h, t, 13, 40) for t in (11, 12)] == [40, 40]
    # two commands in three ticks: which one when is not known
    assert [echo_at(h, t, 13, 42) for t in (11, 12)] == [NO_ECHO, NO_ECHO]
    assert echo_at(h, 9, 13, 43) == NO_ECHO


# ------------------------------------------------------------------------------------------ valve residual
def _valve(W=10, residual_max=0.2, rel_error=0.3, fast_ratio=10.0, slow=4, fast=3, delay=3, tick_s=1e-3):
    w = new_record(valve_window_dtype(W))
    w.last_node_tick[0] = NO_TICK
    par = new_record(VALVE_SETTINGS)
    par[0] = (residual_max, rel_error, fast_ratio, slow, fast, delay, 1e-3, tick_s)
    return w, par, new_record(COMMAND_LOG), new_record(ECHO_HISTORY)


STATE = dict(stroke=np.full(7, 0.4), v=np.zeros(7), p1=np.full(7, 3.0e5), p2=np.full(7, 3.0e5), ps=8.0e5)


def _terms():
    return force_rate_terms(CYL, 0.4, 0.0, 3.0e5, 3.0e5, 8.0e5)


def _frame(w, par, log, h, k, force, enabled=True, node_tick=None):
    st = STATE
    return bool(valve_residual_step(w, par, CYLINDERS, log, h, st["stroke"], st["v"], np.full(7, force),
                                    st["p1"], st["p2"], st["ps"], k & 0xFF, k if node_tick is None else node_tick,
                                    enabled))


def test_a_valve_that_does_not_follow_is_found_after_k_frames_beyond_its_allowance():
    W, K = 10, 4
    w, par, log, h = _valve(W=W, slow=K)
    log.u[0][:] = 1.0  # every counter: fully open, valve 0 to 6
    log.known[0][:] = 1
    f3, g_pos, g_neg = _terms()
    assert f3 == 0.0 and g_pos > 0.0
    g_max = max(g_pos, g_neg)
    hits = [_frame(w, par, log, h, k, 0.0) for k in range(W + K + 2)]  # the force never changes: jammed
    # full from frame W on: residual -W g+ dt / (W g_max dt), allowance 0.2 + 0.3 g+ / g_max
    r, allowed = -g_pos / g_max, 0.2 + 0.3 * g_pos / g_max
    np.testing.assert_allclose(w.residual[0], r, rtol=1e-12)
    np.testing.assert_allclose(w.allowed[0], allowed, rtol=1e-12)
    assert abs(r) > allowed
    assert hits == [False] * (W + K - 1) + [True] * 3  # K frames in a row beyond it
    assert w.over[0].tolist() == [K + 2] * 7
    assert not _frame(w, par, log, h, W + K + 2, 0.0, enabled=False) and not w.over[0].any()


def test_far_beyond_the_allowance_fewer_frames_are_enough():
    W = 10
    w, par, log, h = _valve(W=W, slow=20, fast=3, fast_ratio=1.5)
    log.u[0][:] = 1.0
    log.known[0][:] = 1
    hits = [_frame(w, par, log, h, k, 0.0) for k in range(W + 3)]
    assert hits == [False] * (W + 2) + [True]
    assert w.over_fast[0].tolist() == [3] * 7 and w.over[0].tolist() == [3] * 7


def test_a_force_that_follows_the_model_leaves_no_residual():
    W = 10
    w, par, log, h = _valve(W=W)
    _, g_pos, _ = _terms()
    log.u[0][:] = 0.5
    log.known[0][:] = 1
    force = 0.0
    for k in range(3 * W):
        assert not _frame(w, par, log, h, k, force)
        force += g_pos * 0.5 * 1e-3  # what the model predicts for the frame after this one ...
    np.testing.assert_allclose(w.residual[0], 0.0, atol=1e-9)  # ... W frames of it, over W frames
    np.testing.assert_allclose(w.allowed[0], 0.2 + 0.3 * 0.5 * g_pos / max(_terms()[1:]), rtol=1e-12)


def test_the_residual_predicts_with_the_command_applied_delay_node_ticks_before():
    """A regular stream: the frame of node tick k echoes command k; the window predicts it with command
    k - delay. A frame that covers two node ticks (one bunched away) predicts each with its own."""
    W, delay = 10, 3
    w, par, log, h = _valve(W=W, delay=delay)
    u_of = (np.arange(256) % 17) / 16.0  # command c opens every valve u_of[c]
    log.u[0][:] = u_of[:, None]
    log.known[0][:] = 1
    _, g_pos, _ = _terms()
    for k in range(12):
        _frame(w, par, log, h, k, 0.0)
        expect = g_pos * u_of[(k - delay) & 0xFF] * 1e-3
        np.testing.assert_allclose(w.rate_dt[0][k % W], expect, rtol=1e-12)
    # the frame of tick 13 arrives (12's never did) echoing 13: ticks 12 and 13 with commands 9 and 10
    _frame(w, par, log, h, 13, 0.0)
    j = 12 % W
    np.testing.assert_allclose(w.rate_dt[0][j], g_pos * (u_of[9] + u_of[10]) * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(w.full_dt[0][j], max(_terms()[1:]) * 2e-3, rtol=1e-12)
    # an unknown command predicts no opening
    log.known[0][:] = 0
    _frame(w, par, log, h, 14, 0.0)
    np.testing.assert_allclose(w.rate_dt[0][13 % W], 0.0)
