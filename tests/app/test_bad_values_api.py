"""Bad values that would break the physics are refused over the API (issue 20): a soil value
beyond the soil model's bounds, a reset pose beyond the terrain's extent. Real servers; each
refusal is a 422 naming the field or the bound, and the simulation keeps running unharmed.
The geometry's bounds (app.whatif) are checked here to be ones the simulator can run."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.whatif import HALF_LENGTH_MAX, HALF_LENGTH_MIN, STEER_BOUND_DEG, whatif_geometry
from description.robot import generate_urdf
from description.terrain import PLANE_EXTENT, HeightfieldTerrain, InclineTerrain
from kinematics import RoverGeometry
from sim.soil_file import soil_values
from sim.soils import SOIL_PARAMETERS, SOILS
from sim.world import SimConfig, SimWorld

#: A soil the simulation can take, and the values that broke it on main.
GOOD_SOIL = {**soil_values(SOILS["tephra"]), "name": "lab"}


def _healthy(state: dict) -> bool:
    return state["backend"]["healthy"] and state["truth_pose"] is not None and all(
        math.isfinite(w["angle"]) for w in state["wheels"]
    )


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("variability_length", 1e-310, "variability_length"),  # the physics went NaN on main
        ("shear_modulus", 1e-310, "shear_modulus"),
        ("sinkage", 1e-300, "sinkage"),
        ("friction_angle", math.pi / 2, "friction_angle"),
        ("friction_angle", 1e-300, "friction_angle"),
        ("contact_friction", 5e-324, "contact_friction"),
    ],
)
def test_a_soil_value_that_breaks_the_physics_is_a_422_naming_the_field(srv, field, value, named):
    before = srv.state()
    with srv.client() as http:
        answer = http.put("api/sim/soil", json={**GOOD_SOIL, field: value})
    assert answer.status_code == 422, answer.text
    assert named in answer.text
    after = srv.wait_state(_healthy)
    assert after["backend"]["details"]["soil"] == before["backend"]["details"]["soil"]


def test_the_soil_models_bounds_are_the_apis(srv):
    """One home: the schema states SOIL_PARAMETERS' bounds, as the library checks them."""
    with srv.client() as http:
        schema = http.get("openapi.json").json()["components"]["schemas"]["SoilIn"]["properties"]
    for name, bound in SOIL_PARAMETERS.items():
        low = schema[name].get("exclusiveMinimum" if bound.low_open else "minimum")
        high = schema[name].get("exclusiveMaximum" if bound.high_open else "maximum")
        assert (low, high) == (bound.low, bound.high), name


@pytest.mark.parametrize(
    ("pose", "field"),
    [({"x": 1000.0, "y": 0.0, "yaw": 0.0}, "x"), ({"x": 0.0, "y": -50.5, "yaw": 0.0}, "y")],
)
def test_a_reset_beyond_the_terrains_extent_is_a_422_naming_the_bound(srv, pose, field):
    """x = 1000 m was the simulator's divergence limit: 202, then LOST until the next reset."""
    epoch = srv.state()["trace_epoch"]
    with srv.client() as http:
        answer = http.post("api/reset", json=pose)
    assert answer.status_code == 422, answer.text
    (error,) = answer.json()["detail"]
    assert error["loc"] == ["body", field] and f"{PLANE_EXTENT:g}" in error["msg"], error
    state = srv.wait_state(_healthy)
    assert state["trace_epoch"] == epoch  # no reset was queued
    with srv.client() as http:  # the edge itself is a pose the simulation takes
        assert http.post("api/reset", json={"x": PLANE_EXTENT, "y": -PLANE_EXTENT, "yaw": 0.0}).status_code == 202
    srv.wait_state(lambda s: _healthy(s) and abs(s["truth_pose"]["x"] - PLANE_EXTENT) < 0.05)
    with srv.client() as http:
        assert http.post("api/reset").status_code == 202


def test_a_reset_on_a_heightfield_is_bounded_by_the_field_and_inside_it_the_rover_stays_healthy(launch):
    server = launch("--terrain", "heightfield")
    try:
        extent = SimConfig(terrain=HeightfieldTerrain()).pose_extent
        with server.client() as http:
            answer = http.post("api/reset", json={"x": extent + 0.1, "y": 0.0, "yaw": 0.0})
            assert answer.status_code == 422 and f"x must be within ±{extent:g} m" in answer.text, answer.text
            assert http.post("api/reset", json={"x": extent - 0.05, "y": 0.0, "yaw": 0.0}).status_code == 202
        state = server.wait_state(lambda s: _healthy(s) and abs(s["truth_pose"]["x"] - (extent - 0.05)) < 0.05)
        assert state["backend"]["link"] == "CONNECTED"
    finally:
        server.stop()


_CORNERS = list(itertools.product((HALF_LENGTH_MIN, HALF_LENGTH_MAX), (HALF_LENGTH_MIN, HALF_LENGTH_MAX), (1.0, STEER_BOUND_DEG)))


@pytest.mark.parametrize(("lx", "ly", "reach"), _CORNERS)
def test_every_corner_of_the_geometry_bounds_drives_a_finite_simulation(tmp_path, lx, ly, reach):
    """app.whatif's bounds (POST /api/geometry, POST /api/regions) are ones the simulator runs:
    the extreme rovers drive on a 20 deg tephra slope, steered to the end of their range, and
    every reading stays finite."""
    limits = [[-reach, min(STEER_BOUND_DEG, 179.0 - reach)]] * 4
    geometry = whatif_geometry(RoverGeometry.archimede("low_grousers"), limits, lx, ly)
    path = tmp_path / "edited.urdf"
    path.write_text(generate_urdf(geometry))
    config = SimConfig(terrain=InclineTerrain(math.radians(20.0)), soil="tephra", geometry=geometry, urdf=str(path))
    with SimWorld(config) as world:
        for steer in (0.0, math.radians(min(reach, 90.0))):
            world.command(np.full(4, steer), np.full(4, geometry.max_wheel_speed))
            world.step(120)
        reading, truth = world.sensors(), world.truth()
        assert np.all(np.isfinite(reading.wheel_angle)) and np.all(np.isfinite(truth.position))
        assert np.all(np.isfinite(world.slip))
