"""What goes out to the rover during one session: goals on the configured command path.

CommandSender runs the publisher: at command.rate_hz while armed (or e-stopped) it decides the
goals of the tick and publishes them through the command path (rover_link.paths: the body
twist, the app's servo goals or per-joint goals), and in between it serves the requests other
threads queued (zero bursts, the e-stop topic). The goals are zero (zero speeds; on the
joint-goal paths the steering held at the measured angles, never homed) unless the link is
CONNECTED, no e-stop is latched, the rover refuses nothing, the app's command is finite, newer
than the arming and younger than safety.command_max_age_s, and on the twist path the rover
confirmed the command's drive mode (rover_link.mode_switch). Each reason for zeros is noted as
"refusal" and logged once when it changes.

Commands never queue up on the way: a WebSocket ping follows each one, and while
safety.max_unconfirmed_commands are unconfirmed by a pong, or the kernel still holds unsent
bytes, the tick is skipped, never made up later in a burst. The watchdog (rover_link.link)
resets the link when motion stays unconfirmed too long (`oldest_unconfirmed_motion`).

Runs on the loop thread. Times are time.monotonic() [s] unless named wall time.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time

import numpy as np

from backend.interface import LinkState
from rover_link.config import RoverLinkConfig
from rover_link.mode_switch import ModeSwitch
from rover_link.paths import CommandPath, Goals
from rover_link.rosbridge import RosbridgeConnection
from rover_link.state import LinkShared

LOG = logging.getLogger(__name__)


class CommandSender:
    """One session's outgoing side. `path` is the backend's command path (rover_link.paths)."""

    def __init__(
        self,
        shared: LinkShared,
        config: RoverLinkConfig,
        path: CommandPath,
        conn: RosbridgeConnection,
        modes: ModeSwitch,
    ) -> None:
        self.shared = shared
        self.cfg = config
        self.path = path
        self.conn = conn
        self.modes = modes
        self.pings = config.safety.ping_interval_s > 0
        #: Send times of commands (all / moving ones) no pong has confirmed delivered yet.
        self.unconfirmed: collections.deque[float] = collections.deque()
        self.unconfirmed_motion: collections.deque[float] = collections.deque()

    @property
    def oldest_unconfirmed_motion(self) -> float | None:
        """When the oldest motion command no pong confirmed yet was sent [monotonic s]."""
        return self.unconfirmed_motion[0] if self.unconfirmed_motion else None

    def confirm(self) -> None:
        """Forget the commands sent before the newest pong's ping: they arrived."""
        confirmed = self.conn.confirmed_sent_before
        if confirmed is None:
            return
        for pending in (self.unconfirmed, self.unconfirmed_motion):
            while pending and pending[0] < confirmed:
                pending.popleft()

    # ---- the publisher loop --------------------------------------------------------------------

    async def run(self) -> None:
        """Tick at command.rate_hz, serving requests whenever `shared.wake` is set. Never returns."""
        shared = self.shared
        period = 1.0 / self.cfg.command.rate_hz
        next_tick = time.monotonic()
        while True:
            # Cleared before the requests are read, so a request arriving meanwhile wakes the wait.
            shared.wake.clear()
            await self.handle_requests()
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
                        await shared.wake.wait()
                except TimeoutError:
                    pass

    async def handle_requests(self) -> None:
        """Send the zero bursts other threads asked for, and the e-stop release."""
        shared = self.shared
        with shared.lock:
            bursts, shared.bursts = shared.bursts, 0
            latched, release = shared.estop, shared.estop_release_pending
        if bursts:
            await self.zero_burst(estop=latched)
        if release and not latched:
            await self.publish_estop(False)
            with shared.lock:
                shared.estop_release_pending = False

    async def zero_burst(self, estop: bool) -> None:
        """estop.burst stop goals (and, with estop, as many e-stop True messages)."""
        stop = Goals.stop(self._measured_steer())
        for _ in range(self.cfg.estop.burst):
            await self._publish_goals(stop)
        self.shared.count("zero_bursts")
        if estop:
            for _ in range(self.cfg.estop.burst):
                await self.publish_estop(True)

    async def publish_estop(self, stopped: bool) -> None:
        if self.cfg.estop.topic is not None:
            await self.conn.publish(self.cfg.estop.topic, {"data": stopped})

    async def _publish_goals(self, goals: Goals) -> None:
        for topic, msg in self.path.publications(goals, time.time()):
            await self.conn.publish(topic, msg)

    def _measured_steer(self) -> np.ndarray | None:
        """The steering to hold while stopped: the latest measured angles (None before any)."""
        with self.shared.lock:
            telemetry = self.shared.telemetry
        return None if telemetry is None else telemetry.steer

    # ---- one tick ------------------------------------------------------------------------------

    def _decide(self, now: float) -> tuple[Goals, str]:
        """The goals to send this tick, and why they are zero ("" when they are the command's)."""
        shared = self.shared
        with shared.lock:
            command, armed_at, estop, link = shared.command, shared.armed_at, shared.estop, shared.link
            refused = shared.notes["command_refused"] or shared.notes["servo_conflict"]

        def stop(reason: str) -> tuple[Goals, str]:
            return Goals.stop(self._measured_steer()), reason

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
            waiting = self.modes.gate(command.mode, now)
            if waiting:
                return stop(waiting)
        return Goals.of(command), ""

    async def _tick(self, now: float) -> None:
        shared = self.shared
        with shared.lock:
            active = shared.armed or shared.estop
        if not active:
            return
        if self.conn.buffered_bytes() > 0:
            # The kernel is not taking our bytes: queueing more would only make them late.
            shared.count("ticks_skipped_congested")
            return
        if self.pings:
            self.confirm()
            if len(self.unconfirmed) >= self.cfg.safety.max_unconfirmed_commands:
                # The rover has not taken the last commands yet: a new one would queue behind
                # them and arrive late. Skip; the next tick sends the then-freshest command.
                shared.count("ticks_skipped_unconfirmed")
                return
        goals, reason = self._decide(now)
        with shared.lock:
            # The note keeps None for "sending motion", so compare like with like: log changes only.
            if (reason or None) != shared.notes["refusal"]:
                if not reason:
                    LOG.info("rover link sends motion")
                else:
                    benign = reason == "no command" or reason.startswith("waiting for")
                    LOG.log(logging.INFO if benign else logging.WARNING, "rover link sends zeros: %s", reason)
                shared.note_locked(refusal=reason or None)
        sent = time.monotonic()
        await self._publish_goals(goals)
        moving = goals.moving
        shared.count("twists_sent" if moving else "zeros_sent")
        if self.pings:
            self.unconfirmed.append(sent)
            if moving:
                self.unconfirmed_motion.append(sent)
            await self.conn.ping()  # its pong confirms this command arrived
