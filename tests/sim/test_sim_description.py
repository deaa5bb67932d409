"""PyBullet loads the robot description's URDF (description.robot), the file the viser scene
shows, with the geometry's limits and the paper's masses."""

import pybullet as p
import pytest

from backend.interface import WHEEL_NAMES
from description.robot import urdf_path
from kinematics import RoverGeometry
from kinematics.geometry import ARCHIMEDE_BODY_MASS, ARCHIMEDE_LEG_MASS, ARCHIMEDE_SERVO_TORQUE


def test_pybullet_loads_the_same_file_with_the_limits():
    client = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(urdf_path()), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        info = {
            p.getJointInfo(robot, i, physicsClientId=client)[1].decode(): p.getJointInfo(robot, i, physicsClientId=client)
            for i in range(p.getNumJoints(robot, physicsClientId=client))
        }
        geometry = RoverGeometry.archimede()
        for i, wheel in enumerate(WHEEL_NAMES):
            joint = info[f"{wheel}_steer_joint"]
            assert (joint[8], joint[9]) == pytest.approx(tuple(geometry.steer_limits[i]), abs=1e-7)
            assert joint[10] == pytest.approx(ARCHIMEDE_SERVO_TORQUE)
        total = sum(p.getDynamicsInfo(robot, i, physicsClientId=client)[0] for i in range(-1, len(info)))
        assert total == pytest.approx(ARCHIMEDE_BODY_MASS + 2 * ARCHIMEDE_LEG_MASS)
    finally:
        p.disconnect(physicsClientId=client)
