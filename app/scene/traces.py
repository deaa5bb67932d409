"""The scene's traces: bounded polylines of the rover's path, in chunks viser can replace.

RoverTraces draws three under /traces: the odometry, the ground truth and the shadow
simulation's base_link track (on the ground below it), cleared on every `trace_epoch` change.
Points are world-frame positions [m]. viser's line segments have no append, so a trace is a row
of fixed-size chunks under one named frame: only the newest chunk is re-sent as it grows, full
chunks are frozen, and the oldest are removed once the trace holds TRACE_MAX_POINTS.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping

import numpy as np
import viser

from backend.state import RoverState
from description.style import (
    LIFT_TRACES,
    ODOMETRY_TRACE_COLOUR,
    SHADOW_COLOUR,
    TRACE_THICKNESS,
    TRUTH_TRACE_COLOUR,
)

#: Trace sampling: a new point once the rover moved this far [m]; chunk size and bound [points].
TRACE_MIN_SPACING = 0.01
TRACE_CHUNK_POINTS = 100
TRACE_MAX_POINTS = 20_000


class Trace:
    """A bounded polyline under one named frame, kept as fixed-size line-segment chunks.

    Line segments have no append, so the newest chunk is re-sent whole as it grows (it is
    preallocated: unused points sit on its last point, so its shape never changes); full
    chunks are frozen and the oldest are removed beyond `max_points`.
    """

    def __init__(self, scene: viser.SceneApi, name: str, colour: tuple[int, int, int]) -> None:
        self._scene = scene
        self._name = name
        self._colour = colour
        self.root = scene.add_frame(name, show_axes=False)
        self._frozen: collections.deque = collections.deque()
        self._live: viser.LineSegmentsHandle | None = None
        self._points = np.zeros((TRACE_CHUNK_POINTS, 3), dtype=np.float32)
        self._count = 0
        self._last = (math.nan, math.nan)
        self._serial = 0
        self._max_chunks = max(1, TRACE_MAX_POINTS // TRACE_CHUNK_POINTS)
        self.total_points = 0

    @property
    def chunk_count(self) -> int:
        return len(self._frozen) + (self._live is not None)

    def _segments(self) -> np.ndarray:
        # A fresh array each time: viser keeps a reference until it is sent, so the buffer it
        # is built from must not be handed over and then overwritten.
        return np.stack([self._points[:-1], self._points[1:]], axis=1)

    def append(self, x: float, y: float, z: float) -> bool:
        """Add the world point (x, y, z) [m] if it is TRACE_MIN_SPACING from the last one."""
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return False
        if self._count and math.hypot(x - self._last[0], y - self._last[1]) < TRACE_MIN_SPACING:
            return False
        if self._count == TRACE_CHUNK_POINTS:
            # Freeze the full chunk; the next one starts at its last point so the line stays joined.
            self._frozen.append(self._live)
            self._live = None
            self._points[:] = tuple(self._points[-1])
            self._count = 1
            while len(self._frozen) >= self._max_chunks:
                self._frozen.popleft().remove()
        # The new point also fills the unused tail, which keeps the tail on the last point.
        self._points[self._count :] = (x, y, z)
        self._count += 1
        self._last = (x, y)
        self.total_points += 1
        if self._live is None:
            self._serial += 1
            self._live = self._scene.add_line_segments(
                f"{self._name}/chunk_{self._serial}",
                self._segments(),
                self._colour,
                thickness=TRACE_THICKNESS,
            )
        else:
            self._live.points = self._segments()
        return True

    def clear(self) -> None:
        while self._frozen:
            self._frozen.popleft().remove()
        if self._live is not None:
            self._live.remove()
            self._live = None
        self._count = 0
        self.total_points = 0


#: The traces RoverTraces draws, by kind, and their colours.
TRACE_COLOURS = {"odometry": ODOMETRY_TRACE_COLOUR, "truth": TRUTH_TRACE_COLOUR, "shadow": SHADOW_COLOUR}


class RoverTraces:
    """The rover's traces under /traces/<kind>. base_height [m]: base_link above the ground, so
    the truth and shadow tracks (base_link poses) are drawn on the ground below them."""

    def __init__(self, scene: viser.SceneApi, base_height: float) -> None:
        self._scene = scene
        self._ground_lift = LIFT_TRACES - base_height
        self._traces = {kind: Trace(scene, f"/traces/{kind}", colour) for kind, colour in TRACE_COLOURS.items()}
        self._epoch: int | None = None

    @property
    def by_kind(self) -> Mapping[str, Trace]:
        """The traces by kind ("odometry", "truth", "shadow")."""
        return self._traces

    def set_visible(self, kind: str, visible: bool) -> None:
        """Show or hide one trace; kind is "odometry", "truth" or "shadow"."""
        if kind not in self._traces:
            raise ValueError(f"trace kind must be one of {sorted(self._traces)}, got {kind!r}")
        self._traces[kind].root.visible = bool(visible)

    def update(self, state: RoverState, shadow: tuple[float, ...] | None) -> None:
        """Extend the traces with `state`'s poses and the shadow's base_link pose (x, y, z [m],
        roll, pitch, yaw [rad]) or None; a new trace_epoch clears them first."""
        if state.trace_epoch != self._epoch:
            for trace in self._traces.values():
                trace.clear()
            self._epoch = state.trace_epoch
        x, y, _yaw = state.odometry_pose
        self._traces["odometry"].append(float(x), float(y), LIFT_TRACES)
        if state.truth_pose is not None:
            tx, ty, tz = state.truth_pose[:3]
            self._traces["truth"].append(float(tx), float(ty), float(tz) + self._ground_lift)
        if shadow is not None:
            self._traces["shadow"].append(shadow[0], shadow[1], shadow[2] + self._ground_lift)

    def remove(self) -> None:
        self._scene.remove_by_name("/traces")
