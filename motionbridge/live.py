"""The live system: the motion computer in this process, the host and the dashboard in their own.

:class:`LiveSystem` is what ``motionbridge run`` and ``motionbridge soak`` start (docs/runtime.md):

* the **motion computer**, this process: the bridge's 1 kHz tick (cueing, supervisor, servo, monitors,
  the CAN port and, on the embedded default, the simulated valve node and plant), its input only from
  a motion source (:class:`~motionbridge.host_link.LinkedSource`), pinned to its CPU with real-time
  priority, locked memory and the collector out of the loop (``[realtime]``, :mod:`motionbridge.realtime`);
* the **host** (``--source host``, the default): JSBSim and the pilot at the flight-model rate,
  one motion-link message a frame (:mod:`motionbridge.host`), or no host at all: FlightGear (or a JSBSim
  with a FLIGHTGEAR output) sends its native FDM (``--source fgnet``);
* the **dashboard** (:mod:`motionbridge.dashboard.process`).

The children run on the CPUs the motion computer leaves them. ``--source inprocess`` (and every
``--offline`` run) keeps the flight model in the bridge's own process: one process, no real-time split.
Stopping parks first, then stops the children.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from motionbridge.config import check_range, from_table, require, section
from motionbridge.errors import UserError
from motionbridge.io.net import parse_address

SOURCE_KINDS = ("host", "fgnet", "inprocess")


@dataclass(frozen=True)
class SourceSettings:
    """``[source]``: where the motion computer's input comes from (defaults/runtime.toml)."""

    kind: str = "host"
    listen: str = "127.0.0.1:5502"
    fgnet_listen: str = "127.0.0.1:5500"
    fgnet_rate_hz: float = 60.0
    visual: str = ""
    visual_remove_platform: bool = True

    def __post_init__(self) -> None:
        require(self.kind in SOURCE_KINDS, f"source.kind must be one of {', '.join(SOURCE_KINDS)}, got {self.kind!r}")
        check_range("source.fgnet_rate_hz", self.fgnet_rate_hz, 1.0, 1000.0)


def source_settings(cfg) -> SourceSettings:
    return from_table(SourceSettings, section(cfg, "source"), "source")


def pin_elsewhere(pid: int, cpu: int) -> list[int] | None:
    """Keep process ``pid`` off the motion computer's ``cpu`` (None if there is no other CPU)."""
    others = sorted(set(os.sched_getaffinity(0) | set(range(os.cpu_count() or 1))) - {cpu})
    if cpu < 0 or not others:
        return None
    try:
        os.sched_setaffinity(pid, others)
    except OSError as exc:
        print(f"motionbridge: could not keep process {pid} off CPU {cpu} ({exc.strerror})", file=sys.stderr)
        return None
    return others


