"""Fault injection and the fault scenarios of ``motionbridge faults`` (issue 8, docs/safety.md).

Injection wrappers sit where the fault would really be, so the bridge meets each fault through its
normal inputs (frames on the bus, readings in the Sensors frame, the flight model's output):

* :class:`BusFault` wraps a python-can bus: drops received frames of one id (a lost Sensors frame,
  a burst, for good), goes deaf (the node's command stream lost) or bus-off / error-passive
  (``state`` as python-can reports it; a bus-off controller neither sends nor receives);
* :class:`PlantFault` wraps the plant behind the valve node: a stuck encoder, a pressure sensor at
  full scale, a valve spool stuck open, the supply falling (a compressor failure: the reservoir bled
  down to a set pressure);
* :func:`flight_model_nan` / :func:`flight_model_raises` make the JSBSim wrapper return NaN or
  JSBSim raise, through the wrapper's own checks.

:func:`run_scenario` runs one scenario offline (simulated time, seeded, deterministic) through the
virtual CAN bus: the platform starts at neutral, pressurises, engages (the motion fades in) and flies
``pitch_doublet`` for ``engaged_s`` before the fault; then it runs until the platform is at rest
(``SETTLE_S`` after the supervisor says so) or ``limit_s``. The true motion (:meth:`Plant.truth`)
is sampled every tick; :class:`ScenarioResult` holds the figures the issue asks for.

Figures of the true motion: acceleration = the finite difference of the true velocity of C (1 ms),
low-passed by a zero-phase 2nd-order Butterworth at ``ACC_FILTER_HZ`` (10 Hz: the band of motion a
person feels as a cue or a jolt; above it the pneumatic platform's valve and air-spring ripple is
vibration, not motion); jerk = the finite difference of that filtered acceleration. Peaks are taken
over the descent (fault to end). Impact speed = the true stroke rate of a cylinder at the tick it
enters its end cushion (stroke <= 0 or >= S), the largest over the scenario (0 if none does).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from motionbridge.platform.limits import TABLE1

#: documented bounds on the true motion during a descent (docs/safety.md)
IMPACT_SPEED_MAX_MPS = 0.1  # end-stop impact speed (issue 8 section 2)
DESCENT_ACC_MAX_MPS2 = 2.5  # the smallest translational acceleration limit of Table 1 (heave)
DESCENT_JERK_MAX_MPS3 = 60.0  # filtered as above: below a mild bump (see docs/safety.md)
ACC_FILTER_HZ = 10.0
SETTLE_S = 0.3
SCRIPT = "pitch_doublet"


# ====================================================================== injection
class BusFault:
    """A python-can bus with a fault: ``drop_id``/``drop_count`` drop that many received frames of
    that id once armed (``math.inf``: for good); ``deaf`` drops every received frame; ``bus_state``
    "ERROR" (bus-off: sends are lost, nothing is received) or "PASSIVE". Everything else is the bus's."""

    def __init__(self, bus):
        self._bus = bus
        self.drop_id: int | None = None
        self.drop_count: float = 0
        self.dropped = 0
        self.deaf = False
        self.bus_state: str | None = None

    def __getattr__(self, name):
        return getattr(self._bus, name)

    @property
    def state(self):
        import can

        if self.bus_state == "ERROR":
            return can.BusState.ERROR
        if self.bus_state == "PASSIVE":
            return can.BusState.PASSIVE
        return self._bus.state

    def send(self, msg, timeout=None):
        if self.bus_state == "ERROR":
            return None  # a bus-off controller transmits nothing
        return self._bus.send(msg, timeout)

    def recv(self, timeout=None):
        while True:
            msg = self._bus.recv(timeout)
            if msg is None:
                return None
            if self.deaf or self.bus_state == "ERROR":
                self.dropped += 1
                continue
            if self.drop_id is not None and msg.arbitration_id == self.drop_id and self.dropped < self.drop_count:
                self.dropped += 1
                continue
            return msg


