"""``motionbridge report DIR``: PNG plots of a recorded run (tracking, forces, pressures, timing)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from motionbridge.output import emit
from motionbridge.io.recording import read_can_log, read_telemetry


def register(sub) -> None:
    p = sub.add_parser("report", help="write PNG plots of a recorded run")
    p.add_argument("recording", metavar="DIR", help="a folder written by 'motionbridge run --record'")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: DIR/report)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def write_report(recording: str | Path, out: str | Path | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tel = read_telemetry(recording)
    out_dir = Path(out) if out else Path(recording) / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    t = tel.columns["t_s"]
    files = []

    def save(fig, name):
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=80)
        plt.close(fig)
        files.append(str(path))

    x_ref, x_meas = tel.vector("x_ref"), tel.vector("pose_meas")
    fig, ax = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    names = ("x [m]", "y [m]", "height [m]", "roll [deg]", "pitch [deg]", "yaw [deg]")
    for i in range(6):
        a = ax[i % 3, i // 3]
        scale = -1.0 if i == 2 else (180 / math.pi if i >= 3 else 1.0)
        a.plot(t, scale * x_ref[:, i], "k--", lw=1, label="reference")
        a.plot(t, scale * x_meas[:, i], lw=1, label="measured")
        a.set_ylabel(names[i])
    ax[0, 0].legend()
    ax[2, 0].set_xlabel("t [s]")
    ax[2, 1].set_xlabel("t [s]")
    fig.suptitle("Platform pose: reference and measured (forward kinematics)")
    save(fig, "tracking.png")

    f, f_ref = tel.vector("force_n"), tel.vector("force_ref_n")
    fig, ax = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    ax[0].plot(t, f_ref[:, 6], "k--", label="middle: reference")
    ax[0].plot(t, f[:, 6], lw=0.8, label="middle: sensed")
    ax[0].set_ylabel("force [N]")
    ax[0].legend()
    for i in range(6):
        ax[1].plot(t, f[:, i], lw=0.8, label=f"cyl {i + 1}")
    ax[1].set(xlabel="t [s]", ylabel="outer forces [N]")
    ax[1].legend(fontsize=7, ncol=6)
    save(fig, "forces.png")

    p1, p2 = tel.vector("p1_pa"), tel.vector("p2_pa")
    fig, ax = plt.subplots(1, 1, figsize=(12, 5))
    for i in range(7):
        ax.plot(t, p1[:, i] / 1e5, lw=0.7, label=f"p1 cyl {i + 1}")
        ax.plot(t, p2[:, i] / 1e5, lw=0.7, ls="--", label=f"p2 cyl {i + 1}")
    ax.plot(t, tel.columns["p_supply_pa"] / 1e5, "k", lw=1.2, label="supply")
    ax.set(xlabel="t [s]", ylabel="pressure [bar abs]", title="Chamber and supply pressures")
    ax.legend(fontsize=6, ncol=8)
    save(fig, "pressures.png")

    comp = tel.columns["compute_us"]
    over = tel.columns["overruns"]
    fig, ax = plt.subplots(2, 1, figsize=(12, 6))
    ax[0].plot(t, comp, lw=0.5)
    ax[0].set(ylabel="bridge compute per tick [us]", title="Timing")
    ax[1].plot(t, over)
    ax[1].set(xlabel="t [s]", ylabel="overruns (cumulative)")
    save(fig, "timing.png")

    n_frames = len(read_can_log(recording))
    states = tel.columns["state"]
    changes = [(float(t[i]), str(states[i])) for i in range(len(t)) if i == 0 or states[i] != states[i - 1]]
    return {
        "recording": str(recording), "ticks": tel.n, "duration_s": float(t[-1] - t[0]) if tel.n else 0.0,
        "can_frames": n_frames, "states": changes, "overruns": int(over[-1]) if tel.n else 0,
        "compute_us_p50": float(np.percentile(comp, 50)), "compute_us_p99": float(np.percentile(comp, 99)),
        "unreadable_parts": list(tel.unreadable_parts), "files": files,
    }


def run(args) -> int:
    data = write_report(args.recording, args.out)
    emit(data, args.json)
    return 0
