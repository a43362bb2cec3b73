"""Watching the estimator from outside: used by ``terra-ros demo``, the DDS tests and the
benchmark.

* :func:`node_command` / :func:`start_node` -- a node as a separate process
  (``python -m terra_ros.nodes.<node> --ros-args -p name:=value ...``).
* :class:`Monitor` -- an rclpy node of its own context, spun in a background thread, that
  keeps the published estimates, ``/sim/truth`` and ``/diagnostics``, and can set
  parameters on a running node, call ``~/reset`` and publish crafted contract messages.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque

import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, TwistStamped, Vector3Stamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..core.estimator import ESTIMATE_UNITS
from . import msgs
from .childproc import die_with_parent



# -- ground truth ------------------------------------------------------------------------------
def truth_values(doc: dict, phase_origin_s: float | None = None) -> dict:
    """The estimated quantities' true values from a ``/sim/truth`` document.

    Reads wheel_sim's document and the bundled bags' (both keep the simulation config under
    ``simulation`` and the dynamic term's ``amplitude_Pa`` / ``omega_rad_s`` at the top).
    ``phase_rad`` needs the stamp of the estimator's first sample (``phase_origin_s``): the
    estimator's Phi is that of sin(k X + Phi) with X the distance from that sample.
    """
    sim = doc.get("simulation") or {}
    out: dict = {}
    soil = sim.get("soil") or {}
    for n in ("kphi_prime", "phi_deg", "K_m"):
        if isinstance(soil.get(n), (int, float)):
            out[n] = float(soil[n])
    for n in ("amplitude_Pa", "omega_rad_s"):
        if isinstance(doc.get(n), (int, float)):
            out[n] = float(doc[n])
    slip = doc.get("slip", (sim.get("run") or {}).get("slip"))
    wheel = sim.get("wheel") or {}
    ng = (wheel.get("grousers") or {}).get("count", 0)
    if ng:
        out["wavenumber"] = float(ng)          # ripples per wheel revolution (Eq. 5.2, ERRATA 1)
    elif "omega_rad_s" in out and slip is not None and sim.get("run"):
        V = (1.0 - float(slip)) * sim["run"]["wheel_speed_rad_s"] * wheel["radius_m"]
        out["wavenumber"] = out["omega_rad_s"] / V
    if slip is not None:
        out["slip"] = float(slip)
    if phase_origin_s is not None and "phase_arg_rad" in doc and "omega_rad_s" in out:
        back = doc["phase_stamp_ns"] * 1e-9 - phase_origin_s
        out["phase_rad"] = math.remainder(doc["phase_arg_rad"] - out["omega_rad_s"] * back, 2 * math.pi)
    return out


def estimate_error(name: str, value: float, truth: float) -> float:
    """value - truth (phase wrapped to [-pi, pi])."""
    e = value - truth
    return math.remainder(e, 2 * math.pi) if name == "phase_rad" else e


# -- processes ---------------------------------------------------------------------------------
def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def node_command(node: str, params: dict | None = None, params_file: str | None = None,
                 namespace: str | None = None, name: str | None = None,
                 remaps: dict | None = None) -> list[str]:
    """argv that runs ``terra_ros.nodes.<node>`` with ROS parameters, namespace and remaps."""
    cmd = [sys.executable, "-m", f"terra_ros.nodes.{node}", "--ros-args"]
    if name:
        cmd += ["-r", f"__node:={name}"]
    if namespace and msgs.normalize_namespace(namespace) != "/":
        cmd += ["-r", f"__ns:={msgs.normalize_namespace(namespace)}"]
    for a, b in (remaps or {}).items():
        cmd += ["-r", f"{a}:={b}"]
    if params_file:
        cmd += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        cmd += ["-p", f"{k}:={_fmt(v)}"]
    return cmd


def start_node(node: str, params: dict | None = None, env: dict | None = None,
               params_file: str | None = None, log=None, namespace: str | None = None,
               name: str | None = None) -> subprocess.Popen:
    """Start a node as its own process (own process group, so stop_process reaches it)."""
    out = log if log is not None else subprocess.DEVNULL
    return subprocess.Popen(node_command(node, params, params_file, namespace, name), env=env,
                            stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                            preexec_fn=die_with_parent)


def stop_process(proc: subprocess.Popen | None, timeout: float = 5.0) -> int | None:
    """SIGINT (a clean rclpy shutdown), then SIGKILL if it does not exit in time."""
    if proc is None or proc.poll() is not None:
        return None if proc is None else proc.returncode
    try:
        proc.send_signal(signal.SIGINT)
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait(timeout)
    except ProcessLookupError:
        return proc.poll()


def local_env(domain_id: int | None = None) -> dict:
    """Environment for child nodes: loopback discovery, the given (or current) domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def spin_in_thread(node, context):
    """(executor, thread): ``node`` spun by its own executor in a daemon thread."""
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin():
        try:
            executor.spin()
        except Exception:       # shutdown while spinning
            pass
    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    return executor, thread


# -- the monitor node ----------------------------------------------------------------------------
class Monitor:
    """Collects what the estimator and the simulator publish (thread-safe enough: appends)."""

    def __init__(self, domain_id: int | None = None, names=tuple(ESTIMATE_UNITS), history: int = 20000,
                 use_sim_time: bool = False, name: str = "terra_monitor", namespace: str = "/",
                 estimator: str = "estimator"):
        if domain_id is None:
            domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        # a monitoring tool for demos, tests and benchmarks: loopback discovery only
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id))
        overrides = [Parameter("use_sim_time", value=True)] if use_sim_time else []
        # the monitor sits in the wheel's namespace: the relative names resolve like the nodes'
        self.namespace = msgs.normalize_namespace(namespace)
        self.node = Node(name, context=self.context, parameter_overrides=overrides,
                         namespace=self.namespace)
        self.diag_name = "terra_ros" + msgs.resolve(estimator, self.namespace)
        self.names = tuple(names)
        self.estimates: dict[str, deque] = {n: deque(maxlen=history) for n in self.names}
        self.truth: dict | None = None
        self.truths: deque = deque(maxlen=1000)
        self.config: str | None = None
        self.diagnostics: deque = deque(maxlen=2000)
        self.residuals: deque = deque(maxlen=history)
        for n in self.names:
            self.node.create_subscription(Vector3Stamped, msgs.estimate_topic(n), self._est_cb(n), 100)
        self.node.create_subscription(String, msgs.TRUTH_TOPIC, self._on_truth, msgs.LATCHED)
        self.node.create_subscription(String, msgs.CONFIG_TOPIC, self._on_config, msgs.LATCHED)
        self.node.create_subscription(DiagnosticArray, msgs.DIAGNOSTICS_TOPIC, self._on_diag, 50)
        self.node.create_subscription(WrenchStamped, msgs.RESIDUAL_WRENCH_TOPIC, self._on_residual, 100)
        self._pubs = None
        self.executor, self._thread = spin_in_thread(self.node, self.context)

    # -- callbacks
    def _est_cb(self, name):
        dq = self.estimates[name]

        def cb(m: Vector3Stamped):
            dq.append((msgs.stamp_to_ns(m.header.stamp) * 1e-9, m.vector.x, m.vector.y, time.monotonic()))
        return cb

    def _on_truth(self, m: String):
        try:
            doc = yaml.safe_load(m.data)
        except yaml.YAMLError:
            return
        doc["_wall"] = time.monotonic()
        self.truth = doc
        self.truths.append(doc)

    def _on_config(self, m: String):
        self.config = m.data

    def _on_diag(self, m: DiagnosticArray):
        for st in m.status:
            if st.name.startswith(self.diag_name):
                self.diagnostics.append({"level": msgs.level_name(st.level), "message": st.message,
                                         "values": {kv.key: kv.value for kv in st.values},
                                         "wall": time.monotonic()})

    def _on_residual(self, m: WrenchStamped):
        self.residuals.append((msgs.stamp_to_ns(m.header.stamp) * 1e-9, m.wrench.force.x,
                               m.wrench.force.z, m.wrench.torque.y))

    # -- queries
    def latest(self, name: str):
        """(stamp_s, value, std, wall) of the newest estimate of ``name`` or None."""
        dq = self.estimates[name]
        return dq[-1] if dq else None

    def latest_values(self) -> dict:
        return {n: self.latest(n) for n in self.names if self.latest(n) is not None}

    def since(self, name: str, wall: float) -> list:
        return [e for e in list(self.estimates[name]) if e[3] >= wall]

    def diagnostics_since(self, wall: float) -> list:
        return [d for d in list(self.diagnostics) if d["wall"] >= wall]

    def wait_for(self, predicate, timeout: float, poll: float = 0.05):
        """Poll ``predicate()`` until it returns something truthy (returned) or timeout (None)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            r = predicate()
            if r:
                return r
            time.sleep(poll)
        return None

    # -- actions on running nodes
    def _call(self, client, request, timeout: float):
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available")
        fut = client.call_async(request)
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.01)
        if not fut.done():
            raise TimeoutError(f"service {client.srv_name} did not answer in {timeout} s")
        return fut.result()

    def set_parameters(self, node: str, values: dict, timeout: float = 10.0):
        """Set parameters on a running node; returns the list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, msgs.resolve(node, self.namespace)
                                         + "/set_parameters")
        try:
            req = SetParameters.Request()
            req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
            return list(self._call(client, req, timeout).results)
        finally:
            self.node.destroy_client(client)

    def describe_parameters(self, node: str, names, timeout: float = 10.0) -> list:
        """ParameterDescriptors of a running node (what ``ros2 param describe`` shows)."""
        from rcl_interfaces.srv import DescribeParameters

        client = self.node.create_client(DescribeParameters, msgs.resolve(node, self.namespace)
                                         + "/describe_parameters")
        try:
            req = DescribeParameters.Request()
            req.names = list(names)
            return list(self._call(client, req, timeout).descriptors)
        finally:
            self.node.destroy_client(client)

    def reset_estimator(self, node: str = "estimator", timeout: float = 10.0):
        client = self.node.create_client(Trigger, msgs.resolve(node, self.namespace) + "/reset")
        try:
            return self._call(client, Trigger.Request(), timeout)
        finally:
            self.node.destroy_client(client)

    def publish_sample(self, stamp_ns: int, **values) -> None:
        """Publish one crafted sample on the four measurement topics (same stamp)."""
        if self._pubs is None:
            self._pubs = [self.node.create_publisher(t, topic, 100) for t, topic in zip(
                (WrenchStamped, PointStamped, JointState, TwistStamped), msgs.MEASUREMENT_TOPICS)]
        vals = dict(sinkage_m=0.005, drawbar_pull_N=0.0, normal_force_N=15.0, torque_Nm=0.5,
                    wheel_angle_rad=0.0, wheel_speed_rad_s=0.91, carriage_speed_m_s=0.0455)
        vals.update(values)
        for pub, m in zip(self._pubs, msgs.measurement_msgs(stamp_ns, **vals)):
            pub.publish(m)

    def stop_publishing(self) -> None:
        """Destroy the crafted-sample publishers (the input has one publisher again)."""
        for pub in self._pubs or []:
            self.node.destroy_publisher(pub)
        self._pubs = None

    def publish_config(self, text: str) -> None:
        """Publish a (possibly malformed) /testbed/config document, transient local."""
        if getattr(self, "_config_pub", None) is None:
            self._config_pub = self.node.create_publisher(String, msgs.CONFIG_TOPIC, msgs.LATCHED)
        self._config_pub.publish(String(data=text))

    def count_subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        try:
            self.node.destroy_node()
        except Exception:
            pass
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        self._thread.join(timeout=2.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# -- what a standard tool sees ------------------------------------------------------------------
class RateCounter:
    """A best-effort, depth-5 subscriber (rclpy's sensor-data profile, what ``ros2 topic hz``
    uses) on wheel/wrench, in a context of its own; keeps the stamps while ``counting``."""

    def __init__(self, domain_id: int, namespace: str = "/"):
        from rclpy.qos import qos_profile_sensor_data
        assert qos_profile_sensor_data.depth == 5
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(domain_id))
        self.node = Node("rate_counter", context=self.ctx, namespace=namespace)
        self.stamps: list[int] = []
        self.counting = False
        self.node.create_subscription(WrenchStamped, msgs.WRENCH_TOPIC, self._cb,
                                      qos_profile_sensor_data)
        self.executor, self._thread = spin_in_thread(self.node, self.ctx)

    def _cb(self, m):
        if self.counting:
            self.stamps.append(msgs.stamp_to_ns(m.header.stamp))

    def close(self):
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if self.ctx.ok():
                rclpy.shutdown(context=self.ctx)
        self._thread.join(timeout=2.0)


