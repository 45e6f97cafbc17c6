"""The seven-cylinder plant: kernel vs numpy reference, vs solve_ivp, conservation, energy, sensors."""

import copy
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.config import ConfigError, load_config
from motionbridge.conventions import G0_MPS2
from motionbridge.platform import _plant_kernel as K
from motionbridge.platform.dynamics import twist_dynamics
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.plant import (
    Plant,
    PlantParams,
    excitation_commands,
    leg_kinematics,
    platform_rhs_reference,
    quat_to_R,
    reference_run,
    whole_tick_delays,
)
from motionbridge.platform.pneumatics import Effects

GEOM = servoflight()
PARAMS = PlantParams.from_config(load_config())


def plant(params=PARAMS, seed=0) -> Plant:
    return Plant(params, GEOM, seed)


def random_state(p: Plant, rng) -> np.ndarray:
    x = p.state_vector()
    x[K.IX_VEL:K.IX_VEL + 3] = rng.normal(0, 0.2, 3)
    x[K.IX_OMEGA:K.IX_OMEGA + 3] = rng.normal(0, 0.3, 3)
    x[K.IX_POS:K.IX_POS + 3] += rng.normal(0, 0.05, 3)
    q = x[K.IX_QUAT:K.IX_QUAT + 4] + rng.normal(0, 0.05, 4)
    x[K.IX_QUAT:K.IX_QUAT + 4] = q / np.linalg.norm(q)
    for ix in (K.IX_P1, K.IX_P2):
        x[ix:ix + 7] = rng.uniform(1.2e5, 9.5e5, 7)
    for ix in (K.IX_T1, K.IX_T2):
        x[ix:ix + 7] = rng.uniform(250, 330, 7)
    x[K.IX_SPOOL:K.IX_SPOOL + 7] = rng.uniform(-1, 1, 7)
    x[K.IX_Z:K.IX_Z + 7] = rng.uniform(-3e-4, 3e-4, 7)
    x[K.IX_PMAN] = rng.uniform(6e5, 9e5)
    x[K.IX_PBR:K.IX_PBR + 7] = rng.uniform(1.05e5, 9.5e5, 7)
    x[K.IX_ISO:K.IX_ISO + 7] = rng.uniform(0.0, 1.0, 7)
    return x


# ---------------------------------------------------------------- compiled kernel == readable reference
@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.booleans())
def test_kernel_rhs_matches_numpy_reference(seed, ideal):
    p = plant(PARAMS.ideal() if ideal else PARAMS)
    rng = np.random.default_rng(seed)
    x = random_state(p, rng)
    tg = rng.uniform(-1.2, 1.2, 7)
    iso = rng.integers(0, 2, 7).astype(float)  # shut-off targets: some supplied, some vented
    pk = p.packed
    dk, _ = K.rhs_eval(x, tg, pk.P, pk.G, pk.base_B_m, pk.top_C_m, iso)
    dr = platform_rhs_reference(0.0, x, tg, p.reference_model(), iso)
    np.testing.assert_allclose(dk, dr, rtol=1e-9, atol=1e-9 * np.abs(dr).max() * 1e-3)


