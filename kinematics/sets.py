"""The admissible ICR set S+ and each drive mode's part of it (paper section 2.2.2, Fig. 3).

A finite ICR P is admissible iff every wheel can roll perpendicular to (P - p_i) within its
steering range. Per wheel the excluded directions of (P - p_i) form a double cone with its apex at
the wheel; S+ is the plane minus the union of those cones. A pure translation at heading beta is
admissible iff beta (mod pi) lies in every wheel's range.

The exact tests (`wheel_admissible`, `heading_admissible`) are analytic. Shapely builds the
polygons once per geometry, for drawing and to extract the boundary edges the projection needs.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from .arrays import BoolArray, FloatArray, IntArray
from .geometry import RoverGeometry
from .modes import DriveMode, Region, get_mode

#: Closure tolerance of the admissible set on the steering angle [rad].
ANGLE_TOLERANCE = 1e-7
#: An ICR closer than this to a wheel centre leaves that wheel free [m].
POINT_TOLERANCE = 1e-9
#: Half-size of the square in which S+ is built for the boundary extraction [m].
BUILD_EXTENT = 100.0
#: A point this close to the bounding box of the central region counts as inside it [m].
INNER_MARGIN = 1e-6
#: Tolerance for deciding that a polygon vertex lies on the build square [m].
_EDGE_TOLERANCE = 1e-6


@functools.lru_cache(maxsize=16)
def _sector_edges(geometry: RoverGeometry) -> tuple[FloatArray, FloatArray]:
    """Unit vectors of the admissible directions of (P - p_i): the sector from low + pi/2 to
    high + pi/2, and its opposite. (4, 2) each."""
    low = geometry.steer_limits[:, 0] + 0.5 * math.pi
    high = geometry.steer_limits[:, 1] + 0.5 * math.pi
    first = np.stack([np.cos(low), np.sin(low)], axis=1)
    last = np.stack([np.cos(high), np.sin(high)], axis=1)
    return first, last


def wheel_admissible(points: FloatArray, geometry: RoverGeometry) -> BoolArray:
    """(N, 4) bool: wheel i can roll perpendicular to (P - p_i) inside its range.

    points: (N, 2) finite ICRs in the body frame [m]. With w = P - p_i and the sector [a, b] of
    admissible directions of w (narrower than pi), w or -w lies in the sector iff the cross
    products a x w and w x b have the same sign, so no angle is computed. A point on a wheel
    centre (w = 0) frees that wheel.
    """
    first, last = _sector_edges(geometry)
    wx = points[:, 0:1] - geometry.wheel_positions[None, :, 0]
    wy = points[:, 1:2] - geometry.wheel_positions[None, :, 1]
    after_first = first[None, :, 0] * wy - first[None, :, 1] * wx
    before_last = wx * last[None, :, 1] - wy * last[None, :, 0]
    distance2 = wx * wx + wy * wy
    admissible: BoolArray = (
        (after_first * before_last >= -ANGLE_TOLERANCE * distance2) | (distance2 < POINT_TOLERANCE**2)
    )
    return admissible


def in_s_plus(points: FloatArray, geometry: RoverGeometry) -> BoolArray:
    """(N,) bool: the finite ICRs lie in S+ (closed set)."""
    inside: BoolArray = np.all(wheel_admissible(points, geometry), axis=1)
    return inside


# -- translation headings ---------------------------------------------------------------------


def _wheel_line_intervals(low: float, high: float) -> list[tuple[float, float]]:
    """The wheel's admissible rolling lines as intervals of [0, pi)."""
    start = low % math.pi
    end = start + (high - low)
    if end <= math.pi:
        return [(start, end)]
    return [(start, math.pi), (0.0, end - math.pi)]


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for lo1, hi1 in a:
        for lo2, hi2 in b:
            lo, hi = max(lo1, lo2), min(hi1, hi2)
            if hi >= lo:
                out.append((lo, hi))
    return sorted(out)


