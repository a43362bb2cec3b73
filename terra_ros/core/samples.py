"""The sample contract (CONTRACT.md) in one place: topics, field mapping, the sample record.

Every producer and consumer in this package (bag I/O, the nodes, the estimator, the
analysis) takes its names from here.

Topic names are kept in the RELATIVE form (``wheel/wrench``): a node resolves them in its
namespace, so ``/fl/wheel/wrench`` is the front-left wheel's wrench (CONTRACT "Several
wheels").  Bags of one wheel use the root form, :func:`root` (``/wheel/wrench``).

Channels (CONTRACT "Channels not measured"): the four measured channels are named as in the
sample record.  A source states a channel it does not measure by NaN in every message, by
leaving the topic out (``wheel/sinkage``), or by listing what it measures in
``/testbed/config`` ``channels:``; a listed channel that arrives NaN is a fault.
"""
from __future__ import annotations

from typing import NamedTuple

# -- topics (relative form) ---------------------------------------------------------------
WRENCH = "wheel/wrench"
SINKAGE = "wheel/sinkage"
JOINTS = "wheel/joint_states"
CARRIAGE = "testbed/carriage"
CONFIG = "testbed/config"
SIM_TRUTH = "sim/truth"
SIM_SAMPLES = "sim/samples"

#: measurement topics and their standard message types, in pairing order
MEASUREMENT_TOPICS: dict[str, str] = {
    WRENCH: "geometry_msgs/msg/WrenchStamped",
    SINKAGE: "geometry_msgs/msg/PointStamped",
    JOINTS: "sensor_msgs/msg/JointState",
    CARRIAGE: "geometry_msgs/msg/TwistStamped",
}
CONFIG_TYPE = "std_msgs/msg/String"
#: a topic a source may leave out (the channel it carries is then not measured)
OPTIONAL_TOPICS = (SINKAGE,)

WHEEL_FRAME = "wheel"
TESTBED_FRAME = "testbed"
WHEEL_JOINT = "wheel"


def root(topic: str) -> str:
    """Root-namespace form of a relative contract name (``wheel/wrench`` -> ``/wheel/wrench``)."""
    return topic if topic.startswith("/") else "/" + topic


# -- channels and the sample record ---------------------------------------------------------
#: measured channels (the order of the simulator's noise draws; do not reorder)
CHANNELS = ("sinkage_m", "drawbar_pull_N", "normal_force_N", "torque_Nm")
#: the force channels (the estimator's measurement vector, in this order)
FORCE_CHANNELS = ("drawbar_pull_N", "normal_force_N", "torque_Nm")
#: kinematic inputs: always required (slip needs both speeds, Eq. 3.17)
KINEMATICS = ("wheel_angle_rad", "wheel_speed_rad_s", "carriage_speed_m_s")
#: every measured field of a sample, in record order
MEASUREMENT_FIELDS = CHANNELS + KINEMATICS

#: where each field lives: topic and message field (CONTRACT.md table)
FIELD_MAP: dict[str, tuple[str, str]] = {
    "drawbar_pull_N": (WRENCH, "wrench.force.x"),
    "normal_force_N": (WRENCH, "wrench.force.z"),
    "torque_Nm": (WRENCH, "wrench.torque.y"),
    "sinkage_m": (SINKAGE, "point.z"),
    "wheel_angle_rad": (JOINTS, "position[name == 'wheel']"),
    "wheel_speed_rad_s": (JOINTS, "velocity[name == 'wheel']"),
    "carriage_speed_m_s": (CARRIAGE, "twist.linear.x"),
}


class Sample(NamedTuple):
    """One sample (CONTRACT.md signs and units); a channel not measured is NaN."""

    t_s: float
    sinkage_m: float
    drawbar_pull_N: float
    normal_force_N: float
    torque_Nm: float
    wheel_angle_rad: float
    wheel_speed_rad_s: float
    carriage_speed_m_s: float


SAMPLE_FIELDS = Sample._fields


def declared_channels(doc) -> tuple[str, ...] | None:
    """The ``channels:`` list of a /testbed/config mapping (None when not given).

    Raises ValueError naming an unknown channel.
    """
    if not isinstance(doc, dict) or doc.get("channels") is None:
        return None
    listed = doc["channels"]
    if isinstance(listed, str) or not isinstance(listed, (list, tuple)):
        raise ValueError("/testbed/config: channels must be a list of channel names")
    out = []
    for ch in listed:
        if ch not in CHANNELS:
            raise ValueError(f"/testbed/config: channels: unknown channel {ch!r} "
                             f"(known: {', '.join(CHANNELS)})")
        out.append(str(ch))
    return tuple(out)