def test_rigid_body_matches_the_twist_dynamics_model():
    """Massless pistons: the plant's accelerations satisfy dynamics.twist_dynamics (M a + bias = wrench + g)."""
    light = replace(PARAMS, outer=replace(PARAMS.outer, piston_mass_kg=1e-9),
                    middle=replace(PARAMS.middle, piston_mass_kg=1e-9))
    p = plant(light)
    rng = np.random.default_rng(3)
    x = random_state(p, rng)
    pk = p.packed
    dk, aux = K.rhs_eval(x, np.zeros(7), pk.P, pk.G, pk.base_B_m, pk.top_C_m, np.ones(7))
    R = quat_to_R(x[K.IX_QUAT:K.IX_QUAT + 4])
    from motionbridge.conventions import euler_from_R
    pose = np.concatenate([x[K.IX_POS:K.IX_POS + 3], euler_from_R(R)])
    w_B = R @ x[K.IX_OMEGA:K.IX_OMEGA + 3]
    td = twist_dynamics(GEOM, pose, w_B)
    lk = leg_kinematics(GEOM, x[K.IX_POS:K.IX_POS + 3], x[K.IX_VEL:K.IX_VEL + 3], R, x[K.IX_OMEGA:K.IX_OMEGA + 3])
    f = aux[:, K.A_FPNEU] - aux[:, K.A_FFRIC] + aux[:, K.A_FSTOP]
    r = lk.joint_B_m - x[K.IX_POS:K.IX_POS + 3]
    wrench = np.concatenate([(lk.n_B * f[:, None]).sum(0), np.cross(r, lk.n_B * f[:, None]).sum(0)])
    a = np.concatenate([dk[K.IX_VEL:K.IX_VEL + 3], R @ dk[K.IX_OMEGA:K.IX_OMEGA + 3]])
    np.testing.assert_allclose(td.M @ a + td.bias, wrench + td.gravity, rtol=1e-6, atol=1e-6 * np.abs(wrench).max())


# ---------------------------------------------------------------- against solve_ivp
def test_plant_tracks_solve_ivp_at_the_chosen_substep():
    params = whole_tick_delays(PARAMS, 1e-3)
    p_ref = plant(params)
    u = excitation_commands(150, 1e-3, seed=1, amplitude=0.6)
    ref = reference_run(p_ref, u, 1e-3, rtol=1e-9)
    p = plant(params)
    assert p.substep_s == PARAMS.substep_s
    err_p = err_x = 0.0
    for k in range(len(u)):
        p.step(u[k], 1e-3)
        x = p.state_vector()
        err_p = max(err_p, np.abs(x[K.IX_P1:K.IX_P2 + 7] - ref[k, K.IX_P1:K.IX_P2 + 7]).max())
        err_x = max(err_x, np.abs(x[K.IX_POS:K.IX_POS + 3] - ref[k, K.IX_POS:K.IX_POS + 3]).max())
    moved = np.abs(ref[:, K.IX_P2:K.IX_P2 + 7] - ref[0, K.IX_P2:K.IX_P2 + 7]).max()
    assert moved > 5e4  # the excitation swung the pressures by more than half a bar
    assert err_p < 5.0  # Pa
    assert err_x < 1e-6  # m


# ---------------------------------------------------------------- conservation and energy
def test_mass_conservation_per_chamber():
    p = plant()
    for u in excitation_commands(400, 1e-3, seed=2, amplitude=0.6):
        p.step(u, 1e-3)
    tr = p.truth()
    m0 = p._m0  # p V / (R T) of each chamber at reset
    assert np.all(np.abs(tr.chamber_mass_kg - tr.mass_in_kg) < 1e-8 * m0)
    assert np.abs(tr.mass_in_kg - p._m0).max() > 1e-3  # air flowed


def test_passive_platform_settles_without_gaining_energy():
    """Valves closed (no valve leakage), adiabatic: from a push, the energy only falls and it settles."""
    fx = Effects(valve_leakage=False, heat_exchange=False)
    p = plant(replace(PARAMS, effects=fx))
    f = p.static_forces_n(GEOM.neutral_pose)
    p.reset(velocity_B_mps=[0.0, 0.0, -0.15], omega_C_radps=[0.1, 0.0, 0.0])  # a heave kick up, a roll rate
    e = [p.energy().total_j]
    for _ in range(3000):
        p.step(np.zeros(7), 1e-3)
        e.append(p.energy().total_j)
    e = np.array(e)
    kick = 0.5 * GEOM.mass_kg * 0.15**2
    assert np.max(np.diff(e)) < 1e-6 * kick  # never gains energy (numerical noise only)
    assert e[0] - e[-1] > 0.5 * kick  # friction took most of it
    tr = p.truth()
    assert np.abs(tr.stroke_d1_mps).max() < 2e-3  # settled
    assert np.abs(tr.pose[:3] - GEOM.neutral_pose[:3]).max() < 0.05
    assert f.shape == (7,)


