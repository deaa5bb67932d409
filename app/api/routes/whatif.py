"""What-if geometry: the admissible ICR regions of an edited rover (kinematics only, nothing
moves), and restarting the simulated rover with such a geometry (app.sim_geometry)."""

from __future__ import annotations

import asyncio
import math

from fastapi import APIRouter, HTTPException, status

from app.api.busy import BUSY
from app.api.deps import Control, Driver, RuntimeDep, port_errors
from app.api.models import ErrorOut
from app.api.routes.kinematics import regions_out
from app.api.whatif_models import GeometryAppliedOut, GeometryIn, WhatIfRegionsIn, WhatIfRegionsOut
from app.sim_geometry import GeometryRefused
from app.whatif import geometry_settings, whatif_geometry
from kinematics import min_turn_radii, regions

router = APIRouter(prefix="/api", tags=["kinematics"])


def radii_out(radii: dict[str, float]) -> dict[str, float | None]:
    """min_turn_radii with math.inf (no finite ICR) as None, which JSON can carry."""
    return {mode: (radius if math.isfinite(radius) else None) for mode, radius in radii.items()}


@router.post(
    "/regions",
    response_model=WhatIfRegionsOut,
    responses=BUSY,
    summary="Admissible ICR set of an edited rover (what-if; no motion)",
    description="The answer of GET /api/regions for the rover with these steering ranges, half-wheelbase and "
    "half-track (the Archimede's wheels and servos otherwise), and every mode's minimum turning radius. "
    "Changes nothing: the rover, its mode and the scene stay as they are.",
)
def post_regions(body: WhatIfRegionsIn, control: Control) -> WhatIfRegionsOut:
    # A plain def: shapely work runs in the thread pool, off the event loop.
    try:
        geometry = whatif_geometry(control.geometry, body.steer_limits_deg, body.lx, body.ly)
        shapes = regions(body.mode if body.mode is not None else control.mode, geometry, body.extent)
        radii = min_turn_radii(geometry)
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    return WhatIfRegionsOut(**regions_out(shapes).model_dump(), min_turn_radius_m=radii_out(radii))


@router.post(
    "/geometry",
    response_model=GeometryAppliedOut,
    responses={
        409: {
            "model": ErrorOut,
            "description": "Not the simulation (the real rover's geometry is never changed), a replay or a "
            "recording is running, the rover is moving, or another client holds the lease",
        }
    },
    summary="Restart the simulated rover with an edited geometry",
    description="The simulated rover is rebuilt from this geometry (its URDF generated from it, for the "
    "simulation and the 3-D scene) and starts stopped at its start pose; mode, limits, the lease and a "
    "latched e-stop carry over, the traces are cleared. Needs the token and the lease free or yours, and "
    "the rover stopped. The real rover refuses it (409).",
)
async def post_geometry(body: GeometryIn, runtime: RuntimeDep, control: Control, driver: Driver) -> GeometryAppliedOut:
    try:
        geometry = whatif_geometry(control.geometry, body.steer_limits_deg, body.lx, body.ly)
    except ValueError as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    try:
        with port_errors():
            # Blocks while PyBullet loads the new world: off the event loop.
            await asyncio.to_thread(runtime.apply_geometry, geometry, driver)
    except GeometryRefused as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    limits_deg, lx, ly = geometry_settings(geometry)
    return GeometryAppliedOut(
        steer_limits_deg=limits_deg, lx=lx, ly=ly, min_turn_radius_m=radii_out(min_turn_radii(geometry))
    )
