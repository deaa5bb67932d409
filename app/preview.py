"""The motion preview from the control loop's point of view: kinematics.preview fed with what the
loop has now (measured steering, the motion it is driving, its mode, policy, speed limits, ramps,
rate and the link's delay), so the preview is what the loop would make of the request.

Used by GET /api/preview and by the scene's ghost rover. Nothing here touches the loop's
inputs or the backend: a preview never moves anything. Units: SI, radians; poses in the body
frame at the snapshot's time.
"""

from __future__ import annotations

import numpy as np

from app.settings import Settings
from backend.state import Phase, RoverState
from control.inputs import finite_twist, limit_scale
from kinematics import RoverGeometry
from kinematics.preview import Preview, preview


def preview_from_state(
    state: RoverState,
    twist,
    geometry: RoverGeometry,
    settings: Settings,
    speed_limits: tuple[float, float],
    *,
    mode: str | None = None,
    horizon: float | None = None,
) -> Preview:
    """What request `twist` [vx m/s, vy m/s, wz rad/s], scaled to `speed_limits` (max_linear
    [m/s], max_yaw [rad/s]) as the loop scales a drive request, would do from `state`, in `mode`
    (default the state's) over `horizon` [s] (default settings.control.preview_horizon_s).
    ValueError naming the problem for an out-of-range twist, mode or horizon."""
    request = finite_twist(twist)
    request = request * limit_scale(request, *speed_limits)
    steer = np.array([wheel.steer for wheel in state.wheels])
    driving = np.array(state.command) if state.phase is Phase.DRIVE else None
    delay = state.link_delay or 0.0
    return preview(
        state.mode if mode is None else mode,
        request,
        geometry,
        steer,
        driving=driving,
        driving_mode=state.mode,
        policy=state.policy,
        config=settings.control.controller_config(),
        horizon=settings.control.preview_horizon_s if horizon is None else horizon,
        period=1.0 / settings.control.control_rate_hz,
        feedback_delay=2.0 * delay,
    )