def translation_intervals(geometry: RoverGeometry) -> list[tuple[float, float]]:
    """Admissible translation headings beta (mod pi) as intervals (lo, hi) [rad].

    An interval is a piece of the circle mod pi starting at lo with length hi - lo; lo lies in
    [-pi/2, pi/2). For the Archimede: [-33.66, 33.66] deg (crab) and [88, 92] deg (sideways).
    """
    common = [(0.0, math.pi)]
    for low, high in geometry.steer_limits:
        common = _intersect(common, _wheel_line_intervals(float(low), float(high)))
    # Join the piece ending at pi with the one starting at 0: they are one arc of the circle.
    if len(common) > 1 and common[-1][1] >= math.pi - 1e-12 and common[0][0] <= 1e-12:
        first = common.pop(0)
        last = common.pop()
        common.append((last[0] - math.pi, first[1]))
    result = []
    for lo, hi in common:
        if lo >= 0.5 * math.pi:
            lo, hi = lo - math.pi, hi - math.pi
        result.append((lo, hi))
    return sorted(result)


def heading_admissible(heading: FloatArray, intervals: FloatArray) -> BoolArray:
    """(N,) bool: heading beta [rad] (mod pi) lies in one of the (H, 2) intervals.

    The line at beta lies in [lo, hi] (narrower than pi) iff sin(beta - lo) and sin(hi - beta)
    have the same sign. The band is widened by ANGLE_TOLERANCE on each side before that test, so
    the tolerance is an angle for every band, also one of zero width (car-like: straight only),
    where a tolerance on the product of the sines would admit headings up to its square root.
    """
    if intervals.shape[0] == 0:
        return np.zeros(heading.shape, dtype=bool)
    after_low = np.sin(heading[:, None] - intervals[None, :, 0] + ANGLE_TOLERANCE)
    before_high = np.sin(intervals[None, :, 1] + ANGLE_TOLERANCE - heading[:, None])
    inside: BoolArray = np.any(after_low * before_high >= 0.0, axis=1)
    return inside


def _heading_band_names(intervals: list[tuple[float, float]]) -> list[str]:
    """'crab' for the band holding straight ahead, 'sideways' for the others."""
    return ["crab" if lo <= 0.0 <= hi else "sideways" for lo, hi in intervals]


# -- the polygons of S+ ---------------------------------------------------------------------


def _excluded_cones(geometry: RoverGeometry, reach: float) -> list[Polygon]:
    """The eight open half-cones of S- as triangles reaching `reach` metres from their apex."""
    cones = []
    for (px, py), (low, high) in zip(geometry.wheel_positions, geometry.steer_limits, strict=False):
        # Excluded rolling lines run from `high` to `low + pi`; (P - p) is 90 deg ahead of them.
        first = high + 0.5 * math.pi
        last = low + math.pi + 0.5 * math.pi
        for flip in (0.0, math.pi):
            rim = [
                (px + reach * math.cos(a), py + reach * math.sin(a))
                for a in np.linspace(first + flip, last + flip, 3)
            ]
            cones.append(Polygon([(px, py), *rim]))
    return cones


@dataclasses.dataclass(frozen=True)
class SPlus:
    """S+ of one geometry: its components by region and its translation headings."""

    components: tuple[tuple[Region, Polygon], ...]
    inner_bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of the bounded part [m]
    headings: tuple[tuple[float, float], ...]
    heading_bands: tuple[str, ...]


def _classify_component(polygon: Polygon, extent: float) -> Region:
    xmin, ymin, xmax, ymax = polygon.bounds
    bounded = max(abs(xmin), abs(xmax), abs(ymin), abs(ymax)) < extent - _EDGE_TOLERANCE
    if bounded:
        return Region.INNER
    centre = polygon.representative_point()
    if abs(centre.y) >= abs(centre.x):
        return Region.OUTER_LEFT if centre.y > 0 else Region.OUTER_RIGHT
    return Region.LATERAL_FRONT if centre.x > 0 else Region.LATERAL_REAR


