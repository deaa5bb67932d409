"""Reports of a recording or a scenario run, and the reality-gap report.

A run, recorded or simulated, is first normalised to a RunSeries (time, truth, odometry,
driving mask, per-wheel data); compute_metrics turns it into the paper's figures of merit with
analysis.metrics, write_report writes them as JSON and CSV and plots them as PNG.

The reality gap: reality_gap(recording) feeds a recorded session's wheel goals (what the control
loop sent the rover each tick) into a fresh simulation tick by tick, runs the same wheel
odometry on the simulated encoders, and compares the two runs; write_gap_report shows them side
by side.

Plots use matplotlib's Agg canvas directly (no pyplot, no global backend switch), so reports
can be made from any thread. Positions [m], times [s], angles [rad] (deg on plots), slip in %.

    from analysis.report import RunSeries, compute_metrics, write_report
    run = RunSeries.from_recording(read_recording(path))
    write_report(run, Path("reports"), stem="session")
    python -m analysis.report recording PATH --out DIR | gap PATH --soil A --out DIR
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis import metrics

#: Slope bins for slip measured on the way [deg]: centred on multiples of 5 deg.
TILT_BIN_EDGES_DEG = tuple(np.arange(-2.5, 35.0, 5.0))
#: Slip start-up transient left out of each driving stretch [s] (as the simulated uphill test).
SLIP_SKIP = 1.0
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
    def from_recording(cls, data, nominal=None, label: str | None = None) -> "RunSeries":
        """From app.recording.RecordingData; ticks are kept where the truth is known if the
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
    def from_scenario(cls, result, label: str | None = None) -> "RunSeries":
        """From sim.scenarios.ScenarioResult (its series, nominal path and config)."""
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

    slip = _slip(run, slip_skip)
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


def _slip(run: RunSeries, skip: float) -> dict:
    """Slip windows of a run and their grouping by slope (the set slope, or the body tilt)."""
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


