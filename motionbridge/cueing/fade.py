"""Engage/disengage fade: a C3-smooth gain g(t) between 0 (no motion) and 1 (full motion).

A fade is a degree-7 Hermite polynomial in time that starts from the current (g, g', g'', g''') and
ends at the target (1 or 0) with zero first, second and third derivative after ``duration_s``. From
rest (g' = g'' = g''' = 0) it is the septic smoothstep 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7; a fade
reversed half-way starts from the current derivatives, so g stays C3 whatever the supervisor does
(it may then overshoot [0, 1] a little; the workspace limiter downstream keeps the reference safe).
The cueing multiplies its desired offsets by g and applies the product rule for the derivatives.
"""

from __future__ import annotations

import math

import numpy as np

from motionbridge.config import check_range


def _hermite7(start: np.ndarray, end: np.ndarray, T: float) -> np.ndarray:
    """Coefficients (lowest power first) of p(t) on [0, T] with p^(k)(0)=start[k], p^(k)(T)=end[k], k<4."""
    M = np.zeros((8, 8))
    rhs = np.concatenate([start, end])
    for k in range(4):
        for n in range(k, 8):
            coef = math.factorial(n) / math.factorial(n - k)
            if n == k:
                M[k, n] = coef
            M[4 + k, n] = coef * T ** (n - k)
    return np.linalg.solve(M, rhs)


class Fade:
    """The fade gain as a function of simulated time (ticks are counted by the caller)."""

    def __init__(self, value: float = 0.0) -> None:
        self._coef = np.array([value, 0, 0, 0, 0, 0, 0, 0], dtype=float)
        self._t0 = 0.0
        self._T = 0.0
        self._target = float(value)

    @property
    def target(self) -> float:
        return self._target

    def state(self, t_s: float) -> np.ndarray:
        """(g, g', g'', g''') at simulated time ``t_s``."""
        tau = t_s - self._t0
        if tau >= self._T:
            return np.array([self._target, 0.0, 0.0, 0.0])
        tau = max(tau, 0.0)
        c = self._coef
        out = np.zeros(4)
        for k in range(4):
            s = 0.0
            for n in range(7, k - 1, -1):
                s = s * tau + c[n] * math.factorial(n) / math.factorial(n - k)
            out[k] = s
        return out

    def start(self, t_s: float, target: float, duration_s: float) -> None:
        """Begin a fade at ``t_s`` towards ``target`` (0 or 1) lasting ``duration_s``."""
        check_range("duration_s", duration_s, 0.0, 600.0, lo_open=True)
        check_range("target", target, 0.0, 1.0)
        now = self.state(t_s)
        self._coef = _hermite7(now, np.array([target, 0.0, 0.0, 0.0]), duration_s)
        self._t0 = float(t_s)
        self._T = float(duration_s)
        self._target = float(target)

    def done(self, t_s: float) -> bool:
        return t_s - self._t0 >= self._T


def faded(g: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Product rule: rows (x, x', x'', x''') of g(t) * d(t) from g's and d's first three derivatives."""
    out = np.empty_like(d)
    out[0] = g[0] * d[0]
    out[1] = g[1] * d[0] + g[0] * d[1]
    out[2] = g[2] * d[0] + 2.0 * g[1] * d[1] + g[0] * d[2]
    out[3] = g[3] * d[0] + 3.0 * g[2] * d[1] + 3.0 * g[1] * d[2] + g[0] * d[3]
    return out
