"""PyBullet simulation of the Archimede rover (backend.interface.Backend implementation).

Conventions: REP-103 (x forward, y left, z up), wheel order FL, FR, RL, RR, SI units, radians.

Pieces: sim.terrain (PyBullet bodies for description.terrain's flat, incline and heightfield),
sim.soils (hard ground, setups A/B, Janosi-Hanamoto slip), sim.soil_file (a soil as a TOML
file: load_soil_file, soil_toml), sim.sensors (XM430 encoders),
sim.world.SimWorld (synchronous stepping; it loads description.robot's URDF, the file the viser
scene shows too), sim.backend.SimBackend (its own thread). The paper's experiments on top of it
live in experiments (experiments.scenarios).

Importing `sim` loads nothing heavy; `make_backend` and the submodules import PyBullet.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from description.terrain import make_terrain

if TYPE_CHECKING:
    from kinematics import RoverGeometry

__all__ = ["make_backend"]


def make_backend(
    terrain: str = "flat",
    *,
    soil="hard",
    wheel_set: str | None = None,
    slope_deg: float = 0.0,
    heading_deg: float = 0.0,
    seed: int = 0,
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    realtime: bool = True,
    command_timeout: float = 0.5,
    geometry: RoverGeometry | None = None,
    urdf: str | None = None,
):
    """A SimBackend from plain settings (for the app's settings and CLI flags).

    terrain: "flat" | "incline" (slope_deg 0..30 [deg], rising towards heading_deg [deg]) |
    "heightfield" (seeded with `seed`). soil: "hard", "A", "B", "tephra", "eac1a", or a
    sim.soils.Soil (sim.soil_file.load_soil_file reads one from a soil file). wheel_set:
    "low_grousers" | "high_grousers" | None (the setup's). start_pose: (x [m], y [m], yaw [rad]).
    geometry, urdf: an edited rover and the URDF generated for it (see sim.world.SimConfig).
    Call .start() on the result, .close() at the end.
    """
    from sim.backend import SimBackend
    from sim.world import SimConfig

    if not all(math.isfinite(v) for v in (slope_deg, heading_deg)):
        raise ValueError(f"slope_deg and heading_deg must be finite [deg], got {slope_deg!r}, {heading_deg!r}")
    config = SimConfig(
        terrain=make_terrain(terrain, slope_deg=slope_deg, heading_deg=heading_deg, seed=seed),
        soil=soil,
        wheel_set=wheel_set,
        start_pose=start_pose,
        soil_seed=seed,
        geometry=geometry,
        urdf=urdf,
    )
    return SimBackend(config, realtime=realtime, command_timeout=command_timeout)
