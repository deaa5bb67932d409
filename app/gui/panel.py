"""RoverGui: the viser side panel's drive controls and readouts. Drive mode, projection
policy, speed limits, e-stop, reset and clear; the status, pose and wheel readouts, a live plot
of odometry error against distance travelled, and (with a shadow simulation) the gap between
the rover and the simulation fed the same commands.

The panel is shared by every tab (server.gui): mode, limits and e-stop are global to the rover,
but each request carries the tab's own lease source ("viser:<client id>"), so a tab cannot
change the rover under another client's lease; a refusal is shown in that tab only.
Readouts are re-rendered at READOUT_HZ and sent only when their text changed.

The Release button names the e-stop it releases ("Release e-stop #3"): each button is bound to
the generation it shows, and a new press replaces it with a button for the new generation, so a
click on a button still on screen from before releases only what that button said (a later
press stays latched) and never one its operator has not seen.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import viser

from app.port import ControlPort
from backend.state import RoverState
from control.config import API_MAX_LINEAR_SPEED, API_MAX_YAW_RATE
from kinematics import DRIVE_MODES, POLICIES, RoverGeometry

from .events import call_port, source_of
from .readouts import format_pose, format_shadow, format_status, format_wheels
from .shadow import has_shadow, shadow_divergence

#: How often the readouts and the plot are re-rendered at most [Hz].
READOUT_HZ = 4.0
PLOT_HZ = 2.0
#: Plot sampling: a new point once the distance travelled grew by this much [m].
PLOT_MIN_STEP = 0.01
#: Plot bound [points]; when full, every other point is dropped (the whole run stays visible).
PLOT_MAX_POINTS = 2000
#: Speed-limit slider steps [m/s], [rad/s]. The control loop wants limits above zero, so the
#: sliders start at one step; they end at the API's maxima (control.config, limit_ranges()).
LINEAR_LIMIT_STEP = 0.01
YAW_LIMIT_STEP = 0.05


def limit_ranges() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The (min, max, step) of the linear [m/s] and yaw-rate [rad/s] limit sliders."""
    return (
        (LINEAR_LIMIT_STEP, API_MAX_LINEAR_SPEED, LINEAR_LIMIT_STEP),
        (YAW_LIMIT_STEP, API_MAX_YAW_RATE, YAW_LIMIT_STEP),
    )


def release_label(generation: int) -> str:
    """The Release button's text: the e-stop generation it releases."""
    return f"Release e-stop #{generation}"


