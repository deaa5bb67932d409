"""Message definitions the rosbridge emulator knows, and rosbridge's JSON -> message filling.

Kept apart from rover_link.messages on purpose: the emulator plays the rover and must not share
the client's assumptions. Behaviour follows rosbridge's message conversion: fields missing from
the JSON keep their defaults, unknown fields and wrongly typed values are errors, and type
strings follow the ROS generation (ROS 1: pkg/Type only; ROS 2: pkg/Type or pkg/msg/Type).
"""

from __future__ import annotations

from typing import Any

#: Primitive field kinds -> accepted JSON (Python) types.
_FLOAT = "float64"
_INT = "int32"
_UINT = "uint32"
_BOOL = "bool"
_STRING = "string"
_TIME = "time"

_MESSAGES: dict[str, dict[str, str]] = {
    "geometry_msgs/Vector3": {"x": _FLOAT, "y": _FLOAT, "z": _FLOAT},
    "geometry_msgs/Point": {"x": _FLOAT, "y": _FLOAT, "z": _FLOAT},
    "geometry_msgs/Quaternion": {"x": _FLOAT, "y": _FLOAT, "z": _FLOAT, "w": _FLOAT},
    "geometry_msgs/Pose": {"position": "geometry_msgs/Point", "orientation": "geometry_msgs/Quaternion"},
    "geometry_msgs/PoseWithCovariance": {"pose": "geometry_msgs/Pose", "covariance": "float64[36]"},
    "geometry_msgs/PoseStamped": {"header": "std_msgs/Header", "pose": "geometry_msgs/Pose"},
    "geometry_msgs/Twist": {"linear": "geometry_msgs/Vector3", "angular": "geometry_msgs/Vector3"},
    "geometry_msgs/TwistWithCovariance": {"twist": "geometry_msgs/Twist", "covariance": "float64[36]"},
    "geometry_msgs/TwistStamped": {"header": "std_msgs/Header", "twist": "geometry_msgs/Twist"},
    "nav_msgs/Odometry": {
        "header": "std_msgs/Header",
        "child_frame_id": _STRING,
        "pose": "geometry_msgs/PoseWithCovariance",
        "twist": "geometry_msgs/TwistWithCovariance",
    },
    "sensor_msgs/JointState": {
        "header": "std_msgs/Header",
        "name": "string[]",
        "position": "float64[]",
        "velocity": "float64[]",
        "effort": "float64[]",
    },
    # The authors' servo goals (cmd_vel_motors): One..Four_Primary wheel speeds [rad/s], Five..Eight
    # steering angles [rad], each in motor order BR, FR, BL, FL; the *_Secondary fields unused (0).
    "robot4ws_msgs/Dynamixel_parameters1": {
        "header": "std_msgs/Header",
        **{
            f"{number}_{part}": _FLOAT
            for number in ("One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight")
            for part in ("Primary", "Secondary")
        },
    },
    "std_msgs/Bool": {"data": _BOOL},
    "std_msgs/Float64": {"data": _FLOAT},
    "std_msgs/String": {"data": _STRING},
}

_HEADER = {
    1: {"seq": _UINT, "stamp": _TIME, "frame_id": _STRING},
    2: {"stamp": _TIME, "frame_id": _STRING},
}
_TIME_FIELDS = {1: ("secs", "nsecs"), 2: ("sec", "nanosec")}

#: service type -> (request fields, response fields)
SERVICES: dict[str, tuple[dict[str, str], dict[str, str]]] = {
    "robot4ws_msgs/kinematic_mode": ({"requested_kinematic_mode": _STRING}, {"flag": _BOOL}),
}


class SchemaError(ValueError):
    """What rosbridge would report for a bad type string or message."""


def resolve(name: Any) -> str:
    """A topic or service name as the bridge keys it: relative names resolve in the root
    namespace, as for a rosbridge node at /."""
    if not isinstance(name, str) or not name:
        raise SchemaError(f"expected a topic or service name, got {name!r}")
    return name if name.startswith("/") else "/" + name