class PlantFault:
    """The plant behind the valve node with a fault (the node calls ``step``/``reset``; the rest is the plant's).

    ``stuck_encoder``: cylinder index whose encoder reading freezes; ``pressure_full_scale``: (cylinder,
    chamber 1|2) reading the sensor's full scale, clipped; ``valve_stuck``: (cylinder, opening) the spool
    holds whatever is commanded; ``supply_target_pa``/``supply_rate_pa_s``: the reservoir (absolute) bled
    down to the target at that rate (the compressor failed), the supply line and manifold follow it."""

    def __init__(self, plant):
        self._plant = plant
        self.stuck_encoder: int | None = None
        self._stuck_value: float | None = None
        self.pressure_full_scale: tuple[int, int] | None = None
        self.valve_stuck: tuple[int, float] | None = None
        self.supply_target_pa: float | None = None
        self.supply_rate_pa_s = 8.0e5

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def reset(self, *a, **kw):
        return self._plant.reset(*a, **kw)

    def step(self, u_cmd, dt_s):
        u = np.array(u_cmd, dtype=float)
        if self.valve_stuck is not None:
            u[self.valve_stuck[0]] = self.valve_stuck[1]
        if self.supply_target_pa is not None:
            p = self._plant.reservoir_pressure_pa
            self._plant.set_reservoir_pressure(max(self.supply_target_pa, p - self.supply_rate_pa_s * dt_s))
        r = self._plant.step(u, dt_s)
        changes = {}
        if self.stuck_encoder is not None:
            s = r.stroke_m.copy()
            if self._stuck_value is None:
                self._stuck_value = float(s[self.stuck_encoder])
            s[self.stuck_encoder] = self._stuck_value
            changes["stroke_m"] = s
        if self.pressure_full_scale is not None:
            i, ch = self.pressure_full_scale
            sn, p0 = self._plant.params.sensors, self._plant.params.gas.p_ambient_pa
            key = "p1_pa" if ch == 1 else "p2_pa"
            p = getattr(r, key).copy()
            p[i] = p0 + sn.pressure_range_gauge_pa[1]
            flags = getattr(r, key[:2] + "_clipped").copy()
            flags[i] = True
            changes[key] = p
            changes[key[:2] + "_clipped"] = flags
        return dataclasses.replace(r, **changes) if changes else r


def flight_model_nan(fm) -> None:
    """From now on the flight model's output has NaN specific force (its own check catches it)."""
    read = fm._read

    def nan_read(command):
        m = read(command)
        return dataclasses.replace(m, f_pilot_B_mps2=np.full(3, np.nan))

    fm._read = nan_read


class _RaisingFDM:
    def __init__(self, fdm):
        self._fdm = fdm

    def __getattr__(self, name):
        return getattr(self._fdm, name)

    def __getitem__(self, key):
        return self._fdm[key]

    def __setitem__(self, key, value):
        self._fdm[key] = value

    def run(self):
        raise RuntimeError("injected: JSBSim failed inside run()")


def flight_model_raises(fm) -> None:
    """From now on JSBSim's ``run()`` raises (the wrapper turns it into a FlightModelError)."""
    fm.fdm = _RaisingFDM(fm.fdm)


# ====================================================================== scenarios
@dataclass(frozen=True)
class Scenario:
    """A named fault: ``inject(bridge, t_s)`` at ``engaged_s`` after engaging; ``expect``: the path;
    ``detect_ms_max``: the detection bound the tests assert; ``tolerated``: no descent expected (the
    operator parks at the end); ``estop``: the operator resets after the e-stop descent."""

    name: str
    inject: Callable
    expect: str
    detect_ms_max: float
    tolerated: bool = False
    estop: bool = False


def _sensors_id():
    from motionbridge.io.messages import Codec

    return Codec().message_set["Sensors"].frame_id


def _drop_sensors(n):
    def inject(b, t):
        b.port.bus.drop_id, b.port.bus.drop_count = _sensors_id(), n
    return inject


def _plant(attr, value):
    def inject(b, t):
        setattr(b.node.plant, attr, value)
    return inject


def _bus_state(state):
    def inject(b, t):
        b.port.bus.bus_state = state
    return inject


def _node_deaf(b, t):
    b.node.bus.deaf = True


def _fm(fn):
    def inject(b, t):
        fn(b.fm)
    return inject


class _OverrunStorm:
    """Every tick for ``duration_s`` starts ``late_us`` late (counted as the live loop counts it)."""

    def __init__(self, t0, duration_s=0.8, late_us=3000.0):
        self.t0, self.t1, self.late_us = t0, t0 + duration_s, late_us

    def __call__(self, b):
        if self.t0 <= b.t_s < self.t1:
            b._overrun(self.late_us)


