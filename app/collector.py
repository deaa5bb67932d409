"""The server process's garbage collector and GIL switching, set so web load cannot stall the
control loop (issue 20).

Measured: a full collection with the app's heap (PyBullet, viser, numba, FastAPI, all imported
and built) takes 170-250 ms, and it holds the GIL the 100 Hz loop needs; a page flooding
GET /api/preview made one every few seconds. So, once the runtime and viser are up:

- `gc.collect(); gc.freeze()` moves everything start-up made into the permanent generation,
  which no collection scans: a full collection then walks only what was made since, a few ms;
- the thresholds (THRESHOLDS) keep the young collections as they are (a few hundred µs) and make
  the older ones rarer: CPython 3.11 runs a full one only when the objects that survived to the
  old generation since the last one exceed a quarter of those it holds, so it stays rare as
  long as little survives;
- `sys.setswitchinterval(SWITCH_INTERVAL)`: a thread that wants the GIL asks the holder to drop
  it after this long (5 ms by default). The event loop's short syscalls give the GIL back and
  take it again before a waiting thread has woken, so the loop thread used to wait the whole
  interval behind 100 viewers' sends.

`CollectorWatch` times every collection (gc.callbacks) for the diagnostics endpoint.
"""

from __future__ import annotations

import gc
import sys
import threading
import time

#: Collection thresholds after start-up (gen 0 allocations, gen 1 and gen 2 collections).
THRESHOLDS = (700, 20, 100)
#: The interpreter's GIL switch interval while serving [s].
SWITCH_INTERVAL = 0.0005


class CollectorWatch:
    """Counts the collections of each generation and keeps the longest pause of each [s]."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._collections = [0, 0, 0]
        self._longest = [0.0, 0.0, 0.0]
        self._started: float | None = None

    def __call__(self, phase: str, info: dict) -> None:
        # Runs inside every collection: no allocation beyond a float, no logging.
        if phase == "start":
            self._started = time.perf_counter()
            return
        started, self._started = self._started, None
        if started is None:
            return
        pause = time.perf_counter() - started
        generation = info["generation"]
        with self._lock:
            self._collections[generation] += 1
            if pause > self._longest[generation]:
                self._longest[generation] = pause

    def report(self) -> dict:
        """The collector's settings and what it did since start(): counts and longest pauses [s]."""
        with self._lock:
            collections, longest = list(self._collections), list(self._longest)
        return {
            "frozen_objects": gc.get_freeze_count(),
            "thresholds": list(gc.get_threshold()),
            "switch_interval_s": sys.getswitchinterval(),
            "collections": collections,
            "longest_pause_s": longest,
        }


class Collector:
    """Freezes the start-up heap and tunes the collector for serving; stop() puts back what it
    changed (tests run many servers in one process)."""

    def __init__(self, thresholds: tuple[int, int, int] = THRESHOLDS, switch_interval: float = SWITCH_INTERVAL) -> None:
        self.thresholds = thresholds
        self.switch_interval = switch_interval
        self.watch = CollectorWatch()
        self._saved: tuple | None = None

    def start(self) -> None:
        """Call once start-up's objects exist (runtime and viser up)."""
        self._saved = (gc.get_threshold(), sys.getswitchinterval())
        gc.collect()
        gc.freeze()
        gc.set_threshold(*self.thresholds)
        sys.setswitchinterval(self.switch_interval)
        gc.callbacks.append(self.watch)

    def stop(self) -> None:
        if self._saved is None:
            return
        thresholds, interval = self._saved
        self._saved = None
        if self.watch in gc.callbacks:
            gc.callbacks.remove(self.watch)
        gc.set_threshold(*thresholds)
        sys.setswitchinterval(interval)
        gc.unfreeze()  # what start-up made is collectable again once the server is gone
