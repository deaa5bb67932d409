"""The shadow simulation as a shadowed backend reports it in RoverState.backend["details"]
["shadow"], and how far the rover is from it. Poses: x, y, z [m], roll, pitch, yaw [rad]."""

from __future__ import annotations

import math

from backend.state import RoverState


def shadow_report(state: RoverState) -> dict | None:
    """The shadow simulation's report in a shadowed backend's status details, or None."""
    details = state.backend.get("details") if isinstance(state.backend, dict) else None
    report = details.get("shadow") if isinstance(details, dict) else None
    return report if isinstance(report, dict) else None


def has_shadow(state: RoverState) -> bool:
    """True when the backend runs a shadow simulation (its report is in the state)."""
    return shadow_report(state) is not None


def shadow_pose(state: RoverState) -> tuple[float, float, float, float, float, float] | None:
    """The shadow simulation's base_link pose (x, y, z [m], roll, pitch, yaw [rad]), or None.

    A shadowed backend reports it as state.backend["details"]["shadow"]["pose"]: six numbers,
    or None (no telemetry yet); non-finite values arrive as None and count as no pose.
    """
    report = shadow_report(state)
    pose = None if report is None else report.get("pose")
    if not isinstance(pose, (list, tuple)) or len(pose) != 6:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pose):
        return None
    return tuple(float(v) for v in pose)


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
