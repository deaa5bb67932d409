"""The live feed in-process: its private SDK server takes no client publishing, and what it sends
is byte for byte what a recording of the same state holds (recording.encoders)."""

from __future__ import annotations

import json
import struct
import time

import pytest
import websockets.sync.client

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


def _connect(feed: LiveFeed):
    ws = websockets.sync.client.connect(f"ws://127.0.0.1:{feed.port}/", subprotocols=["foxglove.sdk.v1"], open_timeout=10)
    info = json.loads(ws.recv(timeout=DEADLINE))
    advertise = json.loads(ws.recv(timeout=DEADLINE))
    return ws, info, {c["topic"]: c["id"] for c in advertise["channels"]}


def test_the_private_server_takes_no_client_publishing(feed):
    ws, info, _ = _connect(feed)
    with ws:
        assert info["op"] == "serverInfo" and "clientPublish" not in info["capabilities"]


@pytest.mark.parametrize("topic", ["/archimede/drive", "/archimede/joint_states", "/tf", "/archimede/odom"])
def test_a_live_message_is_the_recording_s_bytes(feed, topic):
    ws, _, channels = _connect(feed)
    with ws:
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels[topic]}]}))
        state = synthetic_state(7)
        end = time.monotonic() + DEADLINE
        message = None
        while message is None:
            assert time.monotonic() < end, f"nothing on {topic} within {DEADLINE} s"
            # The subscription may land after a first state: offer equal copies until one arrives
            # (a new object each time, since the feed skips a state it has already published).
            feed.offer(synthetic_state(7))
            try:
                message = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
        _, subscription, log_time = struct.unpack_from("<BIQ", message)
        assert subscription == 1
        expected = dict(StateEncoders(RoverGeometry.archimede("low_grousers")).messages(state, log_time))
        assert message[13:] == expected[topic]
