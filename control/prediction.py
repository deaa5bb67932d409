"""The predictive display's estimate: where the rover will be when a command sent now takes effect,
over a link that delays commands and telemetry by `delay` seconds each way.

The newest telemetry reached the app at `received` and shows the rover at `received - delay`.
From then until `now + delay`, when a command sent now arrives, the rover executes the commands
sent from `received - 2 delay` to now, each from its arrival until the next one's. So the
prediction is the odometry pose of the newest telemetry, integrated (kinematics.preview's exact
arcs) through the twists of those commands, each for the interval until the next was sent.

The commands sent are kept in a ring of preallocated rows, written twice (at i and i + capacity)
so the newest rows are always one contiguous view; a tick allocates only the few small arrays of
the integration, over the rows in the window (about 0.1 ms a tick at 1.3 s each way, measured
on the 2-core machine; nothing without a delay, where the prediction is the odometry pose). Times are the loop's clock [s]; poses (x [m],
y [m], yaw [rad]) in the odom frame; twists [vx m/s, vy m/s, wz rad/s].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from kinematics.preview import integrate_twists

#: Points of the predicted path handed to the scene (the path from the telemetry's pose to the
#: prediction, resampled).
PATH_POINTS = 48


class Predictor:
    """Only the loop thread uses it. period [s]: the control period; max_delay [s]: the longest
    one-way delay it has to cover, with the oldest telemetry the loop still trusts (rows for
    2 max_delay of commands are kept: the window is the telemetry's age plus two delays)."""

    def __init__(self, period: float, max_delay: float) -> None:
        self._capacity = int(math.ceil(2.0 * max_delay / period)) + 4
        self._sent_at = np.full(2 * self._capacity, -math.inf)
        self._twist = np.zeros((2 * self._capacity, 3))
        self._count = 0
        self.pose = np.zeros(3)  # the prediction (x, y, yaw), odom frame
        self.path = np.zeros((PATH_POINTS, 2))  # (x, y) from the telemetry's pose to the prediction
        self._pick = np.zeros(PATH_POINTS, dtype=int)
        self.delay: float | None = None  # the one-way delay of the last prediction [s], None: unknown

    def record(self, now: float, twist: np.ndarray) -> None:
        """The command sent at `now` [s] realises body twist `twist` (3,)."""
        i = self._count % self._capacity
        for row in (i, i + self._capacity):
            self._sent_at[row] = now
            self._twist[row] = twist
        self._count += 1

    def clear(self) -> None:
        """Forget the commands sent (after a reset: the rover was put back, stopped)."""
        self._count = 0

    def predict(self, now: float, pose: ArrayLike, telemetry_age: float | None, delay: float | None) -> None:
        """Update `pose` and `path` at loop time `now` [s] from the odometry `pose` (x, y, yaw)
        of the newest telemetry, its age [s] (None: no telemetry yet) and the one-way `delay` [s]
        (None: unknown, taken as 0)."""
        self.delay = delay
        start = np.asarray(pose, dtype=float)
        n = min(self._count, self._capacity)
        if telemetry_age is None or n == 0 or not delay:
            # Without a delay a command acts as it is sent: the rover is where the telemetry says
            # (a few ms old), and the integration's cost (~0.1 ms a tick) buys nothing.
            self.pose[:] = start
            self.path[:] = start[:2]
            return
        end = self._count % self._capacity + self._capacity  # one past the newest row
        sent = self._sent_at[end - n : end]
        twists = self._twist[end - n : end]
        since = now - telemetry_age - 2.0 * delay  # commands sent before this had arrived
        first = max(0, int(np.searchsorted(sent, since, side="right")) - 1)  # the one active then
        sent, twists = sent[first:], twists[first:]
        begins = np.maximum(sent, since)
        ends = np.append(sent[1:], now)
        durations = np.maximum(ends - begins, 0.0)
        poses = integrate_twists(twists, durations, start)
        self.pose[:] = poses[-1]
        self.pose[2] = math.remainder(self.pose[2], 2.0 * math.pi)
        np.copyto(self._pick, np.linspace(0, poses.shape[0] - 1, PATH_POINTS).astype(int))
        self.path[:] = poses[self._pick, :2]
