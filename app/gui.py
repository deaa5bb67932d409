"""The viser side panel: drive mode, projection policy, speed limits, e-stop, readouts, a live
plot of odometry error against distance travelled, and (with a shadow simulation) the gap
between the rover and the simulation fed the same commands.

Units: metres, radians, seconds in code; readouts show degrees where a person reads angles.
The panel is shared by every tab (server.gui): mode, limits and e-stop are global to the rover,
but each request carries the tab's own lease source ("viser:<client id>"), so a tab cannot
change the rover under another client's lease; a refusal is shown in that tab only.
Readouts are re-rendered at READOUT_HZ and sent only when their text changed.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from app.port import ControlPort
from backend.state import Phase, RoverState
from kinematics import DRIVE_MODES, POLICIES, RoverGeometry

log = logging.getLogger(__name__)

#: How often the readouts and the plot are re-rendered at most [Hz].
READOUT_HZ = 4.0
PLOT_HZ = 2.0
#: Plot sampling: a new point once the distance travelled grew by this much [m].
PLOT_MIN_STEP = 0.01
#: Plot bound [points]; when full, every other point is dropped (the whole run stays visible).
PLOT_MAX_POINTS = 2000
#: Speed-limit slider ranges and steps [m/s], [rad/s].
#: The control loop wants limits above zero, so the sliders start at one step.
LINEAR_LIMIT_RANGE = (0.01, 1.0, 0.01)
YAW_LIMIT_RANGE = (0.05, 3.0, 0.05)
#: A wheel within this of a steering limit is flagged in the readout [rad].
STEER_LIMIT_WARN = math.radians(3.0)

WHEEL_LABELS = ("FL", "FR", "RL", "RR")
PHASE_TEXT = {
    Phase.IDLE: "idle (stopped)",
    Phase.DRIVE: "driving",
    Phase.STOPPING: "stopping before a re-steer",
    Phase.RESTEER: "re-steering (wheels stopped)",
    Phase.CONFIRM: "confirming steering",
    Phase.ESTOP: "EMERGENCY STOP",
    Phase.FAULT: "FAULT (stopped)",
}


def call_port(event: Any, action: str, fn: Callable, *args, **kwargs) -> bool:
    """Run one ControlPort request for a GUI event; tell that tab why if it is refused.

    The control loop refuses with ValueError (bad input) or RuntimeError (e.g. another client
    holds the lease); those become a notification in the tab, not a crash of viser's pool.
    """
    try:
        fn(*args, **kwargs)
        return True
    except (ValueError, RuntimeError) as error:
        log.info("viser %s refused: %s", action, error)
        client = getattr(event, "client", None)
        if client is not None:
            client.add_notification(f"Cannot {action}", str(error), auto_close_seconds=5.0, color="red")
        return False


def source_of(event: Any) -> str:
    """The lease source name for a viser tab: "viser:<client id>"."""
    client_id = getattr(event, "client_id", None)
    return f"viser:{client_id if client_id is not None else 'server'}"


def _shadow_report(state: RoverState) -> dict | None:
    """The shadow simulation's report in a shadowed backend's status details, or None."""
    details = state.backend.get("details") if isinstance(state.backend, dict) else None
    report = details.get("shadow") if isinstance(details, dict) else None
    return report if isinstance(report, dict) else None


def has_shadow(state: RoverState) -> bool:
    """True when the backend runs a shadow simulation (its report is in the state)."""
    return _shadow_report(state) is not None


def shadow_pose(state: RoverState) -> tuple[float, float, float, float, float, float] | None:
    """The shadow simulation's base_link pose (x, y, z [m], roll, pitch, yaw [rad]), or None.

    A shadowed backend reports it as state.backend["details"]["shadow"]["pose"]: six numbers,
    or None (no telemetry yet); non-finite values arrive as None and count as no pose.
    """
    report = _shadow_report(state)
    pose = None if report is None else report.get("pose")
    if not isinstance(pose, (list, tuple)) or len(pose) != 6:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pose):
        return None
    return tuple(float(v) for v in pose)


def rover_reference(state: RoverState) -> tuple[str, float, float, float]:
    """Where the real rover is for comparisons: ("truth" | "odometry", x [m], y [m], yaw [rad]).

    The ground truth when there is one (motion capture), else the app's odometry from the
    rover's wheels: the same pose the scene draws the rover at.
    """
    if state.truth_pose is not None:
        x, y, _z, _roll, _pitch, yaw = state.truth_pose
        return "truth", float(x), float(y), float(yaw)
    x, y, yaw = state.odometry_pose
    return "odometry", float(x), float(y), float(yaw)


def shadow_divergence(state: RoverState) -> tuple[float, float] | None:
    """(position gap [m] in the plane, heading gap [rad] rover − shadow, wrapped to [-π, π)),
    or None without a shadow pose."""
    shadow = shadow_pose(state)
    if shadow is None:
        return None
    _name, x, y, yaw = rover_reference(state)
    return math.hypot(x - shadow[0], y - shadow[1]), _wrap(yaw - shadow[5])


def format_shadow(state: RoverState, max_gap: float, max_heading_gap: float) -> str:
    """Markdown: rover and shadow-simulation poses, their gap now and its maximum.

    max_gap [m] and max_heading_gap [rad] (absolute): the largest gaps since the traces were
    last cleared or the rover reset (a reset puts the simulation back with the rover).
    """
    report = _shadow_report(state) or {}
    health = ""
    if not report.get("healthy", True):
        health = f"  \n**Shadow simulation UNHEALTHY:** {report.get('message') or 'no reason given'}"
    shadow = shadow_pose(state)
    if shadow is None:
        return "Shadow simulation: no pose yet" + health
    reference, x, y, yaw = rover_reference(state)
    gap, heading = shadow_divergence(state)
    rows = [
        "| | x [m] | y [m] | yaw [°] |",
        "|---|---:|---:|---:|",
        f"| rover ({reference}) | {x:+.3f} | {y:+.3f} | {_deg(yaw)} |",
        f"| shadow sim | {shadow[0]:+.3f} | {shadow[1]:+.3f} | {_deg(shadow[5])} |",
    ]
    lines = [
        "\n".join(rows),
        "",
        f"**Position gap:** {gap:.3f} m (max {max_gap:.3f} m)  \n"
        f"**Heading gap:** {_deg(heading)}° (max {math.degrees(max_heading_gap):.1f}°)  \n"
        "Max since the last reset or clear." + health,
    ]
    return "\n".join(lines)


def _deg(angle: float) -> str:
    return f"{math.degrees(angle):+.1f}"


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def format_status(state: RoverState) -> str:
    """Markdown for phase, e-stop, control, link and the command's admissibility."""
    backend = state.backend or {}
    link = backend.get("link", "unknown")
    link = getattr(link, "value", link)
    health = "healthy" if backend.get("healthy", True) else "UNHEALTHY"
    armed = ""
    if backend.get("requires_arming"):
        armed = ", armed" if backend.get("armed") else ", NOT ARMED"
    message = backend.get("message") or ""
    age = backend.get("telemetry_age")
    age_text = f", telemetry {age * 1000:.0f} ms old" if isinstance(age, (int, float)) else ""
    holder = f"`{state.lease_holder}`" if state.lease_holder else "nobody (free)"
    phase = state.phase if isinstance(state.phase, Phase) else Phase(state.phase)
    projected = "yes: as commanded" if state.admissible else "**no: projected to the nearest admissible motion**"
    vx, vy, wz = state.command
    ax, ay, aw = state.twist
    lines = [
        f"**Phase:** {PHASE_TEXT.get(phase, phase.value)}",
        f"**E-stop:** {'**LATCHED**' if state.estop else 'released'}",
        f"**Control:** {holder}",
        f"**Link:** {backend.get('name', 'backend')} {link} ({health}{armed}{age_text})"
        + (f" — {message}" if message else ""),
        f"**Mode:** {DRIVE_MODES[state.mode].label if state.mode in DRIVE_MODES else state.mode}, "
        f"policy {state.policy}",
        f"**Command:** vx {vx:+.2f} m/s, vy {vy:+.2f} m/s, wz {wz:+.2f} rad/s",
        f"**Achieved:** vx {ax:+.2f} m/s, vy {ay:+.2f} m/s, wz {aw:+.2f} rad/s",
        f"**Admissible:** {projected}",
    ]
    if state.message:
        lines.insert(0, f"**⚠ {state.message}**")
    return "  \n".join(lines)


