"""Compiled (numba) hot paths of the kinematics, the force distribution and the servo tick.

These compute what :mod:`motionbridge.platform.kinematics`, :mod:`motionbridge.platform.forces` and
:meth:`motionbridge.platform.control.Controller.step_reference` compute with readable numpy code; the
numpy versions are the reference, and ``tests/test_kernels.py`` checks the two against each other at
random poses (to ~1e-12 relative). The kernels work on float64 arrays and caller-owned scratch (no Python
objects and, in :func:`servo_tick`, no heap allocation) so that a whole
servo tick costs a few microseconds: :func:`servo_tick` is forward kinematics + cylinder references + force distribution
with rates + control in ONE call.

Linear algebra. The 6x6 (forward kinematics' J_x) and 7x7 (eq 69's Q) systems are solved by
Gaussian elimination with partial pivoting (:func:`lu_factor`, :func:`lu_solve`: the algorithm of
LAPACK's getrf/getrs that ``np.linalg.solve`` calls, results equal to rounding). The references
reject a matrix whose 2-norm condition number exceeds ``cond_max``; computing cond_2 needs an SVD,
which costs more than everything else in the tick. :func:`factor_guarded` therefore bounds it from
above and computes it only where the bound does not decide:

* with the Frobenius norms (||A||_2 <= ||A||_F <= sqrt(n) ||A||_2),
  cond_2(A) <= kappa_F = ||A||_F ||A^-1||_F <= n cond_2(A), A^-1 from the factors (n solves);
* for a matrix A near one, A0, whose ||A0^-1||_2 <= beta0 is known (the next Newton iterate's J_x,
  the difference quotient's Q at +-h), the perturbation lemma: with E = A - A0 and
  beta0 ||E||_F < 1/2, ||A^-1||_2 <= beta0 / (1 - beta0 ||E||_F), so
  cond_2(A) <= ||A||_F beta0 / (1 - beta0 ||E||_F) without forming A^-1.

A bound <= cond_max certifies acceptance (the platform's J_x and Q have kappa_F < 15 across the
workspace against cond_max = 1e4); otherwise the exact cond_2 decides (:func:`cond2`, one-sided Jacobi,
without allocation; the reference uses ``np.linalg.cond``: the two within 8 n eps cond_2^2 of each other,
tested, about 1e-12 relative at 1e4; within that band of cond_max the kernel leaves the decision to the
reference). The accept/reject decision is therefore the reference's; the condition number REPORTED on
acceptance is the bound (>= cond_2, about 2 times it here), on rejection cond_2 itself.

Compiled with explicit signatures and ``cache=True``: loaded from numba's on-disk cache at import
(compiled once per machine, then ~a second), and input arrays are typed read-only with any layout, so
every float64 array matches the one compiled version; arguments of any other type (lists, integer
arrays) raise TypeError instead of compiling a new specialisation in the middle of a run, and
the Python wrappers (:mod:`motionbridge.platform.tick`, :mod:`motionbridge.platform.servo`) convert
and retry.
"""

from __future__ import annotations

import math

import numpy as np
from numba import boolean, float64, int64, njit, types

from motionbridge._jit import NO_NRT

from motionbridge.platform._control_kernel import N_WK as _N_WK_CONTROL, control_tick_wk

G0 = 9.80665

# ---- layouts (module constants: numba folds them)
# lim (5, 7): per-cylinder limits
# retracted length; stroke lo/hi (the margins); length lo/hi (forward kinematics, 1 mm slack)
L_RETR, L_SLO, L_SHI, L_QMIN, L_QMAX = range(5)
N_LIM = 5
# sc: scalars
S_MASS, S_COND, S_H, S_FKTOL, S_FKITER, S_FKCOND, S_PITCH = range(7)
N_SC = 7
# scratch: float (N_WK,) and int (N_IWK,)
N_WK = 264
N_IWK = 8
N_WM = 6  # matrix scratch (N_WM, 7, 7) of the fused tick: views wm[i] cost nothing, a reshape of wk ~25 ns
N_WK_TICK = N_WK + 49 * N_WM + 42  # servo_tick's scratch: wk, the matrices, the control tick's
# servo_tick's parameters in one (N_PAR, 7, PAR_W) array (one argument instead of nine: a numba call
# costs ~60 ns per array argument); the views par[i, :rows, :cols] cost nothing. Built by pack_params.
PAR_BASE, PAR_TOP, PAR_CG, PAR_IO, PAR_LIM, PAR_SC, PAR_P, PAR_M, PAR_G = range(9)
N_PAR = 9
PAR_W = 16
# servo_tick's outputs (one fresh set per tick; the Python side hands out their rows):
# out7 (N_R7, 7): rows
R7_U, R7_LEN, R7_LEN_D1, R7_LEN_D2, R7_LEN_D3, R7_STROKE, R7_F, R7_FD1, R7_FMEAS, R7_TARGET, R7_PERR, R7_SHAT, \
    R7_VHAT = range(13)
