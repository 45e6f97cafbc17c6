"""Generate the DA42 propeller's JSBSim C_THRUST / C_POWER tables by blade-element momentum theory.

The DA42 (Centurion 1.7) flies a three-blade MT-Propeller MTV-6 constant-speed propeller of 1.87 m
diameter (see ../README.md). No published thrust or power coefficients exist for it, and JSBSim ships
no three-blade light-twin propeller of this size, so the tables are computed here from a plain
blade-element momentum model (Glauert, with Prandtl tip and hub loss) of a generic composite blade:

* radius 0.935 m, hub at 15 % radius, 3 blades, chord tapering from 0.125 m to 0.075 m at the tip;
* constant geometric pitch along the blade (the blade angle quoted is the one at 75 % radius);
* a Clark-Y-like section: lift slope 0.9 * 2 pi, zero-lift angle -3 deg, cl_max 1.25 with a gentle
  post-stall plateau, profile drag 0.010 + 0.012 cl^2 (plus separation drag past the stall).

The governor works between 10 and 40 deg; the tables go on to 82 deg, the feathered blade angle.

Run ``python make_propeller.py > ../../../aircraft/DA42/Engines/DA42_MTV6_prop.xml`` (from this folder) to
regenerate; the numbers are deterministic. The flight-model tests check the outcome (climb rate and
cruise speed against the published figures), not these tables.
"""

from __future__ import annotations

import math

import numpy as np

R_M = 0.935
HUB = 0.15
BLADES = 3
N_STATIONS = 40


def chord_m(x):
    return 0.125 - 0.05 * (x - HUB) / (1.0 - HUB)


def section(alpha_rad):
    """Lift and drag coefficients of the blade section (smooth through the stall)."""
    a0 = -3.0 * math.pi / 180.0
    cl_lin = 0.9 * 2.0 * math.pi * (alpha_rad - a0)
    clmax = 1.25
    if cl_lin > clmax:
        # past the stall: a plateau falling towards flat-plate lift
        excess = alpha_rad - (a0 + clmax / (0.9 * 2.0 * math.pi))
        cl = max(clmax - 1.5 * excess, 1.1 * math.sin(2.0 * alpha_rad))
        cd = 0.010 + 0.012 * clmax**2 + 1.8 * math.sin(excess) ** 2
    elif cl_lin < -0.8:
        cl = -0.8
        excess = (-0.8 / (0.9 * 2.0 * math.pi) + a0) - alpha_rad
        cd = 0.010 + 0.012 * 0.64 + 1.8 * math.sin(excess) ** 2
    else:
        cl = cl_lin
        cd = 0.010 + 0.012 * cl * cl
    return cl, cd


