"""The scene's pure geometry: click ray -> ground plane -> rover frame, polygon fills, axle lines.
(The closed-form rotations it uses are kinematics.rotations: tests/kinematics/test_rotations.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import viser.transforms as vtf
from hypothesis import given, settings
from hypothesis import strategies as st

from app.scene import (
    GroundFrame,
    annular_sector,
    axle_segments,
    heightfield_mesh,
    pick_icr,
    ray_plane_intersection,
    region_parts,
    triangulate_polygon,
    world_to_ground,
)
from description.drawing import RegionMesh
from kinematics import DRIVE_MODES, RoverGeometry, regions


def _area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the triangles [m^2]."""
    tris = vertices[faces]
    return 0.5 * float(np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1).sum())


def _frame(x, y, z, roll, pitch, yaw) -> GroundFrame:
    return GroundFrame(np.array([x, y, z]), vtf.SO3.from_rpy_radians(roll, pitch, yaw).as_matrix())


def test_straight_down_click_at_the_rover_origin_is_icr_zero():
    frame = GroundFrame.planar(2.0, -1.0, 0.7)
    icr = pick_icr(np.array([2.0, -1.0, 5.0]), np.array([0.0, 0.0, -1.0]), frame)
    assert icr == pytest.approx((0.0, 0.0), abs=1e-12)


def test_click_beside_a_rover_facing_plus_y_is_on_its_left():
    # Facing world +y, the rover's left (body +y) points to world -x.
    frame = GroundFrame.planar(0.0, 0.0, math.pi / 2)
    icr = pick_icr(np.array([-1.0, 0.0, 3.0]), np.array([0.0, 0.0, -1.0]), frame)
    assert icr == pytest.approx((0.0, 1.0), abs=1e-12)


def test_oblique_ray_hits_where_it_crosses_the_plane():
    frame = GroundFrame.planar(0.0, 0.0, 0.0)
    hit = ray_plane_intersection(np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.5, -1.0]), frame)
    assert hit == pytest.approx((2.0, 1.0, 0.0))


def test_direction_length_does_not_matter():
    frame = GroundFrame.planar(0.3, 0.1, 0.2, z=0.05)
    a = pick_icr(np.array([1.0, 2.0, 3.0]), np.array([0.2, -0.4, -1.0]), frame)
    b = pick_icr(np.array([1.0, 2.0, 3.0]), 7.5 * np.array([0.2, -0.4, -1.0]), frame)
    assert a == pytest.approx(b)


@pytest.mark.parametrize(
    "direction",
    [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.5]), np.array([0.0, 0.0, 0.0]), np.array([np.nan, 0.0, -1.0])],
    ids=["parallel", "pointing_up", "zero", "nan"],
)
def test_rays_that_never_reach_the_ground_pick_nothing(direction):
    frame = GroundFrame.planar(0.0, 0.0, 0.0)
    assert pick_icr(np.array([0.0, 0.0, 2.0]), direction, frame) is None


def test_a_camera_below_the_ground_looking_down_picks_nothing():
    frame = GroundFrame.planar(0.0, 0.0, 0.0)
    assert pick_icr(np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, -1.0]), frame) is None


def test_on_a_slope_the_click_lands_on_the_rovers_own_ground_plane():
    # Rover pitched nose-down 20 deg about y; a ray straight down onto its tilted plane.
    pitch = math.radians(20.0)
    frame = _frame(0.0, 0.0, 0.0, 0.0, pitch, 0.0)
    icr = pick_icr(np.array([1.0, 0.0, 5.0]), np.array([0.0, 0.0, -1.0]), frame)
    # World x = 1 on a plane tilted by 20 deg is 1 / cos(20 deg) along the body x axis.
    assert icr == pytest.approx((1.0 / math.cos(pitch), 0.0))


@settings(max_examples=200, deadline=None)
@given(
    pose=st.tuples(
        st.floats(-20, 20), st.floats(-20, 20), st.floats(-1, 1),
        st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-math.pi, math.pi),
    ),
    body=st.tuples(st.floats(-6, 6), st.floats(-6, 6)),
    camera=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(1, 15)),
)
def test_pick_inverts_the_rover_pose(pose, body, camera):
    """Any body point seen from any camera above the plane comes back from its click ray."""
    frame = _frame(*pose)
    point_world = frame.origin + frame.rotation @ np.array([body[0], body[1], 0.0])
    normal = frame.rotation[:, 2]
    camera_world = point_world + np.array(camera)
    if (camera_world - point_world) @ normal < 0.5:  # camera must be above the rover's plane
        return
    icr = pick_icr(camera_world, point_world - camera_world, frame)
    assert icr is not None
    assert icr == pytest.approx(body, abs=1e-6)
    assert world_to_ground(point_world, frame) == pytest.approx(body, abs=1e-9)


def test_triangulation_covers_a_polygon_with_a_hole_exactly():
    exterior = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [1.5, 1.0], [0.0, 2.0]])  # concave
    hole = np.array([[0.5, 0.3], [1.0, 0.3], [1.0, 0.6]])
    vertices, faces = triangulate_polygon(exterior, [hole])
    assert _area(vertices, faces) == pytest.approx(shapely.Polygon(exterior, [hole]).area, rel=1e-9)
    centroids = vertices[faces][:, :, :2].mean(axis=1)
    assert not shapely.contains_xy(shapely.Polygon(hole), centroids[:, 0], centroids[:, 1]).any()
    assert np.all(vertices[:, 2] == 0.0)


