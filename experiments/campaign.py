"""Campaigns: sweep scenario parameters as a batch of simulation runs.

    archimede campaign SPEC [--workers N] [--ray ADDRESS] [--out DIR] [--quiet] [--dry-run]

SPEC is a TOML file:

    [campaign]
    name = "slope_sweep"          # names the output directory
    scenario = "uphill"           # experiments.scenarios name (or sweep it as an axis)
    repeats = 1                   # runs per point; a run's `repeat` seeds its sensor noise

    [fixed]                       # parameters every run gets
    duration = 6.0

    [axes]                        # swept: the runs are the Cartesian product, in this order
    slope_deg = [5, 10, 15, 20]
    wheel_speed = [1.5, 3.0]
    soil = ["A", "B"]

Parameters (fixed or swept): scenario, slope_deg [deg], heading_deg [deg], wheel_speed
[rad/s], soil ("hard", "A", "B", "tephra", "eac1a") or soil_file (a soil file, sim.soil_file;
a relative path is from the working directory; `--soil-file FILE` sets it for every run; the
soil's values travel with each run, so Ray nodes need no copy of the file), duration [s], length_scale [-],
solver_iterations [-], steer_noise [rad], wheel_noise [rad], and mode (drive mode) and
wheel_set, which need an experiments.scenarios.run_scenario that takes them.

Each run is experiments.scenarios.run_scenario; its figures of merit come from experiments.runs
(compute_metrics, built on experiments.metrics). Runs go to local worker processes
(concurrent.futures.ProcessPoolExecutor, spawn) by default, or to a Ray cluster with --ray
ADDRESS (needs the `ray` package and the project installed on the cluster's nodes), through
experiments.executor.Executor (which experiments.calibration uses for its fits too). Output in
--out: results.csv and results.json (one row per run: parameters, metrics, wall time, worker,
error) and plots (slip.png: slip median and IQR against slope; end_error.png).
Exit codes: 0 all runs ok, 1 some runs failed, 2 bad spec or arguments, 3 Ray unavailable.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import itertools
import json
import math
import os
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from description.robot import WHEEL_SETS
from experiments.executor import Executor, RayUnavailable
from experiments.output import figure, save, write_csv, write_json, write_rows
from experiments.runs import RunSeries, compute_metrics, series_columns
from experiments.scenarios import SCENARIO_NAMES, run_scenario
from kinematics import check_mode
from sim.sensors import SensorConfig
from sim.soil_file import load_soil_file, soil_from_mapping, soil_values
from sim.soils import GROUNDS, resolve_ground

#: Where the example specs live (experiments/specs/*.toml, shipped with the package).
SPECS_DIR = Path(__file__).parent / "specs"
#: Exit codes of main().
EXIT_OK, EXIT_FAILED_RUNS, EXIT_BAD_INPUT, EXIT_NO_RAY = 0, 1, 2, 3

#: Parameter -> (accepted Python types, unit/description). Order is the table's column order.
PARAMETERS: dict[str, tuple[tuple[type, ...], str]] = {
    "scenario": ((str,), "experiments.scenarios name"),
    "slope_deg": ((int, float), "incline slope [deg]"),
    "heading_deg": ((int, float), "uphill direction [deg]"),
    "wheel_speed": ((int, float), "drive-wheel speed [rad/s]"),
    "soil": ((str,), ", ".join(GROUNDS)),
    "soil_file": ((str,), "soil file (TOML), instead of soil"),
    "mode": ((str,), "drive mode (kinematics.DRIVE_MODES)"),
    "wheel_set": ((str,), " or ".join(WHEEL_SETS)),
    "duration": ((int, float), "uphill driving time [s]"),
    "length_scale": ((int, float), "flat-path length factor [-]"),
    "solver_iterations": ((int,), "PyBullet solver iterations [-]"),
    "steer_noise": ((int, float), "steering-encoder noise std [rad]"),
    "wheel_noise": ((int, float), "wheel-encoder noise std [rad]"),
}
#: Parameters handed to run_scenario under their own name (the rest are mapped in run_point).
_DIRECT = ("slope_deg", "heading_deg", "wheel_speed", "soil", "mode", "wheel_set", "duration", "length_scale",
           "solver_iterations")
#: Figures of merit copied into each row (flat metrics from experiments.runs.compute_metrics).
ROW_METRICS = ("path_length", "end_error_m", "end_error_pct", "heading_error_deg", "deviation_rms", "deviation_max",
               "slip_median_pct", "slip_q1_pct", "slip_q3_pct", "slip_iqr_pct", "slip_mean_pct", "slip_samples",
               "duration_s")


class SpecError(ValueError):
    """The campaign spec is not valid; the message names the key and the fix."""


@dataclasses.dataclass(frozen=True)
class CampaignSpec:
    """A parsed spec: name, fixed parameters, swept axes (name -> values, in sweep order), repeats."""

    name: str
    fixed: dict[str, Any]
    axes: dict[str, list[Any]]
    repeats: int = 1
    description: str = ""
    source: str | None = None

    def points(self) -> list[dict[str, Any]]:
        """Every run's parameters: the Cartesian product of the axes (the first axis varies
        slowest), times the repeats; each with its `run` index and `repeat`."""
        names = list(self.axes)
        out = []
        for values in itertools.product(*(self.axes[name] for name in names)):
            for repeat in range(self.repeats):
                point = {**self.fixed, **dict(zip(names, values, strict=False)), "repeat": repeat}
                point["run"] = len(out)
                out.append(point)
        return out

    def as_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "fixed": self.fixed, "axes": self.axes,
                "repeats": self.repeats, "source": self.source}


def _check_value(name: str, value: Any, where: str) -> Any:
    if name not in PARAMETERS:
        raise SpecError(f"unknown parameter {name!r} in {where}; expected one of {', '.join(PARAMETERS)}")
    types, description = PARAMETERS[name]
    if isinstance(value, bool) or not isinstance(value, types):
        raise SpecError(f"{where}.{name} must be {description} ({' or '.join(t.__name__ for t in types)}), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(f"{where}.{name} must be finite, got {value!r}")
    return float(value) if float in types and not isinstance(value, str) else value


def _scenario_parameters() -> set[str]:
    return set(inspect.signature(run_scenario).parameters)


def _check_semantics(spec: CampaignSpec) -> None:
    """Names the simulator knows (scenario, soil, mode, wheel set) and keywords it takes."""
    values: dict[str, list[Any]] = {name: [value] for name, value in spec.fixed.items()}
    for name, axis in spec.axes.items():
        values.setdefault(name, []).extend(axis)
    if "scenario" not in values:
        raise SpecError(f"the spec names no scenario: set [campaign] scenario = one of {', '.join(SCENARIO_NAMES)}")
    for scenario in values["scenario"]:
        if scenario not in SCENARIO_NAMES:
            raise SpecError(f"unknown scenario {scenario!r}; expected one of {', '.join(SCENARIO_NAMES)}")
    for soil in values.get("soil", []):
        try:
            resolve_ground(soil, None)
        except ValueError as error:
            raise SpecError(f"soil {soil!r}: {error}") from None
    if "soil" in values and "soil_file" in values:
        raise SpecError("the spec sets both soil and soil_file; a run has one ground: keep one of them")
    for path in values.get("soil_file", []):
        try:
            load_soil_file(path)
        except ValueError as error:
            raise SpecError(str(error)) from None
    for mode in values.get("mode", []):
        try:
            check_mode(mode)
        except ValueError as error:
            raise SpecError(str(error)) from None
    for wheel_set in values.get("wheel_set", []):
        if wheel_set not in WHEEL_SETS:
            raise SpecError(f"wheel_set must be {' or '.join(WHEEL_SETS)}, got {wheel_set!r}")
    accepted = _scenario_parameters()
    for name in ("mode", "wheel_set"):
        if name in values and name not in accepted:
            raise SpecError(
                f"the spec sets {name!r}, but this simulator's experiments.scenarios.run_scenario takes no {name!r} "
                f"parameter yet; remove it from the spec"
            )


def parse_spec(text: str, source: str | None = None) -> CampaignSpec:
    """Parse and check a TOML spec (see the module docstring). SpecError names what is wrong."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{source or 'spec'} is not valid TOML: {error}") from None
    unknown = set(data) - {"campaign", "fixed", "axes"}
    if unknown:
        raise SpecError(f"unknown table(s) {sorted(unknown)} in {source or 'spec'}; expected [campaign], [fixed], [axes]")
    head = data.get("campaign", {})
    if not isinstance(head, dict):
        raise SpecError("[campaign] must be a table")
    extra = set(head) - {"name", "description", "scenario", "repeats"}
    if extra:
        raise SpecError(f"unknown key(s) {sorted(extra)} in [campaign]; expected name, description, scenario, repeats")
    name = head.get("name", Path(source).stem if source else "campaign")
    if not (isinstance(name, str) and name and all(c.isalnum() or c in "._-" for c in name)):
        raise SpecError(f"[campaign] name must be letters, digits, '.', '_' or '-', got {name!r}")
    repeats = head.get("repeats", 1)
    if isinstance(repeats, bool) or not isinstance(repeats, int) or not 1 <= repeats <= 1000:
        raise SpecError(f"[campaign] repeats must be an int in [1, 1000], got {repeats!r}")
    fixed: dict[str, Any] = {}
    if "scenario" in head:
        fixed["scenario"] = _check_value("scenario", head["scenario"], "campaign")
    for key, value in data.get("fixed", {}).items():
        fixed[key] = _check_value(key, value, "fixed")
    axes: dict[str, list[Any]] = {}
    for key, values in data.get("axes", {}).items():
        if not isinstance(values, list) or not values:
            raise SpecError(f"axes.{key} must be a non-empty list of values, got {values!r}")
        if key in fixed:
            raise SpecError(f"{key!r} is both fixed and swept; keep it in one of [fixed] or [axes]")
        checked = [_check_value(key, v, "axes") for v in values]
        if len(set(map(repr, checked))) != len(checked):
            raise SpecError(f"axes.{key} repeats a value: {values!r}")
        axes[key] = checked
    spec = CampaignSpec(name=name, fixed=fixed, axes=axes, repeats=repeats,
                        description=str(head.get("description", "")), source=source)
    _check_semantics(spec)
    return spec


