"""Supply isolation over CAN: the VC_Isolate / VC_IsoReset / SN_Iso signals (round trips against cantools),
the node latching an isolation and driving the plant's shut-off, its descent without the isolated
cylinder, and the supervisor's request / confirmation / hand-over / reset."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.config import load_config
from motionbridge.io.bridge_port import BridgeCanPort, BridgePortParams
from motionbridge.io.buses import open_bus
from motionbridge.io.messages import (
    Codec,
    FrameChecker,
    NodeState,
    Sensors,
    SupervisorCode,
    ValveCommand,
    ValveMode,
    isolation_bits,
    isolation_mask,
    load_database,
)
from motionbridge.io.plant_node import LocalDescent, NodeParams, PlantNode
from motionbridge.platform.kinematics import landed_strokes_m
from motionbridge.platform.geometry import servoflight
from motionbridge.platform.plant import Plant
from motionbridge.supervisor import State, Supervisor

CODEC = Codec()
DB = load_database()
TICK = 1e-3
_channels = itertools.count()
GEOM = servoflight()


# ---------------------------------------------------------------- the frames
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 127), st.booleans(), st.sampled_from(list(ValveMode)), st.integers(0, 255))
def test_isolation_mask_round_trips_through_the_valve_command(mask, reset, mode, counter):
    u = np.linspace(-1.0, 1.0, 7)
    fid, data = CODEC.encode_valve_command(u, mode, counter, mask, reset)
    ref_fid, ref = CODEC.encode(ValveCommand(u, mode, isolation_bits(mask), reset), counter)
    assert (fid, bytes(data)) == (ref_fid, ref)  # compiled == reference
    sig = DB.decode_message(fid, bytes(data))  # cantools reads the same signals
    assert sig["VC_Isolate"] == mask and sig["VC_IsoReset"] == int(reset)
    m = CODEC.decode(fid, bytes(data))
    assert isolation_mask(m.isolate) == mask and m.iso_reset == reset and m.mode == mode
    acc = FrameChecker(CODEC, ("ValveCommand",)).check(fid, data, 0.0)  # the receive path (compiled)
    assert isolation_mask(acc.message.isolate) == mask and acc.message.iso_reset == reset


def test_isolation_signals_fit_without_growing_the_frames():
    vc, sn = CODEC.message_set["ValveCommand"], CODEC.message_set["Sensors"]
    assert (vc.length, sn.length) == (20, 64)
    assert (vc.spec("VC_Isolate").start_bit, vc.spec("VC_Isolate").length_bits) == (24, 7)
    assert [sn.spec(f"SN_Iso{i}").start_bit for i in range(7)] == list(range(472, 479))
    with pytest.raises(ValueError):
        CODEC.encode_valve_command(np.zeros(7), ValveMode.ENABLE, 0, 128)
    with pytest.raises(ValueError):
        isolation_mask(np.zeros(6, dtype=bool))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.booleans(), min_size=7, max_size=7), st.integers(0, 255))
def test_isolated_bits_round_trip_through_the_sensors_frame(iso, counter):
    rng = np.random.default_rng(counter)
    b7 = np.zeros(7, dtype=bool)
    args = (rng.uniform(0, 1.1, 7), rng.uniform(1e5, 9e5, 7), rng.uniform(1e5, 9e5, 7), 9e5, b7, b7, b7, b7, 3,
            NodeState.TIMEOUT, False, 1234)
    fid, data = CODEC.encode_sensors_si(*args, counter, isolated=np.array(iso))
    ref_fid, ref = CODEC.encode(CODEC.sensors_from_si(*args, isolated=np.array(iso)), counter)
    assert (fid, bytes(data)) == (ref_fid, ref)
    sig = DB.decode_message(fid, bytes(data))
    assert [sig[f"SN_Iso{i}"] for i in range(7)] == [int(b) for b in iso]
    assert CODEC.decode(fid, bytes(data)).isolated.tolist() == iso
    acc = FrameChecker(CODEC, ("Sensors",)).check(fid, data, 0.0)
    assert acc.message.isolated.tolist() == iso
    assert Sensors(*CODEC.sensors_from_si(*args).__dict__.values()).isolated.tolist() == [False] * 7


# ---------------------------------------------------------------- the node
class Link:
    def __init__(self, plant):
        name = f"test-isolation-{next(_channels)}"
        self.node_bus, self.bridge_bus = open_bus("virtual", name), open_bus("virtual", name)
        self.node = PlantNode(plant, self.node_bus, NodeParams())
        self.port = BridgeCanPort(self.bridge_bus, BridgePortParams())
        self.k = 0

    def step(self, isolate=0, iso_reset=False, send=True, enable=True):
        if send:
            self.port.send_commands(np.zeros(7), enable, self.k * TICK, SupervisorCode.ENGAGED, isolate=isolate,
                                    iso_reset=iso_reset)
        nt = self.node.tick()
        ss = self.port.receive(self.k * TICK)
        self.k += 1
        return nt, ss

    def close(self):
        self.node_bus.shutdown()
        self.bridge_bus.shutdown()


@pytest.fixture
def link():
    lk = Link(Plant.from_config(load_config(), seed=5))
    yield lk
    lk.close()


def test_node_latches_isolation_from_the_first_frame_and_reports_it(link):
    for _ in range(5):
        link.step()
    assert not link.node.isolated.any()
    assert link.node.state == NodeState.ACTIVE
    link.step(isolate=0b0000100, enable=False)  # one SAFE-mode frame carrying it is enough
    assert link.node.isolated.tolist() == [False, False, True, False, False, False, False]
    assert link.node.plant.isolation_commanded.tolist() == link.node.isolated.tolist()
    # latched while ACTIVE: the bridge's control ends at once, the node's own descent without cylinder 2
    assert link.node.state == NodeState.TIMEOUT and link.node.descent.active
    assert link.node.descent.exclude.tolist() == link.node.isolated.tolist()
    _, ss = link.step()  # later frames without the bit do not clear it
    assert ss.sensors.isolated.tolist() == [False, False, True, False, False, False, False]
    for _ in range(30):
        _, ss = link.step()
    assert ss.sensors.isolated[2] and link.node.isolated[2]
    assert link.node.plant.truth().isolation_position[2] < 0.05  # the shut-off switched (~15 ms)
    for _ in range(5):
        link.step()  # enable frames: the node never becomes ACTIVE again with a valve isolated
    assert link.node.state == NodeState.TIMEOUT
    link.step(isolate=0b1000000)
    assert link.node.isolated.tolist() == [False, False, True, False, False, False, True]
    nt, _ = link.step()  # two passive legs: no descent can be planned, every valve centred
    assert not link.node.descent.active and not np.any(nt.u_applied)


def test_isolation_clears_only_on_reset_at_rest(link):
    for _ in range(20):
        link.step()
    link.step(isolate=0b10)
    # the node's own descent (at once, latched while ACTIVE) lands it: at rest after the stroke-rate window
    landed = lambda: link.node.descent.done(link.node.t_s) and link.node.at_rest()  # noqa: E731
    for _ in range(40000):
        link.step()
        if landed():
            break
    assert landed()
    link.node.plant.reset(velocity_B_mps=np.array([0.0, 0.0, -0.2]))  # a kick: moving again
    link.node._stroke_hist.clear()
    for _ in range(12):
        link.step()
    assert not link.node.at_rest()
    link.step(iso_reset=True)
    assert link.node.isolated[1]  # refused while moving
    assert "refused" in link.node.isolation_log[-1][1]
    for _ in range(40000):  # the node's descent holds its landed strokes: the kick dies out
        link.step()
        if link.node.at_rest():
            break
    assert link.node.at_rest()
    link.step(iso_reset=True)
    assert not link.node.isolated.any() and not link.node.plant.isolation_commanded.any()
    _, ss = link.step()
    assert not ss.sensors.isolated.any()


def test_estop_release_clears_the_isolation_at_rest(link):
    for _ in range(400):
        link.step()
    link.step(isolate=0b1)
    link.port.assert_estop()
    for _ in range(20):
        link.step()
    assert link.node.state == NodeState.ESTOP and link.node.isolated[0]
    link.port.release_estop()
    link.step(send=False)
    assert link.node.state == NodeState.SAFE and not link.node.isolated.any()


# ---------------------------------------------------------------- the node's descent without a cylinder
def test_local_descent_without_an_outer_cylinder_couples_the_six_legs():
    plant = Plant.from_config(load_config(), seed=0)
    p = NodeParams()
    cyl = plant.cylinders
    d = LocalDescent(landed_strokes_m(GEOM), p, [c.area_1_m2 for c in cyl], [c.area_2_m2 for c in cyl],
                     geometry=GEOM, piston_mass_kg=[c.piston_mass_kg for c in cyl])
    r = plant.reset()
    ex = np.zeros(7, dtype=bool)
    ex[2] = True
    d.start(0.0, r.stroke_m, np.zeros(7), r.p1_pa, r.p2_pa, exclude=ex)
    K = d.coupling
    assert np.all(K[2] == 0.0) and np.all(K[:, 2] == 0.0)
    keep = [0, 1, 3, 4, 5, 6]
    ev = np.linalg.eigvalsh(K[np.ix_(keep, keep)])
    assert ev.min() > 0.5 and ev.max() > 10.0  # the soft pose direction stiffened about 25 times
    # the static forces carry the weight: the wrench of the six forces balances gravity (tested on the
    # plant: valves centred, the platform at rest with those forces)
    f = d.force_hold_n
    assert f[2] == 0.0 and f[6] > 5000.0
    u = d.command(0.01, r.stroke_m, np.zeros(7), r.p1_pa, r.p2_pa)
    assert u[2] == 0.0 and np.all(np.abs(u) <= p.descent_u_max)
    with pytest.raises(ValueError, match="six legs"):
        d.start(0.0, r.stroke_m, np.zeros(7), r.p1_pa, r.p2_pa, exclude=np.array([1, 1, 0, 0, 0, 0, 0], bool))
    plain = LocalDescent(landed_strokes_m(GEOM), p, [c.area_1_m2 for c in cyl], [c.area_2_m2 for c in cyl])
    with pytest.raises(ValueError, match="geometry"):
        plain.start(0.0, r.stroke_m, np.zeros(7), r.p1_pa, r.p2_pa, exclude=ex)


def test_static_forces_without_a_cylinder_hold_the_plant_at_rest():
    """The six legs' static forces (the coupled descent's F_hold) as chamber pressures on the plant: the
    platform's acceleration is that of the end stops and friction only (near zero)."""
    from motionbridge.platform import _plant_kernel as K

    plant = Plant.from_config(load_config(), seed=0)
    cyl = plant.cylinders
    d = LocalDescent(landed_strokes_m(GEOM), NodeParams(), [c.area_1_m2 for c in cyl], [c.area_2_m2 for c in cyl],
                     geometry=GEOM, piston_mass_kg=[c.piston_mass_kg for c in cyl])
    for i in (2, 6):
        r = plant.reset()
        ex = np.zeros(7, dtype=bool)
        ex[i] = True
        d.start(0.0, r.stroke_m, np.zeros(7), r.p1_pa, r.p2_pa, exclude=ex)
        f = d.force_hold_n
        a1 = np.array([c.area_1_m2 for c in cyl])
        a2 = np.array([c.area_2_m2 for c in cyl])
        p0 = 101325.0
        p1 = np.full(7, p0 + 2.0e5)
        p2 = (f + a1 * p1 + p0 * (a2 - a1)) / a2
        plant.reset(p1_pa=p1, p2_pa=p2)
        pk = plant.packed
        dx, _ = K.rhs_eval(plant.state_vector(), np.zeros(7), pk.P, pk.G, pk.base_B_m, pk.top_C_m, np.ones(7))
        assert np.abs(dx[K.IX_VEL:K.IX_VEL + 3]).max() < 1e-3  # m/s^2, against g = 9.81 (measured 9e-5)
        assert np.abs(dx[K.IX_OMEGA:K.IX_OMEGA + 3]).max() < 1e-3


