"""The emulator's fake Archimede: its servos, the authors' onboard kinematics node, and the body.

Written from the authors' conventions (ROVER_MODEL.md §9 and the facts from their code), not
from the client's: joint_states in motor order BR, FR, BL, FL with the right-side drive joints
sign-inverted, mode names as the authors spell them, servo goals as
robot4ws_msgs/Dynamixel_parameters1 (One..Four_Primary wheel speeds [rad/s], Five..Eight_Primary
steering angles [rad], each BR, FR, BL, FL; *_Secondary unused).

Two ways to command the rover, as on the real one:
- the onboard kinematics node (EmulatorConfig.onboard_kinematics): subscribes cmd_vel, turns it
  into wheel goals by plain rigid-body kinematics (node_inverse), HOMES the steering goals to 0 on a
  zero twist in every mode but in_place_rotation, serves kinematic_mode, and publishes its last
  goals on cmd_vel_motors at onboard_hz (10 Hz), always;
- servo goals on cmd_vel_motors from a client. While the node runs it overwrites them at 10 Hz.
The servos slew the steering at steer_rate (the XM430's ~4.8 rad/s) and the drive wheels follow
at once or at wheel_accel; the body moves by the least-squares twist of the ACTUAL steering and
wheel speeds (rigid_forward), so a mis-steered rover moves wrongly. None of this uses the
project's kinematics package, the code under test, not even its geometry (body.Body has the
spec's numbers). Both inputs stop by themselves after command_timeout_s (0.5 s) without news;
the e-stop topic halts the servos.

Internally everything is in the project's order FL, FR, RL, RR. Times are time.monotonic() [s].
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from devtools.rover_emulator import schema
from devtools.rover_emulator.body import Body

if TYPE_CHECKING:  # the emulator module imports this one
    from devtools.rover_emulator.emulator import EmulatorConfig, RosbridgeEmulator, _Bridge

#: The authors' mode names (ROVER_MODEL.md §5, in brackets) -> the project's names for them,
#: written out here by hand (a test checks them against kinematics.DRIVE_MODES' ros_name).
AUTHORS_MODES: dict[str, str] = {
    "car_like": "car_like",
    "symmetric_ackermann": "symmetric_ackermann",
    "in_place_rotation": "in_place",
    "lateral_drive": "lateral",
    "parallel_ackermann": "parallel",
    "outer_ackermann": "outer_ackermann",
    "inner_ackermann": "inner_ackermann",
    "full_ackermann": "general_ackermann",
}
#: The one mode whose zero twist does not home the steering (the node keeps the in-place angles).
NO_HOMING_MODE = "in_place_rotation"
#: The authors' motor order and wheel names; index into the project's FL, FR, RL, RR.
AUTHORS_ORDER: tuple[tuple[str, int], ...] = (("br", 3), ("fr", 1), ("bl", 2), ("fl", 0))
#: Their Gazebo model inverts the right-side drive joints (indexed FL, FR, RL, RR).
AUTHORS_DRIVE_SIGN = np.array([1.0, -1.0, 1.0, -1.0])
#: Dynamixel_parameters1 fields of the wheel speeds and the steering angles, in motor order.
SPEED_FIELDS = ("One_Primary", "Two_Primary", "Three_Primary", "Four_Primary")
STEER_FIELDS = ("Five_Primary", "Six_Primary", "Seven_Primary", "Eight_Primary")
SERVO_GOALS_TYPE = "robot4ws_msgs/Dynamixel_parameters1"
#: Corruptions the rover can apply to its joint_states (corrupt_telemetry).
CORRUPTIONS = ("nan", "missing_joint", "short_arrays", "strings", "not_an_object")
#: The body counts as moving above this speed [m/s, rad/s] (RoverSnapshot.moving).
MOVING_EPS = 1e-9
#: A wheel whose contact point moves slower than this has no direction to steer to [m/s].
STILL_WHEEL_SPEED = 1e-9


# The fake rover's own rigid-body kinematics, written here from ROVER_MODEL.md sections 3 and 7
# and kept apart from the project's kinematics package (the code the emulator tests).


def node_inverse(twist: np.ndarray, geometry: Body, seed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A body twist [vx, vy, wz] -> (steer (4,) [rad], wheel speed (4,) [rad/s]) as a plain
    rigid-body node does it: each wheel points along its contact velocity, the representative
    mod pi inside its range (reversed speed when shifted by pi), the nearest range end when none
    fits; a wheel at rest keeps its seed angle. No mode, no projection."""
    vx, vy, wz = (float(v) for v in twist)
    steer, speed = seed.astype(float).copy(), np.zeros(4)
    for i, ((x, y), (low, high)) in enumerate(zip(geometry.wheel_positions, geometry.steer_limits, strict=False)):
        ux, uy = vx - wz * y, vy + wz * x
        magnitude = math.hypot(ux, uy)
        if magnitude < STILL_WHEEL_SPEED:
            continue
        heading = math.atan2(uy, ux)
        choices = [(heading + k * math.pi, -1.0 if k % 2 else 1.0) for k in (-2, -1, 0, 1, 2)]
        angle, sign = min(choices, key=lambda choice: max(low - choice[0], 0.0, choice[0] - high))
        steer[i] = min(max(angle, low), high)
        speed[i] = sign * magnitude / geometry.wheel_radius
    return steer, speed


