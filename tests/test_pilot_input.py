"""Pilot inputs: command validation, scripts (CSV), recorder round trip, virtual stick, keyboard, joystick."""

from __future__ import annotations

import logging
import math
import os
import threading

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from motionbridge.flightmodel import (
    InputRecorder, JoystickInput, JoystickParams, KeyboardInput, KeyboardParams, PilotCommand, ScriptError,
    ScriptedInput, VirtualStick,
)
from motionbridge.flightmodel.joystick import shape_axis, shape_throttle

TRIM = PilotCommand(pitch=0.0, roll=0.0, yaw=0.0, throttle=0.62, flaps=0, gear=0)


# ---------------------------------------------------------------- PilotCommand
@pytest.mark.parametrize("kw", [{"pitch": 1.01}, {"roll": -1.5}, {"yaw": float("nan")}, {"throttle": -0.1},
                                {"throttle": float("inf")}, {"flaps": 3}, {"gear": 2}, {"flaps": True}])
def test_command_rejects_out_of_range(kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        PilotCommand(**kw)


# ---------------------------------------------------------------- scripts
def write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_script_interpolates_holds_and_defaults(tmp_path):
    p = write(tmp_path, "t_s,pitch,flaps\n0,0,0\n1,1,1\n2,0.5,2\n")
    s = ScriptedInput.from_csv(p, TRIM)
    assert s.read(0.5).pitch == pytest.approx(0.5)
    assert s.read(1.5).pitch == pytest.approx(0.75)
    assert s.read(-1.0).pitch == 0.0 and s.read(9.0).pitch == 0.5   # holds before/after
    assert s.read(0.99).flaps == 0 and s.read(1.0).flaps == 1 and s.read(1.7).flaps == 1   # detents step
    c = s.read(0.3)
    assert c.throttle == 0.62 and c.roll == 0.0 and c.gear == 0   # columns left out hold the trim
    assert c.stamp_ns > 0 and s.end_s == 2.0


@pytest.mark.parametrize("text, match", [
    ("t_s,elevator\n0,0\n", "unknown column 'elevator'"),
    ("pitch\n0\n", "t_s column"),
    ("t_s,pitch\n0,0\n1,0\n1,0.5\n", "increase strictly"),
    ("t_s,pitch\n0,0\n2,0\n1,0.5\n", "increase strictly"),
    ("t_s,pitch\n0,1.5\n", "outside"),
    ("t_s,throttle\n0,-0.2\n", "outside"),
    ("t_s,flaps\n0,1.5\n", "whole number"),
    ("t_s,gear\n0,2\n", "outside"),
    ("t_s,pitch\n0,abc\n", "not a number"),
    ("t_s,pitch\n0\n", "fields"),
    ("t_s,pitch\n", "at least one data row"),
    ("", "empty"),
    ("t_s,pitch,pitch\n0,0,0\n", "twice"),
])
def test_bad_scripts_are_clear_errors(tmp_path, text, match):
    with pytest.raises(ScriptError, match=match):
        ScriptedInput.from_csv(write(tmp_path, text), TRIM)


def test_missing_script_file(tmp_path):
    with pytest.raises(ScriptError, match="cannot read"):
        ScriptedInput.from_csv(tmp_path / "none.csv", TRIM)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=8), st.floats(0.0, 1.0))
def test_interpolation_stays_within_row_values(values, frac):
    t = np.arange(len(values), dtype=float)
    s = ScriptedInput(t, {"pitch": np.array(values)}, TRIM)
    tq = frac * t[-1]
    i = min(int(tq), len(values) - 2)
    v = s.read(tq).pitch
    lo, hi = sorted((values[i], values[i + 1]))
    assert lo - 1e-12 <= v <= hi + 1e-12


def test_shipped_transport_delay_script_pulls_fully_aft_fast():
    from motionbridge.commands.fly import shipped_script

    s = ScriptedInput.from_csv(shipped_script("pull_aft"), TRIM)
    t = np.arange(0.0, s.end_s, 0.005)
    pitch = np.array([s.read(x).pitch for x in t])
    assert pitch.max() == 1.0 and pitch[0] == 0.0
    rise = t[np.argmax(pitch >= 1.0)] - t[np.argmax(pitch > 0.0)]
    assert rise <= 0.1    # "as fast as possible": full aft within a tenth of a second


