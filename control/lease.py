"""The control lease: one client drives, the others watch.

A lease belongs to a source name ("ws:3", "rest:127.0.0.1", "viser:0"). It lasts while its holder
keeps talking: each acquire or refresh extends it to `now + max(timeout, hold)` [s], and it ends
by itself after `timeout` seconds of silence. Thread-safe; times are time.monotonic() [s].
"""

from __future__ import annotations

import threading


class LeaseError(RuntimeError):
    """Another client holds the lease. `holder` names it."""

    def __init__(self, holder: str, action: str) -> None:
        super().__init__(f"cannot {action}: client {holder!r} holds control; wait until it releases or falls silent")
        self.holder = holder


class Lease:
    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"lease timeout must be positive [s], got {timeout_s}")
        self.timeout_s = float(timeout_s)
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._expires = 0.0

    def holder(self, now: float) -> str | None:
        """The live holder at time now [s], or None."""
        with self._lock:
            return self._live(now)

    def acquire(self, source: str, now: float, action: str = "take control", hold_s: float = 0.0) -> None:
        """Take the lease if free, or extend it if `source` has it; LeaseError otherwise."""
        with self._lock:
            holder = self._live(now)
            if holder is not None and holder != source:
                raise LeaseError(holder, action)
            until = now + max(self.timeout_s, hold_s)
            self._expires = max(self._expires, until) if holder == source else until
            self._holder = source

    def check(self, source: str, now: float, action: str) -> None:
        """Allow an action when the lease is free or `source` holds it (refreshing it then)."""
        with self._lock:
            holder = self._live(now)
            if holder is None:
                return
            if holder != source:
                raise LeaseError(holder, action)
            self._expires = max(self._expires, now + self.timeout_s)

    def touch(self, source: str, now: float) -> bool:
        """Count a message from `source` as activity: extends the lease if it holds it."""
        with self._lock:
            if self._live(now) != source:
                return False
            self._expires = max(self._expires, now + self.timeout_s)
            return True

    def release(self, source: str) -> bool:
        """Give the lease up; False when `source` did not hold it."""
        with self._lock:
            if self._holder != source:
                return False
            self._holder = None
            self._expires = 0.0
            return True

    def _live(self, now: float) -> str | None:
        if self._holder is not None and now >= self._expires:
            self._holder = None
        return self._holder
