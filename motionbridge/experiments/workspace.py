"""``motionbridge experiment workspace``: the platform's reach against the paper's Table 1.

For each axis, the reachable single-axis range is found by bisection along the axis from neutral up
to the first pose where a cylinder leaves its stroke (less the reference margin) or the Jacobian's
condition number exceeds the limit. The condition number uses the rotational columns scaled by a
characteristic length L_c (the rms distance of the top joints from C's origin), so that both halves
of J are in metres per metre: ``J_scaled = J_omega diag(I, I / L_c)``. It is evaluated over the
twelve single-axis sweeps and over seeded random poses inside the Table 1 box that the strokes
allow. At neutral, Table 1's velocities and accelerations are checked against the cylinders: the
largest cylinder speed each needs, and the seven forces (eq 70) each acceleration needs against what
the cylinders give at the paper's 8 bar supply.
"""

from __future__ import annotations

import numpy as np

from motionbridge.output import table
from motionbridge.config import load_config
from motionbridge.conventions import RAD_TO_DEG
from motionbridge.experiments import ExperimentResult
from motionbridge.platform.forces import force_distribution
from motionbridge.platform.geometry import PlatformGeometry, geometry_from_config
from motionbridge.platform.kinematics import cylinder_references, jacobian, jacobian_omega
from motionbridge.platform.limits import AXES, TABLE1

NAME = "workspace"
HELP = "reachable single-axis ranges, conditioning, strokes and forces against Table 1"

PAPER_SUPPLY_GAUGE_PA = 8.0e5  # paper section 2.2
COND_LIMIT = 50.0  # scaled condition number regarded as "away from singularities"


def add_arguments(p) -> None:
    p.add_argument("--samples", type=int, default=2000, help="random poses for the conditioning survey")
    p.add_argument("--seed", type=int, default=1, help="seed of the random survey")


def characteristic_length_m(geom: PlatformGeometry) -> float:
    return float(np.sqrt(np.mean(np.sum(geom.top_joints_C_m**2, axis=1))))


def scaled_condition(geom: PlatformGeometry, pose, L_c: float) -> float:
    J = jacobian_omega(geom, pose).copy()
    J[:, 3:] /= L_c
    return float(np.linalg.cond(J))


def _feasible(geom: PlatformGeometry, pose, L_c: float) -> bool:
    z = np.zeros(6)
    try:
        ref = cylinder_references(geom, pose, z, z, z)
    except ValueError:
        return False
    return ref.ok and scaled_condition(geom, pose, L_c) <= COND_LIMIT


def _reach(geom: PlatformGeometry, axis: int, sign: float, L_c: float, max_dist: float) -> float:
    """Largest distance along +-axis from neutral that stays feasible (bisection after a coarse walk)."""
    step = max_dist / 200.0
    d = 0.0
    while d < max_dist:
        x = geom.neutral_pose.copy()
        x[axis] += sign * (d + step)
        if not _feasible(geom, x, L_c):
            lo, hi = d, d + step
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                x = geom.neutral_pose.copy()
                x[axis] += sign * mid
                lo, hi = (mid, hi) if _feasible(geom, x, L_c) else (lo, mid)
            return lo
        d += step
    return max_dist


