"""MotionOverlay: the motion preview and the predictive display in the viser scene.

- /preview/ghost and /preview/path: while a drive command is held (or, before driving, when an
  ICR is picked by a click on the ground: the drive about it at the viewer's ICR speed), a ghost
  rover where the motion takes the rover at the horizon and its path (app.preview, the loop's
  own phase controller), recomputed at PREVIEW_RATE_HZ; /preview/pause says how long the wheels
  re-steer first when they must (the ghost's path starts after it).
- /predicted/ghost and /predicted/path: on a delayed link (state.link_delay), the rover where a
  command sent now takes effect (state.predicted_pose) and the path from the delayed rover to it
  (state.predicted_path); the delayed rover is the scene's own /rover. On a delayed link the
  preview starts from the predicted rover, where the command it previews would begin to act.

Built once, updated in place (positions, orientations, points, visibility, label text); nothing
is re-created per frame. Each overlay is a frame at its anchor (/predicted at the drawn rover,
/preview at the predicted rover on a delayed link, else at the drawn rover) with its path and
ghost fixed in it: while the rover drives on, only the frames move, as the rover's own frame
does, and the paths are re-sent only when their shape changes. A pose known in the odom frame is
placed relative to the drawn rover (truth where known, else odometry), so the overlays meet the
rover however far odometry has drifted. Units: m, rad.
"""

from __future__ import annotations

import math
import time

import numpy as np
import viser

from app.preview import preview_from_state
from app.settings import Settings
from backend.state import Phase, RoverState
from control.inputs import twist_from_icr
from control.prediction import PATH_POINTS
from description.style import (
    LIFT_LINES,
    PREDICTED_COLOUR,
    PREVIEW_COLOUR,
    PREVIEW_GHOST_HEIGHT,
    PREVIEW_GHOST_OPACITY,
    PREVIEW_PATH_THICKNESS,
    SHADOW_GHOST_WHEEL_WIDTH,
)
from kinematics import RoverGeometry
from kinematics.preview import SAMPLE_PERIOD
from kinematics.rotations import quat_from_rpy

#: The preview is recomputed at most this often [Hz] (a few ms of phase-controller ticks each).
PREVIEW_RATE_HZ = 10.0
#: Phases in which a held command previews nothing: the rover will not move.
STOPPED_PHASES = (Phase.ESTOP, Phase.FAULT)
#: Delays shorter than this [s] draw no predicted rover (it would sit on the rover).
MIN_DRAWN_DELAY = 1e-3
#: Changes smaller than this are not sent [m, rad]: far below a pixel, and a steady drive then
#: moves only the overlays' frames.
POSE_TOLERANCE = 1e-4


def compose(base, poses: np.ndarray) -> np.ndarray:
    """Poses (N, 3) [x, y, yaw] given in the frame of `base` (x, y, yaw), in base's frame's parent."""
    x, y, yaw = base
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.empty_like(poses)
    out[:, 0] = x + c * poses[:, 0] - s * poses[:, 1]
    out[:, 1] = y + s * poses[:, 0] + c * poses[:, 1]
    out[:, 2] = yaw + poses[:, 2]
    return out


def relative(base, poses: np.ndarray) -> np.ndarray:
    """Poses (N, 3) in the frame of `base` (x, y, yaw); both given in the same frame."""
    x, y, yaw = base
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = poses[:, 0] - x, poses[:, 1] - y
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, poses[:, 2] - yaw))


