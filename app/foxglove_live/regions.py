"""The drive mode's admissible ICR set and the ICRs as a Foxglove SceneUpdate (/archimede/regions),
for Foxglove's 3D panel: the same pieces the viser scene draws (description.drawing.region_parts),
on the rover's ground plane.

A recording does not hold this channel, so it takes the SDK's own typed schema (foxglove.SceneUpdate,
protobuf on the wire): there is no second description of it to keep in step.

Frames: the entities are in base_link, frame-locked, moved down to the ground plane by the height
of base_link above flat ground (description.robot.pivot_height); points [m] in the body frame,
x forward, y left. Two entities with fixed ids, so every update replaces the previous one: "regions"
(the mode's set; metadata names the mode) and "icr" (the commanded and projected ICR, absent at
infinity or beyond ICR_DRAW_LIMIT).
"""

from __future__ import annotations

import math

from foxglove.messages import (
    Color,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from description.drawing import ICR_DRAW_LIMIT, RegionLines, RegionMesh, RegionPoint, region_parts
from description.style import (
    ICR_COMMANDED_COLOUR,
    ICR_MARKER_RADIUS,
    ICR_PROJECTED_COLOUR,
    LIFT_MARKERS,
    REGION_COLOURS,
    REGION_LINE_THICKNESS,
    REGION_OPACITY,
    REGION_POINT_RADIUS,
)
from backend.state import RoverState
from description.robot import pivot_height
from kinematics import RoverGeometry
from recording.schemas import BODY_FRAME

REGIONS_TOPIC = "/archimede/regions"


def _colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> Color:
    return Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=alpha)


def _sphere(x: float, y: float, z: float, radius: float, colour: Color) -> SpherePrimitive:
    diameter = 2.0 * radius
    return SpherePrimitive(
        pose=Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(w=1.0)),
        size=Vector3(x=diameter, y=diameter, z=diameter),
        color=colour,
    )


class RegionScene:
    """Builds the SceneUpdates of one rover; a mode's primitives are built once and kept."""

    def __init__(self, geometry: RoverGeometry) -> None:
        self._geometry = geometry
        self._ground_z = -pivot_height(geometry.wheel_radius)  # the ground plane in base_link [m]
        self._ground = Pose(position=Vector3(z=self._ground_z), orientation=Quaternion(w=1.0))
        self._cache: dict[str, tuple[list, list, list]] = {}

    def _primitives(self, mode: str) -> tuple[list, list, list]:
        if mode in self._cache:
            return self._cache[mode]
        triangles, lines, spheres = [], [], []
        for part in region_parts(mode, self._geometry):
            if isinstance(part, RegionMesh):
                points = [Point3(x=float(v[0]), y=float(v[1]), z=float(v[2])) for v in part.vertices[part.faces.reshape(-1)]]
                triangles.append(TriangleListPrimitive(pose=self._ground, points=points, color=_colour(part.colour, REGION_OPACITY)))
            elif isinstance(part, RegionLines):
                points = [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in part.segments.reshape(-1, 3)]
                lines.append(
                    LinePrimitive(
                        type=LinePrimitiveLineType.LineList,
                        pose=self._ground,
                        thickness=REGION_LINE_THICKNESS,
                        points=points,
                        color=_colour(part.colour),
                    )
                )
            elif isinstance(part, RegionPoint):
                x, y = (float(v) for v in part.position)
                spheres.append(
                    _sphere(x, y, self._ground_z + LIFT_MARKERS, REGION_POINT_RADIUS, _colour(REGION_COLOURS["outer"]))
                )
        self._cache[mode] = (triangles, lines, spheres)
        return self._cache[mode]

    def regions(self, mode: str, stamp_ns: int) -> SceneUpdate:
        """The admissible ICR set of `mode` (ValueError for an unknown mode)."""
        triangles, lines, spheres = self._primitives(mode)
        entity = SceneEntity(
            timestamp=Timestamp(*divmod(stamp_ns, 1_000_000_000)),
            frame_id=BODY_FRAME,
            id="regions",
            frame_locked=True,
            metadata=[KeyValuePair(key="mode", value=mode)],
            triangles=triangles,
            lines=lines,
            spheres=spheres,
        )
        return SceneUpdate(entities=[entity])

    def icrs(self, state: RoverState, stamp_ns: int) -> SceneUpdate:
        """The commanded and projected ICR of `state`."""
        z = self._ground_z + LIFT_MARKERS
        spheres = [
            _sphere(icr[0], icr[1], z, ICR_MARKER_RADIUS, _colour(colour))
            for icr, colour in ((state.icr_commanded, ICR_COMMANDED_COLOUR), (state.icr, ICR_PROJECTED_COLOUR))
            if icr is not None and math.isfinite(icr[0]) and math.isfinite(icr[1]) and math.hypot(*icr) <= ICR_DRAW_LIMIT
        ]
        entity = SceneEntity(
            timestamp=Timestamp(*divmod(stamp_ns, 1_000_000_000)),
            frame_id=BODY_FRAME,
            id="icr",
            frame_locked=True,
            spheres=spheres,
        )
        return SceneUpdate(entities=[entity])
