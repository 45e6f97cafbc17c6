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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from motionbridge.conventions import G0_MPS2, GRAVITY_B_MPS2, R_from_euler, T_euler, T_euler_d1
from motionbridge.cueing import _kernels as K
from motionbridge.cueing.fade import Fade, faded
from motionbridge.cueing.filters import (
    DiscreteChain,
    c3_highpass,
    classical_highpass2,
    classical_highpass3,
    classical_lowpass2,
    tilt_lowpass,
)
from motionbridge.cueing.limiter import AxisLimiter, AxisLimits, StrokeGuard, TrackingGains
from motionbridge.cueing.params import CHANNELS, CueingParams
from motionbridge.platform.limits import TABLE1, Envelope


def _frozen(a) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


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
        # one read-only (4, 3) copy whose rows are the fields (the compiled step takes it whole);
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
        object.__setattr__(self, "_block", block)
        for i, name in enumerate(_INPUT_FIELDS):
            object.__setattr__(self, name, block[i])

    @classmethod
    def from_block(cls, block) -> "CueingInput":
        """The input whose rows are a (4, 3) float block (f, omega, omega_d1, euler: the fields' order),
        checked finite as a whole (the message names the first bad field). The 1 kHz runtime's path: it
        interpolates the flight model's frames as blocks (one copy, no per-field conversion)."""
        b = np.array(block, dtype=float)
        if b.shape != (4, 3):
            raise ValueError(f"a cueing input block must have shape (4, 3), got {b.shape}")
        if not np.isfinite(b).all():
            row = int(np.flatnonzero(~np.isfinite(b).all(axis=1))[0])
            raise ValueError(f"{_INPUT_FIELDS[row]} must be finite, got {b[row].tolist()}")
        b.setflags(write=False)
        o = object.__new__(cls)
        d = o.__dict__
        d["_block"] = b
        for i, name in enumerate(_INPUT_FIELDS):
            d[name] = b[i]
        return o

    @classmethod
    def level(cls) -> "CueingInput":
        """Straight and level, unaccelerated: f = (0, 0, -g), no rotation."""
        return cls(np.array([0.0, 0.0, -G0_MPS2]), np.zeros(3), np.zeros(3), np.zeros(3))


@dataclass(frozen=True, eq=False)
class PoseReference:
    """The platform pose reference for one tick: pose of C in B and its first three derivatives.

    Each (6,) = (x, y, z, phi, theta, psi), SI, z down, absolute (neutral pose plus the cueing
    offset); derivatives are of the Euler angles (not body rates). ``x_d3`` is the jerk applied from
    this tick to the next (the I&I controller's feed-forward).
    """

    x: np.ndarray
    x_d1: np.ndarray
    x_d2: np.ndarray
    x_d3: np.ndarray

    def __post_init__(self) -> None:
        for name in ("x", "x_d1", "x_d2", "x_d3"):
            a = _frozen(getattr(self, name))
            if a.shape != (6,) or not np.all(np.isfinite(a)):
                raise ValueError(f"PoseReference.{name} must be 6 finite numbers, got {a.tolist()}")
            object.__setattr__(self, name, a)

    @classmethod
    def _from_checked_block(cls, block: np.ndarray) -> "PoseReference":
        """The reference whose rows are a read-only (4, 6) block the compiled step has already checked
        finite (it owns the block: nobody else holds a reference to it)."""
        ref = object.__new__(cls)
        d = ref.__dict__  # (the frozen dataclass' fields, without object.__setattr__ per field)
        d["x"], d["x_d1"], d["x_d2"], d["x_d3"] = block
        return ref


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


