"""A run, recorded or simulated, normalised for analysis (RunSeries), and its figures of merit.

RunSeries.from_recording (a recording.RecordingData) and RunSeries.from_scenario (an
experiments.scenarios.ScenarioResult) give the same shape: time, truth, odometry, driving mask,
per-wheel data. compute_metrics turns one into the paper's figures of merit with
experiments.metrics. Positions [m], times [s], angles [rad] (deg in names ending _deg), slip in %.
Light to import (no PyBullet, no matplotlib): the app's analysis worker loads it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from experiments import metrics
from experiments.metrics import SLIP_SKIP
from recording import RecordingData

if TYPE_CHECKING:  # the scenarios load PyBullet; a RunSeries only reads a result's fields
    from experiments.scenarios import ScenarioResult

#: Slope bins for slip measured on the way [deg]: centred on multiples of 5 deg.
TILT_BIN_EDGES_DEG = tuple(np.arange(-2.5, 35.0, 5.0))
WHEELS = metrics.WHEEL_NAMES


@dataclasses.dataclass
class RunSeries:
    """One run, normalised for analysis. Arrays have N rows (one per sample).

    t (N,) [s]; truth_xyz (N, 3) true position [m] (None without truth); truth_xy (N, 2) and
    truth_yaw (N,) the truth in the frame the odometry lives in (the slope's plane frame for a
    simulated incline, the world for a recording); odometry_xy (N, 2), odometry_yaw (N,);
    driving (N,) bool; wheel_rate, wheel_angle, steer, steer_goal, speed_goal, residual (N, 4)
    or None; tilt_deg (N,) body tilt [deg] or None; slope_deg: the run's set slope [deg] or None;
    nominal (M, 2) nominal path or None; wheel_radius [m] or None; config: what was run.
    """

    label: str
    source: str
    t: np.ndarray
    odometry_xy: np.ndarray
    odometry_yaw: np.ndarray
    driving: np.ndarray
    truth_xyz: np.ndarray | None = None
    truth_xy: np.ndarray | None = None
    truth_yaw: np.ndarray | None = None
    wheel_rate: np.ndarray | None = None
    wheel_angle: np.ndarray | None = None
    steer: np.ndarray | None = None
    steer_goal: np.ndarray | None = None
    speed_goal: np.ndarray | None = None
    residual: np.ndarray | None = None
    tilt_deg: np.ndarray | None = None
    slope_deg: float | None = None
    nominal: np.ndarray | None = None
    wheel_radius: float | None = None
    config: dict = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def has_truth(self) -> bool:
        return self.truth_xy is not None and len(self) > 0

    @classmethod
    def from_recording(cls, data: RecordingData, nominal=None, label: str | None = None) -> RunSeries:
        """From a recording.RecordingData; ticks are kept where the truth is known if the
        session had a truth at all (motion capture or simulation), else all ticks."""
        truth_known = np.all(np.isfinite(data.truth_pose), axis=1) if len(data) else np.zeros(0, dtype=bool)
        rows = truth_known if np.any(truth_known) else np.ones(len(data), dtype=bool)
        has_truth = bool(np.any(truth_known))
        truth = data.truth_pose[rows]
        n = int(np.count_nonzero(rows))
        return cls(
            label=label or data.path.stem,
            source="recording",
            t=data.t[rows].copy(),
            odometry_xy=data.odometry_pose[rows, :2].copy(),
            odometry_yaw=data.odometry_pose[rows, 2].copy(),
            driving=np.array([p == "drive" for p in np.asarray(data.phase, dtype=object)[rows]], dtype=bool).reshape(n),
            truth_xyz=truth[:, :3].copy() if has_truth else None,
            truth_xy=truth[:, :2].copy() if has_truth else None,
            truth_yaw=truth[:, 5].copy() if has_truth else None,
            wheel_rate=data.wheel_speed[rows].copy(),
            wheel_angle=data.wheel_angle[rows].copy(),
            steer=data.steer[rows].copy(),
            steer_goal=data.steer_goal[rows].copy(),
            speed_goal=data.speed_goal[rows].copy(),
            residual=data.residual[rows].copy(),
            tilt_deg=metrics.tilt_deg(truth[:, 3], truth[:, 4]) if has_truth else None,
            nominal=None if nominal is None else np.asarray(nominal, dtype=float),
            wheel_radius=data.wheel_radius,
            config={"recording": data.path.name, "meta": data.meta, "truncated": data.truncated},
        )

    @classmethod
    def from_scenario(cls, result: ScenarioResult, label: str | None = None) -> RunSeries:
        """From experiments.scenarios.ScenarioResult (its series, nominal path and config)."""
        s = result.series
        n = int(np.asarray(s["t"]).shape[0])
        rates = [s.get(f"rate_{w}") for w in WHEELS]
        terrain = result.config.get("terrain", {})
        slope = terrain.get("slope_deg") if terrain.get("kind") == "incline" else (0.0 if terrain else None)
        return cls(
            label=label or result.name,
            source="scenario",
            t=np.asarray(s["t"], dtype=float).copy(),
            odometry_xy=np.column_stack([s["odo_x"], s["odo_y"]]).reshape(n, 2),
            odometry_yaw=np.asarray(s["odo_yaw"], dtype=float).copy(),
            driving=np.asarray(s["phase"]) == "drive",
            truth_xyz=np.column_stack([s["world_x"], s["world_y"], s["world_z"]]).reshape(n, 3),
            truth_xy=np.column_stack([s["truth_x"], s["truth_y"]]).reshape(n, 2),
            truth_yaw=np.asarray(s["truth_yaw"], dtype=float).copy(),
            wheel_rate=None if any(r is None for r in rates) else np.column_stack(rates).reshape(n, 4),
            slope_deg=None if slope is None else float(slope),
            nominal=np.asarray(result.nominal, dtype=float),
            config=dict(result.config),
        )


def compute_metrics(run: RunSeries, slip_skip: float = SLIP_SKIP) -> dict:
    """The figures of merit of one run (JSON-ready; NaN where a figure cannot be formed).

    Flat keys (the campaign table's columns): path_length, end_error_m, end_error_pct,
    heading_error_deg (odometry vs truth at the end), deviation_rms / deviation_max (truth
    against the nominal path) [m], slip_median_pct / q1 / q3 / iqr / mean, slip_samples, and
    duration. Nested: slip_by_slope (rows), residuals and tracking (per wheel).
    """
    nan = math.nan
    out: dict[str, Any] = {"samples": len(run), "duration": float(run.t[-1] - run.t[0]) if len(run) > 1 else 0.0}
    out.update(path_length=nan, end_error_m=nan, end_error_pct=nan, heading_error_deg=nan,
               deviation_rms=nan, deviation_max=nan)
    if run.has_truth:
        end = metrics.endpoint_error(run.odometry_xy, run.truth_xy)
        out.update(path_length=end["path_length_m"], end_error_m=end["error_m"], end_error_pct=end["error_pct"])
        out["heading_error_deg"] = math.degrees(float(metrics.wrap_angle(run.odometry_yaw[-1] - run.truth_yaw[-1])))
        if run.nominal is not None and len(run.nominal):
            deviation = metrics.path_deviation(run.truth_xy, run.nominal)
            out.update(deviation_rms=deviation["rms"], deviation_max=deviation["max"])
    else:
        out["path_length"] = metrics.path_length(run.odometry_xy) if len(run) else 0.0

    slip = run_slip(run, slip_skip)
    stats = metrics.slip_statistics(slip["slip"])
    out.update(
        slip_median_pct=stats["median_pct"], slip_q1_pct=stats["q1_pct"], slip_q3_pct=stats["q3_pct"],
        slip_iqr_pct=stats["iqr_pct"], slip_mean_pct=stats["mean_pct"], slip_samples=stats["n"],
    )
    out["slip_by_slope"] = slip["by_slope"]
    if run.residual is not None:
        out["residuals"] = metrics.residual_statistics(run.residual, mask=run.driving)
    if run.steer is not None and run.steer_goal is not None:
        out["tracking"] = {
            "steer_rad": metrics.tracking_statistics(run.steer_goal, run.steer, mask=run.driving, angular=True),
            "speed_rad_s": metrics.tracking_statistics(run.speed_goal, run.wheel_rate, mask=run.driving),
        }
    return out


def run_slip(run: RunSeries, skip: float = SLIP_SKIP) -> dict:
    """Slip windows of a run (metrics.slip_windows: slip, start, end) with each window's slope
    [deg] ("slope") and their grouping by slope ("by_slope"): the set slope, or the body tilt."""
    if not run.has_truth or len(run) < 2:
        return {"slip": np.zeros(0), "start": np.zeros(0, dtype=int), "end": np.zeros(0, dtype=int), "by_slope": [],
                "slope": np.zeros(0)}
    windows = metrics.slip_windows(run.t, run.truth_xyz, run.odometry_xy, run.driving, skip=skip)
    if run.slope_deg is not None:
        slope = np.full(windows["slip"].shape, run.slope_deg)
        by_slope = metrics.slip_by_slope(slope, windows["slip"])
    elif run.tilt_deg is not None:
        # A window's slope: the mean body tilt over it.
        cumulative = np.concatenate([[0.0], np.cumsum(run.tilt_deg)])
        count = windows["end"] - windows["start"] + 1
        slope = (cumulative[windows["end"] + 1] - cumulative[windows["start"]]) / np.maximum(count, 1)
        by_slope = metrics.slip_by_slope(slope, windows["slip"], TILT_BIN_EDGES_DEG)
    else:
        slope = np.full(windows["slip"].shape, math.nan)
        by_slope = []
    return {**windows, "by_slope": by_slope, "slope": slope}


def series_columns(run: RunSeries) -> dict[str, np.ndarray]:
    """The run's time series as CSV columns."""
    cols: dict[str, Any] = {"t": run.t}
    if run.truth_xy is not None:
        cols.update(truth_x=run.truth_xy[:, 0], truth_y=run.truth_xy[:, 1], truth_yaw=run.truth_yaw)
        cols.update(world_x=run.truth_xyz[:, 0], world_y=run.truth_xyz[:, 1], world_z=run.truth_xyz[:, 2])
    cols.update(odo_x=run.odometry_xy[:, 0], odo_y=run.odometry_xy[:, 1], odo_yaw=run.odometry_yaw)
    cols["driving"] = run.driving.astype(int)
    if run.tilt_deg is not None:
        cols["tilt_deg"] = run.tilt_deg
    for name, values in (("rate", run.wheel_rate), ("speed_goal", run.speed_goal), ("steer", run.steer),
                         ("steer_goal", run.steer_goal), ("residual", run.residual)):
        if values is not None:
            for k, wheel in enumerate(WHEELS):
                cols[f"{name}_{wheel}"] = values[:, k]
    return cols
