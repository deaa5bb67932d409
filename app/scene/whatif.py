"""The what-if overlay: an edited rover's admissible ICR set drawn beside the real one, in one
tab's scene. S+ as an outline, the current mode's set filled and outlined, its translation
headings as a fan outside the real one, all in colours of their own.

It lives under WHATIF_ROOT, a child of the scene's /regions frame, so it rides on the rover
ground plane with the real regions and needs no pose updates of its own. `draw()` replaces the
pieces below the root in one atomic update (their shapes change with every edit); the root
stays. Units: metres, radians; points in the rover ground plane (x forward, y left).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import viser

from description.drawing import REGION_EXTENT, annular_sector, lift, triangulate_polygon
from description.style import LIFT_LINES, LIFT_REGIONS
from kinematics import RoverGeometry, regions

#: The overlay's node: below /regions, so it follows the rover ground plane.
WHATIF_ROOT = "/regions/whatif"
#: The edited mode's set (fill and outline), and the edited S+ outline (RGB 0-255).
WHATIF_COLOUR = (225, 40, 150)
WHATIF_SPLUS_COLOUR = (245, 170, 0)
WHATIF_OPACITY = 0.22
WHATIF_LINE_THICKNESS = 0.02
WHATIF_SPLUS_THICKNESS = 0.012
#: The edited headings' fan sits just outside the real one (style.HEADING_FAN_RADII) [m].
WHATIF_FAN_RADII = (1.3, 1.6)
#: Heights over the real regions, so the overlay is never hidden under them [m].
LIFT_WHATIF_FILL = LIFT_REGIONS + 0.003
LIFT_WHATIF_LINES = LIFT_LINES + 0.004
#: The mode whose set is S+ itself.
S_PLUS_MODE = "general_ackermann"


def ring_segments(ring: np.ndarray) -> np.ndarray:
    """A closed ring (M, 2) [m] as its M edges (M, 2, 2)."""
    ring = np.asarray(ring, dtype=float)
    return np.stack([ring, np.roll(ring, -1, axis=0)], axis=1)


@dataclasses.dataclass(frozen=True)
class WhatIfShapes:
    """What to draw for one edited geometry and mode, lifted to 3-D [m].

    fills: (vertices (V, 3), faces (F, 3)) per filled piece of the mode's set; outline (N, 2, 3):
    the mode's polygon edges and line-shaped pieces; splus (K, 2, 3): S+'s edges; fan:
    (vertices, faces) of the heading fan or None; points (P, 2): single admissible ICRs.
    """

    fills: tuple[tuple[np.ndarray, np.ndarray], ...]
    outline: np.ndarray
    splus: np.ndarray
    fan: tuple[np.ndarray, np.ndarray] | None
    points: np.ndarray


def whatif_shapes(mode: str, geometry: RoverGeometry, extent: float = REGION_EXTENT) -> WhatIfShapes:
    """The overlay's pieces for `mode` on `geometry` within `extent` [m]. ValueError for an
    unknown mode."""
    mode_set = regions(mode, geometry, extent)
    fills, edges = [], []
    for polygon in mode_set.polygons:
        vertices, faces = triangulate_polygon(polygon.exterior, list(polygon.holes))
        if faces.shape[0]:
            vertices[:, 2] = LIFT_WHATIF_FILL
            fills.append((vertices, faces))
        edges.extend(ring_segments(ring) for ring in (polygon.exterior, *polygon.holes))
    edges.extend(np.asarray(segment, dtype=float)[None, :, :] for segment in mode_set.segments)
    splus = [
        ring_segments(ring)
        for polygon in regions(S_PLUS_MODE, geometry, extent).polygons
        for ring in (polygon.exterior, *polygon.holes)
    ]
    sectors_v, sectors_f, offset = [], [], 0
    for lo, hi in mode_set.headings:
        for flip in (0.0, math.pi):  # headings are mod pi: both directions of travel
            # A zero-width band (straight only) gets a thin wedge so it can be seen.
            half = max(0.5 * (hi - lo), math.radians(0.75))
            mid = 0.5 * (lo + hi) + flip
            vertices, faces = annular_sector(mid - half, mid + half, *WHATIF_FAN_RADII)
            sectors_v.append(vertices)
            sectors_f.append(faces + offset)
            offset += vertices.shape[0]
    fan = None
    if sectors_v:
        vertices = np.concatenate(sectors_v)
        vertices[:, 2] = LIFT_WHATIF_FILL
        fan = (vertices, np.concatenate(sectors_f))
    empty = np.zeros((0, 2, 2))
    return WhatIfShapes(
        fills=tuple(fills),
        outline=lift(np.concatenate(edges) if edges else empty, LIFT_WHATIF_LINES),
        splus=lift(np.concatenate(splus) if splus else empty, LIFT_WHATIF_LINES),
        fan=fan,
        points=np.asarray(mode_set.points, dtype=float).reshape(-1, 2),
    )


class WhatIfOverlay:
    """One tab's overlay. scene: that tab's scene (viser ClientHandle.scene); atomic: its
    ClientHandle.atomic, so a redraw reaches the tab as one update."""

    def __init__(self, scene: viser.SceneApi, atomic) -> None:
        self._scene = scene
        self._atomic = atomic
        self._root = scene.add_frame(WHATIF_ROOT, show_axes=False, visible=False)
        self._pieces: list = []

    @property
    def visible(self) -> bool:
        return self._root.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._root.visible = bool(value)

    def draw(self, shapes: WhatIfShapes) -> None:
        """Replace the drawn pieces with `shapes`."""
        with self._atomic():
            self.clear()
            add = self._pieces.append
            for i, (vertices, faces) in enumerate(shapes.fills):
                add(self._scene.add_mesh_simple(
                    f"{WHATIF_ROOT}/fill_{i}", vertices, faces, color=WHATIF_COLOUR, opacity=WHATIF_OPACITY,
                    side="double", cast_shadow=False, receive_shadow=False, flat_shading=True,
                ))  # fmt: skip
            if shapes.fan is not None:
                add(self._scene.add_mesh_simple(
                    f"{WHATIF_ROOT}/headings", *shapes.fan, color=WHATIF_COLOUR, opacity=WHATIF_OPACITY,
                    side="double", cast_shadow=False, receive_shadow=False, flat_shading=True,
                ))  # fmt: skip
            if shapes.splus.shape[0]:
                add(self._scene.add_line_segments(
                    f"{WHATIF_ROOT}/s_plus", shapes.splus, WHATIF_SPLUS_COLOUR, thickness=WHATIF_SPLUS_THICKNESS
                ))  # fmt: skip
            if shapes.outline.shape[0]:
                add(self._scene.add_line_segments(
                    f"{WHATIF_ROOT}/outline", shapes.outline, WHATIF_COLOUR, thickness=WHATIF_LINE_THICKNESS
                ))  # fmt: skip
            for i, (x, y) in enumerate(shapes.points):
                add(self._scene.add_icosphere(
                    f"{WHATIF_ROOT}/point_{i}", radius=0.05, color=WHATIF_COLOUR,
                    position=(float(x), float(y), LIFT_WHATIF_LINES), cast_shadow=False,
                ))  # fmt: skip

    def clear(self) -> None:
        """Remove the drawn pieces; the root stays."""
        for piece in self._pieces:
            piece.remove()
        self._pieces.clear()

    def remove(self) -> None:
        self.clear()
        self._root.remove()