def format_pose(state: RoverState) -> str:
    """Markdown table: truth and odometry pose and their difference."""
    ox, oy, oyaw = state.odometry_pose
    rows = ["| | x [m] | y [m] | yaw [°] |", "|---|---:|---:|---:|"]
    if state.truth_pose is not None:
        tx, ty, _tz, _roll, _pitch, tyaw = state.truth_pose
        rows.append(f"| truth | {tx:+.3f} | {ty:+.3f} | {_deg(tyaw)} |")
    rows.append(f"| odometry | {ox:+.3f} | {oy:+.3f} | {_deg(oyaw)} |")
    if state.rover_odometry_pose is not None:
        rx, ry, ryaw = state.rover_odometry_pose
        rows.append(f"| rover's odometry | {rx:+.3f} | {ry:+.3f} | {_deg(ryaw)} |")
    if state.truth_pose is not None:
        rows.append(f"| odometry − truth | {ox - tx:+.3f} | {oy - ty:+.3f} | {_deg(_wrap(oyaw - tyaw))} |")
    lines = ["\n".join(rows), ""]
    error = "n/a (no ground truth)" if state.odometry_error is None else f"{state.odometry_error:.3f} m"
    percent = ""
    if state.odometry_error is not None and state.distance_travelled > 0.05:
        percent = f" ({100.0 * state.odometry_error / state.distance_travelled:.1f} % of path)"
    lines.append(f"Distance travelled {state.distance_travelled:.2f} m, odometry error {error}{percent}")
    return "\n".join(lines)


