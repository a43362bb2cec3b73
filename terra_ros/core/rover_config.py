"""Typed parameters of the simulated four-wheel rover (``config/rover.yaml``).

A rigid body on flat, homogeneous soil (optionally on a grade) with four speed-controlled
wheels of the thesis' wheel model.  SI units with the unit in the name; an impossible value
is a one-line :class:`~terra_ros.core.config.ConfigError` naming the key.  No ROS imports.

The wheel, soil, contact and dynamic sections are the single-wheel ones
(:mod:`terra_ros.core.config`) and are validated by the same rules.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from .config import (ConfigError, ContactParams, DynamicParams, RigParams, RunParams, SensorParams,
                     SoilParams, TestbedConfig, WheelParams, _coerce, _wheel_from, read_yaml_file,
                     validate)

#: wheel names in the order front-left, front-right, rear-left, rear-right
WHEEL_NAMES = ("fl", "fr", "rl", "rr")
GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class BodyParams:
    """The rigid body: mass, axle geometry and the centre of gravity."""

    mass_kg: float = 6.5
    wheelbase_m: float = 0.40
    track_m: float = 0.35
    cg_height_m: float = 0.15
    cg_to_front_axle_m: float = 0.20     # static weight split: front share (L - a)/L


@dataclass(frozen=True)
class CornerParams:
    """Vertical dynamics of each corner: m_c z'' = W_k - Fz_k(z, t) - c z' (m_c = M/4)."""

    damping_Ns_per_m: float = 60.0
    initial_sinkage_m: float = 0.0       # 0: start at the static sinkage


@dataclass(frozen=True)
class DriveParams:
    """Speed-controlled wheels: the commanded speeds are the rover's inputs."""

    wheel_speed_rad_s: float = 0.91      # commanded speed of the front wheels
    rear_speed_ratio: float = 1.0        # rear command = ratio x front (an axle split)
    grade_deg: float = 0.0               # uphill grade of the terrain (M a = sum DP - M g sin)
    initial_slip: float = 0.3            # the body starts at V = (1 - i) omega r


@dataclass(frozen=True)
class SoilChangeParams:
    """A soil boundary across the path: from ``at_distance_m`` on, ``soil`` replaces the soil."""

    enabled: bool = False
    at_distance_m: float = 0.5
    soil: SoilParams = field(default_factory=SoilParams)


@dataclass(frozen=True)
class RoverSensorParams:
    """What a rover has, with white noise: joint states, odometry, IMU, optional sinkage."""

    joint_rate_Hz: float = 100.0
    odom_rate_Hz: float = 30.0
    imu_rate_Hz: float = 200.0
    sinkage_rate_Hz: float = 10.0
    torque_noise_Nm: float = 0.02
    wheel_speed_noise_rad_s: float = 0.005
    odom_speed_noise_m_s: float = 0.003
    imu_accel_noise_m_s2: float = 0.05
    sinkage_noise_m: float = 3.0e-4


@dataclass(frozen=True)
class RoverConfig:
    body: BodyParams = field(default_factory=BodyParams)
    wheel: WheelParams = field(default_factory=WheelParams)
    soil: SoilParams = field(default_factory=SoilParams)
    contact: ContactParams = field(default_factory=ContactParams)
    dynamic: DynamicParams = field(default_factory=DynamicParams)
    corner: CornerParams = field(default_factory=CornerParams)
    drive: DriveParams = field(default_factory=DriveParams)
    soil_change: SoilChangeParams = field(default_factory=SoilChangeParams)
    sensors: RoverSensorParams = field(default_factory=RoverSensorParams)
    sim_step_s: float = 0.002
    name: str = "rover"

    # -- derived ------------------------------------------------------------------------
    @property
    def corner_mass_kg(self) -> float:
        return self.body.mass_kg / 4.0

    def wheel_testbed_config(self, soil: SoilParams | None = None) -> TestbedConfig:
        """A single-wheel configuration with this rover's wheel, contact and dynamic term
        (used to validate the shared sections and by the model functions that take one)."""
        return TestbedConfig(wheel=self.wheel, soil=self.soil if soil is None else soil,
                             contact=self.contact, dynamic=self.dynamic,
                             rig=RigParams(normal_load_N=self.body.mass_kg * GRAVITY_M_S2 / 4),
                             run=RunParams(slip=0.0, wheel_speed_rad_s=self.drive.wheel_speed_rad_s),
                             sensor=SensorParams(), name=self.name)

    def with_soil(self, soil: SoilParams) -> "RoverConfig":
        cfg = replace(self, soil=soil)
        validate_rover(cfg)
        return cfg