# -- files --------------------------------------------------------------------------------------
def jsonable(value: Any) -> Any:
    """Numbers, arrays and containers as JSON values; non-finite floats become None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(jsonable(data), indent=2, sort_keys=True, allow_nan=False) + "\n")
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
        for row in zip(*(columns[name] for name in names)):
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


# -- plots --------------------------------------------------------------------------------------
def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(figure)
    return figure


def _save(figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path)
    return path


def plot_path(path: Path, run: RunSeries, result: dict) -> Path:
    """Truth, odometry and nominal path in the plane."""
    figure = _figure(6.0, 6.0)
    ax = figure.add_subplot(1, 1, 1)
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
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(figure, path)


def plot_wheels(path: Path, run: RunSeries) -> Path:
    """Per-wheel odometry residual over time, and steering / speed goals against measurements."""
    figure = _figure(9.0, 7.0)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    ax = figure.add_subplot(3, 1, 1)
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
        ax = figure.add_subplot(3, 1, row)
        for k in range(4):
            if goal is not None:
                ax.plot(run.t, goal[:, k] * scale, "--", color=colours[k], lw=0.9)
            if measured is not None:
                ax.plot(run.t, measured[:, k] * scale, color=colours[k], lw=1.1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("t [s] (dashed: goal, solid: measured)")
    return _save(figure, path)


def plot_slip_boxes(path: Path, groups: list[tuple[str, np.ndarray]], title: str) -> Path:
    """Box plot of slip [%] per group (label, samples as fractions)."""
    figure = _figure(6.5, 4.5)
    ax = figure.add_subplot(1, 1, 1)
    labels = [label for label, _ in groups]
    data = [100.0 * np.asarray(samples) for _, samples in groups]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels)
    ax.set_ylabel("slip [%]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    return _save(figure, path)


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
    slip = _slip(run, SLIP_SKIP)
    if slip["slip"].size:
        groups = []
        for row in result["slip_by_slope"]:
            lo, hi = row["slope_lo_deg"], row["slope_hi_deg"]
            member = (slip["slope"] >= lo) & (slip["slope"] <= hi) if lo == hi else (slip["slope"] >= lo) & (slip["slope"] < hi)
            groups.append((f"{row['slope_deg']:g} deg", slip["slip"][member]))
        if groups:
            files.append(plot_slip_boxes(out_dir / f"{stem}_slip.png", groups, f"{run.label}: slip per slope"))
    return {"metrics": result, "files": files}


# -- the reality gap ------------------------------------------------------------------------------
@dataclasses.dataclass
class RealityGap:
    """A recorded session and its simulated twin, sample by sample (same times).

    real, sim: RunSeries of the recording and of the simulation fed its commands; metrics: the
    gap figures (see reality_gap); config: the simulation that was run.
    """

    real: RunSeries
    sim: RunSeries
    metrics: dict
    config: dict


def _real_track(run: RunSeries) -> tuple[np.ndarray, str]:
    return (run.truth_xy, "truth") if run.truth_xy is not None else (run.odometry_xy, "odometry")


def reality_gap(
    data,
    *,
    soil: str = "hard",
    terrain=None,
    wheel_set: str | None = None,
    solver_iterations: int = 50,
    sensors=None,
) -> RealityGap:
    """Replay a recorded session's commands into the simulation and compare the two runs.

    data: app.recording.RecordingData of a real (or any) session. Every tick's wheel goals
    (steer_goal [rad], speed_goal [rad/s]) are applied to a fresh sim.world.SimWorld until the
    next tick's time, starting from the session's first pose (truth, else odometry); the
    simulated encoders feed the same least-squares odometry. soil, terrain (sim.terrain
    FlatTerrain / InclineTerrain / HeightfieldTerrain, default flat), wheel_set (default the
    session's, from its metadata, else the soil's), solver_iterations, sensors: the
    simulation to compare with.

    metrics: track_gap_rms / max / end [m] (real truth, or real odometry without truth, against
    the simulated truth), odometry_gap_rms / max / end [m], end_gap_pct (% of the real path
    length), real_/sim_ path length, slip statistics of each run, and per-wheel speed and steer
    differences (real - sim).
    """
    from description.terrain import FlatTerrain
    from kinematics import Odometry
    from sim.world import DT, SimConfig, SimWorld

    if len(data) < 2:
        raise ValueError(f"recording {data.path.name} has {len(data)} ticks; the reality gap needs at least 2")
    real = RunSeries.from_recording(data, label=f"{data.path.stem} (real)")
    if len(real) < 2:
        raise ValueError(f"recording {data.path.name} has fewer than 2 usable ticks")
    if wheel_set is None:
        wheel_set = data.meta.get("wheel_set") if data.meta.get("wheel_set") in ("low_grousers", "high_grousers") else None
    if real.truth_xy is not None:
        start = (float(real.truth_xy[0, 0]), float(real.truth_xy[0, 1]), float(real.truth_yaw[0]))
    else:
        start = (float(real.odometry_xy[0, 0]), float(real.odometry_xy[0, 1]), float(real.odometry_yaw[0]))
    config_kwargs = dict(terrain=terrain if terrain is not None else FlatTerrain(), soil=soil, wheel_set=wheel_set,
                         start_pose=start, solver_iterations=solver_iterations)
    if sensors is not None:
        config_kwargs["sensors"] = sensors
    config = SimConfig(**config_kwargs)

    n = len(real)
    sim_truth = np.zeros((n, 6))
    sim_odometry = np.zeros((n, 3))
    sim_steer = np.zeros((n, 4))
    sim_rate = np.zeros((n, 4))
    sim_angle = np.zeros((n, 4))
    with SimWorld(config) as world:
        odometry = Odometry(world.geometry)
        odometry.reset(start)

        def sample(k: int) -> None:
            reading = world.sensors()
            pose = odometry.update(reading.steer, reading.wheel_angle).pose
            truth = world.truth().pose
            sim_truth[k] = truth.as_array()
            sim_odometry[k] = pose
            sim_steer[k], sim_rate[k], sim_angle[k] = reading.steer, reading.wheel_rate, reading.wheel_angle

        sample(0)
        t0 = float(real.t[0])
        for k in range(n - 1):
            goal_steer, goal_speed = real.steer_goal[k], real.speed_goal[k]
            if np.all(np.isfinite(goal_steer)) and np.all(np.isfinite(goal_speed)):
                world.command(goal_steer, goal_speed)
            else:
                world.stop_wheels()  # a non-finite goal means stop, as every backend does
            steps = int(round((float(real.t[k + 1]) - t0) / DT)) - world.step_index
            if steps > 0:
                world.step(steps)
            sample(k + 1)
        sim_config = {"soil": soil, "wheel_set": world.wheel_set, "terrain": config.terrain.describe(),
                      "start_pose": list(start), "solver_iterations": solver_iterations}
    sim = RunSeries(
        label=f"{data.path.stem} (simulation)",
        source="simulation",
        t=real.t.copy(),
        odometry_xy=sim_odometry[:, :2],
        odometry_yaw=sim_odometry[:, 2],
        driving=real.driving.copy(),
        truth_xyz=sim_truth[:, :3],
        truth_xy=sim_truth[:, :2],
        truth_yaw=sim_truth[:, 5],
        wheel_rate=sim_rate,
        wheel_angle=sim_angle,
        steer=sim_steer,
        steer_goal=real.steer_goal.copy(),
        speed_goal=real.speed_goal.copy(),
        tilt_deg=metrics.tilt_deg(sim_truth[:, 3], sim_truth[:, 4]),
        config=sim_config,
    )
    return RealityGap(real=real, sim=sim, metrics=_gap_metrics(real, sim), config=sim_config)


def _gap_metrics(real: RunSeries, sim: RunSeries) -> dict:
    real_track, real_kind = _real_track(real)
    track = metrics.track_gap(real.t, real_track, sim.t, sim.truth_xy)
    odometry = metrics.track_gap(real.t, real.odometry_xy, sim.t, sim.odometry_xy)
    real_length = metrics.path_length(real_track)
    real_metrics, sim_metrics = compute_metrics(real), compute_metrics(sim)
    return {
        "real_track": real_kind,
        "samples": len(real),
        "duration": float(real.t[-1] - real.t[0]),
        "track_gap_rms": track["rms"],
        "track_gap_max": track["max"],
        "track_gap_end": track["end"],
        "odometry_gap_rms": odometry["rms"],
        "odometry_gap_max": odometry["max"],
        "odometry_gap_end": odometry["end"],
        "real_path_length": real_length,
        "sim_path_length": metrics.path_length(sim.truth_xy),
        "end_gap_pct": 100.0 * track["end"] / real_length if real_length > 0 else math.nan,
        "real_end_error_pct": real_metrics["end_error_pct"],
        "sim_end_error_pct": sim_metrics["end_error_pct"],
        "real_slip_median_pct": real_metrics["slip_median_pct"],
        "sim_slip_median_pct": sim_metrics["slip_median_pct"],
        "wheel_speed_difference": metrics.tracking_statistics(sim.wheel_rate, real.wheel_rate, mask=real.driving),
        "steer_difference": metrics.tracking_statistics(sim.steer, real.steer, mask=real.driving, angular=True),
    }


def write_gap_report(gap: RealityGap, out_dir: Path, stem: str = "reality_gap") -> dict:
    """The gap metrics (JSON), both runs side by side (CSV) and the comparison plot (PNG)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    real, sim = gap.real, gap.sim
    real_track, real_kind = _real_track(real)
    track = metrics.track_gap(real.t, real_track, sim.t, sim.truth_xy)
    columns: dict[str, Any] = {
        "t": real.t,
        f"real_{real_kind}_x": real_track[:, 0],
        f"real_{real_kind}_y": real_track[:, 1],
        "real_odo_x": real.odometry_xy[:, 0],
        "real_odo_y": real.odometry_xy[:, 1],
        "sim_truth_x": sim.truth_xy[:, 0],
        "sim_truth_y": sim.truth_xy[:, 1],
        "sim_odo_x": sim.odometry_xy[:, 0],
        "sim_odo_y": sim.odometry_xy[:, 1],
        "track_gap": track["gap"],
    }
    for k, wheel in enumerate(WHEELS):
        columns[f"real_rate_{wheel}"] = real.wheel_rate[:, k]
        columns[f"sim_rate_{wheel}"] = sim.wheel_rate[:, k]
    files = [
        write_json(out_dir / f"{stem}.json", {"metrics": gap.metrics, "simulation": gap.config,
                                              "recording": real.config.get("recording")}),
        write_csv(out_dir / f"{stem}.csv", columns),
        plot_gap(out_dir / f"{stem}.png", gap, track),
    ]
    return {"metrics": gap.metrics, "files": files}


