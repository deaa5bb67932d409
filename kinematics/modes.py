"""The eight drive modes (paper section 2.2.3) and the region codes of an ICR."""

from __future__ import annotations

import dataclasses
import enum
import types


class Region(enum.IntEnum):
    """Which part of the admissible set a motion lies in.

    Moving between two codes that `CONTINUOUS_NEIGHBOURS` does not pair crosses S- (or passes
    through a wheel centre), so the wheels must stop and re-steer.
    """

    NONE = 0  # zero motion, or an inadmissible ICR
    OUTER_LEFT = 1  # ICR in the left outer wedge (ordinary left turn)
    OUTER_RIGHT = 2  # ICR in the right outer wedge
    INNER = 3  # ICR under the belly (wheels toed in), in-place rotation included
    LATERAL_FRONT = 4  # ICR far ahead: sideways driving with a slight yaw
    LATERAL_REAR = 5  # ICR far behind
    CRAB = 6  # pure translation, heading in the band around straight ahead
    SIDEWAYS = 7  # pure translation, heading in the band around +-90 deg


#: Pairs of regions joined without crossing S- (through the line at infinity).
CONTINUOUS_NEIGHBOURS = frozenset(
    {
        frozenset({Region.OUTER_LEFT, Region.CRAB}),
        frozenset({Region.OUTER_RIGHT, Region.CRAB}),
        frozenset({Region.OUTER_LEFT, Region.OUTER_RIGHT}),
        frozenset({Region.LATERAL_FRONT, Region.SIDEWAYS}),
        frozenset({Region.LATERAL_REAR, Region.SIDEWAYS}),
        frozenset({Region.LATERAL_FRONT, Region.LATERAL_REAR}),
    }
)


@dataclasses.dataclass(frozen=True)
class DriveMode:
    """A drive mode: a constraint on the ICR, intersected with the admissible set S+.

    name: the project's identifier (API, files, UI).
    label: for people.
    inputs: the twist components that matter, from ("vx", "vy", "wz").
    ros_name: the authors' ROS name for the kinematic_mode service.
    finite_regions: the finite-ICR regions the mode allows.
    line_x: for line-shaped sets, the body x [m] of the ICR line as a name: "rear_axle" or "centre".
    origin_only: the set is the body origin alone (in-place rotation).
    headings: which translation-heading bands are allowed: "crab", "sideways", "straight",
        "lateral_exact" (exactly +-90 deg).
    """

    name: str
    label: str
    inputs: tuple[str, ...]
    ros_name: str
    finite_regions: frozenset[Region]
    line_x: str | None = None
    origin_only: bool = False
    headings: frozenset[str] = frozenset()
    description: str = ""


_OUTER = frozenset({Region.OUTER_LEFT, Region.OUTER_RIGHT})

_MODES = (
    DriveMode(
        "car_like",
        "Car-like (front steering)",
        ("vx", "wz"),
        "car_like",
        _OUTER,
        line_x="rear_axle",
        headings=frozenset({"straight"}),
        description="ICR on the rear axle line, outside the minimum radius; rear wheels straight.",
    ),
    DriveMode(
        "symmetric_ackermann",
        "Symmetric Ackermann",
        ("vx", "wz"),
        "symmetric_ackermann",
        _OUTER,
        line_x="centre",
        headings=frozenset({"straight"}),
        description="ICR on the lateral axis x = 0, outside the minimum radius; rear = -front.",
    ),
    DriveMode(
        "in_place",
        "In-place rotation",
        ("wz",),
        "in_place_rotation",
        frozenset({Region.INNER}),
        origin_only=True,
        description="ICR at the body origin: the rover turns on the spot.",
    ),
    DriveMode(
        "lateral",
        "Lateral drive",
        ("vy",),
        "lateral_drive",
        frozenset(),
        headings=frozenset({"lateral_exact"}),
        description="All wheels sideways: pure translation along the body y axis.",
    ),
    DriveMode(
        "parallel",
        "Parallel (crab)",
        ("vx", "vy"),
        "parallel_ackermann",
        frozenset(),
        headings=frozenset({"crab", "sideways"}),
        description="All wheels at one angle: translation at any admissible heading, no yaw.",
    ),
    DriveMode(
        "outer_ackermann",
        "Outer Ackermann",
        ("vx", "vy", "wz"),
        "outer_ackermann",
        _OUTER,
        headings=frozenset({"crab"}),
        description="ICR anywhere in the two outer wedges, and crab translation.",
    ),
    DriveMode(
        "inner_ackermann",
        "Inner Ackermann",
        ("vx", "vy", "wz"),
        "inner_ackermann",
        frozenset({Region.INNER}),
        description="ICR in the central region under the belly (wheels toed in).",
    ),
    DriveMode(
        "general_ackermann",
        "General Ackermann",
        ("vx", "vy", "wz"),
        "full_ackermann",
        frozenset(
            {Region.OUTER_LEFT, Region.OUTER_RIGHT, Region.INNER, Region.LATERAL_FRONT, Region.LATERAL_REAR}
        ),
        headings=frozenset({"crab", "sideways"}),
        description="Any admissible ICR (all of S+) and any admissible translation.",
    ),
)

#: The drive modes by name, in the paper's order.
DRIVE_MODES: types.MappingProxyType[str, DriveMode] = types.MappingProxyType({m.name: m for m in _MODES})

#: The authors' ROS mode names back to ours.
MODE_BY_ROS_NAME: types.MappingProxyType[str, str] = types.MappingProxyType({m.ros_name: m.name for m in _MODES})


def check_mode(name: object) -> str:
    """`name` itself when it is a DRIVE_MODES name; ValueError naming it and the valid ones
    otherwise. The one check of a mode name, for every caller that takes one."""
    if not isinstance(name, str) or name not in DRIVE_MODES:
        raise ValueError(f"unknown drive mode {name!r}; expected one of {', '.join(DRIVE_MODES)}")
    return name


def get_mode(mode: str | DriveMode) -> DriveMode:
    """The DriveMode for a name; ValueError naming the valid ones otherwise (check_mode)."""
    if isinstance(mode, DriveMode):
        return mode
    return DRIVE_MODES[check_mode(mode)]
