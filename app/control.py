"""The server-side control loop: operator command -> drive mode -> kinematics.PhaseController
(solve, transition planner, stop -> re-steer -> confirm -> drive, ramps) -> backend, and
telemetry -> least-squares odometry -> RoverState.

One thread runs `_tick_once` at a fixed rate. Everything the operator can ask goes through the
thread-safe ControlPort methods. Drive, mode, policy, limits and reset only record the request
under a lock; the loop applies it on its next tick. Release of the e-stop and arm are requests
with an answer: they are queued for the loop thread, which owns the backend, and the caller waits
(at most REQUEST_DEADLINE) for the loop to apply them; without a running loop the caller's thread
applies them under the same rules. The e-stop alone acts at once on the caller's thread.
Conventions: REP-103, wheel order FL, FR, RL, RR, SI units and radians; times are
time.monotonic() [s] unless named otherwise.

Safety rules, all applied in `_tick_once`:
- watchdog: a drive request lives `duration` seconds (default the watchdog period); after that
  the target is zero and the ramp decelerates the rover;
- e-stop: latched here and in the backend (Backend.estop(), e.g. the rover link's own latch and
  e-stop topic) until released; wheels stop at once (no ramp). Once estop() has returned no
  command with a non-zero wheel speed or twist is sent until a release that began after it:
  estop() counts a generation, a release clears the latch only if no e-stop came since the
  generation it began with, and the tick sends under the same send lock as estop() takes,
  re-checking the generation it read (an e-stop in mid-tick turns that tick's command into a stop);
- fault: backend unhealthy, no telemetry, or telemetry older than telemetry_timeout_s -> stop,
  Phase.FAULT, and the reason in RoverState.message;
- after an e-stop or a fault the drive input must go neutral (zero or silent) before the rover
  moves again, so a held key does not restart it by surprise.

Tick hooks (add_tick_hook) get the RoverState of every tick on the loop thread, e.g. the
recorder; they must not block.

Commands: WheelCommand.mode is the mode the goals were solved in (PhaseController.goal_mode), not
the one asked for: the old mode while decelerating before a switch. A backend whose rover steers
itself from the twist (BackendStatus.steering is BODY_TWIST) gets re-steers at creep speed
(settings.control.creep_speed) instead of zeros; the loop reads that from the status every tick.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from backend.interface import (
    WHEEL_NAMES,
    ArmRefused,
    Backend,
    BackendStatus,
    SteeringCommand,
    Telemetry,
    WheelCommand,
)
from kinematics import POLICIES, ControllerConfig, ControlOutput, Odometry, PhaseController, RoverGeometry, get_mode

from .lease import Lease
from .settings import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE, Settings
from .state import Phase, RoverState, WheelState
from .traces import TraceBuffer

log = logging.getLogger(__name__)

#: Longest drive request one call may make [s].
MAX_DRIVE_DURATION = 10.0
#: A trace sample is kept only after the rover moved this far since the previous one [m].
TRACE_MIN_STEP = 1e-3
#: Slack on the encoder jump a telemetry step may show before odometry re-latches [rad].
ENCODER_JUMP_SLACK = 0.5
#: Telemetry received this soon after a reset request may predate it (the backend applies the
#: reset at its next step); it is ignored [s].
RESET_SETTLE = 0.05
#: How many recent ticks the jitter statistics cover.
DIAGNOSTIC_WINDOW = 2048
#: Longest a release or arm waits for the control loop to take it, and again to apply it [s].
REQUEST_DEADLINE = 1.0

#: PhaseController phase name -> the published Phase.
_PHASES = {phase.value: phase for phase in Phase}


class EStopLatched(RuntimeError):
    """Motion was asked for while the e-stop is latched."""


@dataclasses.dataclass(frozen=True)
class _Inputs:
    """What the operator asked for, copied under the lock at the start of a tick."""

    mode: str
    policy: str
    mode_generation: int  # counts set_mode calls that changed the mode
    estop: bool
    estop_source: str | None
    estop_generation: int  # counts estop() calls
    fresh: bool
    request_seq: int


class _Request:
    """A release or an arm for the loop thread to apply; the caller waits on `done`, then
    re-raises `error` when there is one. generation: the e-stop generation a release began with."""

    __slots__ = ("kind", "generation", "done", "error")

    def __init__(self, kind: str, generation: int = 0) -> None:
        self.kind = kind
        self.generation = generation
        self.done = threading.Event()
        self.error: Exception | None = None

    def late(self, applying: bool) -> Exception:
        """The refusal for a request the loop did not apply in time: withdrawn before the loop
        took it, or (applying) taken but not finished."""
        if self.kind == "release":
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


def _finite_twist(twist, name: str = "twist") -> np.ndarray:
    try:
        array = np.asarray(twist, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be three numbers [vx m/s, vy m/s, wz rad/s], got {twist!r}") from None
    if array.shape != (3,):
        raise ValueError(f"{name} must be [vx m/s, vy m/s, wz rad/s], got {array.size} values")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array.tolist()}; send real numbers")
    if math.hypot(array[0], array[1]) > API_MAX_LINEAR_SPEED or abs(array[2]) > API_MAX_YAW_RATE:
        raise ValueError(
            f"{name} {array.tolist()} is out of range: |(vx, vy)| <= {API_MAX_LINEAR_SPEED} m/s and "
            f"|wz| <= {API_MAX_YAW_RATE} rad/s"
        )
    return array


def twist_from_icr(icr_x: float, icr_y: float, speed: float, geometry: RoverGeometry) -> np.ndarray:
    """The body twist that turns about the ICR (icr_x, icr_y) [m, body frame] at `speed` [m/s].

    speed is the body origin's speed, positive forward (vx >= 0) when the ICR is off the x axis;
    on the x axis it means counter-clockwise. An ICR at the origin (turn on the spot) takes
    `speed` as the mean wheel speed over the ground, so wz = speed / wheel_centre_radius.
    """
    values = (icr_x, icr_y, speed)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ValueError(f"icr_x [m], icr_y [m] and speed [m/s] must be finite numbers, got {values}")
    radius = math.hypot(icr_x, icr_y)
    if radius < 1e-9:
        return np.array([0.0, 0.0, speed / geometry.wheel_centre_radius])
    wz = speed / radius
    if icr_y < 0.0:
        wz = -wz  # a right turn forwards is clockwise
    return np.array([wz * icr_y, -wz * icr_x, wz])


class ControlLoop:
    """Implements app.state.ControlPort; the lease and the diagnostics live here too.

    backend: any backend.interface.Backend (started and closed by the caller).
    clock: the time source [s]; time.monotonic, the same clock backends stamp telemetry with.
    """

    def __init__(
        self,
        backend: Backend,
        geometry: RoverGeometry,
        settings: Settings,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._backend = backend
        self._geometry = geometry
        self._settings = settings
        self._clock = clock
        self._period = 1.0 / settings.control.control_rate_hz
        self._lease = Lease(settings.control.lease_timeout_s)
        self._lock = threading.Lock()
        # Taken by every backend call that can start or stop motion (the tick's send, estop,
        # release, arm), outside _lock: estop() returning means no send is under way that
        # read the latch before it.
        self._send_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._sender: threading.Thread | None = None  # the one thread whose ticks may send (_send_lock)
        self._accepting = False  # a loop thread takes queued requests (_lock)
        self._requests: list[_Request] = []  # queued for the loop thread (_lock)
        self._stop_event = threading.Event()
        self._listeners: list[Callable[[], None]] = []
        # (hook, wanted) pairs; replaced, never mutated.
        self._tick_hooks: tuple[tuple[Callable[[RoverState], object], Callable[[], bool] | None], ...] = ()
        self._t0 = clock()

        # Operator requests (written by the port methods, read by the loop, under _lock).
        self._mode = settings.control.mode
        self._policy = settings.control.policy
        self._mode_generation = 0
        self._max_linear = settings.control.max_linear_speed
        self._max_yaw = settings.control.max_yaw_rate
        self._request = np.zeros(3)
        self._request_until = -math.inf
        self._request_seq = 0
        self._estop = False
        self._estop_source: str | None = None
        self._estop_generation = 0
        self._reset_requested = False
        self._reset_pose: tuple[float, float, float] | None = None
        self._clear_requested = False

        # Loop-owned state (only the loop thread touches these).
        self._target = np.zeros(3)  # the fresh request, or zero (published as `command`)
        self._still = np.zeros(3)  # the target while the rover must not move
        self._controller = PhaseController(
            geometry,
            settings.control.mode,
            ControllerConfig(
                linear_accel=settings.control.linear_accel,
                yaw_accel=settings.control.yaw_accel,
                steer_tolerance=settings.control.steer_tolerance,
                confirm_time=settings.control.confirm_s,
                stopped_wheel_rate=settings.control.stopped_wheel_rate,
                creep_speed=settings.control.creep_speed,
            ),
            policy=settings.control.policy,
        )
        self._out: ControlOutput = self._controller.output()  # this tick's goals
        self._steer = np.zeros(4)
        self._rate = np.zeros(4)
        self._angle = np.zeros(4)
        self._truth = np.full(6, np.nan)
        self._has_truth = False
        self._rover_odometry: tuple[float, float, float] | None = None
        self._phase = Phase.FAULT
        self._inhibit = False
        self._message = "waiting for telemetry"
        self._mode_generation_seen = 0
        self._request_seq_seen = 0
        self._last_stamp: float | None = None
        self._seed_odometry = True
        self._reset_at = -math.inf
        self._reset_pose_applied: tuple[float, float, float] | None = None
        self._status: BackendStatus | None = None
        self._telemetry_age: float | None = None
        self._odometry = Odometry(geometry)
        self._distance = 0.0
        self._truth_traces = TraceBuffer(settings.traces.trace_capacity)
        self._odometry_traces = TraceBuffer(settings.traces.trace_capacity)
        self._next_trace_t = 0.0
        self._trace_epoch = 0

        # Published copies for snapshot() (written at the end of each tick under _lock).
        self._tick = 0
        self._pub: dict = {
            name: np.zeros(size)
            for name, size in (
                ("command", 3), ("twist", 3), ("steer", 4), ("steer_goal", 4), ("rate", 4),
                ("speed_goal", 4), ("angle", 4), ("truth", 6), ("icr_commanded", 2), ("icr", 2),
            )
        }
        self._cache_tick = -1
        self._cache_state: RoverState | None = None

        # Diagnostics (preallocated rings).
        self._late = np.zeros(DIAGNOSTIC_WINDOW)
        self._busy = np.zeros(DIAGNOSTIC_WINDOW)
        self._diag_index = 0
        self._overruns = 0
        self._errors = 0
        self._publish(self._t0)

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Start the loop thread (idempotent)."""
        if self._thread is not None:
            return
        # A fresh event per thread: one a timed-out stop() left running keeps its own, set.
        self._stop_event = threading.Event()
        thread = threading.Thread(target=self._run, args=(self._stop_event,), name="control-loop", daemon=True)
        with self._send_lock:
            self._sender = thread
        with self._lock:
            self._accepting = True
        self._thread = thread
        thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        """Stop the thread and the wheels. On return no tick can send any more: sends are closed
        first, under the send lock (a tick sending now finishes before, a later one sends
        nothing); then the thread is joined for up to `timeout` [s] (one still running after
        that, e.g. in a blocking tick hook, is logged and can no longer send); requests it had
        not taken are applied here; then backend.stop(). Idempotent."""
        with self._send_lock:
            self._sender = None
        with self._lock:
            self._accepting = False
            pending, self._requests = self._requests, []
        self._stop_event.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                log.warning("control loop thread still running %.2f s after stop(); its ticks send nothing", timeout)
        for request in pending:
            self._apply_request(request)
        try:
            self._backend.stop()
        except Exception:  # the backend may already be gone; stopping must not raise
            log.exception("backend.stop() failed while stopping the control loop")

    def add_listener(self, callback: Callable[[], None]) -> None:
        """Call `callback()` from the loop thread after a tick that picked up a new drive request."""
        self._listeners.append(callback)

    def remove_listener(self, callback: Callable[[], None]) -> None:
        if callback in self._listeners:
            self._listeners.remove(callback)

    def add_tick_hook(
        self, hook: Callable[[RoverState], object], wanted: Callable[[], bool] | None = None
    ) -> None:
        """Call `hook(state)` on the loop thread after every tick, with that tick's RoverState
        (the same object snapshot() returns until the next tick, built once for all hooks).
        `wanted()`, when given, is asked first each tick and skips the hook while False, so an
        idle hook (the recorder between recordings) costs no RoverState build; it must be cheap.
        A hook must not block (queue the state and return). One that raises is logged and
        removed; the loop carries on. Adding a hook twice has no effect."""
        if not callable(hook):
            raise ValueError(f"a tick hook must be callable, got {hook!r}")
        if wanted is not None and not callable(wanted):
            raise ValueError(f"a tick hook's wanted must be callable or None, got {wanted!r}")
        with self._lock:
            if all(h != hook for h, _ in self._tick_hooks):
                self._tick_hooks = (*self._tick_hooks, (hook, wanted))

    def remove_tick_hook(self, hook: Callable[[RoverState], object]) -> bool:
        """Stop calling `hook`; False when it was not registered. After this returns the hook
        may still be running once on the loop thread, never again afterwards."""
        with self._lock:
            if all(h != hook for h, _ in self._tick_hooks):
                return False
            self._tick_hooks = tuple(pair for pair in self._tick_hooks if pair[0] != hook)
            return True

    @property
    def geometry(self) -> RoverGeometry:
        return self._geometry

    @property
    def period(self) -> float:
        """Control period [s]."""
        return self._period

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def mode(self) -> str:
        """The drive mode asked for (the loop switches to it through a re-steer when needed)."""
        with self._lock:
            return self._mode

    @property
    def policy(self) -> str:
        with self._lock:
            return self._policy

    @property
    def estop_latched(self) -> bool:
        with self._lock:
            return self._estop

    @property
    def estop_generation(self) -> int:
        """How many times estop() has latched the e-stop (0 at start); see release_estop()."""
        with self._lock:
            return self._estop_generation

    def requested_twist(self) -> tuple[float, float, float]:
        """The latest drive request after the speed limits [m/s, m/s, rad/s]."""
        with self._lock:
            return _triple(self._request)

    # ---------------------------------------------------------------- ControlPort
    def set_mode(self, mode: str, source: str | None = None) -> None:
        """Switch drive mode (re-steers through stop -> re-steer -> confirm when needed)."""
        get_mode(mode)
        if source is not None:
            self._lease.check(source, self._clock(), "change the drive mode")
        with self._lock:
            if mode != self._mode:
                self._mode = mode
                self._mode_generation += 1

    def set_policy(self, policy: str, source: str | None = None) -> None:
        if policy not in POLICIES:
            raise ValueError(f"unknown projection policy {policy!r}; expected one of {', '.join(POLICIES)}")
        if source is not None:
            self._lease.check(source, self._clock(), "change the projection policy")
        with self._lock:
            self._policy = policy

    def set_speed_limits(self, max_linear: float, max_angular: float, source: str | None = None) -> None:
        """Operator limits: max_linear [m/s] on |(vx, vy)|, max_angular [rad/s] on |wz|."""
        for name, value, cap, unit in (
            ("max_linear", max_linear, API_MAX_LINEAR_SPEED, "m/s"),
            ("max_angular", max_angular, API_MAX_YAW_RATE, "rad/s"),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= cap):
                raise ValueError(f"{name} must be in (0, {cap}] {unit}, got {value!r}")
        if source is not None:
            self._lease.check(source, self._clock(), "change the speed limits")
        with self._lock:
            self._max_linear = float(max_linear)
            self._max_yaw = float(max_angular)

    def speed_limits(self) -> tuple[float, float]:
        """(max_linear [m/s], max_angular [rad/s])."""
        with self._lock:
            return self._max_linear, self._max_yaw

    def drive(self, twist: np.ndarray, source: str, duration: float | None = None) -> None:
        """Ask for body twist [vx m/s, vy m/s, wz rad/s] for `duration` seconds (default: the
        watchdog period). Takes a free lease (or extends the caller's); LeaseError when another
        client holds it, EStopLatched while the e-stop is latched, ValueError on bad numbers."""
        request = _finite_twist(twist)
        if duration is None:
            duration = self._settings.control.watchdog_s
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0.0 < duration <= MAX_DRIVE_DURATION):
            raise ValueError(f"duration must be in (0, {MAX_DRIVE_DURATION}] s, got {duration!r}")
        now = self._clock()
        with self._lock:
            latched = self._estop
        if latched:
            self._lease.check(source, now, "drive")
        else:
            self._lease.acquire(source, now, action="drive", hold_s=duration)
        with self._lock:
            linear = math.hypot(request[0], request[1])
            scale = 1.0
            if linear > self._max_linear:
                scale = self._max_linear / linear
            if abs(request[2]) * scale > self._max_yaw:
                scale = self._max_yaw / abs(request[2])
            # Recorded even while latched (the loop ignores it then): a key still held when the
            # e-stop is released must read as held, so the rover waits for neutral input.
            np.multiply(request, scale, out=self._request)
            self._request_until = now + duration
            self._request_seq += 1
            if self._estop:
                raise EStopLatched(f"e-stop latched by {self._estop_source!r}; release it before driving")

    def drive_icr(self, icr_x: float, icr_y: float, speed: float, source: str) -> None:
        """Turn about the ICR (icr_x, icr_y) [m, body frame] at speed [m/s] (see twist_from_icr)."""
        self.drive(twist_from_icr(icr_x, icr_y, speed, self._geometry), source)

    def estop(self, source: str) -> None:
        """Latch the e-stop here and in the backend (Backend.estop(): the rover link latches
        its own e-stop and disarms) and stop the wheels now, on the caller's thread; any client
        may do this. When it returns, no moving command goes out until a release that began
        after it (the tick sending now, if any, has finished; the next ones see the latch)."""
        with self._send_lock:
            with self._lock:
                self._estop = True
                self._estop_source = source
                self._estop_generation += 1
                self._request_until = -math.inf
            try:
                self._backend.estop()
            except Exception:
                # The latch above already holds the wheel goals at zero from the next tick; a
                # direct stop is the fastest fallback.
                log.exception("backend.estop() failed; falling back to backend.stop()")
                self._backend.stop()

    def release_estop(self, source: str, generation: int | None = None) -> None:
        """Unlatch the e-stop (the lease must be free or the caller's): the backend's latch
        first, then this loop's, applied by the loop thread. The rover stays still until the
        drive input has gone neutral, and a backend that needs arming needs arm() again.

        A release clears only the e-stops pressed before it began: `generation` is the
        estop_generation the caller saw (default: the one at this call). EStopLatched when an
        e-stop came after that (the latch stays: release again), or when the loop did not apply
        the release in time; ValueError for a generation that is not one seen yet."""
        with self._lock:
            current = self._estop_generation  # the release begins here
        if generation is None:
            generation = current
        elif not (isinstance(generation, int) and not isinstance(generation, bool) and 0 <= generation <= current):
            raise ValueError(
                f"generation must be an e-stop generation already seen, an int in [0, {current}], got {generation!r}"
            )
        self._lease.check(source, self._clock(), "release the e-stop")
        self._submit(_Request("release", generation))

    def reset(self, pose: tuple[float, float, float] | None = None, source: str | None = None) -> None:
        """Put the rover back at pose (x [m], y [m], yaw [rad]) or its start, stopped; clears the
        odometry and the traces."""
        if pose is not None:
            pose = tuple(float(v) for v in pose)
            if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
                raise ValueError(f"pose must be three finite numbers (x m, y m, yaw rad), got {pose!r}")
        if source is not None:
            self._lease.check(source, self._clock(), "reset the rover")
        with self._lock:
            self._reset_requested = True
            self._reset_pose = pose
            self._request_until = -math.inf

    def clear_traces(self) -> None:
        with self._lock:
            self._clear_requested = True

    def take_control(self, source: str) -> None:
        """Take the lease explicitly (LeaseError when another client holds it)."""
        self._lease.acquire(source, self._clock())

    def release_control(self, source: str) -> bool:
        """Give the lease up; the rover decelerates when the caller's request lapses."""
        released = self._lease.release(source)
        if released:
            with self._lock:
                self._request_until = min(self._request_until, self._clock())
        return released

    def keepalive(self, source: str) -> None:
        """Any message from the lease holder counts against the silence timeout."""
        self._lease.touch(source, self._clock())

    def lease_holder(self) -> str | None:
        return self._lease.holder(self._clock())

    def arm(self, source: str) -> None:
        """Allow motion on backends that need an explicit arm, applied by the loop thread.
        ArmRefused (the backend's reason) when the backend cannot arm now, e.g. the link is
        down or its e-stop latched, or when the loop did not apply it in time."""
        self._lease.check(source, self._clock(), "arm the backend")
        self._submit(_Request("arm"))

    def snapshot(self) -> RoverState:
        """The latest published state (the same object until the next tick)."""
        with self._lock:
            if self._cache_tick != self._tick or self._cache_state is None:
                self._cache_state = self._build_state()
                self._cache_tick = self._tick
            state = self._cache_state
        return state

    def traces(self, since: float | None = None) -> dict:
        """Truth and odometry traces newer than `since` [s, loop time]: arrays (K, 3) of t, x, y."""
        with self._lock:
            return {
                "epoch": self._trace_epoch,
                "truth": self._truth_traces.since(since),
                "odometry": self._odometry_traces.since(since),
            }

    def diagnostics(self, window_s: float | None = None) -> dict:
        """Loop timing over the last `window_s` seconds (at most DIAGNOSTIC_WINDOW ticks, the
        default): tick lateness behind schedule and compute time per tick [s]."""
        with self._lock:
            count = min(self._diag_index, DIAGNOSTIC_WINDOW)
            if window_s is not None:
                count = min(count, max(1, round(window_s / self._period)))
            # The newest `count` entries of the ring, in any order (only statistics are taken).
            index = (self._diag_index - 1 - np.arange(count)) % DIAGNOSTIC_WINDOW
            late = self._late[index]
            busy = self._busy[index]
            ticks, overruns, errors = self._tick, self._overruns, self._errors
        def stats(values: np.ndarray) -> dict:
            if values.size == 0:
                return {"p50": None, "p99": None, "max": None}
            p50, p99 = np.percentile(values, [50, 99])
            return {"p50": float(p50), "p99": float(p99), "max": float(values.max())}
        return {
            "rate_hz": self._settings.control.control_rate_hz,
            "window_ticks": int(count),
            "period_s": self._period,
            "ticks": ticks,
            "overruns": overruns,
            "errors": errors,
            "lateness_s": stats(late),
            "compute_s": stats(busy),
        }

    # ---------------------------------------------------------------- the loop
    def _run(self, stop_event: threading.Event) -> None:
        next_tick = self._clock()
        while not stop_event.is_set():
            start = self._clock()
            late = start - next_tick
            try:
                notify = self._tick_once(start)
            except Exception as exc:  # a bug must stop the rover, not kill the loop
                notify = False
                self._on_error(exc)
            if self._tick_hooks:
                self._call_tick_hooks()
            busy = self._clock() - start
            with self._lock:
                index = self._diag_index % DIAGNOSTIC_WINDOW
                self._late[index] = late
                self._busy[index] = busy
                self._diag_index += 1
            if notify:
                for callback in list(self._listeners):
                    try:
                        callback()
                    except Exception:
                        log.exception("control-loop listener failed")
            next_tick += self._period
            now = self._clock()
            if next_tick < now:
                # Behind schedule: skip the missed ticks rather than bursting to catch up.
                missed = math.ceil((now - next_tick) / self._period)
                self._overruns += missed
                next_tick += missed * self._period
            stop_event.wait(max(0.0, next_tick - self._clock()))

    def _call_tick_hooks(self) -> None:
        state = None  # built on the first hook that wants this tick
        for hook, wanted in self._tick_hooks:
            try:
                if wanted is not None and not wanted():
                    continue
                if state is None:
                    state = self.snapshot()
                hook(state)
            except Exception:
                log.exception("tick hook %r failed; removed (the control loop carries on)", hook)
                self.remove_tick_hook(hook)

    def _on_error(self, exc: Exception) -> None:
        log.exception("control tick failed; stopping the rover")
        self._errors += 1
        self._controller.halt()
        self._out = self._controller.output()
        self._inhibit = True
        self._phase = Phase.FAULT
        self._message = f"control loop error: {type(exc).__name__}: {exc}"
        with self._send_lock:
            if self._sender is threading.current_thread():
                try:
                    self._backend.stop()
                except Exception:
                    log.exception("backend.stop() failed after a control error")
        with self._lock:
            self._publish(self._clock())

    def _read_inputs(self, now: float) -> tuple[_Inputs, bool, tuple | None, bool]:
        with self._lock:
            fresh = now <= self._request_until
            if fresh:
                np.copyto(self._target, self._request)
            else:
                self._target.fill(0.0)
            inputs = _Inputs(
                self._mode,
                self._policy,
                self._mode_generation,
                self._estop,
                self._estop_source,
                self._estop_generation,
                fresh,
                self._request_seq,
            )
            reset, pose, clear = self._reset_requested, self._reset_pose, self._clear_requested
            self._reset_requested = False
            self._clear_requested = False
            return inputs, reset, pose, clear

    def _tick_once(self, now: float) -> bool:
        """One control step; True when it picked up a new drive request."""
        if self._requests:  # read without the lock: a request queued just now waits one tick
            self._apply_requests()
        inputs, reset, reset_pose, clear = self._read_inputs(now)
        if reset:
            self._apply_reset(reset_pose, now)
        if clear:
            self._clear_trace_buffers()

        telemetry = self._backend.latest()
        status = self._backend.status()
        self._status = status
        self._measure(telemetry, now)
        fault = self._fault_reason(telemetry, status, now)

        controller = self._controller
        twist_steered = status.steering is SteeringCommand.BODY_TWIST
        if twist_steered != controller.twist_steered:
            controller.set_twist_steered(twist_steered)  # re-steer at creep speed, not at zero
        if inputs.mode_generation != self._mode_generation_seen:
            controller.set_mode(inputs.mode)  # the next motion re-steers, even after a stop
            self._mode_generation_seen = inputs.mode_generation
        if inputs.policy != controller.policy:
            controller.set_policy(inputs.policy)

        if inputs.estop:
            self._hold_stopped(Phase.ESTOP, f"e-stop latched by {inputs.estop_source}; release it to drive")
        elif fault is not None:
            self._hold_stopped(Phase.FAULT, fault)
        else:
            self._message = ""
            target = self._target
            if self._inhibit:
                if inputs.fresh and np.any(self._target):
                    target = self._still
                    self._message = "release the drive controls (or send a zero command) to drive again"
                else:
                    self._inhibit = False
            if status.requires_arming and not status.armed and np.any(self._target):
                target = self._still
                self._message = "backend not armed: send arm before driving"
            self._out = controller.update(target, self._steer, self._rate, now, self._period)
            self._phase = _PHASES[self._out.phase]

        self._send(inputs, now)

        with self._lock:
            self._publish(now)
        picked_up = inputs.request_seq != self._request_seq_seen
        self._request_seq_seen = inputs.request_seq
        return picked_up

    def _send(self, inputs: _Inputs, now: float) -> None:
        """Send this tick's goals, unless the loop was stopped; an e-stop pressed since the
        inputs were read turns them into a stop first (under the send lock estop() takes)."""
        with self._send_lock:
            if self._sender is not threading.current_thread():
                return  # stop() has closed the sends
            with self._lock:
                overtaken = self._estop_generation != inputs.estop_generation
                source = self._estop_source
            if overtaken:
                self._hold_stopped(Phase.ESTOP, f"e-stop latched by {source}; release it to drive")
            # The output's arrays are fresh per tick and never written again: the command keeps them.
            out = self._out
            command = WheelCommand(
                steer=out.steer, wheel_speed=out.wheel_speed, twist=out.twist, mode=out.goal_mode, stamp=now
            )
            self._backend.send(command)

    # ---------------------------------------------------------------- requests from other threads
    def _submit(self, request: _Request) -> None:
        """Have the loop thread apply `request` and wait for it; apply it here when no loop
        thread takes requests (not started, stopped) or when called from the loop thread."""
        with self._lock:
            queued = self._accepting and threading.current_thread() is not self._thread
            if queued:
                self._requests.append(request)
        if not queued:
            self._apply_request(request)
        elif not request.done.wait(REQUEST_DEADLINE):
            with self._lock:
                taken = request not in self._requests
                if not taken:
                    self._requests.remove(request)
            if not taken or not request.done.wait(REQUEST_DEADLINE):
                raise request.late(applying=taken)
        if request.error is not None:
            raise request.error

    def _apply_requests(self) -> None:
        with self._lock:
            requests, self._requests = self._requests, []
        for request in requests:
            self._apply_request(request)

    def _apply_request(self, request: _Request) -> None:
        try:
            if request.kind == "release":
                self._apply_release(request.generation)
            else:
                self._apply_arm()
        except Exception as error:  # handed to the caller, which raises it
            request.error = error
        finally:
            request.done.set()

    def _apply_release(self, generation: int) -> None:
        with self._send_lock:  # no e-stop can come between the check and the unlatch
            with self._lock:
                latched, current, source = self._estop, self._estop_generation, self._estop_source
            if latched and current != generation:
                raise EStopLatched(
                    f"e-stop pressed again by {source!r} after this release began; it stays latched: release it again"
                )
            self._backend.release_estop()
            with self._lock:
                self._estop = False
                self._estop_source = None

    def _apply_arm(self) -> None:
        with self._send_lock:
            try:
                self._backend.arm()
            except ArmRefused:
                raise
            except RuntimeError as error:  # backends may raise their own RuntimeError subclass
                raise ArmRefused(str(error) or f"{type(error).__name__} from backend {self._backend.name}") from error

    # ---------------------------------------------------------------- measurement
    def _measure(self, telemetry: Telemetry | None, now: float) -> None:
        if telemetry is None:
            self._telemetry_age = None
            return
        self._telemetry_age = now - telemetry.received
        if telemetry.stamp == self._last_stamp or telemetry.received <= self._reset_at + RESET_SETTLE:
            return
        if not _finite_joints(telemetry):
            return  # _fault_reason reports it; the published values stay the last good ones
        previous_stamp = self._last_stamp
        self._last_stamp = telemetry.stamp
        np.copyto(self._steer, telemetry.steer)
        np.copyto(self._rate, telemetry.wheel_rate)
        self._rover_odometry = telemetry.rover_odometry
        previous_xy = (self._truth[0], self._truth[1]) if self._has_truth else None
        if telemetry.truth_pose is not None:
            pose = telemetry.truth_pose
            self._truth[:] = (pose.x, pose.y, pose.z, pose.roll, pose.pitch, pose.yaw)
            self._has_truth = bool(np.all(np.isfinite(self._truth)))
        else:
            self._has_truth = False

        if self._seed_odometry:
            # At start and after a reset: odometry starts at the requested pose, else the truth,
            # else the origin, and the steering is held where the rover now has it.
            pose = self._reset_pose_applied
            if pose is None:
                pose = (self._truth[0], self._truth[1], self._truth[5]) if self._has_truth else (0.0, 0.0, 0.0)
            self._odometry.reset(pose)
            self._controller.reset(self._steer)
            self._seed_odometry = False
            previous_xy = None
        elif previous_stamp is not None:
            # An encoder that jumps further than the wheels can turn (reset, wrap, glitch) would
            # throw the odometry off: re-latch the encoders instead of integrating the jump.
            span = abs(telemetry.stamp - previous_stamp) + self._period
            limit = self._geometry.max_wheel_speed * 2.0 * span + ENCODER_JUMP_SLACK
            if telemetry.stamp < previous_stamp or np.any(np.abs(telemetry.wheel_angle - self._angle) > limit):
                log.warning("encoder jump above %.2f rad between telemetry samples; odometry re-latched", limit)
                self._odometry.reset(self._odometry.pose)
        np.copyto(self._angle, telemetry.wheel_angle)
        odometry_before = self._odometry.pose
        self._odometry.update(self._steer, self._angle)
        odometry_after = self._odometry.pose
        if self._has_truth:
            if previous_xy is not None:
                self._distance += math.hypot(self._truth[0] - previous_xy[0], self._truth[1] - previous_xy[1])
        else:
            self._distance += math.hypot(odometry_after[0] - odometry_before[0], odometry_after[1] - odometry_before[1])
        self._sample_traces(now)

    def _sample_traces(self, now: float) -> None:
        if now < self._next_trace_t:
            return
        t = now - self._t0
        odometry = self._odometry.pose
        kept = False
        if self._moved(self._odometry_traces, odometry[0], odometry[1]):
            self._odometry_traces.append(t, odometry[0], odometry[1])
            kept = True
        if self._has_truth and self._moved(self._truth_traces, self._truth[0], self._truth[1]):
            self._truth_traces.append(t, self._truth[0], self._truth[1])
            kept = True
        if kept:
            self._next_trace_t = now + 1.0 / self._settings.traces.trace_rate_hz

    @staticmethod
    def _moved(buffer: TraceBuffer, x: float, y: float) -> bool:
        last = buffer.last()
        return last is None or math.hypot(x - last[1], y - last[2]) >= TRACE_MIN_STEP

    def _fault_reason(self, telemetry: Telemetry | None, status: BackendStatus, now: float) -> str | None:
        if not status.healthy:
            return f"backend {status.name} unhealthy ({status.link.value}): {status.message or 'no reason given'}"
        if telemetry is None:
            return f"no telemetry from backend {status.name} yet"
        age = now - telemetry.received
        if age > self._settings.control.telemetry_timeout_s:
            return f"telemetry stale: {age:.2f} s old > {self._settings.control.telemetry_timeout_s:.2f} s"
        if not _finite_joints(telemetry):
            return "telemetry has non-finite joint values"
        return None

    # ---------------------------------------------------------------- requests
    def _apply_reset(self, pose: tuple[float, float, float] | None, now: float) -> None:
        self._backend.reset(pose)
        # Telemetry received before this moment predates the reset; the odometry re-seeds on
        # the first sample after it, at the requested pose (or the truth, or the origin).
        self._reset_at = now
        self._reset_pose_applied = pose
        self._seed_odometry = True
        self._distance = 0.0
        self._controller.halt()
        self._out = self._controller.output()
        self._clear_trace_buffers()

    def _clear_trace_buffers(self) -> None:
        with self._lock:
            self._truth_traces.clear()
            self._odometry_traces.clear()
            self._trace_epoch += 1
        self._next_trace_t = 0.0

    # ---------------------------------------------------------------- phases
    def _hold_stopped(self, phase: Phase, message: str) -> None:
        """Wheels stopped at once (no ramp), steering held; the input must go neutral after."""
        self._controller.halt()
        self._out = self._controller.output()
        self._inhibit = True
        self._phase = phase
        self._message = message

    # ---------------------------------------------------------------- publishing
    def _publish(self, now: float) -> None:
        """Copy the loop's outputs for snapshot() (caller holds _lock)."""
        pub, out = self._pub, self._out
        np.copyto(pub["command"], self._target)
        np.copyto(pub["twist"], out.twist)
        np.copyto(pub["steer"], self._steer)
        np.copyto(pub["steer_goal"], out.steer)
        np.copyto(pub["rate"], self._rate)
        np.copyto(pub["speed_goal"], out.wheel_speed)
        np.copyto(pub["angle"], self._angle)
        np.copyto(pub["truth"], self._truth)
        np.copyto(pub["icr_commanded"], out.icr_commanded)
        np.copyto(pub["icr"], out.icr)
        pub["time"] = now - self._t0
        pub["mode"] = self._mode
        pub["policy"] = self._policy
        pub["phase"] = self._phase
        pub["estop"] = self._estop
        pub["admissible"] = out.admissible
        pub["has_truth"] = self._has_truth
        pub["odometry_pose"] = self._odometry.pose
        pub["rover_odometry"] = self._rover_odometry
        pub["status"] = self._status
        pub["telemetry_age"] = self._telemetry_age
        pub["distance"] = self._distance
        pub["epoch"] = self._trace_epoch
        pub["message"] = self._message
        pub["lease"] = self._lease.holder(now)
        self._tick += 1

    def _build_state(self) -> RoverState:
        """A RoverState from the published copies (caller holds _lock)."""
        pub = self._pub
        limits = self._geometry.steer_limits
        wheels = tuple(
            WheelState(
                name=WHEEL_NAMES[i],
                steer=float(pub["steer"][i]),
                steer_goal=float(pub["steer_goal"][i]),
                speed=float(pub["rate"][i]),
                speed_goal=float(pub["speed_goal"][i]),
                angle=float(pub["angle"][i]),
                steer_min=float(limits[i, 0]),
                steer_max=float(limits[i, 1]),
            )
            for i in range(4)
        )
        truth = tuple(float(v) for v in pub["truth"]) if pub["has_truth"] else None
        odometry = pub["odometry_pose"]
        error = math.hypot(odometry[0] - truth[0], odometry[1] - truth[1]) if truth is not None else None
        status: BackendStatus | None = pub["status"]
        return RoverState(
            time=pub["time"],
            mode=pub["mode"],
            policy=pub["policy"],
            phase=pub["phase"],
            estop=pub["estop"],
            lease_holder=pub["lease"],
            command=_triple(pub["command"]),
            twist=_triple(pub["twist"]),
            admissible=pub["admissible"],
            icr_commanded=_point(pub["icr_commanded"]),
            icr=_point(pub["icr"]),
            truth_pose=truth,
            odometry_pose=odometry,
            rover_odometry_pose=pub["rover_odometry"],
            wheels=wheels,
            backend=_status_dict(status, pub["telemetry_age"]),
            distance_travelled=pub["distance"],
            odometry_error=error,
            trace_epoch=pub["epoch"],
            message=pub["message"],
        )


def _finite_joints(telemetry: Telemetry) -> bool:
    # Twelve values checked as Python floats: cheaper than three ufunc reductions every tick.
    return all(
        all(map(math.isfinite, np.asarray(values, dtype=float).reshape(-1).tolist()))
        for values in (telemetry.steer, telemetry.wheel_angle, telemetry.wheel_rate)
    )


def _triple(values: np.ndarray) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def _point(values: np.ndarray) -> tuple[float, float] | None:
    """A finite ICR, or None at infinity (NaN)."""
    if not (math.isfinite(values[0]) and math.isfinite(values[1])):
        return None
    return (float(values[0]), float(values[1]))


def _status_dict(status: BackendStatus | None, telemetry_age: float | None) -> dict:
    if status is None:
        return {"name": "none", "link": "DISCONNECTED", "healthy": False, "armed": False,
                "requires_arming": False, "message": "not started", "telemetry_age": None, "details": {}}
    age = status.telemetry_age if status.telemetry_age is not None else telemetry_age
    return {
        "name": status.name,
        "link": status.link.value,
        "healthy": status.healthy,
        "armed": status.armed,
        "requires_arming": status.requires_arming,
        "message": status.message,
        "telemetry_age": age,
        "details": dict(status.details),
    }
