"""The link's health report: a BackendHealth (every control tick) or a full BackendStatus (the
state stream) from the shared state.

What it reports is rebuilt only when it changed: the server statuses are plain dicts made once
when they arrive (rover_link.state), and the diagnostics dict is built again only when
LinkShared.details_version or the e-stop latch moved since the last call. Between changes every
caller gets the same diagnostics dict: treat it as read-only (BackendStatus.diagnostics).
telemetry_age [s] is computed on each call.
"""

from __future__ import annotations

import time
from typing import Any

from backend.interface import BackendHealth, BackendStatus, LinkState, SteeringCommand
from rover_link.config import RoverLinkConfig
from rover_link.state import LinkShared


class StatusBuilder:
    """Builds RoverLinkBackend.status() for one backend (name, config and steering are fixed)."""

    def __init__(self, name: str, config: RoverLinkConfig, steering: SteeringCommand) -> None:
        self._name = name
        self._steering = steering
        self._url = config.url
        self._ros_version = config.ros_version
        self._command_path = config.command.path
        #: (details_version, estop) the cached diagnostics were built at; None: nothing built yet.
        self._built_at: tuple[int, bool] | None = None
        self._diagnostics: dict[str, Any] = {}
        self._refused: str | None = None

    def health(self, shared: LinkShared) -> BackendHealth:
        """The link's health now, without the diagnostics."""
        now = time.monotonic()
        with shared.lock:
            return self._health_locked(shared, now)

    def build(self, shared: LinkShared) -> BackendStatus:
        """The full status: the health and the diagnostics (the same dict until they change)."""
        now = time.monotonic()
        with shared.lock:
            health = self._health_locked(shared, now)
            return BackendStatus.from_health(health, diagnostics=self._diagnostics)

    def _health_locked(self, shared: LinkShared, now: float) -> BackendHealth:
        key = (shared.details_version, shared.estop)
        if key != self._built_at:
            # The refusal below comes from the notes, so a change rebuilds here too.
            self._rebuild_locked(shared)
            self._built_at = key
        refused = self._refused
        telemetry = shared.telemetry
        rtt = shared.notes["rtt_s"]
        message = shared.message if not refused else f"{shared.message}; {refused}"
        return BackendHealth(
            name=self._name,
            link=shared.link,
            healthy=shared.link is LinkState.CONNECTED and not refused,
            armed=shared.armed,
            requires_arming=True,
            message=message,
            telemetry_age=None if telemetry is None else now - telemetry.received,
            steering=self._steering,
            # The measured round trip (WebSocket pings), halved: the link is taken as symmetric.
            link_delay=None if rtt is None else rtt / 2.0,
        )

    def _rebuild_locked(self, shared: LinkShared) -> None:
        notes = shared.notes
        # Why the link will not move the rover though it may be connected, in order of weight.
        self._refused = notes["command_refused"] or notes["mode_error"] or notes["servo_conflict"]
        # A new dict, never the old one changed: a caller may still hold the previous diagnostics.
        self._diagnostics = {
            "url": self._url,
            "ros_version": self._ros_version,
            "estop_latched": shared.estop,
            "command_path": self._command_path,
            "server_statuses": shared.server_statuses,
            **notes,
            **shared.counters,
        }
