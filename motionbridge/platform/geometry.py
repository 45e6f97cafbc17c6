"""Platform geometry: joints, cylinders, moving mass and the neutral pose.

The paper (section 2.2-2.3) describes the ServoFlight platform as a 3-3 Stewart layout plus a
redundant middle cylinder from the floor centre to the top-plate centre, but prints no joint
coordinates. :func:`servoflight` builds a ServoFlight-like layout: three joint groups on the floor
and three on the top plate, rotated 60 degrees against each other, each group holding the spherical
joints of two neighbouring cylinders a short ``pair_spacing`` apart (real joints cannot share one
centre; the spacing keeps the layout a well-conditioned 6-6 that is 3-3 in the limit). The numbers
were chosen by a search over base radius, top radius, pair spacing, neutral height and stroke so that
every single-axis limit of Table 1 is reachable inside the strokes with margin and away from
singularities (``motionbridge experiment workspace`` checks it; ``docs/platform.md`` gives the
reasoning). Any other 6-6 layout loads from the ``[platform]`` table of the configuration.

Frames: B is the inertial frame on the floor at the base centre, C is fixed to the top plate at its
centre (the middle cylinder's top joint); both z down, so the floor joints have z = 0 and a pose at
height h has z = -h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motionbridge.config import check_range, from_table
from motionbridge.platform.kinematics import inverse_lengths, middle_length

Vec3 = tuple[float, float, float]


def _arr(value, shape, name) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PlatformGeometry:
    """A 6-DOF parallel platform with six outer cylinders and one middle cylinder.

    Cylinder index 0-5 are the outer (position-controlled) cylinders, index 6 the middle
    (force-controlled) one. Lengths are joint-to-joint; ``stroke_m`` is the usable piston travel,
    ``retracted_length_m`` the joint-to-joint length at zero stroke. Mass properties are of the whole
    moving part (top plate, cockpit, screen, pilots): ``inertia_cg_C_kgm2`` is about the centre of
    gravity ``cg_C_m``, in C axes.
    """

    base_joints_B_m: np.ndarray  # (6, 3) floor joints of the outer cylinders, in B
    top_joints_C_m: np.ndarray  # (6, 3) top-plate joints of the outer cylinders, in C
    mid_base_B_m: np.ndarray  # (3,) floor joint of the middle cylinder, in B
    mid_top_C_m: np.ndarray  # (3,) top joint of the middle cylinder, in C
    retracted_length_m: np.ndarray  # (7,)
    stroke_m: np.ndarray  # (7,)
    bore_m: np.ndarray  # (7,)
    rod_m: np.ndarray  # (7,)
    mass_kg: float
    cg_C_m: np.ndarray  # (3,)
    inertia_cg_C_kgm2: np.ndarray  # (3, 3)
    neutral_pose: np.ndarray  # (6,) x, y, z, phi, theta, psi
    stroke_margin_m: float = 0.02  # keep-out at each stroke end for references
    name: str = "custom"

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "base_joints_B_m", _arr(self.base_joints_B_m, (6, 3), "base_joints_B_m"))
        s(self, "top_joints_C_m", _arr(self.top_joints_C_m, (6, 3), "top_joints_C_m"))
        s(self, "mid_base_B_m", _arr(self.mid_base_B_m, (3,), "mid_base_B_m"))
        s(self, "mid_top_C_m", _arr(self.mid_top_C_m, (3,), "mid_top_C_m"))
        for name in ("retracted_length_m", "stroke_m", "bore_m", "rod_m"):
            a = _arr(getattr(self, name), (7,), name)
            if np.any(a <= 0):
                raise ValueError(f"{name} must be positive for every cylinder, got {a.tolist()}")
            s(self, name, a)
        if np.any(self.rod_m >= self.bore_m):
            raise ValueError(f"rod_m must be smaller than bore_m, got rod {self.rod_m.tolist()} bore {self.bore_m.tolist()}")
        check_range("mass_kg", self.mass_kg, 0.0, None, lo_open=True)
        s(self, "mass_kg", float(self.mass_kg))
        s(self, "cg_C_m", _arr(self.cg_C_m, (3,), "cg_C_m"))
        inertia = _arr(self.inertia_cg_C_kgm2, (3, 3), "inertia_cg_C_kgm2")
        if not np.allclose(inertia, inertia.T, atol=1e-9) or np.min(np.linalg.eigvalsh(inertia)) <= 0:
            raise ValueError(f"inertia_cg_C_kgm2 must be symmetric positive definite, got {inertia.tolist()}")
        s(self, "inertia_cg_C_kgm2", inertia)
        s(self, "neutral_pose", _arr(self.neutral_pose, (6,), "neutral_pose"))
        check_range("stroke_margin_m", self.stroke_margin_m, 0.0, float(np.min(self.stroke_m)) / 4)
        # The neutral pose must itself be inside the strokes, else nothing else makes sense.
        lengths = np.append(inverse_lengths(self, self.neutral_pose), middle_length(self, self.neutral_pose))
        lo = self.min_length_m + self.stroke_margin_m
        hi = self.max_length_m - self.stroke_margin_m
        bad = np.flatnonzero((lengths < lo) | (lengths > hi))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"neutral_pose puts cylinder {i} at {lengths[i]:.4f} m, outside its usable range "
                f"[{lo[i]:.4f}, {hi[i]:.4f}] m"
            )

    # ----------------------------------------------------------------- derived quantities
    @property
    def min_length_m(self) -> np.ndarray:
        return self.retracted_length_m

    @property
    def max_length_m(self) -> np.ndarray:
        return self.retracted_length_m + self.stroke_m

    @property
    def area_bore_m2(self) -> np.ndarray:
        """A2: the full-bore piston area of each cylinder."""
        return math.pi / 4 * self.bore_m**2

    @property
    def area_annulus_m2(self) -> np.ndarray:
        """A1: the rod-side annulus area of each cylinder."""
        return math.pi / 4 * (self.bore_m**2 - self.rod_m**2)

    def max_push_force_n(self, p_supply_gauge_pa: float) -> np.ndarray:
        """Largest extending force at a supply gauge pressure (full bore pressurised, rod side at ambient)."""
        return self.area_bore_m2 * p_supply_gauge_pa

    def max_pull_force_n(self, p_supply_gauge_pa: float) -> np.ndarray:
        """Largest retracting force (annulus pressurised, bore side at ambient)."""
        return self.area_annulus_m2 * p_supply_gauge_pa

    @property
    def inertia_origin_C_kgm2(self) -> np.ndarray:
        """Inertia about C's origin (parallel-axis theorem), in C axes."""
        r = self.cg_C_m
        return self.inertia_cg_C_kgm2 + self.mass_kg * (np.dot(r, r) * np.eye(3) - np.outer(r, r))


