"""The pneumatic elements (the compiled functions the plant integrates) against closed forms, first
principles and solve_ivp (one cylinder)."""

from dataclasses import replace
import math

import numpy as np
import pytest
from hypothesis import given, strategies as st
from scipy.integrate import solve_ivp

from motionbridge.config import load_config
from motionbridge.conventions import G0_MPS2
from motionbridge.platform.plant import PlantParams
from motionbridge.platform.pneumatics import (
    CylinderParams,
    Effects,
    EndStopParams,
    FrictionParams,
    GasParams,
    ValveParams,
    apply_effects,
    backlash,
    chamber_d1,
    chamber_masses_kg,
    cylinder_rates,
    cylinder_records,
    end_stop_force,
    friction,
    gas_record,
    single_cylinder_rhs,
    spool_openings,
)

GAS = GasParams()
P0 = GAS.p_ambient_pa
PS = P0 + 8e5


def outer(effects: Effects = Effects(), **kw) -> CylinderParams:
    cfg = PlantParams.from_config(load_config()).outer
    return apply_effects(replace(cfg.cylinder(0.063, 0.020, 0.5), **kw), effects)


def cylinder_air_rates(cyl: CylinderParams, gas: GasParams, s_m, s_d1_mps, p1_pa, p2_pa, t1_k, t2_k, x_spool, z_m,
                       spool_target, p_supply_pa):
    """pneumatics.cylinder_rates of one cylinder, its P port at p_supply_pa and the supply temperature."""
    return cylinder_rates(cylinder_records([cyl])[0], gas_record(gas)[0], float(s_m), float(s_d1_mps), float(p1_pa),
                          float(p2_pa), float(t1_k), float(t2_k), float(x_spool), float(z_m), float(spool_target),
                          float(p_supply_pa), gas.t_supply_k)


def friction_of(fp: FrictionParams, v, z):
    return friction(cylinder_records([replace(outer(), friction=fp)])[0], float(v), float(z))


# ---------------------------------------------------------------- the 5/3 valve
def test_valve_path_signs_and_dead_zone():
    cyl = outer()
    args = dict(s_m=0.25, s_d1_mps=0.0, p1_pa=4e5, p2_pa=4e5, t1_k=293.15, t2_k=293.15, z_m=0.0, p_supply_pa=PS)
    r_pos = cylinder_air_rates(cyl, GAS, x_spool=0.5, spool_target=0.5, **args)
    r_neg = cylinder_air_rates(cyl, GAS, x_spool=-0.5, spool_target=-0.5, **args)
    assert r_pos.w2_kg_s > 0 > r_pos.w1_kg_s  # +u fills the bore side, exhausts the rod side: extends
    assert r_neg.w1_kg_s > 0 > r_neg.w2_kg_s
    assert r_pos.p2_d1 > 0 > r_pos.p1_d1
    # inside the dead zone only the leakage flows, far less than an open path
    r_dz = cylinder_air_rates(cyl, GAS, x_spool=0.5 * cyl.valve.dead_zone, spool_target=0.0, **args)
    assert abs(r_dz.w2_kg_s) < 0.02 * abs(r_pos.w2_kg_s)
    op, on = np.array([spool_openings(x, 0.02) for x in (-1.0, -0.02, 0.0, 0.02, 1.0)]).T
    assert op.tolist() == [0, 0, 0, 0, 1] and on.tolist() == [1, 0, 0, 0, 0]
    # no leakage, centred: nothing flows at all
    tight = outer(Effects(valve_leakage=False, piston_leakage=False))
    r0 = cylinder_air_rates(tight, GAS, x_spool=0.0, spool_target=0.0, **args)
    assert r0.w1_kg_s == 0.0 and r0.w2_kg_s == 0.0


@given(st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=50), st.floats(0.0, 0.2))
def test_backlash_stays_within_half_width_and_holds_small_reversals(cmds, width):
    y = 0.0
    for c in cmds:
        y_new = float(backlash(c, y, width))
        assert abs(y_new - c) <= 0.5 * width + 1e-12
        if abs(c - y) <= 0.5 * width:
            assert y_new == y
        y = y_new


