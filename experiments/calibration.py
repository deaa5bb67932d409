"""Calibrating the simulated soil from recorded drives: the soil parameters that make the
simulation slip as the recordings did.

Each recording's commands are replayed into the simulation (experiments.gap.reality_gap: the
wheel goals tick by tick, from the recording's first pose) on the recording's terrain: an
incline of the slope its metadata names (a scenario recording's terrain, or the app's
published terrain of its first tick), else the slope given (`--slope`), else flat ground if
it says so. One evaluation of a candidate soil replays every recording once; its runs go
through experiments.executor.Executor (in this process, local worker processes or Ray).

The fit: scipy.optimize.least_squares, trust-region reflective with the parameters' bounds,
on two residuals per recording, in percentage points: simulated minus recorded mean slip
(experiments.runs.compute_metrics' slip_mean_pct: windows of 1 - true / odometry distance
while driving) and simulated minus recorded end-point odometry error [m], as a percentage of
the recorded odometry distance (the distance the rover believed it drove: unlike the truth path
length, it does not shrink as slip grows, so a steep run's residual does not swell). Why a
local fit: the slip model's traction ratio and the Janosi-Hanamoto curve are monotonic in every
fitted parameter, so the residuals are smooth with one basin inside the bounds, and the
simulation is deterministic, so finite differences are clean; a global search would cost tens
of times the runs for the same answer. Its Jacobian is forward differences, all perturbed
soils of one step in one executor batch (n + 1 soils per iteration run side by side).
Parameters that the recordings cannot tell apart (sinkage and shear modulus set the slip curve
mostly through their ratio) show as a large uncertainty and a correlation near +-1.

Uncertainty: covariance = s^2 (J^T J)^-1 at the solution, s^2 = sum(r^2) / (m - n) (m
residuals, n parameters); the standard deviations are reported (None when m <= n).
Units: SI (the soil file's), slopes [deg], slip and errors [%] / percentage points.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from backend.report import status_facts
from description.robot import WHEEL_SETS
from description.terrain import MAX_SLOPE, FlatTerrain, InclineTerrain
from experiments import metrics
from experiments.executor import Executor
from experiments.gap import reality_gap
from experiments.runs import RunSeries, compute_metrics
from recording import RecordingData, RecordingError, read_recording
from sim.soil_file import NUMBERS, soil_from_mapping, soil_values
from sim.soils import Soil, soil_value_problem

#: The parameters a fit may name -> default bounds (low, high) in the soil file's units: the
#: search range of a fit, within the span the simulator can run (sim.soils.SOIL_PARAMETERS, the
#: one home of those; fit() refuses a range beyond it, and test_calibration checks these).
FITTABLE: dict[str, tuple[float, float]] = {
    "cohesion": (0.0, 20000.0),
    "friction_angle": (math.radians(15.0), math.radians(60.0)),
    "shear_modulus": (0.001, 0.1),
    "sinkage": (0.001, 0.05),
    "rolling_resistance": (0.0, 0.3),
    "contact_friction": (0.2, 1.5),
}
#: Forward-difference step, relative to max(|value|, 5 % of the bounds' span) [-].
DIFF_STEP = 0.02
#: Default budget of evaluations: candidate soils whose replays are run, the Jacobian's included
#: (n + 1 per iteration for n parameters).
MAX_EVALUATIONS = 60
#: A recording must have driven this far [m] (truth path length) to be calibrated against.
MIN_PATH_LENGTH = 0.05


class CalibrationError(ValueError):
    """The calibration cannot be made: a recording without slope, motion or truth, a bad
    parameter name or soil, or a replay that failed. The message names which and why."""


@dataclasses.dataclass(frozen=True)
class RecordedRun:
    """One recording to calibrate against: path, terrain (slope_deg, heading_deg [deg]) and
    where the slope came from, wheel_set, soil seed, its measured mean slip [%], end-point
    odometry error [m], truth path length and odometry distance [m]."""

    path: Path
    slope_deg: float
    heading_deg: float
    slope_source: str
    wheel_set: str | None
    seed: int
    slip_pct: float
    end_error_m: float
    path_length: float
    odometry_length: float

    @property
    def name(self) -> str:
        return self.path.name


def recording_terrain(data: RecordingData, slope_deg: float | None = None) -> tuple[float, float, str] | None:
    """(slope [deg], heading [deg], source) of a recording: its metadata's terrain or slope_deg,
    else the terrain the backend published on its first tick, else `slope_deg` (heading 0).
    None when nothing says it. CalibrationError for a heightfield (no single slope)."""
    meta = data.meta or {}
    terrain = meta.get("terrain")
    if not isinstance(terrain, dict) and len(data):
        facts = status_facts(data.backend[0]).terrain
        terrain = facts.as_description() if facts is not None else None
        source = "the published terrain"
    else:
        source = "metadata"
    if isinstance(terrain, dict):
        kind = terrain.get("kind")
        if kind == "flat":
            return 0.0, 0.0, f"{source} (flat)"
        if kind == "incline" and _finite(terrain.get("slope_deg")):
            return float(terrain["slope_deg"]), float(terrain.get("heading_deg", 0.0) or 0.0), source
        if kind == "heightfield":
            raise CalibrationError(
                f"recording {data.path.name} was driven on a heightfield, which has no single slope; "
                "calibrate against drives on flat ground or an incline"
            )
    if _finite(meta.get("slope_deg")):
        return float(meta["slope_deg"]), float(meta.get("heading_deg", 0.0) or 0.0), "metadata"
    if slope_deg is not None:
        return float(slope_deg), 0.0, "--slope"
    return None


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def recorded_run(path: Path | str, slope_deg: float | None = None) -> RecordedRun:
    """Read one recording and check it can be calibrated against (CalibrationError: no slope,
    no truth, no motion, not a recording)."""
    path = Path(path)
    try:
        data = read_recording(path)
    except (RecordingError, FileNotFoundError, ValueError) as error:
        raise CalibrationError(f"{path}: {error}") from None
    terrain = recording_terrain(data, slope_deg)
    if terrain is None:
        raise CalibrationError(
            f"recording {path.name} does not say the slope it was driven on (no terrain in its metadata or "
            "its backend status); pass --slope DEG"
        )
    slope, heading, source = terrain
    if not (0.0 <= slope <= math.degrees(MAX_SLOPE) + 1e-9 and math.isfinite(heading)):
        raise CalibrationError(f"recording {path.name}: slope {slope:g} deg is outside 0..30 deg")
    if not data.has_truth:
        raise CalibrationError(
            f"recording {path.name} has no ground truth (motion capture or simulation), so its slip cannot "
            "be measured; calibrate against recordings with a truth pose"
        )
    run = RunSeries.from_recording(data)
    figures = compute_metrics(run)
    moved = figures["path_length"] if math.isfinite(figures["path_length"]) else 0.0
    believed = metrics.path_length(run.odometry_xy)
    if not np.any(run.driving) or moved < MIN_PATH_LENGTH or figures["slip_samples"] == 0:
        raise CalibrationError(
            f"recording {path.name} has no motion to calibrate against: it drove {moved:.3f} m "
            f"({int(np.count_nonzero(run.driving))} ticks in the drive phase, {figures['slip_samples']} slip "
            f"windows); a drive of at least {MIN_PATH_LENGTH} m is needed"
        )
    wheel_set = data.meta.get("wheel_set")
    seed = data.meta.get("seed", 0)
    return RecordedRun(
        path=path, slope_deg=slope, heading_deg=heading, slope_source=source,
        wheel_set=wheel_set if wheel_set in WHEEL_SETS else None,
        seed=seed if isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0 else 0,
        slip_pct=float(figures["slip_mean_pct"]), end_error_m=float(figures["end_error_m"]),
        path_length=float(moved), odometry_length=float(believed),
    )


# -- one replay (runs in a worker) ----------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def _read(path: str, size: int, mtime_ns: int) -> RecordingData:
    return read_recording(path)


def replay_point(point: dict[str, Any]) -> dict[str, Any]:
    """Replay one recording on one candidate soil (point: recording path, slope_deg,
    heading_deg, wheel_set, seed, soil (soil_values), key) and return its figures; never
    raises (a failure comes back in `error`). Top-level so worker processes can import it."""
    row: dict[str, Any] = {"key": point["key"], "slip_pct": math.nan, "end_error_m": math.nan,
                           "track_gap_end": math.nan, "error": ""}
    try:
        path = Path(point["recording"])
        stat = path.stat()
        data = _read(str(path), stat.st_size, stat.st_mtime_ns)
        slope = math.radians(point["slope_deg"])
        terrain = InclineTerrain(slope, math.radians(point["heading_deg"])) if slope > 0 else FlatTerrain()
        gap = reality_gap(data, soil=soil_from_mapping(point["soil"]), terrain=terrain,
                          wheel_set=point.get("wheel_set"), soil_seed=int(point.get("seed", 0)))
        figures = compute_metrics(gap.sim)
        row.update(slip_pct=float(figures["slip_mean_pct"]), end_error_m=float(figures["end_error_m"]),
                   track_gap_end=float(gap.metrics["track_gap_end"]))
    except Exception as error:  # the fit reports it; a worker must not die of one bad replay
        row["error"] = f"{type(error).__name__}: {error}"
    return row


# -- the fit --------------------------------------------------------------------------------------
@dataclasses.dataclass
class CalibrationResult:
    """The fit: start and fitted Soil, the fitted names, per parameter its start, fitted value,
    bounds and uncertainty (standard deviation, None when it cannot be estimated), the
    correlation matrix, the runs with their figures before and after, and the optimiser's
    account (status, message, evaluations, simulated runs, cost before / after)."""

    start: Soil
    fitted: Soil
    fit: list[str]
    parameters: list[dict]
    correlation: list[list[float]] | None
    runs: list[dict]
    optimizer: dict
    executor: dict
    wall_time_s: float

    def as_dict(self) -> dict:
        return {
            "start": soil_values(self.start), "fitted": soil_values(self.fitted), "fit": self.fit,
            "parameters": self.parameters, "correlation": self.correlation, "runs": self.runs,
            "optimizer": self.optimizer, "executor": self.executor, "wall_time_s": self.wall_time_s,
        }


def check_fit(start: Soil, fit: Sequence[str]) -> list[str]:
    """The parameter names to fit, checked (CalibrationError names the bad one)."""
    names = [name.strip() for name in fit if name.strip()]
    if not names:
        raise CalibrationError(f"name at least one parameter to fit: some of {', '.join(FITTABLE)}")
    for name in names:
        if name not in FITTABLE:
            raise CalibrationError(f"cannot fit {name!r}: the fittable soil parameters are {', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise CalibrationError(f"a parameter is named twice in {','.join(names)}")
    if not start.deformable:
        raise CalibrationError(
            f"the start soil {start.name!r} is rigid ground: it has no slip model to fit; start from a "
            "deformable soil (tephra, eac1a or a soil file)"
        )
    return names


class _Evaluations:
    """The residuals of candidate soils, each soil's replays run once (cached by its values)."""

    def __init__(self, runs: list[RecordedRun], start: Soil, names: list[str], executor: Executor,
                 progress: Callable[[dict], None] | None, max_evaluations: int) -> None:
        self.runs, self.start, self.names = runs, start, names
        self.executor = executor
        self.progress = progress
        self.max_evaluations = max_evaluations
        self.cache: dict[tuple, list[dict]] = {}
        self.evaluations = 0
        self.simulated = 0
        self.recorded = np.array([[run.slip_pct, run.end_error_m] for run in runs])
        self.scale = np.array([[1.0, 100.0 / run.odometry_length] for run in runs])

    def soil(self, x: np.ndarray) -> Soil:
        return dataclasses.replace(self.start, **{name: float(v) for name, v in zip(self.names, x, strict=False)})

    def rows(self, xs: list[np.ndarray]) -> list[list[dict]]:
        """Each candidate's replay rows (run order), running the ones not cached in one batch."""
        keys = [tuple(float(v) for v in x) for x in xs]
        todo = list(dict.fromkeys(key for key in keys if key not in self.cache))
        points = []
        for k, key in enumerate(todo):
            values = soil_values(self.soil(np.array(key)))
            for i, run in enumerate(self.runs):
                points.append({"key": (k, i), "recording": str(run.path), "slope_deg": run.slope_deg,
                               "heading_deg": run.heading_deg, "wheel_set": run.wheel_set, "seed": run.seed,
                               "soil": values})
        if points:
            done = {}

            def on_done(row: dict) -> None:
                self.simulated += 1
                if self.progress is not None:
                    self.progress({"runs": self.simulated, "evaluations": self.evaluations,
                                   "max_evaluations": self.max_evaluations})

            for row in self.executor.map(replay_point, points, on_done):
                done[tuple(row["key"])] = row
            failed = [row for row in done.values() if row["error"]]
            if failed:
                row = failed[0]
                raise CalibrationError(f"the replay of {self.runs[row['key'][1]].name} failed: {row['error']}")
            for k, key in enumerate(todo):
                self.cache[key] = [done[(k, i)] for i in range(len(self.runs))]
                self.evaluations += 1
        return [self.cache[key] for key in keys]

    def residuals_of(self, rows: list[dict]) -> np.ndarray:
        simulated = np.array([[row["slip_pct"], row["end_error_m"]] for row in rows])
        residual = ((simulated - self.recorded) * self.scale).reshape(-1)
        if not np.all(np.isfinite(residual)):
            raise CalibrationError("a replay gave no slip or end-point error (too short a drive?); see the recordings")
        return residual

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self.residuals_of(self.rows([x])[0])

    def jacobian(self, x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Forward differences, every perturbed soil in one batch; a step that would leave the
        bounds goes the other way."""
        steps = DIFF_STEP * np.maximum(np.abs(x), 0.05 * (upper - lower))
        steps = np.where(x + steps > upper, -steps, steps)
        shifted = []
        for j in range(len(x)):
            xj = x.copy()
            xj[j] += steps[j]
            shifted.append(xj)
        rows = self.rows([x, *shifted])
        base = self.residuals_of(rows[0])
        return np.column_stack([(self.residuals_of(rows[j + 1]) - base) / steps[j] for j in range(len(x))])


def calibrate(
    recordings: Sequence[RecordedRun],
    start: Soil,
    fit: Sequence[str],
    *,
    executor: Executor | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    max_evaluations: int = MAX_EVALUATIONS,
    name: str | None = None,
    progress: Callable[[dict], None] | None = None,
) -> CalibrationResult:
    """Fit the soil parameters `fit` (FITTABLE names) of `start` to the recordings.

    executor: where the replays run (default: this process); bounds: per parameter (low,
    high) in the soil file's units, replacing FITTABLE's; max_evaluations: budget of candidate
    soils replayed (the Jacobian's included; the fit stops at its last full iteration); name:
    the fitted soil's name (default <start>_calibrated); progress(dict): called after each
    simulated run with runs, evaluations, max_evaluations.
    CalibrationError for bad input or a failed replay.
    """
    runs = list(recordings)
    if not runs:
        raise CalibrationError("give at least one recording to calibrate against")
    names = check_fit(start, fit)
    if not (isinstance(max_evaluations, int) and 2 <= max_evaluations <= 1000):
        raise CalibrationError(f"max_evaluations must be an int in [2, 1000], got {max_evaluations!r}")
    limits = {**FITTABLE, **(bounds or {})}
    lower = np.array([limits[n][0] for n in names], dtype=float)
    upper = np.array([limits[n][1] for n in names], dtype=float)
    if not np.all(lower < upper):
        raise CalibrationError(f"bounds must have low < high, got {dict(zip(names, zip(lower, upper, strict=False), strict=False))}")
    for n, low, high in zip(names, lower, upper, strict=False):
        problem = soil_value_problem(n, float(low)) or soil_value_problem(n, float(high))
        if problem is not None:  # every candidate soil must be one the simulator can run
            raise CalibrationError(f"bounds of {n}: {problem}")
    x0 = np.array([float(getattr(start, n)) for n in names])
    inside = np.clip(x0, lower, upper)
    # least_squares needs a strictly feasible start: a start on (or past) a bound moves in by 1 %.
    x_start = np.clip(inside, lower + 0.01 * (upper - lower), upper - 0.01 * (upper - lower))
    own = executor is None
    executor = Executor(1) if own else executor
    started = time.perf_counter()
    evaluations = _Evaluations(runs, start, names, executor, progress, max_evaluations)
    try:
        before_rows = evaluations.rows([x0])[0]
        before = evaluations.residuals_of(before_rows)
        result = least_squares(
            evaluations.residuals, x_start, jac=lambda x: evaluations.jacobian(x, lower, upper),
            bounds=(lower, upper), method="trf", x_scale=upper - lower,
            max_nfev=max(1, (max_evaluations - 1) // (len(names) + 1)),
            xtol=1e-4, ftol=1e-6, gtol=1e-8,
        )
        x = result.x
        after_rows = evaluations.rows([x])[0]
        after = evaluations.residuals_of(after_rows)
        jac = evaluations.jacobian(x, lower, upper)
    finally:
        if own:
            executor.close()
    covariance, correlation = _covariance(jac, after, len(names))
    fitted = dataclasses.replace(
        evaluations.soil(x), name=name or f"{start.name}_calibrated",
        label=f"{start.label}, calibrated on {len(runs)} recording(s)",
        sources=_fitted_sources(start, names, len(runs)),
    )
    parameters = []
    for j, n in enumerate(names):
        sigma = None if covariance is None else float(math.sqrt(max(covariance[j, j], 0.0)))
        unit = NUMBERS[n].unit
        entry = {"name": n, "unit": unit, "start": float(x0[j]), "fitted": float(x[j]), "uncertainty": sigma,
                 "lower": float(lower[j]), "upper": float(upper[j]),
                 "at_bound": bool(np.isclose(x[j], lower[j]) or np.isclose(x[j], upper[j]))}
        if n == "friction_angle":
            entry.update(start_deg=math.degrees(x0[j]), fitted_deg=math.degrees(x[j]),
                         uncertainty_deg=None if sigma is None else math.degrees(sigma))
        parameters.append(entry)
    return CalibrationResult(
        start=start, fitted=fitted, fit=names, parameters=parameters,
        correlation=None if correlation is None else correlation.tolist(),
        runs=[_run_report(run, b, a) for run, b, a in zip(runs, before_rows, after_rows, strict=False)],
        optimizer={
            "method": "scipy.optimize.least_squares, trust-region reflective (trf), bounded; forward-difference "
                      "Jacobian",
            "status": int(result.status), "message": str(result.message), "success": bool(result.success),
            "evaluations": evaluations.evaluations, "runs_simulated": evaluations.simulated,
            "residuals": "per recording: simulated - recorded mean slip [percentage points], and end-point error "
                         "[m] as a percentage of the recorded odometry distance [percentage points]",
            "rms_before_pp": float(np.sqrt(np.mean(before ** 2))), "rms_after_pp": float(np.sqrt(np.mean(after ** 2))),
            "cost_before": float(0.5 * before @ before), "cost_after": float(0.5 * after @ after),
        },
        executor={"kind": executor.kind, "workers": executor.workers},
        wall_time_s=time.perf_counter() - started,
    )


def _covariance(jac: np.ndarray, residual: np.ndarray, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """s^2 (J^T J)^-1 and its correlation matrix; None when there are no spare residuals."""
    m = residual.size
    if m <= n:
        return None, None
    s2 = float(residual @ residual) / (m - n)
    covariance = s2 * np.linalg.pinv(jac.T @ jac)
    sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    correlation = np.where(np.isfinite(correlation), correlation, 0.0)
    np.fill_diagonal(correlation, 1.0)
    return covariance, correlation


def _fitted_sources(start: Soil, names: list[str], count: int) -> dict[str, str]:
    sources = dict(start.sources)
    for n in names:
        sources[n] = f"fitted by archimede calibrate to {count} recording(s), from {start.name}"
    return sources


def _run_report(run: RecordedRun, before: dict, after: dict) -> dict:
    def gap(row: dict) -> dict:
        return {"slip_pct": row["slip_pct"], "end_error_m": row["end_error_m"],
                "slip_gap_pp": row["slip_pct"] - run.slip_pct,
                "end_error_gap_pp": 100.0 * (row["end_error_m"] - run.end_error_m) / run.odometry_length,
                "track_gap_end_m": row["track_gap_end"]}

    return {"recording": run.name, "slope_deg": run.slope_deg, "heading_deg": run.heading_deg,
            "slope_source": run.slope_source, "wheel_set": run.wheel_set, "path_length_m": run.path_length,
            "odometry_length_m": run.odometry_length,
            "recorded": {"slip_pct": run.slip_pct, "end_error_m": run.end_error_m},
            "before": gap(before), "after": gap(after)}
