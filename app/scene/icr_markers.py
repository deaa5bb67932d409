"""IcrOverlay: the ICRs, axle lines and wheel arrows in the rover ground plane (app.scene).

    /icr/commanded, /icr/projected    requested and achieved ICR, /icr/projection between them
    /icr/axles                        each wheel's axle line, meeting at the ICR when steered
    /icr/target, /icr/target_snapped  the picked ICR and where the mode snaps it, linked
    /wheels/velocity                  wheel contact velocity arrows

Every node is built once (hidden where there is nothing to show) and updated in place; values
that did not change since they were last sent are not sent again. Metres, body frame.
"""

from __future__ import annotations

import math

import numpy as np
import viser

from backend.state import RoverState
from description.drawing import annular_sector, axle_segments, finite_icr, lift, wheel_arrows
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
    WHEEL_ARROW_COLOUR,
    WHEEL_ARROW_HEAD_LENGTH,
    WHEEL_ARROW_HEAD_RADIUS,
    WHEEL_ARROW_MIN_LENGTH,
    WHEEL_ARROW_SHAFT_RADIUS,
)
from kinematics import RoverGeometry

from .sent import Sent

#: Two ICRs closer than this are drawn as one (no link between them) [m].
SAME_POINT = 1e-6


def add_marker(scene: viser.SceneApi, name: str, colour: tuple[int, int, int], radius: float) -> viser.FrameHandle:
    """A ground marker: a frame placed at the point (moved as one) holding a ball on a pin and
    a ring on the ground, so it reads from any distance. Starts hidden."""
    frame = scene.add_frame(name, show_axes=False, visible=False)
    scene.add_icosphere(f"{name}/ball", radius=radius, color=colour, position=(0.0, 0.0, ICR_PIN_HEIGHT), cast_shadow=False)
    pin = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, ICR_PIN_HEIGHT]]], dtype=np.float32)
    scene.add_line_segments(f"{name}/pin", pin, colour, thickness=ICR_PIN_THICKNESS)
    inner, outer = ICR_RING_RADII
    ring_vertices, ring_faces = annular_sector(0.0, 2.0 * math.pi, inner * radius, outer * radius, steps=24)
    ring_vertices[:, 2] = LIFT_LINES
    scene.add_mesh_simple(
        f"{name}/ring", ring_vertices, ring_faces, color=colour, side="double", cast_shadow=False, receive_shadow=False
    )
    return frame


