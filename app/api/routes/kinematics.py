"""Kinematics only, nothing moves: the admissible ICR regions of a mode, and solving a twist."""

from __future__ import annotations

import functools
import math
from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException, Query, status

from app.api.busy import BUSY
from app.api.deps import Control
from app.api.models import (
    DriveModeName,
    PointOut,
    RegionPolygonOut,
    RegionsOut,
    SolveIn,
    SolveOut,
    TwistOut,
)
from control.config import API_MAX_LINEAR_SPEED
from kinematics import Region, Regions, RoverGeometry, regions, solve

router = APIRouter(prefix="/api", tags=["kinematics"])


@functools.lru_cache(maxsize=64)
def _regions(mode: str, extent: float, geometry: RoverGeometry) -> RegionsOut:
    return regions_out(regions(mode, geometry, extent))


def regions_out(shapes: Regions) -> RegionsOut:
    """The API's form of kinematics.regions' answer (GET and POST /api/regions)."""
    return RegionsOut(
        mode=shapes.mode,
        extent=shapes.extent,
        polygons=[
            RegionPolygonOut(
                kind=p.kind, region=p.region, exterior=p.exterior.tolist(), holes=[h.tolist() for h in p.holes]
            )
            for p in shapes.polygons
        ],
        segments=[s.tolist() for s in shapes.segments],
        points=[p.tolist() for p in shapes.points],
        headings=[[lo, hi] for lo, hi in shapes.headings],
        heading_bands=list(shapes.heading_bands),
    )


@router.get("/regions", response_model=RegionsOut, responses=BUSY, summary="Admissible ICR set of a mode, ready to draw")
def get_regions(
    control: Control,
    mode: Annotated[DriveModeName | None, Query(description="Drive mode name; default the current one")] = None,
    extent: Annotated[float, Query(gt=0.0, le=50.0, allow_inf_nan=False, description="Clip half-size [m]")] = 5.0,
) -> RegionsOut:
    # A plain def: shapely work runs in the thread pool, off the event loop.
    return _regions(mode if mode is not None else control.mode, extent, control.geometry)


def _point(values: np.ndarray) -> PointOut | None:
    return PointOut(x=float(values[0]), y=float(values[1])) if np.all(np.isfinite(values)) else None


@router.post("/solve", response_model=SolveOut, summary="Solve a twist in a mode (no motion)")
def post_solve(body: SolveIn, control: Control) -> SolveOut:
    if math.hypot(body.vx, body.vy) > API_MAX_LINEAR_SPEED:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"|(vx, vy)| = {math.hypot(body.vx, body.vy):.3f} m/s exceeds {API_MAX_LINEAR_SPEED} m/s",
        )
    solution = solve(body.mode, [body.vx, body.vy, body.wz], control.geometry, body.current_steer, body.policy)
    twist = solution.twist[0]
    return SolveOut(
        mode=solution.mode,
        policy=solution.policy,
        twist=TwistOut(vx=float(twist[0]), vy=float(twist[1]), wz=float(twist[2])),
        icr_commanded=_point(solution.icr_commanded[0]),
        icr=_point(solution.icr[0]),
        steer=solution.steer[0].tolist(),
        wheel_speed=solution.wheel_speed[0].tolist(),
        admissible=bool(solution.admissible[0]),
        scale=float(solution.scale[0]),
        region=Region(int(solution.region[0])).name.lower(),
    )
