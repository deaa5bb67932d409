"""RoverLinkBackend: the real rover behind the project's Backend interface, over rosbridge v2.

Threading: the asyncio client runs on its own thread and event loop. `send`, `latest`,
`status`, `arm`, `disarm`, `stop`, `estop`, `release_estop`, `reset` and `close` may be called
from any thread; they only touch the lock-protected rover_link.state.LinkShared and wake the
loop, which alone talks to the socket.

The jobs live in their own modules: the link's states, sessions and reconnect in
rover_link.link; what comes in (telemetry and its age, server statuses, other publishers) in
rover_link.telemetry; what goes out on the twist, servo or joint path in rover_link.sender (the
twist path's mode handshake in rover_link.mode_switch, the messages of each path in
rover_link.paths); the status report in rover_link.status.

Link states (backend.interface.LinkState): DISCONNECTED before start() and after close();
CONNECTING, CONNECTED, STALE and LOST as rover_link.link describes. `armed` in the status says
whether motion is allowed; the link comes back DISARMED after every loss.

Command paths (config command.path, rover_link.paths): "twist" sends WheelCommand.twist on
/Archimede/cmd_vel and the rover's onboard kinematics node steers (status().steering is
BODY_TWIST); "servos" sends the app's own steer / wheel_speed goals on cmd_vel_motors
(robot4ws_msgs/Dynamixel_parameters1), "joints" on eight per-joint topics (JOINT_GOALS). On the
joint-goal paths the kinematic_mode service is never called (the app's modes are authoritative)
and, with servo_goals.watch_other_publishers, goals on cmd_vel_motors from anyone else (the
onboard node, which must be stopped) make the link refuse motion.

Motion rules: nothing is published while disarmed (only the zero burst of disarm/stop/estop).
While armed the goals go out at command.rate_hz and are zero unless every condition listed in
rover_link.sender holds. A command queued while the link was down is never sent: arming is
required after every reconnect and only commands stamped after arming count.

Units: twist [vx m/s, vy m/s, wz rad/s], angles [rad], wheel rates [rad/s], times [s].
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time
from pathlib import Path

from backend.interface import ArmRefused as InterfaceArmRefused
from backend.interface import (
    Backend,
    BackendHealth,
    BackendStatus,
    LinkState,
    Telemetry,
    WheelCommand,
)
from kinematics import check_mode
from rover_link import messages
from rover_link.config import RoverLinkConfig, load_config
from rover_link.link import run_link
from rover_link.paths import make_path
from rover_link.state import LinkEvent, LinkShared
from rover_link.status import StatusBuilder

__all__ = ["ArmRefused", "LinkEvent", "RoverLinkBackend"]

#: How long close() waits for the loop thread [s].
CLOSE_JOIN_S = 5.0


class ArmRefused(InterfaceArmRefused):
    """arm() was called while the link cannot move the rover; the message says why."""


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
        self._shared = LinkShared()
        self._status = StatusBuilder(self.name, self.config, self._path.steering)
        self._closing = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    @classmethod
    def from_args(cls, url: str | None = None, config_path: str | Path | None = None) -> RoverLinkBackend:
        """What `--backend rover --rover-url URL [--rover-config FILE]` needs."""
        return cls(load_config(config_path, url=url))

    # ---- Backend interface ---------------------------------------------------------------

    def start(self) -> None:
        with self._shared.lock:
            if self._thread is not None or self._closing:
                return
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(target=self._run_thread, name="rover-link", daemon=True)
        self._thread.start()

    def send(self, command: WheelCommand) -> None:
        if not isinstance(command, WheelCommand):
            raise TypeError(f"send() takes a WheelCommand, got {type(command).__name__}")
        if command.mode is not None and command.mode not in self.config.mode_service.names:
            try:
                check_mode(command.mode)
            except ValueError as error:
                with self._shared.lock:
                    self._shared.command = None  # an unknown mode means stop, not "keep the last one"
                raise ValueError(f"{error}, or a key of mode_service.names in the rover config") from None
        with self._shared.lock:
            self._shared.command = command

    def latest(self) -> Telemetry | None:
        with self._shared.lock:
            return self._shared.telemetry

    def health(self) -> BackendHealth:
        """The link's health (rover_link.status), without the diagnostics."""
        return self._status.health(self._shared)

    def status(self) -> BackendStatus:
        """The link's health and diagnostics (rover_link.status); its diagnostics dict is shared
        between calls until something in it changes, so read it, do not change it."""
        return self._status.build(self._shared)

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Stop the wheels; re-base the rover's own odometry so it reads pose (x, y, yaw) now.

        A real rover cannot be moved by software: its true pose (mocap) is unchanged. So no
        terrain bounds the pose here (Backend.check_reset_pose: three finite numbers); the API
        bounds |x|, |y| by the planes' extent (description.terrain.PLANE_EXTENT) for every backend.
        """
        target = self.check_reset_pose(pose) or (0.0, 0.0, 0.0)
        with self._shared.lock:
            self._shared.odom_rebase_target = target  # type: ignore[assignment]
            self._shared.odom_rebase = None
        self.stop()

    def stop(self) -> None:
        """Stop now: a burst of zero goals, and the app's last command is forgotten."""
        with self._shared.lock:
            self._shared.command = None
            self._shared.bursts += 1
        self._poke()

    def arm(self) -> None:
        """Allow motion. Raises ArmRefused unless the link is CONNECTED and no e-stop is latched."""
        shared = self._shared
        with shared.lock:
            if shared.estop:
                raise ArmRefused("e-stop is latched: call release_estop() before arm()")
            if shared.notes["command_refused"]:
                raise ArmRefused(f"the rover refuses our commands: {shared.notes['command_refused']}")
            if shared.notes["servo_conflict"]:
                raise ArmRefused(shared.notes["servo_conflict"])
            if shared.link is not LinkState.CONNECTED:
                raise ArmRefused(f"link is {shared.link.value} ({shared.message}); arm once it is CONNECTED")
            if not shared.armed:
                shared.armed = True
                shared.armed_at = time.monotonic()
                shared.record_locked(shared.link, "connected, armed")
                shared.message = "connected, armed"

    def disarm(self) -> None:
        """Refuse motion until arm(); sends a zero burst, then nothing."""
        with self._shared.lock:
            was_armed = self._shared.armed
            self._shared.disarm_locked("disarmed by request")
            self._shared.bursts += 1
        if was_armed:
            self._poke()

    def estop(self) -> None:
        """Latch an e-stop: zero burst (and e-stop topic True), disarm; re-asserted on reconnect."""
        with self._shared.lock:
            self._shared.estop = True
            self._shared.estop_release_pending = False
            self._shared.command = None
            self._shared.disarm_locked("e-stop latched")
            self._shared.bursts += 1
        self._poke()

    def release_estop(self) -> None:
        """Clear the e-stop latch (publishes e-stop False when configured). Motion still needs arm()."""
        with self._shared.lock:
            if not self._shared.estop:
                return
            self._shared.estop = False
            self._shared.estop_release_pending = True
        self._poke()

    @property
    def estopped(self) -> bool:
        with self._shared.lock:
            return self._shared.estop

    def history(self) -> list[LinkEvent]:
        """Every link-state and arming change so far (the newest state.HISTORY_LENGTH), oldest first."""
        with self._shared.lock:
            return list(self._shared.history)

    def close(self) -> None:
        """Send zeros, unadvertise, close the socket and stop the thread. Idempotent."""
        shared = self._shared
        with shared.lock:
            self._closing = True
            thread, loop = self._thread, self._loop
        if thread is None or loop is None:
            shared.set(LinkState.DISCONNECTED, "closed")
            return
        with contextlib.suppress(RuntimeError):  # the loop already closed: nothing to wake
            loop.call_soon_threadsafe(shared.closing.set)
            loop.call_soon_threadsafe(shared.wake.set)
        thread.join(CLOSE_JOIN_S)
        with shared.lock:
            self._thread = None
            shared.armed = False
            shared.set_locked(LinkState.DISCONNECTED, "closed")

    # ---- the loop thread -----------------------------------------------------------------------

    def _poke(self) -> None:
        """Wake the loop to serve a request now rather than at its next tick."""
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop already closed: nothing to wake
                loop.call_soon_threadsafe(self._shared.wake.set)

    def _run_thread(self) -> None:
        loop = self._loop
        if loop is None:
            return
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(run_link(self._shared, self.config, self._path, self._joints))
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()
