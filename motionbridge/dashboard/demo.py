"""A stand-in for the runtime that feeds the dashboard: synthetic motion and a toy supervisor.

:class:`DemoFeed` publishes :class:`~motionbridge.snapshot.Snapshot` objects into a
:class:`~motionbridge.snapshot.SnapshotBox` at a fixed cadence (absolute deadlines on
``perf_counter``) and applies the :class:`~motionbridge.snapshot.Command` objects that the dashboard
posts, exactly through the two interfaces the real runtime uses. It exists for the dashboard's tests
and for looking at the page (``python -m motionbridge.dashboard.demo``); ``motionbridge run`` uses the
real runtime instead.

What is synthetic here (and nothing else pretends to be measured):

* the supervisor is a toy state machine with the real state names and timed transitions
  (parked -> raising -> neutral -> engaged -> parking -> parked; e-stop from anywhere; reset from
  e-stop back to parked), refusing commands that the current state does not allow;
* the reference pose is a smooth multi-sine around the neutral pose, weighted by the motion fade and
  the operator's intensity; the "measured" pose follows it through a dead time and a first-order lag
  (``plant_dead_time_s``, ``plant_tau_s``); strokes come from the real inverse kinematics;
* forces: the middle cylinder carries ``middle_share`` of the weight, the outer six the rest plus
  an inertial term; pressures are back-computed from the force (F = p2 A2 - p1 A1, p1 fixed);
* a latency test computes, in simulated time at 1 kHz, the onset delay of the measured pitch after a
  fast stick ramp through the same synthetic chain (``chain_delay_s`` for flight model and cueing,
  then the platform's dead time and lag), with the input's phase inside a 120 Hz frame drawn from a
  seeded generator. Its report has the keys the dashboard's Figure-15 plot reads (docs/dashboard.md).
"""

from __future__ import annotations

import collections
import hmac
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from motionbridge.conventions import DEG_TO_RAD, G0_MPS2, KT_TO_MPS, P_ATM_PA
from motionbridge.platform.kinematics import inverse_lengths, middle_length
from motionbridge.platform.limits import TABLE1
from motionbridge.snapshot import AircraftView, Command, CommandQueue, DelayStats, Snapshot, SnapshotBox

GATED = frozenset({"raise", "engage", "park", "reset", "intensity", "algorithm", "stick", "latency_test"})


@dataclass(frozen=True)
class FeedStats:
    """Cadence of the feed: ``ticks`` published, the median and 99th-percentile interval between
    publications over the recent window (s), and the longest time spent in ``publish`` + ``drain``."""

    ticks: int
    interval_median_s: float
    interval_p99_s: float
    io_max_s: float


