"""The host: the flight model and the pilot's controls at the flight-model rate, sending one motion-input
message a frame to the motion computer (docs/motion-link.md), in a process of its own.

A real simulator centre splits the work this way: a host computer runs the flight model at its frame
rate and sends motion data to a separate motion computer that runs the 1 kHz servo loop with real-time
priority (docs/runtime.md). :class:`HostLoop` is one frame of that host (it knows nothing of processes
and is tested as is); :class:`HostProcess` runs it in a child process, paced on absolute deadlines,
with two channels to the motion computer (:class:`~motionbridge.io.channel.Channel`: no helper thread
in either process, nothing that blocks): operator commands in (the virtual stick, engine failures,
re-trim, the script's start), the aircraft's state out (what the dashboard shows of the aircraft, a few
times a second, and a start-up error as one line). Each frame's message carries the pilot input's ``perf_counter_ns`` stamp
(CLOCK_MONOTONIC, one clock for every process of the machine): the motion computer measures the
transport delay from the stick, across the link.

Optionally the host also sends each frame's state to a FlightGear visual slave (FGNetFDM, docs/fgnet.md)
with the platform's measured pose, which the motion computer writes into a shared array, removed
from the eye point.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from dataclasses import dataclass

import numpy as np

from motionbridge.errors import UserError
from motionbridge.flightmodel.errors import FlightModelError
from motionbridge.flightmodel.model import FlightModel
from motionbridge.flightmodel.params import flightmodel_params, pilot_input_params
from motionbridge.flightmodel.pilot_input import PilotSelector, ScriptedInput, VirtualStick
from motionbridge.flightmodel.scripted import DelayedScript, resolve_script
from motionbridge.io.channel import Channel
from motionbridge.io.motion_input import FLAG_FM_FAILED, FLAG_ON_GROUND, MotionInput
from motionbridge.latency import RampInput  # (imported here: an import in a frame would stall the host)
from motionbridge.snapshot import AircraftView

STATUS_PERIOD_S = 0.05  # the aircraft's state to the motion computer (the dashboard draws at 20-50 Hz)


@dataclass(frozen=True)
class HostStatus:
    """What the host tells the motion computer besides the motion (a few times a second)."""

    aircraft: AircraftView
    joystick_connected: bool
    frames_sent: int
    fm_failed: str | None
    trim_pitch: float          # the trimmed stick (the latency test's hold)
    late_frames: int           # frames that started more than one frame period late
    last_event: str            # the latest flight event's message ("" none yet)
    event_count: int


class HostLoop:
    """The flight model, the pilot's controls and the link's sender, one frame per :meth:`frame`."""

    def __init__(self, cfg, sender, *, start: str | None = None, script: str | None = None,
                 joystick: bool = True, visual=None, visual_remove_platform: bool = True) -> None:
        self.params = flightmodel_params(cfg)
        self.start_name = start
        self.fm = FlightModel(self.params)
        self.motion = self.fm.start(start)
        self.dt_s = self.params.dt_s
        trim = self.fm.trim_command
        self.virtual_stick = VirtualStick(trim)
        self.script = None
        if script:
            self.script = DelayedScript(ScriptedInput.from_csv(resolve_script(script), trim), trim)
            self.pilot = self.script
        else:
            stick = None
            if joystick:
                try:
                    from motionbridge.flightmodel.joystick import JoystickInput

                    stick = JoystickInput(pilot_input_params(cfg).joystick, initial=trim)
                except Exception as exc:  # no SDL joystick subsystem: the virtual stick remains
                    print(f"motionbridge host: joystick unavailable ({exc}); using the dashboard's virtual stick",
                          file=sys.stderr)
            self.pilot = PilotSelector(stick, self.virtual_stick)
        self.sender = sender
        self.visual = visual
        self.visual_remove_platform = visual_remove_platform
        self.seq = 0
        self.t_s = 0.0  # the host's time since its start (the flight model's frames)
        self.fm_failed: str | None = None
        self._ramp_base = None  # the pilot while the delay test's ramp replaces it
        self.frames_sent = 0
        self.late_frames = 0
        self._stamp_ns = 0

    # ------------------------------------------------------------------ commands
    def command(self, kind: str, value=None) -> str | None:
        """An operator's command for the aircraft (returns a refusal reason or None)."""
        try:
            if kind == "stick":
                self.virtual_stick.set(**dict(value))
            elif kind == "engine":
                side, action = value["side"], value["action"]
                if action not in ("fail", "feather", "restore"):
                    return f"engine: action must be fail, feather or restore, got {action!r}"
                if action == "restore":
                    self.fm.restore_engine(side)
                else:
                    self.fm.fail_engine(side, feather=action == "feather")
            elif kind == "retrim":
                self.retrim()
            elif kind == "trim_stick":  # the stick back to the trim (between delay tests)
                trim = self.fm.trim_command
                self.virtual_stick.set(pitch=trim.pitch, roll=trim.roll, yaw=trim.yaw, throttle=trim.throttle)
            elif kind == "pilot_ramp":  # the pilot-style delay test: full aft from the trim, from a wall-clock moment
                if self._ramp_base is None:
                    self._ramp_base = self.pilot
                t0 = self.t_s + (int(value["start_ns"]) - time.perf_counter_ns()) * 1e-9
                self.pilot = RampInput(self._ramp_base, self.fm.trim_command, t0, float(value["ramp_s"]))
            elif kind == "pilot_ramp_end":
                if self._ramp_base is not None:
                    self.pilot, self._ramp_base = self._ramp_base, None
            elif kind == "script_start":
                if self.script is not None:
                    self.script.start(self.t_s)
            else:
                return f"unknown host command {kind!r}"
        except (KeyError, TypeError, ValueError) as exc:
            return f"{kind}: {exc}"
        return None

    def retrim(self) -> None:
        """The flight model again from its trimmed initial condition."""
        self.fm = FlightModel(self.params)
        self.motion = self.fm.start(self.start_name)
        trim = self.fm.trim_command
        self.virtual_stick.set(pitch=trim.pitch, roll=trim.roll, yaw=trim.yaw, throttle=trim.throttle)
        self.fm_failed = None

    # ------------------------------------------------------------------ one frame
    def frame(self, platform_pose=None) -> MotionInput:
        """Read the pilot, step the flight model one frame, send its motion (and the visual's packet)."""
        cmd = self.pilot.read(self.t_s)
        self._stamp_ns = cmd.stamp_ns or time.perf_counter_ns()
        flags = 0
        if self.fm_failed is None:
            try:
                self.motion = self.fm.step(cmd)
            except FlightModelError as exc:  # the motion computer faults on the flag (controlled descent)
                self.fm_failed = str(exc)
        if self.fm_failed is not None:
            flags |= FLAG_FM_FAILED
        m = self.motion
        if m.on_ground:
            flags |= FLAG_ON_GROUND
        self.seq += 1
        self.t_s += self.dt_s
        mi = MotionInput(self.t_s, self.seq, np.asarray(m.f_pilot_B_mps2, dtype=float),
                         np.asarray(m.omega_B_radps, dtype=float), np.asarray(m.omega_d1_B_radps2, dtype=float),
                         np.asarray(m.euler_rad, dtype=float), float(m.g_local_mps2), flags, self._stamp_ns)
        self.sender.send(mi)
        self.frames_sent += 1
        if self.visual is not None:  # the out-the-window picture, for a world-fixed screen without the platform's rotation
            remove = platform_pose is not None and self.visual_remove_platform
            self.visual.send(self.fm.aircraft_state(), np.asarray(platform_pose)[3:6] if remove else None)
        return mi

    def status(self) -> HostStatus:
        m = self.motion
        cmd = self.pilot.read(self.t_s)
        aircraft = AircraftView(
            ias_mps=m.ias_mps, altitude_m=m.altitude_m, euler_rad=np.asarray(m.euler_rad, dtype=float),
            load_factor=m.load_factor, stick=np.array([cmd.pitch, cmd.roll, cmd.yaw]), throttle=cmd.throttle,
            f_pilot_B_mps2=np.asarray(m.f_pilot_B_mps2, dtype=float),
            omega_B_radps=np.asarray(m.omega_B_radps, dtype=float),
            flight_events=tuple(f"{e.t_s:.1f} s {e.message}" for e in self.fm.events[-6:]))
        last = self.fm.last_event
        return HostStatus(aircraft, bool(getattr(self.pilot, "connected", False)), self.frames_sent, self.fm_failed,
                          float(self.fm.trim_command.pitch), self.late_frames,
                          last.message if last is not None else "", self.fm.event_count)

    def close(self) -> None:
        for part in (self.sender, self.visual):
            close = getattr(part, "close", None)
            if close is not None:
                close()


