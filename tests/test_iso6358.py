"""The one ISO 6358 flow and force-rate model (motionbridge/platform/iso6358.py) against closed forms and
the chamber equations."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionbridge.platform.iso6358 import (RHO0_KG_M3, T0_K, ValveCylinder, flow_function, force_rate_terms,
                                           mass_flow, series_conductance)

B, R_LAM = 0.3, 0.995
C = 2.0e-8


def test_flow_function_branches_follow_the_closed_forms():
    assert flow_function(0.0, B, R_LAM) == 1.0 and flow_function(B, B, R_LAM) == 1.0
    for r in (0.4, 0.7, 0.9, 0.99):
        assert flow_function(r, B, R_LAM) == pytest.approx(math.sqrt(1.0 - ((r - B) / (1.0 - B)) ** 2), rel=1e-15)
    psi_lam = math.sqrt(1.0 - ((R_LAM - B) / (1.0 - B)) ** 2)
    for r in (0.996, 0.999):
        assert flow_function(r, B, R_LAM) == pytest.approx(psi_lam * (1.0 - r) / (1.0 - R_LAM), rel=1e-12)
    assert flow_function(1.0, B, R_LAM) == 0.0 and flow_function(1.5, B, R_LAM) == 0.0
    assert flow_function(-0.5, B, R_LAM) == 1.0
    # without the laminar tail the square root runs to zero at r = 1
    assert flow_function(0.999, B, 1.0) == pytest.approx(math.sqrt(1.0 - (0.699 / 0.7) ** 2), rel=1e-12)


def test_flow_function_is_continuous_and_falling():
    r = np.linspace(0.0, 1.0, 20001)
    psi = np.array([flow_function(x, B, R_LAM) for x in r])
    assert np.all(np.diff(psi) <= 1e-15)
    assert np.max(np.abs(np.diff(psi))) < 0.02  # no jump at b or at r_lam (the steepest step is by the tail)
    i = int(np.searchsorted(r, R_LAM))
    assert abs(psi[i] - psi[i - 1]) < 1e-3


def test_mass_flow_choked_value_and_temperature_factor():
    # choked: m' = C rho0 p_up sqrt(T0 / T_up)
    assert mass_flow(C, 8e5, T0_K, 1e5, T0_K, B, R_LAM) == pytest.approx(C * RHO0_KG_M3 * 8e5, rel=1e-15)
    assert mass_flow(C, 8e5, 4 * T0_K, 1e5, T0_K, B, R_LAM) == pytest.approx(C * RHO0_KG_M3 * 8e5 / 2, rel=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(1e4, 1e6), st.floats(1e4, 1e6), st.floats(250.0, 350.0), st.floats(250.0, 350.0))
def test_mass_flow_is_antisymmetric_and_takes_the_upstream_temperature(pa, pb, ta, tb):
    fwd, back = mass_flow(C, pa, ta, pb, tb, B, R_LAM), mass_flow(C, pb, tb, pa, ta, B, R_LAM)
    assert fwd == pytest.approx(-back, rel=1e-14, abs=1e-30)
    if pa > pb:
        up_t = ta
        assert fwd > 0.0
    else:
        up_t = tb
        assert fwd <= 0.0
    p_up, p_dn = max(pa, pb), min(pa, pb)
    want = C * RHO0_KG_M3 * p_up * math.sqrt(T0_K / up_t) * flow_function(p_dn / p_up, B, R_LAM)
    assert abs(fwd) == pytest.approx(want, rel=1e-14, abs=1e-30)


def test_no_conductance_or_no_pressure_gives_no_flow():
    assert mass_flow(0.0, 8e5, T0_K, 1e5, T0_K, B, R_LAM) == 0.0
    assert mass_flow(-1e-8, 8e5, T0_K, 1e5, T0_K, B, R_LAM) == 0.0
    assert mass_flow(C, 3e5, T0_K, 3e5, T0_K, B, R_LAM) == 0.0
    assert mass_flow(C, 0.0, T0_K, 0.0, T0_K, B, R_LAM) == 0.0


def test_series_conductance():
    assert series_conductance(3.0, 4.0) == pytest.approx(12.0 / 5.0, rel=1e-15)  # 1/C^2 = 1/9 + 1/16
    assert series_conductance(3.0, 0.0) == 3.0 and series_conductance(0.0, 4.0) == 0.0
    a = 1e-8
    assert series_conductance(a, a) == pytest.approx(a / math.sqrt(2.0), rel=1e-15)


CYL = ValveCylinder(area1_m2=2.7e-3, area2_m2=3.12e-3, dead_length1_m=0.03, dead_length2_m=0.025, stroke_max_m=1.0,
                    c_valve_m3_per_spa=C, b_critical=B, kappa=1.3, rt_j_per_kg=287.0 * 293.15, p_ambient_pa=1.013e5)


def _chamber_force_rate(cyl, s, v, p1, p2, ps, u):
    """F' from the chamber equations (eq 17 with its sign corrected): p2' = (k RT m2' - k p2 A2 v) / (A2 L2),
    p1' = (k RT m1' + k p1 A1 v) / (A1 L1), L2 = L02 + s, L1 = L01 + S - s, and the valve's flows for u:
    u > 0 fills 2 from supply and exhausts 1 to ambient, u < 0 the reverse; F = A2 p2 - A1 p1 - p0 (A2 - A1)."""
    k, rt, p0 = cyl.kappa, cyl.rt_j_per_kg, cyl.p_ambient_pa
    L2, L1 = cyl.dead_length2_m + s, cyl.dead_length1_m + cyl.stroke_max_m - s

    def w(p_up, p_dn):  # per unit opening, reference temperature, never negative
        if p_dn >= p_up:
            return 0.0
        r = p_dn / p_up
        psi = 1.0 if r <= cyl.b_critical else math.sqrt(1.0 - ((r - cyl.b_critical) / (1.0 - cyl.b_critical)) ** 2)
        return cyl.c_valve_m3_per_spa * RHO0_KG_M3 * p_up * psi

    if u >= 0.0:
        m2, m1 = u * w(ps, p2), -u * w(p1, p0)
    else:
        m2, m1 = u * w(p2, p0), -u * w(ps, p1)
    p2_d1 = (k * rt * m2 - k * p2 * cyl.area2_m2 * v) / (cyl.area2_m2 * L2)
    p1_d1 = (k * rt * m1 + k * p1 * cyl.area1_m2 * v) / (cyl.area1_m2 * L1)
    return cyl.area2_m2 * p2_d1 - cyl.area1_m2 * p1_d1


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-0.5, 0.5), st.floats(1.2e5, 8.5e5), st.floats(1.2e5, 8.5e5),
       st.floats(-1.0, 1.0))
def test_force_rate_terms_match_the_chamber_equations(s, v, p1, p2, u):
    f3, g_pos, g_neg = force_rate_terms(CYL, s, v, p1, p2, 9.0e5)
    got = f3 + (g_pos if u >= 0.0 else g_neg) * u
    want = _chamber_force_rate(CYL, s, v, p1, p2, 9.0e5, u)
    assert got == pytest.approx(want, rel=1e-10, abs=1e-6)
    assert g_pos >= 0.0 and g_neg >= 0.0


def test_a_chamber_above_supply_has_no_filling_gain():
    f3, g_pos, g_neg = force_rate_terms(CYL, 0.5, 0.0, 1.0e5 + 1.0, 9.5e5, 9.0e5)
    assert f3 == 0.0 and g_pos == 0.0  # chamber 2 above supply, chamber 1 at ambient: nothing flows for u > 0
    assert g_neg > 0.0