def with_soil_file(spec: CampaignSpec, soil_file: str) -> CampaignSpec:
    """The spec with every run on the soil of `soil_file` (SpecError if the spec names a soil)."""
    if "soil" in spec.fixed or "soil" in spec.axes or "soil_file" in spec.axes:
        raise SpecError(f"--soil-file sets the soil of every run, but the spec {spec.name} names its soil(s) "
                        "itself; remove soil from the spec or leave out --soil-file")
    changed = dataclasses.replace(spec, fixed={**spec.fixed, "soil_file": _check_value("soil_file", soil_file, "--soil-file")})
    _check_semantics(changed)
    return changed


def load_spec(path: Path | str) -> CampaignSpec:
    """Read a spec file; a bare name ("slope_sweep") is looked up in experiments/specs/."""
    path = Path(path)
    if not path.is_file() and not path.suffix and (SPECS_DIR / f"{path.name}.toml").is_file():
        path = SPECS_DIR / f"{path.name}.toml"
    if not path.is_file():
        shipped = ", ".join(p.stem for p in sorted(SPECS_DIR.glob("*.toml")))
        raise SpecError(f"no campaign spec at {path}; pass a TOML file or one of the shipped specs: {shipped}")
    return parse_spec(path.read_text(), source=str(path))


# -- one run ------------------------------------------------------------------------------------
def run_point(point: dict[str, Any]) -> dict[str, Any]:
    """Run one campaign point in this process and return its table row (never raises: a
    failing run comes back with its `error`). Top-level so worker processes can import it."""
    started = time.perf_counter()
    row: dict[str, Any] = {k: v for k, v in point.items() if not k.startswith("_")}
    row.update({name: math.nan for name in ROW_METRICS})
    row.update(resteers=None, timed_out=None, error="", worker_pid=os.getpid(), wall_time_s=math.nan)
    try:
        kwargs = {name: point[name] for name in _DIRECT if name in point}
        if "_soil" in point:
            kwargs["soil"] = soil_from_mapping(point["_soil"], point.get("soil_file", "<soil>"))
        if "solver_iterations" in kwargs:
            kwargs["solver_iterations"] = int(kwargs["solver_iterations"])
        if "steer_noise" in point or "wheel_noise" in point:
            kwargs["sensors"] = SensorConfig(
                steer_noise=float(point.get("steer_noise", 0.0)), wheel_noise=float(point.get("wheel_noise", 0.0)),
                seed=int(point.get("repeat", 0)),
            )
        result = run_scenario(point["scenario"], **kwargs)
        figures = compute_metrics(RunSeries.from_scenario(result))
        for name in ROW_METRICS:
            key = "duration" if name == "duration_s" else name
            row[name] = figures.get(key, math.nan)
        row["resteers"] = result.metrics.get("resteers")
        row["timed_out"] = result.metrics.get("timed_out")
        row["soil_name"] = result.config.get("soil_name")
        row["wheel_set_used"] = result.config.get("wheel_set")
        series_dir = point.get("_series_dir")
        if series_dir:
            write_csv(Path(series_dir) / f"run{point['run']:04d}.csv", series_columns(RunSeries.from_scenario(result)))
    except Exception as error:  # one bad run must not end the campaign; its row says why
        row["error"] = f"{type(error).__name__}: {error}"
    row["wall_time_s"] = time.perf_counter() - started
    return row


