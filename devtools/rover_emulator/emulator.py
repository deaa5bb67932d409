"""A rosbridge v2 emulator with a fake Archimede behind it, for tests and demos (not rosbridge).

    python -m devtools.rover_emulator --port 9090 [--control-port 9091] [--ros-version 2]

(from a checkout: devtools/ is not in the wheel) prints one JSON line {"url", "port",
"control_port"} and serves until interrupted (devtools.rover_emulator.cli).

Protocol (as rosbridge_server does it): advertise / unadvertise, publish (missing fields take
defaults, unknown or wrongly typed fields are refused), subscribe / unsubscribe with
throttle_rate [ms] and queue_length, call_service -> service_response, set_level, and `status`
messages (level error by default) for bad JSON, unknown ops, bad type strings, type conflicts,
unknown topics and services. ROS 1 mode wants pkg/Type and {secs, nsecs}; ROS 2 mode also takes
pkg/msg/Type and uses {sec, nanosec}.

The fake rover (rover.FakeRover) speaks the AUTHORS' conventions (ROVER_MODEL.md §9),
written down there and not imported from the client: joints Archimede_{fl,fr,bl,br}_{steer,drive}_joint
published in motor order BR, FR, BL, FL, right-side drive joints sign-inverted, mode names as the
authors spell them. It takes /Archimede/cmd_vel through a model of the authors' onboard
kinematics node (which homes the steering on a zero twist and publishes its goals on
cmd_vel_motors at 10 Hz), or servo goals on cmd_vel_motors from a client (robot4ws_msgs/
Dynamixel_parameters1; `onboard_kinematics=False` stops the node). The steering slews at the
servos' rate limit; the body moves by the actual steering and wheel speeds. It stops by itself
when no command arrived for command_timeout_s (0.5 s), drops TwistStamped commands older than
that, and latches on an optional std_msgs/Bool e-stop topic.

Faults (link.FaultyLink): freeze, delay, slow consumer, drop, restart; plus corrupt
telemetry and raw injected frames. Use them from Python (RosbridgeEmulator methods) or over the
control port: one JSON object per line, e.g. {"cmd": "freeze"}, answered by {"ok": true, ...}.

Everything the rover received is recorded with two times (time.monotonic()): `ingress`, when
the message left the client (the link's view), and `delivered`, when the rover got it; their
difference is how stale the command was on arrival.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from devtools.rover_emulator import schema
from devtools.rover_emulator.body import SERVO_SPEED
from devtools.rover_emulator.link import FaultyLink
from devtools.rover_emulator.rover import (
    AUTHORS_MODES,
    CORRUPTIONS,
    CommandUse,
    FakeRover,
    ModeCall,
    RoverSnapshot,
    ServoGoals,
)

__all__ = [
    "AUTHORS_MODES",
    "CORRUPTIONS",
    "CommandUse",
    "EmulatorConfig",
    "ModeCall",
    "Received",
    "RosbridgeEmulator",
    "RoverSnapshot",
    "ServoGoals",
    "serve_control",
]

#: The emulator's WebSocket server log. Faults make handshakes fail on purpose, which websockets
#: reports at ERROR with a traceback; only real trouble (CRITICAL) is worth showing.
_WS_LOG = logging.getLogger("devtools.rover_emulator.websockets")
#: Status levels in rosbridge's order; a client sees a status at or below its level.
_LEVELS = {"none": 0, "error": 1, "warning": 2, "info": 3}
_OPS = ("advertise", "unadvertise", "publish", "subscribe", "unsubscribe", "call_service", "set_level")


@dataclasses.dataclass(frozen=True)
class EmulatorConfig:
    """The emulated rover's interface. Times [s], rates [Hz]."""

    host: str = "127.0.0.1"
    port: int = 0
    ros_version: int = 1
    cmd_vel_topic: str = "/Archimede/cmd_vel"
    cmd_vel_type: str = "geometry_msgs/Twist"
    odom_topic: str = "/Archimede/odom"
    joint_states_topic: str = "/Archimede/joint_states"
    mocap_topic: str | None = None
    estop_topic: str | None = None
    mode_service: str = "/kinematic_mode"
    command_timeout_s: float = 0.5
    physics_hz: float = 100.0
    joint_states_hz: float = 50.0
    odom_hz: float = 20.0
    mocap_hz: float = 50.0
    initial_mode: str = "full_ackermann"
    #: The rover's odometry reads this fraction of the true distance, so truth != odometry.
    odom_scale: float = 0.98
    wheel_set: str = "low_grousers"
    #: The servo goal topic (robot4ws_msgs/Dynamixel_parameters1), written by the node or a client.
    servo_topic: str = "/cmd_vel_motors"
    #: Run the authors' onboard kinematics node (cmd_vel subscriber, kinematic_mode service,
    #: cmd_vel_motors publisher at onboard_hz). False: only a client's servo goals move the rover.
    onboard_kinematics: bool = True
    onboard_hz: float = 10.0
    #: Steering slew limit [rad/s]: the XM430-W350's no-load speed at 12 V.
    steer_rate: float = SERVO_SPEED
    #: Drive-wheel acceleration limit [rad/s^2]; None: the wheels follow their goal at once.
    wheel_accel: float | None = None

    def __post_init__(self) -> None:
        if self.ros_version not in (1, 2):
            raise ValueError(f"ros_version must be 1 or 2, got {self.ros_version}")
        if self.initial_mode not in AUTHORS_MODES:
            raise ValueError(f"initial_mode {self.initial_mode!r} is not one of {sorted(AUTHORS_MODES)}")
        for name in ("command_timeout_s", "onboard_hz", "steer_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.wheel_accel is not None and not self.wheel_accel > 0:
            raise ValueError(f"wheel_accel must be > 0 rad/s^2 or None (instant), got {self.wheel_accel}")


@dataclasses.dataclass(frozen=True)
class Received:
    """One message a client sent, as the rover side got it."""

    conn: int
    op: str
    name: str | None  # topic or service
    msg: Any  # publish msg / call_service args / the whole op otherwise
    ingress: float  # left the client [monotonic s]
    delivered: float  # reached the rover [monotonic s]

    @property
    def age(self) -> float:
        """How old the message was when the rover got it [s]."""
        return self.delivered - self.ingress


@dataclasses.dataclass(frozen=True)
class StatusSent:
    conn: int
    level: str
    msg: str
    id: str | None
    t: float


@dataclasses.dataclass(frozen=True)
class Sent:
    """The bridge decided to send a message on topic to client conn at t [monotonic s]."""

    conn: int
    topic: str
    t: float


class _Subscription:
    """rosbridge's message handlers: plain, throttled (drops), or queued (keeps the newest)."""

    def __init__(self, client: _Client, topic: str, throttle_ms: int, queue_length: int, wire_topic: str) -> None:
        self.client = client
        self.topic = topic
        #: The topic as the client spelled it: rosbridge's outgoing publish ops carry that string.
        self.wire_topic = wire_topic
        self.throttle = throttle_ms / 1000.0
        self.queue: collections.deque[str] = collections.deque(maxlen=max(queue_length, 1))
        self.queued = queue_length > 0
        self.last_sent = -math.inf
        self.wake = asyncio.Event()
        self.task = asyncio.create_task(self._drain()) if self.queued else None

    def offer(self, text: str) -> None:
        if self.queued:
            self.queue.append(text)
            self.wake.set()
            return
        now = time.monotonic()
        if self.throttle and now - self.last_sent < self.throttle:
            return
        self.last_sent = now
        self.client.record_sent(self.topic, now)
        self.client.post(text)

    async def _drain(self) -> None:
        while True:
            while not self.queue:
                self.wake.clear()
                await self.wake.wait()
            text = self.queue.popleft()
            self.client.record_sent(self.topic, time.monotonic())
            await self.client.send_now(text)
            await asyncio.sleep(self.throttle)  # throttle_rate is a wait by definition

    def close(self) -> None:
        if self.task is not None:
            self.task.cancel()


class _Client:
    """One WebSocket client of the emulated rosbridge."""

    def __init__(self, server: _Bridge, ws: ServerConnection, conn: int) -> None:
        self.server = server
        self.ws = ws
        self.conn = conn
        self.level = "error"
        self.advertised: dict[str, str] = {}
        self.subscriptions: dict[str, _Subscription] = {}
        self.outbox: asyncio.Queue[str] = asyncio.Queue()
        self.writer = asyncio.create_task(self._write())

    def post(self, text: str) -> None:
        """Queue a frame for this client (unbounded, as rosbridge's own write buffer)."""
        self.outbox.put_nowait(text)

    def record_sent(self, topic: str, t: float) -> None:
        """The bridge decided to send a message on topic to this client at t."""
        self.server.emulator._record_sent(Sent(self.conn, topic, t))

    async def send_now(self, text: str) -> None:
        with contextlib.suppress(ConnectionClosed):
            await self.ws.send(text)

    async def _write(self) -> None:
        while True:
            await self.send_now(await self.outbox.get())

    def status(self, level: str, msg: str, op_id: Any) -> None:
        if _LEVELS[level] > _LEVELS[self.level]:
            return
        out: dict[str, Any] = {"op": "status", "level": level, "msg": msg}
        if isinstance(op_id, str):
            out["id"] = op_id
        self.server.emulator._record_status(StatusSent(self.conn, level, msg, out.get("id"), time.monotonic()))
        self.post(json.dumps(out))

    def close(self) -> None:
        for sub in self.subscriptions.values():
            sub.close()
        self.writer.cancel()


class _Bridge:
    """The rosbridge side: topic graph, clients, op handling."""

    def __init__(self, emulator: RosbridgeEmulator) -> None:
        self.emulator = emulator
        self.cfg = emulator.config
        self.clients: dict[int, _Client] = {}
        self._next_conn = 1
        #: topic -> canonical type; the rover's own topics are known from the start
        self.rover_topics: dict[str, str] = {}
        #: topic -> rover handler(msg, delivered)
        self.rover_inputs: dict[str, Callable[[dict[str, Any], float], None]] = {}
        #: service -> (canonical type, handler(request) -> response)
        self.services: dict[str, tuple[str, Callable[[dict[str, Any]], dict[str, Any]]]] = {}

    def topic_type(self, topic: str) -> str | None:
        if topic in self.rover_topics:
            return self.rover_topics[topic]
        for client in self.clients.values():
            if topic in client.advertised:
                return client.advertised[topic]
        return None

    async def handle(self, ws: ServerConnection) -> None:
        conn = self._next_conn
        self._next_conn += 1
        client = _Client(self, ws, conn)
        self.clients[conn] = client
        peer_port = ws.remote_address[1] if ws.remote_address else -1
        try:
            async for raw in ws:
                delivered = time.monotonic()
                ingress = self.emulator.link.pop_ingress(peer_port) if self.emulator.link else None
                self._handle_frame(client, raw, delivered if ingress is None else ingress, delivered)
        except ConnectionClosed:
            pass
        finally:
            client.close()
            del self.clients[conn]

    def _handle_frame(self, client: _Client, raw: str | bytes, ingress: float, delivered: float) -> None:
        if isinstance(raw, bytes):
            raw = raw.decode("utf-8", "replace")
        try:
            message = json.loads(raw)
        except ValueError as exc:
            self.emulator._record(Received(client.conn, "<malformed>", None, raw[:200], ingress, delivered))
            client.status("error", f"Unable to decode JSON message: {exc}", None)
            return
        if not isinstance(message, dict) or "op" not in message:
            self.emulator._record(Received(client.conn, "<malformed>", None, message, ingress, delivered))
            client.status(
                "error",
                f"Received a message without an op. All messages require 'op' field with value one of: {list(_OPS)}",
                None,
            )
            return
        op, op_id = message["op"], message.get("id")
        name = message.get("topic", message.get("service"))
        payload = message.get("msg") if op == "publish" else message.get("args") if op == "call_service" else message
        topic_or_service = name if isinstance(name, str) else None
        self.emulator._record(Received(client.conn, str(op), topic_or_service, payload, ingress, delivered))
        handler = getattr(self, f"_op_{op}", None) if op in _OPS else None
        if handler is None:
            client.status("error", f"Unknown operation: {op}. Allowed operations: {list(_OPS)}", op_id)
            return
        try:
            handler(client, message, delivered)
        except schema.SchemaError as exc:
            client.status("error", f"{op}: {exc}", op_id)

    def _op_set_level(self, client: _Client, message: dict[str, Any], _: float) -> None:
        level = message.get("level")
        if level not in _LEVELS:
            raise schema.SchemaError(f"level must be one of {list(_LEVELS)}, got {level!r}")
        client.level = level

    def _op_advertise(self, client: _Client, message: dict[str, Any], _: float) -> None:
        topic = schema.resolve(message.get("topic"))
        wanted = schema.canonical_type(message.get("type"), self.cfg.ros_version)
        known = self.topic_type(topic)
        if known is not None and known != wanted:
            raise schema.SchemaError(
                f"Tried to register topic {topic} with type {wanted} but it is already established with type {known}"
            )
        client.advertised[topic] = wanted

    def _op_unadvertise(self, client: _Client, message: dict[str, Any], _: float) -> None:
        client.advertised.pop(schema.resolve(message.get("topic")), None)

    def _op_publish(self, client: _Client, message: dict[str, Any], delivered: float) -> None:
        topic = schema.resolve(message.get("topic"))
        type_name = client.advertised.get(topic) or self.topic_type(topic)
        if type_name is None:
            raise schema.SchemaError(f"Cannot infer topic type for topic {topic} as it is not yet advertised")
        msg = schema.populate(type_name, message.get("msg", {}), self.cfg.ros_version)
        rover_input = self.rover_inputs.get(topic)
        if rover_input is not None:
            rover_input(msg, delivered)
        self.fan_out(topic, msg)

    def _op_subscribe(self, client: _Client, message: dict[str, Any], _: float) -> None:
        topic = schema.resolve(message.get("topic"))
        known = self.topic_type(topic)
        if message.get("type") is not None:
            wanted = schema.canonical_type(message["type"], self.cfg.ros_version)
            if known is not None and known != wanted:
                raise schema.SchemaError(
                    f"Tried to subscribe to topic {topic} with type {wanted} "
                    f"but it is already established with type {known}"
                )
        elif known is None:
            raise schema.SchemaError(f"Cannot infer topic type for topic {topic} as it is not yet advertised")
        compression = message.get("compression", "none")
        if compression not in (None, "none"):
            client.status("warning", f"compression {compression!r} is not supported; sending JSON", message.get("id"))
        throttle, queue_length = message.get("throttle_rate", 0), message.get("queue_length", 0)
        for key, value in (("throttle_rate", throttle), ("queue_length", queue_length)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise schema.SchemaError(f"{key} must be a non-negative integer, got {value!r}")
        old = client.subscriptions.pop(topic, None)
        if old is not None:
            old.close()
        client.subscriptions[topic] = _Subscription(client, topic, throttle, queue_length, message["topic"])

    def _op_unsubscribe(self, client: _Client, message: dict[str, Any], _: float) -> None:
        sub = client.subscriptions.pop(schema.resolve(message.get("topic")), None)
        if sub is not None:
            sub.close()

    def _op_call_service(self, client: _Client, message: dict[str, Any], _: float) -> None:
        op_id = message.get("id")
        service = schema.resolve(message.get("service"))
        entry = self.services.get(service)

        def fail(text: str) -> None:
            client.status("error", text, op_id)
            out = {"op": "service_response", "service": service, "values": text, "result": False}
            if op_id is not None:
                out["id"] = op_id
            client.post(json.dumps(out))

        if entry is None:
            fail(f"Service {service} does not exist")
            return
        type_name, handler = entry
        try:
            if message.get("type") is not None:
                asked = schema.canonical_type(message["type"], self.cfg.ros_version, kind="srv")
                if asked != type_name:
                    raise schema.SchemaError(f"service {service} has type {type_name}, not {asked}")
            request_fields, _response = schema.SERVICES[type_name]
            request = schema.populate_fields(request_fields, message.get("args", {}), self.cfg.ros_version, type_name)
        except schema.SchemaError as exc:
            fail(str(exc))
            return
        out = {"op": "service_response", "service": service, "values": handler(request), "result": True}
        if op_id is not None:
            out["id"] = op_id
        client.post(json.dumps(out))

    def fan_out(self, topic: str, msg: dict[str, Any], text: str | None = None) -> None:
        """Send a message to every client subscribed to topic (rosbridge's outgoing publish)."""
        subs = [c.subscriptions[topic] for c in self.clients.values() if topic in c.subscriptions]
        if not subs:
            return
        if text is None:
            text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for sub in subs:
            if sub.wire_topic == topic:
                sub.offer(text)
            else:
                sub.offer(json.dumps({"op": "publish", "topic": sub.wire_topic, "msg": msg}))


class RosbridgeEmulator:
    """The emulator. `start()` runs it on its own thread and event loop; every method is
    thread-safe. Also usable on a caller's loop via `await start_async()` / `await stop_async()`.
    """

    def __init__(self, config: EmulatorConfig | None = None) -> None:
        self.config = config or EmulatorConfig()
        self.link: FaultyLink | None = None
        self._lock = threading.Lock()
        self._received: list[Received] = []
        self._statuses: list[StatusSent] = []
        self._sent: list[Sent] = []
        self._uses: list[CommandUse] = []
        self._servo_goals: list[ServoGoals] = []
        self._mode_calls: list[ModeCall] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._bridge: _Bridge | None = None
        self._rover: FakeRover | None = None
        self._server: Any = None
        self._tasks: list[asyncio.Task[Any]] = []

    # ---- lifecycle ---------------------------------------------------------------------------

    async def start_async(self) -> int:
        """Start on the running loop; returns the public (fault-injectable) port."""
        self._loop = asyncio.get_running_loop()
        _WS_LOG.setLevel(logging.CRITICAL)
        self._bridge = _Bridge(self)
        self._rover = FakeRover(self, self._bridge)
        self._server = await serve(
            self._bridge.handle,
            "127.0.0.1",
            0,
            compression=None,
            ping_interval=None,
            max_queue=None,
            logger=_WS_LOG,
        )
        upstream = self._server.sockets[0].getsockname()[1]
        self.link = FaultyLink(upstream, host=self.config.host, port=self.config.port)
        port = await self.link.start()
        self._tasks.append(asyncio.create_task(self._rover.run()))
        return port

    async def stop_async(self) -> None:
        for task in self._tasks:
            task.cancel()
        if self.link is not None:
            await self.link.close()
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                async with asyncio.timeout(2.0):
                    await self._server.wait_closed()

    def start(self) -> RosbridgeEmulator:
        """Run on a background thread; returns once the port is open."""
        if self._thread is not None:
            return self
        ready = threading.Event()
        failure: list[BaseException] = []
        loop = asyncio.new_event_loop()

        def run() -> None:
            asyncio.set_event_loop(loop)
            try:
                loop.run_until_complete(self.start_async())
            except BaseException as exc:  # reported to the caller of start()
                failure.append(exc)
                ready.set()
                return
            ready.set()
            loop.run_forever()
            loop.run_until_complete(self.stop_async())
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.close()

        self._thread = threading.Thread(target=run, name="rosbridge-emulator", daemon=True)
        self._thread.start()
        ready.wait(10.0)
        if failure:
            raise failure[0]
        return self

    def stop(self) -> None:
        if self._thread is None or self._loop is None:
            return
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)
        self._thread = None

    def __enter__(self) -> RosbridgeEmulator:
        return self.start()

    def __exit__(self, *_: Any) -> None:
        self.stop()

    @property
    def port(self) -> int:
        if self.link is None:
            raise RuntimeError("emulator not started; call start() first")
        return self.link.port

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def _call(self, fn: Callable[[], Any]) -> Any:
        """Run fn on the emulator loop and return its result (awaiting it if a coroutine)."""
        if self._loop is None:
            raise RuntimeError("emulator not started; call start() first")

        async def wrapper() -> Any:
            result = fn()
            if asyncio.iscoroutine(result):
                result = await result
            return result

        if self._thread is None:  # running on the caller's loop
            return fn()
        return asyncio.run_coroutine_threadsafe(wrapper(), self._loop).result(10.0)

    # ---- faults ------------------------------------------------------------------------------

    def freeze(self) -> None:
        """Partition the link: TCP stays open, nothing flows either way, bytes are held."""
        self._call(lambda: self._link().set_frozen(True))

    def unfreeze(self) -> None:
        self._call(lambda: self._link().set_frozen(False))

    def set_delay(self, seconds: float) -> None:
        """Add one-way latency [s] in both directions (0 removes it)."""
        self._call(lambda: self._link().set_delay(seconds))

    def set_slow_consumer(self, bytes_per_s: float | None) -> None:
        """The rover reads client bytes at this rate [bytes/s] (None: full speed)."""
        self._call(lambda: self._link().set_slow(bytes_per_s))

    def drop(self) -> None:
        """Reset every client connection now."""
        self._call(lambda: self._link().drop())

    def restart(self, down_for: float = 0.5, reboot_rover: bool = False) -> None:
        """Restart rosbridge: connections reset, port closed for down_for [s], then back.

        Returns at once; poll `listening` to see it come back. The fake rover keeps running
        unless reboot_rover, which also forgets its e-stop latch, command and mode.
        """

        def go() -> None:
            if reboot_rover:
                self._rover_().reboot()
            asyncio.ensure_future(self._link().restart(down_for))

        self._call(go)

    @property
    def listening(self) -> bool:
        return bool(self._call(lambda: self._link().listening))

    def corrupt_telemetry(self, kind: str | None) -> None:
        """Make the rover publish malformed joint_states (one of CORRUPTIONS), or None to stop."""
        if kind is not None and kind not in CORRUPTIONS:
            raise ValueError(f"corruption {kind!r} is not one of {CORRUPTIONS}")
        self._call(lambda: setattr(self._rover_(), "corruption", kind))

    def inject(self, text: str) -> int:
        """Send a raw text frame to every connected client; returns how many got it."""

        def go() -> int:
            clients = list(self._bridge_().clients.values())
            for client in clients:
                client.post(text)
            return len(clients)

        return int(self._call(go))

    def joint_states_message(self) -> Any:
        """The joint_states message the rover would publish now (corruption included)."""
        return self._call(lambda: self._rover_().joint_states())

    def publish_as_rover(self, topic: str, msg: Any) -> None:
        """Publish an arbitrary message (no validation) on a topic, as the rover's side."""
        name = schema.resolve(topic)
        text = json.dumps({"op": "publish", "topic": name, "msg": msg})
        self._call(lambda: self._bridge_().fan_out(name, msg, text))

    # ---- inspection --------------------------------------------------------------------------

    def rover(self) -> RoverSnapshot:
        return self._call(lambda: self._rover_().snapshot(time.monotonic()))

    def set_rover_pose(self, x: float, y: float, yaw: float) -> None:
        """Teleport the fake rover (true pose and odometry) [m, m, rad]."""

        def go() -> None:
            self._rover_().pose[:] = (x, y, yaw)
            self._rover_().odom_pose[:] = (x, y, yaw)

        self._call(go)

    def connections(self) -> int:
        return int(self._call(lambda: len(self._bridge_().clients)))

    def received(self, op: str | None = None, name: str | None = None) -> list[Received]:
        with self._lock:
            items = list(self._received)
        return [r for r in items if (op is None or r.op == op) and (name is None or r.name == name)]

    def commands(self) -> list[Received]:
        """Every cmd_vel publish that reached the rover (accepted or not)."""
        return self.received("publish", self.config.cmd_vel_topic)

    def command_uses(self) -> list[CommandUse]:
        with self._lock:
            return list(self._uses)

    def servo_commands(self) -> list[Received]:
        """Every servo-goal publish (cmd_vel_motors) a client sent that reached the rover."""
        topic = schema.resolve(self.config.servo_topic)
        return [r for r in self.received("publish") if r.name and schema.resolve(r.name) == topic]

    def servo_goals(self, source: str | None = None) -> list[ServoGoals]:
        """Goals that reached the servos, oldest first: source "onboard" (the kinematics node's
        10 Hz output), "client", or None for both."""
        with self._lock:
            return [g for g in self._servo_goals if source is None or g.source == source]

    def mode_calls(self) -> list[ModeCall]:
        """Every kinematic_mode call the rover handled, with its true state at the time."""
        with self._lock:
            return list(self._mode_calls)

    def statuses(self) -> list[StatusSent]:
        with self._lock:
            return list(self._statuses)

    def sent(self, topic: str | None = None) -> list[Sent]:
        with self._lock:
            return [s for s in self._sent if topic is None or s.topic == topic]

    def clear_records(self) -> None:
        with self._lock:
            self._received.clear()
            self._statuses.clear()
            self._sent.clear()
            self._uses.clear()
            self._servo_goals.clear()
            self._mode_calls.clear()

    def _record(self, item: Received) -> None:
        with self._lock:
            self._received.append(item)

    def _record_status(self, item: StatusSent) -> None:
        with self._lock:
            self._statuses.append(item)

    def _record_sent(self, item: Sent) -> None:
        with self._lock:
            self._sent.append(item)

    def _record_use(self, item: CommandUse) -> None:
        with self._lock:
            self._uses.append(item)

    def _record_servo_goals(self, item: ServoGoals) -> None:
        with self._lock:
            self._servo_goals.append(item)

    def _record_mode_call(self, item: ModeCall) -> None:
        with self._lock:
            self._mode_calls.append(item)

    def _link(self) -> FaultyLink:
        if self.link is None:
            raise RuntimeError("emulator not started")
        return self.link

    def _bridge_(self) -> _Bridge:
        if self._bridge is None:
            raise RuntimeError("emulator not started")
        return self._bridge

    def _rover_(self) -> FakeRover:
        if self._rover is None:
            raise RuntimeError("emulator not started")
        return self._rover


# ---- control port ----------------------------------------------------------------------------


def _control(emulator: RosbridgeEmulator, request: dict[str, Any]) -> dict[str, Any]:
    """One control-port request -> reply. Runs on the emulator's loop."""
    cmd = request.get("cmd")
    link = emulator._link()
    if cmd == "freeze":
        link.set_frozen(True)
    elif cmd == "unfreeze":
        link.set_frozen(False)
    elif cmd == "delay":
        link.set_delay(float(request.get("seconds", 0.0)))
    elif cmd == "slow":
        rate = request.get("bytes_per_s")
        link.set_slow(None if rate is None else float(rate))
    elif cmd == "drop":
        link.drop()
    elif cmd == "restart":
        asyncio.ensure_future(link.restart(float(request.get("down_for", 0.5))))
    elif cmd == "corrupt":
        kind = request.get("kind")
        if kind is not None and kind not in CORRUPTIONS:
            raise ValueError(f"kind must be one of {CORRUPTIONS} or null, got {kind!r}")
        emulator._rover_().corruption = kind
    elif cmd == "inject":
        for client in emulator._bridge_().clients.values():
            client.post(str(request.get("text", "")))
    elif cmd == "state":
        return {"ok": True, "rover": dataclasses.asdict(emulator._rover_().snapshot(time.monotonic()))}
    elif cmd == "commands":
        uses = emulator.command_uses()
        return {"ok": True, "commands": [dataclasses.asdict(u) for u in uses[-int(request.get("last", 50)) :]]}
    elif cmd == "servo_goals":
        goals = emulator.servo_goals(request.get("source"))
        return {"ok": True, "servo_goals": [dataclasses.asdict(g) for g in goals[-int(request.get("last", 50)) :]]}
    elif cmd == "mode_calls":
        return {"ok": True, "mode_calls": [dataclasses.asdict(c) for c in emulator.mode_calls()]}
    else:
        raise ValueError(
            f"unknown cmd {cmd!r}; use freeze, unfreeze, delay, slow, drop, restart, corrupt, inject, state, "
            "commands, servo_goals, mode_calls"
        )
    return {"ok": True}


async def serve_control(emulator: RosbridgeEmulator, port: int) -> asyncio.Server:
    """The control port on 127.0.0.1:port (0: any free port), on the running loop: one JSON
    request per line, one JSON reply per line."""

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        with contextlib.suppress(OSError):
            while line := await reader.readline():
                try:
                    request = json.loads(line)
                    if not isinstance(request, dict):
                        raise ValueError("a control request is one JSON object per line")
                    reply = _control(emulator, request)
                except (ValueError, TypeError) as exc:
                    reply = {"ok": False, "error": str(exc)}
                writer.write((json.dumps(reply) + "\n").encode())
                await writer.drain()
        writer.close()

    return await asyncio.start_server(handle, "127.0.0.1", port, reuse_address=True)