class MotionOverlay:
    """server: the viser server; geometry: the rover; settings: the app's (the preview's ramps,
    rate and horizon); base_height [m]: base_link above the ground, the most the ghosts rise;
    preview_period [s]: the least time between two preview computations.
    update(state, ...) from the scene thread; close() removes the nodes."""

    def __init__(
        self,
        server: viser.ViserServer,
        geometry: RoverGeometry,
        settings: Settings,
        base_height: float,
        preview_period: float = 1.0 / PREVIEW_RATE_HZ,
    ) -> None:
        self._server = server
        self._geometry = geometry
        self._settings = settings
        horizon = settings.control.preview_horizon_s
        self._points = int(math.ceil(horizon / SAMPLE_PERIOD - 1e-9)) + 1
        self._preview_period = preview_period
        self._next_preview = -math.inf
        self._poses_body: np.ndarray | None = None  # the last preview's poses [x, y, yaw], body frame
        self._resteer_s = 0.0
        scene = server.scene
        # A low slab over the rover's footprint: it marks the pose without hiding the paths.
        size = (
            2.0 * (geometry.half_wheelbase + geometry.wheel_radius),
            2.0 * geometry.half_track + SHADOW_GHOST_WHEEL_WIDTH,
            min(base_height, PREVIEW_GHOST_HEIGHT),
        )
        self._sent: dict[str, object] = {}  # what was last sent, per item (unchanged values are not re-sent)
        self._preview = self._ghost_and_path("/preview", PREVIEW_COLOUR, size, self._points)
        self._predicted = self._ghost_and_path("/predicted", PREDICTED_COLOUR, size, PATH_POINTS)
        self.pause = scene.add_label("/preview/pause", "", anchor="bottom-center", position=(0.0, 0.0, 0.45), visible=False)

    def _ghost_and_path(self, root: str, colour, size, points: int):
        """A frame at the overlay's anchor, its path and a ghost in the anchor's frame."""
        scene = self._server.scene
        frame = scene.add_frame(root, show_axes=False, visible=False)
        ghost = scene.add_frame(f"{root}/ghost", show_axes=False)
        scene.add_box(
            f"{root}/ghost/body", color=colour, dimensions=size, opacity=PREVIEW_GHOST_OPACITY,
            position=(0.0, 0.0, 0.5 * size[2]), cast_shadow=False, receive_shadow=False,
        )
        path = scene.add_line_segments(
            f"{root}/path", np.zeros((points - 1, 2, 3), dtype=np.float32), colour, thickness=PREVIEW_PATH_THICKNESS,
        )
        return frame, ghost, path

    # -- update ------------------------------------------------------------------------------
    def update(
        self, state: RoverState, ground_z: float, target_icr: np.ndarray | None = None, icr_speed: float = 0.0
    ) -> None:
        """Bring the overlays to `state`. ground_z [m]: the drawn rover's ground height;
        target_icr: the ICR picked by a click (body frame [m]) or None; icr_speed [m/s]: the
        speed a drive about it would go."""
        drawn = self._drawn_pose(state)
        odometry = np.asarray(state.odometry_pose, dtype=float)
        delayed = state.link_delay is not None and state.link_delay >= MIN_DRAWN_DELAY
        # The predicted pose and path in the drawn rover's frame (they are known in odom).
        anchor = drawn
        predicted_local = None
        if delayed and state.predicted_pose is not None:
            path = np.asarray(state.predicted_path, dtype=float)
            if path.shape == (PATH_POINTS, 2):
                flat = np.column_stack((path, np.zeros(len(path))))
                predicted_local = relative(odometry, flat)
                predicted_local[-1] = relative(odometry, np.asarray(state.predicted_pose, dtype=float)[None, :])[0]
                anchor = compose(drawn, predicted_local[-1:])[0]
        request = self._request(state, target_icr, icr_speed)
        now = time.monotonic()
        if request is None:
            self._poses_body = None
        elif now >= self._next_preview:
            self._next_preview = now + self._preview_period
            try:
                result = preview_from_state(state, request, self._geometry, self._settings, (math.inf, math.inf))
            except ValueError:
                self._poses_body = None
            else:
                self._poses_body = self._resample(result.poses[:, 1:])
                self._resteer_s = result.resteer_s
        z = ground_z + LIFT_LINES
        with self._server.atomic():
            self._draw("predicted", self._predicted, drawn if predicted_local is not None else None, predicted_local, z)
            self._draw("preview", self._preview, anchor, self._poses_body, z)
            paused = self._poses_body is not None and self._resteer_s > 0.0
            if paused and self._changed("pause", round(self._resteer_s, 2)):
                self.pause.text = f"re-steer {self._resteer_s:.2f} s"
            if self._changed("pause_visible", paused):
                self.pause.visible = paused

    def close(self) -> None:
        for name in ("/preview", "/predicted"):
            self._server.scene.remove_by_name(name)

    # -- helpers -----------------------------------------------------------------------------
    def _request(self, state: RoverState, target_icr: np.ndarray | None, icr_speed: float) -> np.ndarray | None:
        """The twist to preview: the held command, else a drive about the picked ICR while the
        rover stands; None for nothing to preview."""
        if state.phase in STOPPED_PHASES:
            return None
        command = np.asarray(state.command, dtype=float)
        if command.any():
            return command
        if target_icr is not None and state.phase is Phase.IDLE and icr_speed != 0.0:
            try:
                return twist_from_icr(float(target_icr[0]), float(target_icr[1]), float(icr_speed), self._geometry)
            except ValueError:
                return None
        return None

    @staticmethod
    def _drawn_pose(state: RoverState) -> np.ndarray:
        """The drawn rover's (x, y, yaw): the truth where known (as RoverScene draws it), else odometry."""
        if state.truth_pose is not None:
            x, y, _z, _roll, _pitch, yaw = state.truth_pose
            return np.array([x, y, yaw], dtype=float)
        return np.asarray(state.odometry_pose, dtype=float)

    def _resample(self, poses: np.ndarray) -> np.ndarray:
        """The preview's poses as exactly self._points rows (the horizon fixes their number)."""
        if poses.shape[0] == self._points:
            return poses
        index = np.linspace(0, poses.shape[0] - 1, self._points).round().astype(int)
        return poses[index]

    def _changed(self, key: str, value) -> bool:
        """True (and remember `value`) when it differs from what was last sent under `key`."""
        if key in self._sent and self._sent[key] == value:
            return False
        self._sent[key] = value
        return True

    def _moved(self, key: str, values: np.ndarray, tolerance: float) -> bool:
        """True (and remember `values`) when they moved more than `tolerance` since last sent."""
        last = self._sent.get(key)
        if isinstance(last, np.ndarray) and last.shape == values.shape and float(np.max(np.abs(values - last))) <= tolerance:
            return False
        self._sent[key] = values.copy()
        return True

    def _draw(self, key: str, nodes, base, poses: np.ndarray | None, z: float) -> None:
        """Show the overlay `nodes` (frame, ghost, path) with its frame at `base` (x, y, yaw,
        world) and its path through `poses` (N, 3) in base's frame, the ghost at the last one;
        hide it for base or poses None. Only what changed is sent: while the rover drives on,
        the frame moves and the path, fixed in it, stays."""
        frame, ghost, path = nodes
        shown = base is not None and poses is not None
        if self._changed(f"{key}_visible", shown):
            frame.visible = shown
        if not shown:
            return
        if self._moved(f"{key}_base", np.array([base[0], base[1], z, base[2]]), POSE_TOLERANCE):
            frame.position = (float(base[0]), float(base[1]), z)
            frame.wxyz = quat_from_rpy(0.0, 0.0, float(base[2]))
        if self._moved(f"{key}_poses", poses, POSE_TOLERANCE):
            end = poses[-1]
            ghost.position = (float(end[0]), float(end[1]), 0.0)
            ghost.wxyz = quat_from_rpy(0.0, 0.0, float(end[2]))
            segments = np.zeros((poses.shape[0] - 1, 2, 3), dtype=np.float32)
            segments[:, 0, :2] = poses[:-1, :2]
            segments[:, 1, :2] = poses[1:, :2]
            path.points = segments
