"""Bad input: a ValueError that names the problem, never a silent result."""

import math

import numpy as np
import pytest

from kinematics import (
    DRIVE_MODES,
    POLICIES,
    Odometry,
    RoverGeometry,
    admissible,
    check_mode,
    check_policy,
    forward,
    plan_transition,
    regions,
    solve,
)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mode": "warp_drive", "twist": [0, 0, 0]}, "unknown drive mode 'warp_drive'"),
        ({"mode": "in_place", "twist": [0, 0]}, "shape (3,) or (N, 3)"),
        ({"mode": "in_place", "twist": [[0, 0, 0, 0]]}, "shape (3,) or (N, 3)"),
        ({"mode": "in_place", "twist": [0, math.nan, 0]}, "component vy is nan"),
        ({"mode": "in_place", "twist": [[0, 0, 0], [math.inf, 0, 0]]}, "row 1 component vx is inf"),
        ({"mode": "in_place", "twist": "fast"}, "twist must be numbers"),
        ({"mode": "in_place", "twist": [0, 0, 1], "policy": "nearest"}, "unknown projection policy 'nearest'"),
        ({"mode": "in_place", "twist": [0, 0, 1], "current_steer": [0, 0]}, "current_steer must have shape"),
        ({"mode": "in_place", "twist": [0, 0, 1], "current_steer": [0, 0, math.nan, 0]}, "current_steer must be finite"),
    ],
)
def test_solve_rejects(kwargs, message):
    with pytest.raises(ValueError) as error:
        solve(**kwargs)
    assert message in str(error.value)


def test_admissible_rejects_non_finite_points_and_wrong_shapes():
    with pytest.raises(ValueError, match="must be finite"):
        admissible("general_ackermann", [[math.inf, 0.0]])
    with pytest.raises(ValueError, match=r"shape \(2,\) or \(N, 2\)"):
        admissible("general_ackermann", [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="unknown drive mode"):
        admissible("flying", [[0.0, 0.0]])


def test_regions_and_forward_reject_bad_input():
    with pytest.raises(ValueError, match="extent must be a positive length"):
        regions("general_ackermann", extent=-1.0)
    with pytest.raises(ValueError, match="4 values per row"):
        forward([0, 0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="must match"):
        forward(np.zeros((2, 4)), np.zeros((3, 4)))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"wheelbase": -1.0, "track": 0.4, "wheel_radius": 0.1}, "wheelbase must be a positive length"),
        ({"wheelbase": 0.7, "track": 0.4, "wheel_radius": 0.0}, "wheel_radius must be a positive length"),
        ({"wheelbase": 0.7, "track": 0.4, "wheel_radius": 0.1, "max_wheel_speed": -2}, "max_wheel_speed must be positive"),
        (
            {"wheelbase": 0.7, "track": 0.4, "wheel_radius": 0.1, "steer_limits": [[-2.0, 2.0]] * 4},
            "span less than pi",
        ),
        (
            {"wheelbase": 0.7, "track": 0.4, "wheel_radius": 0.1, "steer_limits": [[0.5, -0.5]] * 4},
            "low < high",
        ),
        ({"wheelbase": 0.7, "track": 0.4, "wheel_radius": 0.1, "steer_limits": [[0.0, 1.0]] * 3}, "(4, 2)"),
    ],
)
def test_geometry_rejects_inconsistent_rovers(kwargs, message):
    with pytest.raises(ValueError) as error:
        RoverGeometry.from_dimensions(**kwargs)
    assert message in str(error.value)


def test_geometry_rejects_unknown_wheel_set():
    with pytest.raises(ValueError, match="wheel_set must be one of"):
        RoverGeometry.archimede("tracks")


def test_odometry_and_planner_reject_bad_input():
    odometry = Odometry()
    with pytest.raises(ValueError, match="wheel_angle must be finite"):
        odometry.update(np.zeros(4), [0, math.nan, 0, 0])
    with pytest.raises(ValueError, match="dt must be a non-negative time"):
        odometry.update_rates(np.zeros(4), np.zeros(4), -0.1)
    with pytest.raises(ValueError, match="pose must be three finite numbers"):
        odometry.reset((0.0, 0.0))
    with pytest.raises(ValueError, match="steer_now must be 4 finite angles"):
        plan_transition([0, 0, 0], solve("in_place", [0, 0, 1]))


def test_another_rover_geometry_is_supported():
    rover = RoverGeometry.from_dimensions(
        wheelbase=1.0, track=0.8, wheel_radius=0.15, steer_limits=[[-1.2, 1.2]] * 4, max_wheel_speed=6.0
    )
    sol = solve("general_ackermann", [0.5, 0.0, 0.0], geometry=rover)
    assert sol.admissible[0] and np.allclose(sol.wheel_speed, 0.5 / 0.15)
    assert regions("outer_ackermann", geometry=rover).polygons


@pytest.mark.parametrize("name", ["warp_drive", "", None, ["in_place"]])
def test_check_mode_and_check_policy_name_the_bad_value_and_the_choices(name):
    with pytest.raises(ValueError) as mode_error:
        check_mode(name)
    assert f"unknown drive mode {name!r}; expected one of {', '.join(DRIVE_MODES)}" == str(mode_error.value)
    with pytest.raises(ValueError) as policy_error:
        check_policy(name)
    assert f"unknown projection policy {name!r}; expected one of paper, twist" == str(policy_error.value)


def test_check_mode_and_check_policy_return_a_valid_name():
    assert [check_mode(name) for name in DRIVE_MODES] == list(DRIVE_MODES)
    assert [check_policy(name) for name in POLICIES] == list(POLICIES)
