"""The control loop's estimate of the rover from its telemetry: the measured joints, the
least-squares odometry (kinematics.Odometry) with its encoder-jump guard and its re-seeding after
a reset, the truth pose when the backend has one, the distance travelled, and the truth and
odometry traces.

Units: steer [rad], wheel rate [rad/s], wheel angle cumulative [rad], positions [m], angles
[rad]; times [s] on the loop's clock (time.monotonic()), trace times [s] since the loop started.
Wheel order FL, FR, RL, RR.
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from backend.interface import Telemetry
from control.traces import TraceBuffer
from kinematics import Odometry, RoverGeometry

log = logging.getLogger(__name__)

#: A trace sample is kept only after the rover moved this far since the previous one [m].
TRACE_MIN_STEP = 1e-3
#: Slack on the encoder jump a telemetry step may show before odometry re-latches [rad].
ENCODER_JUMP_SLACK = 0.5
#: Telemetry received this soon after a reset request may predate it (the backend applies the
#: reset at its next step); it is ignored [s].
RESET_SETTLE = 0.05


def finite_joints(telemetry: Telemetry) -> bool:
    """Whether every steer, wheel angle and wheel rate in `telemetry` is finite."""
    # Twelve values checked as Python floats: cheaper than three ufunc reductions every tick.
    return all(
        all(map(math.isfinite, np.asarray(values, dtype=float).reshape(-1).tolist()))
        for values in (telemetry.steer, telemetry.wheel_angle, telemetry.wheel_rate)
    )


class Estimator:
    """Only the loop thread updates it; traces() may be called from any thread.

    The loop reads these (arrays preallocated and written in place): steer (4,) [rad], rate (4,)
    [rad/s], angle (4,) [rad], truth (6,) (x, y, z [m], roll, pitch, yaw [rad]; world frame, last
    known), has_truth, rover_odometry (the rover's own (x [m], y [m], yaw [rad]) or None),
    telemetry_age [s] or None, distance [m] (along the truth path, the odometry path without
    truth), trace_epoch (counts trace clears).

    period [s]: the control period; t0 [s]: the loop's start; trace_capacity: samples per trace;
    trace_rate_hz [Hz]: the most trace samples a second.
    """

    def __init__(
        self, geometry: RoverGeometry, period: float, t0: float, trace_capacity: int, trace_rate_hz: float
    ) -> None:
        self._geometry = geometry
        self._period = period
        self._t0 = t0
        self._trace_interval = 1.0 / trace_rate_hz
        self.steer = np.zeros(4)
        self.rate = np.zeros(4)
        self.angle = np.zeros(4)
        self.truth = np.full(6, np.nan)
        self.has_truth = False
        self.rover_odometry: tuple[float, float, float] | None = None
        self.telemetry_age: float | None = None
        self.distance = 0.0
        self._odometry = Odometry(geometry)
        self._last_stamp: float | None = None
        self._seed = True  # the next sample seeds the odometry
        self._reset_at = -math.inf
        self._reset_pose: tuple[float, float, float] | None = None
        # Guards the trace buffers and their epoch against traces() readers; the loop thread
        # appends without it.
        self._trace_lock = threading.Lock()
        self._truth_traces = TraceBuffer(trace_capacity)
        self._odometry_traces = TraceBuffer(trace_capacity)
        self._next_trace_t = 0.0
        self.trace_epoch = 0

    @property
    def pose(self) -> tuple[float, float, float]:
        """The odometry pose (x [m], y [m], yaw [rad]), world frame."""
        return self._odometry.pose

    def measure(self, telemetry: Telemetry | None, now: float) -> bool:
        """Take this tick's telemetry (None: none yet) at loop time `now` [s].

        A sample seen already, one received within RESET_SETTLE of a reset, or one with
        non-finite joints changes nothing but the telemetry age (the published values stay the
        last good ones). Returns True when the sample seeded the odometry (at start and after a
        reset): the controller should then hold the steering where the rover has it (`steer`).
        """
        if telemetry is None:
            self.telemetry_age = None
            return False
        self.telemetry_age = now - telemetry.received
        if telemetry.stamp == self._last_stamp or telemetry.received <= self._reset_at + RESET_SETTLE:
            return False
        if not finite_joints(telemetry):
            return False  # the safety gate reports it as a fault
        previous_stamp = self._last_stamp
        self._last_stamp = telemetry.stamp
        np.copyto(self.steer, telemetry.steer)
        np.copyto(self.rate, telemetry.wheel_rate)
        self.rover_odometry = telemetry.rover_odometry
        previous_xy = (self.truth[0], self.truth[1]) if self.has_truth else None
        if telemetry.truth_pose is not None:
            pose = telemetry.truth_pose
            self.truth[:] = (pose.x, pose.y, pose.z, pose.roll, pose.pitch, pose.yaw)
            self.has_truth = bool(np.all(np.isfinite(self.truth)))
        else:
            self.has_truth = False

        seeded = self._seed
        if seeded:
            # At start and after a reset: odometry starts at the requested pose, else the truth,
            # else the origin.
            start = self._reset_pose
            if start is None:
                start = (self.truth[0], self.truth[1], self.truth[5]) if self.has_truth else (0.0, 0.0, 0.0)
            self._odometry.reset(start)
            self._seed = False
            previous_xy = None
        elif previous_stamp is not None:
            # An encoder that jumps further than the wheels can turn (reset, wrap, glitch) would
            # throw the odometry off: re-latch the encoders instead of integrating the jump.
            span = abs(telemetry.stamp - previous_stamp) + self._period
            limit = self._geometry.max_wheel_speed * 2.0 * span + ENCODER_JUMP_SLACK
            if telemetry.stamp < previous_stamp or np.any(np.abs(telemetry.wheel_angle - self.angle) > limit):
                log.warning("encoder jump above %.2f rad between telemetry samples; odometry re-latched", limit)
                self._odometry.reset(self._odometry.pose)
        np.copyto(self.angle, telemetry.wheel_angle)
        odometry_before = self._odometry.pose
        self._odometry.update(self.steer, self.angle)
        odometry_after = self._odometry.pose
        if self.has_truth:
            if previous_xy is not None:
                self.distance += math.hypot(self.truth[0] - previous_xy[0], self.truth[1] - previous_xy[1])
        else:
            self.distance += math.hypot(odometry_after[0] - odometry_before[0], odometry_after[1] - odometry_before[1])
        self._sample_traces(now)
        return seeded

    def reset(self, pose: tuple[float, float, float] | None, now: float) -> None:
        """The backend was asked at `now` [s] to put the rover at `pose` (x [m], y [m], yaw
        [rad]) or its start (None): telemetry received before then predates the reset, and the
        odometry re-seeds on the first sample after it, at `pose` (or the truth, or the origin).
        Clears the distance and the traces."""
        self._reset_at = now
        self._reset_pose = pose
        self._seed = True
        self.distance = 0.0
        self.clear_traces()

    def clear_traces(self) -> None:
        """Empty both traces and count a new trace epoch."""
        with self._trace_lock:
            self._truth_traces.clear()
            self._odometry_traces.clear()
            self.trace_epoch += 1
        self._next_trace_t = 0.0

    def traces(self, since: float | None = None) -> dict[str, Any]:
        """Truth and odometry traces newer than `since` [s, loop time]: arrays (K, 3) of t, x, y."""
        with self._trace_lock:
            return {
                "epoch": self.trace_epoch,
                "truth": self._truth_traces.since(since),
                "odometry": self._odometry_traces.since(since),
            }

    def _sample_traces(self, now: float) -> None:
        if now < self._next_trace_t:
            return
        t = now - self._t0
        odometry = self._odometry.pose
        kept = False
        if _moved(self._odometry_traces, odometry[0], odometry[1]):
            self._odometry_traces.append(t, odometry[0], odometry[1])
            kept = True
        if self.has_truth and _moved(self._truth_traces, self.truth[0], self.truth[1]):
            self._truth_traces.append(t, self.truth[0], self.truth[1])
            kept = True
        if kept:
            self._next_trace_t = now + self._trace_interval


def _moved(buffer: TraceBuffer, x: float, y: float) -> bool:
    """Whether (x, y) [m] is at least TRACE_MIN_STEP from the buffer's newest sample."""
    last = buffer.last()
    return last is None or math.hypot(x - last[1], y - last[2]) >= TRACE_MIN_STEP
