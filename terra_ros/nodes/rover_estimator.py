"""`rover_estimator`: terrain estimation in rover mode, from what a rover has.

Subscribes (relative names; remap a real rover's topics onto them, docs/rover.md):

* ``joint_states`` (sensor_msgs/JointState): the wheels named by ``joint_names``; velocity
  [rad/s] and effort (motor torque [N m]) are used, a wheel may be missing from a message;
* ``odom`` (nav_msgs/Odometry): ``twist.twist.linear.x`` the body's forward speed [m/s];
* ``imu`` (sensor_msgs/Imu): ``linear_acceleration`` x and z, the specific force [m/s^2];
* ``<w>/wheel/sinkage`` (geometry_msgs/PointStamped, ``point.z`` [m]), optional per wheel.

Publishes, each geometry_msgs/Vector3Stamped with x = value, y = sigma:

* ``terra/estimate/kphi_prime``, ``phi_deg``, ``K_m`` (z = posterior sigma / prior sigma: near
  1 means the data did not tell), ``terra/estimate/observable_combination`` (x = the value of
  k'phi^a tan(phi)^b K^c, y = its relative sigma; the exponents are on /diagnostics);
* per wheel ``<w>/terra/estimate/slip``, ``sinkage_m``, ``drawbar_pull_N``,
  ``traction_margin_N`` (DP the soil allows at the wheel's load minus DP now; z = that
  maximum DP);
* ``/diagnostics``: one status per wheel (``<diagnostics_name>/<w>``) and one for the soil.
"""
from __future__ import annotations

import math
import sys

from dataclasses import replace
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState

from ..core.config import SoilParams, _coerce, read_yaml_file
from ..core.rover_config import WHEEL_NAMES, load_rover_config
from ..core.rover_estimator import RoverEstimator, RoverEstimatorOptions
from . import drain_queued, never_called, node_main, polled_group, resolve_config, usage
from .cdr_fields import CdrError, imu_specific_force, joint_state_velocity_effort

PARAMS = {
    "config": ("rover.yaml", "rover YAML (mass, geometry, wheel, contact, dynamic, soil_prior)"),
    "prior_kphi_prime": (0.0, "declared soil_prior k'phi (0: the file's soil_prior)"),
    "prior_phi_deg": (0.0, "declared soil_prior phi [deg] (0: the file's)"),
    "prior_K_m": (0.0, "declared soil_prior K [m] (0: the file's)"),
    "wheel_names": (list(WHEEL_NAMES), "output namespaces of the wheels, front-left, front-right, rear-left, rear-right"),
    "joint_names": (list(WHEEL_NAMES), "joint_states names of those wheels, same order"),
    "update_period_s": (0.5, "estimator update period [s]"),
    "step_period_s": (0.05, "wall-clock period of the checking timer [s]"),
    "diagnostics_name": ("terra_ros/rover_estimator", "DiagnosticStatus.name prefix"),
}
_NO_EVENTS = PublisherEventCallbacks(use_default_callbacks=False)
_LEVEL = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR,
          "STALE": DiagnosticStatus.STALE}


