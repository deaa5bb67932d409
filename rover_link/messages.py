"""ROS message <-> project values, for rosbridge JSON.

Pure functions: dicts in, numpy arrays / floats out. Every parser raises MessageError (a
ValueError) naming the field when a message does not have the expected shape, so a malformed
message is refused whole and never half-applied.

Both ROS generations are accepted: types as pkg/Type or pkg/msg/Type, time as {secs, nsecs}
(ROS 1) or {sec, nanosec} (ROS 2). Wheel order in outputs is the project's FL, FR, RL, RR.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from backend.interface import Pose3D
from kinematics.rotations import from_xyzw, rpy_from_quat


class MessageError(ValueError):
    """A message from the rover does not have the shape its type promises."""


def split_type(type_name: str) -> tuple[str, str]:
    """(package, name) of pkg/Type, pkg/msg/Type or pkg/srv/Type."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], parts[1]
    if len(parts) == 3 and parts[1] in ("msg", "srv"):
        return parts[0], parts[2]
    raise ValueError(f"{type_name!r} is not a ROS type string; expected pkg/Type or pkg/msg/Type")


def same_type(a: str, b: str) -> bool:
    """True when two spellings name the same type (geometry_msgs/Twist == geometry_msgs/msg/Twist)."""
    return split_type(a) == split_type(b)


def time_to_sec(stamp: Any, where: str = "stamp") -> float:
    """A ROS time in either spelling -> seconds (float)."""
    if not isinstance(stamp, Mapping):
        raise MessageError(f"{where} must be an object with secs/nsecs or sec/nanosec, got {stamp!r}")
    if "secs" in stamp or "nsecs" in stamp:
        secs, nsecs = stamp.get("secs", 0), stamp.get("nsecs", 0)
    elif "sec" in stamp or "nanosec" in stamp:
        secs, nsecs = stamp.get("sec", 0), stamp.get("nanosec", 0)
    else:
        raise MessageError(f"{where} has neither secs/nsecs (ROS 1) nor sec/nanosec (ROS 2): {dict(stamp)}")
    if not _is_int(secs) or not _is_int(nsecs):
        raise MessageError(f"{where} fields must be integers, got {dict(stamp)}")
    return float(secs) + float(nsecs) * 1e-9


def sec_to_time(seconds: float, ros_version: int) -> dict[str, int]:
    """Seconds -> a ROS time in the spelling of ros_version (1 or 2)."""
    if not math.isfinite(seconds) or seconds < 0:
        raise ValueError(f"time must be a finite, non-negative number of seconds, got {seconds}")
    secs = int(seconds)
    nsecs = min(int(round((seconds - secs) * 1e9)), 999_999_999)
    if ros_version == 1:
        return {"secs": secs, "nsecs": nsecs}
    if ros_version == 2:
        return {"sec": secs, "nanosec": nsecs}
    raise ValueError(f"ros_version must be 1 or 2, got {ros_version}")


def header(seconds: float, frame_id: str, ros_version: int) -> dict[str, Any]:
    out: dict[str, Any] = {"stamp": sec_to_time(seconds, ros_version), "frame_id": frame_id}
    if ros_version == 1:
        out["seq"] = 0  # rosbridge fills it; ROS 2 headers have no seq at all
    return out


