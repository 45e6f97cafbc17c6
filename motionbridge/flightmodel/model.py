"""JSBSim wrapper: load an aircraft, start it (runway / cruise / approach), trim it, step it.

``FlightModel(params).start("cruise")`` returns the trimmed :class:`AircraftMotion`;
``step(command)`` advances one frame (``1 / rate_hz``) and returns the next one. Any failure (load
error, exception inside JSBSim, NaN/inf, divergence beyond :class:`Limits`) raises
:class:`FlightModelError` with a reason the runtime can act on; nothing non-finite is ever returned.

Trim. JSBSim's own trim (``do_trim``) marches the engines to steady state with 0.5 s steps; with a
constant-speed propeller of realistic (small) inertia its explicit rpm and governor updates diverge
(measured here with JSBSim 1.3.3: "Trim Failed" at every speed for the DA42). The model is therefore
trimmed the way a pilot trims: it is flown, in simulated time, by four PI loops (airspeed -> pitch attitude -> elevator,
flight path -> power, bank -> aileron, sideslip -> rudder) with the altitude
held at the target, until every acceleration and rate has been below the tolerances of
:class:`TrimParams` for ``settle_time_s``. The loops' outputs then become the trim (elevator, aileron
and rudder trim, power lever), so that a centred stick flies the trimmed state. The trim works for
any JSBSim aircraft (tests check the DA42 and JSBSim's c310).
"""

from __future__ import annotations

import contextlib
import math
import os
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from motionbridge.conventions import FT_TO_M, G0_MPS2, KT_TO_MPS
from motionbridge.flightmodel.aircraft_state import AircraftState, AircraftStateReader
from motionbridge.flightmodel.errors import AircraftNotFoundError, FlightModelError, TrimError
from motionbridge.flightmodel.events import EventMonitor, FlightEvent, gear_limit_sink_mps
from motionbridge.flightmodel.motion import (
    PROPERTIES, AircraftMotion, air_start_properties, ground_start_properties, jsbsim_controls,
    loading_properties, mass_kg, motion_from_properties,
)
from motionbridge.flightmodel.pilot_input import ENGINE_FAILED, ENGINE_FEATHERED, ENGINE_RUNNING
from motionbridge.flightmodel.params import AirStart, FlightModelParams, RunwayStart
from motionbridge.flightmodel.pilot_input import PilotCommand

TRIM_PROPS = ("fcs/pitch-trim-cmd-norm", "fcs/roll-trim-cmd-norm", "fcs/yaw-trim-cmd-norm")


def project_aircraft_dir() -> Path:
    """The project's ``aircraft/`` folder: beside the ``motionbridge`` package (the repository root)."""
    return Path(__file__).resolve().parents[2] / "aircraft"


def jsbsim_root() -> Path:
    import jsbsim

    return Path(jsbsim.get_default_root_dir())


@dataclass(frozen=True)
class AircraftLocation:
    name: str
    aircraft_dir: Path     # folder that holds <name>/<name>.xml
    source: str            # "project" or "jsbsim"


def find_aircraft(name: str, aircraft_dir: str | Path = "") -> AircraftLocation:
    """Where the aircraft ``name`` lives: the project's (or the configured) folder first, then JSBSim's."""
    first = Path(aircraft_dir) if str(aircraft_dir) else project_aircraft_dir()
    candidates = [(first, "project"), (jsbsim_root() / "aircraft", "jsbsim")]
    for folder, source in candidates:
        if (folder / name / f"{name}.xml").is_file():
            return AircraftLocation(name, folder, source)
    looked = ", ".join(str(f) for f, _ in candidates)
    raise AircraftNotFoundError(f"aircraft {name!r} not found (looked for {name}/{name}.xml in {looked})")


@contextlib.contextmanager
def _quiet():
    """Silence JSBSim's console output (it writes to the C stdout/stderr) while loading."""
    saved = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
            os.dup2(devnull, fd)
        os.close(devnull)
    except OSError:
        pass
    try:
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)


