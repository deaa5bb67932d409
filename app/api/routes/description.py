"""The rover's robot description (URDF) as a file at a URL, for viewers that load a model by URL
(Foxglove's URDF layer with source "URL"); the same text Foxglove receives on /robot_description
and the viser scene and PyBullet load (description.robot). A plain GET: the main port's guard and
its Host rules apply, as to every other read."""

from __future__ import annotations

import functools

from fastapi import APIRouter, Response

from app.api.deps import Control
from description.robot import generate_urdf
from kinematics import RoverGeometry

router = APIRouter(prefix="/api", tags=["description"])


@functools.lru_cache(maxsize=4)
def _urdf(geometry: RoverGeometry) -> str:
    return generate_urdf(geometry)


@router.get(
    "/robot_description",
    response_class=Response,
    summary="The rover's URDF (links, joints; base_link is /tf's rover frame)",
    responses={200: {"content": {"application/xml": {}}, "description": "The URDF text"}},
)
def robot_description(control: Control) -> Response:
    return Response(_urdf(control.geometry), media_type="application/xml")
