"""The terrain specs without PyBullet: building them by name, the incline's orientation, and
a heightfield rebuilt from its description (what the viewer draws). Their PyBullet bodies are
checked against PyBullet's ray casts in tests/sim/test_sim_soils_terrain.py."""

import math
import subprocess
import sys

import numpy as np
import pytest

from description.terrain import FlatTerrain, HeightfieldTerrain, InclineTerrain, make_terrain
from kinematics.rotations import matrix_from_quat


def test_make_terrain_by_name():
    assert make_terrain("flat") == FlatTerrain()
    assert make_terrain("incline", slope_deg=10, heading_deg=90) == InclineTerrain(math.radians(10), math.radians(90))
    assert make_terrain("heightfield", seed=3) == HeightfieldTerrain(seed=3)
    with pytest.raises(ValueError, match="terrain must be one of"):
        make_terrain("stairs")
    with pytest.raises(ValueError, match="size"):
        HeightfieldTerrain(size=8)


def test_heightfield_description_rebuilds_the_same_heights():
    terrain = HeightfieldTerrain(seed=5, size=48, spacing=0.08, rms_height=0.03, correlation_length=0.3, flat_radius=0.4)
    description = terrain.describe()
    assert description["flat_radius_m"] == 0.4
    rebuilt = HeightfieldTerrain.from_description(description)
    assert rebuilt == terrain
    np.testing.assert_array_equal(rebuilt.heights(), terrain.heights())
    # The pad radius changes the heights, so a viewer that dropped it would draw another ground.
    assert not np.array_equal(HeightfieldTerrain(seed=5, size=48, spacing=0.08, rms_height=0.03,
                                                 correlation_length=0.3).heights(), terrain.heights())
    with pytest.raises(ValueError, match="not a heightfield"):
        HeightfieldTerrain.from_description({"kind": "flat"})


@pytest.mark.parametrize(("slope_deg", "heading_deg"), [(0.0, 0.0), (17.0, -30.0), (30.0, 135.0)])
def test_incline_orientation_turns_world_z_into_the_plane_normal(slope_deg, heading_deg):
    terrain = InclineTerrain(math.radians(slope_deg), heading=math.radians(heading_deg))
    rotation = matrix_from_quat(terrain.orientation())
    np.testing.assert_allclose(rotation[:, 2], terrain.normal(0.3, -1.2), atol=1e-12)
    # Its x axis points up the slope, along the heading.
    np.testing.assert_allclose(rotation[:, 0], terrain.uphill, atol=1e-12)


def test_the_description_floor_loads_no_pybullet():
    code = "import description.robot, description.terrain, sys; assert 'pybullet' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
