"""Small dense solves for the servo tick: forward kinematics' J_x (6x6) and the force distribution's
Q (7x7, eq 69), compiled with numba (under ``NUMBA_DISABLE_JIT=1`` the same code runs as Python).

* :func:`lu_factor` / :func:`lu_solve`: Gaussian elimination with partial pivoting, the algorithm of
  LAPACK's getrf/getrs behind ``np.linalg.solve`` (tested against it).
* :func:`cond2`: the 2-norm condition number (largest over smallest singular value, what
  ``np.linalg.cond`` returns) by one-sided Jacobi (Hestenes): plane rotations of column pairs until every
  pair is orthogonal to working precision, the singular values then being the column norms. Tested
  against LAPACK's SVD (the two agree to about n eps cond_2^2).
* :func:`factor_guarded`: factor A and judge its condition. The rule is one: A is accepted iff
  cond_2(A) <= cond_max. Computing cond_2 costs more than the rest of a tick, so an upper bound is tried
  first: ||A||_2 <= ||A||_F gives cond_2(A) <= kappa_F = ||A||_F ||A^-1||_F <= n cond_2(A) (A^-1 from the
  factors); a kappa_F <= cond_max certifies acceptance (J_x and Q stay below 15 across the workspace
  against cond_max = 1e4). Only where it does not, :func:`cond2` decides. The condition number reported
  is the one that decided: kappa_F on certified acceptance (>= cond_2, about 2 times it here), cond_2
  otherwise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit



def readonly_array(a) -> np.ndarray:
    """A C-ordered float64 copy of ``a`` that cannot be written (for the records built once per geometry)."""
    out = np.array(a, dtype=np.float64, order="C")
    out.setflags(write=False)
    return out

@njit(cache=True, error_model="numpy")
def lu_factor(A):
    """(LU, piv, ok): P A = L U with partial pivoting (row interchanges, the first largest |pivot|, as
    LAPACK getrf), L unit lower below the diagonal of LU, U upper; ``piv[k]`` the row swapped with k.
    ``ok`` is False if a pivot column is zero or not finite (singular or NaN)."""
    n = A.shape[0]
    LU = A.copy()
    piv = np.zeros(n, dtype=np.int64)
    for k in range(n):
        p = k
        amax = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > amax:
                amax = abs(LU[i, k])
                p = i
        if not (amax > 0.0) or not math.isfinite(amax):
            return LU, piv, False
        piv[k] = p
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
        for i in range(k + 1, n):
            li = LU[i, k] / LU[k, k]
            LU[i, k] = li
            if li != 0.0:
                for j in range(k + 1, n):
                    LU[i, j] -= li * LU[k, j]
    return LU, piv, True


@njit(cache=True, error_model="numpy")
def lu_solve(LU, piv, b):
    """x with A x = b, from the factors of :func:`lu_factor`."""
    n = LU.shape[0]
    x = b.copy()
    for k in range(n):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(n):
        for j in range(i):
            x[i] -= LU[i, j] * x[j]
    for i in range(n - 1, -1, -1):
        for j in range(i + 1, n):
            x[i] -= LU[i, j] * x[j]
        x[i] /= LU[i, i]
    return x


@njit(cache=True, error_model="numpy")
def cond2(A):
    """cond_2 of the square ``A``: inf if it is singular or not finite (see the module docstring)."""
    n = A.shape[0]
    for v in A.flat:
        if not math.isfinite(v):
            return np.inf
    U = A.copy()
    for _sweep in range(80):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for i in range(n):
                    alpha += U[i, p] * U[i, p]
                    beta += U[i, q] * U[i, q]
                    gamma += U[i, p] * U[i, q]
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
        sv = math.sqrt(np.sum(U[:, j] * U[:, j]))
        smax = max(smax, sv)
        smin = min(smin, sv)
    if smin == 0.0:
        return np.inf
    return smax / smin


@njit(cache=True, error_model="numpy")
def factor_guarded(A, cond_max):
    """(LU, piv, cond) for the square ``A``: accepted iff ``cond <= cond_max`` (the module docstring's
    rule); ``cond`` is inf if A is singular or not finite."""
    n = A.shape[0]
    LU, piv, ok = lu_factor(A)
    if not ok:
        return LU, piv, np.inf
    # ||A^-1||_F from the factors, column by column of the identity
    inv_f2 = 0.0
    e = np.zeros(n)
    for j in range(n):
        e[:] = 0.0
        e[j] = 1.0
        col = lu_solve(LU, piv, e)
        for v in col:
            inv_f2 += v * v
    a_f2 = 0.0
    for v in A.flat:
        a_f2 += v * v
    bound = math.sqrt(a_f2) * math.sqrt(inv_f2)
    if not math.isfinite(bound):
        return LU, piv, np.inf
    if bound <= cond_max:
        return LU, piv, bound
    return LU, piv, cond2(A)


# ---------------------------------------------------------------- 3-vectors (fresh arrays; LLVM inlines them)
@njit(cache=True, error_model="numpy")
def dot3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, error_model="numpy")
def cross3(a, b):
    c = np.empty(3)
    c[0] = a[1] * b[2] - a[2] * b[1]
    c[1] = a[2] * b[0] - a[0] * b[2]
    c[2] = a[0] * b[1] - a[1] * b[0]
    return c


@njit(cache=True, error_model="numpy")
def mat3_vec(M, v):
    """M v for a (3, 3) M."""
    c = np.empty(3)
    for i in range(3):
        c[i] = M[i, 0] * v[0] + M[i, 1] * v[1] + M[i, 2] * v[2]
    return c


@njit(cache=True, error_model="numpy")
def matvec(M, v):
    """M v by loops (for the tick's 3x3 and 6x6 products a BLAS call costs more than the product)."""
    out = np.zeros(M.shape[0])
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            out[i] += M[i, j] * v[j]
    return out


@njit(cache=True, error_model="numpy")
def rotate_tensor(R, T):
    """R T R^T for (3, 3) R and T, by loops."""
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                for m in range(3):
                    out[i, j] += R[i, k] * T[k, m] * R[j, m]
    return out
