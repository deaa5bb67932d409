"""The recording's channels, live: a private Foxglove SDK server on 127.0.0.1 and the thread that
publishes the control loop's states on it.

The channels are the recording's own (recording.schemas.channel_specs) and every payload comes
from the recording's builders: the states' messages from recording.encoders.StateEncoders, the
ICR picture (/archimede/regions) from recording.scene.SceneStream, the URDF
(/robot_description) from recording.scene.robot_description. A live session and its MCAP file
hold the same topics, schemas and bytes, so a Foxglove layout made on one opens the other.

The control loop only hands over a reference: its tick hook stores the latest RoverState once per
publishing period (`due` is the hook's `wanted` check, so the other ticks build no state) and
wakes the thread, which encodes and logs. A slow encoder loses intermediate states, never the
loop's time; with no subscriber at all nothing is encoded. The SDK keeps no last message for a
client that subscribes later, so a new subscription to /robot_description gets the URDF, and one
to /archimede/regions the whole picture, with the next wake-up (the server listener below).

Log times [ns]: the wall clock at the feed's first state plus RoverState.time, as a recording
stamps them. Cost: about 0.2 ms to encode one state (measured), so 0.6 % of a core at 30 Hz.
"""

from __future__ import annotations

import logging
import threading
import time

import foxglove
from foxglove.websocket import ServerListener

from backend.state import RoverState
from kinematics import RoverGeometry
from recording.encoders import StateEncoders
from recording.scene import SceneStream, robot_description
from recording.schemas import REGIONS_TOPIC, ROBOT_DESCRIPTION_TOPIC, channel_specs

log = logging.getLogger(__name__)

#: How long stop() waits for the publishing thread [s].
STOP_TIMEOUT = 2.0


class LiveFeed:
    """Publishes RoverStates at `rate_hz` [Hz] on a Foxglove SDK server bound to 127.0.0.1 on a
    free port (`port` once started). The server has no client publishing: commands go through
    the relay (app.foxglove_live.relay), never to this port."""

    def __init__(self, geometry: RoverGeometry, rate_hz: float, name: str = "Archimede teleop") -> None:
        if not (isinstance(rate_hz, (int, float)) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number [Hz], got {rate_hz!r}")
        self._period = 1.0 / rate_hz
        self._name = name
        self.geometry = geometry
        self._encoders = StateEncoders(geometry)
        self._scene = SceneStream(geometry)
        self._description = robot_description(geometry)
        self._new_geometry: RoverGeometry | None = None  # set by use_geometry, taken by the feed thread
        self._describe = threading.Event()  # a client subscribed to /robot_description
        self._redraw = threading.Event()  # a client subscribed to /archimede/regions
        self._context = foxglove.Context()  # our channels only, not the SDK's global ones
        self._channels: dict[str, foxglove.Channel] = {}
        self._server: foxglove.WebSocketServer | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._latest: RoverState | None = None  # written by the loop thread only
        self._last: RoverState | None = None  # the last one published (the feed thread's)
        self._next_due = 0.0  # monotonic [s]
        self._offset_ns: int | None = None
        self.published = 0  # states published so far

    @property
    def port(self) -> int | None:
        return None if self._server is None else self._server.port

    def start(self) -> None:
        for spec in channel_specs():
            schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
            self._channels[spec.topic] = foxglove.Channel(
                spec.topic, schema=schema, message_encoding=spec.message_encoding, context=self._context
            )
        self._server = foxglove.start_server(
            name=self._name, host="127.0.0.1", port=0, context=self._context, server_listener=_Subscriptions(self)
        )
        self._thread = threading.Thread(target=self._run, name="foxglove-feed", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(STOP_TIMEOUT)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        for channel in self._channels.values():
            channel.close()
        self._channels.clear()

    # -- the control loop's side: cheap, never blocks ------------------------------------------
    def due(self) -> bool:
        """The tick hook's `wanted`: True once per publishing period."""
        return time.monotonic() >= self._next_due

    def use_geometry(self, geometry: RoverGeometry) -> None:
        """Draw and describe a rover of `geometry` from the next state on (the simulated rover
        was restarted with an edited geometry); every subscriber gets the new picture and URDF."""
        self.geometry = geometry
        self._new_geometry = geometry
        self._wake.set()

    def offer(self, state: RoverState) -> None:
        """The tick hook: keep `state` as the latest and wake the publishing thread."""
        self._latest = state
        self._next_due = time.monotonic() + self._period
        self._wake.set()

    # -- the publishing thread -------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait()
            self._wake.clear()
            if self._stop.is_set():
                break
            geometry, self._new_geometry = self._new_geometry, None
            if geometry is not None:
                self._encoders = StateEncoders(geometry)
                self._scene = SceneStream(geometry)
                self._description = robot_description(geometry)
                self._describe.set()
            if self._describe.is_set():
                self._describe.clear()
                self._channels[ROBOT_DESCRIPTION_TOPIC].log(self._description, log_time=time.time_ns())
            if self._redraw.is_set():
                self._redraw.clear()
                self._scene.resend()
            state = self._latest
            if state is None or state is self._last:
                continue
            self._last = state
            try:
                self._publish(state)
            except Exception:  # a state that cannot be encoded must not end the feed
                log.exception("foxglove feed: could not publish a state")

    def _publish(self, state: RoverState) -> None:
        if self._offset_ns is None:
            self._offset_ns = time.time_ns() - round(state.time * 1e9)
        stamp_ns = self._offset_ns + round(state.time * 1e9)
        if not any(channel.has_sinks() for channel in self._channels.values()):
            return  # a new subscriber to the picture gets all of it (subscribed())
        picture = self._scene.update(state, stamp_ns)
        for topic, payload in self._encoders.messages(state, stamp_ns):
            self._channels[topic].log(payload, log_time=stamp_ns)
        if picture is not None:
            self._channels[REGIONS_TOPIC].log(picture, log_time=stamp_ns)
        self.published += 1

    def subscribed(self, topic: str) -> None:
        """A client subscribed to `topic` (any thread): send it what the SDK does not keep."""
        if topic == ROBOT_DESCRIPTION_TOPIC:
            self._describe.set()
        elif topic == REGIONS_TOPIC:
            self._redraw.set()
        else:
            return
        self._wake.set()


class _Subscriptions(ServerListener):
    """The SDK server's listener: tells the feed of new subscriptions; called on the SDK's
    threads, so it only sets flags. ServerListener's no-op methods answer the other events (the
    SDK logged an AttributeError at every unsubscribe without them)."""

    def __init__(self, feed: LiveFeed) -> None:
        self._feed = feed

    def on_subscribe(self, client, channel) -> None:
        self._feed.subscribed(channel.topic)
