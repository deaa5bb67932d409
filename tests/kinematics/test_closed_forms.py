"""Closed forms of ROVER_MODEL.md section 3, each derived here as its own oracle."""

import math

import numpy as np
import pytest

from kinematics import DRIVE_MODES, Region, RoverGeometry, solve

LX, LY = 0.360, 0.2215
G = RoverGeometry.archimede()
R = G.wheel_radius


def test_archimede_geometry_matches_the_paper():
    assert G.wheel_positions.tolist() == [[LX, LY], [LX, -LY], [-LX, LY], [-LX, -LY]]
    assert R == 0.085
    assert RoverGeometry.archimede("high_grousers").wheel_radius == 0.093
    assert np.degrees(G.steer_limits[0]).round(2).tolist() == [-92.0, 33.66]
    assert np.degrees(G.steer_limits[1]).round(2).tolist() == [-33.66, 92.0]
    assert G.max_wheel_speed == 4.8 and G.max_steer_rate == 4.8


@pytest.mark.parametrize("radius", [0.8, 1.5, 3.0])
def test_symmetric_ackermann_left_turn(radius):
    wz = 0.1
    sol = solve("symmetric_ackermann", [wz * radius, 0.0, wz])
    front_in = math.atan(LX / (radius - LY))
    front_out = math.atan(LX / (radius + LY))
    np.testing.assert_allclose(sol.steer[0], [front_in, front_out, -front_in, -front_out], atol=1e-12)
    inner = wz * math.hypot(LX, radius - LY) / R
    outer = wz * math.hypot(LX, radius + LY) / R
    np.testing.assert_allclose(sol.wheel_speed[0], [inner, outer, inner, outer], atol=1e-12)
    assert sol.admissible[0] and sol.scale[0] == 1.0
    np.testing.assert_allclose(sol.icr[0], [0.0, radius])
    assert sol.region[0] == Region.OUTER_LEFT


def test_symmetric_right_turn_mirrors_left_turn():
    left = solve("symmetric_ackermann", [0.15, 0.0, 0.1])
    right = solve("symmetric_ackermann", [0.15, 0.0, -0.1])
    # FL <-> FR and RL <-> RR swap, angles change sign.
    np.testing.assert_allclose(right.steer[0], -left.steer[0][[1, 0, 3, 2]], atol=1e-12)
    np.testing.assert_allclose(right.wheel_speed[0], left.wheel_speed[0][[1, 0, 3, 2]], atol=1e-12)


def test_in_place_rotation():
    wz = 0.5
    sol = solve("in_place", [0.0, 0.0, wz])
    alpha = math.atan(LX / LY)
    np.testing.assert_allclose(np.degrees(sol.steer[0]), [-58.40, 58.40, 58.40, -58.40], atol=0.01)
    np.testing.assert_allclose(sol.steer[0], [-alpha, alpha, alpha, -alpha], atol=1e-12)
    np.testing.assert_allclose(np.abs(sol.wheel_speed[0]), wz * 0.42268 / R, rtol=1e-4)
    # FL must take -58.4 deg (its +121.6 deg representative is out of range), so it runs backwards.
    assert sol.wheel_speed[0][0] < 0 and sol.wheel_speed[0][3] > 0


@pytest.mark.parametrize("beta_deg", [-33.0, -20.0, 0.0, 10.0, 33.6])
def test_crab_heading(beta_deg):
    beta = math.radians(beta_deg)
    speed = 0.2
    sol = solve("parallel", [speed * math.cos(beta), speed * math.sin(beta), 0.0])
    np.testing.assert_allclose(sol.steer[0], beta, atol=1e-12)
    np.testing.assert_allclose(sol.wheel_speed[0], speed / R, atol=1e-12)
    assert np.all(np.isnan(sol.icr[0]))


