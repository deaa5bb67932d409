"""The emulator's rosbridge contract, checked twice: with the project's client and with roslibpy.

roslibpy is written by others, so a misunderstanding of rosbridge shared by our client and our
emulator shows up as a difference here. roslibpy drops `status` messages, so status checks
read the emulator's record of what it sent.
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import roslibpy

from devtools.rover_emulator import AUTHORS_MODES, RosbridgeEmulator, body
from devtools.rover_emulator.rover import node_inverse, rigid_forward
from kinematics import DRIVE_MODES, MODE_BY_ROS_NAME, RoverGeometry
from kinematics.geometry import ARCHIMEDE_SERVO_SPEED
from rover_link.rosbridge import RosbridgeConnection, ServiceCallError

AUTHORS_JOINTS = {f"Archimede_{w}_{j}_joint" for w in ("fl", "fr", "bl", "br") for j in ("steer", "drive")}


class Inbox:
    """Messages received on one subscription, thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.items: list[Any] = []

    def add(self, msg: Any, *_: Any) -> None:
        with self._lock:
            self.items.append(msg)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.items)


class ProjectClient:
    """rover_link.rosbridge driven from a test thread through its own event loop."""

    name = "project"

    def __init__(self, url: str) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.statuses: list[Any] = []
        self.conn: RosbridgeConnection = self._run(RosbridgeConnection.open(url, on_status=self.statuses.append))

    def _run(self, coro: Any) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(10.0)

    def subscribe(self, topic: str, type_name: str | None, throttle_rate: int = 0, queue_length: int = 0) -> Inbox:
        inbox = Inbox()
        subscribing = self.conn.subscribe(
            topic, type_name, inbox.add, throttle_rate_ms=throttle_rate, queue_length=queue_length
        )
        self._run(subscribing)
        return inbox

    def advertise(self, topic: str, type_name: str) -> None:
        self._run(self.conn.advertise(topic, type_name))

    def publish(self, topic: str, msg: dict[str, Any]) -> None:
        self._run(self.conn.publish(topic, msg))

    def call(self, service: str, type_name: str, args: dict[str, Any]) -> tuple[bool, Any]:
        try:
            return True, self._run(self.conn.call_service(service, args, type_name=type_name, timeout=5.0))
        except ServiceCallError as exc:
            return False, str(exc)

    def close(self) -> None:
        self._run(self.conn.close())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5.0)


class RoslibpyClient:
    """roslibpy 2.x (Twisted/autobahn) as an independent rosbridge client."""

    name = "roslibpy"

    def __init__(self, url: str) -> None:
        port = int(url.rsplit(":", 1)[1])
        self.ros = roslibpy.Ros(host="127.0.0.1", port=port)
        self.ros.run(timeout=10)
        self.topics: dict[str, roslibpy.Topic] = {}

    def subscribe(self, topic: str, type_name: str | None, throttle_rate: int = 0, queue_length: int = 0) -> Inbox:
        inbox = Inbox()
        handle = roslibpy.Topic(self.ros, topic, type_name, throttle_rate=throttle_rate, queue_length=queue_length)
        handle.subscribe(inbox.add)
        return inbox

    def advertise(self, topic: str, type_name: str) -> None:
        self.topics[topic] = roslibpy.Topic(self.ros, topic, type_name)
        self.topics[topic].advertise()

    def publish(self, topic: str, msg: dict[str, Any]) -> None:
        self.topics[topic].publish(roslibpy.Message(msg))

    def call(self, service: str, type_name: str, args: dict[str, Any]) -> tuple[bool, Any]:
        done = threading.Event()
        out: list[tuple[bool, Any]] = []

        def ok(values: Any) -> None:
            out.append((True, dict(values)))
            done.set()

        def fail(values: Any) -> None:
            out.append((False, values))
            done.set()

        roslibpy.Service(self.ros, service, type_name).call(roslibpy.ServiceRequest(args), ok, fail)
        if not done.wait(10.0):
            raise AssertionError(f"no service_response for {service}")
        return out[0]

    def close(self) -> None:
        self.ros.close()


