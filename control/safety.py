"""The control loop's safety gate: the e-stop latch, the send lock, arming, faults and the safe
state they all lead to.

The e-stop invariant: once estop() has returned, no command with a non-zero wheel speed or twist
reaches the backend until a release that began after it. Three pieces make it hold:
- estop() counts a generation and latches, under the send lock, before it calls Backend.estop();
- a release clears the latch only if no e-stop came since the generation it began with, checked
  and cleared under the send lock, so no e-stop can come between the check and the unlatch;
- a tick sends under the same send lock and re-checks the generation it read at its start: an
  e-stop in mid-tick turns that tick's command into a stop.
stop() closes the sends under the send lock before it joins the loop thread: a tick sending at
that moment finishes first, and a later one sends nothing.

Faults (backend unhealthy, no telemetry, telemetry older than the timeout, non-finite joints)
and e-stops lead to one safe state: wheels stopped at once (no ramp), steering held, and the
drive input must go neutral (zero or silent) before the rover moves again, so a held key does not
restart it by surprise. A backend that needs arming gets no motion until it is armed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np

from backend.interface import ArmRefused, Backend, BackendHealth, Telemetry, WheelCommand
from kinematics import ControlOutput, PhaseController

from .estimator import finite_joints
from .schedule import Watchdog

log = logging.getLogger(__name__)


class EStopLatched(RuntimeError):
    """Motion was asked for while the e-stop is latched."""


class UnknownEStop(ValueError):
    """A release named an e-stop generation that has not happened yet: a bad value for the
    loop, a conflict with the rover's state for the API (409)."""


def fault_reason(telemetry: Telemetry | None, status: BackendHealth, now: float, timeout_s: float) -> str | None:
    """Why the rover must stop this tick, or None when the backend and its telemetry are fine.

    now [s]: the tick's time on the clock telemetry.received uses; timeout_s [s]: the oldest
    telemetry allowed.
    """
    if not status.healthy:
        return f"backend {status.name} unhealthy ({status.link.value}): {status.message or 'no reason given'}"
    if telemetry is None:
        return f"no telemetry from backend {status.name} yet"
    age = now - telemetry.received
    if age > timeout_s:
        return f"telemetry stale: {age:.2f} s old > {timeout_s:.2f} s"
    if not finite_joints(telemetry):
        return "telemetry has non-finite joint values"
    return None


