"""C3-smooth test trajectories of the platform pose (for the tracking experiments and tests).

The septic smoothstep h(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 goes from 0 to 1 on
tau in [0, 1] with its first three derivatives zero at both ends, so a move built from it is C3
(position, velocity, acceleration and jerk continuous), as the I&I law needs (eq 40).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbridge.config import check_range


def smoothstep7(tau):
    """h and its first three derivatives with respect to tau, clamped outside [0, 1]."""
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    inside = (np.asarray(tau) > 0.0) & (np.asarray(tau) < 1.0)
    h = t**4 * (35 - 84 * t + 70 * t**2 - 20 * t**3)
    h1 = 140 * t**3 * (1 - t) ** 3
    h2 = 420 * t**2 * (1 - t) ** 2 * (1 - 2 * t)
    h3 = 840 * t * (1 - t) * (5 * t * t - 5 * t + 1)
    return h, np.where(inside, h1, 0.0), np.where(inside, h2, 0.0), np.where(inside, h3, 0.0)


@dataclass(frozen=True)
class AxisMove:
    """Out by ``amplitude`` on ``axis`` in ``rise_s`` from ``start_s``, hold ``hold_s``, back in ``rise_s``."""

    axis: int
    amplitude: float
    start_s: float = 0.5
    rise_s: float = 2.5
    hold_s: float = 1.0

    def __post_init__(self) -> None:
        if self.axis not in range(6):
            raise ValueError(f"axis must be 0..5, got {self.axis!r}")
        check_range("rise_s", self.rise_s, 0.0, None, lo_open=True)
        check_range("hold_s", self.hold_s, 0.0, None)
        check_range("start_s", self.start_s, 0.0, None)

    @property
    def end_s(self) -> float:
        return self.start_s + 2 * self.rise_s + self.hold_s

    def sample(self, neutral, t: float):
        """(x, x', x'', x''') at time t."""
        up = (t - self.start_s) / self.rise_s
        down = (t - self.start_s - self.rise_s - self.hold_s) / self.rise_s
        hu, hd = smoothstep7(up), smoothstep7(down)
        out = []
        for k in range(4):
            v = np.zeros(6)
            v[self.axis] = self.amplitude * (hu[k] - hd[k]) / self.rise_s**k
            out.append(v)
        out[0] = out[0] + np.asarray(neutral, dtype=float)
        return tuple(out)


_POWERS = np.arange(8.0)


@dataclass(frozen=True, eq=False)
class Hermite7:
    """A C3 move on every axis from a state (x, x', x'', x''') to rest at ``x1`` in ``duration_s``.

    Each axis is the degree-7 polynomial with the given position, velocity, acceleration and jerk at
    t = 0 and position x1 with zero velocity, acceleration and jerk at t = T (eight conditions, eight
    coefficients), so a transition that starts from a moving reference does not step in any
    derivative. After T it holds x1.
    """

    t0_s: float
    duration_s: float
    coeffs: np.ndarray  # (8, n): x(tau) = sum_k c_k tau^k with tau = t - t0 in seconds
    x1: np.ndarray

    def __post_init__(self) -> None:
        # the derivatives' coefficients, (8, n) each with zero rows at the top: d^m x / dt^m (tau) =
        # sum_k D_m[k] tau^k, so every derivative is one product with the same power vector
        c = np.asarray(self.coeffs, dtype=float)
        k = np.arange(8.0)
        d = [c]
        for _ in range(3):
            prev = d[-1]
            nxt = np.zeros_like(c)
            nxt[:-1] = k[1:, None] * prev[1:]
            d.append(nxt)
        object.__setattr__(self, "_D", np.stack(d))  # (4, 8, n)

    @staticmethod
    def plan(t0_s: float, x0, v0, a0, j0, x1, duration_s: float) -> "Hermite7":
        check_range("duration_s", duration_s, 0.0, None, lo_open=True)
        x0, v0, a0, j0, x1 = (np.asarray(a, dtype=float) for a in (x0, v0, a0, j0, x1))
        T = float(duration_s)
        c = np.zeros((8, x0.size))
        c[0], c[1], c[2], c[3] = x0, v0, a0 / 2.0, j0 / 6.0
        # remaining c4..c7 from the end conditions: A @ [c4..c7] = b
        A = np.array([[T**4, T**5, T**6, T**7],
                      [4 * T**3, 5 * T**4, 6 * T**5, 7 * T**6],
                      [12 * T**2, 20 * T**3, 30 * T**4, 42 * T**5],
                      [24 * T, 60 * T**2, 120 * T**3, 210 * T**4]])
        b = np.vstack([x1 - (c[0] + c[1] * T + c[2] * T**2 + c[3] * T**3),
                       -(c[1] + 2 * c[2] * T + 3 * c[3] * T**2),
                       -(2 * c[2] + 6 * c[3] * T),
                       -(6 * c[3]) * np.ones_like(x1)])
        c[4:] = np.linalg.solve(A, b)
        return Hermite7(float(t0_s), T, c, x1.copy())

    @staticmethod
    def plan_bounded(t0_s: float, x0, v0, a0, j0, x1, v_max, a_max, min_duration_s: float = 0.5,
                     max_duration_s: float = 60.0, j_max=None) -> "Hermite7":
        """The shortest duration of a geometric series (x1.15 from ``min_duration_s``) whose path
        keeps |x'| <= v_max and |x''| <= a_max on every axis (sampled at 200 points); if none does
        (an initial state already beyond the bounds), the duration with the smallest relative excess.
        Long durations are not always gentler: a moving start's jerk grows into a large excursion."""
        v_max, a_max = np.asarray(v_max, dtype=float), np.asarray(a_max, dtype=float)
        best, best_excess = None, np.inf
        T = float(min_duration_s)
        while T <= max_duration_s * (1 + 1e-9):
            h = Hermite7.plan(t0_s, x0, v0, a0, j0, x1, T)
            excess = h.peak_excess(v_max, a_max, j_max=j_max)
            if excess <= 1.0 + 1e-9:
                return h
            if excess < best_excess:
                best, best_excess = h, excess
            T *= 1.15
        return best

    def peak_excess(self, v_max, a_max, n: int = 200, j_max=None) -> float:
        """max over the path and the axes of |x'|/v_max, |x''|/a_max (and |x'''|/j_max if given);
        <= 1 means within the bounds. The ``n`` points from t0 to t0 + T are evaluated at once (a few
        hundred microseconds: a supervisor plans its descent inside one control tick)."""
        tau = np.linspace(0.0, self.duration_s, n)
        P = tau[:, None] ** _POWERS[None, :]  # (n, 8)
        D = self._D
        worst = max(float(np.max(np.abs(P @ D[1]) / v_max)), float(np.max(np.abs(P @ D[2]) / a_max)))
        if j_max is not None:
            worst = max(worst, float(np.max(np.abs(P @ D[3]) / j_max)))
        return worst

    def done(self, t_s: float) -> bool:
        return t_s >= self.t0_s + self.duration_s

    def sample(self, t_s: float):
        """(x, x', x'', x''') at t_s."""
        tau = min(max(t_s - self.t0_s, 0.0), self.duration_s)
        if t_s - self.t0_s >= self.duration_s:
            z = np.zeros_like(self.x1)
            return self.x1.copy(), z, z.copy(), z.copy()
        out = (tau ** _POWERS) @ self._D  # (4, n): the position and its three derivatives
        return out[0], out[1], out[2], out[3]