N_R7 = 13  # valve commands; lengths and 3 derivatives (eqs 55-57); stroke references; forces (eq 70) and
#            rates; measured forces (eq 43); F*/F_ref; s - s_d; next observer state s_hat, v_hat
# out6 (N_R6, 6): rows
R6_POSE, R6_POSE_OUT, R6_FR, R6_THETA, R6_SCALARS = range(5)
N_R6 = 5  # the servo's pose estimate after the tick (fk result, or the previous one); a copy of it for
#           the output; F_R estimates; next theta; scalars (below)
C_INTEG, C_FK_STATUS, C_FK_IT, C_FK_RES, C_FK_COND, C_F_COND = range(6)  # columns of the scalars row;
#           fk status: 0 ok, 1 singular, 2 no convergence, 3 diverged, 4 a length out of range
# flags (2, 7) bool: within_strokes, saturated
# servo_tick's return codes
SERVO_OK = 0
SERVO_SLOW = 1  # an input the kernel does not handle (bad size, non-finite, pitch, an ill-conditioned Q):
#                 the caller runs the readable path, which raises or decides as the reference does

# signatures: inputs are read-only arrays of any layout (a writable, strided or read-only float64 array
# matches without a new compilation); outputs and scratch are writable C-contiguous arrays
_r = types.Array(float64, 1, "A", readonly=True)
_r2 = types.Array(float64, 2, "A", readonly=True)
_v = float64[::1]
_m = float64[:, ::1]
_vb = boolean[::1]
_vi = int64[::1]


# ====================================================================== small helpers
@njit(cache=True, **NO_NRT)
def euler_R(phi, theta, psi, R):
    """R_BC = Rz(psi) Ry(theta) Rx(phi) (conventions, eq 4) into R (3, 3)."""
    _euler_R_cs(math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi), R)


@njit(cache=True, **NO_NRT)
def _euler_R_cs(cf, sf, ct, st, cp, sp, R):
    """:func:`euler_R` from the cosines and sines of (phi, theta, psi) (shared with
    :func:`_omega_derivs_cs` and the Jacobian, which need those of theta and psi too)."""
    R[0, 0] = ct * cp
    R[0, 1] = sf * st * cp - cf * sp
    R[0, 2] = cf * st * cp + sf * sp
    R[1, 0] = ct * sp
    R[1, 1] = sf * st * sp + cf * cp
    R[1, 2] = cf * st * sp - sf * cp
    R[2, 0] = -st
    R[2, 1] = sf * ct
    R[2, 2] = cf * ct


@njit(cache=True, **NO_NRT)
def omega_derivs(theta, psi, b1_0, b1_1, b1_2, b2_0, b2_1, b2_2, b3_0, b3_1, b3_2):
    """omega_B, omega_B', omega_B'' (9 numbers) from (theta, psi) and the Euler angles' first three
    derivatives: w = W b', w' = W' b' + W b'', w'' = W'' b' + 2 W' b'' + W b''' (conventions'
    ``omega_base_derivatives``; W = W_base, its rows [cp ct, -sp, 0], [sp ct, cp, 0], [-st, 0, 1])."""
    return _omega_derivs_cs(math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi), b1_0, b1_1, b1_2,
                            b2_0, b2_1, b2_2, b3_0, b3_1, b3_2)


@njit(cache=True, **NO_NRT)
def _omega_derivs_cs(ct, st, cp, sp, b1_0, b1_1, b1_2, b2_0, b2_1, b2_2, b3_0, b3_1, b3_2):
    """:func:`omega_derivs` from cos/sin of theta and psi."""
    dt, dp = b1_1, b1_2
    ddt, ddp = b2_1, b2_2
    # W
    w00, w01 = cp * ct, -sp
    w10, w11 = sp * ct, cp
    w20 = -st
    # W'
    d00 = -sp * ct * dp - cp * st * dt
    d01 = -cp * dp
    d10 = cp * ct * dp - sp * st * dt
    d11 = -sp * dp
    d20 = -ct * dt
    # W''
    e00 = (-cp * ct * dp * dp + sp * st * dt * dp - sp * ct * ddp
           + sp * st * dp * dt - cp * ct * dt * dt - cp * st * ddt)
    e10 = (-sp * ct * dp * dp - cp * st * dt * dp + cp * ct * ddp
           - cp * st * dp * dt - sp * ct * dt * dt - sp * st * ddt)
    e20 = st * dt * dt - ct * ddt
    e01 = sp * dp * dp - cp * ddp
    e11 = -cp * dp * dp - sp * ddp
    w_0 = w00 * b1_0 + w01 * b1_1
    w_1 = w10 * b1_0 + w11 * b1_1
    w_2 = w20 * b1_0 + b1_2
    wd_0 = d00 * b1_0 + d01 * b1_1 + w00 * b2_0 + w01 * b2_1
    wd_1 = d10 * b1_0 + d11 * b1_1 + w10 * b2_0 + w11 * b2_1
    wd_2 = d20 * b1_0 + w20 * b2_0 + b2_2
    wdd_0 = e00 * b1_0 + e01 * b1_1 + 2.0 * (d00 * b2_0 + d01 * b2_1) + w00 * b3_0 + w01 * b3_1
    wdd_1 = e10 * b1_0 + e11 * b1_1 + 2.0 * (d10 * b2_0 + d11 * b2_1) + w10 * b3_0 + w11 * b3_1
    wdd_2 = e20 * b1_0 + 2.0 * d20 * b2_0 + w20 * b3_0 + b3_2
    return w_0, w_1, w_2, wd_0, wd_1, wd_2, wdd_0, wdd_1, wdd_2