class LiveSystem:
    """The processes of one live run (see the module docstring)."""

    def __init__(self, cfg, *, source: str | None = None, listen: str | None = None, key: bytes | None = None,
                 allow_unauthenticated: bool = False, start: str | None = None, script: str | None = None,
                 joystick: bool = True, bus_kind: str | None = None, channel: str | None = None,
                 external_plant: bool = False, seed: int = 1, operator_token: str | None = None,
                 dashboard: tuple[str, int] | None = ("127.0.0.1", 8080), visual: str | None = None,
                 realtime: bool = True) -> None:
        from motionbridge.realtime import settings_from_config

        self.cfg = cfg
        self.settings = source_settings(cfg)
        self.kind = source or self.settings.kind
        if self.kind not in SOURCE_KINDS:
            raise UserError(f"--source {self.kind!r}: one of {', '.join(SOURCE_KINDS)}")
        self.listen = listen
        self.key = key
        self.allow_unauthenticated = allow_unauthenticated
        self.start_name = start
        self.script = script
        self.joystick = joystick
        self.bus_kind, self.channel, self.external_plant, self.seed = bus_kind, channel, external_plant, seed
        self.operator_token = operator_token
        self.dashboard_at = dashboard
        self.visual = visual if visual is not None else (self.settings.visual or None)
        self.rt_settings = settings_from_config(cfg)
        self.use_realtime = realtime
        self.host = None
        self.dashboard = None
        self.bridge = None
        self.pilot_script = None  # the in-process script (DelayedScript), started at the engage
        self.rt_status = None
        self.children_cpus = None

    # ------------------------------------------------------------------ start
    def start(self) -> "LiveSystem":
        from motionbridge.runtime import Bridge

        source = None
        if self.kind == "host":
            source = self._host_source()
        elif self.kind == "fgnet":
            source = self._fgnet_source()
        self.bridge = Bridge(self.cfg, bus_kind=self.bus_kind, channel=self.channel, start=self.start_name,
                             plant_in_process=not self.external_plant, seed=self.seed,
                             operator_token=self.operator_token, source=source)
        if self.kind == "inprocess":
            self._inprocess_pilot()
        if self.dashboard_at is not None:
            from motionbridge.dashboard.process import DashboardProcess

            host, port = self.dashboard_at
            self.dashboard = DashboardProcess(self.cfg, host=host, port=port, operator_token=self.operator_token)
            self.dashboard.start()
            self.bridge.publishers.append(self.dashboard.publish)
            self.bridge.command_sources.append(self.dashboard.drain)
        if self.host is not None:
            self.bridge.publishers.append(self._pose_to_host)
        # the first ticks load every compiled function from numba's cache (a few hundred ms): run them
        # before the live loop's clock starts (the platform is off, pressurising: nothing moves)
        self.bridge.run_offline(0.05)
        if source is not None:  # the warm-up's long first ticks (and the frames that overflowed the socket's
            # buffer while the dashboard started) were no gaps or losses of the source's
            source.restart_gap_clock(forget=True)
        if self.use_realtime:
            self._realtime()
        return self

    def _host_source(self):
        from motionbridge.flightmodel.params import flightmodel_params
        from motionbridge.host import HostProcess
        from motionbridge.host_link import LinkedSource
        from motionbridge.io.motion_link import MotionLinkReceiver

        addr = parse_address(self.listen or self.settings.listen, 5502)
        receiver = MotionLinkReceiver(addr, key=self.key)
        visual = parse_address(self.visual, 5501) if self.visual else None
        try:
            self.host = HostProcess(self.cfg, receiver.address, key=self.key, start=self.start_name,
                                    script=self.script, joystick=self.joystick, visual=visual,
                                    visual_remove_platform=self.settings.visual_remove_platform,
                                    realtime=self.use_realtime)
            self.host.start()
        except BaseException:
            receiver.close()
            raise
        return LinkedSource("host", receiver, flightmodel_params(self.cfg).dt_s, host=self.host,
                            tick_s=1.0 / float(section(self.cfg, "runtime")["control_rate_hz"]))

    def _fgnet_source(self):
        from motionbridge.host_link import LinkedSource
        from motionbridge.io.fgnet import FgnetSource

        if self.script:
            raise UserError("--script needs the host (--source host): FlightGear's pilot flies FlightGear")
        addr = parse_address(self.listen or self.settings.fgnet_listen, 5500)
        receiver = FgnetSource(addr, rate_hz=self.settings.fgnet_rate_hz,
                               allow_unauthenticated=self.allow_unauthenticated)
        return LinkedSource("fgnet", receiver, 1.0 / self.settings.fgnet_rate_hz,
                            unauthenticated=receiver.unauthenticated_exposed,
                            tick_s=1.0 / float(section(self.cfg, "runtime")["control_rate_hz"]))

    def _inprocess_pilot(self) -> None:
        from motionbridge.flightmodel.pilot_input import PilotSelector, ScriptedInput
        from motionbridge.flightmodel.scripted import DelayedScript, resolve_script

        b = self.bridge
        trim = b.fm.trim_command
        if self.script:
            self.pilot_script = DelayedScript(ScriptedInput.from_csv(resolve_script(self.script), trim), trim)
            b.pilot = self.pilot_script
            return
        stick = None
        if self.joystick:
            try:
                from motionbridge.flightmodel.joystick import JoystickInput
                from motionbridge.flightmodel.params import pilot_input_params

                stick = JoystickInput(pilot_input_params(self.cfg).joystick, initial=trim)
            except Exception as exc:  # no SDL joystick subsystem here: the virtual stick remains
                print(f"motionbridge: joystick unavailable ({exc}); using the dashboard's virtual stick",
                      file=sys.stderr)
        b.pilot = PilotSelector(stick, b.virtual_stick)

    def _realtime(self) -> None:
        """Children off the motion computer's CPU, then this process real-time (children spawned first:
        they do not inherit the policy)."""
        from motionbridge.realtime import apply_realtime

        cpu = self.rt_settings.cpu
        for child in (self.host, self.dashboard):
            pid = getattr(child, "pid", None)
            if pid is not None:
                self.children_cpus = pin_elsewhere(pid, cpu)
        self.rt_status = apply_realtime(self.rt_settings)
        for line in self.rt_status.warnings:
            print(f"motionbridge: {line}", file=sys.stderr, flush=True)

    def _pose_to_host(self, snap) -> None:
        self.host.set_platform_pose(snap.pose_meas)

    # ------------------------------------------------------------------ the engage
    def start_script(self) -> None:
        """The scripted manoeuvre's time 0 (at the engage)."""
        if self.pilot_script is not None:
            self.pilot_script.start(self.bridge.t_s)
        elif self.host is not None and self.script:
            self.host.send("script_start")

    def waiter(self):
        """The live loop's wait(deadline_ns): ``[realtime] wait`` and its margins (motionbridge/pacing.py)."""
        from motionbridge.pacing import make_waiter

        st = self.rt_settings
        return make_waiter(st.wait, int(st.sleep_margin_us * 1e3), int(st.sleep_min_us * 1e3))

    # ------------------------------------------------------------------ the end
    def summary(self, final_state: str) -> dict:
        """The ``run --json`` object (docs/runtime.md)."""
        b = self.bridge
        src = b.source.summary() if b.source is not None else {"kind": "inprocess", "frames": b.fm_frames,
                                                               "lost": 0, "bad": 0, "max_gap_ms": 0.0}
        out = {
            "final_state": final_state,
            "faults": [f"{k}: {v}" for k, v in b.supervisor.faults.items()],
            "source": src,
            "overruns": {"late_over_1ms": b.late_over_1ms, "late_over_2ms": b.late_over_2ms,
                         "late_max_ms": b.late_max_us * 1e-3},
            "platform": {"max_abs_pose": [float(v) for v in b.max_abs_pose]},
        }
        if self.rt_status is not None:
            out["realtime"] = self.rt_status.as_dict()
        return out

    def close(self) -> None:
        try:
            if self.rt_status is not None and self.rt_status.shield is not None:
                from motionbridge.realtime import lift_shield

                lift_shield(self.rt_status.shield)  # the other processes may use the CPU again
            if self.dashboard is not None:
                self.dashboard.stop()
            if self.host is not None:
                self.host.stop()
        finally:
            if self.bridge is not None:
                self.bridge.close()

