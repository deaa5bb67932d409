"""The link's life on its loop thread: connect, run a session, judge its health, reconnect.

run_link connects, runs one Session per open socket and, when it ends, waits a jittered backoff
and connects again, until LinkShared.closing is set. A session advertises the command path's
topics, subscribes the rover's (rover_link.telemetry), then runs the publisher
(rover_link.sender), a pinger and the watchdog, which moves the link between the states below
from the telemetry's age, the round trip and the delivery of motion:

    CONNECTING    connecting, or connected and waiting for the first joint_states
    CONNECTED     telemetry fresh
    STALE         telemetry older than safety.stale_age_s, or round trip above max_rtt_s
    LOST          telemetry older than lost_age_s, no pong for lost_age_s, motion not confirmed
                  delivered within motion_confirm_timeout_s, or the socket closed

Losing the link disarms it in the same step. The socket is then reset, never drained (SO_LINGER
0: the kernel drops what it still holds, which would reach the rover late), and the next
session starts disarmed with no mode confirmed. Only when closing does a session say goodbye:
a zero burst, unadvertise, an orderly close.

Times are time.monotonic() [s].
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from typing import Any

from backend.interface import LinkState
from rover_link import messages
from rover_link.config import ConnectionConfig, RoverLinkConfig
from rover_link.mode_switch import ModeSwitch
from rover_link.paths import CommandPath, ServoPath
from rover_link.rosbridge import RosbridgeConnection, RosbridgeError
from rover_link.sender import CommandSender
from rover_link.state import LinkShared
from rover_link.telemetry import TelemetryIntake

LOG = logging.getLogger(__name__)

#: Watchdog period [s]: how quickly staleness and loss are noticed.
WATCHDOG_PERIOD_S = 0.02


def backoff(attempt: int, connection: ConnectionConfig) -> float:
    """The wait [s] before reconnect attempt `attempt` (0 first): full jitter between
    backoff_min_s and a cap doubling with each attempt up to backoff_max_s, so many clients that
    lost the rover at once do not reconnect in lockstep."""
    low, high = connection.backoff_min_s, connection.backoff_max_s
    cap = min(high, low * 2.0**attempt)
    return random.uniform(low, max(low, cap))


async def run_link(shared: LinkShared, config: RoverLinkConfig, path: CommandPath, joints: messages.JointMap) -> None:
    """Connect and reconnect until shared.closing is set."""
    attempt = 0
    ever_opened = False  # a socket was open once: later outages are LOST, not CONNECTING
    closing_event = shared.closing
    while not closing_event.is_set():
        shared.set(LinkState.CONNECTING, f"connecting to {config.url}")
        opening = asyncio.create_task(
            RosbridgeConnection.open(
                config.url,
                timeout=config.connection.connect_timeout_s,
                send_buffer_bytes=config.connection.send_buffer_bytes,
                max_message_bytes=config.connection.max_message_bytes,
            )
        )
        closing = asyncio.create_task(closing_event.wait())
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
            session = Session(shared, config, path, joints, connection)
            reason, reached = await session.run()
            if reached:
                attempt = 0
            shared.count("disconnects")
        if closing_event.is_set():
            break
        delay = backoff(attempt, config.connection)
        attempt += 1
        shared.set(LinkState.LOST if ever_opened else LinkState.CONNECTING, f"{reason}; reconnecting in {delay:.2f} s")
        await _sleep_unless_closing(shared, delay)


async def _sleep_unless_closing(shared: LinkShared, seconds: float) -> None:
    try:
        async with asyncio.timeout(seconds):
            await shared.closing.wait()
    except TimeoutError:
        pass


class Session:
    """One connection's life: set-up, publishing, watchdog, teardown."""

    def __init__(
        self,
        shared: LinkShared,
        config: RoverLinkConfig,
        path: CommandPath,
        joints: messages.JointMap,
        connection: RosbridgeConnection,
    ) -> None:
        self.shared = shared
        self.cfg = config
        self.path = path
        self.conn = connection
        self.reached_connected = False
        self.lost = asyncio.Event()
        self.lost_reason = ""
        self.published_topics = set(path.topics())
        if config.estop.topic is not None:
            self.published_topics.add(config.estop.topic)
        self.intake = TelemetryIntake(shared, config, joints, self.published_topics, time.monotonic())
        self.modes = ModeSwitch(shared, config, connection)
        self.sender = CommandSender(shared, config, path, connection, self.modes)
        connection.on_status = self.intake.on_status
        connection.on_bad_message = self.intake.on_bad_message

    async def run(self) -> tuple[str, bool]:
        """Serve the connection until it is lost or the link closes; returns (why it ended,
        whether it ever reached CONNECTED)."""
        shared = self.shared
        shared.set(LinkState.CONNECTING, "connected, waiting for telemetry")
        shared.note(
            mode_confirmed=None, mode_error=None, command_refused=None, subscription_refused=None, servo_conflict=None
        )
        tasks: list[asyncio.Task[Any]] = []
        waits: list[asyncio.Task[Any]] = []
        try:
            await self._setup()
            tasks = [
                asyncio.create_task(self.sender.run(), name="rover-link-publisher"),
                asyncio.create_task(self._watchdog(), name="rover-link-watchdog"),
            ]
            if self.cfg.safety.ping_interval_s > 0:
                tasks.append(asyncio.create_task(self._pinger(), name="rover-link-pinger"))
            waits = [
                asyncio.create_task(self.conn.closed.wait()),
                asyncio.create_task(self.lost.wait()),
                asyncio.create_task(shared.closing.wait()),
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
            leftovers = [t for t in tasks + waits + [self.modes.task] if t is not None]
            for task in leftovers:
                task.cancel()
            await asyncio.gather(*leftovers, return_exceptions=True)
            closing = shared.closing.is_set()
            if not self.lost_reason:
                self.lost_reason = self.conn.close_reason or "connection closed"
            with shared.lock:
                # One step, so arm() can never slip in between losing the link and disarming.
                if not closing:
                    shared.set_locked(LinkState.LOST, self.lost_reason)
                shared.disarm_locked("closing" if closing else "link lost")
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

    async def _setup(self) -> None:
        cfg = self.cfg
        for topic, type_name in self.path.topics().items():
            await self.conn.advertise(topic, type_name)
        if cfg.estop.topic is not None:
            await self.conn.advertise(cfg.estop.topic, cfg.estop.type)
        watch = isinstance(self.path, ServoPath) and cfg.servo_goals.watch_other_publishers
        await self.intake.subscribe(self.conn, watch_servo_goals=watch)
        with self.shared.lock:
            latched, release = self.shared.estop, self.shared.estop_release_pending
        if latched:
            await self.sender.zero_burst(estop=True)
        elif release:
            await self.sender.publish_estop(False)

    async def _farewell(self) -> None:
        try:
            await self.sender.zero_burst(estop=False)
            for topic in sorted(self.published_topics):
                await self.conn.unadvertise(topic)
            await self.conn.close()
        except RosbridgeError:
            self.conn.abort()
            await self.conn.wait_closed()

    async def _watchdog(self) -> None:
        shared, safety, intake = self.shared, self.cfg.safety, self.intake
        pings = safety.ping_interval_s > 0
        topic = self.cfg.joint_states.topic
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)  # the watchdog's own period
            now = time.monotonic()
            age = intake.age(now)
            waiting = self.conn.oldest_unanswered_ping_age(now) if pings else 0.0
            rtt = max(self.conn.last_rtt or 0.0, waiting)
            shared.note(rtt_s=self.conn.last_rtt)
            self.sender.confirm()
            intake.expire_servo_conflict(now)
            rover_said = f" (rover said: {intake.refusal})" if intake.refusal else ""
            if age > safety.lost_age_s:
                what = "no valid telemetry" if intake.last_telemetry_at is None else "telemetry"
                self._lose(f"{what} on {topic} for {age:.2f} s > {safety.lost_age_s:.2f} s{rover_said}")
                return
            if waiting > safety.lost_age_s:
                self._lose(f"no pong for {waiting:.2f} s > {safety.lost_age_s:.2f} s")
                return
            oldest_motion = self.sender.oldest_unconfirmed_motion
            if oldest_motion is not None and now - oldest_motion > safety.motion_confirm_timeout_s:
                self._lose(
                    f"a motion command sent {now - oldest_motion:.2f} s ago is not confirmed delivered "
                    f"(> {safety.motion_confirm_timeout_s:.2f} s): link frozen?"
                )
                return
            if intake.last_telemetry_at is None:
                shared.set(LinkState.CONNECTING, f"connected, waiting for telemetry on {topic}{rover_said}")
            elif age > safety.stale_age_s:
                shared.set(LinkState.STALE, f"telemetry {age:.2f} s old > {safety.stale_age_s:.2f} s: sending zeros")
            elif pings and rtt > safety.max_rtt_s:
                shared.set(LinkState.STALE, f"round trip {rtt:.2f} s > {safety.max_rtt_s:.2f} s: sending zeros")
            else:
                self.reached_connected = True
                with shared.lock:
                    shared.set_locked(LinkState.CONNECTED, "connected, armed" if shared.armed else "connected, disarmed")

    async def _pinger(self) -> None:
        interval = self.cfg.safety.ping_interval_s
        while True:
            await self.conn.ping()
            await asyncio.sleep(interval)  # the ping period
