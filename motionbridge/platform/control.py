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
from dataclasses import dataclass, replace

import numpy as np

from motionbridge.config import check_range

RHO0_KG_M3 = 1.185  # ISO 6358 reference density (100 kPa, 293.15 K)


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


def psi(ratio, b: float):
    """ISO 6358 flow function of the pressure ratio p_down / p_up (eq 22, second branch corrected:
    it holds for b < ratio < 1; at ratio >= 1 there is no forward flow)."""
    r = np.clip(ratio, 0.0, 1.0)
    sub = np.sqrt(np.maximum(0.0, 1.0 - ((r - b) / (1.0 - b)) ** 2))
    return np.where(r <= b, 1.0, sub)


def mass_flow_per_opening(model: CylinderModel, p_up_pa, p_down_pa) -> np.ndarray:
    """ISO 6358 (eq 20 with rho0 the reference density): w = C rho0 p_up psi(p_down/p_up), >= 0."""
    return model.c_valve_m3_per_spa * RHO0_KG_M3 * p_up_pa * psi(p_down_pa / p_up_pa, model.b_critical)


@dataclass(frozen=True, eq=False)
class ForceRateModel:
    """F' = f3 + g(sign u) u at the measured state (see the module docstring)."""

    f3_n_s: np.ndarray
    g_pos: np.ndarray
    g_neg: np.ndarray


def force_rate_model(model: CylinderModel, s_m, v_mps, p1_pa, p2_pa) -> ForceRateModel:
    s = np.clip(s_m, 0.0, model.stroke_m)
    len2 = model.dead_length2_m + s
    len1 = model.dead_length1_m + model.stroke_m - s
    k = model.kappa
    f3 = -k * v_mps * (model.area2_m2 * p2_pa / len2 + model.area1_m2 * p1_pa / len1)
    krt = k * model.r_j_per_kgk * model.t_k
    ps, p0 = model.p_supply_pa, model.p_ambient_pa
    w_fill2 = mass_flow_per_opening(model, ps, p2_pa)
    w_fill1 = mass_flow_per_opening(model, ps, p1_pa)
    w_ex2 = mass_flow_per_opening(model, p2_pa, p0)
    w_ex1 = mass_flow_per_opening(model, p1_pa, p0)
    return ForceRateModel(f3, krt * (w_fill2 / len2 + w_ex1 / len1), krt * (w_ex2 / len2 + w_fill1 / len1))


def command_for_force_rate(frm: ForceRateModel, f_d1_req, g_min: float):
    """The valve command giving F' = f_d1_req (eq 39/46's division, branch chosen by the sign),
    saturated to [-1, 1]. Returns (u, saturated)."""
    r = f_d1_req - frm.f3_n_s
    g = np.where(r >= 0.0, frm.g_pos, frm.g_neg)
    u = r / np.maximum(g, g_min)
    sat = np.abs(u) > 1.0
    return np.clip(u, -1.0, 1.0), sat


# ====================================================================== state and step
@dataclass(frozen=True, eq=False)
class ControllerState:
    """What the controller carries from tick to tick."""

    theta_n: np.ndarray  # (6,) I&I friction/disturbance estimator states (eq 41)
    force_integral_n_s: float  # middle force loop's integral of the error
    s_hat_m: np.ndarray  # (7,) observer: stroke
    v_hat_mps: np.ndarray  # (7,) observer: stroke rate
    initialised: bool = False


def initial_state() -> ControllerState:
    return ControllerState(np.zeros(6), 0.0, np.zeros(7), np.zeros(7), False)


