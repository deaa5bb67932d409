"""`archimede serve --foxglove-port 0` against a Foxglove WebSocket client written here from the
protocol's published spec (subprotocol foxglove.websocket.v1; JSON serverInfo, advertise,
subscribe, status; binary message data 0x01 = u32 subscription id, u64 log time [ns], payload;
client advertise and binary client publish 0x01 = u32 channel id, payload; all little-endian),
on the websockets package: the channels and their schemas, decodable messages, the guard, and
driving under the lease, the e-stop, the token and the watchdog (checked through GET /api/state).

Waits are conditions with deadlines; nothing sleeps to synchronise.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import queue
import re
import socket
import struct
import subprocess
import sys
import threading
import time

import jsonschema
import numpy as np
import pytest
import websockets.sync.client
from mcap_ros2._dynamic import generate_dynamic
from websockets.exceptions import InvalidStatus

from app.whatif import whatif_geometry
from description.drawing import RegionMesh, region_parts
from description.robot import generate_urdf
from kinematics import RoverGeometry
from recording.schemas import channel_specs
from tests.app.conftest import DEADLINE, repeating
from tests.scene_messages import axle_ends, mode_of, protobuf_class, urdf_frames

SUBPROTOCOL = "foxglove.websocket.v1"
TOKEN = "correct-horse-battery"
_ANNOUNCED = re.compile(r"Archimede Foxglove: ws://127\.0\.0\.1:(\d+)/")


def foxglove_port(server) -> int:
    """The port the server announced on its standard output."""
    for line in server.stdout_lines:
        match = _ANNOUNCED.search(line)
        if match:
            return int(match.group(1))
    raise AssertionError(f"no Foxglove port announced in {server.stdout_lines}")


def twist_json(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> bytes:
    return json.dumps({"linear": {"x": vx, "y": vy, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": wz}}).encode()


def twist_cdr(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> bytes:
    """geometry_msgs/msg/Twist by the CDR rules: little-endian encapsulation header, then six
    float64 (8-byte aligned from the end of the header)."""
    return b"\x00\x01\x00\x00" + struct.pack("<6d", vx, vy, 0.0, 0.0, 0.0, wz)


class FoxgloveClient:
    """A Foxglove WebSocket client: a reader thread sorts text messages by op and binary message
    data by subscription id."""

    def __init__(self, port: int, *, query: str = "", headers: dict | None = None) -> None:
        self.ws = websockets.sync.client.connect(
            f"ws://127.0.0.1:{port}/{query}", subprotocols=[SUBPROTOCOL], additional_headers=headers, open_timeout=10
        )
        self._lock = threading.Lock()
        self._text: queue.Queue[dict] = queue.Queue()
        self._data: queue.Queue[tuple[int, int, bytes]] = queue.Queue()
        self.statuses: list[dict] = []
        threading.Thread(target=self._read, daemon=True).start()
        self.server_info = self.next_op("serverInfo")
        self.channels: dict[str, dict] = {}
        while not self.channels:
            self.channels = {c["topic"]: c for c in self.next_op("advertise")["channels"]}

    def _read(self) -> None:
        with contextlib.suppress(Exception):
            for message in self.ws:
                if isinstance(message, bytes):
                    op, subscription, log_time = struct.unpack_from("<BIQ", message)
                    assert op == 0x01, f"unexpected binary opcode {op}"
                    self._data.put((subscription, log_time, message[13:]))
                else:
                    parsed = json.loads(message)
                    with self._lock:
                        if parsed.get("op") == "status":
                            self.statuses.append(parsed)
                    self._text.put(parsed)

    def next_op(self, op: str, deadline: float = DEADLINE) -> dict:
        end = time.monotonic() + deadline
        while True:
            try:
                message = self._text.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no {op!r} message within {deadline} s") from None
            if message.get("op") == op:
                return message

    def subscribe(self, topics: dict[int, str]) -> None:
        """Subscribe subscription id -> topic."""
        subscriptions = [{"id": sid, "channelId": self.channels[topic]["id"]} for sid, topic in topics.items()]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def data(self, deadline: float = DEADLINE) -> tuple[int, int, bytes]:
        try:
            return self._data.get(timeout=deadline)
        except queue.Empty:
            raise AssertionError(f"no message data within {deadline} s") from None

    def advertise(self, channel_id: int, encoding: str, topic: str = "/cmd_vel") -> None:
        channel = {"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": "geometry_msgs/msg/Twist"}
        self.ws.send(json.dumps({"op": "advertise", "channels": [channel]}))

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.ws.send(struct.pack("<BI", 0x01, channel_id) + payload)

    def status_naming(self, words: str, deadline: float = DEADLINE) -> dict:
        """The first status message (seen or to come) whose text contains `words`."""
        end = time.monotonic() + deadline
        while True:
            with self._lock:
                for status in self.statuses:
                    if words in status["message"]:
                        return status
            if time.monotonic() > end:
                raise AssertionError(f"no status naming {words!r} within {deadline} s; got {self.statuses}")
            with contextlib.suppress(queue.Empty):
                self._text.get(timeout=0.05)  # wakes on the next text message, or polls again

    def publishing(self, channel_id: int, payload: bytes, period: float = 0.05):
        """Publish `payload` every `period` [s] from a thread while the block runs, as the Teleop
        panel does while a direction is held."""
        return repeating(lambda: self.publish(channel_id, payload), period)

    def close(self) -> None:
        self.ws.close()


@pytest.fixture(scope="module")
def fox_server(launch):
    server = launch("--foxglove-port", "0")
    yield server
    server.stop()


@pytest.fixture
def fox(fox_server, restore_server):
    restore_server(fox_server)
    return fox_server


@pytest.fixture
def client_factory():
    opened: list[FoxgloveClient] = []

    def make(server, **kwargs) -> FoxgloveClient:
        client = FoxgloveClient(foxglove_port(server), **kwargs)
        opened.append(client)
        return client

    yield make
    for client in opened:
        with contextlib.suppress(Exception):
            client.close()


def _stopped(state: dict) -> bool:
    return state["command"]["vx"] == 0.0 and all(abs(w["speed"]) < 0.05 for w in state["wheels"])


def test_the_recording_channels_are_advertised_with_their_schemas(fox, client_factory):
    client = client_factory(fox)
    assert client.ws.subprotocol == SUBPROTOCOL
    assert "clientPublish" in client.server_info["capabilities"]
    assert {"json", "cdr"} <= set(client.server_info["supportedEncodings"])
    specs = {spec.topic: spec for spec in channel_specs()}
    assert set(client.channels) == set(specs)  # live and recorded: the same channels
    assert {"/archimede/regions", "/robot_description"} <= set(specs)
    for topic, spec in specs.items():
        channel = client.channels[topic]
        assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
            spec.message_encoding, spec.schema_name, spec.schema_encoding,
        ), topic
        # The protocol carries a binary (protobuf) schema in base64, a text one as it is.
        schema = base64.b64decode(channel["schema"]) if spec.schema_encoding == "protobuf" else channel["schema"].encode()
        assert schema == spec.schema_data, topic


def test_a_subscription_receives_decodable_messages(fox, client_factory):
    client = client_factory(fox)
    topics = {1: "/archimede/drive", 2: "/archimede/odom", 3: "/tf", 4: "/archimede/joint_states"}
    client.subscribe(topics)
    decoded: dict[str, object] = {}
    stamps: dict[int, list[int]] = {sid: [] for sid in topics}
    end = time.monotonic() + DEADLINE
    while len(decoded) < len(topics) or min(len(s) for s in stamps.values()) < 2:
        assert time.monotonic() < end, f"only {sorted(decoded)} decoded within {DEADLINE} s"
        subscription, log_time, payload = client.data()
        assert subscription in topics, subscription
        stamps[subscription].append(log_time)
        channel = client.channels[topics[subscription]]
        if channel["encoding"] == "json":
            message = json.loads(payload)
            jsonschema.validate(message, json.loads(channel["schema"]))
        else:  # decoded with the advertised schema text alone
            message = generate_dynamic(channel["schemaName"], channel["schema"])[channel["schemaName"]](payload)
        decoded[topics[subscription]] = message
    assert all(stamp == sorted(stamp) for stamp in stamps.values())
    assert decoded["/archimede/drive"]["mode"] == fox.state()["mode"]
    assert decoded["/archimede/odom"].child_frame_id == "base_link"
    assert {t.child_frame_id for t in decoded["/tf"].transforms} == {"base_link", "base_link_odometry"}
    assert list(decoded["/archimede/joint_states"].name)[:4] == ["fl_steer_joint", "fr_steer_joint", "rl_steer_joint", "rr_steer_joint"]


@pytest.mark.parametrize(
    ("origin", "named"),
    [
        ("http://evil.example", "Origin http://evil.example is not allowed"),
        ("null", "Origin null"),
        ("https://app.foxglove.dev", "is not allowed"),  # not configured on this server
    ],
)
def test_a_foreign_origin_is_refused(fox, origin, named):
    with pytest.raises(InvalidStatus) as refused:
        websockets.sync.client.connect(
            f"ws://127.0.0.1:{foxglove_port(fox)}/", subprotocols=[SUBPROTOCOL], origin=origin, open_timeout=10
        )
    assert refused.value.response.status_code == 403
    assert named in json.loads(refused.value.response.body)["detail"]


def test_a_foreign_host_is_refused(fox):
    """A DNS-rebinding page: the connection goes to 127.0.0.1, the Host names another site."""
    port = foxglove_port(fox)
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    with pytest.raises(InvalidStatus) as refused:
        websockets.sync.client.connect(f"ws://evil.example:{port}/", sock=sock, subprotocols=[SUBPROTOCOL], open_timeout=10)
    assert refused.value.response.status_code == 403
    assert "is not one of this server's names" in json.loads(refused.value.response.body)["detail"]


def test_the_server_own_origin_and_no_origin_connect(fox, client_factory):
    port = foxglove_port(fox)
    assert client_factory(fox, headers={"Origin": f"http://127.0.0.1:{port}"}).channels
    assert client_factory(fox, headers={"Origin": f"http://localhost:{port}"}).channels
    assert client_factory(fox).channels


def test_publishing_drives_only_with_the_lease_and_stops_at_the_watchdog(fox, client_factory, teleop_factory):
    client = client_factory(fox)
    client.advertise(7, "json")
    holder = teleop_factory(fox)
    holder.take_control()
    with holder.renewing():
        client.publish(7, twist_json(vx=0.2))
        assert holder.id in client.status_naming("holds control")["message"]
        state = fox.state()
        assert state["lease_holder"] == holder.id and state["command"]["vx"] == 0.0
    holder.send({"type": "release_control"})
    fox.wait_state(lambda s: s["lease_holder"] is None)

    with client.publishing(7, twist_json(vx=0.2)):
        state = fox.wait_state(lambda s: s["phase"] == "drive" and s["command"]["vx"] > 0.0)
        assert state["lease_holder"].startswith("foxglove:")
        assert state["command"]["vx"] == pytest.approx(0.2)
    # Publishing has stopped, the socket is still open: the watchdog stops the rover.
    state = fox.wait_state(_stopped)
    assert state["lease_holder"] is None or state["lease_holder"].startswith("foxglove:")


def test_a_cdr_twist_drives_and_closing_the_socket_releases_the_lease(fox, client_factory):
    client = client_factory(fox)
    client.advertise(3, "cdr")
    with client.publishing(3, twist_cdr(vx=0.15)):
        state = fox.wait_state(lambda s: s["phase"] == "drive" and s["command"]["vx"] > 0.0)
        assert state["command"]["vx"] == pytest.approx(0.15)
        client.close()
        fox.wait_state(lambda s: s["lease_holder"] is None)
    fox.wait_state(_stopped)


def test_the_estop_and_bad_input_refuse_a_twist(fox, client_factory):
    client = client_factory(fox)
    client.advertise(1, "json", topic="/archimede/cmd_vel")
    assert "cannot be published here" in client.status_naming("/archimede/cmd_vel")["message"]
    client.advertise(2, "json")
    client.publish(2, b"{not json")
    client.status_naming("malformed JSON Twist")
    client.publish(2, twist_json(vx=5.0))
    client.status_naming("out of range")
    client.publish(9, twist_json(vx=0.1))
    client.status_naming("channel 9 is not an advertised")
    with fox.client() as http:
        assert http.post("api/estop").status_code == 200
    client.publish(2, twist_json(vx=0.1))
    client.status_naming("e-stop latched")
    state = fox.state()
    assert state["phase"] == "estop" and state["twist"]["vx"] == 0.0


#: Nested past Python's JSON parser's limit, inside the relay's largest frame (64 KiB).
TOO_DEEP = "[" * 60000


def test_a_frame_nested_too_deeply_is_a_status_and_the_connection_and_lease_stay(fox, client_factory):
    """A text frame and a Twist nested past the parser's limit: each is answered with an error
    status, like any bad frame; the connection stays open and keeps the lease it held."""
    client = client_factory(fox)
    client.advertise(4, "json")
    with client.publishing(4, twist_json(vx=0.1)):
        holder = fox.wait_state(lambda s: s["phase"] == "drive" and (s["lease_holder"] or "").startswith("foxglove:"))
        client.ws.send(TOO_DEEP)
        status = client.status_naming("a text frame nests too deeply")
        assert status["level"] == 2  # error
        client.publish(4, TOO_DEEP.encode())
        client.status_naming("malformed JSON Twist: it nests too deeply")
        # Still open and still the driver: the relay answers a later frame, the lease is the same.
        client.ws.send("[1]")
        client.status_naming("one JSON object")
        state = fox.wait_state(lambda s: s["phase"] == "drive")
        assert state["lease_holder"] == holder["lease_holder"]
    fox.wait_state(_stopped)


@pytest.fixture(scope="module")
def fox_guarded(launch):
    server = launch(
        "--foxglove-port", "0", "--foxglove-allowed-origin", "https://app.foxglove.dev", env={"ARCHIMEDE_TOKEN": TOKEN}
    )
    yield server
    server.stop()


def test_publishing_needs_the_token(fox_guarded, restore_server, client_factory):
    restore_server(fox_guarded, token=TOKEN)
    watcher = client_factory(fox_guarded)
    watcher.advertise(1, "json")
    watcher.status_naming("needs the token")
    watcher.publish(1, twist_json(vx=0.2))
    watcher.status_naming("channel 1 is not an advertised")
    assert fox_guarded.state()["lease_holder"] is None

    wrong = client_factory(fox_guarded, query="?token=wrong-token-123")
    wrong.status_naming("invalid token")

    driver = client_factory(fox_guarded, query=f"?token={TOKEN}")
    driver.advertise(1, "json")
    with driver.publishing(1, twist_json(vx=0.2)):
        fox_guarded.wait_state(lambda s: s["phase"] == "drive" and s["lease_holder"].startswith("foxglove:"))
    fox_guarded.wait_state(_stopped)


def test_a_configured_foxglove_origin_connects(fox_guarded, client_factory):
    client = client_factory(fox_guarded, headers={"Origin": "https://app.foxglove.dev"}, query=f"?token={TOKEN}")
    assert "/archimede/drive" in client.channels


def _scene_update(channel: dict):
    return protobuf_class(channel["schemaName"], base64.b64decode(channel["schema"]))


def _entities(client: FoxgloveClient, scene_update, until, deadline: float = DEADLINE) -> dict:
    """Read SceneUpdates, keeping each entity id's latest, until `until(entities)` holds."""
    seen: dict[str, object] = {}
    end = time.monotonic() + deadline
    while not until(seen):
        assert time.monotonic() < end, f"the condition did not hold within {deadline} s; seen {sorted(seen)}"
        _, _, payload = client.data()
        for entity in scene_update.FromString(payload).entities:
            seen[entity.id] = entity
    return seen