def plot_gap(path: Path, gap: RealityGap, track: dict) -> Path:
    """Real session (left) and simulation (right) on the same axes; the gap and the wheel speeds below."""
    real, sim = gap.real, gap.sim
    real_track, real_kind = _real_track(real)
    figure = _figure(11.0, 8.5)
    everything = np.vstack([real_track, real.odometry_xy, sim.truth_xy, sim.odometry_xy])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 0.1)
    for column, (run, truth, label) in enumerate(((real, real_track, f"real ({real_kind})"), (sim, sim.truth_xy, "simulation (truth)"))):
        ax = figure.add_subplot(2, 2, column + 1)
        ax.plot(truth[:, 0], truth[:, 1], color="tab:blue", lw=1.8, label=label)
        ax.plot(run.odometry_xy[:, 0], run.odometry_xy[:, 1], color="tab:orange", lw=1.3, label="odometry")
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title("real session" if column == 0 else f"simulation ({gap.config['soil']})", fontsize=10)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    m = gap.metrics
    ax = figure.add_subplot(2, 2, 3)
    ax.plot(track["t"], track["gap"] * 100.0, color="tab:red", lw=1.3)
    ax.set_title(f"track gap: rms {m['track_gap_rms'] * 100:.1f} cm, end {m['track_gap_end'] * 100:.1f} cm", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|real - sim| [cm]")
    ax.grid(True, alpha=0.3)
    ax = figure.add_subplot(2, 2, 4)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for k, wheel in enumerate(WHEELS):
        ax.plot(real.t, real.wheel_rate[:, k], color=colours[k], lw=1.1, label=f"{wheel.upper()} real")
        ax.plot(sim.t, sim.wheel_rate[:, k], "--", color=colours[k], lw=0.9)
    ax.set_title("wheel speed: real (solid) vs simulation (dashed)", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    return _save(figure, path)


# -- command line --------------------------------------------------------------------------------
def _load_nominal(path: Path | None) -> np.ndarray | None:
    if path is None:
        return None
    try:
        nominal = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError:
        nominal = np.loadtxt(path, delimiter=",", ndmin=2, skiprows=1)
    if nominal.ndim != 2 or nominal.shape[1] != 2:
        raise ValueError(f"nominal path {path} must be a CSV of x,y rows [m], got shape {nominal.shape}")
    return nominal


def main(argv: list[str] | None = None) -> int:
    """`python -m analysis.report recording PATH [--nominal CSV] [--out DIR]` or
    `... gap PATH [--soil S] [--out DIR]`. Exit code 0 ok, 2 bad input."""
    parser = argparse.ArgumentParser(prog="archimede report", description="Reports of Archimede recordings.")
    sub = parser.add_subparsers(dest="kind", required=True)
    rec = sub.add_parser("recording", help="figures of merit, CSV and plots of one recording")
    rec.add_argument("path", type=Path)
    rec.add_argument("--nominal", type=Path, default=None, help="CSV of x,y rows [m]: the nominal path")
    rec.add_argument("--out", type=Path, default=Path("reports"))
    gap = sub.add_parser("gap", help="reality gap: replay the recording's commands into the simulation")
    gap.add_argument("path", type=Path)
    gap.add_argument("--soil", default="hard", help="hard, A, B, tephra, eac1a")
    gap.add_argument("--out", type=Path, default=Path("reports"))
    args = parser.parse_args(argv)
    from app.recording import RecordingError, read_recording

    try:
        data = read_recording(args.path)
        if args.kind == "recording":
            out = write_report(RunSeries.from_recording(data, nominal=_load_nominal(args.nominal)), args.out,
                               stem=args.path.stem)
        else:
            out = write_gap_report(reality_gap(data, soil=args.soil), args.out, stem=f"{args.path.stem}_gap")
    except (ValueError, FileNotFoundError, RecordingError) as error:
        print(f"archimede report: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps({"files": [str(f) for f in out["files"]]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
