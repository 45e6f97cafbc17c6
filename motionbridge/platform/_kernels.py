"""Compiled (numba) hot paths of the kinematics and the force distribution, for the 1 kHz tick.

These compute exactly what :mod:`motionbridge.platform.kinematics` and
:mod:`motionbridge.platform.forces` compute with readable numpy code; the numpy versions are the
reference, and ``tests/test_kernels.py`` checks the two against each other at random poses. The
kernels work on flat float64 arrays (no Python objects) so that a tick costs microseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

G0 = 9.80665


@njit(cache=True)
def euler_R(phi, theta, psi, R):
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R[0, 0] = ct * cp
    R[0, 1] = sf * st * cp - cf * sp
    R[0, 2] = cf * st * cp + sf * sp
    R[1, 0] = ct * sp
    R[1, 1] = sf * st * sp + cf * cp
    R[1, 2] = cf * st * sp - sf * cp
    R[2, 0] = -st
    R[2, 1] = sf * ct
    R[2, 2] = cf * ct


@njit(cache=True)
def omega_derivs(b, b1, b2, b3, w, w1, w2):
    """omega_B, omega_B', omega_B'' from Euler angles and three derivatives (see conventions)."""
    th, ps = b[1], b[2]
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(ps), math.sin(ps)
    dt, dp = b1[1], b1[2]
    ddt, ddp = b2[1], b2[2]
    W = np.empty((3, 3))
    W[0, 0] = cp * ct; W[0, 1] = -sp; W[0, 2] = 0.0
    W[1, 0] = sp * ct; W[1, 1] = cp; W[1, 2] = 0.0
    W[2, 0] = -st; W[2, 1] = 0.0; W[2, 2] = 1.0
    W1 = np.zeros((3, 3))
    W1[0, 0] = -sp * ct * dp - cp * st * dt; W1[0, 1] = -cp * dp
    W1[1, 0] = cp * ct * dp - sp * st * dt; W1[1, 1] = -sp * dp
    W1[2, 0] = -ct * dt
    W2 = np.zeros((3, 3))
    W2[0, 0] = (-cp * ct * dp * dp + sp * st * dt * dp - sp * ct * ddp
                + sp * st * dp * dt - cp * ct * dt * dt - cp * st * ddt)
    W2[1, 0] = (-sp * ct * dp * dp - cp * st * dt * dp + cp * ct * ddp
                - cp * st * dp * dt - sp * ct * dt * dt - sp * st * ddt)
    W2[2, 0] = st * dt * dt - ct * ddt
    W2[0, 1] = sp * dp * dp - cp * ddp
    W2[1, 1] = -cp * dp * dp - sp * ddp
    for i in range(3):
        a = 0.0
        c = 0.0
        e = 0.0
        for j in range(3):
            a += W[i, j] * b1[j]
            c += W1[i, j] * b1[j] + W[i, j] * b2[j]
            e += W2[i, j] * b1[j] + 2.0 * W1[i, j] * b2[j] + W[i, j] * b3[j]
        w[i] = a
        w1[i] = c
        w2[i] = e


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def references(joints_base, joints_top, x, v1, v2, v3, out):
    """Lengths and three derivatives of n legs (rows of the joint arrays) -> out (4, n)."""
    R = np.empty((3, 3))
    euler_R(x[3], x[4], x[5], R)
    w = np.empty(3); w1 = np.empty(3); w2 = np.empty(3)
    omega_derivs(x[3:], v1[3:], v2[3:], v3[3:], w, w1, w2)
    r = np.empty(3); r1 = np.empty(3); r2 = np.empty(3); r3 = np.empty(3)
    t1 = np.empty(3); t2 = np.empty(3); t3 = np.empty(3)
    l = np.empty(3); l1 = np.empty(3); l2 = np.empty(3); l3 = np.empty(3)
    n = joints_base.shape[0]
    for i in range(n):
        for k in range(3):
            r[k] = R[k, 0] * joints_top[i, 0] + R[k, 1] * joints_top[i, 1] + R[k, 2] * joints_top[i, 2]
        _cross(w, r, r1)
        _cross(w1, r, t1); _cross(w, r1, t2)
        for k in range(3):
            r2[k] = t1[k] + t2[k]
        _cross(w2, r, t1); _cross(w1, r1, t2); _cross(w, r2, t3)
        for k in range(3):
            r3[k] = t1[k] + 2.0 * t2[k] + t3[k]
            l[k] = x[k] + r[k] - joints_base[i, k]
            l1[k] = v1[k] + r1[k]
            l2[k] = v2[k] + r2[k]
            l3[k] = v3[k] + r3[k]
        ll = l[0] * l[0] + l[1] * l[1] + l[2] * l[2]
        q = math.sqrt(ll)
        q1 = (l[0] * l1[0] + l[1] * l1[1] + l[2] * l1[2]) / q
        q2 = (l1[0] * l1[0] + l1[1] * l1[1] + l1[2] * l1[2] + l[0] * l2[0] + l[1] * l2[1] + l[2] * l2[2] - q1 * q1) / q
        q3 = (3.0 * (l1[0] * l2[0] + l1[1] * l2[1] + l1[2] * l2[2])
              + l[0] * l3[0] + l[1] * l3[1] + l[2] * l3[2] - 3.0 * q1 * q2) / q
        out[0, i] = q
        out[1, i] = q1
        out[2, i] = q2
        out[3, i] = q3


