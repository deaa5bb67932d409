"""Rotations in closed form: unit quaternions and ZYX roll, pitch, yaw (REP-103).

Quaternions are Hamilton, scalar first, (w, x, y, z), as viser takes them. PyBullet and ROS
messages order them (x, y, z, w): convert at that boundary with `to_xyzw` / `from_xyzw`.
Angles are radians; roll, pitch, yaw compose as R = Rz(yaw) Ry(pitch) Rx(roll) (body-fixed
X-Y-Z turns applied yaw first), the convention of REP-103 and of PyBullet's Euler angles.

Plain floats and tuples rather than numpy arrays: these run for every pose of every scene tick,
where numpy's per-call overhead costs more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from .arrays import FloatArray

Quaternion = tuple[float, float, float, float]

#: A quaternion shorter than this has no direction to normalise [-].
MIN_QUATERNION_NORM = 1e-9


def quat_from_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    """The unit quaternion (w, x, y, z) of roll, pitch, yaw [rad]."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_multiply(a: tuple[float, ...], b: tuple[float, ...]) -> Quaternion:
    """Hamilton product a * b of two (w, x, y, z) quaternions: rotate by b, then by a."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_from_matrix(rotation: FloatArray) -> Quaternion:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3).

    Shepperd's method: it solves for the largest of |w|, |x|, |y|, |z| first, which keeps the
    division well conditioned for every rotation. Either sign may come out (q and -q are the
    same rotation).
    """
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    w, x, y, z = q
    return float(w), float(x), float(y), float(z)


def matrix_from_quat(wxyz: tuple[float, ...]) -> FloatArray:
    """The rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in wxyz)
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def rpy_from_quat(wxyz: tuple[float, ...]) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] of a quaternion (w, x, y, z), normalised first.

    Pitch is in [-pi/2, pi/2]; at gimbal lock (pitch +-pi/2) roll and yaw share one angle and
    the split between them is arbitrary. A quaternion shorter than MIN_QUATERNION_NORM (no
    rotation at all) raises ValueError.
    """
    norm = math.sqrt(sum(float(v) * float(v) for v in wxyz))
    if not norm >= MIN_QUATERNION_NORM:  # also catches NaN
        raise ValueError(f"quaternion (w, x, y, z) must have a length, got {tuple(wxyz)!r}; pass a unit quaternion")
    w, x, y, z = (float(v) / norm for v in wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def body_up(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """The body's +z axis in the world frame for roll, pitch, yaw [rad]: the third column of R."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)


def to_xyzw(wxyz: tuple[float, ...]) -> Quaternion:
    """(w, x, y, z) -> (x, y, z, w), the order PyBullet and ROS messages use."""
    w, x, y, z = wxyz
    return (x, y, z, w)


def from_xyzw(xyzw: tuple[float, ...]) -> Quaternion:
    """(x, y, z, w), the order PyBullet and ROS messages use -> (w, x, y, z)."""
    x, y, z, w = xyzw
    return (w, x, y, z)
