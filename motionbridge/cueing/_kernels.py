"""Compiled (numba) hot path of one cueing tick: :meth:`MotionCueing.step` at a few microseconds.

The readable implementation is the reference: :mod:`motionbridge.cueing.mca` (inputs, stacked
filters, fade, tilt limiter, workspace limiter and stroke guard), :mod:`motionbridge.cueing.limiter`
(:class:`AxisLimiter`, the braking manoeuvre, viability, :class:`StrokeGuard`),
:mod:`motionbridge.cueing.fade` and :mod:`motionbridge.cueing.scaling`. This module is a line-by-line
port of that code to scalar loops over flat float64 arrays (same formulas, same order of the
operations, same branches; its dense matrix-vector products are ``np.dot``'s BLAS call, as the
reference's ``@``, into scratch (:func:`motionbridge._jit.dot_into`: so that the kernels compile without
numba's runtime); the products with one term per entry, Bd u, D u and R^T g, are
written out, which is exact), so that one tick costs no Python objects and allocates no array (equal
to the bit here); ``tests/test_cueing_kernels.py``
checks the two against each other on long random, aggressive, fading and stroke-braking input
sequences (outputs equal to ~1e-12, counters equal). Nothing here is new mathematics: every
docstring names the reference function it follows, whose docstring cites the paper.

Flat layouts (built by ``mca._CompiledState`` from the pipeline's own objects):

* ``lim_p`` (8, LP_N): per limiter (rows 0-5 the workspace axes x, y, z, phi, theta, psi, rows 6-7
  the tilt limiters roll, pitch) its :class:`AxisLimits`, :class:`TrackingGains` and step constants;
* ``lim_s`` (8, LS_N): per limiter the error state and the scratch values that
  :meth:`AxisLimiter.propose` keeps for :meth:`AxisLimiter.commit`;
* ``counts`` (C_N,) int64: the safeguards' counters (see the ``C_*`` offsets);
* ``guard`` (7, 9): per cylinder base joint (B), top joint (C), |top joint|, usable length range;
* ``kp`` (KP_*): the parameters in one array (neutral, scaling, ``lim_p``, ``guard``, its top joints
  C-contiguous, n!, the filter's Ad, Bd, C, D); ``ks`` (KS_*): ``lim_s``, the box, the scratch (WK_*).
  One array each because numba's dispatch costs ~60 ns per array argument.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from motionbridge._jit import NO_NRT, dot_into

from motionbridge.conventions import G0_MPS2
from motionbridge.platform._kernels import euler_R  # conventions.R_from_euler, compiled

# ---------------------------------------------------------------- layouts
# lim_p columns
LP_P_LO, LP_P_HI, LP_V_MAX, LP_A_MAX, LP_J_MAX, LP_J_BRAKE = 0, 1, 2, 3, 4, 5
LP_K_P, LP_K_V, LP_K_A, LP_DT, LP_G1, LP_G2, LP_G3, LP_TOL_P, LP_TOL_V = 6, 7, 8, 9, 10, 11, 12, 13, 14
LP_N = 15
# lim_s columns: error (e, e', e''), desired acceleration now, and propose's scratch
LS_E, LS_EV, LS_EA, LS_D_A, LS_D_A_NEXT, LS_ABSORBED, LS_STEP, LS_D_A0 = 0, 1, 2, 3, 4, 5, 6, 7
LS_N = 8
# counts
C_WORKSPACE = 0  # 6: ticks each workspace axis acted
C_TILT = 6  # 2: ticks each tilt limiter acted (roll, pitch)
C_ANY = 8  # ticks any workspace axis acted
C_STROKE_BRAKING = 9
C_STROKE_INFEASIBLE = 10
C_INFEASIBLE = 11  # 8: infeasible ticks per limiter (AxisLimiter.infeasible)
C_ACTED = 19  # 8: AxisLimiter.acted per limiter
C_N = 27
# status codes of cueing_step
OK, BAD_INPUT, SINGULAR_PITCH, BAD_OUTPUT = 0, 1, 2, 3

_G0 = float(G0_MPS2)


# ---------------------------------------------------------------- small pieces
@njit(cache=True, **NO_NRT)
def _sat(x, m):
    """limiter._sat."""
    return m if x > m else (-m if x < -m else x)


@njit(cache=True, **NO_NRT)
def _pmax(a, b):
    """Python's max(a, b) for floats (the first of equals)."""
    return b if b > a else a


@njit(cache=True, **NO_NRT)
def _pmin(a, b):
    """Python's min(a, b) for floats (the first of equals)."""
    return b if b < a else a