@functools.lru_cache(maxsize=16)
def s_plus(geometry: RoverGeometry) -> SPlus:
    """Build S+ once per geometry (cached)."""
    extent = BUILD_EXTENT
    excluded = shapely.union_all(_excluded_cones(geometry, reach=4.0 * extent))
    admissible_area = box(-extent, -extent, extent, extent).difference(excluded)
    parts = getattr(admissible_area, "geoms", [admissible_area])
    components = []
    for polygon in parts:
        if polygon.area > 1e-12:
            components.append((_classify_component(polygon, extent), polygon))
    inner = [p for region, p in components if region is Region.INNER]
    if inner:
        bounds = shapely.union_all(inner).bounds
    else:
        bounds = (0.0, 0.0, 0.0, 0.0)
    headings = translation_intervals(geometry)
    return SPlus(tuple(components), tuple(bounds), tuple(headings), tuple(_heading_band_names(headings)))


def classify(points: FloatArray, geometry: RoverGeometry, known_admissible: bool = False) -> IntArray:
    """(N,) Region codes of finite ICRs [m]: NONE outside S+. known_admissible skips that test
    (for points placed on the set by the projection)."""
    splus = s_plus(geometry)
    xmin, ymin, xmax, ymax = splus.inner_bounds
    x, y = points[:, 0], points[:, 1]
    inner = (x >= xmin - INNER_MARGIN) & (x <= xmax + INNER_MARGIN) & (y >= ymin - INNER_MARGIN) & (y <= ymax + INNER_MARGIN)
    outer = np.abs(y) >= np.abs(x)
    codes = np.where(
        inner,
        int(Region.INNER),
        np.where(
            outer,
            np.where(y > 0, int(Region.OUTER_LEFT), int(Region.OUTER_RIGHT)),
            np.where(x > 0, int(Region.LATERAL_FRONT), int(Region.LATERAL_REAR)),
        ),
    )
    if known_admissible:
        return codes
    return np.where(in_s_plus(points, geometry), codes, int(Region.NONE))


# -- a mode's set -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class ModeSet:
    """One drive mode's admissible set, ready for tests and projection.

    seg_start, seg_dir, seg_length: the set's boundary pieces P = start + t * dir, t in
        [0, length] (dir unit length; length inf for rays). For a line-shaped set they are the
        set itself; for the origin alone a zero-length piece.
    headings: (H, 2) admissible translation heading intervals [rad], mod pi.
    """

    mode: DriveMode
    geometry: RoverGeometry
    polygons: tuple[tuple[Region, Polygon], ...]
    seg_start: FloatArray
    seg_dir: FloatArray
    seg_length: FloatArray
    headings: FloatArray
    heading_bands: tuple[str, ...]
    line_x: float | None

    @property
    def has_finite(self) -> bool:
        return len(self.seg_start) > 0

    @property
    def has_translation(self) -> bool:
        return len(self.headings) > 0

    def contains(self, points: FloatArray) -> BoolArray:
        """(N,) bool: finite ICRs [m] inside the mode's set (closed)."""
        return self.evaluate(points)[0]

    def evaluate(self, points: FloatArray, known_admissible: bool = False) -> tuple[BoolArray, IntArray]:
        """(inside (N,) bool, region (N,) int) for finite ICRs [m]."""
        codes = classify(points, self.geometry, known_admissible)
        if not self.has_finite:
            return np.zeros(points.shape[0], dtype=bool), codes
        if self.mode.origin_only:
            return np.hypot(points[:, 0], points[:, 1]) <= POINT_TOLERANCE, codes
        allowed = self.allowed_table[codes]
        if self.line_x is not None:
            allowed &= np.abs(points[:, 0] - self.line_x) <= POINT_TOLERANCE
        return allowed, codes

    @functools.cached_property
    def allowed_table(self) -> BoolArray:
        """Lookup table: region code -> allowed in this mode."""
        table = np.zeros(len(Region), dtype=bool)
        table[[int(r) for r in self.mode.finite_regions]] = True
        return table