class ReferenceLimiter:
    """Six :class:`AxisLimiter` plus the stroke guard (see :mod:`motionbridge.cueing.limiter`)."""

    def __init__(self, limits: list[AxisLimits], gains: TrackingGains, dt_s: float, neutral: np.ndarray,
                 guard: StrokeGuard | None) -> None:
        if len(limits) != 6:
            raise ValueError(f"need 6 axis limits, got {len(limits)}")
        self.axes = [AxisLimiter(lim, gains, dt_s) for lim in limits]
        self.neutral = np.asarray(neutral, dtype=float)
        self.guard = guard
        self.box_lo = np.zeros(6)
        self.box_hi = np.zeros(6)
        self.stroke_braking = 0
        self.stroke_infeasible = 0
        if guard is not None and guard.box_margin_m(self.neutral, self.neutral) < 0:
            raise ValueError("the neutral pose is outside the cylinder strokes less the margin")

    def _box(self, nxt) -> tuple[np.ndarray, np.ndarray]:
        lo = np.empty(6)
        hi = np.empty(6)
        for k, ax in enumerate(self.axes):
            lo[k], hi[k] = ax.braking_interval(*nxt[k])
        return lo, hi

    def step(self, d_next: np.ndarray, d_jerk: np.ndarray, d_now_a: np.ndarray):
        """``d_next`` (3, 6) desired next (p, v, a) offsets, ``d_jerk`` (6,) desired jerk now,
        ``d_now_a`` (6,) desired acceleration now (with this tick's input).

        Returns (next (3, 6) reference offsets, tick-mean jerk (6,), acted (6,) bools).
        """
        props = [ax.propose(d_next[:, k], float(d_jerk[k]), d_now_a=float(d_now_a[k]))
                 for k, ax in enumerate(self.axes)]
        nxt = [p[1] for p in props]
        if self.guard is not None:
            lo, hi = self._box(nxt)
            if self.guard.box_margin_m(self.neutral + lo, self.neutral + hi) < 0.0:
                self.stroke_braking += 1
                props = [ax.propose(d_next[:, k], float(d_jerk[k]), p_lo=self.box_lo[k],
                                    p_hi=self.box_hi[k], d_now_a=float(d_now_a[k]))
                         for k, ax in enumerate(self.axes)]
                props = [(j, n, True, ok) for (j, n, _, ok) in props]
                nxt = [p[1] for p in props]
                lo, hi = self._box(nxt)
                if self.guard.box_margin_m(self.neutral + lo, self.neutral + hi) < -1e-5:
                    self.stroke_infeasible += 1
            self.box_lo, self.box_hi = lo, hi
        jerk = np.empty(6)
        acted = np.zeros(6, dtype=bool)
        for k, (ax, (j, _, act, ok)) in enumerate(zip(self.axes, props)):
            jerk[k] = ax.tick_jerk(j, float(d_next[2, k]))
            ax.commit(j, act, ok)
            acted[k] = act
        return np.array(nxt).T, jerk, acted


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


class _Filters:
    """The desired offsets of one algorithm: 6 axis chains and 2 tilt chains (roll, pitch), stacked
    into one block-diagonal discrete system so that a tick is three small matrix products."""

    def __init__(self, axis_chains, tilt_chains, dt_s: float) -> None:
        chains = [c.discretise(dt_s) for c in list(axis_chains) + list(tilt_chains)]
        self.chains: list[DiscreteChain] = chains
        n = sum(c.chain.order for c in chains)
        m = len(chains)
        self.Ad = np.zeros((n, n))
        self.Bd = np.zeros((n, m))
        self.C = np.zeros((4 * m, n))
        self.D = np.zeros((4 * m, m))
        i = 0
        for k, c in enumerate(chains):
            o = c.chain.order
            self.Ad[i:i + o, i:i + o] = c.Ad
            self.Bd[i:i + o, k] = c.Bd
            self.C[4 * k:4 * k + 4, i:i + o] = c.chain.C
            self.D[4 * k:4 * k + 4, k] = c.chain.D
            i += o
        self.z = np.zeros(n)
        self.m = m

    def step(self, u: np.ndarray):
        """Desired derivative rows 0-3 now, (4, 8), and rows 0-2 next, (3, 8), for the inputs u (8,).

        The next rows hold the input (ZOH): for the C3 chains rows 0-2 have no feedthrough, so this
        is exact; a classical chain's acceleration row has one, and it is predicted with u held."""
        Du = self.D @ u
        now = (self.C @ self.z + Du).reshape(self.m, 4).T
        self.z = self.Ad @ self.z + self.Bd @ u
        nxt = (self.C @ self.z + Du).reshape(self.m, 4).T[:3]
        return now, nxt


