"""SimWorld: determinism, the bogie differential, limits, robustness, sensors."""

import math

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from description.terrain import HeightfieldTerrain, InclineTerrain
from sim.sensors import SensorConfig
from sim.world import DT, HEIGHTFIELD_SOLVER_ITERATIONS, SOLVER_ITERATIONS, SimConfig, SimWorld

#: Slack on the steering range the physics may show at the limit stop [rad].
LIMIT_SLACK = 0.01


def _schedule(world: SimWorld) -> list[np.ndarray]:
    """A fixed command schedule with changes at fixed step indices; returns a trace."""
    trace = []
    plan = {0: (np.full(4, 0.3), np.full(4, 2.0)), 120: (np.full(4, -0.2), np.full(4, 3.0)), 300: (np.zeros(4), np.zeros(4))}
    for step in range(420):
        if step in plan:
            world.command(*plan[step])
        world.step()
        if step % 30 == 0:
            truth = world.truth()
            reading = world.sensors()
            trace.append(np.concatenate([truth.position, truth.twist_body, reading.steer, reading.wheel_angle, world.slip]))
    return trace


def test_same_commands_at_same_steps_give_identical_results_fresh_and_after_reset():
    config = SimConfig(
        terrain=InclineTerrain(math.radians(10.0)), soil="A", sensors=SensorConfig(steer_noise=0.002, wheel_noise=0.002)
    )
    with SimWorld(config) as first, SimWorld(config) as second:
        a = _schedule(first)
        b = _schedule(second)
        first.reset()
        c = _schedule(first)
    for x, y, z in zip(a, b, c, strict=False):
        assert np.array_equal(x, y)
        assert np.array_equal(x, z)
    assert np.linalg.norm(a[-1][:2] - a[0][:2]) > 0.1  # it did move


def test_bogie_is_a_differential(make_world):
    world = make_world()
    lift = world.joint_index["fl_wheel_joint"]
    for _ in range(240):
        # Lift the front-left wheel off the ground (its share of the weight is 11.7 N).
        p.applyExternalForce(world.rover_id, lift, (0, 0, 15.0), (0, 0, 0), p.LINK_FRAME, physicsClientId=world.client)
        world.step()
    left, right = world.joint_truth()["bogie"]
    assert abs(left) > 1e-3
    assert right == pytest.approx(-left, rel=0.05)


def test_rover_stands_level_with_equal_wheel_loads_on_flat_ground(make_world):
    world = make_world(soil="B")
    world.step(60)
    normal = world.joint_truth()["normal_force"]
    weight = (1.61 + 2 * 1.58) * 9.81
    assert np.sum(normal) == pytest.approx(weight, rel=0.02)
    np.testing.assert_allclose(normal, weight / 4, rtol=0.05)


def test_steering_goals_beyond_the_limits_are_clamped_and_the_joints_stay_inside(make_world):
    world = make_world()
    limits = world.geometry.steer_limits
    for goal in (np.full(4, 3.0), np.full(4, -3.0)):
        world.command(goal, np.full(4, 1.0))
        world.step(480)
        steer = world.joint_truth()["steer"]
        assert np.all(steer >= limits[:, 0] - LIMIT_SLACK) and np.all(steer <= limits[:, 1] + LIMIT_SLACK)
        # Each wheel reached the end of its range the goal points to.
        np.testing.assert_allclose(steer, limits[:, 1] if goal[0] > 0 else limits[:, 0], atol=0.02)
    assert world.clamped_commands == 2


def test_extreme_and_rapidly_changing_commands_never_blow_up(make_world):
    world = make_world(terrain=HeightfieldTerrain(seed=4, size=96, rms_height=0.03), soil="A")
    limits = world.geometry.steer_limits
    cap = world.geometry.max_wheel_speed
    rng = np.random.default_rng(7)
    for tick in range(600):
        if tick % 2:
            steer = np.where(rng.random(4) < 0.5, limits[:, 0], limits[:, 1]) * 5.0
            speed = rng.choice([-1e6, 1e6, 0.0], size=4)
        else:
            steer = rng.uniform(-4, 4, 4)
            speed = rng.uniform(-50, 50, 4)
        world.command(steer, speed)
        world.step(2)
        truth = world.truth()
        assert np.all(np.isfinite(truth.position)) and np.all(np.isfinite(truth.twist_body))
        assert np.linalg.norm(truth.velocity_world) < 3.0  # the servo caps bound it near 0.4 m/s
    steer = world.joint_truth()["steer"]
    assert np.all(steer >= limits[:, 0] - LIMIT_SLACK) and np.all(steer <= limits[:, 1] + LIMIT_SLACK)
    assert np.all(np.abs(world.joint_truth()["wheel_rate"]) <= cap * 1.05)


