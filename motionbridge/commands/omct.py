"""``motionbridge omct``: the objective motion cueing test of the cueing chain (docs/cueing.md).

Prints gain and phase per frequency for the ten OMCT responses; ``--json`` gives ``channels``, one
object each with ``name``, ``frequencies_rad_s``, ``gain``, ``phase_deg`` (null where the response is
numerically zero); ``--plot FILE`` draws Bode-style panels per channel.
"""

from __future__ import annotations

import math

from motionbridge.output import emit, table
from motionbridge.config import load_config
from motionbridge.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("omct", help="objective motion cueing test: frequency response of the cueing chain")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--config", metavar="FILE", help="run configuration (TOML) over the defaults")
    p.add_argument("--plot", metavar="FILE", help="write a Bode-style plot (PNG/PDF/SVG) per channel")
    p.add_argument("--channels", metavar="NAMES", default=None,
                   help="comma-separated subset of channels (default: all ten)")
    p.add_argument("--quick", action="store_true", help="every other frequency (6 of 12), for a rough look")
    p.add_argument("--through-platform", action="store_true",
                   help="the whole chain: cueing, kinematics, controllers and the simulated plant; the output is "
                        "the platform's true pose (slow: about an hour of simulated time for all channels)")
    p.add_argument("--frequencies", metavar="LIST", default=None,
                   help="comma-separated indices 0..11 of the OMCT frequencies to run (default: all)")
    p.set_defaults(func=run)


def run(args) -> int:
    from motionbridge.cueing.limiter import StrokeGuard
    from motionbridge.cueing.omct import CHANNELS, FREQUENCIES_RAD_S, cueing_factory, run_omct, settle_time_s
    from motionbridge.cueing.params import params_from_config
    from motionbridge.platform.geometry import geometry_from_config, servoflight

    cfg = load_config(args.config)
    params = params_from_config(cfg)
    geom = geometry_from_config(cfg) if "platform" in cfg else servoflight()
    channels = CHANNELS
    if args.channels:
        names = [n.strip() for n in args.channels.split(",") if n.strip()]
        known = {c.name: c for c in CHANNELS}
        bad = [n for n in names if n not in known]
        if bad:
            raise UserError(f"unknown OMCT channel {bad[0]!r}; choose from {', '.join(known)}")
        channels = tuple(known[n] for n in names)
    freqs = FREQUENCIES_RAD_S[::2] if args.quick else FREQUENCIES_RAD_S
    if args.frequencies:
        try:
            idx = [int(i) for i in args.frequencies.split(",") if i.strip()]
        except ValueError:
            raise UserError(f"--frequencies must be indices 0..11 separated by commas, got {args.frequencies!r}") from None
        if not idx or any(not 0 <= i < len(FREQUENCIES_RAD_S) for i in idx):
            raise UserError(f"--frequencies must be indices 0..11, got {args.frequencies!r}")
        freqs = tuple(FREQUENCIES_RAD_S[i] for i in idx)
    if args.through_platform:
        from motionbridge.cueing.omct import platform_factory

        factory = platform_factory(cfg, params, geom)
        system = "cueing, kinematics, controllers and simulated plant (true platform pose)"
    else:
        factory = cueing_factory(params, geom.neutral_pose, StrokeGuard(geom, params.limits.stroke_margin_m))
        system = "cueing chain (reference pose, no platform)"
    results = run_omct(factory, geom.neutral_pose, settle_time_s(params), channels, freqs,
                       limited_count=lambda s: s.limited_ticks)
    data = {"algorithm": params.algorithm, "system": system, "through_platform": bool(args.through_platform),
            "channels": [r.as_dict() for r in results]}
    if args.plot:
        data["plot"] = _plot(results, args.plot, params.algorithm)
    rows = []
    for r in results:
        for w, gval, ph in zip(r.frequencies_rad_s, r.gain, r.phase_deg):
            rows.append({"channel": r.channel.name, "w_rad_s": float(w), "gain": float(gval),
                         "phase_deg": None if math.isnan(ph) else float(ph)})
    emit(data, args.json, table(rows))
    limited = sum(int(x) for r in results for x in r.limited)
    return 0 if limited == 0 else 1


def _plot(results, path: str, algorithm: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = len(results)
    cols = min(5, n)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(2 * rows, cols, figsize=(3.2 * cols, 4.6 * rows), squeeze=False, sharex=True)
    for i, r in enumerate(results):
        ax_g = axes[2 * (i // cols), i % cols]
        ax_p = axes[2 * (i // cols) + 1, i % cols]
        w = r.frequencies_rad_s
        ax_g.loglog(w, np.maximum(r.gain, 1e-4), "o-", label=algorithm)
        ax_g.axhline(1.0, color="0.6", lw=0.8, ls="--", label="1:1 (aircraft cue)")
        ax_g.set_title(r.channel.name, fontsize=9)
        ax_g.set_ylim(1e-4, 3)
        ph = np.asarray(r.phase_deg, dtype=float)
        ok = np.isfinite(ph)
        if np.any(ok):  # unwrapped for reading, starting in (-180, 180]
            ph[ok] = np.degrees(np.unwrap(np.radians(ph[ok])))
        ax_p.semilogx(w, ph, "o-")
        ax_p.axhline(0.0, color="0.6", lw=0.8, ls="--")
        ax_p.set_xlabel("w [rad/s]")
        if i % cols == 0:
            ax_g.set_ylabel("gain [-]")
            ax_p.set_ylabel("phase [deg]")
    for j in range(n, rows * cols):
        axes[2 * (j // cols), j % cols].axis("off")
        axes[2 * (j // cols) + 1, j % cols].axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("OMCT structure (ICAO Doc 9625 frequencies 0.1-15.85 rad/s) - cueing chain; "
                 "dashed: unity gain / zero phase (ideal 1:1 cue), no fidelity boundaries drawn", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
