"""The port the UI drives the control loop through (control.ControlLoop implements it; the
replay's read-only port and the runtime's switch between the two stand in for it).

Conventions: REP-103, wheel order FL, FR, RL, RR, SI units, radians.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from backend.state import RoverState


class ControlPort(Protocol):
    """What the GUI and the API may ask of the control loop (thread-safe, never blocking).

    source names the client ("ws:3", "viser:1"); changes are checked against the control lease.
    """

    def set_mode(self, mode: str, source: str | None = None) -> None: ...

    def set_policy(self, policy: str, source: str | None = None) -> None: ...

    def set_speed_limits(self, max_linear: float, max_angular: float, source: str | None = None) -> None: ...

    def drive(self, twist: np.ndarray, source: str, duration: float | None = None) -> None: ...

    def drive_icr(self, icr_x: float, icr_y: float, speed: float, source: str) -> None: ...

    def estop(self, source: str) -> None: ...

    def release_estop(self, source: str, generation: int) -> None:
        """generation: the estop_generation the operator was shown (required, see ControlLoop)."""

    def reset(self, pose: tuple[float, float, float] | None = None, source: str | None = None) -> None: ...

    def clear_traces(self) -> None: ...

    def snapshot(self) -> RoverState: ...
