"""The one check of a planar pose (x [m], y [m], yaw [rad]) given to a reset or an odometry
re-seed: three finite numbers, and within an extent where the caller has one (a terrain's,
description.terrain). Every layer that takes such a pose (the control loop, the backends, the
simulator, the odometry) calls this, so they agree on what a valid pose is and say it alike."""

from __future__ import annotations

import numpy as np


def checked_pose(pose: object, extent: float | None = None, bound: str = "the terrain's extent") -> tuple[float, float, float] | None:
    """pose as (x [m], y [m], yaw [rad]) floats, or None for None (the caller's default pose).

    ValueError unless it is three finite numbers; with `extent` [m], also unless |x| and |y|
    are at most extent, the message naming the coordinate and `bound` (what the extent is).
    """
    if pose is None:
        return None
    try:
        values = np.asarray(pose, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"pose must be three finite numbers (x m, y m, yaw rad), got {pose!r}") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ValueError(f"pose must be three finite numbers (x m, y m, yaw rad), got {pose!r}")
    x, y, yaw = (float(v) for v in values)
    if extent is not None:
        for name, value in (("x", x), ("y", y)):
            if not abs(value) <= extent:
                raise ValueError(f"{name} must be within ±{extent:g} m, {bound}, got {value:g} m")
    return x, y, yaw
