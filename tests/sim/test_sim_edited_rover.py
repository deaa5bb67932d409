"""An edited rover in the simulation: SimWorld loads the URDF generated from the edited
geometry (the file the scene shows too), with its wheel positions and steering limits."""

import numpy as np
import pybullet as p
import pytest

from backend.interface import WHEEL_NAMES
from description.robot import generate_urdf
from kinematics import RoverGeometry
from sim.world import SimConfig, SimWorld


def edited() -> RoverGeometry:
    return RoverGeometry.from_dimensions(
        wheelbase=1.0, track=0.6, wheel_radius=0.085, steer_limits=np.radians([[-45.0, 45.0]] * 4), name="edited"
    )


def test_the_world_has_the_edited_wheels_and_limits(tmp_path):
    geometry = edited()
    urdf = tmp_path / "edited.urdf"
    urdf.write_text(generate_urdf(geometry))
    with SimWorld(SimConfig(geometry=geometry, urdf=str(urdf), settle_time=0.0)) as world:
        assert world.geometry is geometry
        cid, robot = world.client, world.rover_id
        base, orientation = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
        rotation = np.array(p.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        for i, wheel in enumerate(WHEEL_NAMES):
            joint = world.joint_index[f"{wheel}_steer_joint"]
            info = p.getJointInfo(robot, joint, physicsClientId=cid)
            assert (info[8], info[9]) == pytest.approx((-np.pi / 4, np.pi / 4), abs=1e-7)
            # The steering axis, in the body frame, stands over the edited wheel position.
            world_point = np.array(p.getLinkState(robot, joint, physicsClientId=cid)[4])
            body_point = rotation.T @ (world_point - np.array(base))
            assert body_point[:2] == pytest.approx(geometry.wheel_positions[i], abs=2e-3)


def test_geometry_and_urdf_go_together():
    with pytest.raises(ValueError, match="go together"):
        SimConfig(geometry=edited())
    with pytest.raises(ValueError, match="go together"):
        SimConfig(urdf="somewhere.urdf")