@dataclass(frozen=True)
class ServoFlightLayout:
    """Parameters of the ServoFlight-like 3-3 layout (the ``[platform.layout]`` config table).

    Defaults and their reasons (``docs/platform.md``):
    base_radius_m / top_radius_m: joint-group circle radii, chosen with the search described there;
    pair_spacing_*_m: distance between the two joints of one group (clevis width of two 63 mm
    cylinders' spherical joints side by side);
    neutral_height_m: inside Table 1's 1.2-1.85 m heave, placed where the leg lengths of all twelve
    single-axis extremes fit the shortest stroke (1.55 m: the surge and sway extremes dominate);
    outer stroke: Festo DNC-63 standard strokes go to 2000 mm; the layout needs the figure below;
    retracted length = stroke + body and joint overhead (DNC-63: about 0.25 m);
    bore and rod: DNC-63 (63/20 mm) outer, DNC-125 (125/32 mm) middle;
    mass: 400 kg cockpit and screen (paper 2.2) plus two pilots of 85 kg;
    CG 0.7 m above the plate, inertia of a 2.6 x 2.0 x 1.9 m box of that mass.
    """

    base_radius_m: float = 1.30
    top_radius_m: float = 1.00
    pair_spacing_base_m: float = 0.16
    pair_spacing_top_m: float = 0.16
    base_group_angle_deg: float = 180.0  # direction of the first base joint group (180 = at the back)
    neutral_height_m: float = 1.55
    outer_stroke_m: float = 1.15
    outer_overhead_m: float = 0.30
    mid_stroke_m: float = 0.85
    mid_overhead_m: float = 0.30
    outer_bore_m: float = 0.063
    outer_rod_m: float = 0.020
    mid_bore_m: float = 0.125
    mid_rod_m: float = 0.032
    mass_kg: float = 570.0
    cg_height_m: float = 0.70
    box_m: Vec3 = (2.6, 2.0, 1.9)
    stroke_margin_m: float = 0.02

    def __post_init__(self) -> None:
        for name in ("base_radius_m", "top_radius_m", "neutral_height_m", "outer_stroke_m", "mid_stroke_m",
                     "outer_overhead_m", "mid_overhead_m", "outer_bore_m", "outer_rod_m", "mid_bore_m",
                     "mid_rod_m", "mass_kg"):
            check_range(name, getattr(self, name), 0.0, None, lo_open=True)
        check_range("pair_spacing_base_m", self.pair_spacing_base_m, 0.0, self.base_radius_m)
        check_range("pair_spacing_top_m", self.pair_spacing_top_m, 0.0, self.top_radius_m)
        check_range("cg_height_m", self.cg_height_m, -5.0, 5.0)
        for i, v in enumerate(self.box_m):
            check_range(f"box_m[{i}]", v, 0.0, None, lo_open=True)