def test_crab_backwards_keeps_the_angle_and_reverses_the_wheels():
    sol = solve("parallel", [-0.2 * math.cos(0.3), -0.2 * math.sin(0.3), 0.0])
    np.testing.assert_allclose(sol.steer[0], 0.3, atol=1e-12)
    assert np.all(sol.wheel_speed[0] < 0)


def test_lateral_drive_uses_minus_90_on_fl_rr_with_reversed_speed():
    sol = solve("lateral", [0.0, 0.2, 0.0])
    np.testing.assert_allclose(np.degrees(sol.steer[0]), [-90, 90, 90, -90], atol=1e-9)
    np.testing.assert_allclose(sol.wheel_speed[0], np.array([-1, 1, 1, -1]) * 0.2 / R, atol=1e-12)
    np.testing.assert_allclose(sol.twist[0], [0.0, 0.2, 0.0], atol=1e-12)


def test_outer_wedge_apex_and_central_octagon_vertices():
    from kinematics import admissible

    apex = LY + LX / math.tan(math.radians(33.662))
    assert apex == pytest.approx(0.7621, abs=2e-4)
    inside = [[0.0, apex + 1e-3], [0.0, -apex - 1e-3], [0.0, 0.0], [0.5, 0.0], [0.0, 0.23]]
    outside = [[0.0, 0.5], [0.52, 0.0], [0.0, apex - 1e-3], [0.0, 0.24]]
    assert admissible("general_ackermann", inside).all()
    assert not admissible("general_ackermann", outside).any()


def test_far_lateral_wedges_exist_beside_the_documented_regions():
    """S+ also holds two thin wedges far ahead and behind (apex near x = +-6.70 m): rotating
    about them is the limit of sideways driving. ROVER_MODEL.md section 4 omits them."""
    from kinematics import admissible

    assert admissible("general_ackermann", [[10.0, 0.0], [-10.0, 0.0]]).all()
    assert not admissible("general_ackermann", [[6.0, 0.0], [10.0, 1.0]]).any()
    assert not admissible("outer_ackermann", [[10.0, 0.0]]).any()


def test_car_like_minimum_radius_and_straight_rear_wheels():
    from kinematics import admissible

    y_min = LY + 2 * LX / math.tan(math.radians(33.662))
    assert y_min == pytest.approx(1.3026, abs=3e-4)
    assert admissible("car_like", [[-LX, y_min + 1e-6], [-LX, -y_min - 1e-6]]).all()
    assert not admissible("car_like", [[-LX, y_min - 1e-3], [0.0, 2.0]]).any()
    wz, radius = 0.1, 2.0  # ICR (-LX, 2.0): the body centre also slides left at wz * LX
    sol = solve("car_like", [wz * radius, wz * LX, wz], current_steer=np.full(4, 0.2))
    assert sol.admissible[0]
    np.testing.assert_allclose(sol.steer[0][2:], 0.0, atol=1e-12)
    # A (vx, wz) command with vy = 0 is moved onto the rear axle with vx and wz kept.
    sol = solve("car_like", [wz * radius, 0.0, wz])
    assert not sol.admissible[0]
    np.testing.assert_allclose(sol.twist[0], [wz * radius, wz * LX, wz], atol=1e-12)


def test_pure_yaw_in_symmetric_mode_becomes_a_forward_arc_at_minimum_radius():
    sol = solve("symmetric_ackermann", [0.0, 0.0, 0.3])
    assert not sol.admissible[0]
    np.testing.assert_allclose(sol.icr[0], [0.0, 0.7621], atol=2e-4)
    assert sol.twist[0][2] == pytest.approx(0.3)
    assert sol.twist[0][0] > 0
    sol = solve("car_like", [0.0, 0.0, -0.3])
    np.testing.assert_allclose(sol.icr[0], [-LX, -1.3026], atol=3e-4)
    assert sol.twist[0][0] > 0, "a pure yaw request must not drive backwards"


