"""Forward kinematics and wheel odometry (paper section 2.1).

Per wheel i with steering angle delta_i and rolled distance d_i (or contact speed):
    [1, 0, -y_i] . (dx, dy, dtheta) = d_i cos(delta_i)
    [0, 1,  x_i] . (dx, dy, dtheta) = d_i sin(delta_i)
Eight equations, three unknowns: least squares with the geometry's fixed pseudo-inverse. Each
wheel's residual says how much it disagrees with a rigid-body motion (slip, sinkage, steering
error). The body step is integrated on SE(2) exactly (arc, not Euler).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from .arrays import FloatArray
from .geometry import RoverGeometry, default_geometry
from .pose import checked_pose

#: Below this heading change per step [rad] the arc integration uses its series expansion.
SMALL_ANGLE = 1e-6


def _wheel_vectors(steer: FloatArray, rolled: FloatArray) -> FloatArray:
    """(N, 8) right-hand sides [r phi cos delta, r phi sin delta] per wheel, interleaved."""
    out = np.empty(steer.shape[:-1] + (8,))
    out[..., 0::2] = rolled * np.cos(steer)
    out[..., 1::2] = rolled * np.sin(steer)
    return out


def _least_squares(
    steer: FloatArray, rolled: FloatArray, geometry: RoverGeometry
) -> tuple[FloatArray, FloatArray]:
    b = _wheel_vectors(steer, rolled)
    motion = b @ geometry.odometry_pinv.T
    misfit = b - motion @ geometry.odometry_matrix.T
    residual = np.hypot(misfit[..., 0::2], misfit[..., 1::2])
    return motion, residual


def _check_wheels(name: str, values: npt.ArrayLike) -> FloatArray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 0 or array.shape[-1] != 4:
        raise ValueError(f"{name} must have 4 values per row (FL, FR, RL, RR), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


def forward(steer: npt.ArrayLike, wheel_speed: npt.ArrayLike,
            geometry: RoverGeometry | None = None) -> tuple[FloatArray, FloatArray]:
    """Least-squares body twist from measured wheels.

    steer: (4,) or (N, 4) steering angles [rad]; wheel_speed: same shape [rad/s].
    Returns twist (N, 3) [vx m/s, vy m/s, wz rad/s] and residual (N, 4) [m/s], the length of
    each wheel's misfit to the rigid-body motion (0 for a consistent set).
    """
    geometry = geometry if geometry is not None else default_geometry()
    steer_array = np.atleast_2d(_check_wheels("steer", steer))
    speed_array = np.atleast_2d(_check_wheels("wheel_speed", wheel_speed))
    if steer_array.shape != speed_array.shape:
        raise ValueError(f"steer {steer_array.shape} and wheel_speed {speed_array.shape} must match")
    return _least_squares(steer_array, speed_array * geometry.wheel_radius, geometry)


def integrate_se2(pose: FloatArray, step: FloatArray) -> FloatArray:
    """Compose pose (x, y, yaw) with a body-frame step (dx, dy, dtheta) along the exact arc."""
    x, y, yaw = pose
    dx, dy, dtheta = step
    if abs(dtheta) < SMALL_ANGLE:
        a = 1.0 - dtheta * dtheta / 6.0  # sin(t)/t
        b = dtheta / 2.0  # (1 - cos t)/t
    else:
        a = np.sin(dtheta) / dtheta
        b = (1.0 - np.cos(dtheta)) / dtheta
    local_x = a * dx - b * dy
    local_y = b * dx + a * dy
    c, s = np.cos(yaw), np.sin(yaw)
    new_yaw = (yaw + dtheta + np.pi) % (2.0 * np.pi) - np.pi
    return np.array([x + c * local_x - s * local_y, y + s * local_x + c * local_y, new_yaw])


@dataclasses.dataclass(frozen=True)
class OdometryStep:
    """One update: the body-frame step (dx m, dy m, dtheta rad), each wheel's residual [m], pose."""

    step: FloatArray
    residual: FloatArray
    pose: FloatArray


class Odometry:
    """Planar wheel odometry fed with measured steering angles and wheel angles.

    update(steer, wheel_angle): cumulative encoder wheel angles [rad]; the first call only
    latches the encoders. update_increments(steer, delta_angle): wheel-angle increments [rad].
    update_rates(steer, wheel_rate, dt): wheel rates [rad/s] over dt [s]. The step uses the mean
    of the previous and present steering angles. pose: (x [m], y [m], yaw [rad]) in `odom`.
    """

    def __init__(self, geometry: RoverGeometry | None = None, pose: npt.ArrayLike = (0.0, 0.0, 0.0)) -> None:
        self.geometry = geometry if geometry is not None else default_geometry()
        self._pose = np.zeros(3)
        self._last_angle: FloatArray | None = None
        self._last_steer: FloatArray | None = None
        self.distance = 0.0
        self.reset(pose)

    @property
    def pose(self) -> tuple[float, float, float]:
        return (float(self._pose[0]), float(self._pose[1]), float(self._pose[2]))

    def reset(self, pose: npt.ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Back to pose (x, y, yaw); the next update() latches the encoders again."""
        if pose is None:
            raise ValueError("pose must be three finite numbers (x m, y m, yaw rad), got None")
        self._pose = np.array(checked_pose(pose))
        self._last_angle = None
        self._last_steer = None
        self.distance = 0.0

    def update(self, steer: npt.ArrayLike, wheel_angle: npt.ArrayLike) -> OdometryStep:
        angle = _check_wheels("wheel_angle", wheel_angle).reshape(4)
        if self._last_angle is None:
            self._last_angle = angle.copy()
            self._last_steer = _check_wheels("steer", steer).reshape(4).copy()
            return OdometryStep(np.zeros(3), np.zeros(4), self._pose.copy())
        delta = angle - self._last_angle
        self._last_angle = angle.copy()
        return self.update_increments(steer, delta)

    def update_rates(self, steer: npt.ArrayLike, wheel_rate: npt.ArrayLike, dt: float) -> OdometryStep:
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be a non-negative time [s], got {dt}")
        return self.update_increments(steer, _check_wheels("wheel_rate", wheel_rate).reshape(4) * dt)

    def update_increments(self, steer: npt.ArrayLike, delta_angle: npt.ArrayLike) -> OdometryStep:
        steer_now = _check_wheels("steer", steer).reshape(4)
        delta = _check_wheels("delta_angle", delta_angle).reshape(4)
        mean_steer = steer_now if self._last_steer is None else 0.5 * (steer_now + self._last_steer)
        self._last_steer = steer_now.copy()
        step, residual = _least_squares(mean_steer, delta * self.geometry.wheel_radius, self.geometry)
        self._pose = integrate_se2(self._pose, step)
        self.distance += float(np.hypot(step[0], step[1]))
        return OdometryStep(step, residual, self._pose.copy())
