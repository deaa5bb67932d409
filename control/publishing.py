"""What the control loop publishes: a copy of each tick's outputs in preallocated arrays, the
RoverState built from that copy on demand (at most once per tick, the same object for snapshot()
and every tick hook), the tick hooks (e.g. the session recorder) and the listeners told of a new
drive request. The tick hands over the backend's health; the full status (its details) is read
from the backend only when a RoverState is built, so at the rate the states are asked for.

Units as in backend.state.RoverState: twists [vx m/s, vy m/s, wz rad/s], steer [rad], wheel speeds
[rad/s], wheel angles [rad], positions [m]; time [s] since the loop started. Wheel order FL, FR,
RL, RR.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.interface import WHEEL_NAMES, BackendHealth, BackendStatus
from backend.report import published_status
from backend.state import Phase, RoverState, WheelState
from kinematics import ControlOutput, RoverGeometry

from .estimator import Estimator
from .prediction import PATH_POINTS, Predictor

log = logging.getLogger(__name__)

#: A tick hook and its `wanted` check (None: always wanted).
TickHook = tuple[Callable[[RoverState], object], Callable[[], bool] | None]


class Publisher:
    """The loop thread publishes once per tick; snapshot() may be called from any thread.

    t0 [s]: the loop's start on its clock; published times count from it. full_status: the
    backend's status() (any thread may call it), read once per built RoverState.
    """

    def __init__(self, geometry: RoverGeometry, t0: float, full_status: Callable[[], BackendStatus]) -> None:
        self._steer_limits = geometry.steer_limits
        self._t0 = t0
        self._full_status = full_status
        self._lock = threading.Lock()  # guards the published copies and the cache
        self._tick = 0  # the loop's publications so far (_lock)
        self._version = 0  # every publication, an e-stop's between ticks too (_lock): the cache's key
        self._pub: dict[str, Any] = {
            name: np.zeros(size)
            for name, size in (
                ("command", 3), ("twist", 3), ("steer", 4), ("steer_goal", 4), ("rate", 4),
                ("speed_goal", 4), ("angle", 4), ("truth", 6), ("icr_commanded", 2), ("icr", 2),
                ("predicted", 3),
            )
        }
        self._pub["predicted_path"] = np.zeros((PATH_POINTS, 2))
        self._cache_version = -1
        self._cache_state: RoverState | None = None
        self._hooks: tuple[TickHook, ...] = ()  # replaced under _lock, never mutated
        self._listeners: list[Callable[[], None]] = []

    def rebind(self, geometry: RoverGeometry, full_status: Callable[[], BackendStatus]) -> None:
        """Publish for a new rover (the loop is stopped): its steering limits and its backend's
        status(). Hooks and listeners stay."""
        with self._lock:
            self._steer_limits = geometry.steer_limits
            self._full_status = full_status
            self._cache_version = -1  # no state built for the old rover is handed out again

    @property
    def ticks(self) -> int:
        """How many times the loop has published."""
        return self._tick

    # ---------------------------------------------------------------- the published copy
    def publish(
        self,
        now: float,
        *,
        command: np.ndarray,
        out: ControlOutput,
        estimator: Estimator,
        mode: str,
        policy: str,
        phase: Phase,
        estop: bool,
        health: BackendHealth | None,
        message: str,
        lease: str | None,
        predictor: Predictor | None = None,
        estop_generation: int = 0,
    ) -> None:
        """Copy one tick's outputs at loop time `now` [s]; no array is allocated.

        command: the operator's target twist this tick (zero when stale); out: the controller's
        goals; lease: the lease holder; predictor: the predictive display's estimate (None: the
        odometry pose stands for it); the rest as in RoverState.
        """
        with self._lock:
            pub = self._pub
            np.copyto(pub["command"], command)
            np.copyto(pub["twist"], out.twist)
            np.copyto(pub["steer"], estimator.steer)
            np.copyto(pub["steer_goal"], out.steer)
            np.copyto(pub["rate"], estimator.rate)
            np.copyto(pub["speed_goal"], out.wheel_speed)
            np.copyto(pub["angle"], estimator.angle)
            np.copyto(pub["truth"], estimator.truth)
            np.copyto(pub["icr_commanded"], out.icr_commanded)
            np.copyto(pub["icr"], out.icr)
            pub["time"] = now - self._t0
            pub["mode"] = mode
            pub["policy"] = policy
            pub["phase"] = phase
            pub["estop"] = estop
            pub["estop_generation"] = estop_generation
            pub["admissible"] = out.admissible
            pub["has_truth"] = estimator.has_truth
            pub["odometry_pose"] = estimator.pose
            pub["rover_odometry"] = estimator.rover_odometry
            pub["health"] = health
            pub["telemetry_age"] = estimator.telemetry_age
            pub["distance"] = estimator.distance
            pub["epoch"] = estimator.trace_epoch
            pub["message"] = message
            pub["lease"] = lease
            pub["link_delay"] = None if predictor is None else predictor.delay
            if predictor is None:
                pub["predicted"][:] = estimator.pose
                pub["predicted_path"][:] = estimator.pose[:2]
            else:
                np.copyto(pub["predicted"], predictor.pose)
                np.copyto(pub["predicted_path"], predictor.path)
            self._tick += 1
            self._version += 1

    def publish_estop(self, generation: int, message: str) -> None:
        """Show e-stop `generation` at once, between two ticks: latched, phase e-stop, no twist and
        every wheel goal zero and no ICR, as the stop the caller's thread has just sent the backend; the
        loop's next tick publishes the same state of its own."""
        with self._lock:
            pub = self._pub
            pub["estop"], pub["estop_generation"], pub["phase"], pub["message"] = True, generation, Phase.ESTOP, message
            for name in ("command", "twist", "speed_goal"):
                pub[name][:] = 0.0
            pub["icr_commanded"][:] = pub["icr"][:] = math.nan  # stopped: no ICR
            self._version += 1  # a new state, not a tick

    def snapshot(self) -> RoverState:
        """The latest published state (the same object until the next publication)."""
        with self._lock:
            if self._cache_version == self._version and self._cache_state is not None:
                return self._cache_state
            started = self._pub.get("health") is not None
        # Outside our lock: status() takes the backend's own lock, and the loop must not wait on it.
        status = self._read_status() if started else None
        with self._lock:
            if self._cache_version != self._version or self._cache_state is None:
                self._cache_state = self._build_state(status)
                self._cache_version = self._version
            return self._cache_state

    def _read_status(self) -> BackendStatus | None:
        """The backend's full status, or None (empty details) when it raises: the details are
        for display, and the tick's health (read apart) still says whether the rover may move."""
        try:
            return self._full_status()
        except Exception:
            log.exception("backend status() failed; the state shows no details")
            return None

    def _build_state(self, status: BackendStatus | None) -> RoverState:
        """A RoverState from the published copies and the backend's full `status` (its
        details; None before the first tick). Caller holds _lock."""
        pub = self._pub
        limits = self._steer_limits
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
        truth = _six(pub["truth"]) if pub["has_truth"] else None
        odometry = pub["odometry_pose"]
        error = math.hypot(odometry[0] - truth[0], odometry[1] - truth[1]) if truth is not None else None
        return RoverState(
            time=pub["time"],
            mode=pub["mode"],
            policy=pub["policy"],
            phase=pub["phase"],
            estop=pub["estop"],
            estop_generation=pub["estop_generation"],
            lease_holder=pub["lease"],
            command=triple(pub["command"]),
            twist=triple(pub["twist"]),
            admissible=pub["admissible"],
            icr_commanded=_point(pub["icr_commanded"]),
            icr=_point(pub["icr"]),
            truth_pose=truth,
            odometry_pose=odometry,
            rover_odometry_pose=pub["rover_odometry"],
            wheels=wheels,
            backend=published_status(pub["health"], status, pub["telemetry_age"]),
            distance_travelled=pub["distance"],
            odometry_error=error,
            trace_epoch=pub["epoch"],
            message=pub["message"],
            predicted_pose=triple(pub["predicted"]),
            predicted_path=tuple((float(x), float(y)) for x, y in pub["predicted_path"]),
            link_delay=pub["link_delay"],
        )

    # ---------------------------------------------------------------- tick hooks
    def add_hook(self, hook: Callable[[RoverState], object], wanted: Callable[[], bool] | None = None) -> None:
        """See ControlLoop.add_tick_hook; ValueError when hook or wanted is not callable."""
        if not callable(hook):
            raise ValueError(f"a tick hook must be callable, got {hook!r}")
        if wanted is not None and not callable(wanted):
            raise ValueError(f"a tick hook's wanted must be callable or None, got {wanted!r}")
        with self._lock:
            if all(h != hook for h, _ in self._hooks):
                self._hooks = (*self._hooks, (hook, wanted))

    def remove_hook(self, hook: Callable[[RoverState], object]) -> bool:
        """Stop calling `hook`; False when it was not registered."""
        with self._lock:
            if all(h != hook for h, _ in self._hooks):
                return False
            self._hooks = tuple(pair for pair in self._hooks if pair[0] != hook)
            return True

    def call_hooks(self) -> None:
        """Hand the latest state to every hook that wants it (the loop thread, after a tick).
        No RoverState is built when no hook wants this tick; a hook that raises is removed."""
        state = None  # built on the first hook that wants this tick
        for hook, wanted in self._hooks:
            try:
                if wanted is not None and not wanted():
                    continue
                if state is None:
                    state = self.snapshot()
                hook(state)
            except Exception:
                log.exception("tick hook %r failed; removed (the control loop carries on)", hook)
                self.remove_hook(hook)

    # ---------------------------------------------------------------- listeners
    def add_listener(self, callback: Callable[[], None]) -> None:
        self._listeners.append(callback)

    def remove_listener(self, callback: Callable[[], None]) -> None:
        if callback in self._listeners:
            self._listeners.remove(callback)

    def notify(self) -> None:
        """Call every listener (the loop thread, after a tick that picked up a new drive request);
        one that raises is logged and kept."""
        for callback in list(self._listeners):
            try:
                callback()
            except Exception:
                log.exception("control-loop listener failed")


def triple(values: np.ndarray) -> tuple[float, float, float]:
    """Three floats from an array, e.g. a twist [vx m/s, vy m/s, wz rad/s]."""
    return (float(values[0]), float(values[1]), float(values[2]))


def _six(values: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Six floats from an array: a pose (x, y, z [m], roll, pitch, yaw [rad])."""
    x, y, z, roll, pitch, yaw = (float(v) for v in values)
    return (x, y, z, roll, pitch, yaw)


def _point(values: np.ndarray) -> tuple[float, float] | None:
    """A finite ICR (x [m], y [m], body frame), or None at infinity (NaN)."""
    if not (math.isfinite(values[0]) and math.isfinite(values[1])):
        return None
    return (float(values[0]), float(values[1]))
