"""How far the rover is from the shadow simulation a shadowed backend reports
(RoverState.backend_facts.shadow; its pose is read by app.scene.shadow, which draws it).
Poses: x, y, z [m], roll, pitch, yaw [rad]."""

from __future__ import annotations

import math

from app.scene.shadow import shadow_pose, shadow_report
from backend.state import RoverState

__all__ = ["has_shadow", "rover_reference", "shadow_divergence", "shadow_pose", "shadow_report", "wrap_angle"]


def has_shadow(state: RoverState) -> bool:
    """True when the backend runs a shadow simulation (its report is in the state)."""
    return shadow_report(state) is not None


def rover_reference(state: RoverState) -> tuple[str, float, float, float]:
    """Where the real rover is for comparisons: ("truth" | "odometry", x [m], y [m], yaw [rad]).

    The ground truth when there is one (motion capture), else the app's odometry from the
    rover's wheels: the same pose the scene draws the rover at.
    """
    if state.truth_pose is not None:
        x, y, _z, _roll, _pitch, yaw = state.truth_pose
        return "truth", float(x), float(y), float(yaw)
    x, y, yaw = state.odometry_pose
    return "odometry", float(x), float(y), float(yaw)


def shadow_divergence(state: RoverState) -> tuple[float, float] | None:
    """(position gap [m] in the plane, heading gap [rad] rover − shadow, wrapped to [-π, π)),
    or None without a shadow pose."""
    shadow = shadow_pose(state)
    if shadow is None:
        return None
    _name, x, y, yaw = rover_reference(state)
    return math.hypot(x - shadow[0], y - shadow[1]), wrap_angle(yaw - shadow[5])


def wrap_angle(angle: float) -> float:
    """An angle [rad] wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
