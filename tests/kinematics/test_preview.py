"""kinematics.preview against closed forms: a symmetric-Ackermann arc's end pose, the minimum-radius
arc a pure yaw request becomes, the re-steer pause at the steering-rate cap, and properties over
random requests."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinematics import ControllerConfig, RoverGeometry, solve
from kinematics.preview import MAX_HORIZON, preview

G = RoverGeometry.archimede()
LX, LY = G.half_wheelbase, G.half_track
PERIOD = 0.01
#: Ramps so steep that the first tick reaches the target: the motion is the plain arc.
NO_RAMP = ControllerConfig(linear_accel=1e3, yaw_accel=1e3)
#: The symmetric-Ackermann minimum turning radius: the outer wedge's apex [m].
R_MIN_SYMMETRIC = LY + LX / math.tan(math.radians(33.66))


def arc_pose(radius: float, angle: float) -> np.ndarray:
    """(x, y, yaw) after turning `angle` [rad] about the ICR (0, radius) from the origin."""
    return np.array([radius * math.sin(angle), radius * (1.0 - math.cos(angle)), angle])


def steer_for(mode, twist):
    return solve(mode, np.asarray(twist, float), G).steer[0]


def test_symmetric_left_arc_R0_8_ends_on_the_closed_form_arc():
    twist = [0.2, 0.0, 0.25]  # ICR (0, 0.8): admissible, no projection
    p = preview("symmetric_ackermann", twist, G, steer_for("symmetric_ackermann", twist), config=NO_RAMP, horizon=3.0)
    assert p.resteer_s == 0.0 and p.reason == ""
    assert p.poses[-1, 0] == pytest.approx(3.0)
    np.testing.assert_allclose(p.poses[-1, 1:], arc_pose(0.8, 0.25 * 3.0), atol=1e-9)
    # Every sample lies on the circle about the ICR.
    np.testing.assert_allclose(np.hypot(p.poses[:, 1], p.poses[:, 2] - 0.8), 0.8, atol=1e-9)


def test_symmetric_arc_with_the_default_ramp_loses_half_the_ramp_time():
    twist = [0.2, 0.0, 0.25]
    p = preview("symmetric_ackermann", twist, G, steer_for("symmetric_ackermann", twist), horizon=3.0, period=PERIOD)
    ramp = max(0.2 / 1.0, 0.25 / 3.0)  # a straight line in twist space at the ramp limits [s]
    # The discrete ramp reaches its first step after one tick: within one tick of the continuous form.
    angle = 0.25 * (3.0 - ramp / 2.0)
    np.testing.assert_allclose(p.poses[-1, 1:], arc_pose(0.8, angle), atol=0.25 * PERIOD * 0.8 + 1e-9)


def test_pure_yaw_in_symmetric_ackermann_is_the_forward_arc_at_the_minimum_radius():
    p = preview("symmetric_ackermann", [0.0, 0.0, 0.3], G, np.zeros(4), horizon=3.0)
    assert p.twist[0] > 0.0, "a forward arc, not a spin"
    assert p.twist[2] == pytest.approx(0.3)
    assert p.twist[0] / p.twist[2] == pytest.approx(R_MIN_SYMMETRIC, abs=1e-4)
    moved = p.poses[p.poses[:, 0] > p.resteer_s]
    assert moved[-1, 1] > 0.1 and moved[-1, 2] > 0.0
    np.testing.assert_allclose(np.hypot(moved[:, 1], moved[:, 2] - R_MIN_SYMMETRIC), R_MIN_SYMMETRIC, atol=1e-4)


def test_resteer_pause_from_straight_wheels_is_the_slew_at_the_rate_cap_plus_confirm():
    config = ControllerConfig()
    twist = [0.2, 0.0, 0.25]  # ICR (0, 0.8): FL and RL turn furthest
    error = math.atan(LX / (0.8 - LY))
    p = preview("symmetric_ackermann", twist, G, np.zeros(4), horizon=3.0, period=PERIOD, config=config)
    # The steering is done once within steer_tolerance; confirm_time later the ramp starts.
    expected = (error - config.steer_tolerance) / G.max_steer_rate + config.confirm_time
    assert p.reason == "steering_jump"
    assert p.resteer_s == pytest.approx(expected, abs=2 * PERIOD)
    still = p.poses[p.poses[:, 0] <= p.resteer_s]
    assert len(still) > 1 and np.all(still[:, 1:] == 0.0), "the rover stands still during the pause"
    # After the pause it drives the same arc, shorter by the pause.
    no_ramp = preview("symmetric_ackermann", twist, G, np.zeros(4), horizon=3.0, period=PERIOD, config=NO_RAMP)
    np.testing.assert_allclose(
        no_ramp.poses[-1, 1:], arc_pose(0.8, 0.25 * (3.0 - no_ramp.resteer_s)), atol=0.25 * PERIOD + 1e-9
    )


def test_a_delayed_link_adds_its_round_trip_to_the_pause():
    twist = [0.2, 0.0, 0.25]
    direct = preview("symmetric_ackermann", twist, G, np.zeros(4), period=PERIOD)
    delayed = preview("symmetric_ackermann", twist, G, np.zeros(4), period=PERIOD, feedback_delay=2.0)
    assert delayed.resteer_s == pytest.approx(direct.resteer_s + 2.0, abs=2 * PERIOD)
    # The same arc after the pause: the end pose is the direct one's, two seconds less of it.
    shorter = preview("symmetric_ackermann", twist, G, np.zeros(4), period=PERIOD, horizon=1.0)
    np.testing.assert_allclose(delayed.poses[-1, 1:], shorter.poses[-1, 1:], atol=0.25 * 2 * PERIOD)


def test_a_mode_switch_while_driving_stops_re_steers_and_drives_the_new_mode():
    twist = [0.2, 0.0, 0.25]
    p = preview(
        "general_ackermann", twist, G, steer_for("symmetric_ackermann", twist), driving=twist,
        driving_mode="symmetric_ackermann",
    )
    assert p.reason == "mode_switch" and p.resteer_s > 0.0
    # Decelerating from 0.2 m/s at 1 m/s^2 first: the rover keeps moving a little into the pause.
    assert p.poses[1, 1] > 0.0


def test_driving_on_keeps_the_motion_without_a_pause():
    twist = [0.2, 0.0, 0.25]
    p = preview("symmetric_ackermann", twist, G, steer_for("symmetric_ackermann", twist), driving=twist, horizon=2.0)
    assert p.resteer_s == 0.0
    np.testing.assert_allclose(p.poses[-1, 1:], arc_pose(0.8, 0.25 * 2.0), atol=1e-9)


def test_zero_request_stands_still():
    p = preview("general_ackermann", [0.0, 0.0, 0.0], G, np.zeros(4))
    assert p.resteer_s == 0.0 and p.solution is None
    assert np.all(p.poses[:, 1:] == 0.0)
    assert p.poses[0, 0] == 0.0 and p.poses[-1, 0] == pytest.approx(3.0)


def test_saturated_request_is_desaturated_like_solve():
    twist = [0.0, 0.0, 1.0]  # in place at 1 rad/s: wheels at 4.97 rad/s > the 4.8 rad/s cap
    p = preview("in_place", twist, G, steer_for("in_place", twist), config=NO_RAMP)
    np.testing.assert_allclose(p.twist, solve("in_place", np.array(twist), G).twist[0], atol=1e-12)
    assert p.twist[2] < 1.0
    assert p.poses[-1, 3] == pytest.approx(math.remainder(p.twist[2] * 3.0, 2 * math.pi), abs=1e-9)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"twist": [0.1, float("nan"), 0.0]}, "twist"),
        ({"twist": [0.1, 0.0]}, "twist"),
        ({"steer": [0.0, 0.0, 0.0]}, "steer"),
        ({"horizon": 0.0}, "horizon"),
        ({"horizon": MAX_HORIZON + 1.0}, "horizon"),
        ({"mode": "warp"}, "mode"),
        ({"policy": "nearest"}, "policy"),
        ({"driving": [math.inf, 0.0, 0.0]}, "driving"),
        ({"feedback_delay": -0.1}, "feedback_delay"),
    ],
)
def test_bad_input_names_the_problem(kwargs, needle):
    args = {"mode": "general_ackermann", "twist": [0.1, 0.0, 0.0], "geometry": G, "steer": np.zeros(4), **kwargs}
    with pytest.raises(ValueError, match=needle):
        preview(**args)


finite = st.floats(-0.4, 0.4, allow_nan=False).map(lambda v: 0.0 if abs(v) < 1e-9 else v)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["general_ackermann", "outer_ackermann", "symmetric_ackermann", "parallel"]), finite, finite,
       st.floats(-1.0, 1.0).map(lambda v: 0.0 if abs(v) < 1e-9 else v))
def test_without_pause_or_ramp_the_preview_is_the_solved_twist_held(mode, vx, vy, wz):
    twist = np.array([vx, vy, wz])
    solved = solve(mode, twist, G)
    p = preview(mode, twist, G, solved.steer[0], config=NO_RAMP, horizon=2.0)
    np.testing.assert_allclose(p.twist, solved.twist[0], atol=1e-9)
    if p.resteer_s == 0.0:
        # The exact exponential of the held twist over the horizon.
        vx_, vy_, wz_ = solved.twist[0] * 2.0
        if abs(wz_) < 1e-9:
            expected = (vx_, vy_)
        else:
            expected = ((math.sin(wz_) * vx_ - (1 - math.cos(wz_)) * vy_) / wz_,
                        ((1 - math.cos(wz_)) * vx_ + math.sin(wz_) * vy_) / wz_)
        np.testing.assert_allclose(p.poses[-1, 1:3], expected, atol=1e-7)
    # Poses are continuous: no sample jumps further than the fastest motion allows.
    steps = np.hypot(np.diff(p.poses[:, 1]), np.diff(p.poses[:, 2]))
    assert np.all(steps <= 0.5 * np.diff(p.poses[:, 0]) + 1e-9)