@dataclass(frozen=True, eq=False)
class MoveSequence:
    """Moves played one after the other (each starts where and when the previous one ends)."""

    moves: tuple

    def done(self, t_s: float) -> bool:
        return self.moves[-1].done(t_s)

    def sample(self, t_s: float):
        for m in self.moves[:-1]:
            if not m.done(t_s):
                return m.sample(t_s)
        return self.moves[-1].sample(t_s)

    @property
    def duration_s(self) -> float:
        return self.moves[-1].t0_s + self.moves[-1].duration_s - self.moves[0].t0_s


def plan_stop_then_move(t0_s: float, x0, v0, a0, j0, x1, v_max, a_max, j_max) -> MoveSequence:
    """From any C3 state to rest at ``x1``: first a C3 stop (the shortest duration, from 0.1 s up,
    whose path keeps |x'| <= max(v_max, |v0|), |x''| <= max(a_max, |a0|) and |x'''| <= max(j_max,
    |j0|) per axis, stopping where the motion naturally ends), then a bounded move from rest to ``x1``.

    So a descent never moves faster or accelerates harder than the larger of its bounds and the
    state it started from (which may exceed the bounds: no C3 path can drop an acceleration at once).
    """
    x0, v0, a0, j0 = (np.asarray(a, dtype=float) for a in (x0, v0, a0, j0))
    v_max, a_max, j_max = (np.asarray(a, dtype=float) for a in (v_max, a_max, j_max))
    if np.all(np.abs(v0) < 1e-9) and np.all(np.abs(a0) < 1e-9) and np.all(np.abs(j0) < 1e-9):
        return MoveSequence((Hermite7.plan_bounded(t0_s, x0, v0, a0, j0, x1, v_max, a_max, j_max=j_max),))
    vb, ab, jb = np.maximum(v_max, np.abs(v0)), np.maximum(a_max, np.abs(a0)), np.maximum(j_max, np.abs(j0))
    best, best_excess = None, np.inf
    T = 0.1
    while T <= 10.0:
        for f in (0.5, 0.4, 0.6, 0.3, 0.7):
            stop = x0 + f * v0 * T + a0 * T * T / 12.0
            h = Hermite7.plan(t0_s, x0, v0, a0, j0, stop, T)
            e = h.peak_excess(vb, ab, n=120, j_max=jb)
            if e < best_excess:
                best, best_excess = h, e
        if best_excess <= 1.0 + 1e-9:
            break
        T *= 1.2
    t1 = best.t0_s + best.duration_s
    z = np.zeros_like(x0)
    second = Hermite7.plan_bounded(t1, best.x1, z, z, z, x1, v_max, a_max, j_max=j_max)
    return MoveSequence((best, second))
