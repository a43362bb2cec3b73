"""`rover_sim`: the simulated four-wheel rover as a ROS 2 node (what a rover publishes).

Runs :class:`terra_ros.core.rover.RoverSim` in real time and publishes, with relative names:

* ``joint_states`` (sensor_msgs/JointState, ``joint_rate_Hz``): names ``fl fr rl rr``,
  position [rad], velocity [rad/s], effort = motor torque [N m], with noise;
* ``odom`` (nav_msgs/Odometry, ``odom_rate_Hz``): ``twist.twist.linear.x`` body speed [m/s]
  with noise, ``pose.pose.position.x`` distance travelled;
* ``imu`` (sensor_msgs/Imu, ``imu_rate_Hz``): ``linear_acceleration`` = specific force
  (x: sum DP / M, z: g cos(grade)), orientation pitched by the grade;
* ``<w>/wheel/sinkage`` (geometry_msgs/PointStamped, ``point.z`` [m], ``sinkage_rate_Hz``)
  when ``publish_sinkage`` is true;
* ``/sim/truth`` (std_msgs/String YAML, transient local, every ``truth_period_s``): the
  simulation's soil (``simulation.soil``), slips, loads, sinkages, pulls and torques.

Commanded wheel speeds: the ``wheel_speeds_rad_s`` parameter (four values) or the
``cmd_wheel_speeds`` topic (std_msgs/Float64MultiArray, four values > 0 rad/s; anything
else is logged and ignored).  Fault injection for tests, from ``fault_after_s`` on:
``mute_wheels`` (joints left out of joint_states), ``nan_effort_wheels`` (effort NaN) and
``odom_jump_m_s`` (one odometry message offset by this much).
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

import numpy as np
import yaml
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, String

from ..core.rover import (ForceTable, RoverSim, RoverSimulationError, grade_for_slip,
                          sensor_streams)
from ..core.rover_config import WHEEL_NAMES, load_rover_config, rover_config_to_dict
from . import msgs, node_main, resolve_config, usage

PARAMS = {
    "config": ("rover.yaml", "rover YAML: a path, or a name in share/terra_ros/config"),
    "kphi_prime": (0.0, "soil k'phi of the simulation (0: the file's)"),
    "phi_deg": (0.0, "soil phi [deg] (0: the file's)"),
    "K_m": (0.0, "soil K [m] (0: the file's)"),
    "slip": (0.0, "climb steadily at this front slip: the grade is chosen for it (0: the file's grade)"),
    "grade_deg": (math.nan, "terrain grade [deg] (NaN: the file's, or from slip)"),
    "wheel_speeds_rad_s": ([0.0], "commanded wheel speeds fl fr rl rr [rad/s] ([0]: the file's)"),
    "rear_speed_ratio": (0.0, "rear / front commanded speed (0: the file's)"),
    "soil_change_at_s": (0.0, "> 0: the soil changes under all wheels after this time [s]"),
    "soil_change_kphi_prime": (50.0, "k'phi after the soil change"),
    "publish_sinkage": (True, "publish <w>/wheel/sinkage (a camera's sinkage)"),
    "seed": (0, "seed of the sensor noise and the ripple phases"),
    "batch_period_s": (0.01, "wall-clock period of the stepping timer [s]"),
    "truth_period_s": (1.0, "period of /sim/truth [s]"),
    "fault_after_s": (0.0, "faults below apply from this simulated time on [s]"),
    "mute_wheels": ("", "comma-separated wheels left out of joint_states (a joint gone quiet)"),
    "nan_effort_wheels": ("", "comma-separated wheels whose effort is NaN"),
    "odom_jump_m_s": (0.0, "one odometry message at fault_after_s offset by this [m/s]"),
}
FRAME = "base_link"


def _wheel_list(text: str, what: str) -> set[int]:
    if not isinstance(text, str):
        raise ValueError(f"{what} must be a string of wheel names (got {text!r})")
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in WHEEL_NAMES]
    if bad:
        raise ValueError(f"{what}: unknown wheel(s) {', '.join(bad)} (wheels: {', '.join(WHEEL_NAMES)})")
    return {WHEEL_NAMES.index(n) for n in names}


class RoverSimNode(Node):
    def __init__(self):
        super().__init__("rover_sim")
        for name, (default, descr) in PARAMS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=descr, dynamic_typing=isinstance(default, float)))
        p = {name: self.get_parameter(name).value for name in PARAMS}
        for key in ("kphi_prime", "phi_deg", "K_m", "slip", "rear_speed_ratio", "soil_change_at_s",
                    "soil_change_kphi_prime", "fault_after_s", "odom_jump_m_s", "truth_period_s",
                    "batch_period_s"):
            v = p[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise ValueError(f"{key} must be a finite number (got {v!r})")
        cfg = load_rover_config(resolve_config(p["config"]))
        soil = replace(cfg.soil, **{k: float(p[k]) for k in ("kphi_prime", "phi_deg", "K_m") if p[k] > 0})
        cfg = cfg.with_soil(soil)
        if p["rear_speed_ratio"] > 0:
            cfg = replace(cfg, drive=replace(cfg.drive, rear_speed_ratio=float(p["rear_speed_ratio"])))
        if p["slip"] > 0:
            cfg = replace(cfg, drive=replace(cfg.drive, initial_slip=float(p["slip"])))
            cfg = replace(cfg, drive=replace(cfg.drive, grade_deg=grade_for_slip(
                cfg, float(p["slip"]), ForceTable(cfg, soil))))
        if math.isfinite(float(p["grade_deg"])):
            cfg = replace(cfg, drive=replace(cfg.drive, grade_deg=float(p["grade_deg"])))
        self.change_at = float(p["soil_change_at_s"])
        if self.change_at > 0:
            V = (1 - cfg.drive.initial_slip) * cfg.drive.wheel_speed_rad_s * cfg.wheel.radius_m
            cfg = replace(cfg, soil_change=replace(
                cfg.soil_change, enabled=True, at_distance_m=self.change_at * V,
                soil=replace(soil, kphi_prime=float(p["soil_change_kphi_prime"]))))
        cfg = cfg.with_soil(cfg.soil)                     # validate the whole
        self.cfg = cfg
        self.sim = RoverSim(cfg, seed=int(p["seed"]))
        speeds = [float(v) for v in p["wheel_speeds_rad_s"]]
        if speeds != [0.0]:
            self.sim.set_wheel_speeds(speeds)             # ValueError: one line at start-up
        self.rng = np.random.default_rng(int(p["seed"]) + 1)
        self.sample_state: dict = {}
        self.publish_sinkage = bool(p["publish_sinkage"])
        self.fault_after = float(p["fault_after_s"])
        self.muted = _wheel_list(p["mute_wheels"], "mute_wheels")
        self.nan_effort = _wheel_list(p["nan_effort_wheels"], "nan_effort_wheels")
        self.odom_jump = float(p["odom_jump_m_s"])
        self.jumped = False
        self.failed: str | None = None

        self.pub_joint = self.create_publisher(JointState, "joint_states", 50)
        self.pub_odom = self.create_publisher(Odometry, "odom", 50)
        self.pub_imu = self.create_publisher(Imu, "imu", 100)
        self.pub_sink = [self.create_publisher(PointStamped, f"{w}/wheel/sinkage", 20) for w in WHEEL_NAMES]
        self.pub_truth = self.create_publisher(String, msgs.TRUTH_TOPIC, msgs.LATCHED)
        self.create_subscription(Float64MultiArray, "cmd_wheel_speeds", self._on_cmd, 10)
        self.truth_period = float(p["truth_period_s"])
        self._next_truth = 0.0
        self._last_block = None
        self.stamp0_ns = self.get_clock().now().nanoseconds
        self._wall0 = None
        period = float(p["batch_period_s"])
        if not period > 0:
            raise ValueError(f"batch_period_s must be > 0 (got {period!r})")
        self.timer = self.create_timer(period, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"rover {cfg.name}: M = {cfg.body.mass_kg:g} kg, soil k'phi = {soil.kphi_prime:g}, "
            f"phi = {soil.phi_deg:g} deg, K = {soil.K_m:g} m, grade = {cfg.drive.grade_deg:.3g} deg, "
            f"wheel speeds {np.round(self.sim.omega, 4).tolist()} rad/s, sinkage topic {self.publish_sinkage}")

    # -- inputs --------------------------------------------------------------------------------
    def _on_cmd(self, msg: Float64MultiArray) -> None:
        try:
            self.sim.set_wheel_speeds(list(msg.data))
        except ValueError as exc:
            self.get_logger().warning(f"cmd_wheel_speeds ignored: {exc}")

    # -- stepping ------------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.failed:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now
            self.stamp0_ns = self.get_clock().now().nanoseconds
            return
        dt = self.cfg.sim_step_s
        due = int((now - self._wall0) / dt) - int(round(self.sim.t / dt))
        if due > int(0.5 / dt):                       # starved: skip ahead, do not burst
            self._wall0 += (due - int(0.5 / dt)) * dt
            due = int(0.5 / dt)
        if due <= 0:
            return
        try:
            block = self.sim.advance(due)
        except RoverSimulationError as exc:
            self.failed = str(exc)
            self.get_logger().error(f"simulation stopped: {exc}")
            self._publish_truth()
            return
        self._last_block = block
        s = sensor_streams(self.cfg, block, self.rng, self.sample_state)
        self._publish(s)
        if self.sim.t >= self._next_truth:
            self._publish_truth()
            self._next_truth = self.sim.t + self.truth_period

    def _stamp(self, t_s: float):
        return msgs.ns_to_stamp(self.stamp0_ns + int(round(t_s * 1e9)))

    def _publish(self, s) -> None:
        faults = self.sim.t >= self.fault_after and self.fault_after >= 0
        for i, t in enumerate(s.joint_t_s):
            m = JointState()
            m.header.stamp = self._stamp(t)
            m.header.frame_id = FRAME
            keep = [k for k in range(4) if not (faults and k in self.muted)]
            m.name = [WHEEL_NAMES[k] for k in keep]
            m.position = [float(s.joint_position_rad[i, k]) for k in keep]
            m.velocity = [float(s.joint_velocity_rad_s[i, k]) for k in keep]
            m.effort = [math.nan if faults and k in self.nan_effort else float(s.joint_effort_Nm[i, k])
                        for k in keep]
            self.pub_joint.publish(m)
        for i, t in enumerate(s.odom_t_s):
            m = Odometry()
            m.header.stamp = self._stamp(t)
            m.header.frame_id = "odom"
            m.child_frame_id = FRAME
            v = float(s.odom_speed_m_s[i])
            if faults and self.odom_jump and not self.jumped:
                v += self.odom_jump
                self.jumped = True
            m.twist.twist.linear.x = v
            m.pose.pose.position.x = float(self.sim.x)
            self.pub_odom.publish(m)
        half = -0.5 * math.radians(self.cfg.drive.grade_deg)   # nose up uphill: pitch < 0 (REP 103)
        for i, t in enumerate(s.imu_t_s):
            m = Imu()
            m.header.stamp = self._stamp(t)
            m.header.frame_id = FRAME
            m.orientation.y, m.orientation.w = math.sin(half), math.cos(half)
            m.linear_acceleration.x = float(s.imu_accel_x_m_s2[i])
            m.linear_acceleration.z = float(s.imu_accel_z_m_s2[i])
            self.pub_imu.publish(m)
        if self.publish_sinkage:
            for i, t in enumerate(s.sinkage_t_s):
                for k, pub in enumerate(self.pub_sink):
                    m = PointStamped()
                    m.header.stamp = self._stamp(t)
                    m.header.frame_id = f"{WHEEL_NAMES[k]}_wheel"
                    m.point.z = float(s.sinkage_m[i, k])
                    pub.publish(m)

    def truth(self) -> dict:
        sim, b = self.sim, self._last_block
        out = {"t_s": sim.t, "stamp_ns": self.stamp0_ns + int(round(sim.t * 1e9)),
               "distance_m": sim.x, "body_speed_m_s": sim.V, "grade_deg": self.cfg.drive.grade_deg,
               "wheel_speeds_rad_s": [float(v) for v in sim.omega],
               "simulation": rover_config_to_dict(replace(self.cfg, soil=sim.soil))}
        if b is not None and len(b):
            for key, arr in (("slip", b.slip), ("load_N", b.load_N), ("sinkage_m", b.sinkage_m),
                             ("drawbar_pull_N", b.drawbar_pull_N), ("torque_Nm", b.torque_Nm)):
                out[key] = {w: float(v) for w, v in zip(WHEEL_NAMES, arr.mean(axis=0))}
            out["steady_drawbar_pull_at_slip_0.3_N"] = {
                w: float(sim.steady_wheel(0.3, float(b.load_N[-1, k]))[1]) for k, w in enumerate(WHEEL_NAMES)}
        if self.failed:
            out["failed"] = self.failed
        return out

    def _publish_truth(self) -> None:
        self.pub_truth.publish(String(data=yaml.safe_dump(self.truth(), sort_keys=False)))


HELP = usage("rover_sim", "The simulated four-wheel rover (joint_states, odom, imu, <w>/wheel/sinkage).",
             "config/rover_sim.yaml", PARAMS)


def main(argv: list[str] | None = None) -> int:
    return node_main(RoverSimNode, "rover_sim", HELP, argv)


if __name__ == "__main__":
    sys.exit(main())
