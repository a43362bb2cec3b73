"""Message <-> core conversions for the contract topics (CONTRACT.md), testable without DDS.

Measurement topics (one message of each per testbed sample, identical header stamps):

=====================  ==================================  =================================
topic                  type                                fields
=====================  ==================================  =================================
/wheel/wrench          geometry_msgs/WrenchStamped         force.x DP [N], force.z Fz [N],
                                                           torque.y T [N m]
/wheel/sinkage         geometry_msgs/PointStamped          point.z sinkage [m], + down
/wheel/joint_states    sensor_msgs/JointState              name 'wheel': position [rad],
                                                           velocity [rad/s]
/testbed/carriage      geometry_msgs/TwistStamped          linear.x V [m/s]
=====================  ==================================  =================================

Estimator outputs (this package's choice, documented in docs/nodes.md):

* ``/terra/estimate/<name>`` geometry_msgs/Vector3Stamped: ``x`` = estimate, ``y`` = its
  standard deviation (1 sigma), ``z`` = observability (posterior std / prior std); the unit is part of the name
  (``phi_deg``, ``K_m``, ``amplitude_Pa`` ...; ``kphi_prime`` is dimensionless).
* ``/terra/predicted/wrench`` and ``/terra/residual/wrench`` (WrenchStamped, contract signs),
  ``/terra/predicted/sinkage`` and ``/terra/residual/sinkage`` (PointStamped, point.z).
"""
from __future__ import annotations

import math
from collections import OrderedDict

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..core import samples

# Relative names, from the one home of the sample contract (core/samples.py; CONTRACT.md
# "Several wheels"): at the root namespace they resolve to the contract's /wheel/wrench ...;
# under a namespace (-r __ns:=/fl) to /fl/wheel/wrench ...
WRENCH_TOPIC = samples.WRENCH
SINKAGE_TOPIC = samples.SINKAGE
JOINT_TOPIC = samples.JOINTS
CARRIAGE_TOPIC = samples.CARRIAGE
CONFIG_TOPIC = samples.CONFIG
TRUTH_TOPIC = samples.SIM_TRUTH
MEASUREMENT_TOPICS = tuple(samples.MEASUREMENT_TOPICS)
ESTIMATE_PREFIX = "terra/estimate/"
PREDICTED_WRENCH_TOPIC = "terra/predicted/wrench"
PREDICTED_SINKAGE_TOPIC = "terra/predicted/sinkage"
RESIDUAL_WRENCH_TOPIC = "terra/residual/wrench"
RESIDUAL_SINKAGE_TOPIC = "terra/residual/sinkage"
#: global on purpose: one /diagnostics for the whole robot (the status name carries the
#: namespace), one /clock
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
WHEEL_JOINT = samples.WHEEL_JOINT
WHEEL_FRAME = samples.WHEEL_FRAME
TESTBED_FRAME = samples.TESTBED_FRAME

#: /testbed/config and /sim/truth: reliable, transient local (late joiners get the last one)
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

LEVEL_NAMES = {b"\x00": "OK", b"\x01": "WARN", b"\x02": "ERROR", b"\x03": "STALE"}
LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN,
          "ERROR": DiagnosticStatus.ERROR, "STALE": DiagnosticStatus.STALE}


# -- names ------------------------------------------------------------------------------------
def normalize_namespace(namespace: str | None) -> str:
    """'' / None / '/' -> '/', 'fl' / '/fl/' -> '/fl' (ROS namespace form)."""
    ns = "/" + (namespace or "").strip().strip("/")
    return ns