@njit(cache=True, **NO_NRT)
def scale(sc, k, x):
    """ChannelScaling.__call__ of channel k; ``sc[k]`` = (input_max, output_max, c1, c2, c3)."""
    a = abs(x)
    if a >= sc[k, 0]:
        y = sc[k, 1]
    else:
        y = ((sc[k, 4] * a + sc[k, 3]) * a + sc[k, 2]) * a
    if x != 0.0:
        return math.copysign(y, x)
    return 0.0


@njit(cache=True, **NO_NRT)
def braking_peak(p, v, a, jb, ab):
    """limiter.braking_peak."""
    sigma = v + a * abs(a) / (2.0 * jb)
    if sigma <= 0.0:
        if v <= 0.0:
            return p
        disc = _pmax(a * a - 2.0 * jb * v, 0.0)
        t = (-a - math.sqrt(disc)) / jb
        return p + t * (v + t * (0.5 * a + t * jb / 6.0))
    am = -math.sqrt(0.5 * (a * a + 2.0 * jb * v))
    if am >= -ab:
        t1 = (a - am) / jb
        tc = 0.0
    else:
        am = -ab
        t1 = (a + ab) / jb
        tc = -1.0
    p1 = p + t1 * (v + t1 * (0.5 * a - t1 * jb / 6.0))
    v1 = v + t1 * (a - 0.5 * jb * t1)
    if tc < 0.0:
        tc = _pmax((v1 - ab * ab / (2.0 * jb)) / ab, 0.0)
    p2 = p1 + tc * (v1 + 0.5 * am * tc)
    v2 = v1 + am * tc
    t3 = -am / jb
    p3 = p2 + t3 * (v2 + t3 * (0.5 * am + t3 * jb / 6.0))
    return _pmax(p, p3)


@njit(cache=True, **NO_NRT)
def braking_trough(p, v, a, jb, ab):
    """limiter.braking_trough."""
    return -braking_peak(-p, -v, -a, jb, ab)


@njit(cache=True, **NO_NRT)
def viable_upper(p_hi, v_max, a_max, jb, p, v, a):
    """limiter.viable_upper."""
    if a > a_max:
        return False
    if v + (a * a / (2.0 * jb) if a > 0.0 else 0.0) > v_max:
        return False
    if p_hi == math.inf:
        return True
    return braking_peak(p, v, a, jb, a_max) <= p_hi


@njit(cache=True, **NO_NRT)
def viable_lower(p_lo, v_max, a_max, jb, p, v, a):
    """limiter.viable_lower."""
    if a < -a_max:
        return False
    if v - (a * a / (2.0 * jb) if a < 0.0 else 0.0) < -v_max:
        return False
    if p_lo == -math.inf:
        return True
    return braking_trough(p, v, a, jb, a_max) >= p_lo


@njit(cache=True, **NO_NRT)
def nominal_jerk(lp, e, ev, ea):
    """AxisLimiter.nominal_jerk (``lp`` one row of ``lim_p``)."""
    v_ref = -_sat(lp[LP_K_P] * e, 0.5 * lp[LP_V_MAX])
    a_ref = _sat(lp[LP_K_V] * (v_ref - ev), 0.5 * lp[LP_A_MAX])
    return _sat(lp[LP_K_A] * (a_ref - ea), lp[LP_J_BRAKE])