def share_received(stamps: list[int], rate_hz: float = 1000.0) -> tuple[float, int, int]:
    """(received / published, received, published) between the first and last stamp seen."""
    if len(stamps) < 2:
        return 0.0, len(stamps), 0
    published = int(round((max(stamps) - min(stamps)) * 1e-9 * rate_hz)) + 1
    return len(set(stamps)) / published, len(set(stamps)), published


# -- simulator + estimator + monitor -------------------------------------------------------------
class Rig:
    """wheel_sim and estimator as separate processes plus a :class:`Monitor`, on one domain.

    With ``rate_factor != 1`` (or ``publish_clock``) the simulator is the clock source and the
    estimator and the monitor run on ``use_sim_time``.  Always use as a context manager (or
    call :meth:`close`): the child processes are stopped however the block ends.
    """

    def __init__(self, domain_id: int, sim: dict | None = None, estimator: dict | None = None,
                 rate_factor: float = 1.0, publish_clock: bool | None = None, env: dict | None = None,
                 log_dir=None, start_estimator: bool = True, namespace: str = "/"):
        self.domain_id = int(domain_id)
        clock = (rate_factor != 1.0) if publish_clock is None else bool(publish_clock)
        self.sim_params = {"rate_factor": rate_factor, "publish_clock": clock, **(sim or {})}
        self.est_params = {"use_sim_time": clock, **(estimator or {})}
        self.env = dict(env) if env is not None else local_env(self.domain_id)
        self.env["ROS_DOMAIN_ID"] = str(self.domain_id)
        self.log_dir = log_dir
        self.start_estimator = start_estimator
        self.namespace = msgs.normalize_namespace(namespace)
        self.sim: subprocess.Popen | None = None
        self.est: subprocess.Popen | None = None
        self.monitor: Monitor | None = None
        self._logs = []

    def _log(self, name):
        if self.log_dir is None:
            return None
        f = open(os.path.join(str(self.log_dir), f"{name}.log"), "w")
        self._logs.append(f)
        return f

    def start(self) -> "Rig":
        try:
            ns = self.namespace
            self.monitor = Monitor(self.domain_id, namespace=ns)
            if self.start_estimator:
                self.est = start_node("estimator", self.est_params, self.env,
                                      log=self._log("estimator"), namespace=ns)
            self.sim = start_node("wheel_sim", self.sim_params, self.env,
                                  log=self._log("wheel_sim"), namespace=ns)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        for p in (self.sim, self.est):
            stop_process(p)
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None
        for f in self._logs:
            f.close()

    def restart_sim(self, **params) -> None:
        """Stop the simulator and start a new one (its stamps start again: time jumps back)."""
        stop_process(self.sim)
        self.sim_params.update(params)
        self.sim = start_node("wheel_sim", self.sim_params, self.env, log=self._log("wheel_sim2"),
                              namespace=self.namespace)

    def alive(self) -> bool:
        return all(p is None or p.poll() is None for p in (self.sim, self.est))

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
