"""What the caller's threads and the link's loop thread share, behind one lock.

RoverLinkBackend's methods run on any thread; the loop thread (rover_link.link) alone talks to
the socket. They meet in one LinkShared: the app's latest command, the newest telemetry, the
link state and its message, arming and the e-stop latch, requests for zero bursts, the history
of state changes, and the notes, counters and server statuses the status reports. Every field is
read and written with `lock` held: methods named *_locked expect the caller to hold it, the
others take it. Notes, counters and server statuses change only through these methods, which
bump `details_version`, so rover_link.status can rebuild its details only when they changed.

Times are time.monotonic() [s].
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import math
import threading
import time
from typing import Any

from backend.interface import LinkState, Telemetry, WheelCommand
from rover_link.rosbridge import ServerStatus

LOG = logging.getLogger(__name__)

#: Link events kept for `history()`.
HISTORY_LENGTH = 200
#: Server status messages kept in the details.
STATUS_LENGTH = 20
#: The notes the status reports, in the order it reports them; None until something is noted.
NOTE_KEYS = (
    "rtt_s",
    "mode_requested",
    "mode_confirmed",
    "mode_error",
    "command_refused",
    "subscription_refused",
    "last_malformed",
    "last_bad_frame",
    "refusal",
    "servo_conflict",
)


@dataclasses.dataclass(frozen=True)
class LinkEvent:
    """A link-state or arming change: when (monotonic s), the state, why, and whether armed."""

    t: float
    link: LinkState
    message: str
    armed: bool


class LinkShared:
    """The lock and everything it guards (see the module docstring)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.command: WheelCommand | None = None
        self.telemetry: Telemetry | None = None
        self.link = LinkState.DISCONNECTED
        self.message = "not started"
        self.armed = False
        #: When the link was armed [monotonic s]; inf while disarmed, so no command counts.
        self.armed_at = math.inf
        self.estop = False
        self.estop_release_pending = False
        #: Zero bursts requested by other threads, not yet sent.
        self.bursts = 0
        #: Where the rover's odometry is re-based to, and the transform once the next odom came.
        self.odom_rebase_target: tuple[float, float, float] | None = None
        self.odom_rebase: tuple[float, float, float] | None = None
        self.history: collections.deque[LinkEvent] = collections.deque(maxlen=HISTORY_LENGTH)
        #: The newest server statuses as plain dicts, converted once on arrival. Replaced, never
        #: mutated, so a status already handed out never changes under its reader.
        self.server_statuses: list[dict[str, Any]] = []
        self.counters = collections.Counter[str]()
        self.notes: dict[str, Any] = dict.fromkeys(NOTE_KEYS)
        #: Bumped whenever notes, counters or server statuses change.
        self.details_version = 0
        #: Loop-side signals (set from other threads with call_soon_threadsafe): look at the
        #: requests now; close for good.
        self.wake = asyncio.Event()
        self.closing = asyncio.Event()
        self.record_locked(LinkState.DISCONNECTED, "not started")

    def record_locked(self, link: LinkState, message: str) -> None:
        self.history.append(LinkEvent(time.monotonic(), link, message, self.armed))

    def set_locked(self, link: LinkState, message: str) -> None:
        """The link is now `link`, because `message`; a change of state goes into the history."""
        if link is not self.link:
            self.record_locked(link, message)
            LOG.info("rover link %s: %s", link.value, message)
        self.link = link
        self.message = message

    def set(self, link: LinkState, message: str) -> None:
        with self.lock:
            self.set_locked(link, message)

    def disarm_locked(self, why: str) -> None:
        if self.armed:
            self.armed = False
            self.armed_at = math.inf
            self.record_locked(self.link, why)

    def note_locked(self, **values: Any) -> None:
        """Set notes (keys of NOTE_KEYS); only a real change bumps details_version."""
        for key, value in values.items():
            if key not in self.notes or self.notes[key] != value:
                self.notes[key] = value
                self.details_version += 1

    def note(self, **values: Any) -> None:
        with self.lock:
            self.note_locked(**values)

    def count_locked(self, key: str, n: int = 1) -> None:
        self.counters[key] += n
        self.details_version += 1

    def count(self, key: str, n: int = 1) -> None:
        with self.lock:
            self.count_locked(key, n)

    def add_server_status(self, status: ServerStatus) -> None:
        """Keep a status the server sent (the newest STATUS_LENGTH) and count it by level."""
        with self.lock:
            self.server_statuses = [*self.server_statuses, dataclasses.asdict(status)][-STATUS_LENGTH:]
            self.count_locked(f"server_{status.level or 'unknown'}")
