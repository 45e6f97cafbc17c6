"""The platform's motion envelope: the paper's Table 1, converted to the project's axes.

Table 1 is written with heave as height above the floor (z up). Here, as everywhere in the project,
z points down: the height range 1.2 m .. 1.85 m becomes z in [-1.85, -1.2] m. Angles are in radians.
Positive pitch is nose-up (Table 1's asymmetric -15 .. 25 deg keeps more nose-up for take-off cues).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import DEG_TO_RAD


@dataclass(frozen=True)
class Envelope:
    """Single-axis limits of the pose x = (x, y, z, phi, theta, psi) and its first two derivatives.

    ``pos_min``/``pos_max`` in m and rad (z down), ``vel_max`` in m/s and rad/s, ``acc_max`` in
    m/s^2 and rad/s^2 (symmetric). Source: the paper's Table 1.
    """

    pos_min: tuple[float, float, float, float, float, float]
    pos_max: tuple[float, float, float, float, float, float]
    vel_max: tuple[float, float, float, float, float, float]
    acc_max: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        for name in ("pos_min", "pos_max", "vel_max", "acc_max"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (6,) or not np.all(np.isfinite(v)):
                raise ValueError(f"{name} must be 6 finite numbers, got {getattr(self, name)!r}")
        if np.any(np.asarray(self.pos_min) >= np.asarray(self.pos_max)):
            raise ValueError(f"pos_min must be below pos_max on every axis, got {self.pos_min} / {self.pos_max}")
        if np.any(np.asarray(self.vel_max) <= 0) or np.any(np.asarray(self.acc_max) <= 0):
            raise ValueError("vel_max and acc_max must be positive on every axis")

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.pos_min, dtype=float)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.pos_max, dtype=float)

    @property
    def vel(self) -> np.ndarray:
        return np.asarray(self.vel_max, dtype=float)

    @property
    def acc(self) -> np.ndarray:
        return np.asarray(self.acc_max, dtype=float)


AXES = ("x", "y", "z", "roll", "pitch", "yaw")
_D = DEG_TO_RAD

#: Table 1 of the paper, in project axes and SI.
TABLE1 = Envelope(
    pos_min=(-0.87, -0.97, -1.85, -26 * _D, -15 * _D, -20 * _D),
    pos_max=(1.15, 0.97, -1.20, 26 * _D, 25 * _D, 20 * _D),
    vel_max=(0.4, 0.3, 0.3, 28.6 * _D, 25.7 * _D, 38.4 * _D),
    acc_max=(2.9, 2.5, 2.5, 212 * _D, 200 * _D, 441 * _D),
)
