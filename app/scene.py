"""The rover's 3-D scene in viser: the URDF model, the mode's admissible ICRs, the ICRs, traces.

Frames: the world frame is the backend's `odom` frame (REP-103, z up). Everything that belongs to
the rover's kinematics (regions, ICRs, axle lines, wheel velocity arrows) is drawn in the rover's
ground plane: the body frame moved down by the base height, so on a slope it lies on the slope.
Units: metres and radians throughout.

Scene nodes, built once and updated in place:
    /ground/grid, /ground/terrain        ground reference and optional height field
    /rover                               base_link pose (truth, else odometry); URDF below it
    /regions/<mode>/...                  admissible ICR set of the current mode
    /icr/commanded, /icr/projected       requested and achieved ICR, /icr/projection between them
    /icr/axles                           each wheel's axle line, meeting at the ICR when steered
    /icr/target, /icr/target_snapped     the ground point picked by a click and where it snaps
    /wheels/velocity                     wheel contact velocity arrows
    /traces/odometry, /traces/truth,     chunked polylines, cleared on `trace_epoch` changes
    /traces/shadow                       (shadow: the shadow simulation's base_link track)
    /shadow                              ghost of the shadow simulation's rover (only with one)

The shadow simulation (`serve --backend rover --shadow-sim`) reports its pose in the backend
status, state.backend["details"]["shadow"]["pose"] = [x, y, z, roll, pitch, yaw] or None.

Click-to-drive: a click on the ground sets the picked ICR (one for all tabs, like the rover);
"Hold to drive about the picked ICR" drives about it. viser drops a tab's clicks until that tab
has registered (its first camera message) and the tab ignores clicks until it has applied the
scene's click filter, so each tab gets its own "Click-to-drive:" line in the panel, added when
viser registers it: once the line shows, a click in that tab reaches the scene. The line then
says which ICR is picked and where the mode snaps it; a click that misses the ground is told
to that tab.

update() runs at the scene rate, so it avoids work that does not change what a tab sees: poses
and points are compared with what was last sent before they are assigned, joint frames are
posed in closed form (only those that moved), and everything goes out in one atomic batch.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np
import shapely
import viser
import viser.transforms as vtf
import yourdfpy
from viser.extras import ViserUrdf

from app.gui import call_port, shadow_pose, source_of
from app.state import ControlPort, RoverState
from backend.interface import WHEEL_NAMES
from description.terrain import HeightfieldTerrain
from kinematics import DRIVE_MODES, RoverGeometry, regions, solve
from kinematics.rotations import body_up, quat_from_matrix, quat_from_rpy, quat_multiply

log = logging.getLogger(__name__)

#: Region fill colours (RGB) by kind, and the translation-heading fans.
REGION_COLOURS = {"outer": (30, 100, 230), "inner": (0, 150, 120), "lateral": (230, 130, 0)}
HEADING_COLOUR = (140, 70, 210)
REGION_OPACITY = 0.45
#: Line-shaped sets and single points of a mode's set [m].
REGION_LINE_THICKNESS = 0.035
REGION_POINT_RADIUS = 0.045
#: Translation-heading fans: an annular sector around the rover [m].
HEADING_FAN_RADII = (0.55, 1.25)
#: Heading intervals narrower than this are drawn as lines, not sectors [rad].
HEADING_LINE_WIDTH = math.radians(1.0)
#: Half-extent of the region drawing around the rover [m] (kinematics.regions `extent`).
REGION_EXTENT = 5.0

TERRAIN_COLOUR = (214, 196, 160)
#: Height fields are drawn with at most this many points per side (strided) [points].
TERRAIN_MAX_POINTS = 160

ICR_COMMANDED_COLOUR = (225, 60, 50)
ICR_PROJECTED_COLOUR = (30, 170, 80)
ICR_TARGET_COLOUR = (250, 190, 0)
AXLE_COLOUR = (110, 110, 120)
WHEEL_ARROW_COLOUR = (30, 30, 35)
ODOMETRY_TRACE_COLOUR = (255, 120, 0)
TRUTH_TRACE_COLOUR = (35, 40, 55)
SHADOW_COLOUR = (215, 40, 200)
#: The shadow rover's ghost: a translucent box around the wheels, from the ground to base_link.
SHADOW_GHOST_OPACITY = 0.3
SHADOW_GHOST_WHEEL_WIDTH = 0.1  # [m], added to the track for the box width
SHADOW_AXES_LENGTH = 0.3  # [m]
ICR_MARKER_RADIUS = 0.05
#: Height of the ball above an ICR marker's ground point [m].
ICR_PIN_HEIGHT = 0.25
#: ICRs farther than this from the rover are not drawn (nearly straight motion) [m].
ICR_DRAW_LIMIT = 60.0
#: Length of an axle line when there is no finite ICR to meet [m].
AXLE_STUB_LENGTH = 0.35
#: Wheel arrow length per contact speed [s]: an arrow shows one second of travel.
WHEEL_ARROW_SECONDS = 1.0
#: Arrows shorter than this are hidden rather than drawn as a bare head [m].
WHEEL_ARROW_MIN_LENGTH = 0.01

#: Heights above the rover ground plane that keep overlays from z-fighting the ground [m].
LIFT_REGIONS = 0.004
LIFT_LINES = 0.008
LIFT_MARKERS = 0.03
LIFT_TRACES = 0.012

#: Trace sampling: a new point once the rover moved this far [m]; chunk size and bound [points].
TRACE_MIN_SPACING = 0.01
TRACE_CHUNK_POINTS = 100
TRACE_MAX_POINTS = 20_000
TRACE_THICKNESS = 0.02

#: Where a new tab's camera starts, and where "Centre view on rover" puts it, relative to the
#: rover [m]: behind, to the right and above, looking at the rover.
CAMERA_OFFSET = (-1.7, -1.6, 1.5)

#: Camera follow: tabs' cameras are shifted with the rover once it moved this far [m], at most
#: this often [Hz] (each shift is one message per tab).
CAMERA_FOLLOW_STEP = 0.02
CAMERA_FOLLOW_HZ = 10.0

#: Joint angles that moved less than this are not re-sent [rad].
JOINT_EPS = 1e-4
#: Rays closer to parallel with the ground plane than this never hit it (|cos| of the angle).
RAY_PARALLEL_EPS = 1e-9
#: Click-to-drive: speed slider step [m/s]; repeat rate of drive_icr while the button is held [Hz]
#: (above the 10 Hz the control loop's watchdog expects).
ICR_SPEED_STEP = 0.01
ICR_DRIVE_HZ = 15.0
#: Start of each tab's click-to-drive readout line (tests and people look for it).
PICK_READOUT_LABEL = "Click-to-drive:"


# --------------------------------------------------------------------------------------------
# Pure geometry (unit-tested on its own)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GroundFrame:
    """The rover ground plane in the world: origin [m] (3,), rotation R_world_ground (3, 3).

    The plane is z = 0 of this frame; its x and y axes are the body's x and y axes.
    """

    origin: np.ndarray
    rotation: np.ndarray

    @classmethod
    def planar(cls, x: float, y: float, yaw: float, z: float = 0.0) -> "GroundFrame":
        """A level ground frame at (x, y, z) [m] turned by yaw [rad] about +z."""
        c, s = math.cos(yaw), math.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(np.array([x, y, z], dtype=float), rotation)

    @classmethod
    def from_pose(cls, origin: tuple[float, float, float], wxyz: tuple[float, ...]) -> "GroundFrame":
        """The ground frame at origin [m] with orientation wxyz (unit quaternion)."""
        return cls(np.array(origin, dtype=float), vtf.SO3(np.array(wxyz, dtype=float)).as_matrix())

    @property
    def wxyz(self) -> np.ndarray:
        return vtf.SO3.from_matrix(self.rotation).wxyz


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


def format_pick(target: np.ndarray | None, snapped: tuple[float, float] | None) -> str:
    """Markdown for the click-to-drive readout: the picked ICR [m, body frame] (or none yet)
    and where the current mode snaps it (None: the mode drives it as a straight line)."""
    def metres(value: float) -> str:
        return f"{round(float(value), 3) + 0.0:+.3f}"  # + 0.0: no "-0.000"

    if target is None:
        return f"**{PICK_READOUT_LABEL}** no ICR picked. Click the ground in the 3-D view to pick one."
    text = f"**{PICK_READOUT_LABEL}** picked ICR x {metres(target[0])} m, y {metres(target[1])} m (rover frame)"
    if snapped is None:
        return text + "; this mode drives it as a straight line."
    return text + f"; this mode turns about x {metres(snapped[0])} m, y {metres(snapped[1])} m."


def triangulate_polygon(exterior: np.ndarray, holes: list[np.ndarray] | tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """Triangles covering a polygon with holes: vertices (V, 3) at z = 0 [m], faces (F, 3).

    Uses shapely's constrained Delaunay triangulation so holes and concave edges are kept.
    An empty or degenerate polygon gives zero faces.
    """
    polygon = shapely.Polygon(np.asarray(exterior, dtype=float), [np.asarray(h, dtype=float) for h in holes])
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon)
    if polygon.is_empty or polygon.area == 0.0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32)
    triangles = shapely.get_parts(shapely.constrained_delaunay_triangles(polygon))
    triangles = triangles[shapely.get_type_id(triangles) == shapely.GeometryType.POLYGON]
    if triangles.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint32)
    rings = shapely.get_coordinates(shapely.get_exterior_ring(triangles)).reshape(-1, 4, 2)[:, :3]
    vertices = np.zeros((rings.shape[0] * 3, 3))
    vertices[:, :2] = rings.reshape(-1, 2)
    faces = np.arange(vertices.shape[0], dtype=np.uint32).reshape(-1, 3)
    return vertices, faces


def annular_sector(lo: float, hi: float, r_in: float, r_out: float, steps: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of the ring sector between headings lo..hi [rad] and radii r_in..r_out [m]."""
    angles = np.linspace(lo, hi, steps + 1)
    inner = np.stack([r_in * np.cos(angles), r_in * np.sin(angles), np.zeros_like(angles)], axis=1)
    outer = np.stack([r_out * np.cos(angles), r_out * np.sin(angles), np.zeros_like(angles)], axis=1)
    vertices = np.concatenate([inner, outer])
    i = np.arange(steps)
    n = steps + 1
    faces = np.concatenate([np.stack([i, i + 1, n + i], axis=1), np.stack([i + 1, n + i + 1, n + i], axis=1)])
    return vertices, faces.astype(np.uint32)


