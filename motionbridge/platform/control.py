"""The dual controller: I&I position control of the six outer cylinders, input-output linearising
force control of the middle one (paper section 3, eqs 24-47), and the velocity observer.

The controller's own model of a cylinder (:class:`CylinderModel`) is *not* the plant: it knows the
bores, strokes and nominal dead volumes, an adiabatic chamber with supply-temperature inflow, an
ISO 6358 valve with a linear opening, a lumped effective mass, and nothing of friction, spool lag,
dead zone, tubes or heat exchange. Its mass and valve conductance are the plant's nominal values
times the mismatch factors of :func:`controller_model` (default +10 % mass, -15 % conductance).

Model and corrections (FACTS.md errata; each sign is tested in ``tests/test_control.py``):

* q is the stroke s from the retracted end; chamber 1 = rod side (annulus A1, volume
  A1 (L01 + S - s)), chamber 2 = full bore (A2, volume A2 (L02 + s)); absolute pressures; the dead
  lengths differ per chamber (L0j = V0j / Aj).
* eq 16-17 corrected: p2' = kappa (R T m2' - p2 A2 s') / (A2 (L02 + s)) (the printed sign of the
  volume term is wrong: V2 grows with s), p1' = kappa (R T m1' + p1 A1 s') / (A1 (L01 + S - s)).
* The force is eq 43's F = A2 p2 - A1 p1 - p0 (A2 - A1) everywhere (the ambient pressure on the
  rod's outer face is inside F, not in K), so F' = A2 p2' - A1 p1'.
* eq 18-21 corrected: one flow function cannot serve both chambers of a 5/3 valve. For u > 0 the
  valve connects supply to chamber 2 and chamber 1 to exhaust, for u < 0 the reverse, so
  F' = f3 + g(u) u with f3 = -kappa s' (A2 p2 / (L02 + s) + A1 p1 / (L01 + S - s)) and
  g+ = kappa R T (w_fill,2 / (L02 + s) + w_ex,1 / (L01 + S - s)),
  g- = kappa R T (w_ex,2 / (L02 + s) + w_fill,1 / (L01 + S - s)), both positive: the valve branch of
  eq 39 is implicit and follows from the sign of the required F' - f3.
* eq 30 row 2 uses K (eq 14), not kappa. Here the decentralised cylinder's model is
  M s'' = F + K - F_R with K = M s_d'' - tau_i: tau_i is the outer force the seven-force
  distribution asks of cylinder i for the reference's motion (eq 70, measured pose), so the
  feed-forward carries the platform's inertia and weight share and F_R is left with friction and
  model errors. (The paper's K = -p0 (A2 - A1) - F_g is the special case of a static load.)
* eq 34 manifold zeta = F - F*, F* = M (nu - mu1 s - mu2 s') - K + F_R; zeta' = -lambda zeta gives
  F'_req = M (nu' - mu1 s' - mu2 s''_model) - K' - lambda zeta with s''_model = (F + K - F_R) / M,
  which is eq 39 (its terms regrouped) plus the K' term the time-varying load needs. F_R' is
  neglected (F_R varies slowly against lambda).
* eq 40's dots were lost: nu' = s_d''' + mu2 s_d'' + mu1 s_d'.
* eq 41's hat sits on nothing: theta' = sigma (F + K - theta + sigma M s'), F_R = theta - sigma M s'
  (then F_R' = sigma (F_R,true - F_R): the estimate converges at rate sigma; it absorbs every
  constant disturbance, mass and gravity errors too).
* eq 44 row 2's sign corrected as eq 17; eq 46-47: u = (nu - L_f h) / L_g h with
  nu = F_ref' + K_P (F_ref - F) + K_I int(F_ref - F), L_f h = f3, L_g h = g(sign).

The valve command is saturated to [-1, 1] and the divisions by g are guarded (g >= g_min): near
supply pressure the filling chamber's gain goes to zero. The force loop's integrator stops while the
valve is saturated in the direction that would wind it up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.config import check_range, from_table, section
from motionbridge.platform.linalg import matvec
from motionbridge.platform.iso6358 import RHO0_KG_M3, ValveCylinder, flow_per_opening, force_rate_terms  # noqa: F401 (RHO0 for the monitors)




# ====================================================================== parameters
@dataclass(frozen=True)
class ControlGains:
    """Gains of the dual controller (the ``[control]`` table). Units in the names.

    Position (eq 33-41): e'' + mu2 e' + mu1 e = 0 on the manifold; mu1 = w^2, mu2 = 2 zeta w with
    w = 25 rad/s, zeta = 1 by default (the outer loop's bandwidth is limited by the spool lag and
    the pneumatic force loop, lambda); sigma: rate of the F_R estimate.
    Force (eq 47): K_P and K_I of the middle cylinder's force loop.
    Observer: bandwidth and damping of the velocity observer on the encoder.
    """

    mu1_per_s2: float = 625.0
    mu2_per_s: float = 50.0
    lambda_per_s: float = 80.0
    sigma_per_s: float = 8.0
    friction_estimate_max_n: float = 1500.0
    force_kp_per_s: float = 40.0
    force_ki_per_s2: float = 400.0
    observer_bandwidth_hz: float = 40.0
    observer_damping: float = 0.9
    gain_min_n_per_s: float = 1.0e3  # guard of the divisions by g (N/s per unit command)

    def __post_init__(self) -> None:
        for name in ("mu1_per_s2", "mu2_per_s", "lambda_per_s", "sigma_per_s", "friction_estimate_max_n",
                     "force_kp_per_s", "observer_bandwidth_hz", "observer_damping", "gain_min_n_per_s"):
            check_range(name, getattr(self, name), 0.0, None, lo_open=True)
        check_range("force_ki_per_s2", self.force_ki_per_s2, 0.0, None)


@dataclass(frozen=True, eq=False)
class CylinderModel:
    """The controller's model of n cylinders (arrays of shape (n,)); see the module docstring."""

    area1_m2: np.ndarray
    area2_m2: np.ndarray
    dead_length1_m: np.ndarray
    dead_length2_m: np.ndarray
    stroke_m: np.ndarray
    mass_kg: np.ndarray
    c_valve_m3_per_spa: np.ndarray
    b_critical: float
    p_supply_pa: float
    p_ambient_pa: float = 101325.0
    kappa: float = 1.4
    r_j_per_kgk: float = 287.058
    t_k: float = 293.15

    def __post_init__(self) -> None:
        n = np.asarray(self.area1_m2).shape
        for name in ("area1_m2", "area2_m2", "dead_length1_m", "dead_length2_m", "stroke_m", "mass_kg",
                     "c_valve_m3_per_spa"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != n or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise ValueError(f"{name} must be positive and finite with shape {n}, got {a.tolist()}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        check_range("b_critical", self.b_critical, 0.0, 0.9)
        check_range("p_supply_pa", self.p_supply_pa, self.p_ambient_pa, 2e6, lo_open=True)

    @property
    def n(self) -> int:
        return int(self.area1_m2.shape[0])

    def force_n(self, p1_pa, p2_pa) -> np.ndarray:
        """Eq 43: F = A2 p2 - A1 p1 - p0 (A2 - A1) (positive extends)."""
        return self.area2_m2 * p2_pa - self.area1_m2 * p1_pa - self.p_ambient_pa * (self.area2_m2 - self.area1_m2)

    def valve_cylinders(self) -> tuple[ValveCylinder, ...]:
        """The iso6358 force-rate model's record of each cylinder (the supply pressure is an argument there)."""
        return tuple(ValveCylinder(float(self.area1_m2[i]), float(self.area2_m2[i]), float(self.dead_length1_m[i]),
                                   float(self.dead_length2_m[i]), float(self.stroke_m[i]),
                                   float(self.c_valve_m3_per_spa[i]), float(self.b_critical), float(self.kappa),
                                   float(self.r_j_per_kgk * self.t_k), float(self.p_ambient_pa))
                     for i in range(self.n))


@dataclass(frozen=True, eq=False)
class ForceRateModel:
    """F' = f3 + g(sign u) u at a measured state (arrays over cylinders; see the module docstring)."""

    f3_n_s: np.ndarray
    g_pos: np.ndarray
    g_neg: np.ndarray


def force_rate_model(model: CylinderModel, s_m, v_mps, p1_pa, p2_pa, p_supply_pa: float | None = None) -> ForceRateModel:
    """:func:`~motionbridge.platform.iso6358.force_rate_terms` for each of the model's cylinders, with the
    supply at ``p_supply_pa`` (the model's nominal supply if None)."""
    ps = model.p_supply_pa if p_supply_pa is None else float(p_supply_pa)
    s, v, p1, p2 = (np.broadcast_to(np.asarray(a, dtype=float), (model.n,)) for a in (s_m, v_mps, p1_pa, p2_pa))
    terms = np.array([force_rate_terms(c, float(s[i]), float(v[i]), float(p1[i]), float(p2[i]), ps)
                      for i, c in enumerate(model.valve_cylinders())])
    return ForceRateModel(terms[:, 0], terms[:, 1], terms[:, 2])


def mass_flow_per_opening(model: CylinderModel, p_up_pa, p_down_pa) -> np.ndarray:
    """ISO 6358 flow per unit opening (:func:`~motionbridge.platform.iso6358.flow_per_opening`) of each of
    the model's valves, >= 0."""
    up, down = (np.broadcast_to(np.asarray(a, dtype=float), (model.n,)) for a in (p_up_pa, p_down_pa))
    return np.array([flow_per_opening(c, float(up[i]), float(down[i])) for i, c in enumerate(model.valve_cylinders())])


# ====================================================================== the compiled law
class ControlLaw(NamedTuple):
    """Everything the control tick uses, as numba takes it: the gains, the seven cylinders' models
    (index 0-5 the outer ones, 6 the middle one; per-cylinder arrays) and the joint-space inertia."""

    mu1_per_s2: float
    mu2_per_s: float
    lambda_per_s: float
    sigma_per_s: float
    friction_estimate_max_n: float
    force_kp_per_s: float
    force_ki_per_s2: float
    observer_omega_rad_s: float  # 2 pi observer bandwidth
    observer_damping: float
    gain_min_n_per_s: float
    dt_s: float
    p_supply_pa: float  # the nominal supply the force-rate model assumes
    area1_m2: np.ndarray  # (7,)
    area2_m2: np.ndarray
    dead_length1_m: np.ndarray
    dead_length2_m: np.ndarray
    stroke_m: np.ndarray
    c_valve_m3_per_spa: np.ndarray
    b_critical: np.ndarray
    kappa: np.ndarray
    rt_j_per_kg: np.ndarray
    p_ambient_pa: np.ndarray
    inertia_kg: np.ndarray  # (6, 6)


@njit(cache=True, error_model="numpy")
def valve_cylinder(law: ControlLaw, i: int) -> ValveCylinder:
    """Cylinder i of the law as the iso6358 force-rate model takes it."""
    return ValveCylinder(law.area1_m2[i], law.area2_m2[i], law.dead_length1_m[i], law.dead_length2_m[i],
                         law.stroke_m[i], law.c_valve_m3_per_spa[i], law.b_critical[i], law.kappa[i],
                         law.rt_j_per_kg[i], law.p_ambient_pa[i])


@njit(cache=True, error_model="numpy")
def command_for_force_rate(f3: float, g_pos: float, g_neg: float, f_d1_req: float, g_min: float):
    """The valve command giving F' = f_d1_req (eq 39/46's division, the branch chosen by the sign of
    f_d1_req - f3, the gain guarded by g_min), saturated to [-1, 1]. Returns (u, saturated)."""
    r = f_d1_req - f3
    g = g_pos if r >= 0.0 else g_neg
    u = r / max(g, g_min)
    return min(max(u, -1.0), 1.0), abs(u) > 1.0


@njit(cache=True, error_model="numpy")
def cylinder_forces(law: ControlLaw, p1, p2):
    """Eq 43: F = A2 p2 - A1 p1 - p0 (A2 - A1) of the seven cylinders (positive extends)."""
    return law.area2_m2 * p2 - law.area1_m2 * p1 - law.p_ambient_pa * (law.area2_m2 - law.area1_m2)


@njit(cache=True, error_model="numpy")
def control_tick(law: ControlLaw, s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, integral,
                 s_hat, v_hat, initialised):
    """One tick of the dual controller (module docstring). Inputs: the seven measured strokes and chamber
    pressures; the stroke references and their first three derivatives; the seven-force distribution and
    its rate; the state (theta (6,), the force loop's integral, the observer's s_hat, v_hat (7,), whether
    it has run). Returns (u, saturated, force, target, friction_estimate, theta, integral, s_hat, v_hat):
    valve commands (7,), measured forces (7,), F* of the outer manifolds and F_ref of the middle cylinder
    (7,), F_R (6,) and the next state; the arguments are not written."""
    dt = law.dt_s
    # ---- velocity observer (the reference's acceleration as its input: its lag applies to deviations only)
    if initialised:
        s_hat = s_hat.copy()
        v_hat = v_hat.copy()
    else:
        s_hat = s_meas.copy()
        v_hat = s_d1.copy()
    w = law.observer_omega_rad_s
    innov = s_meas - s_hat
    v_hat += dt * (s_d2 + w * w * innov)
    s_hat += dt * (v_hat + 2.0 * law.observer_damping * w * innov)
    force = cylinder_forces(law, p1, p2)
    u = np.empty(7)
    saturated = np.zeros(7, dtype=np.bool_)
    target = np.empty(7)
    # ---- outer cylinders: I&I (eqs 33-41 corrected), M the joint-space inertia matrix
    M = law.inertia_kg
    mu1, mu2, lam, sig = law.mu1_per_s2, law.mu2_per_s, law.lambda_per_s, law.sigma_per_s
    s, v, F = s_meas[:6], v_hat[:6], force[:6]
    K = matvec(M, s_d2[:6]) - f_ref[:6]  # the load: M s_d'' - tau (eq 70's outer forces)
    K_d1 = matvec(M, s_d3[:6]) - f_ref_d1[:6]
    Mv = matvec(M, v)
    friction = theta - sig * Mv  # F_R (eq 41 corrected)
    nu = s_d2[:6] + mu2 * s_d1[:6] + mu1 * s_d[:6]
    nu_d1 = s_d3[:6] + mu2 * s_d2[:6] + mu1 * s_d1[:6]  # eq 40 with its dots
    F_star = matvec(M, nu - mu1 * s - mu2 * v) - K + friction
    zeta = F - F_star  # the manifold (eq 34)
    # zeta' = -lambda zeta with M s''_model = F + K - F_R
    f_d1_req = matvec(M, nu_d1 - mu1 * v) - mu2 * (F + K - friction) - K_d1 - lam * zeta
    for i in range(6):
        f3, g_pos, g_neg = force_rate_terms(valve_cylinder(law, i), s[i], v[i], p1[i], p2[i], law.p_supply_pa)
        u[i], saturated[i] = command_for_force_rate(f3, g_pos, g_neg, f_d1_req[i], law.gain_min_n_per_s)
        target[i] = F_star[i]
    theta_next = theta + dt * sig * (F + K - theta + sig * Mv)
    theta_next = np.minimum(np.maximum(theta_next, -law.friction_estimate_max_n), law.friction_estimate_max_n)
    # ---- middle cylinder: input-output linearisation with PI (eqs 42-47)
    err = f_ref[6] - force[6]
    nu_f = f_ref_d1[6] + law.force_kp_per_s * err + law.force_ki_per_s2 * integral
    f3, g_pos, g_neg = force_rate_terms(valve_cylinder(law, 6), s_meas[6], v_hat[6], p1[6], p2[6], law.p_supply_pa)
    u[6], saturated[6] = command_for_force_rate(f3, g_pos, g_neg, nu_f, law.gain_min_n_per_s)
    target[6] = f_ref[6]
    # the integrator stops while the valve is saturated in the direction that winds it up
    winding = saturated[6] and ((err > 0.0 and u[6] > 0.0) or (err < 0.0 and u[6] < 0.0))
    integral_next = integral if winding else integral + dt * err
    return u, saturated, force, target, friction, theta_next, integral_next, s_hat, v_hat


@njit(cache=True, error_model="numpy")
def _control_tick_entry(law, s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, integral, s_hat,
                        v_hat, initialised):
    # numba types a NamedTuple argument in Python (~100 us a call, measured), a plain tuple in C
    return control_tick(ControlLaw(*law), s_meas, p1, p2, s_d, s_d1, s_d2, s_d3, f_ref, f_ref_d1, theta, integral,
                        s_hat, v_hat, initialised)


# ====================================================================== state and step
class ControllerState(NamedTuple):
    """What the controller carries from tick to tick."""

    theta_n: np.ndarray  # (6,) I&I friction/disturbance estimator states (eq 41)
    force_integral_n_s: float  # middle force loop's integral of the error
    s_hat_m: np.ndarray  # (7,) observer: stroke
    v_hat_mps: np.ndarray  # (7,) observer: stroke rate
    initialised: bool = False


def initial_state() -> ControllerState:
    return ControllerState(np.zeros(6), 0.0, np.zeros(7), np.zeros(7), False)


class ControlOutput(NamedTuple):
    """One tick's valve commands, the next state, and what the dashboard and tests look at."""

    u: np.ndarray  # (7,) valve commands in [-1, 1]; +1 fills chamber 2 (extends)
    state: ControllerState
    force_n: np.ndarray  # (7,) measured cylinder forces (eq 43)
    force_target_n: np.ndarray  # (7,) F* of the outer manifolds; F_ref of the middle cylinder
    friction_estimate_n: np.ndarray  # (6,) F_R
    position_error_m: np.ndarray  # (7,) s - s_d
    saturated: np.ndarray  # (7,) bool


@dataclass(frozen=True, eq=False)
class Controller:
    """The dual controller for six position-controlled cylinders and one force-controlled one."""

    outer: CylinderModel  # n = 6
    middle: CylinderModel  # n = 1
    gains: ControlGains
    inertia_kg: np.ndarray  # (6, 6) joint-space inertia of the moving platform, as the controller believes it
    dt_s: float = 1e-3

    def __post_init__(self) -> None:
        if self.outer.n != 6 or self.middle.n != 1:
            raise ValueError(f"Controller needs 6 outer and 1 middle cylinder models, got {self.outer.n}, {self.middle.n}")
        M = np.array(self.inertia_kg, dtype=float)
        if M.shape != (6, 6) or not np.allclose(M, M.T) or np.min(np.linalg.eigvalsh(M)) <= 0:
            raise ValueError(f"inertia_kg must be a symmetric positive definite 6x6 matrix, got {M.tolist()}")
        M.setflags(write=False)
        object.__setattr__(self, "inertia_kg", M)  # (the normalised field itself, as __post_init__ may)
        check_range("dt_s", self.dt_s, 0.0, 0.02, lo_open=True)
        if self.outer.p_supply_pa != self.middle.p_supply_pa:
            raise ValueError("outer and middle cylinder models must assume the same supply pressure")

    def law(self) -> ControlLaw:
        """The :class:`ControlLaw` record of this controller (fresh read-only arrays)."""
        g, o, m = self.gains, self.outer, self.middle

        def per_cylinder(name):
            a = np.ascontiguousarray(np.concatenate([np.broadcast_to(getattr(o, name), (6,)),
                                                     np.broadcast_to(getattr(m, name), (1,))]), dtype=np.float64)
            a.setflags(write=False)
            return a

        rt = np.array([o.r_j_per_kgk * o.t_k] * 6 + [m.r_j_per_kgk * m.t_k])
        rt.setflags(write=False)
        return ControlLaw(
            g.mu1_per_s2, g.mu2_per_s, g.lambda_per_s, g.sigma_per_s, g.friction_estimate_max_n, g.force_kp_per_s,
            g.force_ki_per_s2, 2.0 * math.pi * g.observer_bandwidth_hz, g.observer_damping, g.gain_min_n_per_s,
            float(self.dt_s), float(o.p_supply_pa), per_cylinder("area1_m2"), per_cylinder("area2_m2"),
            per_cylinder("dead_length1_m"), per_cylinder("dead_length2_m"), per_cylinder("stroke_m"),
            per_cylinder("c_valve_m3_per_spa"), per_cylinder("b_critical"), per_cylinder("kappa"), rt,
            per_cylinder("p_ambient_pa"), self.inertia_kg)

    def step(self, state: ControllerState, stroke_m, p1_pa, p2_pa, ref, forces) -> ControlOutput:
        """One control tick (:func:`control_tick`).

        ``stroke_m``, ``p1_pa``, ``p2_pa``: the seven measured strokes and chamber pressures.
        ``ref``: :class:`~motionbridge.platform.kinematics.CylinderReferences` (length and three
        derivatives; the stroke reference is length minus retracted length).
        ``forces``: :class:`~motionbridge.platform.forces.ForceReference` (seven forces and rates).
        """
        def f(a):
            return np.ascontiguousarray(a, dtype=np.float64)

        s = f(stroke_m)
        u, sat, force, target, friction, theta, integral, s_hat, v_hat = _control_tick_entry(
            tuple(self.law()), s, f(p1_pa), f(p2_pa), f(ref.stroke_m), f(ref.length_d1), f(ref.length_d2),
            f(ref.length_d3), f(forces.force_n), f(forces.force_d1_n_s), f(state.theta_n),
            float(state.force_integral_n_s), f(state.s_hat_m), f(state.v_hat_mps), bool(state.initialised))
        return ControlOutput(u, ControllerState(theta, float(integral), s_hat, v_hat, True), force, target, friction,
                             s - f(ref.stroke_m), sat)


# ====================================================================== the controller's model
@dataclass(frozen=True)
class ModelMismatch:
    """How the controller's model differs from the plant's nominal values (the ``[control.model]``
    table): relative errors, multiplied by the ``--mismatch`` factor of the experiments."""

    mass_error: float = 0.10  # the controller believes the moving mass is 10 % larger
    conductance_error: float = -0.15  # ... and the valves 15 % weaker
    dead_volume_error: float = 0.0  # it knows the cylinders' dead volumes, not the tubes'

    def __post_init__(self) -> None:
        check_range("mass_error", self.mass_error, -0.5, 1.0)
        check_range("conductance_error", self.conductance_error, -0.5, 1.0)
        check_range("dead_volume_error", self.dead_volume_error, -0.5, 1.0)


def joint_space_inertia_kg(geom, pose=None) -> np.ndarray:
    """The platform's inertia seen by the six outer cylinders: Lambda = J_x^-T M(x) J_x^-1 (6x6).

    Its diagonal (about 430 kg per cylinder for the ServoFlight layout) is what a decentralised loop
    would use; its eigenvalues spread from about 120 to 980 kg, so a scalar mass per cylinder makes
    the light modes' loops several times faster than designed (with the tube's transport delay, a
    limit cycle). The controller therefore uses the whole matrix: the manifold's F* = Lambda (nu -
    mu1 s - mu2 s') - K + F_R decouples the platform's error dynamics (computed-torque in joint
    space), with K = Lambda s_d'' - tau carrying the distribution's load feed-forward.
    """
    from motionbridge.platform.dynamics import generalized_dynamics
    from motionbridge.platform.kinematics import jacobian

    x = geom.neutral_pose if pose is None else np.asarray(pose, dtype=float)
    M = generalized_dynamics(geom, x, np.zeros(6)).M
    Jinv = np.linalg.inv(jacobian(geom, x))
    L = Jinv.T @ M @ Jinv
    return 0.5 * (L + L.T)


def build_controller(geom, plant_params, gains: ControlGains | None = None,
                     mismatch: ModelMismatch | None = None, mismatch_scale: float = 1.0,
                     dt_s: float = 1e-3) -> Controller:
    """The controller for a platform and the nominal hardware values of its plant configuration.

    Nominal values come from ``plant_params`` (datasheet values: bore, rod, stroke from the geometry;
    dead volumes without the tubes; valve conductance; supply set pressure; adiabatic kappa) and are
    then made wrong by ``mismatch`` x ``mismatch_scale``; friction is unknown to it (F_R estimates it).
    """
    mm = mismatch or ModelMismatch()
    check_range("mismatch_scale", mismatch_scale, 0.0, 4.0)
    k_mass = 1.0 + mm.mass_error * mismatch_scale
    k_cond = 1.0 + mm.conductance_error * mismatch_scale
    k_vol = 1.0 + mm.dead_volume_error * mismatch_scale
    if min(k_mass, k_cond, k_vol) <= 0.05:
        raise ValueError(f"mismatch_scale {mismatch_scale} makes a model factor non-positive")
    gas, sup = plant_params.gas, plant_params.supply
    a2 = math.pi / 4 * geom.bore_m**2
    a1 = math.pi / 4 * (geom.bore_m**2 - geom.rod_m**2)
    inertia = joint_space_inertia_kg(geom) * k_mass + np.eye(6) * plant_params.outer.piston_mass_kg * k_mass

    def model(idx, cc, masses):
        return CylinderModel(
            area1_m2=a1[idx], area2_m2=a2[idx],
            dead_length1_m=np.full(len(idx), cc.dead_volume_1_m3 * k_vol) / a1[idx],
            dead_length2_m=np.full(len(idx), cc.dead_volume_2_m3 * k_vol) / a2[idx],
            stroke_m=geom.stroke_m[idx], mass_kg=masses * k_mass,
            c_valve_m3_per_spa=np.full(len(idx), cc.valve.c_supply_m3_per_spa * k_cond),
            b_critical=cc.valve.b_critical, p_supply_pa=gas.p_ambient_pa + sup.p_supply_gauge_pa,
            p_ambient_pa=gas.p_ambient_pa, kappa=gas.kappa, r_j_per_kgk=gas.r_j_per_kgk, t_k=gas.t_supply_k,
        )

    outer_idx = np.arange(6)
    outer = model(outer_idx, plant_params.outer, np.diag(inertia) / k_mass)
    middle = model(np.array([6]), plant_params.middle, np.array([plant_params.middle.piston_mass_kg]))
    return Controller(outer, middle, gains or ControlGains(), inertia, dt_s)


def control_settings(cfg) -> tuple[ControlGains, ModelMismatch]:
    """Gains and mismatch from the ``[control]`` table."""
    table = section(cfg, "control")
    gains = from_table(ControlGains, table.get("gains", {}), "control.gains")
    mismatch = from_table(ModelMismatch, table.get("model", {}), "control.model")
    return gains, mismatch
