"""Parameters of the motion cueing (the ``[cueing]`` configuration table), as frozen dataclasses.

Defaults live in ``motionbridge/defaults/cueing.toml`` with the reasoning for each value; the tuning
procedure is in ``docs/cueing.md``. Units are SI (rad, rad/s, m/s^2); channel order is surge, sway,
heave, roll, pitch, yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from motionbridge.config import check_range, from_table, require, section
from motionbridge.cueing.limiter import TrackingGains
from motionbridge.cueing.scaling import ChannelScaling

CHANNELS = ("surge", "sway", "heave", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class ScalingSet:
    """Eq 48 scaling per input channel (translational: m/s^2; rotational: Euler accelerations, rad/s^2)."""

    surge: ChannelScaling = ChannelScaling()
    sway: ChannelScaling = ChannelScaling()
    heave: ChannelScaling = ChannelScaling()
    roll: ChannelScaling = ChannelScaling()
    pitch: ChannelScaling = ChannelScaling()
    yaw: ChannelScaling = ChannelScaling()

    def channels(self) -> tuple[ChannelScaling, ...]:
        return tuple(getattr(self, c) for c in CHANNELS)


@dataclass(frozen=True)
class C3Channel:
    """One eq 52 high-pass: dimensionless gain, washout break (triple pole) and onset-smoothing pole."""

    gain: float = 0.5
    omega_hp_rad_s: float = 1.0
    omega_c_rad_s: float = 30.0

    def __post_init__(self) -> None:
        check_range("gain", self.gain, 0.0, 2.0)
        check_range("omega_hp_rad_s", self.omega_hp_rad_s, 0.01, 50.0)
        check_range("omega_c_rad_s", self.omega_c_rad_s, 1.0, 500.0)
        require(self.omega_c_rad_s > self.omega_hp_rad_s,
                f"omega_c_rad_s must exceed omega_hp_rad_s, got {self.omega_c_rad_s!r} <= {self.omega_hp_rad_s!r}")


@dataclass(frozen=True)
class TiltChannel:
    """Eq 54 tilt coordination (normalised): fraction of eq 53's tilt and the triple pole."""

    gain: float = 0.6
    omega_rad_s: float = 2.0

    def __post_init__(self) -> None:
        check_range("gain", self.gain, 0.0, 1.5)
        check_range("omega_rad_s", self.omega_rad_s, 0.05, 50.0)


@dataclass(frozen=True)
class C3Params:
    surge: C3Channel = C3Channel()
    sway: C3Channel = C3Channel()
    heave: C3Channel = C3Channel()
    roll: C3Channel = C3Channel()
    pitch: C3Channel = C3Channel()
    yaw: C3Channel = C3Channel()
    tilt: TiltChannel = TiltChannel()


@dataclass(frozen=True)
class ClassicalChannel:
    """Classical washout high-pass: gain, second-order break and damping; ``omega_b_rad_s`` > 0 adds
    the third-order (first-order) break of the translational channels (0 for the rotational ones)."""

    gain: float = 0.5
    omega_rad_s: float = 1.0
    zeta: float = 1.0
    omega_b_rad_s: float = 0.0

    def __post_init__(self) -> None:
        check_range("gain", self.gain, 0.0, 2.0)
        check_range("omega_rad_s", self.omega_rad_s, 0.01, 50.0)
        check_range("zeta", self.zeta, 0.1, 5.0)
        check_range("omega_b_rad_s", self.omega_b_rad_s, 0.0, 50.0)


@dataclass(frozen=True)
class ClassicalTilt:
    gain: float = 0.6
    omega_rad_s: float = 2.0
    zeta: float = 1.0

    def __post_init__(self) -> None:
        check_range("gain", self.gain, 0.0, 1.5)
        check_range("omega_rad_s", self.omega_rad_s, 0.05, 50.0)
        check_range("zeta", self.zeta, 0.1, 5.0)


