"""The plant's hot path, compiled with numba (``@njit(cache=True)``) over flat float64 arrays.

Same equations as the readable reference (:mod:`motionbridge.platform.pneumatics` for the air side,
:func:`motionbridge.platform.plant.platform_rhs_reference` for the rigid body), written again as
scalar loops so that one control tick of the seven-cylinder platform costs microseconds; the tests
check the two against each other at random states. Layouts of the state vector (``IX_*``), the
per-cylinder parameter matrix (``C_*`` columns) and the global parameter vector (``G_*``) are
defined here and packed by :mod:`motionbridge.platform.plant`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from motionbridge._jit import NO_NRT

N_CYL = 7

# ---------------------------------------------------------------- state vector
IX_POS = 0  # (3) position of C's origin in B, m
IX_VEL = 3  # (3) its velocity in B, m/s
IX_QUAT = 6  # (4) attitude quaternion (w, x, y, z), C -> B
IX_OMEGA = 10  # (3) angular velocity in C, rad/s
IX_P1 = 13  # (7) rod-side pressure, Pa
IX_P2 = IX_P1 + N_CYL  # (7) bore-side pressure, Pa
IX_T1 = IX_P2 + N_CYL  # (7) rod-side temperature, K
IX_T2 = IX_T1 + N_CYL  # (7) bore-side temperature, K
IX_SPOOL = IX_T2 + N_CYL  # (7) spool position, -1..1
IX_Z = IX_SPOOL + N_CYL  # (7) LuGre bristle deflection, m
IX_PRES = IX_Z + N_CYL  # reservoir pressure, Pa
IX_PMAN = IX_PRES + 1  # valve manifold pressure, Pa
IX_PBR = IX_PMAN + 1  # (7) supply branch pressure (behind each valve's shut-off), Pa
IX_ISO = IX_PBR + N_CYL  # (7) shut-off poppet position: 1 = supply through, 0 = branch vented
IX_M1 = IX_ISO + N_CYL  # (7) integral of chamber 1's net mass inflow, kg (bookkeeping)
IX_M2 = IX_M1 + N_CYL  # (7) same, chamber 2
IX_QOUT = IX_M2 + N_CYL  # integral of heat lost to the walls, J
IX_HIN = IX_QOUT + 1  # integral of enthalpy carried in through the valves, J
N_STATE = IX_HIN + 1

# ---------------------------------------------------------------- per-cylinder parameters (columns)
C_A1, C_A2, C_STROKE, C_LRET, C_V01, C_V02, C_MPIST = 0, 1, 2, 3, 4, 5, 6
C_CSUP, C_CEXH, C_B, C_RLAM, C_CLEAK, C_DZ, C_TAU, C_RATE, C_CTUBE = 7, 8, 9, 10, 11, 12, 13, 14, 15
C_HWALL, C_BORE, C_ROD, C_PLEAK = 16, 17, 18, 19
C_FS, C_FC, C_VISC, C_VS, C_SIG0, C_SIG1, C_VSIG1, C_VSMOOTH, C_STICTION = 20, 21, 22, 23, 24, 25, 26, 27, 28
C_KSTOP, C_CSTOP = 29, 30
# the supply shut-off (3/2 valve) and its branch (pneumatics.IsolationValveParams)
C_ISOCIN, C_ISOCV, C_ISOB, C_ISORL, C_VBR, C_ISOTAU, C_ISORATE = 31, 32, 33, 34, 35, 36, 37
N_CPAR_BASE = 38
# derived columns: constants of the columns above that the RHS would otherwise divide by or evaluate at
# every call (:func:`derive_columns` fills them from those; the RHS's divisions and square roots share
# one divider, and these were about half of them: RHS 0.76 -> 0.61 us, session 5, docs/performance.md)
C_VINV1B, C_VLAMK, C_INVSPAN, C_SLEAK, C_LEN01, C_LEN02 = 38, 39, 40, 41, 42, 43
C_INVVS, C_INVVSIG1, C_INVVSMOOTH, C_IINV1B, C_ILAMK, C_INVISOTAU, C_INVVBR = 44, 45, 46, 47, 48, 49, 50
N_CPAR = 51

# ---------------------------------------------------------------- global parameters
G_R, G_KAPPA, G_TS, G_TW, G_TAMB, G_P0 = 0, 1, 2, 3, 4, 5
G_MASS, G_CG, G_IO = 6, 7, 10  # mass, cg (3), inertia about C's origin in C (9, row-major)
G_GRAV = 19  # gravity along +z of B, m/s^2
G_VRES, G_VMAN, G_CLINE, G_BLINE, G_RLAMLINE = 20, 21, 22, 23, 24
G_COMPMAX, G_PSET, G_BAND = 25, 26, 27
G_LINE_ON, G_SAG_ON = 28, 29
G_ISO_ON = 30  # 1: the shut-off valves and branches as simulated states; 0: ideal instant shut-off
N_GPAR = 31

# ---------------------------------------------------------------- auxiliary outputs (per cylinder rows)
A_STROKE, A_STROKE_D1, A_FPNEU, A_FFRIC, A_FSTOP, A_WSUP, A_LEN = 0, 1, 2, 3, 4, 5, 6
N_AUX = 7

RHO0 = 1.185
T0 = 293.15


@njit(cache=True, error_model="numpy")
def psi_iso(r, b, rlam):
    if r <= b:
        return 1.0
    if r <= rlam:
        x = (r - b) / (1.0 - b)
        v = 1.0 - x * x
        return math.sqrt(v) if v > 0.0 else 0.0
    xl = (rlam - b) / (1.0 - b)
    pl = math.sqrt(1.0 - xl * xl)
    rr = r if r < 1.0 else 1.0
    return pl * (1.0 - rr) / (1.0 - rlam)


@njit(cache=True, error_model="numpy")
def flow_iso(c, pa, ta, pb, tb, b, rlam):
    """Signed mass flow a -> b; also returns the upstream temperature."""
    if c <= 0.0:
        return 0.0, ta
    if pa >= pb:
        return c * RHO0 * pa * math.sqrt(T0 / ta) * psi_iso(pb / pa, b, rlam), ta
    return -c * RHO0 * pb * math.sqrt(T0 / tb) * psi_iso(pa / pb, b, rlam), tb


@njit(cache=True, error_model="numpy")
def flow_iso_r(c, pa, ta, ra, pb, tb, rb, b, rlam):
    """:func:`flow_iso` with the roots ``ra`` = sqrt(T0 / ta), ``rb`` = sqrt(T0 / tb) given (the RHS
    computes each chamber's once per evaluation instead of once per flow path)."""
    if c <= 0.0:
        return 0.0, ta
    if pa >= pb:
        return c * RHO0 * pa * ra * psi_iso(pb / pa, b, rlam), ta
    return -c * RHO0 * pb * rb * psi_iso(pa / pb, b, rlam), tb


def _lam_slope(b, rlam):
    """psi_iso's laminar tail, psi(r) = k (1 - r) for r > r_lam: k = psi(r_lam) / (1 - r_lam)."""
    xl = (rlam - b) / (1.0 - b)
    return np.sqrt(1.0 - xl * xl) / (1.0 - rlam)


def derive_columns(P: np.ndarray) -> None:
    """Fill the derived columns of the per-cylinder parameters ``P`` (7, N_CPAR) from its base columns
    (in place): 1 / (1 - b) and the laminar tail's slope of the valve's and the shut-off's ISO 6358
    flows, 1 / (1 - dead zone), the leak-only path's series conductance series_c(C_leak, C_tube), the
    dead volumes as lengths V0 / A, and the reciprocals of the friction's velocity scales, the poppet's
    time constant and the branch volume. (A zero base value gives inf, as the division would.)"""
    b, rl = P[:, C_B], P[:, C_RLAM]
    ib, irl = P[:, C_ISOB], P[:, C_ISORL]
    with np.errstate(divide="ignore", invalid="ignore"):
        P[:, C_VINV1B] = 1.0 / (1.0 - b)
        P[:, C_VLAMK] = _lam_slope(b, rl)
        P[:, C_INVSPAN] = 1.0 / (1.0 - P[:, C_DZ])
        for i in range(P.shape[0]):
            P[i, C_SLEAK] = series_c(P[i, C_CLEAK], P[i, C_CTUBE])
        P[:, C_LEN01] = P[:, C_V01] / P[:, C_A1]
        P[:, C_LEN02] = P[:, C_V02] / P[:, C_A2]
        P[:, C_INVVS] = 1.0 / P[:, C_VS]
        P[:, C_INVVSIG1] = 1.0 / P[:, C_VSIG1]
        P[:, C_INVVSMOOTH] = 1.0 / P[:, C_VSMOOTH]
        P[:, C_IINV1B] = 1.0 / (1.0 - ib)
        P[:, C_ILAMK] = _lam_slope(ib, irl)
        P[:, C_INVISOTAU] = 1.0 / P[:, C_ISOTAU]
        P[:, C_INVVBR] = 1.0 / P[:, C_VBR]


@njit(cache=True, error_model="numpy", fastmath=True)
def psi_iso_k(r, b, inv1b, rlam, klam):
    """:func:`psi_iso` with ``inv1b`` = 1 / (1 - b) and ``klam`` = its laminar tail's slope
    psi(r_lam) / (1 - r_lam) given (:func:`derive_columns`): no division, no square root in the tail."""
    if r <= b:
        return 1.0
    if r <= rlam:
        x = (r - b) * inv1b
        v = 1.0 - x * x
        return math.sqrt(v) if v > 0.0 else 0.0
    rr = r if r < 1.0 else 1.0
    return klam * (1.0 - rr)


@njit(cache=True, error_model="numpy", fastmath=True)
def flow_iso_k(c, pa, ia, ta, ra, pb, ib, tb, rb, b, inv1b, rlam, klam):
    """:func:`flow_iso_r` with the reciprocals ``ia`` = 1 / pa, ``ib`` = 1 / pb given (the pressure
    ratio a product) and :func:`psi_iso_k`'s constants."""
    if c <= 0.0:
        return 0.0, ta
    if pa >= pb:
        return c * RHO0 * pa * ra * psi_iso_k(pb * ia, b, inv1b, rlam, klam), ta
    return -c * RHO0 * pb * rb * psi_iso_k(pa * ib, b, inv1b, rlam, klam), tb


@njit(cache=True, error_model="numpy")
def series_c(ca, cb):
    if cb <= 0.0:
        return ca
    if ca <= 0.0:
        return 0.0
    return ca * cb / math.sqrt(ca * ca + cb * cb)


N_WORK = 9 + 36 + 6 + 6 + 9 + 9 + 36 + 6 + 6 + 6


@njit(cache=True, error_model="numpy", fastmath=True, **NO_NRT)
def rhs(x, target, P, G, base, top, dx, aux, ws, iso_target):
    """dx += f(x, u) (dx must come zeroed): ``target`` (7) spool targets, ``base``/``top`` (7, 3)
    joints in B / C, ``aux`` (7, N_AUX) per-cylinder outputs, ``ws`` a work array of N_WORK floats,
    ``iso_target`` (7) the shut-off poppets' targets (1 supply through, 0 vented; after the dead time)."""
    R = G[G_R]
    kap = G[G_KAPPA]
    Ts = G[G_TS]
    Tw = G[G_TW]
    Tamb = G[G_TAMB]
    p0 = G[G_P0]
    cp = kap * R / (kap - 1.0)
    grav = G[G_GRAV]

    # ---------------- attitude
    qw, qx, qy, qz = x[IX_QUAT], x[IX_QUAT + 1], x[IX_QUAT + 2], x[IX_QUAT + 3]
    qn = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    iqn = 1.0 / qn
    a_, b_, c_, d_ = qw * iqn, qx * iqn, qy * iqn, qz * iqn
    Rm = ws[0:9].reshape((3, 3))
    Rm[0, 0] = 1.0 - 2.0 * (c_ * c_ + d_ * d_)
    Rm[0, 1] = 2.0 * (b_ * c_ - a_ * d_)
    Rm[0, 2] = 2.0 * (b_ * d_ + a_ * c_)
    Rm[1, 0] = 2.0 * (b_ * c_ + a_ * d_)
    Rm[1, 1] = 1.0 - 2.0 * (b_ * b_ + d_ * d_)
    Rm[1, 2] = 2.0 * (c_ * d_ - a_ * b_)
    Rm[2, 0] = 2.0 * (b_ * d_ - a_ * c_)
    Rm[2, 1] = 2.0 * (c_ * d_ + a_ * b_)
    Rm[2, 2] = 1.0 - 2.0 * (b_ * b_ + c_ * c_)
    wc0, wc1, wc2 = x[IX_OMEGA], x[IX_OMEGA + 1], x[IX_OMEGA + 2]
    wb0 = Rm[0, 0] * wc0 + Rm[0, 1] * wc1 + Rm[0, 2] * wc2
    wb1 = Rm[1, 0] * wc0 + Rm[1, 1] * wc1 + Rm[1, 2] * wc2
    wb2 = Rm[2, 0] * wc0 + Rm[2, 1] * wc1 + Rm[2, 2] * wc2
    vx, vy, vz = x[IX_VEL], x[IX_VEL + 1], x[IX_VEL + 2]

    M = ws[9:45].reshape((6, 6))
    M[:, :] = 0.0
    h = ws[45:51]
    h[:] = 0.0
    Jr = ws[51:57]

    # ---------------- supply
    p_res = x[IX_PRES]
    p_man = x[IX_PMAN] if G[G_LINE_ON] > 0.5 else p_res
    w_valves = 0.0
    iso_on = G[G_ISO_ON] > 0.5
    r_s = math.sqrt(T0 / Ts)  # flow_iso's sqrt(T0 / T) of the supply and of the ambient air
    r_amb = math.sqrt(T0 / Tamb)
    ip0 = 1.0 / p0
    i_man = 1.0 / p_man

    for i in range(N_CYL):
        # kinematics of leg i
        rx = Rm[0, 0] * top[i, 0] + Rm[0, 1] * top[i, 1] + Rm[0, 2] * top[i, 2]
        ry = Rm[1, 0] * top[i, 0] + Rm[1, 1] * top[i, 1] + Rm[1, 2] * top[i, 2]
        rz = Rm[2, 0] * top[i, 0] + Rm[2, 1] * top[i, 1] + Rm[2, 2] * top[i, 2]
        lx = x[IX_POS] + rx - base[i, 0]
        ly = x[IX_POS + 1] + ry - base[i, 1]
        lz = x[IX_POS + 2] + rz - base[i, 2]
        L = math.sqrt(lx * lx + ly * ly + lz * lz)
        invL = 1.0 / L
        nx, ny, nz = lx * invL, ly * invL, lz * invL
        # joint velocity v + w_B x r
        jvx = vx + wb1 * rz - wb2 * ry
        jvy = vy + wb2 * rx - wb0 * rz
        jvz = vz + wb0 * ry - wb1 * rx
        Ld = nx * jvx + ny * jvy + nz * jvz
        # w_B x (w_B x r)
        cx = wb1 * rz - wb2 * ry
        cy = wb2 * rx - wb0 * rz
        cz = wb0 * ry - wb1 * rx
        ccx = wb1 * cz - wb2 * cy
        ccy = wb2 * cx - wb0 * cz
        ccz = wb0 * cy - wb1 * cx
        bias = nx * ccx + ny * ccy + nz * ccz + (jvx * jvx + jvy * jvy + jvz * jvz - Ld * Ld) * invL
        # J row: [n, c x R^T n]
        ncx = Rm[0, 0] * nx + Rm[1, 0] * ny + Rm[2, 0] * nz
        ncy = Rm[0, 1] * nx + Rm[1, 1] * ny + Rm[2, 1] * nz
        ncz = Rm[0, 2] * nx + Rm[1, 2] * ny + Rm[2, 2] * nz
        tx, ty, tz = top[i, 0], top[i, 1], top[i, 2]
        Jr[0] = nx
        Jr[1] = ny
        Jr[2] = nz
        Jr[3] = ty * ncz - tz * ncy
        Jr[4] = tz * ncx - tx * ncz
        Jr[5] = tx * ncy - ty * ncx

        s = L - P[i, C_LRET]
        sd = Ld
        A1 = P[i, C_A1]
        A2 = P[i, C_A2]
        S = P[i, C_STROKE]
        V1 = P[i, C_V01] + A1 * (S - s)
        V2 = P[i, C_V02] + A2 * s
        V1d = -A1 * sd
        V2d = A2 * sd
        p1 = x[IX_P1 + i]
        p2 = x[IX_P2 + i]
        T1 = x[IX_T1 + i]
        T2 = x[IX_T2 + i]
        xs = x[IX_SPOOL + i]
        z = x[IX_Z + i]

        # valve
        dz = P[i, C_DZ]
        cl = P[i, C_CLEAK]
        ct = P[i, C_CTUBE]
        bb = P[i, C_B]
        rl = P[i, C_RLAM]
        ib1 = P[i, C_VINV1B]
        kl = P[i, C_VLAMK]
        sleak = P[i, C_SLEAK]  # = series_c(cl, ct): a path whose spool side is closed
        if xs > dz:
            op = (xs - dz) * P[i, C_INVSPAN]
            c_p2 = series_c(P[i, C_CSUP] * op + cl, ct)
            c_1r = series_c(P[i, C_CEXH] * op + cl, ct)
        else:
            c_p2 = sleak
            c_1r = sleak
        if -xs > dz:
            on = (-xs - dz) * P[i, C_INVSPAN]
            c_p1 = series_c(P[i, C_CSUP] * on + cl, ct)
            c_2r = series_c(P[i, C_CEXH] * on + cl, ct)
        else:
            c_p1 = sleak
            c_2r = sleak
        # the P port: the supply branch behind the shut-off valve
        if iso_on:
            p_port = x[IX_PBR + i]
            t_port = Ts
            r_port = r_s
        elif iso_target[i] >= 0.5:
            p_port = p_man
            t_port = Ts
            r_port = r_s
        else:
            p_port = p0
            t_port = Tamb
            r_port = r_amb
        r1 = math.sqrt(T0 / T1)
        r2 = math.sqrt(T0 / T2)
        ip1 = 1.0 / p1
        ip2 = 1.0 / p2
        i_port = 1.0 / p_port
        w_p2, t_p2 = flow_iso_k(c_p2, p_port, i_port, t_port, r_port, p2, ip2, T2, r2, bb, ib1, rl, kl)
        w_2r, t_2r = flow_iso_k(c_2r, p2, ip2, T2, r2, p0, ip0, Tamb, r_amb, bb, ib1, rl, kl)
        w_p1, t_p1 = flow_iso_k(c_p1, p_port, i_port, t_port, r_port, p1, ip1, T1, r1, bb, ib1, rl, kl)
        w_1r, t_1r = flow_iso_k(c_1r, p1, ip1, T1, r1, p0, ip0, Tamb, r_amb, bb, ib1, rl, kl)
        w21 = P[i, C_PLEAK] * (p2 - p1)
        tl = T2 if w21 >= 0.0 else T1
        w1 = w_p1 - w_1r + w21
        w2 = w_p2 - w_2r - w21
        wt1v = w_p1 * t_p1 - w_1r * t_1r
        wt2v = w_p2 * t_p2 - w_2r * t_2r
        wt1 = wt1v + w21 * tl
        wt2 = wt2v - w21 * tl
        # heat exchange
        hw = P[i, C_HWALL]
        q1 = 0.0
        q2 = 0.0
        if hw > 0.0:
            bore = P[i, C_BORE]
            rod = P[i, C_ROD]
            len1 = P[i, C_LEN01] + S - s
            len2 = P[i, C_LEN02] + s
            aw1 = math.pi * (bore + rod) * len1 + 2.0 * A1
            aw2 = math.pi * bore * len2 + 2.0 * A2
            q1 = hw * aw1 * (Tw - T1)
            q2 = hw * aw2 * (Tw - T2)
        iV1 = 1.0 / V1
        iV2 = 1.0 / V2
        p1d = (kap * R * wt1 + (kap - 1.0) * q1 - kap * p1 * V1d) * iV1
        p2d = (kap * R * wt2 + (kap - 1.0) * q2 - kap * p2 * V2d) * iV2
        dx[IX_P1 + i] = p1d
        dx[IX_P2 + i] = p2d
        dx[IX_T1 + i] = T1 * (p1d * ip1 + V1d * iV1) - R * T1 * T1 * w1 * (ip1 * iV1)
        dx[IX_T2 + i] = T2 * (p2d * ip2 + V2d * iV2) - R * T2 * T2 * w2 * (ip2 * iV2)
        dx[IX_M1 + i] = w1
        dx[IX_M2 + i] = w2
        dx[IX_QOUT] -= q1 + q2
        dx[IX_HIN] += cp * (wt1v + wt2v)
        if iso_on:
            # shut-off poppet y: supply seat open 2y - 1, vent seat open 1 - 2y (pneumatics.branch_rates)
            y = x[IX_ISO + i]
            oin = 2.0 * y - 1.0
            oin = 0.0 if oin < 0.0 else (1.0 if oin > 1.0 else oin)
            ov = 1.0 - 2.0 * y
            ov = 0.0 if ov < 0.0 else (1.0 if ov > 1.0 else ov)
            ib = P[i, C_ISOB]
            irl = P[i, C_ISORL]
            iib1 = P[i, C_IINV1B]
            ikl = P[i, C_ILAMK]
            w_in, _t = flow_iso_k(P[i, C_ISOCIN] * oin, p_man, i_man, Ts, r_s, p_port, i_port, Ts, r_s, ib, iib1, irl,
                                  ikl)
            w_v, _t = flow_iso_k(P[i, C_ISOCV] * ov, p_port, i_port, Ts, r_s, p0, ip0, Tamb, r_amb, ib, iib1, irl, ikl)
            dx[IX_PBR + i] = R * Ts * (w_in - w_v - w_p1 - w_p2) * P[i, C_INVVBR]
            ydot = (iso_target[i] - y) * P[i, C_INVISOTAU]
            yr = P[i, C_ISORATE]
            if ydot > yr:
                ydot = yr
            elif ydot < -yr:
                ydot = -yr
            dx[IX_ISO + i] = ydot
            w_valves += w_in
        elif iso_target[i] >= 0.5:
            w_valves += w_p1 + w_p2

        # spool
        dx[IX_SPOOL + i] = spool_rate(target[i], xs, P[i, C_TAU], P[i, C_RATE])

        # friction
        if P[i, C_STICTION] > 0.5:
            Fs = P[i, C_FS]
            Fc = P[i, C_FC]
            vs = P[i, C_VS]
            i_vs = P[i, C_INVVS]
            i_v1 = P[i, C_INVVSIG1]
            sv = sd * i_vs
            e_s = math.exp(-sv * sv)
            g = Fc + (Fs - Fc) * e_s
            sig0 = P[i, C_SIG0]
            zd = sd - sig0 * abs(sd) * z / g
            if i_v1 == i_vs:  # the same velocity scale (the default): the same exponential
                e_1 = e_s
            else:
                vv = sd * i_v1
                e_1 = math.exp(-vv * vv)
            ff = sig0 * z + P[i, C_SIG1] * e_1 * zd + P[i, C_VISC] * sd
        else:
            zd = 0.0
            ff = P[i, C_FC] * math.tanh(sd * P[i, C_INVVSMOOTH]) + P[i, C_VISC] * sd
        dx[IX_Z + i] = zd

        # end stops
        k = P[i, C_KSTOP]
        c = P[i, C_CSTOP]
        fst = 0.0
        if s < 0.0:
            f = k * (-s) - c * sd
            if f > 0.0:
                fst = f
        elif s > S:
            f = k * (s - S) + c * sd
            if f > 0.0:
                fst = -f
        fpn = A2 * p2 - A1 * p1 - p0 * (A2 - A1)
        fax = fpn - ff + fst
        mp = P[i, C_MPIST]
        # generalized forces: J^T (F - m bias) + piston weight at the top joint
        fgen = fax - mp * bias
        for a in range(6):
            h[a] += Jr[a] * fgen
            mj = mp * Jr[a]
            for bcol in range(a + 1):
                M[a, bcol] += mj * Jr[bcol]
        # piston weight m g e_z at the joint: force (0,0,m g), moment c x R^T (0,0,m g)
        wgt = mp * grav
        gcx, gcy, gcz = Rm[2, 0] * wgt, Rm[2, 1] * wgt, Rm[2, 2] * wgt
        h[2] += wgt
        h[3] += ty * gcz - tz * gcy
        h[4] += tz * gcx - tx * gcz
        h[5] += tx * gcy - ty * gcx

        aux[i, A_STROKE] = s
        aux[i, A_STROKE_D1] = sd
        aux[i, A_FPNEU] = fpn
        aux[i, A_FFRIC] = ff
        aux[i, A_FSTOP] = fst
        aux[i, A_WSUP] = w_p1 + w_p2
        aux[i, A_LEN] = L

    # ---------------- supply dynamics (isothermal reservoir and manifold at the supply temperature)
    if G[G_SAG_ON] > 0.5:
        band = G[G_BAND]
        frac = (G[G_PSET] - p_res) / band
        if frac < 0.0:
            frac = 0.0
        elif frac > 1.0:
            frac = 1.0
        w_comp = G[G_COMPMAX] * frac
    else:
        w_comp = -1.0  # marker: stiff supply
    if G[G_LINE_ON] > 0.5:
        w_line, _t = flow_iso(G[G_CLINE], p_res, Ts, p_man, Ts, G[G_BLINE], G[G_RLAMLINE])
        dx[IX_PMAN] = R * Ts * (w_line - w_valves) / G[G_VMAN]
        dx[IX_PRES] = R * Ts * (w_comp - w_line) / G[G_VRES] if w_comp >= 0.0 else 0.0
    else:
        dx[IX_PRES] = R * Ts * (w_comp - w_valves) / G[G_VRES] if w_comp >= 0.0 else 0.0
        dx[IX_PMAN] = dx[IX_PRES]

    # ---------------- rigid body: body terms
    m = G[G_MASS]
    rcx, rcy, rcz = G[G_CG], G[G_CG + 1], G[G_CG + 2]
    Io = ws[57:66].reshape((3, 3))
    for a in range(3):
        for bcol in range(3):
            Io[a, bcol] = G[G_IO + 3 * a + bcol]
    # M_body = [[m I, -m R [rc]x], [m [rc]x R^T, I_o]]
    # [rc]x
    S3 = ws[66:75].reshape((3, 3))
    S3[:, :] = 0.0
    S3[0, 1] = -rcz
    S3[0, 2] = rcy
    S3[1, 0] = rcz
    S3[1, 2] = -rcx
    S3[2, 0] = -rcy
    S3[2, 1] = rcx
    # (only the lower triangle is filled: the Cholesky factorisation below reads nothing else)
    for a in range(3):
        M[a, a] += m
        for bcol in range(3):
            acc = 0.0
            for k3 in range(3):
                acc += Rm[a, k3] * S3[k3, bcol]
            M[3 + bcol, a] += -m * acc  # (m [rc]x R^T)[bcol, a] = -m (R [rc]x)[a, bcol]
            if bcol <= a:
                M[3 + a, 3 + bcol] += Io[a, bcol]
    # w_C x (w_C x rc) in C, rotated to B
    ux = wc1 * rcz - wc2 * rcy
    uy = wc2 * rcx - wc0 * rcz
    uz = wc0 * rcy - wc1 * rcx
    ex = wc1 * uz - wc2 * uy
    ey = wc2 * ux - wc0 * uz
    ez = wc0 * uy - wc1 * ux
    h[0] += -m * (Rm[0, 0] * ex + Rm[0, 1] * ey + Rm[0, 2] * ez)
    h[1] += -m * (Rm[1, 0] * ex + Rm[1, 1] * ey + Rm[1, 2] * ez)
    h[2] += m * grav - m * (Rm[2, 0] * ex + Rm[2, 1] * ey + Rm[2, 2] * ez)
    # m rc x (R^T g) - w x I_o w
    gx, gy, gz = Rm[2, 0] * m * grav, Rm[2, 1] * m * grav, Rm[2, 2] * m * grav
    h[3] += rcy * gz - rcz * gy
    h[4] += rcz * gx - rcx * gz
    h[5] += rcx * gy - rcy * gx
    iw0 = Io[0, 0] * wc0 + Io[0, 1] * wc1 + Io[0, 2] * wc2
    iw1 = Io[1, 0] * wc0 + Io[1, 1] * wc1 + Io[1, 2] * wc2
    iw2 = Io[2, 0] * wc0 + Io[2, 1] * wc1 + Io[2, 2] * wc2
    h[3] -= wc1 * iw2 - wc2 * iw1
    h[4] -= wc2 * iw0 - wc0 * iw2
    h[5] -= wc0 * iw1 - wc1 * iw0

    # ---------------- solve M a = h (Cholesky, M is symmetric positive definite); the diagonal's
    # reciprocals once (inv), so that the 27 divisions of the factorisation and the two triangular
    # solves, a serial chain of the RHS, are multiplications
    Lc = ws[75:111].reshape((6, 6))
    Lc[:, :] = 0.0
    inv = ws[123:129]
    for a in range(6):
        for bcol in range(a + 1):
            acc = M[a, bcol]
            for k3 in range(bcol):
                acc -= Lc[a, k3] * Lc[bcol, k3]
            if a == bcol:
                d = math.sqrt(acc)
                Lc[a, a] = d
                inv[a] = 1.0 / d
            else:
                Lc[a, bcol] = acc * inv[bcol]
    yv = ws[111:117]
    for a in range(6):
        acc = h[a]
        for k3 in range(a):
            acc -= Lc[a, k3] * yv[k3]
        yv[a] = acc * inv[a]
    av = ws[117:123]
    for a in range(5, -1, -1):
        acc = yv[a]
        for k3 in range(a + 1, 6):
            acc -= Lc[k3, a] * av[k3]
        av[a] = acc * inv[a]

    dx[IX_POS] = vx
    dx[IX_POS + 1] = vy
    dx[IX_POS + 2] = vz
    dx[IX_VEL] = av[0]
    dx[IX_VEL + 1] = av[1]
    dx[IX_VEL + 2] = av[2]
    # q' = 1/2 q (x) (0, w_C)
    dx[IX_QUAT] = 0.5 * (-qx * wc0 - qy * wc1 - qz * wc2)
    dx[IX_QUAT + 1] = 0.5 * (qw * wc0 + qy * wc2 - qz * wc1)
    dx[IX_QUAT + 2] = 0.5 * (qw * wc1 + qz * wc0 - qx * wc2)
    dx[IX_QUAT + 3] = 0.5 * (qw * wc2 + qx * wc1 - qy * wc0)
    dx[IX_OMEGA] = av[3]
    dx[IX_OMEGA + 1] = av[4]
    dx[IX_OMEGA + 2] = av[5]


@njit(cache=True)
def rhs_eval(x, target, P, G, base, top, iso_target):
    """rhs() returning fresh arrays (for tests and the reference comparison)."""
    dx = np.zeros(N_STATE)
    aux = np.zeros((N_CYL, N_AUX))
    ws = np.zeros(N_WORK)
    rhs(x, target, P, G, base, top, dx, aux, ws, iso_target)
    return dx, aux


@njit(cache=True, **NO_NRT)
def delayed_target(hist, delay, u, i, k):
    """Spool target of cylinder i at substep k of this tick: the command ``delay[i]`` substeps ago.

    ``hist`` (dmax, 7) holds the targets of the last dmax substeps, oldest first.
    """
    dmax = hist.shape[0]
    j = dmax - delay[i] + k
    return hist[j, i] if j < dmax else u[i]


@njit(cache=True, **NO_NRT)
def shift_history(hist, u, n):
    """Append n substeps of the command u to the history (keeping its length)."""
    dmax = hist.shape[0]
    if n >= dmax:
        for j in range(dmax):
            for i in range(N_CYL):
                hist[j, i] = u[i]
        return
    for j in range(dmax - n):
        for i in range(N_CYL):
            hist[j, i] = hist[j + n, i]
    for j in range(dmax - n, dmax):
        for i in range(N_CYL):
            hist[j, i] = u[i]


RK4_OK, RK4_NON_PHYSICAL, RK4_BAD_COMMAND, RK4_BAD_SCRATCH = 1, 0, -1, -2
# a kernel standing in for plant_tick (Plant.tick_with) that did not run it: nothing touched
TICK_DECLINED = 100


# rk4_tick_into's scratch: k1..k4 and the stage state (N_STATE each), the RHS work array, the
# substep's spool targets and the clipped, backlashed command (N_CYL each); then what the last tick's
# final evaluation leaves for the next tick's first stage: its RHS, its state, its shut-off targets
# (N_STATE, N_STATE, N_CYL) and a flag (1.0: valid)
N_RK_SCRATCH = 5 * N_STATE + N_WORK + 2 * N_CYL
N_RK_CARRY = 2 * N_STATE + N_CYL + 1
N_RK_SCRATCH_ALL = N_RK_SCRATCH + N_RK_CARRY


@njit(cache=True, error_model="numpy", fastmath=True, **NO_NRT)
def spool_rate(target, xs, tau, rate):
    """The spool's rate of :func:`rhs` (its only use of the target): the clipped target approached with
    time constant ``tau``, rate-limited (the same expression, compiled the same way: the same bits)."""
    tgt = target
    if tgt > 1.0:
        tgt = 1.0
    elif tgt < -1.0:
        tgt = -1.0
    sdot = (tgt - xs) / tau
    if sdot > rate:
        sdot = rate
    elif sdot < -rate:
        sdot = -rate
    return sdot


@njit(cache=True)
def rk4_tick(x, u_cmd, play, width, sat, hist, delay, n, h_s, P, G, base, top, target_last, aux, iso_target):
    """:func:`rk4_tick_into` with its scratch allocated here (for tests and one-off calls)."""
    return rk4_tick_into(x, u_cmd, play, width, sat, hist, delay, n, h_s, P, G, base, top, target_last, aux,
                         iso_target, np.zeros(N_RK_SCRATCH_ALL))


@njit(cache=True, **NO_NRT)
def rk4_tick_into(x, u_cmd, play, width, sat, hist, delay, n, h_s, P, G, base, top, target_last, aux, iso_target,
                  scratch):
    """Advance x in place by n RK4 substeps of h_s with the valve command u_cmd (7) and the shut-off
    poppets' targets ``iso_target`` (7, held over the tick).

    The valve electronics clip the command to [-1, 1] (``sat`` flags where they did) and the
    spool's hysteresis is a backlash of total ``width`` whose output ``play`` is updated in place
    (pneumatics.backlash); that output, delayed per cylinder, is the spool's target.

    Cylinder i's spool target at substep k is the command ``delay[i]`` substeps earlier (from
    ``hist``, then u); the history is updated. The quaternion is renormalised after each substep.
    On return ``aux`` holds the outputs at the final state and ``target_last`` the last targets.
    Returns RK4_OK, RK4_BAD_COMMAND (a command not finite: nothing touched), RK4_BAD_SCRATCH (a state or
    scratch of the wrong size: nothing touched) or RK4_NON_PHYSICAL as soon as the state becomes
    non-finite or a pressure/temperature non-positive.

    ``scratch``: N_RK_SCRATCH_ALL floats, zeroed when allocated: the first N_RK_SCRATCH any content (every
    element is written before it is read), then the carry. The final evaluation at the end of a tick (for
    ``aux``) is the RHS at the state the next tick starts from; it is kept, with that state and the
    shut-offs' targets, and the next tick's first stage takes it instead of evaluating the RHS again when
    the state and the targets are bit for bit the same (anything that changed them between the ticks,
    a reset, a copy, a test writing the state, makes it evaluate), with the spool rates recomputed for
    the new targets: the only part of the RHS that depends on them (:func:`spool_rate`). The result is
    the same to the bit; one evaluation of 17 per tick fewer.
    """
    if x.shape[0] != N_STATE or scratch.shape[0] < N_RK_SCRATCH_ALL:  # (no bounds checks below)
        return RK4_BAD_SCRATCH
    for i in range(N_CYL):
        if not math.isfinite(u_cmd[i]):
            return RK4_BAD_COMMAND
    ns = x.shape[0]
    k1 = scratch[0:ns]
    k2 = scratch[ns:2 * ns]
    k3 = scratch[2 * ns:3 * ns]
    k4 = scratch[3 * ns:4 * ns]
    xt = scratch[4 * ns:5 * ns]
    o = 5 * ns
    ws = scratch[o:o + N_WORK]
    tg = scratch[o + N_WORK:o + N_WORK + N_CYL]
    u = scratch[o + N_WORK + N_CYL:o + N_WORK + 2 * N_CYL]
    o = N_RK_SCRATCH
    c_dx = scratch[o:o + ns]
    c_x = scratch[o + ns:o + 2 * ns]
    c_iso = scratch[o + 2 * ns:o + 2 * ns + N_CYL]
    o_valid = o + 2 * ns + N_CYL
    carry = scratch[o_valid] == 1.0
    if carry:  # the state and the shut-offs' targets as the last tick left them, to the bit
        xb, cb = x.view(np.int64), c_x.view(np.int64)
        for j in range(ns):
            if xb[j] != cb[j]:
                carry = False
                break
        if carry:
            ib, jb = iso_target.view(np.int64), c_iso.view(np.int64)
            for i in range(N_CYL):
                if ib[i] != jb[i]:
                    carry = False
                    break
    scratch[o_valid] = 0.0
    for i in range(N_CYL):
        c = u_cmd[i]
        sat[i] = c > 1.0 or c < -1.0
        c = min(max(c, -1.0), 1.0)
        hw = 0.5 * width[i]
        play[i] = min(max(play[i], c - hw), c + hw)
        u[i] = play[i]
    for step in range(n):
        for i in range(N_CYL):
            tg[i] = delayed_target(hist, delay, u, i, step)
        if step == 0 and carry:  # = rhs(x, tg, ...): the carried RHS with this tick's spool rates
            for j in range(ns):
                k1[j] = c_dx[j]
            for i in range(N_CYL):
                k1[IX_SPOOL + i] = spool_rate(tg[i], x[IX_SPOOL + i], P[i, C_TAU], P[i, C_RATE])
        else:
            k1[:] = 0.0
            rhs(x, tg, P, G, base, top, k1, aux, ws, iso_target)
        for j in range(ns):
            xt[j] = x[j] + 0.5 * h_s * k1[j]
        k2[:] = 0.0
        rhs(xt, tg, P, G, base, top, k2, aux, ws, iso_target)
        for j in range(ns):
            xt[j] = x[j] + 0.5 * h_s * k2[j]
        k3[:] = 0.0
        rhs(xt, tg, P, G, base, top, k3, aux, ws, iso_target)
        for j in range(ns):
            xt[j] = x[j] + h_s * k3[j]
        k4[:] = 0.0
        rhs(xt, tg, P, G, base, top, k4, aux, ws, iso_target)
        ok = True
        for j in range(ns):
            x[j] += h_s / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not math.isfinite(x[j]):
                ok = False
        if not ok:
            return RK4_NON_PHYSICAL
        qn = math.sqrt(x[IX_QUAT] ** 2 + x[IX_QUAT + 1] ** 2 + x[IX_QUAT + 2] ** 2 + x[IX_QUAT + 3] ** 2)
        for j in range(4):
            x[IX_QUAT + j] /= qn
        for i in range(N_CYL):
            if x[IX_P1 + i] <= 0.0 or x[IX_P2 + i] <= 0.0 or x[IX_T1 + i] <= 0.0 or x[IX_T2 + i] <= 0.0 \
                    or x[IX_PBR + i] <= 0.0:
                return RK4_NON_PHYSICAL
    for i in range(N_CYL):
        target_last[i] = tg[i]
    shift_history(hist, u, n)
    k1[:] = 0.0
    rhs(x, target_last, P, G, base, top, k1, aux, ws, iso_target)
    for j in range(ns):  # the carry for the next tick's first stage
        c_dx[j] = k1[j]
        c_x[j] = x[j]
    for i in range(N_CYL):
        c_iso[i] = iso_target[i]
    scratch[o_valid] = 1.0
    return RK4_OK


@njit(cache=True, **NO_NRT)
def read_sensors(x, aux, s_home, s_home_reading, res, quantise, noise, lo, hi, p_low,
                 stroke, p1, p2, flags):
    """Encoders (quantised relative to the homing reference) and pressure sensors (noise, range).

    ``noise`` (15): standard-normal draws times the sensors' sigma (p1 x 7, p2 x 7, supply);
    ``flags`` (15): p1 clipped (7), p2 clipped (7), supply low. Returns the supply reading.
    """
    for i in range(N_CYL):
        s = aux[i, A_STROKE]
        if quantise:
            stroke[i] = s_home_reading[i] + np.round((s - s_home[i]) / res) * res
        else:
            stroke[i] = s
        a = x[IX_P1 + i] + noise[i]
        b = x[IX_P2 + i] + noise[N_CYL + i]
        flags[i] = a <= lo or a >= hi
        flags[N_CYL + i] = b <= lo or b >= hi
        p1[i] = min(max(a, lo), hi)
        p2[i] = min(max(b, lo), hi)
    ps = x[IX_PMAN] + noise[2 * N_CYL]
    flags[2 * N_CYL] = ps < p_low
    return min(max(ps, lo), hi)


# Plant.step's constants block (``plant_tick``'s ``C``): the backlash widths, the encoders' homing
# reference (true strokes, readings), then h_s, the encoder resolution, quantise (0/1), the pressure
# sensors' lower and upper bounds and the supply-low threshold
PT_WIDTH, PT_SHOME, PT_SHOMER = 0, N_CYL, 2 * N_CYL
PT_H, PT_RES, PT_QUANT, PT_LO, PT_HI, PT_PLOW = 3 * N_CYL, 3 * N_CYL + 1, 3 * N_CYL + 2, 3 * N_CYL + 3, \
    3 * N_CYL + 4, 3 * N_CYL + 5
PT_N = 3 * N_CYL + 6


@njit(cache=True, **NO_NRT)
def plant_tick(src, dst, u_cmd, sat, C, delay, n, P, G, base, top, iso_target, noise, stroke, p1, p2, flags,
               scratch):
    """One Plant.step in one call (the per-call cost of a compiled function grows with its arguments):
    copy the state part of the bank ``src`` into the bank ``dst``, :func:`rk4_tick_into` on ``dst``'s arrays,
    then, if it succeeded, :func:`read_sensors` into ``stroke``, ``p1``, ``p2``, ``flags``.

    A bank is one flat float64 array: x (N_STATE), the backlash play (7), the command history (d x 7),
    the last targets (7), then aux (7 x N_AUX), which is not copied (rk4_tick writes it). ``C``: the
    constants (``PT_*``); ``scratch``: :data:`N_RK_SCRATCH_ALL` floats for rk4_tick_into (zeroed when allocated). The arrays handed to
    the two kernels have the types (and the values) of separate arrays. Returns (rk4_tick's status, the supply reading: 0.0 unless RK4_OK).
    """
    ns = N_STATE
    d = (src.shape[0] - ns - 2 * N_CYL - N_CYL * N_AUX) // N_CYL
    o_hist = ns + N_CYL
    o_tgt = o_hist + d * N_CYL
    o_aux = o_tgt + N_CYL
    for j in range(o_aux):
        dst[j] = src[j]
    x = dst[:ns]
    play = dst[ns:o_hist]
    hist = dst[o_hist:o_tgt].reshape((d, N_CYL))
    target = dst[o_tgt:o_aux]
    aux = dst[o_aux:].reshape((N_CYL, N_AUX))
    ok = rk4_tick_into(x, u_cmd, play, C[PT_WIDTH:PT_WIDTH + N_CYL], sat, hist, delay, n, C[PT_H], P, G, base,
                       top, target, aux, iso_target, scratch)
    if ok != RK4_OK:
        return ok, 0.0
    ps = read_sensors(x, aux, C[PT_SHOME:PT_SHOME + N_CYL], C[PT_SHOMER:PT_SHOMER + N_CYL], C[PT_RES],
                      C[PT_QUANT] != 0.0, noise, C[PT_LO], C[PT_HI], C[PT_PLOW], stroke, p1, p2, flags)
    return ok, ps
