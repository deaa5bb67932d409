"""A backend's status in its published form and back: the one place that knows its JSON keys.

The published form is the `backend` object of RoverState, GET /api/state, the teleop stream's
state frames and the recordings' /archimede/link channel: {"name", "link", "healthy", "armed",
"requires_arming", "message", "telemetry_age" [s], "details"}. Its `details` is the typed facts
of BackendStatus under their historical keys ("terrain": the terrain's describe() dict, "soil":
the soil's name, "shadow": {"healthy", "message", "pose": [x, y, z, roll, pitch, yaw] in m and
rad, or null}), each only when the backend reports it, merged with the backend's display-only
diagnostics. published_status builds it; status_facts is the one parser that reads the typed
facts back out of it, for live snapshots and recorded ones alike.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from backend.interface import BackendHealth, BackendStatus, Pose3D, ShadowReport, TerrainInfo
from backend.jsonable import plain

#: The published form before the control loop has read any status.
NOT_STARTED: dict[str, Any] = {
    "name": "none", "link": "DISCONNECTED", "healthy": False, "armed": False,
    "requires_arming": False, "message": "not started", "telemetry_age": None, "details": {},
}


def published_status(
    health: BackendHealth | None, status: BackendStatus | None, telemetry_age: float | None
) -> dict[str, Any]:
    """The published form of one tick's `health` and the latest full `status` (its details).

    telemetry_age [s] stands in when the health has none; health None: NOT_STARTED (a copy);
    status None: empty details.
    """
    if health is None:
        return {**NOT_STARTED, "details": {}}
    age = health.telemetry_age if health.telemetry_age is not None else telemetry_age
    return {
        "name": health.name,
        "link": health.link.value,
        "healthy": health.healthy,
        "armed": health.armed,
        "requires_arming": health.requires_arming,
        "message": health.message,
        "telemetry_age": age,
        "details": {} if status is None else published_details(status),
    }


def published_details(status: BackendStatus) -> dict[str, Any]:
    """The status's `details`: terrain and soil first, then the diagnostics, then the shadow (the
    order the simulation's and the shadowed backend's reports have always had)."""
    details: dict[str, Any] = {}
    if status.terrain is not None:
        details["terrain"] = status.terrain.as_description()
    if status.soil is not None:
        details["soil"] = status.soil
    details.update(status.diagnostics)
    if status.shadow is not None:
        shadow = status.shadow
        pose = None if shadow.pose is None else plain(shadow.pose.as_array())
        # The shadow's soil stays out: the published report has never had it.
        details["shadow"] = {"healthy": shadow.healthy, "message": shadow.message, "pose": pose}
    return details


@dataclasses.dataclass(frozen=True)
class StatusFacts:
    """The typed facts of a published status (see BackendStatus): terrain, soil, shadow (its
    soil is None: it is not published)."""

    terrain: TerrainInfo | None = None
    soil: str | None = None
    shadow: ShadowReport | None = None


def status_facts(backend: Mapping[str, Any] | None) -> StatusFacts:
    """The typed facts in a published status (a RoverState's `backend`, live or recorded).

    Anything missing or malformed reads as None: recordings from older versions and made-up
    backends report less. A shadow pose needs six finite numbers, else it is None.
    """
    details = backend.get("details") if isinstance(backend, Mapping) else None
    if not isinstance(details, Mapping):
        return StatusFacts()
    terrain = details.get("terrain")
    soil = details.get("soil")
    shadow = details.get("shadow")
    return StatusFacts(
        terrain=TerrainInfo.from_description(terrain) if isinstance(terrain, Mapping) and isinstance(terrain.get("kind"), str) else None,
        soil=None if soil is None else str(soil),
        shadow=_shadow(shadow) if isinstance(shadow, Mapping) else None,
    )


def _shadow(report: Mapping[str, Any]) -> ShadowReport:
    message = report.get("message")
    return ShadowReport(
        healthy=bool(report.get("healthy", True)),
        message=message if isinstance(message, str) else "",
        pose=_pose(report.get("pose")),
    )


def _pose(values: Any) -> Pose3D | None:
    """[x, y, z, roll, pitch, yaw] (m, rad) as a Pose3D; None unless six finite numbers."""
    if not isinstance(values, (list, tuple)) or len(values) != 6:
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
        return None
    return Pose3D(*(float(v) for v in values))
