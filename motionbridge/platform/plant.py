"""The simulated seven-cylinder pneumatic platform: what the controllers drive when no hardware is attached.

Behind the :class:`Plant` interface (the CAN valve node of a later issue wraps it): valve commands
in, :class:`SensorReadings` out, its own state hidden (:meth:`Plant.truth` exposes it to tests and
experiments, never to controllers).

Model (docs/plant.md has the derivations, parameter sources and the step-size study):

* Moving platform: a 6-DOF rigid body, Newton-Euler about C's origin with the CG offset, body
  angular velocity omega_C and a unit quaternion for the attitude (not the controller's eq 9 model).
  Each cylinder's stroke is the joint-to-joint length of the pose minus its retracted length; the
  piston and rod mass m_i moves along the axis, so it adds m_i J_i^T J_i to the generalized inertia
  and -m_i J_i^T (J_i' xi) to the forces (J_i: the row mapping the twist (v_B, omega_C) to the
  stroke rate); its weight is lumped at the top joint. Axial forces (air, friction, end stops) act
  along the joint-to-joint lines. Gravity is +z in B.
* Seven cylinders, each with its 5/3 valve, tubes, friction and end stops
  (:mod:`motionbridge.platform.pneumatics`); a reservoir fed by a compressor of finite flow and a
  supply line with its own restriction and manifold volume in front of the valves.
* Sensors: incremental encoders quantised at 0.01 mm (relative to the homing reference taken at
  :meth:`Plant.reset`), chamber pressure sensors with Gaussian noise and a 0-10 bar gauge range,
  a supply pressure sensor; all noise from one seeded numpy Generator, so runs repeat.
* Integration: classic RK4 at a fixed substep (``[plant] substep_s``, chosen by the convergence study
  in docs/plant.md) inside each :meth:`Plant.step`. The model f(t, x, u, params) is the compiled
  :func:`motionbridge.platform._plant_kernel.rhs` over the records of :func:`plant_model`; the tests
  and the step-size study integrate the same function with scipy's solve_ivp (:func:`reference_run`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Mapping, NamedTuple

import numpy as np

from motionbridge.config import check_range, from_table, require, section
from motionbridge.conventions import G0_MPS2, T_euler, euler_from_R, R_from_euler
from motionbridge.platform import _plant_kernel as K
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.pneumatics import (
    Effects,
    CylinderParams,
    EndStopParams,
    FrictionParams,
    GasParams,
    IsolationValveParams,
    TubeParams,
    ValveParams,
    apply_effects,
    backlash,
    cylinder_records,
    end_stop_energy_j,
    gas_fields,
    record,
)

N_CYL = K.N_CYL
_SHAPE7 = (N_CYL,)
_N2 = 2 * N_CYL
_plant_tick = K.plant_tick
_RK4_OK, _RK4_BAD_COMMAND = K.RK4_OK, K.RK4_BAD_COMMAND
_NOISE_BATCH = 64  # sensor reads per block of noise draws (Plant._read)


# ====================================================================== parameters
@dataclass(frozen=True)
class CylinderConfig:
    """The ``[plant.outer]`` / ``[plant.middle]`` tables: a cylinder's pneumatics (bore, rod and stroke
    come from the platform geometry). Fields as in :class:`~motionbridge.platform.pneumatics.CylinderParams`."""

    valve: ValveParams
    tube: TubeParams = TubeParams()
    friction: FrictionParams = FrictionParams()
    end_stop: EndStopParams = EndStopParams()
    dead_volume_1_m3: float = 4.0e-5
    dead_volume_2_m3: float = 5.0e-5
    piston_mass_kg: float = 3.0
    h_wall_w_per_m2k: float = 40.0
    piston_leak_kg_per_spa: float = 8.0e-11
    isolation: IsolationValveParams = IsolationValveParams()

    def cylinder(self, bore_m: float, rod_m: float, stroke_m: float) -> CylinderParams:
        return CylinderParams(
            bore_m=float(bore_m), rod_m=float(rod_m), stroke_m=float(stroke_m), valve=self.valve,
            tube=self.tube, friction=self.friction, end_stop=self.end_stop,
            dead_volume_1_m3=self.dead_volume_1_m3, dead_volume_2_m3=self.dead_volume_2_m3,
            piston_mass_kg=self.piston_mass_kg, h_wall_w_per_m2k=self.h_wall_w_per_m2k,
            piston_leak_kg_per_spa=self.piston_leak_kg_per_spa, isolation=self.isolation,
        )


@dataclass(frozen=True)
class SupplyParams:
    """Compressed-air supply: compressor -> reservoir -> supply line -> manifold -> the seven valves.

    ``p_supply_gauge_pa``: the compressor's set pressure (the paper's 8 bar); the compressor delivers
    ``compressor_max_flow_kg_s`` below ``p_set - compressor_band_pa``, proportionally less in the band,
    nothing above the set pressure. ``line_c_m3_per_spa``/``line_b_critical``: the supply line's
    restriction (hose, filter-regulator, fittings); ``manifold_volume_m3``: the distribution
    manifold and hoses behind it. ``supply_low_gauge_pa``: below it the readings flag ``supply_low``.
    """

    p_supply_gauge_pa: float = 8.0e5
    reservoir_volume_m3: float = 0.3
    compressor_max_flow_kg_s: float = 0.04
    compressor_band_pa: float = 2.0e4
    line_c_m3_per_spa: float = 6.0e-7
    line_b_critical: float = 0.30
    line_ratio_laminar: float = 0.995
    manifold_volume_m3: float = 2.0e-3
    supply_low_gauge_pa: float = 6.0e5

    def __post_init__(self) -> None:
        check_range("p_supply_gauge_pa", self.p_supply_gauge_pa, 1e5, 1.6e6)
        check_range("reservoir_volume_m3", self.reservoir_volume_m3, 1e-3, 100.0)
        check_range("compressor_max_flow_kg_s", self.compressor_max_flow_kg_s, 0.0, 10.0)
        check_range("compressor_band_pa", self.compressor_band_pa, 1e2, 5e5)
        check_range("line_c_m3_per_spa", self.line_c_m3_per_spa, 0.0, 1e-4, lo_open=True)
        check_range("line_b_critical", self.line_b_critical, 0.0, 0.9)
        check_range("line_ratio_laminar", self.line_ratio_laminar, 0.9, 0.99999)
        require(self.line_ratio_laminar > self.line_b_critical,
                f"line_ratio_laminar must exceed line_b_critical, got {self.line_ratio_laminar}")
        check_range("manifold_volume_m3", self.manifold_volume_m3, 1e-5, 1.0)
        check_range("supply_low_gauge_pa", self.supply_low_gauge_pa, 0.0, self.p_supply_gauge_pa)


@dataclass(frozen=True)
class SensorParams:
    """Encoders and pressure sensors.

    ``encoder_resolution_m``: 0.01 mm (the paper, section 2.2); ``pressure_noise_pa``: standard deviation
    of each pressure reading (FACTS.md: 500 Pa); ``pressure_range_gauge_pa``: the sensors' span (a
    0-10 bar gauge sensor); readings outside it are clipped and flagged. ``noise``/``quantise`` switch
    the noise and the encoder quantisation (on by default; the idealised plant keeps them).
    """

    encoder_resolution_m: float = 1.0e-5
    pressure_noise_pa: float = 500.0
    pressure_range_gauge_pa: tuple[float, float] = (0.0, 1.0e6)
    noise: bool = True
    quantise: bool = True

    def __post_init__(self) -> None:
        check_range("encoder_resolution_m", self.encoder_resolution_m, 1e-8, 1e-3)
        check_range("pressure_noise_pa", self.pressure_noise_pa, 0.0, 1e5)
        lo, hi = self.pressure_range_gauge_pa
        check_range("pressure_range_gauge_pa[0]", lo, -1.0e5, 1e7)
        check_range("pressure_range_gauge_pa[1]", hi, lo, 1e7, lo_open=True)


@dataclass(frozen=True)
class PlantParams:
    """Everything the simulated plant needs besides the platform geometry (the ``[plant]`` table)."""

    outer: CylinderConfig
    middle: CylinderConfig
    substep_s: float = 2.5e-4
    effects: Effects = Effects()
    gas: GasParams = GasParams()
    supply: SupplyParams = SupplyParams()
    sensors: SensorParams = SensorParams()

    def __post_init__(self) -> None:
        check_range("substep_s", self.substep_s, 1e-6, 2e-3)

    def ideal(self) -> "PlantParams":
        """The same plant with every non-ideal effect off (``--ideal-plant``); sensors unchanged."""
        return replace(self, effects=Effects.none())

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "PlantParams":
        return from_table(cls, section(cfg, "plant"), "plant")


def cylinders_for(params: PlantParams, geom: PlatformGeometry) -> tuple[CylinderParams, ...]:
    """The seven cylinders as simulated (geometry's bore, rod, stroke; effects applied)."""
    out = []
    for i in range(N_CYL):
        cc = params.middle if i == N_CYL - 1 else params.outer
        cyl = cc.cylinder(geom.bore_m[i], geom.rod_m[i], geom.stroke_m[i])
        out.append(apply_effects(cyl, params.effects))
    return tuple(out)


# ====================================================================== the model's parameter records
class PlantModel(NamedTuple):
    """The parameters of :func:`~motionbridge.platform._plant_kernel.rhs` (``rhs(t, x, u, *model)``):
    ``cyl`` (7,) pneumatics.CYLINDER_DTYPE records, ``par`` (1,) _plant_kernel.PLANT_DTYPE."""

    cyl: np.ndarray
    par: np.ndarray


def plant_model(params: PlantParams, geom: PlatformGeometry) -> PlantModel:
    """The records :func:`~motionbridge.platform._plant_kernel.rhs` takes (built once per plant)."""
    g, s, fx = params.gas, params.supply, params.effects
    par = record(K.PLANT_DTYPE, dict(
        gas_fields(g),
        mass_kg=geom.mass_kg, cg_C_m=geom.cg_C_m, inertia_origin_C_kgm2=geom.inertia_origin_C_kgm2,
        gravity_mps2=G0_MPS2, base_B_m=np.vstack([geom.base_joints_B_m, geom.mid_base_B_m[None, :]]),
        top_C_m=np.vstack([geom.top_joints_C_m, geom.mid_top_C_m[None, :]]),
        retracted_length_m=geom.retracted_length_m,
        reservoir_volume_m3=s.reservoir_volume_m3, manifold_volume_m3=s.manifold_volume_m3,
        line_c_m3_per_spa=s.line_c_m3_per_spa, line_b_critical=s.line_b_critical,
        line_ratio_laminar=s.line_ratio_laminar, compressor_max_flow_kg_s=s.compressor_max_flow_kg_s,
        p_set_pa=g.p_ambient_pa + s.p_supply_gauge_pa, compressor_band_pa=s.compressor_band_pa,
        line_drop=fx.supply_line_drop, reservoir_sag=fx.reservoir_sag))
    return PlantModel(cylinder_records(cylinders_for(params, geom)), par)


quat_to_R = K.quat_to_R  # rotation matrix C -> B of a quaternion (w, x, y, z)


def R_to_quat(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method), w >= 0."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


@dataclass(frozen=True, eq=False)
class LegKinematics:
    """Per-leg quantities at a rigid-body state (B axes unless named): J rows in twist coordinates."""

    length_m: np.ndarray
    length_d1_mps: np.ndarray
    n_B: np.ndarray  # (7, 3)
    J: np.ndarray  # (7, 6) stroke rate = J @ (v_B, omega_C)
    bias_mps2: np.ndarray  # stroke acceleration's velocity terms: s'' = J xi' + bias
    joint_B_m: np.ndarray  # (7, 3) top joints in B


def leg_kinematics(geom: PlatformGeometry, pos_B, vel_B, R_B_C, omega_C) -> LegKinematics:
    """:func:`~motionbridge.platform._plant_kernel.leg` for the seven legs (the plant's own kinematics)."""
    base = np.vstack([geom.base_joints_B_m, geom.mid_base_B_m])
    top = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m])
    # writable copies: one specialisation of the compiled leg for every caller (a read-only record's
    # arrays would be another, loaded from numba's cache at its first call)
    pos, vel = np.array(pos_B, dtype=float), np.array(vel_B, dtype=float)
    R, w = np.array(R_B_C, dtype=float, order="C"), np.array(omega_C, dtype=float)
    J = np.empty((N_CYL, 6))
    L, Ld, bias = np.empty(N_CYL), np.empty(N_CYL), np.empty(N_CYL)
    for i in range(N_CYL):
        L[i], Ld[i], bias[i] = K.leg(pos, vel, R, w, base[i], top[i], J[i])
    return LegKinematics(L, Ld, J[:, :3].copy(), J, bias, pos + top @ R.T)


