"""The dual controller: signs and units of the laws, target error dynamics, closed loop with the plant."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from motionbridge.config import load_config
from motionbridge.experiments._closed_loop import run_closed_loop
from motionbridge.experiments.force_tracking import force_metrics
from motionbridge.experiments.roll_tracking import roll_metrics, roll_move
from motionbridge.platform.control import (
    ControlGains, Controller, CylinderModel, build_controller, command_for_force_rate, force_rate_model,
    initial_state, mass_flow_per_opening, valve_cylinder,
)
from motionbridge.platform.forces import ForceReference, ForceDistribution
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.kinematics import CylinderReferences
from motionbridge.platform.plant import PlantParams

CFG = load_config()
GEOM = servoflight()


def _model(n=1, mass=300.0):
    a2, a1 = np.pi / 4 * 0.063**2, np.pi / 4 * (0.063**2 - 0.020**2)
    return CylinderModel(
        area1_m2=np.full(n, a1), area2_m2=np.full(n, a2), dead_length1_m=np.full(n, 4e-5 / a1),
        dead_length2_m=np.full(n, 5e-5 / a2), stroke_m=np.full(n, 1.0), mass_kg=np.full(n, mass),
        c_valve_m3_per_spa=np.full(n, 5e-8), b_critical=0.3, p_supply_pa=9.0e5,
    )


def _chamber_rates(m: CylinderModel, s, v, p1, p2, u):
    """Independent statement of the corrected eqs 16-21: chamber-specific flows of a 5/3 valve."""
    ps, p0 = m.p_supply_pa, m.p_ambient_pa
    if u >= 0:
        m2 = u * mass_flow_per_opening(m, ps, p2)  # supply -> chamber 2
        m1 = -u * mass_flow_per_opening(m, p1, p0)  # chamber 1 -> exhaust
    else:
        m2 = u * mass_flow_per_opening(m, p2, p0)  # chamber 2 -> exhaust (u < 0: outflow)
        m1 = -u * mass_flow_per_opening(m, ps, p1)  # supply -> chamber 1
    k, rt = m.kappa, m.r_j_per_kgk * m.t_k
    V1 = m.area1_m2 * (m.dead_length1_m + m.stroke_m - s)
    V2 = m.area2_m2 * (m.dead_length2_m + s)
    p1d = k * (rt * m1 + p1 * m.area1_m2 * v) / V1  # V1 shrinks as s grows
    p2d = k * (rt * m2 - p2 * m.area2_m2 * v) / V2  # eq 17 with the corrected sign
    return p1d, p2d


@pytest.mark.parametrize("u", [-0.8, -0.2, 0.3, 1.0])
@pytest.mark.parametrize("v", [-0.3, 0.0, 0.25])
def test_force_rate_model_matches_the_chamber_equations(u, v):
    m = _model()
    s, p1, p2 = np.array([0.4]), np.array([3.5e5]), np.array([5.2e5])
    frm = force_rate_model(m, s, np.array([v]), p1, p2)
    assert frm.g_pos[0] > 0 and frm.g_neg[0] > 0
    p1d, p2d = _chamber_rates(m, s, v, p1, p2, u)
    F_d1 = m.area2_m2 * p2d - m.area1_m2 * p1d
    g = frm.g_pos if u >= 0 else frm.g_neg
    np.testing.assert_allclose(frm.f3_n_s + g * u, F_d1, rtol=1e-10)


def _command(frm, f_req, g_min=1e3):
    return command_for_force_rate(float(frm.f3_n_s[0]), float(frm.g_pos[0]), float(frm.g_neg[0]), f_req, g_min)


def test_command_sign_and_saturation():
    m = _model()
    frm = force_rate_model(m, np.array([0.4]), np.array([0.0]), np.array([3.5e5]), np.array([5.2e5]))
    u, sat = _command(frm, 2000.0)
    assert 0 < u < 1 and not sat
    np.testing.assert_allclose(frm.f3_n_s + frm.g_pos * u, 2000.0)
    u, _ = _command(frm, -2000.0)
    assert -1 < u < 0
    u, sat = _command(frm, 1e9)
    assert u == 1.0 and sat
    # chamber 2 at supply and chamber 1 at ambient: both paths of u > 0 carry no flow, g+ = 0;
    # the guard divides by g_min instead: a finite command
    frm = force_rate_model(m, np.array([0.4]), np.array([0.0]), np.array([101325.0]), np.array([9.0e5]))
    assert frm.g_pos[0] == 0.0
    u, sat = _command(frm, 500.0)
    assert u == pytest.approx(500.0 / 1e3) and not sat


def test_the_compiled_law_holds_the_models_cylinders():
    """The tick's record of the seven cylinders (valve_cylinder) is each model's iso6358 record."""
    ctrl = build_controller(GEOM, PlantParams.from_config(CFG))
    law = ctrl.law()
    cyls = ctrl.outer.valve_cylinders() + ctrl.middle.valve_cylinders()
    for i in range(7):
        assert tuple(valve_cylinder(law, i)) == pytest.approx(tuple(cyls[i]), rel=1e-15)
    assert law.p_supply_pa == ctrl.outer.p_supply_pa
    np.testing.assert_array_equal(law.inertia_kg, ctrl.inertia_kg)


def _refs(s_d, s_d1, s_d2, s_d3):
    z = np.zeros(1)
    stack = lambda a, b: np.concatenate([a, b])  # noqa: E731
    s = stack(np.full(6, s_d), z + 0.4)
    return CylinderReferences(s + 1.0, stack(np.full(6, s_d1), z), stack(np.full(6, s_d2), z),
                              stack(np.full(6, s_d3), z), s, np.ones(7, dtype=bool))


def test_single_cylinder_follows_the_target_error_dynamics():
    """On its own model (six identical decoupled cylinders), the I&I law gives
    M e'' = zeta - M (mu1 e + mu2 e'), zeta = zeta0 exp(-lambda t): compared with that linear ODE."""
    M = 300.0
    outer, middle = _model(6, M), _model(1, 10.0)
    gains = ControlGains(mu1_per_s2=400.0, mu2_per_s=40.0, lambda_per_s=60.0, sigma_per_s=5.0,
                         observer_bandwidth_hz=80.0)
    ctrl = Controller(outer, middle, gains, np.eye(6) * M, 1e-3)
    e0, s_d = 0.004, 0.5
    # the plant: cylinder 0 of the controller's own model, no friction, no load
    y = np.array([s_d + e0, 0.0, 4.0e5, 4.0e5 * outer.area1_m2[0] / outer.area2_m2[0]
                  + 101325 * (outer.area2_m2[0] - outer.area1_m2[0]) / outer.area2_m2[0]])
    state = initial_state()
    forces = ForceReference(np.zeros(7), np.zeros(7), ForceDistribution(np.zeros(7), 1.0, True, "measured"))
    ref = _refs(s_d, 0.0, 0.0, 0.0)
    errs, zetas = [], []
    m1 = replace(outer, **{f: getattr(outer, f)[:1] for f in ("area1_m2", "area2_m2", "dead_length1_m",
                                                               "dead_length2_m", "stroke_m", "mass_kg",
                                                               "c_valve_m3_per_spa")})
    for k in range(800):
        stroke = np.concatenate([np.full(6, y[0]), [0.4]])
        p1 = np.concatenate([np.full(6, y[2]), [3e5]])
        p2 = np.concatenate([np.full(6, y[3]), [5e5]])
        out = ctrl.step(state, stroke, p1, p2, ref, forces)
        state = out.state
        errs.append(y[0] - s_d)
        zetas.append(out.force_n[0] - out.force_target_n[0])
        u = out.u[0]

        def rhs(t, yy):
            p1d, p2d = _chamber_rates(m1, yy[0], yy[1], yy[2], yy[3], u)
            F = m1.force_n(yy[2], yy[3])
            return [yy[1], float(F[0]) / M, float(p1d[0]), float(p2d[0])]

        y = solve_ivp(rhs, (0, 1e-3), y, rtol=1e-10, atol=1e-12).y[:, -1]
    t = np.arange(800) * 1e-3
    # the reference: the target system driven by the manifold's decay, from the first tick's zeta
    zeta0, lam = zetas[0], gains.lambda_per_s
    ref_sol = solve_ivp(lambda tt, z: [z[1], zeta0 * np.exp(-lam * tt) / M - 400.0 * z[0] - 40.0 * z[1]],
                        (0, t[-1]), [e0, 0.0], t_eval=t, rtol=1e-10, atol=1e-14)
    err = np.array(errs)
    assert np.max(np.abs(err - ref_sol.y[0])) < 0.05 * e0  # discrete 1 kHz law and observer: within 5 %
    assert abs(err[-1]) < 0.01 * e0  # converged


def test_force_controller_tracks_a_force_step_with_its_pi_dynamics():
    """Middle cylinder at a fixed position: F - F_ref decays as the PI error dynamics (eq 47)."""
    outer, middle = _model(6, 300.0), _model(1, 10.0)
    a2, a1 = np.pi / 4 * 0.125**2, np.pi / 4 * (0.125**2 - 0.032**2)
    middle = replace(middle, area1_m2=np.array([a1]), area2_m2=np.array([a2]),
                     dead_length1_m=np.array([1.5e-4 / a1]), dead_length2_m=np.array([2e-4 / a2]),
                     c_valve_m3_per_spa=np.array([1.6e-7]))
    gains = ControlGains(force_kp_per_s=40.0, force_ki_per_s2=0.0)
    ctrl = Controller(outer, middle, gains, np.eye(6) * 300.0, 1e-3)
    p = np.array([3.0e5, 6.0e5])
    F0 = float(middle.force_n(p[0], p[1])[0])
    F_ref = F0 + 300.0
    state = initial_state()
    ref = _refs(0.5, 0.0, 0.0, 0.0)
    f = np.zeros(7)
    f[6] = F_ref
    forces = ForceReference(f, np.zeros(7), ForceDistribution(f, 1.0, True, "measured"))
    errs = []
    for k in range(100):
        stroke = np.concatenate([np.full(6, 0.5), [0.4]])
        p1 = np.concatenate([np.full(6, 3e5), [p[0]]])
        p2 = np.concatenate([np.full(6, 5e5), [p[1]]])
        out = ctrl.step(state, stroke, p1, p2, ref, forces)
        state = out.state
        errs.append(F_ref - float(middle.force_n(p[0], p[1])[0]))
        d1, d2 = _chamber_rates(middle, np.array([0.4]), 0.0, p[0:1], p[1:2], out.u[6])
        p = p + 1e-3 * np.array([d1[0], d2[0]])
    t = np.arange(100) * 1e-3
    expected = 300.0 * (1 - 40.0 * 1e-3) ** np.arange(100)  # the discrete first-order decay at K_P
    np.testing.assert_allclose(errs, expected, atol=3.0)
    assert abs(errs[-1]) < 10 and t[-1] > 0


def test_controller_rejects_a_bad_inertia():
    with pytest.raises(ValueError, match="inertia_kg"):
        Controller(_model(6), _model(1), ControlGains(), -np.eye(6))


def test_build_controller_applies_the_mismatch():
    params = PlantParams.from_config(CFG)
    c1 = build_controller(GEOM, params)
    c2 = build_controller(GEOM, params, mismatch_scale=2.0)
    c0 = build_controller(GEOM, params, mismatch_scale=0.0)
    assert c1.outer.c_valve_m3_per_spa[0] == pytest.approx(0.85 * params.outer.valve.c_supply_m3_per_spa)
    assert c2.outer.c_valve_m3_per_spa[0] == pytest.approx(0.70 * params.outer.valve.c_supply_m3_per_spa)
    np.testing.assert_allclose(c1.inertia_kg, 1.1 * c0.inertia_kg)


def test_closed_loop_at_rest_holds_neutral():
    n0 = GEOM.neutral_pose
    z = np.zeros(6)
    rec = run_closed_loop(CFG, lambda t: (n0, z, z, z), 3.0, seed=3)
    late = rec.t_s > 1.0
    assert np.max(np.abs(rec.pose_true[late, :3] - n0[:3])) < 1e-3
    assert np.max(np.abs(rec.pose_true[late, 3:] - n0[3:])) < np.radians(0.05)
    weight = GEOM.mass_kg * 9.80665
    assert abs(np.mean(rec.force_true_n[late, 6]) - weight) < 20.0


@pytest.fixture(scope="module")
def roll_runs():
    move = roll_move()
    ref = lambda t: move.sample(GEOM.neutral_pose, t)  # noqa: E731
    full = run_closed_loop(CFG, ref, move.end_s + 1.0)
    ideal = run_closed_loop(CFG, ref, move.end_s + 1.0, ideal_plant=True)
    return move, full, ideal


def test_roll_tracking_meets_half_the_papers_figures(roll_runs):
    move, full, _ = roll_runs
    m = roll_metrics(move, full)
    assert m["max_roll_error_deg"] <= 0.15  # paper 0.3 deg
    assert m["max_actuator_error_mm"] <= 5.0  # paper 10 mm
    assert m["motion_delay_ms"] <= 30.0  # paper about 60 ms
    assert m["forward_kinematics_failures"] == 0


def test_force_tracking_meets_the_papers_figure(roll_runs):
    _, full, _ = roll_runs
    assert force_metrics(full)["max_force_error_n"] <= 10.0  # paper 10 N


def test_the_non_ideal_effects_cost_tracking_accuracy(roll_runs):
    move, full, ideal = roll_runs
    assert roll_metrics(move, ideal)["max_roll_error_deg"] < roll_metrics(move, full)["max_roll_error_deg"]
