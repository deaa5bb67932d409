"""Configuration of the rover link: every name, type, rate and convention of the real rover.

Defaults describe the Archimede as its authors' ROS packages run it (ROVER_MODEL.md §9): body
command `/Archimede/cmd_vel` (geometry_msgs/Twist), drive-mode service `kinematic_mode`
(robot4ws_msgs/kinematic_mode), servo goals `cmd_vel_motors` (robot4ws_msgs/Dynamixel_parameters1),
odometry `/Archimede/odom`, joints `/Archimede/joint_states`. `command.path` chooses what the link
sends: the body twist ("twist", the default), the app's own servo goals ("servos"), or per-joint
goals ("joints").

The authors order wheels FL, FR, BL, BR and invert the right-side drive joints; the project
orders FL, FR, RL, RR with every drive joint positive along its steering direction. The
`joints` table maps one to the other for joint_states and the per-joint goal topics, and this is
the only place the conversion is described:
    steer_ours [rad]       = steer_sign * steer_rover + steer_offset_rad
    wheel_angle_ours [rad] = drive_sign * drive_rover   (rates likewise)
The servo goal message is in the kinematics node's convention, which is the project's (signs as
ours, the right-side inversion lives below it in the motor layer); only its order differs, BR,
FR, BL, FL (rover_link.messages.servo_goals_msg).

Load a file with `load_config(path)` (TOML via tomllib, or JSON); unknown keys are refused.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
import urllib.parse
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

#: pkg/Type (ROS 1 and ROS 2) or pkg/msg/Type, pkg/srv/Type (ROS 2 only).
_TYPE_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/((msg|srv)/)?[A-Za-z][A-Za-z0-9_]*$")
#: A ROS graph name: slash-separated tokens, optionally absolute.
_NAME_PATTERN = re.compile(r"^/?[A-Za-z~][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")

#: An example file with every field at its default, next to this module.
EXAMPLE_CONFIG_PATH = Path(__file__).parent / "archimede.example.toml"


def _check_type(value: str, what: str) -> str:
    if not _TYPE_PATTERN.match(value):
        raise ValueError(
            f"{what} {value!r} is not a ROS type; spell it pkg/Type (ROS 1 and 2) or pkg/msg/Type (ROS 2)"
        )
    return value


def _check_name(value: str, what: str) -> str:
    if not _NAME_PATTERN.match(value):
        raise ValueError(f"{what} {value!r} is not a ROS graph name like /Archimede/cmd_vel")
    return value


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CommandConfig(_Model):
    """How the link commands the rover (`path`), and the body twist of the "twist" path.

    path "twist": WheelCommand.twist on `topic` to the rover's onboard kinematics node, which
    steers the wheels itself (SteeringCommand.BODY_TWIST); the drive mode goes to the
    kinematic_mode service. "servos": the app's own joint goals on the servo goal topic
    (`[servo_goals]`, robot4ws_msgs/Dynamixel_parameters1), no twist and no mode service; the
    onboard kinematics node must not run (SteeringCommand.JOINT_GOALS). "joints": the same
    goals as eight std_msgs/Float64 per-joint topics (`[joint_commands]`, e.g. ros_control).
    """

    path: Literal["twist", "servos", "joints"] = Field(
        "twist",
        description="twist: body twist to the onboard kinematics node; servos: the app's joint goals on "
        "cmd_vel_motors (stop the onboard node); joints: the app's joint goals on per-joint topics",
    )
    topic: str = Field("/Archimede/cmd_vel", description="body twist topic")
    type: str = Field("geometry_msgs/Twist", description="message type when not stamped")
    stamped: bool = Field(
        False,
        description="send geometry_msgs/TwistStamped with the wall-clock time, so a rover with a "
        "synchronised clock can drop late commands",
    )
    stamped_type: str = Field("geometry_msgs/TwistStamped", description="message type when stamped")
    frame_id: str = Field("base_link", description="header.frame_id of stamped commands")
    rate_hz: float = Field(20.0, gt=1.0, le=100.0, description="publish rate while armed, on every path [Hz]")

    @field_validator("type", "stamped_type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "command type")

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        return _check_name(value, "command topic")

    @property
    def effective_type(self) -> str:
        return self.stamped_type if self.stamped else self.type


class ModeServiceConfig(_Model):
    """The drive-mode service. Mode names default to kinematics.DRIVE_MODES[name].ros_name."""

    enabled: bool = Field(True, description="call the service when the commanded mode changes")
    name: str = Field("kinematic_mode", description="service name")
    type: str = Field("robot4ws_msgs/kinematic_mode", description="service type")
    request_field: str = Field("requested_kinematic_mode", description="string field of the request")
    response_field: str = Field("flag", description="bool field of the response: True = accepted")
    names: dict[str, str] = Field(
        default_factory=dict,
        description="overrides: project mode name (DRIVE_MODES key) -> the rover's mode name",
    )
    timeout_s: float = Field(2.0, gt=0.0, le=30.0, description="service call timeout [s]")
    retry_s: float = Field(1.0, gt=0.0, le=30.0, description="wait before retrying a refused mode [s]")
    stopped_wheel_rate: float = Field(
        0.05,
        gt=0.0,
        le=1.0,
        description="a mode switch sends zero twists until every measured drive-wheel rate is below this, "
        "then calls the service: never while the rover moves [rad/s]",
    )

    @field_validator("type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "service type")

    @field_validator("name")
    @classmethod
    def _service(cls, value: str) -> str:
        return _check_name(value, "service name")


class SubscriptionConfig(_Model):
    """A topic the link subscribes to. topic None disables it."""

    topic: str | None
    type: str
    throttle_rate_ms: int = Field(
        0, ge=0, le=10_000, description="rosbridge throttle_rate: minimum interval between messages [ms]"
    )
    queue_length: int = Field(1, ge=0, le=100, description="rosbridge queue_length: newest messages kept")

    @field_validator("type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "subscription type")

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str | None) -> str | None:
        return None if value is None else _check_name(value, "subscription topic")


def _joint_states_default() -> SubscriptionConfig:
    return SubscriptionConfig(topic="/Archimede/joint_states", type="sensor_msgs/JointState", throttle_rate_ms=20)


def _odom_default() -> SubscriptionConfig:
    return SubscriptionConfig(topic="/Archimede/odom", type="nav_msgs/Odometry", throttle_rate_ms=50)


def _mocap_default() -> SubscriptionConfig:
    return SubscriptionConfig(topic=None, type="geometry_msgs/PoseStamped", throttle_rate_ms=10)


class EstopConfig(_Model):
    """An optional e-stop topic (std_msgs/Bool: True = stopped) and the zero-twist burst."""

    topic: str | None = Field(None, description="e-stop topic, or None")
    type: str = Field("std_msgs/Bool", description="e-stop message type (a 'data' bool field)")
    burst: int = Field(5, ge=1, le=50, description="zero twists (and e-stop messages) sent at once")

    @field_validator("type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "e-stop type")

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str | None) -> str | None:
        return None if value is None else _check_name(value, "e-stop topic")


class WheelJoints(_Model):
    """One wheel's joints on the rover and how they convert to the project's convention."""

    steer_joint: str
    drive_joint: str
    steer_sign: Literal[1, -1] = 1
    steer_offset_rad: float = Field(0.0, ge=-math.pi, le=math.pi)
    drive_sign: Literal[1, -1] = 1
    steer_command_topic: str | None = Field(None, description="per-joint steering goal topic [rad], or None")
    drive_command_topic: str | None = Field(None, description="per-joint wheel speed goal topic [rad/s], or None")

    @field_validator("steer_command_topic", "drive_command_topic")
    @classmethod
    def _topic(cls, value: str | None) -> str | None:
        return None if value is None else _check_name(value, "joint command topic")

    def steer_to_ours(self, steer_rover: Any) -> Any:
        return self.steer_sign * steer_rover + self.steer_offset_rad

    def steer_to_rover(self, steer_ours: Any) -> Any:
        return self.steer_sign * (steer_ours - self.steer_offset_rad)


def _authors_wheel(theirs: str, right_side: bool) -> WheelJoints:
    # Their Gazebo model turns the right-side drive joints the other way (ROVER_MODEL §2).
    return WheelJoints(
        steer_joint=f"Archimede_{theirs}_steer_joint",
        drive_joint=f"Archimede_{theirs}_drive_joint",
        drive_sign=-1 if right_side else 1,
    )


class JointsConfig(_Model):
    """Joint mapping in the project's wheel order; the rover's names say which wheel is which."""

    fl: WheelJoints = Field(default_factory=lambda: _authors_wheel("fl", right_side=False))
    fr: WheelJoints = Field(default_factory=lambda: _authors_wheel("fr", right_side=True))
    rl: WheelJoints = Field(default_factory=lambda: _authors_wheel("bl", right_side=False))
    rr: WheelJoints = Field(default_factory=lambda: _authors_wheel("br", right_side=True))

    @property
    def wheels(self) -> tuple[WheelJoints, WheelJoints, WheelJoints, WheelJoints]:
        """In the project's order FL, FR, RL, RR."""
        return (self.fl, self.fr, self.rl, self.rr)

    @model_validator(mode="after")
    def _unique(self) -> JointsConfig:
        names = [n for w in self.wheels for n in (w.steer_joint, w.drive_joint)]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be unique across the four wheels, got {names}")
        return self