def resolve(name: str, namespace: str | None = "/") -> str:
    """The fully qualified form of a relative topic name under ``namespace``.

    ``resolve("wheel/wrench", "/fl") == "/fl/wheel/wrench"``; at the root namespace the
    contract's names come back unchanged (``/wheel/wrench``).  Absolute names stay as they are.
    """
    if name.startswith("/"):
        return name
    ns = normalize_namespace(namespace)
    return (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name


def relative(name: str, namespace: str | None = "/") -> str:
    """A topic name given by a user (``/wheel/sinkage``, ``wheel/sinkage`` or
    ``/fl/wheel/sinkage`` under /fl) in this package's relative form (``wheel/sinkage``)."""
    name = name.strip()
    ns = normalize_namespace(namespace)
    if ns != "/" and name.startswith(ns + "/"):
        name = name[len(ns) + 1:]
    return name.lstrip("/")


# -- time ---------------------------------------------------------------------------------
def ns_to_stamp(ns: int) -> Time:
    ns = int(ns)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# -- measurements: core -> messages ---------------------------------------------------------
def measurement_msgs(stamp_ns: int, sinkage_m: float, drawbar_pull_N: float, normal_force_N: float,
                     torque_Nm: float, wheel_angle_rad: float, wheel_speed_rad_s: float,
                     carriage_speed_m_s: float):
    """The four contract messages of one sample: (wrench, sinkage, joint_states, carriage)."""
    st = ns_to_stamp(stamp_ns)
    w = WrenchStamped()
    w.header.stamp = st
    w.header.frame_id = WHEEL_FRAME
    w.wrench.force.x = float(drawbar_pull_N)
    w.wrench.force.z = float(normal_force_N)
    w.wrench.torque.y = float(torque_Nm)
    s = PointStamped()
    s.header.stamp = st
    s.header.frame_id = WHEEL_FRAME
    s.point.z = float(sinkage_m)
    j = JointState()
    j.header.stamp = st
    j.header.frame_id = WHEEL_FRAME
    j.name = [WHEEL_JOINT]
    j.position = [float(wheel_angle_rad)]
    j.velocity = [float(wheel_speed_rad_s)]
    c = TwistStamped()
    c.header.stamp = st
    c.header.frame_id = TESTBED_FRAME
    c.twist.linear.x = float(carriage_speed_m_s)
    return w, s, j, c


def block_msgs(block, stamps_ns):
    """Contract messages for every sample of a :class:`~terra_ros.core.testbed.SampleBlock`."""
    cols = (block.sinkage_m.tolist(), block.drawbar_pull_N.tolist(), block.normal_force_N.tolist(),
            block.torque_Nm.tolist(), block.wheel_angle_rad.tolist(),
            block.wheel_speed_rad_s.tolist(), block.carriage_speed_m_s.tolist())
    return [measurement_msgs(ns, *vals) for ns, vals in zip(stamps_ns, zip(*cols))]


# -- measurements: messages -> core ---------------------------------------------------------
class MessageError(ValueError):
    """A contract message that cannot be read (e.g. JointState without the 'wheel' joint)."""


def joint_values(msg: JointState) -> tuple[float, float]:
    """(wheel angle, wheel speed) from a JointState, by the joint name 'wheel'."""
    try:
        k = list(msg.name).index(WHEEL_JOINT)
    except ValueError:
        raise MessageError(f"{JOINT_TOPIC}: no joint named '{WHEEL_JOINT}' "
                           f"(names: {list(msg.name)})") from None
    if k >= len(msg.position) or k >= len(msg.velocity):
        raise MessageError(f"{JOINT_TOPIC}: joint '{WHEEL_JOINT}' lacks position or velocity")
    return float(msg.position[k]), float(msg.velocity[k])


def sample_values(wrench: WrenchStamped, sinkage: PointStamped, joint: JointState,
                  carriage: TwistStamped) -> dict:
    """The core's sample fields (without time) from the four contract messages."""
    angle, speed = joint_values(joint)
    return {"sinkage_m": float(sinkage.point.z),
            "drawbar_pull_N": float(wrench.wrench.force.x),
            "normal_force_N": float(wrench.wrench.force.z),
            "torque_Nm": float(wrench.wrench.torque.y),
            "wheel_angle_rad": angle, "wheel_speed_rad_s": speed,
            "carriage_speed_m_s": float(carriage.twist.linear.x)}


class StampPairer:
    """Groups the four measurement messages of a sample by identical header stamp.

    ``add(slot, stamp_ns, msg)`` returns the complete tuple (in ``MEASUREMENT_TOPICS``
    order) once all four have arrived, else None.  Bounded: at most ``max_pending``
    incomplete stamps are kept; older ones are dropped and counted in ``dropped``
    (with the topics they were missing in ``missing``).  Each topic arrives in order, so
    an incomplete stamp older than ``stale_ns`` behind the newest complete one is dropped too.
    Incomplete stamps older than the first complete one (the subscriptions of a starting
    node match one after the other) are counted apart, in ``startup_dropped``.
    """

    def __init__(self, max_pending: int = 500, stale_ns: int = 500_000_000, n_slots: int = 4):
        self.max_pending = int(max_pending)
        self.stale_ns = int(stale_ns)
        self.n_slots = n_slots
        self.pending: OrderedDict[int, list] = OrderedDict()
        self.dropped = 0
        self.missing = {t: 0 for t in MEASUREMENT_TOPICS[:n_slots]}
        self.last_complete_ns: int | None = None
        self.first_complete_ns: int | None = None
        self.startup_dropped = 0

    def _drop(self, stamp_ns: int) -> None:
        parts = self.pending.pop(stamp_ns)
        if self.first_complete_ns is None or stamp_ns < self.first_complete_ns:
            # before the first complete sample: subscriptions matched one after the other
            self.startup_dropped += 1
            return
        self.dropped += 1
        for topic, m in zip(MEASUREMENT_TOPICS, parts):
            if m is None:
                self.missing[topic] += 1

    def add(self, slot: int, stamp_ns: int, msg):
        parts = self.pending.get(stamp_ns)
        if parts is None:
            parts = self.pending[stamp_ns] = [None] * self.n_slots
            while len(self.pending) > self.max_pending:
                self._drop(next(iter(self.pending)))
        parts[slot] = msg
        if None in parts:
            return None
        pending = self.pending
        del pending[stamp_ns]
        if self.last_complete_ns is not None and stamp_ns < self.last_complete_ns - self.stale_ns:
            # time went backwards (a bag restarting): what is pending belongs to the old run
            for s in [s for s in pending if s > stamp_ns]:
                self._drop(s)
        self.last_complete_ns = stamp_ns
        if self.first_complete_ns is None:
            self.first_complete_ns = stamp_ns
        if pending:
            lim = stamp_ns - self.stale_ns
            for s in [s for s in pending if s < lim]:
                self._drop(s)
        return tuple(parts)


# -- estimator outputs -----------------------------------------------------------------------
def estimate_topic(name: str) -> str:
    return ESTIMATE_PREFIX + name


def value_msg(stamp: Time, value: float, std: float, frame_id: str = WHEEL_FRAME,
              observability: float = 0.0) -> Vector3Stamped:
    """x = estimate, y = 1-sigma std, z = observability (posterior std / prior std)."""
    m = Vector3Stamped()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.vector.x = float(value)
    m.vector.y = float(std)
    m.vector.z = float(observability)
    return m


def channels_wrench(stamp: Time, channels: dict) -> WrenchStamped:
    """WrenchStamped of channel values {drawbar_pull_N, normal_force_N, torque_Nm} (NaN if absent)."""
    m = WrenchStamped()
    m.header.stamp = stamp
    m.header.frame_id = WHEEL_FRAME
    m.wrench.force.x = float(channels.get("drawbar_pull_N", math.nan))
    m.wrench.force.z = float(channels.get("normal_force_N", math.nan))
    m.wrench.torque.y = float(channels.get("torque_Nm", math.nan))
    return m


def channels_sinkage(stamp: Time, channels: dict) -> PointStamped:
    m = PointStamped()
    m.header.stamp = stamp
    m.header.frame_id = WHEEL_FRAME
    m.point.z = float(channels.get("sinkage_m", math.nan))
    return m


def diagnostic_array(stamp: Time, name: str, level: str, message: str, values: dict,
                     hardware_id: str = WHEEL_JOINT) -> DiagnosticArray:
    st = DiagnosticStatus()
    st.level = LEVELS[level]
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray()
    arr.header.stamp = stamp
    arr.status = [st]
    return arr


def level_name(level) -> str:
    """'OK' / 'WARN' / 'ERROR' / 'STALE' of a DiagnosticStatus.level (bytes or int)."""
    if isinstance(level, int):
        level = bytes([level])
    return LEVEL_NAMES.get(level, str(level))
