"""``motionbridge experiment roll-tracking``: the paper's Figures 9-11 (section 5.2).

The platform follows a C3-smooth roll of 10 degrees in 2.5 s (septic smoothstep), holds 1 s and
returns, in closed loop with the simulated plant (all non-ideal effects on unless
``--ideal-plant``), the controller's model wrong by the configured mismatch (times ``--mismatch``).
Errors are the plant's true pose and strokes against the reference, from ``SETTLE_S`` after the
closed loop starts (the first half second settles the reset's chamber pressures) to the end.

``motion_delay_ms`` (docs/control.md): the time from the reference roll first leaving neutral by
0.05 deg (0.5 % of the move) to the true roll doing the same: the paper's "delay from the beginning
of the motion" (Figure 11). ``lag_ms`` is the time shift of the reference that best fits the
measured roll during the move.
"""

from __future__ import annotations

import numpy as np

from motionbridge.config import load_config
from motionbridge.conventions import DEG_TO_RAD, RAD_TO_DEG
from motionbridge.experiments import ExperimentResult
from motionbridge.experiments._closed_loop import lag_ms, onset_delay_ms, run_closed_loop
from motionbridge.platform.geometry import geometry_from_config
from motionbridge.platform.trajectory import AxisMove

NAME = "roll-tracking"
HELP = "10 deg roll in 2.5 s through controllers and simulated plant (paper Figures 9-11)"

PAPER = {"max_roll_error_deg": 0.3, "max_actuator_error_mm": 10.0, "motion_delay_ms": 60.0}
ONSET_THRESHOLD_DEG = 0.05
SETTLE_S = 0.5


def add_common_arguments(p) -> None:
    p.add_argument("--mismatch", type=float, default=1.0, help="scale of the controller's model errors (default 1)")
    p.add_argument("--ideal-plant", action="store_true", help="switch every non-ideal plant effect off")
    p.add_argument("--seed", type=int, default=1, help="seed of the sensor noise")
    p.add_argument("--plot", metavar="FILE", help="write a figure like the paper's (PNG)")


def add_arguments(p) -> None:
    add_common_arguments(p)


def roll_move() -> AxisMove:
    return AxisMove(axis=3, amplitude=10.0 * DEG_TO_RAD, start_s=1.0, rise_s=2.5, hold_s=1.0)


def simulate(args):
    cfg = load_config(args.config)
    geom = geometry_from_config(cfg)
    move = roll_move()
    rec = run_closed_loop(cfg, lambda t: move.sample(geom.neutral_pose, t), move.end_s + 1.0,
                          mismatch_scale=args.mismatch, ideal_plant=args.ideal_plant, seed=args.seed)
    return move, rec


def roll_metrics(move, rec) -> dict:
    w = rec.t_s >= SETTLE_S
    err = (rec.pose_true - rec.x_ref)[w]
    t = rec.t_s
    during = (t >= move.start_s) & (t <= move.start_s + move.rise_s)
    return {
        "max_roll_error_deg": float(np.max(np.abs(err[:, 3])) * RAD_TO_DEG),
        "max_cross_axis_error_deg": float(np.max(np.abs(err[:, 4:6])) * RAD_TO_DEG),
        "max_cross_axis_error_mm": float(np.max(np.abs(err[:, :3])) * 1e3),
        "max_actuator_error_mm": float(np.max(np.abs(rec.stroke_true_m[w, :6] - rec.stroke_ref_m[w, :6])) * 1e3),
        "motion_delay_ms": onset_delay_ms(t, rec.x_ref[:, 3] * RAD_TO_DEG, rec.pose_true[:, 3] * RAD_TO_DEG,
                                          ONSET_THRESHOLD_DEG),
        "lag_ms": lag_ms(t[during], rec.x_ref[during, 3], rec.pose_true[during, 3]),
        "valve_saturation_fraction": float(np.mean(rec.saturated[w, :6])),
        "forward_kinematics_failures": int(rec.fk_failures),
    }


def plot_roll(move, rec, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rec.t_s
    err = rec.pose_true - rec.x_ref
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    ax[0, 0].plot(t, rec.x_ref[:, 3] * RAD_TO_DEG, "k--", label="reference")
    ax[0, 0].plot(t, rec.pose_true[:, 3] * RAD_TO_DEG, label="platform (true)")
    ax[0, 0].set(title="Roll tracking (cf. paper Fig. 9)", xlabel="t [s]", ylabel="roll [deg]")
    ax[0, 0].legend()
    for i, name in enumerate(("x", "y", "z")):
        ax[0, 1].plot(t, err[:, i] * 1e3, label=f"{name} [mm]")
    for i, name in ((4, "pitch"), (5, "yaw")):
        ax[0, 1].plot(t, err[:, i] * RAD_TO_DEG * 10, label=f"{name} [0.1 deg]")
    ax[0, 1].plot(t, err[:, 3] * RAD_TO_DEG * 10, "k", lw=0.8, label="roll [0.1 deg]")
    ax[0, 1].set(title="Pose errors", xlabel="t [s]")
    ax[0, 1].legend(fontsize=8)
    for i in range(6):
        ax[1, 0].plot(t, (rec.stroke_true_m[:, i] - rec.stroke_ref_m[:, i]) * 1e3, label=f"cyl {i + 1}")
    ax[1, 0].set(title="Actuator errors (cf. Fig. 10)", xlabel="t [s]", ylabel="stroke error [mm]")
    ax[1, 0].legend(fontsize=8)
    z = (t > move.start_s - 0.05) & (t < move.start_s + 0.4)
    ax[1, 1].plot(t[z], rec.x_ref[z, 3] * RAD_TO_DEG, "k--", label="reference")
    ax[1, 1].plot(t[z], rec.pose_true[z, 3] * RAD_TO_DEG, label="platform")
    ax[1, 1].axhline(ONSET_THRESHOLD_DEG, color="grey", lw=0.5)
    ax[1, 1].set(title="Start of the motion (cf. Fig. 11)", xlabel="t [s]", ylabel="roll [deg]")
    ax[1, 1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run(args) -> ExperimentResult:
    move, rec = simulate(args)
    data = roll_metrics(move, rec)
    data.update({"mismatch": args.mismatch, "ideal_plant": bool(args.ideal_plant), "paper": PAPER})
    ok = (data["max_roll_error_deg"] <= PAPER["max_roll_error_deg"]
          and data["max_actuator_error_mm"] <= PAPER["max_actuator_error_mm"]
          and data["motion_delay_ms"] <= PAPER["motion_delay_ms"])
    data["meets_paper"] = bool(ok)
    if args.plot:
        plot_roll(move, rec, args.plot)
        data["plot"] = args.plot
    return ExperimentResult(data, ok)
