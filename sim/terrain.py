"""PyBullet bodies for the terrains of description.terrain (flat, incline, heightfield).

World frame: REP-103, z up. The terrain specs, their heights and normals live in
description.terrain, with no PyBullet; this module only builds their static bodies.
"""

from __future__ import annotations

import pybullet as p

from description.terrain import FlatTerrain, HeightfieldTerrain, InclineTerrain, Terrain
from kinematics.rotations import to_xyzw


def build_terrain(terrain: Terrain, client: int) -> int:
    """The static PyBullet body of `terrain` on physics client `client`; returns its body id."""
    if isinstance(terrain, FlatTerrain):
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
        return p.createMultiBody(0.0, shape, physicsClientId=client)
    if isinstance(terrain, InclineTerrain):
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
        return p.createMultiBody(
            0.0,
            shape,
            basePosition=(0.0, 0.0, 0.0),
            baseOrientation=to_xyzw(terrain.orientation()),
            physicsClientId=client,
        )
    if isinstance(terrain, HeightfieldTerrain):
        h = terrain.heights()
        # PyBullet takes the data row-major with x varying fastest, and centres the shape on the
        # middle of the height range: shift the body so world z equals the stored heights.
        data = h.T.reshape(-1)
        shape = p.createCollisionShape(
            p.GEOM_HEIGHTFIELD,
            meshScale=(terrain.spacing, terrain.spacing, 1.0),
            heightfieldData=data.tolist(),
            numHeightfieldRows=terrain.size,
            numHeightfieldColumns=terrain.size,
            physicsClientId=client,
        )
        centre_z = (float(h.max()) + float(h.min())) / 2.0
        return p.createMultiBody(0.0, shape, basePosition=(0.0, 0.0, centre_z), physicsClientId=client)
    raise ValueError(
        f"terrain must be a FlatTerrain, InclineTerrain or HeightfieldTerrain (description.terrain), got {terrain!r}"
    )
