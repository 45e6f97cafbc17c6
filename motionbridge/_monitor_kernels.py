"""Compiled per-tick parts of :mod:`motionbridge.monitors` (the 1 kHz loop's budget, issue 6).

Each kernel does, for the seven cylinders at once and without allocation, what the readable numpy
expressions in :mod:`motionbridge.monitors` state (``_force_rate_at_supply``, the stuck-encoder window,
the pressure plausibility); ``tests/test_monitor_kernels.py`` checks them against those expressions.

Cylinder constants are packed per cylinder in a (N_CONST, 7) array (:func:`pack_models`) so that the
outer cylinders' and the middle cylinder's models (different bores, strokes and valves) are one array.

The per-tick path of :class:`motionbridge.monitors.Monitors` calls the FUSED kernels below it
(:func:`pressure_step` once per Sensors frame, :func:`frame_step` once per frame for the stuck-encoder
and valve-residual windows and the valve monitor's persistence counters, :func:`record_command` per
ValveCommand sent): numba's dispatch costs ~0.2 us a call plus ~70 ns an array argument, so the whole
state lives in two preallocated arrays (``F``: float64 rows of 7, ``I``: int64, layouts ``F_*`` /
``I_*`` below, built by :func:`state_arrays`) that the monitors read through numpy views. They do
exactly what :func:`stuck_encoder_step`, :func:`valve_residual_step` and :func:`bad_pressures` (kept:
the reference, each held to the readable numpy statements) and the monitors' numpy counters did;
``tests/test_monitor_kernels.py`` holds them to those bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from motionbridge._jit import NO_NRT
from motionbridge.platform.control import RHO0_KG_M3

# rows of the packed constants
_A1, _A2, _L1, _L2, _STROKE, _CV, _B, _KAPPA, _KRT, _P0 = range(10)
N_CONST = 10


def pack_models(outer, middle) -> np.ndarray:
    """(N_CONST, 7) constants of the controller's cylinder models (six outer, then the middle one)."""
    out = np.empty((N_CONST, 7))
    for cols, m in ((slice(0, 6), outer), (slice(6, 7), middle)):
        out[_A1, cols] = m.area1_m2
        out[_A2, cols] = m.area2_m2
        out[_L1, cols] = m.dead_length1_m
        out[_L2, cols] = m.dead_length2_m
        out[_STROKE, cols] = m.stroke_m
        out[_CV, cols] = m.c_valve_m3_per_spa * RHO0_KG_M3
        out[_B, cols] = m.b_critical
        out[_KAPPA, cols] = m.kappa
        out[_KRT, cols] = m.kappa * m.r_j_per_kgk * m.t_k
        out[_P0, cols] = m.p_ambient_pa
    return np.ascontiguousarray(out)


@njit(cache=True, inline="always", **NO_NRT)
def _w(c_rho, b, p_up, p_down):
    """ISO 6358 mass flow per unit opening (control.mass_flow_per_opening)."""
    r = p_down / p_up
    if r < 0.0:
        r = 0.0
    elif r > 1.0:
        r = 1.0
    if r <= b:
        ps = 1.0
    else:
        q = (r - b) / (1.0 - b)
        ps = np.sqrt(max(0.0, 1.0 - q * q))
    return c_rho * p_up * ps


@njit(cache=True, **NO_NRT)
def force_rate_terms(c, stroke_m, v_mps, p1_pa, p2_pa, p_supply_pa, out):
    """``out[0] = f3``, ``out[1] = g_pos``, ``out[2] = g_neg`` (7 each) of eq 42-47 at the measured
    supply (monitors._force_rate_at_supply)."""
    for i in range(7):
        s = min(max(stroke_m[i], 0.0), c[_STROKE, i])
        len2 = c[_L2, i] + s
        len1 = c[_L1, i] + c[_STROKE, i] - s
        p1, p2 = p1_pa[i], p2_pa[i]
        out[0, i] = -c[_KAPPA, i] * v_mps[i] * (c[_A2, i] * p2 / len2 + c[_A1, i] * p1 / len1)
        p0 = c[_P0, i]
        ps = max(p_supply_pa, p0 + 1.0)
        cv, b = c[_CV, i], c[_B, i]
        w_fill2 = _w(cv, b, ps, min(p2, ps))
        w_fill1 = _w(cv, b, ps, min(p1, ps))
        w_ex2 = _w(cv, b, max(p2, p0), p0)
        w_ex1 = _w(cv, b, max(p1, p0), p0)
        krt = c[_KRT, i]
        out[1, i] = krt * (w_fill2 / len2 + w_ex1 / len1)
        out[2, i] = krt * (w_ex2 / len2 + w_fill1 / len1)


