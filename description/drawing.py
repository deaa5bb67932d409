"""The ICR picture's pure geometry, drawn the same by every viewer (the viser scene in
app.scene, the Foxglove SceneUpdate in recording.scene): the drawable pieces of a mode's
admissible ICR set, the axle lines, the wheel velocity arrows, polygon fills and heading fans.

Frame: the rover ground plane, the body frame moved down by the base height (x forward, y left,
z up; on a slope it lies on the slope); the mode's set, the ICRs, the axle lines and the arrows
are points of that plane. Units: metres, radians, seconds. Meshes are vertices (V, 3) float and
faces (F, 3) uint32. No viewer is imported here: numpy and shapely only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely

from kinematics import RoverGeometry, regions

from .style import (
    HEADING_COLOUR,
    HEADING_FAN_RADII,
    HEADING_LINE_WIDTH,
    LIFT_LINES,
    LIFT_REGIONS,
    REGION_COLOURS,
    WHEEL_ARROW_MIN_LENGTH,
    WHEEL_ARROW_SECONDS,
)

#: Half-extent of the region drawing around the rover [m] (kinematics.regions `extent`).
REGION_EXTENT = 5.0
#: ICRs farther than this from the rover are not drawn (nearly straight motion) [m].
ICR_DRAW_LIMIT = 60.0
#: Length of an axle line when there is no finite ICR to meet [m].
AXLE_STUB_LENGTH = 0.35


def finite_icr(icr) -> tuple[float, float] | None:
    """A drawable ICR (x, y) [m], or None for a translation, a NaN or one beyond ICR_DRAW_LIMIT."""
    if icr is None:
        return None
    try:
        x, y = (float(v) for v in icr)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(x) and math.isfinite(y)) or math.hypot(x, y) > ICR_DRAW_LIMIT:
        return None
    return (x, y)


def triangulate_polygon(exterior: np.ndarray, holes: list[np.ndarray] | tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """Triangles covering a polygon with holes: vertices (V, 3) at z = 0 [m], faces (F, 3).

    Uses shapely's constrained Delaunay triangulation so holes and concave edges are kept.
    An empty or degenerate polygon gives zero faces.
    """
    polygon = shapely.Polygon(np.asarray(exterior, dtype=float), [np.asarray(h, dtype=float) for h in holes])
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon)
    if polygon.is_empty or polygon.area == 0.0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32)
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(polygon))
    triangles = triangles[shapely.get_type_id(triangles) == shapely.GeometryType.POLYGON]
    if triangles.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32)
    rings = shapely.get_coordinates(shapely.get_exterior_ring(triangles)).reshape(-1, 4, 2)[:, :3]
    vertices = np.zeros((rings.shape[0] * 3, 3))
    vertices[:, :2] = rings.reshape(-1, 2)
    faces = np.arange(vertices.shape[0], dtype=np.uint32).reshape(-1, 3)
    return vertices, faces


def annular_sector(lo: float, hi: float, r_in: float, r_out: float, steps: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the ring sector between headings lo..hi [rad] and radii r_in..r_out [m]."""
    angles = np.linspace(lo, hi, steps + 1)
    inner = np.stack([r_in * np.cos(angles), r_in * np.sin(angles), np.zeros_like(angles)], axis=1)
    outer = np.stack([r_out * np.cos(angles), r_out * np.sin(angles), np.zeros_like(angles)], axis=1)
    vertices = np.concatenate([inner, outer])
    i = np.arange(steps)
    n = steps + 1
    faces = np.concatenate([np.stack([i, i + 1, n + i], axis=1), np.stack([i + 1, n + i + 1, n + i], axis=1)])
    return vertices, faces.astype(np.uint32)


def axle_segments(
    wheel_positions: np.ndarray, steer: np.ndarray, icr: np.ndarray | None, stub: float = AXLE_STUB_LENGTH
) -> np.ndarray:
    """Each wheel's axle line as a segment (4, 2, 2) [m] in the body frame.

    The axle of wheel i runs through its centre p_i along (-sin d_i, cos d_i). With a finite ICR
    the segment ends at the point of the axle nearest to the ICR (the ICR itself once the wheel
    is steered there); without one it is a short stub on both sides of the wheel.
    """
    axle = np.stack([-np.sin(steer), np.cos(steer)], axis=1)
    if icr is None:
        return np.stack([wheel_positions - stub * axle, wheel_positions + stub * axle], axis=1)
    reach = np.sum((np.asarray(icr, dtype=float)[None, :] - wheel_positions) * axle, axis=1)
    return np.stack([wheel_positions, wheel_positions + reach[:, None] * axle], axis=1)