def _overrun_storm(b, t):
    b.hooks.append(_OverrunStorm(t))


def _estop(b, t):
    from motionbridge.snapshot import Command

    b.apply_command(Command("estop", client="scenario"), t)


CLOSED = "closed-loop descent"  # (valve_stuck_open: isolated, then the node's descent without it: NODE)
NODE = "bridge without feedback: the valve node's own descent on its encoders"
SCENARIOS: tuple[Scenario, ...] = (
    Scenario("sensor_frame_lost", _drop_sensors(1), "tolerated (last frame held); operator park", 5.0, tolerated=True),
    Scenario("sensor_burst_20ms", _drop_sensors(20), CLOSED, 12.0),
    Scenario("sensor_stream_lost", _drop_sensors(math.inf), NODE, 12.0),
    Scenario("encoder_stuck", _plant("stuck_encoder", 0), CLOSED, 40.0),
    Scenario("pressure_full_scale", _plant("pressure_full_scale", (1, 2)), CLOSED, 5.0),
    Scenario("valve_stuck_open", _plant("valve_stuck", (2, 1.0)), NODE, 100.0),
    Scenario("supply_falls_to_4bar", _plant("supply_target_pa", 101325.0 + 4.0e5), CLOSED, 400.0),
    Scenario("flight_model_nan", _fm(flight_model_nan), CLOSED, 10.0),
    Scenario("jsbsim_raises", _fm(flight_model_raises), CLOSED, 10.0),
    Scenario("can_bus_off", _bus_state("ERROR"), NODE, 2.0),
    Scenario("overrun_storm", _overrun_storm, CLOSED, 520.0),  # one 0.8 s episode: at overrun_episode_max_s
    Scenario("estop_fast_manoeuvre", _estop, "e-stop descent (closed loop); operator reset", 1.0, estop=True),
    Scenario("node_command_stream_lost", _node_deaf, NODE, 40.0),
)

#: Beyond the issue's list, run with ``motionbridge faults --extra`` (or ``--only NAME``) and reported
#: separately: the weight-carrying MIDDLE cylinder's valve jammed fully open. NOT YET SAFE (docs/safety.md,
#: "Known limitation"): detected in 60 ms (its large chamber fills slowly, so the residual crosses its
#: allowance late), isolated and landed on the six outer cylinders with no impact, but the heave velocity
#: reaches 0.347 m/s against Table 1's 0.300 while the isolated chamber vents.
EXTRA_SCENARIOS: tuple[Scenario, ...] = (
    Scenario("valve_stuck_open_middle", _plant("valve_stuck", (6, 1.0)), NODE, 100.0),
)


@dataclass(frozen=True, eq=False)
class ScenarioResult:
    """One scenario's figures (JSON keys of ``motionbridge faults``) and its time series for plots."""

    name: str
    detected_ms: float | None
    path: str
    peak_acceleration_m_s2: float
    peak_jerk_m_s3: float
    impact_speed_m_s: float
    final_state: str
    limits_ok: bool
    faults: tuple[str, ...]
    limit_violations: tuple[str, ...]
    t_fault_s: float
    transitions: tuple[str, ...]
    series: dict = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict:
        return {"name": self.name, "detected_ms": self.detected_ms, "path": self.path,
                "peak_acceleration_m_s2": self.peak_acceleration_m_s2, "peak_jerk_m_s3": self.peak_jerk_m_s3,
                "impact_speed_m_s": self.impact_speed_m_s, "final_state": self.final_state,
                "limits_ok": self.limits_ok, "faults": list(self.faults),
                "limit_violations": list(self.limit_violations), "transitions": list(self.transitions)}


def _start_at_neutral(b) -> None:
    """The platform rests at neutral (the raise itself is tested elsewhere): plant, servo, supervisor."""
    from motionbridge.supervisor import State

    neutral = b.geom.neutral_pose
    b.node.readings = b.node.plant.reset(neutral)
    b.servo.reset(neutral)
    sup = b.supervisor
    sup.state = State.OFF
    sup.log.clear()
    sup.start(0.0, at_pose=neutral)


