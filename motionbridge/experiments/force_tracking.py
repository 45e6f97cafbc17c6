"""``motionbridge experiment force-tracking``: the paper's Figure 12 (section 5.2).

The middle cylinder's force during the roll manoeuvre of ``roll-tracking``: its true pneumatic force
(A2 p2 - A1 p1 - p0 (A2 - A1), the plant's truth) against the force distribution's reference
(eq 70). ``max_force_error_n`` is over the run from 0.5 s after the loop starts (as roll-tracking). The sensed force (from the noisy pressure
sensors, 500 Pa rms each) is reported beside it: its error is dominated by the sensor noise (about
8 N rms on the 125 mm bore).
"""

from __future__ import annotations

import numpy as np

from motionbridge.experiments import ExperimentResult
from motionbridge.experiments.roll_tracking import SETTLE_S, add_common_arguments, simulate

NAME = "force-tracking"
HELP = "middle-cylinder force tracking during the roll manoeuvre (paper Figure 12)"

PAPER_MAX_FORCE_ERROR_N = 10.0


def add_arguments(p) -> None:
    add_common_arguments(p)


def plot_force(rec, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rec.t_s
    fig, ax = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    ax[0].plot(t, rec.force_ref_n[:, 6], "k--", label="reference (eq 70)")
    ax[0].plot(t, rec.force_true_n[:, 6], label="true")
    ax[0].plot(t, rec.force_sensed_n[:, 6], lw=0.5, alpha=0.6, label="sensed")
    ax[0].set(title="Middle cylinder force (cf. paper Fig. 12)", ylabel="force [N]")
    ax[0].legend()
    ax[1].plot(t, rec.force_true_n[:, 6] - rec.force_ref_n[:, 6], label="true - reference")
    ax[1].plot(t, rec.force_sensed_n[:, 6] - rec.force_ref_n[:, 6], lw=0.5, alpha=0.6, label="sensed - reference")
    ax[1].set(xlabel="t [s]", ylabel="error [N]")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def force_metrics(rec) -> dict:
    w = rec.t_s >= SETTLE_S
    e_true = rec.force_true_n[w, 6] - rec.force_ref_n[w, 6]
    e_sensed = rec.force_sensed_n[w, 6] - rec.force_ref_n[w, 6]
    return {
        "max_force_error_n": float(np.max(np.abs(e_true))),
        "rms_force_error_n": float(np.sqrt(np.mean(e_true**2))),
        "max_sensed_force_error_n": float(np.max(np.abs(e_sensed))),
        "rms_sensed_force_error_n": float(np.sqrt(np.mean(e_sensed**2))),
        "middle_force_range_n": [float(rec.force_ref_n[:, 6].min()), float(rec.force_ref_n[:, 6].max())],
        "middle_valve_saturation_fraction": float(np.mean(rec.saturated[w, 6])),
    }


def run(args) -> ExperimentResult:
    _, rec = simulate(args)
    data = force_metrics(rec)
    data.update({"mismatch": args.mismatch, "ideal_plant": bool(args.ideal_plant),
                 "paper_max_force_error_n": PAPER_MAX_FORCE_ERROR_N})
    ok = data["max_force_error_n"] <= PAPER_MAX_FORCE_ERROR_N
    data["meets_paper"] = bool(ok)
    if args.plot:
        plot_force(rec, args.plot)
        data["plot"] = args.plot
    return ExperimentResult(data, ok)
