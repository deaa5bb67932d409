"""Ground: the level grid under /ground/grid and, for a height field, its mesh under
/ground/terrain; drawn as the backend describes its terrain (RoverState.backend_facts.terrain).

World frame, metres and radians (app.scene).
"""

from __future__ import annotations

import logging
import math

import numpy as np
import viser
import viser.transforms as vtf

from backend.interface import TerrainInfo
from description.style import TERRAIN_COLOUR
from description.terrain import PLANE_EXTENT, heightfield_from_info

from .geometry import heightfield_mesh

log = logging.getLogger(__name__)

ROOT = "/ground"
#: Height fields are drawn with at most this many points per side (strided) [points].
TERRAIN_MAX_POINTS = 160


class Ground:
    """The ground the rover stands on. show(terrain) redraws only when the description changed."""

    def __init__(self, scene: viser.SceneApi) -> None:
        self._scene = scene
        self._grid = scene.add_grid(
            f"{ROOT}/grid",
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
        self._terrain: viser.MeshHandle | None = None
        self._shown: TerrainInfo | None = None

    def show(self, terrain: TerrainInfo | None) -> None:
        """Draw the ground a backend describes: "flat" (the level grid), "incline" (the grid
        tilted to the slope) or "heightfield" (a mesh rebuilt from the same seeded spec). None
        and unknown kinds keep the level grid. Nothing is sent when `terrain` is what is shown."""
        if terrain == self._shown:
            return
        self._shown = terrain
        kind = "flat" if terrain is None else terrain.kind
        self._remove_mesh()
        self._grid.visible = True
        self._grid.wxyz = (1.0, 0.0, 0.0, 0.0)
        if kind == "incline":
            slope = math.radians(float(terrain.get("slope_deg", 0.0)))
            heading = math.radians(float(terrain.get("heading_deg", 0.0)))
            # Rising towards `heading`: turn about the horizontal axis perpendicular to it.
            axis = np.array([-math.sin(heading), math.cos(heading), 0.0])
            self._grid.wxyz = vtf.SO3.exp(-slope * axis).wxyz
        elif kind == "heightfield":
            spec = heightfield_from_info(terrain)
            stride = max(1, math.ceil(spec.size / TERRAIN_MAX_POINTS))
            # The terrain indexes heights [ix, iy]; the mesh wants rows along y.
            self.show_heights(spec.heights()[::stride, ::stride].T, spec.spacing * stride)
        elif kind != "flat":
            log.warning("terrain kind %r is not drawn; showing level ground", kind)

    def show_heights(self, heights: np.ndarray, cell_size: float, centre: tuple[float, float] = (0.0, 0.0)) -> None:
        """Show a height field: heights (rows along y, cols along x) [m], cell_size [m], centre
        (x, y) [m]. Replaces any shown before (the mesh's shape changes, so it is re-created)."""
        vertices, faces = heightfield_mesh(heights, cell_size, centre)
        self._remove_mesh()
        self._terrain = self._scene.add_mesh_simple(
            f"{ROOT}/terrain", vertices, faces, color=TERRAIN_COLOUR, flat_shading=False, side="double"
        )
        self._grid.visible = False  # a level grid would cut through the bumps

    def _remove_mesh(self) -> None:
        if self._terrain is not None:
            self._terrain.remove()
            self._terrain = None

    def remove(self) -> None:
        self._scene.remove_by_name(ROOT)
