"""Fault detection between the sensors and the supervisor (issue 8, docs/safety.md).

:class:`Monitors` runs once per control tick, after the servo (the runtime calls
:meth:`Monitors.check`), and returns the faults it found as :class:`MonitorEvent` objects; warnings
(joystick lost, a single lost sensor frame) go to :meth:`Supervisor.warn` and never change the state.
Each monitor has one documented threshold in the ``[monitors]`` table (``motionbridge/defaults/runtime.toml``);
the runtime's own monitors (sensor frames stale ``sensor_fault_ticks``, forward kinematics failing
``fk_fault_ticks``, overruns, the flight model failing) stay where they are (``motionbridge/runtime.py``).

Monitors here (name: what, threshold, the descent it asks for):

* ``sensor_frame_lost`` (warning): a gap in the Sensors counter; a single frame is tolerated (the
  last one is held, the next one arrives 1 ms later). A *burst* makes the frames stale: the runtime's
  ``sensors_stale`` fault after ``[runtime] sensor_fault_ticks`` ticks beyond ``[can.bridge]
  sensor_timeout_s`` (5 ms + 3 ticks: about 8 ms); closed-loop descent on the frames when they return.
* ``sensors_lost``: no valid Sensors frame for ``sensor_lost_s`` (0.1 s): the stream is gone for good;
  the bridge goes silent and the valve node runs its own descent.
* ``encoder_stuck``: a cylinder's encoder reading exactly unchanged (0.01 mm resolution) for
  ``stuck_window_s`` (18 ms: 18 counts at the 10 mm/s threshold; 15 ms tripped at the abrupt onset of
  a full-aft pull, where stiction and the tube delay hold a cylinder; 20 ms and more let the
  stuck-encoder scenario exceed Table 1's heave velocity before detection) while its stroke reference moved
  faster than ``stuck_min_rate_mps`` during the whole window (a moving reference is tracked within
  millimetres, so a constant reading is impossible), unless the reading is within ``landed_stroke_m``
  of a stroke end (a cylinder held on its end stop cannot follow: the encoder is fine). ONE stuck
  encoder: closed-loop descent, its stroke replaced by the one of the pose that the six other lengths
  give (:func:`pose_from_lengths`, :meth:`Monitors.trusted_readings`); more than one: open loop.
* ``pressure_sensor``: a chamber reading clipped at the top of the sensor's span (a clip at its
  bottom, 0 bar gauge, is what a vented chamber reads), below ``pressure_min_pa``, or more than
  ``pressure_over_supply_pa`` above the highest supply reading seen (a chamber keeps its air when the
  supply falls), for ``pressure_bad_ticks`` ticks in a row; closed-loop descent, the bad reading
  replaced from its first implausible frame on by a model estimate (:meth:`Monitors.trusted_readings`).
* ``supply_low``: supply reading below ``supply_low_gauge_pa`` (gauge) for ``supply_low_ticks``
  ticks in a row once the supply was up; closed-loop descent while air is left.
* ``valve_residual``: a valve not following its command. Model-based: the controller's force-rate
  model (eq 42-47: F' = f3 + g(sign u) u at the measured state and the MEASURED supply pressure,
  :func:`cylinder_force_rates`), integrated over ``valve_window_s`` with the commands actually sent
  (delayed by ``valve_delay_ticks`` for the tube and the spool), predicts the change of the measured
  force; the residual is the difference divided by the full-opening force rate over the window
  (``g_max W``, a dimensionless "equivalent opening"). A fault when it exceeds ``valve_residual_max``
  PLUS ``valve_model_rel_error`` times the model's own terms (|f3| + |g u|, integrated, in the same
  unit) for ``valve_residual_ticks`` ticks in a row; closed-loop descent. Why the second term: the
  model is known only to about 30 % (the controller's conductance error of 15 %, the tubes' pressure
  drop at full flow, heat transfer against kappa = 1.4), and in aggressive legitimate motion the
  terms are large: the latency test's full-aft pull at 150 KIAS saturates the valves at +1 while the
  cylinders still retract at 0.6 m/s, and with the nominal supply (9.0 bar against the 8.2 bar
  measured) and no allowance the residual reached -0.61 for 20 ms, a false fault that ended the
  test. Now: largest residual 0.66 of the allowance in that pull, 0.21 to 0.45 in the shipped
  scripts (``tests/test_no_false_alarm.py``). Far beyond the allowance (more than
  ``valve_residual_fast_ratio`` = 1.5 times it) ``valve_residual_fast_ticks`` = 5 ticks in a row are
  enough: a valve stuck fully open is caught in 26 ms (+1.34 against 0.69 after 9 ms beyond it;
  20 ticks: 37 ms). The valves found go to :attr:`Monitors.faulty_valves`: the runtime has their
  supply isolated (docs/safety.md). The residual counts FRAMES and integrates each over the time it
  covers on the node's clock (a lost or bunched frame is not a frozen force), each NODE tick of it with
  the command the node had in force ``valve_delay_ticks`` node ticks before (:func:`echo_at`: the
  (``node_tick``, ``cmd_echo``) pairs of the frames seen; over a process bus the node gets 0, 1 or 2
  commands a tick, and the bridge sees only the newest of bunched frames); where that is not known
  (the echo advanced by neither 0 nor the ticks between two frames seen) the tick predicts with the
  command ``valve_delay_ticks`` counters before (one command a tick) and the window is judged all the
  same (skipping such windows left the monitor blind 98 % of the time under the jitter of
  ``tests/test_bus_jitter.py``). Its window restarts when the bridge commands again after a silence.
* ``node_timeout``: the valve node reports TIMEOUT (or ESTOP) in ``node_timeout_frames`` Sensors
  frames in a row while the bridge enables the valves (once per episode): its command stream is
  lost, the node runs its own descent; the supervisor follows it as an open-loop descent.
* ``can_bus_off`` / ``can_error_passive``: python-can's ``bus.state`` of the bridge's bus
  (``BusState.ERROR`` / ``BusState.PASSIVE``); bus-off means nothing gets through (open loop: the
  node times out and runs its own descent), error-passive a closed-loop descent while it still works.
* ``joystick_lost`` (warning): the pilot input's ``connected`` went from true to false; the selector
  falls back to the virtual stick (trim: controls centred); no fault. The dashboard being lost has
  no effect at all (it only reads snapshots; e-stop does not depend on it).

Without feedback (open loop): while the supervisor's ``open_loop`` flag is set, while the pose is
unknown after an open-loop descent (``rehome_pending``), and on every tick whose sensor frames are
stale, :meth:`Monitors.valve_override` makes the bridge SILENT (:attr:`Monitors.silent`: no
ValveCommand at all): after ``[can.node] command_timeout_s`` the valve node's watchdog takes over and
runs its own descent on its own encoders (:class:`~motionbridge.io.plant_node.LocalDescent`: a C3
joint-space stop-then-move to the landed strokes, a force loop inside a PID per cylinder). The
bridge never sends blind openings. The landing is detected on the encoders still trusted (``landed_*``)
when the node's frames still arrive; otherwise the descent is declared over after the node's own
path duration from the last strokes seen (:meth:`Monitors.node_descent_bound_s`), at most
``open_loop_max_s``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numba
import numpy as np
from numba import njit

from motionbridge.config import check_range, from_table, section
from motionbridge.platform.iso6358 import ValveCylinder, force_rate_terms
from motionbridge.platform.kinematics import landed_strokes_m, pose_from_lengths


#: a clipped reading above this (absolute) is at the top of the sensor's span: implausible; a clip at the
#: bottom (ambient, 0 bar gauge) is what a chamber vented to atmosphere reads, and is not a fault
CLIP_TOP_MIN_PA = 101325.0 + 2.0e5
N_CYL = 7
NO_TICK = -1  # ValveWindow.last_node_tick before the first frame of a stream
NO_ECHO = -1  # echo_at: the command in force at that node tick is not known
ECHO_PAIRS = 64  # the (node_tick, cmd_echo) pairs kept (EchoHistory)
COUNTERS = 256  # the ValveCommand counter's range (CommandLog)


# ------------------------------------------------------------------------------------------- state records
# Each window's state is one numpy record (a one-element record array): its fields are named attributes in
# Python and in compiled code alike (numba passes the record by reference, and it costs one argument),
# and the monitors' public views (``last_residual``, ...) are views of its fields.

def new_record(dtype: np.dtype) -> np.recarray:
    """One zeroed record of ``dtype`` (index ``[0]`` for the record itself)."""
    return np.zeros(1, dtype).view(np.recarray)


def kernel_view(rec: np.recarray) -> np.ndarray:
    """The record array as the compiled windows take it: a plain ndarray of the same memory (numba types a
    recarray argument from its dtype on every call, ~80 us, a plain structured array in ~2 us); without
    the JIT (``NUMBA_DISABLE_JIT=1``) the recarray itself, whose records have the fields as attributes."""
    return rec if numba.config.DISABLE_JIT else rec.view(np.ndarray)


STUCK_WINDOW = np.dtype([
    ("last_m", np.float64, N_CYL),  # each encoder's previous reading
    ("equal_run", np.int64, N_CYL),  # readings in a row equal to it (0: no previous reading)
    ("moving_run", np.int64, N_CYL),  # frames in a row whose stroke reference moved faster than the minimum
    ("stuck", np.uint8, N_CYL),  # this frame's candidates (0/1: numba has no bool record fields)
    ("frames", np.int64),  # frames seen
    ("consistent_at", np.int64, N_CYL),  # the frame at which a candidate was last found consistent
])

ECHO_HISTORY = np.dtype([
    ("node_tick", np.int64, ECHO_PAIRS),  # a ring: pair n at n % ECHO_PAIRS
    ("cmd_echo", np.int64, ECHO_PAIRS),
    ("count", np.int64),  # pairs written so far
])

COMMAND_LOG = np.dtype([
    ("u", np.float64, (COUNTERS, N_CYL)),  # the openings sent, by ValveCommand counter
    ("known", np.uint8, COUNTERS),  # 0/1: those openings are known (sent less than half a counter cycle ago)
])

VALVE_SETTINGS = np.dtype([
    ("residual_max", np.float64),
    ("rel_error", np.float64),
    ("fast_ratio", np.float64),
    ("slow_frames", np.int64),  # valve_residual_ticks
    ("fast_frames", np.int64),  # valve_residual_fast_ticks
    ("delay_ticks", np.int64),
    ("dt_s", np.float64),  # the bridge's tick: a frame's time before the node clock is known
    ("node_tick_s", np.float64),
])


def valve_window_dtype(frames: int) -> np.dtype:
    """The valve-residual window of ``frames`` Sensors frames (rings indexed by the frame count)."""
    return np.dtype([
        ("rate_dt", np.float64, (frames, N_CYL)),  # per frame: the model's force change, (f3 + g u) dt
        ("full_dt", np.float64, (frames, N_CYL)),  # a full opening's, max(g+, g-) dt
        ("terms_dt", np.float64, (frames, N_CYL)),  # the size of the model's terms, (|f3| + |g u|) dt
        ("force_n", np.float64, (frames + 1, N_CYL)),  # the measured forces of the last frames + 1
        ("residual", np.float64, N_CYL),  # the last residual (while full and the valves enabled)
        ("allowed", np.float64, N_CYL),  # its allowance
        ("over", np.int64, N_CYL),  # frames in a row beyond the allowance
        ("over_fast", np.int64, N_CYL),  # ... beyond fast_ratio times it
        ("frames", np.int64),  # frames since the window was last cleared
        ("last_node_tick", np.int64),  # the previous frame's node tick (NO_TICK: none)
    ])


CYLINDER_RECORD = np.dtype([(name, np.float64) for name in ValveCylinder._fields])


def cylinder_table(cylinders: Sequence[ValveCylinder]) -> np.recarray:
    """The seven cylinders' :class:`ValveCylinder` records as one record array (``table[i]`` has the same
    named fields, which is all :func:`force_rate_terms` reads)."""
    table = np.zeros(len(cylinders), CYLINDER_RECORD).view(np.recarray)
    for i, c in enumerate(cylinders):
        table[i] = tuple(float(v) for v in c)
    return table


def valve_cylinders(*models) -> list[ValveCylinder]:
    """The :class:`ValveCylinder` of each cylinder of the controller's models (``CylinderModel``: arrays
    per cylinder, gas constants shared), in order: the six outer, then the middle one."""
    out = []
    for m in models:
        for i in range(len(m.area1_m2)):
            out.append(ValveCylinder(float(m.area1_m2[i]), float(m.area2_m2[i]), float(m.dead_length1_m[i]),
                                     float(m.dead_length2_m[i]), float(m.stroke_m[i]),
                                     float(m.c_valve_m3_per_spa[i]), float(m.b_critical), float(m.kappa),
                                     float(m.r_j_per_kgk * m.t_k), float(m.p_ambient_pa)))
    return out


# ------------------------------------------------------------------------------------------------- windows
@njit(cache=True, error_model="numpy")
def stuck_encoder_step(state, stroke_m, ref_rate_mps, n, min_rate_mps, stroke_max_m, end_margin_m) -> bool:
    """One Sensors frame of the ``encoder_stuck`` window (``state``: a STUCK_WINDOW record array). A
    cylinder is a candidate when its reading was exactly the same (the encoder's 0.01 mm counts) for
    ``n`` frames in a row while its stroke reference moved faster than ``min_rate_mps`` in each of them,
    and the reading is not within ``end_margin_m`` of a stroke end. Returns whether any is."""
    w = state[0]
    w.frames += 1
    any_stuck = False
    for i in range(N_CYL):
        s = stroke_m[i]
        if w.equal_run[i] > 0 and s == w.last_m[i]:
            w.equal_run[i] += 1
        else:
            w.equal_run[i] = 1
        w.last_m[i] = s
        if abs(ref_rate_mps[i]) > min_rate_mps:
            w.moving_run[i] += 1
        else:
            w.moving_run[i] = 0
        at_end = s <= end_margin_m or s >= stroke_max_m[i] - end_margin_m
        stuck = w.equal_run[i] >= n and w.moving_run[i] >= n and not at_end
        w.stuck[i] = stuck
        any_stuck = any_stuck or stuck
    return any_stuck


@njit(cache=True, error_model="numpy")
def bad_pressures(p1_pa, p2_pa, clip1, clip2, p_high_pa, clip_top_pa, p_min_pa, bad) -> bool:
    """This frame's implausible chamber readings into ``bad`` ((7, 2) bool, chambers 1 and 2): clipped
    above ``clip_top_pa``, below ``p_min_pa`` or above ``p_high_pa``. Returns whether any is."""
    any_bad = False
    for i in range(N_CYL):
        b1 = (clip1[i] and p1_pa[i] > clip_top_pa) or p1_pa[i] < p_min_pa or p1_pa[i] > p_high_pa
        b2 = (clip2[i] and p2_pa[i] > clip_top_pa) or p2_pa[i] < p_min_pa or p2_pa[i] > p_high_pa
        bad[i, 0] = b1
        bad[i, 1] = b2
        any_bad = any_bad or b1 or b2
    return any_bad


@njit(cache=True, error_model="numpy")
def cylinder_force_rates(cylinders, stroke_m, v_mps, p1_pa, p2_pa, p_supply_pa, f3, g_pos, g_neg) -> None:
    """The force-rate model (eq 42-47, :func:`~motionbridge.platform.iso6358.force_rate_terms`) of each
    cylinder at the measured state and the MEASURED supply: under a full opening of every valve the supply
    line sags by about a bar (the latency test's pull: 8.2 bar absolute against the nominal 9.0), and the
    filling flow with it. The supply is taken at least 1 Pa above ambient; a chamber above the supply
    (it keeps its air when the supply falls) or below ambient gets no filling or exhausting gain, as
    with its pressure clipped to the supply or ambient (the flow per opening is >= 0)."""
    for i in range(N_CYL):
        c = cylinders[i]
        ps = max(p_supply_pa, c.p_ambient_pa + 1.0)
        f3[i], g_pos[i], g_neg[i] = force_rate_terms(c, stroke_m[i], v_mps[i], p1_pa[i], p2_pa[i], ps)


@njit(cache=True, error_model="numpy")
def _tick_diff(a, b):
    """a - b of two node ticks (uint32 on the wire), as a signed number (the clock wraps)."""
    return ((a - b + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@njit(cache=True, error_model="numpy")
def echo_at(history, t, t_now, e_now):
    """The counter of the ValveCommand the node had applied at ITS tick ``t`` (what ``SN_CmdEcho`` said,
    or would have said, in the Sensors frame of that tick), from the pairs of the frames seen
    (``history``: an ECHO_HISTORY record array) and this frame's (``t_now``, ``e_now``), or NO_ECHO. A
    node tick whose frame was not seen (lost, or bunched with a later one at the bridge) lies between
    two seen ones (t1, e1) and (t2, e2): known when the echo did not change (no command between: e1) or
    advanced by exactly the ticks between (one command a tick: e1 + t - t1), unknown otherwise, and
    before the oldest pair kept."""
    if t == t_now:
        return e_now
    h = history[0]
    t2 = t_now
    e2 = e_now
    n = h.count
    for q in range(min(n, ECHO_PAIRS)):
        j = (n - 1 - q) % ECHO_PAIRS
        th = h.node_tick[j]
        d = _tick_diff(th, t)
        if d == 0:
            return h.cmd_echo[j]
        if d < 0:  # the newest pair before t: (th, eh) .. (t2, e2) bracket it
            eh = h.cmd_echo[j]
            gap = _tick_diff(t2, th)
            de = (e2 - eh) & 0xFF
            if de == 0 and gap < 128:
                return eh
            if de == gap and gap < 128:
                return (eh + _tick_diff(t, th)) & 0xFF
            return NO_ECHO
        t2 = th
        e2 = h.cmd_echo[j]
    return NO_ECHO


@njit(cache=True, error_model="numpy")
def push_echo(history, node_tick, cmd_echo) -> None:
    """Keep this Sensors frame's (node_tick, cmd_echo) for :func:`echo_at`."""
    h = history[0]
    j = h.count % ECHO_PAIRS
    h.node_tick[j] = node_tick
    h.cmd_echo[j] = cmd_echo
    h.count += 1


@njit(cache=True, error_model="numpy")
def valve_residual_step(state, settings, cylinders, commands, history, stroke_m, v_mps, force_n, p1_pa, p2_pa,
                        p_supply_pa, cmd_echo, node_tick, enabled) -> bool:
    """One Sensors frame of the ``valve_residual`` window (``state``: a valve_window_dtype record array,
    ``settings`` VALVE_SETTINGS, ``commands`` COMMAND_LOG, ``history`` ECHO_HISTORY; see the module
    docstring). The frame covers the node ticks since the previous frame (``node_tick``, at most the
    window); each of them predicts with the command the node had in force ``delay_ticks`` node ticks
    before it (:func:`echo_at`; not known: one command a node tick before the echoed ``cmd_echo``). While
    the window is full (frames + 1 forces) and the valves are ``enabled``: the residual (dF - int F'dt) /
    int g_max dt and its allowance residual_max + rel_error int (|f3| + |g u|) dt / int g_max dt, and the
    frames in a row beyond it (and beyond fast_ratio times it); else those counts cleared. Returns
    whether a valve's count reached its persistence (slow_frames, fast_frames)."""
    w = state[0]
    par = settings[0]
    log = commands[0]
    W = w.rate_dt.shape[0]
    f3 = np.empty(N_CYL)
    g_pos = np.empty(N_CYL)
    g_neg = np.empty(N_CYL)
    cylinder_force_rates(cylinders, stroke_m, v_mps, p1_pa, p2_pa, p_supply_pa, f3, g_pos, g_neg)
    nt = 1  # node ticks this frame covers
    each_s = par.dt_s  # the time each of them covers (the first frame of a stream: the bridge's tick)
    if w.last_node_tick != NO_TICK:
        nt = min(max((node_tick - w.last_node_tick) & 0xFFFFFFFF, 1), W)
        each_s = par.node_tick_s
    dt = nt * each_s
    w.last_node_tick = node_tick
    k = w.frames
    j = k % W
    for i in range(N_CYL):
        w.rate_dt[j, i] = 0.0
        w.terms_dt[j, i] = 0.0
    for q in range(nt):
        e = echo_at(history, (node_tick - nt + 1 + q - par.delay_ticks) & 0xFFFFFFFF, node_tick, cmd_echo)
        if e == NO_ECHO:
            e = (cmd_echo - (nt - 1 - q) - par.delay_ticks) & 0xFF
        for i in range(N_CYL):
            u = log.u[e, i] if log.known[e] else 0.0
            gu = (g_pos[i] if u >= 0.0 else g_neg[i]) * u
            w.rate_dt[j, i] += (f3[i] + gu) * each_s
            w.terms_dt[j, i] += (abs(f3[i]) + abs(gu)) * each_s
    for i in range(N_CYL):
        w.full_dt[j, i] = max(g_pos[i], g_neg[i]) * dt
        w.force_n[k % (W + 1), i] = force_n[i]
    push_echo(history, node_tick, cmd_echo)
    w.frames = k + 1
    hit = False
    if k < W or not enabled:  # the force window needs W + 1 samples: full from k = W on
        for i in range(N_CYL):
            w.over[i] = 0
            w.over_fast[i] = 0
        return hit
    newest = k % (W + 1)
    oldest = (k + 1) % (W + 1)
    for i in range(N_CYL):
        predicted = 0.0
        full = 0.0
        terms = 0.0
        for m in range(W):
            predicted += w.rate_dt[m, i]
            full += w.full_dt[m, i]
            terms += w.terms_dt[m, i]
        full = max(full, 1e-9)
        r = (w.force_n[newest, i] - w.force_n[oldest, i] - predicted) / full
        allowed = par.residual_max + par.rel_error * terms / full
        w.residual[i] = r
        w.allowed[i] = allowed
        w.over[i] = w.over[i] + 1 if abs(r) > allowed else 0
        w.over_fast[i] = w.over_fast[i] + 1 if abs(r) > par.fast_ratio * allowed else 0
        hit = hit or w.over[i] >= par.slow_frames or w.over_fast[i] >= par.fast_frames
    return hit


@dataclass(frozen=True)
class MonitorParams:
    """The ``[monitors]`` table: one threshold per monitor (see the module docstring)."""

    sensor_lost_s: float = 0.1
    stuck_window_s: float = 0.018
    stuck_min_rate_mps: float = 0.01
    stuck_consistency_m: float = 1.0e-4
    pressure_min_pa: float = 5.0e4
    pressure_over_supply_pa: float = 1.5e5
    pressure_bad_ticks: int = 3
    pressure_estimate_tau_s: float = 0.5
    supply_low_gauge_pa: float = 5.0e5
    supply_low_ticks: int = 20
    valve_window_s: float = 0.02
    valve_delay_ticks: int = 3
    valve_residual_max: float = 0.5
    valve_residual_ticks: int = 20
    valve_residual_fast_ratio: float = 1.5
    valve_residual_fast_ticks: int = 5
    valve_model_rel_error: float = 0.3
    node_timeout_frames: int = 3
    open_loop_max_s: float = 30.0
    landed_window_s: float = 0.5
    landed_motion_m: float = 2.0e-4
    landed_stroke_m: float = 0.002

    def __post_init__(self) -> None:
        check_range("sensor_lost_s", self.sensor_lost_s, 0.01, 5.0)
        check_range("stuck_window_s", self.stuck_window_s, 0.005, 1.0)
        check_range("stuck_min_rate_mps", self.stuck_min_rate_mps, 0.001, 1.0)
        check_range("stuck_consistency_m", self.stuck_consistency_m, 1.0e-6, 0.01)
        check_range("pressure_min_pa", self.pressure_min_pa, 0.0, 1.0e5)
        check_range("pressure_over_supply_pa", self.pressure_over_supply_pa, 1.0e4, 1.0e6)
        check_range("pressure_bad_ticks", self.pressure_bad_ticks, 1, 1000)
        check_range("pressure_estimate_tau_s", self.pressure_estimate_tau_s, 0.001, 1.0)
        check_range("supply_low_gauge_pa", self.supply_low_gauge_pa, 1.0e5, 1.0e6)
        check_range("supply_low_ticks", self.supply_low_ticks, 1, 10000)
        check_range("valve_window_s", self.valve_window_s, 0.005, 0.5)
        check_range("valve_delay_ticks", self.valve_delay_ticks, 0, 50)
        check_range("valve_residual_max", self.valve_residual_max, 0.05, 5.0)
        check_range("valve_residual_ticks", self.valve_residual_ticks, 1, 10000)
        check_range("valve_residual_fast_ratio", self.valve_residual_fast_ratio, 1.0, 10.0)
        check_range("valve_residual_fast_ticks", self.valve_residual_fast_ticks, 1, 10000)
        check_range("valve_model_rel_error", self.valve_model_rel_error, 0.0, 2.0)
        check_range("node_timeout_frames", self.node_timeout_frames, 1, 1000)
        check_range("open_loop_max_s", self.open_loop_max_s, 1.0, 120.0)
        check_range("landed_window_s", self.landed_window_s, 0.05, 10.0)
        check_range("landed_motion_m", self.landed_motion_m, 1e-5, 0.01)
        check_range("landed_stroke_m", self.landed_stroke_m, 1e-4, 0.05)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "MonitorParams":
        if "monitors" not in cfg:
            return cls()
        return from_table(cls, section(cfg, "monitors"), "monitors")


@dataclass(frozen=True)
class MonitorEvent:
    """A fault found this tick: ``name``, ``detail`` (with the measured value), and whether position
    feedback is lost so that the descent must be open loop (the valve node's own descent)."""

    name: str
    detail: str
    open_loop: bool = False


_NO_STATE = object()  # no bus state seen yet
_NODE_LOST = ("TIMEOUT", "ESTOP")  # the node states (io.messages.NodeState names) of a lost command stream


class MonitorInputs(NamedTuple):
    """What the bridge hands the monitors each tick (besides the port's SensorSet)."""

    servo_out: Any  # the servo's output this tick (ServoOutput), None before the first
    supervisor_out: Any  # the supervisor's output this tick (SupervisorOutput), None before the first
    pose_meas: np.ndarray  # the servo's measured pose (forward kinematics)
    bus_state: Any  # python-can's ``bus.state`` of the bridge's bus (None without one)
    joystick_connected: bool | None  # the pilot input's ``connected`` (None: it has none)
    tick: int  # the bridge's tick count


class Monitors:
    """All of this module's monitors for one bridge: pure logic over the readings the bridge hands them
    (:class:`MonitorInputs`, the port's SensorSet); they report to the ``supervisor`` (warnings, the
    landing, the rehome, the open-loop time bound) and return their faults.

    ``cylinders``: the controller's model of each cylinder and its valve (:class:`ValveCylinder`, six
    outer then the middle one; :func:`valve_cylinders`); ``node_params``: the valve node's (``tick_s``,
    ``command_timeout_s``, ``timeout_hold_s``, ``descent_clearance_m``); ``descent_path_s(target_m,
    strokes_m)``: how long the node's own descent path takes from those strokes (None: the open-loop
    bound is ``open_loop_max_s``). The parameters are read once, here (:class:`MonitorParams` is frozen)."""

    def __init__(self, supervisor, geometry, cylinders: Sequence[ValveCylinder], node_params,
                 params: MonitorParams | None = None, dt_s: float = 1e-3,
                 descent_path_s: Callable[[np.ndarray, np.ndarray], float] | None = None) -> None:
        self.params = p = params or MonitorParams()
        self.dt_s = float(dt_s)
        self.supervisor = supervisor
        self.geometry = geometry
        self.node_params = node_params
        self._descent_path_s = descent_path_s
        self._stuck_n = max(2, int(round(p.stuck_window_s / dt_s)))
        self._landed_n = max(2, int(round(p.landed_window_s / dt_s)))
        W = max(2, int(round(p.valve_window_s / dt_s)))
        self._retracted_m = np.asarray(geometry.retracted_length_m, dtype=float)
        self._stroke_max_m = np.asarray(geometry.stroke_m, dtype=float).copy()
        self._cylinders = cylinder_table(cylinders)
        self._p_ambient_pa = float(self._cylinders.p_ambient_pa[0])
        self._area1_m2 = self._cylinders.area1_m2.copy()
        self._area2_m2 = self._cylinders.area2_m2.copy()
        self._lost_frames = 0
        self._lost_warn_until = -1.0
        self._sensor_lost_s = p.sensor_lost_s
        self._supply_low_gauge_pa = p.supply_low_gauge_pa
        # encoder_stuck: the window (stuck_encoder_step) and the frame a candidate was last found consistent
        self._stuck = new_record(STUCK_WINDOW)
        self._stuck.consistent_at[0] = -10**9
        self._enc_stuck = self._stuck.stuck[0]
        # pressure_sensor / supply_low
        self._bad_p = np.zeros((N_CYL, 2), dtype=bool)  # this frame's implausible readings (bad_pressures)
        self._bad_p_for = None  # the Sensors object _bad_p was computed for
        self._bad_p_any = False
        self._supply_max_seen = 0.0  # the highest supply reading seen
        self._pressure_bad = 0
        self._supply_seen_ok = False
        self._supply_bad = 0
        # valve_residual: the window, its settings, the commands sent and the node's echoes of them
        self._valve = new_record(valve_window_dtype(W))
        self._valve.last_node_tick[0] = NO_TICK
        self._valve_settings = new_record(VALVE_SETTINGS)
        self._valve_settings[0] = (p.valve_residual_max, p.valve_model_rel_error, p.valve_residual_fast_ratio,
                                   p.valve_residual_ticks, p.valve_residual_fast_ticks, p.valve_delay_ticks,
                                   self.dt_s, float(node_params.tick_s))
        self._commands = new_record(COMMAND_LOG)
        self._echoes = new_record(ECHO_HISTORY)
        # the records as the compiled windows take them (the same memory)
        self._k_stuck, self._k_valve, self._k_settings = (kernel_view(r) for r in (self._stuck, self._valve,
                                                                                   self._valve_settings))
        self._k_cylinders, self._k_commands, self._k_echoes = (kernel_view(r) for r in (self._cylinders,
                                                                                        self._commands, self._echoes))
        self._u_sent = self._commands.u[0]  # views: command_sent writes them
        self._u_known = self._commands.known[0]
        self._valve_over = self._valve.over[0]
        self._valve_over_fast = self._valve.over_fast[0]
        #: the valve monitor's last residual and allowance (while its window is full and the valves are
        #: enabled), per cylinder; views updated in place
        self.last_residual = self._valve.residual[0]
        self.last_residual_allowed = self._valve.allowed[0]
        self.last_residual_allowed[:] = p.valve_residual_max
        self._was_silent = False
        #: valves the ``valve_residual`` monitor found not following their command (filled when it fires)
        self.faulty_valves: set[int] = set()
        self._node_bad = 0
        self._enabled_ticks = 0
        self._joystick_was = None
        self._bus_quiet = _NO_STATE  # the last bus state seen that is neither bus-off nor error-passive
        self.untrusted_encoders: set[int] = set()
        self.untrusted_pressures: set[tuple[int, int]] = set()  # (cylinder, chamber 1|2), latched by the fault
        self._p_good = None  # the last frame with no pressure reading replaced
        self._p_est: dict = {}
        self.silent = False
        self._bound_set = False
        self._last_strokes = None
        self._landed_hist: deque = deque(maxlen=self._landed_n)
        self._landed_m = None  # the node descent's landed strokes (prepare())
        self._zeros7 = np.zeros(N_CYL)
        self.last_stuck_mismatch_m = None  # of the last stuck-encoder candidate checked

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], dt_s: float, supervisor, geometry, cylinders, node_params,
                    descent_path_s=None) -> "Monitors":
        return cls(supervisor, geometry, cylinders, node_params, MonitorParams.from_config(cfg), dt_s,
                   descent_path_s)

    # ------------------------------------------------------------------ the tick
    def check(self, inputs: MonitorInputs, t_s: float, ss) -> list[MonitorEvent]:
        """Run every monitor on this tick's readings (``ss``: the port's SensorSet); returns the faults.

        Each monitor's common case (nothing lost, the bus active, the node active, plausible readings,
        no window full of anomalies) is decided inline from scalars; its method runs only when the case
        may give a warning or an event (the same decisions, in the same order)."""
        ev: list[MonitorEvent] = []
        sup = self.supervisor
        if ss.lost_sensor_frames > self._lost_frames or self._lost_warn_until >= 0.0 \
                or ss.age_s > self._sensor_lost_s:
            self._sensor_stream(inputs.tick, t_s, ss, ev)
        if inputs.bus_state is not self._bus_quiet:
            self._bus_state(inputs.bus_state, ev)
        if inputs.joystick_connected is not None:
            self._joystick(inputs.joystick_connected)
        s = ss.sensors
        out = inputs.servo_out
        ls = inputs.supervisor_out
        fresh = s is not None and not ss.stale
        if not fresh:
            self._frames_interrupted()
        # the frame-based monitors count FRAMES: a tick without a new one (a lost frame held, or frames
        # bunched by a process bus) is not a second reading of the same frame
        elif ss.new:
            self._last_strokes = s.stroke_m  # as float when used (node_descent_bound_s)
            if getattr(s.node_state, "name", None) == "ACTIVE":  # neither TIMEOUT nor ESTOP
                self._node_bad = 0
            else:
                self._node_state(s, ev)
            if s is not self._bad_p_for:
                self._bad_pressures_now(s)
            if self._bad_p_any:
                self._pressures(s, ev)
            else:
                self._pressure_bad = 0
            if s.p_supply_pa - 101325.0 >= self._supply_low_gauge_pa:
                self._supply_seen_ok = True
                self._supply_bad = 0
            elif self._supply_seen_ok:
                self._supply(s, ev)
            if out is not None:
                self._encoders(s, out, inputs.pose_meas, ev)
                self._valves(s, out, ls is not None and ls.valves_enabled, ev)
        if sup.open_loop:
            if not fresh or ss.new:
                self._landing(t_s, s if fresh else None)
        elif sup.rehome_pending and fresh and out is not None and out.fk_ok and not self.untrusted_encoders:
            sup.rehome(inputs.pose_meas)
        if ls is not None and ls.valves_enabled and not self.silent:
            self._enabled_ticks += 1
        else:
            self._enabled_ticks = 0
        return ev

    def _frames_interrupted(self) -> None:
        """No fresh frame this tick: the frame windows start afresh with the next one."""
        self._valve.frames[0] = 0
        self._valve.last_node_tick[0] = NO_TICK
        self._stuck.equal_run[0] = 0
        self._stuck.moving_run[0] = 0

    def valve_override(self, t_s: float, ss, u: np.ndarray, enable: bool) -> tuple[np.ndarray, bool]:
        """The commands to send: the servo's while its feedback is fresh. Without feedback (the descent
        is open loop, the pose is unknown after one (``rehome_pending``), or this tick's sensor frames
        are stale once the valves are enabled) the bridge sends NOTHING (:attr:`silent`): its command
        stream stops on purpose, so the valve node's watchdog hands the valves to the node's own
        descent on its own encoders (:class:`~motionbridge.io.plant_node.LocalDescent`); the bridge
        never drives on stale feedback and never sends blind openings."""
        sup = self.supervisor
        open_loop = sup.open_loop
        if open_loop:
            if not self._bound_set:
                self._bound_set = True
                sup.bound_open_loop(t_s + self.node_descent_bound_s())
        elif self._bound_set:
            self._bound_set = False
        silent = self.silent = bool(open_loop or (enable and (sup.rehome_pending or ss.stale)))
        if silent:
            self._was_silent = True
            return np.zeros(N_CYL), False
        if self._was_silent:
            # the bridge commands again: the residual's window starts afresh (it held the silent ticks)
            self._was_silent = False
            self._valve.frames[0] = 0
            self._valve_over[:] = 0
            self._valve_over_fast[:] = 0
        return u, enable

    def command_sent(self, counter: int, u, enable: bool) -> None:
        """The runtime's report of the ValveCommand just sent (its counter, the openings, mode): the
        residual predicts with the one the node reports it applied (SN_CmdEcho), whatever the bus delay
        (a process bus adds milliseconds). A counter half a cycle old is no longer identifiable."""
        c = counter & 0xFF
        self._u_sent[c] = u if enable else 0.0
        self._u_known[c] = True
        self._u_known[(c + 128) & 0xFF] = False

    def _applied_command(self, s) -> np.ndarray:
        """The openings the valves now follow: the command the node had applied ``valve_delay_ticks`` of
        ITS ticks before this Sensors frame's (the tube and the spool; :func:`echo_at` from the
        (``node_tick``, ``cmd_echo``) pairs of the frames seen, as :func:`valve_residual_step` does); where
        that is not known, the command ``valve_delay_ticks`` counters before the echoed one (one command a
        tick); zeros if that command is not known."""
        d = self.params.valve_delay_ticks
        e = int(s.cmd_echo)
        j = echo_at(self._k_echoes, (int(s.node_tick) - d) & 0xFFFFFFFF, int(s.node_tick), e)
        if j == NO_ECHO:
            j = (e - d) & 0xFF
        return self._u_sent[j] if self._u_known[j] else self._zeros7

    def prepare(self) -> None:
        """Work done once, before the loop runs, that a fault must not pay for inside a tick: the landed
        strokes of the node's descent (a root search over the inverse kinematics, ~16 ms)."""
        self._landed_m = landed_strokes_m(self.geometry, self.node_params.descent_clearance_m)

    def node_descent_bound_s(self) -> float:
        """How long the valve node's own descent can take from the last strokes the bridge saw (the
        node's path as the node plans it, ``descent_path_s``, from rest, plus the command timeout, the
        hold and one second for the stop); at most ``open_loop_max_s``. The supervisor ends an open-loop
        descent it cannot watch after this."""
        np_ = self.node_params
        p = self.params
        if self._last_strokes is None or self._descent_path_s is None:
            return p.open_loop_max_s
        if self._landed_m is None:
            self.prepare()
        path_s = self._descent_path_s(self._landed_m, np.asarray(self._last_strokes, dtype=float))
        t = np_.command_timeout_s + np_.timeout_hold_s + path_s + 1.0 + p.landed_window_s
        return float(min(t, p.open_loop_max_s))

    def trusted_readings(self, s, servo_out, pose_meas):
        """(stroke_m, p1_pa, p2_pa) for the servo: the Sensors frame's, with the readings of a sensor
        found bad replaced by an estimate (``servo_out``, ``pose_meas``: the servo's last output and
        measured pose). A stuck encoder: its stroke from the pose of the six other lengths
        (:func:`pose_from_lengths`: five outer cylinders and the middle one), so the servo keeps
        closed-loop control on the trusted encoders. An implausible pressure reading (from its first
        implausible frame on, latched once the ``pressure_sensor`` fault fired): the chamber pressure
        that gives the cylinder its reference force (the force distribution's F, eq 70) with the other
        chamber's reading, low-passed with ``pressure_estimate_tau_s`` from the last good reading (the
        replacement must not jump)."""
        if s is not self._bad_p_for:  # the first to see a new frame
            self._bad_pressures_now(s)
        if not (self._bad_p_any or self.untrusted_pressures or self.untrusted_encoders):
            self._p_good = s  # the frame's own arrays: a new frame brings new arrays
            if self._p_est:
                self._p_est.clear()
            return s.stroke_m, s.p1_pa, s.p2_pa
        stroke, p1, p2 = s.stroke_m, s.p1_pa, s.p2_pa
        chambers = self.untrusted_pressures
        if self._bad_p_any:
            chambers = chambers | {(int(i), int(c) + 1) for i, c in zip(*np.nonzero(self._bad_p))}
        if chambers:
            p1, p2 = self._estimate_pressures(servo_out, np.asarray(p1, dtype=float), np.asarray(p2, dtype=float),
                                              s, chambers)
        else:
            self._p_good = s
            if self._p_est:
                self._p_est.clear()
        if self.untrusted_encoders:
            stroke = self._estimate_strokes(np.asarray(stroke, dtype=float), pose_meas)
        return stroke, p1, p2

    def _bad_pressures_now(self, s) -> np.ndarray:
        """(7, 2): this frame's implausible chamber readings (the ``pressure_sensor`` criteria): a
        reading clipped at the TOP of the span (``CLIP_TOP_MIN_PA``; at its bottom, 0 bar gauge, a vented
        chamber reads the same), below ``pressure_min_pa``, or above the highest supply seen (a chamber
        keeps its air when the supply falls, the supply-falls scenario) plus ``pressure_over_supply_pa``
        (:func:`bad_pressures`), once per Sensors frame. A NaN supply reading leaves the highest seen."""
        p = self.params
        self._supply_max_seen = max(self._supply_max_seen, s.p_supply_pa)
        self._bad_p_any = bad_pressures(s.p1_pa, s.p2_pa, s.p1_clipped, s.p2_clipped,
                                        self._supply_max_seen + p.pressure_over_supply_pa, CLIP_TOP_MIN_PA,
                                        p.pressure_min_pa, self._bad_p)
        self._bad_p_for = s
        return self._bad_p

    def _estimate_pressures(self, out, p1: np.ndarray, p2: np.ndarray, s, chambers):
        """Replace the bad chamber readings: the cylinder's force is estimated by integrating the
        controller's force-rate model (eq 42-47 at the measured supply, :func:`cylinder_force_rates`, the
        command the valve now follows) from the last good reading, pulled towards the force
        distribution's reference with the time constant ``pressure_estimate_tau_s`` (the model's error
        would drift), and the bad chamber's pressure follows from that force and the good chamber's
        reading (eq 43)."""
        if out is None:
            return p1, p2
        a1, a2 = self._area1_m2, self._area2_m2
        p0 = self._p_ambient_pa
        f_ref = np.asarray(out.forces.force_n, dtype=float)
        p1, p2 = p1.copy(), p2.copy()
        cyl = sorted({i for i, _ in chambers if (i, 1) not in chambers or (i, 2) not in chambers})
        if not cyl:
            return p1, p2
        # the last estimate stands in for the bad chamber in the model's state
        for (i, ch), val in self._p_est.items():
            if (i, ch) in chambers:
                (p1 if ch == 1 else p2)[i] = val
        good = self._p_good  # the last frame with no reading replaced
        for i, ch in chambers:
            if (i, ch) not in self._p_est and good is not None:
                (p1 if ch == 1 else p2)[i] = (good.p1_pa if ch == 1 else good.p2_pa)[i]
        stroke = np.asarray(s.stroke_m, dtype=float)
        v = np.asarray(out.control.state.v_hat_mps, dtype=float)
        f3, gp, gn = np.empty(N_CYL), np.empty(N_CYL), np.empty(N_CYL)
        cylinder_force_rates(self._k_cylinders, stroke, v, p1, p2, float(s.p_supply_pa), f3, gp, gn)
        u = self._applied_command(s)
        rate = f3 + np.where(u >= 0.0, gp, gn) * u
        force_now = a2 * p2 - a1 * p1 - p0 * (a2 - a1)
        tau = self.params.pressure_estimate_tau_s
        for i in cyl:
            f = force_now[i] + self.dt_s * rate[i] + self.dt_s / tau * (f_ref[i] - force_now[i])
            if (i, 2) in chambers:
                est = (f + a1[i] * p1[i] + p0 * (a2[i] - a1[i])) / a2[i]
                ch = 2
            else:
                est = (a2[i] * p2[i] - p0 * (a2[i] - a1[i]) - f) / a1[i]
                ch = 1
            est = float(np.clip(est, p0, max(float(s.p_supply_pa), p0)))
            self._p_est[(i, ch)] = est
            (p1 if ch == 1 else p2)[i] = est
        return p1, p2

    def _estimate_strokes(self, stroke: np.ndarray, pose_meas) -> np.ndarray:
        bad = sorted(self.untrusted_encoders)
        if len(bad) > 1:
            return stroke  # more than one: the open-loop path (the node's descent) handles it
        geom = self.geometry
        fk = pose_from_lengths(geom, stroke + self._retracted_m, bad[0], pose_meas)
        if fk is None:
            return stroke
        out = stroke.copy()
        out[bad[0]] = fk[1][bad[0]] - self._retracted_m[bad[0]]
        return out

    # ------------------------------------------------------------------ monitors
    # (check decides each one's common case inline; these run when it may warn or fire)
    def _sensor_stream(self, tick, t_s, ss, ev) -> None:
        p = self.params
        sup = self.supervisor
        if ss.lost_sensor_frames > self._lost_frames:
            n = ss.lost_sensor_frames - self._lost_frames
            self._lost_frames = ss.lost_sensor_frames
            sup.warn("sensor_frame_lost", f"{n} sensor frame(s) lost at t = {t_s:.3f} s (held the last)")
            self._lost_warn_until = t_s + 2.0
        elif self._lost_warn_until >= 0 and t_s > self._lost_warn_until:
            sup.warn("sensor_frame_lost", None)
            self._lost_warn_until = -1.0
        if tick > 5 and ss.age_s > p.sensor_lost_s:
            age = "never" if ss.sensors is None else f"{ss.age_s * 1e3:.0f} ms"
            ev.append(MonitorEvent("sensors_lost", f"no valid sensor frame for {age} (> {p.sensor_lost_s * 1e3:.0f} ms)", True))

    def _bus_state(self, state, ev) -> None:
        """``state``: the bridge's ``bus.state`` this tick (a BusState, or None without one)."""
        name = getattr(state, "name", None)
        if name == "ERROR":
            ev.append(MonitorEvent("can_bus_off", "the bridge's CAN controller is bus-off", True))
        elif name == "PASSIVE":
            ev.append(MonitorEvent("can_error_passive", "the bridge's CAN controller is error-passive"))
        else:
            self._bus_quiet = state  # the same state object next tick: nothing to do

    def _joystick(self, connected) -> None:
        """``connected``: the pilot input's (not None)."""
        if self._joystick_was and not connected:
            self.supervisor.warn("joystick_lost", "joystick disconnected: controls centred (virtual stick)")
        elif connected and not self._joystick_was:
            self.supervisor.warn("joystick_lost", None)
        self._joystick_was = bool(connected)

    def _node_state(self, s, ev) -> None:
        name = getattr(s.node_state, "name", None)
        if self._enabled_ticks > 50 and name in _NODE_LOST:
            self._node_bad += 1
            if self._node_bad == self.params.node_timeout_frames:  # once per episode (the node stays in it)
                ev.append(MonitorEvent("node_timeout", f"valve node reports {name} while enabled "
                                       f"({self._node_bad} frames): command stream lost", True))
        elif name not in _NODE_LOST:
            self._node_bad = 0

    def _pressures(self, s, ev) -> None:
        """This frame has an implausible reading (``_bad_p_any``): count it, fire after
        ``pressure_bad_ticks`` frames in a row (check resets the count on a plausible frame)."""
        p = self.params
        b2 = self._bad_pressures_now(s) if s is not self._bad_p_for else self._bad_p
        if not self._bad_p_any:
            self._pressure_bad = 0
            return
        p1, p2 = np.asarray(s.p1_pa), np.asarray(s.p2_pa)
        bad = b2.any(axis=1)
        self._pressure_bad += 1
        if self._pressure_bad >= p.pressure_bad_ticks:
            i = int(np.flatnonzero(bad)[0])
            self.untrusted_pressures.update((int(j), int(c) + 1) for j, c in zip(*np.nonzero(b2)))
            ev.append(MonitorEvent("pressure_sensor", f"cylinder {i}: p1 {p1[i] / 1e5:.2f} bar, p2 {p2[i] / 1e5:.2f} bar "
                                   f"(supply {s.p_supply_pa / 1e5:.2f} bar, absolute) out of range or clipped"))

    def _supply(self, s, ev) -> None:
        p = self.params
        gauge = s.p_supply_pa - 101325.0
        if gauge >= p.supply_low_gauge_pa:
            self._supply_seen_ok = True
            self._supply_bad = 0
            return
        if not self._supply_seen_ok:
            return
        self._supply_bad += 1
        if self._supply_bad >= p.supply_low_ticks:
            ev.append(MonitorEvent("supply_low", f"supply {gauge / 1e5:.2f} bar gauge below {p.supply_low_gauge_pa / 1e5:.2f} bar"))

    def _encoders(self, s, out, pose_meas, ev) -> None:
        """The ``encoder_stuck`` window for this frame (:func:`stuck_encoder_step`), then the candidates'
        model-based confirmation."""
        p = self.params
        if not stuck_encoder_step(self._k_stuck, s.stroke_m, out.references.length_d1, self._stuck_n,
                                  p.stuck_min_rate_mps, self._stroke_max_m, p.landed_stroke_m):
            return
        stuck = self._enc_stuck
        consistent_at = self._stuck.consistent_at[0]
        # model-based confirmation: the pose of the OTHER six lengths predicts this cylinder's length.
        # A cylinder held by stiction or the tube delay really did not move: consistent, no fault
        # (the full-aft pull of the latency test holds one for ~20 ms); a stuck encoder on a moving
        # cylinder reads a length the platform no longer has
        # (one six-length pose a frame at most, ~0.25 ms: candidates wait their turn; one found
        # consistent is checked again only after another window, as the reading stays frozen)
        lengths = np.asarray(s.stroke_m, dtype=float) + self._retracted_m
        frame = int(self._stuck.frames[0])
        checked = False
        for j in np.flatnonzero(stuck):
            due = frame - consistent_at[j] >= self._stuck_n
            if checked or not due:
                stuck[j] = False
                continue
            checked = True
            fk = pose_from_lengths(self.geometry, lengths, int(j), pose_meas)
            self.last_stuck_mismatch_m = None if fk is None else float(abs(fk[1][j] - lengths[j]))
            if fk is not None and self.last_stuck_mismatch_m <= p.stuck_consistency_m:
                stuck[j] = False
                consistent_at[j] = frame
        if not stuck.any():
            return
        i = int(np.flatnonzero(stuck)[0])
        self.untrusted_encoders.update(int(j) for j in np.flatnonzero(stuck))
        # one bad encoder of seven: the other six still give the pose (closed loop); more: open loop
        last_m = self._stuck.last_m[0]
        ev.append(MonitorEvent("encoder_stuck", f"cylinder {i}: encoder reads {last_m[i] * 1e3:.2f} mm for "
                               f"{self._stuck_n} ms while its reference moves > {p.stuck_min_rate_mps * 1e3:.0f} mm/s",
                               len(self.untrusted_encoders) > 1))

    def _valves(self, s, out, enabled: bool, ev) -> None:
        """The force-rate residual (see the module docstring) for this frame (:func:`valve_residual_step`:
        the window's sums and the persistence counters, ``over``: beyond the allowance, ``over_fast``:
        beyond ``valve_residual_fast_ratio`` times it, a valve jammed open: a shorter persistence); the
        residual and its allowance in :attr:`last_residual` / :attr:`last_residual_allowed`."""
        ctl = out.control
        if not valve_residual_step(self._k_valve, self._k_settings, self._k_cylinders, self._k_commands,
                                   self._k_echoes, s.stroke_m, ctl.state.v_hat_mps, ctl.force_n, s.p1_pa, s.p2_pa,
                                   s.p_supply_pa, s.cmd_echo, s.node_tick, enabled):
            return
        p = self.params
        r, allowed = self.last_residual, self.last_residual_allowed
        over = self._valve_over
        hit = (over >= p.valve_residual_ticks) | (self._valve_over_fast >= p.valve_residual_fast_ticks)
        i = int(np.flatnonzero(hit)[0])
        self.faulty_valves.update(int(j) for j in np.flatnonzero(hit))
        ev.append(MonitorEvent("valve_residual", f"valve {i} not following its command: force-rate residual "
                               f"{r[i]:+.2f} of full opening (allowed {allowed[i]:.2f}) for {over[i]} ms"))

    def _landing(self, t_s, s) -> None:
        p = self.params
        if s is None:
            self._landed_hist.clear()
            return
        trusted = [i for i in range(N_CYL) if i not in self.untrusted_encoders]
        if not trusted:  # no encoder left to see the landing: the time bound ends the descent
            self._landed_hist.clear()
            return
        st = np.asarray(s.stroke_m, dtype=float)[trusted]
        self._landed_hist.append(st)
        if len(self._landed_hist) < self._landed_n:
            return
        h = np.array(self._landed_hist)
        still = float(np.max(h.max(axis=0) - h.min(axis=0))) <= p.landed_motion_m
        on_stop = float(np.min(st)) <= p.landed_stroke_m
        if still and on_stop:
            self.supervisor.open_loop_landed(t_s, f"landed on the end stops (trusted encoders still for "
                                                  f"{p.landed_window_s:.1f} s, shortest stroke {np.min(st) * 1e3:.1f} mm)")
            self._landed_hist.clear()


__all__ = ["MonitorParams", "MonitorEvent", "MonitorInputs", "Monitors", "valve_cylinders", "stuck_encoder_step",
           "bad_pressures", "cylinder_force_rates", "echo_at", "push_echo", "valve_residual_step"]