@pytest.mark.parametrize("heading", [2e-5, -1e-4, 3e-4])
def test_car_like_translation_a_hair_off_straight_is_projected(heading):
    """Car-like translates straight only: a heading of a fraction of a milliradian is not
    admissible (the tolerance is 1e-7 rad, not its square root). The paper's projection makes
    it straight; the twist projection's answer lies in the mode's set (a twist the solver
    then takes unchanged)."""
    speed = 0.02
    command = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
    paper = solve("car_like", command)
    assert not paper.admissible[0]
    assert paper.twist[0][1] == 0.0 and paper.twist[0][2] == 0.0 and paper.twist[0][0] > 0.0
    np.testing.assert_allclose(paper.steer[0], 0.0, atol=1e-12)
    twist = solve("car_like", command, policy="twist")
    assert not twist.admissible[0]
    assert solve("car_like", twist.twist[0], policy="twist").admissible[0]


def test_car_like_zero_speed_yaw_never_explodes():
    """The reference code turns vx = 0 into vx = 1e9 in car-like mode."""
    sol = solve("car_like", [0.0, 0.0, 1.0])
    assert np.all(np.abs(sol.wheel_speed) <= G.max_wheel_speed + 1e-12)
    assert np.all(np.isfinite(sol.twist))


def test_zero_command_holds_the_steering():
    held = np.array([0.3, -0.2, 0.1, -0.5])
    for mode in DRIVE_MODES:
        sol = solve(mode, [0.0, 0.0, 0.0], current_steer=held)
        np.testing.assert_allclose(sol.steer[0], held)
        assert np.all(sol.wheel_speed == 0) and sol.admissible[0]
        assert np.all(np.isnan(sol.icr[0]))


def test_icr_on_a_wheel_keeps_that_wheels_angle():
    wz = 0.2
    x, y = LX, LY  # FL's contact point, in S+ (it is an octagon vertex)
    held = np.array([0.25, 0.0, 0.0, 0.0])
    sol = solve("general_ackermann", [wz * y, -wz * x, wz], current_steer=held)
    assert sol.admissible[0]
    assert sol.steer[0][0] == pytest.approx(0.25) and sol.wheel_speed[0][0] == 0.0
    assert np.all(sol.wheel_speed[0][1:] != 0.0)


def test_desaturation_scales_all_wheels_and_the_twist_by_one_factor():
    fast = solve("symmetric_ackermann", [3.0, 0.0, 2.0])
    slow = solve("symmetric_ackermann", [0.03, 0.0, 0.02])
    assert fast.scale[0] < 1.0
    assert np.max(np.abs(fast.wheel_speed)) == pytest.approx(G.max_wheel_speed)
    np.testing.assert_allclose(fast.steer, slow.steer, atol=1e-12)
    np.testing.assert_allclose(fast.icr, slow.icr, atol=1e-12)
    np.testing.assert_allclose(fast.twist[0] / fast.twist[0][2], [1.5, 0.0, 1.0])


def test_in_place_mode_ignores_translation():
    sol = solve("in_place", [0.3, 0.1, 0.0])
    assert not sol.admissible[0]
    np.testing.assert_allclose(sol.twist[0], 0.0)


def test_parallel_mode_clamps_heading_into_its_bands():
    beta = math.radians(50.0)
    sol = solve("parallel", [math.cos(beta), math.sin(beta), 0.0])
    achieved = math.degrees(math.atan2(sol.twist[0][1], sol.twist[0][0]))
    assert achieved == pytest.approx(33.662, abs=1e-3)
    sol = solve("parallel", [0.1 * math.cos(math.radians(89)), 0.1 * math.sin(math.radians(89)), 0.0])
    assert sol.admissible[0]
    sol = solve("parallel", [math.cos(math.radians(80)), math.sin(math.radians(80)), 0.0])
    achieved = math.degrees(math.atan2(sol.twist[0][1], sol.twist[0][0]))
    assert achieved == pytest.approx(88.0, abs=1e-6)


