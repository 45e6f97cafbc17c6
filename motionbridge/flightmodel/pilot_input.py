"""Pilot inputs: one interface (:class:`PilotInput`) for joystick, keyboard, dashboard stick and scripts.

Sign conventions (the project's conventions page): ``pitch`` +1 is the stick fully aft (nose up),
``roll`` +1 the stick fully right (right wing down), ``yaw`` +1 the right pedal fully forward (nose
right); ``throttle`` 0..1 is the power lever of both engines, ``throttle_left`` /
``throttle_right`` (None: follow ``throttle``) each engine's own lever, ``flaps`` 0/1/2 = UP/APP/LDG,
``gear`` 0 up / 1 down. ``fail_left`` / ``fail_right`` are the instructor's engine failures (an
instructor input, carried with the pilot's so that scripts, recordings and the dashboard stick
hold them at a time): 0 the engine runs, 1 it has failed and its propeller windmills (the governor
still holds the lever's rpm: fine pitch, the drag FAR 23.149 assumes for V_MC), 2 failed and the
propeller feathered (the DA42's engine master off feathers it). The flight model maps these onto JSBSim's own signs in one place
(:func:`motionbridge.flightmodel.model.jsbsim_controls`).

Scripts and recordings share one CSV format: a header row with ``t_s`` (seconds, strictly increasing)
and any of ``pitch, roll, yaw, throttle, throttle_left, throttle_right, flaps, gear, fail_left,
fail_right``. Continuous columns interpolate linearly between rows; ``flaps``, ``gear`` and the
failures are detents and step at the row where they change. ``throttle`` sets both levers, and
``throttle_left`` / ``throttle_right`` (where given) override it for one engine. Before the first row
the first row's values hold, after the last row the last row's. A column left out holds the trimmed
value of the flight model (``defaults``). :class:`InputRecorder` writes every column, so a recording
replays exactly with :class:`ScriptedInput`.
"""

from __future__ import annotations

import abc
import csv
import math
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from motionbridge.flightmodel.errors import ScriptError
from motionbridge.flightmodel.params import KeyboardParams

AXES = ("pitch", "roll", "yaw")
CONTINUOUS = ("pitch", "roll", "yaw", "throttle", "throttle_left", "throttle_right")
DISCRETE = ("flaps", "gear", "fail_left", "fail_right")
# engine failure states (fail_left / fail_right)
ENGINE_RUNNING, ENGINE_FAILED, ENGINE_FEATHERED = 0, 1, 2
_RANGES = {"throttle": (0.0, 1.0), "throttle_left": (0.0, 1.0), "throttle_right": (0.0, 1.0),
           "gear": (0.0, 1.0), "flaps": (0.0, 2.0), "fail_left": (0.0, 2.0), "fail_right": (0.0, 2.0)}
COLUMNS = ("t_s",) + CONTINUOUS + DISCRETE


@dataclass(frozen=True)
class PilotCommand:
    """One sample of the pilot's controls (normalised) and when it was taken (``perf_counter_ns``)."""

    pitch: float = 0.0
    roll: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.0
    flaps: int = 0
    gear: int = 1
    stamp_ns: int = 0
    throttle_left: float | None = None    # None: the left engine follows ``throttle``
    throttle_right: float | None = None
    fail_left: int = ENGINE_RUNNING       # ENGINE_RUNNING, ENGINE_FAILED (windmilling), ENGINE_FEATHERED
    fail_right: int = ENGINE_RUNNING

    def __post_init__(self):
        for name in AXES:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and -1.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a finite number in [-1, 1], got {v!r}")
        t = self.throttle
        if not (isinstance(t, (int, float)) and math.isfinite(t) and 0.0 <= t <= 1.0):
            raise ValueError(f"throttle must be a finite number in [0, 1], got {t!r}")
        if self.flaps not in (0, 1, 2) or isinstance(self.flaps, bool):
            raise ValueError(f"flaps must be 0, 1 or 2, got {self.flaps!r}")
        if self.gear not in (0, 1) or isinstance(self.gear, bool):
            raise ValueError(f"gear must be 0 or 1, got {self.gear!r}")
        for name in ("throttle_left", "throttle_right"):
            t = getattr(self, name)
            if t is not None and not (isinstance(t, (int, float)) and math.isfinite(t) and 0.0 <= t <= 1.0):
                raise ValueError(f"{name} must be None or a finite number in [0, 1], got {t!r}")
        for name in ("fail_left", "fail_right"):
            v = getattr(self, name)
            if v not in (0, 1, 2) or isinstance(v, bool):
                raise ValueError(f"{name} must be 0 (running), 1 (failed, windmilling) or 2 (failed, "
                                 f"feathered), got {v!r}")

    @property
    def throttles(self) -> tuple[float, float]:
        """(left, right) power levers: each engine's own lever where set, else ``throttle``."""
        t = self.throttle
        return (t if self.throttle_left is None else self.throttle_left,
                t if self.throttle_right is None else self.throttle_right)

    @property
    def failures(self) -> tuple[int, int]:
        """(left, right) engine failure states."""
        return self.fail_left, self.fail_right

    def restamped(self, stamp_ns: int | None = None) -> "PilotCommand":
        return replace(self, stamp_ns=time.perf_counter_ns() if stamp_ns is None else stamp_ns)


