"""The experiments' files: JSON (strict: non-finite numbers as null), CSV tables, and PNG figures
on matplotlib's Agg canvas (no pyplot, no global backend switch, so any thread may plot).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from backend.jsonable import plain


def write_json(path: Path, data: Any) -> Path:
    """data as indented JSON, keys sorted; numpy values as numbers, NaN and ±inf as null."""
    path.write_text(json.dumps(plain(data), indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path


def _cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return "" if not math.isfinite(float(value)) else format(float(value), ".10g")
    if value is None:
        return ""
    return str(value)


def write_csv(path: Path, columns: dict[str, Sequence]) -> Path:
    """One column per key; all columns of the same length. NaN/None become empty cells."""
    names = list(columns)
    lengths = {len(columns[name]) for name in names}
    if len(lengths) > 1:
        raise ValueError(f"CSV columns must have the same length, got {sorted(lengths)} for {names}")
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for row in zip(*(columns[name] for name in names), strict=False):
            writer.writerow([_cell(v) for v in row])
    return path


def write_rows(path: Path, rows: list[dict]) -> Path:
    """A list of flat dicts as CSV (the union of their keys, in first-seen order)."""
    names: list[str] = []
    for row in rows:
        names.extend(k for k in row if k not in names)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name in names])
    return path


def figure(width: float, height: float):
    """A matplotlib Figure of width x height [inch] at 110 dpi on its own Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def style_plan_axes(ax) -> None:
    """A plan view of paths: x and y [m] at one scale, a light grid, the legend."""
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def save(fig, path: Path) -> Path:
    """Lay the figure out tightly and write it to path (PNG by its suffix)."""
    fig.tight_layout()
    fig.savefig(path)
    return path