@njit(cache=True, **NO_NRT)
def all_finite(a):
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


# ====================================================================== small dense solves
@njit(cache=True, **NO_NRT)
def lu_factor(A, n, piv):
    """In-place LU factorisation with partial pivoting (row interchanges, first largest |pivot|, as
    LAPACK getrf): P A = L U, L unit lower (below the diagonal), U upper. False if a pivot column
    is zero or non-finite (singular or NaN)."""
    for k in range(n):
        p = k
        amax = abs(A[k, k])
        for i in range(k + 1, n):
            a = abs(A[i, k])
            if a > amax:
                amax = a
                p = i
        if not (amax > 0.0) or not math.isfinite(amax):
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                t = A[k, j]
                A[k, j] = A[p, j]
                A[p, j] = t
        d = 1.0 / A[k, k]
        for i in range(k + 1, n):
            li = A[i, k] * d
            A[i, k] = li
            if li != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= li * A[k, j]
    return True


@njit(cache=True, **NO_NRT)
def lu_solve(LU, n, piv, b):
    """Solve A x = b in place (b becomes x) with the factors of :func:`lu_factor`."""
    for k in range(n):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]


# factor_guarded: |cond2 - cond_max| within this fraction of cond_max (or within 16 n eps cond_max, cond2's
# and LAPACK's rounding apart grows with the condition: ~1e-12 at 1e4, ~1e-8 at 1e8) is left to np.linalg.cond
_COND_BAND = 1e-9
_COND_BAND_EPS = 16.0 * float(np.finfo(np.float64).eps)


@njit(cache=True, **NO_NRT)
def cond2(A, n, U):
    """cond_2 of the n x n ``A`` (= ``np.linalg.cond(A)``: the largest singular value over the smallest;
    inf if singular or not finite) by one-sided Jacobi (Hestenes) on the scratch ``U`` (n, n): plane
    rotations of column pairs until every pair is orthogonal to working precision; the singular values
    are then the column norms. No allocation (LAPACK's SVD behind ``np.linalg.cond`` allocates), so the
    fused tick compiles without numba's runtime (motionbridge._jit). Tested against np.linalg.cond."""
    for i in range(n):
        for j in range(n):
            a = A[i, j]
            if not math.isfinite(a):
                return np.inf
            U[i, j] = a
    for _sweep in range(80):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(n):
                    up = U[i, p]
                    uq = U[i, q]
                    alpha += up * up
                    beta += uq * uq
                    gamma += up * uq
                if gamma == 0.0 or abs(gamma) <= 1e-15 * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for i in range(n):
                    up = U[i, p]
                    uq = U[i, q]
                    U[i, p] = c * up - s * uq
                    U[i, q] = s * up + c * uq
        if not rotated:
            break
    smax = 0.0
    smin = np.inf
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += U[i, j] * U[i, j]
        sv = math.sqrt(acc)
        smax = max(smax, sv)
        smin = min(smin, sv)
    if smin == 0.0:
        return np.inf
    return smax / smin


