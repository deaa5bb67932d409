"""RoverLinkBackend: the real rover behind the project's Backend interface, over rosbridge v2.

Threading: the asyncio client runs on its own thread and event loop. `send`, `latest`,
`status`, `arm`, `disarm`, `stop`, `estop`, `release_estop`, `reset` and `close` may be called
from any thread; they only touch lock-protected fields and wake the loop, which alone talks to
the socket.

Link states (backend.interface.LinkState):
    DISCONNECTED  before start() / after close()
    CONNECTING    connecting, or connected and waiting for the first joint_states
    CONNECTED     telemetry fresh; `armed` in the status says whether motion is allowed
    STALE         telemetry older than safety.stale_age_s, or round trip above max_rtt_s:
                  zero twists are sent instead of motion
    LOST          telemetry older than lost_age_s, no pong for lost_age_s, a motion command
                  not confirmed delivered within motion_confirm_timeout_s, or the socket
                  closed: the socket is reset (SO_LINGER 0, the kernel drops what it holds)
                  and the link reconnects with jittered backoff; it comes back DISARMED

Command paths (config command.path, rover_link.paths): "twist" sends WheelCommand.twist on
/Archimede/cmd_vel and the rover's onboard kinematics node steers (status().steering is
BODY_TWIST); "servos" sends the app's own steer / wheel_speed goals on cmd_vel_motors
(robot4ws_msgs/Dynamixel_parameters1), "joints" on eight per-joint topics (JOINT_GOALS). On the
joint-goal paths the kinematic_mode service is never called (the app's modes are authoritative)
and, with servo_goals.watch_other_publishers, goals on cmd_vel_motors from anyone else (the
onboard node, which must be stopped) make the link refuse motion.

Motion rules: nothing is published while disarmed (only the zero burst of disarm/stop/estop).
While armed the goals go out at command.rate_hz; they are zero (zero speeds, and on the
joint-goal paths the steering held at the measured angles, never homed) unless the link is
CONNECTED, no e-stop is latched, the app's command is finite, newer than the arming and younger
than safety.command_max_age_s, and (twist path) the rover confirmed the command's drive mode.
A command queued while the link was down is never sent: arming is required after every
reconnect and only commands stamped after arming count. Commands never queue up on the way
either: a WebSocket ping follows each one, and while safety.max_unconfirmed_commands are
unconfirmed by a pong the tick is skipped rather than adding to a backlog (a slow or stalled
rover).

Mode switch (twist path): WheelCommand.mode is the mode its goals belong to, so the ramp down of
the old mode goes out as it comes. Once a command of another mode arrives, zeros go out until
every measured wheel rate is below mode_service.stopped_wheel_rate; only then is kinematic_mode
called, and the new mode's motion goes out only after the rover answered flag true.

Units: twist [vx m/s, vy m/s, wz rad/s], angles [rad], wheel rates [rad/s], times [s].
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import math
import random
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from backend.interface import ArmRefused as InterfaceArmRefused
from backend.interface import Backend, BackendStatus, LinkState, Pose3D, Telemetry, WheelCommand
from kinematics import DRIVE_MODES
from rover_link import messages
from rover_link.config import RoverLinkConfig, load_config
from rover_link.paths import Goals, ServoPath, make_path
from rover_link.rosbridge import RosbridgeConnection, RosbridgeError, ServerStatus, ServiceCallError

LOG = logging.getLogger(__name__)

#: Watchdog period [s]: how quickly staleness and loss are noticed.
WATCHDOG_PERIOD_S = 0.02
#: Link events kept for `history()`.
HISTORY_LENGTH = 200
#: Server status messages kept in the details.
STATUS_LENGTH = 20
#: How long close() waits for the loop thread [s].
CLOSE_JOIN_S = 5.0


class ArmRefused(InterfaceArmRefused):
    """arm() was called while the link cannot move the rover; the message says why."""


@dataclasses.dataclass(frozen=True)
class LinkEvent:
    """A link-state or arming change: when (monotonic s), the state, why, and whether armed."""

    t: float
    link: LinkState
    message: str
    armed: bool


def _se2_compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = math.atan2(math.sin(a[2] + b[2]), math.cos(a[2] + b[2]))
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw)


def _se2_inverse(a: tuple[float, float, float]) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


class RoverLinkBackend(Backend):
    """The real rover (or the emulator) over rosbridge.

    config: RoverLinkConfig (None: the Archimede defaults); url overrides config.url.
    """

    name = "rover"

    def __init__(self, config: RoverLinkConfig | None = None, *, url: str | None = None) -> None:
        config = config or RoverLinkConfig()
        self.config = config.with_url(url) if url is not None else config
        self._joints = messages.JointMap(self.config.joints.wheels)
        self._path = make_path(self.config, self._joints)
        self._lock = threading.Lock()
        # Shared between threads (guarded by _lock).
        self._command: WheelCommand | None = None
        self._telemetry: Telemetry | None = None
        self._link = LinkState.DISCONNECTED
        self._message = "not started"
        self._armed = False
        self._armed_at = math.inf
        self._estop = False
        self._estop_release_pending = False
        self._bursts = 0  # zero bursts requested by other threads, not yet sent
        self._history: collections.deque[LinkEvent] = collections.deque(maxlen=HISTORY_LENGTH)
        self._statuses: collections.deque[ServerStatus] = collections.deque(maxlen=STATUS_LENGTH)
        self._counters = collections.Counter[str]()
        self._notes: dict[str, Any] = {
            "rtt_s": None,
            "mode_requested": None,
            "mode_confirmed": None,
            "mode_error": None,
            "command_refused": None,
            "subscription_refused": None,
            "last_malformed": None,
            "last_bad_frame": None,
            "refusal": None,
            "servo_conflict": None,
        }
        self._odom_rebase: tuple[float, float, float] | None = None
        self._odom_rebase_target: tuple[float, float, float] | None = None
        self._closing = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._wake = asyncio.Event()
        self._closing_event = asyncio.Event()
        self._record(LinkState.DISCONNECTED, "not started")

    @classmethod
    def from_args(cls, url: str | None = None, config_path: str | Path | None = None) -> "RoverLinkBackend":
        """What `--backend rover --rover-url URL [--rover-config FILE]` needs."""
        return cls(load_config(config_path, url=url))

    # ---- Backend interface ---------------------------------------------------------------

    def start(self) -> None:
        with self._lock:
            if self._thread is not None or self._closing:
                return
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(target=self._run_thread, name="rover-link", daemon=True)
        self._thread.start()

    def send(self, command: WheelCommand) -> None:
        if not isinstance(command, WheelCommand):
            raise TypeError(f"send() takes a WheelCommand, got {type(command).__name__}")
        known = command.mode is None or command.mode in DRIVE_MODES or command.mode in self.config.mode_service.names
        if not known:
            with self._lock:
                self._command = None  # an unknown mode means stop, not "keep the last one"
            raise ValueError(
                f"unknown drive mode {command.mode!r}; expected one of {sorted(DRIVE_MODES)} "
                "or a key of mode_service.names in the rover config"
            )
        with self._lock:
            self._command = command

    def latest(self) -> Telemetry | None:
        with self._lock:
            return self._telemetry

    def status(self) -> BackendStatus:
        now = time.monotonic()
        with self._lock:
            telemetry = self._telemetry
            notes = dict(self._notes)
            refused = notes["command_refused"] or notes["mode_error"] or notes["servo_conflict"]
            healthy = self._link is LinkState.CONNECTED and not refused
            message = self._message
            if refused:
                message = f"{message}; {refused}"
            details: dict[str, Any] = {
                "url": self.config.url,
                "ros_version": self.config.ros_version,
                "estop_latched": self._estop,
                "command_path": self.config.command.path,
                "server_statuses": [dataclasses.asdict(s) for s in self._statuses],
                **notes,
                **dict(self._counters),
            }
            return BackendStatus(
                name=self.name,
                link=self._link,
                healthy=healthy,
                armed=self._armed,
                requires_arming=True,
                message=message,
                telemetry_age=None if telemetry is None else now - telemetry.received,
                steering=self._path.steering,
                details=details,
            )

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Stop the wheels; re-base the rover's own odometry so it reads pose (x, y, yaw) now.

        A real rover cannot be moved by software: its true pose (mocap) is unchanged.
        """
        target = (0.0, 0.0, 0.0) if pose is None else tuple(float(v) for v in pose)
        if len(target) != 3 or not all(math.isfinite(v) for v in target):
            raise ValueError(f"reset pose must be finite (x [m], y [m], yaw [rad]), got {pose!r}")
        with self._lock:
            self._odom_rebase_target = target  # type: ignore[assignment]
            self._odom_rebase = None
        self.stop()

    def stop(self) -> None:
        """Stop now: a burst of zero goals, and the app's last command is forgotten."""
        with self._lock:
            self._command = None
            self._bursts += 1
        self._poke()

    def arm(self) -> None:
        """Allow motion. Raises ArmRefused unless the link is CONNECTED and no e-stop is latched."""
        with self._lock:
            if self._estop:
                raise ArmRefused("e-stop is latched: call release_estop() before arm()")
            if self._notes["command_refused"]:
                raise ArmRefused(f"the rover refuses our commands: {self._notes['command_refused']}")
            if self._notes["servo_conflict"]:
                raise ArmRefused(self._notes["servo_conflict"])
            if self._link is not LinkState.CONNECTED:
                raise ArmRefused(f"link is {self._link.value} ({self._message}); arm once it is CONNECTED")
            if not self._armed:
                self._armed = True
                self._armed_at = time.monotonic()
                self._record(self._link, "connected, armed")
                self._message = "connected, armed"

    def disarm(self) -> None:
        """Refuse motion until arm(); sends a zero burst, then nothing."""
        with self._lock:
            was_armed = self._armed
            self._disarm_locked("disarmed by request")
            self._bursts += 1
        if was_armed:
            self._poke()

    def estop(self) -> None:
        """Latch an e-stop: zero burst (and e-stop topic True), disarm; re-asserted on reconnect."""
        with self._lock:
            self._estop = True
            self._estop_release_pending = False
            self._command = None
            self._disarm_locked("e-stop latched")
            self._bursts += 1
        self._poke()

    def release_estop(self) -> None:
        """Clear the e-stop latch (publishes e-stop False when configured). Motion still needs arm()."""
        with self._lock:
            if not self._estop:
                return
            self._estop = False
            self._estop_release_pending = True
        self._poke()

    @property
    def estopped(self) -> bool:
        with self._lock:
            return self._estop

    def history(self) -> list[LinkEvent]:
        """Every link-state and arming change so far (the newest HISTORY_LENGTH), oldest first."""
        with self._lock:
            return list(self._history)

    def close(self) -> None:
        """Send zeros, unadvertise, close the socket and stop the thread. Idempotent."""
        with self._lock:
            self._closing = True
            thread, loop = self._thread, self._loop
        if thread is None or loop is None:
            with self._lock:
                self._set_locked(LinkState.DISCONNECTED, "closed")
            return
        with contextlib.suppress(RuntimeError):  # the loop already closed: nothing to wake
            loop.call_soon_threadsafe(self._closing_event.set)
            loop.call_soon_threadsafe(self._wake.set)
        thread.join(CLOSE_JOIN_S)
        with self._lock:
            self._thread = None
            self._armed = False
            self._set_locked(LinkState.DISCONNECTED, "closed")

    # ---- shared-state helpers (call with _lock held where named _locked) -----------------

    def _record(self, link: LinkState, message: str) -> None:
        self._history.append(LinkEvent(time.monotonic(), link, message, self._armed))

    def _set_locked(self, link: LinkState, message: str) -> None:
        if link is not self._link:
            self._record(link, message)
            LOG.info("rover link %s: %s", link.value, message)
        self._link = link
        self._message = message

    def _set(self, link: LinkState, message: str) -> None:
        with self._lock:
            self._set_locked(link, message)

    def _disarm_locked(self, why: str) -> None:
        if self._armed:
            self._armed = False
            self._armed_at = math.inf
            self._record(self._link, why)

    def _poke(self) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop already closed: nothing to wake
                loop.call_soon_threadsafe(self._wake.set)

    def _note(self, **values: Any) -> None:
        with self._lock:
            self._notes.update(values)

    def _count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counters[key] += n

    # ---- the loop thread ---------------------------------------------------------------------

    def _run_thread(self) -> None:
        loop = self._loop
        if loop is None:
            return
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._main())
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    async def _main(self) -> None:
        attempt = 0
        ever_opened = False  # a socket was open once: later outages are LOST, not CONNECTING
        while not self._closing_event.is_set():
            self._set(LinkState.CONNECTING, f"connecting to {self.config.url}")
            opening = asyncio.create_task(
                RosbridgeConnection.open(
                    self.config.url,
                    timeout=self.config.connection.connect_timeout_s,
                    send_buffer_bytes=self.config.connection.send_buffer_bytes,
                    max_message_bytes=self.config.connection.max_message_bytes,
                )
            )
            closing = asyncio.create_task(self._closing_event.wait())
            await asyncio.wait({opening, closing}, return_when=asyncio.FIRST_COMPLETED)
            closing.cancel()
            if not opening.done():
                opening.cancel()
                with contextlib.suppress(asyncio.CancelledError, RosbridgeError):
                    await opening
                break
            try:
                connection = opening.result()
            except RosbridgeError as exc:
                reason = str(exc)
            else:
                ever_opened = True
                session = _Session(self, connection)
                reason, reached = await session.run()
                if reached:
                    attempt = 0
                self._count("disconnects")
            if self._closing_event.is_set():
                break
            delay = self._backoff(attempt)
            attempt += 1
            self._set(
                LinkState.LOST if ever_opened else LinkState.CONNECTING,
                f"{reason}; reconnecting in {delay:.2f} s",
            )
            await self._sleep_unless_closing(delay)

    def _backoff(self, attempt: int) -> float:
        # Full jitter between the floor and an exponentially growing cap, so many clients
        # that lost the rover at once do not reconnect in lockstep.
        low, high = self.config.connection.backoff_min_s, self.config.connection.backoff_max_s
        cap = min(high, low * 2.0**attempt)
        return random.uniform(low, max(low, cap))

    async def _sleep_unless_closing(self, seconds: float) -> None:
        try:
            async with asyncio.timeout(seconds):
                await self._closing_event.wait()
        except asyncio.TimeoutError:
            pass