def test_energy_balance_with_flows_and_heat():
    """With everything on and the valves working: E - (enthalpy in) + (heat out) never grows."""
    p = plant()
    b = [p.energy().balance_j]
    for u in excitation_commands(400, 1e-3, seed=4, amplitude=0.5):
        p.step(u, 1e-3)
        b.append(p.energy().balance_j)
    assert np.max(np.diff(b)) < 1e-3  # J per tick (numerical noise on a ~1e5 J total)
    assert abs(p.energy().enthalpy_in_j) > 100.0


# ---------------------------------------------------------------- holding, end stops, supply
def test_closed_valves_hold_the_platform_without_leakage():
    fx = Effects(valve_leakage=False, piston_leakage=False)
    p = plant(replace(PARAMS, effects=fx))
    for _ in range(1000):
        p.step(np.zeros(7), 1e-3)
    tr = p.truth()
    assert np.abs(tr.pose - GEOM.neutral_pose).max() < 1e-4


def test_end_stops_stop_the_platform():
    p = plant()
    s_max = np.zeros(7)
    for _ in range(3000):
        p.step(np.array([1.0] * 6 + [1.0]), 1e-3)
        s_max = np.maximum(s_max, p.truth().stroke_m)
    assert np.any(s_max > GEOM.stroke_m)  # it reached the ends
    assert np.all(s_max < GEOM.stroke_m + 0.01)
    assert np.abs(p.truth().stroke_d1_mps).max() < 0.01