@njit(cache=True, **NO_NRT)
def valve_residual_step(c, stroke_m, v_mps, p1_pa, p2_pa, p_supply_pa, u_delayed, force_n,
                        ring, force_ring, k, dt_s, residual_max, rel_error, terms, r_out, allowed_out):
    """One tick of the ``valve_residual`` monitor's window sums (monitors._valves).

    ``ring`` (W, 3, 7): the last W frames' (predicted force rate, full-opening rate max(g+, g-),
    |f3| + |g u|), each times ``dt_s``, the time since the previous frame (the sensor frames' own clock:
    one tick each when none is lost or bunched); ``force_ring`` (W + 1, 7): the last W + 1 measured
    forces; ``k``: frames since the window was last cleared (this one included after the call: the
    caller increments). Writes the residual ``(dF - int pred) / int g`` and its allowance to ``r_out`` /
    ``allowed_out`` once the window is full and returns True then."""
    force_rate_terms(c, stroke_m, v_mps, p1_pa, p2_pa, p_supply_pa, terms)
    W = ring.shape[0]
    j = k % W
    for i in range(7):
        u = u_delayed[i]
        g = terms[1, i] if u >= 0.0 else terms[2, i]
        gu = g * u
        ring[j, 0, i] = (terms[0, i] + gu) * dt_s
        ring[j, 1, i] = max(terms[1, i], terms[2, i]) * dt_s
        ring[j, 2, i] = (abs(terms[0, i]) + abs(gu)) * dt_s
        force_ring[k % (W + 1), i] = force_n[i]
    if k < W:  # the force window needs W + 1 samples: full from k = W on
        return False
    newest = k % (W + 1)
    oldest = (k + 1) % (W + 1)
    for i in range(7):
        sp = 0.0
        sg = 0.0
        ss = 0.0
        for m in range(W):
            sp += ring[m, 0, i]
            sg += ring[m, 1, i]
            ss += ring[m, 2, i]
        g_int = max(sg, 1e-9)
        r_out[i] = (force_ring[newest, i] - force_ring[oldest, i] - sp) / g_int
        allowed_out[i] = residual_max + rel_error * ss / g_int
    return True


@njit(cache=True, **NO_NRT)
def stuck_encoder_step(stroke_m, ref_rate_mps, last_m, eq_run, mov_run, n, min_rate_mps, stroke_max_m,
                       end_margin_m, stuck_out):
    """One tick of the ``encoder_stuck`` window (monitors._encoders): ``eq_run`` counts the readings in a
    row equal to this one (exactly: the encoder's 0.01 mm counts), ``mov_run`` the ticks in a row whose
    stroke reference moved faster than ``min_rate_mps``; stuck = both >= n and the reading not within
    ``end_margin_m`` of a stroke end. ``eq_run == 0`` means no previous reading. Returns any stuck."""
    anyst = False
    for i in range(7):
        s = stroke_m[i]
        if eq_run[i] > 0 and s == last_m[i]:
            eq_run[i] += 1
        else:
            eq_run[i] = 1
        last_m[i] = s
        if abs(ref_rate_mps[i]) > min_rate_mps:
            mov_run[i] += 1
        else:
            mov_run[i] = 0
        at_end = s <= end_margin_m or s >= stroke_max_m[i] - end_margin_m
        st = eq_run[i] >= n and mov_run[i] >= n and not at_end
        stuck_out[i] = st
        anyst = anyst or st
    return anyst


@njit(cache=True, **NO_NRT)
def bad_pressures(p1_pa, p2_pa, clip1, clip2, clip_top_pa, p_min_pa, p_hi_pa, out):
    """(7, 2) implausible chamber readings (monitors._bad_pressures_now); returns any."""
    anyb = False
    for i in range(7):
        b1 = (clip1[i] and p1_pa[i] > clip_top_pa) or p1_pa[i] < p_min_pa or p1_pa[i] > p_hi_pa
        b2 = (clip2[i] and p2_pa[i] > clip_top_pa) or p2_pa[i] < p_min_pa or p2_pa[i] > p_hi_pa
        out[i, 0] = b1
        out[i, 1] = b2
        anyb = anyb or b1 or b2
    return anyb


