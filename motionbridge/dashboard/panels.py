"""HTML of the dashboard's read-outs, from one :class:`~motionbridge.snapshot.Snapshot`.

Pure string formatting (no viser, no I/O): :mod:`motionbridge.dashboard.app` puts the strings into
``gui.add_html`` elements. Units are converted here, at the edge, and labelled: degrees, mm, bar
(absolute), kN, knots, feet. A value that is not finite is shown as ``—`` in the alarm colour,
never as a number. Classes (``mb-*``) are styled by ``web/dashboard.css``.
"""

from __future__ import annotations

import html
import math

import numpy as np

from motionbridge.conventions import BAR_TO_PA, FT_TO_M, KT_TO_MPS, RAD_TO_DEG
from motionbridge.dashboard.scene_math import limit_bar, stroke_end_distance_m
from motionbridge.platform.limits import AXES

STATE_LEVEL = {
    "off": "idle", "pressurising": "busy", "parked": "idle", "raising": "busy", "neutral": "ready",
    "engaged": "live", "parking": "busy", "fault_descent": "alarm", "estop": "alarm",
}
CYL_NAMES = ("1", "2", "3", "4", "5", "6", "M")


def num(v: float, fmt: str = "{:.1f}") -> str:
    """A number for display, or a dash marked as bad when it is not finite."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return '<span class="mb-bad">—</span>'
    if not math.isfinite(f):
        return '<span class="mb-bad">—</span>'
    return fmt.format(f)


def _row(label: str, value: str, unit: str = "") -> str:
    return f'<tr><th>{label}</th><td class="mb-num">{value}</td><td class="mb-unit">{unit}</td></tr>'


def _cells(values, scale: float, fmt: str) -> str:
    return "".join(f'<td class="mb-num">{num(scale * float(v), fmt)}</td>' for v in values)


def status_html(snap, token_required: bool) -> str:
    """Supervisor state badge, faults, recent events, fade, intensity, algorithm and delay verdict."""
    if snap is None:
        return '<div class="mb-status"><div class="mb-state mb-alarm" data-mb-state="none">NO DATA</div>' \
               '<div class="mb-faults">waiting for the control loop</div></div>'
    level = STATE_LEVEL.get(snap.state, "alarm")
    faults = "".join(f"<li>{html.escape(f)}</li>" for f in snap.faults)
    faults_html = f'<ul class="mb-faults mb-bad">{faults}</ul>' if snap.faults else \
        '<div class="mb-faults mb-good">no active faults</div>'
    events = "".join(f"<li>{html.escape(e)}</li>" for e in reversed(snap.events[-4:]))
    d = snap.delay
    if d.delays_ms:
        ok = d.max_ms < d.limit_ms
        verdict = (f'<span class="mb-pill {"mb-pass" if ok else "mb-fail"}" data-mb-verdict="{"pass" if ok else "fail"}">'
                   f'delay max {num(d.max_ms)} ms {"&lt;" if ok else "&ge;"} {num(d.limit_ms, "{:.0f}")}</span>')
    else:
        verdict = '<span class="mb-pill mb-idle">delay not measured</span>'
    access = "operator token required" if token_required else "local access, no token"
    return (
        f'<div class="mb-status"><div class="mb-state mb-{level}" data-mb-state="{html.escape(snap.state)}">'
        f'{html.escape(snap.state.upper().replace("_", " "))}</div>'
        f'<div class="mb-line">t {num(snap.t_s, "{:.1f}")} s · fade {num(100 * snap.motion_fade, "{:.0f}")} % · '
        f'intensity {num(100 * snap.intensity, "{:.0f}")} % · {html.escape(snap.cueing_algorithm.upper())}</div>'
        f'{faults_html}<div class="mb-line">{verdict} <span class="mb-dim">{access}</span></div>'
        f'<ul class="mb-events">{events}</ul></div>')


def aircraft_html(snap) -> str:
    """Airspeed, altitude, attitude, load factor, stick and throttle; the cueing input beside them."""
    a = snap.aircraft if snap is not None else None
    if a is None:
        return '<div class="mb-card"><h4>Aircraft</h4><div class="mb-dim">no flight model</div></div>'
    e = np.asarray(a.euler_rad) * RAD_TO_DEG
    st = np.asarray(a.stick)
    rows = "".join([
        _row("IAS", num(a.ias_mps / KT_TO_MPS, "{:.0f}"), "kt"),
        _row("Altitude", num(a.altitude_m / FT_TO_M, "{:.0f}"), "ft"),
        _row("Roll", num(e[0]), "deg"), _row("Pitch", num(e[1]), "deg"),
        _row("Heading", num(e[2] % 360.0, "{:.0f}"), "deg"),
        _row("Load factor", num(a.load_factor, "{:.2f}"), "g"),
        _row("Stick pitch / roll", f"{num(st[0], '{:+.2f}')} / {num(st[1], '{:+.2f}')}", ""),
        _row("Pedals", num(st[2], "{:+.2f}"), ""),
        _row("Throttle", num(100 * a.throttle, "{:.0f}"), "%"),
    ])
    events = "".join(f"<li>{html.escape(x)}</li>" for x in reversed(getattr(a, "flight_events", ())[-4:]))
    return (f'<div class="mb-card"><h4>Aircraft</h4><table class="mb-kv">{rows}</table>'
            f'<ul class="mb-events">{events}</ul></div>')


def cueing_html(snap) -> str:
    """Cueing channels: input specific force and rates, output pose (reference)."""
    if snap is None:
        return ""
    a = snap.aircraft
    head = "<tr><th></th><th>x</th><th>y</th><th>z</th></tr>"
    if a is not None:
        rin = (f"<tr><th>f pilot m/s²</th>{_cells(a.f_pilot_B_mps2, 1.0, '{:+.2f}')}</tr>"
               f"<tr><th>ω body deg/s</th>{_cells(a.omega_B_radps, RAD_TO_DEG, '{:+.2f}')}</tr>")
    else:
        rin = '<tr><td colspan="4" class="mb-dim">no cueing input</td></tr>'
    x = np.asarray(snap.pose_ref)
    rout = (f"<tr><th>pose out mm</th>{_cells(x[:3], 1e3, '{:+.0f}')}</tr>"
            f"<tr><th>pose out deg</th>{_cells(x[3:], RAD_TO_DEG, '{:+.2f}')}</tr>")
    return f'<div class="mb-card"><h4>Cueing</h4><table class="mb-grid">{head}{rin}{rout}</table></div>'


def pose_bars_html(snap, neutral_z_m: float) -> str:
    """Reference and measured pose of each axis as bars against Table 1 (heave shown as height)."""
    if snap is None:
        return ""
    lo, hi = np.asarray(snap.pose_limits_lo), np.asarray(snap.pose_limits_hi)
    rows = []
    for i, name in enumerate(AXES):
        ref, meas = float(snap.pose_ref[i]), float(snap.pose_meas[i])
        if i < 3:
            scale, unit, fmt = 1e3, "mm", "{:+.0f}"
        else:
            scale, unit, fmt = RAD_TO_DEG, "deg", "{:+.1f}"
        if i == 2:  # show heave as height above the floor, up positive
            l, h, c, r, m = -hi[2], -lo[2], -neutral_z_m, -ref, -meas
            label, fmt = "heave (height)", "{:.0f}"
        else:
            l, h, c, r, m, label = lo[i], hi[i], 0.0, ref, meas, name
        c = min(max(c, l), h)
        bm, br = limit_bar(m, l, h, c), limit_bar(r, l, h, c)
        rows.append(
            f'<div class="mb-bar-row" data-mb-axis="{name}" data-mb-level="{bm.level}">'
            f'<span class="mb-bar-label">{label}</span>'
            f'<span class="mb-bar mb-{bm.level}"><span class="mb-bar-zero" style="left:{100 * bm.zero_fraction:.1f}%"></span>'
            f'<span class="mb-bar-ref" style="left:{100 * br.fraction:.1f}%"></span>'
            f'<span class="mb-bar-meas" style="left:{100 * bm.fraction:.1f}%"></span></span>'
            f'<span class="mb-num mb-bar-val">{num(m * scale, fmt)}</span><span class="mb-unit">{unit}</span>'
            f'<span class="mb-dim mb-bar-lim">{num(l * scale, "{:.0f}")}…{num(h * scale, "{:.0f}")}</span></div>')
    return ('<div class="mb-card"><h4>Platform pose vs Table 1 <span class="mb-dim">(▮ measured, ▯ reference)'
            '</span></h4>' + "".join(rows) + "</div>")


def tracking_html(snap) -> str:
    """Controller tracking errors: pose (reference - measured), strokes, middle-cylinder force."""
    if snap is None:
        return ""
    e = np.asarray(snap.pose_ref) - np.asarray(snap.pose_meas)
    es = np.asarray(snap.stroke_ref_m) - np.asarray(snap.stroke_m)
    ef = float(snap.force_ref_n[6] - snap.force_n[6])
    rows = "".join([
        _row("pose x y z", " ".join(num(1e3 * v, "{:+.1f}") for v in e[:3]), "mm"),
        _row("pose roll pitch yaw", " ".join(num(RAD_TO_DEG * v, "{:+.2f}") for v in e[3:]), "deg"),
        _row("worst outer stroke", num(1e3 * float(np.max(np.abs(es[:6]))), "{:.1f}"), "mm"),
        _row("middle force", num(ef, "{:+.0f}"), "N"),
    ])
    return f'<div class="mb-card"><h4>Tracking errors</h4><table class="mb-kv">{rows}</table></div>'


def cylinders_html(snap, margin_m: float) -> str:
    """Per-cylinder stroke (and distance to the nearer end), pressures, force and valve command."""
    if snap is None:
        return ""
    head = ("<tr><th>cyl</th><th>stroke mm</th><th>end mm</th><th>p1 bar</th><th>p2 bar</th>"
            "<th>F kN</th><th>F ref kN</th><th>valve</th></tr>")
    rows = []
    for i in range(7):
        d = stroke_end_distance_m(float(snap.stroke_m[i]), float(snap.stroke_max_m[i])) \
            if math.isfinite(float(snap.stroke_m[i])) else float("nan")
        cls = "mb-bad" if not (d > margin_m) else ("mb-warn" if d < 5 * margin_m else "")
        u = float(snap.valve_u[i])
        rows.append(
            f'<tr data-mb-cyl="{CYL_NAMES[i]}"><th>{CYL_NAMES[i]}</th><td class="mb-num">{num(1e3 * snap.stroke_m[i], "{:.0f}")}</td>'
            f'<td class="mb-num {cls}">{num(1e3 * d, "{:.0f}")}</td>'
            f'<td class="mb-num">{num(snap.p1_pa[i] / BAR_TO_PA, "{:.2f}")}</td>'
            f'<td class="mb-num">{num(snap.p2_pa[i] / BAR_TO_PA, "{:.2f}")}</td>'
            f'<td class="mb-num">{num(snap.force_n[i] / 1e3, "{:+.2f}")}</td>'
            f'<td class="mb-num">{num(snap.force_ref_n[i] / 1e3, "{:+.2f}")}</td>'
            f'<td class="mb-num {"mb-warn" if abs(u) > 0.95 else ""}">{num(u, "{:+.2f}")}</td></tr>')
    return (f'<div class="mb-card"><h4>Cylinders <span class="mb-dim">(supply {num(snap.p_supply_pa / BAR_TO_PA, "{:.2f}")}'
            f' bar abs)</span></h4><table class="mb-grid">{head}{"".join(rows)}</table></div>')


def loop_html(snap) -> str:
    """Real-time health: overruns, lateness, bus load and bad frames."""
    if snap is None:
        return ""
    rows = "".join([
        _row("overruns", f'<span class="{"mb-warn" if snap.overruns else ""}">{snap.overruns}</span>', ""),
        _row("lateness p99", num(snap.lateness_p99_us, "{:.0f}"), "µs"),
        _row("CAN bus load", f'<span class="{"mb-bad" if snap.bus_load_percent > 70 else ""}">'
                             f'{num(snap.bus_load_percent, "{:.0f}")}</span>', "%"),
        _row("bad frames", f'<span class="{"mb-warn" if snap.bad_frames else ""}">{snap.bad_frames}</span>', ""),
        _row("joystick", "connected" if snap.joystick_connected else "none (virtual stick)", ""),
        _row("motion source", html.escape(snap.source), ""),
    ] + ([_row("source", f'<span class="mb-bad" data-mb-source-warning>{html.escape(snap.source_warning)}</span>', "")]
         if snap.source_warning else []))
    return f'<div class="mb-card"><h4>Loop and bus</h4><table class="mb-kv">{rows}</table></div>'


def delay_html(delay) -> str:
    """Transport-delay test results: each delay, median, maximum, limit and the verdict."""
    if delay is None or (not delay.delays_ms and not delay.running):
        return ('<div class="mb-card" data-mb-delay="none"><h4>Transport delay</h4>'
                '<div class="mb-dim">no test run yet: press “Run latency test”</div></div>')
    if delay.running and not delay.delays_ms:
        return '<div class="mb-card" data-mb-delay="running"><h4>Transport delay</h4><div>test running…</div></div>'
    ok = delay.max_ms < delay.limit_ms
    each = " ".join(f'<span class="mb-chip {"" if d < delay.limit_ms else "mb-bad"}">{num(d)}</span>'
                    for d in delay.delays_ms)
    style = html.escape(str((delay.last_report or {}).get("style", "")))
    return (
        f'<div class="mb-card" data-mb-delay="{"pass" if ok else "fail"}" data-mb-max-ms="{delay.max_ms:.3f}">'
        f'<h4>Transport delay <span class="mb-dim">{style}</span></h4>'
        f'<div class="mb-verdict {"mb-pass" if ok else "mb-fail"}">{"PASS" if ok else "FAIL"}</div>'
        f'<table class="mb-kv">{_row("median", num(delay.median_ms), "ms")}{_row("maximum", num(delay.max_ms), "ms")}'
        f'{_row("limit", num(delay.limit_ms, "{:.0f}"), "ms")}{_row("runs", str(len(delay.delays_ms)), "")}</table>'
        f'<div class="mb-chips">{each} <span class="mb-unit">ms</span></div>'
        f'{"<div>test running…</div>" if delay.running else ""}</div>')


__all__ = ["num", "status_html", "aircraft_html", "cueing_html", "pose_bars_html", "tracking_html",
           "cylinders_html", "loop_html", "delay_html", "STATE_LEVEL"]