class FlightModel:
    """One JSBSim aircraft, stepped at ``params.rate_hz``; see the module docstring."""

    def __init__(self, params: FlightModelParams | None = None, output_directive: str | os.PathLike | None = None):
        """``output_directive``: an optional JSBSim output-directives file (``<output .../>``), passed to
        ``FGFDMExec.set_output_directive`` before the aircraft is loaded (JSBSim ignores it after)."""
        import jsbsim

        self.params = params or FlightModelParams()
        self.location = find_aircraft(self.params.aircraft, self.params.aircraft_dir)
        root = jsbsim_root()
        try:
            with _quiet():
                jsbsim.FGJSBBase().debug_lvl = 0
                fdm = jsbsim.FGFDMExec(str(root))
                fdm.set_debug_level(0)
                fdm.set_aircraft_path(str(self.location.aircraft_dir))
                fdm.set_engine_path(str(root / "engine"))
                fdm.set_systems_path(str(root / "systems"))
                if output_directive is not None:
                    fdm.set_output_directive(str(output_directive))
                ok = fdm.load_model(self.params.aircraft)
        except Exception as exc:  # JSBSim raises its own BaseError subclasses and RuntimeError
            raise FlightModelError(f"aircraft {self.params.aircraft!r}: JSBSim failed to load it ({exc})",
                                   "load") from None
        if not ok:
            raise FlightModelError(f"aircraft {self.params.aircraft!r}: JSBSim could not load "
                                   f"{self.location.aircraft_dir / self.params.aircraft}", "load")
        self.fdm = fdm
        fdm.set_dt(self.params.dt_s)
        self.n_engines = fdm.get_propulsion().get_num_engines()
        pm = fdm.get_property_manager()
        self._nodes = [pm.get_node(p, True) for p in PROPERTIES]
        self._control_nodes: dict = {}  # apply(): control property -> its node
        self.trim_command: PilotCommand | None = None
        self.start_name: str | None = None
        self._brake_release: float | None = None
        self._last: AircraftMotion | None = None
        self._t0_s = 0.0                 # JSBSim time of the trimmed start: AircraftMotion.t_s counts from it
        self._contacts = self._contact_points(pm)
        self._engine_state = [ENGINE_RUNNING] * min(2, self.n_engines)   # applied (left, right)
        self._failures: list[tuple[int, int, float]] = []                # API: (engine, state, at t_s)
        self.monitor = EventMonitor(self.params.envelope)
        self._state_reader: AircraftStateReader | None = None
        self._apply_loading()

    # ------------------------------------------------------------------ helpers
    def _set(self, props: dict) -> None:
        for k, v in props.items():
            self.fdm[k] = v

    def _apply_loading(self) -> None:
        p = self.params
        n_pm = len(p.payload_kg)
        if n_pm:
            for i in range(n_pm):
                if not self.fdm.get_property_manager().hasNode(f"inertia/pointmass-weight-lbs[{i}]"):
                    raise FlightModelError(f"payload_kg has {n_pm} entries but {p.aircraft} has only {i} "
                                           "point masses", "load")
        for i in range(len(p.fuel_kg)):
            if not self.fdm.get_property_manager().hasNode(f"propulsion/tank[{i}]/contents-lbs"):
                raise FlightModelError(f"fuel_kg has {len(p.fuel_kg)} entries but {p.aircraft} has only {i} "
                                       "tanks", "load")
        self._set(loading_properties(p.payload_kg, p.fuel_kg))

    def set_loading(self, payload_kg=(), fuel_kg=()) -> None:
        """Change point masses / fuel (kg) before :meth:`start` (tests use it to fly at a stated mass)."""
        self.params = replace(self.params, payload_kg=tuple(payload_kg), fuel_kg=tuple(fuel_kg))
        self._apply_loading()

    @property
    def mass_kg(self) -> float:
        return mass_kg(self.fdm["inertia/weight-lbs"])

    @property
    def t_s(self) -> float:
        """Simulated time since the trimmed start (0 at the end of :meth:`start`; during the trim,
        JSBSim's own time)."""
        return float(self.fdm["simulation/sim-time-sec"]) - self._t0_s

    def _contact_points(self, pm) -> list[tuple[str, bool, object]]:
        """(name, is_wheel, WOW node) of every contact point of the aircraft file, in its order.

        JSBSim names a BOGEY's properties ``gear/unit[i]`` and a STRUCTURE's ``contact/unit[i]`` (i the
        index among all contacts, FGLGear::bind); the names come from the file's ``<contact name>``."""
        import xml.etree.ElementTree as ET

        names: list[str] = []
        try:
            root = ET.parse(self.location.aircraft_dir / self.params.aircraft / f"{self.params.aircraft}.xml").getroot()
            names = [c.get("name", "") for c in root.iter("contact")]
        except (OSError, ET.ParseError):
            pass
        out = []
        for i in range(self.fdm.get_ground_reactions().get_num_gear_units()):
            name = names[i] if i < len(names) and names[i] else f"contact {i}"
            if pm.hasNode(f"gear/unit[{i}]/WOW"):
                out.append((name, True, pm.get_node(f"gear/unit[{i}]/WOW", False)))
            elif pm.hasNode(f"contact/unit[{i}]/WOW"):
                out.append((name, False, pm.get_node(f"contact/unit[{i}]/WOW", False)))
        return out

    def _ground(self) -> tuple[bool, tuple[str, ...]]:
        """(a wheel touches, names of the structure contact points touching)."""
        wheels = False
        structure = []
        for name, is_wheel, node in self._contacts:
            if node.get_double_value() > 0.5:
                if is_wheel:
                    wheels = True
                else:
                    structure.append(name)
        return wheels, tuple(structure)

    def _run(self) -> None:
        try:
            ok = self.fdm.run()
        except Exception as exc:
            raise FlightModelError(f"JSBSim raised {type(exc).__name__}: {exc}", "jsbsim", self.t_s) from None
        if not ok:
            raise FlightModelError("JSBSim stopped the simulation (run() returned False)", "jsbsim", self.t_s)

    def _read(self, command: PilotCommand) -> AircraftMotion:
        m = motion_from_properties([n.get_double_value() for n in self._nodes], command, self._t0_s)
        wheels, structure = self._ground()
        return replace(m, on_ground=wheels or bool(structure), on_wheels=wheels and not structure)

    # ------------------------------------------------------------------ engine failures
    def fail_engine(self, side: str, feather: bool = False, at_t_s: float | None = None) -> None:
        """Fail the ``"left"`` or ``"right"`` engine now (or at ``at_t_s`` since the start): the engine
        stops, its propeller windmills (``feather=False``: the governor holds the lever's rpm at fine
        pitch) or feathers. A script or the dashboard does the same with ``fail_left``/``fail_right``."""
        i = self._engine_index(side)
        state = ENGINE_FEATHERED if feather else ENGINE_FAILED
        self._failures.append((i, state, self.t_s if at_t_s is None else float(at_t_s)))

    def restore_engine(self, side: str) -> None:
        """Cancel the API failures of one engine (it restarts unless a command still fails it)."""
        i = self._engine_index(side)
        self._failures = [f for f in self._failures if f[0] != i]

    def _engine_index(self, side: str) -> int:
        if side not in ("left", "right"):
            raise ValueError(f"engine side must be 'left' or 'right', got {side!r}")
        i = 0 if side == "left" else 1
        if i >= len(self._engine_state):
            raise ValueError(f"{self.params.aircraft} has {self.n_engines} engine(s): no {side} engine")
        return i

    @property
    def engine_states(self) -> tuple[int, ...]:
        """Applied failure state of (left, right): ENGINE_RUNNING, ENGINE_FAILED, ENGINE_FEATHERED."""
        return tuple(self._engine_state)

    def _apply_failures(self, command: PilotCommand) -> None:
        t = self.t_s
        for i, commanded in enumerate(command.failures[:len(self._engine_state)]):
            want = commanded
            for j, state, at in self._failures:
                if j == i and t >= at - 1e-9:
                    want = max(want, state)
            have = self._engine_state[i]
            if want == have:
                continue
            side = "left" if i == 0 else "right"
            fdm = self.fdm
            fdm[f"propulsion/engine[{i}]/set-running"] = 0 if want != ENGINE_RUNNING else 1
            fdm[f"fcs/feather-cmd-norm[{i}]"] = 1.0 if want == ENGINE_FEATHERED else 0.0
            rpm = float(fdm[f"propulsion/engine[{i}]/propeller-rpm"])
            ias_kt = self._last.ias_mps / KT_TO_MPS if self._last is not None else 0.0
            if have == ENGINE_RUNNING:
                self.monitor.instant("engine_failed", t, f"{side} engine failed at {ias_kt:.0f} KIAS, {rpm:.0f} rpm",
                                     engine=side, rpm=rpm, ias_kt=ias_kt)
            if want == ENGINE_FEATHERED:
                self.monitor.instant("propeller_feathered", t, f"{side} propeller feathered", engine=side, rpm=rpm)
            if want == ENGINE_RUNNING:
                self.monitor.instant("engine_restored", t, f"{side} engine restarted", engine=side, rpm=rpm)
            self._engine_state[i] = want

    @property
    def events(self) -> list[FlightEvent]:
        """Every flight event since the start (see :mod:`motionbridge.flightmodel.events`)."""
        return self.monitor.events

    @property
    def event_count(self) -> int:
        """How many flight events so far (cheap: the runtime asks every tick)."""
        return self.monitor.count

    @property
    def last_event(self) -> FlightEvent | None:
        return self.monitor.last

    def event_log(self) -> list[dict]:
        """The flight events with their end times and peaks (``fly --json``)."""
        return self.monitor.log()

    def check(self, m: AircraftMotion) -> AircraftMotion:
        """Raise :class:`FlightModelError` if ``m`` is non-finite or beyond the divergence limits."""
        # every frame (120 Hz, inside a 1 kHz tick): the numbers as Python floats, one pass of
        # isfinite; AircraftMotion.finite() names the bad field only when one is bad
        w, w1, f = m.omega_B_radps.tolist(), m.omega_d1_B_radps2.tolist(), m.f_pilot_B_mps2.tolist()
        c = m.controls
        values = (w + w1 + f + m.euler_rad.tolist()
                  + [m.t_s, m.ias_mps, m.tas_mps, m.altitude_m, m.height_agl_m, m.climb_rate_mps, m.alpha_rad,
                     m.beta_rad, m.load_factor, c.elevator_rad, c.aileron_rad, c.rudder_rad, c.flap_rad,
                     c.gear_pos, c.throttle_pos])
        if not all(map(math.isfinite, values)):
            ok, bad = m.finite()
            raise FlightModelError(f"non-finite flight-model output ({bad}) at t={m.t_s:.3f} s",
                                   "non_finite", m.t_s)
        L = self.params.limits
        checks = (
            (max(abs(w[0]), abs(w[1]), abs(w[2])), L.max_rate_radps, "body rate [rad/s]"),
            (max(abs(w1[0]), abs(w1[1]), abs(w1[2])), L.max_rate_d1_radps2, "angular acceleration [rad/s^2]"),
            (math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]), L.max_specific_force_mps2, "specific force [m/s^2]"),
            (m.tas_mps, L.max_tas_mps, "true airspeed [m/s]"),
            (m.altitude_m, L.max_altitude_m, "altitude [m]"),
        )
        for value, limit, what in checks:
            if value > limit:
                raise FlightModelError(f"flight model diverged: {what} {value:.4g} beyond {limit:.4g} "
                                       f"at t={m.t_s:.3f} s", "divergence", m.t_s)
        if m.height_agl_m < L.min_height_agl_m:
            raise FlightModelError(f"flight model diverged: {m.height_agl_m:.3g} m below the ground "
                                   f"at t={m.t_s:.3f} s", "divergence", m.t_s)
        return m

    # ------------------------------------------------------------------ start and trim
    def start(self, name: str | None = None) -> AircraftMotion:
        """Put the aircraft in the named initial condition, trimmed; returns the trimmed motion."""
        cond = self.params.start_condition(name)
        if self.trim_command is not None:
            raise FlightModelError("start() is called once per FlightModel (JSBSim keeps engine and gear "
                                   "state across initial conditions): make a new FlightModel", "jsbsim", self.t_s)
        self.start_name = name or self.params.start
        for p in TRIM_PROPS:
            self.fdm[p] = 0.0
        if isinstance(cond, RunwayStart):
            m = self._start_runway(cond)
        else:
            m = self._start_air(cond)
        # from here on every time (AircraftMotion.t_s, errors, events) counts from the trimmed start
        self._t0_s = float(self.fdm["simulation/sim-time-sec"])
        self.monitor.limit_sink_mps = gear_limit_sink_mps(self.mass_kg, self.fdm["metrics/Sw-sqft"] * FT_TO_M ** 2)
        m = self.check(self._read(m.command))
        wheels, structure = self._ground()
        self.monitor.update(m, float(self.fdm["fcs/flap-pos-norm"]), structure, wheels)   # the state at the start
        self.monitor.take_new()
        self._last = m
        return self._last

    def _init(self, ic: dict, command: PilotCommand) -> None:
        self._set(ic)
        self._set(jsbsim_controls(command, self.params.flap_detents_norm, self.n_engines))
        # surfaces, flaps and gear start where they are commanded (no transit at t=0)
        self.fdm["fcs/flap-pos-deg"] = 0.0
        try:
            with _quiet():
                ok = self.fdm.run_ic()
        except Exception as exc:
            raise FlightModelError(f"JSBSim initial condition failed: {exc}", "jsbsim", 0.0) from None
        if not ok:
            raise FlightModelError("JSBSim rejected the initial condition", "jsbsim", 0.0)
        self.fdm["propulsion/set-running"] = -1
        # -1 starts the engines JSBSim knows how to start; a shaft-power (electric) engine keeps its
        # running flag false unless it is set on the engine itself (the DA42's FADEC reads it)
        for i in range(self.n_engines):
            self.fdm[f"propulsion/engine[{i}]/set-running"] = 1
        self.fdm["gear/gear-pos-norm"] = float(command.gear)

    def _start_runway(self, cond: RunwayStart) -> AircraftMotion:
        cmd = PilotCommand(throttle=0.0, flaps=0, gear=1)
        self._init(air_start_properties(cond.elevation_m + 30.0, 0.0, 0.0, cond.heading_rad,
                                        cond.elevation_m), cmd)   # once, to place the CG
        gr = self.fdm.get_ground_reactions()
        with warnings.catch_warnings():   # the binding returns numpy.matrix (PendingDeprecationWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            contact_z_in = [float(np.asarray(gr.get_gear_unit(i).get_location()).ravel()[2])
                            for i in range(gr.get_num_gear_units())]
        self._init(ground_start_properties(cond.elevation_m, cond.heading_rad,
                                           float(self.fdm["inertia/cg-z-in"]), contact_z_in), cmd)
        self._brakes(1.0)
        self._brake_release = cond.brake_release_throttle
        self.fdm["fcs/pitch-trim-cmd-norm"] = cond.pitch_trim_norm   # the take-off trim setting
        # let the gear settle on its springs with the engines idling
        n = int(round(3.0 * self.params.rate_hz))
        m = None
        for _ in range(n):
            self._run()
        m = self._read(cmd)
        for _ in range(n):   # settled: rates and accelerations must have died out
            self._run()
            m = self.check(self._read(cmd))
        self.trim_command = cmd.restamped()
        return m

    def _brakes(self, value: float) -> None:
        for side in ("left", "right"):
            self.fdm[f"fcs/{side}-brake-cmd-norm"] = value

    def _start_air(self, cond: AirStart) -> AircraftMotion:
        cmd = PilotCommand(throttle=0.5, flaps=cond.flaps, gear=cond.gear)
        self._init(air_start_properties(cond.altitude_m, cond.ias_mps, cond.gamma_rad,
                                        terrain_elevation_m=cond.terrain_elevation_m), cmd)
        self._brake_release = None
        self._brakes(0.0)
        return self._trim_air(cond, cmd)

    def _trim_air(self, cond: AirStart, cmd: PilotCommand) -> AircraftMotion:
        """Closed-loop trim (module docstring). Raises :class:`TrimError` if it does not settle."""
        tp = self.params.trim
        dt = self.params.dt_s
        fdm = self.fdm
        h_ft = fdm["position/h-sl-ft"]
        thr_i, theta_i, elev_i, ail_i, rud_i = 0.5, float(fdm["attitude/theta-rad"]), 0.0, 0.0, 0.0
        steady_for = 0.0
        n_max = int(math.ceil(tp.max_time_s / dt))
        saturated = ""
        for k in range(n_max):
            m = self._read(cmd)
            ok, bad = m.finite()
            if not ok:
                raise TrimError(f"trim: non-finite {bad} while trimming at {cond.ias_mps:.1f} m/s")
            # "pitch for airspeed, power for flight path": stable on both sides of the power curve.
            # airspeed -> pitch attitude (PI) -> elevator (PI + rate damping), JSBSim sign: + nose down
            e_v = cond.ias_mps - m.ias_mps
            theta_i = min(0.5, max(-0.5, theta_i - 0.002 * e_v * dt))
            theta_cmd = theta_i - 0.01 * e_v
            e_th = theta_cmd - m.euler_rad[1]
            elev_i = min(1.0, max(-1.0, elev_i - 0.6 * e_th * dt))
            elev = min(1.0, max(-1.0, elev_i - 3.0 * e_th + 1.5 * m.omega_B_radps[1]))
            # flight path -> power lever (PI)
            climb_target = m.tas_mps * math.sin(cond.gamma_rad)
            e_h = climb_target - m.climb_rate_mps
            thr_i = min(1.0, max(0.0, thr_i + 0.03 * e_h * dt))
            thr = min(1.0, max(0.0, thr_i + 0.08 * e_h))
            # wings level -> aileron; no sideslip -> rudder (JSBSim rudder + = nose left)
            phi, p, r, beta = m.euler_rad[0], m.omega_B_radps[0], m.omega_B_radps[2], m.beta_rad
            ail_i = min(1.0, max(-1.0, ail_i - 0.3 * phi * dt))
            ail = min(1.0, max(-1.0, ail_i - 1.5 * phi - 0.5 * p))
            rud_i = min(1.0, max(-1.0, rud_i - 0.8 * beta * dt))
            rud = min(1.0, max(-1.0, rud_i - 3.0 * beta + 0.8 * r))
            fdm["fcs/pitch-trim-cmd-norm"] = elev
            fdm["fcs/roll-trim-cmd-norm"] = ail
            fdm["fcs/yaw-trim-cmd-norm"] = rud
            for i in range(self.n_engines):
                fdm[f"fcs/throttle-cmd-norm[{i}]"] = thr
            saturated = ("power lever at full" if thr >= 1.0 and e_h > tp.tol_climb_mps else
                         "power lever at idle" if thr <= 0.0 and e_h < -tp.tol_climb_mps else
                         "elevator at its stop" if abs(elev) >= 1.0 else "")
            udot = np.array([fdm["accelerations/udot-ft_sec2"], fdm["accelerations/vdot-ft_sec2"],
                             fdm["accelerations/wdot-ft_sec2"]]) * 0.3048
            steady = (abs(e_v) < tp.tol_speed_mps and abs(e_h) < tp.tol_climb_mps
                      and np.max(np.abs(m.omega_B_radps)) < tp.tol_rate_radps
                      and np.max(np.abs(udot)) < tp.tol_accel_mps2
                      and abs(phi) < tp.tol_angle_rad and abs(beta) < tp.tol_angle_rad
                      and not saturated)
            steady_for = steady_for + dt if steady else 0.0
            if steady_for >= tp.settle_time_s:
                break
            fdm["position/h-sl-ft"] = h_ft   # hold the altitude: trim at the target density
            self._run()
        else:
            why = f" ({saturated})" if saturated else ""
            raise TrimError(f"trim failed: {self.params.aircraft} did not settle at "
                            f"{cond.ias_mps:.2f} m/s IAS, flight path {cond.gamma_rad:.4f} rad, "
                            f"flaps {cond.flaps}, gear {cond.gear} within {tp.max_time_s:g} s{why}; "
                            f"last airspeed {m.ias_mps:.2f} m/s, climb {m.climb_rate_mps:.2f} m/s")
        self.trim_command = replace(cmd, throttle=float(min(1.0, max(0.0, thr)))).restamped()
        self.trim_time_s = self.t_s
        return self._read(self.trim_command)

    # ------------------------------------------------------------------ stepping
    def apply(self, command: PilotCommand) -> None:
        """Write a pilot command to JSBSim (signs mapped in :func:`jsbsim_controls`)."""
        nodes = self._control_nodes  # every frame: the property nodes, not a lookup by name each
        for k, v in jsbsim_controls(command, self.params.flap_detents_norm, self.n_engines).items():
            node = nodes.get(k)
            if node is None:
                node = nodes[k] = self.fdm.get_property_manager().get_node(k, True)
            node.set_double_value(v)
        self._apply_failures(command)
        if self._brake_release is not None and max(command.throttles) > self._brake_release:
            self._brakes(0.0)
            self._brake_release = None

    def step(self, command: PilotCommand) -> AircraftMotion:
        """Apply ``command``, advance one frame, return the checked motion."""
        if self.trim_command is None:
            raise FlightModelError("step() before start(): no initial condition", "jsbsim", None)
        self.apply(command)
        self._run()
        m = self._read(command)
        wheels, structure = self._ground()
        mon = self.monitor
        mon.update(m, float(self.fdm["fcs/flap-pos-norm"]), structure, wheels)
        why = mon.crash_reason(m, structure)
        if not why:
            try:
                self.check(m)
            except FlightModelError as exc:
                if not m.on_ground or exc.reason != "divergence":
                    raise
                why = str(exc)    # a divergence on hitting the ground is the crash
        if why:
            mon.instant("crash", m.t_s, f"crash: {why}", load_factor=m.load_factor)
            mon.take_new()
            raise FlightModelError(f"crash at t={m.t_s:.3f} s: {why}", "crash", m.t_s)
        m = replace(m, events=mon.take_new())
        self._last = m
        return m

    @property
    def last(self) -> AircraftMotion | None:
        return self._last

    def aircraft_state(self) -> AircraftState:
        """The state the out-the-window visuals need (SI), read now from JSBSim (aircraft_state.py)."""
        if self._state_reader is None:
            self._state_reader = AircraftStateReader(self.fdm)
        return self._state_reader.read()

    def run_for(self, duration_s: float, command: PilotCommand) -> AircraftMotion:
        """Hold ``command`` for ``duration_s`` (simulated) and return the last motion."""
        m = self._last
        for _ in range(int(round(duration_s * self.params.rate_hz))):
            m = self.step(command)
        return m


def specific_force_level_flight_B_mps2() -> np.ndarray:
    """The specific force felt in steady level flight, body axes: (0, 0, -g0)."""
    return np.array([0.0, 0.0, -G0_MPS2])
