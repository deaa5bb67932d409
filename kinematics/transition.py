"""The steering-transition planner: drive through a change, or stop -> re-steer -> confirm.

A change of steering goals can be driven through continuously when it stays in one part of the
admissible set (or crosses between parts joined at infinity) and no wheel has to turn far. It
needs a stop when the ICR would cross S- (outer wedge <-> central region), on a mode switch, or
when a steering goal jumps by more than a threshold: rolling while a wheel swings that far
fights the other wheels.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from .geometry import RoverGeometry, default_geometry
from .modes import CONTINUOUS_NEIGHBOURS, Region
from .solve import Solution

#: A steering-goal change above this needs a stop and re-steer [rad] (about 20 deg).
STEER_JUMP_THRESHOLD = 0.35
#: Steering errors below this leave the wheel speeds unscaled [rad] (about 3 deg).
STEER_SETTLED = 0.05


@dataclasses.dataclass(frozen=True)
class TransitionPlan:
    """needs_resteer: stop first; reason: why ("" when continuous); speed_scale: multiply the
    wheel speeds by this while the steering converges, 0..1; resteer_time: time for the slowest
    wheel at the steering-rate cap [s]; max_steer_error: largest |goal - present| [rad]."""

    needs_resteer: bool
    reason: str
    speed_scale: float
    resteer_time: float
    max_steer_error: float


def regions_joined(region_from: int, region_to: int) -> bool:
    """Moving between the two regions does not cross S-."""
    a, b = Region(int(region_from)), Region(int(region_to))
    if Region.NONE in (a, b) or a == b:
        return True
    return frozenset({a, b}) in CONTINUOUS_NEIGHBOURS


def plan_transition(
    steer_now: npt.ArrayLike,
    solution: Solution,
    geometry: RoverGeometry | None = None,
    previous_region: int | None = None,
    mode_changed: bool = False,
    jump_threshold: float = STEER_JUMP_THRESHOLD,
) -> TransitionPlan:
    """Decide how to reach `solution` (row 0 of a Solution) from the steering angles steer_now
    (4,) [rad]. previous_region: the Region of the motion being driven now (None: stopped)."""
    geometry = geometry if geometry is not None else default_geometry()
    present = np.asarray(steer_now, dtype=float).reshape(-1)
    if present.shape != (4,) or not np.all(np.isfinite(present)):
        raise ValueError(f"steer_now must be 4 finite angles [rad], got {steer_now!r}")
    goal = np.asarray(solution.steer, dtype=float).reshape(-1, 4)[0]
    target_region = int(np.asarray(solution.region).reshape(-1)[0])
    error = float(np.max(np.abs(goal - present)))
    resteer_time = error / geometry.max_steer_rate
    moving = bool(np.any(np.abs(np.asarray(solution.wheel_speed).reshape(-1, 4)[0]) > 0))

    reason = ""
    if mode_changed:
        reason = "mode_switch"
    elif previous_region is not None and moving and not regions_joined(previous_region, target_region):
        reason = "crosses_excluded_region"
    elif error > jump_threshold:
        reason = "steering_jump"
    if reason:
        return TransitionPlan(True, reason, 0.0, resteer_time, error)
    if error <= STEER_SETTLED:
        scale = 1.0
    else:
        scale = float(np.clip((jump_threshold - error) / (jump_threshold - STEER_SETTLED), 0.0, 1.0))
    return TransitionPlan(False, "", scale, resteer_time, error)
