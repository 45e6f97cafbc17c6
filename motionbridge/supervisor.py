"""The safety supervisor: who owns the platform's state, and the reference the controllers see.

States (DESIGN section 5): off -> pressurising -> parked -> raising -> neutral -> engaged ->
parking -> parked; any fault -> fault_descent -> parked (latched until ``reset``); e-stop from
anywhere -> estop (a controlled descent, then held parked until ``reset``).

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
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import cylinder_references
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


def park_pose(geom: PlatformGeometry, clearance_m: float) -> np.ndarray:
    """The neutral pose lowered until the shortest cylinder is ``clearance_m`` above its retracted stop."""
    z = np.zeros(6)

    def min_stroke(dz: float) -> float:
        x = geom.neutral_pose + np.array([0, 0, dz, 0, 0, 0])
        return float(np.min(cylinder_references(geom, x, z, z, z).stroke_m))

    if min_stroke(0.0) < clearance_m:
        raise ValueError(f"park clearance {clearance_m} m exceeds the neutral pose's shortest stroke")
    lo, hi = 0.0, 2.0  # dz > 0 lowers the platform (z down)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if min_stroke(mid) > clearance_m else (lo, mid)
    return geom.neutral_pose + np.array([0, 0, lo, 0, 0, 0])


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
        self.faults: dict[str, str] = {}  # latched faults: name -> detail
        self.warnings: dict[str, str] = {}
        self._move: Hermite7 | None = None
        self._ref = (self.park.copy(), np.zeros(6), np.zeros(6), np.zeros(6))
        self._pending: str | None = None  # "park" while the cueing fades out
        self._supply_ok_since: float | None = None
        self.refused: list[tuple[float, str, str]] = []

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
            cleared = ", ".join(self.faults) or "nothing"
            self.faults.clear()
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
        self._plan(t_s, self.park, "descent")
        self._go(t_s, State.ESTOP, reason)

    def fault(self, name: str, detail: str, t_s: float) -> None:
        """A monitor reports a fault: latch it and descend (once) from wherever the platform is."""
        first = name not in self.faults
        self.faults[name] = detail
        if self.state in (State.FAULT_DESCENT, State.ESTOP):
            return
        if self.state in (State.OFF, State.PRESSURISING, State.PARKED):
            if first:
                self.log.append(Transition(t_s, self.state.value, self.state.value, f"fault {name}: {detail}"))
            return
        self._pending = None
        self._plan(t_s, self.park, "descent")
        self._go(t_s, State.FAULT_DESCENT, f"fault {name}: {detail}")

    def warn(self, name: str, detail: str | None) -> None:
        """Set (detail) or clear (None) a warning: shown, no state change (joystick lost, ...)."""
        if detail is None:
            self.warnings.pop(name, None)
        else:
            self.warnings[name] = detail

    # ------------------------------------------------------------------ the tick
    def step(self, t_s: float, cueing_ref=None, cueing_faded_out: bool = True,
             supply_gauge_pa: float | None = None, sensors_ok: bool = True) -> SupervisorOutput:
        p = self.params
        st = self.state
        if st is State.PRESSURISING:
            if supply_gauge_pa is not None and supply_gauge_pa >= p.supply_ok_gauge_pa and sensors_ok:
                if self._supply_ok_since is None:
                    self._supply_ok_since = t_s
                if t_s - self._supply_ok_since >= p.pressurise_settle_s:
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
        if use_cueing and cueing_ref is not None:
            ref = tuple(np.asarray(a, dtype=float) for a in cueing_ref)
        elif self._move is not None:
            ref = self._move.sample(t_s)
        else:
            ref = (self._ref[0], np.zeros(6), np.zeros(6), np.zeros(6))
        self._ref = ref
        enabled = st not in (State.OFF, State.PRESSURISING)
        target = 1.0 if st is State.ENGAGED else 0.0
        return SupervisorOutput(st, ref[0].copy(), ref[1].copy(), ref[2].copy(), ref[3].copy(), enabled, target,
                                use_cueing and cueing_ref is not None)

    # ------------------------------------------------------------------ views
    @property
    def at_rest(self) -> bool:
        """Parked, or e-stopped with the e-stop descent finished (nothing moves)."""
        return self.state is State.PARKED or (self.state is State.ESTOP and self._move is None) or \
            self.state in (State.OFF, State.PRESSURISING)

    def events(self, n: int = 8) -> tuple[str, ...]:
        return tuple(str(tr) for tr in list(self.log)[-n:])

    def fault_lines(self) -> tuple[str, ...]:
        return tuple(f"FAULT {k}: {v}" for k, v in self.faults.items()) + tuple(
            f"WARN {k}: {v}" for k, v in self.warnings.items())