@dataclass(frozen=True, eq=False)
class ControlOutput:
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
        object.__setattr__(self, "inertia_kg", M)
        check_range("dt_s", self.dt_s, 0.0, 0.02, lo_open=True)

    def _packed(self):
        if not hasattr(self, "_pk"):
            from motionbridge.platform import _control_kernel as CK

            P = np.zeros((7, CK.N_P))
            for rows, m in ((slice(0, 6), self.outer), (slice(6, 7), self.middle)):
                P[rows, CK.P_A1], P[rows, CK.P_A2] = m.area1_m2, m.area2_m2
                P[rows, CK.P_L1], P[rows, CK.P_L2] = m.dead_length1_m, m.dead_length2_m
                P[rows, CK.P_S], P[rows, CK.P_C], P[rows, CK.P_B] = m.stroke_m, m.c_valve_m3_per_spa, m.b_critical
            g, m = self.gains, self.outer
            if (m.p_supply_pa, m.p_ambient_pa, m.kappa, m.r_j_per_kgk * m.t_k) != (
                    self.middle.p_supply_pa, self.middle.p_ambient_pa, self.middle.kappa,
                    self.middle.r_j_per_kgk * self.middle.t_k):
                raise ValueError("outer and middle cylinder models must share supply, ambient and gas constants")
            G = np.zeros(CK.N_G)
            G[CK.G_MU1], G[CK.G_MU2], G[CK.G_LAM], G[CK.G_SIG] = g.mu1_per_s2, g.mu2_per_s, g.lambda_per_s, g.sigma_per_s
            G[CK.G_THMAX], G[CK.G_KP], G[CK.G_KI] = g.friction_estimate_max_n, g.force_kp_per_s, g.force_ki_per_s2
            G[CK.G_OBSW], G[CK.G_OBSZ] = 2.0 * math.pi * g.observer_bandwidth_hz, g.observer_damping
            G[CK.G_GMIN], G[CK.G_DT], G[CK.G_PS], G[CK.G_P0] = g.gain_min_n_per_s, self.dt_s, m.p_supply_pa, m.p_ambient_pa
            G[CK.G_KAPPA], G[CK.G_RT] = m.kappa, m.r_j_per_kgk * m.t_k
            object.__setattr__(self, "_pk", (CK, P, np.ascontiguousarray(self.inertia_kg), G))
        return self._pk

    def step(self, state: ControllerState, stroke_m, p1_pa, p2_pa, ref, forces) -> ControlOutput:
        """One control tick on the compiled kernel (same result as :meth:`step_reference`)."""
        CK, P, M, G = self._packed()
        f64 = np.float64
        s_meas = np.ascontiguousarray(stroke_m, dtype=f64)
        p1 = np.ascontiguousarray(p1_pa, dtype=f64)
        p2 = np.ascontiguousarray(p2_pa, dtype=f64)
        theta, s_hat, v_hat = state.theta_n.copy(), state.s_hat_m.copy(), state.v_hat_mps.copy()
        integ = np.array([state.force_integral_n_s])
        u, sat = np.empty(7), np.empty(7, dtype=np.bool_)
        F, target, FR = np.empty(7), np.empty(7), np.empty(6)
        s_d = np.ascontiguousarray(ref.stroke_m, dtype=f64)
        CK.control_tick(s_meas, p1, p2, s_d, np.ascontiguousarray(ref.length_d1, dtype=f64),
                        np.ascontiguousarray(ref.length_d2, dtype=f64), np.ascontiguousarray(ref.length_d3, dtype=f64),
                        np.ascontiguousarray(forces.force_n, dtype=f64),
                        np.ascontiguousarray(forces.force_d1_n_s, dtype=f64),
                        theta, s_hat, v_hat, integ, state.initialised, P, M, G, u, sat, F, target, FR)
        new_state = ControllerState(theta, float(integ[0]), s_hat, v_hat, True)
        return ControlOutput(u, new_state, F, target, FR, s_meas - s_d, sat)

    def step_reference(self, state: ControllerState, stroke_m, p1_pa, p2_pa, ref, forces) -> ControlOutput:
        """One control tick (readable numpy version of the compiled :meth:`step`).

        ``stroke_m``, ``p1_pa``, ``p2_pa``: the seven measured strokes and chamber pressures.
        ``ref``: :class:`~motionbridge.platform.kinematics.CylinderReferences` (length and three
        derivatives; the stroke reference is length minus retracted length).
        ``forces``: :class:`~motionbridge.platform.forces.ForceReference` (seven forces and rates).
        """
        g = self.gains
        dt = self.dt_s
        s_meas = np.asarray(stroke_m, dtype=float)
        p1 = np.asarray(p1_pa, dtype=float)
        p2 = np.asarray(p2_pa, dtype=float)
        s_d = ref.stroke_m
        s_d1, s_d2, s_d3 = ref.length_d1, ref.length_d2, ref.length_d3
        # ---- velocity observer (reference acceleration as its input; lag only on deviations)
        if not state.initialised:
            s_hat, v_hat = s_meas.copy(), s_d1.copy()
        else:
            s_hat, v_hat = state.s_hat_m, state.v_hat_mps
        w = 2.0 * math.pi * g.observer_bandwidth_hz
        innov = s_meas - s_hat
        v_hat = v_hat + dt * (s_d2 + w * w * innov)
        s_hat = s_hat + dt * (v_hat + 2.0 * g.observer_damping * w * innov)
        # ---- outer cylinders: I&I (eq 33-41, corrected), M the joint-space inertia matrix
        m = self.outer
        o = slice(0, 6)
        F = np.empty(7)
        F[o] = m.force_n(p1[o], p2[o])
        F[6] = self.middle.force_n(p1[6:], p2[6:])[0]
        M = self.inertia_kg
        s, v = s_meas[o], v_hat[o]
        mu1, mu2, lam, sig = g.mu1_per_s2, g.mu2_per_s, g.lambda_per_s, g.sigma_per_s
        K = M @ s_d2[o] - forces.force_n[o]
        K_d1 = M @ s_d3[o] - forces.force_d1_n_s[o]
        Mv = M @ v
        F_R = state.theta_n - sig * Mv
        nu = s_d2[o] + mu2 * s_d1[o] + mu1 * s_d[o]
        nu_d1 = s_d3[o] + mu2 * s_d2[o] + mu1 * s_d1[o]
        F_star = M @ (nu - mu1 * s - mu2 * v) - K + F_R
        zeta = F[o] - F_star
        # M s''_model = F + K - F_R
        f_d1_req = M @ (nu_d1 - mu1 * v) - mu2 * (F[o] + K - F_R) - K_d1 - lam * zeta
        u = np.empty(7)
        sat = np.empty(7, dtype=bool)
        u[o], sat[o] = command_for_force_rate(force_rate_model(m, s, v, p1[o], p2[o]), f_d1_req, g.gain_min_n_per_s)
        theta = state.theta_n + dt * sig * (F[o] + K - state.theta_n + sig * Mv)
        theta = np.clip(theta, -g.friction_estimate_max_n, g.friction_estimate_max_n)
        # ---- middle cylinder: input-output linearisation with PI (eq 42-47)
        F_ref, F_ref_d1 = forces.force_n[6], forces.force_d1_n_s[6]
        err = F_ref - F[6]
        nu_f = F_ref_d1 + g.force_kp_per_s * err + g.force_ki_per_s2 * state.force_integral_n_s
        frm = force_rate_model(self.middle, s_meas[6:], v_hat[6:], p1[6:], p2[6:])
        u6, sat6 = command_for_force_rate(frm, np.array([nu_f]), g.gain_min_n_per_s)
        u[6], sat[6] = u6[0], sat6[0]
        integral = state.force_integral_n_s
        winding = sat[6] and (np.sign(err) == np.sign(u[6]))
        if not winding:
            integral = integral + dt * err
        target = np.append(F_star, F_ref)
        new_state = replace(state, theta_n=theta, force_integral_n_s=float(integral), s_hat_m=s_hat,
                            v_hat_mps=v_hat, initialised=True)
        return ControlOutput(u, new_state, F, target, F_R, s_meas - s_d, sat)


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
