"""ShadowRover: the shadow simulation's rover under /shadow, axes at its base_link and a
translucent box from the ground up to base_link around the wheels; hidden while it reports no
pose. shadow_pose reads that pose from a RoverState (the scene draws it, the viewer panel
measures the rover's gap to it: app.gui.shadow).

The shadow simulation (`serve --backend rover --shadow-sim`) reports its pose in the backend
status: state.backend_facts.shadow.pose, a Pose3D (x, y, z [m], roll, pitch, yaw [rad]) or None.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import viser

from backend.interface import ShadowReport
from backend.state import RoverState
from description.style import (
    SHADOW_AXES_LENGTH,
    SHADOW_COLOUR,
    SHADOW_GHOST_OPACITY,
    SHADOW_GHOST_WHEEL_WIDTH,
)
from kinematics import RoverGeometry
from kinematics.rotations import quat_from_rpy

from .sent import Sent

ROOT = "/shadow"


def shadow_report(state: RoverState) -> ShadowReport | None:
    """The shadow simulation's report in a shadowed backend's status, or None."""
    return state.backend_facts.shadow


def shadow_pose(state: RoverState) -> tuple[float, float, float, float, float, float] | None:
    """The shadow simulation's base_link pose (x, y, z [m], roll, pitch, yaw [rad]), or None.

    None without a shadow, before its first telemetry, and when a value is not finite
    (backend.report reads the published pose).
    """
    report = shadow_report(state)
    if report is None or report.pose is None:
        return None
    return report.pose.as_tuple()


class ShadowRover:
    """The shadow's ghost, for a rover of `geometry` whose base_link is base_height [m] up.

    set_visible (from viser's GUI threads) and update (from the scene thread) agree under a
    lock: the ghost shows when it is wanted and the shadow reports a pose.
    """

    def __init__(self, scene: viser.SceneApi, geometry: RoverGeometry, base_height: float) -> None:
        self._scene = scene
        self._frame = scene.add_frame(
            ROOT, show_axes=True, axes_length=SHADOW_AXES_LENGTH, axes_radius=0.012, visible=False
        )
        scene.add_box(
            f"{ROOT}/ghost",
            color=SHADOW_COLOUR,
            dimensions=(
                2.0 * (geometry.half_wheelbase + geometry.wheel_radius),
                2.0 * geometry.half_track + SHADOW_GHOST_WHEEL_WIDTH,
                base_height,
            ),
            opacity=SHADOW_GHOST_OPACITY,
            position=(0.0, 0.0, -0.5 * base_height),
            cast_shadow=False,
            receive_shadow=False,
        )
        self._sent = Sent()
        self._lock = threading.Lock()
        self._wanted = True
        self._present = False
        self._seen = False
        self._seen_listeners: list[Callable[[], None]] = []

    def set_visible(self, visible: bool) -> None:
        """Show or hide the ghost (shown only while the shadow reports a pose)."""
        with self._lock:
            self._wanted = bool(visible)
            self._frame.visible = self._wanted and self._present

    def on_first_seen(self, listener: Callable[[], None]) -> None:
        """Call `listener()` once a shadow pose has arrived (now, if one already has)."""
        with self._lock:
            if not self._seen:
                self._seen_listeners.append(listener)
                return
        listener()

    def update(self, shadow: tuple[float, ...] | None) -> None:
        """Place the ghost at the shadow's pose (x, y, z [m], roll, pitch, yaw [rad]) or hide it (None)."""
        if shadow is not None and self._sent.changed("pose", shadow):
            sx, sy, sz, roll, pitch, yaw = shadow
            self._frame.position = (sx, sy, sz)
            self._frame.wxyz = quat_from_rpy(roll, pitch, yaw)
        elif shadow is None:
            self._sent.forget("pose")
        with self._lock:
            self._present = shadow is not None
            self._frame.visible = self._wanted and self._present
            first = shadow is not None and not self._seen
            if first:
                self._seen = True
                listeners, self._seen_listeners = self._seen_listeners, []
        if first:
            for listener in listeners:
                listener()

    def remove(self) -> None:
        self._scene.remove_by_name(ROOT)