def _child(cfg, link, key, start, script, joystick, visual_addr, visual_remove_platform, realtime, commands, status,
           pose, stop) -> None:
    """The host process: :class:`HostLoop` on absolute deadlines of the flight model's period."""
    sys.stdout = sys.stderr  # the parent's standard output is its own (``run --json`` prints one object there)
    try:
        from motionbridge.io.motion_link import MotionLinkSender

        visual = None
        if visual_addr is not None:
            from motionbridge.io.fgnet import FgnetVisualSender

            visual = FgnetVisualSender(visual_addr)
        loop = HostLoop(cfg, MotionLinkSender(link, key=key), start=start, script=script, joystick=joystick,
                        visual=visual, visual_remove_platform=visual_remove_platform)
        if realtime:  # a priority below the motion computer's ([host_realtime]); refusals are one line each
            from motionbridge.realtime import apply_realtime, settings_from_config

            for line in apply_realtime(settings_from_config(cfg, "host_realtime")).warnings:
                print(f"motionbridge host: {line}", file=sys.stderr, flush=True)
    except Exception as exc:  # reported to the parent as one line
        status.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    status.send(("status", loop.status()))  # the first status says the host is ready
    period_ns = int(round(loop.dt_s * 1e9))
    status_every = max(1, int(round(STATUS_PERIOD_S / loop.dt_s)))
    clock = time.perf_counter_ns
    t0 = clock()
    k = 0
    try:
        while not stop.is_set():
            deadline = t0 + k * period_ns
            now = clock()
            if now < deadline:
                # the host is not the real-time loop: it sleeps (its CPU is shared with the dashboard); the
                # frame's lateness adds to the transport delay, which the stamps measure
                time.sleep((deadline - now) * 1e-9)
            elif now - deadline > period_ns:
                loop.late_frames += 1
                if now - deadline > 10 * period_ns:  # a long stall: resume on a fresh time base, do not race
                    t0, k = now, 0
                    deadline = now
            while (cmd := commands.recv()) is not None:
                kind, value = cmd
                reason = loop.command(kind, value)
                if reason is not None:
                    print(f"motionbridge host: {reason}", file=sys.stderr, flush=True)
            p = np.frombuffer(pose, dtype=np.float64) if pose is not None else None
            loop.frame(None if p is None or not np.all(np.isfinite(p)) else p.copy())
            k += 1
            if k % status_every == 0:
                status.send(("status", loop.status()))  # dropped when the motion computer is behind
    except KeyboardInterrupt:
        pass
    finally:
        loop.close()