# ---------------------------------------------------------------- chambers (eqs 15-17, corrected)
@given(st.floats(5e4, 1e6), st.floats(230.0, 360.0), st.floats(1e-5, 5e-3), st.floats(-5e-3, 5e-3),
       st.floats(-0.05, 0.05), st.floats(230.0, 360.0), st.floats(-200.0, 200.0))
def test_chamber_rates_obey_mass_and_first_law(p, t, v, vd, w, t_in, q):
    """m = pV/(RT) must change by the net inflow, U = pV/(kappa-1) by c_p sum(w T) + Q - p V'."""
    R, k = GAS.r_j_per_kgk, GAS.kappa
    cp = k * R / (k - 1)
    wt = w * t_in
    pd, td = chamber_d1(p, t, v, vd, w, wt, q, R, k)
    m_d1 = (pd * v + p * vd) / (R * t) - p * v * td / (R * t * t)
    u_d1 = (pd * v + p * vd) / (k - 1)
    assert m_d1 == pytest.approx(w, rel=1e-9, abs=1e-12)
    assert u_d1 == pytest.approx(cp * wt + q - p * vd, rel=1e-9, abs=1e-6)


def test_eq17_sign_compressing_bore_side_raises_pressure():
    cyl = outer(Effects.none())
    r = cylinder_air_rates(cyl, GAS, 0.25, -0.1, 4e5, 4e5, 293.15, 293.15, 0.0, 0.0, 0.0, PS)
    assert r.p2_d1 > 0 > r.p1_d1  # retracting: chamber 2 shrinks, chamber 1 grows
    a2 = cyl.area_2_m2
    _, v2, _, _ = cyl.volumes_m3(0.25)
    assert r.p2_d1 == pytest.approx(-GAS.kappa * 4e5 * a2 * (-0.1) / v2, rel=1e-12)


