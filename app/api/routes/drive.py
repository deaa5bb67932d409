"""Driving over REST: one-shot commands, drive mode, speed limits, reset, arm.

Everything here needs the token (when one is set). A command takes a free lease for its
duration (at least the lease timeout); the others need the lease free or held by the caller.
The token's 401 and 403, and the 400 for a bad X-Client-Id, are documented by app.api.openapi.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Body

from app.api.deps import Control, Driver, SettingsDep, port_errors
from app.api.models import (
    AcceptedOut,
    CommandAcceptedOut,
    DriveCommandIn,
    ErrorOut,
    ModeIn,
    ModeOut,
    ResetIn,
    SpeedLimitsIn,
    SpeedLimitsOut,
    TwistOut,
)
from app.api.routes.health import drive_modes

router = APIRouter(prefix="/api", tags=["drive"])

REFUSALS = {
    409: {
        "model": ErrorOut,
        "description": "Another client holds the lease, the e-stop is latched, or the backend refuses to arm",
    },
}


@router.post("/command", response_model=CommandAcceptedOut, responses=REFUSALS, summary="Drive for a while")
async def command(body: DriveCommandIn, control: Control, driver: Driver, settings: SettingsDep) -> CommandAcceptedOut:
    duration = body.duration if body.duration is not None else settings.control.watchdog_s
    with port_errors():
        control.drive((body.vx, body.vy, body.wz), driver, duration)
    vx, vy, wz = control.requested_twist()
    return CommandAcceptedOut(
        accepted=True, command=TwistOut(vx=vx, vy=vy, wz=wz), duration=duration, lease_holder=control.lease_holder()
    )


@router.get("/mode", response_model=ModeOut, summary="Drive mode, projection policy and the modes on offer")
async def get_mode(control: Control) -> ModeOut:
    return ModeOut(mode=control.mode, policy=control.policy, modes=drive_modes())


@router.put("/mode", response_model=ModeOut, responses=REFUSALS, summary="Switch drive mode (and policy)")
async def put_mode(body: ModeIn, control: Control, driver: Driver) -> ModeOut:
    with port_errors():
        control.set_mode(body.mode, source=driver)
        if body.policy is not None:
            control.set_policy(body.policy, source=driver)
    return ModeOut(mode=control.mode, policy=control.policy, modes=drive_modes())


@router.put("/limits", response_model=SpeedLimitsOut, responses=REFUSALS, summary="Operator speed limits")
async def put_limits(body: SpeedLimitsIn, control: Control, driver: Driver) -> SpeedLimitsOut:
    with port_errors():
        control.set_speed_limits(body.max_linear, body.max_angular, source=driver)
    max_linear, max_angular = control.speed_limits()
    return SpeedLimitsOut(max_linear=max_linear, max_angular=max_angular)


@router.post(
    "/reset", status_code=202, response_model=AcceptedOut, responses=REFUSALS,
    summary="Put the rover back, stopped; clears the odometry and the traces",
)
async def reset(control: Control, driver: Driver, body: ResetIn | None = Body(None)) -> AcceptedOut:
    with port_errors():
        control.reset(None if body is None else (body.x, body.y, body.yaw), source=driver)
    return AcceptedOut(accepted=True)


@router.post(
    "/arm", status_code=202, response_model=AcceptedOut, responses=REFUSALS,
    summary="Allow motion on backends that need arming",
)
async def arm(control: Control, driver: Driver) -> AcceptedOut:
    """409 with the backend's reason when it cannot arm now (link down, its e-stop latched)."""
    with port_errors():
        await asyncio.to_thread(control.arm, driver)  # waits for the control loop: off the event loop
    return AcceptedOut(accepted=True)
