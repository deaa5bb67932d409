"""The control loop's façade, ControlLoop: one thread ticks at a fixed rate, operator command ->
drive mode -> kinematics.PhaseController -> backend, and telemetry -> odometry -> RoverState.
Longer than 500 lines because it is the one façade (app.port.ControlPort) over the jobs in the
modules beside it, a short method each, and the tick that runs them in order.

Everything the operator can ask goes through the thread-safe ControlPort methods. Drive, mode,
policy, limits and reset only record the request (inputs.py); the loop applies it on its next
tick. The e-stop release and the arm are requests with an answer, queued for the loop thread and
awaited with a deadline (mailbox.py). The e-stop alone acts at once on the caller's thread
(safety.py). Conventions: the README's; times are time.monotonic() [s] unless named otherwise.

One tick (`_tick_once`), in order: apply the queued requests; take the operator inputs and the
e-stop latch at one instant; reset or clear when asked; read telemetry and health and update the
estimate (estimator.py); hold the safe state on an e-stop or a fault, else step the controller
on the target the safety gate admits; send under the send lock; note the command sent and
predict where the rover will be when it takes effect, over a delayed link (prediction.py);
publish (publishing.py).
- watchdog: a drive request lives `duration` seconds (default the watchdog period); after that
  the target is zero and the ramp decelerates the rover;
- e-stop and faults: see safety.py; the reason is in RoverState.message.

WheelCommand.mode is the goals' mode (PhaseController.goal_mode): the old one while decelerating
before a switch. A rover that steers itself from the twist (health().steering BODY_TWIST, read
every tick) re-steers at config.creep_speed instead of zeros. status() is read per RoverState.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

from backend.delay import MAX_DELAY
from backend.interface import Backend, BackendHealth, SteeringCommand, WheelCommand
from backend.state import Phase, RoverState
from kinematics import (
    ControlOutput,
    PhaseController,
    RoverGeometry,
    check_policy,
    unreachable_mode_problem,
)

from .config import ControlConfig, TraceConfig
from .diagnostics import Diagnostics
from .estimator import Estimator
from .inputs import (
    OperatorInputs,
    UnreachableMode,
    check_duration,
    check_speed_limits,
    finite_twist,
    twist_from_icr,
)
from .lease import Lease
from .mailbox import ARM, RELEASE, Mailbox, Request
from .prediction import Predictor
from .publishing import Publisher, triple
from .safety import EStopLatched, SafetyGate, UnknownEStop, fault_reason
from .schedule import TickClock

log = logging.getLogger(__name__)

#: PhaseController phase name -> the published Phase.
_PHASES = {phase.value: phase for phase in Phase}


class ControlLoop:
    """Implements app.port.ControlPort, and holds the control lease; diagnostics() reports the tick timing.

    backend: any backend.interface.Backend (started and closed by the caller).
    clock: the time source [s]; time.monotonic, the same clock backends stamp telemetry with.
    """

    def __init__(
        self,
        backend: Backend,
        geometry: RoverGeometry,
        config: ControlConfig,
        traces: TraceConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._backend = backend
        self._geometry = geometry
        self._config = config
        self._traces = traces if traces is not None else TraceConfig()
        self._clock = clock
        self._period = 1.0 / config.control_rate_hz
        self._lease = Lease(config.lease_timeout_s)
        self._t0 = clock()
        # Guards the operator inputs and the e-stop latch, so a tick reads both at one instant.
        self._lock = threading.Lock()
        self._inputs = OperatorInputs(config.mode, config.policy, config.max_linear_speed, config.max_yaw_rate)
        self._gate = SafetyGate(backend, self._lock, self._inputs.watchdog)
        self._mailbox = Mailbox(self._apply_request)
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        # Loop-owned state (only the loop thread touches these).
        self._controller = PhaseController(geometry, config.mode, config.controller_config(), policy=config.policy)
        self._out: ControlOutput = self._controller.output()  # this tick's goals
        self._estimator = Estimator(geometry, self._period, self._t0, self._traces.trace_capacity, self._traces.trace_rate_hz)
        self._predictor = Predictor(self._period, MAX_DELAY + config.telemetry_timeout_s)
        self._health: BackendHealth | None = None
        self._phase = Phase.FAULT
        self._message = "waiting for telemetry"
        self._mode_generation_seen = 0
        self._request_seq_seen = self._estop_generation_seen = 0

        self._publisher = Publisher(geometry, self._t0, backend.status)
        self._diagnostics = Diagnostics(config.control_rate_hz, self._period)
        self._publish(self._t0)

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Start the loop thread (idempotent)."""
        if self._thread is not None:
            return
        # A fresh event per thread: one a timed-out stop() left running keeps its own, set.
        self._stop_event = threading.Event()
        thread = threading.Thread(target=self._run, args=(self._stop_event,), name="control-loop", daemon=True)
        self._gate.open_sends(thread)
        self._mailbox.open(thread)
        self._thread = thread
        thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        """Stop the thread and the wheels. On return no tick can send any more: sends are closed
        first, under the send lock (a tick sending now finishes before, a later one sends
        nothing); then the thread is joined for up to `timeout` [s] (one still running after
        that, e.g. in a blocking tick hook, is logged and can no longer send); requests it had
        not taken are applied here; then backend.stop(). Idempotent."""
        self._gate.close_sends()
        pending = self._mailbox.close()
        self._stop_event.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                log.warning("control loop thread still running %.2f s after stop(); its ticks send nothing", timeout)
        for request in pending:
            self._mailbox.apply(request)
        try:
            self._backend.stop()
        except Exception:  # the backend may already be gone; stopping must not raise
            log.exception("backend.stop() failed while stopping the control loop")

    def replace_backend(self, backend: Backend, geometry: RoverGeometry) -> None:
        """Drive `backend` (started), a rover of `geometry`, from the next start(); the loop must
        be stopped (RuntimeError). Lease, mode, policy, limits and e-stop latch carry over; the
        controller, the estimator and the traces start over."""
        if self._thread is not None:
            raise RuntimeError("replace_backend needs the control loop stopped (call stop() first)")
        with self._lock:
            mode, policy, generation = self._inputs.mode, self._inputs.policy, self._inputs.mode_generation
        control = self._config
        epoch = self._estimator.trace_epoch
        self._backend = backend
        self._geometry = geometry
        self._gate.use_backend(backend)
        self._controller = PhaseController(geometry, mode, control.controller_config(), policy=policy)
        self._out = self._controller.output()
        self._mode_generation_seen = generation
        self._estimator = Estimator(geometry, self._period, self._t0, self._traces.trace_capacity, self._traces.trace_rate_hz)
        self._estimator.trace_epoch = epoch + 1
        self._predictor.clear()  # the old rover's commands in flight are not the new one's
        self._publisher.rebind(geometry, backend.status)
        self._health = None
        self._phase = Phase.FAULT
        self._message = "restarted with a new geometry; waiting for telemetry"
        self._publish(self._clock())

    def add_listener(self, callback: Callable[[], None]) -> None:
        """Call `callback()` from the loop thread after a tick that picked up a new drive request or e-stop."""
        self._publisher.add_listener(callback)

    def remove_listener(self, callback: Callable[[], None]) -> None:
        self._publisher.remove_listener(callback)

    def add_tick_hook(
        self, hook: Callable[[RoverState], object], wanted: Callable[[], bool] | None = None
    ) -> None:
        """Call `hook(state)` on the loop thread after every tick, with that tick's RoverState
        (the same object snapshot() returns until the next tick, built once for all hooks).
        `wanted()`, when given, is asked first each tick and skips the hook while False, so an
        idle hook (the recorder between recordings) costs no RoverState build; it must be cheap.
        A hook must not block (queue the state and return). One that raises is logged and
        removed; the loop carries on. Adding a hook twice has no effect."""
        self._publisher.add_hook(hook, wanted)

    def remove_tick_hook(self, hook: Callable[[RoverState], object]) -> bool:
        """Stop calling `hook`; False when it was not registered. After this returns the hook
        may still be running once on the loop thread, never again afterwards."""
        return self._publisher.remove_hook(hook)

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
            return self._inputs.mode

    @property
    def policy(self) -> str:
        with self._lock:
            return self._inputs.policy

    @property
    def estop_latched(self) -> bool:
        with self._lock:
            return self._gate.latched

    @property
    def estop_generation(self) -> int:
        """How many times estop() has latched the e-stop (0 at start); see release_estop()."""
        with self._lock:
            return self._gate.generation

    def requested_twist(self) -> tuple[float, float, float]:
        """The latest drive request after the speed limits [m/s, m/s, rad/s]."""
        with self._lock:
            return triple(self._inputs.request)

    # ---------------------------------------------------------------- ControlPort
    def set_mode(self, mode: str, source: str | None = None) -> None:
        """Switch drive mode (re-steering when needed); ValueError: unknown; UnreachableMode: out of the wheels' reach."""
        problem = unreachable_mode_problem(mode, self._geometry)
        if problem is not None:
            raise UnreachableMode(problem)
        if source is not None:
            self._lease.check(source, self._clock(), "change the drive mode")
        with self._lock:
            self._inputs.set_mode(mode)

    def set_policy(self, policy: str, source: str | None = None) -> None:
        check_policy(policy)
        if source is not None:
            self._lease.check(source, self._clock(), "change the projection policy")
        with self._lock:
            self._inputs.policy = policy

    def set_speed_limits(self, max_linear: float, max_angular: float, source: str | None = None) -> None:
        """Operator limits: max_linear [m/s] on |(vx, vy)|, max_angular [rad/s] on |wz|."""
        check_speed_limits(max_linear, max_angular)
        if source is not None:
            self._lease.check(source, self._clock(), "change the speed limits")
        with self._lock:
            self._inputs.set_speed_limits(max_linear, max_angular)

    def speed_limits(self) -> tuple[float, float]:
        """(max_linear [m/s], max_angular [rad/s])."""
        with self._lock:
            return self._inputs.max_linear, self._inputs.max_yaw

    def drive(self, twist: np.ndarray, source: str, duration: float | None = None) -> None:
        """Ask for body twist [vx m/s, vy m/s, wz rad/s] for `duration` seconds (default: the
        watchdog period). Takes a free lease (or extends the caller's); LeaseError when another
        client holds it, EStopLatched while the e-stop is latched, ValueError on bad numbers."""
        request = finite_twist(twist)
        if duration is None:
            duration = self._config.watchdog_s
        check_duration(duration)
        now = self._clock()
        with self._lock:
            latched = self._gate.latched
        if latched:
            self._lease.check(source, now, "drive")
        else:
            self._lease.acquire(source, now, action="drive", hold_s=duration)
        with self._lock:
            # Recorded even while latched (the loop ignores it then): a key still held when the
            # e-stop is released must read as held, so the rover waits for neutral input.
            self._inputs.record_drive(request, now, duration)
            if self._gate.latched:
                raise EStopLatched(f"e-stop latched by {self._gate.source!r}; release it before driving")

    def drive_icr(self, icr_x: float, icr_y: float, speed: float, source: str) -> None:
        """Turn about the ICR (icr_x, icr_y) [m, body frame] at speed [m/s] (see twist_from_icr)."""
        self.drive(twist_from_icr(icr_x, icr_y, speed, self._geometry), source)

    def estop(self, source: str) -> None:
        """Latch the e-stop here and in the backend (Backend.estop(): the rover link latches its own
        e-stop and disarms), stop the wheels and publish that, on the caller's thread; any client may.
        When it returns, no moving command goes out until a release that began after it."""
        self._gate.estop(source)
        with self._lock:
            generation = self._gate.generation if self._gate.latched else None
        if generation is not None:  # a state showing the stop now, not at the next tick
            self._publisher.publish_estop(generation, f"e-stop latched by {source}; release it to drive")
            self._publisher.notify()

    def release_estop(self, source: str, generation: int) -> None:
        """Unlatch the e-stop (the lease must be free or the caller's): the backend's latch first,
        then this loop's, on the loop thread. The rover stays still until the drive input is
        neutral; a backend that needs arming needs arm() again. `generation`, required, is the
        estop_generation the operator saw: no press after it is cleared. EStopLatched when one
        came after it or the loop did not apply it in time; UnknownEStop for one not reached yet."""
        if not (isinstance(generation, int) and not isinstance(generation, bool) and generation >= 0):
            raise ValueError(f"generation is required, an e-stop generation (an int >= 0), got {generation!r}")
        with self._lock:
            current = self._gate.generation
        if generation > current:
            raise UnknownEStop(f"generation {generation} is an e-stop that has not happened (the latest is {current})")
        self._lease.check(source, self._clock(), "release the e-stop")
        self._mailbox.submit(Request(RELEASE, generation))

    def reset(self, pose: tuple[float, float, float] | None = None, source: str | None = None) -> None:
        """Put the rover back at pose (x [m], y [m], yaw [rad]) or its start, stopped; clears the
        odometry and the traces. ValueError for a pose the backend refuses (check_reset_pose)."""
        pose = self._backend.check_reset_pose(pose)
        if source is not None:
            self._lease.check(source, self._clock(), "reset the rover")
        with self._lock:
            self._inputs.request_reset(pose)

    def clear_traces(self) -> None:
        with self._lock:
            self._inputs.request_clear()

    def take_control(self, source: str) -> None:
        """Take the lease explicitly (LeaseError when another client holds it)."""
        self._lease.acquire(source, self._clock())

    def release_control(self, source: str) -> bool:
        """Give the lease up; the rover decelerates when the caller's request lapses."""
        released = self._lease.release(source)
        if released:
            with self._lock:
                self._inputs.watchdog.shorten(self._clock())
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
        self._mailbox.submit(Request(ARM))

    def snapshot(self) -> RoverState:
        """The latest published state (the same object until the next tick)."""
        return self._publisher.snapshot()

    def traces(self, since: float | None = None) -> dict[str, object]:
        """Truth and odometry traces newer than `since` [s, loop time]: arrays (K, 3) of t, x, y."""
        return self._estimator.traces(since)

    def diagnostics(self, window_s: float | None = None) -> dict[str, object]:
        """Loop timing over the last `window_s` seconds (at most DIAGNOSTIC_WINDOW ticks, the
        default): tick lateness behind schedule and compute time per tick [s]."""
        return self._diagnostics.report(self._publisher.ticks, window_s)

    # ---------------------------------------------------------------- the loop
    def _run(self, stop_event: threading.Event) -> None:
        schedule = TickClock(self._clock, self._period)
        while not stop_event.is_set():
            start, late = schedule.begin()
            try:
                notify = self._tick_once(start)
            except Exception as exc:  # a bug must stop the rover, not kill the loop
                notify = False
                self._on_error(exc)
            self._publisher.call_hooks()
            self._diagnostics.record(late, self._clock() - start)
            if notify:
                self._publisher.notify()
            self._diagnostics.overruns += schedule.advance()
            stop_event.wait(schedule.remaining())

    def step(self) -> None:
        """Run one tick now, on the caller's thread, for a loop that is not started: a script
        steps it in lockstep with a simulation it steps itself, on a clock it moves (the one
        given at construction). The tick is the loop thread's (hooks and listeners included).
        RuntimeError once start() has been called."""
        if self._thread is not None:
            raise RuntimeError("step() is for a loop that is not started; this one runs its own thread")
        self._gate.open_sends(threading.current_thread())
        start = self._clock()
        try:
            notify = self._tick_once(start)
        except Exception as exc:
            notify = False
            self._on_error(exc)
        self._publisher.call_hooks()
        self._diagnostics.record(0.0, self._clock() - start)
        if notify:
            self._publisher.notify()

    def _on_error(self, exc: Exception) -> None:
        log.exception("control tick failed; stopping the rover")
        self._diagnostics.errors += 1
        self._hold_stopped(Phase.FAULT, f"control loop error: {type(exc).__name__}: {exc}")
        self._gate.stop_wheels()
        self._publish(self._clock())

    def _tick_once(self, now: float) -> bool:
        """One control step at loop time `now` [s]; True when it picked up a new drive request or e-stop."""
        if self._mailbox.pending:
            self._mailbox.apply_queued()
        with self._lock:
            inputs = self._inputs.take(now)
            estop, estop_source, estop_generation = self._gate.latched, self._gate.source, self._gate.generation
        if inputs.reset:
            self._apply_reset(inputs.reset_pose, now)
        if inputs.clear:
            self._estimator.clear_traces()

        telemetry = self._backend.latest()
        # Only what this tick needs: the full status (diagnostics) is read when a state is built.
        health = self._backend.health()
        self._health = health
        controller = self._controller
        if self._estimator.measure(telemetry, now):
            controller.reset(self._estimator.steer)  # hold the steering where the rover has it
        fault = fault_reason(telemetry, health, now, self._config.telemetry_timeout_s)

        twist_steered = health.steering is SteeringCommand.BODY_TWIST
        if twist_steered != controller.twist_steered:
            controller.set_twist_steered(twist_steered)  # re-steer at creep speed, not at zero
        if inputs.mode_generation != self._mode_generation_seen:
            controller.set_mode(inputs.mode)  # the next motion re-steers, even after a stop
            self._mode_generation_seen = inputs.mode_generation
        if inputs.policy != controller.policy:
            controller.set_policy(inputs.policy)

        if estop:
            self._hold_stopped(Phase.ESTOP, f"e-stop latched by {estop_source}; release it to drive")
        elif fault is not None:
            self._hold_stopped(Phase.FAULT, fault)
        else:
            target, self._message = self._gate.admit(self._inputs.target, inputs.fresh, health)
            self._out = controller.update(target, self._estimator.steer, self._estimator.rate, now, self._period)
            self._phase = _PHASES[self._out.phase]

        self._gate.send(estop_generation, lambda overtaken, source: self._command(overtaken, source, now))
        self._predictor.record(now, self._out.twist)
        delay = None if health.link_delay is None else min(health.link_delay, MAX_DELAY)
        self._predictor.predict(now, self._estimator.pose, self._estimator.telemetry_age, delay)

        self._publish(now)
        picked_up = inputs.request_seq != self._request_seq_seen or estop_generation != self._estop_generation_seen
        self._request_seq_seen, self._estop_generation_seen = inputs.request_seq, estop_generation
        return picked_up

    def _command(self, overtaken: bool, source: str | None, now: float) -> WheelCommand:
        """This tick's command, built under the send lock; an e-stop pressed since the tick read
        its inputs (overtaken, by `source`) turns it into a stop first."""
        if overtaken:
            self._hold_stopped(Phase.ESTOP, f"e-stop latched by {source}; release it to drive")
        # The output's arrays are fresh per tick and never written again: the command keeps them.
        out = self._out
        return WheelCommand(
            steer=out.steer, wheel_speed=out.wheel_speed, twist=out.twist, mode=out.goal_mode, stamp=now
        )

    def _apply_request(self, request: Request) -> None:
        """The mailbox's handler: apply a release or an arm on this thread."""
        if request.kind == RELEASE:
            self._gate.release(request.generation)
        else:
            self._gate.arm()

    def _apply_reset(self, pose: tuple[float, float, float] | None, now: float) -> None:
        self._backend.reset(pose)
        self._estimator.reset(pose, now)
        self._predictor.clear()
        self._controller.halt()
        self._out = self._controller.output()

    def _hold_stopped(self, phase: Phase, message: str) -> None:
        """The safe state (SafetyGate.hold) in `phase`, with `message` for the operator."""
        self._out = self._gate.hold(self._controller)
        self._phase = phase
        self._message = message

    def _publish(self, now: float) -> None:
        """Publish the loop's outputs at loop time `now` [s] for snapshot() and the tick hooks."""
        with self._lock:
            mode, policy, estop, generation = self._inputs.mode, self._inputs.policy, self._gate.latched, self._gate.generation
        self._publisher.publish(
            now,
            command=self._inputs.target,
            out=self._out,
            estimator=self._estimator,
            mode=mode,
            policy=policy,
            phase=self._phase,
            estop=estop,
            estop_generation=generation,
            health=self._health,
            message=self._message,
            lease=self._lease.holder(now),
            predictor=self._predictor,
        )