def test_reservoir_sags_under_heavy_flow_only_when_enabled():
    u = np.array([1, -1, 1, -1, 1, -1, 0.0])
    def run(params):
        p = plant(params)
        for k in range(600):
            p.step(u if (k // 150) % 2 == 0 else -u, 1e-3)
        return p.truth()
    sag = run(PARAMS)
    stiff = run(replace(PARAMS, effects=replace(PARAMS.effects, reservoir_sag=False, supply_line_drop=False)))
    p_set = PARAMS.gas.p_ambient_pa + PARAMS.supply.p_supply_gauge_pa
    assert sag.p_reservoir_pa < p_set - 1e3
    assert sag.p_supply_pa < sag.p_reservoir_pa  # the supply line drops pressure under flow
    assert stiff.p_reservoir_pa == p_set and stiff.p_supply_pa == p_set


def test_tube_delay_postpones_the_spool_target():
    p = plant()
    d = p.tube_delay_s
    assert np.all(d > 2e-3) and np.all(d < 6e-3)
    seen = []
    for _ in range(8):
        p.step(np.full(7, 0.5), 1e-3)
        seen.append(p.truth().spool_target.copy())
    seen = np.array(seen)
    for i in range(7):
        first = int(np.argmax(seen[:, i] > 0))  # the tick during which the delayed command arrives
        assert first == int(np.floor(d[i] / 1e-3 + 1e-9))
    assert np.all(plant(PARAMS.ideal()).tube_delay_s == 0.0)


# ---------------------------------------------------------------- sensors
def test_sensors_quantise_add_noise_and_repeat():
    a, b, c = plant(seed=7), plant(seed=7), plant(seed=8)
    ra = [a.step(np.zeros(7), 1e-3) for _ in range(400)]
    rb = [b.step(np.zeros(7), 1e-3) for _ in range(400)]
    rc = c.step(np.zeros(7), 1e-3)
    assert all(np.array_equal(x.p1_pa, y.p1_pa) and np.array_equal(x.stroke_m, y.stroke_m) for x, y in zip(ra, rb))
    assert not np.array_equal(ra[0].p1_pa, rc.p1_pa)
    res = PARAMS.sensors.encoder_resolution_m
    tr = a.truth()
    r = ra[-1]
    assert np.all(np.abs(r.stroke_m - tr.stroke_m) <= res + 1e-12)
    counts = (r.stroke_m - a._s_home_reading) / res
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    noise = np.array([x.p2_pa for x in ra[-200:]]) - tr.p2_pa  # platform at rest: pressures ~constant
    assert 350.0 < noise.std() < 650.0


def test_pressure_readings_clip_at_the_sensor_range():
    p = plant()
    p.reset(p1_pa=np.full(7, 1.5e6), p2_pa=np.full(7, 1.5e6))
    r = p.step(np.zeros(7), 1e-3)
    hi = PARAMS.gas.p_ambient_pa + PARAMS.sensors.pressure_range_gauge_pa[1]
    assert np.all(r.p1_pa == hi) and np.all(r.p1_clipped)


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize("u", [np.full(7, np.nan), np.zeros(6), np.full(7, np.inf)])
def test_step_rejects_bad_commands(u):
    with pytest.raises(ValueError, match="u_cmd"):
        plant().step(u, 1e-3)


def test_step_flags_saturated_commands_and_rejects_bad_dt():
    p = plant()
    r = p.step(np.array([2.0, 0, 0, 0, 0, 0, -3.0]), 1e-3)
    assert r.command_saturated.tolist() == [True, False, False, False, False, False, True]
    with pytest.raises(ValueError, match="dt_s"):
        p.step(np.zeros(7), 1.1e-4)


def test_config_errors_name_the_field(tmp_path):
    f = tmp_path / "run.toml"
    f.write_text("[plant.outer.valve]\ntau_s = -1.0\n")
    with pytest.raises(ConfigError, match="plant.outer.valve"):
        PlantParams.from_config(load_config(f))
    f.write_text("[plant.effects]\nstiction = 3\n")
    with pytest.raises(ConfigError, match="plant.effects.stiction"):
        PlantParams.from_config(load_config(f))


def test_ideal_turns_every_effect_off_and_reset_is_at_rest_in_equilibrium():
    ideal = PARAMS.ideal()
    assert not any(getattr(ideal.effects, f) for f in ideal.effects.__dataclass_fields__)
    assert all(getattr(PARAMS.effects, f) for f in PARAMS.effects.__dataclass_fields__)
    p = plant(ideal)
    pk = p.packed
    dx, _ = K.rhs_eval(p.state_vector(), np.zeros(7), pk.P, pk.G, pk.base_B_m, pk.top_C_m, np.ones(7))
    assert np.abs(dx[K.IX_VEL:K.IX_VEL + 3]).max() < 1e-9 * G0_MPS2 * 1e3
    assert np.abs(dx[K.IX_OMEGA:K.IX_OMEGA + 3]).max() < 1e-9 * 1e3


def _reference_step(p: Plant, u, tick_s: float, noise15: np.ndarray):
    """Plant.step as it was before the double buffers and the fused kernel: copies of the state, rk4_tick,
    then read_sensors with one standard_normal(15) * sigma: (state after, aux, readings' arrays)."""
    n = int(round(tick_s / p.substep_s))
    x, play, hist, tgt = p._x.copy(), p._u_play.copy(), p._u_hist.copy(), p._target_now.copy()
    sat = np.empty(7, dtype=bool)
    aux = np.empty((7, K.N_AUX))
    pk = p.packed
    ok = K.rk4_tick(x, np.asarray(u, dtype=float), play, p._hyst_width, sat, hist, p._delay_steps, n, p.substep_s,
                    pk.P, pk.G, pk.base_B_m, pk.top_C_m, tgt, aux, p.isolation_target)
    assert ok == K.RK4_OK
    sn = p.params.sensors
    s, p1, p2, fl = np.empty(7), np.empty(7), np.empty(7), np.empty(15, dtype=bool)
    ps = K.read_sensors(x, aux, p._s_home, p._s_home_reading, sn.encoder_resolution_m, sn.quantise,
                        noise15 * p._sigma_p, p._p_lo, p._p_hi, p._p_low, s, p1, p2, fl)
    return x, aux, play, hist, tgt, (s, p1, p2, ps, fl, sat)


def test_step_is_bit_identical_to_copies_rk4_tick_and_read_sensors():
    """The double-buffered, fused step (K.plant_tick, noise drawn in blocks) = the plain sequence, bit for
    bit, over more reads than a noise block, with an isolation switching and a reset in between."""
    p = plant(seed=3)
    rng = np.random.default_rng(3)  # the plant's draws, one standard_normal(15) per read
    rng.standard_normal(15)  # the read of reset()
    u_t = excitation_commands(300, 1e-3, seed=1, amplitude=0.6)
    kept = []
    for k in range(300):
        if k == 120:
            p.set_isolation([False, False, True, False, False, False, False])
        if k == 200:
            p.reset()
            rng = np.random.default_rng(3)
            rng.standard_normal(15)
        if p._iso_pending:  # (what step does first)
            p._iso_update()
        x, aux, play, hist, tgt, (s, p1, p2, ps, fl, sat) = _reference_step(p, u_t[k], 1e-3, rng.standard_normal(15))
        r = p.step(u_t[k], 1e-3)
        kept.append((r, s.copy()))
        for a, b in ((p._x, x), (p._aux_now, aux), (p._u_play, play), (p._u_hist, hist), (p._target_now, tgt),
                     (r.stroke_m, s), (r.p1_pa, p1), (r.p2_pa, p2), (r.p1_clipped, fl[:7]), (r.p2_clipped, fl[7:14]),
                     (r.command_saturated, sat)):
            assert a.tobytes() == b.tobytes()
        assert r.p_supply_pa == ps and r.supply_low == bool(fl[14])
    # every reading owns its arrays: none changed by the later steps
    assert all(r.stroke_m.tobytes() == s.tobytes() for r, s in kept)
    assert len({id(r.stroke_m) for r, _ in kept}) == len(kept)


def test_failed_step_keeps_the_state_and_the_noise():
    p = plant()
    for _ in range(3):
        p.step(np.full(7, 0.2), 1e-3)
    x0, aux0 = p.state_vector(), p._aux_now.copy()
    with pytest.raises(ValueError, match="finite"):
        p.step(np.array([0.0, np.nan, 0, 0, 0, 0, 0]), 1e-3)
    p._x[K.IX_P1] = -1.0  # non-physical: the kernel fails part-way through the tick
    x_bad = p.state_vector()
    with pytest.raises(FloatingPointError, match="last state kept"):
        p.step(np.zeros(7), 1e-3)
    assert p.state_vector().tobytes() == x_bad.tobytes() and p._aux_now.tobytes() == aux0.tobytes()
    # the noise: a fresh plant taken through the same good steps reads the same next values
    q = plant()
    for _ in range(3):
        q.step(np.full(7, 0.2), 1e-3)
    p._x[:] = x0
    a, b = p.step(np.zeros(7), 1e-3), q.step(np.zeros(7), 1e-3)
    assert a.p1_pa.tobytes() == b.p1_pa.tobytes() and a.stroke_m.tobytes() == b.stroke_m.tobytes()


def test_the_carried_first_stage_is_the_evaluation_it_replaces():
    """rk4_tick_into carries the final RHS of a tick to the next tick's first stage only while the state
    and the shut-off targets are bit for bit those it was computed at: a state written between ticks, a
    changed target or fresh scratch evaluate again, and every step equals a fresh rk4_tick to the bit."""
    p = plant(seed=5)
    u = np.array([0.3, -0.2, 0.1, 0.0, -0.3, 0.2, 0.05])
    o = K.N_RK_SCRATCH
    c_dx, flag = slice(o, o + K.N_STATE), o + 2 * K.N_STATE + 7
    iso_seen = set()
    for k in range(24):  # (the shut-off's dead time is 10 ms: its target changes at about k = 15)
        if k == 3:
            p._x[K.IX_VEL + 2] += 1e-4  # written between ticks: no carry
        if k == 5:
            p.set_isolation([False, True, False, False, False, False, False])
        if p._iso_pending:
            p._iso_update()
        iso_seen.add(float(p._iso_target[1]))
        x_ref, aux_ref, *_ = _reference_step(p, u, 1e-3, np.zeros(15))
        p.step(u, 1e-3)
        assert p._rk_scratch[flag] == 1.0  # a carry left for the next tick
        assert p.state_vector().tobytes() == x_ref.tobytes() and p._aux_now.tobytes() == aux_ref.tobytes(), k
    assert iso_seen == {0.0, 1.0}  # the target did change within the run
    # the carry is really taken: poisoned, it changes the next step ...
    x_ref, *_ = _reference_step(p, u, 1e-3, np.zeros(15))
    q = copy.deepcopy(p)
    p._rk_scratch[c_dx] += 1.0
    p.step(u, 1e-3)
    assert p.state_vector().tobytes() != x_ref.tobytes()
    # ... and a changed state or shut-off target drops it (poisoned, it changes nothing)
    for change in ("state", "iso"):
        r = copy.deepcopy(q)
        r.step(u, 1e-3)  # (a copy installs a new block: one step to leave a carry again)
        r._rk_scratch[c_dx] += 1.0
        if change == "state":
            r._x[K.IX_VEL] += 1e-6
        else:
            r._iso_target[3] = 0.5
        x_ref, *_ = _reference_step(r, u, 1e-3, np.zeros(15))
        r.step(u, 1e-3)
        assert r.state_vector().tobytes() == x_ref.tobytes(), change


def test_the_rk4_kernel_refuses_a_short_scratch_or_a_wrong_state():
    p = plant()
    x = p.state_vector()
    args = (np.zeros(7), p._u_play.copy(), p._hyst_width, np.empty(7, dtype=bool), p._u_hist.copy(),
            p._delay_steps, 4, p.substep_s, p.packed.P, p.packed.G, p.packed.base_B_m, p.packed.top_C_m,
            p._target_now.copy(), np.empty((7, K.N_AUX)), np.ones(7))
    assert K.rk4_tick_into(x, *args, np.zeros(K.N_RK_SCRATCH_ALL - 1)) == K.RK4_BAD_SCRATCH
    assert K.rk4_tick_into(np.append(x, 0.0), *args, np.zeros(K.N_RK_SCRATCH_ALL + 64)) == K.RK4_BAD_SCRATCH
    assert x.tobytes() == p.state_vector().tobytes()
    assert K.rk4_tick_into(x, *args, np.zeros(K.N_RK_SCRATCH_ALL)) == K.RK4_OK


def test_a_copied_plant_keeps_its_state_consistent():
    """The state arrays are views of the plant's double buffers: a deep copy steps on its own buffers,
    and its state, truth and readings follow its steps."""
    p = plant(seed=3)
    p.step(np.full(7, 0.1), 1e-3)
    q = copy.deepcopy(p)
    u = np.array([0.2, -0.1, 0.3, 0.0, -0.2, 0.1, 0.05])
    for _ in range(6):
        a, b = p.step(u, 1e-3), q.step(u, 1e-3)
        assert np.array_equal(a.stroke_m, b.stroke_m) and np.array_equal(a.p1_pa, b.p1_pa)
        assert np.array_equal(p.state_vector(), q.state_vector())
        assert np.array_equal(p.truth().stroke_m, q.truth().stroke_m)
    assert not np.shares_memory(p.state_vector(), q.state_vector())
    # each steps in its own block from now on, without installing it again every step
    bp, bq = p._block, q._block
    for _ in range(3):
        p.step(u, 1e-3), q.step(u, 1e-3)
    assert p._block is bp and q._block is bq and bp is not bq and not np.shares_memory(bp, bq)
