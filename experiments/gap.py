"""The reality gap: a recorded session's commands replayed into the simulation, the two runs
compared.

reality_gap(recording) feeds the session's wheel goals (what the control loop sent the rover
each tick) into a fresh simulation tick by tick, runs the same wheel odometry on the simulated
encoders, and compares the two runs; write_gap_report shows them side by side.
`archimede report gap PATH` (experiments.report_cli). Positions [m], times [s], rates [rad/s].
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from description.robot import WHEEL_SETS
from description.terrain import FlatTerrain
from experiments import metrics
from experiments.output import figure, save, write_csv, write_json
from experiments.runs import WHEELS, RunSeries, compute_metrics
from kinematics import Odometry
from recording import RecordingData
from sim.world import DT, SimConfig, SimWorld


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
    data: RecordingData,
    *,
    soil: str = "hard",
    terrain=None,
    wheel_set: str | None = None,
    solver_iterations: int = 50,
    sensors=None,
    soil_seed: int = 0,
) -> RealityGap:
    """Replay a recorded session's commands into the simulation and compare the two runs.

    data: the recording.RecordingData of a real (or any) session. Every tick's wheel goals
    (steer_goal [rad], speed_goal [rad/s]) are applied to a fresh sim.world.SimWorld until the
    next tick's time, starting from the session's first pose (truth, else odometry); the
    simulated encoders feed the same least-squares odometry. soil, terrain (sim.terrain
    FlatTerrain / InclineTerrain / HeightfieldTerrain, default flat), wheel_set (default the
    session's, from its metadata, else the soil's), solver_iterations, sensors, soil_seed (the
    seed of the soil's strength field): the simulation to compare with. soil: a name
    (sim.soils) or a sim.soils.Soil (a soil file's).

    metrics: track_gap_rms / max / end [m] (real truth, or real odometry without truth, against
    the simulated truth), odometry_gap_rms / max / end [m], end_gap_pct (% of the real path
    length), real_/sim_ path length, slip statistics of each run, and per-wheel speed and steer
    differences (real - sim).
    """
    if len(data) < 2:
        raise ValueError(f"recording {data.path.name} has {len(data)} ticks; the reality gap needs at least 2")
    real = RunSeries.from_recording(data, label=f"{data.path.stem} (real)")
    if len(real) < 2:
        raise ValueError(f"recording {data.path.name} has fewer than 2 usable ticks")
    if wheel_set is None:
        wheel_set = data.meta.get("wheel_set") if data.meta.get("wheel_set") in WHEEL_SETS else None
    if real.truth_xy is not None:
        start = (float(real.truth_xy[0, 0]), float(real.truth_xy[0, 1]), float(real.truth_yaw[0]))
    else:
        start = (float(real.odometry_xy[0, 0]), float(real.odometry_xy[0, 1]), float(real.odometry_yaw[0]))
    config_kwargs = dict(terrain=terrain if terrain is not None else FlatTerrain(), soil=soil, wheel_set=wheel_set,
                         start_pose=start, solver_iterations=solver_iterations, soil_seed=soil_seed)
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
        sim_config = {"soil": soil if isinstance(soil, str) else soil.name, "wheel_set": world.wheel_set, "terrain": config.terrain.describe(),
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
    fig = figure(11.0, 8.5)
    everything = np.vstack([real_track, real.odometry_xy, sim.truth_xy, sim.odometry_xy])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 0.1)
    for column, (run, truth, label) in enumerate(((real, real_track, f"real ({real_kind})"), (sim, sim.truth_xy, "simulation (truth)"))):
        ax = fig.add_subplot(2, 2, column + 1)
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
    ax = fig.add_subplot(2, 2, 3)
    ax.plot(track["t"], track["gap"] * 100.0, color="tab:red", lw=1.3)
    ax.set_title(f"track gap: rms {m['track_gap_rms'] * 100:.1f} cm, end {m['track_gap_end'] * 100:.1f} cm", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|real - sim| [cm]")
    ax.grid(True, alpha=0.3)
    ax = fig.add_subplot(2, 2, 4)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    for k, wheel in enumerate(WHEELS):
        ax.plot(real.t, real.wheel_rate[:, k], color=colours[k], lw=1.1, label=f"{wheel.upper()} real")
        ax.plot(sim.t, sim.wheel_rate[:, k], "--", color=colours[k], lw=0.9)
    ax.set_title("wheel speed: real (solid) vs simulation (dashed)", fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("rad/s")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    return save(fig, path)