class IcrOverlay:
    """The ICR markers, axle lines and wheel arrows of the rover `geometry`."""

    def __init__(self, scene: viser.SceneApi, geometry: RoverGeometry) -> None:
        self._scene = scene
        self._wheel_radius = geometry.wheel_radius
        self._wheel_xy = np.asarray(geometry.wheel_positions, dtype=float)
        self._sent = Sent()
        self._icr_frame = scene.add_frame("/icr", show_axes=False)
        self._wheel_frame = scene.add_frame("/wheels", show_axes=False)
        hidden = np.zeros((1, 2, 3), dtype=np.float32)
        self._commanded = add_marker(scene, "/icr/commanded", ICR_COMMANDED_COLOUR, ICR_MARKER_RADIUS)
        self._projected = add_marker(scene, "/icr/projected", ICR_PROJECTED_COLOUR, ICR_MARKER_RADIUS)
        self._projection = scene.add_line_segments(
            "/icr/projection", hidden, ICR_COMMANDED_COLOUR, thickness=ICR_PROJECTION_THICKNESS, visible=False
        )
        self._axles = scene.add_line_segments(
            "/icr/axles",
            lift(axle_segments(self._wheel_xy, np.zeros(4), None), LIFT_LINES),
            AXLE_COLOUR,
            thickness=AXLE_THICKNESS,
        )
        self._target = add_marker(scene, "/icr/target", ICR_TARGET_COLOUR, 0.8 * ICR_MARKER_RADIUS)
        self._snapped = add_marker(scene, "/icr/target_snapped", ICR_PROJECTED_COLOUR, 0.8 * ICR_MARKER_RADIUS)
        self._target_link = scene.add_line_segments(
            "/icr/target_link", hidden, ICR_TARGET_COLOUR, thickness=0.015, visible=False
        )
        arrows = np.zeros((4, 2, 3), dtype=np.float32)
        arrows[:, :, :2] = self._wheel_xy[:, None, :]
        arrows[:, 1, 0] += WHEEL_ARROW_MIN_LENGTH
        self._arrows = scene.add_arrows(
            "/wheels/velocity",
            arrows,
            WHEEL_ARROW_COLOUR,
            shaft_radius=WHEEL_ARROW_SHAFT_RADIUS,
            head_radius=WHEEL_ARROW_HEAD_RADIUS,
            head_length=WHEEL_ARROW_HEAD_LENGTH,
            visible=False,
        )

    def place(self, origin: tuple, wxyz: tuple) -> None:
        """Put the overlay on the rover ground plane: origin [m] and wxyz in the world frame."""
        for frame in (self._icr_frame, self._wheel_frame):
            frame.position = origin
            frame.wxyz = wxyz

    def set_wheel_overlays_visible(self, visible: bool) -> None:
        """Show or hide the axle lines and the wheel velocity arrows."""
        self._axles.visible = bool(visible)
        self._wheel_frame.visible = bool(visible)

    def update(self, state: RoverState) -> None:
        """The commanded and projected ICRs, the axle lines and the wheel arrows of `state`."""
        commanded = finite_icr(state.icr_commanded)
        projected = finite_icr(state.icr)
        if self._sent.changed("icr", (commanded, projected)):
            self._show_icrs(commanded, projected)
        steer = tuple(w.steer for w in state.wheels) if len(state.wheels) == 4 else (0.0, 0.0, 0.0, 0.0)
        if self._sent.changed("axles", (steer, projected)):
            icr = None if projected is None else np.array(projected)
            self._axles.points = lift(axle_segments(self._wheel_xy, np.array(steer), icr), LIFT_LINES)
        self._update_arrows(state)

    def show_pick(self, target: np.ndarray | None, snapped: tuple[float, float] | None) -> None:
        """The picked ICR [m] (None: hide it) and where the mode snaps it (None: no snap shown)."""
        self._target.visible = target is not None
        if target is not None:
            self._target.position = (target[0], target[1], 0.0)
        if target is None or snapped is None:
            self._snapped.visible = False
            self._target_link.visible = False
            return
        self._snapped.position = (snapped[0], snapped[1], 0.0)
        self._snapped.visible = True
        self._target_link.points = lift(np.array([[target[:2], snapped]]), LIFT_LINES)
        self._target_link.visible = math.hypot(target[0] - snapped[0], target[1] - snapped[1]) > SAME_POINT

    def _show_icrs(self, commanded: tuple | None, projected: tuple | None) -> None:
        if commanded is not None:
            self._commanded.position = (commanded[0], commanded[1], 0.0)
        if projected is not None:
            self._projected.position = (projected[0], projected[1], 0.0)
        self._commanded.visible = commanded is not None
        self._projected.visible = projected is not None
        both = commanded is not None and projected is not None
        if both and math.hypot(commanded[0] - projected[0], commanded[1] - projected[1]) > SAME_POINT:
            self._projection.points = lift(np.array([[commanded, projected]]), LIFT_LINES)
            self._projection.visible = True
        else:
            self._projection.visible = False

    def _update_arrows(self, state: RoverState) -> None:
        if len(state.wheels) != 4:
            self._arrows.visible = False
            self._sent.forget("arrows")
            return
        steer = tuple(w.steer for w in state.wheels)
        speed = tuple(w.speed for w in state.wheels)
        if not self._sent.changed("arrows", (steer, speed)):
            return
        arrows = wheel_arrows(self._wheel_xy, steer, speed, self._wheel_radius)
        if arrows is None:
            self._arrows.visible = False
            return
        self._arrows.points = lift(arrows, LIFT_MARKERS)
        self._arrows.visible = True

    def remove(self) -> None:
        for name in ("/wheels", "/icr"):
            self._scene.remove_by_name(name)