@njit(cache=True)
def force_distribution(base, top, midb, midt, mass, cg_C, I_O_C, xm, v1, v2, cond_max, out):
    """Eq 70 at pose xm with reference x', x'' -> out (7,); returns cond(Q) (inf if too large)."""
    R = np.empty((3, 3))
    euler_R(xm[3], xm[4], xm[5], R)
    # angular velocity and acceleration (base frame) from Euler rates
    w = np.empty(3); w1 = np.empty(3); w2 = np.empty(3)
    z3 = np.zeros(3)
    omega_derivs(xm[3:], v1[3:], v2[3:], z3, w, w1, w2)
    r = np.empty(3)
    for k in range(3):
        r[k] = R[k, 0] * cg_C[0] + R[k, 1] * cg_C[1] + R[k, 2] * cg_C[2]
    I_O = R @ I_O_C @ R.T
    # wrench = M_w a + b - W_g
    a_lin = v2[:3]
    t1 = np.empty(3); t2 = np.empty(3)
    _cross(w1, r, t1)
    _cross(w, r, t2)
    t3 = np.empty(3)
    _cross(w, t2, t3)
    wrench = np.empty(7)
    for k in range(3):
        wrench[k] = mass * (a_lin[k] + t1[k] + t3[k])
    wrench[2] -= mass * G0
    Iw = I_O @ w
    Iw1 = I_O @ w1
    _cross(w, Iw, t1)
    _cross(r, a_lin, t2)
    g = np.zeros(3)
    g[2] = mass * G0
    _cross(r, g, t3)
    for k in range(3):
        wrench[3 + k] = Iw1[k] + t1[k] + mass * t2[k] - t3[k]
    wrench[6] = 0.0
    # Q matrix
    Q = np.zeros((7, 7))
    rm = R @ midt
    lm = np.empty(3)
    for k in range(3):
        lm[k] = xm[k] + rm[k] - midb[k]
    nl = math.sqrt(lm[0] ** 2 + lm[1] ** 2 + lm[2] ** 2)
    nm = lm / nl
    ri = np.empty(3); li = np.empty(3); ni = np.empty(3); rn = np.empty(3)
    for i in range(6):
        for k in range(3):
            ri[k] = R[k, 0] * top[i, 0] + R[k, 1] * top[i, 1] + R[k, 2] * top[i, 2]
            li[k] = xm[k] + ri[k] - base[i, k]
        q = math.sqrt(li[0] ** 2 + li[1] ** 2 + li[2] ** 2)
        for k in range(3):
            ni[k] = li[k] / q
        _cross(ri, ni, rn)
        for k in range(3):
            Q[k, i] = ni[k]
            Q[3 + k, i] = rn[k]
        Q[6, i] = ni[0] * nm[0] + ni[1] * nm[1] + ni[2] * nm[2]
    _cross(rm, nm, rn)
    for k in range(3):
        Q[k, 6] = nm[k]
        Q[3 + k, 6] = rn[k]
    cond = np.linalg.cond(Q)
    if not (cond <= cond_max):
        return np.inf
    tau = np.linalg.solve(Q, wrench)
    for k in range(7):
        out[k] = tau[k]
    return cond


