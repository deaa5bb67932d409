"""RoverScene: the rover's viser scene nodes, built once under named paths and updated in place.
Longer than 500 lines because it is one node tree: every group of nodes (rover, regions, ICRs,
traces, arrows, ground) shares the handles, the last-sent caches and the one atomic batch.

update() runs at the scene rate, so it avoids work that does not change what a tab sees: poses
and points are compared with what was last sent before they are assigned, joint frames are
posed in closed form (only those that moved), and everything goes out in one atomic batch.
The node paths, frames and units are listed in the package docstring (app.scene).
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np
import viser
import viser.transforms as vtf
import yourdfpy
from viser.extras import ViserUrdf

from app.gui.shadow import shadow_pose
from app.port import ControlPort
from backend.interface import WHEEL_NAMES, TerrainInfo
from backend.state import RoverState
from description.terrain import PLANE_EXTENT, heightfield_from_info
from kinematics import RoverGeometry, check_mode, solve
from kinematics.rotations import body_up, quat_from_rpy

from description.drawing import (
    RegionLines,
    RegionMesh,
    RegionPart,
    annular_sector,
    axle_segments,
    finite_icr,
    lift,
    region_parts,
    wheel_arrows,
)
from description.style import (
    AXLE_COLOUR,
    AXLE_THICKNESS,
    ICR_COMMANDED_COLOUR,
    ICR_MARKER_RADIUS,
    ICR_PIN_HEIGHT,
    ICR_PIN_THICKNESS,
    ICR_PROJECTED_COLOUR,
    ICR_PROJECTION_THICKNESS,
    ICR_RING_RADII,
    ICR_TARGET_COLOUR,
    LIFT_LINES,
    LIFT_MARKERS,
    LIFT_TRACES,
    ODOMETRY_TRACE_COLOUR,
    REGION_COLOURS,
    REGION_LINE_THICKNESS,
    REGION_OPACITY,
    REGION_POINT_RADIUS,
    SHADOW_AXES_LENGTH,
    SHADOW_COLOUR,
    SHADOW_GHOST_OPACITY,
    SHADOW_GHOST_WHEEL_WIDTH,
    TERRAIN_COLOUR,
    TRUTH_TRACE_COLOUR,
    WHEEL_ARROW_COLOUR,
    WHEEL_ARROW_HEAD_LENGTH,
    WHEEL_ARROW_HEAD_RADIUS,
    WHEEL_ARROW_MIN_LENGTH,
    WHEEL_ARROW_SHAFT_RADIUS,
)

from .geometry import GroundFrame, heightfield_mesh, pick_icr
from .joints import JointPoser
from .lighting import light_scene, matte_materials
from .panel import ScenePanel
from .traces import Trace

log = logging.getLogger(__name__)

#: Height fields are drawn with at most this many points per side (strided) [points].
TERRAIN_MAX_POINTS = 160

#: Where a new tab's camera starts, and where "Centre view on rover" puts it, relative to the
#: rover [m]: behind, to the right and above, looking at the rover.
CAMERA_OFFSET = (-1.7, -1.6, 1.5)

#: Camera follow: tabs' cameras are shifted with the rover once it moved this far [m], at most
#: this often [Hz] (each shift is one message per tab).
CAMERA_FOLLOW_STEP = 0.02
CAMERA_FOLLOW_HZ = 10.0

#: Pose changes of the rover and its ground plane smaller than this are not sent [m, and per
#: quaternion component: 1e-4 is ~0.01 deg]. A standing simulated rover creeps by ~3 um/s, and
#: sending that at the scene rate made every tab redraw its 3-D view 30 times a second while
#: nothing visibly moved (a core of software WebGL); 0.1 mm is far below a pixel.
POSE_TOLERANCE = 1e-4

#: Speed about a picked ICR until the panel's slider moves [m/s].
DEFAULT_ICR_SPEED = 0.1


class RoverScene:
    """The rover's viser scene, shaped like viser's ViserUrdf: build once, update in place.

    server: a running viser server; geometry: the rover's RoverGeometry (wheel positions for
    arrows and axle lines, steering limits); urdf_path: the URDF shown under /rover (the one
    description.robot.urdf_path() returns); port: the control loop, used when the operator
    clicks the ground to drive about an ICR; gui: whether to add the viewer's folder (a
    ScenePanel) at gui_order among the panel's folders.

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
        self._region_cache: dict[str, list[RegionPart]] = {}
        # The rover ground plane as last drawn: origin [m] and wxyz; GroundFrame built on demand.
        self._ground: tuple[tuple[float, float, float], tuple[float, ...]] = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        self._target_icr: np.ndarray | None = None
        # What was last sent, per drawn item, so unchanged values are not re-sent (viser's own
        # check costs an allclose per assignment).
        self._sent: dict[str, object] = {}

        scene = self._scene
        scene.set_up_direction("+z")
        light_scene(scene)
        server.initial_camera.position = CAMERA_OFFSET
        server.initial_camera.look_at = (0.0, 0.0, 0.1)
        self.grid = scene.add_grid(
            "/ground/grid",
            # The ground wherever a reset may put the rover (description.terrain.PLANE_EXTENT).
            width=2.0 * PLANE_EXTENT,
            height=2.0 * PLANE_EXTENT,
            cell_size=0.25,
            section_size=1.0,
            cell_color=(205, 205, 200),
            section_color=(150, 150, 145),
            plane_color=(238, 234, 224),
            plane_opacity=1.0,
            shadow_opacity=0.15,
        )
        self.terrain: viser.MeshHandle | None = None
        self._terrain_description: TerrainInfo | None = None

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
        matte_materials(model)
        self.urdf = ViserUrdf(server, model, root_node_name="/rover")
        self._joint_source = self._joint_sources(self.urdf.get_actuated_joint_names())
        self._cfg = [0.0] * len(self._joint_source)
        self.urdf.update_cfg(np.zeros(len(self._joint_source)))
        self.joints = JointPoser(model, self.urdf, scene, "/rover")

        # Overlays in the rover ground plane.
        self.region_frame = scene.add_frame("/regions", show_axes=False)
        self.icr_frame = scene.add_frame("/icr", show_axes=False)
        self.wheel_frame = scene.add_frame("/wheels", show_axes=False)
        hidden = np.zeros((1, 2, 3), dtype=np.float32)
        self.icr_commanded = self._add_marker("/icr/commanded", ICR_COMMANDED_COLOUR, ICR_MARKER_RADIUS)
        self.icr_projected = self._add_marker("/icr/projected", ICR_PROJECTED_COLOUR, ICR_MARKER_RADIUS)
        self.icr_projection = scene.add_line_segments(
            "/icr/projection", hidden, ICR_COMMANDED_COLOUR, thickness=ICR_PROJECTION_THICKNESS, visible=False
        )
        self.axles = scene.add_line_segments(
            "/icr/axles",
            lift(axle_segments(self._wheel_xy, np.zeros(4), None), LIFT_LINES),
            AXLE_COLOUR,
            thickness=AXLE_THICKNESS,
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
            shaft_radius=WHEEL_ARROW_SHAFT_RADIUS,
            head_radius=WHEEL_ARROW_HEAD_RADIUS,
            head_length=WHEEL_ARROW_HEAD_LENGTH,
            visible=False,
        )

        self.traces = {
            "odometry": Trace(scene, "/traces/odometry", ODOMETRY_TRACE_COLOUR),
            "truth": Trace(scene, "/traces/truth", TRUTH_TRACE_COLOUR),
            "shadow": Trace(scene, "/traces/shadow", SHADOW_COLOUR),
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

        #: Whether tabs' cameras follow the rover (the panel's checkbox sets it).
        self.follow = True
        self._follow_origin: np.ndarray | None = None
        self._follow_time = -math.inf
        #: Speed about the picked ICR [m/s], negative in reverse (the panel's slider sets it).
        self.icr_speed = DEFAULT_ICR_SPEED
        self._click_callback = scene.on_click()(self._on_click)
        # After on_click above: viser replays messages in order, so a tab that shows its
        # click-to-drive line has also applied the click filter.
        self.panel = ScenePanel(server, self, gui_order) if gui else None

    # -- construction helpers ------------------------------------------------------------------

    def _add_marker(self, name: str, colour: tuple[int, int, int], radius: float) -> viser.FrameHandle:
        """A ground marker: a frame placed at the point (moved as one) holding a ball on a pin
        and a ring on the ground, so it reads from any distance. Starts hidden."""
        frame = self._scene.add_frame(name, show_axes=False, visible=False)
        self._scene.add_icosphere(
            f"{name}/ball", radius=radius, color=colour, position=(0.0, 0.0, ICR_PIN_HEIGHT), cast_shadow=False
        )
        pin = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, ICR_PIN_HEIGHT]]], dtype=np.float32)
        self._scene.add_line_segments(f"{name}/pin", pin, colour, thickness=ICR_PIN_THICKNESS)
        inner, outer = ICR_RING_RADII
        ring_vertices, ring_faces = annular_sector(0.0, 2.0 * math.pi, inner * radius, outer * radius, steps=24)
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

    # -- public API ----------------------------------------------------------------------------

    def set_trace_visible(self, kind: str, visible: bool) -> None:
        """Show or hide one trace; kind is "odometry", "truth" or "shadow"."""
        if kind not in self.traces:
            raise ValueError(f"trace kind must be one of {sorted(self.traces)}, got {kind!r}")
        self.traces[kind].root.visible = bool(visible)

    def set_shadow_visible(self, visible: bool) -> None:
        """Show or hide the shadow simulation's trace and ghost (the ghost only while it reports)."""
        self.set_trace_visible("shadow", visible)
        with self._lock:
            self._show_shadow = bool(visible)
            self.shadow_frame.visible = self._show_shadow and self._shadow_present

    def set_regions_visible(self, visible: bool) -> None:
        """Show or hide the mode's admissible ICR regions."""
        self.region_frame.visible = bool(visible)

    def set_wheel_overlays_visible(self, visible: bool) -> None:
        """Show or hide the axle lines and the wheel velocity arrows."""
        self.axles.visible = bool(visible)
        self.wheel_frame.visible = bool(visible)

    def set_terrain(self, heights: np.ndarray, cell_size: float, centre: tuple[float, float] = (0.0, 0.0)) -> None:
        """Show a height field: heights (rows along y, cols along x) [m], cell_size [m], centre (x, y) [m].

        Replaces any terrain shown before (the mesh's shape changes, so it is re-created).
        """
        vertices, faces = heightfield_mesh(heights, cell_size, centre)
        if self.terrain is not None:
            self.terrain.remove()
        self.terrain = self._scene.add_mesh_simple(
            "/ground/terrain", vertices, faces, color=TERRAIN_COLOUR, flat_shading=False, side="double"
        )
        self.grid.visible = False  # a level grid would cut through the bumps

    def show_terrain(self, terrain: TerrainInfo | None) -> None:
        """Draw the ground a backend describes (its status's terrain, RoverState.backend_facts):
        "flat" (the level grid), "incline" (the grid tilted to the slope) or "heightfield" (a mesh
        rebuilt from the same seeded spec). None and unknown kinds keep the level grid."""
        kind = "flat" if terrain is None else terrain.kind
        if self.terrain is not None:
            self.terrain.remove()
            self.terrain = None
        self.grid.visible = True
        self.grid.wxyz = (1.0, 0.0, 0.0, 0.0)
        if kind == "incline":
            slope = math.radians(float(terrain.get("slope_deg", 0.0)))
            heading = math.radians(float(terrain.get("heading_deg", 0.0)))
            # Rising towards `heading`: turn about the horizontal axis perpendicular to it.
            axis = np.array([-math.sin(heading), math.cos(heading), 0.0])
            self.grid.wxyz = vtf.SO3.exp(-slope * axis).wxyz
        elif kind == "heightfield":
            spec = heightfield_from_info(terrain)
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
        terrain = state.backend_facts.terrain
        if terrain != self._terrain_description:
            self._terrain_description = terrain
            self.show_terrain(terrain)
        with self._server.atomic():
            if self._moved("rover", position, wxyz):
                self.rover_frame.position = position
                self.rover_frame.wxyz = wxyz
            if self._moved("ground", ground_origin, wxyz):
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
        if self.follow:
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
        sends it at panel.ICR_DRIVE_HZ). False, and no request, when no ICR was picked.
        """
        with self._lock:
            target = None if self._target_icr is None else self._target_icr.copy()
        if target is None:
            return False
        self._port.drive_icr(float(target[0]), float(target[1]), float(self.icr_speed), source)
        return True

    def forget_target(self) -> None:
        """Drop the picked ICR (its markers hide, every tab's line says none is picked)."""
        with self._lock:
            self._target_icr = None
        self._show_target(None, None)

    def pick_summary(self) -> tuple[np.ndarray | None, tuple[float, float] | None]:
        """The picked ICR [m] (body frame) or None, and where the current mode snaps it (None
        with no pick or no mode yet, or when the mode drives it as a straight line)."""
        with self._lock:
            target = None if self._target_icr is None else self._target_icr.copy()
            mode, policy = self._mode, self._policy
        return target, self._snap(target, mode, policy) if target is not None and mode else None

    @property
    def target_icr(self) -> np.ndarray | None:
        with self._lock:
            return None if self._target_icr is None else self._target_icr.copy()

    @property
    def mode(self) -> str | None:
        return self._mode

    @property
    def geometry(self) -> RoverGeometry:
        return self._geometry

    def centre_camera(self, client: viser.ClientHandle) -> None:
        """Put one tab's camera at CAMERA_OFFSET from the rover (turned with its heading), looking at it."""
        frame = self.ground_frame
        origin = frame.origin
        yaw = math.atan2(frame.rotation[1, 0], frame.rotation[0, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy, dz = CAMERA_OFFSET
        with client.atomic():
            client.camera.look_at = origin + np.array([0.0, 0.0, 0.1])
            client.camera.position = origin + np.array([c * dx - s * dy, s * dx + c * dy, dz])

    def close(self) -> None:
        """Remove this scene's nodes, click callback and GUI. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._scene.remove_click_callback(self._click_callback)
        if self.panel is not None:
            self.panel.close()
        for name in ("/shadow", "/traces", "/wheels", "/icr", "/regions", "/rover", "/ground"):
            self._scene.remove_by_name(name)

    # -- update helpers ------------------------------------------------------------------------

    def _changed(self, key: str, value: object) -> bool:
        """True (and remember `value`) when it differs from what was last sent under `key`."""
        if self._sent.get(key, _UNSENT) == value:
            return False
        self._sent[key] = value
        return True

    def _moved(self, key: str, position: tuple, wxyz: tuple) -> bool:
        """True (and remember the pose) when it is more than POSE_TOLERANCE from the pose last
        sent under `key`: a slow creep is sent once it has added up."""
        pose = np.array((*position, *wxyz))
        last = self._sent.get(key)
        if last is not None and float(np.max(np.abs(pose - last))) <= POSE_TOLERANCE:
            return False
        self._sent[key] = pose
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
        commanded = finite_icr(state.icr_commanded)
        projected = finite_icr(state.icr)
        if self._changed("icr", (commanded, projected)):
            if commanded is not None:
                self.icr_commanded.position = (commanded[0], commanded[1], 0.0)
            if projected is not None:
                self.icr_projected.position = (projected[0], projected[1], 0.0)
            self.icr_commanded.visible = commanded is not None
            self.icr_projected.visible = projected is not None
            both = commanded is not None and projected is not None
            if both and math.hypot(commanded[0] - projected[0], commanded[1] - projected[1]) > 1e-6:
                self.icr_projection.points = lift(np.array([[commanded, projected]]), LIFT_LINES)
                self.icr_projection.visible = True
            else:
                self.icr_projection.visible = False
        steer = tuple(w.steer for w in state.wheels) if len(state.wheels) == 4 else (0.0, 0.0, 0.0, 0.0)
        if self._changed("axles", (steer, projected)):
            icr = None if projected is None else np.array(projected)
            self.axles.points = lift(axle_segments(self._wheel_xy, np.array(steer), icr), LIFT_LINES)

    def _update_wheels(self, state: RoverState) -> None:
        if len(state.wheels) != 4:
            self.wheel_arrows.visible = False
            self._sent.pop("arrows", None)
            return
        steer = tuple(w.steer for w in state.wheels)
        speed = tuple(w.speed for w in state.wheels)
        if not self._changed("arrows", (steer, speed)):
            return
        arrows = wheel_arrows(self._wheel_xy, steer, speed, self._geometry.wheel_radius)
        if arrows is None:
            self.wheel_arrows.visible = False
            return
        self.wheel_arrows.points = lift(arrows, LIFT_MARKERS)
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
            if self.panel is not None:
                self.panel.show_shadow_toggle()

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
                # viser's position setter moves look_at by the same offset: setting look_at too
                # moved it twice (the view swung ahead of the rover) and cost a second
                # orientation solve per tab, ~0.3 ms each with the GIL held.
                camera.position = camera.position + delta

    # -- regions ---------------------------------------------------------------------------------

    def _region_parts(self, mode: str) -> list[RegionPart]:
        """Drawable pieces of a mode's admissible set, computed once per mode and cached."""
        parts = self._region_cache.get(mode)
        if parts is None:
            parts = self._region_cache[mode] = region_parts(mode, self._geometry)
        return parts

    def _draw_regions(self, mode: str) -> None:
        """Replace /regions/<old mode> with /regions/<mode> (the set's shape changes with the mode)."""
        if self._region_root is not None:
            self._region_root.remove()
            self._region_root = None
        try:
            check_mode(mode)
        except ValueError as error:
            log.warning("no regions drawn: %s", error)
            return
        root_name = f"/regions/{mode}"
        self._region_root = self._scene.add_frame(root_name, show_axes=False)
        for part in self._region_parts(mode):
            name = f"{root_name}/{part.name}"
            if isinstance(part, RegionMesh):
                self._scene.add_mesh_simple(
                    name,
                    part.vertices,
                    part.faces,
                    color=part.colour,
                    opacity=REGION_OPACITY,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                    flat_shading=True,
                )
            elif isinstance(part, RegionLines):
                self._scene.add_line_segments(name, part.segments, part.colour, thickness=REGION_LINE_THICKNESS)
            else:
                self._scene.add_icosphere(
                    name,
                    radius=REGION_POINT_RADIUS,
                    color=REGION_COLOURS["inner"],
                    position=(part.position[0], part.position[1], LIFT_LINES),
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
        return finite_icr(solution.icr[0])

    def _show_target(self, target: np.ndarray | None, snapped: tuple[float, float] | None) -> None:
        if self.panel is not None:
            self.panel.refresh()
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
            self.icr_target_link.points = lift(np.array([[target[:2], snapped]]), LIFT_LINES)
            self.icr_target_link.visible = math.hypot(target[0] - snapped[0], target[1] - snapped[1]) > 1e-6


#: Marks "nothing sent yet" in RoverScene._sent (None is a value that can be sent).
_UNSENT = object()
