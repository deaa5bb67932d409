"""Health, static facts and loop diagnostics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request

from app import priority
from app.api.deps import Control, RuntimeDep, SettingsDep
from app.api.models import DiagnosticsOut, DriveModeOut, HealthOut, InfoOut, SpeedLimitsOut
from backend.state import Phase
from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE
from kinematics import DRIVE_MODES, POLICIES

router = APIRouter(prefix="/api", tags=["health"])


def drive_modes() -> list[DriveModeOut]:
    return [
        DriveModeOut(name=m.name, label=m.label, inputs=list(m.inputs), ros_name=m.ros_name, description=m.description)
        for m in DRIVE_MODES.values()
    ]


@router.get("/health", response_model=HealthOut, summary="Is the server driving-ready?")
async def health(control: Control) -> HealthOut:
    state = control.snapshot()
    running = control.running
    healthy = bool(state.backend.get("healthy"))
    ok = running and healthy and state.phase is not Phase.FAULT
    return HealthOut(
        status="ok" if ok else "degraded",
        phase=state.phase.value,
        backend=str(state.backend.get("name")),
        backend_healthy=healthy,
        control_loop_running=running,
        message=state.message,
    )


@router.get("/info", response_model=InfoOut, summary="Geometry, modes, limits and rates")
async def info(control: Control, settings: SettingsDep) -> InfoOut:
    max_linear, max_angular = control.speed_limits()
    return InfoOut(
        geometry=control.geometry.describe(),
        modes=drive_modes(),
        policies=list(POLICIES),
        speed_limits=SpeedLimitsOut(max_linear=max_linear, max_angular=max_angular),
        api_max_linear_speed=API_MAX_LINEAR_SPEED,
        api_max_yaw_rate=API_MAX_YAW_RATE,
        control_rate_hz=settings.control.control_rate_hz,
        state_rate_hz=settings.control.state_rate_hz,
        watchdog_s=settings.control.watchdog_s,
        lease_timeout_s=settings.control.lease_timeout_s,
        token_required=settings.server.token is not None,
        backend=settings.rover.backend,
        viser_path="/viser/",
    )


@router.get("/diagnostics", response_model=DiagnosticsOut, summary="Control-loop timing and client counts")
async def diagnostics(
    request: Request,
    control: Control,
    runtime: RuntimeDep,
    window_s: Annotated[
        float | None, Query(gt=0.0, le=60.0, allow_inf_nan=False, description="Cover only the last window_s [s]")
    ] = None,
) -> DiagnosticsOut:
    collector = getattr(request.app.state, "collector", None)
    return DiagnosticsOut(
        **control.diagnostics(window_s),
        teleop_clients=len(request.app.state.hub),
        viser_clients=runtime.viser_clients(),
        collector=None if collector is None else collector.watch.report(),
        niceness=priority.niceness(),
    )
