"""SimBackend: the PyBullet simulation behind backend.interface.Backend, in its own thread.
Longer than 500 lines because the sim thread's loop (stepping, resting, requests, publishing)
and the Backend methods that hand it work share one lock and the thread's own state.

The sim thread owns the SimWorld (and so the physics client). Other threads only hand over
requests: `send` replaces the latest command, `reset` is queued, `arm`/`disarm` set a flag; the
sim thread applies them at step boundaries. Per step it checks the held command:

- none yet, disarmed, non-finite -> wheels stop, steering holds its goal;
- stale: older than `command_timeout` by its stamp (now - stamp) OR by its arrival (now -
  received): a sender that falls silent stops the rover even if its stamps run ahead of ours;
- future_stamp: stamped more than `command_timeout` ahead of the backend's clock (the sender
  uses another clock, so its stamps say nothing about staleness) -> refused, wheels stop;
- otherwise its steer and wheel-speed goals go to the servos (clamped to the joint limits).
A refusal is logged once per episode with the command's age and its time since arrival.
Refusal always means stop: a new, fresh command drives again.

A physics fault (divergence, PyBullet error) stops the wheels where possible, marks the backend
unhealthy and waits for `reset()`. Pacing: `realtime=True` keeps simulation time with the wall
clock (it never runs ahead; when it falls behind it does not try to catch up, and the measured
real-time factor shows it), and a still rover rests (see REST_AFTER_STEPS); `realtime=False`
steps as fast as it can. The thread pauses to hand over the GIL (sim/pacing.py). In fast mode the
command timeout is still on `clock`: with the default wall clock a held command drives for
command_timeout times the real-time factor in simulated seconds; scripted runs that need the
timeout in their own time pass a clock they control (see the tests).
Units: SI, radians; command stamps are on `clock` (time.monotonic() by default) [s]; telemetry
stamps are simulation time [s], which (like the encoder counts) runs on across resets.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from backend.interface import (
    Backend,
    BackendHealth,
    BackendStatus,
    LinkState,
    Telemetry,
    TerrainInfo,
    WheelCommand,
)
from description.terrain import terrain_info
from sim.pacing import GIL_PAUSE, GIL_SLICE, SIM_TIMER_SLACK, set_thread_timer_slack
from sim.soils import Soil
from sim.world import DT, SimConfig, SimWorld

log = logging.getLogger(__name__)

#: Default command timeout [s]: a command older than this is refused and the wheels stop.
COMMAND_TIMEOUT = 0.5
#: Falling behind real time by more than this [s] drops the backlog instead of racing to catch up.
MAX_LAG = 0.1
#: Window of the real-time-factor estimate [steps].
RATE_WINDOW = 240
#: How long start() waits for the sim thread to build its world [s].
START_TIMEOUT = 30.0
#: How long close() waits for the sim thread to finish [s].
JOIN_TIMEOUT = 10.0
#: In real time, a world still (SimWorld.is_still) for REST_AFTER_STEPS, checked every
#: REST_CHECK_STEPS, rests: its thread wakes for commands and every REST_PUBLISH_PERIOD [s] only
#: (the telemetry's period then), instead of stepping physics that would change nothing. An
#: idle server's sim thread took 13 % of a core at 240 steps a second.
REST_AFTER_STEPS = 240
REST_CHECK_STEPS = 24
REST_PUBLISH_PERIOD = 0.05

def carried_over(last: Telemetry, stamp_offset: float, angle_offset: np.ndarray) -> tuple[float, np.ndarray]:
    """The (stamp [s], wheel angles (4,) [rad]) a reset's new world starts counting from: where
    the last telemetry left them, so time and encoder counts run on. A value that went
    non-finite (a diverged world) is not carried: it keeps the previous, finite offset, so the
    rebuilt world reports finite readings again (a NaN carried over would survive every reset)."""
    stamp = last.stamp + DT if math.isfinite(last.stamp) else stamp_offset
    angles = np.where(np.isfinite(last.wheel_angle), last.wheel_angle, angle_offset)
    return stamp, angles


class SimBackend(Backend):
    """The simulated Archimede.

    config: what to simulate (terrain, soil, wheel set, sensors, start pose); see SimConfig.
    realtime: pace to the wall clock (True) or run as fast as possible (False).
    command_timeout: commands older than this are refused, wheels stop [s], 0.02..5.
    publish_every: publish telemetry every this many physics steps (1 = 240 Hz), 1..240; in
        fast mode also no more often than that in wall time.
    clock: the monotonic clock [s] commands are stamped with and the watchdog measures their
        age on (time.monotonic); telemetry's `received` is on it too.

    Start it with start(), drive it with send(WheelCommand), read latest() (or block in
    wait_for_telemetry()), close() at the end.
    Example: SimBackend(SimConfig(terrain=InclineTerrain(math.radians(10)), soil="B")).
    """

    name = "sim"

    def __init__(
        self,
        config: SimConfig | None = None,
        *,
        realtime: bool = True,
        command_timeout: float = COMMAND_TIMEOUT,
        publish_every: int = 2,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(command_timeout) and 0.02 <= command_timeout <= 5.0):
            raise ValueError(f"command_timeout must be in [0.02, 5] s, got {command_timeout!r}")
        if not (isinstance(publish_every, int) and 1 <= publish_every <= 240):
            raise ValueError(f"publish_every must be an int number of steps in [1, 240], got {publish_every!r}")
        if not callable(clock):
            raise ValueError(f"clock must be a callable returning seconds (e.g. time.monotonic), got {clock!r}")
        self.config = config if config is not None else SimConfig()
        self.realtime = bool(realtime)
        self.command_timeout = float(command_timeout)
        self.publish_every = publish_every
        self._clock = clock
        self._lock = threading.Lock()
        self._published = threading.Condition(self._lock)  # notified at every publish
        self._publications = 0
        self._pending_resets: collections.deque[tuple[float, float, float] | None] = collections.deque()
        self._pending_soil: Soil | None = None  # the soil the next reset switches to (set_soil)
        # (command, time received on `clock` [s], its goals and stamp all finite) or None. One
        # attribute, so the sim thread reads it without the lock: a lock it took every step
        # starved other threads (see _loop). Finiteness is checked once here, in the sender's
        # thread: WheelCommand.is_finite costs ~4 us (three numpy reductions), and the sim
        # thread looks at the held command every step (a tenth of a step's cost).
        self._held: tuple[WheelCommand, float, bool] | None = None
        self._applied: WheelCommand | None = None  # sim thread only
        self._stamp_offset = 0.0  # sim thread only: backend time before the last reset [s]
        self._angle_offset = np.zeros(4)  # sim thread only: encoder counts before it [rad]
        self._telemetry: Telemetry | None = None
        self._published_at: float | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        # Wakes a resting sim thread (see _rest): set by send, reset, arm, disarm and close.
        self._wake = threading.Event()
        self._resting = False  # sim thread writes; send() reads it to skip needless wake-ups
        self._rest_steer = np.zeros(4)  # the steering goal the world rests with [rad]
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._closed = False
        self._armed = True
        self._fault: str | None = None
        self._command_state = "none"
        self._refusals = 0
        self._steps = 0
        self._sim_time = 0.0
        self._rtf: float | None = None
        self._clamped = 0
        self._resets = 0
        #: (config, its (terrain, soil, wheel set)): status() re-derives them only for a new config.
        self._ground_cache: tuple[SimConfig, tuple[TerrainInfo, str, str]] | None = None

    # -- Backend interface ----------------------------------------------------------------------
    def start(self) -> None:
        """Build the world in the sim thread and start stepping. Idempotent; raises what the build raised."""
        with self._lock:
            if self._closed:
                raise RuntimeError("this SimBackend is closed; create a new one")
            if self._thread is not None:
                return
            self._thread = threading.Thread(target=self._run, name="sim-backend", daemon=True)
            self._thread.start()
        if not self._ready.wait(START_TIMEOUT):
            raise RuntimeError(f"the simulation did not start within {START_TIMEOUT} s")
        if self._start_error is not None:
            raise RuntimeError(f"the simulation failed to start: {self._start_error}") from self._start_error

    def send(self, command: WheelCommand) -> None:
        """Hand over the latest command; the sim thread checks it for staleness at every step."""
        if not isinstance(command, WheelCommand):
            raise ValueError(f"send() takes a backend.interface.WheelCommand, got {type(command).__name__}")
        self._held = (command, self._clock(), command.is_finite)
        # A resting world wakes for a command that would move something: the control loop
        # repeats its holding command every tick, and 100 wake-ups a second cost what resting saves.
        if self._resting and (np.any(command.wheel_speed) or not np.array_equal(command.steer, self._rest_steer)):
            self._wake.set()

    def latest(self) -> Telemetry | None:
        return self._telemetry

    def stop(self) -> None:
        """Stop the wheels now (e-stop path): a zero command at the measured steer, stamped on
        this backend's clock. (Backend.stop() stamps time.monotonic(); with an injected clock that
        command would be refused, which stops the wheels too but reports a refusal, not a stop.)"""
        telemetry = self.latest()
        steer = telemetry.steer if telemetry is not None else np.zeros(4)
        self.send(WheelCommand.stop(steer, self._clock()))

    def wait_for_telemetry(self, predicate: Callable[[Telemetry], bool], timeout: float) -> Telemetry:
        """Block until a published telemetry satisfies predicate and return that telemetry.

        predicate runs in the caller's thread on the newest telemetry after each publish (it may
        skip some when the caller is slower than the simulation; conditions should be ones that
        stay true, e.g. "stamp > t"). timeout: wall time [s] before TimeoutError. Raises
        RuntimeError when the backend is closed or its thread has ended.
        """
        if not (math.isfinite(timeout) and timeout >= 0.0):
            raise ValueError(f"timeout must be a finite time >= 0 [s], got {timeout!r}")
        end = time.monotonic() + timeout
        seen = -1
        while True:
            with self._published:
                while self._publications == seen:
                    if self._closed:
                        raise RuntimeError("this SimBackend is closed")
                    remaining = end - time.monotonic()
                    if remaining <= 0.0:
                        raise TimeoutError(f"no telemetry satisfied the condition within {timeout} s")
                    # Bounded so a sim thread that died without publishing is noticed.
                    self._published.wait(min(remaining, 0.1))
                    thread = self._thread
                    if self._publications == seen and (thread is None or not thread.is_alive()):
                        raise RuntimeError("the simulation is not running (not started, failed or closed)")
                seen = self._publications
                telemetry = self._telemetry
            # Outside the lock: the predicate may call status() or latest().
            if telemetry is not None and predicate(telemetry):
                return telemetry

    def health(self) -> BackendHealth:
        """Link state, health and telemetry age only: what the control loop reads every tick."""
        now = self._clock()
        with self._lock:
            return self._health_locked(now)

    def status(self) -> BackendStatus:
        """The health, the terrain and soil simulated, and the step counters as diagnostics."""
        terrain, soil, wheel_set = self._ground_facts()
        now = self._clock()
        with self._lock:
            health = self._health_locked(now)
            diagnostics = {
                "wheel_set": wheel_set,
                "realtime": self.realtime,
                "step": self._steps,  # since the last reset
                "sim_time": self._sim_time,  # the telemetry clock
                "real_time_factor": self._rtf,
                "command": self._command_state,
                "command_timeout": self.command_timeout,
                "refused_commands": self._refusals,
                "clamped_commands": self._clamped,
                "resets": self._resets,
                "resting": self._resting,  # still, so time passes without physics steps (_rest)
            }
        return BackendStatus.from_health(health, terrain=terrain, soil=soil, diagnostics=diagnostics)

    def _health_locked(self, now: float) -> BackendHealth:
        thread = self._thread
        running = thread is not None and thread.is_alive()
        fault = self._fault
        age = None if self._published_at is None else now - self._published_at
        if fault is not None:
            link, healthy, message = LinkState.LOST, False, fault
        elif running and self._ready.is_set():
            link, healthy, message = LinkState.CONNECTED, True, ""
        elif self._closed:
            link, healthy, message = LinkState.DISCONNECTED, False, "closed"
        else:
            link, healthy, message = LinkState.DISCONNECTED, False, "not started"
        return BackendHealth(
            name=self.name, link=link, healthy=healthy, armed=self._armed, requires_arming=False, message=message,
            telemetry_age=age,
        )

    def _ground_facts(self) -> tuple[TerrainInfo, str, str]:
        """(terrain, soil name, wheel set) of self.config, worked out once per config."""
        config = self.config
        cached = self._ground_cache
        if cached is None or cached[0] is not config:
            soil, wheel_set = config.ground
            cached = self._ground_cache = (config, (terrain_info(config.terrain), soil.name, wheel_set))
        return cached[1]

    def set_soil(self, soil: Soil | None) -> None:
        """Simulate `soil` (a sim.soils.Soil, e.g. a fitted soil file's) from the next reset on,
        with the same wheel set; None cancels a soil not yet applied. The caller then resets
        (the control loop's reset, with its lease check), so the switch is a rebuild of a
        stopped rover, never a change under a moving one."""
        if soil is not None and not isinstance(soil, Soil):
            raise ValueError(f"set_soil takes a sim.soils.Soil or None, got {type(soil).__name__}")
        with self._lock:
            self._pending_soil = soil

    def check_reset_pose(self, pose: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        """Three finite numbers with |x|, |y| within the terrain's extent (SimConfig.pose_extent):
        a rover placed beyond it would fall off a heightfield or run towards the divergence limit."""
        return self.config.checked_pose(pose)

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Queue a rebuild with the rover at pose (x [m], y [m], yaw [rad]) or the start pose, stopped.

        Also clears a fault. Bad poses (check_reset_pose) raise ValueError here, in the caller's thread.
        """
        pose = self.check_reset_pose(pose)
        with self._lock:
            # A reset also drops the held command: the rover comes back stopped.
            self._held = None
            self._pending_resets.append(pose)
        self._wake.set()

    def arm(self) -> None:
        """Allow motion again (the sim starts armed); read at the next step."""
        with self._lock:
            self._armed = True
        self._wake.set()

    def disarm(self) -> None:
        """Refuse motion: the next step stops the wheels until arm()."""
        with self._lock:
            self._armed = False
        self._wake.set()

    def close(self) -> None:
        """Stop the wheels, end the sim thread and release the physics client. Idempotent."""
        with self._lock:
            self._closed = True
            thread = self._thread
            self._published.notify_all()  # waiters in wait_for_telemetry give up now
        self._stop_event.set()
        self._wake.set()
        if thread is not None and thread is not threading.current_thread():
            thread.join(JOIN_TIMEOUT)
            if thread.is_alive():
                log.error("sim thread did not stop within %.1f s", JOIN_TIMEOUT)

    # -- sim thread -----------------------------------------------------------------------------
    def _make_world(self) -> SimWorld:
        """Build the world (in the sim thread). Subclasses may wrap it, e.g. to inject faults."""
        return SimWorld(self.config)

    def _run(self) -> None:
        set_thread_timer_slack(SIM_TIMER_SLACK)
        try:
            world = self._make_world()
        except BaseException as error:  # report to start(), in the caller's thread
            self._start_error = error
            self._ready.set()
            return
        try:
            self._publish(world)
            self._ready.set()
            self._loop(world)
        except Exception as error:  # a bug, not physics: report it rather than die silently
            log.exception("sim thread crashed")
            with self._lock:
                self._fault = f"sim thread crashed: {error}"
        finally:
            try:
                world.stop_wheels()
            finally:
                world.close()

    def _loop(self, world: SimWorld) -> None:
        deadline = time.perf_counter()
        window_start, window_steps = time.perf_counter(), 0
        pause_at = deadline + GIL_SLICE
        publish_period, publish_at = self.publish_every * DT, deadline
        still_for = 0  # steps the world has been still, counted at REST_CHECK_STEPS
        while not self._stop_event.is_set():
            resets = self._resets
            self._apply_requests(world)
            if self._fault is not None:
                # Faulted: nothing steps until a reset; wait for one without spinning.
                self._stop_event.wait(0.01)
                deadline = time.perf_counter()
                continue
            self._apply_command(world)
            if self._resting:
                if self._resets == resets and world.is_still():
                    deadline, window_steps = self._rest(world, deadline, window_steps)
                    continue
                self._resting, still_for = False, 0
                deadline = pause_at = time.perf_counter()
            try:
                world.step()
            except Exception as error:  # SimulationDiverged or a PyBullet error
                self._enter_fault(world, f"simulation fault: {error}")
                continue
            window_steps += 1
            now = time.perf_counter()
            # Telemetry at publish_every steps, but in fast mode no more often in wall time than
            # in real time: nobody reads the latest sample faster than that, and building one
            # costs a third of a physics step (at 40-120x real time it took a fifth of the time).
            if (self.realtime or now >= publish_at) and world.step_index % self.publish_every == 0:
                self._publish(world)
                publish_at = now + publish_period
            if window_steps >= RATE_WINDOW:
                self._rtf = window_steps * DT / max(now - window_start, 1e-9)
                window_start, window_steps = now, 0
            if self.realtime:
                if world.step_index % REST_CHECK_STEPS == 0:
                    still_for = still_for + REST_CHECK_STEPS if world.is_still() else 0
                    if still_for >= REST_AFTER_STEPS:
                        self._rest_steer = world.steer_goal
                        self._resting = True
                deadline += DT
                ahead = deadline - now
                if ahead > 0:
                    self._stop_event.wait(ahead)
                    pause_at = time.perf_counter() + GIL_SLICE
                    continue
                if ahead < -MAX_LAG:
                    deadline = now
            if now >= pause_at:
                # A blocking wait hands the GIL to a waiting thread; a zero sleep would not (this
                # thread usually wins it straight back, and the waiter's forced switch restarts).
                self._stop_event.wait(GIL_PAUSE)
                pause_at = time.perf_counter() + GIL_SLICE

    def _rest(self, world: SimWorld, deadline: float, window_steps: int) -> tuple[float, int]:
        """One wait of a still world (real time only): until a command, reset, arm or close
        wakes it, or REST_PUBLISH_PERIOD; then the steps due pass without physics (stepping a
        still world changes only its clock) and the telemetry is published. A rover at rest
        costs a wake-up per period instead of 240 physics steps a second."""
        self._wake.wait(REST_PUBLISH_PERIOD)
        self._wake.clear()
        steps = int((time.perf_counter() - deadline) / DT)
        if steps > 0:
            world.rest(steps)
            deadline += steps * DT
            window_steps += steps
            self._publish(world)
        return deadline, window_steps

    def _apply_requests(self, world: SimWorld) -> None:
        if not self._pending_resets:  # the common case, checked without the lock (deques are thread-safe)
            return
        while True:
            with self._lock:
                if not self._pending_resets:
                    return
                pose = self._pending_resets.popleft()
                soil, self._pending_soil = self._pending_soil, None
            # The backend's clock and encoder counts run on across a reset, as a real rover's do
            # when it is carried back: consumers never see time or wheel angles jump backwards.
            last = self._telemetry
            if last is not None:
                self._stamp_offset, self._angle_offset = carried_over(
                    last, self._stamp_offset, self._angle_offset
                )
            try:
                if soil is not None:
                    world.set_soil(soil)
                    self.config = world.config  # status() reports the new soil from here on
                world.reset(pose)
            except Exception as error:
                self._enter_fault(world, f"reset failed: {error}")
                continue
            self._applied = None
            with self._lock:
                self._fault = None
                self._resets += 1
                self._command_state = "none"
            self._publish(world)

    def _apply_command(self, world: SimWorld) -> None:
        now = self._clock()
        held, armed = self._held, self._armed
        command, received, finite = held if held is not None else (None, now, True)
        timeout = self.command_timeout
        if command is None:
            state = "none"
        elif not armed:
            state = "disarmed"
        elif not finite:
            state = "non_finite"
        elif now - command.stamp > timeout or now - received > timeout:
            state = "stale"
        elif command.stamp - now > timeout:
            state = "future_stamp"
        else:
            state = "ok"
        if state == "ok":
            if command is not self._applied:  # each command once, so clamp counts are per command
                world.command(command.steer, command.wheel_speed)
                self._applied = command
        else:
            world.stop_wheels()
            self._applied = None
        if state != self._command_state:
            if state in ("stale", "non_finite", "future_stamp"):
                self._refusals += 1
                log.warning(
                    "sim: command refused (%s), wheels stopped: age %.3f s since stamp, %.3f s since received, "
                    "timeout %.3f s", state, now - command.stamp if math.isfinite(command.stamp) else float("nan"),
                    now - received, self.command_timeout,
                )
            with self._lock:
                self._command_state = state
        self._clamped = world.clamped_commands

    def _publish(self, world: SimWorld) -> None:
        now = self._clock()
        telemetry = world.telemetry(received=now)
        if self._stamp_offset:
            telemetry = dataclasses.replace(
                telemetry, stamp=telemetry.stamp + self._stamp_offset, wheel_angle=telemetry.wheel_angle + self._angle_offset
            )
        with self._lock:
            self._telemetry = telemetry
            self._published_at = now
            self._steps = world.step_index
            self._sim_time = telemetry.stamp
            self._publications += 1
            self._published.notify_all()

    def _enter_fault(self, world: SimWorld, message: str) -> None:
        log.error("sim: %s; wheels stopped, waiting for reset()", message)
        try:
            world.stop_wheels()
        except Exception:  # the client may be unusable; the fault state already stops everything
            log.exception("sim: could not stop the wheels after a fault")
        with self._lock:
            self._fault = message