@njit(cache=True, **NO_NRT)
def propose(lp, ls, dn_p, dn_v, dn_a, d_jerk, narrow, p_lo, p_hi, d_now_a, nxt):
    """AxisLimiter.propose with ``d_now_a`` given; ``narrow`` applies ``p_lo``/``p_hi`` (braking mode).

    Writes the next state into ``nxt`` (3,) and the scratch into ``ls``; returns (j, acted, feasible).
    """
    dt = lp[LP_DT]
    e, ev, ea = ls[LS_E], ls[LS_EV], ls[LS_EA]
    d_a0 = d_now_a
    step = d_a0 - ls[LS_D_A]
    ls[LS_STEP] = step
    ls[LS_D_A0] = d_a0
    ea = ea - step
    da = dn_a - d_a0
    cap = lp[LP_J_MAX] * dt
    absorbed = 0.0
    if da > cap:
        absorbed = da - cap
    elif da < -cap:
        absorbed = da + cap
    jab = -absorbed / dt
    ls[LS_ABSORBED] = jab
    ls[LS_D_A_NEXT] = dn_a
    g1, g2, g3 = lp[LP_G1], lp[LP_G2], lp[LP_G3]
    bp = dn_p + e + dt * ev + 0.5 * dt * dt * ea + g1 * jab
    bv = dn_v + ev + dt * ea + g2 * jab
    ba = dn_a + ea + g3 * jab
    ea = ea - absorbed
    hi = lp[LP_P_HI]
    lo = lp[LP_P_LO]
    if narrow:
        hi = _pmin(hi, p_hi)
        lo = _pmax(lo, p_lo)
    vm, am, jb = lp[LP_V_MAX], lp[LP_A_MAX], lp[LP_J_BRAKE]
    j = nominal_jerk(lp, e, ev, ea)
    if absorbed != 0.0:
        j = _sat(j, lp[LP_J_MAX])
    up = viable_upper(hi, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
    low = viable_lower(lo, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
    if up and low:
        nxt[0] = bp + g1 * j
        nxt[1] = bv + g2 * j
        nxt[2] = ba + g3 * j
        return j, absorbed != 0.0, True
    js = 2.0 * lp[LP_J_MAX] + abs(d_jerk) + abs(j) + (abs(ba) + am) / dt
    j_min = _pmax(-js, (-am - ba) / g3)
    j_max = _pmin(js, (am - ba) / g3)
    if j_min > j_max:
        j = j_min if ba > 0.0 else j_max
    elif not up:
        a_j, b_j = j_min, _pmin(_pmax(j, j_min), j_max)
        if viable_upper(hi, vm, am, jb, bp + g1 * b_j, bv + g2 * b_j, ba + g3 * b_j):
            a_j = b_j
        elif viable_upper(hi, vm, am, jb, bp + g1 * a_j, bv + g2 * a_j, ba + g3 * a_j):
            for _ in range(40):
                mid = 0.5 * (a_j + b_j)
                if viable_upper(hi, vm, am, jb, bp + g1 * mid, bv + g2 * mid, ba + g3 * mid):
                    a_j = mid
                else:
                    b_j = mid
        j = a_j
    else:
        a_j, b_j = _pmin(_pmax(j, j_min), j_max), j_max
        if viable_lower(lo, vm, am, jb, bp + g1 * a_j, bv + g2 * a_j, ba + g3 * a_j):
            b_j = a_j
        elif viable_lower(lo, vm, am, jb, bp + g1 * b_j, bv + g2 * b_j, ba + g3 * b_j):
            for _ in range(40):
                mid = 0.5 * (a_j + b_j)
                if viable_lower(lo, vm, am, jb, bp + g1 * mid, bv + g2 * mid, ba + g3 * mid):
                    b_j = mid
                else:
                    a_j = mid
        j = b_j
    n0 = bp + g1 * j
    n1 = bv + g2 * j
    n2 = ba + g3 * j
    nxt[0] = n0
    nxt[1] = n1
    nxt[2] = n2
    tol_p, tol_v = lp[LP_TOL_P], lp[LP_TOL_V]
    ok = (viable_upper(hi + tol_p, vm + tol_v, am + 1e-9, jb, n0, n1, n2)
          and viable_lower(lo - tol_p, vm + tol_v, am + 1e-9, jb, n0, n1, n2))
    return j, True, ok


@njit(cache=True, **NO_NRT)
def tick_jerk(lp, ls, j, d_next_a):
    """AxisLimiter.tick_jerk."""
    return (d_next_a - ls[LS_D_A0]) / lp[LP_DT] + ls[LS_ABSORBED] + j


@njit(cache=True, **NO_NRT)
def commit(lp, ls, counts, k, j, acted, feasible):
    """AxisLimiter.commit of limiter ``k``."""
    dt = lp[LP_DT]
    e, ev, ea = ls[LS_E], ls[LS_EV], ls[LS_EA] - ls[LS_STEP]
    ls[LS_D_A] = ls[LS_D_A_NEXT]
    g1, g2, g3 = lp[LP_G1], lp[LP_G2], lp[LP_G3]
    j = j + ls[LS_ABSORBED]
    ls[LS_E] = e + dt * ev + 0.5 * dt * dt * ea + g1 * j
    ls[LS_EV] = ev + dt * ea + g2 * j
    ls[LS_EA] = ea + g3 * j
    if acted:
        counts[C_ACTED + k] += 1
    if not feasible:
        counts[C_INFEASIBLE + k] += 1


@njit(cache=True, **NO_NRT)
def _box_margin(guard, top, neutral, lo, hi, R, tr):
    """:func:`box_margin` on caller-owned scratch: ``top`` (7, 3) C-contiguous copy of the top joints
    (``guard[:, 3:6]``), R (3, 3) and tr (7, 3)."""
    c0 = 0.5 * ((neutral[0] + lo[0]) + (neutral[0] + hi[0]))
    c1 = 0.5 * ((neutral[1] + lo[1]) + (neutral[1] + hi[1]))
    c2 = 0.5 * ((neutral[2] + lo[2]) + (neutral[2] + hi[2]))
    wt = 0.0  # w[0] + w[1] + w[2], w the half widths (0 + w0 = w0 exactly)
    wr = 0.0
    for i in range(6):
        w = 0.5 * ((neutral[i] + hi[i]) - (neutral[i] + lo[i]))
        if i < 3:
            wt += w
        else:
            wr += w
    euler_R(0.5 * ((neutral[3] + lo[3]) + (neutral[3] + hi[3])), 0.5 * ((neutral[4] + lo[4]) + (neutral[4] + hi[4])),
            0.5 * ((neutral[5] + lo[5]) + (neutral[5] + hi[5])), R)
    # StrokeGuard.lengths: l = x[:3] + top @ R.T - base (BLAS, as the reference), |l| per row
    dot_into(top, R.T, tr)
    m_lo = math.inf
    m_hi = math.inf
    for i in range(7):
        l0 = (c0 + tr[i, 0]) - guard[i, 0]
        l1 = (c1 + tr[i, 1]) - guard[i, 1]
        l2 = (c2 + tr[i, 2]) - guard[i, 2]
        # the summation order of numpy's einsum("ij,ij->i") over three columns: (0 + 2) + 1
        L = math.sqrt((l0 * l0 + l2 * l2) + l1 * l1)
        bound = wt + guard[i, 6] * wr
        m_lo = _pmin(m_lo, L - bound - guard[i, 7])
        m_hi = _pmin(m_hi, guard[i, 8] - L - bound)
    return _pmin(m_lo, m_hi)


@njit(cache=True)
def box_margin(guard, neutral, lo, hi):
    """StrokeGuard.box_margin_m of the box [neutral + lo, neutral + hi]. ``guard`` (7, 9): base joint,
    top joint, |top joint|, shortest and longest usable length per cylinder."""
    return _box_margin(guard, np.ascontiguousarray(guard[:, 3:6]), neutral, lo, hi, np.empty((3, 3)),
                       np.empty((7, 3)))


@njit(cache=True, **NO_NRT)
def fade_state(coef, fact, t0, T, target, t, g):
    """Fade.state at ``t`` into g (4,); ``fact[n]`` = n! (the reference's c[n] * n! / (n - k)!)."""
    tau = t - t0
    if tau >= T:
        g[0] = target
        g[1] = 0.0
        g[2] = 0.0
        g[3] = 0.0
        return
    tau = _pmax(tau, 0.0)
    for k in range(4):
        s = 0.0
        for n in range(7, k - 1, -1):
            s = s * tau + coef[n] * fact[n] / fact[n - k]
        g[k] = s


# ---------------------------------------------------------------- one tick
@njit(cache=True, **NO_NRT)
def filter_inputs(f, w, w1, beta_A, neutral, ref_s, sc, euler_transform, u, wk):
    """MotionCueing.inputs: the eight filter inputs (6 axes, 2 tilt) into ``u``; status OK or
    SINGULAR_PITCH (the Euler-rate transform at the platform's attitude, as conventions._check_pitch).
    The dense matrix-vector products are ``np.dot``'s BLAS call (``dot_into``), as the reference's ``@``, into the scratch
    ``wk`` (WK_FI_N,); R^T g with g = (0, 0, g0) has one term per entry and is written out (exact)."""
    R = wk[0:9].reshape((3, 3))
    euler_R(beta_A[0], beta_A[1], beta_A[2], R)
    a_sc = wk[9:12]
    for i in range(3):
        a_sc[i] = scale(sc, i, f[i] + R[2, i] * _G0)
    phi = neutral[3] + ref_s[0, 3]
    theta = neutral[4] + ref_s[0, 4]
    psi = neutral[5] + ref_s[0, 5]
    RS = wk[12:21].reshape((3, 3))
    euler_R(phi, theta, psi, RS)
    a_I = wk[21:24]
    dot_into(RS, a_sc, a_I)
    if euler_transform:
        if not math.isfinite(theta) or abs(math.cos(theta)) < 1e-6:
            return SINGULAR_PITCH
        dphi, dtheta = ref_s[1, 3], ref_s[1, 4]
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st, tt = math.cos(theta), math.sin(theta), math.tan(theta)
        sec2 = 1.0 + tt * tt
        Td1 = wk[24:33].reshape((3, 3))  # conventions.T_euler_d1
        Td1[0, 0] = 0.0
        Td1[0, 1] = sf * sec2 * dtheta + cf * tt * dphi
        Td1[0, 2] = cf * sec2 * dtheta - sf * tt * dphi
        Td1[1, 0] = 0.0
        Td1[1, 1] = -sf * dphi
        Td1[1, 2] = -cf * dphi
        Td1[2, 0] = 0.0
        Td1[2, 1] = cf * dphi / ct + sf * st * dtheta / ct**2
        Td1[2, 2] = cf * st * dtheta / ct**2 - sf * dphi / ct
        T = wk[33:42].reshape((3, 3))  # conventions.T_euler
        T[0, 0] = 1.0
        T[0, 1] = sf * tt
        T[0, 2] = cf * tt
        T[1, 0] = 0.0
        T[1, 1] = cf
        T[1, 2] = -sf
        T[2, 0] = 0.0
        T[2, 1] = sf / ct
        T[2, 2] = cf / ct
        p = wk[42:45]
        q = wk[45:48]
        dot_into(Td1, w, p)
        dot_into(T, w1, q)
        bd0, bd1, bd2 = p[0] + q[0], p[1] + q[1], p[2] + q[2]
    else:
        bd0, bd1, bd2 = w1[0], w1[1], w1[2]
    for i in range(3):
        u[i] = a_I[i]
    u[3] = scale(sc, 3, bd0)
    u[4] = scale(sc, 4, bd1)
    u[5] = scale(sc, 5, bd2)
    u[6] = -scale(sc, 1, f[1])
    u[7] = scale(sc, 0, f[0])
    return OK


def input_columns(Bd, D):
    """For each row of Bd, then of D, the column of its one nonzero entry (-1: an all-zero row), or
    an empty array if some row has more than one (``cueing_step`` then multiplies densely). The
    stacked filters of :class:`motionbridge.cueing.mca._Filters` feed each chain from one input, so
    their Bd u and D u are one product per entry: written out they are exact (BLAS's result too),
    and the dense BLAS calls are left for Ad z and C z."""
    cols = []
    for M in (Bd, D):
        for row in np.asarray(M, dtype=float):
            nz = np.flatnonzero(row)
            if nz.size > 1:
                return np.zeros(0, dtype=np.int64)
            cols.append(int(nz[0]) if nz.size else -1)
    return np.array(cols, dtype=np.int64)


@njit(cache=True, **NO_NRT)
def _one_term_product(M, cols, c0, u, out):
    """out[i] = M[i, cols[c0 + i]] u[cols[c0 + i]] (M u for a matrix with at most one nonzero per row)."""
    for i in range(M.shape[0]):
        c = cols[c0 + i]
        out[i] = M[i, c] * u[c] if c >= 0 else 0.0


# scratch ``wk`` of cueing_step (float64, WK_N): offsets
WK_U = 0  # u (8,)
WK_FI = 8  # filter_inputs' scratch (48,)
WK_ZN = 56  # Ad z (up to 64), then z_new
WK_BU = 120  # Bd u (up to 64)
WK_DU = 184  # D u (32,)
WK_NOW = 216  # now (4 rows per input, as C's rows) (32,)
WK_NXT = 248  # next, the same layout (32,)
WK_BR = 280  # the stroke guard's R (3, 3) and R top (7, 3) (30,)
WK_GN, WK_GX = 320, 324  # fade state now, next
WK_TMP = 328  # propose's next state (3,)
WK_TN = 332  # tilt next (3, 2) row-major
WK_TJ = 338  # tilt jerk (2,)
WK_DN = 340  # d_next (3, 6) row-major
WK_DJ = 358  # d_jerk (6,)
WK_DA = 364  # d_now_a (6,)
WK_NEW = 370  # new (3, 6) row-major
WK_JS = 388  # js (6,)
WK_ACT = 394  # acts (6,) as 0/1
WK_OK = 400  # oks (6,) as 0/1
WK_LO = 406  # lo (6,)
WK_HI = 412  # hi (6,)
WK_N = 418
MAX_N = 64  # largest filter order the scratch holds
# kp (parameters) and ks (state and scratch) of cueing_step: offsets
KP_NEUTRAL, KP_SC, KP_LIMP, KP_GUARD, KP_GTOP, KP_FACT, KP_MAT = 0, 6, 36, 36 + 8 * LP_N, 156 + 63, 219 + 21, 248
KS_LIMS, KS_BOX, KS_WK = 0, 8 * LS_N, 8 * LS_N + 12
KS_N = KS_WK + WK_N


@njit(cache=True, **NO_NRT)
def kp_size(n):
    """len(kp) for a stacked filter of order n and 8 inputs."""
    return KP_MAT + n * n + 8 * n + 32 * n + 32 * 8


@njit(cache=True, **NO_NRT)
def blend(b0, b1, a, out):
    """``out = (1 - a) * b0 + a * b1`` elementwise over two (4, 3) input blocks: the runtime's
    first-order hold between two flight-model frames, the same IEEE operations in the same order as
    the numpy statement (so the two give equal bits; ``tests/test_cueing_kernels.py``)."""
    c = 1.0 - a
    for i in range(b0.shape[0]):
        for j in range(b0.shape[1]):
            out[i, j] = c * b0[i, j] + a * b1[i, j]


@njit(cache=True, **NO_NRT)
def _finite3(a):
    return a.shape[0] == 3 and math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])


