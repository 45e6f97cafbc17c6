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
