"""Parameters of the flight model and of the pilot inputs (frozen, validated at construction).

Built from the ``[flightmodel]`` and ``[pilot_input]`` tables of the configuration
(``motionbridge/defaults/flightmodel.toml``) with :func:`motionbridge.config.from_table`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from motionbridge.config import check_range, from_table, require, section

StartName = Literal["runway", "cruise", "approach"]


@dataclass(frozen=True)
class AirStart:
    """An airborne initial condition: steady flight at ``ias_mps`` on flight path ``gamma_rad``."""

    altitude_m: float
    ias_mps: float
    gamma_rad: float = 0.0
    flaps: int = 0
    gear: int = 0
    terrain_elevation_m: float = 0.0

    def __post_init__(self):
        check_range("altitude_m", self.altitude_m, -400.0, 12000.0)
        check_range("terrain_elevation_m", self.terrain_elevation_m, -1000.0, self.altitude_m - 30.0)
        check_range("ias_mps", self.ias_mps, 20.0, 150.0)
        check_range("gamma_rad", self.gamma_rad, -0.2, 0.3)
        require(self.flaps in (0, 1, 2), f"flaps must be 0, 1 or 2, got {self.flaps!r}")
        require(self.gear in (0, 1), f"gear must be 0 or 1, got {self.gear!r}")


@dataclass(frozen=True)
class RunwayStart:
    """On the ground, engines idling, parking brake set, pitch trim at the take-off setting.

    ``pitch_trim_norm`` is JSBSim's ``fcs/pitch-trim-cmd-norm`` (-1 full nose up): the DA42's
    before-take-off checklist sets the trim to T/O, the setting that flies the initial climb at V_Y
    (85 KIAS) hands off; tests/test_flightmodel_cues.py (rotation) checks that the value is that trim."""

    elevation_m: float = 0.0
    heading_rad: float = 0.0
    brake_release_throttle: float = 0.2
    pitch_trim_norm: float = -0.39

    def __post_init__(self):
        check_range("elevation_m", self.elevation_m, -400.0, 5000.0)
        check_range("heading_rad", self.heading_rad, -2 * math.pi, 2 * math.pi)
        check_range("brake_release_throttle", self.brake_release_throttle, 0.0, 1.0)
        check_range("pitch_trim_norm", self.pitch_trim_norm, -1.0, 1.0)


@dataclass(frozen=True)
class TrimParams:
    """Closed-loop trim: stop when everything is steady for ``settle_time_s``; fail after ``max_time_s``."""

    max_time_s: float = 240.0
    settle_time_s: float = 5.0
    tol_speed_mps: float = 0.02
    tol_climb_mps: float = 0.01
    tol_rate_radps: float = 0.001
    tol_accel_mps2: float = 0.005
    tol_angle_rad: float = 0.002

    def __post_init__(self):
        check_range("max_time_s", self.max_time_s, 1.0, 3600.0)
        check_range("settle_time_s", self.settle_time_s, 0.1, 60.0)
        for name in ("tol_speed_mps", "tol_climb_mps", "tol_rate_radps", "tol_accel_mps2", "tol_angle_rad"):
            check_range(name, getattr(self, name), 0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class Limits:
    """Divergence guards (SI). Exceeding any one raises :class:`FlightModelError`."""

    max_rate_radps: float = 6.0
    max_rate_d1_radps2: float = 60.0
    max_specific_force_mps2: float = 100.0
    max_tas_mps: float = 200.0
    min_height_agl_m: float = -2.0
    max_altitude_m: float = 15000.0

    def __post_init__(self):
        check_range("max_rate_radps", self.max_rate_radps, 0.0, None, lo_open=True)
        check_range("max_rate_d1_radps2", self.max_rate_d1_radps2, 0.0, None, lo_open=True)
        check_range("max_specific_force_mps2", self.max_specific_force_mps2, 0.0, None, lo_open=True)
        check_range("max_tas_mps", self.max_tas_mps, 0.0, None, lo_open=True)
        check_range("min_height_agl_m", self.min_height_agl_m, -1000.0, 0.0)
        check_range("max_altitude_m", self.max_altitude_m, 0.0, None, lo_open=True)


@dataclass(frozen=True)
class EnvelopeParams:
    """The aircraft's limits, for the flight events (:mod:`motionbridge.flightmodel.events`).

    DA42 defaults (sources in ``aircraft/DA42/README.md`` and the TOML): V_NE 194 KIAS; limit load
    factors +3.8 / -1.52 g (normal category, 14 CFR 23.337: n = 2.1 + 24000 / (W + 10000) capped at
    3.8, negative 0.4 of it) and +2.0 g with flaps extended (23.345); stall angles of the model's
    lift curve (``DA42.xml`` CLwbt maxima: 16, 15, 14 deg at flaps UP, APP, LDG); a crash beyond the
    ultimate load factor (1.5 x limit, 23.303). The gear's limit descent velocity follows from the
    mass and the wing area (CS-23.473(d): :func:`motionbridge.flightmodel.events.gear_limit_sink_mps`).
    """

    vne_mps: float = 99.80                 # 194 kt
    n_max: float = 3.8
    n_min: float = -1.52
    n_max_flaps: float = 2.0
    stall_alpha_rad: tuple[float, float, float] = (0.2793, 0.2618, 0.2443)
    crash_load_factor: float = 5.7

    def __post_init__(self):
        check_range("vne_mps", self.vne_mps, 10.0, 400.0)
        check_range("n_max", self.n_max, 1.0, 20.0)
        check_range("n_min", self.n_min, -20.0, 0.0)
        check_range("n_max_flaps", self.n_max_flaps, 1.0, self.n_max)
        require(len(self.stall_alpha_rad) == 3, f"stall_alpha_rad needs 3 entries (UP, APP, LDG), "
                                                f"got {len(self.stall_alpha_rad)}")
        for v in self.stall_alpha_rad:
            check_range("stall_alpha_rad[i]", v, 0.0, 1.0, lo_open=True)
        check_range("crash_load_factor", self.crash_load_factor, self.n_max, 100.0)

    def stall_alpha(self, flap_norm: float) -> float:
        """Stall angle of attack at a flap position (0 UP .. 1 LDG), linear between the detents."""
        a0, a1, a2 = self.stall_alpha_rad
        mid = 0.476190   # APP, 20 of 42 deg
        if flap_norm <= mid:
            return a0 + (a1 - a0) * max(flap_norm, 0.0) / mid
        return a1 + (a2 - a1) * (min(flap_norm, 1.0) - mid) / (1.0 - mid)


def _default_cruise() -> AirStart:
    return AirStart(altitude_m=1524.0, ias_mps=77.17)


def _default_approach() -> AirStart:
    return AirStart(altitude_m=457.2, ias_mps=46.30, gamma_rad=-0.05236, flaps=1, gear=1)


@dataclass(frozen=True)
class FlightModelParams:
    """Everything :class:`motionbridge.flightmodel.FlightModel` needs (see the TOML for sources)."""

    aircraft: str = "DA42"
    aircraft_dir: str = ""
    rate_hz: float = 120.0
    start: StartName = "cruise"
    flap_detents_norm: tuple[float, ...] = (0.0, 0.476190, 1.0)
    payload_kg: tuple[float, ...] = ()
    fuel_kg: tuple[float, ...] = ()
    cruise: AirStart = field(default_factory=_default_cruise)
    approach: AirStart = field(default_factory=_default_approach)
    runway: RunwayStart = field(default_factory=RunwayStart)
    trim: TrimParams = field(default_factory=TrimParams)
    limits: Limits = field(default_factory=Limits)
    envelope: EnvelopeParams = field(default_factory=EnvelopeParams)

    def __post_init__(self):
        require(bool(self.aircraft) and "/" not in self.aircraft and ".." not in self.aircraft,
                f"aircraft must be a plain JSBSim model name, got {self.aircraft!r}")
        check_range("rate_hz", self.rate_hz, 30.0, 1000.0)
        require(self.start in ("runway", "cruise", "approach"),
                f"start must be runway, cruise or approach, got {self.start!r}")
        require(len(self.flap_detents_norm) == 3,
                f"flap_detents_norm needs 3 entries (UP, APP, LDG), got {len(self.flap_detents_norm)}")
        for v in self.flap_detents_norm:
            check_range("flap_detents_norm[i]", v, 0.0, 1.0)
        require(list(self.flap_detents_norm) == sorted(self.flap_detents_norm),
                f"flap_detents_norm must increase, got {self.flap_detents_norm!r}")
        for v in self.payload_kg:
            check_range("payload_kg[i]", v, 0.0, 2000.0)
        for v in self.fuel_kg:
            check_range("fuel_kg[i]", v, 0.0, 2000.0)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def start_condition(self, name: str | None = None) -> AirStart | RunwayStart:
        name = name or self.start
        if name not in ("runway", "cruise", "approach"):
            raise ValueError(f"start must be runway, cruise or approach, got {name!r}")
        return getattr(self, name)


@dataclass(frozen=True)
class JoystickParams:
    """Axis and button mapping of a joystick (SDL numbering); -1 disables an axis or button."""

    index: int = 0
    pitch_axis: int = 1
    roll_axis: int = 0
    yaw_axis: int = 3
    throttle_axis: int = 2
    pitch_invert: bool = False
    roll_invert: bool = False
    yaw_invert: bool = False
    throttle_invert: bool = True
    dead_zone: float = 0.05
    pitch_calibration: tuple[float, float, float] = (-1.0, 0.0, 1.0)
    roll_calibration: tuple[float, float, float] = (-1.0, 0.0, 1.0)
    yaw_calibration: tuple[float, float, float] = (-1.0, 0.0, 1.0)
    throttle_calibration: tuple[float, float, float] = (-1.0, 0.0, 1.0)
    flaps_up_button: int = 4
    flaps_down_button: int = 5
    gear_toggle_button: int = 6

    def __post_init__(self):
        check_range("index", self.index, 0, 63)
        for name in ("pitch_axis", "roll_axis", "yaw_axis", "throttle_axis",
                     "flaps_up_button", "flaps_down_button", "gear_toggle_button"):
            check_range(name, getattr(self, name), -1, 63)
        check_range("dead_zone", self.dead_zone, 0.0, 0.5, hi_open=True)
        for name in ("pitch_calibration", "roll_calibration", "yaw_calibration", "throttle_calibration"):
            lo, mid, hi = getattr(self, name)
            require(lo < mid < hi, f"{name} must be [min, centre, max] increasing, got {[lo, mid, hi]!r}")


@dataclass(frozen=True)
class KeyboardParams:
    rate_per_s: float = 1.5
    centre_rate_per_s: float = 3.0
    throttle_rate_per_s: float = 0.4

    def __post_init__(self):
        check_range("rate_per_s", self.rate_per_s, 0.0, 100.0, lo_open=True)
        check_range("centre_rate_per_s", self.centre_rate_per_s, 0.0, 100.0)
        check_range("throttle_rate_per_s", self.throttle_rate_per_s, 0.0, 100.0, lo_open=True)


@dataclass(frozen=True)
class PilotInputParams:
    device: Literal["joystick", "keyboard", "virtual", "script"] = "joystick"
    joystick: JoystickParams = field(default_factory=JoystickParams)
    keyboard: KeyboardParams = field(default_factory=KeyboardParams)


def flightmodel_params(cfg) -> FlightModelParams:
    """:class:`FlightModelParams` from a loaded configuration (``load_config``)."""
    return from_table(FlightModelParams, section(cfg, "flightmodel"), "flightmodel")


def pilot_input_params(cfg) -> PilotInputParams:
    """:class:`PilotInputParams` from a loaded configuration."""
    return from_table(PilotInputParams, section(cfg, "pilot_input"), "pilot_input")
