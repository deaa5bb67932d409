"""The twist path's drive-mode handshake with the rover's kinematic_mode service.

On the twist path the rover's onboard node steers, so it must be in the mode the app's goals
belong to before they move it. ModeSwitch.gate(mode) says whether motion in `mode` may go out:
a switch (mode is not the one the rover confirmed) first sends zeros until the measured wheels
are below mode_service.stopped_wheel_rate, then calls the service with the rover's name for the
mode, then waits for flag true; nothing moves while a call is in flight, whatever mode the
commands then belong to. A refused or failed call is retried after mode_service.retry_s.

One per session, on the loop thread: a new connection starts with no mode confirmed. Times are
time.monotonic() [s], wheel rates [rad/s].
"""

from __future__ import annotations

import asyncio
import logging
import time

import numpy as np

from kinematics import DRIVE_MODES
from rover_link.config import RoverLinkConfig
from rover_link.rosbridge import RosbridgeConnection, ServiceCallError
from rover_link.state import LinkShared

LOG = logging.getLogger(__name__)


class ModeSwitch:
    """The mode the rover confirmed this session, and the switch in progress."""

    def __init__(self, shared: LinkShared, config: RoverLinkConfig, conn: RosbridgeConnection) -> None:
        self.shared = shared
        self.cfg = config
        self.conn = conn
        #: The drive mode the rover confirmed this session (None: unknown, e.g. after a failed call).
        self.confirmed: str | None = None
        self.requested: str | None = None
        #: The service call in flight (or done); the session cancels it when it ends.
        self.task: asyncio.Task[None] | None = None
        self.retry_at = 0.0
        #: When zeros began for a pending mode switch [monotonic s]; None: no switch pending.
        self.switch_since: float | None = None

    def gate(self, mode: str, now: float) -> str:
        """"" when motion in `mode` may go out now; else why zeros go out instead."""
        if self.task is not None and not self.task.done():
            return f"waiting for the rover to confirm mode {self.requested}"
        if mode == self.confirmed:
            self.switch_since = None
            return ""
        if self.switch_since is None:
            self.switch_since = now  # this tick's zeros are the first of the switch
        if not self._stopped_since(self.switch_since):
            return f"waiting for the rover to stop before switching to mode {mode}"
        self._request(mode, now)
        return f"waiting for the rover to confirm mode {mode}"

    def rover_name(self, mode: str) -> str:
        """The rover's name for one of the app's modes (mode_service.names overrides the default)."""
        names = self.cfg.mode_service.names
        return names[mode] if mode in names else DRIVE_MODES[mode].ros_name

    def _stopped_since(self, since: float) -> bool:
        """Telemetry received after `since` [monotonic s] shows every wheel below
        mode_service.stopped_wheel_rate."""
        with self.shared.lock:
            telemetry = self.shared.telemetry
        if telemetry is None or telemetry.received <= since:
            return False
        return float(np.max(np.abs(telemetry.wheel_rate))) < self.cfg.mode_service.stopped_wheel_rate

    def _request(self, mode: str, now: float) -> None:
        if self.task is not None and not self.task.done():
            return
        shared = self.shared
        with shared.lock:
            retrying = shared.notes["mode_requested"] == mode and shared.notes["mode_error"]
        if retrying and now < self.retry_at:
            return
        self.requested = mode
        shared.note(mode_requested=mode)
        self.task = asyncio.create_task(self._call(mode), name="rover-link-mode")

    async def _call(self, mode: str) -> None:
        svc = self.cfg.mode_service
        rover_name = self.rover_name(mode)
        try:
            values = await self.conn.call_service(
                svc.name, {svc.request_field: rover_name}, type_name=svc.type, timeout=svc.timeout_s
            )
        except ServiceCallError as exc:
            error = f"mode {rover_name} not set: {exc}"
            self.confirmed = None  # the rover may or may not have switched: ask again before moving
            self.shared.note(mode_confirmed=None)
        else:
            flag = values.get(svc.response_field)
            if flag is True:
                self.confirmed = mode
                with self.shared.lock:
                    self.shared.note_locked(mode_confirmed=mode, mode_error=None)
                    self.shared.count_locked("mode_changes")
                return
            error = f"rover refused mode {rover_name} ({svc.response_field}={flag!r})"
        LOG.warning("%s", error)
        self.retry_at = time.monotonic() + svc.retry_s
        self.shared.note(mode_error=error)
