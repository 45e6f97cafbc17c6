"""``motionbridge experiment mca-step``: the paper's Figure 8 - a unit acceleration step at t = 1 s.

A unit step in surge acceleration (1 m/s^2 at t = 1 s, level attitude) goes through the surge
high-pass of both algorithms (the paper: "a unit step acceleration signal is fed into the high pass
filter"), at the configured control step. Onset time (docs/cueing.md): the time after the step at
which the platform acceleration first reaches half of its own peak. ``added_delay_ms`` = C3 onset
minus classical onset; the paper reports up to 30 ms. The same step through the whole pipeline
(scaling, tilt, limiter, full motion) is reported as ``reference_onset_ms``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from motionbridge.experiments import ExperimentResult

NAME = "mca-step"
HELP = "unit acceleration step at t = 1 s through the C3 and the classical washout (paper Figure 8)"

PAPER_ADDED_DELAY_MS = 30.0  # paper section 5.1: "the delay can reach up to 30 ms"


def add_arguments(parser) -> None:
    parser.add_argument("--plot", metavar="FILE", help="write the responses as a plot (PNG/PDF/SVG)")
    parser.add_argument("--duration", type=float, default=6.0, metavar="S", help="simulated time (default 6 s)")


def _filter_response(chain, dt: float, n: int, k_step: int) -> np.ndarray:
    d = chain.discretise(dt)
    z = np.zeros(chain.order)
    out = np.empty((n, 4))
    for k in range(n):
        u = 1.0 if k >= k_step else 0.0
        out[k] = d.outputs(z, u)
        z = d.advance(z, u)
    return out


def run(args) -> ExperimentResult:
    from motionbridge.config import load_config
    from motionbridge.cueing.filters import c3_highpass, classical_highpass3, step_onset_s
    from motionbridge.cueing.limiter import StrokeGuard
    from motionbridge.cueing.mca import MotionCueing
    from motionbridge.cueing.params import params_from_config
    from motionbridge.conventions import G0_MPS2
    from motionbridge.errors import UserError
    from motionbridge.platform.geometry import geometry_from_config, servoflight

    if not (1.5 <= args.duration <= 120.0):
        raise UserError(f"--duration must be between 1.5 and 120 s, got {args.duration}")
    cfg = load_config(args.config)
    params = params_from_config(cfg)
    geom = geometry_from_config(cfg) if "platform" in cfg else servoflight()
    dt = params.dt_s
    n = int(round(args.duration / dt))
    t = np.arange(n) * dt
    t_step = 1.0
    k_step = int(round(t_step / dt))
    c3 = params.c3.surge
    cl = params.classical.surge
    resp = {
        "c3": _filter_response(c3_highpass(c3.gain, c3.omega_hp_rad_s, c3.omega_c_rad_s), dt, n, k_step),
        "classical": _filter_response(classical_highpass3(cl.gain, cl.omega_rad_s, cl.zeta, cl.omega_b_rad_s),
                                      dt, n, k_step),
    }
    guard = StrokeGuard(geom, params.limits.stroke_margin_m)
    pipeline = {}
    for algo in ("c3", "classical"):
        m = MotionCueing(replace(params, algorithm=algo), geom.neutral_pose, guard, engaged=True)
        acc = np.empty(n)
        for k in range(n):
            f = np.array([1.0 if k >= k_step else 0.0, 0.0, -G0_MPS2])
            acc[k] = m.step(f_pilot_B_mps2=f, omega_B_radps=np.zeros(3), omega_d1_B_radps2=np.zeros(3),
                            euler_rad=np.zeros(3)).x_d2[0]
        pipeline[algo] = (acc, m.counters.as_dict())
    data: dict = {"step_time_s": t_step, "step_mps2": 1.0, "dt_s": dt,
                  "onset_definition": "time after the step until the platform acceleration first reaches "
                                      "50 % of its own peak",
                  "algorithms": {}}
    onset = {}
    for algo, r in resp.items():
        o = step_onset_s(t, r[:, 2], t_step)
        onset[algo] = o
        ro = step_onset_s(t, pipeline[algo][0], t_step)
        peak_k = int(np.argmax(np.abs(r[k_step:, 2]))) + k_step
        data["algorithms"][algo] = {
            "onset_ms": 1e3 * o,
            "reference_onset_ms": 1e3 * ro,
            "peak_acc_mps2": float(r[peak_k, 2]),
            "peak_time_ms": 1e3 * (t[peak_k] - t_step),
            "max_jerk_mps3": float(np.max(np.abs(r[:, 3]))),
            "acc_step_at_onset_mps2": float(np.max(np.abs(np.diff(r[:, 2])))),
            "final_position_m": float(r[-1, 0]),
            "pipeline_limited_ticks": pipeline[algo][1]["workspace_limited_ticks"],
        }
    added = 1e3 * (onset["c3"] - onset["classical"])
    data["added_delay_ms"] = added
    data["paper_added_delay_ms"] = PAPER_ADDED_DELAY_MS
    data["meets_paper"] = bool(added <= PAPER_ADDED_DELAY_MS)
    if getattr(args, "plot", None):
        data["plot"] = _plot(args.plot, t, resp, pipeline, t_step)
    rows = [f"{a:10s} onset {v['onset_ms']:7.1f} ms  pipeline onset {v['reference_onset_ms']:7.1f} ms  "
            f"peak {v['peak_acc_mps2']:.3f} m/s^2 at {v['peak_time_ms']:.0f} ms  "
            f"largest tick-to-tick acceleration change {v['acc_step_at_onset_mps2']:.4f} m/s^2"
            for a, v in data["algorithms"].items()]
    text = "\n".join(rows + [f"added delay (C3 - classical): {added:.1f} ms (paper: up to {PAPER_ADDED_DELAY_MS:.0f} ms)"])
    return ExperimentResult(data=data, ok=data["meets_paper"], text=text)


def _plot(path, t, resp, pipeline, t_step) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for algo, r in resp.items():
        ax[0].plot(t, r[:, 2], label=f"{algo} high-pass (filter)")
        ax[0].plot(t, pipeline[algo][0], ls=":", label=f"{algo} pipeline reference")
        ax[1].plot(t, r[:, 0], label=algo)
    ax[0].axvline(t_step, color="0.6", lw=0.8)
    ax[0].set_ylabel("platform surge acc [m/s^2]")
    ax[0].legend(fontsize=8)
    ax[0].set_title("Unit surge acceleration step at 1 s (cf. paper Figure 8)")
    ax[1].set_ylabel("platform surge position [m]")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(fontsize=8)
    inset = ax[0].inset_axes([0.55, 0.15, 0.4, 0.4])
    for algo, r in resp.items():
        inset.plot(1e3 * (t - t_step), r[:, 2])
    inset.set_xlim(-10, 120)
    inset.set_xlabel("ms after step", fontsize=7)
    inset.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