class ServoGoalsConfig(_Model):
    """The servo goal topic of command.path = "servos": the authors' cmd_vel_motors, which their
    kinematics node otherwise publishes at 10 Hz (it must be stopped for this path)."""

    topic: str = Field("cmd_vel_motors", description="servo goal topic (relative names resolve in rosbridge's /)")
    type: str = Field("robot4ws_msgs/Dynamixel_parameters1", description="servo goal message type")
    frame_id: str = Field(
        "archimede_teleop",
        min_length=1,
        description="header.frame_id of the link's goals; goals with another frame_id come from another "
        "publisher (the onboard kinematics node)",
    )
    watch_other_publishers: bool = Field(
        True,
        description="subscribe to the servo topic and refuse to drive while another node publishes on it",
    )
    other_publisher_hold_s: float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description="after another publisher's last goals, motion stays refused this long [s]",
    )

    @field_validator("type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "servo goal type")

    @field_validator("topic")
    @classmethod
    def _topic(cls, value: str) -> str:
        return _check_name(value, "servo goal topic")


class JointCommandConfig(_Model):
    """Per-joint goals of command.path = "joints" (e.g. ros_control position/velocity controllers),
    on the joints' steer_command_topic / drive_command_topic, in the rover's joint convention."""

    steer_type: str = Field("std_msgs/Float64", description="steering goal type (a 'data' float) [rad]")
    drive_type: str = Field("std_msgs/Float64", description="wheel speed goal type (a 'data' float) [rad/s]")

    @model_validator(mode="before")
    @classmethod
    def _moved(cls, data: Any) -> Any:
        if isinstance(data, dict) and "enabled" in data:
            raise ValueError(
                'joint_commands.enabled is gone: set command.path = "joints" to send per-joint goals '
                "(they now replace the twist instead of going out beside it)"
            )
        return data

    @field_validator("steer_type", "drive_type")
    @classmethod
    def _type(cls, value: str) -> str:
        return _check_type(value, "joint command type")


class SafetyConfig(_Model):
    """Watchdog thresholds. Defaults follow the issue: stale at 0.5 s, lost at 1 s."""

    stale_age_s: float = Field(0.5, gt=0.0, le=5.0, description="telemetry older than this: send zeros [s]")
    lost_age_s: float = Field(1.0, gt=0.0, le=10.0, description="telemetry older than this: reset, reconnect [s]")
    command_max_age_s: float = Field(
        0.3, gt=0.0, le=5.0, description="an app command older than this is refused (zeros sent) [s]"
    )
    ping_interval_s: float = Field(
        0.1,
        ge=0.0,
        le=5.0,
        description="WebSocket ping period for round-trip and delivery checks [s]; 0 disables them "
        "(only for a server that does not answer pings: freezes are then found by telemetry age alone)",
    )
    max_rtt_s: float = Field(0.2, gt=0.0, le=5.0, description="round trip above this: send zeros [s]")
    max_unconfirmed_commands: int = Field(
        2,
        ge=1,
        le=20,
        description="commands in flight whose delivery no pong has confirmed yet; a tick that would exceed "
        "this is skipped, so a slow rover never builds a backlog of motion (needs pings)",
    )
    motion_confirm_timeout_s: float = Field(
        0.4,
        gt=0.0,
        le=5.0,
        description="a motion command whose delivery no pong has confirmed after this long means a "
        "frozen link: reset it so the kernel drops the command [s]",
    )

    @model_validator(mode="after")
    def _order(self) -> SafetyConfig:
        if self.lost_age_s <= self.stale_age_s:
            raise ValueError(
                f"lost_age_s ({self.lost_age_s} s) must exceed stale_age_s ({self.stale_age_s} s); "
                "the link sends zeros first and resets later"
            )
        return self


class ConnectionConfig(_Model):
    """Socket and reconnect behaviour."""

    connect_timeout_s: float = Field(2.0, gt=0.0, le=30.0, description="TCP + WebSocket handshake timeout [s]")
    backoff_min_s: float = Field(0.2, gt=0.0, le=10.0, description="first reconnect delay [s]")
    backoff_max_s: float = Field(3.0, gt=0.0, le=60.0, description="reconnect delay cap [s]")
    send_buffer_bytes: int = Field(
        8192, ge=1024, le=1 << 22, description="SO_SNDBUF: bounds what the kernel can hold back [bytes]"
    )
    max_message_bytes: int = Field(1 << 20, ge=1 << 12, le=1 << 26, description="largest accepted message")

    @model_validator(mode="after")
    def _order(self) -> ConnectionConfig:
        if self.backoff_max_s < self.backoff_min_s:
            raise ValueError(f"backoff_max_s ({self.backoff_max_s}) must be >= backoff_min_s ({self.backoff_min_s})")
        return self


def _deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


class RoverLinkConfig(_Model):
    """Everything the link needs to talk to one rover over rosbridge v2.

    Sections given partially (e.g. a [joints.fl] table with only a command topic) are merged
    onto the defaults, so a file names only what differs from the Archimede.
    """

    url: str = Field("ws://127.0.0.1:9090", description="rosbridge WebSocket URL, ws:// or wss://")
    ros_version: Literal[1, 2] = Field(1, description="1: {secs,nsecs} stamps; 2: {sec,nanosec} stamps")
    command: CommandConfig = Field(default_factory=CommandConfig)
    mode_service: ModeServiceConfig = Field(default_factory=ModeServiceConfig)
    joint_states: SubscriptionConfig = Field(default_factory=_joint_states_default)
    odom: SubscriptionConfig = Field(default_factory=_odom_default)
    mocap: SubscriptionConfig = Field(default_factory=_mocap_default)
    estop: EstopConfig = Field(default_factory=EstopConfig)
    joints: JointsConfig = Field(default_factory=JointsConfig)
    servo_goals: ServoGoalsConfig = Field(default_factory=ServoGoalsConfig)
    joint_commands: JointCommandConfig = Field(default_factory=JointCommandConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    connection: ConnectionConfig = Field(default_factory=ConnectionConfig)

    @model_validator(mode="before")
    @classmethod
    def _merge_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        return _deep_merge(cls.model_construct().model_dump(), data)

    @field_validator("url")
    @classmethod
    def _url(cls, value: str) -> str:
        parts = urllib.parse.urlsplit(value)
        if parts.scheme not in ("ws", "wss") or not parts.hostname:
            raise ValueError(f"url {value!r} must look like ws://HOST:9090 (scheme ws or wss, with a host)")
        try:
            _ = parts.port  # urlsplit checks the port only when it is read
        except ValueError as exc:
            raise ValueError(f"url {value!r} has a bad port: {exc}") from None
        return value

    @field_validator("joint_states")
    @classmethod
    def _joint_states(cls, value: SubscriptionConfig) -> SubscriptionConfig:
        if value.topic is None:
            raise ValueError("joint_states.topic is required: it carries the telemetry the app drives by")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> RoverLinkConfig:
        if self.ros_version == 1:
            for what, type_name in self.all_types().items():
                if "/msg/" in type_name or "/srv/" in type_name:
                    raise ValueError(
                        f"{what} {type_name!r}: ROS 1 rosbridge wants pkg/Type; drop the msg/ or srv/ part "
                        "or set ros_version = 2"
                    )
        if self.command.path == "joints":
            missing = [
                f"joints.{wheel}.{field}"
                for wheel, joints in zip(("fl", "fr", "rl", "rr"), self.joints.wheels, strict=False)
                for field in ("steer_command_topic", "drive_command_topic")
                if getattr(joints, field) is None
            ]
            if missing:
                raise ValueError(f'command.path = "joints" needs every joint command topic; missing {missing}')
        return self

    def all_types(self) -> dict[str, str]:
        """Every message or service type the link would use, by the field that names it."""
        return {
            "command.type": self.command.type,
            "command.stamped_type": self.command.stamped_type,
            "mode_service.type": self.mode_service.type,
            "joint_states.type": self.joint_states.type,
            "odom.type": self.odom.type,
            "mocap.type": self.mocap.type,
            "estop.type": self.estop.type,
            "servo_goals.type": self.servo_goals.type,
            "joint_commands.steer_type": self.joint_commands.steer_type,
            "joint_commands.drive_type": self.joint_commands.drive_type,
        }

    def with_url(self, url: str) -> RoverLinkConfig:
        """A copy pointing at another rosbridge URL (validated)."""
        return RoverLinkConfig.model_validate({**self.model_dump(), "url": url})


def load_config(path: str | Path | None = None, *, url: str | None = None) -> RoverLinkConfig:
    """Read a link configuration from a .toml or .json file (None: the defaults).

    url, when given, replaces the file's url (the CLI's --rover-url). Raises ValueError naming
    the file and the offending field when the file is unreadable or a value is out of range.
    """
    data: dict[str, Any] = {}
    if path is not None:
        file = Path(path)
        try:
            text = file.read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read rover config {file}: {exc}") from None
        suffix = file.suffix.lower()
        try:
            if suffix == ".toml":
                data = tomllib.loads(text.decode("utf-8"))
            elif suffix == ".json":
                data = json.loads(text)
            else:
                raise ValueError(f"rover config {file} must end in .toml or .json, got {suffix!r}")
        except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"rover config {file} is not valid {suffix[1:].upper()}: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"rover config {file} must hold a table/object at the top level")
    if url is not None:
        data = {**data, "url": url}
    try:
        return RoverLinkConfig.model_validate(data)
    except ValidationError as exc:
        where = f" in {path}" if path is not None else ""
        raise ValueError(f"invalid rover config{where}: {exc}") from None