def _motion_figures(t, vel, fault_i):
    from scipy.signal import butter, filtfilt

    dt = float(t[1] - t[0])
    acc = np.gradient(vel, dt, axis=0)
    bb, aa = butter(2, ACC_FILTER_HZ / (0.5 / dt), "low")
    acc_f = filtfilt(bb, aa, acc, axis=0)
    jerk = np.gradient(acc_f, dt, axis=0)
    return acc_f, jerk


def run_scenario(sc: Scenario, seed: int = 1, engaged_s: float = 1.5, limit_s: float = 16.0,
                 channel: str | None = None) -> ScenarioResult:
    """Run one scenario offline (see the module docstring)."""
    from motionbridge.commands.run import DelayedScript, resolve_script
    from motionbridge.config import load_config
    from motionbridge.flightmodel.pilot_input import ScriptedInput
    from motionbridge.io.messages import NodeState
    from motionbridge.runtime import Bridge
    from motionbridge.snapshot import Command
    from motionbridge.supervisor import State

    cfg = load_config()
    b = Bridge(cfg, channel=channel or f"faults-{sc.name}-{seed}", seed=seed)
    try:
        b.port.bus = BusFault(b.port.bus)
        b.node.bus = BusFault(b.node.bus)
        b.node.plant = PlantFault(b.node.plant)
        _start_at_neutral(b)
        script = DelayedScript(ScriptedInput.from_csv(resolve_script(SCRIPT), b.fm.trim_command), b.fm.trim_command)
        b.pilot = script
        sup = b.supervisor
        ts, vel, pose, pose_d1, stroke, stroke_d1, states, node_timeout = [], [], [], [], [], [], [], []
        sup_st = []

        def sample():
            tr = b.node.plant.truth()
            ts.append(b.t_s)
            vel.append(tr.velocity_B_mps)
            pose.append(tr.pose)
            pose_d1.append(tr.pose_d1)
            stroke.append(tr.stroke_m)
            stroke_d1.append(tr.stroke_d1_mps)
            sup_st.append(sup.state.value)
            node_timeout.append(b.node.state == NodeState.TIMEOUT)

        def tick():
            b.tick()
            sample()

        while sup.state is not State.PARKED and b.t_s < 2.0:
            tick()
        b.apply_command(Command("raise", client="scenario"), b.t_s)
        while sup.state is not State.NEUTRAL and b.t_s < 4.0:
            tick()
        b.apply_command(Command("engage", client="scenario"), b.t_s)
        script.start(b.t_s)
        t_inject = b.t_s + engaged_s
        while b.t_s < t_inject - 1e-9:
            tick()
        if sup.state is not State.ENGAGED:
            raise RuntimeError(f"scenario {sc.name}: not engaged before the fault ({sup.state.value}; {sup.fault_lines()})")
        n_log = len(sup.log)
        n_warn = dict(sup.warnings)
        i_fault = len(ts)
        sc.inject(b, b.t_s)
        t_fault = b.t_s
        detected = None
        t_end = t_fault + limit_s
        rest_since = None
        parked_cmd = False
        sim_error = None
        while b.t_s < t_end:
            try:
                tick()
            except (FloatingPointError, ValueError) as exc:  # the simulated plant itself gave up
                sim_error = f"simulation stopped: {exc}"
                break
            if detected is None:
                new = list(sup.log)[n_log:]
                if any(tr.to_state in ("fault_descent", "estop") for tr in new) or \
                        (sc.tolerated and set(sup.warnings) - set(n_warn)):
                    detected = round((b.t_s - t_fault) * 1e3, 3)  # whole ticks
            if sc.tolerated and not parked_cmd and b.t_s >= t_fault + 0.5:
                b.apply_command(Command("park", client="scenario"), b.t_s)
                parked_cmd = True
            if sc.estop and sup.state is State.ESTOP and sup.at_rest:
                b.apply_command(Command("reset", client="scenario"), b.t_s)
            if sup.at_rest and sup.state is State.PARKED and (not sc.tolerated or parked_cmd):
                rest_since = b.t_s if rest_since is None else rest_since
                if b.t_s - rest_since >= SETTLE_S:
                    break
            else:
                rest_since = None
        t = np.array(ts)
        V = np.array(vel)
        acc_f, jerk = _motion_figures(t, V, i_fault)
        P, PD1, S, SD1 = np.array(pose), np.array(pose_d1), np.array(stroke), np.array(stroke_d1)
        # end-stop impacts: the tick a cylinder enters its cushion
        stroke_max = b.geom.stroke_m
        inside = (S <= 0.0) | (S >= stroke_max)
        enter = inside[1:] & ~inside[:-1]
        impact = float(np.max(np.abs(SD1[1:][enter]))) if enter.any() else 0.0
        d = slice(i_fault, None)
        peak_acc = float(np.max(np.linalg.norm(acc_f[d], axis=1)))
        peak_jerk = float(np.max(np.linalg.norm(jerk[d], axis=1)))
        viol = []
        lo, hi = TABLE1.lo, TABLE1.hi
        for k, ax in enumerate(("x", "y", "z", "roll", "pitch", "yaw")):
            # z: the park pose and the end stops lie below Table 1's lowest height (checked by the strokes)
            if P[:, k].min() < lo[k] - 1e-9 or (k != 2 and P[:, k].max() > hi[k] + 1e-9):
                viol.append(f"{ax} position outside Table 1")
            if np.abs(PD1[:, k]).max() > TABLE1.vel[k]:
                viol.append(f"{ax} velocity {np.abs(PD1[:, k]).max():.3f} beyond Table 1 {TABLE1.vel[k]:.3f}")
        for k, ax in enumerate(("x", "y", "z")):
            if np.abs(acc_f[:, k]).max() > TABLE1.acc[k]:
                viol.append(f"{ax} acceleration {np.abs(acc_f[:, k]).max():.2f} beyond Table 1 {TABLE1.acc[k]:.2f}")
        if np.any(S < -0.003) or np.any(S > stroke_max + 0.003):
            viol.append("a cylinder pressed more than 3 mm into its end cushion")
        if impact > IMPACT_SPEED_MAX_MPS:
            viol.append(f"end-stop impact {impact:.3f} m/s beyond {IMPACT_SPEED_MAX_MPS} m/s")
        if peak_acc > DESCENT_ACC_MAX_MPS2:
            viol.append(f"descent acceleration {peak_acc:.2f} m/s^2 beyond {DESCENT_ACC_MAX_MPS2}")
        if peak_jerk > DESCENT_JERK_MAX_MPS3:
            viol.append(f"descent jerk {peak_jerk:.1f} m/s^3 beyond {DESCENT_JERK_MAX_MPS3}")
        node_to = any(node_timeout[i_fault:])
        texts = [str(tr) for tr in sup.log]
        open_loop = any("open-loop" in x or "open loop" in x for x in texts[n_log:])
        if sc.tolerated:
            path = "tolerated (last frame held); operator park" if not sup.faults else CLOSED
        elif sc.estop:
            path = "e-stop descent (closed loop); operator reset" if not open_loop else "e-stop descent (open loop)"
        elif open_loop and node_to:
            path = NODE
        elif open_loop:
            path = "open-loop descent (the node never timed out)"
        else:
            path = CLOSED
        final = sup.state.value
        if sim_error is not None:
            viol.append(sim_error)
        if final != "parked" or not sup.at_rest:
            viol.append(f"ended in {final} (at rest: {sup.at_rest})")
        series = {"t_s": t, "pose": P, "acc": acc_f, "stroke": S, "state": sup_st}
        return ScenarioResult(sc.name, detected, path, peak_acc, peak_jerk, impact, final, not viol,
                              tuple(sup.faults), tuple(viol), t_fault, tuple(texts), series)
    finally:
        b.close()


