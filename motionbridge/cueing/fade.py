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
from numba import njit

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


# one fade (a numpy record, see motionbridge.cueing.limiter): g(t) = sum coef[n] (t - t0_s)^n on
# [t0_s, t0_s + duration_s], ``target`` after it
FADE_PLAN = np.dtype((np.record, [("coef", "f8", (8,)), ("t0_s", "f8"), ("duration_s", "f8"), ("target", "f8")]))


@njit(cache=True, error_model="numpy")
def fade_state(plan, t_s: float) -> np.ndarray:
    """(g, g', g'', g''') of the fade ``plan`` at simulated time ``t_s`` (Horner on each derivative)."""
    g = np.zeros(4)
    tau = t_s - plan.t0_s
    if tau >= plan.duration_s:
        g[0] = plan.target
        return g
    tau = max(tau, 0.0)
    for k in range(4):
        s = 0.0
        for n in range(7, k - 1, -1):
            falling = 1.0  # n! / (n - k)!
            for i in range(k):
                falling *= n - i
            s = s * tau + plan.coef[n] * falling
        g[k] = s
    return g


@njit(cache=True, error_model="numpy")
def fade_state_of(plans: np.ndarray, t_s: float) -> np.ndarray:
    """:func:`fade_state` of the record in a (1,) :data:`FADE_PLAN` array (the Python callers' way in:
    an array crosses into compiled code faster than a record)."""
    return fade_state(plans[0], t_s)


@njit(cache=True, error_model="numpy")
def is_full(g: np.ndarray) -> bool:
    """True where the gain is exactly 1 and still (the product rule changes nothing)."""
    return g[0] == 1.0 and g[1] == 0.0 and g[2] == 0.0 and g[3] == 0.0


@njit(cache=True, error_model="numpy")
def faded(g: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Product rule: rows (x, x', x'', x''') of g(t) * d(t) from the first three derivatives of g and
    of d (``d`` (4, m), one column per signal)."""
    out = np.empty_like(d)
    out[0] = g[0] * d[0]
    out[1] = g[1] * d[0] + g[0] * d[1]
    out[2] = g[2] * d[0] + 2.0 * g[1] * d[1] + g[0] * d[2]
    out[3] = g[3] * d[0] + 3.0 * g[2] * d[1] + 3.0 * g[1] * d[2] + g[0] * d[3]
    return out


class Fade:
    """The fade gain as a function of simulated time (ticks are counted by the caller); ``plan`` is the
    current :data:`FADE_PLAN` record (rewritten by :meth:`start`, which also keeps its target, start
    and duration as floats: the 1 kHz loop reads them every tick)."""

    def __init__(self, value: float = 0.0) -> None:
        self.record = np.zeros(1, dtype=FADE_PLAN)  # (1,): what compiled callers take
        self.plan = self.record[0]
        self.plan.coef[0] = value
        self.plan.target = value
        self._target, self._t0_s, self._duration_s = float(value), 0.0, 0.0

    @property
    def target(self) -> float:
        return self._target

    def state(self, t_s: float) -> np.ndarray:
        """(g, g', g'', g''') at simulated time ``t_s``."""
        return fade_state_of(self.record, float(t_s))

    def start(self, t_s: float, target: float, duration_s: float) -> None:
        """Begin a fade at ``t_s`` towards ``target`` (0 or 1) lasting ``duration_s``."""
        check_range("duration_s", duration_s, 0.0, 600.0, lo_open=True)
        check_range("target", target, 0.0, 1.0)
        now = self.state(t_s)
        self.plan.coef[:] = _hermite7(now, np.array([target, 0.0, 0.0, 0.0]), duration_s)
        self.plan.t0_s, self.plan.duration_s, self.plan.target = t_s, duration_s, target
        self._target, self._t0_s, self._duration_s = float(target), float(t_s), float(duration_s)

    def done(self, t_s: float) -> bool:
        return t_s - self._t0_s >= self._duration_s
