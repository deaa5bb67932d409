"""What-if geometry: the admissible ICR regions of an edited rover (kinematics only, nothing
moves), and restarting the simulated rover with such a geometry."""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, status

from app.api.deps import Control
from app.api.routes.kinematics import regions_out
from app.api.whatif_models import WhatIfRegionsIn, WhatIfRegionsOut
from app.whatif import whatif_geometry
from kinematics import min_turn_radii, regions

router = APIRouter(prefix="/api", tags=["kinematics"])


def radii_out(radii: dict[str, float]) -> dict[str, float | None]:
    """min_turn_radii with math.inf (no finite ICR) as None, which JSON can carry."""
    return {mode: (radius if math.isfinite(radius) else None) for mode, radius in radii.items()}


@router.post(
    "/regions",
    response_model=WhatIfRegionsOut,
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
