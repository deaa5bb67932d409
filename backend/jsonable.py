"""Values as JSON: the one sanitiser for everything the project writes as JSON (the API's
backend details, the recorder's JSON channels, the reports' and scenarios' JSON files).

numpy scalars and arrays become Python numbers and lists, enums their values, dict keys str,
and a non-finite float (NaN, ±inf) becomes None (JSON null): strict JSON has no NaN, and
`json.dumps(..., allow_nan=False)` refuses one. Anything else becomes its str().
"""

from __future__ import annotations

import enum
import math
from typing import Any

import numpy as np


def finite(value: float | None) -> float | None:
    """One number as a JSON value: a float, or None for None, NaN and ±inf."""
    return None if value is None or not math.isfinite(value) else float(value)


def plain(value: Any) -> Any:
    """Any value as JSON values: numpy to Python, non-finite floats to None, unknown types to str."""
    if value is None or isinstance(value, (bool, str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, enum.Enum):
        return plain(value.value)
    return str(value)