def c3_filters(params: CueingParams, dt_s: float) -> _Filters:
    """Eq 52 per axis and eq 54 per tilt axis (see :mod:`motionbridge.cueing.filters`)."""
    p = params.c3
    axes = [c3_highpass(ch.gain, ch.omega_hp_rad_s, ch.omega_c_rad_s) for ch in (getattr(p, c) for c in CHANNELS)]
    tilt = [tilt_lowpass(p.tilt.gain, p.tilt.omega_rad_s) for _ in range(2)]
    return _Filters(axes, tilt, dt_s)


def classical_filters(params: CueingParams, dt_s: float) -> _Filters:
    """Reid & Nahon's classical washout: 3rd-order translational, 2nd-order rotational, 2nd-order tilt."""
    p = params.classical
    axes = [classical_highpass3(ch.gain, ch.omega_rad_s, ch.zeta, ch.omega_b_rad_s)
            for ch in (p.surge, p.sway, p.heave)]
    axes += [classical_highpass2(ch.gain, ch.omega_rad_s, ch.zeta) for ch in (p.roll, p.pitch, p.yaw)]
    tilt = [classical_lowpass2(p.tilt.gain, p.tilt.omega_rad_s, p.tilt.zeta) for _ in range(2)]
    return _Filters(axes, tilt, dt_s)


class _CompiledState:
    """The flat arrays of :func:`motionbridge.cueing._kernels.cueing_step` for one :class:`MotionCueing`
    (layouts in :mod:`motionbridge.cueing._kernels`), taken from its filters, limiters and guard.

    The filter state ``z`` and the reference state (``_state``, ``_tilt``) are the pipeline's own
    arrays, advanced in place; the limiters' error states and the counters live here."""

    def __init__(self, m: "MotionCueing", guard: StrokeGuard | None) -> None:
        limiters = list(m.limiter.axes) + list(m.tilt_limiters)
        self.lim_p = np.array([[a.lim.p_lo, a.lim.p_hi, a.lim.v_max, a.lim.a_max, a.lim.j_max, a.lim.j_brake,
                                a.gains.k_p, a.gains.k_v, a.gains.k_a, a.dt, a._g1, a._g2, a._g3, a._tol_p,
                                a._tol_v] for a in limiters], dtype=float)
        self.lim_s = np.array([[a.e, a.ev, a.ea, a._d_a, a._d_a_next, a._absorbed, a._step, a._d_a0]
                               for a in limiters], dtype=float)
        assert self.lim_p.shape == (8, K.LP_N) and self.lim_s.shape == (8, K.LS_N)
        self.counts = np.zeros(K.C_N, dtype=np.int64)
        self.scaling = np.array([[c.input_max, c.output_max, *c.coefficients[1:]] for c in m.scaling], dtype=float)
        self.neutral = np.array(m.neutral, dtype=float)  # writable (numba: one signature)
        self.euler = m.params.rotation_transform == "euler"
        self.has_guard = guard is not None
        if guard is None:
            self.guard = np.zeros((7, 9))
        else:
            self.guard = np.ascontiguousarray(np.hstack([guard._base, guard._top, guard._radius[:, None],
                                                         guard.length_min_m[:, None], guard.length_max_m[:, None]]))
        box = np.vstack([m.limiter.box_lo, m.limiter.box_hi])
        f = m.filters
        if f.Bd.shape[1] != 8 or f.Ad.shape[0] > K.MAX_N:
            raise ValueError(f"the cueing kernel takes 8 filter inputs and order <= {K.MAX_N}, got {f.Bd.shape}")
        # the kernel's two flat arrays (one argument each; layouts KP_*, KS_*); the attributes below are
        # views into them. kp: parameters (a copy of the filter matrices: constant); ks: the limiters'
        # error states, the stroke guard's box and the kernel's scratch (it allocates nothing)
        self.kp = np.concatenate([self.neutral, self.scaling.ravel(), self.lim_p.ravel(), self.guard.ravel(),
                                  self.guard[:, 3:6].ravel(), K.factorial_table(), f.Ad.ravel(), f.Bd.ravel(),
                                  f.C.ravel(), f.D.ravel()])
        assert self.kp.shape == (K.kp_size(f.Ad.shape[0]),)
        self.ks = np.concatenate([self.lim_s.ravel(), box.ravel(), np.zeros(K.WK_N)])
        assert self.ks.shape == (K.KS_N,)
        kp, ks = self.kp, self.ks
        self.neutral = kp[K.KP_NEUTRAL:K.KP_NEUTRAL + 6]
        self.scaling = kp[K.KP_SC:K.KP_SC + 30].reshape(6, 5)
        self.lim_p = kp[K.KP_LIMP:K.KP_LIMP + 8 * K.LP_N].reshape(8, K.LP_N)
        self.guard = kp[K.KP_GUARD:K.KP_GUARD + 63].reshape(7, 9)
        self.fact = kp[K.KP_FACT:K.KP_FACT + 8]
        self.lim_s = ks[K.KS_LIMS:K.KS_LIMS + 8 * K.LS_N].reshape(8, K.LS_N)
        self.box = ks[K.KS_BOX:K.KS_BOX + 12].reshape(2, 6)
        self.wk = ks[K.KS_WK:]
        self.ucols = K.input_columns(f.Bd, f.D)  # Bd u, D u: one term per entry

    def sync_counters(self, c: CueingCounters) -> None:
        n = self.counts.tolist()
        c.workspace_limited = n[K.C_WORKSPACE:K.C_WORKSPACE + 6]
        c.tilt_rate_limited = n[K.C_TILT:K.C_TILT + 2]
        c.any_limited = n[K.C_ANY]
        c.stroke_braking = n[K.C_STROKE_BRAKING]
        c.infeasible = sum(n[K.C_INFEASIBLE:K.C_INFEASIBLE + 8]) + n[K.C_STROKE_INFEASIBLE]