@dataclass(frozen=True)
class DemoParams:
    """Parameters of the synthetic chain (all chosen for a plausible look, documented above)."""

    rate_hz: float = 100.0
    raise_s: float = 2.0
    park_s: float = 2.0
    fade_s: float = 1.0
    parked_height_m: float = 1.25
    plant_dead_time_s: float = 0.045
    plant_tau_s: float = 0.030
    chain_delay_s: float = 0.020
    middle_share: float = 0.85
    latency_threshold_deg: float = 0.05

    def __post_init__(self) -> None:
        for name in ("rate_hz", "raise_s", "park_s", "fade_s", "parked_height_m", "plant_tau_s",
                     "latency_threshold_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        for name in ("plant_dead_time_s", "chain_delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")
        if not 0.0 <= self.middle_share <= 1.0:
            raise ValueError(f"middle_share must be in [0, 1], got {self.middle_share!r}")


class DemoFeed:
    """Fills ``snapshots`` from a synthetic bridge and applies ``commands`` (see the module docstring).

    ``operator_token``: when set, gated commands (all but e-stop) with another token are refused, as
    the runtime does. ``start()`` runs the feed in a daemon thread; ``stop()`` ends it.
    """

    def __init__(self, snapshots: SnapshotBox, commands: CommandQueue, geometry, *,
                 params: DemoParams | None = None, operator_token: str | None = None, seed: int = 7,
                 initial_state: str = "parked") -> None:
        self.snapshots, self.commands, self.geom = snapshots, commands, geometry
        self.p = params or DemoParams()
        self._token = operator_token
        self._rng = np.random.default_rng(seed)
        self.state = initial_state
        self._state_t0 = 0.0
        self._events: collections.deque[str] = collections.deque(maxlen=6)
        self.faults: tuple[str, ...] = ()
        self.intensity = 1.0
        self.algorithm = "c3"
        self.stick = np.zeros(3)
        self.throttle = 0.7
        self.applied: list[Command] = []
        self.refused: list[Command] = []
        self._delay = DelayStats()
        self._t = 0.0
        self._fade = 0.0
        self._z_parked = -self.p.parked_height_m
        self._z_neutral = float(geometry.neutral_pose[2])
        self._z = self._z_parked if initial_state in ("parked", "off", "estop") else self._z_neutral
        n_dead = max(int(round(self.p.plant_dead_time_s * self.p.rate_hz)), 0)
        x0 = self._pose_ref()
        self._dead = collections.deque([x0.copy() for _ in range(n_dead + 1)], maxlen=n_dead + 1)
        self._meas = x0.copy()
        self._intervals: collections.deque[float] = collections.deque(maxlen=400)
        self._ticks = 0
        self._io_max = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("DemoFeed already started")
        self.step()
        self._thread = threading.Thread(target=self._run, name="demo-feed", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def stats(self) -> FeedStats:
        with self._lock:
            iv = np.array(self._intervals) if self._intervals else np.array([float("nan")])
            return FeedStats(self._ticks, float(np.median(iv)), float(np.percentile(iv, 99)), self._io_max)

    def reset_stats(self) -> None:
        with self._lock:
            self._intervals.clear()
            self._io_max = 0.0

    def _run(self) -> None:
        dt = 1.0 / self.p.rate_hz
        next_t = time.perf_counter() + dt
        last = None
        while not self._stop.is_set():
            delay = next_t - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            now = time.perf_counter()
            io = self.step()
            with self._lock:
                if last is not None:
                    self._intervals.append(now - last)
                self._io_max = max(self._io_max, io)
            last = now
            next_t += dt
            if next_t < time.perf_counter() - 10 * dt:  # far behind (machine stalled): skip, do not burst
                next_t = time.perf_counter() + dt

    # ------------------------------------------------------------ one tick
    def step(self) -> float:
        """Advance the synthetic bridge by one tick, apply commands, publish; returns the seconds spent
        in the two dashboard interfaces (``drain`` and ``publish``)."""
        t_io = time.perf_counter()
        cmds = self.commands.drain()
        io = time.perf_counter() - t_io
        for c in cmds:
            self._apply(c)
        dt = 1.0 / self.p.rate_hz
        self._t += dt
        self._advance_state(dt)
        x_ref = self._pose_ref()
        self._dead.append(x_ref.copy())
        a = dt / (self.p.plant_tau_s + dt)
        self._meas = self._meas + a * (self._dead[0] - self._meas)
        snap = self._snapshot(x_ref, self._meas)
        t_io = time.perf_counter()
        self.snapshots.publish(snap)
        io += time.perf_counter() - t_io
        with self._lock:
            self._ticks += 1
        return io

    def _event(self, text: str) -> None:
        self._events.append(f"t={self._t:7.2f} s  {text}")

    def _go(self, state: str, why: str) -> None:
        self._event(f"{self.state} -> {state}: {why}")
        self.state = state
        self._state_t0 = self._t

    def _apply(self, c: Command) -> None:
        if c.kind in GATED and self._token is not None and not hmac.compare_digest(
                str(c.token or ""), self._token):
            self.refused.append(c)
            self._event(f"{c.kind} refused: no valid operator token ({c.client or 'unknown client'})")
            return
        self.applied.append(c)
        s = self.state
        if c.kind == "estop":
            if s != "estop":
                self._go("estop", f"e-stop by {c.client or 'operator'}")
        elif c.kind == "reset":
            if s in ("estop", "fault_descent"):
                self.faults = ()
                self._go("parked", "reset by operator")
        elif c.kind == "raise":
            self._go("raising", "operator") if s == "parked" else self._event(f"raise refused in {s}")
        elif c.kind == "engage":
            self._go("engaged", "operator") if s == "neutral" else self._event(f"engage refused in {s}")
        elif c.kind == "park":
            self._go("parking", "operator") if s in ("neutral", "engaged", "raising") else \
                self._event(f"park refused in {s}")
        elif c.kind == "intensity":
            self.intensity = float(min(max(float(c.value), 0.0), 1.0))
        elif c.kind == "algorithm":
            if c.value in ("c3", "classical"):
                self.algorithm = str(c.value)
        elif c.kind == "stick":
            v = dict(c.value or {})
            self.stick = np.clip([v.get("pitch", 0.0), v.get("roll", 0.0), v.get("yaw", 0.0)], -1.0, 1.0)
            self.throttle = float(min(max(v.get("throttle", self.throttle), 0.0), 1.0))
        elif c.kind == "latency_test":
            runs = int((c.value or {}).get("runs", 5)) if isinstance(c.value, dict) else int(c.value or 5)
            self._delay = self.latency_test(max(1, min(runs, 50)))
            self._event(f"latency test: {len(self._delay.delays_ms)} runs, max {self._delay.max_ms:.1f} ms")

    def _advance_state(self, dt: float) -> None:
        age = self._t - self._state_t0
        s = self.state
        if s == "raising":
            self._z = self._z_parked + (self._z_neutral - self._z_parked) * _smooth(age / self.p.raise_s)
            if age >= self.p.raise_s:
                self._go("neutral", "raised")
        elif s == "parking":
            self._fade = max(0.0, self._fade - dt / self.p.fade_s)
            z0 = self._z_neutral
            self._z = z0 + (self._z_parked - z0) * _smooth(age / self.p.park_s)
            if age >= self.p.park_s:
                self._go("parked", "parked")
        elif s == "engaged":
            self._fade = min(1.0, self._fade + dt / self.p.fade_s)
        elif s in ("estop",):
            self._fade = 0.0
        else:
            self._fade = max(0.0, self._fade - dt / self.p.fade_s)

    def _pose_ref(self) -> np.ndarray:
        t, w = self._t, self._fade * self.intensity
        x = np.array([0.0, 0.0, self._z, 0.0, 0.0, 0.0])
        x += w * np.array([0.15 * math.sin(0.9 * t), 0.12 * math.sin(0.7 * t + 1.0), 0.05 * math.sin(1.3 * t),
                           6 * DEG_TO_RAD * math.sin(0.8 * t + 0.3), 5 * DEG_TO_RAD * math.sin(0.6 * t),
                           4 * DEG_TO_RAD * math.sin(0.5 * t + 2.0)])
        return x

    def _snapshot(self, x_ref: np.ndarray, x_meas: np.ndarray) -> Snapshot:
        g = self.geom
        L_ref = np.append(inverse_lengths(g, x_ref), middle_length(g, x_ref))
        L = np.append(inverse_lengths(g, x_meas), middle_length(g, x_meas))
        stroke_ref = L_ref - g.retracted_length_m
        stroke = L - g.retracted_length_m
        weight = g.mass_kg * G0_MPS2
        acc = (x_meas[2] - x_ref[2]) * 200.0
        f_ref = np.empty(7)
        f_ref[6] = self.p.middle_share * weight * (1.0 + acc / G0_MPS2)
        f_ref[:6] = (1.0 - self.p.middle_share) * weight / 6.0 * (1.0 + 8.0 * (stroke_ref[:6] - stroke_ref[:6].mean()))
        force = f_ref + 0.01 * weight / 6.0 * np.sin(7.0 * self._t + np.arange(7))
        A2 = g.area_bore_m2
        A1 = g.area_annulus_m2
        p1 = np.full(7, 3.0e5 + P_ATM_PA)
        p2 = (force + p1 * A1) / A2
        u = np.tanh(50.0 * (stroke_ref - stroke))
        t = self._t
        ac = AircraftView(
            ias_mps=(130.0 + 2.0 * math.sin(0.1 * t)) * KT_TO_MPS, altitude_m=1524.0 + 10.0 * math.sin(0.05 * t),
            euler_rad=np.array([0.1 * math.sin(0.3 * t), 0.03 + 0.02 * math.sin(0.2 * t), 1.2 + 0.01 * t]),
            load_factor=1.0 + 0.05 * math.sin(0.8 * t), stick=self.stick.copy(), throttle=self.throttle,
            f_pilot_B_mps2=np.array([0.3 * math.sin(0.9 * t), 0.2 * math.sin(0.7 * t), -G0_MPS2]),
            omega_B_radps=np.array([0.05 * math.sin(0.8 * t), 0.03 * math.sin(0.6 * t), 0.02 * math.sin(0.5 * t)]))
        return Snapshot(
            t_s=t, wall_ns=time.perf_counter_ns(), state=self.state, faults=self.faults,
            events=tuple(self._events), motion_fade=self._fade, intensity=self.intensity,
            cueing_algorithm=self.algorithm, aircraft=ac, pose_ref=x_ref.copy(), pose_meas=x_meas.copy(),
            pose_limits_lo=TABLE1.lo, pose_limits_hi=TABLE1.hi, stroke_m=stroke, stroke_ref_m=stroke_ref,
            stroke_max_m=g.stroke_m.copy(), p1_pa=p1, p2_pa=p2, force_n=force, force_ref_n=f_ref, valve_u=u,
            p_supply_pa=8.0e5 + P_ATM_PA, overruns=0, lateness_p99_us=3.0, bus_load_percent=31.0,
            bad_frames=0, delay=self._delay, joystick_connected=False, source="demo: synthetic motion")

    # ------------------------------------------------------------ latency test (simulated time)
    def latency_test(self, runs: int) -> DelayStats:
        """``runs`` pilot-style runs through the synthetic chain; see the module docstring."""
        dt = 1e-3
        n = 400
        t = np.arange(n) * dt
        delays, report = [], None
        k_dead = int(round(self.p.plant_dead_time_s / dt))
        a = dt / (self.p.plant_tau_s + dt)
        for _ in range(runs):
            t_in = 0.050
            frame_s = 1.0 / 120.0
            phase = float(self._rng.uniform(0.0, frame_s))
            stick = np.clip((t - t_in) / 0.08, 0.0, 1.0)
            # the flight model sees the stick at its next frame, then cueing adds chain_delay_s
            t_seen = t_in + (frame_s - phase) + self.p.chain_delay_s
            ref = np.where(t >= t_seen, 8.0 * (1.0 - np.exp(-(t - t_seen) / 0.15)), 0.0)  # deg
            meas = np.zeros(n)
            for k in range(1, n):
                src = ref[k - k_dead] if k >= k_dead else 0.0
                meas[k] = meas[k - 1] + a * (src - meas[k - 1])
            i_in = int(np.flatnonzero(stick > 0.0)[0]) - 1
            i_out = int(np.flatnonzero(meas > self.p.latency_threshold_deg)[0])
            d = (t[i_out] - t[i_in]) * 1e3
            delays.append(d)
            report = {"style": "pilot (synthetic demo chain)", "t_ms": (t * 1e3).tolist(), "input": stick.tolist(),
                      "response_deg": meas.tolist(), "input_onset_ms": float(t[i_in] * 1e3),
                      "response_onset_ms": float(t[i_out] * 1e3), "delay_ms": d,
                      "threshold_deg": self.p.latency_threshold_deg}
        return DelayStats(delays_ms=tuple(delays), limit_ms=150.0, running=False, last_report=report)


def _smooth(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def main() -> None:  # pragma: no cover - manual look at the page
    import argparse

    from motionbridge.dashboard.app import Dashboard
    from motionbridge.platform.geometry import servoflight

    ap = argparse.ArgumentParser(description="Serve the dashboard on synthetic data (no platform).")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--token", default=None)
    args = ap.parse_args()
    box, q, geom = SnapshotBox(), CommandQueue(), servoflight()
    feed = DemoFeed(box, q, geom, operator_token=args.token)
    dash = Dashboard(box, q, geom, port=args.port, operator_token=args.token)
    feed.start()
    dash.start()
    print(f"dashboard on http://127.0.0.1:{dash.port}  (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        dash.stop()
        feed.stop()


if __name__ == "__main__":  # pragma: no cover
    main()


__all__ = ["DemoFeed", "DemoParams", "FeedStats", "GATED"]