def twist_msg(twist: np.ndarray) -> dict[str, Any]:
    """[vx m/s, vy m/s, wz rad/s] -> geometry_msgs/Twist."""
    vx, vy, wz = (float(v) for v in twist)
    return {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": wz}}


def twist_stamped_msg(twist: np.ndarray, seconds: float, frame_id: str, ros_version: int) -> dict[str, Any]:
    return {"header": header(seconds, frame_id, ros_version), "twist": twist_msg(twist)}


#: robot4ws_msgs/Dynamixel_parameters1, the authors' servo goals (cmd_vel_motors): the wheel
#: speeds in One..Four_Primary and the steering angles in Five..Eight_Primary, each slot in motor
#: order BR, FR, BL, FL; the *_Secondary fields are unused and sent as 0. SERVO_MOTOR_ORDER is
#: the project index (FL, FR, RL, RR) behind each motor slot.
SERVO_MOTOR_ORDER = (3, 1, 2, 0)
SERVO_SPEED_FIELDS = ("One_Primary", "Two_Primary", "Three_Primary", "Four_Primary")
SERVO_STEER_FIELDS = ("Five_Primary", "Six_Primary", "Seven_Primary", "Eight_Primary")
_SERVO_UNUSED_FIELDS = tuple(f.replace("Primary", "Secondary") for f in SERVO_SPEED_FIELDS + SERVO_STEER_FIELDS)


def servo_goals_msg(
    steer: np.ndarray, wheel_speed: np.ndarray, seconds: float, frame_id: str, ros_version: int
) -> dict[str, Any]:
    """Project goals -> robot4ws_msgs/Dynamixel_parameters1.

    steer: (4,) FL, FR, RL, RR [rad], CCW positive, 0 straight ahead; wheel_speed: (4,) [rad/s],
    positive rolls along the steering direction. Both go out in the project's sign convention,
    which is the authors' kinematics-node convention for this message (their right-side drive
    inversion lives in the motor layer, not here): only the order changes, to BR, FR, BL, FL.
    """
    steer = np.asarray(steer, dtype=float).reshape(-1)
    wheel_speed = np.asarray(wheel_speed, dtype=float).reshape(-1)
    if steer.shape != (4,) or wheel_speed.shape != (4,):
        raise ValueError(
            f"steer and wheel_speed must have 4 values (FL, FR, RL, RR), got {steer.shape}, {wheel_speed.shape}"
        )
    msg: dict[str, Any] = {"header": header(seconds, frame_id, ros_version)}
    for ours, speed_field, steer_field in zip(SERVO_MOTOR_ORDER, SERVO_SPEED_FIELDS, SERVO_STEER_FIELDS, strict=False):
        msg[speed_field] = float(wheel_speed[ours])
        msg[steer_field] = float(steer[ours])
    for field in _SERVO_UNUSED_FIELDS:
        msg[field] = 0.0
    return msg


@dataclasses.dataclass(frozen=True)
class ServoGoalsSample:
    """One Dynamixel_parameters1 message in the project's order FL, FR, RL, RR."""

    stamp: float  # header stamp [s] (the sender's clock)
    frame_id: str  # header.frame_id: tells the link's own goals from another publisher's
    steer: np.ndarray  # (4,) [rad]
    wheel_speed: np.ndarray  # (4,) [rad/s]


def parse_servo_goals(msg: Any) -> ServoGoalsSample:
    """robot4ws_msgs/Dynamixel_parameters1 -> ServoGoalsSample (raises MessageError)."""
    frame_id = _field(msg, "header.frame_id")
    if not isinstance(frame_id, str):
        raise MessageError(f"header.frame_id must be a string, got {frame_id!r}")
    steer, speed = np.zeros(4), np.zeros(4)
    for ours, speed_field, steer_field in zip(SERVO_MOTOR_ORDER, SERVO_SPEED_FIELDS, SERVO_STEER_FIELDS, strict=False):
        speed[ours] = _number(_field(msg, speed_field), speed_field)
        steer[ours] = _number(_field(msg, steer_field), steer_field)
    return ServoGoalsSample(stamp_of(msg), frame_id, steer, speed)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"{where} must be a number, got {value!r}")
    return float(value)


def _field(msg: Any, path: str) -> Any:
    node = msg
    for key in path.split("."):
        if not isinstance(node, Mapping) or key not in node:
            raise MessageError(f"missing field {path!r}")
        node = node[key]
    return node


def _finite_vector(msg: Any, path: str, keys: Iterable[str]) -> np.ndarray:
    node = _field(msg, path)
    values = np.array([_number(_field(node, k), f"{path}.{k}") for k in keys])
    if not np.all(np.isfinite(values)):
        raise MessageError(f"{path} has non-finite values {values.tolist()}")
    return values


def stamp_of(msg: Any) -> float:
    return time_to_sec(_field(msg, "header.stamp"), "header.stamp")


def quaternion_to_rpy(q: np.ndarray) -> tuple[float, float, float]:
    """ROS order (x, y, z, w) -> roll, pitch, yaw [rad] (ZYX, kinematics.rotations).

    Raises MessageError for a zero quaternion.
    """
    try:
        return rpy_from_quat(from_xyzw(tuple(float(v) for v in q)))
    except ValueError as error:
        raise MessageError(f"orientation quaternion has zero length: {q.tolist()}") from error


def parse_pose(msg: Any, path: str) -> Pose3D:
    position = _finite_vector(msg, f"{path}.position", "xyz")
    roll, pitch, yaw = quaternion_to_rpy(_finite_vector(msg, f"{path}.orientation", "xyzw"))
    return Pose3D(float(position[0]), float(position[1]), float(position[2]), roll, pitch, yaw)


@dataclasses.dataclass(frozen=True)
class OdometrySample:
    stamp: float  # rover clock [s]
    pose: Pose3D  # in the rover's odometry frame
    twist: np.ndarray  # body [vx, vy, vz, wx, wy, wz] [m/s, rad/s]