class MotionCueing:
    """The cueing pipeline of the module docstring. Pure math: time is the tick count times ``dt_s``.

    ``neutral_pose`` (6,) absolute; ``guard`` checks cylinder strokes (None: Table 1 only, for tests
    of the filters alone). ``engaged`` starts the fade at 1 (full motion) instead of 0.

    ``compiled`` (default) runs each tick in one numba kernel (:mod:`motionbridge.cueing._kernels`,
    a few microseconds); ``compiled=False`` runs the readable implementation below
    (:meth:`_step_reference`), which is the reference the kernel is tested against
    (``tests/test_cueing_kernels.py``: same outputs to ~1e-12, same counters). Compiled, the filter
    and limiter objects (``filters``, ``limiter``, ``tilt_limiters``) describe the parameters; the
    limiters' error states live in the kernel's arrays (``filters.z`` and the reference state are
    shared and stay current).
    """

    def __init__(self, params: CueingParams, neutral_pose, guard: StrokeGuard | None,
                 envelope: Envelope = TABLE1, engaged: bool = False, compiled: bool = True) -> None:
        self.params = params
        self.dt_s = params.dt_s
        self.neutral = _frozen(neutral_pose)
        if self.neutral.shape != (6,) or not np.all(np.isfinite(self.neutral)):
            raise ValueError(f"neutral_pose must be 6 finite numbers, got {self.neutral.tolist()}")
        make = c3_filters if params.algorithm == "c3" else classical_filters
        self.filters = make(params, self.dt_s)
        self.scaling = params.scaling.channels()
        tl = params.tilt_limits
        tilt_lim = AxisLimits(-math.inf, math.inf, tl.rate_max_rad_s, tl.acc_max_rad_s2, tl.jerk_max_rad_s3)
        self.tilt_limiters = [AxisLimiter(tilt_lim, params.tracking, self.dt_s) for _ in range(2)]
        self.limiter = ReferenceLimiter(workspace_axis_limits(params, self.neutral, envelope), params.tracking,
                                        self.dt_s, self.neutral, guard)
        self.fade = Fade(1.0 if engaged else 0.0)
        self._counters = CueingCounters()
        self._tick = 0
        self._state = np.zeros((3, 6))  # reference offsets (p, v, a)
        self._tilt = np.zeros((3, 2))  # rate-limited tilt (roll, pitch): angle, rate, acceleration
        self._last = PoseReference(self.neutral, np.zeros(6), np.zeros(6), np.zeros(6))
        self._k = _CompiledState(self, guard) if compiled else None

    @property
    def compiled(self) -> bool:
        return self._k is not None

    @property
    def counters(self) -> CueingCounters:
        """How often each safeguard acted (a live object; compiled, it is refreshed on each access)."""
        if self._k is not None:
            self._k.sync_counters(self._counters)
        return self._counters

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
    def inputs(self, inp: CueingInput) -> tuple[np.ndarray, np.ndarray]:
        """Scaled, transformed filter inputs (axes (6,), tilt (2,)) for this tick (steps 2-4)."""
        s = self.scaling
        beta_A = inp.euler_rad
        f = inp.f_pilot_B_mps2
        a_B = f + R_from_euler(beta_A).T @ GRAVITY_B_MPS2
        a_sc = np.array([s[0](a_B[0]), s[1](a_B[1]), s[2](a_B[2])])
        beta_S = self.neutral[3:] + self._state[0, 3:]
        beta_S_d1 = self._state[1, 3:]
        a_I = R_from_euler(beta_S) @ a_sc
        if self.params.rotation_transform == "euler":
            w, w1 = inp.omega_B_radps, inp.omega_d1_B_radps2
            beta_dd = T_euler_d1(beta_S, beta_S_d1) @ w + T_euler(beta_S) @ w1
        else:
            beta_dd = inp.omega_d1_B_radps2
        rot = np.array([s[3](beta_dd[0]), s[4](beta_dd[1]), s[5](beta_dd[2])])
        # tilt: roll from -f_y, pitch from +f_x (eq 53), scaled like the translational channels
        tilt = np.array([-s[1](f[1]), s[0](f[0])])
        return np.concatenate([a_I, rot]), tilt

    def step(self, inp: CueingInput | None = None, **arrays) -> PoseReference:
        """Consume one input sample and return the reference for this tick.

        Pass a :class:`CueingInput` or the four arrays by name (``f_pilot_B_mps2=...`` etc.). A
        non-finite or malformed input raises ``ValueError`` and leaves the state untouched.
        """
        k = self._k
        if k is None:
            return self._step_reference(inp, **arrays)
        try:
            if inp is None:
                inp = CueingInput(**arrays)
            elif not isinstance(inp, CueingInput):
                inp = CueingInput(inp.f_pilot_B_mps2, inp.omega_B_radps, inp.omega_d1_B_radps2, inp.euler_rad)
        except (ValueError, TypeError, AttributeError) as exc:
            self._counters.rejected_inputs += 1
            raise ValueError(f"cueing input rejected, holding the last reference: {exc}") from None
        return self._step_compiled(k, inp._block)

    def step_block(self, block: np.ndarray) -> PoseReference:
        """``step(CueingInput.from_block(block))`` without building the input object (the 1 kHz
        runtime's path): ``block`` (4, 3) rows f, omega, omega_d1, euler, read here and not kept (the
        caller may reuse its buffer). The same result, the same errors and counters: a rejected block
        raises the ValueError ``step`` raises, naming the first bad field."""
        k = self._k
        if (k is None or type(block) is not np.ndarray or block.dtype != np.float64 or block.shape != (4, 3)
                or not block.flags.c_contiguous):
            try:
                inp = CueingInput.from_block(block)
            except (ValueError, TypeError) as exc:
                self._counters.rejected_inputs += 1
                raise ValueError(f"cueing input rejected, holding the last reference: {exc}") from None
            return self.step(inp)
        return self._step_compiled(k, block)

    def _step_compiled(self, k, block: np.ndarray) -> PoseReference:
        """One tick on the kernel from a (4, 3) float64 block (checked finite there)."""
        fade = self.fade
        t = self._tick * self.dt_s
        out = np.empty((4, 6))
        status = K.cueing_step(block, k.kp, k.ks, k.ucols, self.filters.z, k.euler, k.has_guard, fade._coef,
                               fade._t0, fade._T, fade._target, t, t + self.dt_s, self._state, self._tilt,
                               k.counts, out)
        if status != K.OK:
            if status == K.BAD_INPUT:  # nothing changed: the message names the field, as step's does
                try:
                    CueingInput.from_block(block)
                except ValueError as exc:
                    self._counters.rejected_inputs += 1
                    raise ValueError(f"cueing input rejected, holding the last reference: {exc}") from None
            self._compiled_failure(status, out)
        out.setflags(write=False)
        ref = PoseReference._from_checked_block(out)
        self._tick += 1
        self._counters.ticks += 1
        self._last = ref
        return ref

    def _compiled_failure(self, status: int, out: np.ndarray) -> None:
        """Raise what the reference path raises for the kernel's failure ``status``."""
        if status == K.BAD_OUTPUT:  # the reference's PoseReference refuses it (state as there)
            for i, name in enumerate(("x", "x_d1", "x_d2", "x_d3")):
                if not np.all(np.isfinite(out[i])):
                    raise ValueError(f"PoseReference.{name} must be 6 finite numbers, got {out[i].tolist()}")
        self._counters.rejected_inputs += 1
        if status == K.SINGULAR_PITCH:
            theta = float(self.neutral[4] + self._state[0, 4])
            raise ValueError(f"cueing input rejected, holding the last reference: Euler-rate transform is "
                             f"singular at pitch {theta!r} rad (|theta| = 90 deg)")
        raise ValueError(f"cueing input rejected, holding the last reference: status {status}")

    def _step_reference(self, inp: CueingInput | None = None, **arrays) -> PoseReference:
        """The readable implementation of :meth:`step` (``compiled=False``; the kernel's reference)."""
        try:
            if inp is None:
                inp = CueingInput(**arrays)
            elif not isinstance(inp, CueingInput):
                inp = CueingInput(inp.f_pilot_B_mps2, inp.omega_B_radps, inp.omega_d1_B_radps2, inp.euler_rad)
            u_axes, u_tilt = self.inputs(inp)
        except (ValueError, TypeError, AttributeError) as exc:
            self.counters.rejected_inputs += 1
            raise ValueError(f"cueing input rejected, holding the last reference: {exc}") from None
        now, nxt = self.filters.step(np.concatenate([u_axes, u_tilt]))
        g_now = self.fade.state(self.t_s)
        g_next = self.fade.state(self.t_s + self.dt_s)
        if g_now[0] != 1.0 or g_next[0] != 1.0 or np.any(g_now[1:]) or np.any(g_next[1:]):
            now = faded(g_now, now)
            nxt = faded(g_next, np.vstack([nxt, np.zeros((1, nxt.shape[1]))]))[:3]
        d_now, t_now = now[:, :6], now[:, 6:]
        d_next, t_next = nxt[:, :6].copy(), nxt[:, 6:]
        # tilt rate limit (jerk domain), then tilt joins roll (axis 3) and pitch (axis 4)
        tilt_jerk = np.empty(2)
        tilt_next = np.empty((3, 2))
        for k, lim in enumerate(self.tilt_limiters):
            j, nxt, acted, ok = lim.propose(t_next[:, k], float(t_now[3, k]), d_now_a=float(t_now[2, k]))
            tilt_jerk[k] = lim.tick_jerk(j, float(t_next[2, k]))
            lim.commit(j, acted, ok)
            self.counters.tilt_rate_limited[k] += int(acted)
            tilt_next[:, k] = nxt
        d_next[:, 3:5] += tilt_next
        d_jerk = d_now[3].copy()
        d_jerk[3:5] += tilt_jerk
        d_now_a = d_now[2].copy()
        d_now_a[3:5] += self._tilt[2]
        nxt, jerk, acted = self.limiter.step(d_next, d_jerk, d_now_a)
        for k in range(6):
            self.counters.workspace_limited[k] += int(acted[k])
        self.counters.any_limited += int(np.any(acted))
        self.counters.stroke_braking = self.limiter.stroke_braking
        self.counters.infeasible = sum(a.infeasible for a in self.limiter.axes) + sum(
            t.infeasible for t in self.tilt_limiters) + self.limiter.stroke_infeasible
        ref = PoseReference(self.neutral + self._state[0], self._state[1], self._state[2], jerk)
        self._state = nxt
        self._tilt = tilt_next
        self._tick += 1
        self.counters.ticks += 1
        self._last = ref
        return ref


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