class PilotInput(abc.ABC):
    """A source of pilot commands. ``read(t_s)`` returns the command valid at simulation time t_s."""

    @abc.abstractmethod
    def read(self, t_s: float) -> PilotCommand:
        """The current command (never raises for a device problem: it warns and centres instead)."""

    def close(self) -> None:
        """Release the device (no-op by default)."""


# ---------------------------------------------------------------- scripted input
def _parse_number(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ScriptError(f"{where}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ScriptError(f"{where}: must be finite, got {text!r}")
    return v


class ScriptedInput(PilotInput):
    """Replays a manoeuvre table (see the module docstring for the format and the rules)."""

    def __init__(self, t_s: np.ndarray, columns: Mapping[str, np.ndarray], defaults: PilotCommand,
                 source: str = "<table>"):
        self.source = source
        self.t_s = np.asarray(t_s, dtype=float)
        if self.t_s.ndim != 1 or self.t_s.size == 0:
            raise ScriptError(f"{source}: needs at least one data row")
        if not np.all(np.isfinite(self.t_s)) or self.t_s[0] < 0.0:
            raise ScriptError(f"{source}: t_s must be finite and start at or after 0, got {self.t_s[0]!r}")
        steps = np.diff(self.t_s)
        if np.any(steps <= 0.0):
            i = int(np.argmax(steps <= 0.0)) + 1
            raise ScriptError(f"{source}: t_s must increase strictly; row {i + 1} has t_s={self.t_s[i]!r} "
                              f"after {self.t_s[i - 1]!r}")
        unknown = sorted(set(columns) - set(COLUMNS))
        if unknown:
            raise ScriptError(f"{source}: unknown column {unknown[0]!r}; allowed: {', '.join(COLUMNS)}")
        self.columns = {k: np.asarray(v, dtype=float) for k, v in columns.items() if k != "t_s"}
        for name, values in self.columns.items():
            if values.shape != self.t_s.shape:
                raise ScriptError(f"{source}: column {name!r} has {values.size} values for {self.t_s.size} rows")
            lo, hi = (-1.0, 1.0) if name in AXES else _RANGES[name]
            bad = np.flatnonzero(~np.isfinite(values) | (values < lo) | (values > hi))
            if bad.size:
                i = int(bad[0])
                raise ScriptError(f"{source}: row {i + 2}, column {name!r}: {values[i]!r} is outside [{lo:g}, {hi:g}]")
            if name in DISCRETE and np.any(values != np.round(values)):
                i = int(np.flatnonzero(values != np.round(values))[0])
                raise ScriptError(f"{source}: row {i + 2}, column {name!r}: must be a whole number, got {values[i]!r}")
        self.defaults = defaults

    @classmethod
    def from_csv(cls, path: str | Path, defaults: PilotCommand) -> "ScriptedInput":
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ScriptError(f"script {str(p)!r}: cannot read ({exc.strerror or exc})") from None
        rows = [r for r in csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#"))]
        if not rows:
            raise ScriptError(f"{p}: empty file (needs a header row with t_s)")
        header = [h.strip() for h in rows[0]]
        if "t_s" not in header:
            raise ScriptError(f"{p}: header must name a t_s column, got {header!r}")
        unknown = [h for h in header if h not in COLUMNS]
        if unknown:
            raise ScriptError(f"{p}: unknown column {unknown[0]!r}; allowed: {', '.join(COLUMNS)}")
        if len(set(header)) != len(header):
            raise ScriptError(f"{p}: a column appears twice in the header {header!r}")
        data = {h: [] for h in header}
        for n, row in enumerate(rows[1:], start=2):
            if len(row) != len(header):
                raise ScriptError(f"{p}: row {n} has {len(row)} fields, the header {len(header)}")
            for h, cell in zip(header, row):
                data[h].append(_parse_number(cell.strip(), f"{p}: row {n}, column {h!r}"))
        t = np.array(data.pop("t_s"))
        return cls(t, {k: np.array(v) for k, v in data.items()}, defaults, source=str(p))

    @property
    def end_s(self) -> float:
        return float(self.t_s[-1])

    def with_defaults(self, defaults: PilotCommand) -> "ScriptedInput":
        return ScriptedInput(self.t_s, self.columns, defaults, self.source)

    def value(self, name: str, t_s: float) -> float | None:
        if name not in self.columns:
            v = getattr(self.defaults, name)
            return None if v is None else float(v)
        values = self.columns[name]
        if name in DISCRETE:
            i = int(np.searchsorted(self.t_s, t_s, side="right")) - 1
            return float(values[max(i, 0)])
        return float(np.interp(t_s, self.t_s, values))

    def read(self, t_s: float) -> PilotCommand:
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        return PilotCommand(
            pitch=self.value("pitch", t_s), roll=self.value("roll", t_s), yaw=self.value("yaw", t_s),
            throttle=self.value("throttle", t_s), flaps=int(self.value("flaps", t_s)),
            gear=int(self.value("gear", t_s)), stamp_ns=time.perf_counter_ns(),
            throttle_left=self.value("throttle_left", t_s), throttle_right=self.value("throttle_right", t_s),
            fail_left=int(self.value("fail_left", t_s)), fail_right=int(self.value("fail_right", t_s)))


class InputRecorder:
    """Writes pilot commands to the script CSV format (every column), so that they replay exactly."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._fh = self.path.open("w", encoding="utf-8", newline="")
        except OSError as exc:
            raise ScriptError(f"record file {str(self.path)!r}: cannot write ({exc.strerror or exc})") from None
        self._writer = csv.writer(self._fh)
        self._writer.writerow(COLUMNS)
        self._last_t: float | None = None

    def record(self, t_s: float, cmd: PilotCommand) -> None:
        if self._last_t is not None and t_s <= self._last_t:
            raise ValueError(f"record times must increase, got {t_s!r} after {self._last_t!r}")
        self._last_t = t_s
        left, right = cmd.throttles
        self._writer.writerow([repr(float(t_s)), repr(float(cmd.pitch)), repr(float(cmd.roll)),
                               repr(float(cmd.yaw)), repr(float(cmd.throttle)), repr(float(left)),
                               repr(float(right)), cmd.flaps, cmd.gear, cmd.fail_left, cmd.fail_right])

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RecordingInput(PilotInput):
    """Wraps any input and records what it reads (the recording replays with :class:`ScriptedInput`)."""

    def __init__(self, inner: PilotInput, recorder: InputRecorder):
        self.inner = inner
        self.recorder = recorder

    def read(self, t_s: float) -> PilotCommand:
        cmd = self.inner.read(t_s)
        self.recorder.record(t_s, cmd)
        return cmd

    def close(self) -> None:
        self.recorder.close()
        self.inner.close()


# ---------------------------------------------------------------- virtual stick (dashboard)
class VirtualStick(PilotInput):
    """A stick the dashboard moves: ``set(...)`` from any thread, ``read`` from the simulation thread.

    The stamp is the wall time of the last ``set`` (the moment of the pilot's input).
    """

    def __init__(self, initial: PilotCommand | None = None):
        self._lock = threading.Lock()
        self._cmd = (initial or PilotCommand()).restamped()

    def set(self, **fields) -> PilotCommand:
        allowed = {"pitch", "roll", "yaw", "throttle", "throttle_left", "throttle_right", "flaps", "gear",
                   "fail_left", "fail_right"}
        unknown = sorted(set(fields) - allowed)
        if unknown:
            raise ValueError(f"unknown control {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        with self._lock:
            self._cmd = replace(self._cmd, stamp_ns=time.perf_counter_ns(), **fields)  # validates
            return self._cmd

    def centre(self) -> PilotCommand:
        return self.set(pitch=0.0, roll=0.0, yaw=0.0)

    def read(self, t_s: float) -> PilotCommand:
        with self._lock:
            return self._cmd


# ---------------------------------------------------------------- keyboard
KEY_BINDINGS = {
    "up": ("pitch", -1.0),      # arrow up: stick forward (nose down), as in most simulators
    "down": ("pitch", +1.0),    # arrow down: stick aft
    "left": ("roll", -1.0),
    "right": ("roll", +1.0),
    "z": ("yaw", -1.0),
    "x": ("yaw", +1.0),
    "page_up": ("throttle", +1.0),
    "page_down": ("throttle", -1.0),
}
KEY_ACTIONS = {"f": "flaps_down", "shift+f": "flaps_up", "g": "gear_toggle"}


class KeyboardInput(PilotInput):
    """Keys held move the stick at ``rate_per_s``; released, stick and pedals centre; throttle holds.

    Feed it key events with :meth:`key_down` / :meth:`key_up` (names as in :data:`KEY_BINDINGS` and
    :data:`KEY_ACTIONS`); :meth:`handle_pygame_event` translates pygame KEYDOWN/KEYUP events.
    Time is the simulation time given to :meth:`read`.
    """

    def __init__(self, params: KeyboardParams | None = None, initial: PilotCommand | None = None):
        self.params = params or KeyboardParams()
        self._lock = threading.Lock()
        self._held: set[str] = set()
        self._cmd = initial or PilotCommand()
        self._t_last: float | None = None
        self._stamp_ns = time.perf_counter_ns()

    def key_down(self, name: str) -> None:
        with self._lock:
            self._stamp_ns = time.perf_counter_ns()
            if name in KEY_BINDINGS:
                self._held.add(name)
            elif name in KEY_ACTIONS:
                action = KEY_ACTIONS[name]
                c = self._cmd
                if action == "flaps_down":
                    self._cmd = replace(c, flaps=min(2, c.flaps + 1))
                elif action == "flaps_up":
                    self._cmd = replace(c, flaps=max(0, c.flaps - 1))
                else:
                    self._cmd = replace(c, gear=1 - c.gear)
            else:
                raise ValueError(f"unknown key {name!r}; bound: {', '.join(sorted(KEY_BINDINGS) + sorted(KEY_ACTIONS))}")

    def key_up(self, name: str) -> None:
        with self._lock:
            self._stamp_ns = time.perf_counter_ns()
            self._held.discard(name)

    def handle_pygame_event(self, event) -> None:
        import pygame  # only when a pygame window delivers the keys

        names = {pygame.K_UP: "up", pygame.K_DOWN: "down", pygame.K_LEFT: "left", pygame.K_RIGHT: "right",
                 pygame.K_z: "z", pygame.K_x: "x", pygame.K_PAGEUP: "page_up", pygame.K_PAGEDOWN: "page_down",
                 pygame.K_f: "f", pygame.K_g: "g"}
        if event.type not in (pygame.KEYDOWN, pygame.KEYUP) or event.key not in names:
            return
        name = names[event.key]
        if name == "f" and event.type == pygame.KEYDOWN and (event.mod & pygame.KMOD_SHIFT):
            name = "shift+f"
        if event.type == pygame.KEYDOWN:
            self.key_down(name)
        elif name in KEY_BINDINGS:
            self.key_up(name)

    def read(self, t_s: float) -> PilotCommand:
        with self._lock:
            dt = 0.0 if self._t_last is None else max(0.0, t_s - self._t_last)
            self._t_last = t_s
            c = self._cmd
            values = {"pitch": c.pitch, "roll": c.roll, "yaw": c.yaw, "throttle": c.throttle}
            driven = set()
            for key in self._held:
                name, direction = KEY_BINDINGS[key]
                rate = self.params.throttle_rate_per_s if name == "throttle" else self.params.rate_per_s
                values[name] += direction * rate * dt
                driven.add(name)
            for name in AXES:
                if name not in driven:
                    step = self.params.centre_rate_per_s * dt
                    v = values[name]
                    values[name] = 0.0 if abs(v) <= step else v - math.copysign(step, v)
            values = {k: min(1.0, max(-1.0 if k in AXES else 0.0, v)) for k, v in values.items()}
            self._cmd = replace(c, stamp_ns=self._stamp_ns, **values)
            return self._cmd


def iter_rows(inp: PilotInput, times_s: Iterable[float]):
    """(t_s, command) pairs of an input at the given times (a helper for tests and tools)."""
    for t in times_s:
        yield t, inp.read(t)


class PilotSelector(PilotInput):
    """The joystick while one is connected, else the dashboard's virtual stick."""

    def __init__(self, joystick, virtual):
        self.joystick = joystick
        self.virtual = virtual

    @property
    def connected(self) -> bool:
        return bool(self.joystick is not None and self.joystick.connected)

    def read(self, t_s: float) -> PilotCommand:
        if self.joystick is not None:
            cmd = self.joystick.read(t_s)
            if self.joystick.connected:
                return cmd
        return self.virtual.read(t_s)
