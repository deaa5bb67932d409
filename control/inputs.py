"""What the operator asks of the control loop, checked on the caller's thread and recorded for the
loop's next tick: drive mode, projection policy, speed limits, the drive request (a body twist
[vx m/s, vy m/s, wz rad/s] that lives for its duration [s], see schedule.Watchdog), reset and
trace clearing; with the checks of those inputs and the twist of a drive about an ICR.

Body frame REP-103: x forward, y left, z up; wz counter-clockwise +.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import ArrayLike

from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE
from kinematics import RoverGeometry
from kinematics.arrays import FloatArray

from .schedule import Watchdog

#: Longest drive request one call may make [s].
MAX_DRIVE_DURATION = 10.0


class UnreachableMode(ValueError):
    """A drive mode this rover's steering ranges cannot drive (kinematics.unreachable_mode_problem):
    a valid mode in a conflict with the rover as it is, so the API answers 409, not 422."""


def finite_twist(twist: ArrayLike, name: str = "twist") -> np.ndarray:
    """`twist` as a new array [vx m/s, vy m/s, wz rad/s]; ValueError unless it is three finite
    numbers within |(vx, vy)| <= API_MAX_LINEAR_SPEED and |wz| <= API_MAX_YAW_RATE."""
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


def limit_scale(request: FloatArray, max_linear: float, max_yaw: float) -> float:
    """The factor in (0, 1] that scales twist `request` [vx m/s, vy m/s, wz rad/s] down uniformly
    (ICR kept) to |(vx, vy)| <= max_linear [m/s] and |wz| <= max_yaw [rad/s]."""
    linear = math.hypot(request[0], request[1])
    scale = 1.0
    if linear > max_linear:
        scale = max_linear / linear
    if abs(request[2]) * scale > max_yaw:
        scale = max_yaw / abs(request[2])
    return scale


def check_speed_limits(max_linear: float, max_angular: float) -> None:
    """ValueError unless max_linear is in (0, API_MAX_LINEAR_SPEED] [m/s] and max_angular in
    (0, API_MAX_YAW_RATE] [rad/s]."""
    for name, value, cap, unit in (
        ("max_linear", max_linear, API_MAX_LINEAR_SPEED, "m/s"),
        ("max_angular", max_angular, API_MAX_YAW_RATE, "rad/s"),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= cap):
            raise ValueError(f"{name} must be in (0, {cap}] {unit}, got {value!r}")


def check_duration(duration: float) -> None:
    """ValueError unless a drive request's duration is in (0, MAX_DRIVE_DURATION] [s]."""
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0.0 < duration <= MAX_DRIVE_DURATION):
        raise ValueError(f"duration must be in (0, {MAX_DRIVE_DURATION}] s, got {duration!r}")


@dataclasses.dataclass(frozen=True)
class TickInputs:
    """What the operator asked for, taken at the start of a tick."""

    mode: str
    policy: str
    mode_generation: int  # counts set_mode calls that changed the mode
    fresh: bool  # the drive request still holds (target is that request, else zero)
    request_seq: int  # counts drive requests
    reset: bool  # a reset was asked for since the last tick
    reset_pose: tuple[float, float, float] | None
    clear: bool  # a trace clear was asked for since the last tick


class OperatorInputs:
    """The operator's requests, written by the port methods on any thread and taken by the loop
    thread once per tick.

    Not locked by itself: every method and attribute expects the caller to hold the control
    loop's state lock, which also guards the e-stop latch (a tick reads both at one instant, and
    an e-stop expires `watchdog` under it). `target` (3,) [vx m/s, vy m/s, wz rad/s] belongs to
    the loop thread: take() writes this tick's target into it in place.
    """

    def __init__(self, mode: str, policy: str, max_linear: float, max_yaw: float) -> None:
        self.mode = mode
        self.policy = policy
        self.mode_generation = 0
        self.max_linear = max_linear  # [m/s] on |(vx, vy)|
        self.max_yaw = max_yaw  # [rad/s] on |wz|
        self.request = np.zeros(3)  # the latest drive request after the speed limits
        self.watchdog = Watchdog()
        self.request_seq = 0
        self._reset_requested = False
        self._reset_pose: tuple[float, float, float] | None = None
        self._clear_requested = False
        self.target = np.zeros(3)

    def set_mode(self, mode: str) -> None:
        """Ask for drive mode `mode` (a known mode name); counts a generation when it changes."""
        if mode != self.mode:
            self.mode = mode
            self.mode_generation += 1

    def set_speed_limits(self, max_linear: float, max_angular: float) -> None:
        """max_linear [m/s] and max_angular [rad/s], already checked (check_speed_limits)."""
        self.max_linear = float(max_linear)
        self.max_yaw = float(max_angular)

    def record_drive(self, request: np.ndarray, now: float, duration: float) -> None:
        """Record a checked twist request [vx m/s, vy m/s, wz rad/s] made at `now` [s] for
        `duration` [s], scaled down uniformly to the speed limits."""
        np.multiply(request, limit_scale(request, self.max_linear, self.max_yaw), out=self.request)
        self.watchdog.feed(now, duration)
        self.request_seq += 1

    def request_reset(self, pose: tuple[float, float, float] | None) -> None:
        """Ask for a reset to `pose` (checked by the backend, Backend.check_reset_pose) at the next tick; the drive request ends."""
        self._reset_requested = True
        self._reset_pose = pose
        self.watchdog.expire()

    def request_clear(self) -> None:
        """Ask for the traces to be cleared at the next tick."""
        self._clear_requested = True

    def take(self, now: float) -> TickInputs:
        """This tick's inputs at loop time `now` [s]; writes the target (the request while it is
        fresh, else zero) into `target` and consumes the reset and clear requests."""
        fresh = self.watchdog.fresh(now)
        if fresh:
            np.copyto(self.target, self.request)
        else:
            self.target.fill(0.0)
        inputs = TickInputs(
            self.mode,
            self.policy,
            self.mode_generation,
            fresh,
            self.request_seq,
            self._reset_requested,
            self._reset_pose,
            self._clear_requested,
        )
        self._reset_requested = False
        self._clear_requested = False
        return inputs
