"""The standard channels' messages in ROS 2's wire format (little-endian CDR), encoded by
mcap_ros2's encoder from the same message definitions the recording's schemas carry.

geometry_msgs/msg/PoseStamped, TwistStamped, nav_msgs/msg/Odometry, sensor_msgs/msg/JointState,
tf2_msgs/msg/TFMessage and std_msgs/msg/String; poses as (x, y, z, qx, qy, qz, qw) [m, unit quaternion], twists
[m/s, rad/s], stamps as (sec, nanosec).

The library's encoder is generic (about 13 us for a JointState against 2 us for the hand-packed
structs this module used to hold, measured side by side); at the recorder's rates that is under
1 % of a core in its writer thread, and one encoder for every ROS 2 message is worth it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from .schemas import ros2_full_name, ros2_msgdef

_ZERO_COVARIANCE = [0.0] * 36


@functools.cache
def _encoder(short_name: str) -> Callable[[dict], bytes]:
    """mcap_ros2's encoder of the message `short_name` ("geometry_msgs/PoseStamped")."""
    full_name = ros2_full_name(short_name)
    return serialize_dynamic(full_name, ros2_msgdef(short_name))[full_name]


def _header(sec: int, nanosec: int, frame_id: str) -> dict:
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def _pose(pose7) -> dict:
    x, y, z, qx, qy, qz, qw = pose7
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def _twist(twist6) -> dict:
    vx, vy, vz, wx, wy, wz = twist6
    return {"linear": {"x": vx, "y": vy, "z": vz}, "angular": {"x": wx, "y": wy, "z": wz}}


def encode_pose_stamped(sec: int, nanosec: int, frame_id: str, pose7) -> bytes:
    """geometry_msgs/msg/PoseStamped; pose7 = (x, y, z, qx, qy, qz, qw)."""
    return _encoder("geometry_msgs/PoseStamped")({"header": _header(sec, nanosec, frame_id), "pose": _pose(pose7)})


def encode_twist_stamped(sec: int, nanosec: int, frame_id: str, vx: float, vy: float, wz: float) -> bytes:
    """geometry_msgs/msg/TwistStamped of a planar body twist [m/s, m/s, rad/s]."""
    message = {"header": _header(sec, nanosec, frame_id), "twist": _twist((vx, vy, 0.0, 0.0, 0.0, wz))}
    return _encoder("geometry_msgs/TwistStamped")(message)


def encode_odometry(sec: int, nanosec: int, frame_id: str, child_frame_id: str, pose7, twist6) -> bytes:
    """nav_msgs/msg/Odometry with zero covariances; twist6 = (vx, vy, vz, wx, wy, wz) body frame."""
    message = {
        "header": _header(sec, nanosec, frame_id),
        "child_frame_id": child_frame_id,
        "pose": {"pose": _pose(pose7), "covariance": _ZERO_COVARIANCE},
        "twist": {"twist": _twist(twist6), "covariance": _ZERO_COVARIANCE},
    }
    return _encoder("nav_msgs/Odometry")(message)


def encode_joint_state(sec: int, nanosec: int, frame_id: str, names, position, velocity, effort=()) -> bytes:
    """sensor_msgs/msg/JointState."""
    message = {
        "header": _header(sec, nanosec, frame_id),
        "name": list(names),
        "position": list(position),
        "velocity": list(velocity),
        "effort": list(effort),
    }
    return _encoder("sensor_msgs/JointState")(message)


def encode_tf(sec: int, nanosec: int, frame_id: str, children: list[tuple[str, tuple]]) -> bytes:
    """tf2_msgs/msg/TFMessage: one TransformStamped from frame_id to each (child, pose7)."""
    transforms = []
    for child, pose7 in children:
        x, y, z, qx, qy, qz, qw = pose7
        transforms.append({
            "header": _header(sec, nanosec, frame_id),
            "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": z}, "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}},
        })
    return _encoder("tf2_msgs/TFMessage")({"transforms": transforms})


def encode_string(text: str) -> bytes:
    """std_msgs/msg/String (the robot description)."""
    return _encoder("std_msgs/String")({"data": text})


@functools.cache
def _decoder(short_name: str) -> Callable[[bytes], object]:
    """mcap_ros2's decoder of the message `short_name` ("geometry_msgs/Twist")."""
    full_name = ros2_full_name(short_name)
    return generate_dynamic(full_name, ros2_msgdef(short_name))[full_name]


def decode_twist(payload: bytes) -> tuple[float, float, float, float, float, float]:
    """geometry_msgs/msg/Twist from CDR as (vx, vy, vz, wx, wy, wz) [m/s, rad/s]; ValueError for
    bytes that are not one."""
    try:
        message = _decoder("geometry_msgs/Twist")(payload)
        linear, angular = message.linear, message.angular
        return (linear.x, linear.y, linear.z, angular.x, angular.y, angular.z)
    except Exception as error:  # the library raises struct and index errors on short input
        raise ValueError(f"not a CDR geometry_msgs/msg/Twist ({len(payload)} bytes): {error}") from None
