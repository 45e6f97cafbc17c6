"""The motion computer's input from another process or machine: a motion source over UDP.

:class:`LinkedSource` is what the bridge's tick reads when it runs as the motion computer
(``Bridge(..., source=LinkedSource(...))``): a receiver of frames (the project's own host link,
:class:`~motionbridge.io.motion_link.MotionLinkReceiver`, or FlightGear's native FDM,
:class:`~motionbridge.io.fgnet.FgnetSource`), polled once per tick without blocking, and
:class:`~motionbridge.io.motion_hold.HeldMotion` between frames (no added frame of delay; a late frame
tolerated, a lost host latched as ``host_lost``). The motion computer never steps a flight model.

Commands meant for the aircraft (the dashboard's virtual stick, engine failures, re-trim, the script's
start) go to the host when there is one (:class:`~motionbridge.host.HostProcess`); from FlightGear they
are refused with one line: its pilot flies FlightGear. The aircraft's state for the dashboard comes from
the host's status messages, or from the frames themselves.
"""

from __future__ import annotations

import math

import numpy as np

from motionbridge.conventions import G0_MPS2
from motionbridge.io.motion_hold import LOST, HeldMotion, HoldParams
from motionbridge.io.motion_input import FLAG_FM_FAILED
from motionbridge.snapshot import AircraftView



class LinkedSource:
    """Frames from a receiver, held between frames (see the module docstring).

    ``kind``: "host" (our link) or "fgnet"; ``receiver``: has ``poll(now_ns) -> MotionInput | None`` (the
    newest frame that arrived by ``now_ns``) and the counters ``frames``, ``lost``, ``bad``,
    ``bad_by_reason``; ``frame_period_s``: the source's nominal frame period;
    ``host``: the :class:`~motionbridge.host.HostProcess` that commands go to (None: none);
    ``unauthenticated``: the source listens beyond loopback without authentication (shown in the status).
    """

    def __init__(self, kind: str, receiver, frame_period_s: float, host=None, hold: HoldParams | None = None,
                 unauthenticated: bool = False, tick_s: float = 1e-3) -> None:
        self.kind = kind
        self.receiver = receiver
        self.hold = HeldMotion(hold or HoldParams(frame_period_s=frame_period_s, tick_s=tick_s))
        self.host = host
        self.unauthenticated = unauthenticated
        self._out = np.zeros((4, 3))
        self.input_ns = 0
        self.frame_t_s = 0.0
        self.lost_reported = False

    # ------------------------------------------------------------------ every tick
    def poll(self, now_ns: int):
        """Take what arrived (never blocks); the newest frame that arrived, or None."""
        m = self.receiver.poll(now_ns)
        if m is not None:
            self.hold.update(m, now_ns)
            if not self.hold.host_lost:
                self.input_ns = m.input_stamp_ns or now_ns
                self.frame_t_s = m.t_s
        return m

    def restart_gap_clock(self, forget: bool = False) -> None:
        """Before a live loop: the time the caller was not polling is not a gap of the source's
        (``forget``: neither were the gaps so far, nor the frames lost while nobody read them: the start-up's)."""
        self.receiver.restart_gap_clock(forget)

    def block(self, now_ns: int) -> np.ndarray:
        """The cueing input (4, 3) now, with standard gravity (the cueing removes G0): a reused buffer."""
        b = self.hold.block(now_ns)
        out = self._out
        np.copyto(out, b)
        dg = self.hold.g_local_mps2 - G0_MPS2
        if dg != 0.0:  # f + (g_local - G0) e_g (flightmodel.motion.standard_gravity_correction_B_mps2)
            phi, theta = float(b[3, 0]), float(b[3, 1])
            ct = math.cos(theta)
            out[0, 0] += dg * -math.sin(theta)
            out[0, 1] += dg * math.sin(phi) * ct
            out[0, 2] += dg * math.cos(phi) * ct
        return out

    def fault(self, now_ns: int) -> tuple[str, str] | None:
        """(name, one line) of a fault of the source now, else None: ``host_lost`` (latched by the
        hold), ``flight_model`` (the host's flight model failed)."""
        st = self.hold.status(now_ns)
        if st.state == LOST:
            return "host_lost", self.hold.lost_line.removeprefix("host_lost: ")
        if self.hold.flags & FLAG_FM_FAILED:
            detail = "the host's flight model failed"
            status = self.host.status if self.host is not None else None
            if status is not None and status.fm_failed:
                detail += f": {status.fm_failed}"
            return "flight_model", detail
        return None

    # ------------------------------------------------------------------ the host
    def command(self, kind: str, value=None) -> str | None:
        """Forward an aircraft command to the host (a refusal reason, or None)."""
        if self.host is None:
            return f"'{kind}' refused: the motion comes from {self.kind}, which has its own pilot controls"
        return self.host.send(kind, value)

    def aircraft(self) -> AircraftView:
        """What the dashboard shows of the aircraft: the host's latest status, else the newest frame."""
        if self.host is not None:
            status = self.host.poll_status()
            if status is not None:
                return status.aircraft
        m = self.hold.frame
        z = np.zeros(3)
        if m is None:
            return AircraftView(float("nan"), float("nan"), z, float("nan"), z, 0.0, np.array([0.0, 0.0, -G0_MPS2]), z)
        load = -float(m.f_pilot_B_mps2[2]) / G0_MPS2
        return AircraftView(getattr(self.receiver, "ias_mps", float("nan")),
                            getattr(self.receiver, "altitude_m", float("nan")), np.asarray(m.euler_rad), load, z, 0.0,
                            np.asarray(m.f_pilot_B_mps2), np.asarray(m.omega_B_radps))

    @property
    def joystick_connected(self) -> bool:
        status = self.host.status if self.host is not None else None
        return bool(status is not None and status.joystick_connected)

    def summary(self) -> dict:
        """{kind, frames, lost, bad, max_gap_ms} (and the drops by reason) for ``run --json``."""
        r = self.receiver
        out = {"kind": self.kind, "frames": int(r.frames), "lost": int(r.lost), "bad": int(r.bad),
               "max_gap_ms": float(r.max_gap_ms)}
        bad = {k: v for k, v in r.bad_by_reason.items() if v}
        if bad:
            out["bad_by_reason"] = bad
        if self.unauthenticated:
            out["unauthenticated"] = True
        return out

    def close(self) -> None:
        self.receiver.close()
