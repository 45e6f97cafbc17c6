"""The operator dashboard: a Viser page with the 3D platform, the read-outs, the charts and the controls.

Threads and data flow (the control loop never waits for the browser):

* the loop publishes :class:`~motionbridge.snapshot.Snapshot` objects into a
  :class:`~motionbridge.snapshot.SnapshotBox`; the dashboard's own thread takes the latest one at
  ``rate_hz`` (30-60 Hz), moves the scene, and refreshes the HTML read-outs and the uPlot charts at
  lower rates. Sending to the browsers is viser's job (its own event loop), so a slow, many or
  vanishing clients only cost that thread;
* operator controls post :class:`~motionbridge.snapshot.Command` objects into a
  :class:`~motionbridge.snapshot.CommandQueue` (non-blocking); the dashboard never touches controller
  or supervisor state.

Access (issue 8): the server binds 127.0.0.1 unless told otherwise; another address needs an
``operator_token``. When a token is configured every command except e-stop carries the client's token
in ``Command.token`` and is refused here (a notification to that client) unless the token matches;
the runtime checks again. E-stop is open to every client and takes one click; Raise and Engage ask for
confirmation in a dialog.

Drawing math (frames, cylinder transforms, colours) lives in :mod:`.scene_math`; the HTML in
:mod:`.panels`; the cockpit shell and the page's CSS in ``web/``.
"""

from __future__ import annotations

import collections
import hmac
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import viser

from motionbridge.conventions import RAD_TO_DEG
from motionbridge.dashboard import panels
from motionbridge.dashboard import scene_math as sm
from motionbridge.io.net import is_loopback
from motionbridge.snapshot import Command, CommandQueue, Snapshot, SnapshotBox

WEB_DIR = Path(__file__).resolve().parents[2] / "web"

#: Cockpit part colours (RGB) and opacities by OBJ object name (web/make_cockpit.py).
PART_STYLE = {
    "tub": ((222, 226, 232), None), "panel": ((38, 42, 48), None), "glareshield": ((30, 32, 36), None),
    "display_pfd": ((40, 120, 200), None), "display_mfd": ((40, 120, 200), None),
    "seat_left": ((70, 74, 82), None), "seat_right": ((70, 74, 82), None),
    "stick_left": ((25, 25, 25), None), "stick_right": ((25, 25, 25), None), "throttle": ((25, 25, 25), None),
    "canopy": ((150, 200, 235), 0.22), "screen": ((236, 238, 240), 0.55),
}
#: Shadows cost a render pass per light on every frame; the page draws 30-60 frames a second and
#: must stay cheap on software WebGL, so the scene does without them.
NO_SHADOW = {"cast_shadow": False, "receive_shadow": False}
GHOST_PARTS = ("tub", "canopy", "panel")
COMMAND_KINDS_GATED = frozenset({"raise", "engage", "park", "reset", "intensity", "algorithm", "stick",
                                 "latency_test", "engine"})
EYE_LEFT_SEAT_Cup_m = (-0.10, 0.30, 1.05)  # left pilot's eyes, in the plate's z-up frame
#: Camera presets in W (z up): (position, look_at, up).
OPERATOR_VIEW = ((-3.3, 3.0, 2.9), (0.1, 0.0, 1.45), (0.0, 0.0, 1.0))
SIDE_VIEW = ((0.0, -5.2, 1.7), (0.0, 0.0, 1.45), (0.0, 0.0, 1.0))


