"""What a recording holds: its topics, the ROS 2 message definitions of the standard channels
and the JSON schemas of the project channels.

Channels (log time: wall clock of the recording start + RoverState.time, in ns):

- Standard, ROS 2 CDR (schema encoding ros2msg), for Foxglove's 3D, plot and raw panels:
  /tf (tf2_msgs/msg/TFMessage: world -> base_link from the truth, or the odometry when there is
  no truth; world -> base_link_odometry from the wheel odometry), /archimede/pose/truth,
  /archimede/pose/rover_odometry, /archimede/pose/shadow (geometry_msgs/msg/PoseStamped),
  /archimede/odom (nav_msgs/msg/Odometry: wheel odometry pose, forward-kinematics twist),
  /archimede/cmd_vel and /archimede/twist (geometry_msgs/msg/TwistStamped: operator command,
  achieved twist), /archimede/joint_states and /archimede/joint_goals (sensor_msgs/msg/JointState,
  the URDF joint names {fl,fr,rl,rr}_{steer,wheel}_joint), and /robot_description
  (std_msgs/msg/String: the URDF of description.robot, once at the start, for Foxglove's URDF
  layer; its root link is base_link, the child frame of /tf, and its joints are the names above).
- The ICR picture, protobuf with the Foxglove SDK's own schema: /archimede/regions
  (foxglove.SceneUpdate, built by recording.scene: the mode's admissible set, the ICRs, the axle
  lines and the wheel velocity arrows, in base_link, on the ground).
- Project, JSON with a jsonschema each (schema names archimede.*): /archimede/drive (mode,
  policy, phase, e-stop, lease, command and achieved twist, message), /archimede/icr
  (commanded and projected ICR), /archimede/wheels (per-wheel goals against measurements),
  /archimede/odometry_residuals (each wheel's misfit to the rigid-body motion [m/s]),
  /archimede/poses (odometry, rover odometry, truth, shadow; distance), /archimede/link (the
  backend's health and link state).

The project channels together hold every RoverState field (STATE_TOPICS), so the reader
rebuilds the states exactly. Metadata records: "archimede.session" at the start (the caller's
meta plus the geometry, FORMAT), "archimede.end" at stop (ticks written, ticks dropped).
Units: SI, radians; wheel order FL, FR, RL, RR; REP-103 frames.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator

from foxglove.messages import SceneUpdate

from backend.interface import WHEEL_NAMES

#: Recording format tag, stored in the session metadata.
FORMAT = "archimede-recording/1"

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
ODOMETRY_FRAME = "base_link_odometry"
STEER_JOINTS = tuple(f"{w}_steer_joint" for w in WHEEL_NAMES)
WHEEL_JOINTS = tuple(f"{w}_wheel_joint" for w in WHEEL_NAMES)

_SEPARATOR = "=" * 80

_MSGDEFS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\ngeometry_msgs/Twist twist",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance",
    "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist"
    ),
    "sensor_msgs/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "std_msgs/String": "string data",
}


def _dependencies(short_name: str, seen: list[str]) -> list[str]:
    for line in _MSGDEFS[short_name].splitlines():
        field_type = line.split()[0].split("[")[0]
        if "/" in field_type and field_type in _MSGDEFS and field_type not in seen:
            seen.append(field_type)
            _dependencies(field_type, seen)
    return seen


def ros2_msgdef(short_name: str) -> str:
    """The concatenated ros2msg definition of `short_name` ("geometry_msgs/PoseStamped") with its
    dependencies, in the form rosbag2 writes into MCAP schemas."""
    parts = [_MSGDEFS[short_name]]
    for dependency in _dependencies(short_name, []):
        parts.append(f"{_SEPARATOR}\nMSG: {dependency}\n{_MSGDEFS[dependency]}")
    return "\n".join(parts) + "\n"


def ros2_full_name(short_name: str) -> str:
    """The ROS 2 type name of `short_name`: "geometry_msgs/PoseStamped" -> "geometry_msgs/msg/PoseStamped"."""
    package, name = short_name.split("/")
    return f"{package}/msg/{name}"


#: topic -> ROS 2 type (short form) of the standard channels.
STANDARD_CHANNELS: dict[str, str] = {
    "/tf": "tf2_msgs/TFMessage",
    "/archimede/pose/truth": "geometry_msgs/PoseStamped",
    "/archimede/pose/rover_odometry": "geometry_msgs/PoseStamped",
    "/archimede/pose/shadow": "geometry_msgs/PoseStamped",
    "/archimede/odom": "nav_msgs/Odometry",
    "/archimede/cmd_vel": "geometry_msgs/TwistStamped",
    "/archimede/twist": "geometry_msgs/TwistStamped",
    "/archimede/joint_states": "sensor_msgs/JointState",
    "/archimede/joint_goals": "sensor_msgs/JointState",
}


def _number(description: str) -> dict:
    return {"type": ["number", "null"], "description": description}


def _object(properties: dict, description: str, nullable: bool = False) -> dict:
    return {
        "type": ["object", "null"] if nullable else "object",
        "description": description,
        "properties": properties,
        "required": list(properties),
    }


_TWIST = _object(
    {"vx": _number("m/s, forward +"), "vy": _number("m/s, left +"), "wz": _number("rad/s, CCW +")},
    "body twist",
)
_POINT = {"x": _number("m, body frame"), "y": _number("m, body frame")}
_POSE2 = {"x": _number("m"), "y": _number("m"), "yaw": _number("rad")}
_POSE3 = {
    "x": _number("m"), "y": _number("m"), "z": _number("m"),
    "roll": _number("rad"), "pitch": _number("rad"), "yaw": _number("rad"),
}
_WHEEL = _object(
    {
        "name": {"type": "string", "description": "fl, fr, rl, rr"},
        "steer": _number("measured steering angle [rad]"),
        "steer_goal": _number("steering goal [rad]"),
        "steer_error": _number("measured - goal [rad]"),
        "speed": _number("measured wheel rate [rad/s]"),
        "speed_goal": _number("wheel-speed goal [rad/s]"),
        "speed_error": _number("measured - goal [rad/s]"),
        "angle": _number("cumulative wheel angle [rad]"),
        "steer_min": _number("lower steering limit [rad]"),
        "steer_max": _number("upper steering limit [rad]"),
    },
    "one wheel, goal against measurement",
)

#: topic -> (schema name, JSON schema) of the project channels.
PROJECT_CHANNELS: dict[str, tuple[str, dict]] = {
    "/archimede/drive": (
        "archimede.Drive",
        _object(
            {
                "time": _number("control-loop time [s]"),
                "mode": {"type": "string", "description": "drive mode (kinematics.DRIVE_MODES)"},
                "policy": {"type": "string", "description": "ICR projection policy"},
                "phase": {"type": "string", "description": "control phase (backend.state.Phase)"},
                "estop": {"type": "boolean", "description": "e-stop latched"},
                "lease_holder": {"type": ["string", "null"], "description": "client holding the lease"},
                "admissible": {"type": "boolean", "description": "the commanded ICR was admissible"},
                "message": {"type": "string", "description": "what the operator must know"},
                "trace_epoch": {"type": "integer", "description": "increments when traces are cleared"},
                "command": _TWIST,
                "twist": _TWIST,
                "link_delay": _number("one-way delay of the link to the rover [s], null when unknown"),
            },
            "drive mode, phase and command",
        ),
    ),
    "/archimede/icr": (
        "archimede.Icr",
        _object(
            {
                "commanded": _object(_POINT, "ICR of the command [m], null at infinity", nullable=True),
                "projected": _object(_POINT, "ICR after projection [m], null at infinity", nullable=True),
                "projection_distance": _number("|projected - commanded| [m], null unless both are finite"),
            },
            "commanded and projected instantaneous centre of rotation",
        ),
    ),
    "/archimede/wheels": (
        "archimede.Wheels",
        _object({"wheels": {"type": "array", "items": _WHEEL}}, "per-wheel goals against measurements"),
    ),
    "/archimede/odometry_residuals": (
        "archimede.OdometryResiduals",
        _object(
            {
                "residual": {"type": "array", "items": _number("m/s"), "description": "FL, FR, RL, RR misfit [m/s]"},
                "residual_max": _number("largest wheel misfit [m/s]"),
                "twist_estimate": _TWIST,
                "odometry_error": _number("|odometry - truth| in the plane [m], null without truth"),
            },
            "least-squares odometry: each wheel's disagreement with the rigid-body motion",
        ),
    ),
    "/archimede/poses": (
        "archimede.Poses",
        _object(
            {
                "odometry": _object(_POSE2, "wheel odometry (x, y, yaw)"),
                "rover_odometry": _object(_POSE2, "the rover's own odometry", nullable=True),
                "truth": _object(_POSE3, "ground truth, world frame", nullable=True),
                "shadow": _object(_POSE3, "the shadow simulation's truth", nullable=True),
                "predicted": _object(
                    _POSE2, "where the rover will be when a command sent now takes effect (odom frame)", nullable=True
                ),
                "distance_travelled": _number("along the truth path (odometry without truth) [m]"),
            },
            "poses in the world frame",
        ),
    ),
    "/archimede/link": (
        "archimede.Link",
        {
            "type": "object",
            "description": "backend health and link state (backend.interface.BackendStatus)",
            "properties": {
                "name": {"type": "string"},
                "link": {"type": "string", "description": "DISCONNECTED, CONNECTING, CONNECTED, STALE, LOST"},
                "healthy": {"type": "boolean"},
                "armed": {"type": "boolean"},
                "requires_arming": {"type": "boolean"},
                "message": {"type": "string"},
                "telemetry_age": _number("s"),
                "details": {"type": "object"},
            },
        },
    ),
}

#: The project channels a tick needs to be rebuilt as a RoverState.
STATE_TOPICS = tuple(PROJECT_CHANNELS)


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """One channel as any sink declares it (the MCAP writer, the live Foxglove server): topic,
    message encoding ("json" or "cdr"), schema name, schema encoding ("jsonschema" or "ros2msg")
    and the schema's bytes."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


#: The URDF as a std_msgs/msg/String: written once per recording, sent to each live subscriber.
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
ROBOT_DESCRIPTION_TYPE = "std_msgs/String"
#: The ICR picture (recording.scene), a foxglove.SceneUpdate.
REGIONS_TOPIC = "/archimede/regions"


def channel_specs() -> Iterator[ChannelSpec]:
    """Every channel a recording holds: the project channels first (the order of the
    encoders), the standard ones, the robot description and the ICR picture."""
    for topic, (name, schema) in PROJECT_CHANNELS.items():
        yield ChannelSpec(topic, "json", name, "jsonschema", json.dumps(schema).encode())
    for topic, short in (*STANDARD_CHANNELS.items(), (ROBOT_DESCRIPTION_TOPIC, ROBOT_DESCRIPTION_TYPE)):
        yield ChannelSpec(topic, "cdr", ros2_full_name(short), "ros2msg", ros2_msgdef(short).encode())
    scene = SceneUpdate.get_schema()
    yield ChannelSpec(REGIONS_TOPIC, "protobuf", scene.name, scene.encoding, bytes(scene.data))
