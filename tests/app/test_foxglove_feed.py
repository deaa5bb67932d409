"""The live feed in-process: its private SDK server takes no client publishing, and what it sends
is byte for byte what a recording of the same state holds (recording.encoders)."""

from __future__ import annotations

import json
import math
import struct
import time

import pytest
import websockets.sync.client
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from app.foxglove_live.feed import LiveFeed
from kinematics import RoverGeometry
from recording.encoders import StateEncoders
from tests.recording.conftest import synthetic_state

DEADLINE = 20.0  # [s], a bound on waiting for a condition, met far sooner


@pytest.fixture
def feed():
    live = LiveFeed(RoverGeometry.archimede("low_grousers"), rate_hz=100.0)
    live.start()
    yield live
    live.stop()


def _connect(feed: LiveFeed, advertised: dict | None = None):
    """(socket, serverInfo, channel id by topic); `advertised` gets each topic's whole channel."""
    ws = websockets.sync.client.connect(f"ws://127.0.0.1:{feed.port}/", subprotocols=["foxglove.sdk.v1"], open_timeout=10)
    info = json.loads(ws.recv(timeout=DEADLINE))
    advertise = json.loads(ws.recv(timeout=DEADLINE))
    if advertised is not None:
        advertised.update({c["topic"]: c for c in advertise["channels"]})
    return ws, info, {c["topic"]: c["id"] for c in advertise["channels"]}


def _first_message(feed: LiveFeed, ws, channel_id: int, state_index: int) -> bytes:
    """Subscribe to one channel and offer the state until its message arrives; the message."""
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel_id}]}))
    end = time.monotonic() + DEADLINE
    while True:
        assert time.monotonic() < end, f"nothing on channel {channel_id} within {DEADLINE} s"
        # The subscription may land after a first state: offer equal copies until one arrives
        # (a new object each time, since the feed skips a state it has already published).
        feed.offer(synthetic_state(state_index))
        try:
            return ws.recv(timeout=0.1)
        except TimeoutError:
            continue


def test_the_private_server_takes_no_client_publishing(feed):
    ws, info, _ = _connect(feed)
    with ws:
        assert info["op"] == "serverInfo" and "clientPublish" not in info["capabilities"]


@pytest.mark.parametrize("topic", ["/archimede/drive", "/archimede/joint_states", "/tf", "/archimede/odom"])
def test_a_live_message_has_the_bytes_a_recording_of_the_state_holds(feed, topic):
    ws, _, channels = _connect(feed)
    with ws:
        message = _first_message(feed, ws, channels[topic], 7)
        _, subscription, log_time = struct.unpack_from("<BIQ", message)
        assert subscription == 1
        expected = dict(StateEncoders(RoverGeometry.archimede("low_grousers")).messages(synthetic_state(7), log_time))
        assert message[13:] == expected[topic]


def _decode(channel: dict, payload: bytes):
    """A payload decoded with the schema its channel advertises (not with our encoders)."""
    if channel["encoding"] == "json":
        return json.loads(payload)
    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"], data=channel["schema"].encode())
    return DecoderFactory().decoder_for(channel["encoding"], schema)(payload)


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


@pytest.mark.parametrize("topic", ["/archimede/drive", "/archimede/joint_states", "/tf", "/archimede/odom"])
def test_a_live_message_decodes_with_its_advertised_schema_to_the_state(feed, topic):
    state = synthetic_state(8)  # one with a ground truth
    advertised: dict = {}
    ws, _, channels = _connect(feed, advertised)
    with ws:
        decoded = _decode(advertised[topic], _first_message(feed, ws, channels[topic], 8)[13:])
    odometry = state.odometry_pose
    if topic == "/archimede/drive":
        assert (decoded["mode"], decoded["policy"], decoded["phase"]) == (state.mode, state.policy, state.phase)
    elif topic == "/archimede/joint_states":
        by_name = dict(zip(decoded.name, decoded.position, strict=False))
        steer = [by_name[name] for name in decoded.name if "steer" in name]
        assert steer == pytest.approx([w.steer for w in state.wheels], abs=1e-12)
        assert len(decoded.name) == len(decoded.position) >= 8
    elif topic == "/tf":
        frames = {t.child_frame_id: t for t in decoded.transforms}
        odo = frames["base_link_odometry"].transform
        assert (odo.translation.x, odo.translation.y) == pytest.approx(odometry[:2], abs=1e-12)
        assert _yaw(odo.rotation) == pytest.approx(odometry[2], abs=1e-9)
        assert frames["base_link"].transform.translation.z == pytest.approx(state.truth_pose[2], abs=1e-12)
    else:
        pose = decoded.pose.pose
        assert (pose.position.x, pose.position.y) == pytest.approx(odometry[:2], abs=1e-12)
        assert _yaw(pose.orientation) == pytest.approx(odometry[2], abs=1e-9)
        assert decoded.child_frame_id == "base_link"
