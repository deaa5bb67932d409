"""The scene's own pure geometry, with no viser: the rover ground plane, click rays and the
height-field mesh. The ICR picture it shares with Foxglove (region pieces, axle lines, wheel
arrows, fills and fans) is description.drawing.

Frames: the world frame is the backend's `odom` frame (REP-103, z up); the rover ground plane
is the body frame moved down by the base height (on a slope it lies on the slope). Units:
metres and radians. Meshes are vertices (V, 3) float and faces (F, 3) uint32.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from kinematics.rotations import matrix_from_quat

#: Rays closer to parallel with the ground plane than this never hit it (|cos| of the angle).
RAY_PARALLEL_EPS = 1e-9


@dataclasses.dataclass(frozen=True)
class GroundFrame:
    """The rover ground plane in the world: origin [m] (3,), rotation R_world_ground (3, 3).

    The plane is z = 0 of this frame; its x and y axes are the body's x and y axes.
    """

    origin: np.ndarray
    rotation: np.ndarray

    @classmethod
    def planar(cls, x: float, y: float, yaw: float, z: float = 0.0) -> GroundFrame:
        """A level ground frame at (x, y, z) [m] turned by yaw [rad] about +z."""
        c, s = math.cos(yaw), math.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(np.array([x, y, z], dtype=float), rotation)

    @classmethod
    def from_pose(cls, origin: tuple[float, float, float], wxyz: tuple[float, ...]) -> GroundFrame:
        """The ground frame at origin [m] with orientation wxyz (unit quaternion)."""
        return cls(np.array(origin, dtype=float), matrix_from_quat(wxyz))


def ray_plane_intersection(
    ray_origin: np.ndarray, ray_direction: np.ndarray, frame: GroundFrame
) -> np.ndarray | None:
    """Where a ray hits the ground plane of `frame`, in world coordinates [m], or None.

    ray_origin (3,) [m] and ray_direction (3,) (any length) in the world frame. None when the
    ray is parallel to the plane or points away from it (the hit would be behind the camera).
    """
    origin = np.asarray(ray_origin, dtype=float).reshape(3)
    direction = np.asarray(ray_direction, dtype=float).reshape(3)
    if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(direction))):
        return None
    normal = frame.rotation[:, 2]
    along = float(direction @ normal)
    norm = float(np.linalg.norm(direction))
    if norm == 0.0 or abs(along) <= RAY_PARALLEL_EPS * norm:
        return None
    distance = float((frame.origin - origin) @ normal) / along
    if distance < 0.0:
        return None
    return origin + distance * direction


def world_to_ground(point_world: np.ndarray, frame: GroundFrame) -> np.ndarray:
    """A world point [m] in the ground frame's plane coordinates (x forward, y left) [m], (2,)."""
    local = frame.rotation.T @ (np.asarray(point_world, dtype=float).reshape(3) - frame.origin)
    return local[:2]


def pick_icr(ray_origin: np.ndarray, ray_direction: np.ndarray, frame: GroundFrame) -> np.ndarray | None:
    """The body-frame ICR [m] (2,) that a click ray points at on the rover's ground, or None."""
    hit = ray_plane_intersection(ray_origin, ray_direction, frame)
    return None if hit is None else world_to_ground(hit, frame)


def heightfield_mesh(
    heights: np.ndarray, cell_size: float, centre: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """The surface of a height field: heights (rows along y, cols along x) [m] on a grid of
    cell_size [m] centred on centre (x, y) [m]; two triangles per cell.

    Raises ValueError for non-finite heights, fewer than 2 rows or columns, or a cell size
    that is not a positive length.
    """
    heights = np.asarray(heights, dtype=float)
    if heights.ndim != 2 or min(heights.shape) < 2 or not np.all(np.isfinite(heights)):
        raise ValueError(f"heights must be a finite (rows >= 2, cols >= 2) array [m], got shape {heights.shape}")
    if not (math.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size must be a positive length [m], got {cell_size}")
    rows, cols = heights.shape
    xs = (np.arange(cols) - (cols - 1) / 2.0) * cell_size + centre[0]
    ys = (np.arange(rows) - (rows - 1) / 2.0) * cell_size + centre[1]
    grid_x, grid_y = np.meshgrid(xs, ys)
    vertices = np.stack([grid_x.ravel(), grid_y.ravel(), heights.ravel()], axis=1)
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (r * cols + c).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + cols], 1), np.stack([a + 1, a + cols + 1, a + cols], 1)])
    return vertices, faces.astype(np.uint32)