class _Session:
    """One connection's life: set-up, publishing, watchdog, teardown. Runs on the loop."""

    def __init__(self, backend: RoverLinkBackend, connection: RosbridgeConnection) -> None:
        self.b = backend
        self.cfg = backend.config
        self.conn = connection
        self.connected_at = time.monotonic()
        self.last_telemetry_at: float | None = None
        self.reached_connected = False
        self.lost = asyncio.Event()
        self.lost_reason = ""
        self.path = backend._path
        #: The drive mode the rover confirmed this session (None: unknown, e.g. after a failed call).
        self.mode_confirmed: str | None = None
        self.mode_requested: str | None = None
        self.mode_task: asyncio.Task[None] | None = None
        self.mode_retry_at = 0.0
        #: When zeros began for a pending mode switch [monotonic s]; None: no switch pending.
        self.switch_since: float | None = None
        #: When goals from another publisher last arrived on the servo topic [monotonic s].
        self.other_servo_publisher_at: float | None = None
        #: send times of commands (all / moving ones) no pong has confirmed delivered yet
        self.unconfirmed: collections.deque[float] = collections.deque()
        self.unconfirmed_motion: collections.deque[float] = collections.deque()
        self.previous_joints: messages.JointSample | None = None
        self.odom: messages.OdometrySample | None = None
        self.mocap: tuple[float, Pose3D] | None = None  # (received, pose)
        self.refusal: str | None = None
        connection.on_status = self._on_status
        connection.on_bad_message = self._on_bad_message
        self.published_topics = self._published_topics()

    # ---- lifecycle ---------------------------------------------------------------------------

    async def run(self) -> tuple[str, bool]:
        b = self.b
        b._set(LinkState.CONNECTING, "connected, waiting for telemetry")
        b._note(
            mode_confirmed=None, mode_error=None, command_refused=None, subscription_refused=None, servo_conflict=None
        )
        tasks: list[asyncio.Task[Any]] = []
        waits: list[asyncio.Task[Any]] = []
        try:
            await self._setup()
            tasks = [
                asyncio.create_task(self._publisher(), name="rover-link-publisher"),
                asyncio.create_task(self._watchdog(), name="rover-link-watchdog"),
            ]
            if self.cfg.safety.ping_interval_s > 0:
                tasks.append(asyncio.create_task(self._pinger(), name="rover-link-pinger"))
            waits = [
                asyncio.create_task(self.conn.closed.wait()),
                asyncio.create_task(self.lost.wait()),
                asyncio.create_task(b._closing_event.wait()),
            ]
            await asyncio.wait(waits + tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in tasks:
                if task.done() and not task.cancelled() and task.exception() is not None:
                    error = task.exception()
                    if isinstance(error, RosbridgeError):
                        self._lose(self.conn.close_reason or str(error))
                    else:
                        LOG.error("rover link task failed", exc_info=error)
                        self._lose(f"internal error: {error!r}")
        except RosbridgeError as exc:
            self._lose(f"set-up failed: {exc}")
        finally:
            leftovers = [t for t in tasks + waits + [self.mode_task] if t is not None]
            for task in leftovers:
                task.cancel()
            await asyncio.gather(*leftovers, return_exceptions=True)
            closing = b._closing_event.is_set()
            if not self.lost_reason:
                self.lost_reason = self.conn.close_reason or "connection closed"
            with b._lock:
                # One step, so arm() can never slip in between losing the link and disarming.
                if not closing:
                    b._set_locked(LinkState.LOST, self.lost_reason)
                b._disarm_locked("closing" if closing else "link lost")
        if closing and not self.conn.closed.is_set():
            await self._farewell()
            return "closed", self.reached_connected
        # Reset, never drain: whatever the kernel still holds would reach the rover late.
        self.conn.abort()
        await self.conn.wait_closed()
        return self.lost_reason, self.reached_connected

    def _lose(self, reason: str) -> None:
        if not self.lost.is_set():
            self.lost_reason = reason
            self.lost.set()

    def _published_topics(self) -> set[str]:
        topics = set(self.path.topics())
        if self.cfg.estop.topic is not None:
            topics.add(self.cfg.estop.topic)
        return topics

    async def _setup(self) -> None:
        cfg = self.cfg
        for topic, type_name in self.path.topics().items():
            await self.conn.advertise(topic, type_name)
        if cfg.estop.topic is not None:
            await self.conn.advertise(cfg.estop.topic, cfg.estop.type)
        subscriptions = (
            (cfg.joint_states, self._on_joint_states),
            (cfg.odom, self._on_odom),
            (cfg.mocap, self._on_mocap),
        )
        for sub, handler in subscriptions:
            if sub.topic is not None:
                await self.conn.subscribe(
                    sub.topic, sub.type, handler, throttle_rate_ms=sub.throttle_rate_ms, queue_length=sub.queue_length
                )
        if isinstance(self.path, ServoPath) and cfg.servo_goals.watch_other_publishers:
            # Every goal on the topic, our own echoes included: another node's may come in between.
            await self.conn.subscribe(cfg.servo_goals.topic, cfg.servo_goals.type, self._on_servo_goals, queue_length=0)
        with self.b._lock:
            latched, release = self.b._estop, self.b._estop_release_pending
        if latched:
            await self._zero_burst(estop=True)
        elif release:
            await self._publish_estop(False)

    async def _farewell(self) -> None:
        try:
            await self._zero_burst(estop=False)
            for topic in sorted(self.published_topics):
                await self.conn.unadvertise(topic)
            await self.conn.close()
        except RosbridgeError:
            self.conn.abort()
            await self.conn.wait_closed()

    # ---- incoming ------------------------------------------------------------------------------

    def _on_status(self, status: ServerStatus) -> None:
        b = self.b
        with b._lock:
            b._statuses.append(status)
            b._counters[f"server_{status.level or 'unknown'}"] += 1
        if status.level != "error":
            return
        LOG.warning("rosbridge error (id %s): %s", status.id, status.msg)
        op, _, topic = (status.id or "").partition(":")
        if op in ("advertise", "publish") and topic in self.published_topics:
            # A command path the rover refuses (wrong type, e-stop topic unknown): no safe motion.
            b._note(command_refused=f"rover refused {topic}: {status.msg}")
        elif op == "subscribe":
            b._note(subscription_refused=f"rover refused {status.id}: {status.msg}")
            if topic == self.cfg.joint_states.topic:
                self.refusal = status.msg

    def _on_bad_message(self, text: str, reason: str) -> None:
        self.b._count("bad_frames")
        self.b._note(last_bad_frame=f"{reason}: {text[:120]}")

    def _malformed(self, topic: str | None, exc: Exception) -> None:
        self.b._count("malformed")
        self.b._count(f"malformed {topic}")
        self.b._note(last_malformed=f"{topic}: {exc}")

    def _on_joint_states(self, msg: Any, received: float) -> None:
        try:
            sample = self.b._joints.parse(msg)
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
        with self.b._lock:
            self.b._telemetry = telemetry
            self.b._counters["telemetry"] += 1
        self.last_telemetry_at = received

    def _rover_odometry(self) -> tuple[float, float, float] | None:
        if self.odom is None:
            return None
        raw = (self.odom.pose.x, self.odom.pose.y, self.odom.pose.yaw)
        b = self.b
        with b._lock:
            if b._odom_rebase_target is not None and b._odom_rebase is None:
                b._odom_rebase = _se2_compose(b._odom_rebase_target, _se2_inverse(raw))
            rebase = b._odom_rebase
        return raw if rebase is None else _se2_compose(rebase, raw)

    def _on_odom(self, msg: Any, received: float) -> None:
        try:
            self.odom = messages.parse_odometry(msg)
        except messages.MessageError as exc:
            self._malformed(self.cfg.odom.topic, exc)

    def _on_mocap(self, msg: Any, received: float) -> None:
        try:
            _, pose = messages.parse_pose_stamped(msg)
        except messages.MessageError as exc:
            self._malformed(self.cfg.mocap.topic, exc)
            return
        self.mocap = (received, pose)

    def _on_servo_goals(self, msg: Any, received: float) -> None:
        servo = self.cfg.servo_goals
        try:
            sample = messages.parse_servo_goals(msg)
        except messages.MessageError as exc:
            self._malformed(servo.topic, exc)
            return
        if sample.frame_id == servo.frame_id:
            return  # our own goals, echoed by rosbridge
        self.other_servo_publisher_at = received
        self.b._count("servo_goals_from_others")
        conflict = (
            f"another node publishes servo goals on {servo.topic} (frame_id {sample.frame_id!r}): stop the "
            'onboard kinematics node before driving with command.path = "servos"'
        )
        with self.b._lock:
            if self.b._notes["servo_conflict"] is None:
                LOG.warning("%s", conflict)
            self.b._notes["servo_conflict"] = conflict

    def _expire_servo_conflict(self, now: float) -> None:
        seen = self.other_servo_publisher_at
        if seen is not None and now - seen > self.cfg.servo_goals.other_publisher_hold_s:
            self.other_servo_publisher_at = None
            self.b._note(servo_conflict=None)

    # ---- watchdog ----------------------------------------------------------------------------

    async def _watchdog(self) -> None:
        safety = self.cfg.safety
        pings = safety.ping_interval_s > 0
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)  # the watchdog's own period
            now = time.monotonic()
            since = self.last_telemetry_at if self.last_telemetry_at is not None else self.connected_at
            age = now - since
            waiting = self.conn.oldest_unanswered_ping_age(now) if pings else 0.0
            rtt = max(self.conn.last_rtt or 0.0, waiting)
            self.b._note(rtt_s=self.conn.last_rtt)
            self._confirm_motion()
            self._expire_servo_conflict(now)
            topic = self.cfg.joint_states.topic
            rover_said = f" (rover said: {self.refusal})" if self.refusal else ""
            if age > safety.lost_age_s:
                what = "no valid telemetry" if self.last_telemetry_at is None else "telemetry"
                self._lose(f"{what} on {topic} for {age:.2f} s > {safety.lost_age_s:.2f} s{rover_said}")
                return
            if waiting > safety.lost_age_s:
                self._lose(f"no pong for {waiting:.2f} s > {safety.lost_age_s:.2f} s")
                return
            if self.unconfirmed_motion and now - self.unconfirmed_motion[0] > safety.motion_confirm_timeout_s:
                late = now - self.unconfirmed_motion[0]
                self._lose(
                    f"a motion command sent {late:.2f} s ago is not confirmed delivered "
                    f"(> {safety.motion_confirm_timeout_s:.2f} s): link frozen?"
                )
                return
            if self.last_telemetry_at is None:
                self.b._set(LinkState.CONNECTING, f"connected, waiting for telemetry on {topic}{rover_said}")
            elif age > safety.stale_age_s:
                self.b._set(LinkState.STALE, f"telemetry {age:.2f} s old > {safety.stale_age_s:.2f} s: sending zeros")
            elif pings and rtt > safety.max_rtt_s:
                self.b._set(LinkState.STALE, f"round trip {rtt:.2f} s > {safety.max_rtt_s:.2f} s: sending zeros")
            else:
                self.reached_connected = True
                with self.b._lock:
                    self.b._set_locked(
                        LinkState.CONNECTED, "connected, armed" if self.b._armed else "connected, disarmed"
                    )

    def _confirm_motion(self) -> None:
        confirmed = self.conn.confirmed_sent_before
        if confirmed is None:
            return
        for pending in (self.unconfirmed, self.unconfirmed_motion):
            while pending and pending[0] < confirmed:
                pending.popleft()

    async def _pinger(self) -> None:
        interval = self.cfg.safety.ping_interval_s
        while True:
            await self.conn.ping()
            await asyncio.sleep(interval)  # the ping period

    # ---- outgoing ----------------------------------------------------------------------------

    async def _publisher(self) -> None:
        b = self.b
        period = 1.0 / self.cfg.command.rate_hz
        next_tick = time.monotonic()
        while True:
            # Cleared before the requests are read, so a request arriving meanwhile wakes the wait.
            b._wake.clear()
            await self._handle_requests()
            now = time.monotonic()
            if now >= next_tick:
                await self._tick(now)
                next_tick += period
                if next_tick < now:  # fell behind (a stalled loop): skip, never catch up in a burst
                    next_tick = now + period
            timeout = next_tick - time.monotonic()
            if timeout > 0:
                try:
                    async with asyncio.timeout(timeout):
                        await b._wake.wait()
                except asyncio.TimeoutError:
                    pass

    async def _handle_requests(self) -> None:
        b = self.b
        with b._lock:
            bursts, b._bursts = b._bursts, 0
            latched, release = b._estop, b._estop_release_pending
        if bursts:
            await self._zero_burst(estop=latched)
        if release and not latched:
            await self._publish_estop(False)
            with b._lock:
                b._estop_release_pending = False

    async def _zero_burst(self, estop: bool) -> None:
        stop = Goals.stop(self._measured_steer())
        for _ in range(self.cfg.estop.burst):
            await self._publish_goals(stop)
        self.b._count("zero_bursts")
        if estop:
            for _ in range(self.cfg.estop.burst):
                await self._publish_estop(True)

    async def _publish_estop(self, stopped: bool) -> None:
        if self.cfg.estop.topic is not None:
            await self.conn.publish(self.cfg.estop.topic, {"data": stopped})

    async def _publish_goals(self, goals: Goals) -> None:
        for topic, msg in self.path.publications(goals, time.time()):
            await self.conn.publish(topic, msg)

    def _measured_steer(self) -> np.ndarray | None:
        """The steering to hold while stopped: the latest measured angles (None before any)."""
        telemetry = self.b.latest()
        return None if telemetry is None else telemetry.steer

    def _decide(self, now: float) -> tuple[Goals, WheelCommand | None, str]:
        """The goals to send this tick, the command they come from, and why they are zero."""
        b = self.b
        with b._lock:
            command, armed_at, estop, link = b._command, b._armed_at, b._estop, b._link
            refused = b._notes["command_refused"] or b._notes["servo_conflict"]

        def stop(reason: str) -> tuple[Goals, None, str]:
            return Goals.stop(self._measured_steer()), None, reason

        if estop:
            return stop("e-stop latched")
        if link is not LinkState.CONNECTED:
            return stop(f"link {link.value}")
        if refused:
            return stop(refused)
        if command is None:
            return stop("no command")
        if not command.is_finite:
            return stop("non-finite command")
        if command.stamp < armed_at:
            return stop("command older than the arming (queued before it)")
        age = now - command.stamp
        if age > self.cfg.safety.command_max_age_s:
            return stop(f"command {age:.3f} s old > {self.cfg.safety.command_max_age_s:.3f} s allowed")
        if self.path.uses_mode_service and self.cfg.mode_service.enabled and command.mode is not None:
            waiting = self._mode_gate(command.mode, now)
            if waiting:
                return stop(waiting)
        return Goals.of(command), command, ""

    async def _tick(self, now: float) -> None:
        b = self.b
        with b._lock:
            active = b._armed or b._estop
        if not active:
            return
        if self.conn.buffered_bytes() > 0:
            # The kernel is not taking our bytes: queueing more would only make them late.
            b._count("ticks_skipped_congested")
            return
        pings = self.cfg.safety.ping_interval_s > 0
        if pings:
            self._confirm_motion()
            if len(self.unconfirmed) >= self.cfg.safety.max_unconfirmed_commands:
                # The rover has not taken the last commands yet: a new one would queue behind
                # them and arrive late. Skip; the next tick sends the then-freshest command.
                b._count("ticks_skipped_unconfirmed")
                return
        goals, command, reason = self._decide(now)
        with b._lock:
            if reason != b._notes["refusal"]:
                if not reason:
                    LOG.info("rover link sends motion")
                else:
                    benign = reason == "no command" or reason.startswith("waiting for")
                    LOG.log(logging.INFO if benign else logging.WARNING, "rover link sends zeros: %s", reason)
                b._notes["refusal"] = reason or None
        sent = time.monotonic()
        await self._publish_goals(goals)
        moving = goals.moving
        b._count("twists_sent" if moving else "zeros_sent")
        if pings:
            self.unconfirmed.append(sent)
            if moving:
                self.unconfirmed_motion.append(sent)
            await self.conn.ping()  # its pong confirms this command arrived

    # ---- drive mode ----------------------------------------------------------------------------

    def _rover_mode_name(self, mode: str) -> str:
        names = self.cfg.mode_service.names
        return names[mode] if mode in names else DRIVE_MODES[mode].ros_name

    def _mode_gate(self, mode: str, now: float) -> str:
        """"" when motion in `mode` may go out now; else why zeros go out instead.

        A switch (mode is not the one the rover confirmed) first sends zeros until the measured
        wheels are stopped, then calls kinematic_mode, then waits for flag true; nothing moves
        while a call is in flight, whatever mode the commands then belong to.
        """
        if self.mode_task is not None and not self.mode_task.done():
            return f"waiting for the rover to confirm mode {self.mode_requested}"
        if mode == self.mode_confirmed:
            self.switch_since = None
            return ""
        if self.switch_since is None:
            self.switch_since = now  # this tick's zeros are the first of the switch
        if not self._stopped_since(self.switch_since):
            return f"waiting for the rover to stop before switching to mode {mode}"
        self._request_mode(mode, now)
        return f"waiting for the rover to confirm mode {mode}"

    def _stopped_since(self, since: float) -> bool:
        """Telemetry received after `since` [monotonic s] shows every wheel below
        mode_service.stopped_wheel_rate."""
        telemetry = self.b.latest()
        if telemetry is None or telemetry.received <= since:
            return False
        return float(np.max(np.abs(telemetry.wheel_rate))) < self.cfg.mode_service.stopped_wheel_rate

    def _request_mode(self, mode: str, now: float) -> None:
        if self.mode_task is not None and not self.mode_task.done():
            return
        b = self.b
        with b._lock:
            retrying = b._notes["mode_requested"] == mode and b._notes["mode_error"]
        if retrying and now < self.mode_retry_at:
            return
        self.mode_requested = mode
        b._note(mode_requested=mode)
        self.mode_task = asyncio.create_task(self._call_mode(mode), name="rover-link-mode")

    async def _call_mode(self, mode: str) -> None:
        svc = self.cfg.mode_service
        rover_name = self._rover_mode_name(mode)
        try:
            values = await self.conn.call_service(
                svc.name, {svc.request_field: rover_name}, type_name=svc.type, timeout=svc.timeout_s
            )
        except ServiceCallError as exc:
            error = f"mode {rover_name} not set: {exc}"
            self.mode_confirmed = None  # the rover may or may not have switched: ask again before moving
            self.b._note(mode_confirmed=None)
        else:
            flag = values.get(svc.response_field)
            if flag is True:
                self.mode_confirmed = mode
                self.b._note(mode_confirmed=mode, mode_error=None)
                self.b._count("mode_changes")
                return
            error = f"rover refused mode {rover_name} ({svc.response_field}={flag!r})"
        LOG.warning("%s", error)
        self.mode_retry_at = time.monotonic() + svc.retry_s
        self.b._note(mode_error=error)