# ====================================================================== outputs
@dataclass(eq=False, slots=True)
class SensorReadings:
    """What the plant's sensors report after a step (all a controller may see).

    ``stroke_m`` (7): encoders, quantised at the resolution, relative to the homing reference;
    ``p1_pa``/``p2_pa`` (7): absolute chamber pressures (rod side / bore side) with noise, clipped to
    the sensors' range; ``p_supply_pa``: the valve manifold's pressure sensor. Flags:
    ``p1_clipped``/``p2_clipped`` (7) a reading at the end of its range; ``supply_low`` the supply
    below ``[plant.supply] supply_low_gauge_pa``; ``command_saturated`` (7) a command outside
    [-1, 1] was clipped by the valve electronics. (A plain slotted dataclass, built every tick: treat
    it as immutable.)
    """

    t_s: float
    stroke_m: np.ndarray
    p1_pa: np.ndarray
    p2_pa: np.ndarray
    p_supply_pa: float
    p1_clipped: np.ndarray
    p2_clipped: np.ndarray
    supply_low: bool
    command_saturated: np.ndarray


@dataclass(frozen=True, eq=False)
class PlantTruth:
    """The plant's true state (for tests, experiments and plots; never for controllers).

    Pose x = (x, y, z, phi, theta, psi) of C in B (ZYX Euler); ``pose_d1`` = (v_B, Euler rates).
    Forces per cylinder along its axis, positive pushing the joints apart: ``force_pneumatic_n``
    (A2 p2 - A1 p1 - p0 (A2 - A1)), ``force_friction_n`` (opposing motion: subtract it),
    ``force_end_stop_n``. ``spool_target`` is what the spool is moving to (after hysteresis and
    the tube delay). ``mass_in_kg`` (7, 2): integrated net mass inflow of each chamber since reset
    (bookkeeping for the conservation test).
    """

    t_s: float
    pose: np.ndarray
    pose_d1: np.ndarray
    velocity_B_mps: np.ndarray
    omega_C_radps: np.ndarray
    R_B_C: np.ndarray
    length_m: np.ndarray
    stroke_m: np.ndarray
    stroke_d1_mps: np.ndarray
    p1_pa: np.ndarray
    p2_pa: np.ndarray
    t1_k: np.ndarray
    t2_k: np.ndarray
    spool: np.ndarray
    spool_target: np.ndarray
    bristle_m: np.ndarray
    force_pneumatic_n: np.ndarray
    force_friction_n: np.ndarray
    force_end_stop_n: np.ndarray
    supply_flow_kg_s: np.ndarray
    p_reservoir_pa: float
    p_supply_pa: float
    chamber_mass_kg: np.ndarray  # (7, 2) p V / (R T)
    mass_in_kg: np.ndarray  # (7, 2)
    p_branch_pa: np.ndarray  # (7) each valve's supply branch (behind its shut-off valve)
    isolation_position: np.ndarray  # (7) shut-off poppet: 1 supply through, 0 branch vented
    isolation_commanded: np.ndarray  # (7) bool: shut-off commanded (solenoid de-energised)


