"""A mode's admissible ICR set as drawable shapes (polygons, segments, points, headings)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import shapely
from shapely.geometry import box

from .arrays import FloatArray
from .geometry import RoverGeometry, default_geometry
from .modes import DriveMode, Region, get_mode
from .sets import mode_set

_KIND = {
    Region.OUTER_LEFT: "outer",
    Region.OUTER_RIGHT: "outer",
    Region.INNER: "inner",
    Region.LATERAL_FRONT: "lateral",
    Region.LATERAL_REAR: "lateral",
}


@dataclasses.dataclass(frozen=True)
class RegionPolygon:
    """One filled piece: kind "outer" | "inner" | "lateral"; exterior (M, 2) [m]; holes."""

    kind: str
    region: str
    exterior: FloatArray
    holes: tuple[FloatArray, ...] = ()


@dataclasses.dataclass(frozen=True)
class Regions:
    """What to draw for one mode, in the body frame, clipped to the square |x|, |y| <= extent.

    polygons: filled pieces; segments: (2, 2) line pieces of line-shaped sets; points: (2,)
    isolated admissible ICRs; headings: admissible translation headings as (lo, hi) [rad],
    mod pi, with their band names ("crab", "sideways", "straight").
    """

    mode: str
    extent: float
    polygons: tuple[RegionPolygon, ...]
    segments: tuple[FloatArray, ...]
    points: tuple[FloatArray, ...]
    headings: tuple[tuple[float, float], ...]
    heading_bands: tuple[str, ...]


def regions(mode: str | DriveMode, geometry: RoverGeometry | None = None, extent: float = 5.0) -> Regions:
    """The mode's admissible ICR set, clipped to |x|, |y| <= extent [m], ready for drawing."""
    drive_mode = get_mode(mode)
    if not (math.isfinite(extent) and extent > 0):
        raise ValueError(f"extent must be a positive length [m], got {extent}")
    geometry = geometry if geometry is not None else default_geometry()
    sets = mode_set(drive_mode.name, geometry)
    clip = box(-extent, -extent, extent, extent)
    polygons = []
    for region, polygon in sets.polygons:
        clipped = polygon.intersection(clip)
        for piece in getattr(clipped, "geoms", [clipped]):
            if piece.is_empty or piece.geom_type != "Polygon" or piece.area < 1e-12:
                continue
            polygons.append(
                RegionPolygon(
                    kind=_KIND[region],
                    region=region.name.lower(),
                    exterior=np.asarray(piece.exterior.coords)[:-1],
                    holes=tuple(np.asarray(h.coords)[:-1] for h in piece.interiors),
                )
            )
    segments, points = [], []
    if drive_mode.origin_only:
        points.append(np.zeros(2))
    elif drive_mode.line_x is not None:
        for start, direction, length in zip(sets.seg_start, sets.seg_dir, sets.seg_length, strict=False):
            end = start + direction * min(length, 4.0 * extent)
            part = shapely.LineString([start, end]).intersection(clip)
            if not part.is_empty and part.length > 0:
                segments.append(np.asarray(part.coords))
    return Regions(
        mode=drive_mode.name,
        extent=float(extent),
        polygons=tuple(polygons),
        segments=tuple(segments),
        points=tuple(points),
        headings=tuple((float(lo), float(hi)) for lo, hi in sets.headings),
        heading_bands=sets.heading_bands,
    )
