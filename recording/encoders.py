"""One RoverState as the messages of every channel: the project channels' JSON and the standard
channels' CDR (see recording.schemas). Runs in the recorder's writer thread.

Non-finite numbers become JSON null (backend.jsonable); the odometry residuals and the twist
estimate are the least-squares forward kinematics of the measured wheels (kinematics.forward).
Units: SI, radians; wheel order FL, FR, RL, RR; REP-103 frames.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from backend.jsonable import finite, plain
from backend.state import RoverState
from kinematics import RoverGeometry, forward
from kinematics.rotations import quat_from_rpy, to_xyzw

from .cdr import (
    encode_joint_state,
    encode_odometry,
    encode_pose_stamped,
    encode_tf,
    encode_twist_stamped,
)
from .schemas import BODY_FRAME, ODOMETRY_FRAME, STEER_JOINTS, WHEEL_JOINTS, WORLD_FRAME


def _twist_json(values) -> dict:
    return {"vx": finite(values[0]), "vy": finite(values[1]), "wz": finite(values[2])}


def _point_json(values) -> dict | None:
    return None if values is None else {"x": finite(values[0]), "y": finite(values[1])}


def _pose2_json(values) -> dict | None:
    return None if values is None else {"x": finite(values[0]), "y": finite(values[1]), "yaw": finite(values[2])}


def _pose3_json(values) -> dict | None:
    if values is None:
        return None
    keys = ("x", "y", "z", "roll", "pitch", "yaw")
    return {k: finite(v) for k, v in zip(keys, values, strict=False)}


def _dumps(value: Any) -> bytes:
    return json.dumps(value, allow_nan=False, separators=(",", ":")).encode()


def _pose7(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> tuple:
    """Position and quaternion (x, y, z, qx, qy, qz, qw) of a ZYX roll/pitch/yaw pose."""
    return (x, y, z, *to_xyzw(quat_from_rpy(roll, pitch, yaw)))


class StateEncoders:
    """Turns one RoverState into the messages of every channel (runs in the writer thread)."""

    def __init__(self, geometry: RoverGeometry) -> None:
        self._geometry = geometry
        self._joint_names = STEER_JOINTS + WHEEL_JOINTS

    def messages(self, state: RoverState, stamp_ns: int) -> Iterator[tuple[str, bytes]]:
        """(topic, payload) pairs for one state; project channels first."""
        wheels = state.wheels
        steer = np.array([w.steer for w in wheels], dtype=float)
        rate = np.array([w.speed for w in wheels], dtype=float)
        if steer.shape == (4,) and np.all(np.isfinite(steer)) and np.all(np.isfinite(rate)):
            twist_estimate, residual = forward(steer, rate, self._geometry)
            twist_estimate, residual = twist_estimate[0], residual[0]
        else:
            twist_estimate, residual = np.full(3, np.nan), np.full(4, np.nan)
        shadow_report = state.backend_facts.shadow
        shadow = None if shadow_report is None or shadow_report.pose is None else shadow_report.pose.as_tuple()

        icr_distance = None
        if state.icr is not None and state.icr_commanded is not None:
            icr_distance = finite(math.hypot(state.icr[0] - state.icr_commanded[0], state.icr[1] - state.icr_commanded[1]))
        yield "/archimede/drive", _dumps(
            {
                "time": state.time,
                "mode": state.mode,
                "policy": state.policy,
                "phase": state.phase.value,
                "estop": bool(state.estop),
                "lease_holder": state.lease_holder,
                "admissible": bool(state.admissible),
                "message": state.message,
                "trace_epoch": int(state.trace_epoch),
                "command": _twist_json(state.command),
                "twist": _twist_json(state.twist),
                "link_delay": finite(state.link_delay),
            }
        )
        yield "/archimede/icr", _dumps(
            {
                "commanded": _point_json(state.icr_commanded),
                "projected": _point_json(state.icr),
                "projection_distance": icr_distance,
            }
        )
        yield "/archimede/wheels", _dumps(
            {
                "wheels": [
                    {
                        "name": w.name,
                        "steer": finite(w.steer),
                        "steer_goal": finite(w.steer_goal),
                        "steer_error": finite(w.steer - w.steer_goal),
                        "speed": finite(w.speed),
                        "speed_goal": finite(w.speed_goal),
                        "speed_error": finite(w.speed - w.speed_goal),
                        "angle": finite(w.angle),
                        "steer_min": finite(w.steer_min),
                        "steer_max": finite(w.steer_max),
                    }
                    for w in wheels
                ]
            }
        )
        residual_max = float(np.max(residual)) if np.all(np.isfinite(residual)) else None
        yield "/archimede/odometry_residuals", _dumps(
            {
                "residual": [finite(float(v)) for v in residual],
                "residual_max": residual_max,
                "twist_estimate": _twist_json(twist_estimate),
                "odometry_error": finite(state.odometry_error),
            }
        )
        yield "/archimede/poses", _dumps(
            {
                "odometry": _pose2_json(state.odometry_pose),
                "rover_odometry": _pose2_json(state.rover_odometry_pose),
                "truth": _pose3_json(state.truth_pose),
                "shadow": _pose3_json(shadow),
                "predicted": _pose2_json(state.predicted_pose),
                "distance_travelled": finite(state.distance_travelled),
            }
        )
        yield "/archimede/link", _dumps(plain(state.backend))

        # Standard channels, for Foxglove.
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        ox, oy, oyaw = (float(v) for v in state.odometry_pose)
        odometry7 = _pose7(ox, oy, 0.0, 0.0, 0.0, oyaw)
        truth7 = None if state.truth_pose is None else _pose7(*(float(v) for v in state.truth_pose))
        body7 = truth7 if truth7 is not None else odometry7
        yield "/tf", encode_tf(sec, nsec, WORLD_FRAME, [(BODY_FRAME, body7), (ODOMETRY_FRAME, odometry7)])
        if truth7 is not None:
            yield "/archimede/pose/truth", encode_pose_stamped(sec, nsec, WORLD_FRAME, truth7)
        if state.rover_odometry_pose is not None:
            rx, ry, ryaw = (float(v) for v in state.rover_odometry_pose)
            yield "/archimede/pose/rover_odometry", encode_pose_stamped(
                sec, nsec, WORLD_FRAME, _pose7(rx, ry, 0.0, 0.0, 0.0, ryaw)
            )
        if shadow is not None:
            yield "/archimede/pose/shadow", encode_pose_stamped(sec, nsec, WORLD_FRAME, _pose7(*shadow))
        vx, vy, wz = (float(v) for v in twist_estimate)
        yield "/archimede/odom", encode_odometry(
            sec, nsec, WORLD_FRAME, BODY_FRAME, odometry7, (vx, vy, 0.0, 0.0, 0.0, wz)
        )
        c, a = state.command, state.twist
        yield "/archimede/cmd_vel", encode_twist_stamped(sec, nsec, BODY_FRAME, float(c[0]), float(c[1]), float(c[2]))
        yield "/archimede/twist", encode_twist_stamped(sec, nsec, BODY_FRAME, float(a[0]), float(a[1]), float(a[2]))
        if len(wheels) == 4:
            nan4 = (math.nan,) * 4
            yield "/archimede/joint_states", encode_joint_state(
                sec, nsec, BODY_FRAME, self._joint_names,
                tuple(w.steer for w in wheels) + tuple(w.angle for w in wheels),
                nan4 + tuple(w.speed for w in wheels),
            )
            yield "/archimede/joint_goals", encode_joint_state(
                sec, nsec, BODY_FRAME, self._joint_names,
                tuple(w.steer_goal for w in wheels) + nan4,
                nan4 + tuple(w.speed_goal for w in wheels),
            )
