"""What the link publishes on each command path (config `command.path`): pure message builders.

    twist   WheelCommand.twist as geometry_msgs/Twist (or TwistStamped) on command.topic. The
            rover's onboard kinematics node turns it into steering (SteeringCommand.BODY_TWIST)
            and the drive mode goes to its kinematic_mode service.
    servos  WheelCommand.steer / wheel_speed as robot4ws_msgs/Dynamixel_parameters1 on
            servo_goals.topic (cmd_vel_motors), the app's own solution on the servos
            (SteeringCommand.JOINT_GOALS); no twist, no mode service.
    joints  the same goals as eight std_msgs/Float64 on the joints' command topics, in the
            rover's joint convention (config.joints signs and offsets).

A path never decides whether the rover may move: the session hands it Goals that are already
gated (zero speeds, steering held at the measured angles, when motion is refused).
Conventions: wheel order FL, FR, RL, RR, [rad], [rad/s], twist [vx m/s, vy m/s, wz rad/s].
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import numpy as np

from backend.interface import SteeringCommand, WheelCommand
from rover_link import messages
from rover_link.config import RoverLinkConfig

#: (topic, message) pairs one tick publishes.
Publications = list[tuple[str, dict[str, Any]]]


@dataclasses.dataclass(frozen=True)
class Goals:
    """One tick's goals. steer None: no measured steering to hold, so a joint-goal path sends
    nothing rather than a guess (zero angles would home the wheels)."""

    twist: np.ndarray  # (3,) [vx m/s, vy m/s, wz rad/s]
    steer: np.ndarray | None  # (4,) [rad]
    wheel_speed: np.ndarray  # (4,) [rad/s]

    @classmethod
    def of(cls, command: WheelCommand) -> Goals:
        return cls(command.twist, command.steer, command.wheel_speed)

    @classmethod
    def stop(cls, steer: np.ndarray | None) -> Goals:
        """Zero twist and wheel speeds, steering held at `steer` (the measured angles)."""
        return cls(np.zeros(3), None if steer is None else np.array(steer, dtype=float), np.zeros(4))

    @property
    def moving(self) -> bool:
        return bool(np.any(self.twist) or np.any(self.wheel_speed))


class CommandPath(abc.ABC):
    """One way of commanding the rover: what to advertise and what to publish per tick."""

    steering: SteeringCommand
    #: The rover's drive mode is set through the kinematic_mode service on this path.
    uses_mode_service: bool = False

    def __init__(self, config: RoverLinkConfig, joints: messages.JointMap) -> None:
        self.config = config
        self.joints = joints

    @abc.abstractmethod
    def topics(self) -> dict[str, str]:
        """topic -> message type, advertised at set-up."""

    @abc.abstractmethod
    def publications(self, goals: Goals, wall_time: float) -> Publications:
        """The messages for one tick; wall_time [s since the epoch] stamps headers."""


class TwistPath(CommandPath):
    steering = SteeringCommand.BODY_TWIST
    uses_mode_service = True

    def topics(self) -> dict[str, str]:
        cmd = self.config.command
        return {cmd.topic: cmd.effective_type}

    def publications(self, goals: Goals, wall_time: float) -> Publications:
        cmd = self.config.command
        if cmd.stamped:
            msg = messages.twist_stamped_msg(goals.twist, wall_time, cmd.frame_id, self.config.ros_version)
        else:
            msg = messages.twist_msg(goals.twist)
        return [(cmd.topic, msg)]


class ServoPath(CommandPath):
    steering = SteeringCommand.JOINT_GOALS

    def topics(self) -> dict[str, str]:
        servo = self.config.servo_goals
        return {servo.topic: servo.type}

    def publications(self, goals: Goals, wall_time: float) -> Publications:
        if goals.steer is None:
            return []
        servo = self.config.servo_goals
        version = self.config.ros_version
        msg = messages.servo_goals_msg(goals.steer, goals.wheel_speed, wall_time, servo.frame_id, version)
        return [(servo.topic, msg)]


class JointPath(CommandPath):
    steering = SteeringCommand.JOINT_GOALS

    def _wheel_topics(self) -> list[tuple[str, str]]:
        # The config validator requires all eight topics on this path.
        return [(str(w.steer_command_topic), str(w.drive_command_topic)) for w in self.config.joints.wheels]

    def topics(self) -> dict[str, str]:
        types = self.config.joint_commands
        out: dict[str, str] = {}
        for steer_topic, drive_topic in self._wheel_topics():
            out[steer_topic] = types.steer_type
            out[drive_topic] = types.drive_type
        return out

    def publications(self, goals: Goals, wall_time: float) -> Publications:
        if goals.steer is None:
            return []
        steer_rover = self.joints.steer_to_rover(goals.steer)
        speed_rover = self.joints.drive_to_rover(goals.wheel_speed)
        out: Publications = []
        for (steer_topic, drive_topic), s, w in zip(self._wheel_topics(), steer_rover, speed_rover, strict=False):
            out.append((steer_topic, {"data": float(s)}))
            out.append((drive_topic, {"data": float(w)}))
        return out


_PATHS: dict[str, type[CommandPath]] = {"twist": TwistPath, "servos": ServoPath, "joints": JointPath}


def make_path(config: RoverLinkConfig, joints: messages.JointMap) -> CommandPath:
    """The CommandPath config.command.path names."""
    return _PATHS[config.command.path](config, joints)