def _run_named(args):
    name, seed = args
    sc = next(s for s in SCENARIOS + EXTRA_SCENARIOS if s.name == name)
    return run_scenario(sc, seed=seed)


@dataclass(frozen=True, eq=False)
class FlightCheck:
    """A legitimate manoeuvre flown engaged (:func:`fly_engaged`): the faults and warnings it raised
    (there must be none), the supervisor's state at the end, and the valve monitor's largest residual
    as a fraction of what it allows (below 1: no fault; the margin against a false positive)."""

    script: str
    faults: tuple[str, ...]
    final_state: str
    peak_residual_ratio: float
    duration_s: float


def fly_engaged(script: str, seed: int = 1, channel: str | None = None, cfg=None) -> FlightCheck:
    """Fly one of the shipped scripts engaged from neutral (offline, through the virtual CAN bus, as
    :func:`run_scenario` before its fault) to its end plus a second; no fault is injected."""
    from motionbridge.commands.run import DelayedScript, resolve_script
    from motionbridge.config import load_config
    from motionbridge.flightmodel.pilot_input import ScriptedInput
    from motionbridge.runtime import Bridge
    from motionbridge.snapshot import Command
    from motionbridge.supervisor import State

    cfg = cfg or load_config()
    b = Bridge(cfg, channel=channel or f"fly-{script}-{seed}", seed=seed)
    try:
        _start_at_neutral(b)
        sc = ScriptedInput.from_csv(resolve_script(script), b.fm.trim_command)
        pilot = DelayedScript(sc, b.fm.trim_command)
        b.pilot = pilot
        sup = b.supervisor
        while sup.state is not State.PARKED and b.t_s < 2.0:
            b.tick()
        b.apply_command(Command("raise", client="check"), b.t_s)
        while sup.state is not State.NEUTRAL and b.t_s < 4.0:
            b.tick()
        b.apply_command(Command("engage", client="check"), b.t_s)
        pilot.start(b.t_s)
        duration = float(sc.end_s) + 1.0
        t_end = b.t_s + duration
        ratio = 0.0
        while b.t_s < t_end and not sup.faults:
            b.tick()
            m = b.monitors
            ratio = max(ratio, float(np.max(np.abs(m.last_residual) / m.last_residual_allowed)))
        return FlightCheck(script, tuple(sup.faults), sup.state.value, ratio, duration)
    finally:
        b.close()


