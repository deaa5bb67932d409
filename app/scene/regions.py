"""RegionsOverlay: the current mode's admissible ICR set under /regions/<mode>, in the rover
ground plane (app.scene). The set's shape changes with the mode, so a mode change replaces the
pieces below /regions; the /regions frame itself is built once and moved with the rover. A
mode's pieces are computed once (description.drawing.region_parts) and kept.
"""

from __future__ import annotations

import logging

import viser

from description.drawing import RegionLines, RegionMesh, RegionPart, region_parts
from description.style import (
    LIFT_LINES,
    REGION_COLOURS,
    REGION_LINE_THICKNESS,
    REGION_OPACITY,
    REGION_POINT_RADIUS,
)
from kinematics import RoverGeometry, check_mode

log = logging.getLogger(__name__)

ROOT = "/regions"


class RegionsOverlay:
    """The admissible ICR set of one mode at a time on `geometry`."""

    def __init__(self, scene: viser.SceneApi, geometry: RoverGeometry) -> None:
        self._scene = scene
        self._geometry = geometry
        self._frame = scene.add_frame(ROOT, show_axes=False)
        self._mode_root: viser.FrameHandle | None = None
        self._cache: dict[str, list[RegionPart]] = {}

    def place(self, origin: tuple, wxyz: tuple) -> None:
        """Put the regions on the rover ground plane: origin [m] and wxyz in the world frame."""
        self._frame.position = origin
        self._frame.wxyz = wxyz

    def set_visible(self, visible: bool) -> None:
        self._frame.visible = bool(visible)

    def show_mode(self, mode: str) -> None:
        """Replace /regions/<old mode> with /regions/<mode>; an unknown mode draws none."""
        if self._mode_root is not None:
            self._mode_root.remove()
            self._mode_root = None
        try:
            check_mode(mode)
        except ValueError as error:
            log.warning("no regions drawn: %s", error)
            return
        root_name = f"{ROOT}/{mode}"
        self._mode_root = self._scene.add_frame(root_name, show_axes=False)
        for part in self._parts(mode):
            self._add_part(f"{root_name}/{part.name}", part)

    def _parts(self, mode: str) -> list[RegionPart]:
        parts = self._cache.get(mode)
        if parts is None:
            parts = self._cache[mode] = region_parts(mode, self._geometry)
        return parts

    def _add_part(self, name: str, part: RegionPart) -> None:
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

    def remove(self) -> None:
        self._scene.remove_by_name(ROOT)