def static_loads_N(body: BodyParams, total_normal_N: float, sum_drawbar_pull_N: float = 0.0):
    """Normal loads (fl, fr, rl, rr) [N]: static split plus the pitch moment of the pulls.

    Moments about the centre of gravity with the drawbar pulls acting at the ground, h below
    it: N_f = (W (L - a) - h sum DP) / L, N_r = (W a + h sum DP) / L, shared by the two wheels
    of an axle.  ``total_normal_N`` is M g cos(grade) (what the IMU's z axis measures x M).
    """
    L, a, h = body.wheelbase_m, body.cg_to_front_axle_m, body.cg_height_m
    front = 0.5 * (total_normal_N * (L - a) - h * sum_drawbar_pull_N) / L
    rear = 0.5 * (total_normal_N * a + h * sum_drawbar_pull_N) / L
    return (front, front, rear, rear)


# ---------------------------------------------------------------------------------------
# YAML
# ---------------------------------------------------------------------------------------
_SECTIONS = {"body": BodyParams, "corner": CornerParams, "drive": DriveParams,
             "sensors": RoverSensorParams, "soil": SoilParams, "contact": ContactParams,
             "dynamic": DynamicParams}


def rover_config_from_dict(data: Mapping[str, Any], name: str = "rover") -> RoverConfig:
    """Build and validate a :class:`RoverConfig` from a parsed YAML mapping."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"rover configuration must be a YAML mapping, got {type(data).__name__}")
    kw: dict[str, Any] = {"wheel": _wheel_from(data.get("wheel"))}
    for section, cls in _SECTIONS.items():
        kw[section] = _coerce(section, cls, data.get(section))
    sc = data.get("soil_change")
    if sc is not None:
        if not isinstance(sc, Mapping):
            raise ConfigError("soil_change: expected a mapping")
        base = dataclasses.asdict(kw["soil"])
        base.update(sc.get("soil") or {})
        flat = {k: v for k, v in sc.items() if k != "soil"}
        part = _coerce("soil_change", SoilChangeParams, flat)
        kw["soil_change"] = replace(part, soil=_coerce("soil_change.soil", SoilParams, base))
    step = data.get("sim_step_s", RoverConfig.sim_step_s)
    if isinstance(step, bool) or not isinstance(step, (int, float)):
        raise ConfigError(f"sim_step_s: expected a number, got {step!r}")
    cfg = RoverConfig(name=str(data.get("name", name)), sim_step_s=float(step), **kw)
    validate_rover(cfg)
    return cfg


def load_rover_config(path: str | Path) -> RoverConfig:
    """Load ``config/rover.yaml`` (or another file of that form); one-line ConfigError."""
    p = Path(path)
    data = read_yaml_file(p, "rover config file")
    if data is None:
        raise ConfigError(f"{p}: empty rover configuration")
    return rover_config_from_dict(data, name=p.stem)


def rover_config_to_dict(cfg: RoverConfig) -> dict[str, Any]:
    out: dict[str, Any] = {"name": cfg.name, "sim_step_s": cfg.sim_step_s,
                           "wheel": {"radius_m": cfg.wheel.radius_m, "width_m": cfg.wheel.width_m,
                                     "grousers": {"count": cfg.wheel.grouser_count,
                                                  "height_m": cfg.wheel.grouser_height_m}}}
    for section in (*_SECTIONS, "soil_change"):
        out[section] = dataclasses.asdict(getattr(cfg, section))
    return out


def _need(cond: bool, key: str, msg: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{key} {msg} (got {value!r})")


def validate_rover(cfg: RoverConfig) -> None:
    """Reject an impossible rover, naming the key; the wheel/soil sections as for one wheel."""
    validate(cfg.wheel_testbed_config())
    if cfg.soil_change.enabled:
        validate(cfg.wheel_testbed_config(cfg.soil_change.soil))
    for sec_name in ("body", "corner", "drive", "sensors"):
        sec = getattr(cfg, sec_name)
        for f in fields(sec):
            v = getattr(sec, f.name)
            _need(isinstance(v, (int, float)) and math.isfinite(v), f"{sec_name}.{f.name}",
                  "must be finite", v)
    b, d, s = cfg.body, cfg.drive, cfg.sensors
    _need(b.mass_kg > 0, "body.mass_kg", "must be > 0", b.mass_kg)
    _need(b.wheelbase_m > 0, "body.wheelbase_m", "must be > 0", b.wheelbase_m)
    _need(b.track_m > 0, "body.track_m", "must be > 0", b.track_m)
    _need(b.cg_height_m >= 0, "body.cg_height_m", "must be >= 0", b.cg_height_m)
    _need(0 < b.cg_to_front_axle_m < b.wheelbase_m, "body.cg_to_front_axle_m",
          "must lie between the axles (0, wheelbase_m)", b.cg_to_front_axle_m)
    _need(cfg.corner.damping_Ns_per_m > 0, "corner.damping_Ns_per_m", "must be > 0",
          cfg.corner.damping_Ns_per_m)
    _need(0 <= cfg.corner.initial_sinkage_m < cfg.wheel.radius_m, "corner.initial_sinkage_m",
          "must be in [0, radius)", cfg.corner.initial_sinkage_m)
    _need(d.wheel_speed_rad_s > 0, "drive.wheel_speed_rad_s", "must be > 0", d.wheel_speed_rad_s)
    _need(0.5 <= d.rear_speed_ratio <= 2.0, "drive.rear_speed_ratio", "must be in [0.5, 2]",
          d.rear_speed_ratio)
    _need(-30 < d.grade_deg < 45, "drive.grade_deg", "must be in (-30, 45)", d.grade_deg)
    _need(0 <= d.initial_slip < 0.95, "drive.initial_slip", "must be in [0, 0.95)", d.initial_slip)
    for key in ("joint_rate_Hz", "odom_rate_Hz", "imu_rate_Hz", "sinkage_rate_Hz"):
        _need(getattr(s, key) > 0, f"sensors.{key}", "must be > 0", getattr(s, key))
    for key in ("torque_noise_Nm", "wheel_speed_noise_rad_s", "odom_speed_noise_m_s",
                "imu_accel_noise_m_s2", "sinkage_noise_m"):
        _need(getattr(s, key) >= 0, f"sensors.{key}", "must be >= 0", getattr(s, key))
    _need(isinstance(cfg.sim_step_s, float) and math.isfinite(cfg.sim_step_s)
          and 1e-4 <= cfg.sim_step_s <= 5e-3, "sim_step_s", "must be in [1e-4, 5e-3] s", cfg.sim_step_s)
    _need(cfg.soil_change.at_distance_m >= 0, "soil_change.at_distance_m", "must be >= 0",
          cfg.soil_change.at_distance_m)
    for rate in (s.joint_rate_Hz, s.odom_rate_Hz, s.imu_rate_Hz, s.sinkage_rate_Hz):
        _need(rate * cfg.sim_step_s <= 1.0, "sim_step_s", f"is coarser than a {rate:g} Hz sensor",
              cfg.sim_step_s)