def _group_points(radius: float, angles_deg: np.ndarray, spacing: float) -> np.ndarray:
    """Two points per group, ``spacing`` apart, tangential to the circle, centred on the group angle."""
    pts = []
    for a in np.radians(angles_deg):
        centre = radius * np.array([math.cos(a), math.sin(a), 0.0])
        tangent = np.array([-math.sin(a), math.cos(a), 0.0])
        pts.append(centre - 0.5 * spacing * tangent)
        pts.append(centre + 0.5 * spacing * tangent)
    return np.array(pts)


def servoflight(layout: ServoFlightLayout | None = None) -> PlatformGeometry:
    """The ServoFlight-like platform (see the module docstring and :class:`ServoFlightLayout`).

    Leg k joins a base group and the neighbouring top group: base groups at a0, a0+120, a0+240 deg,
    top groups rotated by 60 deg; leg 2g and 2g+1 start from base group g and end at top groups g-1
    and g (the classic octahedral 3-3 pairing), using the near joint of each pair so the legs do
    not cross.
    """
    lay = layout or ServoFlightLayout()
    a0 = lay.base_group_angle_deg
    base_groups = a0 + np.array([0.0, 120.0, 240.0])
    top_groups = base_groups + 60.0  # top group g sits between base groups g and g+1
    bpts = _group_points(lay.base_radius_m, base_groups, lay.pair_spacing_base_m)
    tpts = _group_points(lay.top_radius_m, top_groups, lay.pair_spacing_top_m)
    base, top = [], []
    for g in range(3):
        # base group g: its "-" joint goes to the top group before it (g-1), its "+" joint to top group g.
        base.append(bpts[2 * g])
        top.append(tpts[2 * ((g - 1) % 3) + 1])
        base.append(bpts[2 * g + 1])
        top.append(tpts[2 * g])
    m = lay.mass_kg
    a, b, c = lay.box_m
    inertia = m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    h = lay.neutral_height_m
    return PlatformGeometry(
        base_joints_B_m=np.array(base),
        top_joints_C_m=np.array(top),
        mid_base_B_m=np.zeros(3),
        mid_top_C_m=np.zeros(3),
        retracted_length_m=np.array([lay.outer_stroke_m + lay.outer_overhead_m] * 6
                                    + [lay.mid_stroke_m + lay.mid_overhead_m]),
        stroke_m=np.array([lay.outer_stroke_m] * 6 + [lay.mid_stroke_m]),
        bore_m=np.array([lay.outer_bore_m] * 6 + [lay.mid_bore_m]),
        rod_m=np.array([lay.outer_rod_m] * 6 + [lay.mid_rod_m]),
        mass_kg=m,
        cg_C_m=np.array([0.0, 0.0, -lay.cg_height_m]),
        inertia_cg_C_kgm2=inertia,
        neutral_pose=np.array([0.0, 0.0, -h, 0.0, 0.0, 0.0]),
        stroke_margin_m=lay.stroke_margin_m,
        name="servoflight",
    )


@dataclass(frozen=True)
class GeometryTable:
    """A general 6-6 platform from the ``[platform.custom]`` config table (SI, B/C frames, z down)."""

    base_joints_B_m: tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]
    top_joints_C_m: tuple[Vec3, Vec3, Vec3, Vec3, Vec3, Vec3]
    mid_base_B_m: Vec3
    mid_top_C_m: Vec3
    retracted_length_m: tuple[float, ...]
    stroke_m: tuple[float, ...]
    bore_m: tuple[float, ...]
    rod_m: tuple[float, ...]
    mass_kg: float
    cg_C_m: Vec3
    inertia_cg_C_kgm2: tuple[Vec3, Vec3, Vec3]
    neutral_pose: tuple[float, float, float, float, float, float]
    stroke_margin_m: float = 0.02


def geometry_from_config(cfg) -> PlatformGeometry:
    """The platform of a loaded configuration: ``[platform] layout = "servoflight" | "custom"``."""
    from motionbridge.config import ConfigError, section

    table = section(cfg, "platform")
    kind = table.get("layout")
    if kind == "servoflight":
        layout = from_table(ServoFlightLayout, table.get("servoflight", {}), "platform.servoflight")
        try:
            return servoflight(layout)
        except ValueError as exc:
            raise ConfigError(f"platform.servoflight: {exc}") from None
    if kind == "custom":
        custom = table.get("custom")
        if not custom:
            raise ConfigError("platform.custom: required when platform.layout = 'custom'")
        t = from_table(GeometryTable, custom, "platform.custom")
        try:
            return PlatformGeometry(**{f: getattr(t, f) for f in t.__dataclass_fields__}, name="custom")
        except ValueError as exc:
            raise ConfigError(f"platform.custom: {exc}") from None
    raise ConfigError(f"platform.layout: must be 'servoflight' or 'custom', got {kind!r}")


__all__ = ["PlatformGeometry", "ServoFlightLayout", "servoflight", "geometry_from_config"]