CLIENTS = {"project": ProjectClient, "roslibpy": RoslibpyClient}


@pytest.fixture(params=sorted(CLIENTS))
def client_kind(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture
def connect(client_kind: str, kit) -> Iterator[Callable[[RosbridgeEmulator], Any]]:
    opened: list[Any] = []

    def open_client(emulator: RosbridgeEmulator) -> Any:
        client = CLIENTS[client_kind](emulator.url)
        opened.append(client)
        kit.wait_until(lambda: emulator.connections() == 1, 10.0, "the client to connect")
        return client

    yield open_client
    for client in opened:
        client.close()


def twist(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> dict[str, Any]:
    return {"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": wz}}


def test_joint_states_arrive_in_the_authors_names_and_motor_order(emulator, connect, kit):
    client = connect(emulator)
    inbox = client.subscribe("/Archimede/joint_states", "sensor_msgs/JointState")
    msg = kit.wait_until(lambda: inbox.snapshot()[-1:], what="joint_states")[0]
    assert set(msg["name"]) == AUTHORS_JOINTS
    assert [n.split("_")[1] for n in msg["name"][::2]] == ["br", "fr", "bl", "fl"]
    assert len(msg["position"]) == len(msg["velocity"]) == 8
    assert set(msg["header"]["stamp"]) == {"secs", "nsecs"}


def test_forward_twist_moves_the_rover_and_right_drive_joints_read_negative(emulator, connect, kit):
    client = connect(emulator)
    inbox = client.subscribe("/Archimede/joint_states", "sensor_msgs/JointState")
    client.advertise("/Archimede/cmd_vel", "geometry_msgs/Twist")
    client.publish("/Archimede/cmd_vel", twist(vx=0.2))
    kit.wait_until(lambda: emulator.rover().pose[0] > 0.005, what="the rover to move forward")
    use = kit.wait_until(lambda: emulator.command_uses()[-1:], what="a used command")[0]
    assert use.accepted and use.twist == (0.2, 0.0, 0.0)

    def driving_sample() -> Any:
        return next((m for m in reversed(inbox.snapshot()) if any(abs(v) > 0 for v in m["velocity"])), None)

    msg = kit.wait_until(driving_sample, what="joint_states while driving")
    velocity = dict(zip(msg["name"], msg["velocity"], strict=False))
    assert velocity["Archimede_fl_drive_joint"] > 0 and velocity["Archimede_bl_drive_joint"] > 0
    assert velocity["Archimede_fr_drive_joint"] < 0 and velocity["Archimede_br_drive_joint"] < 0


def test_every_project_mode_is_accepted_by_its_ros_name(emulator, connect):
    client = connect(emulator)
    for mode in DRIVE_MODES.values():
        request = {"requested_kinematic_mode": mode.ros_name}
        ok, values = client.call("kinematic_mode", "robot4ws_msgs/kinematic_mode", request)
        assert ok and values == {"flag": True}, mode
        assert emulator.rover().mode == mode.ros_name
    assert set(AUTHORS_MODES) == {m.ros_name for m in DRIVE_MODES.values()}


@pytest.mark.parametrize("wheel_set", ["low_grousers", "high_grousers"])
def test_the_fake_rovers_hand_written_body_matches_the_projects_geometry(wheel_set):
    """The emulator writes the rover's dimensions down itself (so the code under test cannot
    lend it a mistake); both copies of ROVER_MODEL.md section 1 must still agree."""
    ours, theirs = body.Body.archimede(wheel_set), RoverGeometry.archimede(wheel_set)
    np.testing.assert_array_equal(ours.wheel_positions, theirs.wheel_positions)
    np.testing.assert_array_equal(ours.steer_limits, theirs.steer_limits)
    assert ours.wheel_radius == theirs.wheel_radius
    assert body.SERVO_SPEED == ARCHIMEDE_SERVO_SPEED == theirs.max_steer_rate
    with pytest.raises(ValueError, match="wheel_set must be one of"):
        body.Body.archimede("no_grousers")


def test_each_rover_mode_name_maps_back_to_the_same_project_mode():
    """The emulator's hand-written table of the authors' names and the project's modes agree in
    both directions, and with MODE_BY_ROS_NAME."""
    for name, mode in DRIVE_MODES.items():
        assert AUTHORS_MODES[mode.ros_name] == name
        assert MODE_BY_ROS_NAME[mode.ros_name] == name
    assert len(set(AUTHORS_MODES.values())) == len(AUTHORS_MODES) == len(DRIVE_MODES)


def test_unknown_mode_is_refused_with_flag_false(emulator, connect):
    client = connect(emulator)
    ok, values = client.call("/kinematic_mode", "robot4ws_msgs/kinematic_mode", {"requested_kinematic_mode": "warp"})
    assert ok and values == {"flag": False}
    assert emulator.rover().mode == "full_ackermann"


def test_unknown_service_answers_result_false_and_an_error_status(emulator, connect):
    client = connect(emulator)
    ok, values = client.call("/no_such_service", "robot4ws_msgs/kinematic_mode", {})
    assert not ok and "does not exist" in str(values)
    assert any("does not exist" in s.msg for s in emulator.statuses())


def test_wrongly_typed_field_is_refused_with_a_status_and_never_moves_the_rover(emulator, connect, kit):
    client = connect(emulator)
    client.advertise("/Archimede/cmd_vel", "geometry_msgs/Twist")
    client.publish("/Archimede/cmd_vel", {"linear": {"x": "fast"}})
    status = kit.wait_until(lambda: [s for s in emulator.statuses() if s.level == "error"], what="an error status")[0]
    assert "float64" in status.msg and "x" in status.msg
    client.publish("/Archimede/cmd_vel", {"linear": {"x": 0.1}, "speed": 3})
    kit.wait_status(emulator, "does not have a field speed")
    assert emulator.command_uses() == []
    assert not emulator.rover().moving


def test_missing_fields_take_defaults_like_rosbridge(emulator, connect, kit):
    client = connect(emulator)
    client.advertise("/Archimede/cmd_vel", "geometry_msgs/Twist")
    client.publish("/Archimede/cmd_vel", {"angular": {"z": 0.3}})
    use = kit.wait_until(lambda: emulator.command_uses()[-1:], what="the command")[0]
    assert use.twist == (0.0, 0.0, 0.3)


def test_conflicting_advertise_and_unknown_topic_subscribe_get_error_statuses(emulator, connect, kit):
    client = connect(emulator)
    client.advertise("/Archimede/cmd_vel", "geometry_msgs/TwistStamped")
    kit.wait_status(emulator, "already established with type geometry_msgs/Twist")
    client.subscribe("/Archimede/odom", "geometry_msgs/PoseStamped")
    kit.wait_status(emulator, "Tried to subscribe to topic /Archimede/odom with type geometry_msgs/PoseStamped")


@pytest.mark.parametrize("queue_length", [0, 1])
def test_throttle_rate_spaces_out_what_the_bridge_sends(emulator, connect, kit, queue_length):
    client = connect(emulator)
    inbox = client.subscribe(
        "/Archimede/joint_states", "sensor_msgs/JointState", throttle_rate=200, queue_length=queue_length
    )
    kit.wait_until(lambda: len(inbox.snapshot()) >= 4, what="4 throttled messages")
    times = [s.t for s in emulator.sent("/Archimede/joint_states")]
    assert len(times) >= 4
    # The bridge sends each message at most once per throttle period (its own timer resolution aside).
    assert min(np.diff(times)) >= 0.2 - 0.01
    seqs = [m["header"]["seq"] for m in inbox.snapshot()]
    assert seqs[-1] - seqs[0] + 1 > 2 * len(seqs)  # most in-between messages were dropped, not queued


@pytest.mark.parametrize("ros_version", [1, 2])
def test_type_spellings_and_time_fields_follow_the_ros_generation(make_emulator, connect, ros_version, kit):
    emulator = make_emulator(ros_version=ros_version)
    client = connect(emulator)
    inbox = client.subscribe("/Archimede/odom", "nav_msgs/msg/Odometry")
    if ros_version == 1:
        kit.wait_status(emulator, "not a valid type string")
        assert inbox.snapshot() == []
    else:
        msg = kit.wait_until(lambda: inbox.snapshot()[-1:], what="odometry")[0]
        assert set(msg["header"]["stamp"]) == {"sec", "nanosec"}
        assert "seq" not in msg["header"]


def test_ros2_refuses_ros1_time_fields(make_emulator, connect, kit):
    emulator = make_emulator(ros_version=2, cmd_vel_type="geometry_msgs/msg/TwistStamped")
    client = connect(emulator)
    client.advertise("/Archimede/cmd_vel", "geometry_msgs/msg/TwistStamped")
    now = time.time()
    client.publish("/Archimede/cmd_vel", {"header": {"stamp": {"secs": int(now), "nsecs": 0}}, "twist": twist(vx=0.1)})
    kit.wait_status(emulator, "does not have a field secs")
    stamp = {"sec": int(now), "nanosec": int((now % 1) * 1e9)}
    client.publish("/Archimede/cmd_vel", {"header": {"stamp": stamp}, "twist": twist(vx=0.1)})
    use = kit.wait_until(lambda: emulator.command_uses()[-1:], what="the stamped command")[0]
    assert use.accepted and use.twist == (0.1, 0.0, 0.0)


def test_project_client_surfaces_status_messages(emulator, kit):
    client = ProjectClient(emulator.url)
    try:
        client.subscribe("/nowhere", None)
        status = kit.wait_until(lambda: client.statuses[-1:], what="a status on the client")[0]
        assert status.level == "error" and status.id == "subscribe:/nowhere"
        assert "Cannot infer topic type" in status.msg
    finally:
        client.close()


def test_the_fake_rovers_own_kinematics_meet_the_closed_forms():
    """ROVER_MODEL.md section 3, by hand: in-place angles -+58.40 deg with |w| = |wz| 0.42268 / r;
    a symmetric left turn about (0, 1.5); and forward kinematics returning the twist."""
    g = body.Body.archimede()
    steer, speed = node_inverse(np.array([0.0, 0.0, 0.5]), g, np.zeros(4))
    np.testing.assert_allclose(np.degrees(steer), [-58.40, 58.40, 58.40, -58.40], atol=0.01)
    np.testing.assert_allclose(np.abs(speed), 0.5 * 0.42268 / g.wheel_radius, rtol=1e-4)
    wz, radius, lx, ly = 0.2, 1.5, 0.360, 0.2215
    steer, speed = node_inverse(np.array([wz * radius, 0.0, wz]), g, np.zeros(4))
    front_left, front_right = math.atan(lx / (radius - ly)), math.atan(lx / (radius + ly))
    np.testing.assert_allclose(steer, [front_left, front_right, -front_left, -front_right], atol=1e-12)
    inner, outer = math.hypot(lx, radius - ly), math.hypot(lx, radius + ly)
    np.testing.assert_allclose(speed, wz * np.array([inner, outer, inner, outer]) / g.wheel_radius, rtol=1e-12)
    np.testing.assert_allclose(rigid_forward(steer, speed, g), [wz * radius, 0.0, wz], atol=1e-12)
    # A wheel at rest (the ICR on its centre) keeps the seed angle and does not roll.
    steer, speed = node_inverse(np.array([wz * ly, -wz * lx, wz]), g, np.full(4, 0.1))
    assert steer[0] == 0.1 and speed[0] == 0.0
