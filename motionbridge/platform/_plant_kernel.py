"""The simulated platform's equations of motion, f(t, x, u, params), and its RK4 tick, compiled with numba.

One implementation: :func:`rhs` is the model that :class:`~motionbridge.platform.plant.Plant` integrates
with classic RK4 (:func:`rk4_step`, :func:`plant_tick`) and that the tests integrate with scipy's
solve_ivp at tight tolerance (:func:`motionbridge.platform.plant.reference_run`). The cylinders' air
side, friction, end stops and supply branches are :mod:`motionbridge.platform.pneumatics`' equations
(:func:`~motionbridge.platform.pneumatics.cylinder_rates`, :func:`~motionbridge.platform.pneumatics.branch_rates`),
ISO 6358 flow is :mod:`motionbridge.platform.iso6358`'s; this module adds the legs' kinematics, the
rigid body (Newton-Euler about C's origin, docs/plant.md) and the supply (reservoir, line, manifold).
Parameters are named numpy records, built once per plant by :func:`motionbridge.platform.plant.plant_model`:
``cyl`` (7,) of :data:`~motionbridge.platform.pneumatics.CYLINDER_DTYPE` and ``par`` (1,) of
:data:`PLANT_DTYPE` (gas, platform body and joints, supply); see pneumatics' GAS_DTYPE for why records and
not NamedTuples. Under ``NUMBA_DISABLE_JIT=1`` the same code
runs as Python.
"""

from __future__ import annotations

import math
import numpy as np
from numba import njit

from motionbridge.platform.iso6358 import mass_flow
from motionbridge.platform.pneumatics import GAS_FIELDS, backlash, branch_rates, cylinder_rates

N_CYL = 7

# ---------------------------------------------------------------- state vector x
IX_POS = 0  # (3) position of C's origin in B, m
IX_VEL = 3  # (3) its velocity in B, m/s
IX_QUAT = 6  # (4) attitude quaternion (w, x, y, z), C -> B
IX_OMEGA = 10  # (3) angular velocity in C, rad/s
IX_P1 = 13  # (7) rod-side pressure, Pa
IX_P2 = IX_P1 + N_CYL  # (7) bore-side pressure, Pa
IX_T1 = IX_P2 + N_CYL  # (7) rod-side temperature, K
IX_T2 = IX_T1 + N_CYL  # (7) bore-side temperature, K
IX_SPOOL = IX_T2 + N_CYL  # (7) spool position, -1..1
IX_Z = IX_SPOOL + N_CYL  # (7) LuGre bristle deflection, m
IX_PRES = IX_Z + N_CYL  # reservoir pressure, Pa
IX_PMAN = IX_PRES + 1  # valve manifold pressure, Pa
IX_PBR = IX_PMAN + 1  # (7) supply branch pressure (behind each valve's shut-off), Pa
IX_ISO = IX_PBR + N_CYL  # (7) shut-off poppet position: 1 = supply through, 0 = branch vented
IX_M1 = IX_ISO + N_CYL  # (7) integral of chamber 1's net mass inflow, kg (bookkeeping)
IX_M2 = IX_M1 + N_CYL  # (7) same, chamber 2
IX_QOUT = IX_M2 + N_CYL  # integral of heat lost to the walls, J
IX_HIN = IX_QOUT + 1  # integral of enthalpy carried in through the valves, J
N_STATE = IX_HIN + 1

# ---------------------------------------------------------------- input vector u
U_SPOOL = 0  # (7) spool targets (after the valve electronics' hysteresis and the tube delay)
U_ISO = N_CYL  # (7) shut-off poppets' targets (after the solenoid's dead time): 1 supply through, 0 vented
N_INPUT = 2 * N_CYL

# ---------------------------------------------------------------- outputs (per-cylinder rows of :func:`outputs`)
A_STROKE, A_STROKE_D1, A_FPNEU, A_FFRIC, A_FSTOP, A_WSUP, A_LEN = 0, 1, 2, 3, 4, 5, 6
N_AUX = 7


