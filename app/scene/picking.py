"""IcrPicker: click-to-drive's state. A click ray on the rover ground plane picks an ICR (one
for all tabs, like the rover); "drive" sends one drive_icr request about it at the ICR speed.

The ground plane and the mode are the ones last drawn (follow() at each scene update); clicks
and drive requests arrive on viser's threads, so the state is read and written under one lock.
Listeners hear of every change of the pick with (picked ICR or None, where the mode snaps it or
None). Body frame, metres; speeds m/s.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import numpy as np

from app.port import ControlPort
from description.drawing import finite_icr
from kinematics import RoverGeometry, solve

from .geometry import GroundFrame, pick_icr

log = logging.getLogger(__name__)

#: Speed about a picked ICR until the panel's slider moves [m/s].
DEFAULT_ICR_SPEED = 0.1

PickListener = Callable[[np.ndarray | None, tuple[float, float] | None], None]


def snap(icr: np.ndarray, mode: str, policy: str, geometry: RoverGeometry) -> tuple[float, float] | None:
    """Where `mode`'s projection puts an ICR [m], or None when it becomes a translation."""
    # A unit yaw rate about the ICR: v = wz * (Y, -X).
    twist = np.array([icr[1], -icr[0], 1.0])
    try:
        solution = solve(mode, twist, geometry, policy=policy)
    except ValueError as error:
        log.warning("cannot preview the ICR snap: %s", error)
        return None
    return finite_icr(solution.icr[0])


class IcrPicker:
    """The picked ICR of a rover of `geometry`, driven through `port`."""

    def __init__(self, geometry: RoverGeometry, port: ControlPort) -> None:
        self._geometry = geometry
        self._port = port
        self._lock = threading.Lock()
        self._ground: tuple[tuple[float, float, float], tuple[float, ...]] = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        self._mode: str | None = None
        self._policy = "paper"
        self._target: np.ndarray | None = None
        self._speed = DEFAULT_ICR_SPEED
        self._listeners: list[PickListener] = []

    def on_change(self, listener: PickListener) -> None:
        """Call listener(target, snapped) after every change of the pick (and of its snap)."""
        self._listeners.append(listener)

    def follow(self, ground_origin: tuple, wxyz: tuple, mode: str, policy: str) -> bool:
        """The ground plane [m, wxyz] and the mode now drawn; True when the mode changed (the
        pick's snap is told to the listeners again)."""
        with self._lock:
            self._ground = (ground_origin, wxyz)
            self._policy = policy
            changed = mode != self._mode
            self._mode = mode
        if changed and self.target is not None:
            self._tell()
        return changed

    @property
    def ground_frame(self) -> GroundFrame:
        """The rover ground plane as last drawn (world frame)."""
        with self._lock:
            origin, wxyz = self._ground
        return GroundFrame.from_pose(origin, wxyz)

    @property
    def mode(self) -> str | None:
        """The drive mode last drawn (None before the first follow())."""
        with self._lock:
            return self._mode

    @property
    def target(self) -> np.ndarray | None:
        """The picked ICR (body frame [m]) or None."""
        with self._lock:
            return None if self._target is None else self._target.copy()

    @property
    def speed(self) -> float:
        """Speed about the picked ICR [m/s], negative in reverse."""
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        self._speed = float(value)

    def pick(self, ray_origin: np.ndarray, ray_direction: np.ndarray) -> np.ndarray | None:
        """Pick the ICR a click ray (world frame) points at; the body-frame ICR [m], or None
        (and the pick unchanged) when the ray misses the ground."""
        icr = pick_icr(ray_origin, ray_direction, self.ground_frame)
        if icr is None:
            return None
        with self._lock:
            self._target = icr
        self._tell()
        return icr

    def forget(self) -> None:
        """Drop the picked ICR."""
        with self._lock:
            self._target = None
        self._tell()

    def summary(self) -> tuple[np.ndarray | None, tuple[float, float] | None]:
        """The picked ICR [m] or None, and where the current mode snaps it (None with no pick
        or no mode yet, or when the mode drives it as a straight line)."""
        with self._lock:
            target = None if self._target is None else self._target.copy()
            mode, policy = self._mode, self._policy
        return target, snap(target, mode, policy, self._geometry) if target is not None and mode else None

    def drive(self, source: str) -> bool:
        """One drive_icr request about the picked ICR at the ICR speed, for lease `source`;
        False, and no request, when no ICR is picked. The port's refusals propagate."""
        target = self.target
        if target is None:
            return False
        self._port.drive_icr(float(target[0]), float(target[1]), float(self._speed), source)
        return True

    def _tell(self) -> None:
        target, snapped = self.summary()
        for listener in self._listeners:
            listener(target, snapped)
