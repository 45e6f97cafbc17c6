"""Workspace-safe, C3-preserving limiting of the cueing reference.

The problem: the filters produce a desired trajectory (x, x', x'', x''') per axis that may leave the
platform's envelope (Table 1 position, velocity, acceleration; the cylinder strokes). Clipping x
would make x' and x'' jump (infinite jerk). Instead the reference is *integrated*: it is the desired
trajectory plus an error state e = (e, e', e'') per axis driven by a correction jerk j_c held over a
tick (a triple integrator, exact). Without limiting j_c is a stable tracking law that keeps e at zero
(so the reference equals the filter output to rounding); when the next state would not be
*viable*, j_c is moved to the nearest value that keeps it viable. Position, velocity and
acceleration of the reference are therefore continuous (they are integrals) and its jerk is the
desired jerk plus a bounded correction.

Viability (one axis, upper side; the lower side is the mirror image). A state (p, v, a) is viable if
the *to-rest braking manoeuvre* - jerk -J_b until the acceleration reaches a_m >= -A, hold, then jerk
+J_b so that v and a reach zero together (the time-optimal stop of a jerk-limited double integrator,
switching function sigma = v + a|a|/(2 J_b)) - keeps the axis inside its limits:

* acceleration: a <= A (the manoeuvre never exceeds the bound it starts inside);
* velocity: the peak velocity v + max(a, 0)^2 / (2 J_b) <= V;
* position: the peak position of the manoeuvre (closed form, :func:`braking_peak`) <= P_hi.

Following the manoeuvre from a viable state keeps every later state viable with the same peak (it is
its own tail), so a jerk that keeps the next state viable always exists: the manoeuvre's own jerk
(to within the tick's discretisation, covered by braking with J_b = J / 2 while the limiter may use
the full J, and by the margins between the viability bounds and the hard bounds). The viable set
is monotone in j (more jerk: higher next p, v, a), so the admissible correction jerks form an
interval [j_lo, j_hi], found by bisection only when the tracking law's jerk falls outside it.

Cylinder strokes couple the axes. Table 1's single-axis ranges cannot all be used at once (a box of
30 % of Table 1 on every axis already shortens a cylinder below its stroke at a corner), so the
strokes are guarded dynamically (:class:`ReferenceLimiter`): the state is *stroke-viable* if the box
spanned by every axis' braking interval (lowest and highest position of its to-rest manoeuvre) keeps
all seven cylinders inside their strokes, by a rigorous Lipschitz bound (:class:`StrokeGuard`). Each
tick the per-axis candidate is accepted if it is stroke-viable; otherwise every axis is limited to
its current braking interval (braking mode), which keeps the next box inside the current one, and
the bound is monotone under inclusion, so the state stays stroke-viable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motionbridge.config import check_range, require
from motionbridge.conventions import R_from_euler


# ---------------------------------------------------------------- braking manoeuvre (closed form)
def braking_peak(p: float, v: float, a: float, jb: float, ab: float) -> float:
    """Highest position reached by the to-rest braking manoeuvre from (p, v, a).

    jerk bound ``jb`` > 0, acceleration bound ``ab`` > 0 (the manoeuvre's deepest deceleration).
    """
    sigma = v + a * abs(a) / (2.0 * jb)
    if sigma <= 0.0:
        if v <= 0.0:
            return p
        # v > 0 and a < 0 decelerating more than needed: release (+jb); v reaches 0 first at t.
        disc = max(a * a - 2.0 * jb * v, 0.0)
        t = (-a - math.sqrt(disc)) / jb
        return p + t * (v + t * (0.5 * a + t * jb / 6.0))
    am = -math.sqrt(0.5 * (a * a + 2.0 * jb * v))
    if am >= -ab:
        t1 = (a - am) / jb
        tc = 0.0
    else:
        am = -ab
        t1 = (a + ab) / jb
        tc = -1.0  # computed below from v1
    p1 = p + t1 * (v + t1 * (0.5 * a - t1 * jb / 6.0))
    v1 = v + t1 * (a - 0.5 * jb * t1)
    if tc < 0.0:
        tc = max((v1 - ab * ab / (2.0 * jb)) / ab, 0.0)
    p2 = p1 + tc * (v1 + 0.5 * am * tc)
    v2 = v1 + am * tc
    t3 = -am / jb
    p3 = p2 + t3 * (v2 + t3 * (0.5 * am + t3 * jb / 6.0))
    return max(p, p3)


def braking_trough(p: float, v: float, a: float, jb: float, ab: float) -> float:
    """Lowest position reached by the to-rest braking manoeuvre (mirror of :func:`braking_peak`)."""
    return -braking_peak(-p, -v, -a, jb, ab)


@dataclass(frozen=True)
class AxisLimits:
    """Limits of one axis of the reference, as offsets from the neutral pose (SI: m or rad).

    ``p_lo``/``p_hi`` may be infinite (an axis without a position bound, e.g. a tilt channel that is
    only rate limited); ``v_max``, ``a_max``, ``j_max`` are symmetric. The braking manoeuvre uses
    ``j_max / 2`` so that the limiter has authority to spare (see the module docstring).
    """

    p_lo: float
    p_hi: float
    v_max: float
    a_max: float
    j_max: float

    def __post_init__(self) -> None:
        for n in ("p_lo", "p_hi"):
            v = getattr(self, n)
            require(isinstance(v, (int, float)) and not math.isnan(v), f"{n} must be a number, got {v!r}")
        require(self.p_lo < 0.0 < self.p_hi, f"position bounds must bracket the neutral pose (0), got "
                                             f"[{self.p_lo!r}, {self.p_hi!r}]")
        check_range("v_max", self.v_max, 0.0, None, lo_open=True)
        check_range("a_max", self.a_max, 0.0, None, lo_open=True)
        check_range("j_max", self.j_max, 0.0, None, lo_open=True)
        # releasing a full deceleration must not overshoot the velocity bound on the other side
        require(self.a_max**2 / self.j_max <= self.v_max,
                f"a_max^2 / j_max must be at most v_max (braking from full acceleration), got "
                f"{self.a_max!r}^2 / {self.j_max!r} = {self.a_max**2 / self.j_max!r} > {self.v_max!r}")

    @property
    def j_brake(self) -> float:
        return 0.5 * self.j_max


def viable_upper(p_hi: float, v_max: float, a_max: float, jb: float, p: float, v: float, a: float) -> bool:
    """Upper-side viability of (p, v, a) (see the module docstring); ``jb`` is the braking jerk."""
    if a > a_max:
        return False
    if v + (a * a / (2.0 * jb) if a > 0.0 else 0.0) > v_max:
        return False
    if p_hi == math.inf:
        return True
    return braking_peak(p, v, a, jb, a_max) <= p_hi


def viable_lower(p_lo: float, v_max: float, a_max: float, jb: float, p: float, v: float, a: float) -> bool:
    """Lower-side viability (mirror of :func:`viable_upper`)."""
    if a < -a_max:
        return False
    if v - (a * a / (2.0 * jb) if a < 0.0 else 0.0) < -v_max:
        return False
    if p_lo == -math.inf:
        return True
    return braking_trough(p, v, a, jb, a_max) >= p_lo


@dataclass(frozen=True)
class TrackingGains:
    """Cascaded, saturated tracking law that returns the error state e to zero after limiting.

    v_ref = -sat(k_p e, v_max/2); a_ref = sat(k_v (v_ref - e'), a_max/2); j = sat(k_a (a_ref - e''), j_max/2).
    Unsaturated it is linear with characteristic polynomial s^3 + k_a s^2 + k_a k_v s + k_a k_v k_p
    (Routh: stable iff k_a > k_p). Units 1/s. Source: designed here, time-scale separation
    k_a > k_v > k_p about 3x each; tests/test_cueing_limiter.py checks the return to zero.
    """

    k_p: float = 4.0
    k_v: float = 12.0
    k_a: float = 40.0

    def __post_init__(self) -> None:
        for n in ("k_p", "k_v", "k_a"):
            check_range(n, getattr(self, n), 0.0, 1000.0, lo_open=True)
        require(self.k_a > self.k_p, f"k_a must exceed k_p for stability, got k_a {self.k_a!r}, k_p {self.k_p!r}")


def _sat(x: float, m: float) -> float:
    return m if x > m else (-m if x < -m else x)


class AxisLimiter:
    """One axis: reference = desired + error chain, with a viability-constrained correction jerk.

    It owns the error state (e, e', e'') and counters; :meth:`propose` computes the correction jerk
    for a tick without changing anything, :meth:`commit` applies it. All arithmetic is scalar.
    """

    __slots__ = ("lim", "gains", "dt", "e", "ev", "ea", "acted", "infeasible", "_g1", "_g2", "_g3", "_base",
                 "_d_a", "_d_a_next", "_absorbed", "_step", "_d_a0", "_tol_p", "_tol_v")

    def __init__(self, lim: AxisLimits, gains: TrackingGains, dt_s: float) -> None:
        self.lim = lim
        self.gains = gains
        self.dt = float(dt_s)
        self.e = self.ev = self.ea = 0.0
        self.acted = 0
        self.infeasible = 0
        dt = self.dt
        self._g1, self._g2, self._g3 = dt**3 / 6.0, dt**2 / 2.0, dt
        self._base = (0.0, 0.0, 0.0)
        self._d_a = 0.0  # desired acceleration at the current tick
        self._d_a_next = 0.0
        self._absorbed = 0.0
        self._step = 0.0
        self._d_a0 = 0.0
        self._tol_p = 1e-5
        self._tol_v = 1e-6

    def reset(self) -> None:
        self.e = self.ev = self.ea = 0.0
        self._d_a = self._d_a_next = self._absorbed = self._step = self._d_a0 = 0.0

    @property
    def error(self) -> tuple[float, float, float]:
        return self.e, self.ev, self.ea

    def nominal_jerk(self, e: float | None = None, ev: float | None = None, ea: float | None = None) -> float:
        g, lim = self.gains, self.lim
        e = self.e if e is None else e
        ev = self.ev if ev is None else ev
        ea = self.ea if ea is None else ea
        v_ref = -_sat(g.k_p * e, 0.5 * lim.v_max)
        a_ref = _sat(g.k_v * (v_ref - ev), 0.5 * lim.a_max)
        return _sat(g.k_a * (a_ref - ea), lim.j_brake)

    def propose(self, d_next, d_jerk: float, p_lo: float | None = None, p_hi: float | None = None,
                d_now_a: float | None = None):
        """Correction jerk for this tick towards the desired next state ``d_next`` = (p, v, a).

        Returns ``(j, next_state, acted, feasible)``; ``p_lo``/``p_hi`` narrow the position bounds
        for this tick (the stroke guard's braking mode). A desired acceleration that changes faster
        than ``j_max`` (a step in a classical washout's acceleration, an extreme input step) is
        absorbed into the error state (then tracked back), so the reference's jerk stays bounded.
        """
        dt = self.dt
        e, ev, ea = self.e, self.ev, self.ea
        # A desired acceleration with input feedthrough (the classical washout) jumps at the tick
        # start when the input does: ``d_now_a`` is the desired acceleration now, with the new input.
        # The jump goes into the error state at once, so the reference acceleration does not jump.
        d_a0 = self._d_a if d_now_a is None else float(d_now_a)
        self._step = d_a0 - self._d_a
        self._d_a0 = d_a0
        ea = ea - self._step
        da = d_next[2] - d_a0
        cap = self.lim.j_max * dt
        absorbed = 0.0
        if da > cap:
            absorbed = da - cap
        elif da < -cap:
            absorbed = da + cap
        # the excess enters as an extra constant jerk over this tick (so p, v, a stay one consistent
        # constant-jerk step): j_abs = -absorbed / dt
        jab = -absorbed / dt
        self._absorbed = jab
        self._d_a_next = d_next[2]
        g1, g2, g3 = self._g1, self._g2, self._g3
        bp = d_next[0] + e + dt * ev + 0.5 * dt * dt * ea + g1 * jab
        bv = d_next[1] + ev + dt * ea + g2 * jab
        ba = d_next[2] + ea + g3 * jab
        ea = ea - absorbed  # what the tracking law sees
        self._base = (bp, bv, ba)
        lim = self.lim
        hi = lim.p_hi if p_hi is None else min(lim.p_hi, p_hi)
        lo = lim.p_lo if p_lo is None else max(lim.p_lo, p_lo)
        vm, am, jb = lim.v_max, lim.a_max, lim.j_brake
        j = self.nominal_jerk(e, ev, ea)
        if absorbed != 0.0:
            j = _sat(j, self.lim.j_max)
        up = viable_upper(hi, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
        low = viable_lower(lo, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
        if up and low:
            return j, (bp + g1 * j, bv + g2 * j, ba + g3 * j), absorbed != 0.0, True
        # search range: the jerks that keep the next acceleration inside [-a_max, a_max] (the closed
        # forms are valid and monotone in j there), with authority to spare
        js = 2.0 * lim.j_max + abs(d_jerk) + abs(j) + (abs(ba) + am) / dt
        j_min = max(-js, (-am - ba) / g3)
        j_max = min(js, (am - ba) / g3)
        if j_min > j_max:  # acceleration outside its bound (cannot happen from a viable state)
            j = j_min if ba > 0.0 else j_max
        elif not up:
            a_j, b_j = j_min, min(max(j, j_min), j_max)  # viable_upper decreases in j: its largest viable j
            if viable_upper(hi, vm, am, jb, bp + g1 * b_j, bv + g2 * b_j, ba + g3 * b_j):
                a_j = b_j
            elif viable_upper(hi, vm, am, jb, bp + g1 * a_j, bv + g2 * a_j, ba + g3 * a_j):
                for _ in range(40):
                    mid = 0.5 * (a_j + b_j)
                    if viable_upper(hi, vm, am, jb, bp + g1 * mid, bv + g2 * mid, ba + g3 * mid):
                        a_j = mid
                    else:
                        b_j = mid
            j = a_j
        else:
            a_j, b_j = min(max(j, j_min), j_max), j_max
            if viable_lower(lo, vm, am, jb, bp + g1 * a_j, bv + g2 * a_j, ba + g3 * a_j):
                b_j = a_j
            elif viable_lower(lo, vm, am, jb, bp + g1 * b_j, bv + g2 * b_j, ba + g3 * b_j):
                for _ in range(40):
                    mid = 0.5 * (a_j + b_j)
                    if viable_lower(lo, vm, am, jb, bp + g1 * mid, bv + g2 * mid, ba + g3 * mid):
                        b_j = mid
                    else:
                        a_j = mid
            j = b_j
        nxt = (bp + g1 * j, bv + g2 * j, ba + g3 * j)
        # feasible up to the discretisation allowance: a braking phase that would switch mid-tick
        # is followed one tick late, which can lift the braking peak by about j_b dt^3 (1e-7 m at
        # 1 kHz); the margins between these bounds and the hard ones (Table 1) cover it many times
        tol_p, tol_v = self._tol_p, self._tol_v
        ok = (viable_upper(hi + tol_p, vm + tol_v, am + 1e-9, jb, *nxt)
              and viable_lower(lo - tol_p, vm + tol_v, am + 1e-9, jb, *nxt))
        return j, nxt, True, ok

    def tick_jerk(self, j: float, d_next_a: float) -> float:
        """Mean jerk of the reference over this tick for correction ``j``: (a_next - a_now) / dt,
        from the filter's exact accelerations at both ends, the absorbed excess and j."""
        return (d_next_a - self._d_a0) / self.dt + self._absorbed + j

    def commit(self, j: float, acted: bool, feasible: bool) -> None:
        dt = self.dt
        e, ev, ea = self.e, self.ev, self.ea - self._step
        self._d_a = self._d_a_next
        g1, g2, g3 = self._g1, self._g2, self._g3
        j = j + self._absorbed
        self.e = e + dt * ev + 0.5 * dt * dt * ea + g1 * j
        self.ev = ev + dt * ea + g2 * j
        self.ea = ea + g3 * j
        self.acted += int(acted)
        self.infeasible += int(not feasible)

    def braking_interval(self, p: float, v: float, a: float) -> tuple[float, float]:
        """[lowest, highest] position of the to-rest braking manoeuvre from (p, v, a)."""
        jb, am = self.lim.j_brake, self.lim.a_max
        return braking_trough(p, v, a, jb, am), braking_peak(p, v, a, jb, am)


# ---------------------------------------------------------------- cylinder strokes
class StrokeGuard:
    """Checks that a box of poses keeps all seven cylinders inside their strokes (less a margin).

    For a box with centre c and half-widths w every leg length obeys
    ``|L_i(x) - L_i(c)| <= sum(w_xyz) + |c_i| sum(w_angles)``: the leg vector p + R c_i - b_i moves by
    at most the translation (2-norm <= 1-norm) plus the top joint's displacement |c_i| ||R - R_c||,
    and R = Rz Ry Rx changes by at most the sum of the three angle changes in operator norm (each
    factor is a rotation about a unit axis). The bound is linear in w, so the test is monotone: a box
    inside a box that passes also passes - which is what makes the limiter's braking mode safe.
    Geometry: a ``PlatformGeometry`` (joints, ``min_length_m``, ``max_length_m``, ``stroke_margin_m``).
    """

    def __init__(self, geom, margin_m: float | None = None) -> None:
        self.margin_m = float(geom.stroke_margin_m if margin_m is None else margin_m)
        check_range("margin_m", self.margin_m, 0.0, 0.5)
        self._base = np.vstack([geom.base_joints_B_m, geom.mid_base_B_m[None, :]])
        self._top = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m[None, :]])
        self._radius = np.linalg.norm(self._top, axis=1)
        self.length_min_m = np.asarray(geom.min_length_m, dtype=float) + self.margin_m
        self.length_max_m = np.asarray(geom.max_length_m, dtype=float) - self.margin_m

    def lengths(self, pose_abs) -> np.ndarray:
        """Joint-to-joint lengths of the seven cylinders (outer six, then the middle one)."""
        x = np.asarray(pose_abs, dtype=float)
        R = R_from_euler(x[3:])
        l = x[:3] + self._top @ R.T - self._base
        return np.sqrt(np.einsum("ij,ij->i", l, l))

    def box_margin_m(self, lo_abs, hi_abs) -> float:
        """Smallest distance (m) of any cylinder from its usable range over the box (negative: unsafe)."""
        lo = np.asarray(lo_abs, dtype=float)
        hi = np.asarray(hi_abs, dtype=float)
        c = 0.5 * (lo + hi)
        w = 0.5 * (hi - lo)
        L = self.lengths(c)
        bound = float(w[0] + w[1] + w[2]) + self._radius * float(w[3] + w[4] + w[5])
        return float(min(np.min(L - bound - self.length_min_m), np.min(self.length_max_m - L - bound)))