def test_recorder_round_trip_replays_exactly(tmp_path):
    rng = np.random.default_rng(7)
    path = tmp_path / "rec.csv"
    cmds = []
    with InputRecorder(path) as rec:
        for k in range(50):
            c = PilotCommand(pitch=float(rng.uniform(-1, 1)), roll=float(rng.uniform(-1, 1)),
                             yaw=float(rng.uniform(-1, 1)), throttle=float(rng.uniform(0, 1)),
                             flaps=int(rng.integers(0, 3)), gear=int(rng.integers(0, 2)))
            rec.record(k / 120.0, c)
            cmds.append(c)
    replay = ScriptedInput.from_csv(path, PilotCommand())
    for k, c in enumerate(cmds):
        r = replay.read(k / 120.0)
        assert (r.pitch, r.roll, r.yaw, r.throttle, r.flaps, r.gear) == (c.pitch, c.roll, c.yaw, c.throttle,
                                                                        c.flaps, c.gear)
    with InputRecorder(tmp_path / "r2.csv") as rec:
        rec.record(1.0, TRIM)
        with pytest.raises(ValueError, match="increase"):
            rec.record(1.0, TRIM)


# ---------------------------------------------------------------- virtual stick
def test_virtual_stick_threads_and_validation():
    vs = VirtualStick(TRIM)
    with pytest.raises(ValueError, match="pitch"):
        vs.set(pitch=2.0)
    with pytest.raises(ValueError, match="unknown control"):
        vs.set(elevator=0.1)

    def mover(sign):
        for k in range(500):
            vs.set(pitch=sign * (k % 10) / 10.0, roll=-sign * 0.5)

    threads = [threading.Thread(target=mover, args=(s,)) for s in (1.0, -1.0)]
    for th in threads:
        th.start()
    seen = [vs.read(0.0) for _ in range(500)]
    for th in threads:
        th.join()
    # every read is a consistent command from one writer (roll sign matches pitch sign or pitch is 0)
    for c in seen:
        assert c.pitch == 0.0 or math.copysign(1, c.pitch) == -math.copysign(1, c.roll) or c.roll == 0.0
    first = vs.read(0.0).stamp_ns
    vs.centre()
    c = vs.read(1.0)
    assert (c.pitch, c.roll, c.yaw) == (0.0, 0.0, 0.0) and c.throttle == 0.62 and c.stamp_ns >= first


# ---------------------------------------------------------------- keyboard
def test_keyboard_rates_centring_and_detents():
    kb = KeyboardInput(KeyboardParams(rate_per_s=2.0, centre_rate_per_s=4.0, throttle_rate_per_s=0.5), TRIM)
    kb.read(0.0)
    kb.key_down("down")             # stick aft
    assert kb.read(0.25).pitch == pytest.approx(0.5)
    assert kb.read(1.0).pitch == 1.0   # clipped
    kb.key_up("down")
    assert kb.read(1.125).pitch == pytest.approx(0.5)
    assert kb.read(2.0).pitch == 0.0   # centred
    kb.key_down("page_up")
    assert kb.read(2.2).throttle == pytest.approx(0.72)
    kb.key_up("page_up")
    assert kb.read(5.0).throttle == pytest.approx(0.72)   # the throttle holds
    kb.key_down("f"); kb.key_down("f"); kb.key_down("f")
    assert kb.read(5.1).flaps == 2
    kb.key_down("g")
    assert kb.read(5.2).gear == 1
    with pytest.raises(ValueError, match="unknown key"):
        kb.key_down("q")


# ---------------------------------------------------------------- joystick
class FakeStick:
    def __init__(self, axes, buttons=8):
        self.axes = list(axes)
        self.buttons = [0] * buttons

    def get_numaxes(self):
        return len(self.axes)

    def get_numbuttons(self):
        return len(self.buttons)

    def get_axis(self, i):
        return self.axes[i]

    def get_button(self, i):
        return self.buttons[i]

    def get_name(self):
        return "Fake Stick"


class FakeBackend:
    def __init__(self, dev=None):
        self.dev = dev

    def poll(self):
        pass

    def device(self, index):
        return self.dev if index == 0 else None