def test_the_mode_s_icr_set_is_a_scene_update(fox, client_factory):
    client = client_factory(fox)
    channel = client.channels["/archimede/regions"]
    assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
        "protobuf", "foxglove.SceneUpdate", "protobuf",
    )
    scene_update = _scene_update(channel)
    with fox.client() as http:
        assert http.put("api/mode", json={"mode": "parallel"}).status_code == 200
    client.subscribe({1: "/archimede/regions"})
    seen = _entities(client, scene_update, lambda e: "regions" in e and mode_of(e["regions"]) == "parallel" and "axles" in e)
    regions = seen["regions"]
    assert regions.frame_id == "base_link" and regions.frame_locked
    meshes = [p for p in region_parts("parallel", RoverGeometry.archimede()) if isinstance(p, RegionMesh)]
    assert [len(t.points) for t in regions.triangles] == [3 * len(m.faces) for m in meshes]
    assert regions.triangles[0].pose.position.z < 0.0  # on the ground, below base_link
    assert {"icr", "axles", "wheel_velocity"} <= set(seen)


def test_driving_from_foxglove_moves_the_axle_lines_to_the_icr_and_shows_the_arrows(fox, client_factory):
    """The Teleop panel's Twist, seen in the picture: the four axle lines end at the projected
    ICR once the wheels are steered about it, and each wheel has a velocity arrow."""
    client = client_factory(fox)
    scene_update = _scene_update(client.channels["/archimede/regions"])
    with fox.client() as http:
        assert http.put("api/mode", json={"mode": "general_ackermann"}).status_code == 200
    client.advertise(4, "json")
    client.subscribe({1: "/archimede/regions"})

    def steered_about_the_icr(entities: dict) -> bool:
        if not {"icr", "axles", "wheel_velocity"} <= set(entities) or len(entities["icr"].spheres) != 2:
            return False
        if len(entities["wheel_velocity"].arrows) != 4:  # standing (re-steering): no arrows
            return False
        projected = entities["icr"].spheres[1].pose.position
        ends = axle_ends(entities["axles"])[:, 1]
        return bool(np.all(np.hypot(ends[:, 0] - projected.x, ends[:, 1] - projected.y) < 0.01))

    with client.publishing(4, twist_json(vx=0.15, wz=0.15)):  # an ICR 1 m to the left
        seen = _entities(client, scene_update, steered_about_the_icr)
        state = fox.state()
    projected = seen["icr"].spheres[1].pose.position
    assert (projected.x, projected.y) == pytest.approx((state["icr"]["x"], state["icr"]["y"]), abs=0.01)
    # Each wheel rolls about the ICR: its arrow is square to the radius from the ICR, and the
    # right (outer) wheels' arrows are longer than the left (inner) ones'.
    arrows = seen["wheel_velocity"].arrows
    for arrow in arrows:
        tail, q = arrow.pose.position, arrow.pose.orientation
        yaw = 2.0 * math.atan2(q.z, q.w)
        radius = np.array([tail.x - projected.x, tail.y - projected.y])
        assert abs(float(np.dot(radius / np.linalg.norm(radius), [math.cos(yaw), math.sin(yaw)]))) < 0.05
    lengths = [a.shaft_length + a.head_length for a in arrows]
    assert lengths[1] > lengths[0] and lengths[3] > lengths[2]
    fox.wait_state(_stopped)


