"""API models of the what-if geometry: POST /api/regions (the regions of an edited rover, no
motion) and POST /api/geometry (restart the simulated rover with it). Wheel order FL, FR, RL,
RR; steering ranges in degrees (a person sets them), lengths in metres."""

from __future__ import annotations

from typing import Annotated

from pydantic import ConfigDict, Field, model_validator

from app.api.models import DriveModeName, RegionsOut, _In, _Out
from app.whatif import HALF_LENGTH_MAX, HALF_LENGTH_MIN, STEER_BOUND_DEG, check_steer_limits_deg

SteerLowDeg = Annotated[
    float, Field(strict=True, ge=-STEER_BOUND_DEG, le=0.0, description="Low end of the range [deg], CCW +")
]
SteerHighDeg = Annotated[
    float, Field(strict=True, ge=0.0, le=STEER_BOUND_DEG, description="High end of the range [deg], CCW +")
]
# strict=False on the arrays only: JSON has no tuples, so a list must become one; the numbers
# inside stay strict (no strings).
SteerRangeDeg = Annotated[tuple[SteerLowDeg, SteerHighDeg], Field(strict=False)]
#: The one rule pair JSON Schema cannot state across the two ends of a range.
RANGE_RULE = "each range needs low < high and must span less than 180 deg (422 otherwise)"
#: The Archimede itself, the example of the schema (and a valid start for the contract tests,
#: whose boundary cases of the two ends alone break RANGE_RULE).
ARCHIMEDE_EXAMPLE = {
    "steer_limits_deg": [[-92.0, 33.66], [-33.66, 92.0], [-33.66, 92.0], [-92.0, 33.66]],
    "lx": 0.36,
    "ly": 0.2215,
}


class GeometryIn(_In):
    __doc__ = f"""An edited rover: the Archimede's wheel radius and servos with these steering ranges,
    half-wheelbase and half-track (wheels at (+-lx, +-ly)). {RANGE_RULE}."""

    model_config = ConfigDict(json_schema_extra={"examples": [ARCHIMEDE_EXAMPLE]})

    steer_limits_deg: Annotated[tuple[SteerRangeDeg, SteerRangeDeg, SteerRangeDeg, SteerRangeDeg], Field(strict=False)] = Field(
        description=f"Steering range [low, high] [deg] of FL, FR, RL, RR; {RANGE_RULE}"
    )
    lx: float = Field(ge=HALF_LENGTH_MIN, le=HALF_LENGTH_MAX, description="Half-wheelbase [m]: wheels at x = +-lx")
    ly: float = Field(ge=HALF_LENGTH_MIN, le=HALF_LENGTH_MAX, description="Half-track [m]: wheels at y = +-ly")

    @model_validator(mode="after")
    def _ranges(self) -> GeometryIn:
        check_steer_limits_deg(self.steer_limits_deg)  # its ValueError names the wheel: a 422
        return self


class WhatIfRegionsIn(GeometryIn):
    model_config = ConfigDict(json_schema_extra={"examples": [{"mode": "symmetric_ackermann", **ARCHIMEDE_EXAMPLE}]})

    mode: DriveModeName | None = Field(None, description="Drive mode name; default the current one")
    extent: float = Field(5.0, gt=0.0, le=50.0, description="Clip half-size [m]")


class WhatIfRegionsOut(RegionsOut):
    """GET /api/regions' answer for the edited rover, and each mode's tightest turn."""

    min_turn_radius_m: dict[DriveModeName, float | None] = Field(
        description="Per drive mode, the distance from the body origin to its nearest admissible finite ICR "
        "[m]; 0 turns on the spot, null has no finite ICR (translation only, or not reachable)"
    )


class GeometryAppliedOut(_Out):
    """The simulated rover restarted with this geometry (stopped, at its start pose)."""

    steer_limits_deg: list[list[float]] = Field(description="Steering ranges [low, high] [deg], FL, FR, RL, RR")
    lx: float = Field(description="Half-wheelbase [m]")
    ly: float = Field(description="Half-track [m]")
    min_turn_radius_m: dict[DriveModeName, float | None] = Field(description="As in POST /api/regions [m]")
