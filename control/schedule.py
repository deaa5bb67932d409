"""The control loop's timing: the tick clock that keeps a fixed period, and the watchdog that ends
a drive request after its duration.

Times are the loop's clock (time.monotonic(), the clock backends stamp telemetry with) [s].
"""

from __future__ import annotations

import math
from collections.abc import Callable


class TickClock:
    """Ticks every `period` [s] on `clock`, from the moment it is made.

    A tick that starts after its due time is late by the difference (begin() reports it). When the
    loop falls further behind than one period, the ticks it missed are skipped, not burst through
    to catch up (advance() counts them as overruns).
    """

    def __init__(self, clock: Callable[[], float], period: float) -> None:
        self._clock = clock
        self._period = period
        self._due = clock()

    def begin(self) -> tuple[float, float]:
        """Start a tick: (its start time [s], its lateness behind schedule [s], >= 0 in practice)."""
        start = self._clock()
        return start, start - self._due

    def advance(self) -> int:
        """Schedule the next tick one period after this one's due time; return how many ticks
        were skipped because that time has already passed (0 when on schedule)."""
        self._due += self._period
        now = self._clock()
        if self._due >= now:
            return 0
        missed = math.ceil((now - self._due) / self._period)
        self._due += missed * self._period
        return missed

    def remaining(self) -> float:
        """Time left until the next tick is due [s]; 0 when it is due already."""
        return max(0.0, self._due - self._clock())


class Watchdog:
    """The lifetime of the operator's drive request: fresh until `until` [s], after which the
    loop's target is zero and the ramp decelerates the rover.

    Not thread-safe by itself: its owner guards it with the lock the request is written under.
    """

    __slots__ = ("until",)

    def __init__(self) -> None:
        self.until = -math.inf  # no request yet: stale

    def feed(self, now: float, duration: float) -> None:
        """A request at `now` [s] that lives `duration` [s]."""
        self.until = now + duration

    def expire(self) -> None:
        """End the request at once (e-stop, reset): stale from now on."""
        self.until = -math.inf

    def shorten(self, now: float) -> None:
        """End the request no later than `now` [s] (the lease was given up)."""
        self.until = min(self.until, now)

    def fresh(self, now: float) -> bool:
        """Whether the request still holds at `now` [s]."""
        return now <= self.until