@njit(cache=True, **NO_NRT)
def cueing_step(inp, kp, ks, ucols, z, euler_transform, has_guard, coef, fade_t0, fade_T, fade_target,
                t_now, t_next, ref_s, tilt_s, counts, out):
    """One MotionCueing.step (reference: ``MotionCueing._step_reference``).

    Input ``inp`` (4, 3): rows f_pilot_B_mps2, omega_B_radps, omega_d1_B_radps2, euler_rad. Parameters
    in ``kp`` (layout KP_*: neutral (6,), scaling (6, 5), ``lim_p``, ``guard`` and its columns 3-5,
    n!, then the stacked filter's Ad, Bd, C, D, each C-ordered), ``ucols`` (:func:`input_columns`),
    the fade polynomial ``coef`` (8,) and its timing; state (updated in place) the filter state ``z``,
    ``ks`` (layout KS_*: ``lim_s``, the stroke guard's box (2, 6), then the scratch wk (WK_N,)), the
    reference offsets ``ref_s`` (3, 6), the rate-limited tilt ``tilt_s`` (3, 2) and ``counts``. Packed
    so that a call passes 17 arguments (numba's dispatch costs ~60 ns per array); the kernel
    allocates nothing. ``out`` (4, 6) receives the reference of this tick (absolute pose, x', x'',
    tick-mean jerk). Returns a status: OK, BAD_INPUT (non-finite input, or arrays that do not fit the
    layouts; nothing changed), SINGULAR_PITCH (nothing changed), BAD_OUTPUT (a non-finite reference;
    the filter and limiter state advanced, the reference state did not, as in the reference path,
    whose PoseReference refuses it).
    """
    if inp.shape[0] != 4 or inp.shape[1] != 3:
        return BAD_INPUT
    f, w, w1, beta_A = inp[0], inp[1], inp[2], inp[3]
    if not (_finite3(f) and _finite3(w) and _finite3(w1) and _finite3(beta_A)):
        return BAD_INPUT
    n = z.shape[0]
    m = 8
    if n > MAX_N or kp.shape[0] != kp_size(n) or ks.shape[0] != KS_N:
        return BAD_INPUT
    neutral = kp[KP_NEUTRAL:KP_NEUTRAL + 6]
    sc = kp[KP_SC:KP_SC + 30].reshape((6, 5))
    guard = kp[KP_GUARD:KP_GUARD + 63].reshape((7, 9))
    guard_top = kp[KP_GTOP:KP_GTOP + 21].reshape((7, 3))
    fact = kp[KP_FACT:KP_FACT + 8]
    o = KP_MAT
    Ad = kp[o:o + n * n].reshape((n, n))
    o += n * n
    Bd = kp[o:o + n * m].reshape((n, m))
    o += n * m
    C = kp[o:o + 4 * m * n].reshape((4 * m, n))
    o += 4 * m * n
    D = kp[o:o + 4 * m * m].reshape((4 * m, m))
    box = ks[KS_BOX:KS_BOX + 12]  # [0, k] lo, [1, k] hi -> box[k], box[6 + k]
    wk = ks[KS_WK:KS_N]
    u = wk[WK_U:WK_U + m]
    st = filter_inputs(f, w, w1, beta_A, neutral, ref_s, sc, euler_transform, u, wk[WK_FI:WK_FI + 48])
    if st != OK:
        return st
    # ---- stacked filters (_Filters.step): now = C z + D u; z <- Ad z + Bd u; next = C z + D u
    # (C z and Ad z by BLAS as the reference's @; D u and Bd u one term per entry: exact)
    Du = wk[WK_DU:WK_DU + 4 * m]
    Bu = wk[WK_BU:WK_BU + n]
    if ucols.shape[0] == n + 4 * m:
        _one_term_product(D, ucols, n, u, Du)
        _one_term_product(Bd, ucols, 0, u, Bu)
    else:
        dot_into(D, u, Du)
        dot_into(Bd, u, Bu)
    now = wk[WK_NOW:WK_NOW + 4 * m]  # now[4 k + r]: derivative r of input k
    nxt = wk[WK_NXT:WK_NXT + 4 * m]
    dot_into(C, z, now)
    for i in range(4 * m):
        now[i] += Du[i]
    zn = wk[WK_ZN:WK_ZN + n]
    dot_into(Ad, z, zn)
    for i in range(n):
        z[i] = zn[i] + Bu[i]
    dot_into(C, z, nxt)
    for i in range(4 * m):
        nxt[i] += Du[i]
    # ---- fade (product rule, fade.faded), only while the gain is not exactly 1
    gn = wk[WK_GN:WK_GN + 4]
    gx = wk[WK_GX:WK_GX + 4]
    fade_state(coef, fact, fade_t0, fade_T, fade_target, t_now, gn)
    fade_state(coef, fact, fade_t0, fade_T, fade_target, t_next, gx)
    if (gn[0] != 1.0 or gx[0] != 1.0 or gn[1] != 0.0 or gn[2] != 0.0 or gn[3] != 0.0
            or gx[1] != 0.0 or gx[2] != 0.0 or gx[3] != 0.0):
        for k in range(m):
            o = 4 * k
            d0, d1, d2, d3 = now[o], now[o + 1], now[o + 2], now[o + 3]
            now[o] = gn[0] * d0
            now[o + 1] = gn[1] * d0 + gn[0] * d1
            now[o + 2] = gn[2] * d0 + 2.0 * gn[1] * d1 + gn[0] * d2
            now[o + 3] = gn[3] * d0 + 3.0 * gn[2] * d1 + 3.0 * gn[1] * d2 + gn[0] * d3
            d0, d1, d2 = nxt[o], nxt[o + 1], nxt[o + 2]
            nxt[o] = gx[0] * d0
            nxt[o + 1] = gx[1] * d0 + gx[0] * d1
            nxt[o + 2] = gx[2] * d0 + 2.0 * gx[1] * d1 + gx[0] * d2
    # ---- tilt rate limit (limiters 6, 7), then tilt joins roll (axis 3) and pitch (axis 4)
    tmp = wk[WK_TMP:WK_TMP + 3]
    tilt_next = wk[WK_TN:WK_TN + 6]  # [r * 2 + k]
    tilt_jerk = wk[WK_TJ:WK_TJ + 2]
    for k in range(2):
        c = 6 + k
        o = 4 * c
        lp = kp[KP_LIMP + LP_N * c:KP_LIMP + LP_N * (c + 1)]
        ls = ks[KS_LIMS + LS_N * c:KS_LIMS + LS_N * (c + 1)]
        j, acted, ok = propose(lp, ls, nxt[o], nxt[o + 1], nxt[o + 2], now[o + 3], False, 0.0, 0.0,
                               now[o + 2], tmp)
        tilt_jerk[k] = tick_jerk(lp, ls, j, nxt[o + 2])
        commit(lp, ls, counts, c, j, acted, ok)
        if acted:
            counts[C_TILT + k] += 1
        tilt_next[k] = tmp[0]
        tilt_next[2 + k] = tmp[1]
        tilt_next[4 + k] = tmp[2]
    d_next = wk[WK_DN:WK_DN + 18]  # [r * 6 + k]
    d_jerk = wk[WK_DJ:WK_DJ + 6]
    d_now_a = wk[WK_DA:WK_DA + 6]
    for k in range(6):
        for r in range(3):
            d_next[r * 6 + k] = nxt[4 * k + r]
        d_jerk[k] = now[4 * k + 3]
        d_now_a[k] = now[4 * k + 2]
    for k in range(2):
        for r in range(3):
            d_next[r * 6 + 3 + k] += tilt_next[r * 2 + k]
        d_jerk[3 + k] += tilt_jerk[k]
        d_now_a[3 + k] += tilt_s[2, k]
    # ---- workspace limiter and stroke guard (ReferenceLimiter.step)
    new = wk[WK_NEW:WK_NEW + 18]  # [r * 6 + k]
    js = wk[WK_JS:WK_JS + 6]
    acts = wk[WK_ACT:WK_ACT + 6]
    oks = wk[WK_OK:WK_OK + 6]
    for k in range(6):
        jk, ak, okk = propose(kp[KP_LIMP + LP_N * k:KP_LIMP + LP_N * (k + 1)],
                              ks[KS_LIMS + LS_N * k:KS_LIMS + LS_N * (k + 1)], d_next[k], d_next[6 + k],
                              d_next[12 + k], d_jerk[k], False, 0.0, 0.0, d_now_a[k], tmp)
        js[k] = jk
        acts[k] = 1.0 if ak else 0.0
        oks[k] = 1.0 if okk else 0.0
        new[k] = tmp[0]
        new[6 + k] = tmp[1]
        new[12 + k] = tmp[2]
    if has_guard:
        lo = wk[WK_LO:WK_LO + 6]
        hi = wk[WK_HI:WK_HI + 6]
        gR = wk[WK_BR:WK_BR + 9].reshape((3, 3))
        gtr = wk[WK_BR + 9:WK_BR + 30].reshape((7, 3))
        for k in range(6):
            jb, am = kp[KP_LIMP + LP_N * k + LP_J_BRAKE], kp[KP_LIMP + LP_N * k + LP_A_MAX]
            lo[k] = braking_trough(new[k], new[6 + k], new[12 + k], jb, am)
            hi[k] = braking_peak(new[k], new[6 + k], new[12 + k], jb, am)
        if _box_margin(guard, guard_top, neutral, lo, hi, gR, gtr) < 0.0:
            counts[C_STROKE_BRAKING] += 1
            for k in range(6):
                jk, _, okk = propose(kp[KP_LIMP + LP_N * k:KP_LIMP + LP_N * (k + 1)],
                                     ks[KS_LIMS + LS_N * k:KS_LIMS + LS_N * (k + 1)], d_next[k], d_next[6 + k],
                                     d_next[12 + k], d_jerk[k], True, box[k], box[6 + k], d_now_a[k], tmp)
                js[k] = jk
                oks[k] = 1.0 if okk else 0.0
                acts[k] = 1.0
                new[k] = tmp[0]
                new[6 + k] = tmp[1]
                new[12 + k] = tmp[2]
            for k in range(6):
                jb, am = kp[KP_LIMP + LP_N * k + LP_J_BRAKE], kp[KP_LIMP + LP_N * k + LP_A_MAX]
                lo[k] = braking_trough(new[k], new[6 + k], new[12 + k], jb, am)
                hi[k] = braking_peak(new[k], new[6 + k], new[12 + k], jb, am)
            if _box_margin(guard, guard_top, neutral, lo, hi, gR, gtr) < -1e-5:
                counts[C_STROKE_INFEASIBLE] += 1
        for k in range(6):
            box[k] = lo[k]
            box[6 + k] = hi[k]
    any_acted = False
    finite = True
    for k in range(6):
        lp = kp[KP_LIMP + LP_N * k:KP_LIMP + LP_N * (k + 1)]
        ls = ks[KS_LIMS + LS_N * k:KS_LIMS + LS_N * (k + 1)]
        jerk = tick_jerk(lp, ls, js[k], d_next[12 + k])
        commit(lp, ls, counts, k, js[k], acts[k] != 0.0, oks[k] != 0.0)
        if acts[k] != 0.0:
            counts[C_WORKSPACE + k] += 1
            any_acted = True
        # ---- the reference of this tick (the current state and this tick's jerk)
        out[0, k] = neutral[k] + ref_s[0, k]
        out[1, k] = ref_s[1, k]
        out[2, k] = ref_s[2, k]
        out[3, k] = jerk
        for r in range(4):
            if not math.isfinite(out[r, k]):
                finite = False
    if any_acted:
        counts[C_ANY] += 1
    if not finite:
        return BAD_OUTPUT
    # ---- advance
    for r in range(3):
        for k in range(6):
            ref_s[r, k] = new[r * 6 + k]
        for k in range(2):
            tilt_s[r, k] = tilt_next[r * 2 + k]
    return OK


def factorial_table() -> np.ndarray:
    """n! for n = 0..7 as floats (the fade's derivative factors n! / (n - k)! are ratios of it)."""
    return np.array([float(math.factorial(n)) for n in range(8)])


__all__ = ["cueing_step", "factorial_table", "input_columns", "kp_size", "LP_N", "LS_N", "C_N", "WK_N", "KS_N"]
