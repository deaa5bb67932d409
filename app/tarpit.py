"""Refusals that cost a flooder its time rather than the server's (issue 20).

A refusal answered at once is an invitation: a page or script that loops on a refused request
gets the next refusal back in a fraction of a millisecond, and at hundreds of requests a second
the HTTP handling alone took the whole interpreter the control loop shares (measured: 761
refused requests/s from four threads, the server at 96 % of a core). So a client refused more
than FREE_REFUSALS times within WINDOW_S gets each further refusal after HOLD_S: the request
waits on the event loop, which costs nothing while it waits, and the flooder's connection is
held. A browser opens at most six connections to a host, so a hostile page is held to a few
requests a second; a client refused now and then (a person, a test) is answered at once.

Clients are whatever key the caller names (an address and the page that sent the request); at
most MAX_CLIENTS are remembered, the least recently refused forgotten first.
"""

from __future__ import annotations

import asyncio
import collections
import time
from collections.abc import Callable, Hashable

#: Refusals of one client within WINDOW_S [s] answered at once; later ones wait HOLD_S [s].
FREE_REFUSALS = 10
WINDOW_S = 1.0
HOLD_S = 1.0
#: Clients remembered at most.
MAX_CLIENTS = 4096


class Tarpit:
    """Per-client refusal counts over a fixed window; `hold(key)` waits before a refusal."""

    def __init__(
        self,
        free: int = FREE_REFUSALS,
        window_s: float = WINDOW_S,
        hold_s: float = HOLD_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if free < 0 or window_s <= 0.0 or hold_s < 0.0:
            raise ValueError(f"free >= 0, window_s > 0 and hold_s >= 0 [s], got {free}, {window_s}, {hold_s}")
        self.free, self.window_s, self.hold_s = free, window_s, hold_s
        self._clock = clock
        # key -> (window start [s], refusals in it); touched only on the event loop.
        self._clients: collections.OrderedDict[Hashable, tuple[float, int]] = collections.OrderedDict()

    def delay(self, key: Hashable) -> float:
        """Count one refusal of `key`; how long to hold its answer [s] (0: answer at once)."""
        now = self._clock()
        start, count = self._clients.pop(key, (now, 0))
        if now - start >= self.window_s:
            start, count = now, 0
        count += 1
        self._clients[key] = (start, count)
        if len(self._clients) > MAX_CLIENTS:
            self._clients.popitem(last=False)
        return self.hold_s if count > self.free else 0.0

    async def hold(self, key: Hashable) -> None:
        """Wait before refusing `key` as delay() says."""
        seconds = self.delay(key)
        if seconds > 0.0:
            await asyncio.sleep(seconds)