# -- running ------------------------------------------------------------------------------------
@dataclasses.dataclass
class CampaignResult:
    """rows: one per run, ordered by run index; executor: "local" or "ray"; workers used."""

    spec: CampaignSpec
    rows: list[dict[str, Any]]
    wall_time_s: float
    executor: str
    workers: int

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [row for row in self.rows if row.get("error")]


def _progress(total: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="run", disable=quiet, file=sys.stderr, dynamic_ncols=True)


def run_campaign(
    spec: CampaignSpec,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    quiet: bool = True,
    series_dir: Path | None = None,
) -> CampaignResult:
    """Run every point of the spec. workers: local processes (default: the CPU count; 1 runs
    in this process); ray_address: run on that Ray cluster instead. RayUnavailable when Ray
    is asked for and cannot be used."""
    points = spec.points()
    soils: dict[str, dict] = {}
    for point in points:
        if "soil_file" in point:
            if point["soil_file"] not in soils:
                try:
                    soils[point["soil_file"]] = soil_values(load_soil_file(point["soil_file"]))
                except ValueError as error:
                    raise SpecError(str(error)) from None
            point["_soil"] = soils[point["soil_file"]]
    if series_dir is not None:
        series_dir.mkdir(parents=True, exist_ok=True)
        for point in points:
            point["_series_dir"] = str(series_dir)
    if workers is None:
        workers = max(1, min(os.cpu_count() or 1, len(points)))
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    started = time.perf_counter()
    bar = _progress(len(points), quiet)

    def on_done(row: dict) -> None:
        bar.set_postfix_str(_describe(row), refresh=False)
        bar.update(1)

    try:
        with Executor(workers, ray_address) as executor:
            rows = executor.map(run_point, points, on_done)
            used, kind = executor.workers, executor.kind
    finally:
        bar.close()
    rows.sort(key=lambda row: row["run"])
    return CampaignResult(spec=spec, rows=rows, wall_time_s=time.perf_counter() - started, executor=kind,
                          workers=used)