def coefficients(beta75_deg, J):
    """(CT, CP) at blade angle beta75 and advance ratio J = V / (n D)."""
    n = 1.0  # rev/s (coefficients are independent of the scale)
    D = 2.0 * R_M
    V = J * n * D
    omega = 2.0 * math.pi * n
    x = np.linspace(HUB, 1.0, N_STATIONS + 1)
    xm = 0.5 * (x[1:] + x[:-1])
    dr = (x[1:] - x[:-1]) * R_M
    pitch_len = 2.0 * math.pi * 0.75 * R_M * math.tan(math.radians(beta75_deg))
    T = 0.0
    Q = 0.0
    for xi, dri in zip(xm, dr):
        r = xi * R_M
        beta = math.atan(pitch_len / (2.0 * math.pi * r))
        c = chord_m(xi)
        sigma = BLADES * c / (2.0 * math.pi * r)
        a, ap = 0.05, 0.01
        for _ in range(300):
            Va = V * (1.0 + a)
            Vt = omega * r * (1.0 - ap)
            phi = math.atan2(Va, Vt)
            alpha = beta - phi
            cl, cd = section(alpha)
            cn = cl * math.cos(phi) - cd * math.sin(phi)
            ct = cl * math.sin(phi) + cd * math.cos(phi)
            sphi = max(abs(math.sin(phi)), 1e-4)
            f_tip = BLADES / 2.0 * (1.0 - xi) / (xi * sphi)
            f_hub = BLADES / 2.0 * (xi - HUB) / (HUB * sphi)
            F = (2.0 / math.pi) * math.acos(math.exp(-f_tip)) * (2.0 / math.pi) * math.acos(math.exp(-f_hub))
            F = max(F, 1e-3)
            W2 = Va * Va + Vt * Vt
            dT_blade = 0.5 * W2 * c * cn * BLADES  # per unit rho, per unit span
            dQ_blade = 0.5 * W2 * c * ct * BLADES * r
            # momentum: dT = 4 pi r rho V^2 (1 + a) a F ;  dQ = 4 pi r^3 rho V omega (1 + a) a' F
            if V > 1e-9:
                a_new = dT_blade / (4.0 * math.pi * r * F * V * V * (1.0 + a))
                ap_new = dQ_blade / (4.0 * math.pi * r**3 * F * V * omega * (1.0 + a))
            else:
                a_new, ap_new = a, ap
            a_new = max(-0.45, min(a_new, 3.0))
            ap_new = max(-0.3, min(ap_new, 0.3))
            if abs(a_new - a) < 1e-7 and abs(ap_new - ap) < 1e-7:
                break
            a += 0.3 * (a_new - a)
            ap += 0.3 * (ap_new - ap)
        T += dT_blade * dri
        Q += dQ_blade * dri
    CT = T / (n * n * D**4)
    CP = 2.0 * math.pi * Q / (n**3 * D**5)
    return CT, CP


def main():
    # 10-40 deg is the governing range; 50-82 deg carry the blade to the feathered position (the MTV-6
    # feathers, at about 80-85 deg at 75 % radius for a feathering hub: JSBSim's FGPropeller moves a
    # feathered blade to <maxpitch>, so the table must reach it)
    pitches = [10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0, 60.0, 70.0, 82.0]
    Js = [0.05] + [round(0.1 * k, 2) for k in range(1, 31)]
    ct = np.zeros((len(Js), len(pitches)))
    cp = np.zeros_like(ct)
    for j, J in enumerate(Js):
        for k, b in enumerate(pitches):
            ct[j, k], cp[j, k] = coefficients(b, J)
    head = "          " + "".join(f"{p:10.1f}" for p in pitches)

    def table(name, arr):
        rows = [f"  <table name=\"{name}\" type=\"internal\">", "    <tableData>", head]
        rows.append("    0.00  " + "".join(f"{v:10.5f}" for v in arr[0]))
        for J, row in zip(Js, arr):
            rows.append(f"    {J:4.2f}  " + "".join(f"{v:10.5f}" for v in row))
        rows += ["    </tableData>", "  </table>"]
        return "\n".join(rows)

    print('<?xml version="1.0"?>')
    print("<!-- DA42 propeller: three-blade constant-speed, 1.87 m (MT-Propeller MTV-6 class).")
    print("     Generated by aircraft/DA42/tools/make_propeller.py (blade-element momentum); do not edit by hand. -->")
    print('<propeller name="DA42 MTV-6 class 3-blade constant speed">')
    print("  <ixx> 1.3 </ixx>")
    print('  <diameter unit="M"> 1.87 </diameter>')
    print("  <numblades> 3 </numblades>")
    print("  <gearratio> 1.0 </gearratio>")
    print(f"  <minpitch> {pitches[0]:.0f} </minpitch>")
    print(f"  <maxpitch> {pitches[-1]:.0f} </maxpitch>")
    print("  <minrpm> 1300 </minrpm>")
    print("  <maxrpm> 2300 </maxrpm>")
    print(table("C_THRUST", ct))
    print(table("C_POWER", cp))
    print("</propeller>")


if __name__ == "__main__":
    main()
