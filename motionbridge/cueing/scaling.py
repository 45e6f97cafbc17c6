"""Nonlinear per-channel scaling of the cueing inputs (paper eq 48, after Telban and Cardullo 2005).

The printed eq 48 is ``y = sign(x) (c3 x^3 + c2 x^2 + c1 x + c0)``. Taken literally it is not odd
(``sign(x) c3 x^3`` is even) and, with c0 != 0, it jumps by 2 c0 at x = 0, which would put a step into
every filter input. The odd-symmetric, continuous form it stands for is

    y = sign(x) (c3 |x|^3 + c2 |x|^2 + c1 |x|),   c0 = 0,

i.e. a polynomial in |x| mirrored to negative inputs. "With a saturation": above an input magnitude
``input_max`` the output is held at ``output_max``. The coefficients are not free: the polynomial
must reach ``output_max`` at ``input_max`` with zero slope there (so the saturation joins smoothly,
C1) and stay monotone on [0, input_max]. Given the small-signal gain ``gain`` (= c1), ``input_max`` X
and ``output_max`` Y these two conditions give

    c3 = (c1 X - 2 Y) / X^3,   c2 = (3 Y - 2 c1 X) / X^2,

and monotonicity on [0, X] holds exactly when rho = Y / (c1 X) is in [1/3, 1] (for rho < 1/2 the
slope's second root X / (3 (1 - 2 rho)) must lie at or beyond X; for rho >= 1/2 the slope is a
downward parabola, positive between 0 and X). rho = 1 makes the curve expand slightly before it
saturates; rho = 2/3 makes c2 = 0 (pure odd cubic, the classic Telban form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from motionbridge.config import check_range, require


@dataclass(frozen=True)
class ChannelScaling:
    """Scaling of one input channel: small-signal gain, input saturation and saturated output (SI units
    of the channel: m/s^2 for translations and specific forces, rad/s^2 for Euler accelerations)."""

    gain: float = 1.0
    input_max: float = 10.0
    output_max: float = 10.0

    def __post_init__(self) -> None:
        check_range("gain", self.gain, 0.0, 10.0, lo_open=True)
        check_range("input_max", self.input_max, 0.0, None, lo_open=True)
        check_range("output_max", self.output_max, 0.0, None, lo_open=True)
        rho = self.output_max / (self.gain * self.input_max)
        require(1.0 / 3.0 - 1e-12 <= rho <= 1.0 + 1e-12,
                f"output_max / (gain * input_max) must be in [1/3, 1] for a monotone cubic, got {rho!r} "
                f"(gain {self.gain!r}, input_max {self.input_max!r}, output_max {self.output_max!r})")

    @property
    def coefficients(self) -> tuple[float, float, float, float]:
        """(c0, c1, c2, c3) of eq 48 in its corrected form."""
        c1, X, Y = self.gain, self.input_max, self.output_max
        return 0.0, c1, (3.0 * Y - 2.0 * c1 * X) / X**2, (c1 * X - 2.0 * Y) / X**3

    def __call__(self, x: float) -> float:
        _, c1, c2, c3 = self.coefficients
        return scale(self.input_max, self.output_max, c1, c2, c3, float(x))


@njit(cache=True, error_model="numpy")
def scale(input_max: float, output_max: float, c1: float, c2: float, c3: float, x: float) -> float:
    """Eq 48 (corrected, see the module docstring) of one input ``x``: odd, saturated at ``input_max``."""
    a = abs(x)
    if a >= input_max:
        y = output_max
    else:
        y = ((c3 * a + c2) * a + c1) * a
    return math.copysign(y, x) if x != 0.0 else 0.0


# the scaling of the six cueing channels (surge, sway, heave, roll, pitch, yaw) for compiled code (a
# numpy record, see motionbridge.cueing.limiter): per channel input_max, output_max, c1, c2, c3 of eq 48
SCALING = np.dtype((np.record, [(name, "f8", (6,)) for name in ("input_max", "output_max", "c1", "c2", "c3")]))


def scaling_record(channels) -> np.ndarray:
    """The (1,) array of the :data:`SCALING` record of six :class:`ChannelScaling` (channel order)."""
    rec = np.zeros(1, dtype=SCALING)
    coef = np.array([c.coefficients for c in channels], dtype=float)
    rec["input_max"][0] = [c.input_max for c in channels]
    rec["output_max"][0] = [c.output_max for c in channels]
    rec["c1"][0], rec["c2"][0], rec["c3"][0] = coef[:, 1], coef[:, 2], coef[:, 3]
    return rec


@njit(cache=True, error_model="numpy")
def scale_channel(sc, k: int, x: float) -> float:
    """Eq 48 of channel ``k`` of the record ``sc``."""
    return scale(sc.input_max[k], sc.output_max[k], sc.c1[k], sc.c2[k], sc.c3[k], x)