def format_wheels(state: RoverState) -> str:
    """Markdown table: each wheel's steering (goal in brackets) against its own limits, its speed."""
    rows = [
        "| wheel | steer (goal) [°] | range [°] | speed (goal) [rad/s] |",
        "|---|---:|:---:|---:|",
    ]
    for label, wheel in zip(WHEEL_LABELS, state.wheels):
        near = min(wheel.steer - wheel.steer_min, wheel.steer_max - wheel.steer)
        flag = " ⚠ at limit" if near < STEER_LIMIT_WARN else ""
        low, high = math.degrees(wheel.steer_min), math.degrees(wheel.steer_max)
        rows.append(
            f"| {label} | {_deg(wheel.steer)} ({_deg(wheel.steer_goal)}){flag} | {low:+.0f} … {high:+.0f} | "
            f"{wheel.speed:+.2f} ({wheel.speed_goal:+.2f}) |"
        )
    return "\n".join(rows)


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
        for name, value, (lo, hi, _step) in (
            ("max_linear_speed", max_linear_speed, LINEAR_LIMIT_RANGE),
            ("max_yaw_rate", max_yaw_rate, YAW_LIMIT_RANGE),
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
            self.release_button = gui.add_button(
                "Release e-stop", color="gray", hint="Unlatch the e-stop; the rover stays stopped until driven"
            )
            self.mode_dropdown = gui.add_dropdown(
                "Drive mode", tuple(self._label_to_mode), initial_value=next(iter(self._label_to_mode))
            )
            self.policy_dropdown = gui.add_dropdown(
                "Projection", POLICIES, initial_value=POLICIES[0], hint="paper: nearest ICR, keep wz; twist: nearest twist"
            )
            lo, hi, step = LINEAR_LIMIT_RANGE
            self.linear_slider = gui.add_slider(
                "Max speed [m/s]", min=lo, max=hi, step=step, initial_value=float(max_linear_speed)
            )
            lo, hi, step = YAW_LIMIT_RANGE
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

        @self.release_button.on_click
        def _(event) -> None:
            call_port(event, "release the e-stop", port.release_estop, source_of(event))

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
            if not (changes or plot_due or selection):
                return
            with self._server.atomic():
                self._follow_selection(state)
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