@dataclass(frozen=True)
class EnergyBookkeeping:
    """Energies of the plant (J) and the integrated exchanges with the outside since reset.

    ``total_j`` = kinetic + potential (gravity and the atmosphere on the rods) + elastic (end stops,
    friction bristles) + internal energy of the air in the chambers. Friction and end-stop damping
    only dissipate, so ``total_j - enthalpy_in_j + heat_out_j`` never grows.
    """

    kinetic_j: float
    potential_j: float
    elastic_j: float
    gas_internal_j: float
    enthalpy_in_j: float
    heat_out_j: float

    @property
    def total_j(self) -> float:
        return self.kinetic_j + self.potential_j + self.elastic_j + self.gas_internal_j

    @property
    def balance_j(self) -> float:
        return self.total_j - self.enthalpy_in_j + self.heat_out_j


# ====================================================================== the plant
class Plant:
    """The simulated platform: ``reset`` -> ``step(u, dt)`` ... ; ``truth()`` for tests.

    ``u_cmd`` (7) are valve commands in [-1, 1] (spool position; +1 = full opening that fills chamber 2
    and exhausts chamber 1: extending); index 6 is the middle cylinder. One control tick of 1 ms is one
    ``step(u, 1e-3)`` call, substepped internally at ``params.substep_s``.
    """

    def __init__(self, params: PlantParams, geometry: PlatformGeometry, seed: int = 0):
        if not isinstance(params, PlantParams):
            raise TypeError(f"params must be PlantParams, got {type(params).__name__}")
        self.params = params
        self.geometry = geometry
        self.seed = int(seed)
        self.cylinders = cylinders_for(params, geometry)
        self.model = plant_model(params, geometry)  # K.rhs(t, x, u, *self.model)
        self._h = params.substep_s
        self._delay_steps = np.array(
            [int(round(c.tube_delay_s(params.gas) / self._h)) for c in self.cylinders], dtype=np.int64)
        self._dmax = int(self._delay_steps.max())
        self._hyst_width = np.array([c.valve.hysteresis for c in self.cylinders])
        # the supply shut-offs: the solenoid's dead time (tick resolution), then the poppet's own dynamics
        self._dt_last, self._n_last = None, 0
        self._iso_dead_s = np.array([c.isolation.dead_time_s if c.isolation_branch else 0.0 for c in self.cylinders])
        sn, p0 = params.sensors, params.gas.p_ambient_pa
        self._sigma_p = sn.pressure_noise_pa if sn.noise else 0.0
        self._p_lo, self._p_hi = p0 + sn.pressure_range_gauge_pa[0], p0 + sn.pressure_range_gauge_pa[1]
        self._p_low = p0 + params.supply.supply_low_gauge_pa
        # the sensors' noise, drawn _NOISE_BATCH reads at a time: row k of the block = the 15 draws of the
        # k-th read (Generator.standard_normal fills in order: the same draws in the same order as one
        # standard_normal(15) per read; only this plant's _read draws from its generator), times sigma
        self._noise_block = np.empty((_NOISE_BATCH, 2 * N_CYL + 1))
        self._noise_rows = list(self._noise_block)
        self._noise_i = _NOISE_BATCH
        self._x = np.zeros(K.N_STATE)
        self.reset()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], seed: int = 0, geometry: PlatformGeometry | None = None,
                    ideal: bool = False) -> "Plant":
        """From a loaded configuration (``[plant]`` and, unless given, ``[platform]``)."""
        params = PlantParams.from_config(cfg)
        if ideal:
            params = params.ideal()
        if geometry is None:
            from motionbridge.platform.geometry import geometry_from_config, servoflight

            geometry = geometry_from_config(cfg) if "platform" in cfg else servoflight()
        return cls(params, geometry, seed)

    # ------------------------------------------------------------------ set-up
    @property
    def t_s(self) -> float:
        return self._t

    @property
    def substep_s(self) -> float:
        return self._h

    @property
    def tube_delay_s(self) -> np.ndarray:
        """The pressure-wave delay of each cylinder as simulated (rounded to the substep)."""
        return self._delay_steps * self._h

    def static_forces_n(self, pose, middle_share: float = 0.9) -> np.ndarray:
        """Axial forces (7) that hold the platform at rest at ``pose`` (air forces, no friction).

        The middle cylinder carries ``middle_share`` of the moving weight (platform and pistons); the
        six outer cylinders take the rest of the gravity wrench (a 6x6 solve).
        """
        check_range("middle_share", middle_share, 0.0, 1.0)
        geom = self.geometry
        R = R_from_euler(np.asarray(pose, dtype=float)[3:])
        lk = leg_kinematics(geom, np.asarray(pose, dtype=float)[:3], np.zeros(3), R, np.zeros(3))
        g_B = np.array([0.0, 0.0, G0_MPS2])
        m = geom.mass_kg
        mp = np.array([c.piston_mass_kg for c in self.cylinders])
        top = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m])
        wrench = np.zeros(6)  # gravity's generalized force
        wrench[:3] = (m + mp.sum()) * g_B
        wrench[3:] = m * np.cross(geom.cg_C_m, R.T @ g_B) + np.cross(top, (R.T @ g_B)[None, :] * mp[:, None]).sum(0)
        J = lk.J
        weight = (m + mp.sum()) * G0_MPS2
        n_mid_up = -lk.n_B[6, 2]
        require(n_mid_up > 0.1, f"the middle cylinder is nearly horizontal at pose {list(pose)}")
        f_mid = middle_share * weight / n_mid_up
        rest = -(wrench + J[6] * f_mid)
        f_out = np.linalg.solve(J[:6].T, rest)
        return np.append(f_out, f_mid)

    def reset(self, pose=None, p1_pa=None, p2_pa=None, middle_share: float = 0.9,
              velocity_B_mps=None, omega_C_radps=None) -> SensorReadings:
        """Put the platform at rest at ``pose`` (default: the geometry's neutral pose).

        ``velocity_B_mps``/``omega_C_radps`` (3 each) start it moving instead (tests: a kick).
        Chamber pressures default to a static equilibrium (:meth:`static_forces_n`) whose two
        pressures sum to supply + ambient (each chamber half-way between exhaust and supply on
        average); temperatures at the wall's, spools centred, bristles relaxed, reservoir and
        manifold at the set pressure, time 0. The encoders home here. Returns the first readings.
        """
        pose = self.geometry.neutral_pose if pose is None else np.asarray(pose, dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 6 finite numbers, got {pose!r}")
        gas, sp = self.params.gas, self.params.supply
        R = R_from_euler(pose[3:])
        lk = leg_kinematics(self.geometry, pose[:3], np.zeros(3), R, np.zeros(3))
        s = lk.length_m - self.geometry.retracted_length_m
        over = np.flatnonzero((s < 0.0) | (s > self.geometry.stroke_m))
        if over.size:
            raise ValueError(f"pose {pose.tolist()} puts cylinder {int(over[0])} outside its stroke (s = {s[over[0]]:.4f} m)")
        p0 = gas.p_ambient_pa
        ps_g = sp.p_supply_gauge_pa
        if p1_pa is None or p2_pa is None:
            f = self.static_forces_n(pose, middle_share)
            a1 = np.array([c.area_1_m2 for c in self.cylinders])
            a2 = np.array([c.area_2_m2 for c in self.cylinders])
            g2 = np.clip((f + a1 * ps_g) / (a1 + a2), 0.0, ps_g)
            g1 = np.clip((a2 * g2 - f) / a1, 0.0, ps_g)
            p1d, p2d = p0 + g1, p0 + g2
            p1_pa = p1d if p1_pa is None else p1_pa
            p2_pa = p2d if p2_pa is None else p2_pa
        p1 = np.broadcast_to(np.asarray(p1_pa, dtype=float), (N_CYL,)).copy()
        p2 = np.broadcast_to(np.asarray(p2_pa, dtype=float), (N_CYL,)).copy()
        for name, p in (("p1_pa", p1), ("p2_pa", p2)):
            if not np.all(np.isfinite(p)) or np.any(p < 1e4) or np.any(p > 2e6):
                raise ValueError(f"{name} must be absolute pressures in [1e4, 2e6] Pa, got {p.tolist()}")
        x = np.zeros(K.N_STATE)
        for name, v, ix in (("velocity_B_mps", velocity_B_mps, K.IX_VEL), ("omega_C_radps", omega_C_radps, K.IX_OMEGA)):
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape != (3,) or not np.all(np.isfinite(v)):
                    raise ValueError(f"{name} must be 3 finite numbers, got {v!r}")
                x[ix:ix + 3] = v
        x[K.IX_POS:K.IX_POS + 3] = pose[:3]
        x[K.IX_QUAT:K.IX_QUAT + 4] = R_to_quat(R)
        x[K.IX_P1:K.IX_P1 + N_CYL] = p1
        x[K.IX_P2:K.IX_P2 + N_CYL] = p2
        x[K.IX_T1:K.IX_T1 + N_CYL] = gas.t_wall_k
        x[K.IX_T2:K.IX_T2 + N_CYL] = gas.t_wall_k
        x[K.IX_PRES] = x[K.IX_PMAN] = p0 + ps_g
        self._x = x
        self._t = 0.0
        self._n_sub = 0
        self._u_play = np.zeros(N_CYL)
        self._u_hist = np.zeros((max(self._dmax, 1), N_CYL))
        self._target_now = np.zeros(N_CYL)
        self._iso_cmd = np.zeros(N_CYL, dtype=bool)
        self._iso_target = np.ones(N_CYL)
        self._iso_switch_t = np.zeros(N_CYL)
        self._iso_pending = False
        x[K.IX_PBR:K.IX_PBR + N_CYL] = p0 + ps_g
        x[K.IX_ISO:K.IX_ISO + N_CYL] = 1.0
        self._aux_now = K.outputs(x, self._inputs(), *self.model)
        self._rng = np.random.default_rng(self.seed)
        self._noise_i = _NOISE_BATCH  # (the next read draws a new block from the new generator)
        self._s_home = s.copy()
        res = self.params.sensors.encoder_resolution_m
        self._s_home_reading = np.round(s / res) * res if self.params.sensors.quantise else s.copy()
        self._tick = record(K.TICK_DTYPE, dict(
            hysteresis_width=self._hyst_width, delay_steps=self._delay_steps, substep_s=self._h,
            s_home_m=self._s_home, s_home_reading_m=self._s_home_reading, resolution_m=res,
            quantise=self.params.sensors.quantise, p_lo_pa=self._p_lo, p_hi_pa=self._p_hi, p_supply_low_pa=self._p_low))
        self._m0 = self._chamber_masses()
        self._last_sat = np.zeros(N_CYL, dtype=bool)
        return self._read()

    # ------------------------------------------------------------------ supply shut-offs
    def set_isolation(self, mask) -> None:
        """Command the supply shut-off of each valve: ``mask`` (7) True = de-energise its solenoid (the
        branch's supply seat shuts and the branch vents), False = energise (supply through). A change
        takes effect after the solenoid's dead time (``[plant.*.isolation] dead_time_s``, counted from
        the current plant time, applied at the first step that starts after it), then the poppet moves
        with its own lag (docs/plant.md); with ``isolation_branch`` off the shut-off is ideal and instant."""
        m = np.asarray(mask, dtype=bool)
        if m.shape != (N_CYL,):
            raise ValueError(f"isolation mask must have {N_CYL} entries, got shape {m.shape}")
        changed = m != self._iso_cmd
        if changed.any():
            self._iso_cmd = m.copy()
            self._iso_switch_t[changed] = self._t
            self._iso_pending = True
            self._iso_update()

    @property
    def isolation_target(self) -> np.ndarray:
        """(7) the poppets' present targets (1 supply through, 0 vented): the commands past their dead time."""
        return self._iso_target.copy()

    @property
    def isolation_commanded(self) -> np.ndarray:
        """(7) bool: the shut-offs commanded (see :meth:`set_isolation`)."""
        return self._iso_cmd.copy()

    def _iso_update(self) -> None:
        """Apply the commands whose dead time has elapsed to the poppets' targets."""
        due = self._t - self._iso_switch_t >= self._iso_dead_s - 1e-12
        want = np.where(self._iso_cmd, 0.0, 1.0)
        self._iso_target[:] = np.where(due, want, self._iso_target)
        self._iso_pending = bool(np.any(self._iso_target != want))

    # ------------------------------------------------------------------ stepping
    @property
    def reservoir_pressure_pa(self) -> float:
        """The supply reservoir's pressure (absolute)."""
        return float(self._x[K.IX_PRES])

    def set_reservoir_pressure(self, p_pa: float) -> None:
        """Set the supply reservoir's pressure (absolute): how a supply fault (a compressor trip, a leak
        in the supply line) enters the plant. The next step integrates from it."""
        if not (math.isfinite(p_pa) and p_pa > 0.0):
            raise ValueError(f"reservoir pressure must be a positive number of Pa, got {p_pa!r}")
        self._x[K.IX_PRES] = float(p_pa)

    def step(self, u_cmd, dt_s: float) -> SensorReadings:
        """Hold the valve commands ``u_cmd`` (7) for ``dt_s`` (a whole number of substeps); read the sensors."""
        # a writable copy: one specialisation of the compiled tick whoever calls (a decoded frame's
        # read-only command would be a second one, loaded from numba's cache at the node's first active
        # tick, in the middle of the live loop)
        u = np.array(u_cmd, dtype=float)
        if u.shape != _SHAPE7:
            raise ValueError(f"u_cmd must have {N_CYL} entries, got shape {u.shape}")
        if dt_s == self._dt_last:  # the same tick as before (every call of a control loop)
            n = self._n_last
        else:
            n = int(round(float(dt_s) / self._h))
            if n < 1 or abs(n * self._h - dt_s) > 1e-9 * max(1.0, dt_s) + 1e-12:
                raise ValueError(f"dt_s must be a positive multiple of the substep {self._h} s, got {dt_s!r}")
            self._dt_last, self._n_last = dt_s, n
        if self._iso_pending:
            self._iso_update()
        i = self._noise_i
        if i == _NOISE_BATCH:  # (see _read: the same draws, in the same order)
            blk = self._noise_block
            self._rng.standard_normal(out=blk)
            blk *= self._sigma_p
            i = self._noise_i = 0
        sat = np.empty(N_CYL, dtype=np.bool_)
        stroke = np.empty(N_CYL)
        p1 = np.empty(N_CYL)
        p2 = np.empty(N_CYL)
        flags = np.empty(_N2 + 1, dtype=np.bool_)
        x_next = np.empty(K.N_STATE)
        aux = np.empty((N_CYL, K.N_AUX))
        cyl, par = self.model
        ok, ps = _plant_tick(self._x, x_next, u, sat, cyl, par, n, self._u_play, self._u_hist, self._target_now,
                             self._iso_target, aux, self._noise_rows[i], stroke, p1, p2, flags, self._tick)
        if ok != _RK4_OK:
            if ok == _RK4_BAD_COMMAND:  # checked by the kernel before it touched anything
                raise ValueError(f"u_cmd must be finite, got {u.tolist()}")
            raise FloatingPointError(
                f"plant state became non-physical (non-finite or non-positive pressure/temperature) "
                f"between t = {self._t:.4f} s and {self._t + n * self._h:.4f} s; last state kept")
        self._noise_i = i + 1
        self._x, self._aux_now = x_next, aux
        self._n_sub += n
        t = self._t = self._n_sub * self._h
        self._last_sat = sat
        return SensorReadings(t, stroke, p1, p2, float(ps), flags[:N_CYL], flags[N_CYL:_N2], bool(flags[_N2]), sat)

    # ------------------------------------------------------------------ sensors
    def _read(self) -> SensorReadings:
        i = self._noise_i
        if i == _NOISE_BATCH:
            blk = self._noise_block
            self._rng.standard_normal(out=blk)
            blk *= self._sigma_p  # = standard_normal(2 * N_CYL + 1) * sigma, read by read
            i = 0
        noise = self._noise_rows[i]
        self._noise_i = i + 1
        stroke = np.empty(N_CYL)
        p1 = np.empty(N_CYL)
        p2 = np.empty(N_CYL)
        flags = np.empty(2 * N_CYL + 1, dtype=np.bool_)
        ps = K.read_sensors(self._x, self._aux_now, self._tick, noise, stroke, p1, p2, flags)
        return SensorReadings(self._t, stroke, p1, p2, float(ps), flags[:N_CYL], flags[N_CYL:_N2], bool(flags[_N2]),
                              self._last_sat)

    # ------------------------------------------------------------------ truth
    def _inputs(self) -> np.ndarray:
        """The model's input vector u (``K.U_*``) now: the spool targets and the shut-offs' targets."""
        u = np.empty(K.N_INPUT)
        u[K.U_SPOOL:K.U_SPOOL + N_CYL] = self._target_now
        u[K.U_ISO:K.U_ISO + N_CYL] = self._iso_target
        return u

    def _aux(self) -> np.ndarray:
        return self._aux_now

    def _chamber_masses(self) -> np.ndarray:
        x = self._x
        aux = self._aux()
        s = aux[:, K.A_STROKE]
        out = np.empty((N_CYL, 2))
        R = self.params.gas.r_j_per_kgk
        for i, c in enumerate(self.cylinders):
            v1, v2, _, _ = c.volumes_m3(s[i])
            out[i, 0] = x[K.IX_P1 + i] * v1 / (R * x[K.IX_T1 + i])
            out[i, 1] = x[K.IX_P2 + i] * v2 / (R * x[K.IX_T2 + i])
        return out

    def truth(self) -> PlantTruth:
        x = self._x
        aux = self._aux()
        R = quat_to_R(x[K.IX_QUAT:K.IX_QUAT + 4])
        beta = euler_from_R(R)
        w_C = x[K.IX_OMEGA:K.IX_OMEGA + 3].copy()
        vel = x[K.IX_VEL:K.IX_VEL + 3].copy()
        pose = np.concatenate([x[K.IX_POS:K.IX_POS + 3], beta])
        sl = lambda ix: x[ix:ix + N_CYL].copy()  # noqa: E731
        m_in = np.stack([sl(K.IX_M1), sl(K.IX_M2)], axis=1)
        return PlantTruth(
            t_s=self._t, pose=pose, pose_d1=np.concatenate([vel, T_euler(beta) @ w_C]),
            velocity_B_mps=vel, omega_C_radps=w_C, R_B_C=R,
            length_m=aux[:, K.A_LEN].copy(), stroke_m=aux[:, K.A_STROKE].copy(),
            stroke_d1_mps=aux[:, K.A_STROKE_D1].copy(),
            p1_pa=sl(K.IX_P1), p2_pa=sl(K.IX_P2), t1_k=sl(K.IX_T1), t2_k=sl(K.IX_T2),
            spool=sl(K.IX_SPOOL), spool_target=self._target_now.copy(), bristle_m=sl(K.IX_Z),
            force_pneumatic_n=aux[:, K.A_FPNEU].copy(), force_friction_n=aux[:, K.A_FFRIC].copy(),
            force_end_stop_n=aux[:, K.A_FSTOP].copy(), supply_flow_kg_s=aux[:, K.A_WSUP].copy(),
            p_reservoir_pa=float(x[K.IX_PRES]), p_supply_pa=float(x[K.IX_PMAN]),
            chamber_mass_kg=self._chamber_masses(), mass_in_kg=self._m0 + m_in,
            p_branch_pa=sl(K.IX_PBR), isolation_position=sl(K.IX_ISO), isolation_commanded=self._iso_cmd.copy(),
        )

    def energy(self) -> EnergyBookkeeping:
        """Energy bookkeeping at the current state (see :class:`EnergyBookkeeping`)."""
        x = self._x
        geom, gas = self.geometry, self.params.gas
        tr = self.truth()
        R = tr.R_B_C
        m = geom.mass_kg
        rc = geom.cg_C_m
        w_C, vel = tr.omega_C_radps, tr.velocity_B_mps
        v_cg = vel + R @ np.cross(w_C, rc)
        I_cg = geom.inertia_cg_C_kgm2
        mp = np.array([c.piston_mass_kg for c in self.cylinders])
        kin = 0.5 * m * v_cg @ v_cg + 0.5 * w_C @ I_cg @ w_C + 0.5 * np.sum(mp * tr.stroke_d1_mps**2)
        top = np.vstack([geom.top_joints_C_m, geom.mid_top_C_m])
        joints = tr.pose[:3] + top @ R.T
        z_cg = tr.pose[2] + (R @ rc)[2]
        a1 = np.array([c.area_1_m2 for c in self.cylinders])
        a2 = np.array([c.area_2_m2 for c in self.cylinders])
        pot = -m * G0_MPS2 * z_cg - G0_MPS2 * np.sum(mp * joints[:, 2]) + gas.p_ambient_pa * np.sum((a2 - a1) * tr.stroke_m)
        el = 0.0
        gasu = 0.0
        for i, c in enumerate(self.cylinders):
            el += float(end_stop_energy_j(c.end_stop, tr.stroke_m[i], c.stroke_m))
            if c.friction.stiction:
                el += 0.5 * c.friction.sigma0_n_per_m * tr.bristle_m[i] ** 2
            v1, v2, _, _ = c.volumes_m3(tr.stroke_m[i])
            gasu += (tr.p1_pa[i] * v1 + tr.p2_pa[i] * v2) / (gas.kappa - 1.0)
        return EnergyBookkeeping(kinetic_j=float(kin), potential_j=float(pot), elastic_j=float(el),
                                 gas_internal_j=float(gasu), enthalpy_in_j=float(x[K.IX_HIN]),
                                 heat_out_j=float(x[K.IX_QOUT]))

    # ------------------------------------------------------------------ for tests and studies
    def state_vector(self) -> np.ndarray:
        """A copy of the full state (layout ``_plant_kernel.IX_*``): for tests and the step-size study."""
        return self._x.copy()


# ====================================================================== step-size study
@dataclass(frozen=True)
class StepStudyRow:
    """Worst errors of the plant at one substep against the tight-tolerance reference (every tick)."""

    substep_s: float
    max_stroke_error_m: float
    max_pressure_error_pa: float
    max_force_error_n: float  # pneumatic force, any cylinder
    max_middle_force_error_n: float
    max_attitude_error_rad: float
    stable: bool = True  # False: RK4 left its stability region (errors are then inf)


@dataclass(frozen=True)
class StepStudy:
    """The result of :func:`step_size_study`: one row per substep, and what the reference did."""

    rows: tuple[StepStudyRow, ...]
    duration_s: float
    tick_s: float
    rtol: float
    max_stroke_excursion_m: float  # how far the excitation moved the cylinders (max |s - s0|)
    max_pressure_excursion_pa: float


def excitation_commands(n_ticks: int, tick_s: float, seed: int = 0, amplitude: float = 0.25) -> np.ndarray:
    """Valve commands (n_ticks, 7) for the study: a sum of two sines per valve, seeded phases,
    frequencies 1-6 Hz (the band the controllers work in), zero mean so the platform wanders little."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_ticks) * tick_s
    f = rng.uniform(1.0, 6.0, (2, N_CYL))
    ph = rng.uniform(0.0, 2 * math.pi, (2, N_CYL))
    u = 0.6 * np.sin(2 * math.pi * f[0] * t[:, None] + ph[0]) + 0.4 * np.sin(2 * math.pi * f[1] * t[:, None] + ph[1])
    return amplitude * u


def _state_scale() -> np.ndarray:
    sc = np.ones(K.N_STATE)
    sc[K.IX_P1:K.IX_P2 + N_CYL] = 1e5
    sc[K.IX_T1:K.IX_T2 + N_CYL] = 300.0
    sc[K.IX_Z:K.IX_Z + N_CYL] = 1e-4
    sc[K.IX_PRES:K.IX_PMAN + 1] = 1e5
    sc[K.IX_PBR:K.IX_PBR + N_CYL] = 1e5
    sc[K.IX_M1:K.IX_M2 + N_CYL] = 1e-3
    sc[K.IX_QOUT:K.IX_HIN + 1] = 1e3
    return sc


def reference_run(plant: "Plant", u_ticks: np.ndarray, tick_s: float, rtol: float = 1e-10,
                  method: str = "DOP853") -> np.ndarray:
    """Integrate the plant's model (:func:`~motionbridge.platform._plant_kernel.rhs`, the function
    :meth:`Plant.step` integrates with RK4) with scipy's solve_ivp from the plant's current state.

    Valve commands u_ticks (n, 7), one per tick, pass through the same clip, backlash and tube
    delay as in :meth:`Plant.step` (the delays must be whole ticks: see :func:`step_size_study`);
    the supply shut-offs' targets are held at the plant's present ones (:attr:`Plant.isolation_target`).
    Returns the state after every tick, shape (n, N_STATE).
    """
    from scipy.integrate import solve_ivp

    delay_ticks = plant.tube_delay_s / tick_s
    require(np.allclose(delay_ticks, np.round(delay_ticks), atol=1e-9),
            f"reference_run needs tube delays of whole ticks, got {plant.tube_delay_s.tolist()} s")
    d = np.round(delay_ticks).astype(int)
    width = np.array([c.valve.hysteresis for c in plant.cylinders])
    play = np.zeros(N_CYL)
    played = np.empty_like(u_ticks)
    for k, u in enumerate(u_ticks):
        for i in range(N_CYL):
            play[i] = backlash(min(max(float(u[i]), -1.0), 1.0), play[i], width[i])
        played[k] = play
    model = plant.model
    x = plant.state_vector()
    atol = rtol * _state_scale()
    out = np.empty((len(u_ticks), K.N_STATE))
    u_in = np.empty(K.N_INPUT)
    u_in[K.U_ISO:K.U_ISO + N_CYL] = plant.isolation_target
    for k in range(len(u_ticks)):
        u_in[K.U_SPOOL:K.U_SPOOL + N_CYL] = [played[k - d[i], i] if k - d[i] >= 0 else 0.0 for i in range(N_CYL)]
        sol = solve_ivp(K.rhs, (k * tick_s, (k + 1) * tick_s), x, method=method, rtol=rtol, atol=atol,
                        args=(u_in.copy(), *model))
        if not sol.success:
            raise RuntimeError(f"reference integration failed at tick {k}: {sol.message}")
        x = sol.y[:, -1]
        out[k] = x
    return out


def whole_tick_delays(params: PlantParams, tick_s: float) -> PlantParams:
    """The same plant with each tube's length nudged so that its pressure-wave delay is whole ticks
    (the step-size study compares substeps whose delay grids must agree)."""
    c = params.gas.speed_of_sound_mps

    def fix(cc: CylinderConfig) -> CylinderConfig:
        ticks = max(1, round(cc.tube.length_m / c / tick_s))
        return replace(cc, tube=replace(cc.tube, length_m=ticks * tick_s * c))

    return replace(params, outer=fix(params.outer), middle=fix(params.middle))


def step_size_study(params: PlantParams, geometry: PlatformGeometry,
                    substeps_s=(1e-3, 5e-4, 2.5e-4, 1.25e-4), duration_s: float = 1.0, tick_s: float = 1e-3,
                    seed: int = 0, rtol: float = 1e-10, amplitude: float = 0.25) -> StepStudy:
    """RK4 at each substep against solve_ivp (DOP853, rtol) on the same commands, all effects as in params.

    The platform starts at rest at its neutral pose; the valves get :func:`excitation_commands`.
    Errors are the worst over every tick of the run. (docs/plant.md reports the figures.)
    """
    n = int(round(duration_s / tick_s))
    u_ticks = excitation_commands(n, tick_s, seed, amplitude)
    base_params = whole_tick_delays(params, tick_s)
    ref_plant = Plant(replace(base_params, substep_s=min(substeps_s)), geometry, seed)
    ref = reference_run(ref_plant, u_ticks, tick_s, rtol)
    quat_ref = ref[:, K.IX_QUAT:K.IX_QUAT + 4]
    cyls = ref_plant.cylinders
    a1 = np.array([c.area_1_m2 for c in cyls])
    a2 = np.array([c.area_2_m2 for c in cyls])
    p1r, p2r = ref[:, K.IX_P1:K.IX_P1 + N_CYL], ref[:, K.IX_P2:K.IX_P2 + N_CYL]
    f_ref = a2 * p2r - a1 * p1r
    s_ref = np.empty((n, N_CYL))
    for k in range(n):
        R = quat_to_R(quat_ref[k])
        lk = leg_kinematics(geometry, ref[k, K.IX_POS:K.IX_POS + 3], np.zeros(3), R, np.zeros(3))
        s_ref[k] = lk.length_m - geometry.retracted_length_m
    s0 = s_ref[0]
    rows = []
    for h in substeps_s:
        pl = Plant(replace(base_params, substep_s=h), geometry, seed)
        e_s = e_p = e_f = e_fm = e_a = 0.0
        for k in range(n):
            try:
                pl.step(u_ticks[k], tick_s)
            except FloatingPointError:
                rows.append(StepStudyRow(float(h), math.inf, math.inf, math.inf, math.inf, math.inf, False))
                break
            x = pl.state_vector()
            s_now = pl._aux_now[:, K.A_STROKE]
            e_s = max(e_s, float(np.max(np.abs(s_now - s_ref[k]))))
            dp1 = x[K.IX_P1:K.IX_P1 + N_CYL] - p1r[k]
            dp2 = x[K.IX_P2:K.IX_P2 + N_CYL] - p2r[k]
            e_p = max(e_p, float(np.max(np.abs(np.concatenate([dp1, dp2])))))
            df = np.abs(a2 * dp2 - a1 * dp1)
            e_f = max(e_f, float(df.max()))
            e_fm = max(e_fm, float(df[-1]))
            dq = abs(float(np.dot(x[K.IX_QUAT:K.IX_QUAT + 4], quat_ref[k])))
            e_a = max(e_a, 2.0 * math.acos(min(1.0, dq)))
        else:
            rows.append(StepStudyRow(float(h), e_s, e_p, e_f, e_fm, e_a))
    return StepStudy(
        rows=tuple(rows), duration_s=float(duration_s), tick_s=float(tick_s), rtol=float(rtol),
        max_stroke_excursion_m=float(np.max(np.abs(s_ref - s0))),
        max_pressure_excursion_pa=float(max(np.max(np.abs(p1r - p1r[0])), np.max(np.abs(p2r - p2r[0])))),
    )


__all__ = [
    "CylinderConfig", "SupplyParams", "SensorParams", "PlantParams", "cylinders_for", "PlantModel", "plant_model",
    "quat_to_R", "R_to_quat", "LegKinematics", "leg_kinematics",
    "SensorReadings", "PlantTruth", "EnergyBookkeeping", "Plant", "StepStudyRow", "StepStudy",
    "excitation_commands", "reference_run", "whole_tick_delays", "step_size_study",
]