def test_the_numpy_oracle_puts_a_velocity_a_hair_below_the_low_limit_at_the_limit_rolling_forwards():
    from tests.kinematics.numpy_ik import steer_for_velocity

    low = G.steer_limits[2, 0]  # RL: -33.66 deg
    angles = np.array([low - 1e-9, low + 1e-9, low - 1e-9 + np.pi])
    velocity = np.zeros((3, 4, 2))
    velocity[:, :, 0] = 0.1 * np.cos(angles)[:, None]
    velocity[:, :, 1] = 0.1 * np.sin(angles)[:, None]
    steer, speed = steer_for_velocity(velocity, G, np.zeros((3, 4)))
    np.testing.assert_allclose(steer[:, 2], low, atol=1e-8)
    assert speed[0, 2] > 0 and speed[1, 2] > 0 and speed[2, 2] < 0


def _icr_command(x, y, wz=0.1):
    return [wz * y, -wz * x, wz]


def test_outer_projection_never_lands_below_the_wedge_apex():
    """The reference code's outer projection can land outside the wedge below its apex."""
    from kinematics import admissible

    for x, y in [(0.0, 0.5), (0.3, 0.6), (-0.2, 0.1), (0.0, -0.3)]:
        sol = solve("outer_ackermann", _icr_command(x, y))
        assert admissible("outer_ackermann", sol.icr).all(), (x, y, sol.icr)
    np.testing.assert_allclose(solve("outer_ackermann", _icr_command(0.0, 0.5)).icr[0], [0.0, 0.7621], atol=2e-4)


def test_general_mode_picks_the_truly_nearest_region():
    """The reference code compares a distance along the boundary with a Euclidean one."""
    near_centre = solve("general_ackermann", _icr_command(0.0, 0.45))
    assert near_centre.region[0] == Region.INNER
    np.testing.assert_allclose(near_centre.icr[0], [0.0, 0.2341], atol=2e-4)
    near_wedge = solve("general_ackermann", _icr_command(0.0, 0.52))
    assert near_wedge.region[0] == Region.OUTER_LEFT
    np.testing.assert_allclose(near_wedge.icr[0], [0.0, 0.7621], atol=2e-4)


def test_twist_policy_keeps_more_speed_than_the_paper_policy():
    command = np.array([0.0, 0.0, 0.4])  # pure yaw in symmetric mode
    paper = solve("symmetric_ackermann", command, policy="paper")
    nearest = solve("symmetric_ackermann", command, policy="twist")
    weight = np.array([1.0, 1.0, G.wheel_centre_radius])
    assert np.linalg.norm((nearest.twist[0] - command) * weight) < np.linalg.norm((paper.twist[0] - command) * weight)
    assert nearest.admissible[0] == paper.admissible[0] == False  # noqa: E712


def test_a_rejected_command_leaves_its_inputs_untouched():
    command = np.array([[0.0, 0.0, 0.3]])
    steer = np.array([0.1, 0.2, 0.3, 0.4])
    before = command.copy(), steer.copy()
    solve("car_like", command, current_steer=steer)
    np.testing.assert_array_equal(command, before[0])
    np.testing.assert_array_equal(steer, before[1])


def test_mirror_ties_resolve_the_same_way_in_the_single_and_batched_paths():
    """An ICR on the y axis is equally far from mirror-image points of the central region."""
    for command in ([-2.0, 0.0, -0.25], [2.0, 0.0, 0.25], [0.0, 0.0, 0.3], [0.0, 0.0, -0.3]):
        for mode in ("inner_ackermann", "symmetric_ackermann", "car_like", "general_ackermann"):
            one = solve(mode, command)
            batch = solve(mode, [command, command])
            np.testing.assert_allclose(one.twist[0], batch.twist[0], atol=1e-12)
            np.testing.assert_allclose(batch.twist[0], batch.twist[1], atol=1e-12)
    inner = solve("inner_ackermann", [-2.0, 0.0, -0.25])
    assert inner.icr[0][0] > 0, "ties go to the ICR ahead"