def _sec(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class RoverEstimatorNode(Node):
    def __init__(self):
        super().__init__("rover_estimator")
        for name, (default, descr) in PARAMS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=descr, dynamic_typing=isinstance(default, float)))
        p = {name: self.get_parameter(name).value for name in PARAMS}
        path = resolve_config(p["config"])
        cfg = load_rover_config(path)
        raw = read_yaml_file(path, "rover config file") or {}
        prior = _coerce("soil_prior", SoilParams, raw.get("soil_prior", raw.get("soil")))
        for key in ("kphi_prime", "phi_deg", "K_m"):
            v = p["prior_" + key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)) or v < 0:
                raise ValueError(f"prior_{key} must be a finite number >= 0 (got {v!r})")
            if v > 0:
                prior = replace(prior, **{key: float(v)})
        cfg.with_soil(prior)                               # validates the prior (ConfigError)
        self.names = [str(n) for n in p["wheel_names"]]
        self.joints = [str(n) for n in p["joint_names"]]
        if len(self.names) != 4 or len(self.joints) != 4 or len(set(self.joints)) != 4:
            raise ValueError("wheel_names and joint_names must each name four different wheels "
                             "(front-left, front-right, rear-left, rear-right)")
        period = float(p["update_period_s"])
        if not (math.isfinite(period) and 0.05 <= period <= 10.0):
            raise ValueError(f"update_period_s must be in [0.05, 10] s (got {period!r})")
        self.est = RoverEstimator(cfg, prior, RoverEstimatorOptions(update_period_s=period),
                                  wheel_names=self.names)
        self.joint_index = {j: k for k, j in enumerate(self.joints)}
        self.diag_name = str(p["diagnostics_name"])
        # joint states and IMU arrive at 100-200 Hz: raw, only the fields used are read
        inputs = [(JointState, "joint_states", self._on_joint, 100, True),
                  (Odometry, "odom", self._on_odom, 50, False),
                  (Imu, "imu", self._on_imu, 200, True)]
        inputs += [(PointStamped, f"{w}/wheel/sinkage", lambda m, k=k: self._on_sinkage(k, m), 20, False)
                   for k, w in enumerate(self.names)]
        # the executor never waits on the inputs: _step takes what is queued on them every
        # step_period_s (one wake-up per step, not one per message; ~400 messages a second)
        self.inputs = []
        polled = polled_group()
        for typ, topic, handler, depth, raw in inputs:
            sub = self.create_subscription(typ, topic, never_called, depth, raw=raw,
                                           callback_group=polled)
            self.inputs.append((sub, handler))
        # outputs need no QoS-event handlers: fewer entities in every executor wait
        pub = lambda name: self.create_publisher(Vector3Stamped, name, 10, event_callbacks=_NO_EVENTS)  # noqa: E731
        self.pub_soil = {n: pub(f"terra/estimate/{n}") for n in ("kphi_prime", "phi_deg", "K_m",
                                                                 "observable_combination")}
        self.pub_wheel = [{n: pub(f"{w}/terra/estimate/{n}") for n in
                           ("slip", "sinkage_m", "drawbar_pull_N", "traction_margin_N")}
                          for w in self.names]
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10, event_callbacks=_NO_EVENTS)
        self.bad_messages = 0
        self.latest = -math.inf
        self.stream_t: dict[str, float] = {}
        self.create_timer(float(p["step_period_s"]), self._step,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"rover estimator: prior k'phi = {prior.kphi_prime:g}, phi = "
                               f"{prior.phi_deg:g} deg, K = {prior.K_m:g} m; wheels {self.names}")

    # -- inputs --------------------------------------------------------------------------------
    def _drain(self) -> None:
        """Take what is queued on the inputs, interleaved one message per input in turn."""
        drain_queued(self.inputs, 5000)

    def _seen(self, t: float, stream: str) -> float:
        self.latest = max(self.latest, t)
        self.stream_t[stream] = max(self.stream_t.get(stream, -math.inf), t)
        return t

    def data_time(self, wall: float) -> float:
        """The time up to which every live input has arrived.

        The executor takes the subscriptions' queues one after another, so one input can be
        behind another by a burst; the update waits for the slowest live one.  An input more
        than 1 s behind the newest is taken for quiet (and reported by the estimator); with
        nothing for 2 s of wall time, the wall clock.
        """
        if not math.isfinite(self.latest) or wall - self.latest >= 2.0:
            return wall
        live = [v for v in self.stream_t.values() if v >= self.latest - 1.0]
        return min(live) if live else self.latest

    def _on_joint(self, raw: bytes) -> None:
        try:
            t, names, velocity, effort = joint_state_velocity_effort(raw)
        except CdrError as exc:
            self._bad(f"joint_states: {exc}")
            return
        t = self._seen(t, "joint")
        for i, name in enumerate(names):
            k = self.joint_index.get(name)
            if k is None:
                continue
            vel = velocity[i] if i < len(velocity) else math.nan
            eff = effort[i] if i < len(effort) else math.nan
            self.est.add_joint(t, k, float(vel), float(eff))

    def _bad(self, what: str) -> None:
        self.bad_messages += 1
        self.get_logger().warning(f"malformed message ignored: {what}", throttle_duration_sec=5.0)

    def _on_odom(self, m: Odometry) -> None:
        self.est.add_odom(self._seen(_sec(m.header.stamp), "odom"), float(m.twist.twist.linear.x))

    def _on_imu(self, raw: bytes) -> None:
        try:
            t, ax, az = imu_specific_force(raw)
        except CdrError as exc:
            self._bad(f"imu: {exc}")
            return
        self.est.add_imu(self._seen(t, "imu"), ax, az)

    def _on_sinkage(self, k: int, m: PointStamped) -> None:
        self.est.add_sinkage(self._seen(_sec(m.header.stamp), f"sinkage{k}"), k, float(m.point.z))

    # -- outputs -------------------------------------------------------------------------------
    def _step(self) -> None:
        self._drain()
        now = self.get_clock().now()
        t = self.data_time(now.nanoseconds * 1e-9)
        try:
            e = self.est.step(t)
        except Exception as exc:                       # an estimator failure is diagnosed, never fatal
            self._diag_error(now, f"update failed: {type(exc).__name__}: {exc}")
            return
        if e is None:
            return
        stamp = now.to_msg()

        def vec(pubr, x, y, z=0.0):
            v = Vector3Stamped()
            v.header.stamp = stamp
            v.header.frame_id = "base_link"
            v.vector.x, v.vector.y, v.vector.z = float(x), float(y), float(z)
            pubr.publish(v)

        for name in ("kphi_prime", "phi_deg", "K_m"):
            val, sd, obs = e.soil[name]
            vec(self.pub_soil[name], val, sd, obs)
        if e.combination:
            vec(self.pub_soil["observable_combination"], e.combination["value"],
                e.combination["relative_sigma"])
        arr = DiagnosticArray()
        arr.header.stamp = stamp
        for k, w in enumerate(e.wheels):
            if math.isfinite(w.slip):
                vec(self.pub_wheel[k]["slip"], w.slip, w.slip_sigma)
            if math.isfinite(w.sinkage_m):
                vec(self.pub_wheel[k]["sinkage_m"], w.sinkage_m, w.sinkage_sigma_m)
                vec(self.pub_wheel[k]["drawbar_pull_N"], w.drawbar_pull_N, w.drawbar_pull_sigma_N)
                vec(self.pub_wheel[k]["traction_margin_N"], w.traction_margin_N,
                    w.traction_margin_sigma_N, w.max_drawbar_pull_N)
            arr.status.append(self._status(f"{self.diag_name}/{w.name}", w.name, w.level, w.message, {
                "slip": w.slip, "load_N": w.load_N, "sinkage_m": w.sinkage_m,
                "sinkage_measured_m": w.sinkage_measured_m, "drawbar_pull_N": w.drawbar_pull_N,
                "traction_margin_N": w.traction_margin_N, "torque_measured_Nm": w.torque_measured_Nm,
                "torque_predicted_Nm": w.torque_predicted_Nm}))
        values = {f"{n}": f"{v:.6g} +- {s:.3g} (posterior/prior sigma {o:.2f})" for n, (v, s, o) in e.soil.items()}
        if e.combination:
            c = e.combination
            values["observable_combination"] = (f"k'phi^{c['kphi_exponent']:.2f} tan(phi)^{c['tanphi_exponent']:.2f} "
                                                f"K^{c['K_exponent']:.2f} +- {100 * c['relative_sigma']:.2f} %")
        values["channels"] = ",".join({"T": "torque", "S": "sum_drawbar_pull", "Z": "sinkage"}[c]
                                      for c in e.channels)
        values["nis"] = e.nis
        values["updates"] = e.updates
        arr.status.append(self._status(f"{self.diag_name}/soil", "rover", e.level, e.message, values))
        self.pub_diag.publish(arr)

    @staticmethod
    def _status(name, hw, level, message, values) -> DiagnosticStatus:
        st = DiagnosticStatus()
        st.level = _LEVEL[level]
        st.name, st.hardware_id, st.message = name, hw, message
        st.values = [KeyValue(key=str(k), value=(f"{v:.6g}" if isinstance(v, float) else str(v)))
                     for k, v in values.items()]
        return st

    def _diag_error(self, now, message: str) -> None:
        self.get_logger().error(message, throttle_duration_sec=5.0)
        arr = DiagnosticArray()
        arr.header.stamp = now.to_msg()
        arr.status = [self._status(f"{self.diag_name}/soil", "rover", "ERROR", message, {})]
        self.pub_diag.publish(arr)


HELP = usage("rover_estimator", "Terrain estimation in rover mode (joint_states, odom, imu, "
             "optional <w>/wheel/sinkage).", "config/rover_estimator.yaml", PARAMS)


def main(argv: list[str] | None = None) -> int:
    return node_main(RoverEstimatorNode, "rover_estimator", HELP, argv)


if __name__ == "__main__":
    sys.exit(main())
