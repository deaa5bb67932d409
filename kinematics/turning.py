"""The tightest turn each drive mode allows: the distance from the body origin to the nearest
admissible finite ICR of the mode's set, for one geometry.

Measured from the body origin (the rover's centre, between the four wheels) for every mode, so
the numbers compare across modes and geometries; for car-like mode, whose ICRs lie on the rear
axle line, that is hypot(lx, y) and not |y| alone. A mode without finite ICRs (lateral,
parallel) has no turning radius: math.inf. Units: metres.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from .arrays import FloatArray
from .geometry import RoverGeometry
from .modes import DRIVE_MODES, DriveMode, get_mode
from .sets import in_s_plus, mode_set, wheel_admissible


def _piece_distance(start: FloatArray, direction: FloatArray, length: FloatArray) -> FloatArray:
    """(N,) distance [m] from the origin to each piece P = start + t * direction, t in [0, length]."""
    along = np.clip(-np.sum(start * direction, axis=1), 0.0, length)
    nearest = start + along[:, None] * direction
    distance: FloatArray = np.hypot(nearest[:, 0], nearest[:, 1])
    return distance


def min_turn_radius(mode: str | DriveMode, geometry: RoverGeometry) -> float:
    """Smallest distance [m] from the body origin to an admissible finite ICR of `mode`;
    0 when the mode can turn on the spot, math.inf when it has no finite ICR at all (or, for
    in-place mode, when the steering ranges cannot reach the origin).
    ValueError for an unknown mode."""
    drive_mode = get_mode(mode)
    sets = mode_set(drive_mode.name, geometry)
    if not sets.has_finite:
        return math.inf
    if drive_mode.origin_only:
        # The mode's set is the origin by definition; whether the wheels can reach it depends
        # on the ranges (+-45 deg cannot point a wheel of a long, narrow rover round it).
        return 0.0 if bool(in_s_plus(np.zeros((1, 2)), geometry)[0]) else math.inf
    if sets.polygons:
        origin = shapely.Point(0.0, 0.0)
        return float(min(polygon.distance(origin) for _, polygon in sets.polygons))
    return float(np.min(_piece_distance(sets.seg_start, sets.seg_dir, sets.seg_length)))


def unreachable_mode_problem(mode: str | DriveMode, geometry: RoverGeometry) -> str | None:
    """Why the wheels of `geometry` cannot drive `mode`, or None when they can. Only in-place
    mode can be out of reach: its set is the body origin by definition, and ranges that cannot
    point every wheel square to its radius from the centre (+-45 deg on a long, narrow rover)
    would leave the wheels scrubbing against each other at their limits.
    ValueError for an unknown mode."""
    drive_mode = get_mode(mode)
    if not drive_mode.origin_only:
        return None
    reach = wheel_admissible(np.zeros((1, 2)), geometry)[0]
    if bool(np.all(reach)):
        return None
    wheels = ", ".join(name for name, ok in zip(("FL", "FR", "RL", "RR"), reach, strict=False) if not ok)
    return (f"{drive_mode.name} cannot be driven by this rover: the steering ranges of {wheels} cannot "
            "point the wheel square to its radius from the centre")


def min_turn_radii(geometry: RoverGeometry) -> dict[str, float]:
    """min_turn_radius of every drive mode, in DRIVE_MODES order [m]."""
    return {name: min_turn_radius(name, geometry) for name in DRIVE_MODES}