def test_closed_cylinder_is_adiabatic_gas_spring():
    """Valves closed, no leakage, no heat, no friction: p V^kappa and T V^(kappa-1) stay constant."""
    cyl = outer(Effects.none())
    cyl = replace(cyl, friction=replace(cyl.friction, f_coulomb_n=0.0, f_static_n=0.0, viscous_ns_per_m=0.0))
    x0 = [0.25, 0.3, 3e5, 4e5, 293.15, 293.15, 0.0, 0.0]
    sol = solve_ivp(lambda t, x: single_cylinder_rhs(t, x, 0.0, cyl, GAS, PS, load_mass_kg=50.0),
                    (0, 0.5), x0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    s, p1, p2, t2 = sol.y[0], sol.y[2], sol.y[3], sol.y[5]
    v1, v2, _, _ = cyl.volumes_m3(s)
    k = GAS.kappa
    assert np.ptp(s) > 0.01  # it did oscillate
    for inv in (p1 * v1**k, p2 * v2**k, t2 * v2 ** (k - 1)):
        assert np.max(np.abs(inv / inv[0] - 1.0)) < 1e-8


def test_heat_exchange_relaxes_to_wall_at_closed_form_rate():
    """Fixed volume, no flow: (T - Tw) decays with tau = m c_v / (h A_w) (linear for small offsets)."""
    cyl = outer(Effects(valve_leakage=False, piston_leakage=False))
    s = 0.25
    v1, v2, _, _ = cyl.volumes_m3(s)
    _, aw2 = cyl.wall_areas_m2(s)
    p, t = 5e5, GAS.t_wall_k + 0.5
    m = p * v2 / (GAS.r_j_per_kgk * t)
    cv = GAS.r_j_per_kgk / (GAS.kappa - 1)
    tau = m * cv / (cyl.h_wall_w_per_m2k * aw2)

    def f(_t, y):
        q = cyl.h_wall_w_per_m2k * aw2 * (GAS.t_wall_k - y[1])
        return np.array(chamber_d1(y[0], y[1], v2, 0.0, 0.0, 0.0, q, GAS.r_j_per_kgk, GAS.kappa), dtype=float)

    sol = solve_ivp(f, (0, tau), [p, t], rtol=1e-11, atol=[1e-6, 1e-10])
    dt_end = sol.y[1, -1] - GAS.t_wall_k
    assert dt_end == pytest.approx(0.5 * math.exp(-1.0), rel=2e-3)
    assert 0.3 < tau < 30.0  # polytropic, neither adiabatic nor isothermal on the control time scale


# ---------------------------------------------------------------- friction and end stops
@given(st.floats(-1.0, 1.0).filter(lambda v: abs(v) > 1e-4))
def test_lugre_steady_state_is_the_stribeck_curve(v):
    fp = FrictionParams()
    g = fp.f_coulomb_n + (fp.f_static_n - fp.f_coulomb_n) * math.exp(-(v / fp.v_stribeck_mps) ** 2)
    z_ss = math.copysign(g / fp.sigma0_n_per_m, v)
    force, z_d1 = friction_of(fp, v, z_ss)
    assert abs(z_d1) < 1e-12
    assert force == pytest.approx(math.copysign(g, v) + fp.viscous_ns_per_m * v, rel=1e-9)


def test_stiction_holds_below_breakaway_and_slides_above():
    """A 50 kg mass pushed by a force ramped up over 0.5 s and then held, on LuGre friction (no air).

    Held at 90 % of breakaway (above Coulomb) it stays in pre-sliding; at 150 % it slides."""
    fp = FrictionParams()
    c = cylinder_records([replace(outer(), friction=fp)])[0]

    def run(f_push):
        def rhs(t, y):
            force, z_d1 = friction(c, y[1], y[2])
            f = f_push * min(t / 0.5, 1.0)
            return [y[1], (f - force) / 50.0, z_d1]
        return solve_ivp(rhs, (0, 1.5), [0.0, 0.0, 0.0], method="LSODA", rtol=1e-9, atol=1e-12,
                         max_step=1e-3).y

    held = run(0.9 * fp.f_static_n)
    assert 0.9 * fp.f_static_n > fp.f_coulomb_n
    # LuGre's pre-sliding (bristle deflection plus the creep of the ramp) stays around a millimetre
    assert abs(held[0, -1]) < 2e-3
    assert abs(held[1, -1]) < 1e-4  # and it is stuck
    slid = run(1.5 * fp.f_static_n)
    assert slid[0, -1] > 0.05


@given(st.floats(-0.05, 0.55), st.floats(-2.0, 2.0))
def test_end_stop_never_pulls_and_is_zero_inside(s, v):
    es = EndStopParams()
    f = end_stop_force(es.stiffness_n_per_m, es.damping_ns_per_m, s, v, 0.5)
    if 0.0 <= s <= 0.5:
        assert f == 0.0
    elif s < 0.0:
        assert f >= 0.0
    else:
        assert f <= 0.0


def test_end_stops_stop_a_cylinder_driven_into_them():
    """Full extend: the piston decelerates in the cushion and stays within a few mm of the end."""
    cyl = outer()
    x0 = [0.40, 0.0, 4e5, 4e5, 293.15, 293.15, 0.0, 0.0]
    sol = solve_ivp(lambda t, x: single_cylinder_rhs(t, x, 1.0, cyl, GAS, PS, load_mass_kg=100.0),
                    (0, 1.5), x0, method="LSODA", rtol=1e-8, atol=1e-10, max_step=2e-4)
    s, v = sol.y[0], sol.y[1]
    assert s.max() > cyl.stroke_m  # it reached the end
    assert s.max() < cyl.stroke_m + 1e-2  # the cushion stopped it (the impact at full speed)
    assert np.max(np.abs(np.diff(s))) < 2e-4 * 5.0  # continuous: no teleport at max_step
    assert abs(v[-1]) < 1e-3  # and it came to rest against the stop, pressed by full air force
    assert s[-1] - cyl.stroke_m < 1.5 * cyl.area_2_m2 * 8e5 / cyl.end_stop.stiffness_n_per_m
    # the same in the other direction
    sol = solve_ivp(lambda t, x: single_cylinder_rhs(t, x, -1.0, cyl, GAS, PS, load_mass_kg=100.0),
                    (0, 1.5), [0.1, 0.0, 4e5, 4e5, 293.15, 293.15, 0.0, 0.0], method="LSODA", rtol=1e-8,
                    atol=1e-10, max_step=2e-4)
    assert -1e-2 < sol.y[0].min() < 0.0 and abs(sol.y[1, -1]) < 1e-3


# ---------------------------------------------------------------- one cylinder: mass bookkeeping, holding
def test_mass_conservation_in_each_chamber():
    """Integrated net mass inflow equals p V / (R T) of each chamber, with every effect on."""
    cyl = outer()

    def rhs(t, y):
        u = 0.6 * math.sin(2 * math.pi * 2.0 * t)
        d = single_cylinder_rhs(t, y[:8], u, cyl, GAS, PS, load_mass_kg=80.0, f_external_n=-80.0 * G0_MPS2)
        r = cylinder_air_rates(cyl, GAS, *y[[0, 1, 2, 3, 4, 5, 6, 7]], u, PS)
        return np.concatenate([d, [r.w1_kg_s, r.w2_kg_s]])

    x0 = np.array([0.25, 0.0, 3e5, 5e5, 293.15, 293.15, 0.0, 0.0])
    m0 = np.array(chamber_masses_kg(cyl, GAS, x0[0], x0[2], x0[3], x0[4], x0[5]))
    sol = solve_ivp(rhs, (0, 1.0), np.concatenate([x0, m0]), method="LSODA", rtol=1e-10, atol=1e-13)
    y = sol.y
    m1, m2 = chamber_masses_kg(cyl, GAS, y[0], y[2], y[3], y[4], y[5])
    assert np.ptp(m2) > 0.2 * m0[1]  # air really moved
    assert np.max(np.abs(m1 - y[8]) / m0[0]) < 1e-7
    assert np.max(np.abs(m2 - y[9]) / m0[1]) < 1e-7


def test_closed_valve_holds_a_load():
    """A vertical cylinder carrying 150 kg, valve centred: it settles on its gas spring and holds."""
    cyl = outer()
    load = 150.0
    w = (load + cyl.piston_mass_kg) * G0_MPS2
    p1 = 3e5
    p2 = (w + cyl.area_1_m2 * p1 + P0 * (cyl.area_2_m2 - cyl.area_1_m2)) / cyl.area_2_m2 * 0.97  # 3 % short
    x0 = [0.25, 0.0, p1, p2, 293.15, 293.15, 0.0, 0.0]
    sol = solve_ivp(lambda t, x: single_cylinder_rhs(t, x, 0.0, cyl, GAS, PS, load, -load * G0_MPS2),
                    (0, 3.0), x0, method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True)
    s = sol.sol(np.linspace(0, 3.0, 301))[0]
    # the valve's mid-position leakage lets it creep (a controller must hold it)
    assert np.max(np.abs(s - 0.25)) < 0.03  # it does not fall: under 3 cm in 3 s
    ideal = outer(Effects(valve_leakage=False, piston_leakage=False))
    sol = solve_ivp(lambda t, x: single_cylinder_rhs(t, x, 0.0, ideal, GAS, PS, load, -load * G0_MPS2),
                    (0, 3.0), x0, method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True)
    s = sol.sol(np.linspace(0, 3.0, 301))[0]
    assert abs(s[-1] - 0.25) < 2e-3  # sank onto its gas spring by about the 3 % force shortfall
    assert abs(s[-1] - s[-101]) < 2e-5  # no leakage: it holds still


def test_parameters_reject_bad_values_naming_them():
    with pytest.raises(ValueError, match="tau_s"):
        ValveParams(c_supply_m3_per_spa=5e-8, c_exhaust_m3_per_spa=5e-8, tau_s=-1.0)
    with pytest.raises(ValueError, match="f_static_n"):
        FrictionParams(f_static_n=10.0, f_coulomb_n=40.0)
    with pytest.raises(ValueError, match="rod_m"):
        replace(outer(), rod_m=0.07)
