"""Pneumatic drive model: gas, 5/3 proportional valve (ISO 6358), chambers, tubes, friction, end stops.

This is the readable reference of every element the simulated plant integrates
(:mod:`motionbridge.platform.plant`); the compiled kernel (:mod:`motionbridge.platform._plant_kernel`)
writes the same equations again in flat loops and the tests check one against the other. All
functions work on scalars or numpy arrays (one entry per cylinder). SI, absolute pressures.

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
  for spool x > 0, P->1 and 2->R for x < 0), each with its own conductance (:func:`valve_flows`).
* eq 20's rho0 is the ISO 6358 reference density (1.185 kg/m^3 at 100 kPa, 293.15 K), and the
  upstream-temperature factor sqrt(T0/T_up) of ISO 6358 is kept (chambers heat and cool).
* eq 22's second branch holds for b < r < 1 (printed "<= b" twice); at r >= 1 the flow reverses
  (chamber pressure above supply occurs), and the square root's infinite slope at r -> 1 is replaced
  by a linear (laminar) region for r > r_lam (:func:`iso6358_psi`), as ISO 6358-1:2013 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from motionbridge.config import check_range, require
from motionbridge.conventions import P_ATM_PA

#: ISO 6358 reference conditions (ISO 8778): 100 kPa, 293.15 K, 65 % humidity -> 1.185 kg/m^3.
RHO0_ISO_KG_M3 = 1.185
T0_ISO_K = 293.15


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


# ====================================================================== valve flow (ISO 6358)
def iso6358_psi(ratio, b: float, ratio_laminar: float):
    """ISO 6358 flow function psi(r), r = p_down / p_up in [0, 1] (eq 22, corrected).

    psi = 1 for r <= b (choked); sqrt(1 - ((r - b)/(1 - b))^2) for b < r <= r_lam (subsonic);
    psi(r_lam) (1 - r)/(1 - r_lam) for r_lam < r <= 1 (laminar: finite slope at r -> 1, zero at 1).
    """
    r = np.clip(np.asarray(ratio, dtype=float), 0.0, 1.0)
    x_lam = (ratio_laminar - b) / (1.0 - b)
    psi_lam = math.sqrt(1.0 - x_lam * x_lam)
    x = np.clip((r - b) / (1.0 - b), 0.0, 1.0)
    sub = np.sqrt(np.maximum(1.0 - x * x, 0.0))
    lam = psi_lam * (1.0 - r) / (1.0 - ratio_laminar)
    return np.where(r <= b, 1.0, np.where(r <= ratio_laminar, sub, lam))


def iso6358_mass_flow(c_m3_per_spa, p_a_pa, t_a_k, p_b_pa, t_b_k, b: float, ratio_laminar: float):
    """Signed mass flow from a to b through a restriction of sonic conductance C (kg/s).

    m' = C rho0 p_up sqrt(T0 / T_up) psi(p_down / p_up) (ISO 6358, eq 20's form); negative when
    p_b > p_a (the flow reverses and the upstream state is b's).
    """
    pa = np.asarray(p_a_pa, dtype=float)
    pb = np.asarray(p_b_pa, dtype=float)
    fwd = pa >= pb
    p_up = np.where(fwd, pa, pb)
    p_dn = np.where(fwd, pb, pa)
    t_up = np.where(fwd, t_a_k, t_b_k)
    psi = iso6358_psi(p_dn / p_up, b, ratio_laminar)
    m = np.asarray(c_m3_per_spa) * RHO0_ISO_KG_M3 * p_up * np.sqrt(T0_ISO_K / t_up) * psi
    return np.where(fwd, m, -m)


def series_conductance(c_a, c_b):
    """Two restrictions in series (ISO 6358 approximation 1/C^2 = 1/C_a^2 + 1/C_b^2); c_b = 0: none."""
    ca = np.asarray(c_a, dtype=float)
    cb = np.asarray(c_b, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        both = ca * cb / np.sqrt(ca * ca + cb * cb)
    return np.where(cb <= 0.0, ca, np.where(ca <= 0.0, 0.0, both))


def spool_openings(x_spool, dead_zone: float):
    """Openings (positive, negative) in [0, 1] of a spool at x in [-1, 1] with overlap ``dead_zone``.

    positive: the P->2 and 1->R paths (x > 0, extending); negative: P->1 and 2->R (x < 0).
    """
    x = np.asarray(x_spool, dtype=float)
    span = 1.0 - dead_zone
    return np.maximum(x - dead_zone, 0.0) / span, np.maximum(-x - dead_zone, 0.0) / span


def spool_d1(x_spool, target, tau_s: float, rate_max_per_s: float):
    """Spool velocity: first-order lag to the (delayed, hysteretic, saturated) target, rate-limited."""
    tgt = np.clip(np.asarray(target, dtype=float), -1.0, 1.0)
    return np.clip((tgt - np.asarray(x_spool)) / tau_s, -rate_max_per_s, rate_max_per_s)


def backlash(command, previous_output, width: float):
    """The valve's hysteresis as a backlash (play) operator of total width ``width``.

    The output follows the command only once the command has moved more than width/2 away from it.
    """
    h = 0.5 * width
    return np.minimum(np.maximum(np.asarray(previous_output, dtype=float), np.asarray(command) - h),
                      np.asarray(command) + h)


@dataclass(frozen=True, eq=False)
class ValveFlows:
    """Mass flows of one valve (kg/s; arrays per cylinder) and the temperature each carries.

    ``w_p2``: supply -> chamber 2, ``w_2r``: chamber 2 -> exhaust, ``w_p1``: supply -> chamber 1,
    ``w_1r``: chamber 1 -> exhaust; negative values are reverse flow.
    """

    w_p2: np.ndarray
    w_2r: np.ndarray
    w_p1: np.ndarray
    w_1r: np.ndarray

    @property
    def from_supply_kg_s(self):
        return self.w_p1 + self.w_p2


def valve_flows(cyl: CylinderParams, x_spool, p1_pa, t1_k, p2_pa, t2_k, p_supply_pa, gas: GasParams,
                t_source_k: float | None = None):
    """The four flows of the 5/3 valve at spool x (eqs 18-21, corrected: one path each); the P port at
    ``p_supply_pa`` and ``t_source_k`` (default the supply temperature)."""
    v = cyl.valve
    op, on = spool_openings(x_spool, v.dead_zone)
    ct = cyl.c_tube_m3_per_spa
    c_p2 = series_conductance(v.c_supply_m3_per_spa * op + v.c_leak_m3_per_spa, ct)
    c_1r = series_conductance(v.c_exhaust_m3_per_spa * op + v.c_leak_m3_per_spa, ct)
    c_p1 = series_conductance(v.c_supply_m3_per_spa * on + v.c_leak_m3_per_spa, ct)
    c_2r = series_conductance(v.c_exhaust_m3_per_spa * on + v.c_leak_m3_per_spa, ct)
    b, rl = v.b_critical, v.ratio_laminar
    ps, p0, t0 = p_supply_pa, gas.p_ambient_pa, gas.t_ambient_k
    ts = gas.t_supply_k if t_source_k is None else t_source_k
    return ValveFlows(
        w_p2=iso6358_mass_flow(c_p2, ps, ts, p2_pa, t2_k, b, rl),
        w_2r=iso6358_mass_flow(c_2r, p2_pa, t2_k, p0, t0, b, rl),
        w_p1=iso6358_mass_flow(c_p1, ps, ts, p1_pa, t1_k, b, rl),
        w_1r=iso6358_mass_flow(c_1r, p1_pa, t1_k, p0, t0, b, rl),
    )


# ====================================================================== chambers
def chamber_d1(p_pa, t_k, v_m3, v_d1_m3ps, w_in_kg_s, wt_in_kgk_s, q_in_w, gas: GasParams):
    """(p', T') of one open chamber from its net mass inflow and enthalpy inflow (eqs 15-17, corrected).

    ``w_in_kg_s`` = sum of inflows w_k (outflows negative); ``wt_in_kgk_s`` = sum w_k T_k with T_k the
    upstream temperature of each flow; ``q_in_w`` = heat from the walls into the air.
    """
    R, k = gas.r_j_per_kgk, gas.kappa
    p = np.asarray(p_pa)
    t = np.asarray(t_k)
    v = np.asarray(v_m3)
    p_d1 = (k * R * np.asarray(wt_in_kgk_s) + (k - 1.0) * np.asarray(q_in_w) - k * p * np.asarray(v_d1_m3ps)) / v
    t_d1 = t * (p_d1 / p + np.asarray(v_d1_m3ps) / v) - R * t * t * np.asarray(w_in_kg_s) / (p * v)
    return p_d1, t_d1


def upstream_temperature(w_kg_s, t_source_k, t_chamber_k):
    """The temperature a flow into the chamber carries: the source's for inflow, the chamber's for outflow."""
    return np.where(np.asarray(w_kg_s) >= 0.0, t_source_k, t_chamber_k)


# ====================================================================== friction and end stops
@dataclass(frozen=True, eq=False)
class FrictionResult:
    force_n: np.ndarray  # opposes the motion (subtract from the driving force)
    z_d1_m_s: np.ndarray  # bristle state derivative (0 without stiction)


def friction(fp: FrictionParams, v_mps, z_m) -> FrictionResult:
    """Seal friction force and the LuGre bristle dynamics (see :class:`FrictionParams`)."""
    v = np.asarray(v_mps, dtype=float)
    z = np.asarray(z_m, dtype=float)
    if not fp.stiction:
        f = fp.f_coulomb_n * np.tanh(v / fp.v_smooth_mps) + fp.viscous_ns_per_m * v
        return FrictionResult(f, np.zeros_like(v + z))
    g = fp.f_coulomb_n + (fp.f_static_n - fp.f_coulomb_n) * np.exp(-(v / fp.v_stribeck_mps) ** 2)
    z_d1 = v - fp.sigma0_n_per_m * np.abs(v) * z / g
    s1 = fp.sigma1_ns_per_m * np.exp(-(v / fp.v_sigma1_mps) ** 2)
    f = fp.sigma0_n_per_m * z + s1 * z_d1 + fp.viscous_ns_per_m * v
    return FrictionResult(f, z_d1)


def end_stop_force(es: EndStopParams, s_m, s_d1_mps, stroke_m: float):
    """Axial force of the cushioned end stops (positive extends): one-sided spring-damper, never pulls."""
    s = np.asarray(s_m, dtype=float)
    v = np.asarray(s_d1_mps, dtype=float)
    k, c = es.stiffness_n_per_m, es.damping_ns_per_m
    lo = np.where(s < 0.0, np.maximum(k * (-s) + c * (-v), 0.0), 0.0)
    hi = np.where(s > stroke_m, np.maximum(k * (s - stroke_m) + c * v, 0.0), 0.0)
    return lo - hi


def end_stop_energy_j(es: EndStopParams, s_m, stroke_m: float):
    """Elastic energy stored in the end stops' springs."""
    s = np.asarray(s_m, dtype=float)
    d = np.maximum(-s, 0.0) + np.maximum(s - stroke_m, 0.0)
    return 0.5 * es.stiffness_n_per_m * d * d


# ====================================================================== one cylinder's air side
@dataclass(frozen=True, eq=False)
class CylinderAirRates:
    """Everything one cylinder's air side produces at one instant (arrays per cylinder).

    Rates of the air states, the axial forces, and the flows for bookkeeping: ``w1_kg_s``/``w2_kg_s``
    net mass inflow of each chamber (through the valve and across the piston), ``h_in_w`` the
    enthalpy carried in through the valve (c_p sum w T over the valve paths; the piston leak moves
    enthalpy between the chambers and is internal), ``q_wall_out_w`` heat lost to the walls.
    """

    p1_d1: np.ndarray
    p2_d1: np.ndarray
    t1_d1: np.ndarray
    t2_d1: np.ndarray
    spool_d1: np.ndarray
    z_d1: np.ndarray
    force_pneumatic_n: np.ndarray
    force_friction_n: np.ndarray
    force_end_stop_n: np.ndarray
    w1_kg_s: np.ndarray
    w2_kg_s: np.ndarray
    w_supply_kg_s: np.ndarray
    h_in_w: np.ndarray
    q_wall_out_w: np.ndarray

    @property
    def force_axial_n(self):
        """Net axial force on the piston from air, friction and end stops (positive extends)."""
        return self.force_pneumatic_n - self.force_friction_n + self.force_end_stop_n


def cylinder_air_rates(cyl: CylinderParams, gas: GasParams, s_m, s_d1_mps, p1_pa, p2_pa, t1_k, t2_k,
                       x_spool, z_m, spool_target, p_supply_pa, t_source_k: float | None = None) -> CylinderAirRates:
    """Air, spool and friction dynamics of one cylinder whose piston moves at (s, s').

    ``spool_target`` is the spool's target position after the valve electronics (hysteresis) and the
    tube delay; ``p_supply_pa`` the pressure at the valve's P port (the supply branch's, behind the
    shut-off valve) and ``t_source_k`` the temperature of the air it delivers (default: the supply's).
    """
    R, k = gas.r_j_per_kgk, gas.kappa
    cp = k * R / (k - 1.0)
    v1, v2, v1_d1, v2_d1 = cyl.volumes_m3(s_m, s_d1_mps)
    fl = valve_flows(cyl, x_spool, p1_pa, t1_k, p2_pa, t2_k, p_supply_pa, gas, t_source_k)
    t_src = gas.t_supply_k if t_source_k is None else t_source_k
    w_21 = cyl.piston_leak_kg_per_spa * (np.asarray(p2_pa) - np.asarray(p1_pa))  # 2 -> 1, laminar
    t_p2 = upstream_temperature(fl.w_p2, t_src, t2_k)
    t_r2 = upstream_temperature(-fl.w_2r, gas.t_ambient_k, t2_k)
    t_p1 = upstream_temperature(fl.w_p1, t_src, t1_k)
    t_r1 = upstream_temperature(-fl.w_1r, gas.t_ambient_k, t1_k)
    t_leak = np.where(w_21 >= 0.0, t2_k, t1_k)
    w1 = fl.w_p1 - fl.w_1r + w_21
    w2 = fl.w_p2 - fl.w_2r - w_21
    wt1_valve = fl.w_p1 * t_p1 - fl.w_1r * t_r1
    wt2_valve = fl.w_p2 * t_p2 - fl.w_2r * t_r2
    wt1 = wt1_valve + w_21 * t_leak
    wt2 = wt2_valve - w_21 * t_leak
    aw1, aw2 = cyl.wall_areas_m2(s_m)
    h = cyl.h_wall_w_per_m2k
    q1 = h * aw1 * (gas.t_wall_k - np.asarray(t1_k))
    q2 = h * aw2 * (gas.t_wall_k - np.asarray(t2_k))
    p1_d1, t1_d1 = chamber_d1(p1_pa, t1_k, v1, v1_d1, w1, wt1, q1, gas)
    p2_d1, t2_d1 = chamber_d1(p2_pa, t2_k, v2, v2_d1, w2, wt2, q2, gas)
    fr = friction(cyl.friction, s_d1_mps, z_m)
    return CylinderAirRates(
        p1_d1=p1_d1, p2_d1=p2_d1, t1_d1=t1_d1, t2_d1=t2_d1,
        spool_d1=spool_d1(x_spool, spool_target, cyl.valve.tau_s, cyl.valve.rate_max_per_s),
        z_d1=fr.z_d1_m_s,
        force_pneumatic_n=cyl.force_n(p1_pa, p2_pa, gas.p_ambient_pa),
        force_friction_n=fr.force_n,
        force_end_stop_n=end_stop_force(cyl.end_stop, s_m, s_d1_mps, cyl.stroke_m),
        w1_kg_s=w1, w2_kg_s=w2, w_supply_kg_s=fl.from_supply_kg_s,
        h_in_w=cp * (wt1_valve + wt2_valve), q_wall_out_w=-(q1 + q2),
    )


# ====================================================================== the supply shut-off and its branch
def isolation_openings(y):
    """(supply, vent) openings in [0, 1] of the shut-off poppet at position y (1 = supply through,
    0 = vented): the supply seat closes before the vent seat lifts (both shut at y = 1/2)."""
    y = np.asarray(y, dtype=float)
    return np.clip(2.0 * y - 1.0, 0.0, 1.0), np.clip(1.0 - 2.0 * y, 0.0, 1.0)


def isolation_d1(y, target, tau_s: float, rate_max_per_s: float):
    """The poppet's velocity: first-order lag to its target (0 or 1, after the dead time), rate-limited."""
    return np.clip((np.asarray(target, dtype=float) - np.asarray(y)) / tau_s, -rate_max_per_s, rate_max_per_s)


@dataclass(frozen=True, eq=False)
class BranchRates:
    """The supply branch of one valve: ``p_d1`` of its (isothermal) air, ``w_manifold_kg_s`` drawn from
    the manifold (negative: back into it), ``w_vent_kg_s`` vented to atmosphere, ``y_d1`` the poppet's rate."""

    p_d1: np.ndarray
    w_manifold_kg_s: np.ndarray
    w_vent_kg_s: np.ndarray
    y_d1: np.ndarray


def branch_rates(iso: IsolationValveParams, gas: GasParams, y, y_target, p_branch_pa, p_manifold_pa,
                 w_to_valve_kg_s) -> BranchRates:
    """The branch between the shut-off valve and the proportional valve's P port: an isothermal volume
    at the supply temperature (a hose of 0.1 l exchanges heat with its wall within tens of ms),
    fed from the manifold through the supply seat, vented through the vent seat (ISO 6358 both), and
    drained by the valve's P->1 and P->2 flows ``w_to_valve_kg_s``:
    p' = R T_s (w_in - w_vent - w_valve) / V_branch."""
    op_in, op_v = isolation_openings(y)
    ts, p0, t0 = gas.t_supply_k, gas.p_ambient_pa, gas.t_ambient_k
    b, rl = iso.b_critical, iso.ratio_laminar
    w_in = iso6358_mass_flow(iso.c_supply_m3_per_spa * op_in, p_manifold_pa, ts, p_branch_pa, ts, b, rl)
    w_v = iso6358_mass_flow(iso.c_vent_m3_per_spa * op_v, p_branch_pa, ts, p0, t0, b, rl)
    p_d1 = gas.r_j_per_kgk * ts * (w_in - w_v - np.asarray(w_to_valve_kg_s)) / iso.branch_volume_m3
    return BranchRates(p_d1, w_in, w_v, isolation_d1(y, y_target, iso.tau_s, iso.rate_max_per_s))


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
    """f(t, x, u, params) of one cylinder moving a mass along its axis (a test rig, not the platform).

    x = (s, s', p1, p2, T1, T2, x_spool, z) (:data:`SINGLE_STATE`); the moving mass is the piston's
    plus ``load_mass_kg``; ``f_external_n`` acts along the axis (positive extends; a weight carried
    by a vertical cylinder is -m g). Newton: (M + m_load) s'' = F - F_R + F_stop + f_ext (eq 13).
    """
    s, v, p1, p2, t1, t2, xs, z = (float(a) for a in x)
    r = cylinder_air_rates(cyl, gas, s, v, p1, p2, t1, t2, xs, z, spool_target, p_supply_pa)
    acc = (float(r.force_axial_n) + f_external_n) / (cyl.piston_mass_kg + load_mass_kg)
    return np.array([v, acc, float(r.p1_d1), float(r.p2_d1), float(r.t1_d1), float(r.t2_d1),
                     float(r.spool_d1), float(r.z_d1)])


def chamber_masses_kg(cyl: CylinderParams, gas: GasParams, s_m, p1_pa, p2_pa, t1_k, t2_k):
    """(m1, m2) = p V / (R T) of each chamber."""
    v1, v2, _, _ = cyl.volumes_m3(s_m)
    R = gas.r_j_per_kgk
    return np.asarray(p1_pa) * v1 / (R * np.asarray(t1_k)), np.asarray(p2_pa) * v2 / (R * np.asarray(t2_k))


__all__ = [
    "RHO0_ISO_KG_M3", "T0_ISO_K", "GasParams", "ValveParams", "TubeParams", "FrictionParams",
    "EndStopParams", "IsolationValveParams", "CylinderParams", "Effects", "apply_effects", "iso6358_psi", "iso6358_mass_flow",
    "series_conductance", "spool_openings", "spool_d1", "backlash", "ValveFlows", "valve_flows",
    "chamber_d1", "upstream_temperature", "FrictionResult", "friction", "end_stop_force",
    "end_stop_energy_j", "CylinderAirRates", "cylinder_air_rates", "SINGLE_STATE", "single_cylinder_rhs",
    "chamber_masses_kg", "isolation_openings", "isolation_d1", "BranchRates", "branch_rates",
    "branch_vent_closed_form",
]
