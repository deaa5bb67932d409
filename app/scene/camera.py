"""Tabs' cameras: where a new tab's starts, "centre view on rover" for one tab, and the follow
that shifts every tab's camera with the rover, keeping each person's own view angle. World
frame, metres.
"""

from __future__ import annotations

import math
import time

import numpy as np
import viser

from .geometry import GroundFrame

#: Where a new tab's camera starts, and where "Centre view on rover" puts it, relative to the
#: rover [m]: behind, to the right and above, looking at the rover.
CAMERA_OFFSET = (-1.7, -1.6, 1.5)
#: What the camera looks at, above the rover ground plane's origin [m].
LOOK_AT_HEIGHT = 0.1

#: Camera follow: tabs' cameras are shifted with the rover once it moved this far [m], at most
#: this often [Hz] (each shift is one message per tab).
CAMERA_FOLLOW_STEP = 0.02
CAMERA_FOLLOW_HZ = 10.0


class CameraFollow:
    """The tabs' cameras of `server`. follow: whether they follow the rover (the panel's checkbox)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._server = server
        server.initial_camera.position = CAMERA_OFFSET
        server.initial_camera.look_at = (0.0, 0.0, LOOK_AT_HEIGHT)
        self.follow = True
        self._origin: np.ndarray | None = None
        self._time = -math.inf

    def centre(self, client: viser.ClientHandle, frame: GroundFrame) -> None:
        """Put one tab's camera at CAMERA_OFFSET from the rover ground plane `frame` (turned
        with its heading), looking at it."""
        origin = frame.origin
        yaw = math.atan2(frame.rotation[1, 0], frame.rotation[0, 0])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy, dz = CAMERA_OFFSET
        with client.atomic():
            client.camera.look_at = origin + np.array([0.0, 0.0, LOOK_AT_HEIGHT])
            client.camera.position = origin + np.array([c * dx - s * dy, s * dx + c * dy, dz])

    def update(self, origin: tuple[float, float, float]) -> None:
        """The rover ground plane's origin now [m]: shift every tab's camera by the rover's
        displacement once it is CAMERA_FOLLOW_STEP, at most CAMERA_FOLLOW_HZ (while follow is on)."""
        if not self.follow:
            return
        if self._origin is None:
            self._origin = np.array(origin)
            return
        now = time.monotonic()
        if now - self._time < 1.0 / CAMERA_FOLLOW_HZ:
            return
        delta = np.array(origin) - self._origin
        if np.linalg.norm(delta) < CAMERA_FOLLOW_STEP:
            return
        self._origin += delta
        self._time = now
        for client in self._server.get_clients().values():
            camera = client.camera
            with client.atomic():
                # viser's position setter moves look_at by the same offset: setting look_at too
                # moved it twice (the view swung ahead of the rover) and cost a second
                # orientation solve per tab, ~0.3 ms each with the GIL held.
                camera.position = camera.position + delta