class SafetyGate:
    """Guards every backend call that can start or stop motion (the tick's send, estop, release,
    arm) with one send lock, and keeps the e-stop latch.

    lock: the control loop's state lock. It guards `latched`, `source` (who latched it) and
    `generation` (how many times estop() latched it, 0 at start); read them under it. It also
    guards `watchdog`, the operator's drive request, which an e-stop expires together with the
    latch. The send lock is always taken before `lock`, never inside it.
    `inhibit` (the input must go neutral before moving again) belongs to the loop thread.
    """

    def __init__(self, backend: Backend, lock: threading.Lock, watchdog: Watchdog) -> None:
        self._backend = backend
        self._lock = lock
        self._watchdog = watchdog
        # Taken by every backend call that can start or stop motion, outside _lock: estop()
        # returning means no send is under way that read the latch before it.
        self._send_lock = threading.Lock()
        self._sender: threading.Thread | None = None  # the one thread whose ticks may send (_send_lock)
        self.latched = False
        self.source: str | None = None
        self.generation = 0
        self.inhibit = False
        self._still = np.zeros(3)  # the target while the rover must not move

    # ---------------------------------------------------------------- who may send
    def open_sends(self, sender: threading.Thread) -> None:
        """Let the ticks of `sender`, the loop thread, send commands."""
        with self._send_lock:
            self._sender = sender

    def close_sends(self) -> None:
        """No tick sends any more once this returns (one sending now finishes first)."""
        with self._send_lock:
            self._sender = None

    def send(self, generation: int, command: Callable[[bool, str | None], WheelCommand]) -> None:
        """Send this tick's command, unless the sends are closed or this is not the loop thread.

        generation: the e-stop generation the tick read at its start. command(overtaken, source)
        builds the command under the send lock; overtaken is True when an e-stop (by `source`)
        came since `generation`, and the command must then be a stop.
        """
        with self._send_lock:
            if self._sender is not threading.current_thread():
                return  # stop() has closed the sends
            with self._lock:
                overtaken = self.generation != generation
                source = self.source
            self._backend.send(command(overtaken, source))

    def stop_wheels(self) -> None:
        """Backend.stop() from the loop thread after a failed tick, unless the sends are closed."""
        with self._send_lock:
            if self._sender is threading.current_thread():
                try:
                    self._backend.stop()
                except Exception:
                    log.exception("backend.stop() failed after a control error")

    def use_backend(self, backend: Backend) -> None:
        """Guard `backend` from now on (the loop is stopped: its sends are closed). A latched
        e-stop is asserted on it at once, so the latch holds on the new backend too."""
        with self._send_lock:
            self._backend = backend
            with self._lock:
                latched = self.latched
            if latched:
                backend.estop()

    # ---------------------------------------------------------------- e-stop and arming
    def estop(self, source: str) -> None:
        """Latch here and in the backend (Backend.estop()) on the caller's thread, and expire
        the drive request. When it returns, no moving command goes out until a release that
        began after it."""
        with self._send_lock:
            with self._lock:
                self.latched = True
                self.source = source
                self.generation += 1
                self._watchdog.expire()
            try:
                self._backend.estop()
            except Exception:
                # The latch above already holds the wheel goals at zero from the next tick; a
                # direct stop is the fastest fallback.
                log.exception("backend.estop() failed; falling back to backend.stop()")
                self._backend.stop()

    def release(self, generation: int) -> None:
        """Unlatch the backend's e-stop, then this one, if no e-stop came since `generation`
        (the one the release began with); EStopLatched otherwise (the latch stays)."""
        with self._send_lock:  # no e-stop can come between the check and the unlatch
            with self._lock:
                latched, current, source = self.latched, self.generation, self.source
            if latched and current != generation:
                raise EStopLatched(
                    f"e-stop pressed again by {source!r} after this release began; it stays latched: release it again"
                )
            self._backend.release_estop()
            with self._lock:
                self.latched = False
                self.source = None

    def arm(self) -> None:
        """Backend.arm(); ArmRefused with the backend's reason when it cannot arm now."""
        with self._send_lock:
            try:
                self._backend.arm()
            except ArmRefused:
                raise
            except RuntimeError as error:  # backends may raise their own RuntimeError subclass
                raise ArmRefused(str(error) or f"{type(error).__name__} from backend {self._backend.name}") from error

    # ---------------------------------------------------------------- the safe state
    def hold(self, controller: PhaseController) -> ControlOutput:
        """Enter the safe state: wheels stopped at once (no ramp), steering held where it is, and
        the drive input must go neutral before the rover moves again. Returns the controller's
        output for this tick."""
        controller.halt()
        self.inhibit = True
        return controller.output()

    def admit(self, target: np.ndarray, fresh: bool, status: BackendHealth) -> tuple[np.ndarray, str]:
        """On a tick with no e-stop and no fault: the twist the controller may follow (`target`
        [vx m/s, vy m/s, wz rad/s] or zero) and what the operator must be told ("" when fine).

        Zero while the input has not gone neutral since the safe state, or while the backend
        needs arming and is not armed; fresh: whether the drive request still holds.
        """
        admitted, message = target, ""
        moving = bool(np.any(target))
        if self.inhibit:
            if fresh and moving:
                admitted = self._still
                message = "release the drive controls (or send a zero command) to drive again"
            else:
                self.inhibit = False
        if status.requires_arming and not status.armed and moving:
            admitted = self._still
            message = "backend not armed: send arm before driving"
        return admitted, message
