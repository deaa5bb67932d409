"""A readable numpy inverse kinematics (body twist -> steering angles and wheel speeds, and
desaturation), kept in the tests as an oracle independent of the IK that runs, the row-by-row
kernel in kinematics/kernel.py (test_properties compares the two on random commands)."""

from __future__ import annotations

import math

import numpy as np

from kinematics import RoverGeometry
from kinematics.arrays import FloatArray
from kinematics.kernel import WHEEL_STILL_SPEED


def wheel_velocities(twist: FloatArray, geometry: RoverGeometry) -> FloatArray:
    """(N, 4, 2) contact-point velocities v_i = (vx - wz y_i, vy + wz x_i) [m/s]."""
    x, y = geometry.wheel_positions[:, 0], geometry.wheel_positions[:, 1]
    vx, vy, wz = twist[:, 0:1], twist[:, 1:2], twist[:, 2:3]
    return np.stack([vx - wz * y[None, :], vy + wz * x[None, :]], axis=-1)


def steer_for_velocity(
    velocity: FloatArray, geometry: RoverGeometry, current_steer: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Steering angles [rad] and wheel speeds [rad/s] that realise the contact velocities.

    The velocity's angle is taken modulo pi and placed inside the wheel's range; a shift by pi
    reverses the wheel (negative speed). Ranges span less than pi, so the placement is forced.
    A direction outside the range (an inadmissible command that was not projected) is clipped to
    the nearer limit. A still wheel keeps current_steer (clipped to its range).
    """
    speed = np.hypot(velocity[..., 0], velocity[..., 1])
    angle = np.arctan2(velocity[..., 1], velocity[..., 0])
    low = geometry.steer_limits[:, 0]
    high = geometry.steer_limits[:, 1]
    span = high - low
    # angle - low in [0, pi) (mod 2 pi): the wheel points along its velocity; in [pi, 2 pi) it
    # points the other way and runs backwards.
    turn = np.mod(angle - low, 2.0 * math.pi)
    forwards = turn < math.pi
    offset = np.where(forwards, turn, turn - math.pi)
    over = offset > span
    if np.any(over):
        # Past the range: the nearer end. An offset just under pi is just below `low`: the
        # wheel goes to `low` and its velocity is then (nearly) reversed relative to `turn`.
        to_low = over & (math.pi - offset < offset - span)
        offset = np.where(over, np.where(to_low, 0.0, span), offset)
        forwards = forwards ^ to_low
    steer = low + offset
    wheel_speed = np.where(forwards, speed, -speed)
    wheel_speed *= 1.0 / geometry.wheel_radius
    still = speed < WHEEL_STILL_SPEED
    if np.any(still):
        held = np.clip(current_steer, low, high)
        steer = np.where(still, held, steer)
        wheel_speed[still] = 0.0
    np.clip(steer, low, high, out=steer)
    return steer, wheel_speed


def desaturate(
    wheel_speed: FloatArray, twist: FloatArray, max_wheel_speed: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Scale each row's four speeds, and its twist, by one factor so max |omega_i| <= cap.

    Steering angles and the ICR do not change. Returns (wheel_speed, twist, scale (N,)).
    """
    peak = np.max(np.abs(wheel_speed), axis=1)
    scale = np.where(peak > max_wheel_speed, max_wheel_speed / np.where(peak > 0, peak, 1.0), 1.0)
    return wheel_speed * scale[:, None], twist * scale[:, None], scale