def _polygon_edges(polygon: Polygon, extent: float) -> list[tuple[FloatArray, FloatArray, float]]:
    """Boundary edges of a polygon clipped to the build square: drop the square's own sides, turn
    edges that run out to it into rays."""
    pieces = []
    rings = [polygon.exterior, *polygon.interiors]
    for ring in rings:
        coords = np.asarray(ring.coords)
        for a, b in zip(coords[:-1], coords[1:], strict=False):
            a_out = np.max(np.abs(a)) >= extent - _EDGE_TOLERANCE
            b_out = np.max(np.abs(b)) >= extent - _EDGE_TOLERANCE
            if a_out and b_out:
                continue
            if a_out:
                a, b = b, a
                a_out, b_out = b_out, a_out
            direction = b - a
            length = float(np.hypot(*direction))
            if length < 1e-12:
                continue
            pieces.append((a, direction / length, math.inf if b_out else length))
    return pieces


def _line_rays(
    geometry: RoverGeometry, line_x: float, regions: frozenset[Region]
) -> list[tuple[FloatArray, FloatArray, float]]:
    """The parts of the line x = line_x inside the given S+ components, as rays/segments."""
    splus = s_plus(geometry)
    extent = BUILD_EXTENT
    line = shapely.LineString([(line_x, -extent), (line_x, extent)])
    pieces = []
    for region, polygon in splus.components:
        if region not in regions:
            continue
        part = line.intersection(polygon)
        for segment in getattr(part, "geoms", [part]):
            if segment.is_empty or segment.length < 1e-12:
                continue
            (y0, y1) = sorted([segment.coords[0][1], segment.coords[-1][1]])
            if y1 >= extent - _EDGE_TOLERANCE:  # runs out upwards: ray from y0
                pieces.append((np.array([line_x, y0]), np.array([0.0, 1.0]), math.inf))
            elif y0 <= -extent + _EDGE_TOLERANCE:
                pieces.append((np.array([line_x, y1]), np.array([0.0, -1.0]), math.inf))
            else:
                pieces.append((np.array([line_x, y0]), np.array([0.0, 1.0]), y1 - y0))
    return pieces


def _mode_headings(mode: DriveMode, splus: SPlus) -> tuple[FloatArray, tuple[str, ...]]:
    intervals, bands = [], []
    for (lo, hi), band in zip(splus.headings, splus.heading_bands, strict=False):
        if band in mode.headings:
            intervals.append((lo, hi))
            bands.append(band)
    if "straight" in mode.headings:
        intervals.append((0.0, 0.0))
        bands.append("straight")
    if "lateral_exact" in mode.headings:
        intervals.append((0.5 * math.pi, 0.5 * math.pi))
        bands.append("sideways")
    return np.array(intervals, dtype=float).reshape(-1, 2), tuple(bands)


@functools.lru_cache(maxsize=64)
def mode_set(mode_name: str, geometry: RoverGeometry) -> ModeSet:
    """The admissible set of one mode for one geometry (cached)."""
    mode = get_mode(mode_name)
    splus = s_plus(geometry)
    polygons = tuple((r, p) for r, p in splus.components if r in mode.finite_regions)
    line_x = None
    if mode.origin_only:
        pieces = [(np.zeros(2), np.array([1.0, 0.0]), 0.0)]
        polygons = ()
    elif mode.line_x is not None:
        line_x = float(np.min(geometry.wheel_positions[:, 0])) if mode.line_x == "rear_axle" else 0.0
        pieces = _line_rays(geometry, line_x, mode.finite_regions)
        polygons = ()
    else:
        pieces = [edge for _, polygon in polygons for edge in _polygon_edges(polygon, BUILD_EXTENT)]
    start = np.array([p[0] for p in pieces], dtype=float).reshape(-1, 2)
    direction = np.array([p[1] for p in pieces], dtype=float).reshape(-1, 2)
    length = np.array([p[2] for p in pieces], dtype=float).reshape(-1)
    headings, bands = _mode_headings(mode, splus)
    for array in (start, direction, length, headings):
        array.setflags(write=False)
    return ModeSet(mode, geometry, polygons, start, direction, length, headings, bands, line_x)
