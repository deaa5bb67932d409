"""The Foxglove command path without a server: Twist decoding, the relay's serverInfo, and a
CommandSession against a recording stand-in of the control loop."""

from __future__ import annotations

import json
import math
import struct

import pytest

from app.foxglove_live.commands import CommandSession, twist_from_cdr, twist_from_json
from app.foxglove_live.relay import parse_frame, with_client_publish
from control import EStopLatched
from control.lease import LeaseError


class Control:
    """Records drive calls; `refusal` is raised by drive() when set."""

    def __init__(self) -> None:
        self.drives: list[tuple] = []
        self.released: list[str] = []
        self.refusal: Exception | None = None

    def drive(self, twist, source):
        if self.refusal is not None:
            raise self.refusal
        self.drives.append((tuple(twist), source))

    def keepalive(self, source):
        pass

    def release_control(self, source):
        self.released.append(source)
        return True


def session(can_drive: bool = True):
    replies: list[tuple[int, str]] = []
    control = Control()
    return CommandSession(control, "foxglove:1", can_drive, lambda level, text: replies.append((level, text))), control, replies


def frame(channel_id: int, payload: bytes) -> bytes:
    return struct.pack("<BI", 1, channel_id) + payload


def advertise(s: CommandSession, channel_id: int = 1, encoding: str = "json", **overrides) -> None:
    channel = {"id": channel_id, "topic": "/cmd_vel", "encoding": encoding, "schemaName": "geometry_msgs/Twist", **overrides}
    s.advertise({"op": "advertise", "channels": [channel]})


def test_json_twist_takes_linear_x_y_and_angular_z_and_missing_fields_are_zero():
    payload = json.dumps({"linear": {"x": 0.1, "y": -0.2, "z": 9.0}, "angular": {"x": 9.0, "z": 0.3}}).encode()
    assert twist_from_json(payload) == (0.1, -0.2, 0.3)
    assert twist_from_json(b"{}") == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("payload", "named"),
    [
        (b"[1, 2]", "must be an object"),
        (b"{nope", "malformed JSON"),
        (b'{"linear": 3}', "linear must be an object"),
        (b'{"linear": {"x": "fast"}}', "linear.x must be a number"),
        (b'{"linear": {"x": true}}', "linear.x must be a number"),
        (b"\xff", "malformed JSON"),
        (b'{"angular": {"z": 1' + b"0" * 400 + b"}}", "angular.z is out of range"),
        (b"[" * 60000, "nests too deeply"),
    ],
)
def test_a_json_twist_that_is_not_one_is_refused_by_name(payload, named):
    with pytest.raises(ValueError, match=named):
        twist_from_json(payload)


@pytest.mark.parametrize(
    ("text", "named"),
    [("[" * 60000, "nests too deeply"), ("{nope", "one JSON object"), ("[1]", "one JSON object")],
)
def test_a_text_frame_that_is_not_an_object_is_named(text, named):
    parsed, problem = parse_frame(text)
    assert parsed is None and named in problem
    assert parse_frame('{"op": "subscribe"}') == ({"op": "subscribe"}, None)


def test_a_deeply_nested_json_twist_is_one_status_and_does_not_drive():
    s, control, replies = session()
    advertise(s)
    s.publish(frame(1, b"[" * 60000))
    assert control.drives == [] and len(replies) == 1 and "nests too deeply" in replies[0][1]


def test_cdr_twist_is_six_doubles_after_the_encapsulation_header():
    assert twist_from_cdr(b"\x00\x01\x00\x00" + struct.pack("<6d", 0.1, 0.2, 0.0, 0.0, 0.0, -0.4)) == (0.1, 0.2, -0.4)
    with pytest.raises(ValueError, match="not a CDR"):
        twist_from_cdr(b"\x00\x01\x00\x00" + b"\x00" * 10)


def test_server_info_gains_client_publish_and_the_command_encodings():
    info = json.loads(with_client_publish(json.dumps({"op": "serverInfo", "capabilities": [], "supportedEncodings": []})))
    assert info["capabilities"] == ["clientPublish"] and info["supportedEncodings"] == ["json", "cdr"]
    other = json.dumps({"op": "advertise", "channels": []})
    assert with_client_publish(other) == other


def test_an_advertised_command_channel_drives_with_the_connection_s_name():
    s, control, replies = session()
    advertise(s, 4, "cdr", schemaName="geometry_msgs/msg/Twist")
    s.publish(frame(4, b"\x00\x01\x00\x00" + struct.pack("<6d", 0.2, 0.0, 0.0, 0.0, 0.0, 0.1)))
    assert control.drives == [((0.2, 0.0, 0.1), "foxglove:1")] and replies == []
    s.close()
    assert control.released == ["foxglove:1"]


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        ({"topic": "/other"}, "cannot be published here"),
        ({"schemaName": "std_msgs/String"}, "takes geometry_msgs/Twist"),
        ({"encoding": "protobuf"}, "takes encoding json or cdr"),
        ({"id": "seven"}, "integer id"),
    ],
)
def test_a_channel_other_than_a_twist_on_cmd_vel_is_refused(overrides, named):
    s, control, replies = session()
    advertise(s, **overrides)
    assert named in replies[-1][1]
    s.publish(frame(1, b"{}"))
    assert control.drives == [] and "not an advertised" in replies[-1][1]


def test_without_the_token_nothing_is_advertised():
    s, control, replies = session(can_drive=False)
    advertise(s)
    s.publish(frame(1, b'{"linear": {"x": 0.1}}'))
    assert control.drives == [] and "needs the token" in replies[0][1]


@pytest.mark.parametrize(
    "refusal", [LeaseError("ws:2", "drive"), EStopLatched("e-stop latched by 'ws:3'"), ValueError("out of range")]
)
def test_a_refused_drive_is_one_status_until_something_changes(refusal):
    s, control, replies = session()
    advertise(s)
    control.refusal = refusal
    for _ in range(5):
        s.publish(frame(1, b'{"linear": {"x": 0.1}}'))
    assert replies == [(2, str(refusal))]
    control.refusal = None
    s.publish(frame(1, b'{"linear": {"x": 0.1}}'))
    control.refusal = refusal
    s.publish(frame(1, b'{"linear": {"x": 0.1}}'))
    assert replies == [(2, str(refusal))] * 2


def test_a_non_finite_json_twist_never_drives():
    s, control, replies = session()
    advertise(s)
    s.publish(frame(1, b'{"linear": {"x": NaN}}'))
    assert control.drives == [] and "finite" in replies[-1][1]
    assert math.isnan(twist_from_json(b'{"linear": {"x": NaN}}')[0])


def test_an_unknown_binary_opcode_is_refused():
    s, control, replies = session()
    s.publish(b"\x02\x00\x00\x00\x00")
    assert "binary opcode 2" in replies[-1][1]