def run_workspace(geom: PlatformGeometry, samples: int = 2000, seed: int = 1) -> dict:
    L_c = characteristic_length_m(geom)
    n0 = geom.neutral_pose
    axes, worst_cond = [], scaled_condition(geom, n0, L_c)
    len_min = np.full(7, np.inf)
    len_max = np.full(7, -np.inf)
    z = np.zeros(6)
    for a, name in enumerate(AXES):
        span = 1.5 * (TABLE1.hi[a] - TABLE1.lo[a])
        up = _reach(geom, a, +1.0, L_c, span)
        down = _reach(geom, a, -1.0, L_c, span)
        lo_abs, hi_abs = n0[a] - down, n0[a] + up
        # sweep the Table 1 range (clipped to the reachable one) for conditioning and lengths
        for v in np.linspace(max(TABLE1.lo[a], lo_abs), min(TABLE1.hi[a], hi_abs), 41):
            x = n0.copy()
            x[a] = v
            worst_cond = max(worst_cond, scaled_condition(geom, x, L_c))
            ref = cylinder_references(geom, x, z, z, z)
            len_min, len_max = np.minimum(len_min, ref.length_m), np.maximum(len_max, ref.length_m)
        ok = lo_abs <= TABLE1.lo[a] + 1e-9 and hi_abs >= TABLE1.hi[a] - 1e-9
        if a == 2:  # heave: report as height above the floor (z up), as Table 1 does
            t_min, t_max, r_min, r_max = -TABLE1.hi[a], -TABLE1.lo[a], -hi_abs, -lo_abs
        elif a >= 3:
            t_min, t_max, r_min, r_max = (v * RAD_TO_DEG for v in (TABLE1.lo[a], TABLE1.hi[a], lo_abs, hi_abs))
        else:
            t_min, t_max, r_min, r_max = TABLE1.lo[a], TABLE1.hi[a], lo_abs, hi_abs
        unit = "deg" if a >= 3 else "m"
        axes.append({"axis": name, "unit": unit, "table1_min": t_min, "table1_max": t_max,
                     "reachable_min": r_min, "reachable_max": r_max, "ok": bool(ok)})
    # random survey of the Table 1 box: conditioning where the strokes allow
    rng = np.random.default_rng(seed)
    feasible = 0
    for _ in range(samples):
        x = rng.uniform(TABLE1.lo, TABLE1.hi)
        try:
            ref = cylinder_references(geom, x, z, z, z)
        except ValueError:
            continue
        if ref.ok:
            feasible += 1
            worst_cond = max(worst_cond, scaled_condition(geom, x, L_c))
    # Table 1 velocities and accelerations at neutral
    J = jacobian(geom, n0)
    push = geom.max_push_force_n(PAPER_SUPPLY_GAUGE_PA)
    pull = geom.max_pull_force_n(PAPER_SUPPLY_GAUGE_PA)
    dyn_rows, dyn_ok = [], True
    for a, name in enumerate(AXES):
        v = np.zeros(6)
        v[a] = TABLE1.vel[a]
        speed = float(np.max(np.abs(J @ v)))
        worst_use = 0.0
        for sgn in (+1.0, -1.0):
            acc = np.zeros(6)
            acc[a] = sgn * TABLE1.acc[a]
            fd = force_distribution(geom, n0, n0, z, acc)
            f = fd.force_n
            use = np.where(f >= 0, f / push, -f / pull)
            worst_use = max(worst_use, float(np.max(use)))
            dyn_ok &= fd.ok
        dyn_ok &= worst_use <= 1.0
        dyn_rows.append({"axis": name, "max_cylinder_speed_m_s": speed,
                         "max_force_use": worst_use})
    ok = all(r["ok"] for r in axes) and worst_cond <= COND_LIMIT and dyn_ok
    return {
        "ok": bool(ok),
        "worst_condition_number": worst_cond,
        "condition_limit": COND_LIMIT,
        "characteristic_length_m": L_c,
        "axes": axes,
        "cylinders": [
            {"cylinder": i, "length_used_min_m": float(len_min[i]), "length_used_max_m": float(len_max[i]),
             "length_limit_min_m": float(geom.min_length_m[i]), "length_limit_max_m": float(geom.max_length_m[i])}
            for i in range(7)
        ],
        "neutral_dynamics": dyn_rows,
        "survey_samples": samples,
        "survey_feasible": feasible,
        "supply_gauge_pa": PAPER_SUPPLY_GAUGE_PA,
    }


def run(args) -> ExperimentResult:
    geom = geometry_from_config(load_config(args.config))
    data = run_workspace(geom, args.samples, args.seed)
    text = "\n\n".join([
        table(data["axes"]),
        f"worst condition number (rotational columns / {data['characteristic_length_m']:.3f} m): "
        f"{data['worst_condition_number']:.2f} (limit {COND_LIMIT:g})",
        table(data["cylinders"]),
        "at neutral, Table 1 velocity and acceleration per axis (force use = force / capability at 8 bar):\n"
        + table(data["neutral_dynamics"]),
        f"ok: {data['ok']}",
    ])
    return ExperimentResult(data, data["ok"], text)