class HostProcess:
    """A :class:`HostLoop` in a child process (see the module docstring)."""

    def __init__(self, cfg, link: tuple[str, int], *, key: bytes | None = None, start: str | None = None,
                 script: str | None = None, joystick: bool = True, visual: tuple[str, int] | None = None,
                 visual_remove_platform: bool = True, realtime: bool = False):
        ctx = mp.get_context("spawn")
        self._commands = Channel("host commands")
        self._status = Channel("host status")
        self._stop = ctx.Event()
        # the platform's measured pose for the visual's eye point (written by the motion computer)
        self.pose = ctx.RawArray("d", 6)
        np.frombuffer(self.pose, dtype=np.float64)[:] = np.nan
        self._proc = ctx.Process(target=_child, name="motionbridge-host", daemon=True,
                                 args=(cfg, link, key, start, script, joystick, visual, visual_remove_platform,
                                       realtime, self._commands, self._status, self.pose, self._stop))
        self.status: HostStatus | None = None
        self.commands_dropped = 0

    def start(self, timeout_s: float = 60.0) -> None:
        self._proc.start()
        t_end = time.monotonic() + timeout_s
        while True:  # its first message: its status (ready) or the error it could not start with
            msg = self._status.wait(0.1)
            if msg is not None:
                kind, value = msg
                if kind == "error":
                    raise UserError(f"the host did not start: {value}")
                self.status = value
                break
            if not self._proc.is_alive():
                raise UserError(f"the host did not start (exit code {self._proc.exitcode})")
            if time.monotonic() > t_end:
                raise UserError(f"the host did not start within {timeout_s:.0f} s")
        self.poll_status()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    @property
    def alive(self) -> bool:
        return self._proc.is_alive()

    def send(self, kind: str, value=None) -> str | None:
        """Forward an operator's command to the host (never blocks: a full channel drops and counts it)."""
        if not self._commands.send((kind, value)):
            self.commands_dropped += 1
            return f"{kind}: the host is not taking commands (its channel is full)"
        return None

    def poll_status(self) -> HostStatus | None:
        """The newest status the host sent (never blocks)."""
        while (msg := self._status.recv()) is not None:
            kind, value = msg
            if kind == "status":
                self.status = value
        return self.status

    def set_platform_pose(self, pose) -> None:
        np.frombuffer(self.pose, dtype=np.float64)[:] = pose

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        self._commands.close()
        self._status.close()
