"""Requests from other threads that need an answer, the e-stop release and the arm: queued for the
control loop's thread, which owns the backend, and awaited by the caller with a deadline.

The caller waits at most REQUEST_DEADLINE [s] for the loop to take a request, and as long again
for the loop to apply one it took. A request not taken by then is withdrawn (it will never be
applied) and refused; one taken but not finished is refused with "check the state". When no loop
thread takes requests (not started, stopped) or the caller is the loop thread itself, the caller
applies the request on its own thread under the same rules.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from backend.interface import ArmRefused

from .safety import EStopLatched

#: Longest a release or arm waits for the control loop to take it, and again to apply it [s].
REQUEST_DEADLINE = 1.0

#: Request kinds.
RELEASE = "release"
ARM = "arm"


class Request:
    """A release or an arm for the loop thread to apply; the caller waits on `done`, then
    re-raises `error` when there is one. generation: the e-stop generation a release began with."""

    __slots__ = ("kind", "generation", "done", "error")

    def __init__(self, kind: str, generation: int = 0) -> None:
        if kind not in (RELEASE, ARM):
            raise ValueError(f"request kind must be {RELEASE!r} or {ARM!r}, got {kind!r}")
        self.kind = kind
        self.generation = generation
        self.done = threading.Event()
        self.error: Exception | None = None

    def late(self, applying: bool) -> Exception:
        """The refusal for a request the loop did not apply in time: withdrawn before the loop
        took it, or (applying) taken but not finished."""
        if self.kind == RELEASE:
            outcome = "may still be latched: check the state" if applying else "stays latched"
            return EStopLatched(
                f"the control loop {'has not finished' if applying else 'did not take'} the e-stop release "
                f"within {REQUEST_DEADLINE} s; the e-stop {outcome} and release again"
            )
        outcome = "may not be armed: check the state" if applying else "is not armed"
        return ArmRefused(
            f"the control loop {'has not finished' if applying else 'did not take'} the arm request "
            f"within {REQUEST_DEADLINE} s; the backend {outcome} and arm again"
        )


class Mailbox:
    """The queue between the port methods and the loop thread.

    handler(request) applies one request on whichever thread runs it; an exception it raises is
    handed to the waiting caller, which raises it. Thread-safe.
    """

    def __init__(self, handler: Callable[[Request], None]) -> None:
        self._handler = handler
        self._lock = threading.Lock()
        self._owner: threading.Thread | None = None  # the loop thread taking requests, if any (_lock)
        self._queue: list[Request] = []  # (_lock)

    def open(self, owner: threading.Thread) -> None:
        """From now on requests from other threads queue for `owner`, the loop thread."""
        with self._lock:
            self._owner = owner

    def close(self) -> list[Request]:
        """Stop queueing (callers apply their own requests again); return the requests the loop
        had not taken, for the caller to apply."""
        with self._lock:
            self._owner = None
            pending, self._queue = self._queue, []
        return pending

    @property
    def pending(self) -> bool:
        """Whether requests are queued. Read without the lock, so cheap enough for every tick: a
        request queued just now waits one tick."""
        return bool(self._queue)

    def submit(self, request: Request) -> None:
        """Have the loop thread apply `request` and wait for it (see the module docstring);
        raise the request's error, or its refusal when the loop was too late."""
        with self._lock:
            queued = self._owner is not None and threading.current_thread() is not self._owner
            if queued:
                self._queue.append(request)
        if not queued:
            self.apply(request)
        elif not request.done.wait(REQUEST_DEADLINE):
            with self._lock:
                taken = request not in self._queue
                if not taken:
                    self._queue.remove(request)
            if not taken or not request.done.wait(REQUEST_DEADLINE):
                raise request.late(applying=taken)
        if request.error is not None:
            raise request.error

    def apply_queued(self) -> None:
        """Apply every queued request (the loop thread, at the start of a tick)."""
        with self._lock:
            requests, self._queue = self._queue, []
        for request in requests:
            self.apply(request)

    def apply(self, request: Request) -> None:
        """Apply one request here and wake its caller; never raises."""
        try:
            self._handler(request)
        except Exception as error:  # handed to the caller, which raises it
            request.error = error
        finally:
            request.done.set()
