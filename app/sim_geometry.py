"""Restarting the simulated rover with an edited geometry (the what-if panel's "Apply to the
simulation", POST /api/geometry).

One description for both: description.robot.generate_urdf writes the edited rover's URDF into
the runtime's own temporary directory, and the new PyBullet world and the new 3-D scene load
that same file. The control loop keeps running the same object (the page's socket, the state
hub, the lease, the mode, the limits and a latched e-stop all carry over): it is stopped, handed
the new started backend and geometry (ControlLoop.replace_backend), and started again; then the
old backend is closed and the scene rebuilt.

Refused (GeometryRefused, with the reason) unless: the backend is the simulation (never the real
rover, with or without a shadow), no replay is shown, nothing is being recorded (a recording
holds one geometry), the caller may take the lease, and the rover is stopped (idle, e-stopped
or faulted, with zero wheel goals and no motion).
"""

from __future__ import annotations

import itertools
import logging
import shutil
import tempfile
import threading
from pathlib import Path

from backend.interface import Backend
from backend.state import Phase, RoverState
from description.robot import generate_urdf
from kinematics import RoverGeometry

from .backends import make_sim_backend
from .settings import Settings

log = logging.getLogger(__name__)

#: A rover moving slower than this counts as stopped [m/s, rad/s]; wheel goals must be zero.
STOPPED_SPEED = 1e-3
#: Phases in which the rover is held still.
STILL_PHASES = frozenset({Phase.IDLE, Phase.ESTOP, Phase.FAULT})


class GeometryRefused(RuntimeError):
    """The simulated rover cannot be restarted with a new geometry now; the message says why."""


def moving_problem(state: RoverState) -> str | None:
    """Why the rover does not count as stopped, or None when it does."""
    if state.phase not in STILL_PHASES:
        return f"the rover is in phase {state.phase.value}; stop it (release the controls) first"
    if any(abs(v) > STOPPED_SPEED for v in state.twist) or any(w.speed_goal != 0.0 for w in state.wheels):
        return "the rover is still moving; wait until it has stopped"
    return None


def refusal(settings: Settings, replaying: bool, recording: bool) -> str | None:
    """Why no geometry may be applied on this server now (before the lease and motion checks)."""
    if settings.rover.backend != "sim":
        return "the geometry can only be changed for the simulated rover; this server drives the real rover"
    if replaying:
        return "a replay is shown; go back to live first"
    if recording:
        return "a recording is running and holds one geometry; stop it first"
    return None


class UrdfFiles:
    """The edited rovers' URDF files, in a temporary directory removed by close()."""

    def __init__(self) -> None:
        self._dir: Path | None = None
        self._count = itertools.count(1)
        self._lock = threading.Lock()

    def write(self, geometry: RoverGeometry) -> Path:
        """A new file holding generate_urdf(geometry); the scene and the simulation load it."""
        with self._lock:
            if self._dir is None:
                self._dir = Path(tempfile.mkdtemp(prefix="archimede-urdf-"))
            path = self._dir / f"edited_{next(self._count)}.urdf"
        path.write_text(generate_urdf(geometry, name=geometry.name))
        return path

    def close(self) -> None:
        with self._lock:
            directory, self._dir = self._dir, None
        if directory is not None:
            shutil.rmtree(directory, ignore_errors=True)


def start_sim(settings: Settings, geometry: RoverGeometry, urdf: Path, soil=None) -> Backend:
    """The simulation of `settings` with the edited rover, started (blocks while PyBullet loads);
    soil: the one set at run time (Runtime.restart_on_soil), if any."""
    backend = make_sim_backend(settings, geometry=geometry, urdf=str(urdf), soil=soil)
    try:
        backend.start()
    except BaseException:
        backend.close()
        raise
    return backend