def test_degenerate_polygon_gives_no_faces():
    vertices, faces = triangulate_polygon(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    assert faces.shape == (0, 3)


@pytest.mark.parametrize("mode", ["general_ackermann", "outer_ackermann", "inner_ackermann"])
def test_every_region_polygon_of_a_mode_triangulates_to_its_area(mode):
    sets = regions(mode, RoverGeometry.archimede(), 5.0)
    assert sets.polygons
    for polygon in sets.polygons:
        vertices, faces = triangulate_polygon(polygon.exterior, list(polygon.holes))
        assert _area(vertices, faces) == pytest.approx(shapely.Polygon(polygon.exterior, polygon.holes).area, rel=1e-6)


def test_annular_sector_area():
    vertices, faces = annular_sector(0.2, 0.9, 0.5, 1.0, steps=200)
    assert _area(vertices, faces) == pytest.approx(0.5 * 0.7 * (1.0**2 - 0.5**2), rel=1e-3)


def test_axle_lines_of_steered_wheels_meet_at_the_icr():
    geometry = RoverGeometry.archimede()
    icr = np.array([-0.36, 1.6])
    rel = icr - geometry.wheel_positions
    steer = np.arctan2(-rel[:, 0], rel[:, 1])
    segments = axle_segments(geometry.wheel_positions, steer, icr)
    assert segments[:, 0] == pytest.approx(geometry.wheel_positions)
    assert segments[:, 1] == pytest.approx(np.repeat(icr[None], 4, axis=0), abs=1e-12)


def test_axle_lines_show_a_mis_steered_wheel():
    geometry = RoverGeometry.archimede()
    icr = np.array([0.0, 1.0])
    rel = icr - geometry.wheel_positions
    steer = np.arctan2(-rel[:, 0], rel[:, 1])
    steer[0] += 0.3  # FL has not reached its goal yet
    ends = axle_segments(geometry.wheel_positions, steer, icr)[:, 1]
    assert np.linalg.norm(ends[0] - icr) > 0.1
    assert ends[1:] == pytest.approx(np.repeat(icr[None], 3, axis=0), abs=1e-12)


def test_without_an_icr_the_axles_are_short_stubs_through_each_wheel():
    geometry = RoverGeometry.archimede()
    segments = axle_segments(geometry.wheel_positions, np.zeros(4), None, stub=0.3)
    assert segments.mean(axis=1) == pytest.approx(geometry.wheel_positions)
    assert np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1) == pytest.approx(np.full(4, 0.6))
    assert segments[:, 1, 0] == pytest.approx(segments[:, 0, 0])  # straight wheels: axles along y


def test_a_height_field_mesh_has_a_vertex_per_sample_and_two_triangles_per_cell():
    heights = np.arange(12.0).reshape(3, 4)  # rows along y, columns along x
    vertices, faces = heightfield_mesh(heights, 0.5, centre=(1.0, -2.0))
    assert vertices.shape == (12, 3) and faces.shape == (2 * 2 * 3, 3) and faces.dtype == np.uint32
    assert vertices[:, 2] == pytest.approx(heights.ravel())
    # Centred on `centre`; x runs along a row, y down the columns.
    assert vertices[:, :2].mean(axis=0) == pytest.approx((1.0, -2.0))
    assert vertices[1, :2] - vertices[0, :2] == pytest.approx((0.5, 0.0))
    assert vertices[4, :2] - vertices[0, :2] == pytest.approx((0.0, 0.5))
    assert _area(vertices * np.array([1.0, 1.0, 0.0]), faces) == pytest.approx(1.5 * 1.0)


@pytest.mark.parametrize(
    ("heights", "cell_size", "named"),
    [
        (np.zeros(4), 0.1, "heights must be"),
        (np.zeros((1, 5)), 0.1, "heights must be"),
        (np.array([[0.0, np.nan], [0.0, 0.0]]), 0.1, "heights must be"),
        (np.zeros((2, 2)), 0.0, "cell_size must be"),
        (np.zeros((2, 2)), math.inf, "cell_size must be"),
    ],
    ids=["one_dimensional", "one_row", "nan", "zero_cell", "infinite_cell"],
)
def test_a_height_field_that_is_not_a_finite_grid_is_refused(heights, cell_size, named):
    with pytest.raises(ValueError, match=named):
        heightfield_mesh(heights, cell_size)


@pytest.mark.parametrize("mode", list(DRIVE_MODES))
def test_every_mode_has_region_pieces_with_unique_names_on_the_lifted_plane(mode):
    parts = region_parts(mode, RoverGeometry.archimede())
    assert parts
    assert len({part.name for part in parts}) == len(parts)
    for part in parts:
        if isinstance(part, RegionMesh):
            assert part.faces.shape[0] > 0 and np.all(part.vertices[:, 2] > 0.0)
