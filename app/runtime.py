"""The long-lived parts of a server, started in order and stopped in reverse:
backend -> control loop (with the session recorder on its tick hook) -> viser server (loopback,
private port) -> scene and GUI -> scene thread; and the recording-analysis worker process
(app.analysis_worker), started on the first analysis asked for and stopped first.

`start()` and `stop()` block (PyBullet loading, thread joins); the lifespan runs them off the
event loop. The scene thread calls RoverScene.update / RoverGui.update at scene_rate_hz, so viser
work never runs on an event loop or in the control loop.

Replay: while a recording is replayed, the scene thread shows the replay's state instead of the
live snapshot, and the scene's and GUI's clicks reach a read-only ReplayPort through a PortSwitch
(the e-stop always reaches the live control loop). The live loop keeps running underneath.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import logging
import threading
from collections.abc import Callable
from pathlib import Path

import viser

from backend.delay import DelayedBackend
from backend.interface import Backend
from backend.state import RoverState
from control import ControlLoop
from description.robot import urdf_path
from kinematics import RoverGeometry, unreachable_mode_problem
from recording import SessionRecorder

from .analysis_worker import AnalysisWorker
from .calibration_jobs import CalibrationJobs
from .gui import RoverGui, ScenePanel
from .gui.whatif import WhatIfPanel
from .port import ControlPort
from .replay import Replay, ReplayPort, ReplayReadOnly
from .scene import RoverScene
from .scene.motion import MotionOverlay
from .settings import Settings
from .sim_geometry import GeometryRefused, UrdfFiles, moving_problem, refusal, start_sim
from .viser_private import start_private_viser

log = logging.getLogger(__name__)

BackendFactory = Callable[[Settings, RoverGeometry], Backend]

#: Each switch between live and replay shifts the trace epoch the scene sees by this much, so the
#: scene and the GUI plot clear their traces on every switch (they clear on any epoch change).
VIEW_EPOCH_STRIDE = 1 << 32
#: The replay notice sits above the GUI's folders (RoverGui uses orders 0 and up).
REPLAY_NOTICE_ORDER = -10.0


class PortSwitch:
    """The app.port.ControlPort the viser scene and GUI hold: the live control loop, or a
    ReplayPort while a replay is shown (then everything but the e-stop is refused with
    ReplayReadOnly, which the GUI shows as a notification).

    The e-stop always goes to the live loop: a replay on screen must never swallow a stop."""

    def __init__(self, live: ControlLoop) -> None:
        self._live = live
        self._target: ControlPort = live

    def use(self, target: ControlPort | None) -> None:
        """Route to `target`, or back to the live loop for None."""
        self._target = self._live if target is None else target

    @property
    def replaying(self) -> bool:
        return self._target is not self._live

    def set_mode(self, mode: str, source: str | None = None) -> None:
        self._target.set_mode(mode, source=source)

    def set_policy(self, policy: str, source: str | None = None) -> None:
        self._target.set_policy(policy, source=source)

    def set_speed_limits(self, max_linear: float, max_angular: float, source: str | None = None) -> None:
        self._target.set_speed_limits(max_linear, max_angular, source=source)

    def drive(self, twist, source: str, duration: float | None = None) -> None:
        self._target.drive(twist, source, duration)

    def drive_icr(self, icr_x: float, icr_y: float, speed: float, source: str) -> None:
        self._target.drive_icr(icr_x, icr_y, speed, source)

    def estop(self, source: str) -> None:
        self._live.estop(source)

    def release_estop(self, source: str, generation: int) -> None:
        # Checked before the replay's refusal: a release that names no press is wrong everywhere.
        if generation is None:
            raise ValueError("generation is required: name the e-stop generation shown to the operator")
        if self.replaying:
            raise ReplayReadOnly("cannot release the e-stop during a replay; go back to live first")
        self._live.release_estop(source, generation)

    def reset(self, pose: tuple[float, float, float] | None = None, source: str | None = None) -> None:
        self._target.reset(pose, source=source)

    def clear_traces(self) -> None:
        self._target.clear_traces()

    def snapshot(self) -> RoverState:
        return self._target.snapshot()


class Runtime:
    """backend_factory(settings, geometry) builds the backend (default app.backends.make_backend)."""

    def __init__(self, settings: Settings, backend_factory: BackendFactory | None = None) -> None:
        self.settings = settings
        self.geometry = RoverGeometry.archimede(settings.rover.wheel_set)
        if backend_factory is None:
            from .backends import make_backend

            backend_factory = make_backend
        self._backend_factory = backend_factory
        self.backend: Backend | None = None
        self.control: ControlLoop | None = None
        self.viser: viser.ViserServer | None = None
        self.viser_port: int | None = None
        self.viser_secret: str | None = None  # the relay's pass to the private viser port
        self.scene: RoverScene | None = None
        self.scene_panel: ScenePanel | None = None  # the viewer's folder operating the scene
        self.motion: MotionOverlay | None = None
        self.gui: RoverGui | None = None
        self.whatif: WhatIfPanel | None = None
        # Held by the scene thread for each update and by apply_geometry while it swaps the scene.
        self._scene_lock = threading.Lock()
        self._apply_lock = threading.Lock()  # one geometry (or soil) change at a time
        self._sim_soil = None  # the soil set at run time (restart_on_soil); None: the configured one
        self._urdf_files = UrdfFiles()
        self._scene_stop = threading.Event()
        self._scene_thread: threading.Thread | None = None
        self.recorder = SessionRecorder(settings.recording.recordings_dir, geometry=self.geometry)
        self.analysis = AnalysisWorker()  # no process until the first analysis
        self.calibrations = CalibrationJobs(settings.recording.recordings_dir)  # nor until the first calibration
        self.port: PortSwitch | None = None
        self._replay_lock = threading.Lock()
        # (replay or None, switch count), swapped as one object so the scene thread never sees
        # a replay with the previous switch count.
        self._view: tuple[Replay | None, int] = (None, 0)
        self._replay_notice = None  # the viser panel's "REPLAY" line while a replay is shown

    def start(self) -> None:
        """Start everything; on a failure, stop what had started and raise."""
        try:
            self.backend = self._backend_factory(self.settings, self.geometry)
            self.backend.start()
            self.control = ControlLoop(self.backend, self.geometry, self.settings.control, self.settings.traces)
            # Every tick goes to the recorder while it records; idle, the loop skips the state build.
            recorder = self.recorder
            self.control.add_tick_hook(recorder.record, wanted=lambda: recorder.active)
            self.control.start()
            self.port = PortSwitch(self.control)
            # viser prints its private address unconditionally; people must use /viser/ on the
            # public port instead, so the banner is swallowed.
            with contextlib.redirect_stdout(io.StringIO()):
                self.viser, self.viser_secret = start_private_viser("Archimede rover")
            self.viser_port = self.viser.get_port()
            self.gui = RoverGui(
                self.viser,
                self.port,
                self.geometry,
                max_linear_speed=self.settings.control.max_linear_speed,
                max_yaw_rate=self.settings.control.max_yaw_rate,
            )
            self.scene = RoverScene(self.viser, self.geometry, urdf_path(self.settings.rover.wheel_set), self.port)
            self.scene_panel = ScenePanel.for_scene(self.viser, self.scene)
            sim = self.settings.rover.backend == "sim"
            self.whatif = WhatIfPanel(self.viser, self.port, self.geometry, apply=self.apply_geometry if sim else None)
            self.motion = MotionOverlay(self.viser, self.geometry, self.settings, self.scene.base_height)
            self._scene_thread = threading.Thread(target=self._scene_loop, name="viser-scene", daemon=True)
            self._scene_thread.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Stop in reverse order; every step runs even if an earlier one fails. Idempotent."""
        _quietly(self.analysis.close, "analysis.close")
        _quietly(self.calibrations.close, "calibrations.close")
        self._scene_stop.set()
        if self._scene_thread is not None:
            self._scene_thread.join(timeout=1.0)
            self._scene_thread = None
        _quietly(self.close_replay, "close_replay")
        for name in ("motion", "whatif", "scene_panel", "scene", "gui"):
            part = getattr(self, name)
            if part is not None:
                _quietly(part.close, f"{name}.close")
                setattr(self, name, None)
        if self.viser is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                _quietly(self.viser.stop, "viser.stop")
            self.viser = None
        if self.control is not None:
            _quietly(self.control.stop, "control.stop")
        # After the loop has stopped, so the recording ends with the stopped rover.
        _quietly(self.recorder.close, "recorder.close")
        if self.backend is not None:
            _quietly(self.backend.close, "backend.close")
        _quietly(self._urdf_files.close, "urdf_files.close")

    # -- an edited rover in the simulation -----------------------------------------------------
    def apply_geometry(self, geometry: RoverGeometry, source: str) -> None:
        """Restart the simulated rover as `geometry` (app.sim_geometry): blocks while PyBullet
        loads (call it off the event loop). GeometryRefused with the reason when it may not (the
        real rover, a replay, a recording, the rover moving), LeaseError when another client
        holds the lease; on a failure to build the new world the old rover keeps running."""
        with self._apply_lock:
            problem = refusal(self.settings, self.port is not None and self.port.replaying, self.recorder.active)
            if problem is None and self.control is None:
                problem = "the server is not running"
            if problem is not None:
                raise GeometryRefused(problem)
            held = self.control.lease_holder() == source
            self.control.take_control(source)  # the lease free or the caller's, as for a reset
            try:
                problem = moving_problem(self.control.snapshot())
                if problem is None and (unreachable := unreachable_mode_problem(self.control.mode, geometry)):
                    problem = f"{unreachable}; pick another drive mode before applying this geometry"
                if problem is not None:
                    raise GeometryRefused(problem)
                urdf = self._urdf_files.write(geometry)
                try:
                    backend = start_sim(self.settings, geometry, urdf, soil=self._sim_soil)
                except Exception as error:  # PyBullet refusing the edited rover: the old one runs on
                    log.exception("the edited rover could not be simulated")
                    raise GeometryRefused(f"the simulation could not be built with this geometry: {error}") from None
            except GeometryRefused:
                if not held:  # a refused change leaves the lease as it found it
                    self.control.release_control(source)
                raise
            old = self.backend
            self.control.stop()  # closes the sends, stops the old rover's wheels
            self.control.replace_backend(backend, geometry)
            self.backend, self.geometry = backend, geometry
            self.control.start()
            self.recorder.geometry = geometry
            _quietly(old.close, "backend.close")
            with self._scene_lock:
                _quietly(self.scene_panel.close, "scene_panel.close")
                _quietly(self.scene.close, "scene.close")
                self.scene = RoverScene(self.viser, geometry, urdf, self.port)
                self.scene_panel = ScenePanel.for_scene(self.viser, self.scene)
                _quietly(self.motion.close, "motion.close")
                self.motion = MotionOverlay(self.viser, geometry, self.settings, self.scene.base_height)
            self.whatif.set_geometry(geometry)
            log.info("simulated rover restarted with an edited geometry by %s: %s", source, geometry.describe())

    def viser_clients(self) -> int:
        return 0 if self.viser is None else len(self.viser.get_clients())

    # -- recording and replay --------------------------------------------------------------------
    def session_meta(self, note: str | None = None) -> dict:
        """What a recording's metadata says about this session (kind, backend, wheel set, soil)."""
        settings = self.settings
        status = self.backend.status() if self.backend is not None else None
        soil = None if status is None else status.soil
        if soil is None and status is not None and status.shadow is not None:
            soil = status.shadow.soil  # a shadowed rover: the soil its simulation assumes
        meta = {
            "session": "shadow" if settings.rover.shadow_sim else settings.rover.backend,
            "backend": settings.rover.backend,
            "wheel_set": settings.rover.wheel_set,
            "soil": soil,
        }
        if note:
            meta["note"] = note
        return meta

    @property
    def simulated(self) -> bool:
        """The backend is the simulation (not the real rover, nor one with a shadow), maybe
        behind a delayed link."""
        return self.settings.rover.backend == "sim" and callable(getattr(self._simulation(), "set_soil", None))

    def _simulation(self):
        # A soil change is not link traffic: it goes to the simulation behind a delayed link.
        return self.backend.inner if isinstance(self.backend, DelayedBackend) else self.backend

    def restart_on_soil(self, soil, source: str) -> None:
        """Rebuild the simulation on `soil` (a sim.soils.Soil), the rover back at its start and
        stopped: the control loop's reset, with its lease check (LeaseError); the soil takes
        effect with that reset. RuntimeError when the backend is not the simulation."""
        if not self.simulated:
            raise RuntimeError(f"the backend is {self.settings.rover.backend!r}, not the simulation: its soil cannot be changed")
        with self._apply_lock:  # not while a geometry change builds the next simulation
            simulation = self._simulation()
            simulation.set_soil(soil)
            try:
                self.control.reset(None, source=source)
            except BaseException:
                simulation.set_soil(None)  # refused: the soil must not arrive with some later reset
                raise
            self._sim_soil = soil  # an edited rover built later keeps it

    @property
    def replay(self) -> Replay | None:
        return self._view[0]

    def open_replay(self, name: str) -> Replay:
        """Show recording `name` in the scene instead of the live rover (blocks while the
        analysis worker process decodes it: call it off the event loop). Replaces a replay
        already shown.

        ValueError for a bad name, FileNotFoundError for an unknown one, RecordingError for a
        file that is not a recording, ValueError for one without ticks, WorkerLost when the
        worker process died."""
        path: Path = self.recorder.path_for(name)
        replay = Replay(self.analysis.decode(path).result())
        with self._replay_lock:
            _, switches = self._view
            self.port.use(ReplayPort(replay))
            self._view = (replay, switches + 1)
            self._set_replay_notice(path.name)
        log.info("replaying %s (%d ticks, %.1f s)", path.name, len(replay.data), replay.duration)
        return replay

    def close_replay(self) -> bool:
        """Back to the live rover; the scene's traces restart. False when no replay was shown."""
        with self._replay_lock:
            replay, switches = self._view
            if replay is None:
                return False
            if self.port is not None:
                self.port.use(None)
            self._view = (None, switches + 1)
            self._set_replay_notice(None)
        return True

    def _set_replay_notice(self, name: str | None) -> None:
        """Say at the top of the viser panel that it shows a replay (None: remove the line).
        The viser client may be opened on its own, without the teleop page's replay bar."""
        if self._replay_notice is not None:
            try:
                self._replay_notice.remove()
            except Exception:  # viser already stopped: nothing left to remove
                log.debug("replay notice already gone", exc_info=True)
            self._replay_notice = None
        if name is not None and self.viser is not None:
            self._replay_notice = self.viser.gui.add_markdown(
                f"**REPLAY of {name}**: read-only, this view shows the recording, not the live rover. "
                "Back to live from the teleop page (or DELETE /api/replay).",
                order=REPLAY_NOTICE_ORDER,
            )

    def _scene_state(self) -> RoverState:
        replay, switches = self._view
        state = replay.current_state() if replay is not None else self.control.snapshot()
        if switches:
            state = dataclasses.replace(state, trace_epoch=state.trace_epoch + switches * VIEW_EPOCH_STRIDE)
        return state

    def _scene_loop(self) -> None:
        period = 1.0 / self.settings.control.scene_rate_hz
        failures = 0
        while not self._scene_stop.wait(period):
            try:
                state = self._scene_state()
                with self._scene_lock:
                    scene, motion = self.scene, self.motion
                    scene.update(state)
                    motion.update(state, scene.ground_height, scene.target_icr, scene.icr_speed)
                self.gui.update(state)
                self.whatif.update(state)
                failures = 0
            except Exception:
                failures += 1
                if failures == 1 or failures % 100 == 0:  # a broken scene must not flood the log
                    log.exception("viser scene update failed (%d in a row)", failures)


def _quietly(action: Callable[[], object], what: str) -> None:
    try:
        action()
    except Exception:
        log.exception("%s failed during shutdown", what)
