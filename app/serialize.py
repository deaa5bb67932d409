"""RoverState -> JSON-ready dict, shared by GET /api/state and the WebSocket state stream.

The shape is documented by app.api.models.RoverStateOut; tests check that every streamed frame
validates against it. Units: m, rad, s, m/s, rad/s.
"""

from __future__ import annotations

import json
import threading

from backend.jsonable import plain
from backend.state import RoverState


def _twist(values: tuple[float, float, float]) -> dict:
    return {"vx": values[0], "vy": values[1], "wz": values[2]}


def _point(values: tuple[float, float] | None) -> dict | None:
    return None if values is None else {"x": values[0], "y": values[1]}


def _pose2(values: tuple[float, float, float] | None) -> dict | None:
    return None if values is None else {"x": values[0], "y": values[1], "yaw": values[2]}


def _pose3(values: tuple[float, ...] | None) -> dict | None:
    if values is None:
        return None
    x, y, z, roll, pitch, yaw = values
    return {"x": x, "y": y, "z": z, "roll": roll, "pitch": pitch, "yaw": yaw}


def state_to_dict(state: RoverState) -> dict:
    """The JSON form of one RoverState (RoverStateOut)."""
    return {
        "time": state.time,
        "mode": state.mode,
        "policy": state.policy,
        "phase": state.phase.value,
        "estop": state.estop,
        "estop_generation": state.estop_generation,
        "lease_holder": state.lease_holder,
        "command": _twist(state.command),
        "twist": _twist(state.twist),
        "admissible": state.admissible,
        "icr_commanded": _point(state.icr_commanded),
        "icr": _point(state.icr),
        "truth_pose": _pose3(state.truth_pose),
        "odometry_pose": _pose2(state.odometry_pose),
        "rover_odometry_pose": _pose2(state.rover_odometry_pose),
        "wheels": [
            {
                "name": w.name,
                "steer": w.steer,
                "steer_goal": w.steer_goal,
                "speed": w.speed,
                "speed_goal": w.speed_goal,
                "angle": w.angle,
                "steer_min": w.steer_min,
                "steer_max": w.steer_max,
            }
            for w in state.wheels
        ],
        "backend": plain(state.backend),
        "distance_travelled": state.distance_travelled,
        "odometry_error": state.odometry_error,
        "trace_epoch": state.trace_epoch,
        "message": state.message,
        "predicted_pose": _pose2(state.predicted_pose),
        "link_delay": state.link_delay,
    }


class StateFrames:
    """Serialises each snapshot once, however many clients it goes to.

    frame(state) returns the WebSocket text {"type": "state", ...}; the same RoverState object
    (the control loop hands out one per tick) gives back the cached text.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: RoverState | None = None
        self._text = ""

    def frame(self, state: RoverState) -> str:
        with self._lock:
            if state is not self._state:
                body = {"type": "state"}
                body.update(state_to_dict(state))
                self._text = json.dumps(body, allow_nan=False, separators=(",", ":"))
                self._state = state
            return self._text
