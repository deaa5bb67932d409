"""The viewer's own folder in the shared panel, "Scene and click-to-drive": the ICR speed, hold
to drive about the picked ICR, forget it, centre the view, camera follow, and what the scene
shows (traces, the shadow ghost, regions, axle lines and wheel arrows).

The folder operates the scene through SceneControls, plain callables (scene_controls() makes
them from a RoverScene's public methods), and the scene tells it of picks and of the first
shadow pose through the listeners for_scene() registers: the panel holds no scene.

Each tab also gets its own "Click-to-drive:" line at the top of the folder, added when viser
registers the tab: viser drops a tab's clicks until that tab has registered (its first camera
message), and the scene's click filter is replayed before the line (the scene is built before
this panel), so once the line shows, a click in that tab reaches the scene. The line says which
ICR is picked [m, rover frame] and where the mode snaps it.

Speeds are m/s, rates Hz.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

import numpy as np
import viser

from app.scene import RoverScene

from .events import call_port, source_of

#: Click-to-drive: speed slider step [m/s]; repeat rate of drive_icr while the button is held [Hz]
#: (above the 10 Hz the control loop's watchdog expects).
ICR_SPEED_STEP = 0.01
ICR_DRIVE_HZ = 15.0
#: Start of each tab's click-to-drive readout line (tests and people look for it).
PICK_READOUT_LABEL = "Click-to-drive:"


def format_pick(target: np.ndarray | None, snapped: tuple[float, float] | None) -> str:
    """Markdown for the click-to-drive readout: the picked ICR [m, body frame] (or none yet)
    and where the current mode snaps it (None: the mode drives it as a straight line)."""
    def metres(value: float) -> str:
        return f"{round(float(value), 3) + 0.0:+.3f}"  # + 0.0: no "-0.000"

    if target is None:
        return f"**{PICK_READOUT_LABEL}** no ICR picked. Click the ground in the 3-D view to pick one."
    text = f"**{PICK_READOUT_LABEL}** picked ICR x {metres(target[0])} m, y {metres(target[1])} m (rover frame)"
    if snapped is None:
        return text + "; this mode drives it as a straight line."
    return text + f"; this mode turns about x {metres(snapped[0])} m, y {metres(snapped[1])} m."


#: What the folder's checkboxes show or hide (SceneControls.show's first argument).
LAYERS = ("odometry", "truth", "shadow", "regions", "wheels")
#: Where the folder sits among the panel's folders by default.
DEFAULT_ORDER = 100.0

PickSummary = tuple[np.ndarray | None, tuple[float, float] | None]


@dataclasses.dataclass(frozen=True)
class SceneControls:
    """What the folder does and starts from.

    max_icr_speed [m/s]: the ICR speed slider's bound (both directions); icr_speed [m/s] and
    follow: their initial values; set_icr_speed(speed [m/s]); drive(source): one drive request
    about the picked ICR for lease `source` (raises ValueError/RuntimeError when refused);
    forget_pick(); centre_camera(client); set_follow(on); show(layer, visible) for a layer in
    LAYERS; pick_summary(): (picked ICR [m] or None, where the mode snaps it or None).
    """

    max_icr_speed: float
    icr_speed: float
    follow: bool
    set_icr_speed: Callable[[float], None]
    drive: Callable[[str], object]
    forget_pick: Callable[[], None]
    centre_camera: Callable[[viser.ClientHandle], None]
    set_follow: Callable[[bool], None]
    show: Callable[[str, bool], None]
    pick_summary: Callable[[], PickSummary]


def scene_controls(scene: RoverScene) -> SceneControls:
    """SceneControls made of `scene`'s public methods."""
    layers: dict[str, Callable[[bool], None]] = {
        "odometry": lambda visible: scene.set_trace_visible("odometry", visible),
        "truth": lambda visible: scene.set_trace_visible("truth", visible),
        "shadow": scene.set_shadow_visible,
        "regions": scene.set_regions_visible,
        "wheels": scene.set_wheel_overlays_visible,
    }

    def show(layer: str, visible: bool) -> None:
        if layer not in layers:
            raise ValueError(f"layer must be one of {list(LAYERS)}, got {layer!r}")
        layers[layer](bool(visible))

    def set_icr_speed(speed: float) -> None:
        scene.icr_speed = speed

    def set_follow(on: bool) -> None:
        scene.follow = on

    geometry = scene.geometry
    return SceneControls(
        max_icr_speed=float(geometry.max_wheel_speed * geometry.wheel_radius),
        icr_speed=scene.icr_speed,
        follow=scene.follow,
        set_icr_speed=set_icr_speed,
        drive=scene.drive_to_target,
        forget_pick=scene.forget_target,
        centre_camera=scene.centre_camera,
        set_follow=set_follow,
        show=show,
        pick_summary=scene.pick_summary,
    )


