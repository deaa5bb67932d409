"""What comes in from the rover during one session: telemetry, and how old it is.

TelemetryIntake subscribes the rover's topics and turns what arrives into the shared state:
joint_states (the authors' names, order and signs converted by messages.JointMap) become a
Telemetry, with wheel rates differenced from the angles when the rover sends no velocities, the
rover's own odometry re-based as reset() asked, and motion capture as truth while it is fresh.
A message that does not parse is counted and noted, never half-used. It also takes the server's
status messages (a refused command topic stops motion; a refused joint_states subscription
explains why telemetry never comes) and, on the servo path, servo goals from other publishers
(the onboard node still running), which make the link refuse motion until they stop.

Its `age` is the staleness the watchdog (rover_link.link) judges the link by. Runs on the loop
thread. Units: poses (x [m], y [m], yaw [rad]), times time.monotonic() [s].
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from backend.interface import Pose3D, Telemetry
from rover_link import messages
from rover_link.config import RoverLinkConfig
from rover_link.rosbridge import RosbridgeConnection, ServerStatus
from rover_link.state import LinkShared

LOG = logging.getLogger(__name__)

#: The length of a bad frame kept in the notes [characters].
BAD_FRAME_EXCERPT = 120

Se2 = tuple[float, float, float]


def se2_compose(a: Se2, b: Se2) -> Se2:
    """a then b, each (x [m], y [m], yaw [rad]); the yaw wrapped to (-pi, pi]."""
    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = math.atan2(math.sin(a[2] + b[2]), math.cos(a[2] + b[2]))
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw)


def se2_inverse(a: Se2) -> Se2:
    """The pose b with se2_compose(a, b) = identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


