"""The soil table and slip model, and the terrains' PyBullet bodies against their own heights and
normals (PyBullet's ray casts)."""

import math

import numpy as np
import pybullet as p
import pytest

from description.robot import WHEEL_WIDTH
from description.terrain import HeightfieldTerrain, InclineTerrain
from sim.soils import (
    GROUSERS,
    MAX_SLIP,
    SETUPS,
    SOILS,
    SlipModel,
    StrengthField,
    janosi_hanamoto,
    resolve_ground,
)
from sim.terrain import build_terrain


def test_every_loose_soil_parameter_has_a_source():
    for soil in SOILS.values():
        if soil.deformable:
            for name in ("cohesion", "friction_angle", "shear_modulus", "sinkage", "rolling_resistance", "strength_cv"):
                assert soil.sources.get(name), f"{soil.name}.{name} has no source"
    assert set(SETUPS) == {"A", "B"} and {w for _, w in SETUPS.values()} == set(GROUSERS)


def test_janosi_hanamoto_is_zero_at_no_slip_monotonic_and_inverted_by_the_model():
    s = np.linspace(0.0, 1.0, 201)
    ratio = janosi_hanamoto(s, contact_length=0.04, shear_modulus=0.015)
    assert ratio[0] == 0.0
    assert np.all(np.diff(ratio) > 0)
    # Closed form at s = 1: 1 - (K/L)(1 - exp(-L/K)).
    assert ratio[-1] == pytest.approx(1 - (0.015 / 0.04) * (1 - math.exp(-0.04 / 0.015)))
    model = SlipModel(SOILS["eac1a"], "high_grousers", 0.093, WHEEL_WIDTH)
    probe = np.array([0.02, 0.1, 0.3, 0.6, 0.9])
    table = janosi_hanamoto(probe, model.contact_length, SOILS["eac1a"].shear_modulus)
    np.testing.assert_allclose(model.slip(table), probe, atol=1e-3)
    assert model.slip(np.array([5.0]))[0] == MAX_SLIP


def test_traction_ratio_counts_driving_force_only_and_grows_with_it():
    model = SlipModel(SOILS["tephra"], "low_grousers", 0.085, WHEEL_WIDTH)
    normal = np.full(4, 11.7)
    idle = model.traction_ratio(0.0, normal)
    assert idle == pytest.approx(SOILS["tephra"].rolling_resistance / math.tan(SOILS["tephra"].friction_angle))
    assert model.traction_ratio(-20.0, normal) == idle  # braking counts as no drive
    assert model.traction_ratio(10.0, normal) > model.traction_ratio(5.0, normal) > idle


def test_resolve_ground_maps_setups_and_refuses_unknown_names():
    assert resolve_ground("A") == (SOILS["tephra"], "low_grousers")
    assert resolve_ground("B") == (SOILS["eac1a"], "high_grousers")
    assert resolve_ground("eac1a", "low_grousers") == (SOILS["eac1a"], "low_grousers")
    with pytest.raises(ValueError, match="soil must be one of"):
        resolve_ground("sand")
    with pytest.raises(ValueError, match="wheel_set must be one of"):
        resolve_ground("hard", "no_grousers")


def test_strength_field_is_seeded_smooth_and_has_the_stated_spread():
    field = StrengthField(cv=0.08, length=0.15, seed=5)
    points = np.random.default_rng(0).uniform(-5, 5, (4000, 2))
    values = field(points)
    np.testing.assert_array_equal(values, StrengthField(0.08, 0.15, 5)(points))
    assert not np.array_equal(values, StrengthField(0.08, 0.15, 6)(points))
    assert np.mean(values) == pytest.approx(1.0, abs=0.01)
    assert np.std(values) == pytest.approx(0.08, rel=0.2)
    near = field(points + 0.005)
    # Smooth: 7 mm apart the values differ far less than across the field.
    assert np.std(near - values) < 0.25 * np.std(values)


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _ray_height(client, x, y):
    hit = p.rayTest((x, y, 5.0), (x, y, -5.0), physicsClientId=client)[0]
    return hit[3][2], np.array(hit[4])


def test_incline_height_and_normal_match_pybullet(client):
    terrain = InclineTerrain(math.radians(17.0), heading=math.radians(-30.0))
    build_terrain(terrain, client)
    for x, y in [(1.0, 0.0), (-2.0, 1.5), (0.3, -3.0)]:
        z, normal = _ray_height(client, x, y)
        assert z == pytest.approx(terrain.height(x, y), abs=1e-6)
        np.testing.assert_allclose(normal, terrain.normal(x, y), atol=1e-6)
    # The ground rises along the heading at tan(slope).
    assert terrain.height(math.cos(-math.pi / 6), math.sin(-math.pi / 6)) == pytest.approx(math.tan(math.radians(17.0)))


def test_heightfield_matches_pybullet_is_seeded_and_level_at_the_start(client):
    terrain = HeightfieldTerrain(seed=11, size=64, spacing=0.1, rms_height=0.04)
    build_terrain(terrain, client)
    rng = np.random.default_rng(2)
    for x, y in rng.uniform(-2.5, 2.5, (100, 2)):
        assert _ray_height(client, x, y)[0] == pytest.approx(terrain.height(x, y), abs=0.004)
    heights = terrain.heights()
    np.testing.assert_array_equal(heights, HeightfieldTerrain(seed=11, size=64, spacing=0.1, rms_height=0.04).heights())
    assert not np.array_equal(heights, HeightfieldTerrain(seed=12, size=64, spacing=0.1, rms_height=0.04).heights())
    assert terrain.height(0.0, 0.0) == 0.0 and terrain.height(0.5, -0.4) == 0.0
    assert np.std(heights) > 0.02


def test_a_terrain_that_is_not_a_description_terrain_is_refused(client):
    with pytest.raises(ValueError, match="terrain must be a FlatTerrain"):
        build_terrain("flat", client)
