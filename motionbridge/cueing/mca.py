"""The motion cueing pipeline: aircraft motion in, a C3 platform pose reference out (paper section 4.1).

One tick (``MotionCueing.step``), all SI, aerospace axes (x fwd, y right, z down):

1. Validate the input (finite, right shapes). A bad input raises ``ValueError`` naming the field and
   changes nothing: :attr:`MotionCueing.last_reference` is the last safe reference.
2. Gravity. The specific force at the pilot station is f = a - g; in level flight f = (0, 0, -g).
   The translational channel gets the kinematic acceleration ``a_B = f_B + R(beta_A)^T g_I`` - gravity
   added back in body axes with the *aircraft's* attitude, so level flight, a steady climb and a
   steady turn give zero input and nothing is left for the high-pass to wash out. The tilt channel
   gets the specific force itself (f_x, f_y): its sustained part is what tilting reproduces through
   gravity (a steady climb presses the pilot back into the seat, and the cab is tilted nose-up).
3. Scaling, eq 48 (corrected, :mod:`motionbridge.cueing.scaling`), per channel.
4. Frame transformation, eqs 49-51. Translation: ``a_I = R(beta_S) a_B`` with the platform's current
   attitude beta_S (the paper's R_IB = R_BC). Rotation: Euler accelerations of the platform frame,
   ``beta_S'' = T'(beta_S, beta_S') omega + T(beta_S) omega'`` (eq 49 with eq 50 and the corrected
   eq 51, :func:`motionbridge.conventions.T_euler_d1`); ``rotation_transform = "body"`` uses omega'.
5. Filters: eq 52 high-pass per translational and rotational axis; eq 54 tilt coordination per
   tilt axis, pitch from +f_x, roll from -f_y (eq 53's signs, derived in docs/cueing.md: a rightward
   specific force rolls the cab left-wing-down so that gravity in the cab pulls the pilot left, i.e.
   the seat pushes him right, as the sustained acceleration would). The classical washout
   (``algorithm = "classical"``) swaps in Reid & Nahon's filters.
6. Engage/disengage fade (:mod:`motionbridge.cueing.fade`) multiplies the desired offsets.
7. Tilt rate limit (jerk domain, :class:`~motionbridge.cueing.limiter.AxisLimiter` with only rate,
   acceleration and jerk bounds), then tilt joins the rotational channel (angle, rate, acceleration
   and jerk added: the paper's "integrated three times along with" the rotational high-pass).
8. Workspace limiter (:class:`ReferenceLimiter`): Table 1 position/velocity/acceleration per axis
   and the cylinder strokes, C3-preserving; counts when it acts.
9. Output: :class:`PoseReference`, absolute pose (neutral + offset) and Euler-angle derivatives.

One implementation, compiled (numba; a tick in Python would cost ~0.5 ms, mostly the limiter's
bisections): :func:`cueing_tick` calls the pieces of :mod:`~motionbridge.cueing.filters`
(:func:`filter_step` on the stacked filter bank), :mod:`~motionbridge.cueing.scaling`,
:mod:`~motionbridge.cueing.frames`, :mod:`~motionbridge.cueing.fade` and
:mod:`~motionbridge.cueing.limiter` over named numpy records (:func:`cueing_record_dtype`: the parameters,
built once; :func:`cueing_state_dtype`: everything a tick advances). :class:`MotionCueing` holds them.
Under ``NUMBA_DISABLE_JIT=1`` the same functions run as Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.conventions import G0_MPS2
from motionbridge.cueing.fade import Fade, fade_state, faded, is_full
from motionbridge.cueing.filters import (
    c3_highpass,
    classical_highpass2,
    classical_highpass3,
    classical_lowpass2,
    tilt_lowpass,
)
from motionbridge.cueing.frames import euler_rate_transform, euler_rate_transform_d1, pitch_is_singular, rotation
from motionbridge.cueing.limiter import (
    STROKE_GUARD,
    AxisLimits,
    Proposal,
    StrokeGuard,
    TrackingGains,
    braking_interval,
    box_margin,
    commit,
    limiter_params,
    limiter_params_dtype,
    limiter_state,
    limiter_state_dtype,
    propose,
    tick_jerk,
)
from motionbridge.cueing.params import CHANNELS, CueingParams
from motionbridge.cueing.scaling import SCALING, scale_channel, scaling_record
from motionbridge.platform.limits import TABLE1, Envelope


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@njit(cache=True, error_model="numpy")
def all_finite(a: np.ndarray) -> bool:
    """No NaN or infinity in ``a`` (np.isfinite(a).all() costs ~10x more on a (4, 6) block)."""
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


_INPUT_FIELDS = ("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad")


@dataclass(frozen=True, eq=False)
class CueingInput:
    """One tick of aircraft motion at the pilot station (body axes, SI).

    ``f_pilot_B_mps2`` specific force, ``omega_B_radps`` body rates (p, q, r), ``omega_d1_B_radps2``
    body angular accelerations, ``euler_rad`` aircraft attitude (phi, theta, psi).
    """

    f_pilot_B_mps2: np.ndarray
    omega_B_radps: np.ndarray
    omega_d1_B_radps2: np.ndarray
    euler_rad: np.ndarray

    def __post_init__(self) -> None:
        # one read-only (4, 3) copy whose rows are the fields (the cueing tick takes it whole);
        # the checks and their messages are per field, in field order
        rows = []
        for name in _INPUT_FIELDS:
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (3,):
                raise ValueError(f"{name} must have 3 entries, got shape {a.shape}")
            v = a.tolist()
            if not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
                raise ValueError(f"{name} must be finite, got {v}")
            rows.append(v)
        block = np.array(rows)
        block.setflags(write=False)
        for i, name in enumerate(_INPUT_FIELDS):
            object.__setattr__(self, name, block[i])

    @property
    def block(self) -> np.ndarray:
        """The (4, 3) read-only block whose rows are the fields (f, omega, omega_d1, euler)."""
        return self.f_pilot_B_mps2.base

    @classmethod
    def from_block(cls, block) -> "CueingInput":
        """The input whose rows are a (4, 3) float block (f, omega, omega_d1, euler: the fields' order);
        a bad block raises the ValueError naming the first bad field."""
        b = np.asarray(block, dtype=float)
        if b.shape != (4, 3):
            raise ValueError(f"a cueing input block must have shape (4, 3), got {b.shape}")
        return cls(b[0], b[1], b[2], b[3])

    @classmethod
    def level(cls) -> "CueingInput":
        """Straight and level, unaccelerated: f = (0, 0, -g), no rotation."""
        return cls(np.array([0.0, 0.0, -G0_MPS2]), np.zeros(3), np.zeros(3), np.zeros(3))


class PoseReference(NamedTuple):
    """The platform pose reference for one tick: pose of C in B and its first three derivatives.

    Each (6,) = (x, y, z, phi, theta, psi), SI, z down, absolute (neutral pose plus the cueing
    offset); derivatives are of the Euler angles (not body rates). ``x_d3`` is the jerk applied from
    this tick to the next (the I&I controller's feed-forward). Built by :meth:`checked` from
    anything array-like (read-only (6,) float rows, refused unless finite); the cueing's tick builds it
    from its own checked (4, 6) output (a NamedTuple: one is built every tick).
    """

    x: np.ndarray
    x_d1: np.ndarray
    x_d2: np.ndarray
    x_d3: np.ndarray

    @classmethod
    def checked(cls, x, x_d1, x_d2, x_d3) -> "PoseReference":
        """The reference of four 6-vectors: one read-only (4, 6) copy whose rows are the fields; a
        ValueError names the first field that is not 6 finite numbers."""
        names = ("x", "x_d1", "x_d2", "x_d3")
        try:
            block = np.array([x, x_d1, x_d2, x_d3], dtype=float)
        except (ValueError, TypeError):
            block = None
        if block is None or block.shape != (4, 6) or not all_finite(block):
            for name, v in zip(names, (x, x_d1, x_d2, x_d3)):
                a = np.asarray(v, dtype=float)
                if a.shape != (6,) or not np.isfinite(a).all():
                    raise ValueError(f"PoseReference.{name} must be 6 finite numbers, got {a.tolist()}")
        return cls.of_block(block)

    @classmethod
    def of_block(cls, block: np.ndarray) -> "PoseReference":
        """The reference whose fields are the rows of a finite (4, 6) float array (made read-only here)."""
        block.setflags(write=False)
        return cls(block[0], block[1], block[2], block[3])


@dataclass
class CueingCounters:
    """How often each safeguard acted (ticks), since construction."""

    ticks: int = 0
    any_limited: int = 0
    workspace_limited: list[int] = field(default_factory=lambda: [0] * 6)
    tilt_rate_limited: list[int] = field(default_factory=lambda: [0, 0])
    stroke_braking: int = 0
    infeasible: int = 0
    rejected_inputs: int = 0

    def as_dict(self) -> dict:
        return {
            "ticks": self.ticks,
            "workspace_limited_ticks": self.any_limited,
            "workspace_limited": dict(zip(CHANNELS, self.workspace_limited)),
            "tilt_rate_limited": {"roll": self.tilt_rate_limited[0], "pitch": self.tilt_rate_limited[1]},
            "stroke_braking": self.stroke_braking,
            "infeasible": self.infeasible,
            "rejected_inputs": self.rejected_inputs,
        }


# ---------------------------------------------------------------- records
# numpy records (named fields, one argument for compiled code; see motionbridge.cueing.limiter)
def filter_bank_dtype(n: int) -> np.dtype:
    """The desired offsets of one algorithm: 6 axis chains and 2 tilt chains (roll, pitch), stacked into
    one block-diagonal discrete system of order n (z' = Ad z + Bd u; rows 4 k .. 4 k + 3 of C z + D u
    are the position, velocity, acceleration and jerk of chain k)."""
    return np.dtype((np.record, [("Ad", "f8", (n, n)), ("Bd", "f8", (n, 8)), ("C", "f8", (32, n)),
                                 ("D", "f8", (32, 8))]))


# the limiters of the cueing: the six workspace axes (x, y, z, phi, theta, psi), then the two tilt
# rate limiters (roll, pitch), in one limiter record of 8 axes
N_WORKSPACE = 6
TILT_ROLL, TILT_PITCH = 6, 7


def cueing_record_dtype(n: int) -> np.dtype:
    """The parameters of one :class:`MotionCueing` (built once) for a filter bank of order n."""
    return np.dtype((np.record, [
        ("neutral", "f8", (6,)),  # absolute neutral pose
        ("scaling", SCALING),
        ("filters", filter_bank_dtype(n)),
        ("limits", limiter_params_dtype(8)),  # N_WORKSPACE, TILT_ROLL, TILT_PITCH
        ("guard", STROKE_GUARD),
        ("has_guard", "?"),
        ("euler_transform", "?"),  # rotation_transform "euler" (eq 49) or "body"
    ]))


def cueing_state_dtype(n: int) -> np.dtype:
    """Everything a tick advances."""
    return np.dtype((np.record, [
        ("z", "f8", (n,)),  # the stacked filter state
        ("ref", "f8", (3, 6)),  # reference offsets (p, v, a) at the current tick
        ("tilt", "f8", (3, 2)),  # rate-limited tilt (roll, pitch): angle, rate, acceleration
        ("limiters", limiter_state_dtype(8)),
        ("box_lo", "f8", (6,)),  # the braking box of the current reference (offsets), for the stroke guard
        ("box_hi", "f8", (6,)),
        ("any_limited", "i8"),  # ticks any workspace axis acted
        ("stroke_braking", "i8"),  # ticks in the stroke guard's braking mode
        ("stroke_infeasible", "i8"),  # ticks whose braking box still broke a stroke
    ]))


# status of cueing_tick
OK, BAD_INPUT, SINGULAR_PITCH, BAD_OUTPUT = 0, 1, 2, 3
TOL_BOX_M = 1e-5  # the braking box's allowance (the limiter's discretisation, see limiter.propose)


# ---------------------------------------------------------------- the pieces of a tick
@njit(cache=True, error_model="numpy")
def filter_inputs(P, ref: np.ndarray, block: np.ndarray) -> tuple[np.ndarray, int]:
    """Steps 2-4 of the module docstring: the eight filter inputs (6 axes, 2 tilt) and a status (OK or
    SINGULAR_PITCH, the Euler-rate transform at the platform's attitude)."""
    f, w, w1, beta_A = block[0], block[1], block[2], block[3]
    sc = P.scaling
    u = np.empty(8)
    # a_B = f + R(beta_A)^T g_I, g_I = (0, 0, g0): R^T g_I is g0 times R's last row
    R_A = rotation(beta_A[0], beta_A[1], beta_A[2])
    a_sc = np.empty(3)
    for i in range(3):
        a_sc[i] = scale_channel(sc, i, f[i] + G0_MPS2 * R_A[2, i])
    phi_S, theta_S, psi_S = P.neutral[3] + ref[0, 3], P.neutral[4] + ref[0, 4], P.neutral[5] + ref[0, 5]
    u[0:3] = rotation(phi_S, theta_S, psi_S) @ a_sc  # eq 49: a_I = R(beta_S) a_B
    if P.euler_transform:
        if pitch_is_singular(theta_S):
            return u, SINGULAR_PITCH
        # eqs 49-51: beta_S'' = T'(beta_S, beta_S') omega + T(beta_S) omega'
        beta_dd = (euler_rate_transform_d1(phi_S, theta_S, ref[1, 3], ref[1, 4]) @ w
                   + euler_rate_transform(phi_S, theta_S) @ w1)
    else:
        beta_dd = w1.copy()
    for i in range(3):
        u[3 + i] = scale_channel(sc, 3 + i, beta_dd[i])
    # tilt: roll from -f_y, pitch from +f_x (eq 53), scaled like the translational channels
    u[6] = -scale_channel(sc, 1, f[1])
    u[7] = scale_channel(sc, 0, f[0])
    return u, OK


@njit(cache=True, error_model="numpy")
def filter_step(fb, z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Desired derivative rows 0-3 now and at the next tick, each (4, 8) (row r: derivative r, column
    k: chain k), for the inputs u (8,); advances z. The next rows hold the input (ZOH): for the C3
    chains rows 0-2 have no feedthrough, so this is exact; a classical chain's acceleration row has
    one, and it is predicted with u held."""
    m = u.shape[0]
    Du = fb.D @ u
    now = (fb.C @ z + Du).reshape((m, 4)).T.copy()
    z[:] = fb.Ad @ z + fb.Bd @ u
    nxt = (fb.C @ z + Du).reshape((m, 4)).T.copy()
    return now, nxt


@njit(cache=True, error_model="numpy")
def limit_reference(lp, ls, guard, has_guard: bool,
                    neutral: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray, d_next: np.ndarray,
                    d_jerk: np.ndarray, d_now_a: np.ndarray):
    """Step 8, the workspace limiter of axes 0-5 with the stroke guard (see :mod:`~motionbridge.cueing.limiter`).

    ``d_next`` (3, 6) desired next (p, v, a) offsets, ``d_jerk`` (6,) desired jerk now, ``d_now_a``
    (6,) desired acceleration now (with this tick's input); ``box_lo``/``box_hi`` the braking box of
    the current reference (updated). Returns (next (3, 6) reference offsets, tick-mean jerk (6,),
    acted (6,) bools, stroke braking, braking box still unsafe).
    """
    n = N_WORKSPACE
    props = [propose(lp, ls, k, d_next[0, k], d_next[1, k], d_next[2, k], d_jerk[k], d_now_a[k],
                     -math.inf, math.inf) for k in range(n)]
    braking = False
    unsafe = False
    if has_guard:
        lo, hi = np.empty(n), np.empty(n)
        for k in range(n):
            lo[k], hi[k] = braking_interval(lp, k, props[k].p, props[k].v, props[k].a)
        if box_margin(guard, neutral[:n] + lo, neutral[:n] + hi) < 0.0:
            # braking mode: every axis stays inside its current braking interval
            braking = True
            for k in range(n):
                p = propose(lp, ls, k, d_next[0, k], d_next[1, k], d_next[2, k], d_jerk[k], d_now_a[k],
                            box_lo[k], box_hi[k])
                props[k] = Proposal(p.j, p.p, p.v, p.a, True, p.feasible, p.d_a0, p.a_step, p.j_absorbed,
                                    p.d_a_next)
                lo[k], hi[k] = braking_interval(lp, k, p.p, p.v, p.a)
            unsafe = box_margin(guard, neutral[:n] + lo, neutral[:n] + hi) < -TOL_BOX_M
        box_lo[:] = lo
        box_hi[:] = hi
    nxt = np.empty((3, n))
    jerk = np.empty(n)
    acted = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        p = props[k]
        jerk[k] = tick_jerk(lp, p, d_next[2, k])
        commit(lp, ls, k, p)
        acted[k] = p.acted
        nxt[0, k], nxt[1, k], nxt[2, k] = p.p, p.v, p.a
    return nxt, jerk, acted, braking, unsafe


@njit(cache=True, error_model="numpy")
def cueing_tick(block: np.ndarray, record: np.ndarray, state: np.ndarray, fade_plan: np.ndarray, t_s: float,
                dt_s: float) -> tuple[int, np.ndarray]:
    """One tick of the module docstring from the (4, 3) input ``block`` (rows f, omega, omega_d1,
    euler) at simulated time ``t_s``: the parameters ``record`` (a (1,) :func:`cueing_record_dtype`
    array), the ``state`` (a (1,) :func:`cueing_state_dtype` array, advanced) and the fade (a (1,)
    FADE_PLAN array); returns (status, reference (4, 6): absolute pose, x', x'', tick-mean jerk).

    Status OK; BAD_INPUT (a non-finite input) and SINGULAR_PITCH change nothing; BAD_OUTPUT (a
    non-finite reference: the filter and limiter states advanced, the reference state did not).
    """
    P, S, fade = record[0], state[0], fade_plan[0]
    out = np.empty((4, 6))
    if not np.all(np.isfinite(block)):
        return BAD_INPUT, out
    u, status = filter_inputs(P, S.ref, block)
    if status != OK:
        return status, out
    now, nxt = filter_step(P.filters, S.z, u)
    # step 6: the fade, product rule (only while the gain is not exactly 1)
    g_now = fade_state(fade, t_s)
    g_next = fade_state(fade, t_s + dt_s)
    if not (is_full(g_now) and is_full(g_next)):
        now = faded(g_now, now)
        nxt = faded(g_next, nxt)
    lp, ls = P.limits, S.limiters
    # step 7: tilt rate limit (jerk domain), then tilt joins roll (axis 3) and pitch (axis 4)
    tilt_next = np.empty((3, 2))
    tilt_jerk = np.empty(2)
    for i in range(2):
        k, c = TILT_ROLL + i, N_WORKSPACE + i  # limiter axis, filter chain
        p = propose(lp, ls, k, nxt[0, c], nxt[1, c], nxt[2, c], now[3, c], now[2, c], -math.inf, math.inf)
        tilt_jerk[i] = tick_jerk(lp, p, nxt[2, c])
        commit(lp, ls, k, p)
        tilt_next[0, i], tilt_next[1, i], tilt_next[2, i] = p.p, p.v, p.a
    d_next = nxt[:3, :6].copy()
    d_next[:, 3:5] += tilt_next
    d_jerk = now[3, :6].copy()
    d_jerk[3:5] += tilt_jerk
    d_now_a = now[2, :6].copy()
    d_now_a[3:5] += S.tilt[2]
    # step 8: workspace limiter and stroke guard
    new, jerk, acted, braking, unsafe = limit_reference(lp, ls, P.guard, P.has_guard, P.neutral, S.box_lo,
                                                        S.box_hi, d_next, d_jerk, d_now_a)
    if np.any(acted):
        S.any_limited += 1
    if braking:
        S.stroke_braking += 1
    if unsafe:
        S.stroke_infeasible += 1
    # step 9: the reference of this tick (the current state and this tick's jerk), then advance
    out[0] = P.neutral + S.ref[0]
    out[1] = S.ref[1]
    out[2] = S.ref[2]
    out[3] = jerk
    if not np.all(np.isfinite(out)):
        return BAD_OUTPUT, out
    S.ref[:] = new
    S.tilt[:] = tilt_next
    return OK, out


@njit(cache=True, error_model="numpy")
def blend(b0: np.ndarray, b1: np.ndarray, a: float, out: np.ndarray) -> None:
    """``out = (1 - a) * b0 + a * b1`` elementwise (two input blocks of the same shape): the runtime's
    first-order hold between two flight-model frames."""
    c = 1.0 - a
    for i in range(b0.shape[0]):
        for j in range(b0.shape[1]):
            out[i, j] = c * b0[i, j] + a * b1[i, j]


# ---------------------------------------------------------------- building the records
def workspace_axis_limits(params: CueingParams, neutral: np.ndarray, envelope: Envelope = TABLE1) -> list[AxisLimits]:
    """Per-axis limits (offsets from ``neutral``) from Table 1 and the configured fractions."""
    w = params.limits
    n = np.asarray(neutral, dtype=float)
    lo = w.position_fraction * (envelope.lo - n)
    hi = w.position_fraction * (envelope.hi - n)
    out = []
    for k in range(6):
        if not (lo[k] < 0.0 < hi[k]):
            raise ValueError(f"the neutral pose {n.tolist()} is not inside the envelope on axis {CHANNELS[k]}")
        out.append(AxisLimits(float(lo[k]), float(hi[k]), w.velocity_fraction * float(envelope.vel[k]),
                              w.acceleration_fraction * float(envelope.acc[k]), float(w.jerk_max[k])))
    return out


def filter_bank(axis_chains, tilt_chains, dt_s: float) -> np.ndarray:
    """The (1,) :func:`filter_bank_dtype` array of 6 axis chains and 2 tilt chains discretised at ``dt_s``."""
    chains = [c.discretise(dt_s) for c in list(axis_chains) + list(tilt_chains)]
    n = sum(c.chain.order for c in chains)
    m = len(chains)
    Ad, Bd, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((4 * m, n)), np.zeros((4 * m, m))
    i = 0
    for k, c in enumerate(chains):
        o = c.chain.order
        Ad[i:i + o, i:i + o] = c.Ad
        Bd[i:i + o, k] = c.Bd
        C[4 * k:4 * k + 4, i:i + o] = c.chain.C
        D[4 * k:4 * k + 4, k] = c.chain.D
        i += o
    rec = np.zeros(1, dtype=filter_bank_dtype(n))
    rec["Ad"], rec["Bd"], rec["C"], rec["D"] = Ad, Bd, C, D
    return rec


def c3_filters(params: CueingParams, dt_s: float) -> np.ndarray:
    """Eq 52 per axis and eq 54 per tilt axis (see :mod:`motionbridge.cueing.filters`)."""
    p = params.c3
    axes = [c3_highpass(ch.gain, ch.omega_hp_rad_s, ch.omega_c_rad_s) for ch in (getattr(p, c) for c in CHANNELS)]
    tilt = [tilt_lowpass(p.tilt.gain, p.tilt.omega_rad_s) for _ in range(2)]
    return filter_bank(axes, tilt, dt_s)


def classical_filters(params: CueingParams, dt_s: float) -> np.ndarray:
    """Reid & Nahon's classical washout: 3rd-order translational, 2nd-order rotational, 2nd-order tilt."""
    p = params.classical
    axes = [classical_highpass3(ch.gain, ch.omega_rad_s, ch.zeta, ch.omega_b_rad_s)
            for ch in (p.surge, p.sway, p.heave)]
    axes += [classical_highpass2(ch.gain, ch.omega_rad_s, ch.zeta) for ch in (p.roll, p.pitch, p.yaw)]
    tilt = [classical_lowpass2(p.tilt.gain, p.tilt.omega_rad_s, p.tilt.zeta) for _ in range(2)]
    return filter_bank(axes, tilt, dt_s)


def _no_guard():
    """A record of the right type for a cueing without a stroke guard (never evaluated)."""
    return np.zeros(1, dtype=STROKE_GUARD)[0]


class ReferenceLimiter:
    """The workspace limiter alone (step 8, :func:`limit_reference`) with its own state: six axes plus
    the stroke guard."""

    def __init__(self, limits: list[AxisLimits], gains: TrackingGains, dt_s: float, neutral: np.ndarray,
                 guard: StrokeGuard | None) -> None:
        if len(limits) != 6:
            raise ValueError(f"need 6 axis limits, got {len(limits)}")
        self.params = limiter_params(limits, gains, dt_s)[0]
        self.state = limiter_state(6)[0]
        self.neutral = np.array(neutral, dtype=float)
        self.guard = guard
        self.box_lo = np.zeros(6)
        self.box_hi = np.zeros(6)
        self.stroke_braking = 0
        self.stroke_infeasible = 0
        if guard is not None and guard.box_margin_m(self.neutral, self.neutral) < 0:
            raise ValueError("the neutral pose is outside the cylinder strokes less the margin")

    def step(self, d_next: np.ndarray, d_jerk: np.ndarray, d_now_a: np.ndarray):
        """Returns (next (3, 6) reference offsets, tick-mean jerk (6,), acted (6,) bools)."""
        g = self.guard.record if self.guard is not None else _no_guard()
        nxt, jerk, acted, braking, unsafe = limit_reference(
            self.params, self.state, g, self.guard is not None, self.neutral, self.box_lo, self.box_hi,
            np.asarray(d_next, dtype=float), np.asarray(d_jerk, dtype=float), np.asarray(d_now_a, dtype=float))
        self.stroke_braking += int(braking)
        self.stroke_infeasible += int(unsafe)
        return nxt, jerk, acted


_REJECTED = "cueing input rejected, holding the last reference: "


class MotionCueing:
    """The cueing pipeline of the module docstring. Pure math: time is the tick count times ``dt_s``.

    ``neutral_pose`` (6,) absolute; ``guard`` checks cylinder strokes (None: Table 1 only, for tests
    of the filters alone). ``engaged`` starts the fade at 1 (full motion) instead of 0. ``record``
    (:func:`cueing_record_dtype`) holds the parameters, ``state`` (:func:`cueing_state_dtype`) what a
    tick advances (each a one-element array; ``state[0]`` the record).
    """

    def __init__(self, params: CueingParams, neutral_pose, guard: StrokeGuard | None,
                 envelope: Envelope = TABLE1, engaged: bool = False) -> None:
        self.params = params
        self.dt_s = params.dt_s
        self.neutral = _frozen(neutral_pose)
        if self.neutral.shape != (6,) or not np.all(np.isfinite(self.neutral)):
            raise ValueError(f"neutral_pose must be 6 finite numbers, got {self.neutral.tolist()}")
        make = c3_filters if params.algorithm == "c3" else classical_filters
        filters = make(params, self.dt_s)
        tl = params.tilt_limits
        tilt_lim = AxisLimits(-math.inf, math.inf, tl.rate_max_rad_s, tl.acc_max_rad_s2, tl.jerk_max_rad_s3)
        limits = workspace_axis_limits(params, self.neutral, envelope) + [tilt_lim, tilt_lim]
        if guard is not None and guard.box_margin_m(self.neutral, self.neutral) < 0:
            raise ValueError("the neutral pose is outside the cylinder strokes less the margin")
        self.guard = guard
        n = filters["Ad"].shape[1]
        rec = np.zeros(1, dtype=cueing_record_dtype(n))
        rec["neutral"] = self.neutral
        rec["scaling"] = scaling_record(params.scaling.channels())
        rec["filters"] = filters
        rec["limits"] = limiter_params(limits, params.tracking, self.dt_s)
        if guard is not None:
            rec["guard"] = guard.record
        rec["has_guard"] = guard is not None
        rec["euler_transform"] = params.rotation_transform == "euler"
        self.record = rec  # (1,): the tick's parameters (rec[0] the record)
        self.state = np.zeros(1, dtype=cueing_state_dtype(n))  # (1,): what a tick advances
        self.fade = Fade(1.0 if engaged else 0.0)
        self._tick = 0
        self._rejected = 0
        self._last = PoseReference.checked(self.neutral, np.zeros(6), np.zeros(6), np.zeros(6))

    @property
    def counters(self) -> CueingCounters:
        """How often each safeguard acted (a snapshot, taken at each access)."""
        s = self.state[0]
        acted = s.limiters.acted.tolist()
        return CueingCounters(ticks=self._tick, any_limited=int(s.any_limited),
                              workspace_limited=acted[:N_WORKSPACE], tilt_rate_limited=acted[TILT_ROLL:TILT_PITCH + 1],
                              stroke_braking=int(s.stroke_braking),
                              infeasible=int(s.limiters.infeasible.sum() + s.stroke_infeasible),
                              rejected_inputs=self._rejected)

    # ------------------------------------------------------------ supervisor interface
    @property
    def t_s(self) -> float:
        return self._tick * self.dt_s

    @property
    def last_reference(self) -> PoseReference:
        """The last reference produced (the neutral pose at rest before the first tick)."""
        return self._last

    @property
    def fade_gain(self) -> float:
        return float(self.fade.state(self.t_s)[0])

    def engage(self, duration_s: float | None = None) -> None:
        """Fade the motion in (C3-smooth) over ``duration_s`` (default: the configured ``fade_s``)."""
        self.fade.start(self.t_s, 1.0, self.params.fade_s if duration_s is None else duration_s)

    def disengage(self, duration_s: float | None = None) -> None:
        """Fade the motion out to the neutral pose (C3-smooth)."""
        self.fade.start(self.t_s, 0.0, self.params.fade_s if duration_s is None else duration_s)

    # ------------------------------------------------------------ one tick
    def _reject(self, exc: Exception) -> ValueError:
        self._rejected += 1
        return ValueError(f"{_REJECTED}{exc}")

    def step(self, inp: CueingInput | None = None, **arrays) -> PoseReference:
        """Consume one input sample and return the reference for this tick.

        Pass a :class:`CueingInput` or the four arrays by name (``f_pilot_B_mps2=...`` etc.). A
        non-finite or malformed input raises ``ValueError`` and leaves the state untouched.
        """
        try:
            if inp is None:
                inp = CueingInput(**arrays)
            elif not isinstance(inp, CueingInput):
                inp = CueingInput(inp.f_pilot_B_mps2, inp.omega_B_radps, inp.omega_d1_B_radps2, inp.euler_rad)
        except (ValueError, TypeError, AttributeError) as exc:
            raise self._reject(exc) from None
        return self._tick_block(inp.block)

    def step_block(self, block: np.ndarray) -> PoseReference:
        """``step(CueingInput.from_block(block))`` without building the input object (the 1 kHz
        runtime's path): ``block`` (4, 3) rows f, omega, omega_d1, euler, read here and not kept (the
        caller may reuse its buffer). The same result, errors and counters as ``step``."""
        if (type(block) is not np.ndarray or block.dtype != np.float64 or block.shape != (4, 3)
                or not block.flags.c_contiguous):
            try:
                block = CueingInput.from_block(block).block
            except (ValueError, TypeError) as exc:
                raise self._reject(exc) from None
        return self._tick_block(block)

    def _tick_block(self, block: np.ndarray) -> PoseReference:
        status, out = cueing_tick(block, self.record, self.state, self.fade.record, self.t_s, self.dt_s)
        if status != OK:
            self._failure(status, block, out)
        ref = PoseReference.of_block(out)  # (finite: the tick's status says so)
        self._tick += 1
        self._last = ref
        return ref

    def _failure(self, status: int, block: np.ndarray, out: np.ndarray) -> None:
        """Raise the ValueError of a tick's failure ``status`` (see :func:`cueing_tick`)."""
        if status == BAD_INPUT:  # the message names the field, as CueingInput's does
            try:
                CueingInput.from_block(block)
            except ValueError as exc:
                raise self._reject(exc) from None
        if status == BAD_OUTPUT:  # PoseReference refuses it, naming the row
            PoseReference.checked(out[0], out[1], out[2], out[3])
            raise ValueError(f"the cueing produced a non-finite reference: {out.tolist()}")
        theta = float(self.neutral[4] + self.state[0].ref[0, 4])
        raise self._reject(f"Euler-rate transform is singular at pitch {theta!r} rad (|theta| = 90 deg)")


def build_cueing(cfg, geom=None, engaged: bool = False) -> MotionCueing:
    """The configured cueing for a loaded configuration and platform geometry (default: the
    configured platform if it has one, else the ServoFlight layout)."""
    from motionbridge.cueing.params import params_from_config

    params = params_from_config(cfg)
    if geom is None:
        from motionbridge.platform.geometry import geometry_from_config, servoflight

        geom = geometry_from_config(cfg) if "platform" in cfg else servoflight()
    guard = StrokeGuard(geom, params.limits.stroke_margin_m)
    return MotionCueing(params, geom.neutral_pose, guard, engaged=engaged)
