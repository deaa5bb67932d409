"""The robot description: one URDF per wheel set, generated from RoverGeometry, loadable by
yourdfpy (the viser scene), and matching the geometry it came from. PyBullet loading the same
file is tests/sim/test_sim_description.py."""

import math

import numpy as np
import pytest
import yourdfpy

from backend.interface import WHEEL_NAMES
from description.robot import LEG_DROP, WHEEL_SETS, generate_urdf, urdf_path
from kinematics import RoverGeometry
from kinematics.geometry import (
    ARCHIMEDE_BODY_MASS,
    ARCHIMEDE_LEG_MASS,
    ARCHIMEDE_SERVO_SPEED,
    ARCHIMEDE_SERVO_TORQUE,
)

WHEEL_SET_PARAMS = pytest.mark.parametrize("wheel_set", WHEEL_SETS)


@WHEEL_SET_PARAMS
def test_checked_in_urdf_is_what_the_generator_makes_from_the_geometry(wheel_set):
    generated = generate_urdf(RoverGeometry.archimede(wheel_set), name=f"archimede_{wheel_set}")
    assert urdf_path(wheel_set).read_text() == generated, "regenerate with `python -m description.robot`"


@WHEEL_SET_PARAMS
def test_yourdfpy_loads_it_and_wheel_frames_sit_on_the_geometry(wheel_set):
    geometry = RoverGeometry.archimede(wheel_set)
    robot = yourdfpy.URDF.load(str(urdf_path(wheel_set)))
    assert robot.base_link == "base_link"
    expected_joints = {f"{w}_{kind}_joint" for w in WHEEL_NAMES for kind in ("steer", "wheel")}
    expected_joints |= {"left_bogie_joint", "right_bogie_joint"}
    assert expected_joints <= set(robot.joint_map)
    for i, wheel in enumerate(WHEEL_NAMES):
        position = robot.get_transform(f"{wheel}_wheel_link", "base_link")[:3, 3]
        np.testing.assert_allclose(position[:2], geometry.wheel_positions[i], atol=1e-9)
        assert position[2] == pytest.approx(-LEG_DROP)
        # The steering axis passes through the wheel centre.
        steer_origin = robot.get_transform(f"{wheel}_steer_link", "base_link")[:3, 3]
        np.testing.assert_allclose(steer_origin[:2], geometry.wheel_positions[i], atol=1e-9)


@WHEEL_SET_PARAMS
def test_wheel_radius_limits_and_servo_caps_match_the_geometry(wheel_set):
    geometry = RoverGeometry.archimede(wheel_set)
    robot = yourdfpy.URDF.load(str(urdf_path(wheel_set)))
    for i, wheel in enumerate(WHEEL_NAMES):
        link = robot.link_map[f"{wheel}_wheel_link"]
        assert link.visuals[0].geometry.cylinder.radius == pytest.approx(geometry.wheel_radius)
        assert link.collisions[0].geometry.sphere.radius == pytest.approx(geometry.wheel_radius)
        steer = robot.joint_map[f"{wheel}_steer_joint"]
        assert steer.type == "revolute"
        np.testing.assert_allclose(steer.axis, [0, 0, 1])
        assert (steer.limit.lower, steer.limit.upper) == pytest.approx(tuple(geometry.steer_limits[i]), abs=1e-7)
        assert steer.limit.effort == pytest.approx(ARCHIMEDE_SERVO_TORQUE)
        assert steer.limit.velocity == pytest.approx(ARCHIMEDE_SERVO_SPEED)
        drive = robot.joint_map[f"{wheel}_wheel_joint"]
        assert drive.type == "continuous"
        np.testing.assert_allclose(drive.axis, [0, 1, 0])
    # The asymmetric ranges: FL and RR reach -92 deg, FR and RL +92 deg.
    assert math.degrees(robot.joint_map["fl_steer_joint"].limit.lower) == pytest.approx(-92.0, abs=0.01)
    assert math.degrees(robot.joint_map["fr_steer_joint"].limit.upper) == pytest.approx(92.0, abs=0.01)


@WHEEL_SET_PARAMS
def test_masses_are_the_papers(wheel_set):
    robot = yourdfpy.URDF.load(str(urdf_path(wheel_set)))
    mass = {name: link.inertial.mass for name, link in robot.link_map.items()}
    assert mass["base_link"] == pytest.approx(ARCHIMEDE_BODY_MASS)
    for side, wheels in (("left", ("fl", "rl")), ("right", ("fr", "rr"))):
        leg = mass[f"{side}_leg"] + sum(mass[f"{w}_steer_link"] + mass[f"{w}_wheel_link"] for w in wheels)
        assert leg == pytest.approx(ARCHIMEDE_LEG_MASS)


def test_unknown_wheel_set_is_refused_by_name():
    with pytest.raises(ValueError, match="wheel_set must be one of"):
        urdf_path("medium_grousers")


def test_generator_refuses_a_non_rectangular_layout():
    geometry = RoverGeometry(
        wheel_positions=np.array([[0.4, 0.2], [0.3, -0.2], [-0.3, 0.2], [-0.3, -0.2]]),
        wheel_radius=0.1,
        steer_limits=RoverGeometry.archimede().steer_limits,
        max_wheel_speed=4.8,
        max_steer_rate=4.8,
    )
    with pytest.raises(ValueError, match="rectangle"):
        generate_urdf(geometry)
