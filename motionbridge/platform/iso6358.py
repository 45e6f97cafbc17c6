"""ISO 6358 flow through a pneumatic restriction, and the force-rate model of a cylinder driven by a 5/3
proportional valve: the one implementation the simulated plant, the controllers and the monitors call.

Flow (the paper's eqs 20-22, corrected as FACTS.md lists): a restriction of sonic conductance C
(m^3/(s Pa)) and critical pressure ratio b passes, from the upstream state (p_up, T_up) to p_down,

    m' = C rho0 p_up sqrt(T0 / T_up) psi(p_down / p_up)

with rho0 = 1.185 kg/m^3 the ISO 6358 reference density (100 kPa, 293.15 K) and

    psi(r) = 1                                     r <= b        (choked)
             sqrt(1 - ((r - b) / (1 - b))^2)       b < r <= r_l  (subsonic)
             psi(r_l) (1 - r) / (1 - r_l)          r_l < r <= 1  (laminar: a finite slope at r -> 1)

``r_lam >= 1`` drops the laminar tail (the square root runs to zero at r = 1). The flow is signed: when
p_b > p_a it runs from b to a, with b's temperature upstream.

Force-rate model (eqs 42-47, with eq 17's sign corrected): the cylinder force F = A2 p2 - A1 p1 -
p0 (A2 - A1) changes as F' = f3 + g(sign u) u, where f3 is the compression term of the piston's motion
and g the valve's gain per unit opening for either sign of the command: u > 0 fills chamber 2 from
the supply and exhausts chamber 1, u < 0 the reverse. The gain uses the flow per unit opening at the
reference temperature, never negative (a chamber above supply has no filling gain left).

Scalar functions, compiled with numba; under ``NUMBA_DISABLE_JIT=1`` the same code runs as Python.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

RHO0_KG_M3 = 1.185  # ISO 6358 reference density (100 kPa, 293.15 K)
T0_K = 293.15  # ISO 6358 reference temperature


@njit(cache=True, error_model="numpy")
def flow_function(ratio: float, b: float, ratio_laminar: float) -> float:
    """psi(r) of ISO 6358 for r = p_down / p_up (clipped to [0, 1]); see the module docstring."""
    r = min(max(ratio, 0.0), 1.0)
    if r <= b:
        return 1.0
    if r <= ratio_laminar:
        x = (r - b) / (1.0 - b)
        v = 1.0 - x * x
        return math.sqrt(v) if v > 0.0 else 0.0
    x_lam = (ratio_laminar - b) / (1.0 - b)
    return math.sqrt(1.0 - x_lam * x_lam) * (1.0 - r) / (1.0 - ratio_laminar)


@njit(cache=True, error_model="numpy")
def mass_flow(c_m3_per_spa: float, p_a_pa: float, t_a_k: float, p_b_pa: float, t_b_k: float, b: float,
              ratio_laminar: float) -> float:
    """Signed mass flow from a to b (kg/s) through a restriction of sonic conductance ``c_m3_per_spa``;
    negative when the flow runs from b to a. No conductance (or no pressure) gives no flow."""
    if c_m3_per_spa <= 0.0:
        return 0.0
    if p_a_pa >= p_b_pa:
        if p_a_pa <= 0.0:
            return 0.0
        return c_m3_per_spa * RHO0_KG_M3 * p_a_pa * math.sqrt(T0_K / t_a_k) * flow_function(
            p_b_pa / p_a_pa, b, ratio_laminar)
    if p_b_pa <= 0.0:
        return 0.0
    return -c_m3_per_spa * RHO0_KG_M3 * p_b_pa * math.sqrt(T0_K / t_b_k) * flow_function(
        p_a_pa / p_b_pa, b, ratio_laminar)


@njit(cache=True, error_model="numpy")
def series_conductance(c_a: float, c_b: float) -> float:
    """Two restrictions in series, ISO 6358's approximation 1/C^2 = 1/C_a^2 + 1/C_b^2; ``c_b <= 0``
    means there is no second restriction (C = C_a), ``c_a <= 0`` a closed one (C = 0)."""
    if c_b <= 0.0:
        return c_a
    if c_a <= 0.0:
        return 0.0
    return c_a * c_b / math.sqrt(c_a * c_a + c_b * c_b)


class ValveCylinder(NamedTuple):
    """What the force-rate model needs of one cylinder and its valve (SI; chamber 1 the rod side)."""

    area1_m2: float  # rod-side annulus
    area2_m2: float  # full bore
    dead_length1_m: float  # chamber 1's dead volume over its area, V01 / A1
    dead_length2_m: float  # chamber 2's, V02 / A2
    stroke_max_m: float
    c_valve_m3_per_spa: float  # sonic conductance of one flow path at full opening
    b_critical: float
    kappa: float  # the chambers' polytropic exponent
    rt_j_per_kg: float  # R T of the air in the chambers
    p_ambient_pa: float


@njit(cache=True, error_model="numpy")
def flow_per_opening(cyl: ValveCylinder, p_up_pa: float, p_down_pa: float) -> float:
    """Mass flow per unit valve opening from p_up to p_down at the reference temperature, >= 0."""
    return max(0.0, mass_flow(cyl.c_valve_m3_per_spa, p_up_pa, T0_K, p_down_pa, T0_K, cyl.b_critical, 1.0))


@njit(cache=True, error_model="numpy")
def force_rate_terms(cyl: ValveCylinder, stroke_m: float, v_mps: float, p1_pa: float, p2_pa: float,
                     p_supply_pa: float) -> tuple[float, float, float]:
    """(f3, g_pos, g_neg) of F' = f3 + g(sign u) u at the state (stroke, velocity, chamber pressures)
    with the supply at ``p_supply_pa``; the stroke is clipped to the cylinder's range."""
    s = min(max(stroke_m, 0.0), cyl.stroke_max_m)
    len2 = cyl.dead_length2_m + s
    len1 = cyl.dead_length1_m + cyl.stroke_max_m - s
    k = cyl.kappa
    f3 = -k * v_mps * (cyl.area2_m2 * p2_pa / len2 + cyl.area1_m2 * p1_pa / len1)
    krt = k * cyl.rt_j_per_kg
    p0 = cyl.p_ambient_pa
    g_pos = krt * (flow_per_opening(cyl, p_supply_pa, p2_pa) / len2 + flow_per_opening(cyl, p1_pa, p0) / len1)
    g_neg = krt * (flow_per_opening(cyl, p2_pa, p0) / len2 + flow_per_opening(cyl, p_supply_pa, p1_pa) / len1)
    return f3, g_pos, g_neg