def canonical_type(type_name: Any, ros_version: int, kind: str = "msg") -> str:
    """pkg/Type as the emulator stores it; raises SchemaError like rosbridge for bad strings."""
    if not isinstance(type_name, str):
        raise SchemaError(f"type must be a string, got {type_name!r}")
    parts = type_name.split("/")
    if len(parts) == 2 and all(parts):
        canonical = type_name
    elif ros_version == 2 and len(parts) == 3 and parts[1] == kind and parts[0] and parts[2]:
        canonical = f"{parts[0]}/{parts[2]}"
    else:
        raise SchemaError(f"{type_name} is not a valid type string")
    known = SERVICES if kind == "srv" else _MESSAGES
    if canonical not in known:
        package, name = canonical.split("/")
        raise SchemaError(f"Unable to import {kind} class {name} from package {package}")
    return canonical


def _fields(type_name: str, ros_version: int) -> dict[str, str]:
    if type_name == "std_msgs/Header":
        return _HEADER[ros_version]
    return _MESSAGES[type_name]


def default_value(kind: str, ros_version: int) -> Any:
    if kind == _FLOAT:
        return 0.0
    if kind in (_INT, _UINT):
        return 0
    if kind == _BOOL:
        return False
    if kind == _STRING:
        return ""
    if kind == _TIME:
        secs, nsecs = _TIME_FIELDS[ros_version]
        return {secs: 0, nsecs: 0}
    if kind.endswith("[]"):
        return []
    if kind.endswith("]"):
        size = int(kind[kind.index("[") + 1 : -1])
        return [default_value(kind[: kind.index("[")], ros_version)] * size
    return {name: default_value(sub, ros_version) for name, sub in _fields(kind, ros_version).items()}


def _fill(kind: str, value: Any, ros_version: int, owner: str, field: str) -> Any:
    def mismatch() -> SchemaError:
        return SchemaError(f"{owner} message requires a {kind} for field {field}, but got a {type(value)}")

    if kind == _FLOAT:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise mismatch()
        return float(value)
    if kind in (_INT, _UINT):
        if isinstance(value, bool) or not isinstance(value, int) or (kind == _UINT and value < 0):
            raise mismatch()
        return value
    if kind == _BOOL:
        if not isinstance(value, bool):
            raise mismatch()
        return value
    if kind == _STRING:
        if not isinstance(value, str):
            raise mismatch()
        return value
    if kind == _TIME:
        if not isinstance(value, dict):
            raise mismatch()
        secs, nsecs = _TIME_FIELDS[ros_version]
        for key in value:
            if key not in (secs, nsecs):
                raise SchemaError(f"Message type time does not have a field {key}")
        return {k: _fill(_INT, value.get(k, 0), ros_version, "time", k) for k in (secs, nsecs)}
    if kind.endswith("]"):
        element = kind[: kind.index("[")]
        if not isinstance(value, list):
            raise mismatch()
        if not kind.endswith("[]") and len(value) != int(kind[kind.index("[") + 1 : -1]):
            raise SchemaError(f"{owner} field {field} needs {kind}, got {len(value)} values")
        return [_fill(element, v, ros_version, owner, field) for v in value]
    if not isinstance(value, dict):
        raise mismatch()
    return populate(kind, value, ros_version)


def populate(type_name: str, value: Any, ros_version: int) -> dict[str, Any]:
    """JSON object -> complete message of type_name (canonical); raises SchemaError."""
    fields = _fields(type_name, ros_version)
    if not isinstance(value, dict):
        raise SchemaError(f"{type_name} message must be a JSON object, got {type(value)}")
    for key in value:
        if key not in fields:
            raise SchemaError(f"Message type {type_name} does not have a field {key}")
    return {
        name: (
            _fill(kind, value[name], ros_version, type_name, name)
            if name in value
            else default_value(kind, ros_version)
        )
        for name, kind in fields.items()
    }


def populate_fields(fields: dict[str, str], value: Any, ros_version: int, owner: str) -> dict[str, Any]:
    """Like populate, for a service request/response given by its field table."""
    if not isinstance(value, dict):
        raise SchemaError(f"{owner} arguments must be a JSON object, got {type(value)}")
    for key in value:
        if key not in fields:
            raise SchemaError(f"{owner} does not have a field {key}")
    return {
        name: _fill(kind, value[name], ros_version, owner, name) if name in value else default_value(kind, ros_version)
        for name, kind in fields.items()
    }
