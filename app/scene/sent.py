"""What a scene part last sent, so unchanged values are not sent again.

viser compares each assigned value itself, but that costs an allclose per assignment at the
scene rate; a part keeps its own small cache of what it sent instead.
"""

from __future__ import annotations

import numpy as np

#: Pose changes of the rover and its ground plane smaller than this are not sent [m, and per
#: quaternion component: 1e-4 is ~0.01 deg]. A standing simulated rover creeps by ~3 um/s, and
#: sending that at the scene rate made every tab redraw its 3-D view 30 times a second while
#: nothing visibly moved (a core of software WebGL); 0.1 mm is far below a pixel.
POSE_TOLERANCE = 1e-4

#: Marks "nothing sent yet" (None is a value that can be sent).
_UNSENT = object()


class Sent:
    """The values last sent, by key."""

    def __init__(self) -> None:
        self._values: dict[str, object] = {}

    def changed(self, key: str, value: object) -> bool:
        """True (and remember `value`) when it differs from what was last sent under `key`."""
        if self._values.get(key, _UNSENT) == value:
            return False
        self._values[key] = value
        return True

    def moved(self, key: str, position: tuple, wxyz: tuple) -> bool:
        """True (and remember the pose) when it is more than POSE_TOLERANCE from the pose last
        sent under `key`: a slow creep is sent once it has added up."""
        pose = np.array((*position, *wxyz))
        last = self._values.get(key)
        if last is not None and float(np.max(np.abs(pose - last))) <= POSE_TOLERANCE:
            return False
        self._values[key] = pose
        return True

    def forget(self, key: str) -> None:
        """The next value under `key` is sent whatever it is."""
        self._values.pop(key, None)
