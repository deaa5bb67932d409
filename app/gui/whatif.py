"""The what-if panel, one per viser tab: sliders for each wheel's steering range and for the
half-wheelbase lx and half-track ly; the edited rover's S+ and current-mode set are redrawn live
beside the real ones (app.scene.whatif), and every mode's minimum turning radius is shown for
the edited and the real rover. With a simulated rover, "Apply to the simulation" restarts it
with the edited geometry; the button is not offered for the real rover (and the runtime
refuses it too).

Why in viser's panel and not the page: the overlay is scene nodes, and viser's per-tab GUI
(ClientHandle.gui) and per-tab scene (ClientHandle.scene) let a slider's callback redraw that
tab's overlay in place, in the process that draws the scene, with no API round trip and without
changing what any other viewer sees. POST /api/regions computes the same numbers for scripts.

Units: degrees on the steering sliders (a person reads them), metres for lx, ly and the radii.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import viser

from app.port import ControlPort
from app.scene.whatif import WhatIfOverlay, whatif_shapes
from app.whatif import (
    HALF_LENGTH_MAX,
    HALF_LENGTH_MIN,
    STEER_BOUND_DEG,
    geometry_settings,
    whatif_geometry,
)
from backend.interface import WHEEL_NAMES
from backend.state import RoverState
from kinematics import DRIVE_MODES, RoverGeometry, min_turn_radii

from .events import source_of

log = logging.getLogger(__name__)

#: Slider steps: steering [deg], lx and ly [m].
STEER_STEP_DEG = 0.01
LENGTH_STEP = 0.0005
#: apply(geometry, source): restart the simulated rover with `geometry` for lease source
#: `source`; raises ValueError or RuntimeError with the reason when it refuses.
ApplyGeometry = Callable[[RoverGeometry, str], None]


def radius_text(radius: float) -> str:
    """A turning radius [m] for the table: '–' for none (math.inf), else 3 decimals."""
    return "–" if not math.isfinite(radius) else f"{radius:.3f}"


def radii_table(edited: dict[str, float] | None, real: dict[str, float]) -> str:
    """Markdown: per mode, the minimum turning radius of the edited rover and of the real one [m]."""
    lines = ["| mode | what-if [m] | rover [m] |", "|---|---:|---:|"]
    for name, mode in DRIVE_MODES.items():
        mine = "?" if edited is None else radius_text(edited[name])
        lines.append(f"| {mode.label} | {mine} | {radius_text(real[name])} |")
    return "\n".join(lines)


class _Tab:
    """One tab's sliders, numbers and overlay."""

    def __init__(self, panel: WhatIfPanel, client: viser.ClientHandle, order: float) -> None:
        self._panel = panel
        self._client = client
        self._lock = threading.Lock()
        self._loading = False  # load() sets the sliders: one redraw at its end, not one per slider
        gui = client.gui
        self.overlay = WhatIfOverlay(client.scene, client.atomic)
        limits_deg, lx, ly = geometry_settings(panel.geometry)
        self.folder = gui.add_folder("What-if geometry", order=order, expand_by_default=False)
        with self.folder:
            gui.add_markdown(
                "Edit the steering ranges and the rover's size: the edited S+ (amber outline) and the "
                "current mode's set (magenta) are drawn beside the real ones. Nothing moves."
            )
            self.show = gui.add_checkbox("Show what-if regions", initial_value=False)
            self.sliders: list[tuple[viser.GuiSliderHandle, viser.GuiSliderHandle]] = []
            for name, (low, high) in zip(WHEEL_NAMES, limits_deg, strict=False):
                low_slider = gui.add_slider(
                    f"{name.upper()} low [deg]", min=-STEER_BOUND_DEG, max=0.0, step=STEER_STEP_DEG, initial_value=round(low, 2)
                )
                high_slider = gui.add_slider(
                    f"{name.upper()} high [deg]", min=0.0, max=STEER_BOUND_DEG, step=STEER_STEP_DEG, initial_value=round(high, 2)
                )
                self.sliders.append((low_slider, high_slider))
            self.lx = gui.add_slider(
                "lx, half-wheelbase [m]", min=HALF_LENGTH_MIN, max=HALF_LENGTH_MAX, step=LENGTH_STEP, initial_value=round(lx, 4)
            )
            self.ly = gui.add_slider(
                "ly, half-track [m]", min=HALF_LENGTH_MIN, max=HALF_LENGTH_MAX, step=LENGTH_STEP, initial_value=round(ly, 4)
            )
            self.status = gui.add_markdown("")
            self.radii = gui.add_markdown(radii_table(None, panel.real_radii))
            self.reset = gui.add_button("Back to the rover's geometry", color="gray")
            self.apply = None
            if panel.can_apply:
                self.apply = gui.add_button(
                    "Apply to the simulation", color="orange",
                    hint="Restart the simulated rover with this geometry (stopped; the real rover never offers this)",
                )  # fmt: skip
        for low_slider, high_slider in self.sliders:
            low_slider.on_update(self._edited)
            high_slider.on_update(self._edited)
        self.lx.on_update(self._edited)
        self.ly.on_update(self._edited)
        self.show.on_update(lambda _event: self.redraw())
        self.reset.on_click(lambda _event: self.load(self._panel.geometry))
        if self.apply is not None:
            self.apply.on_click(self._apply)
        self.redraw()

    def settings(self) -> tuple[list[list[float]], float, float]:
        limits = [[float(low.value), float(high.value)] for low, high in self.sliders]
        return limits, float(self.lx.value), float(self.ly.value)

    def geometry(self) -> RoverGeometry:
        """The edited rover; ValueError naming what is wrong with it."""
        return whatif_geometry(self._panel.geometry, *self.settings())

    def load(self, geometry: RoverGeometry) -> None:
        """Set the sliders to `geometry` (the real rover's after a reset or an apply)."""
        limits_deg, lx, ly = geometry_settings(geometry)
        self._loading = True
        try:
            with self._client.atomic():
                for (low_slider, high_slider), (low, high) in zip(self.sliders, limits_deg, strict=False):
                    low_slider.value, high_slider.value = round(low, 2), round(high, 2)
                self.lx.value, self.ly.value = round(lx, 4), round(ly, 4)
        finally:
            self._loading = False
        self.redraw()

    def _edited(self, _event) -> None:
        if self._loading:
            return
        if not self.show.value:
            self.show.value = True  # its callback redraws
        else:
            self.redraw()

    def redraw(self) -> None:
        """Recompute the edited rover's regions and numbers, and redraw the overlay."""
        with self._lock:
            try:
                geometry = self.geometry()
            except ValueError as error:
                self.status.content = f"**Not a valid rover:** {error}"
                self.radii.content = radii_table(None, self._panel.real_radii)
                self.overlay.visible = False
                return
            radii = min_turn_radii(geometry)
            self.status.content = ""
            self.radii.content = radii_table(radii, self._panel.real_radii)
            if self.show.value:
                self.overlay.draw(whatif_shapes(self._panel.mode, geometry))
            self.overlay.visible = bool(self.show.value)

    def _apply(self, event) -> None:
        try:
            geometry = self.geometry()
            self._panel.apply(geometry, source_of(event))
        except (ValueError, RuntimeError) as error:
            log.info("what-if apply refused: %s", error)
            self._client.add_notification("Cannot apply the geometry", str(error), auto_close_seconds=8.0, color="red")
            return
        self._client.add_notification(
            "Simulation restarted", "The simulated rover now has the edited geometry.", auto_close_seconds=5.0, color="green"
        )

    def renew_overlay(self) -> None:
        """A new overlay under the rebuilt scene's /regions (removing /regions took the old one)."""
        with self._lock:
            try:
                self.overlay.remove()
            except Exception:  # already gone with /regions
                pass
            self.overlay = WhatIfOverlay(self._client.scene, self._client.atomic)

    def remove(self) -> None:
        for handle in (self.folder, self.overlay):
            try:
                handle.remove()
            except Exception:  # the tab is leaving: its GUI and scene went with it
                pass


