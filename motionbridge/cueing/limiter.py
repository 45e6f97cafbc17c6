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

Implementation: compiled functions (numba) over named records - :func:`limiter_params_dtype` (the
limits and gains of n axes), :func:`limiter_state_dtype` (their error states and counters),
:class:`Proposal` (one axis' candidate for a tick) and :data:`STROKE_GUARD` - called by the cueing tick
(:mod:`motionbridge.cueing.mca`); :class:`AxisLimiter` and :class:`StrokeGuard` are thin Python
wrappers over the same functions (the tests drive them one axis at a time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.config import check_range, require
from motionbridge.cueing.frames import rotation

# discretisation allowance of the feasibility verdict (see :func:`propose`)
TOL_P_M = 1e-5
TOL_V_MPS = 1e-6
TOL_A_MPS2 = 1e-9


# ---------------------------------------------------------------- braking manoeuvre (closed form)
@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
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


@njit(cache=True, error_model="numpy")
def viable_upper(p_hi: float, v_max: float, a_max: float, jb: float, p: float, v: float, a: float) -> bool:
    """Upper-side viability of (p, v, a) (see the module docstring); ``jb`` is the braking jerk."""
    if a > a_max:
        return False
    if v + (a * a / (2.0 * jb) if a > 0.0 else 0.0) > v_max:
        return False
    if p_hi == math.inf:
        return True
    return braking_peak(p, v, a, jb, a_max) <= p_hi


@njit(cache=True, error_model="numpy")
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


# ---------------------------------------------------------------- records
# The records are numpy structured scalars (np.record): named fields, one argument for compiled code.
# (A NamedTuple crossing from Python into numba is typed field by field in Python, ~0.5 us a field;
# a structured array is typed at once from its dtype.) A record is element 0 of a one-element array
# of its dtype: ``rec = make(...)[0]`` is a view, so a compiled function that changes a field changes
# the array.
def limiter_params_dtype(n: int) -> np.dtype:
    """Limits of n axes (fields (n,), as :class:`AxisLimits`), the shared tracking gains, the step."""
    return np.dtype((np.record, [("p_lo", "f8", (n,)), ("p_hi", "f8", (n,)), ("v_max", "f8", (n,)),
                                 ("a_max", "f8", (n,)),
                                 ("j_max", "f8", (n,)),  # the braking manoeuvre uses j_max / 2
                                 ("k_p", "f8"), ("k_v", "f8"), ("k_a", "f8"), ("dt_s", "f8")]))


def limiter_params(limits, gains: TrackingGains, dt_s: float) -> np.ndarray:
    """The (1,) array of the :func:`limiter_params_dtype` record of a sequence of :class:`AxisLimits`."""
    rec = np.zeros(1, dtype=limiter_params_dtype(len(limits)))
    for name in ("p_lo", "p_hi", "v_max", "a_max", "j_max"):
        rec[name][0] = [getattr(lim, name) for lim in limits]
    rec["k_p"], rec["k_v"], rec["k_a"], rec["dt_s"] = gains.k_p, gains.k_v, gains.k_a, dt_s
    return rec


def limiter_state_dtype(n: int) -> np.dtype:
    """Per axis: the error state (e, e', e'') between reference and desired, the desired acceleration
    at the current tick, and how many ticks the limiter acted / found no viable jerk."""
    return np.dtype((np.record, [("e", "f8", (n,)), ("e_d1", "f8", (n,)), ("e_d2", "f8", (n,)),
                                 ("d_a", "f8", (n,)), ("acted", "i8", (n,)), ("infeasible", "i8", (n,))]))


def limiter_state(n: int) -> np.ndarray:
    """The (1,) array of a zero :func:`limiter_state_dtype` record."""
    return np.zeros(1, dtype=limiter_state_dtype(n))


class Proposal(NamedTuple):
    """One axis' candidate for a tick (:func:`propose`), applied by :func:`commit`."""

    j: float  # correction jerk
    p: float  # next reference offset (p, v, a)
    v: float
    a: float
    acted: bool  # the correction is not the tracking law's own (limited, or an absorbed step)
    feasible: bool  # the next state is viable (to the discretisation allowance)
    d_a0: float  # desired acceleration now, with this tick's input
    a_step: float  # its jump at the tick start (absorbed into the error at once)
    j_absorbed: float  # extra constant jerk over the tick absorbing a too fast desired acceleration
    d_a_next: float  # desired acceleration at the next tick


# ---------------------------------------------------------------- one axis, one tick
@njit(cache=True, error_model="numpy")
def sat(x: float, m: float) -> float:
    return m if x > m else (-m if x < -m else x)


@njit(cache=True, error_model="numpy")
def nominal_jerk(lp, k: int, e: float, ev: float, ea: float) -> float:
    """The tracking law of :class:`TrackingGains` on axis ``k`` for the error (e, e', e'')."""
    v_ref = -sat(lp.k_p * e, 0.5 * lp.v_max[k])
    a_ref = sat(lp.k_v * (v_ref - ev), 0.5 * lp.a_max[k])
    return sat(lp.k_a * (a_ref - ea), 0.5 * lp.j_max[k])


@njit(cache=True, error_model="numpy")
def propose(lp, ls, k: int, d_p: float, d_v: float, d_a: float, d_jerk: float,
            d_now_a: float, p_lo: float, p_hi: float) -> Proposal:
    """Correction jerk of axis ``k`` for this tick towards the desired next state (d_p, d_v, d_a);
    changes nothing (:func:`commit` applies it).

    ``d_jerk`` is the desired jerk now, ``d_now_a`` the desired acceleration now with this tick's
    input; ``p_lo``/``p_hi`` narrow the position bounds for this tick (the stroke guard's braking
    mode; -inf/inf: none). A desired acceleration that changes faster than ``j_max`` (a step in a
    classical washout's acceleration, an extreme input step) is absorbed into the error state (then
    tracked back), so the reference's jerk stays bounded.
    """
    dt = lp.dt_s
    g1, g2, g3 = dt**3 / 6.0, dt**2 / 2.0, dt  # a constant jerk's effect on (p, v, a) over a tick
    e, ev, ea = ls.e[k], ls.e_d1[k], ls.e_d2[k]
    # A desired acceleration with input feedthrough (the classical washout) jumps at the tick start
    # when the input does: the jump goes into the error state at once, so the reference acceleration
    # does not jump.
    a_step = d_now_a - ls.d_a[k]
    ea = ea - a_step
    da = d_a - d_now_a
    cap = lp.j_max[k] * dt
    absorbed = 0.0
    if da > cap:
        absorbed = da - cap
    elif da < -cap:
        absorbed = da + cap
    # the excess enters as an extra constant jerk over this tick (so p, v, a stay one consistent
    # constant-jerk step)
    jab = -absorbed / dt
    bp = d_p + e + dt * ev + 0.5 * dt * dt * ea + g1 * jab
    bv = d_v + ev + dt * ea + g2 * jab
    ba = d_a + ea + g3 * jab
    ea = ea - absorbed  # what the tracking law sees
    hi = min(lp.p_hi[k], p_hi)
    lo = max(lp.p_lo[k], p_lo)
    vm, am, jb = lp.v_max[k], lp.a_max[k], 0.5 * lp.j_max[k]
    j = nominal_jerk(lp, k, e, ev, ea)
    if absorbed != 0.0:
        j = sat(j, lp.j_max[k])
    up = viable_upper(hi, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
    low = viable_lower(lo, vm, am, jb, bp + g1 * j, bv + g2 * j, ba + g3 * j)
    if up and low:
        return Proposal(j, bp + g1 * j, bv + g2 * j, ba + g3 * j, absorbed != 0.0, True, d_now_a, a_step, jab, d_a)
    # search range: the jerks that keep the next acceleration inside [-a_max, a_max] (the closed
    # forms are valid and monotone in j there), with authority to spare; the viable set is an
    # interval in j, found by bisection
    js = 2.0 * lp.j_max[k] + abs(d_jerk) + abs(j) + (abs(ba) + am) / dt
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
    n_p, n_v, n_a = bp + g1 * j, bv + g2 * j, ba + g3 * j
    # feasible up to the discretisation allowance: a braking phase that would switch mid-tick
    # is followed one tick late, which can lift the braking peak by about j_b dt^3 (1e-7 m at
    # 1 kHz); the margins between these bounds and the hard ones (Table 1) cover it many times
    ok = (viable_upper(hi + TOL_P_M, vm + TOL_V_MPS, am + TOL_A_MPS2, jb, n_p, n_v, n_a)
          and viable_lower(lo - TOL_P_M, vm + TOL_V_MPS, am + TOL_A_MPS2, jb, n_p, n_v, n_a))
    return Proposal(j, n_p, n_v, n_a, True, ok, d_now_a, a_step, jab, d_a)


@njit(cache=True, error_model="numpy")
def tick_jerk(lp, prop: Proposal, d_next_a: float) -> float:
    """Mean jerk of the reference over this tick for the proposal: (a_next - a_now) / dt, from the
    filter's exact accelerations at both ends, the absorbed excess and the correction."""
    return (d_next_a - prop.d_a0) / lp.dt_s + prop.j_absorbed + prop.j


@njit(cache=True, error_model="numpy")
def commit(lp, ls, k: int, prop: Proposal) -> None:
    """Advance axis ``k``'s error state by one tick of the proposal's correction jerk (exact)."""
    dt = lp.dt_s
    g1, g2, g3 = dt**3 / 6.0, dt**2 / 2.0, dt
    e, ev, ea = ls.e[k], ls.e_d1[k], ls.e_d2[k] - prop.a_step
    ls.d_a[k] = prop.d_a_next
    j = prop.j + prop.j_absorbed
    ls.e[k] = e + dt * ev + 0.5 * dt * dt * ea + g1 * j
    ls.e_d1[k] = ev + dt * ea + g2 * j
    ls.e_d2[k] = ea + g3 * j
    if prop.acted:
        ls.acted[k] += 1
    if not prop.feasible:
        ls.infeasible[k] += 1


@njit(cache=True, error_model="numpy")
def braking_interval(lp, k: int, p: float, v: float, a: float) -> tuple[float, float]:
    """[lowest, highest] position of axis ``k``'s to-rest braking manoeuvre from (p, v, a)."""
    jb, am = 0.5 * lp.j_max[k], lp.a_max[k]
    return braking_trough(p, v, a, jb, am), braking_peak(p, v, a, jb, am)


class AxisLimiter:
    """One axis: reference = desired + error chain, with a viability-constrained correction jerk
    (:func:`propose`, :func:`tick_jerk`, :func:`commit` on a one-axis record)."""

    def __init__(self, lim: AxisLimits, gains: TrackingGains, dt_s: float) -> None:
        self.lim = lim
        self.gains = gains
        self.dt = float(dt_s)
        self.params = limiter_params([lim], gains, dt_s)[0]
        self.state = limiter_state(1)[0]

    @property
    def error(self) -> tuple[float, float, float]:
        s = self.state
        return float(s.e[0]), float(s.e_d1[0]), float(s.e_d2[0])

    def set_error(self, e: float, e_d1: float, e_d2: float, d_a: float = 0.0) -> None:
        """Put the axis in the error state (e, e', e'') with desired acceleration ``d_a`` now."""
        s = self.state
        s.e[0], s.e_d1[0], s.e_d2[0], s.d_a[0] = e, e_d1, e_d2, d_a

    @property
    def acted(self) -> int:
        return int(self.state.acted[0])

    @property
    def infeasible(self) -> int:
        return int(self.state.infeasible[0])

    def propose(self, d_next, d_jerk: float, p_lo: float | None = None, p_hi: float | None = None,
                d_now_a: float | None = None) -> Proposal:
        """:func:`propose` towards ``d_next`` = (p, v, a); ``d_now_a`` None: the desired acceleration
        does not jump at the tick start."""
        return propose(self.params, self.state, 0, float(d_next[0]), float(d_next[1]), float(d_next[2]),
                       float(d_jerk), float(self.state.d_a[0] if d_now_a is None else d_now_a),
                       -math.inf if p_lo is None else float(p_lo), math.inf if p_hi is None else float(p_hi))

    def tick_jerk(self, prop: Proposal, d_next_a: float) -> float:
        return tick_jerk(self.params, prop, float(d_next_a))

    def commit(self, prop: Proposal) -> None:
        commit(self.params, self.state, 0, prop)

    def braking_interval(self, p: float, v: float, a: float) -> tuple[float, float]:
        return braking_interval(self.params, 0, float(p), float(v), float(a))


# ---------------------------------------------------------------- cylinder strokes
# the seven cylinders (outer six, then the middle one) for :func:`box_margin`
STROKE_GUARD = np.dtype((np.record, [
    ("base_B_m", "f8", (7, 3)),  # base joints in B
    ("top_C_m", "f8", (7, 3)),  # top joints in C
    ("top_radius_m", "f8", (7,)),  # |top joint|
    ("length_min_m", "f8", (7,)),  # usable joint-to-joint length range (the margin taken off)
    ("length_max_m", "f8", (7,)),
]))


@njit(cache=True, error_model="numpy")
def leg_lengths(g, pose) -> np.ndarray:
    """Joint-to-joint lengths |p + R(beta) c_i - b_i| of the seven cylinders at the absolute pose."""
    R = rotation(pose[3], pose[4], pose[5])
    out = np.empty(7)
    for i in range(7):
        s = 0.0
        for r in range(3):
            l_r = pose[r] + R[r, 0] * g.top_C_m[i, 0] + R[r, 1] * g.top_C_m[i, 1] + R[r, 2] * g.top_C_m[i, 2] \
                - g.base_B_m[i, r]
            s += l_r * l_r
        out[i] = math.sqrt(s)
    return out


@njit(cache=True, error_model="numpy")
def box_margin(g, lo_abs, hi_abs) -> float:
    """Smallest distance (m) of any cylinder from its usable range over the box of poses
    [lo_abs, hi_abs] (negative: unsafe), by the Lipschitz bound of :class:`StrokeGuard`."""
    c = 0.5 * (lo_abs + hi_abs)
    w = 0.5 * (hi_abs - lo_abs)
    L = leg_lengths(g, c)
    w_translation = w[0] + w[1] + w[2]
    w_rotation = w[3] + w[4] + w[5]
    margin = math.inf
    for i in range(7):
        bound = w_translation + g.top_radius_m[i] * w_rotation
        margin = min(margin, L[i] - bound - g.length_min_m[i], g.length_max_m[i] - L[i] - bound)
    return margin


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
        base = np.ascontiguousarray(np.vstack([geom.base_joints_B_m, geom.mid_base_B_m[None, :]]), dtype=float)
        top = np.ascontiguousarray(np.vstack([geom.top_joints_C_m, geom.mid_top_C_m[None, :]]), dtype=float)
        self.length_min_m = np.asarray(geom.min_length_m, dtype=float) + self.margin_m
        self.length_max_m = np.asarray(geom.max_length_m, dtype=float) - self.margin_m
        rec = np.zeros(1, dtype=STROKE_GUARD)
        rec["base_B_m"], rec["top_C_m"], rec["top_radius_m"] = base, top, np.linalg.norm(top, axis=1)
        rec["length_min_m"], rec["length_max_m"] = self.length_min_m, self.length_max_m
        self.record = rec[0]  # (a STROKE_GUARD record)

    def lengths(self, pose_abs) -> np.ndarray:
        """Joint-to-joint lengths of the seven cylinders (outer six, then the middle one)."""
        return leg_lengths(self.record, np.asarray(pose_abs, dtype=float))

    def box_margin_m(self, lo_abs, hi_abs) -> float:
        """Smallest distance (m) of any cylinder from its usable range over the box (negative: unsafe)."""
        return float(box_margin(self.record, np.asarray(lo_abs, dtype=float), np.asarray(hi_abs, dtype=float)))