# ---------------------------------------------------------------------------------------------- fused state
# F: float64 (F_RING + 4 W + 1, 7) rows
F_C = 0  # N_CONST rows: pack_models
F_PAR = N_CONST  # one row of scalar parameters, columns P_*
P_RES_MAX, P_REL_ERR, P_FAST_RATIO, P_MIN_RATE, P_END_MARGIN, P_DT, P_NODE_TICK = range(7)
F_PRESS = F_PAR + 1  # pressure plausibility: columns Q_*
Q_CLIP_TOP, Q_P_MIN, Q_OVER_SUPPLY, Q_SUPPLY_MAX, Q_SUPPLY = range(5)  # Q_SUPPLY: this frame's reading
F_ENC_LAST = F_PRESS + 1  # the stuck-encoder window's last readings
F_STROKE_MAX = F_ENC_LAST + 1  # the cylinders' strokes (the end stops)
F_TERMS = F_STROKE_MAX + 1  # 3 rows: f3, g_pos, g_neg of the last frame
F_RES = F_TERMS + 3  # the last residual (updated while the window is full and the valves enabled)
F_ALLOWED = F_RES + 1  # its allowance
F_P1 = F_ALLOWED + 1  # this frame's chamber readings (pressure_step copies them for frame_step)
F_P2 = F_P1 + 1
F_BADP = F_P2 + 1  # 2 rows = (7, 2) row-major: this frame's implausible chamber readings (0/1)
F_U = F_BADP + 2  # 256 rows: the openings sent, by ValveCommand counter
F_U_KNOWN = F_U + 256  # 37 rows = 256 flags (0/1, counter c at [c // 7, c % 7]): those openings are known
F_RING = F_U_KNOWN + 37  # 3 W rows: ring[m, q] is row F_RING + 3 m + q; then W + 1 rows of measured forces
# I: int64 (I_SIZE,)
I_VALVE_K, I_LAST_TICK, I_ENC_FRAME, I_W, I_STUCK_N, I_DELAY, I_RES_TICKS, I_FAST_TICKS = range(8)
I_EQ = 8  # 7 each from here: eq_run, mov_run, stuck (0/1), valve_bad, valve_bad_fast, ok_frame
I_MOV = I_EQ + 7
I_STUCK = I_MOV + 7
I_VBAD = I_STUCK + 7
I_VFAST = I_VBAD + 7
I_OK_FRAME = I_VFAST + 7
# the valve node's applied commands by ITS tick: the (node_tick, cmd_echo) pairs of the last H_N Sensors
# frames seen (a ring: entry n % H_N at I_H_TICK / I_H_ECHO; I[I_H_N] pairs written so far)
I_H_N = I_OK_FRAME + 7
H_N = 64
I_H_TICK = I_H_N + 1
I_H_ECHO = I_H_TICK + H_N
I_SIZE = I_H_ECHO + H_N
NO_TICK = -1  # I[I_LAST_TICK] before the first frame of a stream
NO_ECHO = -1  # echo_at: the command in force at that node tick is not known
STUCK, VALVE_HIT = 1, 2  # frame_step's flags
ENC, VALVES = 1, 2  # frame_step's modes (ENC | VALVES: both windows)


def state_arrays(W: int) -> tuple[np.ndarray, np.ndarray]:
    """Zeroed (F, I) for a valve window of W frames (the caller fills parameters and constants)."""
    F = np.zeros((F_RING + 3 * W + W + 1, 7))
    I = np.zeros(I_SIZE, dtype=np.int64)
    I[I_W] = W
    I[I_LAST_TICK] = NO_TICK
    return F, I


