"""Pneumatic drive model: gas, 5/3 proportional valve (ISO 6358), chambers, tubes, friction, end stops.

The parameters (frozen dataclasses, the ``[plant]`` tables) and the equations of one cylinder, its valve
and its supply branch, compiled with numba: the functions the simulated plant's model
(:func:`motionbridge.platform._plant_kernel.rhs`) calls for each cylinder, and the tests call directly
(scalars; a cylinder as a :data:`CYLINDER_DTYPE` record, the gas as a :data:`GAS_DTYPE` record). ISO 6358
flow is :mod:`motionbridge.platform.iso6358`'s. SI, absolute pressures.

Cylinder coordinates (FACTS.md, docs/architecture.md): ``s`` is the piston position from the fully
retracted end; chamber 1 is the rod side (annulus A1, volume A1 (L01 + S - s) + tube), chamber 2 the
full bore (A2, volume A2 (L02 + s) + tube). The pneumatic force

    F = A2 p2 - A1 p1 - p0 (A2 - A1)                          (paper eq 13 / eq 43)

pushes the joints apart when positive (the atmosphere acts on the rod's cross-section; eq 27 leaves
that term out; this module and the plant use eq 43's definition everywhere).

Corrections to the paper (section 2.5), each checked by a test in ``tests/test_pneumatics.py``:

* eq 15-17 are adiabatic with one temperature. Here each chamber is an open system with its own
  temperature T_j and a wall heat flow Q_j = h A_w (T_wall - T_j) (not adiabatic: a real cylinder is
  polytropic). From U = c_v m T = p V / (kappa - 1), m = p V / (R T) and the first law
  U' = c_p sum(w_k T_k) + Q - p V':

      p' = (kappa R sum(w_k T_k) + (kappa - 1) Q - kappa p V') / V
      T' = T (p'/p + V'/V) - R T^2 m' / (p V),       m' = sum(w_k)

  with w_k the mass flow into the chamber along path k and T_k its upstream temperature (supply
  temperature for inflow, the chamber's own for outflow). With Q = 0 and T_k = T this is eq 15;
  eq 17's volume term has the wrong sign as printed (V2 grows with s: p2' = (kappa R T m2' -
  kappa p2 A2 s')/V2), as FACTS.md's errata say; eq 16 is right (V1 shrinks with s).
* eq 18-21 use one flow function for both chambers; a 5/3 valve has four paths (P->2 and 1->R open
  for spool x > 0, P->1 and 2->R for x < 0), each with its own conductance (:func:`valve_conductances`).
* eq 20's rho0 is the ISO 6358 reference density (1.185 kg/m^3 at 100 kPa, 293.15 K), and the
  upstream-temperature factor sqrt(T0/T_up) of ISO 6358 is kept (chambers heat and cool).
* eq 22's second branch holds for b < r < 1 (printed "<= b" twice); at r >= 1 the flow reverses
  (chamber pressure above supply occurs), and the square root's infinite slope at r -> 1 is replaced
  by a linear (laminar) region for r > r_lam (:func:`motionbridge.platform.iso6358.flow_function`), as
  ISO 6358-1:2013 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numba import njit

from motionbridge.config import check_range, require
from motionbridge.conventions import P_ATM_PA
from motionbridge.platform.iso6358 import RHO0_KG_M3, T0_K, mass_flow, series_conductance

#: ISO 6358 reference conditions (ISO 8778): 100 kPa, 293.15 K, 65 % humidity -> 1.185 kg/m^3.
RHO0_ISO_KG_M3 = RHO0_KG_M3
T0_ISO_K = T0_K


# ====================================================================== parameters
@dataclass(frozen=True)
class GasParams:
    """Air as an ideal gas, and the temperatures around it.

    R and kappa: dry air (R = 8.314462618 / 0.0289647 J/(kg K), kappa = c_p/c_v = 1.4).
    Supply air leaves the reservoir's aftercooler at room temperature; walls are at room temperature
    (large aluminium barrels, so the wall temperature is taken as constant).
    """

    r_j_per_kgk: float = 287.058
    kappa: float = 1.4
    t_supply_k: float = 293.15
    t_wall_k: float = 293.15
    t_ambient_k: float = 293.15
    p_ambient_pa: float = P_ATM_PA

    def __post_init__(self) -> None:
        check_range("r_j_per_kgk", self.r_j_per_kgk, 200.0, 400.0)
        check_range("kappa", self.kappa, 1.0, 1.7, lo_open=True)
        for name in ("t_supply_k", "t_wall_k", "t_ambient_k"):
            check_range(name, getattr(self, name), 200.0, 400.0)
        check_range("p_ambient_pa", self.p_ambient_pa, 5e4, 1.2e5)

    @property
    def speed_of_sound_mps(self) -> float:
        """At the supply temperature: sqrt(kappa R T) (about 343 m/s)."""
        return math.sqrt(self.kappa * self.r_j_per_kgk * self.t_supply_k)


@dataclass(frozen=True)
class ValveParams:
    """A 5/3 proportional directional valve (Festo MPYE-5 class) driving one cylinder.

    ``c_supply_m3_per_spa``/``c_exhaust_m3_per_spa``: ISO 6358 sonic conductance of the P->A/B and
    A/B->R paths at full opening; ``b_critical``: critical pressure ratio; ``ratio_laminar``: pressure
    ratio above which the flow is laminar (linear in the pressure difference);
    ``c_leak_m3_per_spa``: conductance that every path keeps at the spool's centre (the spool's
    radial clearance: an MPYE leaks at mid-position); ``dead_zone``: spool overlap as a fraction of
    the travel (no path opens for |x| below it); ``hysteresis``: width of the backlash between the
    command and the spool's target, as a fraction of the command range [-1, 1] (2 units);
    ``tau_s``: the spool's first-order time constant; ``rate_max_per_s``: the spool's largest speed
    (the actuator saturates: full travel -1 -> 1 takes at least 2 / rate_max).
    The sources and reasoning for each default value are in ``docs/plant.md``.
    """

    c_supply_m3_per_spa: float
    c_exhaust_m3_per_spa: float
    b_critical: float = 0.30
    ratio_laminar: float = 0.995
    c_leak_m3_per_spa: float = 3.0e-10
    dead_zone: float = 0.02
    hysteresis: float = 0.004
    tau_s: float = 2.0e-3
    rate_max_per_s: float = 400.0

    def __post_init__(self) -> None:
        check_range("c_supply_m3_per_spa", self.c_supply_m3_per_spa, 0.0, 1e-5, lo_open=True)
        check_range("c_exhaust_m3_per_spa", self.c_exhaust_m3_per_spa, 0.0, 1e-5, lo_open=True)
        check_range("b_critical", self.b_critical, 0.0, 0.9)
        check_range("ratio_laminar", self.ratio_laminar, 0.9, 0.99999)
        require(self.ratio_laminar > self.b_critical,
                f"ratio_laminar must exceed b_critical, got {self.ratio_laminar} <= {self.b_critical}")
        check_range("c_leak_m3_per_spa", self.c_leak_m3_per_spa, 0.0, 1e-8)
        check_range("dead_zone", self.dead_zone, 0.0, 0.5)
        check_range("hysteresis", self.hysteresis, 0.0, 0.5)
        check_range("tau_s", self.tau_s, 1e-5, 0.1)
        check_range("rate_max_per_s", self.rate_max_per_s, 1.0, 1e5)


@dataclass(frozen=True)
class TubeParams:
    """The tube between the valve's port and one chamber (both chambers have one of these).

    Modelled as (i) its volume, added to the chamber's (the tube's air is compressed with the
    chamber's: the pressure equalises along the tube in a few acoustic transits, well under the
    controller's time scales); (ii) a restriction in series with the valve, the pressure drop along
    the tube under flow, with the ISO 6358 series rule 1/C^2 = 1/C_valve^2 + 1/C_tube^2; and (iii)
    the transport delay of the pressure wave, length / speed of sound, applied to the valve's
    spool command (the flow change that the spool makes reaches the chamber that much later).
    ``c_m3_per_spa`` is the tube's own sonic conductance (see docs/plant.md for its estimate).
    """

    length_m: float = 1.5
    inner_diameter_m: float = 0.010
    c_m3_per_spa: float = 1.0e-7

    def __post_init__(self) -> None:
        check_range("length_m", self.length_m, 0.0, 20.0)
        check_range("inner_diameter_m", self.inner_diameter_m, 1e-3, 0.1)
        check_range("c_m3_per_spa", self.c_m3_per_spa, 0.0, 1e-5, lo_open=True)

    @property
    def volume_m3(self) -> float:
        return math.pi / 4.0 * self.inner_diameter_m**2 * self.length_m

    def delay_s(self, gas: GasParams) -> float:
        return self.length_m / gas.speed_of_sound_mps


@dataclass(frozen=True)
class FrictionParams:
    """Seal friction of one cylinder: LuGre (Canudas de Wit et al. 1995) with a Stribeck curve.

    With stiction (``stiction = True``): the bristle state z obeys z' = v - sigma0 |v| z / g(v),
    g(v) = F_c + (F_s - F_c) exp(-(v/v_s)^2), and F = sigma0 z + sigma1(v) z' + sigma2 v with
    sigma1(v) = sigma1 exp(-(v/v_sigma1)^2) (the velocity-dependent damping that keeps the model
    passive, Olsson 1996). It holds a static force up to F_s at rest (pre-sliding displacement F/sigma0)
    and its falling Stribeck branch causes stick-slip at low speed.
    Without (``stiction = False``, the idealised plant): F = F_c tanh(v / v_smooth) + sigma2 v.
    """

    f_static_n: float = 60.0
    f_coulomb_n: float = 40.0
    viscous_ns_per_m: float = 100.0
    v_stribeck_mps: float = 0.01
    sigma0_n_per_m: float = 2.0e5
    sigma1_ns_per_m: float = 1.0e3
    v_sigma1_mps: float = 0.01
    v_smooth_mps: float = 1.0e-3
    stiction: bool = True

    def __post_init__(self) -> None:
        check_range("f_coulomb_n", self.f_coulomb_n, 0.0, 1e4)
        check_range("f_static_n", self.f_static_n, self.f_coulomb_n, 1e4)
        check_range("viscous_ns_per_m", self.viscous_ns_per_m, 0.0, 1e5)
        check_range("v_stribeck_mps", self.v_stribeck_mps, 1e-5, 1.0)
        check_range("sigma0_n_per_m", self.sigma0_n_per_m, 1e2, 1e8)
        check_range("sigma1_ns_per_m", self.sigma1_ns_per_m, 0.0, 1e6)
        check_range("v_sigma1_mps", self.v_sigma1_mps, 1e-5, 1.0)
        check_range("v_smooth_mps", self.v_smooth_mps, 1e-6, 1.0)
        require(self.f_coulomb_n > 0.0 or not self.stiction,
                f"f_coulomb_n must be positive with stiction (LuGre divides by g(v)), got {self.f_coulomb_n}")


@dataclass(frozen=True)
class EndStopParams:
    """The cushioned ends of the stroke: a stiff one-sided spring-damper beyond s = 0 and s = S.

    F = max(0, k d + c d') with d the penetration: it never pulls, and it dissipates (docs/plant.md).
    """

    stiffness_n_per_m: float = 5.0e6
    damping_ns_per_m: float = 2.0e4

    def __post_init__(self) -> None:
        check_range("stiffness_n_per_m", self.stiffness_n_per_m, 1e3, 1e9)
        check_range("damping_ns_per_m", self.damping_ns_per_m, 0.0, 1e7)


@dataclass(frozen=True)
class IsolationValveParams:
    """The supply shut-off of one proportional valve: a 3/2 solenoid valve in the valve's supply branch
    (Festo VSVA / MS6-SV soft-start-and-dump class), normally closed and fail-safe.

    Energised: manifold -> branch open (the proportional valve's P port is fed). De-energised
    (commanded by the valve node, or power lost): the manifold port shut AND the branch vented to
    atmosphere, so a spool stuck open connects both chambers to atmosphere (one through the vented P
    port, the other through the valve's own exhaust) and the cylinder goes passive.

    ``c_supply_m3_per_spa``/``c_vent_m3_per_spa``: ISO 6358 sonic conductance of the manifold -> branch
    and branch -> atmosphere paths when fully open; ``b_critical``/``ratio_laminar``: as the valve's;
    ``branch_volume_m3``: the air between the shut-off valve and the proportional valve's spool (hose
    and the valve's P gallery); ``dead_time_s``: from the command to the armature moving (the coil's
    current and flux decay); then the poppet travels as a first-order lag ``tau_s``, rate limited to
    ``rate_max_per_s`` (position 1 = supply through, 0 = vented). The poppet closes the supply seat
    before it lifts the vent seat (supply open 2y - 1, vent open 1 - 2y, both shut at y = 1/2: no
    flow from the manifold straight to atmosphere). Defaults and their sources: docs/plant.md.
    """

    c_supply_m3_per_spa: float = 2.0e-7
    c_vent_m3_per_spa: float = 2.0e-7
    b_critical: float = 0.30
    ratio_laminar: float = 0.995
    branch_volume_m3: float = 1.0e-4
    dead_time_s: float = 0.010
    tau_s: float = 2.0e-3
    rate_max_per_s: float = 200.0

    def __post_init__(self) -> None:
        check_range("c_supply_m3_per_spa", self.c_supply_m3_per_spa, 0.0, 1e-5, lo_open=True)
        check_range("c_vent_m3_per_spa", self.c_vent_m3_per_spa, 0.0, 1e-5, lo_open=True)
        check_range("b_critical", self.b_critical, 0.0, 0.9)
        check_range("ratio_laminar", self.ratio_laminar, 0.9, 0.99999)
        require(self.ratio_laminar > self.b_critical,
                f"ratio_laminar must exceed b_critical, got {self.ratio_laminar} <= {self.b_critical}")
        check_range("branch_volume_m3", self.branch_volume_m3, 1e-6, 0.1)
        check_range("dead_time_s", self.dead_time_s, 0.0, 0.5)
        check_range("tau_s", self.tau_s, 1e-4, 0.1)
        check_range("rate_max_per_s", self.rate_max_per_s, 1.0, 1e5)


@dataclass(frozen=True)
class CylinderParams:
    """One cylinder with its valve and tubes (geometry from the platform, the rest from ``[plant]``).

    ``dead_volume_1_m3``/``dead_volume_2_m3``: the chambers' volumes at the far end of the stroke
    (end caps, cushioning spaces, ports) excluding the tubes; ``piston_mass_kg``: piston, rod and rod
    eye moving along the axis (the paper's M for the cylinder alone); ``h_wall_w_per_m2k``: heat
    transfer coefficient between the air and the chamber walls; ``piston_leak_kg_per_spa``: laminar
    leakage across the piston seal, mass flow per pressure difference.
    """

    bore_m: float
    rod_m: float
    stroke_m: float
    valve: ValveParams
    tube: TubeParams = TubeParams()
    friction: FrictionParams = FrictionParams()
    end_stop: EndStopParams = EndStopParams()
    dead_volume_1_m3: float = 4.0e-5
    dead_volume_2_m3: float = 5.0e-5
    piston_mass_kg: float = 3.0
    h_wall_w_per_m2k: float = 40.0
    piston_leak_kg_per_spa: float = 8.0e-11
    tubes: bool = True  # False: no tube volume, restriction or delay (the paper's model)
    isolation: IsolationValveParams = IsolationValveParams()
    isolation_branch: bool = True  # False: an ideal, instant shut-off (no branch volume, restriction or delay)

    def __post_init__(self) -> None:
        check_range("bore_m", self.bore_m, 0.005, 1.0)
        check_range("rod_m", self.rod_m, 0.0, self.bore_m, lo_open=True, hi_open=True)
        check_range("stroke_m", self.stroke_m, 0.0, 5.0, lo_open=True)
        check_range("dead_volume_1_m3", self.dead_volume_1_m3, 0.0, 1.0, lo_open=True)
        check_range("dead_volume_2_m3", self.dead_volume_2_m3, 0.0, 1.0, lo_open=True)
        check_range("piston_mass_kg", self.piston_mass_kg, 0.0, 1e3, lo_open=True)
        check_range("h_wall_w_per_m2k", self.h_wall_w_per_m2k, 0.0, 1e4)
        check_range("piston_leak_kg_per_spa", self.piston_leak_kg_per_spa, 0.0, 1e-6)

    # ------------------------------------------------------------------ derived
    @property
    def area_1_m2(self) -> float:
        """A1, the rod-side annulus."""
        return math.pi / 4.0 * (self.bore_m**2 - self.rod_m**2)

    @property
    def area_2_m2(self) -> float:
        """A2, the full bore."""
        return math.pi / 4.0 * self.bore_m**2

    @property
    def tube_volume_m3(self) -> float:
        return self.tube.volume_m3 if self.tubes else 0.0

    @property
    def c_tube_m3_per_spa(self) -> float:
        """The tube's series conductance; 0 stands for 'no tube' (no restriction)."""
        return self.tube.c_m3_per_spa if self.tubes else 0.0

    def tube_delay_s(self, gas: GasParams) -> float:
        return self.tube.delay_s(gas) if self.tubes else 0.0

    def volumes_m3(self, s_m, s_d1_mps=0.0):
        """(V1, V2, V1', V2') at stroke s and stroke rate s'."""
        a1, a2 = self.area_1_m2, self.area_2_m2
        vt = self.tube_volume_m3
        v1 = self.dead_volume_1_m3 + vt + a1 * (self.stroke_m - np.asarray(s_m))
        v2 = self.dead_volume_2_m3 + vt + a2 * np.asarray(s_m)
        return v1, v2, -a1 * np.asarray(s_d1_mps), a2 * np.asarray(s_d1_mps)

    def wall_areas_m2(self, s_m):
        """Heat-exchange areas (A_w1, A_w2): barrel length of each chamber plus both end faces.

        The dead volumes and the tubes are counted as barrel of the same bore (their length
        V0/A); the rod's surface is part of chamber 1's walls.
        """
        s = np.asarray(s_m)
        d, dr = self.bore_m, self.rod_m
        a1, a2 = self.area_1_m2, self.area_2_m2
        vt = self.tube_volume_m3
        len1 = (self.dead_volume_1_m3 + vt) / a1 + self.stroke_m - s
        len2 = (self.dead_volume_2_m3 + vt) / a2 + s
        aw1 = math.pi * (d + dr) * len1 + 2.0 * a1
        aw2 = math.pi * d * len2 + 2.0 * a2
        return aw1, aw2

    def force_n(self, p1_pa, p2_pa, p_ambient_pa: float = P_ATM_PA):
        """F = A2 p2 - A1 p1 - p0 (A2 - A1) (eq 43's definition; positive pushes the joints apart)."""
        a1, a2 = self.area_1_m2, self.area_2_m2
        return a2 * np.asarray(p2_pa) - a1 * np.asarray(p1_pa) - p_ambient_pa * (a2 - a1)


@dataclass(frozen=True)
class Effects:
    """The non-ideal effects of a real pneumatic platform, each switchable (all on by default).

    ``stiction``: LuGre friction with breakaway above Coulomb (off: smooth Coulomb + viscous);
    ``valve_dead_zone``; ``valve_hysteresis``; ``piston_leakage``; ``valve_leakage``;
    ``tubes``: tube volumes, their pressure drop and the pressure wave's transport delay;
    ``heat_exchange``: wall heat transfer (off: adiabatic chambers, the paper's eq 15);
    ``supply_line_drop``: the restriction and manifold between reservoir and valves;
    ``reservoir_sag``: the reservoir's pressure falls when the compressor cannot keep up
    (off: a stiff supply at the set pressure);
    ``isolation_branch``: each valve's supply shut-off (:class:`IsolationValveParams`) as a real 3/2
    solenoid valve: switching time, the branch's volume vented through the valve's vent path, the
    restriction of its supply path (off: an ideal shut-off, the P port at the manifold's pressure or,
    isolated, at atmosphere at once).
    """

    stiction: bool = True
    valve_dead_zone: bool = True
    valve_hysteresis: bool = True
    piston_leakage: bool = True
    valve_leakage: bool = True
    tubes: bool = True
    heat_exchange: bool = True
    supply_line_drop: bool = True
    reservoir_sag: bool = True
    isolation_branch: bool = True

    @classmethod
    def none(cls) -> "Effects":
        """Every non-ideal effect off: the paper's model (adiabatic, no tubes, no leakage)."""
        return cls(**{f: False for f in cls.__dataclass_fields__})


def apply_effects(cyl: CylinderParams, fx: Effects) -> CylinderParams:
    """The cylinder as simulated with the effects ``fx``: switched-off effects get neutral values."""
    valve = replace(
        cyl.valve,
        dead_zone=cyl.valve.dead_zone if fx.valve_dead_zone else 0.0,
        hysteresis=cyl.valve.hysteresis if fx.valve_hysteresis else 0.0,
        c_leak_m3_per_spa=cyl.valve.c_leak_m3_per_spa if fx.valve_leakage else 0.0,
    )
    return replace(
        cyl,
        valve=valve,
        friction=replace(cyl.friction, stiction=cyl.friction.stiction and fx.stiction),
        piston_leak_kg_per_spa=cyl.piston_leak_kg_per_spa if fx.piston_leakage else 0.0,
        h_wall_w_per_m2k=cyl.h_wall_w_per_m2k if fx.heat_exchange else 0.0,
        tubes=cyl.tubes and fx.tubes,
        isolation_branch=cyl.isolation_branch and fx.isolation_branch,
    )


# ====================================================================== records for the compiled equations
#: The gas as the compiled equations read it (a numpy record; :func:`gas_record`). numpy structured
#: records rather than NamedTuples: numba resolves a structured array's type at a call in about a
#: microsecond, a NamedTuple of arrays in tens to a hundred (measured: 140 us for the plant's), and
#: the plant's records cross from Python into the compiled tick once per control tick.
GAS_FIELDS = [("r_j_per_kgk", "f8"), ("kappa", "f8"), ("t_supply_k", "f8"), ("t_wall_k", "f8"),
              ("t_ambient_k", "f8"), ("p_ambient_pa", "f8")]
GAS_DTYPE = np.dtype(GAS_FIELDS, align=True)

#: One cylinder as the compiled equations read it (SI; :func:`cylinder_records`). The chambers' dead
#: volumes include the tubes'; ``c_tube_m3_per_spa`` = 0 is no tube restriction.
CYLINDER_DTYPE = np.dtype([
    ("area1_m2", "f8"), ("area2_m2", "f8"), ("stroke_m", "f8"), ("bore_m", "f8"), ("rod_m", "f8"),
    ("dead_volume1_m3", "f8"), ("dead_volume2_m3", "f8"), ("piston_mass_kg", "f8"), ("h_wall_w_per_m2k", "f8"),
    ("piston_leak_kg_per_spa", "f8"),
    # valve and tube (ValveParams, TubeParams)
    ("c_supply_m3_per_spa", "f8"), ("c_exhaust_m3_per_spa", "f8"), ("c_leak_m3_per_spa", "f8"),
    ("c_tube_m3_per_spa", "f8"), ("b_critical", "f8"), ("ratio_laminar", "f8"), ("dead_zone", "f8"),
    ("spool_tau_s", "f8"), ("spool_rate_max_per_s", "f8"),
    # friction (FrictionParams)
    ("stiction", "?"), ("f_static_n", "f8"), ("f_coulomb_n", "f8"), ("viscous_ns_per_m", "f8"),
    ("v_stribeck_mps", "f8"), ("sigma0_n_per_m", "f8"), ("sigma1_ns_per_m", "f8"), ("v_sigma1_mps", "f8"),
    ("v_smooth_mps", "f8"),
    # end stops (EndStopParams)
    ("stop_stiffness_n_per_m", "f8"), ("stop_damping_ns_per_m", "f8"),
    # the supply shut-off and its branch (IsolationValveParams); isolation_branch False: an ideal shut-off
    ("isolation_branch", "?"), ("iso_c_supply_m3_per_spa", "f8"), ("iso_c_vent_m3_per_spa", "f8"),
    ("iso_b_critical", "f8"), ("iso_ratio_laminar", "f8"), ("branch_volume_m3", "f8"), ("iso_tau_s", "f8"),
    ("iso_rate_max_per_s", "f8"),
], align=True)


def gas_fields(gas: GasParams) -> dict:
    return {"r_j_per_kgk": gas.r_j_per_kgk, "kappa": gas.kappa, "t_supply_k": gas.t_supply_k,
            "t_wall_k": gas.t_wall_k, "t_ambient_k": gas.t_ambient_k, "p_ambient_pa": gas.p_ambient_pa}


def record(dtype: np.dtype, values: dict) -> np.ndarray:
    """A read-only (1,) structured array of ``dtype`` with every field from ``values``."""
    require(set(values) == set(dtype.names), f"record fields {sorted(set(dtype.names) ^ set(values))} unmatched")
    r = np.zeros(1, dtype=dtype)
    for k, v in values.items():
        r[k] = v
    r.setflags(write=False)
    return r


def gas_record(gas: GasParams) -> np.ndarray:
    """(1,) GAS_DTYPE: the gas record of the compiled equations (read ``g = gas_record(gas)[0]``)."""
    return record(GAS_DTYPE, gas_fields(gas))


def cylinder_records(cyls) -> np.ndarray:
    """(n,) CYLINDER_DTYPE, read-only: the cylinders of a sequence of :class:`CylinderParams`."""
    out = np.zeros(len(cyls), dtype=CYLINDER_DTYPE)
    for i, c in enumerate(cyls):
        v, f, e, iso = c.valve, c.friction, c.end_stop, c.isolation
        row = dict(
            area1_m2=c.area_1_m2, area2_m2=c.area_2_m2, stroke_m=c.stroke_m, bore_m=c.bore_m, rod_m=c.rod_m,
            dead_volume1_m3=c.dead_volume_1_m3 + c.tube_volume_m3, dead_volume2_m3=c.dead_volume_2_m3 + c.tube_volume_m3,
            piston_mass_kg=c.piston_mass_kg, h_wall_w_per_m2k=c.h_wall_w_per_m2k,
            piston_leak_kg_per_spa=c.piston_leak_kg_per_spa,
            c_supply_m3_per_spa=v.c_supply_m3_per_spa, c_exhaust_m3_per_spa=v.c_exhaust_m3_per_spa,
            c_leak_m3_per_spa=v.c_leak_m3_per_spa, c_tube_m3_per_spa=c.c_tube_m3_per_spa, b_critical=v.b_critical,
            ratio_laminar=v.ratio_laminar, dead_zone=v.dead_zone, spool_tau_s=v.tau_s,
            spool_rate_max_per_s=v.rate_max_per_s,
            stiction=f.stiction, f_static_n=f.f_static_n, f_coulomb_n=f.f_coulomb_n, viscous_ns_per_m=f.viscous_ns_per_m,
            v_stribeck_mps=f.v_stribeck_mps, sigma0_n_per_m=f.sigma0_n_per_m, sigma1_ns_per_m=f.sigma1_ns_per_m,
            v_sigma1_mps=f.v_sigma1_mps, v_smooth_mps=f.v_smooth_mps,
            stop_stiffness_n_per_m=e.stiffness_n_per_m, stop_damping_ns_per_m=e.damping_ns_per_m,
            isolation_branch=c.isolation_branch, iso_c_supply_m3_per_spa=iso.c_supply_m3_per_spa,
            iso_c_vent_m3_per_spa=iso.c_vent_m3_per_spa, iso_b_critical=iso.b_critical,
            iso_ratio_laminar=iso.ratio_laminar, branch_volume_m3=iso.branch_volume_m3, iso_tau_s=iso.tau_s,
            iso_rate_max_per_s=iso.rate_max_per_s)
        require(set(row) == set(CYLINDER_DTYPE.names), "cylinder record fields unmatched")
        for k, val in row.items():
            out[i][k] = val
    out.setflags(write=False)
    return out


# ====================================================================== the valve (scalar, compiled)
@njit(cache=True, error_model="numpy", inline="always")
def spool_openings(x_spool, dead_zone):
    """Openings (positive, negative) in [0, 1] of a spool at x in [-1, 1] with overlap ``dead_zone``:
    positive opens the P->2 and 1->R paths (x > 0, extending), negative P->1 and 2->R (x < 0)."""
    span = 1.0 - dead_zone
    return max(x_spool - dead_zone, 0.0) / span, max(-x_spool - dead_zone, 0.0) / span


@njit(cache=True, error_model="numpy", inline="always")
def spool_d1(x_spool, target, tau_s, rate_max_per_s):
    """Spool velocity: first-order lag to the (delayed, hysteretic) target clipped to [-1, 1], rate-limited."""
    tgt = min(max(target, -1.0), 1.0)
    return min(max((tgt - x_spool) / tau_s, -rate_max_per_s), rate_max_per_s)


@njit(cache=True, error_model="numpy", inline="always")
def backlash(command, previous_output, width):
    """The valve's hysteresis as a backlash (play) operator of total width ``width``: the output follows
    the command only once the command has moved more than width/2 away from it."""
    h = 0.5 * width
    return min(max(previous_output, command - h), command + h)


@njit(cache=True, error_model="numpy", inline="always")
def valve_conductances(c, x_spool):
    """Sonic conductances (P->2, 2->R, P->1, 1->R) of cylinder ``c``'s 5/3 valve at spool x, each path in
    series with the tube (eqs 18-21, corrected: one path each; the leakage every path keeps)."""
    op, on = spool_openings(x_spool, c["dead_zone"])
    cl, ct = c["c_leak_m3_per_spa"], c["c_tube_m3_per_spa"]
    cs, ce = c["c_supply_m3_per_spa"], c["c_exhaust_m3_per_spa"]
    return (series_conductance(cs * op + cl, ct), series_conductance(ce * on + cl, ct),
            series_conductance(cs * on + cl, ct), series_conductance(ce * op + cl, ct))


# ====================================================================== chambers, friction, end stops
@njit(cache=True, error_model="numpy", inline="always")
def chamber_d1(p_pa, t_k, v_m3, v_d1_m3ps, w_in_kg_s, wt_in_kgk_s, q_in_w, r_j_per_kgk, kappa):
    """(p', T') of one open chamber from its net mass inflow ``w_in_kg_s``, its enthalpy inflow
    ``wt_in_kgk_s`` = sum w_k T_k (T_k each flow's upstream temperature) and the wall heat ``q_in_w``
    (eqs 15-17, corrected; the module docstring)."""
    p_d1 = (kappa * r_j_per_kgk * wt_in_kgk_s + (kappa - 1.0) * q_in_w - kappa * p_pa * v_d1_m3ps) / v_m3
    t_d1 = t_k * (p_d1 / p_pa + v_d1_m3ps / v_m3) - r_j_per_kgk * t_k * t_k * w_in_kg_s / (p_pa * v_m3)
    return p_d1, t_d1


@njit(cache=True, error_model="numpy", inline="always")
def friction(c, v_mps, z_m):
    """(force opposing the motion, bristle rate z') of the seals of cylinder ``c`` (:class:`FrictionParams`)."""
    if not c["stiction"]:
        return c["f_coulomb_n"] * math.tanh(v_mps / c["v_smooth_mps"]) + c["viscous_ns_per_m"] * v_mps, 0.0
    fs, fc, sig0 = c["f_static_n"], c["f_coulomb_n"], c["sigma0_n_per_m"]
    g = fc + (fs - fc) * math.exp(-(v_mps / c["v_stribeck_mps"]) ** 2)
    z_d1 = v_mps - sig0 * abs(v_mps) * z_m / g
    sig1 = c["sigma1_ns_per_m"] * math.exp(-(v_mps / c["v_sigma1_mps"]) ** 2)
    return sig0 * z_m + sig1 * z_d1 + c["viscous_ns_per_m"] * v_mps, z_d1


@njit(cache=True, error_model="numpy", inline="always")
def end_stop_force(stiffness_n_per_m, damping_ns_per_m, s_m, s_d1_mps, stroke_m):
    """Axial force of the cushioned end stops (positive extends): a one-sided spring-damper beyond
    s = 0 and s = S that never pulls."""
    if s_m < 0.0:
        return max(stiffness_n_per_m * (-s_m) - damping_ns_per_m * s_d1_mps, 0.0)
    if s_m > stroke_m:
        return -max(stiffness_n_per_m * (s_m - stroke_m) + damping_ns_per_m * s_d1_mps, 0.0)
    return 0.0


def end_stop_energy_j(es: EndStopParams, s_m, stroke_m: float):
    """Elastic energy stored in the end stops' springs."""
    s = np.asarray(s_m, dtype=float)
    d = np.maximum(-s, 0.0) + np.maximum(s - stroke_m, 0.0)
    return 0.5 * es.stiffness_n_per_m * d * d


# ====================================================================== one cylinder
class CylinderRates(NamedTuple):
    """What one cylinder produces at one instant: rates of its states, its axial forces, and the flows
    for bookkeeping (``w1_kg_s``/``w2_kg_s`` net mass inflow of each chamber, ``w_supply_kg_s`` drawn at
    the P port, ``h_in_w`` the enthalpy carried in through the valve, ``q_wall_out_w`` heat lost to the
    walls). ``force_axial_n`` = pneumatic - friction + end stop (positive extends)."""

    p1_d1: float
    p2_d1: float
    t1_d1: float
    t2_d1: float
    spool_d1: float
    z_d1: float
    force_pneumatic_n: float
    force_friction_n: float
    force_end_stop_n: float
    force_axial_n: float
    w1_kg_s: float
    w2_kg_s: float
    w_supply_kg_s: float
    h_in_w: float
    q_wall_out_w: float


@njit(cache=True, error_model="numpy", inline="always")
def cylinder_rates(c, g, s_m, s_d1_mps, p1_pa, p2_pa, t1_k, t2_k, x_spool, z_m,
                   spool_target, p_port_pa, t_port_k) -> CylinderRates:
    """Air, spool and friction dynamics of the cylinder ``c`` (a CYLINDER_DTYPE record; ``g`` a gas record) whose piston moves at (s, s'), its valve's P port at
    (``p_port_pa``, ``t_port_k``) and its spool moving to ``spool_target`` (after the hysteresis and the
    tube delay). Chamber 1 (rod side) holds A1 (S - s) + V01, chamber 2 (bore) A2 s + V02."""
    R, kap = g["r_j_per_kgk"], g["kappa"]
    p0, t_amb = g["p_ambient_pa"], g["t_ambient_k"]
    a1, a2, stroke = c["area1_m2"], c["area2_m2"], c["stroke_m"]
    v1 = c["dead_volume1_m3"] + a1 * (stroke - s_m)
    v2 = c["dead_volume2_m3"] + a2 * s_m
    v1_d1, v2_d1 = -a1 * s_d1_mps, a2 * s_d1_mps
    # the valve's four paths (signed flows: negative is reverse flow) and each flow's upstream temperature
    c_p2, c_2r, c_p1, c_1r = valve_conductances(c, x_spool)
    b, rl = c["b_critical"], c["ratio_laminar"]
    w_p2 = mass_flow(c_p2, p_port_pa, t_port_k, p2_pa, t2_k, b, rl)
    w_2r = mass_flow(c_2r, p2_pa, t2_k, p0, t_amb, b, rl)
    w_p1 = mass_flow(c_p1, p_port_pa, t_port_k, p1_pa, t1_k, b, rl)
    w_1r = mass_flow(c_1r, p1_pa, t1_k, p0, t_amb, b, rl)
    t_p2 = t_port_k if w_p2 >= 0.0 else t2_k
    t_2r = t2_k if w_2r >= 0.0 else t_amb
    t_p1 = t_port_k if w_p1 >= 0.0 else t1_k
    t_1r = t1_k if w_1r >= 0.0 else t_amb
    w_21 = c["piston_leak_kg_per_spa"] * (p2_pa - p1_pa)  # across the piston, laminar
    t_leak = t2_k if w_21 >= 0.0 else t1_k
    wt1_valve = w_p1 * t_p1 - w_1r * t_1r
    wt2_valve = w_p2 * t_p2 - w_2r * t_2r
    w1 = w_p1 - w_1r + w_21
    w2 = w_p2 - w_2r - w_21
    # wall heat: each chamber a barrel of the bore (dead volume and tube as length V0 / A) and two end faces
    q1 = q2 = 0.0
    h = c["h_wall_w_per_m2k"]
    if h > 0.0:
        bore, rod = c["bore_m"], c["rod_m"]
        aw1 = math.pi * (bore + rod) * (c["dead_volume1_m3"] / a1 + stroke - s_m) + 2.0 * a1
        aw2 = math.pi * bore * (c["dead_volume2_m3"] / a2 + s_m) + 2.0 * a2
        q1 = h * aw1 * (g["t_wall_k"] - t1_k)
        q2 = h * aw2 * (g["t_wall_k"] - t2_k)
    p1_d1, t1_d1 = chamber_d1(p1_pa, t1_k, v1, v1_d1, w1, wt1_valve + w_21 * t_leak, q1, R, kap)
    p2_d1, t2_d1 = chamber_d1(p2_pa, t2_k, v2, v2_d1, w2, wt2_valve - w_21 * t_leak, q2, R, kap)
    f_fric, z_d1 = friction(c, s_d1_mps, z_m)
    f_stop = end_stop_force(c["stop_stiffness_n_per_m"], c["stop_damping_ns_per_m"], s_m, s_d1_mps, stroke)
    f_pneu = a2 * p2_pa - a1 * p1_pa - p0 * (a2 - a1)
    cp = kap * R / (kap - 1.0)
    return CylinderRates(p1_d1, p2_d1, t1_d1, t2_d1,
                         spool_d1(x_spool, spool_target, c["spool_tau_s"], c["spool_rate_max_per_s"]), z_d1,
                         f_pneu, f_fric, f_stop, f_pneu - f_fric + f_stop, w1, w2, w_p1 + w_p2,
                         cp * (wt1_valve + wt2_valve), -(q1 + q2))


# ====================================================================== the supply shut-off and its branch
@njit(cache=True, error_model="numpy", inline="always")
def isolation_openings(y):
    """(supply, vent) openings in [0, 1] of the shut-off poppet at position y (1 = supply through,
    0 = vented): the supply seat closes before the vent seat lifts (both shut at y = 1/2)."""
    return min(max(2.0 * y - 1.0, 0.0), 1.0), min(max(1.0 - 2.0 * y, 0.0), 1.0)


@njit(cache=True, error_model="numpy", inline="always")
def branch_rates(c, g, y, y_target, p_branch_pa, p_manifold_pa, w_to_valve_kg_s):
    """(p', w from the manifold, w vented, y') of cylinder ``c``'s supply branch: an isothermal volume at the
    supply temperature (a hose of 0.1 l exchanges heat with its wall within tens of ms), fed from the
    manifold through the supply seat, vented through the vent seat (ISO 6358 both), drained by the
    valve's P port flows ``w_to_valve_kg_s``: p' = R T_s (w_in - w_vent - w_valve) / V_branch; the poppet
    a first-order lag to its target, rate-limited."""
    op_in, op_v = isolation_openings(y)
    ts = g["t_supply_k"]
    b, rl = c["iso_b_critical"], c["iso_ratio_laminar"]
    w_in = mass_flow(c["iso_c_supply_m3_per_spa"] * op_in, p_manifold_pa, ts, p_branch_pa, ts, b, rl)
    w_v = mass_flow(c["iso_c_vent_m3_per_spa"] * op_v, p_branch_pa, ts, g["p_ambient_pa"], g["t_ambient_k"], b, rl)
    p_d1 = g["r_j_per_kgk"] * ts * (w_in - w_v - w_to_valve_kg_s) / c["branch_volume_m3"]
    rate = c["iso_rate_max_per_s"]
    y_d1 = min(max((y_target - y) / c["iso_tau_s"], -rate), rate)
    return p_d1, w_in, w_v, y_d1


def branch_vent_closed_form(iso: IsolationValveParams, gas: GasParams, p0_pa: float, t_s):
    """Pressure of a closed branch (nothing drawn by the valve) venting through the fully open vent seat,
    from ``p0_pa`` at t = 0, while the flow is choked (p_atm / p <= b): the
    isothermal blow-down p' = -(R T / V) C rho0 p sqrt(T0 / T) has the closed form
    p(t) = p0 exp(-t / tau), tau = V / (R T C rho0 sqrt(T0 / T)) (an independent check of the model)."""
    ts = gas.t_supply_k
    tau = iso.branch_volume_m3 / (gas.r_j_per_kgk * ts * iso.c_vent_m3_per_spa * RHO0_ISO_KG_M3 * math.sqrt(T0_ISO_K / ts))
    return p0_pa * np.exp(-np.asarray(t_s, dtype=float) / tau), tau


# ====================================================================== a single cylinder on a test rig
#: Layout of the single-cylinder state vector of :func:`single_cylinder_rhs`.
SINGLE_STATE = ("s_m", "s_d1_mps", "p1_pa", "p2_pa", "t1_k", "t2_k", "spool", "z_m")


def single_cylinder_rhs(t, x, spool_target, cyl: CylinderParams, gas: GasParams, p_supply_pa: float,
                        load_mass_kg: float = 0.0, f_external_n: float = 0.0):
    """f(t, x, u, params) of one cylinder moving a mass along its axis (a test rig, not the platform):
    :func:`cylinder_rates` with the P port at ``p_supply_pa`` and the supply temperature.

    x = (s, s', p1, p2, T1, T2, x_spool, z) (:data:`SINGLE_STATE`); the moving mass is the piston's
    plus ``load_mass_kg``; ``f_external_n`` acts along the axis (positive extends; a weight carried
    by a vertical cylinder is -m g). Newton: (M + m_load) s'' = F - F_R + F_stop + f_ext (eq 13).
    """
    s, v, p1, p2, t1, t2, xs, z = (float(a) for a in x)
    r = cylinder_rates(cylinder_records([cyl])[0], gas_record(gas)[0], s, v, p1, p2, t1, t2, xs, z,
                       float(spool_target), float(p_supply_pa), gas.t_supply_k)
    acc = (r.force_axial_n + f_external_n) / (cyl.piston_mass_kg + load_mass_kg)
    return np.array([v, acc, r.p1_d1, r.p2_d1, r.t1_d1, r.t2_d1, r.spool_d1, r.z_d1])


def chamber_masses_kg(cyl: CylinderParams, gas: GasParams, s_m, p1_pa, p2_pa, t1_k, t2_k):
    """(m1, m2) = p V / (R T) of each chamber."""
    v1, v2, _, _ = cyl.volumes_m3(s_m)
    R = gas.r_j_per_kgk
    return np.asarray(p1_pa) * v1 / (R * np.asarray(t1_k)), np.asarray(p2_pa) * v2 / (R * np.asarray(t2_k))


__all__ = [
    "RHO0_ISO_KG_M3", "T0_ISO_K", "GasParams", "ValveParams", "TubeParams", "FrictionParams",
    "EndStopParams", "IsolationValveParams", "CylinderParams", "Effects", "apply_effects", "GAS_DTYPE", "gas_record",
    "CYLINDER_DTYPE", "cylinder_records", "record", "spool_openings", "spool_d1", "backlash", "valve_conductances", "chamber_d1",
    "friction", "end_stop_force", "end_stop_energy_j", "CylinderRates", "cylinder_rates", "isolation_openings",
    "branch_rates", "branch_vent_closed_form", "SINGLE_STATE", "single_cylinder_rhs", "chamber_masses_kg",
]
