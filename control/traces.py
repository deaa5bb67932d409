"""Bounded, preallocated ring buffers of time-stamped planar positions (t [s], x [m], y [m])."""

from __future__ import annotations

import numpy as np


class TraceBuffer:
    """Keeps the newest `capacity` samples; appending never allocates."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"trace capacity must be at least 1 sample, got {capacity}")
        self._data = np.zeros((capacity, 3))
        self._head = 0  # next slot to write
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, t: float, x: float, y: float) -> None:
        row = self._data[self._head]
        row[0], row[1], row[2] = t, x, y
        self._head = (self._head + 1) % self._data.shape[0]
        self._count = min(self._count + 1, self._data.shape[0])

    def last(self) -> np.ndarray | None:
        """The newest sample (a view), or None when empty."""
        return None if self._count == 0 else self._data[self._head - 1]

    def clear(self) -> None:
        self._head = 0
        self._count = 0

    def since(self, t: float | None = None) -> np.ndarray:
        """A copy of the samples newer than t [s] (all when None), oldest first, shape (K, 3)."""
        if self._count < self._data.shape[0]:
            ordered = self._data[: self._count]
        else:
            ordered = np.concatenate((self._data[self._head :], self._data[: self._head]))
        if t is not None:
            ordered = ordered[np.searchsorted(ordered[:, 0], t, side="right") :]
        return ordered.copy()
