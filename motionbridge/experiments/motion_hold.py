"""``motionbridge experiment motion-hold``: hold vs extrapolation between host frames, on real JSBSim.

The evidence behind :class:`motionbridge.io.motion_hold.HoldParams`' defaults (docs/motion-link.md).
JSBSim flies the DA42 at 1 kHz through a shipped script (the truth at every motion-computer tick);
host frames are that run sampled at 60 and 120 Hz (the 1 kHz sample nearest each frame time, with its
own time stamp; each frame arrives at its own time: no transport delay, so only the bridging method
is measured). At every 1 kHz tick the error |block - truth| of each row is taken for:

- ``interp_late``: the in-process path's first-order hold between the last two frames, one frame late
  (``Bridge._cueing_block`` in motionbridge/runtime.py);
- ``hold``: the newest frame held;
- ``extrap_all``: every row extrapolated, on the ground too (finite differences of two frames for the
  specific force and the angular acceleration), limit 1 frame;
- ``chosen``: :class:`HoldParams`' defaults (body rates, attitude and, in the air, specific force
  extrapolated; angular acceleration held).

``lost_every_4th``: every 4th frame dropped (the newest frame gets 2 periods old): the chosen rows'
errors for horizon limits (both kinds) of 0.5, 1 and 2 periods. ``false_cue``: the largest amount by which
extrapolation is worse than holding at one tick (the overshoot risk), and a specific-force step of
1 m/s^2 between two frames through the finite-difference extrapolation (closed form: overshoot =
step x limit / T).
"""

from __future__ import annotations

import numpy as np

from motionbridge.experiments import ExperimentResult

NAME = "motion-hold"
HELP = "hold vs extrapolation of host frames at 1 kHz against a real 1 kHz JSBSim run (docs/motion-link.md)"

TRUTH_RATE_HZ = 1000.0
TRIM_RATE_HZ = 30.0
ROW_NAMES = ("f_pilot_B_mps2", "omega_B_radps", "omega_d1_B_radps2", "euler_rad")


def add_arguments(parser) -> None:
    parser.add_argument("--scripts", default="pitch_doublet,roll_30,takeoff",
                        help="comma-separated shipped scripts (default pitch_doublet,roll_30,takeoff)")
    parser.add_argument("--duration", type=float, default=20.0, metavar="S",
                        help="simulated seconds of each script (default 20)")
    parser.add_argument("--rates", default="60,120", help="host frame rates in Hz (default 60,120)")


def truth_run(script: str, duration_s: float, config=None):
    """(t_s (n,), blocks (n, 4, 3), g_local (n,), flags (n,)) of a 1 kHz JSBSim run of ``script``."""
    from dataclasses import replace

    from motionbridge.config import load_config
    from motionbridge.flightmodel import FlightModel, ScriptedInput, flightmodel_params
    from motionbridge.flightmodel.scripted import resolve_script

    # an air start is trimmed at TRIM_RATE_HZ, then stepped at 1 kHz: the trim is a simulated closed
    # loop, 45 s of wall time at 1 kHz against 1.2 s at 30 Hz; after the switch the trimmed cruise
    # stays steady (over 1 s: q varies by 2e-6 rad/s, f_z by 2e-4 m/s^2). The runway start settles on
    # the gear, which is stiff: it runs at 1 kHz throughout (at 30 Hz the contact diverges).
    on_runway = script == "takeoff"
    params = replace(flightmodel_params(load_config(config)), rate_hz=TRUTH_RATE_HZ if on_runway else TRIM_RATE_HZ)
    fm = FlightModel(params)
    fm.start("runway" if on_runway else "cruise")
    fm.fdm.set_dt(1.0 / TRUTH_RATE_HZ)   # JSBSim's FGFDMExec::Setdt
    pilot = ScriptedInput.from_csv(resolve_script(script), defaults=fm.trim_command)
    n = int(round(min(duration_s, pilot.end_s) * TRUTH_RATE_HZ))
    t = np.empty(n)
    blk = np.empty((n, 4, 3))
    g = np.empty(n)
    on_ground = np.zeros(n, dtype=bool)
    for k in range(n):
        m = fm.step(pilot.read((k + 1) / TRUTH_RATE_HZ))
        t[k] = m.t_s
        blk[k] = (m.f_pilot_B_mps2, m.omega_B_radps, m.omega_d1_B_radps2, m.euler_rad)
        g[k] = m.g_local_mps2
        on_ground[k] = m.on_ground
    return t, blk, g, on_ground


