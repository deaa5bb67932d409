"""The array types the kinematics' annotations use (numpy.typing, spelled once)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

#: float64 arrays: every quantity (m, rad, m/s, rad/s) and the kernel's packed tables and buffers.
FloatArray: TypeAlias = npt.NDArray[np.float64]
#: Masks (admissible, inside a set).
BoolArray: TypeAlias = npt.NDArray[np.bool_]
#: Region codes (modes.Region values).
IntArray: TypeAlias = npt.NDArray[np.int64]