#: The platform-wide parameters of :func:`rhs` (one record): the gas (pneumatics.GAS_FIELDS), the moving
#: platform and its joints (B: base frame, C: platform frame; gravity +z of B), the supply (compressor ->
#: reservoir -> line -> manifold; plant.SupplyParams; ``line_drop`` False: the manifold at the reservoir's
#: pressure; ``reservoir_sag`` False: a stiff supply at its present pressure).
PLANT_DTYPE = np.dtype(GAS_FIELDS + [
    ("mass_kg", "f8"), ("cg_C_m", "f8", (3,)), ("inertia_origin_C_kgm2", "f8", (3, 3)), ("gravity_mps2", "f8"),
    ("base_B_m", "f8", (N_CYL, 3)), ("top_C_m", "f8", (N_CYL, 3)), ("retracted_length_m", "f8", (N_CYL,)),
    ("reservoir_volume_m3", "f8"), ("manifold_volume_m3", "f8"), ("line_c_m3_per_spa", "f8"),
    ("line_b_critical", "f8"), ("line_ratio_laminar", "f8"), ("compressor_max_flow_kg_s", "f8"),
    ("p_set_pa", "f8"), ("compressor_band_pa", "f8"), ("line_drop", "?"), ("reservoir_sag", "?"),
], align=True)

#: :func:`plant_tick`'s valve electronics, substep and sensors (the homing reference set at each reset).
TICK_DTYPE = np.dtype([
    ("hysteresis_width", "f8", (N_CYL,)), ("delay_steps", "i8", (N_CYL,)), ("substep_s", "f8"),
    ("s_home_m", "f8", (N_CYL,)), ("s_home_reading_m", "f8", (N_CYL,)), ("resolution_m", "f8"), ("quantise", "?"),
    ("p_lo_pa", "f8"), ("p_hi_pa", "f8"), ("p_supply_low_pa", "f8"),
], align=True)