def rigid_forward(steer: np.ndarray, speed: np.ndarray, geometry: Body) -> np.ndarray:
    """Measured steering (4,) [rad] and wheel speeds (4,) [rad/s] -> the least-squares body
    twist [vx, vy, wz] of the eight rolling equations (v_i = (vx - wz y_i, vy + wz x_i))."""
    rows, rhs = [], []
    for (x, y), delta, omega in zip(geometry.wheel_positions, steer, speed, strict=False):
        rolled = omega * geometry.wheel_radius
        rows += [[1.0, 0.0, -y], [0.0, 1.0, x]]
        rhs += [rolled * math.cos(delta), rolled * math.sin(delta)]
    return np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]


def advance_pose(pose: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """pose (x, y, yaw) moved by the body twist held for dt [s], on the exact arc."""
    vx, vy, wz = (float(v) for v in twist)
    turn = wz * dt
    if abs(turn) < 1e-12:
        dx, dy = vx * dt, vy * dt
    else:
        dx = (vx * math.sin(turn) + vy * (math.cos(turn) - 1.0)) / wz
        dy = (vx * (1.0 - math.cos(turn)) + vy * math.sin(turn)) / wz
    c, s_ = math.cos(pose[2]), math.sin(pose[2])
    yaw = math.atan2(math.sin(pose[2] + turn), math.cos(pose[2] + turn))
    return np.array([pose[0] + c * dx - s_ * dy, pose[1] + s_ * dx + c * dy, yaw])



@dataclasses.dataclass(frozen=True)
class CommandUse:
    """A cmd_vel the rover acted on (accepted) or refused (dropped, with the reason)."""

    twist: tuple[float, float, float]
    delivered: float
    accepted: bool
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class ServoGoals:
    """Goals that reached the servos at t: from the onboard node ("onboard") or a client
    ("client"); steer [rad] and wheel_speed [rad/s] in the project's order FL, FR, RL, RR."""

    t: float
    source: str
    steer: tuple[float, ...]
    wheel_speed: tuple[float, ...]
    accepted: bool = True
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class ModeCall:
    """A kinematic_mode call at t: the name asked for, the answer, and the rover's true state
    then: body twist [vx, vy, wz] and wheel speeds (FL, FR, RL, RR) [rad/s]."""

    t: float
    requested: str
    flag: bool
    twist: tuple[float, float, float]
    wheel_speed: tuple[float, ...]

    @property
    def stopped(self) -> bool:
        return not any(abs(v) > MOVING_EPS for v in self.twist + self.wheel_speed)


@dataclasses.dataclass(frozen=True)
class RoverSnapshot:
    """The fake rover's true state, in the project's convention (FL, FR, RL, RR).

    t: when the snapshot was taken; stepped_at: when the state was last stepped [monotonic s].
    steer / wheel_speed: the servos' actual angles [rad] and rates [rad/s]; steer_goal /
    speed_goal: what the servos are asked for now.
    """

    t: float
    pose: tuple[float, float, float]  # true x [m], y [m], yaw [rad]
    odom_pose: tuple[float, float, float]  # what its odometry says
    twist: tuple[float, float, float]  # achieved body twist now
    steer: tuple[float, ...]
    wheel_speed: tuple[float, ...]
    wheel_angle: tuple[float, ...]
    mode: str  # the authors' name
    estopped: bool
    command_age: float | None  # since the last accepted command [s]
    steer_goal: tuple[float, ...] = (0.0,) * 4
    speed_goal: tuple[float, ...] = (0.0,) * 4
    stepped_at: float = 0.0
    onboard_kinematics: bool = True

    @property
    def moving(self) -> bool:
        return any(abs(v) > MOVING_EPS for v in self.twist)


def _tuple(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


class Servos:
    """The eight XM430s behind cmd_vel_motors, in the project's order FL, FR, RL, RR.

    steer_rate: steering slew limit [rad/s]; wheel_accel: drive acceleration limit [rad/s^2]
    (None: the wheels follow their goal at once); timeout_s: goals older than this stop the
    wheels, steering held [s]; limits: (4, 2) steering ranges [rad], goals are clamped into them.
    A halted step (e-stop) stops the wheels and holds the steering where it is.
    """

    def __init__(self, steer_rate: float, wheel_accel: float | None, timeout_s: float, limits: np.ndarray) -> None:
        self.steer_rate = steer_rate
        self.wheel_accel = wheel_accel
        self.timeout_s = timeout_s
        self.limits = np.asarray(limits, dtype=float)
        self.steer = np.zeros(4)
        self.steer_velocity = np.zeros(4)  # the last step's slew [rad/s]
        self.speed = np.zeros(4)
        self.steer_goal = np.zeros(4)
        self.speed_goal = np.zeros(4)
        self.goal_at: float | None = None

    def command(self, steer: np.ndarray, speed: np.ndarray, t: float) -> None:
        """New goals at t: steering [rad] (clamped to the ranges), wheel speeds [rad/s]."""
        np.clip(steer, self.limits[:, 0], self.limits[:, 1], out=self.steer_goal)
        np.copyto(self.speed_goal, speed)
        self.goal_at = t

    def forget(self) -> None:
        """A restarted motor layer: wheels stop, steering held where it is."""
        np.copyto(self.steer_goal, self.steer)
        self.speed_goal.fill(0.0)
        self.goal_at = None

    def step(self, now: float, dt: float, halted: bool) -> None:
        fresh = self.goal_at is not None and now - self.goal_at <= self.timeout_s
        speed_target = self.speed_goal if fresh and not halted else np.zeros(4)
        steer_target = self.steer if halted else self.steer_goal
        reach = self.steer_rate * dt
        move = np.clip(steer_target - self.steer, -reach, reach)
        self.steer += move
        self.steer_velocity = move / dt if dt > 0 else np.zeros(4)
        if self.wheel_accel is None:
            np.copyto(self.speed, speed_target)
        else:
            change = self.wheel_accel * dt
            self.speed += np.clip(speed_target - self.speed, -change, change)


class OnboardKinematics:
    """The authors' kinematics node as it behaves: twist in, servo goals out.

    A non-zero twist goes through node_inverse (its own last steering goals seed the wheels at
    rest; the mode only matters for homing); a zero twist stops the wheels and homes the steering to 0, except in
    in_place_rotation, where the steering goes to (stays at) the in-place angles.
    """

    def __init__(self, geometry: Body, mode: str) -> None:
        self.geometry = geometry
        self.mode = mode
        self.steer_goal = np.zeros(4)
        self.speed_goal = np.zeros(4)
        self._solved_for: tuple[str, tuple[float, ...]] | None = None
        self._in_place = node_inverse(np.array([0.0, 0.0, 1.0]), geometry, np.zeros(4))[0]

    def set_mode(self, name: str) -> bool:
        if name not in AUTHORS_MODES:
            return False
        self.mode = name
        self._solved_for = None
        return True

    def update(self, command: np.ndarray) -> None:
        key = (self.mode, tuple(float(v) for v in command))
        if key == self._solved_for:
            return
        self._solved_for = key
        if np.any(command):
            steer, speed = node_inverse(command, self.geometry, self.steer_goal)
            np.copyto(self.steer_goal, steer)
            np.copyto(self.speed_goal, speed)
            return
        self.speed_goal.fill(0.0)
        if self.mode == NO_HOMING_MODE:
            np.copyto(self.steer_goal, self._in_place)
        else:
            self.steer_goal.fill(0.0)  # the authors' homing: every pause re-steers the rover

    def restart(self, mode: str) -> None:
        self.mode = mode
        self.steer_goal.fill(0.0)
        self.speed_goal.fill(0.0)
        self._solved_for = None


def servo_goals_msg(steer: np.ndarray, speed: np.ndarray, header: dict[str, Any]) -> dict[str, Any]:
    """Project-order steering [rad] and wheel speeds [rad/s] -> Dynamixel_parameters1 (the node's)."""
    msg: dict[str, Any] = {"header": header}
    for (_, ours), speed_field, steer_field in zip(AUTHORS_ORDER, SPEED_FIELDS, STEER_FIELDS, strict=False):
        msg[speed_field] = float(speed[ours])
        msg[steer_field] = float(steer[ours])
        msg[speed_field.replace("Primary", "Secondary")] = 0.0
        msg[steer_field.replace("Primary", "Secondary")] = 0.0
    return msg


def parse_servo_goals(msg: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """A (schema-filled) Dynamixel_parameters1 -> project-order (steer [rad], speed [rad/s])."""
    steer, speed = np.zeros(4), np.zeros(4)
    for (_, ours), speed_field, steer_field in zip(AUTHORS_ORDER, SPEED_FIELDS, STEER_FIELDS, strict=False):
        speed[ours] = msg[speed_field]
        steer[ours] = msg[steer_field]
    return steer, speed


class FakeRover:
    """A four-wheel-steering rover behind the emulated rosbridge (see the module docstring)."""

    def __init__(self, emulator: RosbridgeEmulator, bridge: _Bridge) -> None:
        self.emulator = emulator
        self.cfg: EmulatorConfig = emulator.config
        cfg = self.cfg
        self.bridge = bridge
        self.geometry = Body.archimede(wheel_set=cfg.wheel_set)
        self.servos = Servos(cfg.steer_rate, cfg.wheel_accel, cfg.command_timeout_s, self.geometry.steer_limits)
        self.node = OnboardKinematics(self.geometry, cfg.initial_mode) if cfg.onboard_kinematics else None
        self.pose = np.zeros(3)  # true x, y, yaw
        self.odom_pose = np.zeros(3)
        self.wheel_angle = np.zeros(4)
        self.twist = np.zeros(3)
        self.estopped = False
        self.command = np.zeros(3)
        self.command_at: float | None = None
        self.corruption: str | None = None
        self.stepped_at = time.monotonic()
        self._node_due = 0.0
        self._seq = 0
        self.servo_topic = schema.resolve(cfg.servo_topic)
        cmd_type = schema.canonical_type(cfg.cmd_vel_type, cfg.ros_version)
        self._stamped = cmd_type == "geometry_msgs/TwistStamped"
        bridge.rover_topics[self.servo_topic] = SERVO_GOALS_TYPE
        bridge.rover_inputs[self.servo_topic] = self._on_servo_goals
        if self.node is not None:  # the node subscribes cmd_vel and serves kinematic_mode
            bridge.rover_topics[schema.resolve(cfg.cmd_vel_topic)] = cmd_type
            bridge.rover_inputs[schema.resolve(cfg.cmd_vel_topic)] = self._on_cmd_vel
            bridge.services[schema.resolve(cfg.mode_service)] = ("robot4ws_msgs/kinematic_mode", self._on_mode)
        bridge.rover_topics[schema.resolve(cfg.odom_topic)] = "nav_msgs/Odometry"
        bridge.rover_topics[schema.resolve(cfg.joint_states_topic)] = "sensor_msgs/JointState"
        if cfg.mocap_topic:
            bridge.rover_topics[schema.resolve(cfg.mocap_topic)] = "geometry_msgs/PoseStamped"
        if cfg.estop_topic:
            bridge.rover_topics[schema.resolve(cfg.estop_topic)] = "std_msgs/Bool"
            bridge.rover_inputs[schema.resolve(cfg.estop_topic)] = self._on_estop

    @property
    def mode(self) -> str:
        """The node's mode (the initial mode when no node runs)."""
        return self.node.mode if self.node is not None else self.cfg.initial_mode

    # ---- inputs ----------------------------------------------------------------------------

    def _on_cmd_vel(self, msg: dict[str, Any], delivered: float) -> None:
        twist_msg = msg["twist"] if self._stamped else msg
        twist = np.array([twist_msg["linear"]["x"], twist_msg["linear"]["y"], twist_msg["angular"]["z"]])
        values = tuple(float(v) for v in twist)
        if self._stamped:
            stamp = msg["header"]["stamp"]
            seconds = sum(float(v) * (1e-9 if k in ("nsecs", "nanosec") else 1.0) for k, v in stamp.items())
            late = time.time() - seconds
            if late > self.cfg.command_timeout_s:
                self.emulator._record_use(CommandUse(values, delivered, False, f"stamp {late:.3f} s old"))
                return
        if not np.all(np.isfinite(twist)):
            self.emulator._record_use(CommandUse(values, delivered, False, "non-finite"))
            return
        if self.estopped:
            self.emulator._record_use(CommandUse(values, delivered, False, "e-stopped"))
            return
        self.command = twist
        self.command_at = delivered
        self.emulator._record_use(CommandUse(values, delivered, True))

    def _on_servo_goals(self, msg: dict[str, Any], delivered: float) -> None:
        steer, speed = parse_servo_goals(msg)
        record = ServoGoals(delivered, "client", _tuple(steer), _tuple(speed))
        if not (np.all(np.isfinite(steer)) and np.all(np.isfinite(speed))):
            self.emulator._record_servo_goals(dataclasses.replace(record, accepted=False, reason="non-finite"))
            return
        if self.estopped:
            self.emulator._record_servo_goals(dataclasses.replace(record, accepted=False, reason="e-stopped"))
            return
        self.servos.command(steer, speed, delivered)
        self.emulator._record_servo_goals(record)

    def reboot(self) -> None:
        """Forget everything but the pose, as a rover whose software restarted."""
        self.estopped = False
        self.command = np.zeros(3)
        self.command_at = None
        if self.node is not None:
            self.node.restart(self.cfg.initial_mode)
        self.servos.forget()

    def _on_estop(self, msg: dict[str, Any], _: float) -> None:
        self.estopped = bool(msg["data"])
        if self.estopped:
            self.command = np.zeros(3)
            self.servos.forget()  # released later, nothing from before the e-stop resumes

    def _on_mode(self, request: dict[str, Any]) -> dict[str, Any]:
        name = request["requested_kinematic_mode"]
        flag = self.node is not None and self.node.set_mode(name)
        twist: tuple[float, float, float] = _tuple(self.twist)  # type: ignore[assignment]
        self.emulator._record_mode_call(ModeCall(time.monotonic(), name, flag, twist, _tuple(self.servos.speed)))
        return {"flag": flag}

    # ---- the loop ----------------------------------------------------------------------------

    def _active_command(self, now: float) -> np.ndarray:
        if self.estopped or self.command_at is None or now - self.command_at > self.cfg.command_timeout_s:
            return np.zeros(3)
        return self.command

    def step(self, now: float, dt: float) -> None:
        if self.node is not None:
            self.node.update(self._active_command(now))
            if now >= self._node_due:
                self._node_due = now + 1.0 / self.cfg.onboard_hz
                self._publish_node_goals(self.node, now)
        self.servos.step(now, dt, halted=self.estopped)
        twist = rigid_forward(self.servos.steer, self.servos.speed, self.geometry)
        self.twist = np.where(np.abs(twist) > MOVING_EPS, twist, 0.0)
        self.wheel_angle += self.servos.speed * dt
        self.pose[:] = advance_pose(self.pose, self.twist, dt)
        self.odom_pose[:] = advance_pose(self.odom_pose, self.twist, dt * self.cfg.odom_scale)
        self.stepped_at = now

    def _publish_node_goals(self, node: OnboardKinematics, now: float) -> None:
        if not self.estopped:
            self.servos.command(node.steer_goal, node.speed_goal, now)
        accepted = not self.estopped
        record = ServoGoals(now, "onboard", _tuple(node.steer_goal), _tuple(node.speed_goal), accepted)
        self.emulator._record_servo_goals(record if accepted else dataclasses.replace(record, reason="e-stopped"))
        header = self._stamp()
        header["frame_id"] = ""
        self.bridge.fan_out(self.servo_topic, servo_goals_msg(node.steer_goal, node.speed_goal, header))

    async def run(self) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.physics_hz
        due = {"joint_states": 0.0, "odom": 0.0, "mocap": 0.0}
        rates = {"joint_states": cfg.joint_states_hz, "odom": cfg.odom_hz, "mocap": cfg.mocap_hz}
        last = time.monotonic()
        while True:
            await asyncio.sleep(period)  # the rover's own control period
            now = time.monotonic()
            self.step(now, now - last)
            last = now
            for name, rate in rates.items():
                if now >= due[name]:
                    due[name] = now + 1.0 / rate
                    self._publish(name)

    def _stamp(self) -> dict[str, Any]:
        self._seq += 1
        seconds = time.time()
        secs, nsecs = ("secs", "nsecs") if self.cfg.ros_version == 1 else ("sec", "nanosec")
        stamp = {secs: int(seconds), nsecs: int((seconds % 1.0) * 1e9)}
        header: dict[str, Any] = {"stamp": stamp, "frame_id": "odom"}
        if self.cfg.ros_version == 1:
            header["seq"] = self._seq
        return header

    def _publish(self, name: str) -> None:
        cfg = self.cfg
        if name == "joint_states":
            topic, msg = cfg.joint_states_topic, self.joint_states()
        elif name == "odom":
            topic, msg = cfg.odom_topic, self._odometry()
        elif cfg.mocap_topic:
            topic, msg = cfg.mocap_topic, {"header": self._stamp(), "pose": _pose_msg(self.pose)}
        else:
            return
        self.bridge.fan_out(schema.resolve(topic), msg)

    def joint_states(self) -> Any:
        names: list[str] = []
        position: list[float] = []
        velocity: list[float] = []
        servos = self.servos
        for theirs, ours in AUTHORS_ORDER:
            names += [f"Archimede_{theirs}_steer_joint", f"Archimede_{theirs}_drive_joint"]
            position += [float(servos.steer[ours]), float(AUTHORS_DRIVE_SIGN[ours] * self.wheel_angle[ours])]
            velocity += [float(servos.steer_velocity[ours]), float(AUTHORS_DRIVE_SIGN[ours] * servos.speed[ours])]
        header = self._stamp()
        header["frame_id"] = ""
        msg: Any = {"header": header, "name": names, "position": position, "velocity": velocity, "effort": []}
        if self.corruption == "nan":
            msg["position"][0] = float("nan")
        elif self.corruption == "missing_joint":
            msg = {**msg, "name": names[1:], "position": position[1:], "velocity": velocity[1:]}
        elif self.corruption == "short_arrays":
            msg["position"] = position[:3]
        elif self.corruption == "strings":
            msg["position"] = [str(v) for v in position]
        elif self.corruption == "not_an_object":
            msg = [names, position]
        return msg

    def _odometry(self) -> dict[str, Any]:
        vx, vy, wz = (float(v) * self.cfg.odom_scale for v in self.twist)
        return {
            "header": self._stamp(),
            "child_frame_id": "base_link",
            "pose": {"pose": _pose_msg(self.odom_pose), "covariance": [0.0] * 36},
            "twist": {
                "twist": {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": wz}},
                "covariance": [0.0] * 36,
            },
        }

    def snapshot(self, now: float) -> RoverSnapshot:
        servos = self.servos
        return RoverSnapshot(
            t=now,
            pose=_tuple(self.pose),  # type: ignore[arg-type]
            odom_pose=_tuple(self.odom_pose),  # type: ignore[arg-type]
            twist=_tuple(self.twist),  # type: ignore[arg-type]
            steer=_tuple(servos.steer),
            wheel_speed=_tuple(servos.speed),
            wheel_angle=_tuple(self.wheel_angle),
            mode=self.mode,
            estopped=self.estopped,
            command_age=None if self.command_at is None else now - self.command_at,
            steer_goal=_tuple(servos.steer_goal),
            speed_goal=_tuple(servos.speed_goal),
            stepped_at=self.stepped_at,
            onboard_kinematics=self.node is not None,
        )


def _pose_msg(pose: np.ndarray) -> dict[str, Any]:
    x, y, yaw = (float(v) for v in pose)
    return {
        "position": {"x": x, "y": y, "z": 0.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)},
    }
