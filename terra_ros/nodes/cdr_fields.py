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


# -- the wheel contract's four measurement messages (the estimator node) ---------------------
_U_HEAD = {"<": struct.Struct("<iII"), ">": struct.Struct(">iII")}
_D = {(e, n): struct.Struct(e + f"{n}d") for e in "<>" for n in (1, 3, 6)}


def _stamp_ns(buf: bytes, e: str) -> tuple[int, int]:
    """std_msgs/Header: (stamp [ns] as an integer, position after frame_id)."""
    sec, nsec, n = _U_HEAD[e].unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec, 16 + n


def header_stamp_ns(buf: bytes) -> int:
    """The header stamp [ns] of any stamped message."""
    try:
        return _stamp_ns(buf, _endian(buf))[0]
    except struct.error as exc:
        raise CdrError(f"header: {exc}") from None


def stamped_doubles(buf: bytes, count: int, what: str) -> tuple[int, tuple]:
    """A Header followed by ``count`` doubles (WrenchStamped: 6, PointStamped: 3,
    TwistStamped: 6): (stamp [ns], the doubles)."""
    e = _endian(buf)
    try:
        t, pos = _stamp_ns(buf, e)
        pos = _align(pos, 8)
        if pos + 8 * count > len(buf):
            raise CdrError(f"{what}: {len(buf)}-byte message too short for its fields")
        return t, _D[e, count].unpack_from(buf, pos)
    except struct.error as exc:
        raise CdrError(f"{what}: {exc}") from None


class JointReader:
    """sensor_msgs/JointState -> (stamp [ns], position, velocity) of the joint ``joint``.

    The first message is parsed in full; its layout (everything before the positions, the
    velocity count) is kept, and a later message with the same structural bytes is read at
    the same offsets (the names and counts of a joint-state stream rarely change).  Raises
    CdrError when the joint is not in the message or lacks a position or velocity."""

    def __init__(self, joint: str):
        self.joint = joint
        self._key = None

    def __call__(self, buf: bytes) -> tuple[int, float, float]:
        k = self._key
        if k is not None and len(buf) == k[0] and buf[1] == k[1] and buf[12:k[2]] == k[3] \
                and buf[k[4]:k[4] + 4] == k[5]:
            e = k[6]
            sec, nsec = struct.unpack_from(e + "iI", buf, 4)
            return (sec * 1_000_000_000 + nsec, struct.unpack_from(e + "d", buf, k[7])[0],
                    struct.unpack_from(e + "d", buf, k[8])[0])
        return self._parse(buf)

    def _parse(self, buf: bytes) -> tuple[int, float, float]:
        e = _endian(buf)
        try:
            t, pos = _stamp_ns(buf, e)
            names, pos = _string_seq(buf, pos, e)
            seqs = []
            for _ in range(2):                       # position, velocity
                pos = _align(pos, 4)
                count_at = pos
                (count,) = struct.unpack_from(e + "I", buf, pos)
                pos += 4
                if count:
                    pos = _align(pos, 8)
                if pos + 8 * count > len(buf):
                    raise CdrError("sensor_msgs/JointState: sequence beyond the end of the message")
                seqs.append((count_at, pos, count))
                pos += 8 * count
        except struct.error as exc:
            raise CdrError(f"sensor_msgs/JointState: {exc}") from None
        try:
            j = names.index(self.joint)
        except ValueError:
            raise CdrError(f"no joint named '{self.joint}' (names: {names})") from None
        (_, p_at, n_p), (v_count_at, v_at, n_v) = seqs
        if j >= n_p or j >= n_v:
            raise CdrError(f"joint '{self.joint}' lacks position or velocity")
        po, vo = p_at + 8 * j, v_at + 8 * j
        self._key = (len(buf), buf[1], p_at, bytes(buf[12:p_at]), v_count_at,
                     bytes(buf[v_count_at:v_count_at + 4]), e, po, vo)
        return (t, struct.unpack_from(e + "d", buf, po)[0], struct.unpack_from(e + "d", buf, vo)[0])


def joint_position_velocity(buf: bytes, joint: str) -> tuple[int, float, float]:
    """sensor_msgs/JointState: (stamp [ns], position, velocity) of the joint named ``joint``
    (one message, parsed in full; :class:`JointReader` for a stream)."""
    return JointReader(joint)._parse(buf)