class ScenePanel:
    """The scene's GUI folder (shared by all tabs) and each tab's click-to-drive line.

    server: the viser server; controls: what the folder does (build the scene first, so its
    click filter is replayed to a tab before the tab's line); order: the folder's place among
    the panel's folders. refresh() after every change of the pick, show_shadow_toggle() once a
    shadow simulation reports (for_scene registers both). close() removes the lines and the folder.
    """

    def __init__(self, server: viser.ViserServer, controls: SceneControls, order: float = DEFAULT_ORDER) -> None:
        self._server = server
        self._controls = controls
        self._handles: list = []
        # Each tab's readout, by viser client id; the lock orders their creation and updates so
        # every line ends on the latest pick.
        self._readouts: dict[int, viser.GuiMarkdownHandle] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._build(order)
        server.on_client_connect(self._add_readout)
        server.on_client_disconnect(self._drop_readout)

    @classmethod
    def for_scene(cls, server: viser.ViserServer, scene: RoverScene, order: float = DEFAULT_ORDER) -> ScenePanel:
        """The folder operating `scene` (scene_controls), told of its picks and its first shadow pose."""
        panel = cls(server, scene_controls(scene), order)
        scene.on_pick_change(lambda _target, _snapped: panel.refresh())
        scene.on_shadow_seen(panel.show_shadow_toggle)
        return panel

    def _build(self, order: float) -> None:
        gui = self._server.gui
        controls = self._controls
        folder = gui.add_folder("Scene and click-to-drive", order=order, expand_by_default=True)
        self._handles.append(folder)
        with folder:
            max_speed = controls.max_icr_speed
            speed = gui.add_slider(
                "ICR speed [m/s]",
                min=-round(max_speed, 2),
                max=round(max_speed, 2),
                step=ICR_SPEED_STEP,
                initial_value=controls.icr_speed,
                hint="Speed of the rover about the clicked ICR (negative: reverse). Click the ground to pick the ICR.",
            )
            drive = gui.add_button(
                "Hold to drive about the picked ICR",
                icon=viser.Icon.STEERING_WHEEL,
                hint="Click the ground first; the rover drives while the button is held.",
            )
            forget = gui.add_button("Forget picked ICR", color="gray")
            centre = gui.add_button("Centre view on rover", icon=viser.Icon.FOCUS_CENTERED, color="gray")
            follow = gui.add_checkbox("Camera follows the rover", initial_value=controls.follow)
            show_odometry = gui.add_checkbox("Odometry trace (orange)", initial_value=True)
            show_truth = gui.add_checkbox("Ground-truth trace (dark)", initial_value=True)
            show_shadow = gui.add_checkbox(
                "Shadow-sim trace and ghost (magenta)",
                initial_value=True,
                visible=False,  # shown once a shadow simulation reports
                hint="Where the simulation, fed the same commands, puts the rover",
            )
            show_regions = gui.add_checkbox("Admissible ICR regions", initial_value=True)
            show_wheels = gui.add_checkbox("Axle lines and wheel arrows", initial_value=True)
        self._handles += [
            speed, drive, forget, centre, follow, show_odometry, show_truth, show_shadow, show_regions, show_wheels
        ]
        self._shadow_toggle = show_shadow
        self._folder = folder
        self._readout_order = float(speed.order) - 0.5  # each tab's readout heads the folder

        @speed.on_update
        def _(_event) -> None:
            controls.set_icr_speed(float(speed.value))

        @drive.on_hold(callback_hz=ICR_DRIVE_HZ)
        def _(event) -> None:
            if controls.pick_summary()[0] is None:
                if event.client is not None:
                    event.client.add_notification(
                        "No ICR picked", "Click the ground first to pick the ICR to drive about.", auto_close_seconds=4.0
                    )
                return
            call_port(event, "drive about the picked ICR", controls.drive, source_of(event))

        forget.on_click(lambda _event: controls.forget_pick())

        @centre.on_click
        def _(event) -> None:
            if event.client is not None:
                controls.centre_camera(event.client)

        @follow.on_update
        def _(_event) -> None:
            controls.set_follow(bool(follow.value))

        toggles = zip(LAYERS, (show_odometry, show_truth, show_shadow, show_regions, show_wheels), strict=False)
        for layer, box in toggles:
            box.on_update(lambda _e, layer=layer, box=box: controls.show(layer, bool(box.value)))

    def show_shadow_toggle(self) -> None:
        """Show the shadow checkbox (once a shadow simulation has reported)."""
        with self._lock:
            if not self._closed:
                self._shadow_toggle.visible = True

    # -- click-to-drive readouts (one per tab) ---------------------------------------------------

    def _text(self) -> str:
        return format_pick(*self._controls.pick_summary())

    def _add_readout(self, client: viser.ClientHandle) -> None:
        """viser has registered `client` (its clicks reach the scene from now on): give the tab
        its readout line at the top of the folder."""
        with self._lock:
            if self._closed or client.client_id in self._readouts:
                return
            with self._folder:
                self._readouts[client.client_id] = client.gui.add_markdown(self._text(), order=self._readout_order)

    def _drop_readout(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._readouts.pop(client.client_id, None)

    def refresh(self) -> None:
        """Show the current pick (read now, under the readout lock) in every tab's line."""
        with self._lock:
            if not self._readouts:
                return
            text = self._text()
            for handle in self._readouts.values():
                if handle.content != text:
                    handle.content = text

    def close(self) -> None:
        """Remove every tab's line and the folder. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            readouts = dict(self._readouts)
            self._readouts.clear()
        connected = self._server.get_clients()
        for client_id, handle in readouts.items():
            if client_id not in connected:
                continue  # the tab left: its GUI went with it
            try:
                handle.remove()
            except Exception:  # the tab is leaving, or the folder's removal took it
                pass
        for handle in reversed(self._handles):
            try:
                handle.remove()
            except Exception:  # a parent folder's removal already took its children
                pass
        self._handles.clear()
