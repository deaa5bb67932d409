"""DelayedBackend: any Backend behind a link that delays everything by the same time each way,
as a rover on the Moon (about 1.3 s) or a slow radio relay would.

Every command the app sends reaches the inner backend `delay` seconds later, in order, and every
telemetry sample the inner backend publishes reaches the app `delay` seconds after it was
published. What goes through the delay and what does not, and why:

- send(), stop(), estop() and release_estop() are link traffic: they are queued and handed to the
  inner backend at their due time, in the order they were made. The e-stop is delayed too,
  because the point of the wrapper is to show what a real delayed link does: the app latches at
  once and sends only stops from then on, but the rover executes what was already in flight and
  stops `delay` seconds after the press. Nothing moving can overtake the e-stop (the queue keeps
  the order), so the rover always stops.
- A command is re-stamped when it is handed over: its age at the rover counts from its arrival,
  since the app's stamps say nothing about freshness across the link (the inner backend's own
  watchdog still stops the wheels when the stream of arrivals ends).
- Telemetry keeps its stamp (the rover's clock) and gets `received` = the time it reached the
  app, so the control loop's telemetry timeout measures gaps in the delayed stream.
- reset() is not link traffic (it rebuilds the simulated world): it goes to the inner backend at
  once and drops the telemetry in flight, which shows the world before the reset, and the drive
  commands in flight, which would move the rover the app has just put back stopped (an e-stop
  or its release in flight still arrives, in order). The app then
  hears nothing for `delay` seconds; a delay above the control loop's telemetry timeout shows as
  a short fault that clears when the first sample after the reset arrives.
- arm() and disarm() answer at once (arm may refuse, and the caller needs the answer).
- health() and status() are the inner backend's, with telemetry_age of the delayed stream and
  link_delay = `delay` (BackendHealth.link_delay).
- close() drops everything in flight and closes the inner backend, which stops its wheels.

One thread ("link-delay") hands commands over and collects telemetry; pump() does one round of
that work, so a caller that steps a simulation in lockstep can run it without the thread
(threaded=False). Times are on `clock` [s] (time.monotonic by default; the inner backend's
command stamps must be on the same clock); the thread waits in wall time, so a threaded
DelayedBackend needs a clock that runs at the wall clock's rate.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable

from .interface import Backend, BackendHealth, BackendStatus, Telemetry, WheelCommand

log = logging.getLogger(__name__)

#: The longest delay each way a DelayedBackend takes [s].
MAX_DELAY = 5.0
#: How often the thread looks for new telemetry from the inner backend [s].
POLL_PERIOD = 0.002
#: How long close() waits for the thread [s].
JOIN_TIMEOUT = 2.0

#: Kinds of queued link traffic.
_SEND, _STOP, _ESTOP, _RELEASE = "send", "stop", "estop", "release"


class DelayedBackend(Backend):
    """`inner` behind a link of `delay` seconds each way (0 < delay <= MAX_DELAY).

    clock: the time source [s], shared with the inner backend's command stamps; threaded: run the
    delivery thread after start() (False: the caller calls pump() itself).
    """

    def __init__(
        self, inner: Backend, delay: float, *, clock: Callable[[], float] = time.monotonic, threaded: bool = True
    ) -> None:
        if not (isinstance(delay, (int, float)) and math.isfinite(delay) and 0.0 < delay <= MAX_DELAY):
            raise ValueError(f"delay must be in (0, {MAX_DELAY}] s each way, got {delay!r}")
        self._inner = inner
        self.delay = float(delay)
        self.name = inner.name
        self._clock = clock
        self._threaded = threaded
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        # (due [s], kind, command or None), in the order made; due times never decrease.
        self._outbound: collections.deque[tuple[float, str, WheelCommand | None]] = collections.deque()
        # (due [s], telemetry as the inner backend published it).
        self._inbound: collections.deque[tuple[float, Telemetry]] = collections.deque()
        self._seen: Telemetry | None = None  # the inner backend's newest sample, already queued
        self._telemetry: Telemetry | None = None  # the newest sample that has reached the app
        self._delivered = 0
        self._thread: threading.Thread | None = None
        self._closed = False

    @property
    def inner(self) -> Backend:
        """The backend behind the link (for what is not link traffic: the simulation's soil)."""
        return self._inner

    # -- Backend interface ----------------------------------------------------------------------
    def start(self) -> None:
        """Start the inner backend, then the delivery thread (when threaded). Idempotent."""
        self._inner.start()
        with self._lock:
            if self._closed:
                raise RuntimeError("this DelayedBackend is closed; create a new one")
            if not self._threaded or self._thread is not None:
                return
            self._thread = threading.Thread(target=self._run, name="link-delay", daemon=True)
            self._thread.start()

    def send(self, command: WheelCommand) -> None:
        if not isinstance(command, WheelCommand):
            raise ValueError(f"send() takes a backend.interface.WheelCommand, got {type(command).__name__}")
        self._queue(_SEND, command)

    def stop(self) -> None:
        self._queue(_STOP, None)

    def estop(self) -> None:
        self._queue(_ESTOP, None)

    def release_estop(self) -> None:
        self._queue(_RELEASE, None)

    def latest(self) -> Telemetry | None:
        return self._telemetry

    def health(self) -> BackendHealth:
        h = self._inner.health()
        return BackendHealth(
            h.name, h.link, h.healthy, h.armed, h.requires_arming, h.message, self._age(), h.steering, self.delay
        )

    def status(self) -> BackendStatus:
        status = self._inner.status()
        with self._lock:
            in_flight = {"commands_in_flight": len(self._outbound), "telemetry_in_flight": len(self._inbound)}
        return dataclasses.replace(
            status, telemetry_age=self._age(), link_delay=self.delay,
            diagnostics={**status.diagnostics, "link_delay_s": self.delay, **in_flight},
        )

    def check_reset_pose(self, pose: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        return self._inner.check_reset_pose(pose)

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        with self._lock:
            self._outbound = collections.deque(item for item in self._outbound if item[1] in (_ESTOP, _RELEASE))
        self._inner.reset(pose)
        with self._lock:
            self._inbound.clear()

    def arm(self) -> None:
        self._inner.arm()

    def disarm(self) -> None:
        self._inner.disarm()

    def close(self) -> None:
        """Drop the traffic in flight, end the thread, close the inner backend. Idempotent."""
        with self._lock:
            self._closed = True
            self._outbound.clear()
            self._inbound.clear()
            thread = self._thread
            self._wake.notify_all()
        if thread is not None and thread is not threading.current_thread():
            thread.join(JOIN_TIMEOUT)
        self._inner.close()

    # -- the link -------------------------------------------------------------------------------
    def pump(self) -> float | None:
        """Hand over the commands that are due, take the inner backend's newest telemetry into
        the link and deliver the samples that are due. Returns when the next queued item is due
        [s, on clock], None when nothing is queued."""
        now = self._clock()
        due_out: list[tuple[float, str, WheelCommand | None]] = []
        with self._lock:
            if self._closed:
                return None
            while self._outbound and self._outbound[0][0] <= now:
                due_out.append(self._outbound.popleft())
        # Outside the lock: the inner backend takes its own.
        for _, kind, command in due_out:
            try:  # one refused item must not lose the ones after it (an e-stop among them)
                if command is not None:  # a send: the only traffic that carries a command
                    self._inner.send(dataclasses.replace(command, stamp=self._clock()))
                elif kind == _STOP:
                    self._inner.stop()
                elif kind == _ESTOP:
                    self._inner.estop()
                else:
                    self._inner.release_estop()
            except Exception:
                log.exception("link delay: the inner backend refused a %s", kind)
        sample = self._inner.latest()
        now = self._clock()
        with self._lock:
            if sample is not None and sample is not self._seen:
                self._seen = sample
                self._inbound.append((now + self.delay, sample))
            newest = None
            while self._inbound and self._inbound[0][0] <= now:
                due, newest = self._inbound.popleft()
                newest = dataclasses.replace(newest, received=due)
                self._delivered += 1
            if newest is not None:
                self._telemetry = newest
            heads = [queue[0][0] for queue in (self._outbound, self._inbound) if queue]
        return min(heads) if heads else None

    def _queue(self, kind: str, command: WheelCommand | None) -> None:
        with self._lock:
            if self._closed:
                return
            self._outbound.append((self._clock() + self.delay, kind, command))

    def _age(self) -> float | None:
        telemetry = self._telemetry
        return None if telemetry is None else self._clock() - telemetry.received

    def _run(self) -> None:
        while True:
            try:
                next_due = self.pump()
            except Exception:  # the thread must outlive a failing inner backend: it carries the e-stop
                log.exception("link delay: a delivery round failed")
                next_due = None
            with self._lock:
                if self._closed:
                    return
                wait = POLL_PERIOD if next_due is None else min(POLL_PERIOD, max(0.0, next_due - self._clock()))
                self._wake.wait(wait)