@njit(cache=True, **NO_NRT)
def factor_guarded(A, LU, piv, X, cond_max, A0, beta0, near):
    """Factor the square A (n = A.shape[0]) into LU/piv and judge its condition (module docstring);
    X (n, n) is scratch.
    Returns (cond, beta): cond as the guard sees it (accept iff cond <= cond_max; inf when A is
    singular or not finite; NaN when cond_2 is within the band of cond_max (``_COND_BAND`` relative, wider
    for a large cond_max: cond2's rounding) where cond2 cannot decide as LAPACK would: undecided, the caller
    defers to the reference) and beta, an upper bound of ||A^-1||_2 for later ``near`` calls.

    ``near``: A0 is a nearby matrix with ||A0^-1||_2 <= beta0 (the same matrix one Newton step or one
    difference step away). With E = A - A0 and beta0 ||E||_F < 1/2 the perturbation lemma gives
    ||A^-1||_2 <= beta = beta0 / (1 - beta0 ||E||_F), so cond_2(A) <= ||A||_F beta certifies
    acceptance without forming A^-1. Otherwise beta = ||A^-1||_F from n solves and the bound
    ||A||_F ||A^-1||_F; only if that does not certify either, the exact cond_2 (:func:`cond2`) decides."""
    n = A.shape[0]
    fa = 0.0
    fe = 0.0
    for i in range(n):
        for j in range(n):
            a = A[i, j]
            LU[i, j] = a
            fa += a * a
            if near:
                d = a - A0[i, j]
                fe += d * d
    if not math.isfinite(fa):
        return np.inf, np.inf
    if not lu_factor(LU, n, piv):
        return np.inf, np.inf
    limit = cond_max * (1.0 - 1e-12)
    if near:
        t = beta0 * math.sqrt(fe)
        if t < 0.5:
            beta = beta0 / (1.0 - t)
            bound = math.sqrt(fa) * beta
            if bound <= limit:
                return bound, beta
    # ||A^-1||_F: X = A^-1 from P, then L and U row by row (the inner loops run along rows)
    for i in range(n):
        for j in range(n):
            X[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        p = piv[k]
        if p != k:
            for j in range(n):
                t = X[k, j]
                X[k, j] = X[p, j]
                X[p, j] = t
    for i in range(n):
        for k in range(i):
            lik = LU[i, k]
            for j in range(n):
                X[i, j] -= lik * X[k, j]
    fi = 0.0
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            uik = LU[i, k]
            for j in range(n):
                X[i, j] -= uik * X[k, j]
        d = 1.0 / LU[i, i]
        for j in range(n):
            X[i, j] *= d
            fi += X[i, j] * X[i, j]
    beta = math.sqrt(fi)
    bound = math.sqrt(fa) * beta
    if bound <= limit:
        return bound, beta
    # rare: near or past the limit the exact value decides, as the reference; within cond2's rounding of
    # the limit (about n eps cond_2 apart from LAPACK's SVD) it cannot decide as the reference would: NaN,
    # "undecided", and the callers hand the case to the readable path (np.linalg.cond)
    c2 = cond2(A, n, X)
    if abs(c2 - cond_max) <= max(_COND_BAND, _COND_BAND_EPS * n * cond_max) * cond_max:
        return np.nan, beta
    return c2, beta


# ====================================================================== references (eqs 55-57)
@njit(cache=True, **NO_NRT)
def _references(base, top, x, v1, v2, v3, out, R):
    """Lengths and three derivatives of n legs (rows of the joint arrays) -> out (4, n); R scratch."""
    ct, st, cp, sp = math.cos(x[4]), math.sin(x[4]), math.cos(x[5]), math.sin(x[5])
    _euler_R_cs(math.cos(x[3]), math.sin(x[3]), ct, st, cp, sp, R)
    w0, w1, w2, a0, a1, a2, j0, j1, j2 = _omega_derivs_cs(ct, st, cp, sp, v1[3], v1[4], v1[5], v2[3], v2[4], v2[5],
                                                          v3[3], v3[4], v3[5])
    for i in range(base.shape[0]):
        c0, c1, c2 = top[i, 0], top[i, 1], top[i, 2]
        r0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
        r1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
        r2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
        # r' = w x r
        p0 = w1 * r2 - w2 * r1
        p1 = w2 * r0 - w0 * r2
        p2 = w0 * r1 - w1 * r0
        # r'' = w' x r + w x r'
        s0 = a1 * r2 - a2 * r1 + w1 * p2 - w2 * p1
        s1 = a2 * r0 - a0 * r2 + w2 * p0 - w0 * p2
        s2 = a0 * r1 - a1 * r0 + w0 * p1 - w1 * p0
        # r''' = w'' x r + 2 w' x r' + w x r''
        t0 = j1 * r2 - j2 * r1 + 2.0 * (a1 * p2 - a2 * p1) + w1 * s2 - w2 * s1
        t1 = j2 * r0 - j0 * r2 + 2.0 * (a2 * p0 - a0 * p2) + w2 * s0 - w0 * s2
        t2 = j0 * r1 - j1 * r0 + 2.0 * (a0 * p1 - a1 * p0) + w0 * s1 - w1 * s0
        l0 = x[0] + r0 - base[i, 0]
        l1 = x[1] + r1 - base[i, 1]
        l2 = x[2] + r2 - base[i, 2]
        m0, m1, m2 = v1[0] + p0, v1[1] + p1, v1[2] + p2
        n0, n1, n2 = v2[0] + s0, v2[1] + s1, v2[2] + s2
        o0, o1, o2 = v3[0] + t0, v3[1] + t1, v3[2] + t2
        q = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        q1 = (l0 * m0 + l1 * m1 + l2 * m2) / q
        q2 = (m0 * m0 + m1 * m1 + m2 * m2 + l0 * n0 + l1 * n1 + l2 * n2 - q1 * q1) / q
        q3 = (3.0 * (m0 * n0 + m1 * n1 + m2 * n2) + l0 * o0 + l1 * o1 + l2 * o2 - 3.0 * q1 * q2) / q
        out[0, i] = q
        out[1, i] = q1
        out[2, i] = q2
        out[3, i] = q3


@njit(cache=True, **NO_NRT)
def _strokes(out, lim, stroke, within):
    for i in range(7):
        s = out[0, i] - lim[L_RETR, i]
        stroke[i] = s
        within[i] = (s >= lim[L_SLO, i]) and (s <= lim[L_SHI, i])


@njit(cache=True, **NO_NRT)
def _pose_ok(x, pitch_max):
    return x.shape[0] == 6 and all_finite(x) and abs(x[4]) <= pitch_max


@njit(cache=True, **NO_NRT)
def _vec6_ok(v):
    return v.shape[0] == 6 and all_finite(v)


@njit(int64(_r2, _r2, _r, _r, _r, _r, _r2, _r, _m, _v, _vb, _v), cache=True, **NO_NRT)
def references_checked(base7, top7, x, v1, v2, v3, lim, sc, out, stroke, within, wk):
    """Eqs 55-57 for the seven cylinders into out (4, 7), stroke and within. Returns 0, or 1 if an
    input is not 6 finite numbers or the pitch is beyond the limit (nothing is computed then)."""
    if not (_pose_ok(x, sc[S_PITCH]) and _vec6_ok(v1) and _vec6_ok(v2) and _vec6_ok(v3)):
        return 1
    R = wk[0:9].reshape((3, 3))
    _references(base7, top7, x, v1, v2, v3, out, R)
    _strokes(out, lim, stroke, within)
    return 0


# ====================================================================== force distribution (eqs 64-70)
@njit(cache=True, **NO_NRT)
def q_and_rhs(base7, top7, mass, cg_C, I_O_C, xm, v1, v2, Q, rhs, R, IO):
    """Q(xm) of eq 69 (twist form) into Q (7, 7) and [M_w a + b - W_g; 0] into rhs (7,) for the
    reference's x', x'' at the measured pose (as :func:`forces.q_matrix` and
    :func:`dynamics.required_wrench`); R, IO (3, 3) scratch."""
    ct, st, cp, sp = math.cos(xm[4]), math.sin(xm[4]), math.cos(xm[5]), math.sin(xm[5])
    _euler_R_cs(math.cos(xm[3]), math.sin(xm[3]), ct, st, cp, sp, R)
    w0, w1, w2, a0, a1, a2, _, _, _ = _omega_derivs_cs(ct, st, cp, sp, v1[3], v1[4], v1[5], v2[3], v2[4], v2[5],
                                                       0.0, 0.0, 0.0)
    c0, c1, c2 = cg_C[0], cg_C[1], cg_C[2]
    r0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
    r1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
    r2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
    # I_O = R I_O^C R^T
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R[i, k] * (I_O_C[k, 0] * R[j, 0] + I_O_C[k, 1] * R[j, 1] + I_O_C[k, 2] * R[j, 2])
            IO[i, j] = s
    la0, la1, la2 = v2[0], v2[1], v2[2]
    # force: m (p'' + w' x r + w x (w x r)) - m g
    u0 = w1 * r2 - w2 * r1
    u1 = w2 * r0 - w0 * r2
    u2 = w0 * r1 - w1 * r0
    rhs[0] = mass * (la0 + (a1 * r2 - a2 * r1) + (w1 * u2 - w2 * u1))
    rhs[1] = mass * (la1 + (a2 * r0 - a0 * r2) + (w2 * u0 - w0 * u2))
    rhs[2] = mass * (la2 + (a0 * r1 - a1 * r0) + (w0 * u1 - w1 * u0)) - mass * G0
    # moment about O: I_O w' + w x I_O w + m r x p'' - r x m g
    i0 = IO[0, 0] * w0 + IO[0, 1] * w1 + IO[0, 2] * w2
    i1 = IO[1, 0] * w0 + IO[1, 1] * w1 + IO[1, 2] * w2
    i2 = IO[2, 0] * w0 + IO[2, 1] * w1 + IO[2, 2] * w2
    mg = mass * G0
    rhs[3] = (IO[0, 0] * a0 + IO[0, 1] * a1 + IO[0, 2] * a2 + (w1 * i2 - w2 * i1)
              + mass * (r1 * la2 - r2 * la1) - r1 * mg)
    rhs[4] = (IO[1, 0] * a0 + IO[1, 1] * a1 + IO[1, 2] * a2 + (w2 * i0 - w0 * i2)
              + mass * (r2 * la0 - r0 * la2) + r0 * mg)
    rhs[5] = (IO[2, 0] * a0 + IO[2, 1] * a1 + IO[2, 2] * a2 + (w0 * i1 - w1 * i0)
              + mass * (r0 * la1 - r1 * la0))
    rhs[6] = 0.0
    # Q: columns [n_i; r_i x n_i], the middle one [n_m; r_m x n_m]; last row n_i . n_m
    c0, c1, c2 = top7[6, 0], top7[6, 1], top7[6, 2]
    rm0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
    rm1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
    rm2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
    l0 = xm[0] + rm0 - base7[6, 0]
    l1 = xm[1] + rm1 - base7[6, 1]
    l2 = xm[2] + rm2 - base7[6, 2]
    nl = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
    nm0, nm1, nm2 = l0 / nl, l1 / nl, l2 / nl
    for i in range(6):
        c0, c1, c2 = top7[i, 0], top7[i, 1], top7[i, 2]
        ri0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
        ri1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
        ri2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
        l0 = xm[0] + ri0 - base7[i, 0]
        l1 = xm[1] + ri1 - base7[i, 1]
        l2 = xm[2] + ri2 - base7[i, 2]
        q = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        n0, n1, n2 = l0 / q, l1 / q, l2 / q
        Q[0, i] = n0
        Q[1, i] = n1
        Q[2, i] = n2
        Q[3, i] = ri1 * n2 - ri2 * n1
        Q[4, i] = ri2 * n0 - ri0 * n2
        Q[5, i] = ri0 * n1 - ri1 * n0
        Q[6, i] = n0 * nm0 + n1 * nm1 + n2 * nm2
    Q[0, 6] = nm0
    Q[1, 6] = nm1
    Q[2, 6] = nm2
    Q[3, 6] = rm1 * nm2 - rm2 * nm1
    Q[4, 6] = rm2 * nm0 - rm0 * nm2
    Q[5, 6] = rm0 * nm1 - rm1 * nm0
    Q[6, 6] = 0.0


@njit(cache=True, **NO_NRT)
def _distribution(base7, top7, mass, cg_C, I_O_C, xm, v1, v2, cond_max, out, wk, wm, piv, near, beta0):
    """Eq 70 at pose xm for the reference's x', x'' -> out (7,). Returns (cond, beta) of Q as
    :func:`factor_guarded` (cond > cond_max: rejected, out untouched). ``near`` judges Q against
    the one kept in wm[5] by an earlier call with ``near`` False. Scratch: wk[116:123] and the
    matrices wm (N_WM, 7, 7) (Q, LU, R, I_O, X, Q0: views, no reshape)."""
    Q = wm[0]
    LU = wm[1]
    R = wm[2, :3, :3]
    IO = wm[3, :3, :3]
    rhs = wk[116:123]
    X = wm[4]
    Q0 = wm[5]
    q_and_rhs(base7, top7, mass, cg_C, I_O_C, xm, v1, v2, Q, rhs, R, IO)
    cond, beta = factor_guarded(Q, LU, piv, X, cond_max, Q0, beta0, near)
    if not (cond <= cond_max):
        return cond, beta
    if not near:
        for i in range(7):
            for j in range(7):
                Q0[i, j] = Q[i, j]
    lu_solve(LU, 7, piv, rhs)
    for k in range(7):
        out[k] = rhs[k]
    return cond, beta


@njit(cache=True, **NO_NRT)
def _forces_with_rate(base7, top7, mass, cg_C, I_O_C, xm, v1, v2, v3, h, cond_max, out7, rate7, wk, wm, piv):
    """Forces at (xm; x', x'') into out7 and their rates into rate7 as :func:`forces.force_reference`:
    a central difference over +-h of the distribution on the reference's Taylor expansion (x', x''
    advanced with x'', x'''), the measured pose advanced at x'. Returns cond(Q) at xm, or inf if any of
    the three Q was rejected (out7/rate7 then undefined: the caller takes the guarded numpy path)."""
    cond, beta = _distribution(base7, top7, mass, cg_C, I_O_C, xm, v1, v2, cond_max, out7, wk, wm, piv, False, 0.0)
    if not (cond <= cond_max):
        return np.inf
    xm_s = wk[130:136]
    a1 = wk[136:142]
    a2 = wk[142:148]
    tmp = wk[148:155]
    for j in range(2):
        s = h if j == 0 else -h
        for k in range(6):
            xm_s[k] = xm[k] + s * v1[k]
            a1[k] = v1[k] + s * v2[k] + 0.5 * s * s * v3[k]
            a2[k] = v2[k] + s * v3[k]
        c, _ = _distribution(base7, top7, mass, cg_C, I_O_C, xm_s, a1, a2, cond_max, tmp, wk, wm, piv, True, beta)
        if not (c <= cond_max):
            return np.inf
        for k in range(7):
            if j == 0:
                rate7[k] = tmp[k]
            else:
                rate7[k] = (rate7[k] - tmp[k]) / (2.0 * h)
    return cond


@njit(float64(_r2, _r2, _r, _r2, _r, _r, _r, _r, _r, _r, _v, _v, _v, _vi), cache=True)
def forces_checked(base7, top7, cg_C, I_O_C, sc, xm, x, v1, v2, v3, out7, rate7, wk, piv):
    """:func:`_forces_with_rate` with the inputs checked: returns nan if one of them is not 6
    finite numbers (nothing computed), inf if a Q was rejected, else cond(Q) at xm."""
    if not (_vec6_ok(xm) and _vec6_ok(x) and _vec6_ok(v1) and _vec6_ok(v2) and _vec6_ok(v3)):
        return np.nan
    return _forces_with_rate(base7, top7, sc[S_MASS], cg_C, I_O_C, xm, v1, v2, v3, sc[S_H], sc[S_COND],
                             out7, rate7, wk, np.empty((N_WM, 7, 7)), piv)


# ====================================================================== forward kinematics (eq 5)
@njit(cache=True, **NO_NRT)
def jacobian_x(base, top, x, J, q, R):
    """J_x (Euler rates; rows [n_i^T, (r_i x n_i)^T W]) and the leg lengths q at pose x; R scratch."""
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    _euler_R_cs(math.cos(x[3]), math.sin(x[3]), ct, st, cp, sp, R)
    for i in range(6):
        c0, c1, c2 = top[i, 0], top[i, 1], top[i, 2]
        r0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
        r1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
        r2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
        l0 = x[0] + r0 - base[i, 0]
        l1 = x[1] + r1 - base[i, 1]
        l2 = x[2] + r2 - base[i, 2]
        qi = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        q[i] = qi
        n0, n1, n2 = l0 / qi, l1 / qi, l2 / qi
        k0 = r1 * n2 - r2 * n1
        k1 = r2 * n0 - r0 * n2
        k2 = r0 * n1 - r1 * n0
        J[i, 0] = n0
        J[i, 1] = n1
        J[i, 2] = n2
        # (r x n)^T W, W rows [cp ct, -sp, 0], [sp ct, cp, 0], [-st, 0, 1]
        J[i, 3] = k0 * cp * ct + k1 * sp * ct - k2 * st
        J[i, 4] = -k0 * sp + k1 * cp
        J[i, 5] = k2


@njit(cache=True, **NO_NRT)
def _forward_kinematics(base, top, q_meas, x0, tol, max_iter, cond_max, pitch_max, x_out, wk, wm, piv):
    """Newton-Raphson of eq 5 from x0 (as :func:`kinematics.forward_kinematics`). Returns (status,
    iterations, residual, cond); status 0 = converged (pose in x_out), 1 = singular, 2 = no
    convergence, 3 = diverged, 7 = J_x's condition at the limit within rounding (the caller runs the
    reference). x_out is the iterate (only meaningful with status 0). Scratch:
    wk[81:93] and the matrices wm (N_WM, 7, 7) (J, LU, R, X, J0 in their leading blocks)."""
    J = wm[0, :6, :6]
    LU = wm[1, :6, :6]
    R = wm[2, :3, :3]
    q = wk[81:87]
    err = wk[87:93]
    X = wm[4, :6, :6]
    J0 = wm[5, :6, :6]  # the first iterate's J_x: the later ones are judged against it
    x = x_out
    for i in range(6):
        x[i] = x0[i]
    res = np.inf
    cond = np.nan
    beta0 = 0.0
    for k in range(max_iter + 1):
        jacobian_x(base, top, x, J, q, R)
        res = 0.0
        for i in range(6):
            err[i] = q[i] - q_meas[i]
            if abs(err[i]) > res:
                res = abs(err[i])
        if res >= tol and k == max_iter:
            break
        # checked at the solution too (the reference's order)
        cond, beta = factor_guarded(J, LU, piv, X, cond_max, J0, beta0, k > 0)
        if cond != cond:  # undecided (factor_guarded): the reference decides
            return 7, k, res, cond
        if not (cond <= cond_max):
            return 1, k, res, cond
        if res < tol:
            return 0, k, res, cond
        if k == 0:
            beta0 = beta
            for i in range(6):
                for j in range(6):
                    J0[i, j] = J[i, j]
        lu_solve(LU, 6, piv, err)
        for i in range(6):
            x[i] -= err[i]
        if not all_finite(x) or abs(x[4]) > pitch_max:
            return 3, k + 1, res, cond
    return 2, max_iter, res, cond


@njit(cache=True, **NO_NRT)
def _lengths_in_range(q, lim):
    """Index of the first length outside [min - 1 mm, max + 1 mm], or -1."""
    for i in range(6):
        if q[i] < lim[L_QMIN, i] or q[i] > lim[L_QMAX, i]:
            return i
    return -1


@njit(types.UniTuple(float64, 4)(_r2, _r2, _r, _r, float64, int64, float64, float64, _r2, _v, _v, _vi), cache=True)
def forward_kinematics(base7, top7, q_meas, x0, tol, max_iter, cond_max, pitch_max, lim, x_out, wk, piv):
    """:func:`_forward_kinematics` on the first six legs of the joint arrays with the reference's
    input checks. Returns (status, iterations, residual, cond) as floats; besides the statuses of
    :func:`_forward_kinematics`: 4 = a length out of [min - 1 mm, max + 1 mm] (its index in
    ``iterations``), 5 = the lengths are not 6 finite numbers, 6 = x0 is not."""
    if not _vec6_ok(q_meas):
        return 5.0, 0.0, np.inf, np.inf
    bad = _lengths_in_range(q_meas, lim)
    if bad >= 0:
        return 4.0, float(bad), np.inf, np.inf
    if not _vec6_ok(x0):
        return 6.0, 0.0, np.inf, np.inf
    st, it, res, cond = _forward_kinematics(base7, top7, q_meas, x0, tol, max_iter, cond_max, pitch_max,
                                            x_out, wk, np.empty((N_WM, 7, 7)), piv)
    return float(st), float(it), res, cond


# ====================================================================== the fused servo tick
def pack_params(base7, top7, cg_C, I_O_C, lim, sc, P, M, G) -> np.ndarray:
    """servo_tick's ``par`` (N_PAR, 7, PAR_W): each parameter array in the leading block of its slab
    (a vector in row 0), the rest zero; read-only."""
    par = np.zeros((N_PAR, 7, PAR_W))
    for k, a in ((PAR_BASE, base7), (PAR_TOP, top7), (PAR_CG, cg_C), (PAR_IO, I_O_C), (PAR_LIM, lim),
                 (PAR_SC, sc), (PAR_P, P), (PAR_M, M), (PAR_G, G)):
        a = np.atleast_2d(np.asarray(a, dtype=float))
        if a.shape[0] > 7 or a.shape[1] > PAR_W:
            raise ValueError(f"parameter {k} of shape {a.shape} does not fit servo_tick's packing")
        par[k, :a.shape[0], :a.shape[1]] = a
    par.setflags(write=False)
    return par


@njit(int64(_r, _r, _r, _r, _r, _r, _r, _r, _r, _r, _r, float64, boolean,
            types.Array(float64, 3, "C", readonly=True), _m, _m, boolean[:, ::1], _v, _vi), cache=True, **NO_NRT)
def servo_tick(stroke, p1, p2, x, v1, v2, v3, pose_prev, theta, s_hat, v_hat, integral, initialised,
               par, out7, out6, flags, wk, piv):
    """One platform tick (:meth:`PlatformServo.step`): measured strokes -> lengths -> forward
    kinematics from ``pose_prev`` -> pose estimate; reference -> cylinder references (eqs 55-57) and
    the force distribution with rates at the estimate (eq 70) -> the dual controller's tick
    (:func:`_control_kernel.control_tick_wk`, on a copy of the state, in the scratch ``wk``). Results into out7, out6 and flags
    (layouts R7_*, R6_*, C_*); nothing else is written. Returns SERVO_OK, or SERVO_SLOW for any input
    the readable path must judge: a wrong size, a non-finite number, a reference pitch beyond the
    limit, an invalid previous pose, an ill-conditioned Q (the outputs are then meaningless).

    Parameters: ``par`` from :func:`pack_params` (the joints, centre of gravity, inertia, limits and
    scalars of :class:`PlatformTick`, the controller's P, M, G); scratch: ``wk`` (N_WK_TICK,), ``piv``."""
    if wk.shape[0] < N_WK_TICK or par.shape[0] != N_PAR or par.shape[1] != 7 or par.shape[2] != PAR_W:
        return SERVO_SLOW
    base7 = par[PAR_BASE, :, :3]
    top7 = par[PAR_TOP, :, :3]
    cg_C = par[PAR_CG, 0, :3]
    I_O_C = par[PAR_IO, :3, :3]
    lim = par[PAR_LIM, :5, :7]
    sc = par[PAR_SC, 0, :N_SC]
    P = par[PAR_P, :, :7]
    M = par[PAR_M, :6, :6]
    G = par[PAR_G, 0, :]
    wm = wk[N_WK:N_WK + 49 * N_WM].reshape((N_WM, 7, 7))
    if not (stroke.shape[0] == 7 and p1.shape[0] == 7 and p2.shape[0] == 7 and all_finite(stroke)
            and all_finite(p1) and all_finite(p2) and _pose_ok(x, sc[S_PITCH]) and _vec6_ok(v1)
            and _vec6_ok(v2) and _vec6_ok(v3) and _pose_ok(pose_prev, sc[S_PITCH]) and theta.shape[0] == 6
            and s_hat.shape[0] == 7 and v_hat.shape[0] == 7 and math.isfinite(integral)):
        return SERVO_SLOW
    scal = out6[R6_SCALARS]
    # ---- forward kinematics of the measured outer lengths
    q = wk[256:262]
    for i in range(6):
        q[i] = stroke[i] + lim[L_RETR, i]
    pose = out6[R6_POSE]
    if _lengths_in_range(q, lim) >= 0:
        st, it, res, cond = 4, 0, np.inf, np.inf
    else:
        st, it, res, cond = _forward_kinematics(base7, top7, q, pose_prev, sc[S_FKTOL], int(sc[S_FKITER]),
                                                sc[S_FKCOND], sc[S_PITCH], pose, wk, wm, piv)
        if st == 7:  # J_x's condition at the limit within rounding: the readable path decides
            return SERVO_SLOW
    for i in range(6):
        if st != 0:
            pose[i] = pose_prev[i]
        out6[R6_POSE_OUT, i] = pose[i]
    scal[C_FK_STATUS] = st
    scal[C_FK_IT] = it
    scal[C_FK_RES] = res
    scal[C_FK_COND] = cond
    # ---- cylinder references
    ref = out7[R7_LEN:R7_LEN + 4]
    _references(base7, top7, x, v1, v2, v3, ref, wm[2, :3, :3])
    sd = out7[R7_STROKE]
    _strokes(ref, lim, sd, flags[0])
    # ---- force distribution and rates at the estimate
    f = out7[R7_F]
    fd1 = out7[R7_FD1]
    fc = _forces_with_rate(base7, top7, sc[S_MASS], cg_C, I_O_C, pose, v1, v2, v3, sc[S_H], sc[S_COND],
                           f, fd1, wk, wm, piv)
    if not (fc <= sc[S_COND]):
        return SERVO_SLOW
    scal[C_F_COND] = fc
    # ---- control, on a copy of the state
    th = out6[R6_THETA]
    sh = out7[R7_SHAT]
    vh = out7[R7_VHAT]
    for i in range(6):
        th[i] = theta[i]
    for i in range(7):
        sh[i] = s_hat[i]
        vh[i] = v_hat[i]
    integ = scal[C_INTEG:C_INTEG + 1]
    integ[0] = integral
    control_tick_wk(stroke, p1, p2, sd, out7[R7_LEN_D1], out7[R7_LEN_D2], out7[R7_LEN_D3], f, fd1, th, sh, vh,
                    integ, initialised, P, M, G, out7[R7_U], flags[1], out7[R7_FMEAS], out7[R7_TARGET], out6[R6_FR],
                    wk[N_WK_TICK - _N_WK_CONTROL:N_WK_TICK])
    perr = out7[R7_PERR]
    for i in range(7):
        perr[i] = stroke[i] - sd[i]
    return SERVO_OK
