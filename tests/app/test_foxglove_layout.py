"""The repository's Foxglove layout (docs/foxglove/archimede_layout.json): it is what
app.foxglove_live.layout builds, and every topic it names is a channel the live server
advertises (the Teleop panel's: the one it takes client publishing on) and a channel of a
recording, where each message path resolves to a value in a decoded message."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from app.foxglove_live import COMMAND_TOPIC
from app.foxglove_live.layout import LAYOUT_PATH, layout_text
from recording import SessionRecorder
from tests.app.test_foxglove import FoxgloveClient, foxglove_port
from tests.recording.conftest import synthetic_state

ROOT = Path(__file__).resolve().parents[2]
#: Config keys whose value is a message path (a topic, then fields) or a topic.
PATH_KEYS = {"value", "xValuePath", "topicPath", "topic", "jointStatesTopic"}
_TOPIC = re.compile(r"^(/[A-Za-z0-9_/]+)(.*)$")


def _layout() -> dict:
    return json.loads((ROOT / LAYOUT_PATH).read_text())


def _paths(node, found: list[str]) -> list[str]:
    """Every message path or topic in a panel config (and the 3-D panel's topic settings keys)."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key in PATH_KEYS and isinstance(value, str):
                found.append(value)
            elif key == "topics" and isinstance(value, dict):
                found.extend(value)
            _paths(value, found)
    elif isinstance(node, list):
        for item in node:
            _paths(item, found)
    return found


def _split(path: str) -> tuple[str, list[str | int]]:
    """A message path as (topic, [field or index, ...]): "/a/b.c[2].d" -> ("/a/b", ["c", 2, "d"])."""
    match = _TOPIC.match(path)
    assert match, f"{path!r} does not start with a topic"
    topic, rest = match.groups()
    steps: list[str | int] = []
    for name, index in re.findall(r"\.([A-Za-z0-9_]+)|\[(\d+)\]", rest):
        steps.append(name if name else int(index))
    return topic, steps


def _resolve(message, steps: list[str | int]):
    for step in steps:
        if isinstance(step, int):
            message = message[step]
        elif isinstance(message, dict):
            message = message[step]
        else:
            message = getattr(message, step)
    return message


def _named() -> dict[str, list[str]]:
    """panel id -> the paths it names."""
    return {panel: _paths(config, []) for panel, config in _layout()["configById"].items()}


def test_the_checked_in_layout_is_the_built_one():
    assert (ROOT / LAYOUT_PATH).read_text() == layout_text(), "run `python -m app.foxglove_live.layout`"
    layout = _layout()
    ids = set(layout["configById"])
    leaves: list[str] = []

    def walk(node):
        if isinstance(node, str):
            leaves.append(node)
        else:
            walk(node["first"])
            walk(node["second"])

    walk(layout["layout"])
    assert sorted(leaves) == sorted(ids)  # every panel placed once
    kinds = {panel.split("!")[0] for panel in ids}
    assert {"3D", "Plot", "Teleop", "RawMessages", "StateTransitions"} <= kinds


def test_the_teleop_panel_publishes_the_command_topic_and_the_3d_panel_shows_the_picture():
    panels = _layout()["configById"]
    teleop = panels["Teleop!cmd_vel"]
    assert teleop["topic"] == COMMAND_TOPIC and teleop["publishRate"] > 1 / 0.3  # beats the watchdog
    three_d = panels["3D!archimede"]
    urdf = next(layer for layer in three_d["layers"].values() if layer["layerId"] == "foxglove.Urdf")
    assert (urdf["sourceType"], urdf["topic"], urdf["controlMode"]) == ("topic", "/robot_description", "jointStates")
    assert three_d["topics"]["/archimede/regions"]["visible"] is True
    assert three_d["followTf"] == "base_link"


@pytest.fixture(scope="module")
def advertised(launch):
    server = launch("--foxglove-port", "0")
    try:
        client = FoxgloveClient(foxglove_port(server))
        try:
            yield set(client.channels), client.server_info
        finally:
            client.close()
    finally:
        server.stop()


def test_every_topic_the_layout_names_is_advertised_live(advertised):
    channels, server_info = advertised
    for panel, paths in _named().items():
        for path in paths:
            topic, _ = _split(path)
            if panel.startswith("Teleop!"):
                assert topic == COMMAND_TOPIC and "clientPublish" in server_info["capabilities"]
            else:
                assert topic in channels, f"{panel} names {topic}, which the live server does not advertise"


def test_every_path_the_layout_names_resolves_in_a_recording(tmp_path):
    recorder = SessionRecorder(tmp_path, fsync=False)
    recorder.start({"session": "sim"})
    for k in range(31):  # the last tick (even) has a truth, so the odometry error is a number
        assert recorder.record(synthetic_state(k))
    path = tmp_path / recorder.stop().name
    latest: dict[str, object] = {}
    with path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        topics = {channel.topic: channel for channel in reader.get_summary().channels.values()}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                latest[channel.topic] = json.loads(message.data)
            elif channel.message_encoding == "cdr":
                latest[channel.topic] = DecoderFactory().decoder_for("cdr", schema)(message.data)
            else:
                latest[channel.topic] = message.data
    for panel, paths in _named().items():
        if panel.startswith("Teleop!"):
            continue  # what a client publishes is not recorded under that name
        for named in paths:
            topic, steps = _split(named)
            assert topic in topics, f"{panel} names {topic}, which a recording does not hold"
            value = _resolve(latest[topic], steps)
            if steps and panel.startswith("Plot!"):
                assert isinstance(value, (int, float)), f"{named} is {value!r}, not a number to plot"