class WhatIfPanel:
    """The what-if folder in every tab. geometry: the rover's; port: for the current mode;
    apply: restarts the simulated rover with an edited geometry, None for the real rover (no
    button). update(state) redraws the overlays when the mode changes; set_geometry(g) after
    the rover was restarted with g."""

    def __init__(
        self,
        server: viser.ViserServer,
        port: ControlPort,
        geometry: RoverGeometry,
        *,
        apply: ApplyGeometry | None = None,
        order: float = 50.0,
    ) -> None:
        self._server = server
        self._order = order
        self._apply_geometry = apply
        self._lock = threading.Lock()
        self._tabs: dict[int, _Tab] = {}
        self._closed = False
        self.geometry = geometry
        self.real_radii = min_turn_radii(geometry)
        self.mode = port.snapshot().mode
        server.on_client_connect(self._add_tab)
        server.on_client_disconnect(self._drop_tab)

    @property
    def can_apply(self) -> bool:
        return self._apply_geometry is not None

    def apply(self, geometry: RoverGeometry, source: str) -> None:
        if self._apply_geometry is None:
            raise RuntimeError("the geometry can only be changed for the simulated rover, not the real one")
        self._apply_geometry(geometry, source)

    def tabs(self) -> list[_Tab]:
        with self._lock:
            return list(self._tabs.values())

    def _add_tab(self, client: viser.ClientHandle) -> None:
        with self._lock:
            if self._closed or client.client_id in self._tabs:
                return
            self._tabs[client.client_id] = _Tab(self, client, self._order)

    def _drop_tab(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._tabs.pop(client.client_id, None)

    def update(self, state: RoverState) -> None:
        """Called with every scene update; redraws the shown overlays when the mode changed."""
        if state.mode == self.mode:
            return
        self.mode = state.mode
        for tab in self.tabs():
            if tab.show.value:
                tab.redraw()

    def set_geometry(self, geometry: RoverGeometry) -> None:
        """The rover now has `geometry` (its scene was rebuilt, and /regions with it): new real
        radii, a new overlay in every tab, and the sliders start from the new rover."""
        self.geometry = geometry
        self.real_radii = min_turn_radii(geometry)
        for tab in self.tabs():
            tab.renew_overlay()
            tab.load(geometry)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            tabs = list(self._tabs.values())
            self._tabs.clear()
        connected = self._server.get_clients()
        for tab in tabs:
            if tab._client.client_id in connected:
                tab.remove()
