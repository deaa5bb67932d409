"""RoverScene: the rover's viser scene, a composition of small parts that each build their nodes
once under named paths and update them in place, like viser's own ViserUrdf:

    Ground (ground)          /ground/grid, /ground/terrain
    RoverModel (rover_model) /rover and the URDF below it
    RegionsOverlay (regions) /regions/<mode>
    IcrOverlay (icr_markers) /icr/..., /wheels/velocity
    RoverTraces (traces)     /traces/odometry, /traces/truth, /traces/shadow
    ShadowRover (shadow)     /shadow
    IcrPicker (picking)      click-to-drive's picked ICR and ICR speed (no nodes)
    CameraFollow (camera)    the tabs' cameras (no nodes)

update() runs at the scene rate, so it avoids work that does not change what a tab sees: poses
and points are compared with what was last sent before they are assigned, joint frames are
posed in closed form (only those that moved), and everything goes out in one atomic batch.
The node paths, frames and units are listed in the package docstring (app.scene).

The scene knows no GUI: the viewer's folder (app.gui.scene_panel) operates it through the
public methods below and hears of picks and of the first shadow pose through listeners.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import viser

from app.port import ControlPort
from backend.interface import TerrainInfo
from backend.state import RoverState
from kinematics import RoverGeometry

from .camera import CameraFollow
from .geometry import GroundFrame
from .ground import Ground
from .icr_markers import IcrOverlay
from .lighting import light_scene
from .picking import IcrPicker, PickListener
from .regions import RegionsOverlay
from .rover_model import RoverModel
from .sent import POSE_TOLERANCE, Sent
from .shadow import ShadowRover, shadow_pose
from .traces import RoverTraces, Trace

__all__ = ["POSE_TOLERANCE", "RoverScene"]


class RoverScene:
    """The rover's viser scene: build once, update in place.

    server: a running viser server; geometry: the rover's RoverGeometry (wheel positions for
    arrows and axle lines, steering limits); urdf_path: the URDF shown under /rover (the one
    description.robot.urdf_path() returns); port: the control loop, used when the operator
    drives about a picked ICR.

    update(state) is meant to be called from one thread at ~30 Hz; clicks and the viewer
    panel's calls arrive on viser's thread pool. close() removes everything this scene added.
    """

    def __init__(self, server: viser.ViserServer, geometry: RoverGeometry, urdf_path: Path | str, port: ControlPort) -> None:
        self._server = server
        self._geometry = geometry
        self._closed = False
        self._sent = Sent()
        scene = server.scene
        scene.set_up_direction("+z")
        light_scene(scene)
        self._camera = CameraFollow(server)
        self._ground = Ground(scene)
        self._model = RoverModel(server, urdf_path)
        self._regions = RegionsOverlay(scene, geometry)
        self._icr = IcrOverlay(scene, geometry)
        self._traces = RoverTraces(scene, self._model.base_height)
        self._shadow = ShadowRover(scene, geometry, self._model.base_height)
        self._picker = IcrPicker(geometry, port)
        self._picker.on_change(self._show_pick)
        # Registered before any viewer panel exists: viser replays messages in order, so a tab
        # that shows the panel's click-to-drive line has also applied the click filter.
        self._click_callback = scene.on_click()(self._on_click)

    # -- what the scene is ---------------------------------------------------------------------

    @property
    def geometry(self) -> RoverGeometry:
        return self._geometry

    @property
    def base_height(self) -> float:
        """base_link above the model's lowest point at the zero configuration [m]."""
        return self._model.base_height

    @property
    def mode(self) -> str | None:
        """The drive mode whose regions are drawn (None before the first update)."""
        return self._picker.mode

    @property
    def ground_frame(self) -> GroundFrame:
        """The rover ground plane as last drawn (world frame)."""
        return self._picker.ground_frame

    @property
    def ground_height(self) -> float:
        """Height of the rover ground plane's origin as last drawn (world z [m])."""
        return float(self._picker.ground_frame.origin[2])

    @property
    def traces(self) -> Mapping[str, Trace]:
        """The traces by kind ("odometry", "truth", "shadow")."""
        return self._traces.by_kind

    # -- updates -------------------------------------------------------------------------------

    def update(self, state: RoverState) -> None:
        """Bring the scene to `state`: rover pose and joints, regions on a mode change, ICRs,
        wheel arrows, traces, the shadow rover. Values that did not change are not re-sent."""
        if self._closed:
            return
        position, wxyz, ground_origin = self._model.poses(state)
        self._ground.show(state.backend_facts.terrain)
        shadow = shadow_pose(state)
        with self._server.atomic():
            self._model.update(state, position, wxyz)
            if self._sent.moved("ground", ground_origin, wxyz):
                self._regions.place(ground_origin, wxyz)
                self._icr.place(ground_origin, wxyz)
            if self._picker.follow(ground_origin, wxyz, state.mode, state.policy):
                self._regions.show_mode(state.mode)
            self._icr.update(state)
            self._traces.update(state, shadow)
            self._shadow.update(shadow)
        self._camera.update(ground_origin)

    def show_terrain(self, terrain: TerrainInfo | None) -> None:
        """Draw the ground a backend describes (RoverState.backend_facts.terrain): app.scene.ground."""
        self._ground.show(terrain)

    # -- what the scene shows ------------------------------------------------------------------

    def set_trace_visible(self, kind: str, visible: bool) -> None:
        """Show or hide one trace; kind is "odometry", "truth" or "shadow"."""
        self._traces.set_visible(kind, visible)

    def set_shadow_visible(self, visible: bool) -> None:
        """Show or hide the shadow simulation's trace and ghost (the ghost only while it reports)."""
        self._traces.set_visible("shadow", visible)
        self._shadow.set_visible(visible)

    def set_regions_visible(self, visible: bool) -> None:
        """Show or hide the mode's admissible ICR regions."""
        self._regions.set_visible(visible)

    def set_wheel_overlays_visible(self, visible: bool) -> None:
        """Show or hide the axle lines and the wheel velocity arrows."""
        self._icr.set_wheel_overlays_visible(visible)

    def on_shadow_seen(self, listener: Callable[[], None]) -> None:
        """Call `listener()` once a shadow simulation has reported a pose (now, if one has)."""
        self._shadow.on_first_seen(listener)

    # -- cameras -------------------------------------------------------------------------------

    @property
    def follow(self) -> bool:
        """Whether tabs' cameras follow the rover."""
        return self._camera.follow

    @follow.setter
    def follow(self, value: bool) -> None:
        self._camera.follow = bool(value)

    def centre_camera(self, client: viser.ClientHandle) -> None:
        """Put one tab's camera behind the rover (app.scene.camera.CAMERA_OFFSET), looking at it."""
        self._camera.centre(client, self.ground_frame)

    # -- click-to-drive ------------------------------------------------------------------------

    @property
    def target_icr(self) -> np.ndarray | None:
        """The picked ICR (body frame [m]) or None."""
        return self._picker.target

    @property
    def icr_speed(self) -> float:
        """Speed about the picked ICR [m/s], negative in reverse."""
        return self._picker.speed

    @icr_speed.setter
    def icr_speed(self, value: float) -> None:
        self._picker.speed = value

    def pick(self, ray_origin: np.ndarray, ray_direction: np.ndarray) -> np.ndarray | None:
        """Set the ICR target from a click ray (world frame); returns the body-frame ICR [m] or None."""
        return self._picker.pick(ray_origin, ray_direction)

    def drive_to_target(self, source: str = "viser") -> bool:
        """One drive_icr request about the picked ICR at the ICR speed [m/s], for lease `source`.

        The control loop's watchdog stops the rover unless this repeats (the viewer's hold
        button repeats it). False, and no request, when no ICR was picked.
        """
        return self._picker.drive(source)

    def forget_target(self) -> None:
        """Drop the picked ICR (its markers hide, the listeners hear that none is picked)."""
        self._picker.forget()

    def pick_summary(self) -> tuple[np.ndarray | None, tuple[float, float] | None]:
        """The picked ICR [m] (body frame) or None, and where the current mode snaps it (None
        with no pick or no mode yet, or when the mode drives it as a straight line)."""
        return self._picker.summary()

    def on_pick_change(self, listener: PickListener) -> None:
        """Call listener(target, snapped) after every change of the pick or of its snap."""
        self._picker.on_change(listener)

    def close(self) -> None:
        """Remove this scene's nodes and click callback. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._server.scene.remove_click_callback(self._click_callback)
        for part in (self._shadow, self._traces, self._icr, self._regions, self._model, self._ground):
            part.remove()

    # -- helpers -------------------------------------------------------------------------------

    def _show_pick(self, target: np.ndarray | None, snapped: tuple[float, float] | None) -> None:
        with self._server.atomic():
            self._icr.show_pick(target, snapped)

    def _on_click(self, event: viser.SceneClickEvent) -> None:
        icr = self.pick(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
        if icr is None and event.client is not None:
            event.client.add_notification(
                "No ICR picked",
                "That click missed the ground: click on the ground, below the horizon.",
                auto_close_seconds=4.0,
            )
