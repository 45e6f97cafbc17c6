"""Joystick input through pygame (SDL2): mapping, dead zone, inversion, calibration, hot-plug.

The device sits behind a tiny backend interface (:class:`JoystickBackend`) so that tests inject a fake
one; :class:`PygameBackend` is the real one (SDL's joystick subsystem; no window needed). Hot-plug:
each :meth:`JoystickInput.read` polls the backend; a joystick that appears is opened, one that vanishes
centres stick and pedals (the throttle holds its last value), logs a warning once and sets
:attr:`JoystickInput.connected` to False. Flaps and gear move on button presses (edges).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import replace
from typing import Protocol

from motionbridge.flightmodel.params import JoystickParams
from motionbridge.flightmodel.pilot_input import PilotCommand, PilotInput

log = logging.getLogger("motionbridge.flightmodel.joystick")


class JoystickDevice(Protocol):
    def get_numaxes(self) -> int: ...
    def get_numbuttons(self) -> int: ...
    def get_axis(self, i: int) -> float: ...
    def get_button(self, i: int) -> int: ...
    def get_name(self) -> str: ...


class JoystickBackend(Protocol):
    def poll(self) -> None:
        """Process pending device events (hot-plug)."""

    def device(self, index: int) -> JoystickDevice | None:
        """The joystick at ``index`` if connected, else None."""


class PygameBackend:
    """SDL2 joysticks through pygame; works headless (``SDL_VIDEODRIVER=dummy`` is not needed for joysticks)."""

    def __init__(self):
        import pygame

        self._pg = pygame
        pygame.joystick.init()
        if not pygame.display.get_init():
            # the event queue (hot-plug events) needs the video subsystem; the dummy driver is enough
            import os

            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            pygame.display.init()
        self._open: dict[int, object] = {}

    def poll(self) -> None:
        pg = self._pg
        for event in pg.event.get((pg.JOYDEVICEADDED, pg.JOYDEVICEREMOVED)):
            if event.type == pg.JOYDEVICEREMOVED:
                self._open = {i: j for i, j in self._open.items() if j.get_instance_id() != event.instance_id}
        pg.event.pump()

    def device(self, index: int):
        pg = self._pg
        if index >= pg.joystick.get_count():
            self._open.pop(index, None)
            return None
        joy = self._open.get(index)
        if joy is None:
            joy = pg.joystick.Joystick(index)
            self._open[index] = joy
        return joy if joy.get_init() else None


def shape_axis(raw: float, calibration: tuple[float, float, float], dead_zone: float, invert: bool) -> float:
    """Calibrated, dead-zoned, optionally inverted stick value in [-1, 1] from a raw axis reading.

    Calibration [min, centre, max] maps min -> -1, centre -> 0, max -> +1 piecewise linearly; the dead
    zone removes |x| < dead_zone and rescales the rest so that full travel still gives 1. A non-finite
    raw value reads as centre.
    """
    if not math.isfinite(raw):
        return 0.0
    lo, mid, hi = calibration
    x = (raw - mid) / (hi - mid) if raw >= mid else (raw - mid) / (mid - lo)
    x = max(-1.0, min(1.0, x))
    if abs(x) < dead_zone:
        x = 0.0
    else:
        x = math.copysign((abs(x) - dead_zone) / (1.0 - dead_zone), x)
    return -x if invert else x


def shape_throttle(raw: float, calibration: tuple[float, float, float], invert: bool) -> float:
    """Throttle lever 0..1 from a raw axis: calibration min -> 0, max -> 1 (inverted if asked)."""
    if not math.isfinite(raw):
        return 0.0
    lo, _, hi = calibration
    x = max(0.0, min(1.0, (raw - lo) / (hi - lo)))
    return 1.0 - x if invert else x


class JoystickInput(PilotInput):
    """Pilot input from a joystick; see the module docstring for hot-plug behaviour."""

    def __init__(self, params: JoystickParams | None = None, backend: JoystickBackend | None = None,
                 initial: PilotCommand | None = None):
        self.params = params or JoystickParams()
        self.backend = backend if backend is not None else PygameBackend()
        self._cmd = initial or PilotCommand()
        self._buttons: dict[int, int] = {}
        self.connected = False
        self.name: str | None = None
        self.disconnects = 0
        self._warned_absent = False

    def _axis(self, dev, index: int) -> float | None:
        if index < 0 or index >= dev.get_numaxes():
            return None
        return float(dev.get_axis(index))

    def _pressed(self, dev, index: int) -> bool:
        """True on the press edge of a button."""
        if index < 0 or index >= dev.get_numbuttons():
            return False
        now = int(bool(dev.get_button(index)))
        before = self._buttons.get(index, 0)
        self._buttons[index] = now
        return now == 1 and before == 0

    def read(self, t_s: float) -> PilotCommand:
        p = self.params
        self.backend.poll()
        dev = self.backend.device(p.index)
        stamp = time.perf_counter_ns()
        if dev is None:
            if self.connected:
                self.disconnects += 1
                log.warning("joystick %r (index %d) disconnected: stick and pedals centred, throttle held",
                            self.name, p.index)
            elif not self._warned_absent:
                log.warning("no joystick at index %d: stick and pedals centred until one is plugged in", p.index)
            self._warned_absent = True
            self.connected = False
            self._buttons.clear()
            self._cmd = replace(self._cmd, pitch=0.0, roll=0.0, yaw=0.0, stamp_ns=stamp)
            return self._cmd
        if not self.connected:
            self.connected = True
            self._warned_absent = False
            self.name = dev.get_name()
            log.info("joystick %r connected at index %d", self.name, p.index)
        c = self._cmd
        values = {}
        for name, axis, cal, inv in (("pitch", p.pitch_axis, p.pitch_calibration, p.pitch_invert),
                                     ("roll", p.roll_axis, p.roll_calibration, p.roll_invert),
                                     ("yaw", p.yaw_axis, p.yaw_calibration, p.yaw_invert)):
            raw = self._axis(dev, axis)
            values[name] = 0.0 if raw is None else shape_axis(raw, cal, p.dead_zone, inv)
        raw_t = self._axis(dev, p.throttle_axis)
        values["throttle"] = c.throttle if raw_t is None else shape_throttle(raw_t, p.throttle_calibration,
                                                                               p.throttle_invert)
        flaps, gear = c.flaps, c.gear
        if self._pressed(dev, p.flaps_down_button):
            flaps = min(2, flaps + 1)
        if self._pressed(dev, p.flaps_up_button):
            flaps = max(0, flaps - 1)
        if self._pressed(dev, p.gear_toggle_button):
            gear = 1 - gear
        self._cmd = PilotCommand(flaps=flaps, gear=gear, stamp_ns=stamp, **values)
        return self._cmd
