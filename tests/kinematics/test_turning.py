"""The minimum turning radius of each mode and the what-if regions of an edited rover, against
closed forms derived here (ROVER_MODEL.md section 5 with other steering ranges and dimensions)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics import (
    DRIVE_MODES,
    RoverGeometry,
    admissible,
    min_turn_radii,
    min_turn_radius,
    regions,
    unreachable_mode_problem,
)

LX, LY = 0.360, 0.2215
#: The what-if bounds of the half-wheelbase and half-track [m] (app.whatif).
HALF = st.floats(0.05, 2.0, allow_nan=False)
#: Lateral offset used to step just inside and just outside a boundary [m].
STEP = 1e-3


def rover(lx: float, ly: float, limit_deg: float) -> RoverGeometry:
    """Every wheel's range +-limit_deg."""
    limits = np.radians([[-limit_deg, limit_deg]] * 4)
    return RoverGeometry.from_dimensions(wheelbase=2 * lx, track=2 * ly, wheel_radius=0.085, steer_limits=limits)


def test_archimede_radii_match_the_model():
    radii = min_turn_radii(RoverGeometry.archimede())
    cot = 1.0 / math.tan(0.5875145)  # the code's +33.66 deg [rad]
    assert radii["symmetric_ackermann"] == pytest.approx(LY + LX * cot, abs=1e-6)  # 0.7621 m
    assert radii["outer_ackermann"] == pytest.approx(LY + LX * cot, abs=1e-6)  # the wedges' apex
    assert radii["car_like"] == pytest.approx(math.hypot(LX, LY + 2 * LX * cot), abs=1e-6)  # y = 1.3026 m
    assert radii["in_place"] == radii["inner_ackermann"] == radii["general_ackermann"] == 0.0
    assert radii["lateral"] == radii["parallel"] == math.inf


@settings(max_examples=60, deadline=None)
@given(lx=HALF, ly=HALF)
def test_symmetric_ackermann_at_45_deg_admits_y_beyond_ly_plus_lx(lx, ly):
    # ICR (0, Y), Y > ly: the front-left wheel points at atan(lx / (Y - ly)) <= 45 deg iff
    # Y >= ly + lx cot 45 = ly + lx, and it is the most steered wheel.
    geometry = rover(lx, ly, 45.0)
    edge = ly + lx
    assert min_turn_radius("symmetric_ackermann", geometry) == pytest.approx(edge, rel=1e-9, abs=1e-9)
    shapes = regions("symmetric_ackermann", geometry, extent=5.0)
    starts = sorted(abs(segment[np.argmin(np.abs(segment[:, 1])), 1]) for segment in shapes.segments)
    assert len(starts) == 2
    np.testing.assert_allclose(starts, [edge, edge], rtol=1e-9, atol=1e-9)
    for segment in shapes.segments:
        np.testing.assert_allclose(segment[:, 0], 0.0, atol=1e-12)
    probes = [[0.0, edge + STEP], [0.0, -edge - STEP], [0.0, edge - STEP], [0.0, -edge + STEP]]
    assert admissible("symmetric_ackermann", probes, geometry).tolist() == [True, True, False, False]


@settings(max_examples=40, deadline=None)
@given(lx=HALF, ly=HALF, limit=st.floats(10.0, 80.0))
def test_car_like_admits_y_beyond_ly_plus_2lx_cot(lx, ly, limit):
    # ICR (-lx, Y): the rear wheels roll straight, the front-left one points at
    # atan(2 lx / (Y - ly)) <= limit iff Y >= ly + 2 lx cot(limit).
    geometry = rover(lx, ly, limit)
    y_min = ly + 2 * lx / math.tan(math.radians(limit))
    assert min_turn_radius("car_like", geometry) == pytest.approx(math.hypot(lx, y_min), rel=1e-9)


def test_in_place_needs_the_wheels_to_reach_round_the_origin():
    # In place each wheel points at atan(lx / ly) from its axle: 58.4 deg for the Archimede.
    assert min_turn_radius("in_place", rover(LX, LY, 45.0)) == math.inf
    assert min_turn_radius("in_place", rover(LX, LY, 60.0)) == 0.0
    assert min_turn_radius("inner_ackermann", rover(LX, LY, 60.0)) == 0.0


@settings(max_examples=40, deadline=None)
@given(
    lx=HALF,
    ly=HALF,
    low=st.floats(-120.0, -5.0),
    high=st.floats(5.0, 50.0),
    bearing=st.floats(-math.pi, math.pi),
    shrink=st.floats(0.0, 0.999),
)
def test_no_admissible_icr_lies_inside_the_minimum_radius(lx, ly, low, high, bearing, shrink):
    limits = np.radians([[low, high], [-high, -low], [-high, -low], [low, high]])  # mirrored, as the Archimede
    geometry = RoverGeometry.from_dimensions(wheelbase=2 * lx, track=2 * ly, wheel_radius=0.085, steer_limits=limits)
    for mode in ("general_ackermann", "outer_ackermann", "symmetric_ackermann"):
        radius = min_turn_radius(mode, geometry)
        if not math.isfinite(radius) or radius == 0.0:
            continue
        inside = shrink * radius * np.array([[math.cos(bearing), math.sin(bearing)]])
        assert not admissible(mode, inside, geometry)[0], (mode, radius)


def test_unknown_mode_is_refused_by_name():
    with pytest.raises(ValueError, match="warp"):
        min_turn_radius("warp", RoverGeometry.archimede())


def test_the_archimede_can_drive_every_mode():
    assert all(unreachable_mode_problem(mode, RoverGeometry.archimede()) is None for mode in DRIVE_MODES)


def test_in_place_is_out_of_reach_of_45_deg_on_a_long_rover():
    # FL must point at atan2(lx, ly) = 59 deg from straight ahead (or 121 the other way).
    problem = unreachable_mode_problem("in_place", rover(0.5, 0.3, 45.0))
    assert problem is not None and "FL, FR, RL, RR" in problem
    assert unreachable_mode_problem("symmetric_ackermann", rover(0.5, 0.3, 45.0)) is None


@settings(max_examples=60, deadline=None)
@given(lx=HALF, ly=HALF, limit=st.floats(5.0, 89.0))
def test_in_place_is_in_reach_exactly_when_every_wheel_can_point_round_the_centre(lx, ly, limit):
    needed = math.degrees(math.atan2(lx, ly))  # each wheel's in-place angle from straight ahead
    if abs(needed - limit) < 1e-6:
        return  # on the boundary the tolerance decides
    reachable = unreachable_mode_problem("in_place", rover(lx, ly, limit)) is None
    assert reachable == (needed <= limit)
    assert reachable == (min_turn_radius("in_place", rover(lx, ly, limit)) == 0.0)
