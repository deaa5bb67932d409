"""Driving from Foxglove: a client's publishing on /cmd_vel (geometry_msgs/Twist, JSON or CDR, as
Foxglove's Teleop panel sends it) turned into drive requests under the web page's rules.

Each connection gets a CommandSession. The relay hands it the client's `advertise`,
`unadvertise` and binary publish frames (opcode 0x01, u32 channel id, payload) instead of the
SDK server, which has no client publishing: everything that can move the rover is decided here,
on the server, never by the client:

- the token, keep-alive and lease rules of every driving client (app.api.driving_client): a
  connection without the token (when one is set) may watch, not advertise or publish; any frame
  counts against the lease's silence timeout; closing the connection releases it. A Twist is
  ControlLoop.drive(), which takes a free lease or refuses while another client holds it (as
  POST /api/command);
- the watchdog: a Twist holds for the watchdog period (settings.control.watchdog_s) and no
  longer; the client cannot ask for more, so a client that stops publishing stops the rover;
- the e-stop and arming: ControlLoop.drive refuses while the e-stop is latched, and the loop's
  safety gate keeps an unarmed rover still, as for every other client;
- the numbers: finite, within the API's bounds (control.inputs.finite_twist), then the
  operator's speed limits. Only vx (linear.x), vy (linear.y) and wz (angular.z) exist for a
  planar rover; the other three components are ignored.

A refusal is a Foxglove `status` message (level error) naming the problem; the same refusal is
not repeated frame after frame until something else happens.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable

from app.api.driving_client import DrivingClient
from control import ControlLoop, EStopLatched
from control.lease import LeaseError
from recording.cdr import decode_twist

#: The topic a Foxglove client drives on (the Teleop panel's default).
COMMAND_TOPIC = "/cmd_vel"
#: The schema names a client may advertise it with (ROS 1 and ROS 2 spellings).
TWIST_SCHEMAS = frozenset({"geometry_msgs/Twist", "geometry_msgs/msg/Twist"})
#: Message encodings of the command channel.
ENCODINGS = ("json", "cdr")
#: Binary client opcode of a message on a client channel (Foxglove WebSocket protocol).
CLIENT_MESSAGE_DATA = 0x01
#: Status levels of the protocol's `status` message.
STATUS_WARNING, STATUS_ERROR = 1, 2

_HEADER = struct.Struct("<BI")


def _component(message: dict, part: str, axis: str) -> float:
    group = message.get(part, {})
    if not isinstance(group, dict):
        raise ValueError(f"{part} must be an object with x, y, z, got {group!r}")
    value = group.get(axis, 0.0)  # a missing field is zero, as in a ROS message
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{part}.{axis} must be a number, got {value!r}")
    try:
        return float(value)
    except OverflowError:  # a JSON integer of hundreds of digits
        raise ValueError(f"{part}.{axis} is out of range for a float, got an integer of {len(str(value))} digits") from None


def twist_from_json(payload: bytes) -> tuple[float, float, float]:
    """(vx [m/s], vy [m/s], wz [rad/s]) of a JSON geometry_msgs/Twist; ValueError if it is not one."""
    try:
        message = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"malformed JSON Twist: {error}") from None
    except RecursionError:  # past the parser's nesting limit: refused like any bad Twist
        raise ValueError("malformed JSON Twist: it nests too deeply to be parsed") from None
    if not isinstance(message, dict):
        raise ValueError("a JSON Twist must be an object with linear and angular")
    return _component(message, "linear", "x"), _component(message, "linear", "y"), _component(message, "angular", "z")


def twist_from_cdr(payload: bytes) -> tuple[float, float, float]:
    """(vx [m/s], vy [m/s], wz [rad/s]) of a CDR geometry_msgs/msg/Twist; ValueError if it is not one."""
    vx, vy, _vz, _wx, _wy, wz = decode_twist(payload)
    return vx, vy, wz


_DECODERS = {"json": twist_from_json, "cdr": twist_from_cdr}


class CommandSession(DrivingClient):
    """One Foxglove connection's command channels. `source` names it in the lease ("foxglove:N");
    `can_drive` says whether it presented the token (or none is needed); `reply(level, text)`
    sends the client a status message. Runs on the relay's event loop; ControlLoop's methods
    used here only take short locks."""

    def __init__(self, control: ControlLoop, source: str, can_drive: bool, reply: Callable[[int, str], None]) -> None:
        super().__init__(control, source, can_drive)
        self._reply = reply
        self._channels: dict[int, str] = {}  # client channel id -> message encoding
        self._last_problem: str | None = None

    def advertise(self, message: dict) -> None:
        """A client `advertise`: keep its command channels, refuse the others by name."""
        self.heard()
        channels = message.get("channels")
        if not isinstance(channels, list):
            self._refuse("advertise needs a list of channels")
            return
        for channel in channels:
            problem = self._channel_problem(channel)
            if problem is None:
                self._channels[channel["id"]] = channel["encoding"]
            else:
                self._refuse(problem)

    def unadvertise(self, message: dict) -> None:
        self.heard()
        ids = message.get("channelIds")
        for channel_id in ids if isinstance(ids, list) else ():
            self._channels.pop(channel_id, None)

    def publish(self, frame: bytes) -> None:
        """A binary client frame: opcode 0x01, u32 channel id, payload -> a drive request."""
        self.heard()
        if len(frame) < _HEADER.size or frame[0] != CLIENT_MESSAGE_DATA:
            self._refuse(f"binary opcode {frame[0] if frame else None!r} is not supported; publish with opcode 1")
            return
        _, channel_id = _HEADER.unpack_from(frame)
        encoding = self._channels.get(channel_id)
        if encoding is None:
            self._refuse(f"channel {channel_id} is not an advertised {COMMAND_TOPIC} channel; advertise it first")
            return
        try:
            twist = _DECODERS[encoding](frame[_HEADER.size :])
            if not all(math.isfinite(v) for v in twist):
                raise ValueError(f"the Twist must be finite, got {list(twist)}")
            self.control.drive(twist, self.source)
        except (LeaseError, EStopLatched, ValueError) as error:
            self._refuse(str(error))
        else:
            self._last_problem = None

    def _channel_problem(self, channel: object) -> str | None:
        if not isinstance(channel, dict) or not isinstance(channel.get("id"), int) or isinstance(channel.get("id"), bool):
            return "each advertised channel needs an integer id, a topic, an encoding and a schemaName"
        topic = channel.get("topic")
        if topic != COMMAND_TOPIC:
            return f"topic {topic!r} cannot be published here; drive on {COMMAND_TOPIC} (geometry_msgs/Twist)"
        if not self.can_drive:
            return f"publishing {COMMAND_TOPIC} needs the token: reconnect with ?token=<token>"
        if channel.get("schemaName") not in TWIST_SCHEMAS:
            return f"{COMMAND_TOPIC} takes geometry_msgs/Twist, not {channel.get('schemaName')!r}"
        if channel.get("encoding") not in ENCODINGS:
            return f"{COMMAND_TOPIC} takes encoding json or cdr, not {channel.get('encoding')!r}"
        return None

    def _refuse(self, problem: str) -> None:
        if problem != self._last_problem:
            self._last_problem = problem
            self._reply(STATUS_ERROR, problem)
