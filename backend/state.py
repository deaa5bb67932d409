"""The control loop's published state: one RoverState per tick, its Phase and its WheelStates.

Plain frozen types, shared by the control loop that makes them (control), the API, scene and
GUI that show them, and the recorder and the analysis that write and read them back (recording,
experiments). Conventions: REP-103, wheel order FL, FR, RL, RR, SI units, radians.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
from typing import Any

from backend.report import StatusFacts, status_facts
from kinematics.phases import PHASES

# The drive cycle's phase names have their one home in kinematics.phases (the controller that
# runs the cycle); unpacking them here fails at import if a phase is added there and not here.
_IDLE, _DRIVE, _STOPPING, _RESTEER, _CONFIRM = PHASES


class Phase(str, enum.Enum):
    """Where the control loop is in the stop -> re-steer -> confirm -> drive cycle: the
    controller's phases (kinematics.phases.PHASES, which describes them) and the loop's own two."""

    IDLE = _IDLE  # no drive input; wheels stopped, steering held
    DRIVE = _DRIVE  # wheels follow the solved command
    STOPPING = _STOPPING  # decelerating before a re-steer
    RESTEER = _RESTEER  # wheels stopped, steering moving to the new goals
    CONFIRM = _CONFIRM  # steering reached its goals; confirming before driving
    ESTOP = "estop"  # latched emergency stop
    FAULT = "fault"  # backend or link lost; stopped until it is healthy again


@dataclasses.dataclass(frozen=True)
class WheelState:
    """One wheel: measured vs goal. steer [rad], speed [rad/s], angle cumulative [rad]."""

    name: str
    steer: float
    steer_goal: float
    speed: float
    speed_goal: float
    angle: float
    steer_min: float
    steer_max: float


@dataclasses.dataclass(frozen=True)
class RoverState:
    """One control-loop snapshot. ICRs are None when the motion is a pure translation or zero.

    command: the operator's requested twist [vx m/s, vy m/s, wz rad/s] (after speed limits).
    twist: the achieved twist after projection, desaturation and the transition phase.
    truth_pose: (x, y, z, roll, pitch, yaw) world frame or None; odometry_pose: (x, y, yaw).
    backend: the backend's status in its published form (backend.report), as the API shows it
    and the recordings keep it; read its typed facts (terrain, soil, shadow) from backend_facts.
    """

    time: float
    mode: str
    policy: str
    phase: Phase
    estop: bool
    lease_holder: str | None
    command: tuple[float, float, float]
    twist: tuple[float, float, float]
    admissible: bool
    icr_commanded: tuple[float, float] | None
    icr: tuple[float, float] | None
    truth_pose: tuple[float, float, float, float, float, float] | None
    odometry_pose: tuple[float, float, float]
    rover_odometry_pose: tuple[float, float, float] | None
    wheels: tuple[WheelState, ...]
    backend: dict[str, Any]
    distance_travelled: float  # along the truth path (odometry path when no truth) [m]
    odometry_error: float | None  # |odometry - truth| in the plane [m], None without truth
    trace_epoch: int  # increments when the traces are cleared or the rover is reset
    message: str = ""  # what the operator must know: e-stop, fault reason, re-arm needed ("" when fine)
    #: Where the rover will be when a command sent now takes effect (x, y, yaw), odom frame: the
    #: odometry pose of the newest telemetry advanced through the commands still in flight
    #: (control.prediction); the odometry pose itself on a link without delay. None: unknown.
    predicted_pose: tuple[float, float, float] | None = None
    #: E-stops latched so far (ControlLoop.estop_generation): a release must name the one the
    #: operator saw, so that it cannot clear a later press. 0 in recordings that predate it.
    estop_generation: int = 0
    #: (x, y) points [m], odom frame, from the newest telemetry's pose to predicted_pose, for
    #: drawing: not in the API nor the recordings, and not compared (states that differ only in
    #: it are equal).
    predicted_path: tuple[tuple[float, float], ...] = dataclasses.field(default=(), compare=False)
    #: The link's one-way delay [s] the prediction used (BackendHealth.link_delay); None: unknown.
    link_delay: float | None = None

    @functools.cached_property
    def backend_facts(self) -> StatusFacts:
        """The typed facts in `backend` (backend.report.status_facts), parsed once per state."""
        return status_facts(self.backend)
