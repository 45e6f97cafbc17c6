"""The seven-cylinder plant: its model against the twist dynamics, RK4 against solve_ivp on the same model,
conservation, energy, end stops, supply, tube delay, sensors; the same code without the JIT."""

import copy
import os
import subprocess
import sys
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
    quat_to_R,
    reference_run,
    whole_tick_delays,
)
from motionbridge.platform.pneumatics import Effects

GEOM = servoflight()
PARAMS = PlantParams.from_config(load_config())


def plant(params=PARAMS, seed=0) -> Plant:
    return Plant(params, GEOM, seed)


def inputs(spool_target, iso_target=np.ones(7)) -> np.ndarray:
    """The model's input vector (K.U_*)."""
    return np.concatenate([np.asarray(spool_target, dtype=float), np.asarray(iso_target, dtype=float)])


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


# ---------------------------------------------------------------- the rigid body
def test_rigid_body_matches_the_twist_dynamics_model():
    """Massless pistons: the plant's accelerations satisfy dynamics.twist_dynamics (M a + bias = wrench + g)."""
    light = replace(PARAMS, outer=replace(PARAMS.outer, piston_mass_kg=1e-9),
                    middle=replace(PARAMS.middle, piston_mass_kg=1e-9))
    p = plant(light)
    rng = np.random.default_rng(3)
    x = random_state(p, rng)
    dk = K.rhs(0.0, x, inputs(np.zeros(7)), *p.model)
    aux = K.outputs(x, inputs(np.zeros(7)), *p.model)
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
    dx = K.rhs(0.0, p.state_vector(), inputs(np.zeros(7)), *p.model)
    assert np.abs(dx[K.IX_VEL:K.IX_VEL + 3]).max() < 1e-9 * G0_MPS2 * 1e3
    assert np.abs(dx[K.IX_OMEGA:K.IX_OMEGA + 3]).max() < 1e-9 * 1e3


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


def test_a_copied_plant_steps_on_its_own_state():
    """A deep copy steps as the original would, on its own arrays."""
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


def test_rk4_converges_at_fourth_order_on_the_model():
    """One tick from a moving state, the substep halved: the error against a fine substep falls ~16x (the
    idealised plant with the spools at their targets: no rate limit or stiction kink inside the tick)."""
    p = plant(PARAMS.ideal())
    x = random_state(p, np.random.default_rng(11))
    u = inputs(x[K.IX_SPOOL:K.IX_SPOOL + 7])
    cyl, par = p.model

    def run(n):
        y = x.copy()
        for _ in range(n):
            y = K.rk4_step(0.0, y, u, cyl, par, 1e-3 / n)
        return y

    fine = run(32)
    e = [np.abs(run(n)[K.IX_P1:K.IX_P2 + 7] - fine[K.IX_P1:K.IX_P2 + 7]).max() for n in (1, 2)]
    assert 10.0 < e[0] / e[1] < 22.0


def test_the_same_code_runs_without_the_jit():
    """NUMBA_DISABLE_JIT=1: the plant's kernels run as Python and give the compiled plant's numbers."""
    code = (
        "import numpy as np, json\n"
        "from motionbridge.config import load_config\n"
        "from motionbridge.platform.plant import Plant\n"
        "p = Plant.from_config(load_config(), seed=4)\n"
        "r = [p.step(np.full(7, 0.3), 1e-3) for _ in range(2)][-1]\n"
        "print(json.dumps([p.state_vector().tolist(), r.p1_pa.tolist()]))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600, check=True)
    import json
    x_py, p1_py = json.loads(out.stdout.strip().splitlines()[-1])
    p = plant(seed=4)
    r = [p.step(np.full(7, 0.3), 1e-3) for _ in range(2)][-1]
    np.testing.assert_allclose(x_py, p.state_vector(), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(p1_py, r.p1_pa, rtol=1e-9)