def test_non_finite_or_misshapen_commands_raise_and_change_nothing(make_world):
    world = make_world()
    world.command(np.zeros(4), np.full(4, 1.0))
    with pytest.raises(ValueError, match="finite"):
        world.command(np.zeros(4), [1.0, math.nan, 1.0, 1.0])
    with pytest.raises(ValueError, match="4 values"):
        world.command(np.zeros(3), np.zeros(4))
    np.testing.assert_array_equal(world.wheel_speed_goal, np.full(4, 1.0))


def test_hard_ground_has_no_slip_and_encoders_follow_the_wheel(make_world):
    world = make_world(terrain=InclineTerrain(math.radians(15.0)), sensors=SensorConfig.ideal())
    world.command(np.zeros(4), np.full(4, 3.0))
    world.step(240)
    start_truth, start = world.truth().position, world.sensors().wheel_angle
    world.step(480)
    travelled = np.linalg.norm(world.truth().position - start_truth)
    rolled = np.mean(world.sensors().wheel_angle - start) * world.geometry.wheel_radius
    assert np.all(world.slip == 0.0)
    assert travelled == pytest.approx(rolled, rel=0.01)


def test_loose_soil_encoders_overstate_the_distance(make_world):
    world = make_world(terrain=InclineTerrain(math.radians(15.0)), soil="A", sensors=SensorConfig.ideal())
    world.command(np.zeros(4), np.full(4, 3.0))
    world.step(240)
    start_truth, start = world.truth().position, world.sensors().wheel_angle
    world.step(480)
    travelled = np.linalg.norm(world.truth().position - start_truth)
    rolled = np.mean(world.sensors().wheel_angle - start) * world.geometry.wheel_radius
    # The encoder reports the commanded rotation; the body made only (1 - s) of it.
    assert rolled == pytest.approx(3.0 * 2.0 * world.geometry.wheel_radius, rel=0.02)
    assert travelled < 0.8 * rolled
    assert travelled == pytest.approx(rolled * (1.0 - float(np.mean(world.slip))), rel=0.05)


def test_wheels_held_on_a_steep_hard_incline_stay_put(make_world):
    world = make_world(terrain=InclineTerrain(math.radians(25.0), heading=math.radians(40.0)))
    start = world.truth().position
    world.step(480)
    assert np.linalg.norm(world.truth().position - start) < 0.005


def test_reset_puts_the_rover_at_the_pose_on_the_incline(make_world):
    terrain = InclineTerrain(math.radians(20.0), heading=math.radians(90.0))
    world = make_world(terrain=terrain)
    world.reset((1.0, -0.5, 0.7))
    pose = world.truth().pose
    assert (pose.x, pose.y) == pytest.approx((1.0, -0.5), abs=0.01)
    assert pose.yaw == pytest.approx(0.7, abs=0.02)
    assert world.time == 0.0 and world.step_index == 0
    np.testing.assert_array_equal(world.sensors().wheel_angle, np.zeros(4))


#: The SimWorld attributes that hold one value per wheel (or the slip model's filtered inputs):
#: what a reset must build anew.
PER_WHEEL_STATE = ("_slip", "_normal_force", "_encoder_angle", "_encoder_rate", "_last_wheel_q", "_speed_goal",
                   "_steer_goal", "_torque", "_contact_xy")


def test_a_reset_rebuilds_every_per_wheel_state_so_a_non_finite_world_comes_back(make_world):
    world = make_world(soil="tephra")
    for name in PER_WHEEL_STATE:
        value = getattr(world, name)
        setattr(world, name, np.full(np.shape(value), math.nan))
    world._drive_force = math.nan
    world._traction_ratio = math.nan
    world._torque_cap = [math.nan] * 4
    world.reset()
    world.command(np.zeros(4), np.full(4, 3.0))
    world.step(240)
    reading, truth, joints = world.sensors(), world.truth(), world.joint_truth()
    assert np.all(np.isfinite(reading.wheel_angle)) and np.all(np.isfinite(reading.wheel_rate))
    assert np.all(np.isfinite(joints["slip"])) and np.all(np.isfinite(joints["normal_force"]))
    assert truth.position[0] > 0.1  # it drives


