"""The panel's readouts as markdown: status, poses, wheels, and the gap to the shadow
simulation. Code is in metres, radians and seconds; the text shows degrees where a person reads
angles."""

from __future__ import annotations

import math

from backend.interface import WHEEL_NAMES
from backend.state import Phase, RoverState
from kinematics import DRIVE_MODES

from .shadow import rover_reference, shadow_divergence, shadow_pose, shadow_report, wrap_angle

#: A wheel within this of a steering limit is flagged in the readout [rad].
STEER_LIMIT_WARN = math.radians(3.0)

WHEEL_LABELS = tuple(name.upper() for name in WHEEL_NAMES)
PHASE_TEXT = {
    Phase.IDLE: "idle (stopped)",
    Phase.DRIVE: "driving",
    Phase.STOPPING: "stopping before a re-steer",
    Phase.RESTEER: "re-steering (wheels stopped)",
    Phase.CONFIRM: "confirming steering",
    Phase.ESTOP: "EMERGENCY STOP",
    Phase.FAULT: "FAULT (stopped)",
}


def _deg(angle: float) -> str:
    return f"{math.degrees(angle):+.1f}"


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
        rows.append(f"| odometry − truth | {ox - tx:+.3f} | {oy - ty:+.3f} | {_deg(wrap_angle(oyaw - tyaw))} |")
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
    for label, wheel in zip(WHEEL_LABELS, state.wheels, strict=False):
        near = min(wheel.steer - wheel.steer_min, wheel.steer_max - wheel.steer)
        flag = " ⚠ at limit" if near < STEER_LIMIT_WARN else ""
        low, high = math.degrees(wheel.steer_min), math.degrees(wheel.steer_max)
        rows.append(
            f"| {label} | {_deg(wheel.steer)} ({_deg(wheel.steer_goal)}){flag} | {low:+.0f} … {high:+.0f} | "
            f"{wheel.speed:+.2f} ({wheel.speed_goal:+.2f}) |"
        )
    return "\n".join(rows)


def format_shadow(state: RoverState, max_gap: float, max_heading_gap: float) -> str:
    """Markdown: rover and shadow-simulation poses, their gap now and its maximum.

    max_gap [m] and max_heading_gap [rad] (absolute): the largest gaps since the traces were
    last cleared or the rover reset (a reset puts the simulation back with the rover).
    """
    report = shadow_report(state)
    health = ""
    if report is not None and not report.healthy:
        health = f"  \n**Shadow simulation UNHEALTHY:** {report.message or 'no reason given'}"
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
