"""The raw-message field readers of the rover estimator against rclpy's own serializer."""
from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402

from terra_ros.nodes.cdr_fields import CdrError, imu_specific_force, joint_state_velocity_effort  # noqa: E402


@pytest.mark.parametrize("frame", ["", "b", "base_link", "imu_link_123"])
def test_imu_fields(frame):
    m = Imu()
    m.header.stamp.sec, m.header.stamp.nanosec = 1797572417, 636406504
    m.header.frame_id = frame
    m.orientation.y, m.orientation.w = -0.05, 0.99875
    m.angular_velocity.x = 0.3
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = 1.25, -7.0, 9.72
    m.linear_acceleration_covariance[0] = 4.0
    t, ax, az = imu_specific_force(serialize_message(m))
    assert t == pytest.approx(1797572417.636406504, abs=1e-6)
    assert (ax, az) == (1.25, 9.72)


@pytest.mark.parametrize("names", [["fl", "fr", "rl", "rr"], ["front_left_wheel_joint", "x"], ["a"], []])
def test_joint_state_fields(names):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 5
    m.header.frame_id = "base_link"
    m.name = names
    m.position = [0.1 * i for i in range(len(names))]
    m.velocity = [0.9 + i for i in range(len(names))]
    m.effort = [math.nan if i == 1 else 0.2 * i for i in range(len(names))]
    t, n, vel, eff = joint_state_velocity_effort(serialize_message(m))
    assert t == pytest.approx(12.000000005) and n == names
    assert list(vel) == list(m.velocity)
    assert [x if not math.isnan(x) else "nan" for x in eff] == [x if not math.isnan(x) else "nan" for x in m.effort]


def test_joint_state_without_effort_and_truncated():
    m = JointState()
    m.name = ["fl", "fr"]
    m.velocity = [1.0, 2.0]
    _, n, vel, eff = joint_state_velocity_effort(serialize_message(m))
    assert n == ["fl", "fr"] and list(vel) == [1.0, 2.0] and list(eff) == []
    raw = serialize_message(m)
    with pytest.raises(CdrError):
        joint_state_velocity_effort(raw[:30])
    with pytest.raises(CdrError):
        imu_specific_force(raw[:2])