def test_a_reset_pose_beyond_the_terrains_extent_is_refused_naming_the_bound(make_world):
    world = make_world()
    with pytest.raises(ValueError, match=r"x must be within ±50 m, the terrain's extent, got 1000 m"):
        world.reset((1000.0, 0.0, 0.0))
    heightfield = make_world(terrain=HeightfieldTerrain(), settle_time=0.0)
    extent = heightfield.config.pose_extent
    assert 5.0 < extent < HeightfieldTerrain().extent / 2.0  # the whole rover on the field
    with pytest.raises(ValueError, match=rf"y must be within ±{extent:g} m"):
        heightfield.reset((0.0, -extent - 0.01, 0.0))
    with pytest.raises(ValueError, match="x must be within"):
        SimConfig(start_pose=(60.0, 0.0, 0.0))
    world.reset((49.0, -49.0, 1.0))  # inside: placed there
    assert world.truth().pose.x == pytest.approx(49.0, abs=0.01)


def test_sensor_readings_are_quantised_to_xm430_ticks(make_world):
    world = make_world()
    world.command(np.full(4, 0.123456), np.full(4, 1.0))
    world.step(240)
    reading = world.sensors()
    tick = 2 * math.pi / 4096
    for values in (reading.steer, reading.wheel_angle):
        np.testing.assert_allclose(values / tick, np.round(values / tick), atol=1e-9)
    np.testing.assert_allclose(reading.steer, 0.123456, atol=tick)
    assert reading.stamp == pytest.approx(240 * DT)


def test_sensor_noise_and_steer_offset_are_applied_and_seeded(make_world):
    config = SensorConfig(steer_noise=0.01, steer_offset=(0.05, 0.0, 0.0, 0.0), seed=3)
    worlds = [make_world(sensors=config), make_world(sensors=config)]
    readings = [[w.sensors().steer for _ in range(50)] for w in worlds]
    np.testing.assert_array_equal(readings[0], readings[1])
    steer = np.array(readings[0])
    assert np.std(steer[:, 1]) == pytest.approx(0.01, rel=0.3)
    assert np.mean(steer[:, 0]) == pytest.approx(0.05, abs=0.005)


def test_config_errors_name_the_problem():
    with pytest.raises(ValueError, match="soil must be one of"):
        SimConfig(soil="mud")
    with pytest.raises(ValueError, match="setup A uses low_grousers"):
        SimConfig(soil="A", wheel_set="high_grousers")
    with pytest.raises(ValueError, match="pose"):
        SimConfig(start_pose=(0.0, math.inf, 0.0))
    with pytest.raises(ValueError, match="slope"):
        InclineTerrain(math.radians(35.0))


def test_the_solver_runs_the_terrains_iterations_unless_the_config_names_them(make_world):
    heightfield = HeightfieldTerrain(seed=1, size=32)
    cases = (
        ({}, SOLVER_ITERATIONS),
        ({"terrain": InclineTerrain(math.radians(10.0))}, SOLVER_ITERATIONS),
        ({"terrain": heightfield}, HEIGHTFIELD_SOLVER_ITERATIONS),
        ({"terrain": heightfield, "solver_iterations": 50}, 50),
        ({"solver_iterations": 20}, 20),
    )
    for kwargs, expected in cases:
        world = make_world(settle_time=0.0, **kwargs)
        assert p.getPhysicsEngineParameters(physicsClientId=world.client)["numSolverIterations"] == expected
    assert HEIGHTFIELD_SOLVER_ITERATIONS < SOLVER_ITERATIONS
    with pytest.raises(ValueError, match="solver_iterations must be an int in"):
        SimConfig(solver_iterations=4)


_finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
_command = st.tuples(st.lists(_finite, min_size=4, max_size=4), st.lists(_finite, min_size=4, max_size=4))


@settings(max_examples=12, deadline=None)
@given(commands=st.lists(_command, min_size=1, max_size=12), soil=st.sampled_from(["hard", "A", "B"]))
def test_any_finite_command_sequence_keeps_the_physics_sane(commands, soil):
    with SimWorld(SimConfig(soil=soil, settle_time=0.1)) as world:
        limits = world.geometry.steer_limits
        for steer, speed in commands:
            world.command(steer, speed)
            world.step(12)
            truth = world.truth()
            assert np.all(np.isfinite(truth.position)) and np.linalg.norm(truth.velocity_world) < 3.0
            measured = world.joint_truth()["steer"]
            assert np.all(measured >= limits[:, 0] - LIMIT_SLACK) and np.all(measured <= limits[:, 1] + LIMIT_SLACK)
            assert np.all((world.slip >= 0.0) & (world.slip < 1.0))
