"""Between host frames: the motion computer's cueing input at each 1 kHz tick, from the newest frame.

Pure logic, no sockets and no clocks of its own: the caller passes the receiver's newest frame with
its arrival time (:meth:`HeldMotion.update`) and, every tick, the tick's time (:meth:`HeldMotion.block`,
:meth:`HeldMotion.status`), all in nanoseconds on one monotonic clock.

No added delay: at a tick right after a frame arrives the block IS that frame (the horizon is zero);
later ticks hold it or extrapolate it forward by the frame's age, limited per row (``horizon_limit_s``
for the rows with a true derivative, ``difference_limit_s`` for those extrapolated by a difference). The
in-process path (``Bridge._cueing_block`` in motionbridge/runtime.py) interpolates between the last two
frames and so is one frame period late. Which rows extrapolate, and the limit, were chosen on a real
JSBSim run (``motionbridge experiment motion-hold``; the figures are in docs/motion-link.md):

- body rates: omega(t0 + h) = omega + omega_d1 h, with the frame's own angular acceleration (a true
  derivative from the same JSBSim step, no differencing), h up to two frame periods;
- attitude: euler(t0 + h) = euler + T(euler) omega h (the ZYX Euler-rate map,
  :func:`motionbridge.conventions.T_euler`), h up to two frame periods;
- specific force, in the air: f(t0 + h) = f + (f - f_prev) / (t0 - t_prev) h, the slope of the last
  two consecutive frames (the message has no jerk), limited to one frame period: at a step of the
  force it overshoots by up to the step for less than a frame (the docs give the figure);
- specific force on the ground (``FLAG_ON_GROUND``) and angular acceleration: held (contact forces
  and stick steps make two-frame differences overshoot more than they gain, see the docs).

Late and lost: with T the host's frame period, a frame older than ``late_after_frames * T`` is
``late`` (tolerated; each row stops at its horizon limit), one older than ``lost_after_frames * T``
is ``lost``: :attr:`HeldMotion.host_lost` latches (the motion computer faults: washout to neutral,
then park). While latched the block stays the last frame before the loss, held without extrapolation;
frames that come back are kept (:attr:`HeldMotion.pending`) but not applied, until the motion computer
calls :meth:`HeldMotion.rearm` (its decision, after the fault has been handled).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from motionbridge.conventions import G0_MPS2, T_euler
from motionbridge.io.motion_input import FLAG_ON_GROUND, FLAG_PAUSED, MotionInput

ROWS = ("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad")

# status states
WAITING = "waiting"   # no frame yet
OK = "ok"
LATE = "late"
LOST = "lost"


@dataclass(frozen=True)
class HoldParams:
    """How the motion computer bridges host frames (defaults: the evidence in docs/motion-link.md)."""

    frame_period_s: float                   # the host's frame period T (1 / flight-model rate)
    extrapolate: tuple[bool, bool, bool, bool] = (True, True, False, True)    # per row of ROWS
    horizon_limit_frames: float = 2.0       # rows with a true derivative (omega, euler): at most this many
                                            # T past the frame's arrival
    difference_limit_frames: float = 1.0    # rows extrapolated by a two-frame difference (f, omega_d1)
    hold_differences_on_ground: bool = True  # rows extrapolated by a finite difference (f, omega_d1) are
                                             # held while the frame has FLAG_ON_GROUND (contact forces step)
    late_after_frames: float = 1.5          # age beyond which the newest frame is late (one frame missing)
    lost_after_frames: float = 2.75         # age beyond which the host is lost (host_lost)
    tick_s: float = 1e-3                    # the motion computer's tick: detection is at most one tick late

    def __post_init__(self):
        T = self.frame_period_s
        if not (1e-3 <= T <= 0.1):
            raise ValueError(f"frame_period_s {T!r} outside 0.001..0.1 s (10..1000 Hz)")
        if len(self.extrapolate) != 4:
            raise ValueError(f"extrapolate needs 4 flags (rows {', '.join(ROWS)}), got {self.extrapolate!r}")
        for name in ("horizon_limit_frames", "difference_limit_frames"):
            if not (0.0 <= getattr(self, name) <= 2.0):
                raise ValueError(f"{name} {getattr(self, name)!r} outside 0..2")
        if not (1.0 < self.late_after_frames < self.lost_after_frames):
            raise ValueError(f"need 1 < late_after_frames ({self.late_after_frames}) < lost_after_frames "
                             f"({self.lost_after_frames})")
        # host_lost must be detected within 3 frame periods of the last good frame: the window plus
        # one tick (the tick that sees it) must fit in 3 T
        if self.lost_after_frames * T + self.tick_s > 3.0 * T + 1e-12:
            raise ValueError(f"lost_after_frames {self.lost_after_frames} with a {self.tick_s * 1e3:g} ms tick "
                             f"detects a lost host later than 3 frames ({3e3 * T:.1f} ms)")

    @property
    def horizon_limit_s(self) -> float:
        return self.horizon_limit_frames * self.frame_period_s

    @property
    def difference_limit_s(self) -> float:
        return self.difference_limit_frames * self.frame_period_s

    @property
    def late_after_s(self) -> float:
        return self.late_after_frames * self.frame_period_s

    @property
    def lost_after_s(self) -> float:
        return self.lost_after_frames * self.frame_period_s


class LinkStatus(NamedTuple):
    state: str        # waiting / ok / late / lost
    age_s: float      # age of the newest frame at this tick (NaN while waiting)


class HeldMotion:
    """The cueing input at each tick from the newest host frame: see the module docstring."""

    def __init__(self, params: HoldParams):
        self.params = params
        self._T_ns = params.frame_period_s * 1e9
        # each row's horizon limit (s): rows 0 and 2 are two-frame differences, rows 1 and 3 derivatives
        self._limits_s = np.array([params.difference_limit_s, params.horizon_limit_s,
                                   params.difference_limit_s, params.horizon_limit_s])
        self._h = np.zeros(4)                # this tick's horizon per row
        self._h_col = self._h[:, None]       # a (4, 1) view of it, made once
        self._late_ns = params.late_after_s * 1e9
        self._lost_ns = params.lost_after_s * 1e9
        self._b0 = np.zeros((4, 3))          # the applied frame as a block
        self._rate = np.zeros((4, 3))        # d/dt of each row used for extrapolation (0: held)
        self._out = np.zeros((4, 3))         # what block() returns (written in place every tick)
        self._mask = np.array(params.extrapolate, dtype=float)[:, None]
        self._b0[0, 2] = self._out[0, 2] = -G0_MPS2   # before any frame: level flight at rest
        self.frame: MotionInput | None = None         # the applied frame
        self.arrival_ns = 0
        self.g_local_mps2 = G0_MPS2
        self.flags = 0
        self.host_lost = False
        self.lost_line = ""                  # one line: when and how old, once host_lost latched
        self.pending: MotionInput | None = None       # newest frame received while host_lost
        self.pending_arrival_ns = 0
        self.frames_while_lost = 0
        self.max_age_s = 0.0                 # the oldest the newest frame got while not lost

    # ------------------------------------------------------------------ frames in
    def update(self, m: MotionInput, arrival_ns: int) -> None:
        """A new valid frame (the receiver has checked it) that arrived at ``arrival_ns``."""
        if self.host_lost:
            self.pending, self.pending_arrival_ns = m, arrival_ns
            self.frames_while_lost += 1
            return
        self._apply(m, arrival_ns)

    def _apply(self, m: MotionInput, arrival_ns: int) -> None:
        b0, rate = self._b0, self._rate
        b0[0] = m.f_pilot_B_mps2
        b0[1] = m.omega_B_radps
        b0[2] = m.omega_d1_B_radps2
        b0[3] = m.euler_rad
        rate[1] = m.omega_d1_B_radps2
        try:
            rate[3] = T_euler(m.euler_rad) @ m.omega_B_radps
        except ValueError:      # pitch at +-90 deg: the Euler rates are undefined; hold the attitude
            rate[3] = 0.0
        prev = self.frame
        dt = 0.0 if prev is None or m.seq != prev.seq + 1 else m.t_s - prev.t_s
        if dt > 0.0 and self.params.hold_differences_on_ground and m.flags & FLAG_ON_GROUND:
            dt = 0.0            # on the ground: gear and contact forces step; a difference overshoots
        if dt > 0.0:            # finite differences of consecutive frames (used only where configured)
            np.subtract(m.f_pilot_B_mps2, prev.f_pilot_B_mps2, out=rate[0])
            np.subtract(m.omega_d1_B_radps2, prev.omega_d1_B_radps2, out=rate[2])
            rate[0] /= dt
            rate[2] /= dt
        else:
            rate[0] = 0.0
            rate[2] = 0.0
        if m.flags & FLAG_PAUSED:   # the host's simulation is frozen: nothing moves
            rate[:] = 0.0
        rate *= self._mask
        self.frame, self.arrival_ns = m, arrival_ns
        self.g_local_mps2, self.flags = m.g_local_mps2, m.flags
        np.copyto(self._out, b0)

    def rearm(self) -> bool:
        """Clear a latched host_lost (the motion computer's decision); apply the newest frame that came
        back, if any. True if a frame is now applied."""
        self.host_lost = False
        self.lost_line = ""
        if self.pending is not None:
            self._apply(self.pending, self.pending_arrival_ns)
            self.pending = None
        self.frames_while_lost = 0
        return self.frame is not None

    # ------------------------------------------------------------------ each tick
    def _age_ns(self, now_ns: int) -> int:
        age = now_ns - self.arrival_ns
        if not self.host_lost and self.frame is not None:
            if age > self._lost_ns:
                self.host_lost = True
                self.lost_line = (f"host_lost: no host frame for {age * 1e-6:.1f} ms (window "
                                  f"{self._lost_ns * 1e-6:.1f} ms), last seq {self.frame.seq}")
            elif age * 1e-9 > self.max_age_s:
                self.max_age_s = age * 1e-9
        return age

    def block(self, now_ns: int) -> np.ndarray:
        """This tick's cueing input, a (4, 3) block (rows :data:`ROWS`), written in a reused buffer:
        read it, never keep it. Before the first frame: level flight at rest."""
        out = self._out
        if self.frame is None:
            return out
        age = self._age_ns(now_ns)
        if self.host_lost:
            np.copyto(out, self._b0)
            return out
        h = age * 1e-9
        if h < 0.0:
            h = 0.0
        np.minimum(self._limits_s, h, out=self._h)
        np.multiply(self._rate, self._h_col, out=out)
        np.add(out, self._b0, out=out)
        return out

    def status(self, now_ns: int) -> LinkStatus:
        """ok / late / lost (latched) / waiting, with the newest frame's age at ``now_ns``."""
        if self.frame is None:
            return LinkStatus(WAITING, float("nan"))
        age = self._age_ns(now_ns)
        newest = self.pending_arrival_ns if self.pending is not None else self.arrival_ns
        age_s = (now_ns - newest) * 1e-9 if self.host_lost else age * 1e-9
        if self.host_lost:
            return LinkStatus(LOST, age_s)
        return LinkStatus(LATE if age > self._late_ns else OK, age_s)