def wheel_arrows(wheel_positions: np.ndarray, steer, speed, wheel_radius: float) -> np.ndarray | None:
    """Each wheel's contact velocity as an arrow (4, 2, 2) [m] (tail at the wheel centre, tip
    WHEEL_ARROW_SECONDS of travel ahead along its steering direction), or None when every
    arrow would be shorter than WHEEL_ARROW_MIN_LENGTH (a standing rover shows no arrows).

    steer (4,) [rad], speed (4,) [rad/s] (negative rolls backwards), wheel_radius [m]."""
    length = np.asarray(speed, dtype=float) * (wheel_radius * WHEEL_ARROW_SECONDS)
    if not np.all(np.isfinite(length)) or float(np.max(np.abs(length))) < WHEEL_ARROW_MIN_LENGTH:
        return None
    angle = np.asarray(steer, dtype=float)
    tips = wheel_positions + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.stack([wheel_positions, tips], axis=1)


def lift(points_2d: np.ndarray, z: float) -> np.ndarray:
    """(..., 2) plane points to (..., 3) at height z [m], float32 for viser."""
    out = np.empty(points_2d.shape[:-1] + (3,), dtype=np.float32)
    out[..., :2] = points_2d
    out[..., 2] = z
    return out


# -- the drawable pieces of a mode's admissible set ------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RegionMesh:
    """A filled part of the set, lifted to LIFT_REGIONS: vertices (V, 3) [m], faces (F, 3)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    colour: tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class RegionLines:
    """Line-shaped parts of the set, lifted to LIFT_LINES: segments (N, 2, 3) [m]."""

    name: str
    segments: np.ndarray
    colour: tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class RegionPoint:
    """A single admissible ICR: position (2,) [m] in the ground plane."""

    name: str
    position: np.ndarray


RegionPart = RegionMesh | RegionLines | RegionPoint


def region_parts(mode: str, geometry: RoverGeometry, extent: float = REGION_EXTENT) -> list[RegionPart]:
    """The drawable pieces of a mode's admissible ICR set within `extent` [m] of the rover:
    polygons as meshes coloured by kind, line-shaped sets, single points, and the translation
    headings as fans (both directions of travel) or, narrower than HEADING_LINE_WIDTH, lines.
    Piece names are unique within the mode. Raises ValueError for an unknown mode."""
    sets = regions(mode, geometry, extent)
    parts: list[RegionPart] = []
    for i, polygon in enumerate(sets.polygons):
        vertices, faces = triangulate_polygon(polygon.exterior, list(polygon.holes))
        if faces.shape[0]:
            vertices[:, 2] = LIFT_REGIONS
            colour = REGION_COLOURS.get(polygon.kind, REGION_COLOURS["outer"])
            parts.append(RegionMesh(f"{polygon.kind}_{i}", vertices, faces, colour))
    if len(sets.segments):
        segments = lift(np.asarray(sets.segments, dtype=float).reshape(-1, 2, 2), LIFT_LINES)
        parts.append(RegionLines("segments", segments, REGION_COLOURS["outer"]))
    for i, point in enumerate(sets.points):
        parts.append(RegionPoint(f"point_{i}", np.asarray(point, dtype=float)))
    sectors_v, sectors_f, lines = [], [], []
    offset = 0
    for lo, hi in sets.headings:
        for flip in (0.0, math.pi):  # headings are mod pi: both directions of travel
            a, b = lo + flip, hi + flip
            if b - a < HEADING_LINE_WIDTH:
                mid = 0.5 * (a + b)
                direction = np.array([math.cos(mid), math.sin(mid)])
                lines.append([HEADING_FAN_RADII[0] * direction, HEADING_FAN_RADII[1] * direction])
                continue
            vertices, faces = annular_sector(a, b, *HEADING_FAN_RADII)
            sectors_v.append(vertices)
            sectors_f.append(faces + offset)
            offset += vertices.shape[0]
    if sectors_v:
        vertices = np.concatenate(sectors_v)
        vertices[:, 2] = LIFT_REGIONS
        parts.append(RegionMesh("headings", vertices, np.concatenate(sectors_f), HEADING_COLOUR))
    if lines:
        parts.append(RegionLines("heading_lines", lift(np.asarray(lines), LIFT_LINES), HEADING_COLOUR))
    return parts