def axle_segments(
    wheel_positions: np.ndarray, steer: np.ndarray, icr: np.ndarray | None, stub: float = AXLE_STUB_LENGTH
) -> np.ndarray:
    """Each wheel's axle line as a segment (4, 2, 2) [m] in the body frame.

    The axle of wheel i runs through its centre p_i along (-sin d_i, cos d_i). With a finite ICR
    the segment ends at the point of the axle nearest to the ICR (the ICR itself once the wheel
    is steered there); without one it is a short stub on both sides of the wheel.
    """
    axle = np.stack([-np.sin(steer), np.cos(steer)], axis=1)
    if icr is None:
        return np.stack([wheel_positions - stub * axle, wheel_positions + stub * axle], axis=1)
    reach = np.sum((np.asarray(icr, dtype=float)[None, :] - wheel_positions) * axle, axis=1)
    return np.stack([wheel_positions, wheel_positions + reach[:, None] * axle], axis=1)


def _lift(points_2d: np.ndarray, z: float) -> np.ndarray:
    """(..., 2) plane points to (..., 3) at height z [m], float32 for viser."""
    out = np.empty(points_2d.shape[:-1] + (3,), dtype=np.float32)
    out[..., :2] = points_2d
    out[..., 2] = z
    return out


# --------------------------------------------------------------------------------------------
# Traces
# --------------------------------------------------------------------------------------------