class TelemetryIntake:
    """One session's incoming side.

    published_topics: the topics this session publishes; a server error about one of them
    means the rover refuses our commands.
    """

    def __init__(
        self,
        shared: LinkShared,
        config: RoverLinkConfig,
        joints: messages.JointMap,
        published_topics: set[str],
        connected_at: float,
    ) -> None:
        self.shared = shared
        self.cfg = config
        self.joints = joints
        self.published_topics = published_topics
        self.connected_at = connected_at
        #: When the last valid joint_states arrived [monotonic s]; None: none yet this session.
        self.last_telemetry_at: float | None = None
        #: What the server said when it refused the joint_states subscription, if it did.
        self.refusal: str | None = None
        #: When goals from another publisher last arrived on the servo topic [monotonic s].
        self.other_servo_publisher_at: float | None = None
        self.previous_joints: messages.JointSample | None = None
        self.odom: messages.OdometrySample | None = None
        self.mocap: tuple[float, Pose3D] | None = None  # (received, pose)

    def age(self, now: float) -> float:
        """How old the telemetry is at `now` [s]: since the last valid joint_states, or since the
        connection opened while none came yet."""
        since = self.last_telemetry_at if self.last_telemetry_at is not None else self.connected_at
        return now - since

    async def subscribe(self, conn: RosbridgeConnection, watch_servo_goals: bool) -> None:
        """Subscribe every configured rover topic; with watch_servo_goals also the servo goal
        topic, to see other publishers."""
        cfg = self.cfg
        subscriptions = (
            (cfg.joint_states, self.on_joint_states),
            (cfg.odom, self.on_odom),
            (cfg.mocap, self.on_mocap),
        )
        for sub, handler in subscriptions:
            if sub.topic is not None:
                await conn.subscribe(
                    sub.topic, sub.type, handler, throttle_rate_ms=sub.throttle_rate_ms, queue_length=sub.queue_length
                )
        if watch_servo_goals:
            # Every goal on the topic, our own echoes included: another node's may come in between.
            await conn.subscribe(cfg.servo_goals.topic, cfg.servo_goals.type, self.on_servo_goals, queue_length=0)

    # ---- the server's own messages -------------------------------------------------------------

    def on_status(self, status: ServerStatus) -> None:
        shared = self.shared
        shared.add_server_status(status)
        if status.level != "error":
            return
        LOG.warning("rosbridge error (id %s): %s", status.id, status.msg)
        op, _, topic = (status.id or "").partition(":")
        if op in ("advertise", "publish") and topic in self.published_topics:
            # A command path the rover refuses (wrong type, e-stop topic unknown): no safe motion.
            shared.note(command_refused=f"rover refused {topic}: {status.msg}")
        elif op == "subscribe":
            shared.note(subscription_refused=f"rover refused {status.id}: {status.msg}")
            if topic == self.cfg.joint_states.topic:
                self.refusal = status.msg

    def on_bad_message(self, text: str, reason: str) -> None:
        with self.shared.lock:
            self.shared.count_locked("bad_frames")
            self.shared.note_locked(last_bad_frame=f"{reason}: {text[:BAD_FRAME_EXCERPT]}")

    def _malformed(self, topic: str | None, exc: Exception) -> None:
        with self.shared.lock:
            self.shared.count_locked("malformed")
            self.shared.count_locked(f"malformed {topic}")
            self.shared.note_locked(last_malformed=f"{topic}: {exc}")

    # ---- telemetry -----------------------------------------------------------------------------

    def on_joint_states(self, msg: Any, received: float) -> None:
        try:
            sample = self.joints.parse(msg)
        except messages.MessageError as exc:
            self._malformed(self.cfg.joint_states.topic, exc)
            return
        rate = sample.wheel_rate
        if rate is None:
            previous = self.previous_joints
            dt = 0.0 if previous is None else sample.stamp - previous.stamp
            rate = np.zeros(4) if previous is None or dt <= 0 else (sample.wheel_angle - previous.wheel_angle) / dt
        self.previous_joints = sample
        truth = None
        if self.mocap is not None and received - self.mocap[0] <= self.cfg.safety.stale_age_s:
            truth = self.mocap[1]
        telemetry = Telemetry(
            stamp=sample.stamp,
            received=received,
            steer=sample.steer,
            wheel_angle=sample.wheel_angle,
            wheel_rate=rate,
            truth_pose=truth,
            truth_twist=None,
            rover_odometry=self._rover_odometry(),
        )
        with self.shared.lock:
            self.shared.telemetry = telemetry
            self.shared.count_locked("telemetry")
        self.last_telemetry_at = received

    def _rover_odometry(self) -> Se2 | None:
        if self.odom is None:
            return None
        raw = (self.odom.pose.x, self.odom.pose.y, self.odom.pose.yaw)
        shared = self.shared
        with shared.lock:
            if shared.odom_rebase_target is not None and shared.odom_rebase is None:
                shared.odom_rebase = se2_compose(shared.odom_rebase_target, se2_inverse(raw))
            rebase = shared.odom_rebase
        return raw if rebase is None else se2_compose(rebase, raw)

    def on_odom(self, msg: Any, received: float) -> None:
        try:
            self.odom = messages.parse_odometry(msg)
        except messages.MessageError as exc:
            self._malformed(self.cfg.odom.topic, exc)

    def on_mocap(self, msg: Any, received: float) -> None:
        try:
            _, pose = messages.parse_pose_stamped(msg)
        except messages.MessageError as exc:
            self._malformed(self.cfg.mocap.topic, exc)
            return
        self.mocap = (received, pose)

    # ---- other publishers of servo goals ---------------------------------------------------------

    def on_servo_goals(self, msg: Any, received: float) -> None:
        servo = self.cfg.servo_goals
        try:
            sample = messages.parse_servo_goals(msg)
        except messages.MessageError as exc:
            self._malformed(servo.topic, exc)
            return
        if sample.frame_id == servo.frame_id:
            return  # our own goals, echoed by rosbridge
        self.other_servo_publisher_at = received
        conflict = (
            f"another node publishes servo goals on {servo.topic} (frame_id {sample.frame_id!r}): stop the "
            'onboard kinematics node before driving with command.path = "servos"'
        )
        shared = self.shared
        with shared.lock:
            shared.count_locked("servo_goals_from_others")
            if shared.notes["servo_conflict"] is None:
                LOG.warning("%s", conflict)
            shared.note_locked(servo_conflict=conflict)

    def expire_servo_conflict(self, now: float) -> None:
        """Lift the conflict once no other publisher was seen for other_publisher_hold_s."""
        seen = self.other_servo_publisher_at
        if seen is not None and now - seen > self.cfg.servo_goals.other_publisher_hold_s:
            self.other_servo_publisher_at = None
            self.shared.note(servo_conflict=None)
