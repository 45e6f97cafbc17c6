"""Compiled (numba) control tick: the same equations as :meth:`Controller.step_reference`.

``tests/test_control.py`` checks the two against each other; see :mod:`motionbridge.platform.control`
for the derivation. Per-cylinder parameters are packed in P (7, N_P), gains in G.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from motionbridge._jit import NO_NRT

RHO0 = 1.185
# columns of P
P_A1, P_A2, P_L1, P_L2, P_S, P_C, P_B = range(7)
N_P = 7
# entries of G
(G_MU1, G_MU2, G_LAM, G_SIG, G_THMAX, G_KP, G_KI, G_OBSW, G_OBSZ, G_GMIN, G_DT, G_PS, G_P0, G_KAPPA,
 G_RT) = range(15)
N_G = 15


@njit(cache=True, **NO_NRT)
def _psi(r, b):
    if r <= b:
        return 1.0
    if r >= 1.0:
        return 0.0
    x = (r - b) / (1.0 - b)
    v = 1.0 - x * x
    return math.sqrt(v) if v > 0.0 else 0.0


@njit(cache=True, **NO_NRT)
def _flow(c, b, p_up, p_dn):
    if p_up <= 0.0:
        return 0.0
    r = p_dn / p_up
    if r < 0.0:
        r = 0.0
    return c * RHO0 * p_up * _psi(r, b)


@njit(cache=True, **NO_NRT)
def _command(P, i, G, s, v, p1, p2, f_req, out_u, out_sat):
    A1, A2, L1, L2, S, C, b = P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5], P[i, 6]
    if s < 0.0:
        s = 0.0
    if s > S:
        s = S
    len2 = L2 + s
    len1 = L1 + S - s
    k = G[G_KAPPA]
    f3 = -k * v * (A2 * p2 / len2 + A1 * p1 / len1)
    krt = k * G[G_RT]
    ps, p0 = G[G_PS], G[G_P0]
    r = f_req - f3
    if r >= 0.0:
        g = krt * (_flow(C, b, ps, p2) / len2 + _flow(C, b, p1, p0) / len1)
    else:
        g = krt * (_flow(C, b, p2, p0) / len2 + _flow(C, b, ps, p1) / len1)
    if g < G[G_GMIN]:
        g = G[G_GMIN]
    u = r / g
    out_sat[i] = abs(u) > 1.0
    if u > 1.0:
        u = 1.0
    elif u < -1.0:
        u = -1.0
    out_u[i] = u


N_WK = 42  # control_tick_wk's scratch: 7 vectors of 6


@njit(cache=True)
def control_tick(s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, s_hat, v_hat, integ,
                 initialised, P, M, G, out_u, out_sat, out_F, out_target, out_FR):
    """The control tick with its own temporaries (:func:`control_tick_wk` on a fresh scratch)."""
    control_tick_wk(s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, s_hat, v_hat, integ,
                    initialised, P, M, G, out_u, out_sat, out_F, out_target, out_FR, np.empty(N_WK))


@njit(cache=True, **NO_NRT)
def control_tick_wk(s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, s_hat, v_hat, integ,
                    initialised, P, M, G, out_u, out_sat, out_F, out_target, out_FR, wk):
    """The control tick on caller-owned scratch ``wk`` (N_WK,): no allocation (the fused servo tick)."""
    dt = G[G_DT]
    p0 = G[G_P0]
    if not initialised:
        for i in range(7):
            s_hat[i] = s_meas[i]
            v_hat[i] = s_d1[i]
    w = G[G_OBSW]
    for i in range(7):
        innov = s_meas[i] - s_hat[i]
        v_hat[i] = v_hat[i] + dt * (s_d2[i] + w * w * innov)
        s_hat[i] = s_hat[i] + dt * (v_hat[i] + 2.0 * G[G_OBSZ] * w * innov)
    for i in range(7):
        out_F[i] = P[i, P_A2] * p2[i] - P[i, P_A1] * p1[i] - p0 * (P[i, P_A2] - P[i, P_A1])
    mu1, mu2, lam, sig = G[G_MU1], G[G_MU2], G[G_LAM], G[G_SIG]
    K = wk[0:6]; Kd = wk[6:12]; Mv = wk[12:18]; a1 = wk[18:24]; a2 = wk[24:30]
    nu = wk[30:36]; nud = wk[36:42]
    for i in range(6):
        nu[i] = s_d2[i] + mu2 * s_d1[i] + mu1 * s_d[i]
        nud[i] = s_d3[i] + mu2 * s_d2[i] + mu1 * s_d1[i]
    for i in range(6):
        k0 = 0.0; k1 = 0.0; mv = 0.0; x1 = 0.0; x2 = 0.0
        for j in range(6):
            m = M[i, j]
            k0 += m * s_d2[j]
            k1 += m * s_d3[j]
            mv += m * v_hat[j]
            x1 += m * (nu[j] - mu1 * s_meas[j] - mu2 * v_hat[j])
            x2 += m * (nud[j] - mu1 * v_hat[j])
        K[i] = k0 - f_ref[i]
        Kd[i] = k1 - f_ref_d1[i]
        Mv[i] = mv
        a1[i] = x1
        a2[i] = x2
    for i in range(6):
        FR = theta[i] - sig * Mv[i]
        out_FR[i] = FR
        Fs = a1[i] - K[i] + FR
        out_target[i] = Fs
        zeta = out_F[i] - Fs
        f_req = a2[i] - mu2 * (out_F[i] + K[i] - FR) - Kd[i] - lam * zeta
        _command(P, i, G, s_meas[i], v_hat[i], p1[i], p2[i], f_req, out_u, out_sat)
    thmax = G[G_THMAX]
    for i in range(6):
        th = theta[i] + dt * sig * (out_F[i] + K[i] - theta[i] + sig * Mv[i])
        if th > thmax:
            th = thmax
        elif th < -thmax:
            th = -thmax
        theta[i] = th
    # middle cylinder: IO linearisation with PI
    err = f_ref[6] - out_F[6]
    nu_f = f_ref_d1[6] + G[G_KP] * err + G[G_KI] * integ[0]
    _command(P, 6, G, s_meas[6], v_hat[6], p1[6], p2[6], nu_f, out_u, out_sat)
    out_target[6] = f_ref[6]
    winding = out_sat[6] and ((err > 0.0 and out_u[6] > 0.0) or (err < 0.0 and out_u[6] < 0.0))
    if not winding:
        integ[0] = integ[0] + dt * err