def parse_odometry(msg: Any) -> OdometrySample:
    """nav_msgs/Odometry -> stamp, pose, body twist."""
    linear = _finite_vector(msg, "twist.twist.linear", "xyz")
    angular = _finite_vector(msg, "twist.twist.angular", "xyz")
    return OdometrySample(stamp_of(msg), parse_pose(msg, "pose.pose"), np.concatenate([linear, angular]))


def parse_pose_stamped(msg: Any) -> tuple[float, Pose3D]:
    """geometry_msgs/PoseStamped -> (stamp [s], pose)."""
    return stamp_of(msg), parse_pose(msg, "pose")


@dataclasses.dataclass(frozen=True)
class JointSample:
    """One joint_states message in the project's convention, order FL, FR, RL, RR."""

    stamp: float  # rover clock [s]
    steer: np.ndarray  # (4,) [rad]
    wheel_angle: np.ndarray  # (4,) cumulative [rad]
    wheel_rate: np.ndarray | None  # (4,) [rad/s]; None when the rover sends no velocities


class JointMap:
    """Converts sensor_msgs/JointState between the rover's names/signs and the project's order.

    wheels: four objects with steer_joint, drive_joint, steer_sign, steer_offset_rad,
    drive_sign (config.WheelJoints), in order FL, FR, RL, RR.
    """

    def __init__(self, wheels: Iterable[Any]) -> None:
        wheels = tuple(wheels)
        if len(wheels) != 4:
            raise ValueError(f"JointMap needs 4 wheels (FL, FR, RL, RR), got {len(wheels)}")
        self.steer_names = tuple(w.steer_joint for w in wheels)
        self.drive_names = tuple(w.drive_joint for w in wheels)
        self.steer_sign = np.array([w.steer_sign for w in wheels], dtype=float)
        self.steer_offset = np.array([w.steer_offset_rad for w in wheels], dtype=float)
        self.drive_sign = np.array([w.drive_sign for w in wheels], dtype=float)
        self._cached_names: tuple[str, ...] | None = None
        self._cached_index: tuple[np.ndarray, np.ndarray] = (np.zeros(4, int), np.zeros(4, int))

    def _indices(self, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        # Rovers send the same name list every time; look it up once.
        if names != self._cached_names:
            position = {name: i for i, name in enumerate(names)}
            if len(position) != len(names):
                raise MessageError(f"joint names repeat: {list(names)}")
            missing = [n for n in self.steer_names + self.drive_names if n not in position]
            if missing:
                raise MessageError(f"joints {missing} missing from joint_states (it has {list(names)})")
            self._cached_index = (
                np.array([position[n] for n in self.steer_names]),
                np.array([position[n] for n in self.drive_names]),
            )
            self._cached_names = names
        return self._cached_index

    def parse(self, msg: Any) -> JointSample:
        """sensor_msgs/JointState (the rover's names, any order) -> JointSample."""
        stamp = stamp_of(msg)
        names = _field(msg, "name")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise MessageError(f"name must be a list of strings, got {names!r}")
        steer_idx, drive_idx = self._indices(tuple(names))
        position = self._array(msg, "position", len(names))
        velocity = self._array(msg, "velocity", len(names)) if msg.get("velocity") else None
        steer = self.steer_sign * position[steer_idx] + self.steer_offset
        wheel_angle = self.drive_sign * position[drive_idx]
        wheel_rate = None if velocity is None else self.drive_sign * velocity[drive_idx]
        return JointSample(stamp, steer, wheel_angle, wheel_rate)

    @staticmethod
    def _array(msg: Mapping, key: str, count: int) -> np.ndarray:
        values = msg.get(key)
        if not isinstance(values, list):
            raise MessageError(f"{key} must be a list of numbers, got {values!r}")
        if len(values) != count:
            raise MessageError(f"{key} has {len(values)} values for {count} joint names")
        array = np.array([_number(v, key) for v in values])
        if not np.all(np.isfinite(array)):
            raise MessageError(f"{key} has non-finite values {array.tolist()}")
        return array

    def steer_to_rover(self, steer: np.ndarray) -> np.ndarray:
        """Project steering angles (4,) [rad] -> the rover's joint positions."""
        return self.steer_sign * (np.asarray(steer, dtype=float) - self.steer_offset)

    def drive_to_rover(self, wheel_speed: np.ndarray) -> np.ndarray:
        """Project wheel speeds (4,) [rad/s] -> the rover's joint velocities."""
        return self.drive_sign * np.asarray(wheel_speed, dtype=float)
