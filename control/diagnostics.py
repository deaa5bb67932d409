"""The control loop's timing statistics: how late each tick started behind its schedule and how
long it computed [s], kept in preallocated rings over the last DIAGNOSTIC_WINDOW ticks, with the
counts of skipped ticks (overruns) and of ticks that failed with an error. The window is long
enough for a 30 s bench window and its p99.9 (`archimede bench hostile`).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

#: How many recent ticks the jitter statistics cover.
DIAGNOSTIC_WINDOW = 8192


class Diagnostics:
    """Written by the loop thread once per tick without allocating; read from any thread.

    rate_hz [Hz] and period [s]: the loop's rate, reported with the statistics.
    overruns, errors: counts the loop thread increments (ticks skipped, ticks failed).
    """

    def __init__(self, rate_hz: float, period: float) -> None:
        self._rate_hz = rate_hz
        self._period = period
        self._lock = threading.Lock()
        self._late = np.zeros(DIAGNOSTIC_WINDOW)
        self._busy = np.zeros(DIAGNOSTIC_WINDOW)
        self._index = 0  # ticks recorded so far; the next slot is _index % DIAGNOSTIC_WINDOW
        self.overruns = 0
        self.errors = 0

    def record(self, late: float, busy: float) -> None:
        """One tick: started `late` [s] behind schedule, computed for `busy` [s]."""
        with self._lock:
            index = self._index % DIAGNOSTIC_WINDOW
            self._late[index] = late
            self._busy[index] = busy
            self._index += 1

    def report(self, ticks: int, window_s: float | None = None) -> dict[str, Any]:
        """Statistics over the last `window_s` [s] (at most DIAGNOSTIC_WINDOW ticks, the default):
        p50, p99, p99.9 and max of the lateness and the compute time per tick [s]; ticks: how many
        ticks the loop has published."""
        with self._lock:
            count = min(self._index, DIAGNOSTIC_WINDOW)
            if window_s is not None:
                count = min(count, max(1, round(window_s / self._period)))
            # The newest `count` entries of the ring, in any order (only statistics are taken).
            index = (self._index - 1 - np.arange(count)) % DIAGNOSTIC_WINDOW
            late = self._late[index]
            busy = self._busy[index]
            overruns, errors = self.overruns, self.errors
        return {
            "rate_hz": self._rate_hz,
            "window_ticks": int(count),
            "period_s": self._period,
            "ticks": ticks,
            "overruns": overruns,
            "errors": errors,
            "lateness_s": _stats(late),
            "compute_s": _stats(busy),
        }


def _stats(values: np.ndarray) -> dict[str, float | None]:
    """p50, p99, p99.9 and max of `values` [s], or None each when there are none."""
    if values.size == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None}
    p50, p99, p999 = np.percentile(values, [50, 99, 99.9])
    return {"p50": float(p50), "p99": float(p99), "p999": float(p999), "max": float(values.max())}