def _describe(row: dict) -> str:
    keys = [k for k in ("scenario", "soil", "slope_deg", "wheel_speed", "mode") if k in row]
    text = " ".join(f"{row[k]:g}" if isinstance(row[k], float) else str(row[k]) for k in keys)
    return f"{text} {'FAILED' if row.get('error') else 'ok'}"


# -- output -------------------------------------------------------------------------------------
def write_results(out_dir: Path, result: CampaignResult) -> list[Path]:
    """results.csv, results.json and the plots in out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [
        write_rows(out_dir / "results.csv", result.rows),
        write_json(
            out_dir / "results.json",
            {"campaign": result.spec.as_dict(), "executor": result.executor, "workers": result.workers,
             "wall_time_s": result.wall_time_s, "runs": len(result.rows), "failed": len(result.failed),
             "rows": result.rows},
        ),
    ]
    ok = [row for row in result.rows if not row.get("error")]
    numeric_axes = [name for name, values in result.spec.axes.items()
                    if len(values) > 1 and all(isinstance(v, (int, float)) for v in values)]
    if ok and "slope_deg" in result.spec.axes and any(math.isfinite(r["slip_median_pct"]) for r in ok):
        files.append(plot_against(out_dir / "slip.png", result, ok, "slope_deg", "slip_median_pct",
                                  ("slip_q1_pct", "slip_q3_pct"), "slip [%] (median, IQR)"))
    if ok and numeric_axes and any(math.isfinite(r["end_error_pct"]) for r in ok):
        files.append(plot_against(out_dir / "end_error.png", result, ok, numeric_axes[0], "end_error_pct", None,
                                  "odometry end-point error [% of path]"))
    return files


def plot_against(path: Path, result: CampaignResult, rows: list[dict], x_axis: str, metric: str,
                 band: tuple[str, str] | None, ylabel: str) -> Path:
    """metric against x_axis, one line per combination of the other axes (repeats averaged),
    with error bars from the band columns (low, high)."""
    others = [name for name in result.spec.axes if name != x_axis]
    groups: dict[tuple, dict[float, list[dict]]] = {}
    for row in rows:
        key = tuple(row.get(name) for name in others)
        groups.setdefault(key, {}).setdefault(float(row[x_axis]), []).append(row)
    fig = figure(7.0, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    offsets = np.linspace(-0.25, 0.25, len(groups)) if len(groups) > 1 else [0.0]
    for offset, (key, by_x) in zip(offsets, sorted(groups.items(), key=lambda kv: repr(kv[0])), strict=False):
        xs = np.array(sorted(by_x))
        ys = np.array([np.nanmean([r[metric] for r in by_x[x]]) for x in xs])
        label = ", ".join(f"{name}={value:g}" if isinstance(value, float) else f"{name}={value}"
                          for name, value in zip(others, key, strict=False)) or metric
        if band is not None:
            low = np.array([np.nanmean([r[band[0]] for r in by_x[x]]) for x in xs])
            high = np.array([np.nanmean([r[band[1]] for r in by_x[x]]) for x in xs])
            ax.errorbar(xs + offset, ys, yerr=[ys - low, high - ys], marker="o", capsize=3, lw=1.4, label=label)
        else:
            ax.plot(xs + offset, ys, marker="o", lw=1.4, label=label)
    ax.set_xlabel(f"{x_axis} ({PARAMETERS[x_axis][1]})")
    ax.set_ylabel(ylabel)
    ax.set_title(f"campaign {result.spec.name}: {metric} against {x_axis}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return save(fig, path)


# -- command line -------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="archimede campaign",
        description="Sweep simulation scenarios over a parameter grid (a TOML spec) and tabulate the figures of merit.",
    )
    parser.add_argument("spec", help="campaign TOML file, or the name of a shipped spec (e.g. slope_sweep)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes (default: CPU count)")
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="run on the Ray cluster at ADDRESS (e.g. 127.0.0.1:6379, or auto) instead of local workers")
    parser.add_argument("--soil-file", default=None, metavar="FILE",
                        help="run every point on the soil of this soil file (TOML; see `archimede soil show tephra`)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default reports/campaigns/NAME)")
    parser.add_argument("--series", action="store_true", help="also write each run's time series (CSV, local runs)")
    parser.add_argument("--dry-run", action="store_true", help="print the runs (JSON lines) and exit")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `archimede campaign`; returns the exit code (see the module docstring)."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse's own exit: 0 for --help, 2 for bad arguments
        return int(exit_.code or 0)
    try:
        if args.workers is not None and args.workers < 1:
            raise SpecError(f"--workers must be >= 1, got {args.workers}")
        spec = load_spec(args.spec)
        if args.soil_file is not None:
            spec = with_soil_file(spec, args.soil_file)
    except (SpecError, OSError) as error:
        print(f"archimede campaign: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    points = spec.points()
    if args.dry_run:
        for point in points:
            print(json.dumps(point, sort_keys=True))
        return EXIT_OK
    out = args.out if args.out is not None else Path("reports") / "campaigns" / spec.name
    try:
        result = run_campaign(spec, workers=args.workers, ray_address=args.ray, quiet=args.quiet,
                              series_dir=(out / "runs") if args.series and args.ray is None else None)
    except RayUnavailable as error:
        print(f"archimede campaign: error: {error}", file=sys.stderr)
        return EXIT_NO_RAY
    files = write_results(out, result)
    for row in result.failed:
        print(f"archimede campaign: run {row['run']} failed: {row['error']}", file=sys.stderr)
    print(json.dumps({"campaign": spec.name, "runs": len(result.rows), "failed": len(result.failed),
                      "executor": result.executor, "workers": result.workers,
                      "wall_time_s": round(result.wall_time_s, 3), "files": [str(f) for f in files]}))
    return EXIT_FAILED_RUNS if result.failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