@dataclass(frozen=True)
class ClassicalParams:
    surge: ClassicalChannel = ClassicalChannel(omega_b_rad_s=0.3)
    sway: ClassicalChannel = ClassicalChannel(omega_b_rad_s=0.3)
    heave: ClassicalChannel = ClassicalChannel(omega_b_rad_s=0.3)
    roll: ClassicalChannel = ClassicalChannel()
    pitch: ClassicalChannel = ClassicalChannel()
    yaw: ClassicalChannel = ClassicalChannel()
    tilt: ClassicalTilt = ClassicalTilt()

    def __post_init__(self) -> None:
        for c in ("surge", "sway", "heave"):
            require(getattr(self, c).omega_b_rad_s > 0.0,
                    f"{c}.omega_b_rad_s must be positive (the translational washout is third order), "
                    f"got {getattr(self, c).omega_b_rad_s!r}")


@dataclass(frozen=True)
class TiltLimits:
    """Perception limits of the tilt-coordination rotation (FACTS: about 3 deg/s keeps it below the
    semicircular canals' threshold) and the acceleration/jerk bounds of the jerk-domain limiter."""

    rate_max_rad_s: float = 0.0524
    acc_max_rad_s2: float = 0.1
    jerk_max_rad_s3: float = 1.0

    def __post_init__(self) -> None:
        check_range("rate_max_rad_s", self.rate_max_rad_s, 0.0, 0.5, lo_open=True)
        check_range("acc_max_rad_s2", self.acc_max_rad_s2, 0.0, 5.0, lo_open=True)
        check_range("jerk_max_rad_s3", self.jerk_max_rad_s3, 0.0, 100.0, lo_open=True)
        require(self.acc_max_rad_s2**2 / self.jerk_max_rad_s3 <= self.rate_max_rad_s,
                f"acc_max_rad_s2^2 / jerk_max_rad_s3 must be at most rate_max_rad_s, got "
                f"{self.acc_max_rad_s2**2 / self.jerk_max_rad_s3!r}")


@dataclass(frozen=True)
class WorkspaceLimits:
    """How much of Table 1 the reference may use, and the limiter's jerk authority per axis."""

    position_fraction: float = 0.95
    velocity_fraction: float = 0.95
    acceleration_fraction: float = 0.95
    jerk_max: tuple[float, float, float, float, float, float] = (40.0, 40.0, 40.0, 40.0, 40.0, 100.0)
    stroke_margin_m: float = 0.03

    def __post_init__(self) -> None:
        for n in ("position_fraction", "velocity_fraction", "acceleration_fraction"):
            check_range(n, getattr(self, n), 0.0, 1.0, lo_open=True)
        for i, j in enumerate(self.jerk_max):
            check_range(f"jerk_max[{i}]", j, 0.0, 10000.0, lo_open=True)
        check_range("stroke_margin_m", self.stroke_margin_m, 0.0, 0.3)


@dataclass(frozen=True)
class CueingParams:
    """The whole ``[cueing]`` table."""

    algorithm: Literal["c3", "classical"] = "c3"
    dt_s: float = 0.001
    fade_s: float = 3.0
    rotation_transform: Literal["euler", "body"] = "euler"
    scaling: ScalingSet = ScalingSet()
    c3: C3Params = C3Params()
    classical: ClassicalParams = ClassicalParams()
    tilt_limits: TiltLimits = TiltLimits()
    limits: WorkspaceLimits = WorkspaceLimits()
    tracking: TrackingGains = field(default_factory=TrackingGains)

    def __post_init__(self) -> None:
        check_range("dt_s", self.dt_s, 1e-5, 0.05)
        check_range("fade_s", self.fade_s, 0.01, 60.0)


def params_from_config(cfg) -> CueingParams:
    """The ``[cueing]`` table of a loaded configuration as :class:`CueingParams`."""
    return from_table(CueingParams, section(cfg, "cueing"), "cueing")
