"""Transport-delay measurement: stick (or cueing-input) step to the platform's first discernible motion.

Two styles (FACTS.md; the paper's section 5.3 and 14 CFR Part 60 App. A test 4.a.2):

* ``pilot``: the paper's pilot-in-the-loop test. With motion engaged and the DA42 trimmed in cruise,
  the stick is pulled fully aft as fast as possible (a ramp to +1 in ``ramp_s``); the delay runs from
  the moment the stick starts to move to the platform's first discernible pitch-up. It includes the
  aircraft's own response, as the paper's 90 ms does.
* ``regulatory``: the transport delay of Part 60, which excludes the aircraft's dynamics: a step of
  pitch acceleration (``regulatory_step_radps2``, 60 deg/s^2: a brisk pull of a light twin; the
  DA42 model's full-aft pull at 150 KIAS peaks at 485 deg/s^2; the pitch rate ramps with it) is
  injected after the flight model, at the cueing input, which otherwise sees steady level flight;
  the delay runs from the injection to the same response. With a threshold detector the delay
  depends on the stimulus: a weaker step is seen later (20 deg/s^2 gave 122 ms).

"First discernible motion": the measured pitch (forward kinematics of the encoders, as the bridge
sees it) rises above its baseline (a straight line fitted over the ``baseline_s`` before the input,
extrapolated, so that a slow drift is not taken for a response) by ``threshold_deg``
(default 0.05 deg: 0.9 mm at the 1 m lever of the cockpit, 90 encoder counts, ten times the loop's
resting jitter). Simulated-time delays are multiples of the 1 ms tick.

With the live loop the probe also stamps wall clock (``perf_counter_ns``): the start of the tick at
which the stick starts to move (or the step is injected) and the arrival of the sensor frame in which
the motion was first seen; their difference is the wall-clock delay (compute, bus and scheduling
included, and any stall of the host: this VM stalls a process for 10-76 ms now and then).

Budget: for each run, the delay is split at the first flight-model frame that saw the input
(``flight_model_ms``: the frame period's share), the cueing reference's own crossing of the threshold
(``cueing_ms``), and the measured pose's crossing (``platform_ms``: control, valves, tubes, pneumatics).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from motionbridge.flightmodel.pilot_input import PilotCommand, PilotInput
from motionbridge.snapshot import DelayStats
from motionbridge.supervisor import State

LIMIT_MS = 150.0


class RampInput(PilotInput):
    """The stick pulled aft from its trimmed position to +1 in ``ramp_s`` from ``t0``, then held."""

    def __init__(self, base: PilotInput, hold: PilotCommand, t0_s: float, ramp_s: float):
        self.base, self.hold, self.t0, self.ramp = base, hold, t0_s, ramp_s

    def read(self, t_s: float) -> PilotCommand:
        if t_s < self.t0:
            return self.base.read(t_s)
        a = min(1.0, (t_s - self.t0) / self.ramp) if self.ramp > 0 else 1.0
        pitch = self.hold.pitch + a * (1.0 - self.hold.pitch)
        return PilotCommand(pitch, self.hold.roll, self.hold.yaw, self.hold.throttle, self.hold.flaps,
                            self.hold.gear, time.perf_counter_ns())


@dataclass
class RunResult:
    style: str
    delay_ms: float
    wall_ms: float | None
    flight_model_ms: float
    cueing_ms: float
    platform_ms: float
    trace_t_s: list = field(default_factory=list)
    trace_input: list = field(default_factory=list)
    trace_ref_deg: list = field(default_factory=list)
    trace_meas_deg: list = field(default_factory=list)

    def as_dict(self, traces: bool = False) -> dict:
        d = {"style": self.style, "delay_ms": self.delay_ms, "wall_ms": self.wall_ms,
             "budget": {"flight_model_ms": self.flight_model_ms, "cueing_ms": self.cueing_ms,
                        "platform_ms": self.platform_ms}}
        if traces:
            d["trace"] = {"t_s": self.trace_t_s, "input": self.trace_input, "reference_pitch_deg": self.trace_ref_deg,
                          "measured_pitch_deg": self.trace_meas_deg}
        return d


class LatencyProbe:
    """A bridge hook that runs delay tests while motion is engaged (see the module docstring).

    ``start_request(t)`` (the dashboard's button, or the CLI) queues ``runs`` runs of each style in
    ``styles``; results collect in :attr:`results` and in the bridge's :class:`DelayStats`.
    """

    def __init__(self, runs: int = 3, styles=("pilot", "regulatory"), threshold_deg: float = 0.05,
                 ramp_s: float = 0.05, baseline_s: float = 0.2, settle_s: float = 10.0, watch_s: float = 0.6,
                 recover_s: float = 1.0, regulatory_step_radps2: float = math.radians(60.0), phase_step_s: float = 0.0):
        self.runs, self.styles = int(runs), tuple(styles)
        self.threshold = math.radians(threshold_deg)
        self.ramp_s, self.baseline_s, self.settle_s = ramp_s, baseline_s, settle_s
        self.watch_s, self.recover_s, self.step = watch_s, recover_s, regulatory_step_radps2
        self.phase_step_s = phase_step_s
        self.queue: list[str] = []
        self.results: list[RunResult] = []
        self.phase = "idle"
        self._t_phase = 0.0
        self._i = 0
        self._prepared = False
        self.faults: tuple[str, ...] = ()  # the bridge's fault lines when a measurement ended early

    # ------------------------------------------------------------------ control
    def start_request(self, t_s: float) -> None:
        if self.phase == "idle":
            # regulatory runs first (from the steady trimmed state; each pilot run re-trims anyway)
            order = sorted(self.styles, key=lambda s: 0 if s == "regulatory" else 1)
            self.queue = [s for s in order for _ in range(self.runs)]
            self.phase = "settle"
            self._t_phase = t_s

    @property
    def done(self) -> bool:
        return self.phase == "idle" and not self.queue and bool(self.results)

    # ------------------------------------------------------------------ the hook
    def __call__(self, b) -> None:
        t = b.t_s
        if self.phase == "idle":
            return
        engaged = b.supervisor.state is State.ENGAGED and b.cueing.fade_gain >= 1.0
        if not engaged:
            if self.phase not in ("settle",):
                self._abort(b)
            self._t_phase = t
            return
        pitch_meas = float(b.servo.pose_meas[4])
        pitch_ref = float(b.last_cueing_ref.x[4]) if b.last_cueing_ref is not None else 0.0
        if self.phase == "settle":
            if not self._prepared and self.queue:
                # each run starts from the same state: the aircraft re-trimmed for a pilot run; for a
                # regulatory run the cueing sees steady level flight (the aircraft's dynamics excluded)
                if self.queue[0] == "pilot":
                    b.cueing_freeze = False
                    b.retrim()
                else:
                    b.cueing_freeze = True
                self._prepared = True
            if t - self._t_phase >= self.settle_s:
                self.phase, self._t_phase = "baseline", t
                self._base_meas, self._base_ref = [], []
        elif self.phase == "baseline":
            self._base_meas.append(pitch_meas)
            self._base_ref.append(pitch_ref)
            if t - self._t_phase >= self.baseline_s:
                self._begin(b, t)
        elif self.phase == "watch":
            self._watch(b, t, pitch_meas, pitch_ref)
        elif self.phase == "recover":
            if t - self._t_phase >= self.recover_s:
                if self.queue:
                    self.phase, self._t_phase = "settle", t + self.phase_step_s * self._i
                else:
                    self.phase = "idle"
                    b.cueing_freeze = False
                    b.delay = self.stats(running=False)

    def _begin(self, b, t: float) -> None:
        style = self.queue.pop(0)
        self._prepared = False
        self._style = style
        self._t_in = t + b.dt_s  # the input acts from the next tick on
        self._wall_in = None
        # baseline: a straight line fitted over the baseline window, extrapolated (a slow drift left
        # by the washout is not taken for the response)
        n = len(self._base_meas)
        tt = (np.arange(n) - (n - 1)) * b.dt_s
        self._fit_m = np.polyfit(tt, self._base_meas, 1) if n > 2 else np.array([0.0, self._base_meas[-1]])
        self._fit_r = np.polyfit(tt, self._base_ref, 1) if n > 2 else np.array([0.0, self._base_ref[-1]])
        self._t_base_end = t
        self._t_ref = self._t_meas = self._t_fm = None
        self._wall_seen = None
        self._trace = ([], [], [], [])
        if style == "pilot":
            b.start_pilot_ramp(self._t_in, self.ramp_s)
            self._q0 = b.pitch_rate_radps()
        else:
            step, t_in = self.step, self._t_in

            def inject(tt, step=step, t_in=t_in):
                if tt < t_in:
                    return np.zeros(3), np.zeros(3), np.zeros(3)
                return np.zeros(3), np.array([0.0, step * (tt - t_in), 0.0]), np.array([0.0, step, 0.0])

            b.cueing_injection = inject
        self.phase, self._t_phase = "watch", t
        b.delay = self.stats(running=True)

    def _watch(self, b, t: float, pitch_meas: float, pitch_ref: float) -> None:
        if self._wall_in is None and t >= self._t_in:
            # the wall-clock moment of the input: the tick at which the stick starts to move (pilot; the
            # flight model samples it at its next frame, part of the delay) or the step is injected. Not
            # the last frame's stamp: that sample was taken before the stick moved (an earlier command's)
            self._wall_in = time.perf_counter_ns()
        tr = self._trace
        tr[0].append(t - self._t_in)
        tr[1].append(b.stick_pitch(t) if self._style == "pilot" else
                     (self.step if t >= self._t_in else 0.0))
        tr[2].append(math.degrees(pitch_ref))
        tr[3].append(math.degrees(pitch_meas))
        if self._t_fm is None and t >= self._t_in:
            if self._style == "pilot":
                if abs(b.pitch_rate_radps() - self._q0) > 1e-9 and b.frame_t_s >= self._t_in:
                    self._t_fm = b.frame_t_s
            else:
                self._t_fm = self._t_in
        dt_base = t - self._t_base_end
        base_r = float(np.polyval(self._fit_r, dt_base))
        base_m = float(np.polyval(self._fit_m, dt_base))
        if self._t_ref is None and pitch_ref - base_r > self.threshold:
            self._t_ref = t
        if self._t_meas is None and pitch_meas - base_m > self.threshold:
            self._t_meas = t
            rx = b.last_timing.received_ns if b.last_timing is not None else None
            self._wall_seen = rx
        if t - self._t_in >= self.watch_s:
            self._finish(b, t)

    def _finish(self, b, t: float) -> None:
        if self._style == "pilot":
            b.end_pilot_ramp()
        b.cueing_injection = None
        if self._t_meas is None:
            delay = float("inf")
        else:
            delay = (self._t_meas - self._t_in) * 1e3
        t_fm = self._t_fm if self._t_fm is not None else self._t_in
        t_ref = self._t_ref if self._t_ref is not None else t_fm
        t_meas = self._t_meas if self._t_meas is not None else t
        wall = None
        if self._wall_in is not None and self._wall_seen is not None and b.tick_log.count:
            wall = (self._wall_seen - self._wall_in) * 1e-6
        tr = self._trace
        self.results.append(RunResult(self._style, delay, wall, (t_fm - self._t_in) * 1e3, (t_ref - t_fm) * 1e3,
                                      (t_meas - t_ref) * 1e3, tr[0], tr[1], tr[2], tr[3]))
        self._i += 1
        self.phase, self._t_phase = "recover", t
        b.delay = self.stats(running=bool(self.queue))

    def _abort(self, b) -> None:
        if self.phase == "watch":
            if self._style == "pilot":
                b.end_pilot_ramp()
            b.cueing_injection = None
        b.cueing_freeze = False
        self._prepared = False
        self.phase = "settle"

    # ------------------------------------------------------------------ results
    def summary(self, style: str) -> dict:
        d = [r.delay_ms for r in self.results if r.style == style]
        return {"median_ms": float(np.median(d)) if d else None, "max_ms": float(np.max(d)) if d else None,
                "runs": len(d)}

    def stats(self, running: bool) -> DelayStats:
        """For the dashboard: every delay so far and the last run's trace (its Figure-15 plot)."""
        delays = tuple(r.delay_ms for r in self.results)
        last = None
        if self.results:
            r = self.results[-1]
            last = {"t_ms": [1e3 * t for t in r.trace_t_s], "input": list(r.trace_input),
                    "response_deg": list(r.trace_meas_deg), "delay_ms": r.delay_ms, "style": r.style,
                    "threshold_deg": math.degrees(self.threshold)}
        return DelayStats(delays, LIMIT_MS, running, last)


def passes(results: list[RunResult], limit_ms: float = LIMIT_MS) -> bool:
    return bool(results) and all(math.isfinite(r.delay_ms) and r.delay_ms <= limit_ms for r in results)