@njit(cache=True, **NO_NRT)
def pressure_step(p1_pa, p2_pa, clip1, clip2, p_supply_pa, F):
    """:func:`bad_pressures` into ``F[F_BADP:F_BADP + 2]`` with the highest supply reading seen kept in
    ``F[F_PRESS, Q_SUPPLY_MAX]`` (updated first as Python's ``max(seen, supply)``: a NaN reading is
    ignored once a supply was seen); returns any implausible reading. The first kernel to see a Sensors
    frame: it keeps the frame's pressures (``F[F_P1]``, ``F[F_P2]``, ``F[F_PRESS, Q_SUPPLY]``) for
    :func:`frame_step`."""
    F[F_PRESS, Q_SUPPLY] = p_supply_pa
    m = F[F_PRESS, Q_SUPPLY_MAX]
    if p_supply_pa > m:
        m = p_supply_pa
    F[F_PRESS, Q_SUPPLY_MAX] = m
    hi = m + F[F_PRESS, Q_OVER_SUPPLY]
    top = F[F_PRESS, Q_CLIP_TOP]
    p_min = F[F_PRESS, Q_P_MIN]
    anyb = False
    for i in range(7):
        b1 = (clip1[i] and p1_pa[i] > top) or p1_pa[i] < p_min or p1_pa[i] > hi
        b2 = (clip2[i] and p2_pa[i] > top) or p2_pa[i] < p_min or p2_pa[i] > hi
        F[F_P1, i] = p1_pa[i]
        F[F_P2, i] = p2_pa[i]
        F[F_BADP + (2 * i) // 7, (2 * i) % 7] = b1
        F[F_BADP + (2 * i + 1) // 7, (2 * i + 1) % 7] = b2
        anyb = anyb or b1 or b2
    return anyb


@njit(cache=True, **NO_NRT)
def record_command(F, counter, u, enable):
    """The ValveCommand ``counter`` was sent with openings ``u`` (zeros unless ``enable``)."""
    c = counter & 0xFF
    for i in range(7):
        F[F_U + c, i] = u[i] if enable else 0.0
    F[F_U_KNOWN + c // 7, c % 7] = 1.0
    old = (c + 128) & 0xFF  # half a counter cycle old: no longer identifiable
    F[F_U_KNOWN + old // 7, old % 7] = 0.0


@njit(cache=True, inline="always", **NO_NRT)
def _tick_diff(a, b):
    """a - b of two node ticks (uint32 on the wire), as a signed number (the clock wraps)."""
    return ((a - b + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@njit(cache=True, **NO_NRT)
def echo_at(I, t, t_now, e_now):
    """The counter of the ValveCommand the node had applied at ITS tick ``t`` (what ``SN_CmdEcho`` said,
    or would have said, in the Sensors frame of that tick), from the pairs of the frames seen
    (``I[I_H_*]``) and this frame's (``t_now``, ``e_now``), or NO_ECHO. A node tick whose frame was not
    seen (lost, or bunched with a later one at the bridge) lies between two seen ones (t1, e1) and
    (t2, e2): known when the echo did not change (no command between: e1) or advanced by exactly the
    ticks between (one command a tick: e1 + t - t1), unknown otherwise, and before the oldest pair kept."""
    if t == t_now:
        return e_now
    t2 = t_now
    e2 = e_now
    n = I[I_H_N]
    for q in range(min(n, H_N)):
        h = (n - 1 - q) % H_N
        th = I[I_H_TICK + h]
        d = _tick_diff(th, t)
        if d == 0:
            return I[I_H_ECHO + h]
        if d < 0:  # the newest pair before t: (th, eh) .. (t2, e2) bracket it
            eh = I[I_H_ECHO + h]
            gap = _tick_diff(t2, th)
            de = (e2 - eh) & 0xFF
            if de == 0 and gap < 128:
                return eh
            if de == gap and gap < 128:
                return (eh + _tick_diff(t, th)) & 0xFF
            return NO_ECHO
        t2 = th
        e2 = I[I_H_ECHO + h]
    return NO_ECHO


@njit(cache=True, **NO_NRT)
def push_echo(I, node_tick, cmd_echo):
    """Keep this Sensors frame's (node_tick, cmd_echo) for :func:`echo_at`."""
    n = I[I_H_N]
    h = n % H_N
    I[I_H_TICK + h] = node_tick
    I[I_H_ECHO + h] = cmd_echo
    I[I_H_N] = n + 1


@njit(cache=True, **NO_NRT)
def frame_step(F, I, mode, stroke_m, ref_rate_mps, v_mps, force_n, cmd_echo, node_tick, enabled):
    """One Sensors frame (its pressures kept by :func:`pressure_step`) of the stuck-encoder window
    (``mode & ENC``: :func:`stuck_encoder_step` and the frame counter) and of the valve residual
    (``mode & VALVES``: the command the node applied ``I[I_DELAY]`` frames before the echoed
    ``cmd_echo``, the time since the previous frame on the node's clock ``node_tick``,
    :func:`valve_residual_step` and the window count; then, while the window is full and the valves are
    ``enabled``, the residual and its allowance into ``F[F_RES]`` / ``F[F_ALLOWED]`` and the persistence
    counters, else the counters cleared). Returns the flags STUCK (a stuck candidate) and VALVE_HIT (a
    valve's counter reached its persistence)."""
    flags = 0
    if mode & ENC:
        I[I_ENC_FRAME] += 1
        n = I[I_STUCK_N]
        min_rate = F[F_PAR, P_MIN_RATE]
        margin = F[F_PAR, P_END_MARGIN]
        for i in range(7):
            s = stroke_m[i]
            if I[I_EQ + i] > 0 and s == F[F_ENC_LAST, i]:
                I[I_EQ + i] += 1
            else:
                I[I_EQ + i] = 1
            F[F_ENC_LAST, i] = s
            if abs(ref_rate_mps[i]) > min_rate:
                I[I_MOV + i] += 1
            else:
                I[I_MOV + i] = 0
            at_end = s <= margin or s >= F[F_STROKE_MAX, i] - margin
            st = I[I_EQ + i] >= n and I[I_MOV + i] >= n and not at_end
            I[I_STUCK + i] = st
            if st:
                flags |= STUCK
    if mode & VALVES:
        W = I[I_W]
        delay = I[I_DELAY]
        tick_s = F[F_PAR, P_NODE_TICK]
        dt = F[F_PAR, P_DT]
        nt = 1  # node ticks this frame covers (since the previous one, at most W)
        last = I[I_LAST_TICK]
        I[I_LAST_TICK] = node_tick
        if last != NO_TICK:
            d = (node_tick - last) & 0xFFFFFFFF
            nt = min(max(d, 1), W)
            dt = nt * tick_s
        force_rate_terms(F[F_C:F_C + N_CONST], stroke_m, v_mps, F[F_P1], F[F_P2], F[F_PRESS, Q_SUPPLY],
                         F[F_TERMS:F_TERMS + 3])
        k = I[I_VALVE_K]
        jr = F_RING + 3 * (k % W)
        jf = F_RING + 3 * W + k % (W + 1)
        # each node tick the frame covers predicts with the command in force delay NODE ticks before it
        # (what the node echoed at that tick): one command a tick in the regular case, any number (0, 2,
        # ...) when a process bus delays or bunches them
        for q in range(nt):
            e = echo_at(I, (node_tick - nt + 1 + q - delay) & 0xFFFFFFFF, node_tick, cmd_echo)
            if e == NO_ECHO:  # not known: one command a node tick, as before (judged all the same)
                e = (cmd_echo - (nt - 1 - q) - delay) & 0xFF
            known = F[F_U_KNOWN + e // 7, e % 7] != 0.0
            for i in range(7):
                u = F[F_U + e, i] if known else 0.0
                f3 = F[F_TERMS, i]
                gp = F[F_TERMS + 1, i]
                gn = F[F_TERMS + 2, i]
                g = gp if u >= 0.0 else gn
                gu = g * u
                if nt == 1:  # (the regular case, as it always was)
                    F[jr, i] = (f3 + gu) * dt
                    F[jr + 2, i] = (abs(f3) + abs(gu)) * dt
                elif q == 0:
                    F[jr, i] = (f3 + gu) * tick_s
                    F[jr + 2, i] = (abs(f3) + abs(gu)) * tick_s
                else:
                    F[jr, i] += (f3 + gu) * tick_s
                    F[jr + 2, i] += (abs(f3) + abs(gu)) * tick_s
        for i in range(7):
            F[jr + 1, i] = max(F[F_TERMS + 1, i], F[F_TERMS + 2, i]) * dt
            F[jf, i] = force_n[i]
        push_echo(I, node_tick, cmd_echo)
        I[I_VALVE_K] = k + 1
        if k >= W and enabled:  # the force window needs W + 1 samples: full from k = W on
            newest = F_RING + 3 * W + k % (W + 1)
            oldest = F_RING + 3 * W + (k + 1) % (W + 1)
            res_max = F[F_PAR, P_RES_MAX]
            rel = F[F_PAR, P_REL_ERR]
            fast = F[F_PAR, P_FAST_RATIO]
            n_slow = I[I_RES_TICKS]
            n_fast = I[I_FAST_TICKS]
            for i in range(7):
                sp = 0.0
                sg = 0.0
                ss = 0.0
                for m in range(W):
                    sp += F[F_RING + 3 * m, i]
                    sg += F[F_RING + 3 * m + 1, i]
                    ss += F[F_RING + 3 * m + 2, i]
                g_int = max(sg, 1e-9)
                r = (F[newest, i] - F[oldest, i] - sp) / g_int
                allowed = res_max + rel * ss / g_int
                F[F_RES, i] = r
                F[F_ALLOWED, i] = allowed
                ar = abs(r)
                vb = I[I_VBAD + i] + 1 if ar > allowed else 0
                vf = I[I_VFAST + i] + 1 if ar > fast * allowed else 0
                I[I_VBAD + i] = vb
                I[I_VFAST + i] = vf
                if vb >= n_slow or vf >= n_fast:
                    flags |= VALVE_HIT
        else:
            for i in range(7):
                I[I_VBAD + i] = 0
                I[I_VFAST + i] = 0
    return flags


__all__ = ["N_CONST", "pack_models", "force_rate_terms", "valve_residual_step", "stuck_encoder_step",
           "bad_pressures", "state_arrays", "pressure_step", "record_command", "echo_at", "push_echo",
           "frame_step"]
