"""The rules every WebSocket client that can drive lives by (the teleop page's WS /api/teleop
and a Foxglove connection's /cmd_vel), in one place:

- the token: presented as 'Authorization: Bearer <token>' or '?token=<token>' on the handshake;
  a connection without a valid one (when a token is set) may watch, not drive, and one that
  presented a wrong or empty token is told so once, on connecting;
- keep-alive: any frame from the client, even one that is refused, counts against the control
  lease's silence timeout (the lease extends only for its holder);
- the lease: closing the connection releases it, and the rover decelerates.

What each protocol drives with (frames, Twists) and how it replies stays with the protocol.
"""

from __future__ import annotations

import dataclasses

from starlette.requests import HTTPConnection

from app.api.deps import bearer, token_problem
from app.settings import Settings
from control import ControlLoop


def presented_token(connection: HTTPConnection) -> str | None:
    """The token a handshake presents: its bearer header, else its ?token= query parameter."""
    return bearer(
        connection.headers.get("authorization")
    ) or connection.query_params.get("token")


@dataclasses.dataclass(frozen=True)
class Admission:
    """What a connecting client may do: `can_drive`, and `notice`, the one line to tell a client
    whose token was refused that it is connected to watch only (None when there is nothing to say)."""

    can_drive: bool
    notice: str | None


def admit(settings: Settings, connection: HTTPConnection) -> Admission:
    """The token rule, applied to a WebSocket handshake."""
    provided = presented_token(connection)
    problem = token_problem(settings, provided)
    notice = (
        f"{problem[1]}: connected to watch only"
        if provided and problem is not None
        else None
    )
    return Admission(problem is None, notice)


class DrivingClient:
    """One driving connection's hold on the control lease: `source` names it there ("ws:N",
    "foxglove:N")."""

    def __init__(self, control: ControlLoop, source: str, can_drive: bool) -> None:
        self.control = control
        self.source = source
        self.can_drive = can_drive

    def heard(self) -> None:
        """A frame arrived: it is not silence, whatever becomes of it."""
        self.control.keepalive(self.source)

    def close(self) -> None:
        """The connection is gone: give the lease up (a no-op when it holds none)."""
        self.control.release_control(self.source)
