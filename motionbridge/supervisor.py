"""The safety supervisor: who owns the platform's state, and the reference the controllers see.

States (DESIGN section 5): off -> pressurising -> parked -> raising -> neutral -> engaged ->
parking -> parked; any fault -> fault_descent -> parked (latched until ``reset``); e-stop from
anywhere -> estop (a controlled descent, then held parked until ``reset``).

Open-loop descent (issue 8, docs/safety.md): a fault that leaves no trustworthy position feedback
(``fault(..., open_loop=True)``: sensor stream lost, more than one encoder stuck, bus-off, the valve
node timed out) sets :attr:`Supervisor.open_loop`; the bridge then sends no valve commands at all and
the valve node runs its own descent on its own encoders (:meth:`motionbridge.monitors.Monitors.valve_override`,
:class:`motionbridge.io.plant_node.LocalDescent`). It ends when the monitors see the platform landed
(:meth:`Supervisor.open_loop_landed`) or after its time bound (``open_loop_max_s``, shortened by
:meth:`Supervisor.bound_open_loop` to the node's own path duration); the pose reference is then
unknown, so :attr:`Supervisor.rehome_pending` stays set (``raise`` refused) until
:meth:`Supervisor.rehome` takes the measured pose.

Supply isolation (issue 8, docs/safety.md): a valve found not following its command (the monitors'
``valve_residual``) is isolated: :meth:`Supervisor.isolate` latches it in :attr:`Supervisor.isolated_valves`,
the bridge sends the 7-bit :attr:`Supervisor.isolation_mask` with every ValveCommand (``VC_Isolate``)
while the closed-loop descent starts, and once the valve node reports the isolation latched (its
Sensors frame, :meth:`Supervisor.node_isolation`) the descent goes open loop: the bridge falls silent
and the node's own descent brings the platform down without the isolated cylinder (passive, its supply
branch vented). The isolation is requested only while the bridge itself commands the valves (not
during an open-loop descent, when the residual compares the node's commands with none). ``reset``
clears the request; :attr:`Supervisor.isolation_reset_request` then asks the node (``VC_IsoReset``)
to clear its latch, which it does only at rest.

Every transition is logged with its reason. The pose reference handed to the controllers is always
C3 (position, velocity, acceleration and jerk continuous): transitions start from the reference's
current state (x, x', x'', x''') with a C3 stop and then a :class:`~motionbridge.platform.trajectory.Hermite7`
move (:func:`~motionbridge.platform.trajectory.plan_stop_then_move`) whose velocity and acceleration stay
within the bounds, or within the state the transition started from where that was beyond them; engaging and
disengaging motion fade the cueing's offsets (the cueing owns the fade).

The supervisor is pure logic over simulated time: no clocks, no I/O. The runtime feeds it operator
commands, the cueing's reference and the monitors' faults, and sends what it returns.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from motionbridge.config import check_range
from motionbridge.cueing.mca import PoseReference
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import cylinder_references, park_pose
from motionbridge.platform.trajectory import Hermite7, plan_stop_then_move


class State(str, Enum):
    OFF = "off"
    PRESSURISING = "pressurising"
    PARKED = "parked"
    RAISING = "raising"
    NEUTRAL = "neutral"
    ENGAGED = "engaged"
    PARKING = "parking"
    FAULT_DESCENT = "fault_descent"
    ESTOP = "estop"


#: operator commands allowed in each state (anything else is refused with a reason)
ALLOWED = {
    State.OFF: {"estop"},
    State.PRESSURISING: {"estop"},
    State.PARKED: {"raise", "reset", "estop"},
    State.RAISING: {"park", "estop"},
    State.NEUTRAL: {"engage", "park", "estop"},
    State.ENGAGED: {"park", "estop"},
    State.PARKING: {"estop"},
    State.FAULT_DESCENT: {"estop"},
    State.ESTOP: {"reset"},
}


@dataclass(frozen=True)
class SupervisorParams:
    """Transition timing and bounds (the ``[supervisor]`` table).

    ``move_v_max_*`` / ``move_a_max_*``: bounds of raise and park moves (translation m/s, m/s^2;
    rotation rad/s, rad/s^2); ``descent_*``: of a fault descent or an e-stop (from any state and pose);
    ``jerk_max_*``: jerk bound of every transition (m/s^3, rad/s^3);
    ``park_clearance_m``: the park pose keeps every cylinder this far from its retracted stop (the
    stroke margin of the references plus a centimetre); ``supply_ok_gauge_pa``: pressurising ends
    when the supply reaches it; ``fade_s``: engage/disengage fade of the motion cues.
    """

    move_v_max_mps: float = 0.15
    move_a_max_mps2: float = 0.30
    move_v_max_radps: float = 0.10
    move_a_max_radps2: float = 0.20
    descent_v_max_mps: float = 0.15
    descent_a_max_mps2: float = 0.60
    descent_v_max_radps: float = 0.20
    descent_a_max_radps2: float = 0.80
    jerk_max_mps3: float = 4.0
    jerk_max_radps3: float = 4.0
    park_clearance_m: float = 0.03
    supply_ok_gauge_pa: float = 6.0e5
    pressurise_settle_s: float = 0.2
    fade_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("move_v_max_mps", "move_a_max_mps2", "move_v_max_radps", "move_a_max_radps2",
                     "descent_v_max_mps", "descent_a_max_mps2", "descent_v_max_radps", "descent_a_max_radps2",
                     "jerk_max_mps3", "jerk_max_radps3", "park_clearance_m", "supply_ok_gauge_pa", "fade_s"):
            check_range(name, getattr(self, name), 0.0, None, lo_open=True)
        check_range("pressurise_settle_s", self.pressurise_settle_s, 0.0, 10.0)

    @property
    def jerk_bounds(self) -> np.ndarray:
        return np.array([self.jerk_max_mps3] * 3 + [self.jerk_max_radps3] * 3)

    def bounds(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        if kind == "descent":
            v = [self.descent_v_max_mps] * 3 + [self.descent_v_max_radps] * 3
            a = [self.descent_a_max_mps2] * 3 + [self.descent_a_max_radps2] * 3
        else:
            v = [self.move_v_max_mps] * 3 + [self.move_v_max_radps] * 3
            a = [self.move_a_max_mps2] * 3 + [self.move_a_max_radps2] * 3
        return np.array(v), np.array(a)


def valves_to_isolate(monitors) -> set[int]:
    """The valves a ``valve_residual`` fault asks to isolate: the monitors' ``faulty_valves`` (the
    valves the residual monitor found not following their commands)."""
    return {int(v) for v in monitors.faulty_valves}


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: str
    to_state: str
    reason: str

    def __str__(self) -> str:
        return f"{self.t_s:9.3f} s  {self.from_state} -> {self.to_state}: {self.reason}"


@dataclass(frozen=True, eq=False)
class SupervisorOutput:
    """What the controllers get this tick, and what the valves may do."""

    state: State
    x: np.ndarray
    x_d1: np.ndarray
    x_d2: np.ndarray
    x_d3: np.ndarray
    valves_enabled: bool
    motion_target: float  # 1 while motion should be faded in, else 0
    use_cueing: bool  # True when x.. is the cueing's output


class Supervisor:
    """The state machine (see the module docstring). Feed it with :meth:`command`, :meth:`fault`
    and :meth:`step` once per tick."""

    def __init__(self, geom: PlatformGeometry, params: SupervisorParams | None = None, log_size: int = 200):
        self.geom = geom
        self.params = params or SupervisorParams()
        self.park = park_pose(geom, self.params.park_clearance_m)
        self.state = State.OFF
        self.log: deque[Transition] = deque(maxlen=log_size)
        self._events_key: tuple | None = None  # events(): (n, the last transition, the log's length)
        self._events_lines: tuple[str, ...] = ()
        self.faults: dict[str, str] = {}  # latched faults: name -> detail
        self.warnings: dict[str, str] = {}
        self._move: Hermite7 | None = None
        self._ref = (self.park.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
        self._pending: str | None = None  # "park" while the cueing fades out
        self._supply_ok_since: float | None = None
        self.refused: list[tuple[float, str, str]] = []
        self.open_loop = False  # no position feedback: the valve node's own descent
        self.open_loop_max_s = 12.0
        self._open_loop_until: float | None = None
        self.rehome_pending = False
        self.isolated_valves: set[int] = set()  # requested supply isolations (latched until reset)
        self.node_isolated: frozenset[int] = frozenset()  # what the valve node reports latched
        self._isolation_handed_over = False
        self._isolation_reset = False

    # ------------------------------------------------------------------ inputs
    def _go(self, t_s: float, new: State, reason: str) -> None:
        self.log.append(Transition(t_s, self.state.value, new.value, reason))
        self.state = new

    def _plan(self, t_s: float, target: np.ndarray, kind: str) -> None:
        v_max, a_max = self.params.bounds(kind)
        x, v, a, j = self._ref
        self._move = plan_stop_then_move(t_s, x, v, a, j, target, v_max, a_max, self.params.jerk_bounds)

    def start(self, t_s: float, at_pose=None) -> None:
        """Power-up: off -> pressurising (the platform rests at ``at_pose``, default the park pose)."""
        if self.state is not State.OFF:
            return
        pose = self.park if at_pose is None else np.asarray(at_pose, dtype=float)
        self._ref = (pose.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
        self._go(t_s, State.PRESSURISING, "power-up")

    def found_at(self, pose) -> None:
        """While pressurising: the measured pose the platform rests at (the first move starts there)."""
        if self.state in (State.OFF, State.PRESSURISING):
            self._ref = (np.asarray(pose, dtype=float).copy(), np.zeros(6), np.zeros(6), np.zeros(6))

    def command(self, kind: str, t_s: float) -> str | None:
        """Apply an operator command; returns None if accepted, else the reason it was refused."""
        if kind not in ALLOWED[self.state]:
            reason = f"'{kind}' is not allowed in state {self.state.value}"
            self.refused.append((t_s, kind, reason))
            return reason
        if kind == "estop":
            self._estop(t_s, "operator e-stop")
        elif kind == "raise":
            if self.faults:
                return self._refuse(t_s, kind, f"faults latched: {', '.join(self.faults)}; reset first")
            if self.rehome_pending:
                return self._refuse(t_s, kind, "pose unknown after an open-loop descent: waiting for valid sensors")
            self._plan(t_s, self.geom.neutral_pose, "move")
            self._go(t_s, State.RAISING, "operator: raise")
        elif kind == "engage":
            self._go(t_s, State.ENGAGED, "operator: engage (motion fades in)")
        elif kind == "park":
            if self.state is State.ENGAGED:
                self._pending = "park"
                self._go(t_s, State.PARKING, "operator: park (motion fades out first)")
            else:
                self._plan(t_s, self.park, "move")
                self._go(t_s, State.PARKING, "operator: park")
        elif kind == "reset":
            if self.open_loop:
                return self._refuse(t_s, kind, "the open-loop descent is still under way")
            cleared = ", ".join(self.faults) or "nothing"
            self.faults.clear()
            if self.isolated_valves or self.node_isolated:
                cleared += f"; supply isolation of valve(s) {sorted(self.isolated_valves | self.node_isolated)} released"
                self.isolated_valves.clear()
                self._isolation_reset = True
            self._isolation_handed_over = False
            self._go(t_s, State.PARKED, f"operator: reset (cleared {cleared})")
        return None

    def _refuse(self, t_s: float, kind: str, reason: str) -> str:
        self.refused.append((t_s, kind, reason))
        return reason

    def _estop(self, t_s: float, reason: str) -> None:
        if self.state in (State.OFF, State.PRESSURISING):
            self._go(t_s, State.ESTOP, reason)
            return
        self._pending = None
        if self.open_loop:  # no position feedback: the node's descent continues
            self._go(t_s, State.ESTOP, reason + " (open-loop descent continues)")
            return
        self._plan(t_s, self.park, "descent")
        self._go(t_s, State.ESTOP, reason)

    def fault(self, name: str, detail: str, t_s: float, open_loop: bool = False) -> None:
        """A monitor reports a fault: latch it and descend (once) from wherever the platform is.
        ``open_loop``: position feedback is lost, the descent (or the one under way) goes open loop."""
        first = name not in self.faults
        self.faults[name] = detail
        if open_loop and not self.open_loop and self.state not in (State.OFF, State.PRESSURISING) and \
                not (self.state is State.PARKED and self.rehome_pending):
            if self.state in (State.FAULT_DESCENT, State.ESTOP):
                self.log.append(Transition(t_s, self.state.value, self.state.value,
                                           f"fault {name}: {detail}; descent continues open loop (the node's own descent)"))
            self._start_open_loop(t_s)
            if self.state is State.PARKED:
                self.log.append(Transition(t_s, "parked", "fault_descent", f"fault {name}: {detail}"))
                self.state = State.FAULT_DESCENT
                return
        if self.state in (State.FAULT_DESCENT, State.ESTOP):
            return
        if self.state in (State.OFF, State.PRESSURISING, State.PARKED):
            if first:
                self.log.append(Transition(t_s, self.state.value, self.state.value, f"fault {name}: {detail}"))
            return
        self._pending = None
        if self.open_loop:
            self._go(t_s, State.FAULT_DESCENT, f"fault {name}: {detail}; open-loop descent (the node's own descent)")
            return
        self._plan(t_s, self.park, "descent")
        self._go(t_s, State.FAULT_DESCENT, f"fault {name}: {detail}")

    def _start_open_loop(self, t_s: float) -> None:
        self.open_loop = True
        self.rehome_pending = True
        self._move = None
        self._open_loop_until = t_s + self.open_loop_max_s

    def bound_open_loop(self, t_until_s: float) -> None:
        """Shorten the open-loop descent's time bound to ``t_until_s`` (the monitors' estimate of how
        long the valve node's own descent takes from where the platform was); never lengthens it."""
        if self._isolation_handed_over:  # watched: the node's frames arrive, it ends on landing
            return
        if self.open_loop and self._open_loop_until is not None:
            self._open_loop_until = min(self._open_loop_until, float(t_until_s))

    def open_loop_landed(self, t_s: float, reason: str) -> None:
        """The monitors saw the platform come to rest on its stops: the open-loop descent is over."""
        if self.open_loop:
            self._end_open_loop(t_s, reason)

    def _end_open_loop(self, t_s: float, reason: str) -> None:
        self.open_loop = False
        self._open_loop_until = None
        if self.state is State.FAULT_DESCENT:
            self._go(t_s, State.PARKED, f"open-loop descent complete: {reason}; faults latched: " + ", ".join(self.faults))
        else:
            self.log.append(Transition(t_s, self.state.value, self.state.value, f"open-loop descent complete: {reason}"))

    # ------------------------------------------------------------------ supply isolation
    def isolate(self, valves, t_s: float) -> None:
        """Isolate the supply of ``valves`` (indices 0..6: found not following their commands): latched
        until ``reset``; sent to the node with every command (:attr:`isolation_mask`). Ignored during an
        open-loop descent and while the pose is unknown after one (the bridge does not command the valves
        then, so "not following" means nothing); the runtime calls it only while it is not silent."""
        new = {int(v) for v in valves} - self.isolated_valves
        bad = [v for v in new if not 0 <= v <= 6]
        if bad:
            raise ValueError(f"valve index must be in 0..6, got {bad[0]}")
        if not new:
            return
        if self.open_loop or self.rehome_pending:
            self.log.append(Transition(t_s, self.state.value, self.state.value,
                                       f"isolation of valve(s) {sorted(new)} not requested: the bridge does not "
                                       f"command the valves (open-loop descent or pose unknown)"))
            return
        self.isolated_valves |= new
        self._isolation_handed_over = False
        self._isolation_reset = False
        self.log.append(Transition(t_s, self.state.value, self.state.value,
                                   f"supply isolation of valve(s) {sorted(new)} requested (shut-off and vent)"))

    @property
    def isolation_mask(self) -> int:
        """The 7-bit ``VC_Isolate`` value of :attr:`isolated_valves`."""
        m = 0
        for v in self.isolated_valves:
            m |= 1 << v
        return m

    @property
    def isolation_reset_request(self) -> bool:
        """``VC_IsoReset``: after an operator reset, while the node still reports isolations."""
        return self._isolation_reset and bool(self.node_isolated)

    def node_isolation(self, isolated, t_s: float) -> None:
        """The valve node's report (the Sensors frame's ``SN_Iso`` bits, 7 bool) at ``t_s``. Once every
        requested isolation is latched there, the descent goes open loop at once: the bridge falls
        silent and the node's own descent continues without the isolated cylinder(s) (measured on
        ``valve_stuck_open``: keeping the bridge's closed-loop descent until the cylinder had vented,
        0.8 s, raised the peak heave velocity from 0.320 to 0.343 m/s; the node's centred valves and
        its coupled descent hold the venting cylinder's decaying push better)."""
        if not self.node_isolated and not self.isolated_valves and type(isolated) is np.ndarray \
                and np.count_nonzero(isolated) == 0:  # every tick: nothing isolated, nothing requested
            self._isolation_reset = False
            return
        now = frozenset(int(i) for i in np.flatnonzero(np.asarray(isolated, dtype=bool)))
        self.node_isolated = now
        if not now:
            self._isolation_reset = False
        if self.isolated_valves and not self._isolation_handed_over and self.isolated_valves <= now:
            v = sorted(self.isolated_valves)
            self._isolation_handed_over = True
            self.fault("valve_isolated", f"supply of valve(s) {v} shut off and vented at the node: its own "
                       f"descent on the other cylinders", t_s, open_loop=True)

    def rehome(self, pose) -> None:
        """Take the measured ``pose`` as the reference after an open-loop descent (valid sensors again)."""
        if self.open_loop or self.state not in (State.PARKED, State.ESTOP) or self.isolated_valves:
            return  # with a valve isolated the bridge stays silent until reset: the node holds the landing
        self._ref = (np.asarray(pose, dtype=float).copy(), np.zeros(6), np.zeros(6), np.zeros(6))
        self.rehome_pending = False

    def warn(self, name: str, detail: str | None) -> None:
        """Set (detail) or clear (None) a warning: shown, no state change (joystick lost, ...)."""
        if detail is None:
            self.warnings.pop(name, None)
        else:
            self.warnings[name] = detail

    # ------------------------------------------------------------------ the tick
    def step(self, t_s: float, cueing_ref=None, cueing_faded_out: bool = True,
             supply_gauge_pa: float | None = None, sensors_ok: bool = True) -> SupervisorOutput:
        """One tick: the transitions due at ``t_s``, then the reference the controllers follow.
        ``cueing_ref``: the cueing's :class:`PoseReference`, or any four (6,) arrays (pose and its
        first three derivatives)."""
        p = self.params
        st = self.state
        if self.open_loop and self._open_loop_until is not None and t_s >= self._open_loop_until:
            self._end_open_loop(t_s, f"time bound {self.open_loop_max_s:g} s elapsed")
            st = self.state
        if st is State.PRESSURISING:
            if supply_gauge_pa is not None and supply_gauge_pa >= p.supply_ok_gauge_pa and sensors_ok:
                if self._supply_ok_since is None:
                    self._supply_ok_since = t_s
                if t_s - self._supply_ok_since >= p.pressurise_settle_s:
                    x0 = self._ref[0]
                    if np.max(np.abs(x0 - self.geom.neutral_pose)) <= 5e-3:
                        # found held at neutral (e.g. the bridge restarted while the node held it)
                        self._go(t_s, State.NEUTRAL, f"supply at {supply_gauge_pa / 1e5:.2f} bar gauge; found at neutral")
                    elif np.max(np.abs(x0 - self.park)) > 5e-3:
                        # the platform was not found parked at power-up: a bounded C3 move there first
                        self._plan(t_s, self.park, "move")
                        self._go(t_s, State.PARKING, f"supply at {supply_gauge_pa / 1e5:.2f} bar gauge; found "
                                 f"at height {-x0[2]:.3f} m, not parked: moving to the park pose")
                    else:
                        self._go(t_s, State.PARKED, f"supply at {supply_gauge_pa / 1e5:.2f} bar gauge, sensors valid")
            else:
                self._supply_ok_since = None
        elif st is State.RAISING and self._move is not None and self._move.done(t_s):
            self._move = None
            self._go(t_s, State.NEUTRAL, "raised to neutral")
        elif st is State.PARKING:
            if self._pending == "park" and cueing_faded_out:
                self._pending = None
                self._plan(t_s, self.park, "move")
            elif self._pending is None and self._move is not None and self._move.done(t_s):
                self._move = None
                self._go(t_s, State.PARKED, "parked")
        elif st in (State.FAULT_DESCENT,) and self._move is not None and self._move.done(t_s):
            self._move = None
            self._go(t_s, State.PARKED, "descent complete; faults latched: " + ", ".join(self.faults))
        elif st is State.ESTOP and self._move is not None and self._move.done(t_s):
            self._move = None
            self.log.append(Transition(t_s, "estop", "estop", "e-stop descent complete; reset to continue"))
        st = self.state
        use_cueing = st is State.ENGAGED or (st is State.PARKING and self._pending == "park")
        shared = False
        if use_cueing and cueing_ref is not None:
            ref = tuple(cueing_ref)
            if type(cueing_ref) is PoseReference and not any(a.flags.writeable for a in ref):
                shared = True  # the cueing's: read-only rows, shared as they are
            else:
                ref = tuple(np.asarray(a, dtype=float) for a in ref)
        elif self._move is not None:
            ref = self._move.sample(t_s)
        else:
            ref = (self._ref[0], np.zeros(6), np.zeros(6), np.zeros(6))
        self._ref = ref
        enabled = st not in (State.OFF, State.PRESSURISING)
        target = 1.0 if st is State.ENGAGED else 0.0
        # a PoseReference's rows are read-only (nobody can change them) and are handed on as they are;
        # the supervisor's own trajectory rows are copied, since the next tick overwrites them
        if not shared:
            ref = (ref[0].copy(), ref[1].copy(), ref[2].copy(), ref[3].copy())
        return SupervisorOutput(st, ref[0], ref[1], ref[2], ref[3], enabled, target,
                                use_cueing and cueing_ref is not None)

    # ------------------------------------------------------------------ views
    @property
    def at_rest(self) -> bool:
        """Parked, or e-stopped with the e-stop descent finished (nothing moves)."""
        if self.open_loop:
            return False
        return self.state is State.PARKED or (self.state is State.ESTOP and self._move is None) or \
            self.state in (State.OFF, State.PRESSURISING)

    def events(self, n: int = 8) -> tuple[str, ...]:
        """The last ``n`` transitions as lines (formatted again only when the log has changed: the
        dashboard's snapshot asks every few ticks)."""
        log = self.log
        last = log[-1] if log else None
        key = self._events_key
        if key is not None and key[0] == n and key[1] is last and key[2] == len(log):
            return self._events_lines
        self._events_lines = tuple(str(tr) for tr in list(log)[-n:])
        self._events_key = (n, last, len(log))
        return self._events_lines

    def fault_lines(self) -> tuple[str, ...]:
        return tuple(f"FAULT {k}: {v}" for k, v in self.faults.items()) + tuple(
            f"WARN {k}: {v}" for k, v in self.warnings.items())
