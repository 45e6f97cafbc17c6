"""The supply shut-off of each valve (a 3/2 solenoid valve in its supply branch): switching time, the
vent of the branch against its closed form, kernel against solve_ivp, a stuck-open valve made passive."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from motionbridge.config import load_config
from motionbridge.platform import _plant_kernel as K
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.plant import Plant, PlantParams, excitation_commands, reference_run, whole_tick_delays
from motionbridge.platform.pneumatics import (
    CylinderParams,
    GasParams,
    IsolationValveParams,
    ValveParams,
    branch_rates,
    branch_vent_closed_form,
    cylinder_records,
    gas_record,
    isolation_openings,
)

GEOM = servoflight()
PARAMS = PlantParams.from_config(load_config())
GAS = GasParams()
SUB = PARAMS.substep_s


def _tight(params=PARAMS):
    """No valve or piston leakage: a centred spool draws nothing from its branch."""
    return replace(params, effects=replace(params.effects, valve_leakage=False, piston_leakage=False))


def _with_outer_isolation(params, **kw):
    return replace(params, outer=replace(params.outer, isolation=replace(params.outer.isolation, **kw)))


def test_poppet_shuts_the_supply_seat_before_it_opens_the_vent():
    y = np.linspace(0.0, 1.0, 101)
    sup, vent = np.array([isolation_openings(v) for v in y]).T
    assert np.all(np.minimum(sup, vent) == 0.0)  # never both: no flow from the manifold straight out
    assert sup[-1] == 1.0 and vent[0] == 1.0 and sup[50] == vent[50] == 0.0


def test_branch_model_vents_as_the_closed_form_blow_down():
    """The branch model (vent seat open, nothing drawn by the valve) integrated with solve_ivp against
    p0 exp(-t / tau) while the flow is choked."""
    iso = IsolationValveParams()
    cyl = cylinder_records([CylinderParams(0.063, 0.02, 0.5, ValveParams(5e-8, 5e-8), isolation=iso)])[0]
    g = gas_record(GAS)[0]
    p_start = 9.0e5
    rhs = lambda t, p: [branch_rates(cyl, g, 0.0, 0.0, p[0], 9.0e5, 0.0)[0]]  # noqa: E731
    p_choke = GAS.p_ambient_pa / iso.b_critical
    _, tau = branch_vent_closed_form(iso, GAS, p_start, 0.0)
    t_end = tau * math.log(p_start / p_choke) * 0.98
    t = np.linspace(0.0, t_end, 40)
    sol = solve_ivp(rhs, (0.0, t_end), [p_start], t_eval=t, rtol=1e-11, atol=1e-6)
    closed, _ = branch_vent_closed_form(iso, GAS, p_start, t)
    np.testing.assert_allclose(sol.y[0], closed, rtol=1e-8)
    # below the critical ratio the flow is subsonic: slower than the exponential
    sol2 = solve_ivp(rhs, (0.0, 3 * t_end), [p_start], rtol=1e-10, atol=1e-6)
    assert sol2.y[0, -1] > branch_vent_closed_form(iso, GAS, p_start, 3 * t_end)[0]
    assert sol2.y[0, -1] > GAS.p_ambient_pa


def test_plant_branch_vents_at_the_closed_form_rate():
    """The compiled plant: valve 0 centred (draws nothing), its shut-off commanded; once the vent seat
    is fully open, the branch pressure falls as exp(-t / tau) of the closed form while choked."""
    params = _with_outer_isolation(_tight(), branch_volume_m3=2.0e-3)  # tau = 100 ms >> the poppet's travel
    p = Plant(params, GEOM, seed=0)
    p.step(np.zeros(7), 1e-3)
    mask = np.zeros(7, dtype=bool)
    mask[0] = True
    p.set_isolation(mask)
    iso = params.outer.isolation
    ts, pb, y = [], [], []
    for _ in range(int(0.2 / SUB)):
        p.step(np.zeros(7), SUB)
        tr = p.truth()
        ts.append(tr.t_s)
        pb.append(tr.p_branch_pa[0])
        y.append(tr.isolation_position[0])
    ts, pb, y = np.array(ts), np.array(pb), np.array(y)
    _, tau = branch_vent_closed_form(iso, GAS, 1.0, 0.0)
    p_choke = GAS.p_ambient_pa / iso.b_critical
    ok = (y < 1e-6) & (pb > 1.05 * p_choke)
    assert ok.sum() > 100
    t1, p1 = ts[ok][0], pb[ok][0]
    np.testing.assert_allclose(pb[ok] / p1, np.exp(-(ts[ok] - t1) / tau), rtol=2e-6)
    # the other six branches stay at the manifold's pressure
    assert np.all(p.truth().p_branch_pa[1:] > 8.5e5)


def test_switching_time_dead_time_then_the_poppet():
    """Supply seat shut (y = 1/2) at dead time + 2.5 ms (rate-limited travel at 200 /s), the vent seat
    90 % open (y = 0.05) at dead time + 3 ms + tau ln(8): 10 to 20 ms from the command."""
    p = Plant(PARAMS, GEOM, seed=0)
    p.step(np.zeros(7), 1e-3)
    t0 = p.t_s
    mask = np.zeros(7, dtype=bool)
    mask[3] = True
    p.set_isolation(mask)
    assert p.isolation_commanded.tolist() == mask.tolist()
    ts, y = [], []
    for _ in range(int(0.04 / SUB)):
        p.step(np.zeros(7), SUB)
        ts.append(p.t_s - t0)
        y.append(p.truth().isolation_position[3])
    ts, y = np.array(ts), np.array(y)
    iso = PARAMS.outer.isolation
    t_half = ts[np.argmax(y <= 0.5)]
    t_vented = ts[np.argmax(y <= 0.05)]
    assert np.all(y[ts <= iso.dead_time_s] == 1.0)
    assert abs(t_half - (iso.dead_time_s + 0.5 / iso.rate_max_per_s)) <= 1.5 * SUB
    expect = iso.dead_time_s + 0.6 / iso.rate_max_per_s + iso.tau_s * math.log(0.4 / 0.05)
    assert abs(t_vented - expect) <= 1.5 * SUB
    assert 0.010 <= t_vented <= 0.020


def test_kernel_with_a_venting_branch_tracks_solve_ivp():
    """The plant's RK4 against solve_ivp on the same model at tight tolerance over 60 ms of excitation while
    valve 1's poppet travels and its branch vents (no dead time here, so that the reference holds the
    poppet's target from t = 0), the six others supplied: chamber and branch pressures, poppet position."""
    params = _with_outer_isolation(whole_tick_delays(PARAMS, 1e-3), dead_time_s=0.0)
    mask = np.zeros(7, dtype=bool)
    mask[1] = True
    u = excitation_commands(60, 1e-3, seed=4, amplitude=0.6)
    ref_plant = Plant(params, GEOM, seed=0)
    ref_plant.set_isolation(mask)
    assert ref_plant.isolation_target.tolist() == [1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    ref = reference_run(ref_plant, u, 1e-3, rtol=1e-9)
    p = Plant(params, GEOM, seed=0)
    p.set_isolation(mask)
    err_p = err_b = err_y = 0.0
    for k in range(len(u)):
        p.step(u[k], 1e-3)
        x = p.state_vector()
        err_p = max(err_p, np.abs(x[K.IX_P1:K.IX_P2 + 7] - ref[k, K.IX_P1:K.IX_P2 + 7]).max())
        err_b = max(err_b, np.abs(x[K.IX_PBR:K.IX_PBR + 7] - ref[k, K.IX_PBR:K.IX_PBR + 7]).max())
        err_y = max(err_y, np.abs(x[K.IX_ISO:K.IX_ISO + 7] - ref[k, K.IX_ISO:K.IX_ISO + 7]).max())
    assert ref[-1, K.IX_PBR + 1] < 1.5e5  # the branch vented (to near atmosphere) in the reference too
    assert ref[-1, K.IX_ISO + 1] < 1e-3
    assert err_p < 5.0 and err_b < 20.0  # Pa (measured 1.6 and 4.5)
    assert err_y < 1e-5


@pytest.mark.parametrize("branch", [True, False])
def test_a_stuck_open_valve_with_its_branch_vented_goes_passive(branch):
    """Valve 2 held fully open (+1): with its shut-off commanded, both chambers reach atmosphere (one
    through the vented P port, the other through the exhaust) and the cylinder's air force vanishes;
    without it chamber 2 stays at supply. ``branch`` False: the ideal shut-off."""
    params = PARAMS if branch else replace(PARAMS, effects=replace(PARAMS.effects, isolation_branch=False))
    u = np.zeros(7)
    u[2] = 1.0

    def run(isolate: bool):
        p = Plant(params, GEOM, seed=0)
        p.reset(np.array([0.0, 0.0, GEOM.neutral_pose[2] + 0.25, 0.0, 0.0, 0.0]))
        if isolate:
            mask = np.zeros(7, dtype=bool)
            mask[2] = True
            p.set_isolation(mask)
        for _ in range(1500):
            p.step(u, 1e-3)
        return p.truth()

    vented, supplied = run(True), run(False)
    p0 = GAS.p_ambient_pa
    assert vented.p2_pa[2] - p0 < 0.2e5 and vented.p1_pa[2] - p0 < 0.2e5
    assert abs(vented.force_pneumatic_n[2]) < 100.0  # N: friction is what is left
    assert supplied.p2_pa[2] > p0 + 6.0e5
    assert vented.p_branch_pa[2] < p0 + 0.2e5 if branch else True
    assert np.all(vented.p_branch_pa[[0, 1, 3, 4, 5, 6]] > p0 + 7.0e5) if branch else True


def test_isolation_mask_is_checked_and_reset_clears_it():
    p = Plant(PARAMS, GEOM, seed=0)
    with pytest.raises(ValueError, match="isolation mask"):
        p.set_isolation(np.zeros(6, dtype=bool))
    p.set_isolation(np.ones(7, dtype=bool))
    p.reset()
    assert not p.isolation_commanded.any() and np.all(p.isolation_target == 1.0)
    with pytest.raises(ValueError, match="branch_volume_m3"):
        IsolationValveParams(branch_volume_m3=0.0)
