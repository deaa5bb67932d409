"""The scenario runner's files: CSV time series, JSON summaries, PNG plots of each run and of the
slip sweep (`archimede scenario`, experiments.scenario_cli). Positions [m], slip in %.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from experiments.output import figure, save, style_plan_axes, write_json
from experiments.scenarios import ScenarioResult, SlipSweepResult


def write_series_csv(path: Path, result: ScenarioResult) -> Path:
    """One row per control tick; columns as in ScenarioResult.series."""
    names = list(result.series)
    columns = [result.series[name] for name in names]
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for row in zip(*columns, strict=False):
            writer.writerow([v if isinstance(v, str) else f"{float(v):.6g}" for v in row])
    return path


def plot_path(path: Path, result: ScenarioResult) -> Path:
    """Truth vs odometry vs nominal path, in the plane frame."""
    fig = figure(6.0, 6.0)
    ax = fig.subplots()
    s = result.series
    ax.plot(result.nominal[:, 0], result.nominal[:, 1], "--", color="0.55", lw=1.2, label="nominal")
    ax.plot(s["truth_x"], s["truth_y"], color="tab:blue", lw=1.8, label="truth")
    ax.plot(s["odo_x"], s["odo_y"], color="tab:orange", lw=1.4, label="odometry")
    ax.plot(s["truth_x"][-1:], s["truth_y"][-1:], "o", color="tab:blue")
    ax.plot(s["odo_x"][-1:], s["odo_y"][-1:], "s", color="tab:orange")
    m, c = result.metrics, result.config
    ax.set_title(
        f"{result.name} on {c['soil_name']} ({c['wheel_set']}): end error {m['end_error_m'] * 100:.1f} cm "
        f"({m['end_error_pct']:.2f} % of {m['path_length']:.2f} m)",
        fontsize=9,
    )
    style_plan_axes(ax)
    return save(fig, path)


def plot_slip(path: Path, sweep: SlipSweepResult) -> Path:
    """Slip vs slope per setup and wheel speed: median with the interquartile range."""
    fig = figure(6.5, 4.5)
    ax = fig.subplots()
    groups: dict[tuple[str, float], list[dict]] = {}
    for row in sweep.table:
        groups.setdefault((row["setup"], row["wheel_speed"]), []).append(row)
    offsets = np.linspace(-0.3, 0.3, max(len(groups), 1))
    for offset, ((setup, omega), rows) in zip(offsets, sorted(groups.items()), strict=False):
        rows = sorted(rows, key=lambda r: r["slope_deg"])
        slope = np.array([r["slope_deg"] for r in rows]) + offset
        median = np.array([r["slip_median_pct"] for r in rows])
        low = median - np.array([r["slip_q1_pct"] for r in rows])
        high = np.array([r["slip_q3_pct"] for r in rows]) - median
        label = f"{setup} ({rows[0]['soil']}, {rows[0]['wheel_set']}), {omega:g} rad/s"
        ax.errorbar(slope, median, yerr=[low, high], marker="o", capsize=3, lw=1.4, label=label)
    ax.set_xlabel("slope [deg]")
    ax.set_ylabel("slip [%] (median, IQR)")
    ax.set_title("Uphill slip vs slope", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return save(fig, path)


def write_scenario(out_dir: Path, result: ScenarioResult, stem: str | None = None) -> list[Path]:
    """CSV, JSON and PNG of one run in out_dir, named after the scenario and soil."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or f"{result.name}_{result.config['soil']}"
    return [
        write_series_csv(out_dir / f"{stem}.csv", result),
        write_json(out_dir / f"{stem}.json", result.summary()),
        plot_path(out_dir / f"{stem}.png", result),
    ]


def write_sweep(out_dir: Path, sweep: SlipSweepResult) -> list[Path]:
    """The slip table as CSV and JSON, and the slip-vs-slope plot."""
    out_dir.mkdir(parents=True, exist_ok=True)
    table_path = out_dir / "slip.csv"
    with table_path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(sweep.table[0]))
        writer.writeheader()
        writer.writerows(sweep.table)
    return [table_path, write_json(out_dir / "slip.json", sweep.summary()), plot_slip(out_dir / "slip.png", sweep)]