@njit(cache=True)
def all_finite(a):
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def forces_with_rate(base, top, midb, midt, mass, cg_C, I_O_C, xm, x, v1, v2, v3, h, cond_max, out7, rate7, tmp):
    """Forces at (xm; x', x'') into out7 and their rates along the reference into rate7
    (central difference over +-h of the reference's Taylor expansion, xm advanced at x').
    Returns cond(Q), inf if any of the three Q matrices was too ill-conditioned."""
    cond = force_distribution(base, top, midb, midt, mass, cg_C, I_O_C, xm, v1, v2, cond_max, out7)
    if not (cond <= cond_max):
        return np.inf
    xm_s = np.empty(6); a1 = np.empty(6); a2 = np.empty(6)
    for j in range(2):
        s = h if j == 0 else -h
        for k in range(6):
            xm_s[k] = xm[k] + s * v1[k]
            a1[k] = v1[k] + s * v2[k] + 0.5 * s * s * v3[k]
            a2[k] = v2[k] + s * v3[k]
        c = force_distribution(base, top, midb, midt, mass, cg_C, I_O_C, xm_s, a1, a2, cond_max, tmp)
        if not (c <= cond_max):
            return np.inf
        for k in range(7):
            if j == 0:
                rate7[k] = tmp[k]
            else:
                rate7[k] = (rate7[k] - tmp[k]) / (2.0 * h)
    return cond


@njit(cache=True)
def jacobian_x(base, top, x, J, q):
    """J_x (Euler rates) and the leg lengths q at pose x."""
    R = np.empty((3, 3))
    euler_R(x[3], x[4], x[5], R)
    th, ps = x[4], x[5]
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(ps), math.sin(ps)
    W = np.empty((3, 3))
    W[0, 0] = cp * ct; W[0, 1] = -sp; W[0, 2] = 0.0
    W[1, 0] = sp * ct; W[1, 1] = cp; W[1, 2] = 0.0
    W[2, 0] = -st; W[2, 1] = 0.0; W[2, 2] = 1.0
    r = np.empty(3); l = np.empty(3); n = np.empty(3); rn = np.empty(3)
    for i in range(6):
        for k in range(3):
            r[k] = R[k, 0] * top[i, 0] + R[k, 1] * top[i, 1] + R[k, 2] * top[i, 2]
            l[k] = x[k] + r[k] - base[i, k]
        qi = math.sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2])
        q[i] = qi
        for k in range(3):
            n[k] = l[k] / qi
        _cross(r, n, rn)
        for k in range(3):
            J[i, k] = n[k]
            J[i, 3 + k] = rn[0] * W[0, k] + rn[1] * W[1, k] + rn[2] * W[2, k]


@njit(cache=True)
def forward_kinematics(base, top, q_meas, x0, tol, max_iter, cond_max, pitch_max, x_out):
    """Newton-Raphson of eq 5. Returns (status, iterations, residual, cond);
    status 0 = converged, 1 = singular, 2 = no convergence, 3 = diverged."""
    x = x0.copy()
    J = np.empty((6, 6))
    q = np.empty(6)
    err = np.empty(6)
    res = np.inf
    for k in range(max_iter + 1):
        jacobian_x(base, top, x, J, q)
        res = 0.0
        for i in range(6):
            err[i] = q[i] - q_meas[i]
            if abs(err[i]) > res:
                res = abs(err[i])
        if res < tol:
            cond = np.linalg.cond(J)
            if not (cond <= cond_max):
                return 1, k, res, cond
            for i in range(6):
                x_out[i] = x[i]
            return 0, k, res, cond
        if k == max_iter:
            break
        cond = np.linalg.cond(J)
        if not (cond <= cond_max):
            return 1, k, res, cond
        dx = np.linalg.solve(J, err)
        for i in range(6):
            x[i] -= dx[i]
        if not all_finite(x) or abs(x[4]) > pitch_max:
            return 3, k + 1, res, cond
    return 2, max_iter, res, np.nan