def test_shape_axis_dead_zone_inversion_calibration():
    assert shape_axis(0.03, (-1, 0, 1), 0.05, False) == 0.0
    assert shape_axis(1.0, (-1, 0, 1), 0.05, False) == 1.0
    assert shape_axis(0.525, (-1, 0, 1), 0.05, False) == pytest.approx(0.5)
    assert shape_axis(0.5, (-1, 0, 1), 0.0, True) == -0.5
    # an off-centre stick calibrated: centre 0.1 reads 0, 0.8 reads full
    assert shape_axis(0.1, (-0.9, 0.1, 0.8), 0.0, False) == 0.0
    assert shape_axis(0.8, (-0.9, 0.1, 0.8), 0.0, False) == 1.0
    assert shape_axis(-0.9, (-0.9, 0.1, 0.8), 0.0, False) == -1.0
    assert shape_axis(float("nan"), (-1, 0, 1), 0.05, False) == 0.0
    assert shape_throttle(-1.0, (-1, 0, 1), True) == 1.0 and shape_throttle(1.0, (-1, 0, 1), True) == 0.0


@settings(max_examples=80, deadline=None, derandomize=True)
@given(st.floats(-2.0, 2.0), st.floats(0.0, 0.4), st.booleans())
def test_shape_axis_is_bounded_and_monotone(raw, dz, inv):
    a = shape_axis(raw, (-1.0, 0.0, 1.0), dz, inv)
    b = shape_axis(raw + 0.01, (-1.0, 0.0, 1.0), dz, inv)
    assert -1.0 <= a <= 1.0
    assert (b >= a) if not inv else (b <= a)


def test_joystick_mapping_buttons_and_disconnect_warns(caplog):
    dev = FakeStick([0.2, 0.6, -1.0, -0.4])   # roll, pitch (aft +), throttle (forward -1), yaw
    backend = FakeBackend(dev)
    js = JoystickInput(JoystickParams(dead_zone=0.0), backend, TRIM)
    c = js.read(0.0)
    assert js.connected and (c.pitch, c.roll, c.yaw, c.throttle) == (0.6, 0.2, -0.4, 1.0)
    dev.buttons[5] = 1
    assert js.read(0.1).flaps == 1
    assert js.read(0.2).flaps == 1          # held: no repeat
    dev.buttons[5] = 0
    js.read(0.3)
    dev.buttons[5] = 1
    assert js.read(0.4).flaps == 2
    dev.buttons[6] = 1
    assert js.read(0.5).gear == 1
    backend.dev = None                      # unplugged
    with caplog.at_level(logging.WARNING, logger="motionbridge.flightmodel.joystick"):
        c = js.read(0.6)
        js.read(0.7)
    assert not js.connected and js.disconnects == 1
    assert (c.pitch, c.roll, c.yaw) == (0.0, 0.0, 0.0) and c.throttle == 1.0 and c.flaps == 2
    assert sum("disconnected" in r.message for r in caplog.records) == 1   # warns once
    backend.dev = dev                       # plugged back in (hot-plug)
    assert js.read(0.8).pitch == 0.6 and js.connected


def test_no_joystick_at_start_warns_and_centres(caplog):
    with caplog.at_level(logging.WARNING, logger="motionbridge.flightmodel.joystick"):
        c = JoystickInput(JoystickParams(), FakeBackend(None), TRIM).read(0.0)
    assert (c.pitch, c.roll, c.yaw) == (0.0, 0.0, 0.0)
    assert any("no joystick" in r.message for r in caplog.records)


def test_pygame_backend_with_sdl_dummy_driver(monkeypatch, caplog):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    import pygame

    from motionbridge.flightmodel.joystick import PygameBackend

    backend = PygameBackend()
    try:
        js = JoystickInput(JoystickParams(index=63), backend, TRIM)   # no stick at index 63 on any machine
        with caplog.at_level(logging.WARNING, logger="motionbridge.flightmodel.joystick"):
            c = js.read(0.0)
        assert not js.connected and (c.pitch, c.roll, c.yaw) == (0.0, 0.0, 0.0)
    finally:
        pygame.display.quit()
        pygame.joystick.quit()