def frame_indices(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the truth samples nearest the host's frame times t0 + j / rate."""
    period = 1.0 / rate_hz
    times = t_s[0] + np.arange(int((t_s[-1] - t_s[0]) / period) + 1) * period
    return np.unique(np.clip(np.searchsorted(t_s, times - 0.5 / TRUTH_RATE_HZ), 0, len(t_s) - 1))


def _frame(t_s, blk, g, on_ground, seq):
    from motionbridge.io.motion_input import FLAG_ON_GROUND, MotionInput

    return MotionInput(t_s=float(t_s), seq=seq, f_pilot_B_mps2=blk[0].copy(), omega_B_radps=blk[1].copy(),
                       omega_d1_B_radps2=blk[2].copy(), euler_rad=blk[3].copy(), g_local_mps2=float(g),
                       flags=FLAG_ON_GROUND if on_ground else 0)


def _row_errors(out: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Norm of each row's error; attitude errors wrapped to (-pi, pi] (a heading of 359.9 deg is 0.1 deg
    from 0; the cueing reads the attitude only through sin and cos)."""
    d = out - truth
    d[3] = (d[3] + np.pi) % (2 * np.pi) - np.pi
    return np.linalg.norm(d, axis=1)


def held_errors(t, blk, g, on_ground, idx, params, drop=None) -> np.ndarray:
    """|block - truth| per tick and row (n_ticks, 4) through :class:`HeldMotion` with ``params``;
    ``drop(j)`` True drops frame j. Ticks from the first frame on."""
    from motionbridge.io.motion_hold import HeldMotion

    held = HeldMotion(params)
    frames = {int(k): j for j, k in enumerate(idx)}
    k0 = int(idx[0])
    err = np.empty((len(t) - k0, 4))
    for i in range(k0, len(t)):
        j = frames.get(i)
        now_ns = int(round(t[i] * 1e9))
        if j is not None and not (drop is not None and drop(j)):
            held.update(_frame(t[i], blk[i], g[i], on_ground[i], j), now_ns)
        err[i - k0] = _row_errors(held.block(now_ns), blk[i])
    return err


def interp_late_errors(t, blk, idx) -> np.ndarray:
    """The in-process path: at t in [t_j, t_j+1), (1 - a) b_{j-1} + a b_j with a = (t - t_j) / T."""
    k0 = int(idx[0])
    err = np.empty((len(t) - k0, 4))
    j = 0
    for i in range(k0, len(t)):
        while j + 1 < len(idx) and idx[j + 1] <= i:
            j += 1
        b1 = blk[idx[j]]
        b0 = blk[idx[j - 1]] if j > 0 else b1
        T = t[idx[j]] - t[idx[j - 1]] if j > 0 else 1.0
        a = min(max((t[i] - t[idx[j]]) / T, 0.0), 1.0)
        err[i - k0] = _row_errors((1 - a) * b0 + a * b1, blk[i])
    return err


def _stats(err) -> dict:
    return {r: {"rms": float(np.sqrt(np.mean(err[:, k] ** 2))), "max": float(np.max(err[:, k]))}
            for k, r in enumerate(ROW_NAMES)}


def step_overshoot(rate_hz: float, limit_frames: float) -> dict:
    """A 1 m/s^2 specific-force step between two frames through finite-difference extrapolation of
    that row: the largest overshoot over the step (closed form: limit_frames x 1 m/s^2)."""
    from motionbridge.io.motion_hold import HeldMotion, HoldParams
    from motionbridge.io.motion_input import MotionInput

    T = 1.0 / rate_hz
    held = HeldMotion(HoldParams(T, extrapolate=(True, False, False, False), difference_limit_frames=limit_frames))
    z = np.zeros(3)
    worst = 0.0
    ticks = int(np.ceil(T * 1000.0 - 1e-9))      # 1 ms ticks from a frame's arrival to the next frame
    for j in range(6):
        f = np.array([1.0 if j >= 3 else 0.0, 0.0, -9.80665])
        held.update(MotionInput(t_s=j * T, seq=j, f_pilot_B_mps2=f, omega_B_radps=z, omega_d1_B_radps2=z,
                                euler_rad=z), int(round(j * T * 1e9)))
        for tick in range(ticks):
            out = held.block(int(round((j * T + tick * 1e-3) * 1e9)))
            worst = max(worst, float(out[0, 0]) - 1.0)
    # the slope after the step is 1 m/s^2 / T, applied for at most min(limit, last tick's age)
    h_last = (ticks - 1) * 1e-3
    return {"overshoot_mps2": worst, "closed_form_mps2": min(limit_frames * T, h_last) / T}


def run(args) -> ExperimentResult:
    from motionbridge.errors import UserError
    from motionbridge.io.motion_hold import HoldParams

    scripts = [s for s in args.scripts.split(",") if s]
    rates = [float(r) for r in args.rates.split(",") if r]
    if not (1.0 <= args.duration <= 120.0):
        raise UserError(f"--duration must be between 1 and 120 s, got {args.duration}")
    if not all(10.0 <= r <= 500.0 for r in rates):
        raise UserError(f"--rates must be 10..500 Hz, got {args.rates}")
    data: dict = {"truth_rate_hz": TRUTH_RATE_HZ, "error": "norm of (block row - 1 kHz truth) per tick",
                  "scripts": {}}
    lines = []
    for script in scripts:
        t, blk, g, on_ground = truth_run(script, args.duration, getattr(args, "config", None))
        per_rate = {}
        for rate in rates:
            T = 1.0 / rate
            idx = frame_indices(t, rate)
            e_hold = held_errors(t, blk, g, on_ground, idx, HoldParams(T, extrapolate=(False,) * 4))
            e_all = held_errors(t, blk, g, on_ground, idx, HoldParams(T, extrapolate=(True,) * 4, hold_differences_on_ground=False))
            e_chosen = held_errors(t, blk, g, on_ground, idx, HoldParams(T))
            e_late = interp_late_errors(t, blk, idx)
            lost = {}
            drop = lambda j: j % 4 == 3  # noqa: E731
            eh = held_errors(t, blk, g, on_ground, idx, HoldParams(T, extrapolate=(False,) * 4), drop=drop)
            for lim in (0.5, 1.0, 2.0):
                e = held_errors(t, blk, g, on_ground, idx,
                                HoldParams(T, horizon_limit_frames=lim, difference_limit_frames=lim), drop=drop)
                lost[f"limit_{lim:g}T"] = {
                    r: {"rms": float(np.sqrt(np.mean(e[:, k] ** 2))), "max": float(np.max(e[:, k])),
                        "rms_hold": float(np.sqrt(np.mean(eh[:, k] ** 2))), "max_hold": float(np.max(eh[:, k])),
                        "worse_than_hold_max": float(np.max(e[:, k] - eh[:, k]))}
                    for k, r in enumerate(ROW_NAMES)}
            worse_all = np.max(e_all - e_hold, axis=0)
            worse_chosen = np.max(e_chosen - e_hold, axis=0)
            per_rate[f"{rate:g}"] = {
                "frames": int(len(idx)),
                "interp_late": _stats(e_late), "hold": _stats(e_hold), "extrap_all": _stats(e_all),
                "chosen": _stats(e_chosen),
                "lost_every_4th": lost,
                "false_cue": {
                    "extrap_all_worse_than_hold_max": dict(zip(ROW_NAMES, map(float, worse_all))),
                    "chosen_worse_than_hold_max": dict(zip(ROW_NAMES, map(float, worse_chosen))),
                    "f_step_1mps2": step_overshoot(rate, 1.0),
                },
            }
            for k, r in enumerate(ROW_NAMES):
                row = [per_rate[f"{rate:g}"][m][r] for m in ("interp_late", "hold", "extrap_all", "chosen")]
                lines.append(f"{script:14s} {rate:5.0f} Hz {r:18s} " + "  ".join(
                    f"{m} rms {s['rms']:.4g} max {s['max']:.4g}"
                    for m, s in zip(("late", "hold", "extrap", "chosen"), row)))
        data["scripts"][script] = {"ticks": int(len(t)), "ticks_on_ground": int(on_ground.sum()), "rates": per_rate}
    d = HoldParams(0.01)
    data["chosen"] = {"extrapolate": dict(zip(ROW_NAMES, d.extrapolate)),
                      "horizon_limit_frames": d.horizon_limit_frames,
                      "difference_limit_frames": d.difference_limit_frames,
                      "hold_differences_on_ground": d.hold_differences_on_ground}
    return ExperimentResult(data=data, ok=True, text="\n".join(lines))
