"""The standard channels' messages in ROS 2's wire format, little-endian CDR (XCDR1), written by
hand for the few fixed layouts the recorder needs.

geometry_msgs/msg/PoseStamped, TwistStamped, nav_msgs/msg/Odometry, sensor_msgs/msg/JointState and
tf2_msgs/msg/TFMessage; poses as (x, y, z, qx, qy, qz, qw) [m, unit quaternion], twists
[m/s, rad/s], stamps as (sec, nanosec).
"""

from __future__ import annotations

import functools
import struct

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = {n: struct.Struct(f"<{n}d") for n in (6, 7, 42, 43)}  # twist, pose, with covariance
#: Little-endian plain CDR (XCDR1) encapsulation header.
_CDR_HEADER = b"\x00\x01\x00\x00"
_ZERO_COVARIANCE = (0.0,) * 36


class CdrWriter:
    """Builds one little-endian CDR message (the ROS 2 wire format) field by field.

    Alignment is relative to the end of the 4-byte encapsulation header, as CDR requires: each
    primitive starts at a multiple of its size. The message layouts are fixed, so packing runs
    of fields with precompiled structs costs a fraction of a generic schema-driven encoder,
    which matters in a thread that shares the interpreter with the control loop.
    """

    __slots__ = ("buffer",)

    def __init__(self) -> None:
        self.buffer = bytearray(_CDR_HEADER)

    def _align(self, size: int) -> None:
        pad = (-(len(self.buffer) - 4)) % size
        if pad:
            self.buffer += b"\x00" * pad

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buffer += _U32.pack(value)

    def stamp(self, sec: int, nanosec: int) -> None:
        self._align(4)
        self.buffer += _STAMP.pack(sec, nanosec)

    def string(self, text: str) -> None:
        data = text.encode()
        self.uint32(len(data) + 1)
        self.buffer += data + b"\x00"

    def strings(self, texts) -> None:
        self.uint32(len(texts))
        for text in texts:
            self.string(text)

    def float64s(self, values) -> None:
        """A fixed run of float64 fields (struct members or a fixed-size array)."""
        self._align(8)
        packer = _F64.get(len(values))
        self.buffer += packer.pack(*values) if packer is not None else struct.pack(f"<{len(values)}d", *values)

    def float64_sequence(self, values) -> None:
        self.uint32(len(values))
        if values:
            self.float64s(values)

    def header(self, sec: int, nanosec: int, frame_id: str) -> None:
        self.stamp(sec, nanosec)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buffer)


def encode_pose_stamped(sec: int, nanosec: int, frame_id: str, pose7) -> bytes:
    """geometry_msgs/msg/PoseStamped; pose7 = (x, y, z, qx, qy, qz, qw)."""
    w = CdrWriter()
    w.header(sec, nanosec, frame_id)
    w.float64s(pose7)
    return w.bytes()


def encode_twist_stamped(sec: int, nanosec: int, frame_id: str, vx: float, vy: float, wz: float) -> bytes:
    """geometry_msgs/msg/TwistStamped of a planar body twist [m/s, m/s, rad/s]."""
    w = CdrWriter()
    w.header(sec, nanosec, frame_id)
    w.float64s((vx, vy, 0.0, 0.0, 0.0, wz))
    return w.bytes()


def encode_odometry(sec: int, nanosec: int, frame_id: str, child_frame_id: str, pose7, twist6) -> bytes:
    """nav_msgs/msg/Odometry with zero covariances; twist6 = (vx, vy, vz, wx, wy, wz) body frame."""
    w = CdrWriter()
    w.header(sec, nanosec, frame_id)
    w.string(child_frame_id)
    w.float64s(tuple(pose7) + _ZERO_COVARIANCE)
    w.float64s(tuple(twist6) + _ZERO_COVARIANCE)
    return w.bytes()


@functools.lru_cache(maxsize=16)
def _joint_state_prefix(frame_id: str, names: tuple[str, ...]) -> bytes:
    # The frame id and joint names follow the fixed 8-byte stamp, so their bytes (padding
    # included) are the same in every message of a channel: build them once.
    w = CdrWriter()
    w.header(0, 0, frame_id)
    w.strings(names)
    return bytes(w.buffer[len(_CDR_HEADER) + _STAMP.size :])


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names, position, velocity, effort=()) -> bytes:
    """sensor_msgs/msg/JointState."""
    w = CdrWriter()
    w.stamp(sec, nanosec)
    w.buffer += _joint_state_prefix(frame_id, tuple(names))
    w.float64_sequence(position)
    w.float64_sequence(velocity)
    w.float64_sequence(effort)
    return w.bytes()


def encode_tf(sec: int, nanosec: int, frame_id: str, children: list[tuple[str, tuple]]) -> bytes:
    """tf2_msgs/msg/TFMessage: one TransformStamped from frame_id to each (child, pose7)."""
    w = CdrWriter()
    w.uint32(len(children))
    for child, pose7 in children:
        w.header(sec, nanosec, frame_id)
        w.string(child)
        w.float64s(pose7)
    return w.bytes()
