"""What-if geometry: the Archimede with edited steering ranges, half-wheelbase and half-track,
built from what a person sets (degrees for the ranges, metres for lx and ly) for the what-if
panel (app.gui.whatif), POST /api/regions and the simulation's restart with an edited rover.

The bounds are a sensible span for a rover of this kind, not the kinematics' limits: a range
must contain straight ahead and be narrower than 180 deg (RoverGeometry's own rules, whose
ValueError names the wheel), and lx and ly stay between a toy and a car. Wheel order FL, FR,
RL, RR.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from backend.interface import WHEEL_NAMES
from kinematics import RoverGeometry

#: Bounds of a steering-range end [deg]: low in [-STEER_BOUND_DEG, 0], high in [0, STEER_BOUND_DEG]
#: (a steering unit turning further than that past straight ahead is not this kind of rover).
STEER_BOUND_DEG = 135.0
#: Bounds of the half-wheelbase lx and the half-track ly [m].
HALF_LENGTH_MIN = 0.05
HALF_LENGTH_MAX = 2.0


def check_steer_limits_deg(steer_limits_deg: Sequence[Sequence[float]]) -> np.ndarray:
    """(4, 2) steering ranges [deg] as [low, high] per wheel, checked; ValueError naming the
    wheel and the rule otherwise."""
    limits = np.asarray(steer_limits_deg, dtype=float)
    if limits.shape != (4, 2):
        raise ValueError(f"steer_limits_deg must be four [low, high] pairs (FL, FR, RL, RR) [deg], got shape {limits.shape}")
    for name, (low, high) in zip(WHEEL_NAMES, limits, strict=False):
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"{name.upper()} steering range must be finite [deg], got [{low}, {high}]")
        if not -STEER_BOUND_DEG <= low <= 0.0 <= high <= STEER_BOUND_DEG:
            raise ValueError(
                f"{name.upper()} steering range [{low:g}, {high:g}] deg must have low in "
                f"[-{STEER_BOUND_DEG:g}, 0] and high in [0, {STEER_BOUND_DEG:g}] (it must contain straight ahead)"
            )
        if low >= high:
            raise ValueError(f"{name.upper()} steering range needs low < high, got [{low:g}, {high:g}] deg")
        if high - low >= 180.0:
            raise ValueError(
                f"{name.upper()} steering range [{low:g}, {high:g}] deg spans {high - low:g} deg; it must span "
                "less than 180 deg so a wheel has one way to point along a line"
            )
    return limits


def check_half_length(name: str, value: float) -> float:
    """value [m] within [HALF_LENGTH_MIN, HALF_LENGTH_MAX]; ValueError naming `name` otherwise."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and HALF_LENGTH_MIN <= value <= HALF_LENGTH_MAX):
        raise ValueError(f"{name} must be a length in [{HALF_LENGTH_MIN}, {HALF_LENGTH_MAX}] m, got {value!r}")
    return float(value)


def whatif_geometry(
    base: RoverGeometry, steer_limits_deg: Sequence[Sequence[float]], lx: float, ly: float
) -> RoverGeometry:
    """`base` (its wheel radius and actuator caps) with the given steering ranges [deg], half-
    wheelbase lx [m] and half-track ly [m]. ValueError naming the problem for a bad one."""
    limits = check_steer_limits_deg(steer_limits_deg)
    lx = check_half_length("lx (half-wheelbase)", lx)
    ly = check_half_length("ly (half-track)", ly)
    return RoverGeometry.from_dimensions(
        wheelbase=2.0 * lx,
        track=2.0 * ly,
        wheel_radius=base.wheel_radius,
        steer_limits=np.radians(limits),
        max_wheel_speed=base.max_wheel_speed,
        max_steer_rate=base.max_steer_rate,
        name=base.name if base.name.endswith("_whatif") else f"{base.name}_whatif",
    )


def geometry_settings(geometry: RoverGeometry) -> tuple[list[list[float]], float, float]:
    """(steer_limits_deg (4, 2) [deg], lx [m], ly [m]) of a geometry, as the panel shows them."""
    return np.degrees(geometry.steer_limits).tolist(), geometry.half_wheelbase, geometry.half_track