# ---------------------------------------------------------------- the supervisor
class _Mon:
    def __init__(self, faulty):
        self.faulty_valves = set(faulty)


def test_supervisor_requests_isolation_and_hands_over_once_latched():
    from motionbridge.supervisor import valves_to_isolate

    sup = Supervisor(GEOM)
    sup.start(0.0, at_pose=GEOM.neutral_pose)
    sup.step(0.0, supply_gauge_pa=8e5)
    sup.step(0.3, supply_gauge_pa=8e5)  # pressurised and settled
    assert sup.state is State.NEUTRAL
    sup.command("engage", 1.0)
    sup.fault("valve_residual", "valve 2 not following", 2.0)
    sup.isolate(valves_to_isolate(_Mon({2})), 2.0)
    assert sup.state is State.FAULT_DESCENT and not sup.open_loop
    assert sup.isolation_mask == 0b100
    sup.node_isolation(np.zeros(7, dtype=bool), 2.001)  # not latched yet: closed loop continues
    assert not sup.open_loop
    sup.node_isolation(np.array([0, 0, 1, 0, 0, 0, 0], bool), 2.002)
    assert sup.open_loop and "valve_isolated" in sup.faults
    sup.bound_open_loop(2.5)  # watched: the time bound stays the long one
    sup.step(3.0)
    assert sup.open_loop
    sup.isolate({4}, 3.0)  # the node commands the valves now: no request
    assert sup.isolation_mask == 0b100
    sup.open_loop_landed(10.0, "landed")
    assert sup.state is State.PARKED and sup.rehome_pending
    sup.rehome(GEOM.neutral_pose)
    assert sup.rehome_pending  # silent until reset while a valve is isolated
    assert sup.command("reset", 11.0) is None
    assert sup.isolation_mask == 0 and sup.isolation_reset_request
    sup.node_isolation(np.zeros(7, dtype=bool), 11.1)
    assert not sup.isolation_reset_request
    sup.rehome(GEOM.neutral_pose)
    assert not sup.rehome_pending
    with pytest.raises(ValueError):
        sup.isolate({7}, 12.0)