def load_obj(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Objects of a triangle OBJ file (``o``, ``v``, ``f`` lines; global 1-based indices) as
    name -> (vertices (V, 3), faces (F, 3) indexed into that object's vertices)."""
    verts: list[list[float]] = []
    objs: dict[str, list[tuple[int, int, int]]] = collections.OrderedDict()
    name = "default"
    for line in Path(path).read_text().splitlines():
        if line.startswith("o "):
            name = line[2:].strip()
            objs.setdefault(name, [])
        elif line.startswith("v "):
            verts.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("f "):
            idx = [int(t.split("/")[0]) - 1 for t in line.split()[1:]]
            for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                objs.setdefault(name, []).append((idx[0], idx[k], idx[k + 1]))
    v_all = np.array(verts, dtype=float)
    out = {}
    for n, faces in objs.items():
        f = np.array(faces, dtype=np.int64)
        used, inv = np.unique(f, return_inverse=True)
        out[n] = (v_all[used], inv.reshape(f.shape))
    return out


@dataclass(frozen=True)
class DashboardStats:
    """What the dashboard thread did: scene frames drawn, the last snapshot sequence shown, clients
    connected now, commands posted and refused (bad token)."""

    frames: int
    last_seq: int
    clients: int
    posted: int
    refused: int


class _ClientControls:
    """The controls of one browser tab (their values are per client: the token above all)."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.token = None
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        self.stick_folder = None
        self.last_state = None
        self.last_joystick = None


class Dashboard:
    """The operator page, served by Viser on ``host:port`` (``port=0`` picks a free port).

    ``snapshots``/``commands``: the runtime's interfaces; ``geometry``: a
    :class:`~motionbridge.platform.geometry.PlatformGeometry` for drawing. ``operator_token``: see the
    module docstring; required when ``host`` is not a loopback address.
    """

    def __init__(self, snapshots: SnapshotBox, commands: CommandQueue, geometry, host: str = "127.0.0.1",
                 port: int = 8080, operator_token: str | None = None, *, rate_hz: float = 30.0,
                 panel_rate_hz: float = 10.0, chart_rate_hz: float = 5.0, chart_window_s: float = 20.0,
                 algorithms: tuple[str, ...] = ("c3", "classical"), web_dir: Path | None = None) -> None:
        if not (30.0 <= rate_hz <= 60.0):
            raise ValueError(f"rate_hz must be in [30, 60] (the page reads snapshots at 30-60 Hz), got {rate_hz!r}")
        for name, v in (("panel_rate_hz", panel_rate_hz), ("chart_rate_hz", chart_rate_hz)):
            if not (0.5 <= v <= rate_hz):
                raise ValueError(f"{name} must be in [0.5, rate_hz], got {v!r}")
        if not (2.0 <= chart_window_s <= 600.0):
            raise ValueError(f"chart_window_s must be in [2, 600] s, got {chart_window_s!r}")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ValueError(f"port must be an integer in [0, 65535], got {port!r}")
        if operator_token is not None and (not isinstance(operator_token, str) or len(operator_token) < 8):
            raise ValueError("operator_token must be a string of at least 8 characters")
        if not is_loopback(host) and operator_token is None:
            raise ValueError(f"binding the dashboard to {host!r} (not loopback) needs an operator token")
        self.snapshots, self.commands, self.geom = snapshots, commands, geometry
        self.host, self._port, self._token = host, port, operator_token
        self.rate_hz, self.panel_rate_hz, self.chart_rate_hz = rate_hz, panel_rate_hz, chart_rate_hz
        self.algorithms = tuple(algorithms)
        self.web_dir = Path(web_dir) if web_dir is not None else WEB_DIR
        self._n_chart = int(round(chart_window_s * rate_hz))
        self._server: viser.ViserServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._clients: dict[int, _ClientControls] = {}
        self._frames = 0
        self._last_seq = 0
        self._posted = 0
        self._refused = 0
        self._last_snapshot: Snapshot | None = None
        self._colour_cache: dict[str, tuple[int, int, int]] = {}
        self._report_id = None
        self.lengths_barrel_m, self.lengths_rod_m = sm.barrel_rod_lengths_m(geometry.retracted_length_m,
                                                                            geometry.stroke_m)

    # ------------------------------------------------------------ lifecycle and inspection
    @property
    def port(self) -> int:
        return self._server.get_port() if self._server is not None else self._port

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    @property
    def server(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("Dashboard not started")
        return self._server

    def start(self) -> None:
        if self._server is not None:
            raise RuntimeError("Dashboard already started")
        port = self._port if self._port else _free_port(self.host)
        self._server = viser.ViserServer(host=self.host, port=port, verbose=False)
        self._build_scene()
        self._build_panels()
        self._server.on_client_connect(self._on_connect)
        self._server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._run, name="dashboard", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._server is not None:
            self._server.stop()

    def stats(self) -> DashboardStats:
        with self._lock:
            return DashboardStats(self._frames, self._last_seq, len(self._clients), self._posted, self._refused)

    def shown_snapshot(self) -> Snapshot | None:
        """The snapshot the scene and the read-outs show now."""
        return self._last_snapshot

    def plate_node_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, wxyz) of the measured top plate's scene node, as viser holds it (world, z up)."""
        return np.array(self._plate.position), np.array(self._plate.wxyz)

    # ------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        s, g = self._server.scene, self.geom
        s.set_up_direction("+z")
        s.configure_default_lights(enabled=True, cast_shadow=False)
        s.add_grid("/floor", width=8.0, height=8.0, cell_size=0.5, section_size=1.0, plane_color=(40, 46, 54),
                   plane_opacity=1.0, cell_color=(70, 78, 88), section_color=(100, 110, 122), shadow_opacity=0.0)
        base_W = sm.points_to_world(g.base_joints_B_m)
        order = np.argsort(np.arctan2(base_W[:, 1], base_W[:, 0]))
        ring = base_W[order]
        seg = [[ring[i], ring[(i + 1) % 6]] for i in range(6)] + [[p, sm.points_to_world(g.mid_base_B_m)] for p in ring]
        s.add_line_segments("/base/frame", np.array(seg) + np.array([0, 0, 0.03]), (120, 130, 142), thickness=0.06)
        for i, p in enumerate(base_W):
            s.add_icosphere(f"/base/joint{i}", radius=0.05, color=(90, 98, 108), position=p, **NO_SHADOW)
        s.add_icosphere("/base/joint_mid", radius=0.07, color=(90, 98, 108), position=sm.points_to_world(g.mid_base_B_m),
                        **NO_SHADOW)
        self._barrels, self._rods = [], []
        for i in range(7):
            r = 0.5 * float(g.bore_m[i]) + 0.012
            vb, fb = sm.tube_mesh(r, float(self.lengths_barrel_m[i]))
            vr, fr = sm.tube_mesh(max(0.5 * float(g.rod_m[i]), 0.008) * 1.3, float(self.lengths_rod_m[i]))
            self._barrels.append(s.add_mesh_simple(f"/cylinders/{i}/barrel", vb, fb, color=(150, 156, 164), **NO_SHADOW))
            self._rods.append(s.add_mesh_simple(f"/cylinders/{i}/rod", vr, fr, color=(205, 210, 216), **NO_SHADOW))
        deck_v, deck_f = sm.deck_mesh_Cup(g.top_joints_C_m)
        parts = self._load_cockpit()
        self._plate = s.add_frame("/plate", show_axes=False)
        s.add_mesh_simple("/plate/deck", deck_v, deck_f, color=(96, 104, 116), **NO_SHADOW)
        s.add_frame("/plate/axes", show_axes=True, axes_length=0.35, axes_radius=0.012)
        for name, (v, f) in parts.items():
            colour, opacity = PART_STYLE.get(name, ((180, 180, 180), None))
            s.add_mesh_simple(f"/plate/cockpit/{name}", v, f, color=colour, opacity=opacity,
                              side="double" if opacity is not None else "front", **NO_SHADOW)
        self._ghost = s.add_frame("/ghost", show_axes=False)
        s.add_mesh_simple("/ghost/deck", deck_v, deck_f, color=(95, 180, 255), wireframe=True, **NO_SHADOW)
        for name in GHOST_PARTS:
            if name in parts:
                v, f = parts[name]
                s.add_mesh_simple(f"/ghost/{name}", v, f, color=(95, 180, 255), wireframe=True, **NO_SHADOW)
        s.add_light_directional("/light/key", color=(255, 255, 255), intensity=1.2,
                                wxyz=sm.quat_wxyz_from_R(sm.rotation_z_to((-1.0, 0.6, 1.5))))
        self._limits = s.add_line_segments(
            "/limits/box", sm.workspace_box_segments_W(self._table1_lo()[:3], self._table1_hi()[:3]),
            (240, 170, 40), thickness=0.015)
        cam = self._server.initial_camera
        cam.position, cam.look_at, cam.up = OPERATOR_VIEW
        self._draw_pose(g.neutral_pose, g.neutral_pose)

    def _table1_lo(self) -> np.ndarray:
        from motionbridge.platform.limits import TABLE1
        return TABLE1.lo

    def _table1_hi(self) -> np.ndarray:
        from motionbridge.platform.limits import TABLE1
        return TABLE1.hi

    def _load_cockpit(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        path = self.web_dir / "da42_cockpit.obj"
        if not path.is_file():
            raise FileNotFoundError(f"cockpit model not found: {path} (generate it with web/make_cockpit.py)")
        return load_obj(path)

    def _draw_pose(self, pose_meas, pose_ref) -> None:
        wp = sm.pose_to_world(pose_meas)
        self._plate.position, self._plate.wxyz = wp.position_W_m, wp.wxyz
        wr = sm.pose_to_world(pose_ref)
        self._ghost.position, self._ghost.wxyz = wr.position_W_m, wr.wxyz
        for i, c in enumerate(sm.cylinder_draws(self.geom, pose_meas)):
            self._barrels[i].position, self._barrels[i].wxyz = c.base_W_m, c.barrel_wxyz
            self._rods[i].position, self._rods[i].wxyz = c.top_W_m, c.rod_wxyz

    def _set_colour(self, key: str, handle, colour: tuple[int, int, int]) -> None:
        if self._colour_cache.get(key) != colour:
            self._colour_cache[key] = colour
            handle.color = colour

    def _draw(self, snap: Snapshot) -> None:
        pm, pr = np.asarray(snap.pose_meas, float), np.asarray(snap.pose_ref, float)
        if not (np.all(np.isfinite(pm)) and np.all(np.isfinite(pr))):
            return  # the read-outs show the bad values; the scene keeps the last good pose
        self._draw_pose(pm, pr)
        g = self.geom
        push = g.max_push_force_n(float(snap.p_supply_pa) - 101325.0)
        pull = g.max_pull_force_n(float(snap.p_supply_pa) - 101325.0)
        for i in range(7):
            self._set_colour(f"b{i}", self._barrels[i], sm.force_colour(float(snap.force_n[i]), float(push[i]),
                                                                         float(abs(pull[i]))))
            self._set_colour(f"r{i}", self._rods[i], sm.stroke_end_colour(
                float(snap.stroke_m[i]), float(snap.stroke_max_m[i]), g.stroke_margin_m, 5 * g.stroke_margin_m))

    # ------------------------------------------------------------ panels (shared by all clients)
    def _build_panels(self) -> None:
        gui = self._server.gui
        gui.configure_theme(dark_mode=True, show_logo=False, show_share_button=False, brand_color=(31, 111, 184),
                            control_width="large")
        gui.set_panel_label("motionbridge · operator")
        css = (self.web_dir / "dashboard.css").read_text() if (self.web_dir / "dashboard.css").is_file() else ""
        self._status = gui.add_html(f"<style>{css}</style>" + panels.status_html(None, self._token is not None),
                                    order=0)
        with gui.add_folder("Transport delay", order=200):
            self._delay = gui.add_html(panels.delay_html(None))
            self._fig15 = gui.add_uplot(
                (np.array([0.0, 1.0]), np.zeros(2), np.zeros(2)),
                ({"label": "t ms"}, {"label": "stick (norm.)", "stroke": "#f2b233", "width": 2, "scale": "in"},
                 {"label": "pitch deg", "stroke": "#4cd07d", "width": 2, "scale": "deg"}),
                title="Stick to platform pitch (Fig. 15)", height=170,
                scales={"x": {"time": False}, "in": {"auto": True}, "deg": {"auto": True}},
                axes=({"stroke": "#a9b6c4"}, {"scale": "in", "stroke": "#f2b233"},
                      {"scale": "deg", "side": 1, "stroke": "#4cd07d"}))
        left = gui.add_panel()
        with left.add_tab("Flight", viser.Icon.PLANE):
            self._aircraft = gui.add_html(panels.aircraft_html(None))
            self._cueing = gui.add_html("")
        with left.add_tab("Platform", viser.Icon.CUBE):
            self._pose = gui.add_html("")
            self._tracking = gui.add_html("")
        with left.add_tab("Cylinders", viser.Icon.TABLE):
            self._cylinders = gui.add_html("")
        with left.add_tab("Loop", viser.Icon.CPU):
            self._loop = gui.add_html("")
        left.dock_left()
        left.set_width(430)
        charts = gui.add_panel()
        with charts.add_tab("Charts", viser.Icon.CHART_LINE):
            z = np.zeros(2)
            t = np.array([0.0, 1.0])
            axes = ({"stroke": "#a9b6c4"}, {"stroke": "#a9b6c4"})
            self._chart_att = gui.add_uplot(
                (t, z, z, z, z),
                ({"label": "t s"}, {"label": "roll ref", "stroke": "#5fb4ff", "dash": [5, 4]},
                 {"label": "roll", "stroke": "#5fb4ff", "width": 2},
                 {"label": "pitch ref", "stroke": "#ff8a5c", "dash": [5, 4]},
                 {"label": "pitch", "stroke": "#ff8a5c", "width": 2}),
                title="Roll and pitch, deg", height=150, scales={"x": {"time": False}}, axes=axes)
            self._chart_heave = gui.add_uplot(
                (t, z, z), ({"label": "t s"}, {"label": "height ref", "stroke": "#c792ea", "dash": [5, 4]},
                            {"label": "height", "stroke": "#c792ea", "width": 2}),
                title="Heave (height above floor), m", height=130, scales={"x": {"time": False}}, axes=axes)
            self._chart_force = gui.add_uplot(
                (t, z, z), ({"label": "t s"}, {"label": "F ref", "stroke": "#f2b233", "dash": [5, 4]},
                            {"label": "F", "stroke": "#f2b233", "width": 2}),
                title="Middle cylinder force, kN", height=130, scales={"x": {"time": False}}, axes=axes)
        charts.dock_below(left)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(400)
        self._hist = collections.deque(maxlen=self._n_chart)

    # ------------------------------------------------------------ per-client controls
    def _on_connect(self, client: viser.ClientHandle) -> None:
        cc = _ClientControls(client)
        gui = client.gui
        with gui.add_folder("Operator controls", order=10):
            cc.token = gui.add_text("Operator token", "", hint="required for every command but E-STOP"
                                    if self._token else "no token configured (local access)",
                                    disabled=self._token is None)
            b = cc.buttons
            b["estop"] = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP,
                                        hint="emergency stop: one click, always available")
            b["raise"] = gui.add_button("Raise", color="gray", icon=viser.Icon.ARROW_BIG_UP)
            b["engage"] = gui.add_button("Engage", color="green", icon=viser.Icon.PLAYER_PLAY)
            b["park"] = gui.add_button("Park", color="blue", icon=viser.Icon.ARROW_BIG_DOWN)
            b["reset"] = gui.add_button("Reset", color="gray", icon=viser.Icon.REFRESH)
            b["estop"].on_click(lambda e: self._post(e.client, "estop"))
            b["raise"].on_click(lambda e: self._confirm(e.client, "raise", "Raise the platform to neutral?"))
            b["engage"].on_click(lambda e: self._confirm(e.client, "engage", "Engage motion? The platform will move."))
            b["park"].on_click(lambda e: self._post(e.client, "park"))
            b["reset"].on_click(lambda e: self._post(e.client, "reset"))
            inten = gui.add_slider("Motion intensity", min=0.0, max=1.0, step=0.05, initial_value=1.0)
            inten.on_update(lambda e: self._post(e.client, "intensity", float(e.target.value)))
            algo = gui.add_dropdown("Cueing algorithm", self.algorithms, initial_value=self.algorithms[0])
            algo.on_update(lambda e: self._post(e.client, "algorithm", str(e.target.value)))
            cams = gui.add_button_group("Camera", ("Operator", "Side", "Pilot's eye"))
            cams.on_click(lambda e: self._camera(e.client, str(e.target.value)))
        cc.stick_folder = gui.add_folder("Virtual stick (no joystick)", order=20, expand_by_default=False)
        with cc.stick_folder:
            sliders = {k: gui.add_slider(k.capitalize(), min=lo, max=1.0, step=0.02, initial_value=v0)
                       for k, lo, v0 in (("pitch", -1.0, 0.0), ("roll", -1.0, 0.0), ("yaw", -1.0, 0.0),
                                         ("throttle", 0.0, 0.7))}

            def send_stick(e) -> None:
                self._post(e.client, "stick", {k: float(s.value) for k, s in sliders.items()})

            for s in sliders.values():
                s.on_update(send_stick)
            centre = gui.add_button("Centre stick", icon=viser.Icon.FOCUS_CENTERED)

            @centre.on_click
            def _(e) -> None:
                for k in ("pitch", "roll", "yaw"):
                    sliders[k].value = 0.0
                send_stick(e)
        with gui.add_folder("Engine failure (instructor)", order=30, expand_by_default=False):
            eng = gui.add_button_group("Engine", ("Fail left", "Fail right", "Feather left", "Feather right",
                                                  "Restore left", "Restore right"))
            eng.on_click(lambda e: self._post(e.client, "engine", {"action": str(e.target.value).split()[0].lower(),
                                                                   "side": str(e.target.value).split()[1]}))
        with gui.add_folder("Latency test", order=190):
            runs = gui.add_slider("Runs", min=1, max=20, step=1, initial_value=5)
            lt = gui.add_button("Run latency test", icon=viser.Icon.CLOCK)
            lt.on_click(lambda e: self._post(e.client, "latency_test", {"runs": int(runs.value)}))
        with self._lock:
            self._clients[client.client_id] = cc
        self._update_client(cc, self._last_snapshot)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._clients.pop(client.client_id, None)

    def _token_of(self, client) -> str | None:
        with self._lock:
            cc = self._clients.get(client.client_id) if client is not None else None
        return str(cc.token.value) if cc is not None and cc.token is not None else None

    def _post(self, client, kind: str, value=None) -> bool:
        """Post one command for ``client`` (refused here without a valid token where one applies)."""
        token = self._token_of(client)
        if kind in COMMAND_KINDS_GATED and self._token is not None and not hmac.compare_digest(
                (token or "").encode(), self._token.encode()):
            with self._lock:
                self._refused += 1
            if client is not None:
                client.add_notification(f"{kind.upper()} refused", "A valid operator token is needed for this "
                                        "command. E-STOP stays available.", color="red", auto_close_seconds=6.0)
            return False
        cid = f"web:{client.client_id}" if client is not None else "web"
        ok = self.commands.post(Command(kind, value, token or None, cid))
        with self._lock:
            self._posted += ok
        if not ok and client is not None:
            client.add_notification("Command queue full", f"{kind} was dropped", color="red", auto_close_seconds=6.0)
        return ok

    def _confirm(self, client, kind: str, question: str) -> None:
        if client is None:
            return
        modal = client.gui.add_modal(f"Confirm {kind.upper()}")
        with modal:
            client.gui.add_markdown(question)
            yes = client.gui.add_button(f"Confirm {kind}", color="green" if kind == "engage" else "blue")
            no = client.gui.add_button("Cancel", color="gray")

            @yes.on_click
            def _(e) -> None:
                modal.close()
                self._post(e.client, kind)

            @no.on_click
            def _(_e) -> None:
                modal.close()

    def _camera(self, client, preset: str) -> None:
        if client is None:
            return
        cam = client.camera
        if preset == "Side":
            pos, look, up = (np.array(v, float) for v in SIDE_VIEW)
        elif preset == "Pilot's eye":
            snap = self._last_snapshot
            pose = np.asarray(snap.pose_meas) if snap is not None else self.geom.neutral_pose
            if not np.all(np.isfinite(pose)):
                pose = self.geom.neutral_pose
            pos, look, up = sm.pilot_eye_camera(pose, EYE_LEFT_SEAT_Cup_m)
        else:
            pos, look, up = (np.array(v, float) for v in OPERATOR_VIEW)
        with client.atomic():
            cam.up_direction = up
            cam.position = pos
            cam.look_at = look

    def _update_client(self, cc: _ClientControls, snap: Snapshot | None) -> None:
        state = snap.state if snap is not None else None
        if state != cc.last_state:
            cc.last_state = state
            allowed = {"raise": state == "parked", "engage": state == "neutral",
                       "park": state in ("neutral", "engaged", "raising"),
                       "reset": state in ("estop", "fault_descent")}
            for k, en in allowed.items():
                cc.buttons[k].disabled = not en
        joy = snap.joystick_connected if snap is not None else False
        if joy != cc.last_joystick:
            cc.last_joystick = joy
            cc.stick_folder.visible = not joy

    # ------------------------------------------------------------ the dashboard thread
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        panel_every = max(1, int(round(self.rate_hz / self.panel_rate_hz)))
        chart_every = max(1, int(round(self.rate_hz / self.chart_rate_hz)))
        k = 0
        next_t = time.perf_counter()
        while not self._stop.is_set():
            next_t += period
            seq, snap = self.snapshots.latest()
            if snap is not None and seq != self._last_seq:
                try:
                    self._frame(snap, k % panel_every == 0, k % chart_every == 0)
                except Exception as exc:  # a drawing error must not end the page; say it on the page
                    self._status.content = self._status.content.split("</style>")[0] + "</style>" + \
                        f'<div class="mb-state mb-alarm">DASHBOARD ERROR</div><div class="mb-bad">{exc!r}</div>'
                with self._lock:
                    self._last_seq = seq
                    self._frames += 1
                k += 1
            delay = next_t - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_t = time.perf_counter()

    def _frame(self, snap: Snapshot, panels_due: bool, charts_due: bool) -> None:
        self._last_snapshot = snap
        self._hist.append((snap.t_s, *np.asarray(snap.pose_ref, float)[[2, 3, 4]],
                           *np.asarray(snap.pose_meas, float)[[2, 3, 4]], float(snap.force_ref_n[6]),
                           float(snap.force_n[6])))
        with self._server.atomic():
            self._draw(snap)
        if panels_due:
            self._panels(snap)
        if charts_due:
            self._charts()
        with self._lock:
            clients = list(self._clients.values())
        for cc in clients:
            self._update_client(cc, snap)

    def _panels(self, snap: Snapshot) -> None:
        css_end = self._status.content.find("</style>") + len("</style>")
        self._status.content = self._status.content[:css_end] + panels.status_html(snap, self._token is not None)
        self._aircraft.content = panels.aircraft_html(snap)
        self._cueing.content = panels.cueing_html(snap)
        self._pose.content = panels.pose_bars_html(snap, float(self.geom.neutral_pose[2]))
        self._tracking.content = panels.tracking_html(snap)
        self._cylinders.content = panels.cylinders_html(snap, self.geom.stroke_margin_m)
        self._loop.content = panels.loop_html(snap)
        self._delay.content = panels.delay_html(snap.delay)
        rep = snap.delay.last_report
        if rep is not None and id(rep) != self._report_id:
            self._report_id = id(rep)
            try:
                t = np.asarray(rep["t_ms"], float)
                self._fig15.data = (t, np.asarray(rep["input"], float), np.asarray(rep["response_deg"], float))
                self._fig15.title = f"Stick to platform pitch (Fig. 15): {float(rep['delay_ms']):.1f} ms"
            except (KeyError, TypeError, ValueError) as exc:
                self._fig15.title = f"latency report unreadable: {exc!r}"

    def _charts(self) -> None:
        if len(self._hist) < 2:
            return
        h = np.array(self._hist, dtype=float)
        h = np.where(np.isfinite(h), h, 0.0)  # uPlot needs numbers; the read-outs flag the bad values
        t = h[:, 0]
        self._chart_att.data = (t, h[:, 2] * RAD_TO_DEG, h[:, 5] * RAD_TO_DEG, h[:, 3] * RAD_TO_DEG,
                                h[:, 6] * RAD_TO_DEG)
        self._chart_heave.data = (t, -h[:, 1], -h[:, 4])
        self._chart_force.data = (t, h[:, 7] / 1e3, h[:, 8] / 1e3)


def _free_port(host: str) -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host if host != "localhost" else "127.0.0.1", 0))
        return int(s.getsockname()[1])


__all__ = ["Dashboard", "DashboardStats", "load_obj", "WEB_DIR", "PART_STYLE"]
