"""The few fields the rover estimator needs, read straight from serialized (CDR) messages.

At 200 Hz (IMU) and 100 Hz (joint states) building the full Python message costs more than
the estimator itself; a raw subscription and these readers take only what is used.  Plain
little/big-endian XCDR1 as rmw_fastrtps writes it: a 4-byte encapsulation header, then the
fields with alignment relative to the end of that header.  ``test_rover_cdr`` checks them
against ``rclpy.serialization.serialize_message`` of real messages.
"""
from __future__ import annotations

import struct


class CdrError(ValueError):
    """A serialized message too short or malformed for the fields wanted."""


def _endian(buf: bytes) -> str:
    if len(buf) < 4:
        raise CdrError("serialized message shorter than its encapsulation header")
    kind = buf[1]
    if kind == 0x01:
        return "<"
    if kind == 0x00:
        return ">"
    raise CdrError(f"unsupported CDR encapsulation 0x{buf[0]:02x}{buf[1]:02x}")


def _align(pos: int, n: int) -> int:
    """Align a position in the buffer (the data start at byte 4) to n bytes."""
    return 4 + ((pos - 4 + n - 1) // n) * n


def _header(buf: bytes, e: str) -> tuple[float, int]:
    """std_msgs/Header: (stamp [s], position after frame_id)."""
    sec, nsec, n = struct.unpack_from(e + "iII", buf, 4)
    return sec + 1e-9 * nsec, 16 + n


def imu_specific_force(buf: bytes) -> tuple[float, float, float]:
    """sensor_msgs/Imu: (stamp [s], linear_acceleration.x, linear_acceleration.z)."""
    e = _endian(buf)
    try:
        t, pos = _header(buf, e)
        pos = _align(pos, 8) + 8 * (4 + 9 + 3 + 9)      # orientation, cov, angular velocity, cov
        ax, _, az = struct.unpack_from(e + "3d", buf, pos)
    except struct.error as exc:
        raise CdrError(f"sensor_msgs/Imu: {exc}") from None
    return t, ax, az


def _string_seq(buf: bytes, pos: int, e: str):
    pos = _align(pos, 4)
    (count,) = struct.unpack_from(e + "I", buf, pos)
    if count > len(buf):
        raise CdrError(f"sequence of {count} strings in a {len(buf)}-byte message")
    pos += 4
    out = []
    for _ in range(count):
        pos = _align(pos, 4)
        (n,) = struct.unpack_from(e + "I", buf, pos)
        if pos + 4 + n > len(buf):
            raise CdrError("string beyond the end of the message")
        out.append(buf[pos + 4:pos + 4 + n - 1].decode("utf-8", "replace"))
        pos += 4 + n
    return out, pos


def _double_seq(buf: bytes, pos: int, e: str):
    pos = _align(pos, 4)
    (count,) = struct.unpack_from(e + "I", buf, pos)
    pos += 4
    if count:
        pos = _align(pos, 8)
    vals = struct.unpack_from(e + f"{count}d", buf, pos)
    return vals, pos + 8 * count


def joint_state_velocity_effort(buf: bytes):
    """sensor_msgs/JointState: (stamp [s], names, velocities, efforts)."""
    e = _endian(buf)
    try:
        t, pos = _header(buf, e)
        names, pos = _string_seq(buf, pos, e)
        _, pos = _double_seq(buf, pos, e)                 # position
        vel, pos = _double_seq(buf, pos, e)
        eff, pos = _double_seq(buf, pos, e)
    except struct.error as exc:
        raise CdrError(f"sensor_msgs/JointState: {exc}") from None
    return t, names, vel, eff