def test_the_robot_description_is_the_urdf_on_the_tf_frames(fox, client_factory):
    """/robot_description reaches every client that subscribes, however late, and its frames are
    the ones /tf and /archimede/joint_states name."""
    topics = {1: "/robot_description", 2: "/tf", 3: "/archimede/joint_states"}
    for _ in range(2):  # a second client subscribes after the first has had it
        client = client_factory(fox)
        client.subscribe(topics)
        decoded: dict[str, object] = {}
        end = time.monotonic() + DEADLINE
        while len(decoded) < len(topics):
            assert time.monotonic() < end, f"only {sorted(decoded)} within {DEADLINE} s"
            subscription, _, payload = client.data()
            channel = client.channels[topics[subscription]]
            decoded[channel["topic"]] = generate_dynamic(channel["schemaName"], channel["schema"])[channel["schemaName"]](payload)
        client.close()
    urdf = decoded["/robot_description"].data
    assert urdf == generate_urdf(RoverGeometry.archimede())
    root, links, movable = urdf_frames(urdf)
    transforms = {t.child_frame_id: t.header.frame_id for t in decoded["/tf"].transforms}
    assert root == "base_link" and transforms["base_link"] == "world"
    assert "world" not in links  # tf's parent is not a link of the robot
    assert set(decoded["/archimede/joint_states"].name) <= movable