class RoverGui:
    """The rover's control panel in viser's side bar.

    server: the viser server; port: the control loop; geometry: the rover (slider ranges).
    max_linear_speed [m/s] and max_yaw_rate [rad/s]: the control loop's starting speed limits,
    shown on the sliders (the panel does not change them until a person moves a slider).
    update(state) may be called as often as the scene is (~30 Hz); it re-renders at READOUT_HZ.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        port: ControlPort,
        geometry: RoverGeometry,
        *,
        max_linear_speed: float = 0.4,
        max_yaw_rate: float = 1.0,
        order: float = 0.0,
    ) -> None:
        linear_range, yaw_range = limit_ranges()
        for name, value, (lo, hi, _step) in (
            ("max_linear_speed", max_linear_speed, linear_range),
            ("max_yaw_rate", max_yaw_rate, yaw_range),
        ):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name} must be within [{lo}, {hi}], got {value}")
        self._server = server
        self._port = port
        self._geometry = geometry
        self._lock = threading.Lock()
        self._closed = False
        self._last_mode: str | None = None
        self._last_policy: str | None = None
        self._last_readout = -math.inf
        self._last_plot = -math.inf
        self._trace_epoch: int | None = None
        self._plot_x = np.zeros(PLOT_MAX_POINTS)
        self._plot_y = np.zeros(PLOT_MAX_POINTS)
        self._plot_count = 0
        self._plot_dirty = False
        self._limits = (float(max_linear_speed), float(max_yaw_rate))
        self._max_gap = 0.0
        self._max_heading_gap = 0.0
        self._label_to_mode = {mode.label: name for name, mode in DRIVE_MODES.items()}
        self._mode_to_label = {name: mode.label for name, mode in DRIVE_MODES.items()}

        gui = server.gui
        gui.configure_theme(
            control_layout="floating", control_width="medium", show_logo=False, show_share_button=False
        )
        self._handles: list = []
        with gui.add_folder("Drive", order=order) as folder:
            self._handles.append(folder)
            self.estop_button = gui.add_button(
                "EMERGENCY STOP", color="red", icon=viser.Icon.HAND_STOP, hint="Stop the wheels now and latch"
            )
            self._drive_folder = folder
            self._release_generation = 0  # the loop starts at generation 0; update() follows it
            self.release_button = self._release_button(0, order=None)
            self.mode_dropdown = gui.add_dropdown(
                "Drive mode", tuple(self._label_to_mode), initial_value=next(iter(self._label_to_mode))
            )
            self.policy_dropdown = gui.add_dropdown(
                "Projection", POLICIES, initial_value=POLICIES[0], hint="paper: nearest ICR, keep wz; twist: nearest twist"
            )
            lo, hi, step = linear_range
            self.linear_slider = gui.add_slider(
                "Max speed [m/s]", min=lo, max=hi, step=step, initial_value=float(max_linear_speed)
            )
            lo, hi, step = yaw_range
            self.yaw_slider = gui.add_slider(
                "Max yaw rate [rad/s]", min=lo, max=hi, step=step, initial_value=float(max_yaw_rate)
            )
            self.reset_button = gui.add_button("Reset rover", icon=viser.Icon.REFRESH, color="gray")
            self.clear_button = gui.add_button("Clear traces", icon=viser.Icon.ERASER, color="gray")
        with gui.add_folder("Status", order=order + 1) as folder:
            self._handles.append(folder)
            self.status_md = gui.add_markdown("Waiting for the control loop…")
        with gui.add_folder("Pose", order=order + 2) as folder:
            self._handles.append(folder)
            self.pose_md = gui.add_markdown("")
        # Hidden until a shadow simulation reports (serve --backend rover --shadow-sim).
        with gui.add_folder("Shadow simulation", order=order + 2.5, visible=False) as folder:
            self._handles.append(folder)
            self.shadow_folder = folder
            self.shadow_md = gui.add_markdown("")
        with gui.add_folder("Wheels", order=order + 3) as folder:
            self._handles.append(folder)
            self.wheels_md = gui.add_markdown("")
        with gui.add_folder("Odometry error", order=order + 4) as folder:
            self._handles.append(folder)
            self.plot = gui.add_uplot(
                data=(np.zeros(0), np.zeros(0)),
                series=(
                    {"label": "distance [m]"},
                    {"label": "odometry error [m]", "stroke": "#ff7800", "width": 2},
                ),
                scales={"x": {"time": False}},
                title="Odometry error vs distance travelled",
                aspect=1.6,
            )
        self._wire_callbacks()

    # -- callbacks -------------------------------------------------------------------------------

    def _wire_callbacks(self) -> None:
        port = self._port

        @self.estop_button.on_click
        def _(event) -> None:
            call_port(event, "e-stop", port.estop, source_of(event))

        @self.mode_dropdown.on_update
        def _(event) -> None:
            if event.client is None:  # set by update() to follow the loop; nothing to send
                return
            mode = self._label_to_mode[self.mode_dropdown.value]
            if not call_port(event, f"switch to {mode}", port.set_mode, mode, source=source_of(event)):
                self._resync_selection()

        @self.policy_dropdown.on_update
        def _(event) -> None:
            if event.client is None:
                return
            policy = self.policy_dropdown.value
            if not call_port(event, "set the projection policy", port.set_policy, policy, source=source_of(event)):
                self._resync_selection()

        def _limits(event) -> None:
            if event.client is None:
                return
            limits = (float(self.linear_slider.value), float(self.yaw_slider.value))
            if call_port(event, "set the speed limits", port.set_speed_limits, *limits, source=source_of(event)):
                with self._lock:
                    self._limits = limits
                return
            # Refused: put the sliders back to the limits in force (these sets come back
            # with no client, so they are not sent to the loop again).
            with self._lock:
                linear, yaw = self._limits
            self.linear_slider.value = linear
            self.yaw_slider.value = yaw

        self.linear_slider.on_update(_limits)
        self.yaw_slider.on_update(_limits)

        @self.reset_button.on_click
        def _(event) -> None:
            call_port(event, "reset the rover", port.reset, source=source_of(event))

        @self.clear_button.on_click
        def _(event) -> None:
            call_port(event, "clear the traces", port.clear_traces)

    def _release_button(self, generation: int, order: float | None) -> viser.GuiButtonHandle:
        """A Release button bound to `generation`: its click releases that press and no later one."""
        button = self._server.gui.add_button(
            release_label(generation),
            color="gray",
            hint="Unlatch the e-stop shown here; a later press stays latched. The rover stays stopped until driven",
            order=order,
        )

        @button.on_click
        def _(event) -> None:
            call_port(event, "release the e-stop", self._port.release_estop, source_of(event), generation)

        return button

    def _follow_release(self, state: RoverState) -> None:
        # A new button, not a new label: a click is sent with the button's id only, so a click
        # on the old label still on screen must reach the old generation.
        generation = state.estop_generation
        if generation == self._release_generation:
            return
        old = self.release_button
        with self._drive_folder:
            self.release_button = self._release_button(generation, order=old.order)
        old.remove()
        self._release_generation = generation

    def _resync_selection(self) -> None:
        """After a refused change, let the next update() put the dropdowns back to the loop's
        mode and policy (the person's choice did not take effect)."""
        with self._lock:
            self._last_mode = None
            self._last_policy = None

    # -- updates ---------------------------------------------------------------------------------

    def update(self, state: RoverState, now: float | None = None) -> None:
        """Follow the control loop: dropdowns on a change, readouts and plot at a few Hz.

        now: time.monotonic() [s] (tests pass their own clock).
        """
        if self._closed:
            return
        now = time.monotonic() if now is None else now
        with self._lock:
            if state.trace_epoch != self._trace_epoch:
                self._trace_epoch = state.trace_epoch
                self._plot_count = 0
                self._plot_dirty = True
                self._max_gap = self._max_heading_gap = 0.0
            self._accumulate_plot(state)
            shadowed = has_shadow(state)
            if shadowed:
                self._accumulate_divergence(state)
            # Work out what is to be sent first: most calls send nothing, and an atomic block
            # wakes viser's sender even when it is empty.
            changes: list[tuple[viser.GuiMarkdownHandle, str]] = []
            if now - self._last_readout >= 1.0 / READOUT_HZ:
                self._last_readout = now
                texts = [
                    (self.status_md, format_status(state)),
                    (self.pose_md, format_pose(state)),
                    (self.wheels_md, format_wheels(state)),
                ]
                if shadowed:
                    texts.append((self.shadow_md, format_shadow(state, self._max_gap, self._max_heading_gap)))
                changes = [(handle, text) for handle, text in texts if handle.content != text]
            plot_due = self._plot_dirty and now - self._last_plot >= 1.0 / PLOT_HZ
            selection = state.mode != self._last_mode or state.policy != self._last_policy
            pressed = state.estop_generation != self._release_generation
            if not (changes or plot_due or selection or pressed):
                return
            with self._server.atomic():
                self._follow_selection(state)
                self._follow_release(state)
                for handle, text in changes:
                    handle.content = text
                if changes and shadowed:
                    self.shadow_folder.visible = True
                if plot_due:
                    self._last_plot = now
                    self._plot_dirty = False
                    n = self._plot_count
                    self.plot.data = (self._plot_x[:n].copy(), self._plot_y[:n].copy())

    def _follow_selection(self, state: RoverState) -> None:
        # Only on a change of the loop's state: following a stale snapshot would undo a choice
        # a person just made in the dropdown.
        if state.mode != self._last_mode:
            self._last_mode = state.mode
            label = self._mode_to_label.get(state.mode)
            if label is not None:
                self.mode_dropdown.value = label
        if state.policy != self._last_policy:
            self._last_policy = state.policy
            if state.policy in POLICIES:
                self.policy_dropdown.value = state.policy

    def _accumulate_divergence(self, state: RoverState) -> None:
        # Every update, not only at the readout rate, so a short peak is not missed.
        divergence = shadow_divergence(state)
        if divergence is not None:
            self._max_gap = max(self._max_gap, divergence[0])
            self._max_heading_gap = max(self._max_heading_gap, abs(divergence[1]))

    @property
    def max_divergence(self) -> tuple[float, float]:
        """The largest (position gap [m], |heading gap| [rad]) to the shadow simulation since
        the traces were last cleared or the rover reset."""
        with self._lock:
            return self._max_gap, self._max_heading_gap

    def _accumulate_plot(self, state: RoverState) -> None:
        if state.odometry_error is None or not math.isfinite(state.odometry_error):
            return
        n = self._plot_count
        if n and state.distance_travelled - self._plot_x[n - 1] < PLOT_MIN_STEP:
            return
        if n == PLOT_MAX_POINTS:
            half = self._plot_x[::2].shape[0]
            self._plot_x[:half] = self._plot_x[::2].copy()
            self._plot_y[:half] = self._plot_y[::2].copy()
            n = half
        self._plot_x[n] = state.distance_travelled
        self._plot_y[n] = state.odometry_error
        self._plot_count = n + 1
        self._plot_dirty = True

    @property
    def plot_points(self) -> tuple[np.ndarray, np.ndarray]:
        """The plot's current samples: (distance [m], odometry error [m])."""
        with self._lock:
            n = self._plot_count
            return self._plot_x[:n].copy(), self._plot_y[:n].copy()

    def close(self) -> None:
        """Remove the panel. Idempotent."""
        if self._closed:
            return
        self._closed = True
        for handle in reversed(self._handles):
            handle.remove()
        self._handles.clear()
