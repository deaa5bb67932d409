"""The report of one run, recorded or simulated: its figures of merit as JSON, its time series
and per-wheel table as CSV, its path, wheels and slip as PNG.

The app's analysis worker makes it for a recording (GET /api/recordings/NAME/analysis);
`archimede report recording PATH` (experiments.report_cli) from the command line.
Positions [m], times [s], angles [rad] (deg on plots), slip in %.

    run = RunSeries.from_recording(read_recording(path))
    write_report(run, Path("reports"), stem="session")
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from experiments.output import figure, save, style_plan_axes, write_csv, write_json, write_rows
from experiments.runs import SLIP_SKIP, WHEELS, RunSeries, compute_metrics, run_slip, series_columns


def wheel_rows(result: dict) -> list[dict]:
    """Per-wheel table (residual and tracking statistics) from compute_metrics' output."""
    rows = []
    for wheel in WHEELS:
        row: dict[str, Any] = {"wheel": wheel}
        for key, value in (result.get("residuals") or {}).get(wheel, {}).items():
            row[f"residual_{key}"] = value
        tracking = result.get("tracking") or {}
        for quantity, table in tracking.items():
            for key, value in table.get(wheel, {}).items():
                row[f"{quantity}_error_{key}"] = value
        rows.append(row)
    return rows


def plot_path(path: Path, run: RunSeries, result: dict) -> Path:
    """Truth, odometry and nominal path in the plane."""
    fig = figure(6.0, 6.0)
    ax = fig.add_subplot(1, 1, 1)
    if run.nominal is not None and len(run.nominal):
        ax.plot(run.nominal[:, 0], run.nominal[:, 1], "--", color="0.55", lw=1.2, label="nominal")
    if run.truth_xy is not None:
        ax.plot(run.truth_xy[:, 0], run.truth_xy[:, 1], color="tab:blue", lw=1.8, label="truth")
        ax.plot(run.truth_xy[-1:, 0], run.truth_xy[-1:, 1], "o", color="tab:blue")
    ax.plot(run.odometry_xy[:, 0], run.odometry_xy[:, 1], color="tab:orange", lw=1.4, label="odometry")
    ax.plot(run.odometry_xy[-1:, 0], run.odometry_xy[-1:, 1], "s", color="tab:orange")
    title = run.label
    if math.isfinite(result.get("end_error_pct", math.nan)):
        title += (f": end error {result['end_error_m'] * 100:.1f} cm ({result['end_error_pct']:.2f} % of "
                  f"{result['path_length']:.2f} m)")
    ax.set_title(title, fontsize=9)
    style_plan_axes(ax)
    return save(fig, path)


def plot_wheels(path: Path, run: RunSeries) -> Path:
    """Per-wheel odometry residual over time, and steering / speed goals against measurements."""
    fig = figure(9.0, 7.0)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    ax = fig.add_subplot(3, 1, 1)
    if run.residual is not None:
        for k, wheel in enumerate(WHEELS):
            ax.plot(run.t, run.residual[:, k] * 100.0, color=colours[k], lw=1.0, label=wheel.upper())
    ax.set_ylabel("residual [cm/s]")
    ax.set_title(f"{run.label}: per-wheel odometry residual and goal tracking", fontsize=9)
    ax.legend(fontsize=7, ncol=4, loc="upper right")
    ax.grid(True, alpha=0.3)
    for row, (measured, goal, label, scale) in enumerate(
        ((run.steer, run.steer_goal, "steer [deg]", 180.0 / math.pi), (run.wheel_rate, run.speed_goal, "wheel speed [rad/s]", 1.0)),
        start=2,
    ):
        ax = fig.add_subplot(3, 1, row)
        for k in range(4):
            if goal is not None:
                ax.plot(run.t, goal[:, k] * scale, "--", color=colours[k], lw=0.9)
            if measured is not None:
                ax.plot(run.t, measured[:, k] * scale, color=colours[k], lw=1.1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("t [s] (dashed: goal, solid: measured)")
    return save(fig, path)


def plot_slip_boxes(path: Path, groups: list[tuple[str, np.ndarray]], title: str) -> Path:
    """Box plot of slip [%] per group (label, samples as fractions)."""
    fig = figure(6.5, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    labels = [label for label, _ in groups]
    data = [100.0 * np.asarray(samples) for _, samples in groups]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    ax.set_ylabel("slip [%]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    return save(fig, path)


def write_report(run: RunSeries, out_dir: Path, stem: str | None = None) -> dict:
    """Metrics (JSON), series and per-wheel tables (CSV) and plots (PNG) of one run in out_dir.
    Returns {"metrics": ..., "files": [paths]}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or run.label
    result = compute_metrics(run)
    files = [
        write_json(out_dir / f"{stem}_metrics.json", {"label": run.label, "source": run.source, "config": run.config,
                                                       "metrics": result}),
        write_csv(out_dir / f"{stem}_series.csv", series_columns(run)),
        plot_path(out_dir / f"{stem}_path.png", run, result),
    ]
    if run.residual is not None or run.steer is not None:
        files.append(write_rows(out_dir / f"{stem}_wheels.csv", wheel_rows(result)))
        files.append(plot_wheels(out_dir / f"{stem}_wheels.png", run))
    slip = run_slip(run, SLIP_SKIP)
    if slip["slip"].size:
        groups = []
        for row in result["slip_by_slope"]:
            lo, hi = row["slope_lo_deg"], row["slope_hi_deg"]
            member = (slip["slope"] >= lo) & (slip["slope"] <= hi) if lo == hi else (slip["slope"] >= lo) & (slip["slope"] < hi)
            groups.append((f"{row['slope_deg']:g} deg", slip["slip"][member]))
        if groups:
            files.append(plot_slip_boxes(out_dir / f"{stem}_slip.png", groups, f"{run.label}: slip per slope"))
    return {"metrics": result, "files": files}