def test_an_edited_rover_applied_to_the_simulation_is_the_one_foxglove_shows(launch, client_factory):
    """After POST /api/geometry restarts the simulated rover, /robot_description and the URL carry
    the edited rover's URDF, to a client subscribed before the change and to a new one."""
    edited = {"steer_limits_deg": [[-45.0, 45.0]] * 4, "lx": 0.5, "ly": 0.3}
    server = launch("--foxglove-port", "0")
    try:
        before = client_factory(server)
        before.subscribe({1: "/robot_description"})

        def next_urdf(client: FoxgloveClient) -> str:
            channel = client.channels["/robot_description"]
            _, _, payload = client.data()
            return generate_dynamic(channel["schemaName"], channel["schema"])[channel["schemaName"]](payload).data

        assert next_urdf(before) == generate_urdf(RoverGeometry.archimede())
        with server.client() as http:
            assert http.post("api/geometry", json=edited).status_code == 200
            served = http.get("api/robot_description").text
        base = RoverGeometry.archimede()
        assert served == generate_urdf(whatif_geometry(base, edited["steer_limits_deg"], edited["lx"], edited["ly"]))
        end = time.monotonic() + DEADLINE
        while (urdf := next_urdf(before)) != served:
            assert time.monotonic() < end, "the subscribed client never got the edited rover's URDF"
        after = client_factory(server)
        after.subscribe({1: "/robot_description"})
        assert next_urdf(after) == served == urdf
    finally:
        server.stop()


def test_the_urdf_is_served_at_a_url_behind_the_guard(fox):
    """For Foxglove's URDF layer with source URL: GET /api/robot_description, the same text as
    /robot_description; a request naming a foreign Host (DNS rebinding) gets nothing."""
    with fox.client() as http:
        served = http.get("api/robot_description")
        rebound = http.get("api/robot_description", headers={"Host": "evil.example"})
    assert served.status_code == 200 and served.headers["content-type"].startswith("application/xml")
    assert served.text == generate_urdf(RoverGeometry.archimede())
    assert rebound.status_code == 403 and "<robot" not in rebound.text


def test_a_busy_foxglove_port_is_one_line_and_exit_status_1():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        done = subprocess.run(
            [sys.executable, "-m", "app.cli", "serve", "--port", "0", "--foxglove-port", str(taken.getsockname()[1])],
            capture_output=True, text=True, timeout=120,
        )
    assert done.returncode == 1
    assert "cannot bind the Foxglove port" in done.stderr and "Traceback" not in done.stderr
