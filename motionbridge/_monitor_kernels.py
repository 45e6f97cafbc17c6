"""Compiled per-tick parts of :mod:`motionbridge.monitors` (the 1 kHz loop's budget, issue 6).

Each kernel does, for the seven cylinders at once and without allocation, what the readable numpy
expressions in :mod:`motionbridge.monitors` state (``_force_rate_at_supply``, the stuck-encoder window,
the pressure plausibility); ``tests/test_monitor_kernels.py`` checks them against those expressions.

Cylinder constants are packed per cylinder in a (N_CONST, 7) array (:func:`pack_models`) so that the
outer cylinders' and the middle cylinder's models (different bores, strokes and valves) are one array.
"""

from __future__ import annotations

import numpy as np
from numba import njit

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


@njit(cache=True, inline="always")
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


__all__ = ["N_CONST", "pack_models", "force_rate_terms", "valve_residual_step", "stuck_encoder_step",
           "bad_pressures"]
