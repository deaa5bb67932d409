"""FoxgloveBridge: the live feed, its tick hook on the control loop and the guarded relay, started
in that order and stopped in reverse."""

from __future__ import annotations

import logging
import socket

from app.guard import HostOriginGuard
from app.settings import Settings
from control import ControlLoop
from kinematics import RoverGeometry

from .feed import LiveFeed
from .relay import FoxgloveRelay, RelayServer, bind_socket

log = logging.getLogger(__name__)


class FoxgloveBridge:
    """The Foxglove server of settings.foxglove (its port must be set) for `control`; `sock`, when
    given, is the public port already bound (bind_socket), else start() binds it."""

    def __init__(
        self, settings: Settings, control: ControlLoop, geometry: RoverGeometry, sock: socket.socket | None = None
    ) -> None:
        if settings.foxglove.foxglove_port is None:
            raise ValueError("FoxgloveBridge needs settings.foxglove.foxglove_port (0 picks a free one)")
        self.settings = settings
        self.control = control
        self.feed = LiveFeed(geometry, min(settings.foxglove.foxglove_rate_hz, settings.control.control_rate_hz))
        self.relay: RelayServer | None = None
        self._sock = sock

    @property
    def port(self) -> int | None:
        """The public Foxglove port, once started."""
        return None if self.relay is None else self.relay.port

    def url(self) -> str:
        host = self.settings.server.host
        return f"ws://{f'[{host}]' if ':' in host else host}:{self.port}/"

    def start(self) -> None:
        """Start everything; on a failure stop what had started and raise (OSError: port busy)."""
        try:
            self.feed.start()
            self.control.add_tick_hook(self._offer, wanted=self.feed.due)
            sock = self._sock or bind_socket(self.settings.server.host, self.settings.foxglove.foxglove_port)
            self.relay = RelayServer(self._guarded_relay, sock)
            self.relay.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Idempotent; every step runs."""
        if self.relay is not None:
            self.relay.stop()
        self.control.remove_tick_hook(self._offer)
        self.feed.stop()

    def _offer(self, state) -> None:
        # The simulated rover can be restarted with an edited geometry (POST /api/geometry).
        geometry = self.control.geometry
        if geometry is not self.feed.geometry:
            self.feed.use_geometry(geometry)
        self.feed.offer(state)

    def _guarded_relay(self, bound_port: int) -> HostOriginGuard:
        server = self.settings.server
        return HostOriginGuard(
            FoxgloveRelay(self.settings, self.control, self.feed.port),
            port=bound_port,
            bound_host=server.host,
            allowed_hosts=server.allowed_hosts,
            allowed_origins=[*server.allowed_origins, *self.settings.foxglove.foxglove_allowed_origins],
        )