class _Trace:
    """A bounded polyline under one named frame, kept as fixed-size line-segment chunks.

    Line segments have no append, so the newest chunk is re-sent whole as it grows (it is
    preallocated: unused points sit on its last point, so its shape never changes); full
    chunks are frozen and the oldest are removed beyond `max_points`.
    """

    def __init__(self, scene: viser.SceneApi, name: str, colour: tuple[int, int, int]) -> None:
        self._scene = scene
        self._name = name
        self._colour = colour
        self.root = scene.add_frame(name, show_axes=False)
        self._frozen: collections.deque = collections.deque()
        self._live: viser.LineSegmentsHandle | None = None
        self._points = np.zeros((TRACE_CHUNK_POINTS, 3), dtype=np.float32)
        self._count = 0
        self._last = (math.nan, math.nan)
        self._serial = 0
        self._max_chunks = max(1, TRACE_MAX_POINTS // TRACE_CHUNK_POINTS)
        self.total_points = 0

    @property
    def chunk_count(self) -> int:
        return len(self._frozen) + (self._live is not None)

    def _segments(self) -> np.ndarray:
        # A fresh array each time: viser keeps a reference until it is sent, so the buffer it
        # is built from must not be handed over and then overwritten.
        return np.stack([self._points[:-1], self._points[1:]], axis=1)

    def append(self, x: float, y: float, z: float) -> bool:
        """Add the world point (x, y, z) [m] if it is TRACE_MIN_SPACING from the last one."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return False
        if self._count and math.hypot(x - self._last[0], y - self._last[1]) < TRACE_MIN_SPACING:
            return False
        if self._count == TRACE_CHUNK_POINTS:
            # Freeze the full chunk; the next one starts at its last point so the line stays joined.
            self._frozen.append(self._live)
            self._live = None
            self._points[:] = tuple(self._points[-1])
            self._count = 1
            while len(self._frozen) >= self._max_chunks:
                self._frozen.popleft().remove()
        # The new point also fills the unused tail, which keeps the tail on the last point.
        self._points[self._count :] = (x, y, z)
        self._count += 1
        self._last = (x, y)
        self.total_points += 1
        if self._live is None:
            self._serial += 1
            self._live = self._scene.add_line_segments(
                f"{self._name}/chunk_{self._serial}",
                self._segments(),
                self._colour,
                thickness=TRACE_THICKNESS,
            )
        else:
            self._live.points = self._segments()
        return True

    def clear(self) -> None:
        while self._frozen:
            self._frozen.popleft().remove()
        if self._live is not None:
            self._live.remove()
            self._live = None
        self._count = 0
        self.total_points = 0


class _JointPoser:
    """Poses the URDF's joint frames straight from the joint angles.

    ViserUrdf.update_cfg re-solves the whole tree through trimesh and re-sends every joint
    frame (~2 ms a call, most of the scene tick). Every joint of the rover is revolute or
    continuous, so each frame's rotation is origin * rot(axis, q) in closed form, its position
    is the fixed joint origin, and only the joints that moved by JOINT_EPS need a message.

    model: the yourdfpy URDF shown; urdf: its ViserUrdf (already posed once, at q = 0, so the
    frame positions are in place); scene: where its frames live; root: its root node name.
    """

    def __init__(self, model: yourdfpy.URDF, urdf: ViserUrdf, scene: viser.SceneApi, root: str) -> None:
        parent_of = {joint.child: joint.parent for joint in model.joint_map.values()}
        index = {name: i for i, name in enumerate(urdf.get_actuated_joint_names())}
        self._handles: list = []
        self._cfg_index: list[int] = []
        self._origin_wxyz: list[tuple[float, ...]] = []
        self._axis: list[tuple[float, float, float]] = []
        for joint in model.joint_map.values():
            if joint.type == "fixed":
                continue  # posed once by ViserUrdf; never moves
            if joint.type not in ("revolute", "continuous") or joint.mimic is not None:
                raise ValueError(
                    f"joint {joint.name!r} is {joint.type!r}{' (mimic)' if joint.mimic else ''}; the scene poses "
                    "only revolute and continuous joints: make it one of those in the URDF"
                )
            # ViserUrdf names a joint's frame by its child link's chain below the root link.
            chain, link = [], joint.child
            while link in parent_of:
                chain.append(link)
                link = parent_of[link]
            name = f"{root}/visual/" + "/".join(reversed(chain))
            handle = scene.get_handle_by_name(name)
            if handle is None:
                raise RuntimeError(f"no URDF frame {name!r} in the scene; is viser the pinned version?")
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
            axis = np.asarray(joint.axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            self._handles.append(handle)
            self._cfg_index.append(index[joint.name])
            self._origin_wxyz.append(quat_from_matrix(origin[:3, :3]))
            self._axis.append((float(axis[0]), float(axis[1]), float(axis[2])))
        self._sent = [0.0] * len(self._handles)

    @property
    def handles(self) -> list:
        """The joint frame handles this poser moves, in URDF joint order."""
        return list(self._handles)

    def update(self, cfg) -> int:
        """Re-pose the frames whose joint angle [rad] moved JOINT_EPS since it was last sent;
        cfg in actuated-joint order. Returns how many frames were sent."""
        # Plain floats: ten joints are cheaper in a loop than in numpy's per-call overhead.
        sent = 0
        for j, index in enumerate(self._cfg_index):
            q = float(cfg[index])
            if not math.isfinite(q) or abs(q - self._sent[j]) < JOINT_EPS:
                continue  # a non-finite angle keeps the last drawn pose
            s = math.sin(0.5 * q)
            ax, ay, az = self._axis[j]
            self._handles[j].wxyz = quat_multiply(self._origin_wxyz[j], (math.cos(0.5 * q), s * ax, s * ay, s * az))
            self._sent[j] = q
            sent += 1
        return sent


# --------------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------------


class RoverScene:
    """The rover's viser scene, shaped like viser's ViserUrdf: build once, update in place.

    server: a running viser server; geometry: the rover's RoverGeometry (wheel positions for
    arrows and axle lines, steering limits); urdf_path: the URDF shown under /rover (the one
    description.robot.urdf_path() returns); port: the control loop, used when the operator clicks
    the ground to drive about an ICR.

    update(state) is meant to be called from one thread at ~30 Hz; clicks and GUI callbacks
    arrive on viser's thread pool. close() removes everything this scene added.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        geometry: RoverGeometry,
        urdf_path: Path | str,
        port: ControlPort,
        *,
        gui: bool = True,
        gui_order: float = 100.0,
    ) -> None:
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise ValueError(f"urdf_path {str(urdf_path)!r} is not a file; pass description.robot.urdf_path()")
        self._server = server
        self._scene = server.scene
        self._geometry = geometry
        self._port = port
        self._lock = threading.Lock()
        self._closed = False
        self._wheel_xy = np.asarray(geometry.wheel_positions, dtype=float)

        self._mode: str | None = None
        self._policy = "paper"
        self._trace_epoch: int | None = None
        self._region_root: viser.FrameHandle | None = None
        self._region_cache: dict[str, list] = {}
        # The rover ground plane as last drawn: origin [m] and wxyz; GroundFrame built on demand.
        self._ground: tuple[tuple[float, float, float], tuple[float, ...]] = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        self._target_icr: np.ndarray | None = None
        # What was last sent, per drawn item, so unchanged values are not re-sent (viser's own
        # check costs an allclose per assignment).
        self._sent: dict[str, object] = {}

        scene = self._scene
        scene.set_up_direction("+z")
        server.initial_camera.position = CAMERA_OFFSET
        server.initial_camera.look_at = (0.0, 0.0, 0.1)
        self.grid = scene.add_grid(
            "/ground/grid",
            width=20.0,
            height=20.0,
            cell_size=0.25,
            section_size=1.0,
            cell_color=(205, 205, 200),
            section_color=(150, 150, 145),
            plane_color=(238, 234, 224),
            plane_opacity=1.0,
            shadow_opacity=0.15,
        )
        self.terrain: viser.MeshHandle | None = None
        self._terrain_description: dict | None = None

        # The rover: a frame at base_link, the URDF's links below it.
        self.rover_frame = scene.add_frame("/rover", show_axes=False)
        model = yourdfpy.URDF.load(
            urdf_path,
            build_scene_graph=True,
            load_meshes=True,
            filename_handler=functools.partial(yourdfpy.filename_handler_magic, dir=urdf_path.parent),
        )
        #: Height of base_link above the model's lowest point at the zero configuration [m].
        self.base_height = float(-model.scene.bounds[0][2]) if model.scene is not None else 0.0
        self.urdf = ViserUrdf(server, model, root_node_name="/rover")
        self._joint_source = self._joint_sources(self.urdf.get_actuated_joint_names())
        self._cfg = [0.0] * len(self._joint_source)
        self.urdf.update_cfg(np.zeros(len(self._joint_source)))
        self.joints = _JointPoser(model, self.urdf, scene, "/rover")

        # Overlays in the rover ground plane.
        self.region_frame = scene.add_frame("/regions", show_axes=False)
        self.icr_frame = scene.add_frame("/icr", show_axes=False)
        self.wheel_frame = scene.add_frame("/wheels", show_axes=False)
        hidden = np.zeros((1, 2, 3), dtype=np.float32)
        self.icr_commanded = self._add_marker("/icr/commanded", ICR_COMMANDED_COLOUR, ICR_MARKER_RADIUS)
        self.icr_projected = self._add_marker("/icr/projected", ICR_PROJECTED_COLOUR, ICR_MARKER_RADIUS)
        self.icr_projection = scene.add_line_segments(
            "/icr/projection", hidden, ICR_COMMANDED_COLOUR, thickness=0.02, visible=False
        )
        self.axles = scene.add_line_segments(
            "/icr/axles",
            _lift(axle_segments(self._wheel_xy, np.zeros(4), None), LIFT_LINES),
            AXLE_COLOUR,
            thickness=0.012,
        )
        self.icr_target = self._add_marker("/icr/target", ICR_TARGET_COLOUR, 0.8 * ICR_MARKER_RADIUS)
        self.icr_target_snapped = self._add_marker("/icr/target_snapped", ICR_PROJECTED_COLOUR, 0.8 * ICR_MARKER_RADIUS)
        self.icr_target_link = scene.add_line_segments(
            "/icr/target_link", hidden, ICR_TARGET_COLOUR, thickness=0.015, visible=False
        )
        arrows = np.zeros((4, 2, 3), dtype=np.float32)
        arrows[:, :, :2] = self._wheel_xy[:, None, :]
        arrows[:, 1, 0] += WHEEL_ARROW_MIN_LENGTH
        self.wheel_arrows = scene.add_arrows(
            "/wheels/velocity",
            arrows,
            WHEEL_ARROW_COLOUR,
            shaft_radius=0.012,
            head_radius=0.03,
            head_length=0.06,
            visible=False,
        )

        self.traces = {
            "odometry": _Trace(scene, "/traces/odometry", ODOMETRY_TRACE_COLOUR),
            "truth": _Trace(scene, "/traces/truth", TRUTH_TRACE_COLOUR),
            "shadow": _Trace(scene, "/traces/shadow", SHADOW_COLOUR),
        }

        # The shadow simulation's rover: axes at its base_link and a translucent box from the
        # ground up to base_link around the wheels. Hidden until a shadow pose arrives.
        self.shadow_frame = scene.add_frame(
            "/shadow", show_axes=True, axes_length=SHADOW_AXES_LENGTH, axes_radius=0.012, visible=False
        )
        self.shadow_ghost = scene.add_box(
            "/shadow/ghost",
            color=SHADOW_COLOUR,
            dimensions=(
                2.0 * (geometry.half_wheelbase + geometry.wheel_radius),
                2.0 * geometry.half_track + SHADOW_GHOST_WHEEL_WIDTH,
                self.base_height,
            ),
            opacity=SHADOW_GHOST_OPACITY,
            position=(0.0, 0.0, -0.5 * self.base_height),
            cast_shadow=False,
            receive_shadow=False,
        )
        self._show_shadow = True
        self._shadow_present = False
        self._shadow_seen = False
        self._shadow_toggle: viser.GuiCheckboxHandle | None = None

        self._follow = True
        self._follow_origin: np.ndarray | None = None
        self._follow_time = -math.inf
        self._click_callback = scene.on_click()(self._on_click)
        self._gui_handles: list = []
        self._icr_speed = 0.1
        # Each tab's click-to-drive readout, by viser client id; the lock orders their creation
        # and updates so every line ends on the latest pick.
        self._pick_readouts: dict[int, viser.GuiMarkdownHandle] = {}
        self._readout_lock = threading.Lock()
        self._drive_folder: viser.GuiFolderHandle | None = None
        self._readout_order = 0.0
        if gui:
            self._build_gui(gui_order)
            # After on_click above: viser replays messages in order, so a tab that shows its
            # readout has also applied the click filter.
            server.on_client_connect(self._add_pick_readout)
            server.on_client_disconnect(self._drop_pick_readout)

    # -- construction helpers ------------------------------------------------------------------

    def _add_marker(self, name: str, colour: tuple[int, int, int], radius: float) -> viser.FrameHandle:
        """A ground marker: a frame placed at the point (moved as one) holding a ball on a pin
        and a ring on the ground, so it reads from any distance. Starts hidden."""
        frame = self._scene.add_frame(name, show_axes=False, visible=False)
        self._scene.add_icosphere(
            f"{name}/ball", radius=radius, color=colour, position=(0.0, 0.0, ICR_PIN_HEIGHT), cast_shadow=False
        )
        pin = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, ICR_PIN_HEIGHT]]], dtype=np.float32)
        self._scene.add_line_segments(f"{name}/pin", pin, colour, thickness=0.012)
        ring_vertices, ring_faces = annular_sector(0.0, 2.0 * math.pi, 1.2 * radius, 2.0 * radius, steps=24)
        ring_vertices[:, 2] = LIFT_LINES
        self._scene.add_mesh_simple(
            f"{name}/ring", ring_vertices, ring_faces, color=colour, side="double", cast_shadow=False, receive_shadow=False
        )
        return frame

    @staticmethod
    def _joint_sources(names: tuple[str, ...]) -> list[tuple[str, int] | None]:
        """For each actuated URDF joint, which WheelState field and wheel index drives it."""
        sources: list[tuple[str, int] | None] = []
        for name in names:
            source = None
            for index, wheel in enumerate(WHEEL_NAMES):
                if name == f"{wheel}_steer_joint":
                    source = ("steer", index)
                elif name == f"{wheel}_wheel_joint":
                    source = ("angle", index)
            sources.append(source)  # bogie joints: not in RoverState, kept at zero
        return sources

    def _build_gui(self, order: float) -> None:
        gui = self._server.gui
        folder = gui.add_folder("Scene and click-to-drive", order=order, expand_by_default=True)
        self._gui_handles.append(folder)
        with folder:
            max_speed = float(self._geometry.max_wheel_speed * self._geometry.wheel_radius)
            speed = gui.add_slider(
                "ICR speed [m/s]",
                min=-round(max_speed, 2),
                max=round(max_speed, 2),
                step=ICR_SPEED_STEP,
                initial_value=self._icr_speed,
                hint="Speed of the rover about the clicked ICR (negative: reverse). Click the ground to pick the ICR.",
            )
            drive = gui.add_button(
                "Hold to drive about the picked ICR",
                icon=viser.Icon.STEERING_WHEEL,
                hint="Click the ground first; the rover drives while the button is held.",
            )
            forget = gui.add_button("Forget picked ICR", color="gray")
            centre = gui.add_button("Centre view on rover", icon=viser.Icon.FOCUS_CENTERED, color="gray")
            follow = gui.add_checkbox("Camera follows the rover", initial_value=self._follow)
            show_odometry = gui.add_checkbox("Odometry trace (orange)", initial_value=True)
            show_truth = gui.add_checkbox("Ground-truth trace (dark)", initial_value=True)
            show_shadow = gui.add_checkbox(
                "Shadow-sim trace and ghost (magenta)",
                initial_value=True,
                visible=False,  # shown once a shadow simulation reports
                hint="Where the simulation, fed the same commands, puts the rover",
            )
            show_regions = gui.add_checkbox("Admissible ICR regions", initial_value=True)
            show_wheels = gui.add_checkbox("Axle lines and wheel arrows", initial_value=True)
        self._gui_handles += [
            speed, drive, forget, centre, follow, show_odometry, show_truth, show_shadow, show_regions, show_wheels
        ]
        self._shadow_toggle = show_shadow
        self._drive_folder = folder
        self._readout_order = float(speed.order) - 0.5  # each tab's readout heads the folder

        @speed.on_update
        def _(_event) -> None:
            self._icr_speed = float(speed.value)

        @drive.on_hold(callback_hz=ICR_DRIVE_HZ)
        def _(event) -> None:
            if self.target_icr is None:
                if event.client is not None:
                    event.client.add_notification(
                        "No ICR picked", "Click the ground first to pick the ICR to drive about.", auto_close_seconds=4.0
                    )
                return
            call_port(event, "drive about the picked ICR", self.drive_to_target, source_of(event))

        @forget.on_click
        def _(_event) -> None:
            with self._lock:
                self._target_icr = None
            self._show_target(None, None)

        @centre.on_click
        def _(event) -> None:
            if event.client is None:
                return
            frame = self.ground_frame
            origin = frame.origin
            yaw = math.atan2(frame.rotation[1, 0], frame.rotation[0, 0])
            c, s = math.cos(yaw), math.sin(yaw)
            dx, dy, dz = CAMERA_OFFSET
            with event.client.atomic():
                event.client.camera.look_at = origin + np.array([0.0, 0.0, 0.1])
                event.client.camera.position = origin + np.array([c * dx - s * dy, s * dx + c * dy, dz])

        @follow.on_update
        def _(_event) -> None:
            self._follow = bool(follow.value)

        show_odometry.on_update(lambda _e: self.set_trace_visible("odometry", show_odometry.value))
        show_truth.on_update(lambda _e: self.set_trace_visible("truth", show_truth.value))

        @show_shadow.on_update
        def _(_event) -> None:
            self.set_trace_visible("shadow", show_shadow.value)
            with self._lock:
                self._show_shadow = bool(show_shadow.value)
                self.shadow_frame.visible = self._show_shadow and self._shadow_present

        @show_regions.on_update
        def _(_event) -> None:
            self.region_frame.visible = bool(show_regions.value)

        @show_wheels.on_update
        def _(_event) -> None:
            self.axles.visible = bool(show_wheels.value)
            self.wheel_frame.visible = bool(show_wheels.value)

    # -- click-to-drive readouts (one per tab) ---------------------------------------------------

    def _pick_text(self) -> str:
        with self._lock:
            target = None if self._target_icr is None else self._target_icr.copy()
            mode, policy = self._mode, self._policy
        return format_pick(target, self._snap(target, mode, policy) if target is not None and mode else None)

    def _add_pick_readout(self, client: viser.ClientHandle) -> None:
        """viser has registered `client` (its clicks reach on_click from now on): give the tab
        its readout line at the top of the click-to-drive folder."""
        with self._readout_lock:
            if self._closed or self._drive_folder is None or client.client_id in self._pick_readouts:
                return
            with self._drive_folder:
                self._pick_readouts[client.client_id] = client.gui.add_markdown(
                    self._pick_text(), order=self._readout_order
                )

    def _drop_pick_readout(self, client: viser.ClientHandle) -> None:
        with self._readout_lock:
            self._pick_readouts.pop(client.client_id, None)

    def _refresh_pick_readouts(self) -> None:
        """Show the current pick (read now, under the readout lock) in every tab's line."""
        with self._readout_lock:
            if not self._pick_readouts:
                return
            text = self._pick_text()
            for handle in self._pick_readouts.values():
                if handle.content != text:
                    handle.content = text

    @property
    def pick_readouts(self) -> dict[int, str]:
        """Each registered tab's click-to-drive readout (markdown), by viser client id."""
        with self._readout_lock:
            return {client_id: handle.content for client_id, handle in self._pick_readouts.items()}

    # -- public API ----------------------------------------------------------------------------

    def set_trace_visible(self, kind: str, visible: bool) -> None:
        """Show or hide one trace; kind is "odometry", "truth" or "shadow"."""
        if kind not in self.traces:
            raise ValueError(f"trace kind must be one of {sorted(self.traces)}, got {kind!r}")
        self.traces[kind].root.visible = bool(visible)

    def set_terrain(self, heights: np.ndarray, cell_size: float, centre: tuple[float, float] = (0.0, 0.0)) -> None:
        """Show a height field: heights (rows along y, cols along x) [m], cell_size [m], centre (x, y) [m].

        Replaces any terrain shown before (the mesh's shape changes, so it is re-created).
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
        if self.terrain is not None:
            self.terrain.remove()
        self.terrain = self._scene.add_mesh_simple(
            "/ground/terrain", vertices, faces.astype(np.uint32), color=TERRAIN_COLOUR, flat_shading=False, side="double"
        )
        self.grid.visible = False  # a level grid would cut through the bumps

    def show_terrain(self, description: dict | None) -> None:
        """Draw the ground a backend describes (its status details["terrain"], description.terrain's
        describe()): "flat" (the level grid), "incline" (the grid tilted to the slope) or
        "heightfield" (a mesh rebuilt from the same seeded spec). Unknown kinds keep the level grid."""
        kind = (description or {}).get("kind", "flat")
        if self.terrain is not None:
            self.terrain.remove()
            self.terrain = None
        self.grid.visible = True
        self.grid.wxyz = (1.0, 0.0, 0.0, 0.0)
        if kind == "incline":
            slope = math.radians(float(description.get("slope_deg", 0.0)))
            heading = math.radians(float(description.get("heading_deg", 0.0)))
            # Rising towards `heading`: turn about the horizontal axis perpendicular to it.
            axis = np.array([-math.sin(heading), math.cos(heading), 0.0])
            self.grid.wxyz = vtf.SO3.exp(-slope * axis).wxyz
        elif kind == "heightfield":
            spec = HeightfieldTerrain.from_description(description)
            stride = max(1, math.ceil(spec.size / TERRAIN_MAX_POINTS))
            # The terrain indexes heights [ix, iy]; set_terrain wants rows along y.
            self.set_terrain(spec.heights()[::stride, ::stride].T, spec.spacing * stride)
        elif kind != "flat":
            log.warning("terrain kind %r is not drawn; showing level ground", kind)

    def update(self, state: RoverState) -> None:
        """Bring the scene to `state`: rover pose and joints, regions on a mode change, ICRs,
        wheel arrows, traces, the shadow rover. Values that did not change are not re-sent."""
        if self._closed:
            return
        position, wxyz, ground_origin = self._poses(state)
        with self._lock:
            self._ground = (ground_origin, wxyz)
            self._policy = state.policy
            mode_changed = state.mode != self._mode
            self._mode = state.mode
            target = None if self._target_icr is None else self._target_icr.copy()
        details = state.backend.get("details") if isinstance(state.backend, dict) else None
        details = details if isinstance(details, dict) else {}
        terrain = details.get("terrain")
        if terrain != self._terrain_description:
            self._terrain_description = terrain
            self.show_terrain(terrain)
        with self._server.atomic():
            if self._changed("rover", (position, wxyz)):
                self.rover_frame.position = position
                self.rover_frame.wxyz = wxyz
            if self._changed("ground", (ground_origin, wxyz)):
                for node in (self.region_frame, self.icr_frame, self.wheel_frame):
                    node.position = ground_origin
                    node.wxyz = wxyz
            self._update_joints(state)
            if mode_changed:
                self._draw_regions(state.mode)
                if target is not None:
                    self._show_target(target, self._snap(target, state.mode, state.policy))
            self._update_icr(state)
            self._update_wheels(state)
            self._update_traces(state, shadow_pose(state))
        if self._follow:
            self._follow_camera(ground_origin)

    @property
    def ground_frame(self) -> GroundFrame:
        """The rover ground plane as last drawn (world frame)."""
        with self._lock:
            origin, wxyz = self._ground
        return GroundFrame.from_pose(origin, wxyz)

    def pick(self, ray_origin: np.ndarray, ray_direction: np.ndarray) -> np.ndarray | None:
        """Set the ICR target from a click ray (world frame); returns the body-frame ICR [m] or None."""
        frame = self.ground_frame
        with self._lock:
            mode, policy = self._mode, self._policy
        icr = pick_icr(ray_origin, ray_direction, frame)
        if icr is None:
            return None
        with self._lock:
            self._target_icr = icr
        self._show_target(icr, self._snap(icr, mode, policy) if mode else None)
        return icr

    def drive_to_target(self, source: str = "viser") -> bool:
        """One drive_icr request about the picked ICR at the ICR speed [m/s], for lease `source`.

        The control loop's watchdog stops the rover unless this repeats (the GUI's hold button
        sends it at ICR_DRIVE_HZ). False, and no request, when no ICR was picked.
        """
        with self._lock:
            target = None if self._target_icr is None else self._target_icr.copy()
        if target is None:
            return False
        self._port.drive_icr(float(target[0]), float(target[1]), float(self._icr_speed), source)
        return True

    @property
    def target_icr(self) -> np.ndarray | None:
        with self._lock:
            return None if self._target_icr is None else self._target_icr.copy()

    @property
    def mode(self) -> str | None:
        return self._mode

    def close(self) -> None:
        """Remove this scene's nodes, click callback and GUI. Idempotent."""
        if self._closed:
            return
        with self._readout_lock:
            self._closed = True
            readouts = dict(self._pick_readouts)
            self._pick_readouts.clear()
        self._scene.remove_click_callback(self._click_callback)
        connected = self._server.get_clients()
        for client_id, handle in readouts.items():
            if client_id not in connected:
                continue  # the tab left: its GUI went with it
            try:
                handle.remove()
            except Exception:  # the tab is leaving, or the folder's removal took it
                pass
        for handle in reversed(self._gui_handles):
            try:
                handle.remove()
            except Exception:  # a parent folder's removal already took its children
                pass
        self._gui_handles.clear()
        for name in ("/shadow", "/traces", "/wheels", "/icr", "/regions", "/rover", "/ground"):
            self._scene.remove_by_name(name)

    # -- update helpers ------------------------------------------------------------------------

    def _changed(self, key: str, value: object) -> bool:
        """True (and remember `value`) when it differs from what was last sent under `key`."""
        if self._sent.get(key, _UNSENT) == value:
            return False
        self._sent[key] = value
        return True

    def _poses(self, state: RoverState) -> tuple[tuple, tuple, tuple]:
        """base_link's world position [m] and wxyz, and the rover ground plane's origin [m]
        (base_link moved down its own z axis by the base height), from truth or odometry."""
        h = self.base_height
        if state.truth_pose is not None:
            x, y, z, roll, pitch, yaw = (float(v) for v in state.truth_pose)
            ux, uy, uz = body_up(roll, pitch, yaw)
            return (x, y, z), quat_from_rpy(roll, pitch, yaw), (x - h * ux, y - h * uy, z - h * uz)
        x, y, yaw = (float(v) for v in state.odometry_pose)
        return (x, y, h), quat_from_rpy(0.0, 0.0, yaw), (x, y, 0.0)

    def _update_joints(self, state: RoverState) -> None:
        wheels = state.wheels
        if len(wheels) != 4:
            return
        cfg = self._cfg
        for i, source in enumerate(self._joint_source):
            if source is not None:
                cfg[i] = getattr(wheels[source[1]], source[0])
        self.joints.update(cfg)

    def _update_icr(self, state: RoverState) -> None:
        commanded = _finite_icr(state.icr_commanded)
        projected = _finite_icr(state.icr)
        if self._changed("icr", (commanded, projected)):
            if commanded is not None:
                self.icr_commanded.position = (commanded[0], commanded[1], 0.0)
            if projected is not None:
                self.icr_projected.position = (projected[0], projected[1], 0.0)
            self.icr_commanded.visible = commanded is not None
            self.icr_projected.visible = projected is not None
            both = commanded is not None and projected is not None
            if both and math.hypot(commanded[0] - projected[0], commanded[1] - projected[1]) > 1e-6:
                self.icr_projection.points = _lift(np.array([[commanded, projected]]), LIFT_LINES)
                self.icr_projection.visible = True
            else:
                self.icr_projection.visible = False
        steer = tuple(w.steer for w in state.wheels) if len(state.wheels) == 4 else (0.0, 0.0, 0.0, 0.0)
        if self._changed("axles", (steer, projected)):
            icr = None if projected is None else np.array(projected)
            self.axles.points = _lift(axle_segments(self._wheel_xy, np.array(steer), icr), LIFT_LINES)

    def _update_wheels(self, state: RoverState) -> None:
        if len(state.wheels) != 4:
            self.wheel_arrows.visible = False
            self._sent.pop("arrows", None)
            return
        steer = tuple(w.steer for w in state.wheels)
        speed = tuple(w.speed for w in state.wheels)
        if not self._changed("arrows", (steer, speed)):
            return
        length = np.array(speed) * (self._geometry.wheel_radius * WHEEL_ARROW_SECONDS)
        if np.max(np.abs(length)) < WHEEL_ARROW_MIN_LENGTH:
            self.wheel_arrows.visible = False
            return
        angle = np.array(steer)
        tips = self._wheel_xy + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        self.wheel_arrows.points = _lift(np.stack([self._wheel_xy, tips], axis=1), LIFT_MARKERS)
        self.wheel_arrows.visible = True

    def _update_traces(self, state: RoverState, shadow: tuple[float, ...] | None) -> None:
        if state.trace_epoch != self._trace_epoch:
            for trace in self.traces.values():
                trace.clear()
            self._trace_epoch = state.trace_epoch
        x, y, _yaw = state.odometry_pose
        self.traces["odometry"].append(float(x), float(y), LIFT_TRACES)
        ground_lift = LIFT_TRACES - self.base_height
        if state.truth_pose is not None:
            tx, ty, tz = state.truth_pose[:3]
            self.traces["truth"].append(float(tx), float(ty), float(tz) + ground_lift)
        if shadow is not None:
            sx, sy, sz, roll, pitch, yaw = shadow
            self.traces["shadow"].append(sx, sy, sz + ground_lift)
            if self._changed("shadow", shadow):
                self.shadow_frame.position = (sx, sy, sz)
                self.shadow_frame.wxyz = quat_from_rpy(roll, pitch, yaw)
        else:
            self._sent.pop("shadow", None)
        with self._lock:
            self._shadow_present = shadow is not None
            show = self._show_shadow
        self.shadow_frame.visible = show and shadow is not None
        if shadow is not None and not self._shadow_seen:
            self._shadow_seen = True
            if self._shadow_toggle is not None:
                self._shadow_toggle.visible = True

    def _follow_camera(self, origin: tuple[float, float, float]) -> None:
        """Shift every tab's camera by the rover's displacement, keeping each person's own view angle."""
        if self._follow_origin is None:
            self._follow_origin = np.array(origin)
            return
        now = time.monotonic()
        if now - self._follow_time < 1.0 / CAMERA_FOLLOW_HZ:
            return
        delta = np.array(origin) - self._follow_origin
        if np.linalg.norm(delta) < CAMERA_FOLLOW_STEP:
            return
        self._follow_origin += delta
        self._follow_time = now
        for client in self._server.get_clients().values():
            camera = client.camera
            with client.atomic():
                camera.look_at = camera.look_at + delta
                camera.position = camera.position + delta

    # -- regions ---------------------------------------------------------------------------------

    def _region_parts(self, mode: str) -> list:
        """Drawable pieces of a mode's admissible set, computed once per mode and cached."""
        cached = self._region_cache.get(mode)
        if cached is not None:
            return cached
        sets = regions(mode, self._geometry, REGION_EXTENT)
        parts: list = []
        for i, polygon in enumerate(sets.polygons):
            vertices, faces = triangulate_polygon(polygon.exterior, list(polygon.holes))
            if faces.shape[0]:
                vertices[:, 2] = LIFT_REGIONS
                colour = REGION_COLOURS.get(polygon.kind, REGION_COLOURS["outer"])
                parts.append(("mesh", f"{polygon.kind}_{i}", vertices, faces, colour))
        if len(sets.segments):
            segments = _lift(np.asarray(sets.segments, dtype=float).reshape(-1, 2, 2), LIFT_LINES)
            parts.append(("lines", "segments", segments, REGION_COLOURS["outer"]))
        for i, point in enumerate(sets.points):
            parts.append(("point", f"point_{i}", np.asarray(point, dtype=float)))
        sectors_v, sectors_f, lines = [], [], []
        offset = 0
        for lo, hi in sets.headings:
            for flip in (0.0, math.pi):  # headings are mod pi: both directions of travel
                a, b = lo + flip, hi + flip
                if b - a < HEADING_LINE_WIDTH:
                    mid = 0.5 * (a + b)
                    direction = np.array([math.cos(mid), math.sin(mid)])
                    lines.append([HEADING_FAN_RADII[0] * direction, HEADING_FAN_RADII[1] * direction])
                    continue
                vertices, faces = annular_sector(a, b, *HEADING_FAN_RADII)
                sectors_v.append(vertices)
                sectors_f.append(faces + offset)
                offset += vertices.shape[0]
        if sectors_v:
            vertices = np.concatenate(sectors_v)
            vertices[:, 2] = LIFT_REGIONS
            parts.append(("mesh", "headings", vertices, np.concatenate(sectors_f), HEADING_COLOUR))
        if lines:
            parts.append(("lines", "heading_lines", _lift(np.asarray(lines), LIFT_LINES), HEADING_COLOUR))
        self._region_cache[mode] = parts
        return parts

    def _draw_regions(self, mode: str) -> None:
        """Replace /regions/<old mode> with /regions/<mode> (the set's shape changes with the mode)."""
        if self._region_root is not None:
            self._region_root.remove()
            self._region_root = None
        if mode not in DRIVE_MODES:
            log.warning("no regions drawn for unknown drive mode %r", mode)
            return
        root_name = f"/regions/{mode}"
        self._region_root = self._scene.add_frame(root_name, show_axes=False)
        for part in self._region_parts(mode):
            kind, name = part[0], f"{root_name}/{part[1]}"
            if kind == "mesh":
                _, _, vertices, faces, colour = part
                self._scene.add_mesh_simple(
                    name,
                    vertices,
                    faces,
                    color=colour,
                    opacity=REGION_OPACITY,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                    flat_shading=True,
                )
            elif kind == "lines":
                _, _, segments, colour = part
                self._scene.add_line_segments(name, segments, colour, thickness=REGION_LINE_THICKNESS)
            else:
                _, _, point = part
                self._scene.add_icosphere(
                    name,
                    radius=REGION_POINT_RADIUS,
                    color=REGION_COLOURS["inner"],
                    position=(point[0], point[1], LIFT_LINES),
                    cast_shadow=False,
                )

    # -- clicks ----------------------------------------------------------------------------------

    def _on_click(self, event: viser.SceneClickEvent) -> None:
        icr = self.pick(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        if icr is None and event.client is not None:
            event.client.add_notification(
                "No ICR picked",
                "That click missed the ground: click on the ground, below the horizon.",
                auto_close_seconds=4.0,
            )

    def _snap(self, icr: np.ndarray, mode: str, policy: str) -> tuple[float, float] | None:
        """Where the mode's projection puts an ICR [m], or None when it becomes a translation."""
        # A unit yaw rate about the ICR: v = wz * (Y, -X).
        twist = np.array([icr[1], -icr[0], 1.0])
        try:
            solution = solve(mode, twist, self._geometry, policy=policy)
        except ValueError as error:
            log.warning("cannot preview the ICR snap: %s", error)
            return None
        return _finite_icr(solution.icr[0])

    def _show_target(self, target: np.ndarray | None, snapped: tuple[float, float] | None) -> None:
        self._refresh_pick_readouts()
        with self._server.atomic():
            if target is None:
                self.icr_target.visible = False
                self.icr_target_snapped.visible = False
                self.icr_target_link.visible = False
                return
            self.icr_target.position = (target[0], target[1], 0.0)
            self.icr_target.visible = True
            if snapped is None:
                self.icr_target_snapped.visible = False
                self.icr_target_link.visible = False
                return
            self.icr_target_snapped.position = (snapped[0], snapped[1], 0.0)
            self.icr_target_snapped.visible = True
            self.icr_target_link.points = _lift(np.array([[target[:2], snapped]]), LIFT_LINES)
            self.icr_target_link.visible = math.hypot(target[0] - snapped[0], target[1] - snapped[1]) > 1e-6


#: Marks "nothing sent yet" in RoverScene._sent (None is a value that can be sent).
_UNSENT = object()


def _finite_icr(icr) -> tuple[float, float] | None:
    """A drawable ICR (x, y) [m], or None for a translation, a NaN or one beyond ICR_DRAW_LIMIT."""
    if icr is None:
        return None
    try:
        x, y = (float(v) for v in icr)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(x) and math.isfinite(y)) or math.hypot(x, y) > ICR_DRAW_LIMIT:
        return None
    return (x, y)
