"""GET /api/preview: where a requested twist would take the rover over the next seconds, with the
re-steer pause, without moving anything (app.preview)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, status

from app.api.busy import BUSY
from app.api.deps import Control, SettingsDep
from app.api.models import DISC_RULE, DriveModeName, PreviewOut, TwistOut
from app.preview import preview_from_state
from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE
from kinematics.preview import MAX_HORIZON

router = APIRouter(prefix="/api", tags=["kinematics"])

@router.get(
    "/preview",
    response_model=PreviewOut,
    responses=BUSY,
    summary="Preview the motion a twist would make (no motion)",
    description=(
        "The motion the control loop would make of the twist from where the rover is now: the request "
        "scaled to the operator's speed limits, projected and desaturated in the mode, after the re-steer "
        f"pause when the wheels must re-steer first; nothing moves. {DISC_RULE}."
    ),
)
def get_preview(
    control: Control,
    settings: SettingsDep,
    vx: Annotated[float, Query(ge=-API_MAX_LINEAR_SPEED, le=API_MAX_LINEAR_SPEED, allow_inf_nan=False,
                               description="Requested vx [m/s], forward +")] = 0.0,
    vy: Annotated[float, Query(ge=-API_MAX_LINEAR_SPEED, le=API_MAX_LINEAR_SPEED, allow_inf_nan=False,
                               description="Requested vy [m/s], left +")] = 0.0,
    wz: Annotated[float, Query(ge=-API_MAX_YAW_RATE, le=API_MAX_YAW_RATE, allow_inf_nan=False,
                               description="Requested wz [rad/s], counter-clockwise +")] = 0.0,
    mode: Annotated[DriveModeName | None, Query(description="Drive mode; default the current one")] = None,
    horizon: Annotated[float | None, Query(gt=0.0, le=MAX_HORIZON, allow_inf_nan=False,
                                           description="How far ahead [s]; default preview_horizon_s")] = None,
) -> PreviewOut:
    # A plain def: the preview ticks the phase controller for a few ms, off the event loop. One
    # per client at a time (app.limits: 429 for a second one).
    state = control.snapshot()
    try:
        result = preview_from_state(
            state, [vx, vy, wz], control.geometry, settings, control.speed_limits(), mode=mode, horizon=horizon
        )
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    twist = result.twist
    return PreviewOut(
        mode=mode if mode is not None else state.mode,
        resteer_s=result.resteer_s,
        reason=result.reason,
        twist=TwistOut(vx=float(twist[0]), vy=float(twist[1]), wz=float(twist[2])),
        poses=result.poses.tolist(),
    )
