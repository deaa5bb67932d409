"""Build the backend the settings name: the PyBullet simulation, or the real rover's link.

The app never branches on the backend after this point. The rover link is imported lazily, so
the simulation runs without it; a missing link is a clear BackendUnavailable, not an
ImportError at start-up.
"""

from __future__ import annotations

import dataclasses
import importlib

from backend.delay import DelayedBackend
from backend.interface import (
    Backend,
    BackendHealth,
    BackendStatus,
    ShadowReport,
    Telemetry,
    WheelCommand,
)
from kinematics import RoverGeometry

from .settings import Settings


class BackendUnavailable(RuntimeError):
    """The requested backend cannot be built here; the message says why and what to do."""


def make_backend(settings: Settings, geometry: RoverGeometry) -> Backend:
    if settings.rover.backend == "sim":
        return make_sim_backend(settings)
    primary = make_rover_link(settings)
    if settings.rover.shadow_sim:
        return ShadowedBackend(primary, make_sim(settings))
    return primary


def make_sim_backend(
    settings: Settings, geometry: RoverGeometry | None = None, urdf: str | None = None, soil=None
) -> Backend:
    """The simulation (make_sim), behind a delayed link when settings.sim.link_delay_s is set."""
    simulation = make_sim(settings, geometry=geometry, urdf=urdf, soil=soil)
    if settings.sim.link_delay_s > 0.0:
        return DelayedBackend(simulation, settings.sim.link_delay_s)
    return simulation


def make_sim(settings: Settings, geometry: RoverGeometry | None = None, urdf: str | None = None, soil=None) -> Backend:
    """The simulation on the configured terrain and soil, paced to the wall clock; with
    `geometry` and its generated `urdf`, an edited rover (app.sim_geometry); with `soil` (a
    sim.soils.Soil), that soil instead of the configured one (a fitted soil set at run time)."""
    import sim

    return sim.make_backend(
        settings.sim.terrain,
        soil=settings.sim.ground() if soil is None else soil,
        wheel_set=settings.rover.wheel_set,
        slope_deg=settings.sim.slope_deg,
        heading_deg=settings.sim.slope_heading_deg,
        seed=settings.sim.seed,
        realtime=True,
        geometry=geometry,
        urdf=urdf,
    )


def check_backend(settings: Settings) -> None:
    """Refuse early (BackendUnavailable or ValueError) what make_backend could not build."""
    if settings.rover.backend == "rover":
        _rover_link_parts(settings)


def _rover_link_parts(settings: Settings):
    try:
        rover_link = importlib.import_module("rover_link")
        config_module = importlib.import_module("rover_link.config")
    except ImportError as error:
        raise BackendUnavailable(f"the rover link cannot be imported ({error}); use --backend sim") from None
    backend_class = getattr(rover_link, "RoverLinkBackend", None)
    if backend_class is None:
        raise BackendUnavailable(
            "rover_link does not provide RoverLinkBackend yet, so --backend rover cannot start; use --backend sim"
        )
    rover_config = None if settings.link.rover_config is None else str(settings.link.rover_config)
    return backend_class, config_module.load_config(rover_config, url=settings.link.rover_url)


def make_rover_link(settings: Settings) -> Backend:
    backend_class, config = _rover_link_parts(settings)
    return backend_class(config)


class ShadowedBackend(Backend):
    """The real rover, with a simulation fed the same commands alongside it.

    Telemetry, health and arming are the rover's; the shadow's pose, health and soil appear in
    status().shadow (a ShadowReport), so the operator can compare where the model says the rover
    should be. The shadow never gates motion, so health() reads the rover alone.
    """

    def __init__(self, primary: Backend, shadow: Backend) -> None:
        self._primary = primary
        self._shadow = shadow
        self.name = f"{primary.name}+shadow"

    def start(self) -> None:
        self._shadow.start()
        self._primary.start()

    def send(self, command: WheelCommand) -> None:
        self._primary.send(command)
        self._shadow.send(command)

    def latest(self) -> Telemetry | None:
        return self._primary.latest()

    def health(self) -> BackendHealth:
        h = self._primary.health()
        # Built directly, not dataclasses.replace: this runs every control tick.
        return BackendHealth(
            self.name, h.link, h.healthy, h.armed, h.requires_arming, h.message, h.telemetry_age, h.steering, h.link_delay
        )

    def status(self) -> BackendStatus:
        status = self._primary.status()
        shadow_status = self._shadow.status()
        telemetry = self._shadow.latest()
        pose = None if telemetry is None else telemetry.truth_pose
        shadow = ShadowReport(healthy=shadow_status.healthy, message=shadow_status.message, pose=pose, soil=shadow_status.soil)
        return dataclasses.replace(status, name=self.name, shadow=shadow)

    def check_reset_pose(self, pose: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
        """The rover's check and the shadow's: the reset goes to both, and a shadow placed beyond
        its terrain would be lost until the next reset."""
        self._shadow.check_reset_pose(pose)
        return self._primary.check_reset_pose(pose)

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        self._primary.reset(pose)
        self._shadow.reset(pose)

    def stop(self) -> None:
        self._primary.stop()
        self._shadow.stop()

    def estop(self) -> None:
        # The real rover's own latch (e-stop topic, re-asserted after reconnects) comes first.
        try:
            self._primary.estop()
        finally:
            self._shadow.estop()

    def release_estop(self) -> None:
        self._primary.release_estop()
        self._shadow.release_estop()

    def arm(self) -> None:
        self._primary.arm()

    def disarm(self) -> None:
        self._primary.disarm()

    def close(self) -> None:
        try:
            self._primary.close()
        finally:
            self._shadow.close()