# ---------------------------------------------------------------- kinematics
@njit(cache=True, error_model="numpy", inline="always")
def quat_to_R(q):
    """Rotation matrix C -> B of the quaternion q = (w, x, y, z), normalised first."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit(cache=True, error_model="numpy", inline="always")
def _rot(R, v0, v1, v2):
    """R v for a 3-vector given by its components."""
    return (R[0, 0] * v0 + R[0, 1] * v1 + R[0, 2] * v2, R[1, 0] * v0 + R[1, 1] * v1 + R[1, 2] * v2,
            R[2, 0] * v0 + R[2, 1] * v1 + R[2, 2] * v2)


@njit(cache=True, error_model="numpy", inline="always")
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True, error_model="numpy", inline="always")
def leg(pos_B, vel_B, R_B_C, omega_C, base_B, top_C, J):
    """One leg at a rigid-body state: returns (length L, L', bias) and writes ``J`` (6), the row that
    maps the twist (v_B, omega_C) to L'. With l = pos + R top - base, n = l / L: J = [n, top x R^T n];
    L'' = J xi' + bias with bias = n . (w x (w x r)) + (|l'|^2 - L'^2) / L (w = R omega_C, r = R top).
    (Written out in components: small-array temporaries would cost more than the arithmetic.)"""
    rx, ry, rz = _rot(R_B_C, top_C[0], top_C[1], top_C[2])
    lx, ly, lz = pos_B[0] + rx - base_B[0], pos_B[1] + ry - base_B[1], pos_B[2] + rz - base_B[2]
    L = math.sqrt(lx * lx + ly * ly + lz * lz)
    nx, ny, nz = lx / L, ly / L, lz / L
    wx, wy, wz = _rot(R_B_C, omega_C[0], omega_C[1], omega_C[2])
    cx, cy, cz = _cross(wx, wy, wz, rx, ry, rz)  # w x r
    vx, vy, vz = vel_B[0] + cx, vel_B[1] + cy, vel_B[2] + cz  # l'
    L_d1 = nx * vx + ny * vy + nz * vz
    ccx, ccy, ccz = _cross(wx, wy, wz, cx, cy, cz)  # w x (w x r)
    bias = nx * ccx + ny * ccy + nz * ccz + (vx * vx + vy * vy + vz * vz - L_d1 * L_d1) / L
    ncx = R_B_C[0, 0] * nx + R_B_C[1, 0] * ny + R_B_C[2, 0] * nz  # R^T n
    ncy = R_B_C[0, 1] * nx + R_B_C[1, 1] * ny + R_B_C[2, 1] * nz
    ncz = R_B_C[0, 2] * nx + R_B_C[1, 2] * ny + R_B_C[2, 2] * nz
    J[0], J[1], J[2] = nx, ny, nz
    J[3], J[4], J[5] = _cross(top_C[0], top_C[1], top_C[2], ncx, ncy, ncz)
    return L, L_d1, bias


@njit(cache=True, error_model="numpy", inline="always")
def solve_spd(M, b):
    """Solve M x = b for a symmetric positive definite M in place: M's lower triangle becomes its
    Cholesky factor L (M = L L^T), b becomes x (forward then back substitution)."""
    n = b.shape[0]
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= M[i, k] * M[j, k]
            M[i, j] = math.sqrt(acc) if i == j else acc / M[j, j]
    for i in range(n):
        for k in range(i):
            b[i] -= M[i, k] * b[k]
        b[i] /= M[i, i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            b[i] -= M[k, i] * b[k]
        b[i] /= M[i, i]


# ---------------------------------------------------------------- the model
@njit(cache=True, error_model="numpy")
def evaluate(x, u, cyl, par, dx, aux):
    """:func:`rhs` into ``dx`` (N_STATE), and the per-cylinder outputs into ``aux`` (7, N_AUX)."""
    p = par[0]
    ts, p0, t_amb = p["t_supply_k"], p["p_ambient_pa"], p["t_ambient_k"]
    base, top, grav = p["base_B_m"], p["top_C_m"], p["gravity_mps2"]
    pos, vel = x[IX_POS:IX_POS + 3], x[IX_VEL:IX_VEL + 3]
    q = x[IX_QUAT:IX_QUAT + 4]
    w_C = x[IX_OMEGA:IX_OMEGA + 3]
    R = quat_to_R(q)
    g_C0, g_C1, g_C2 = R[2, 0] * grav, R[2, 1] * grav, R[2, 2] * grav  # gravity (0, 0, g) of B in C: R^T g_B
    p_res = x[IX_PRES]
    p_man = x[IX_PMAN] if p["line_drop"] else p_res

    # Newton-Euler about C's origin, M xi' = h with xi = (v_B, omega_C) (docs/plant.md); the pistons move
    # along their axes (m_i J_i^T J_i in M, -m_i J_i^T bias_i in h) and weigh at the top joints
    M = np.zeros((6, 6))
    h = np.zeros(6)
    J = np.empty(6)
    dx[:] = 0.0
    w_valves = 0.0  # drawn from the manifold
    for i in range(N_CYL):
        c = cyl[i]
        L, s_d1, bias = leg(pos, vel, R, w_C, base[i], top[i], J)
        s = L - p["retracted_length_m"][i]
        if c["isolation_branch"]:  # the P port sees the branch behind the shut-off valve
            p_port, t_port = x[IX_PBR + i], ts
        elif u[U_ISO + i] >= 0.5:  # an ideal shut-off, open
            p_port, t_port = p_man, ts
        else:  # an ideal shut-off, vented: the P port at atmosphere
            p_port, t_port = p0, t_amb
        r = cylinder_rates(c, p, s, s_d1, x[IX_P1 + i], x[IX_P2 + i], x[IX_T1 + i], x[IX_T2 + i],
                           x[IX_SPOOL + i], x[IX_Z + i], u[U_SPOOL + i], p_port, t_port)
        dx[IX_P1 + i], dx[IX_P2 + i] = r.p1_d1, r.p2_d1
        dx[IX_T1 + i], dx[IX_T2 + i] = r.t1_d1, r.t2_d1
        dx[IX_SPOOL + i], dx[IX_Z + i] = r.spool_d1, r.z_d1
        dx[IX_M1 + i], dx[IX_M2 + i] = r.w1_kg_s, r.w2_kg_s
        dx[IX_QOUT] += r.q_wall_out_w
        dx[IX_HIN] += r.h_in_w
        if c["isolation_branch"]:
            p_d1, w_in, _w_vent, y_d1 = branch_rates(c, p, x[IX_ISO + i], u[U_ISO + i], x[IX_PBR + i], p_man,
                                                     r.w_supply_kg_s)
            dx[IX_PBR + i], dx[IX_ISO + i] = p_d1, y_d1
            w_valves += w_in
        elif u[U_ISO + i] >= 0.5:
            w_valves += r.w_supply_kg_s
        mp = c["piston_mass_kg"]
        f_gen = r.force_axial_n - mp * bias
        for a in range(6):
            h[a] += J[a] * f_gen
            for b in range(6):
                M[a, b] += mp * J[a] * J[b]
        t = top[i]  # the piston's weight at the top joint: (0, 0, m g) in B, top x (m R^T g_B) in C
        h[2] += mp * grav
        mx, my, mz = _cross(t[0], t[1], t[2], mp * g_C0, mp * g_C1, mp * g_C2)
        h[3] += mx
        h[4] += my
        h[5] += mz
        aux[i, A_STROKE], aux[i, A_STROKE_D1], aux[i, A_LEN] = s, s_d1, L
        aux[i, A_FPNEU], aux[i, A_FFRIC], aux[i, A_FSTOP] = r.force_pneumatic_n, r.force_friction_n, r.force_end_stop_n
        aux[i, A_WSUP] = r.w_supply_kg_s

    # the supply: isothermal reservoir and manifold at the supply temperature
    rt = p["r_j_per_kgk"] * ts
    w_comp = p["compressor_max_flow_kg_s"] * min(max((p["p_set_pa"] - p_res) / p["compressor_band_pa"], 0.0), 1.0)
    if p["line_drop"]:
        w_line = mass_flow(p["line_c_m3_per_spa"], p_res, ts, p_man, ts, p["line_b_critical"], p["line_ratio_laminar"])
        dx[IX_PMAN] = rt * (w_line - w_valves) / p["manifold_volume_m3"]
        dx[IX_PRES] = rt * (w_comp - w_line) / p["reservoir_volume_m3"] if p["reservoir_sag"] else 0.0
    else:
        dx[IX_PRES] = rt * (w_comp - w_valves) / p["reservoir_volume_m3"] if p["reservoir_sag"] else 0.0
        dx[IX_PMAN] = dx[IX_PRES]

    # the platform body: M_body = [[m I, -m R [rc]x], [m [rc]x R^T, I_o]],
    # h_body = (m g_B - m R (w x (w x rc)), m rc x (R^T g_B) - w x I_o w)
    m, rc, Io = p["mass_kg"], p["cg_C_m"], p["inertia_origin_C_kgm2"]
    for a in range(3):
        M[a, a] += m
        for b in range(3):
            # (R [rc]x)[a, b] = R[a, :] . (rc x e_b)
            ex0, ex1, ex2 = _cross(rc[0], rc[1], rc[2], 1.0 if b == 0 else 0.0, 1.0 if b == 1 else 0.0,
                                   1.0 if b == 2 else 0.0)  # [rc]x e_b
            rs = R[a, 0] * ex0 + R[a, 1] * ex1 + R[a, 2] * ex2
            M[a, 3 + b] -= m * rs
            M[3 + b, a] -= m * rs
            M[3 + a, 3 + b] += Io[a, b]
    ux, uy, uz = _cross(w_C[0], w_C[1], w_C[2], rc[0], rc[1], rc[2])
    vx, vy, vz = _cross(w_C[0], w_C[1], w_C[2], ux, uy, uz)
    ex, ey, ez = _rot(R, vx, vy, vz)  # R (w x (w x rc))
    h[0] -= m * ex
    h[1] -= m * ey
    h[2] += m * grav - m * ez
    gx, gy, gz = _cross(rc[0], rc[1], rc[2], g_C0, g_C1, g_C2)  # rc x R^T g_B
    iw0, iw1, iw2 = _rot(Io, w_C[0], w_C[1], w_C[2])
    wx, wy, wz = _cross(w_C[0], w_C[1], w_C[2], iw0, iw1, iw2)  # w x I_o w
    h[3] += m * gx - wx
    h[4] += m * gy - wy
    h[5] += m * gz - wz
    solve_spd(M, h)  # h becomes the twist's rate xi'
    acc = h

    dx[IX_POS:IX_POS + 3] = vel
    dx[IX_VEL:IX_VEL + 3] = acc[0:3]
    # q' = 1/2 q (x) (0, omega_C)
    dx[IX_QUAT] = 0.5 * (-q[1] * w_C[0] - q[2] * w_C[1] - q[3] * w_C[2])
    dx[IX_QUAT + 1] = 0.5 * (q[0] * w_C[0] + q[2] * w_C[2] - q[3] * w_C[1])
    dx[IX_QUAT + 2] = 0.5 * (q[0] * w_C[1] + q[3] * w_C[0] - q[1] * w_C[2])
    dx[IX_QUAT + 3] = 0.5 * (q[0] * w_C[2] + q[1] * w_C[1] - q[2] * w_C[0])
    dx[IX_OMEGA:IX_OMEGA + 3] = acc[3:6]


@njit(cache=True, error_model="numpy")
def rhs(t, x, u, cyl, par):
    """dx/dt = f(t, x, u) of the whole plant (autonomous: ``t`` is unused). ``x``: the state (``IX_*``),
    ``u``: the inputs (``U_*``: spool targets, shut-off targets); ``cyl``, ``par``: the module docstring."""
    dx = np.empty(N_STATE)
    evaluate(x, u, cyl, par, dx, np.empty((N_CYL, N_AUX)))
    return dx


@njit(cache=True, error_model="numpy")
def outputs(x, u, cyl, par):
    """Per-cylinder outputs (7, N_AUX) at (x, u): stroke, stroke rate, pneumatic/friction/end-stop
    forces, supply flow, joint-to-joint length (``A_*``)."""
    aux = np.empty((N_CYL, N_AUX))
    evaluate(x, u, cyl, par, np.empty(N_STATE), aux)
    return aux


@njit(cache=True, error_model="numpy")
def rk4_step(t, x, u, cyl, par, h):
    """x after one classic Runge-Kutta step of h with u held (= rhs at the four stages; the outputs of
    the stages, not needed, share one scratch array)."""
    aux = np.empty((N_CYL, N_AUX))
    k1, k2, k3, k4 = np.empty(N_STATE), np.empty(N_STATE), np.empty(N_STATE), np.empty(N_STATE)
    evaluate(x, u, cyl, par, k1, aux)
    evaluate(x + 0.5 * h * k1, u, cyl, par, k2, aux)
    evaluate(x + 0.5 * h * k2, u, cyl, par, k3, aux)
    evaluate(x + h * k3, u, cyl, par, k4, aux)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


# ---------------------------------------------------------------- one control tick
@njit(cache=True)
def delayed_target(hist, delay, u, i, k):
    """Spool target of cylinder i at substep k of this tick: the command ``delay[i]`` substeps ago.

    ``hist`` (dmax, 7) holds the targets of the last dmax substeps, oldest first.
    """
    dmax = hist.shape[0]
    j = dmax - delay[i] + k
    return hist[j, i] if j < dmax else u[i]


@njit(cache=True)
def shift_history(hist, u, n):
    """Append n substeps of the command u to the history (keeping its length)."""
    dmax = hist.shape[0]
    m = min(n, dmax)
    hist[:dmax - m] = hist[m:].copy()
    for j in range(dmax - m, dmax):
        hist[j] = u


@njit(cache=True, error_model="numpy")
def read_sensors(x, aux, tick, noise, stroke, p1, p2, flags):
    """Encoders (quantised relative to the homing reference) and pressure sensors (noise, range).

    ``noise`` (15): standard-normal draws times the sensors' sigma (p1 x 7, p2 x 7, supply);
    ``flags`` (15): p1 clipped (7), p2 clipped (7), supply low; ``tick``: (1,) TICK_DTYPE. Returns the
    supply reading.
    """
    sn = tick[0]
    lo, hi = sn["p_lo_pa"], sn["p_hi_pa"]
    for i in range(N_CYL):
        s = aux[i, A_STROKE]
        if sn["quantise"]:
            res = sn["resolution_m"]
            stroke[i] = sn["s_home_reading_m"][i] + np.round((s - sn["s_home_m"][i]) / res) * res
        else:
            stroke[i] = s
        a = x[IX_P1 + i] + noise[i]
        b = x[IX_P2 + i] + noise[N_CYL + i]
        flags[i] = a <= lo or a >= hi
        flags[N_CYL + i] = b <= lo or b >= hi
        p1[i] = min(max(a, lo), hi)
        p2[i] = min(max(b, lo), hi)
    ps = x[IX_PMAN] + noise[2 * N_CYL]
    flags[2 * N_CYL] = ps < sn["p_supply_low_pa"]
    return min(max(ps, lo), hi)


@njit(cache=True, error_model="numpy")
def physical(x):
    """The state is finite, with positive pressures and temperatures."""
    for j in range(N_STATE):
        if not math.isfinite(x[j]):
            return False
    for i in range(N_CYL):
        if x[IX_P1 + i] <= 0.0 or x[IX_P2 + i] <= 0.0 or x[IX_T1 + i] <= 0.0 or x[IX_T2 + i] <= 0.0 \
                or x[IX_PBR + i] <= 0.0:
            return False
    return True


RK4_OK, RK4_NON_PHYSICAL, RK4_BAD_COMMAND = 1, 0, -1


@njit(cache=True, error_model="numpy")
def plant_tick(x, x_next, u_cmd, sat, cyl, par, n, play, hist, target, iso_target, aux, noise, stroke, p1, p2,
               flags, tick):
    """One control tick: n RK4 substeps from ``x`` into ``x_next`` with the valve commands ``u_cmd`` (7)
    held and the shut-off targets ``iso_target`` (7); then the sensors.

    The valve electronics clip the command to [-1, 1] (``sat`` flags where they did) and pass it through
    the hysteresis (a backlash, output ``play``); delayed per cylinder by its tube (``hist``, the last
    substeps' outputs; ``tick``'s delay_steps), that is the spool's target. The quaternion is renormalised
    after each substep. On success ``play``, ``hist``, ``target`` (the last spool targets) and ``aux``
    (:func:`outputs` at the final state) are updated and the sensors read into ``stroke``, ``p1``, ``p2``,
    ``flags`` (:func:`read_sensors`, ``noise`` its draws). Returns (status, the supply reading): RK4_OK;
    RK4_BAD_COMMAND (a command not finite: nothing touched); RK4_NON_PHYSICAL as soon as the state is
    non-finite or a pressure or temperature non-positive (``x``, ``play``, ``hist``, ``target``, ``aux`` kept).
    """
    for i in range(N_CYL):
        if not math.isfinite(u_cmd[i]):
            return RK4_BAD_COMMAND, 0.0
    tk = tick[0]
    played = np.empty(N_CYL)
    for i in range(N_CYL):
        sat[i] = u_cmd[i] > 1.0 or u_cmd[i] < -1.0
        played[i] = backlash(min(max(u_cmd[i], -1.0), 1.0), play[i], tk["hysteresis_width"][i])
    u = np.empty(N_INPUT)
    u[U_ISO:] = iso_target
    xk = x.copy()
    for k in range(n):
        for i in range(N_CYL):
            u[U_SPOOL + i] = delayed_target(hist, tk["delay_steps"], played, i, k)
        xk = rk4_step(0.0, xk, u, cyl, par, tk["substep_s"])
        xk[IX_QUAT:IX_QUAT + 4] /= math.sqrt(np.sum(xk[IX_QUAT:IX_QUAT + 4] ** 2))
        if not physical(xk):
            return RK4_NON_PHYSICAL, 0.0
    x_next[:] = xk
    play[:] = played
    shift_history(hist, played, n)
    target[:] = u[U_SPOOL:U_SPOOL + N_CYL]
    aux[:, :] = outputs(xk, u, cyl, par)
    return RK4_OK, read_sensors(xk, aux, tick, noise, stroke, p1, p2, flags)