def run_all(names=None, seed: int = 1, processes: int = 2, extra: bool = False) -> list[ScenarioResult]:
    """Every scenario (or those named; ``extra``: and :data:`EXTRA_SCENARIOS`), ``processes`` at a time
    (each its own process and bus)."""
    pool_of = SCENARIOS + EXTRA_SCENARIOS
    chosen = [s.name for s in pool_of if (names is None and (extra or s in SCENARIOS)) or (names and s.name in names)]
    jobs = [(n, seed) for n in chosen]
    if processes <= 1 or len(jobs) <= 1:
        return [_run_named(j) for j in jobs]
    import multiprocessing as mp

    with mp.get_context("fork").Pool(processes) as pool:
        return pool.map(_run_named, jobs, chunksize=1)


def plot_result(res: ScenarioResult, path) -> None:
    """Height, roll and pitch, the filtered acceleration and the supervisor state of one scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res.series
    t = s["t_s"]
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, -s["pose"][:, 2], label="height (true) [m]")
    ax[0].set_ylabel("height [m]")
    ax0b = ax[0].twinx()
    ax0b.plot(t, np.degrees(s["pose"][:, 3]), "C1", label="roll [deg]")
    ax0b.plot(t, np.degrees(s["pose"][:, 4]), "C2", label="pitch [deg]")
    ax0b.set_ylabel("angle [deg]")
    ax0b.legend(loc="upper right")
    ax[1].plot(t, np.linalg.norm(s["acc"], axis=1), label="|acceleration| (10 Hz)")
    ax[1].axhline(DESCENT_ACC_MAX_MPS2, color="r", ls="--", label="bound")
    ax[1].set_ylabel("m/s^2")
    ax[1].legend(loc="upper right")
    ax[2].plot(t, s["stroke"])
    ax[2].set_ylabel("true strokes [m]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.axvline(res.t_fault_s, color="k", ls=":")
    det = "-" if res.detected_ms is None else f"{res.detected_ms:.0f} ms"
    fig.suptitle(f"{res.name}: {res.path}; detected {det}; impact {res.impact_speed_m_s:.3f} m/s; "
                 f"{'limits ok' if res.limits_ok else 'LIMITS EXCEEDED'}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


__all__ = ["BusFault", "PlantFault", "flight_model_nan", "flight_model_raises", "Scenario", "SCENARIOS",
           "ScenarioResult", "run_scenario", "run_all", "plot_result", "IMPACT_SPEED_MAX_MPS",
           "DESCENT_ACC_MAX_MPS2", "DESCENT_JERK_MAX_MPS3"]
