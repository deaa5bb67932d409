"""`archimede calibrate`: fit the simulated soil to recorded drives (experiments.calibration).

    archimede calibrate RECORDING... --start SOIL --fit NAME,NAME... --out DIR
                        [--workers N | --ray ADDRESS] [--slope DEG] [--name NAME]
                        [--max-evaluations N] [--quiet]

RECORDING: MCAP recordings (the app's sessions, or `archimede scenario ... --record DIR`), or
directories of them. SOIL: a built-in soil or setup name (tephra, eac1a, A, B) or a soil file.
--fit: some of cohesion, friction_angle, shear_modulus, sinkage, rolling_resistance,
contact_friction. --slope: the slope [deg] of the recordings whose metadata does not say it.
Writes fitted_soil.toml, calibration.json and slip_vs_slope.png to DIR
(experiments.calibration_report), shows a progress bar of the simulated runs, and prints one
JSON line (the files, the fitted values, the rms gap before and after).
Exit codes: 0 done, 2 bad input (a recording without slope, truth or motion; a bad soil or
parameter), 3 Ray unavailable.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from experiments.calibration import (
    FITTABLE,
    MAX_EVALUATIONS,
    CalibrationError,
    calibrate,
    recorded_run,
)
from experiments.calibration_report import write_calibration
from experiments.executor import Executor, RayUnavailable
from sim.soil_file import load_soil_file
from sim.soils import GROUNDS, Soil, resolve_ground

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_RAY = 0, 2, 3


def start_soil(text: str) -> tuple[Soil, str | None]:
    """The start soil and its wheel set (a setup's, else None) from a name or a soil file path."""
    if text in GROUNDS:
        soil, wheel_set = resolve_ground(text)
        return soil, wheel_set if text in ("A", "B") else None
    path = Path(text)
    if path.suffix == ".toml" or path.exists():
        return load_soil_file(path), None
    raise CalibrationError(f"--start must be one of {', '.join(GROUNDS)} or a soil file (.toml), got {text!r}")


def recording_paths(items: list[Path]) -> list[Path]:
    """The recordings named, directories expanded to their *.mcap files (sorted)."""
    paths = []
    for item in items:
        if item.is_dir():
            found = sorted(item.glob("*.mcap"))
            if not found:
                raise CalibrationError(f"directory {item} holds no *.mcap recordings")
            paths.extend(found)
        else:
            paths.append(item)
    return paths


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="archimede calibrate",
                                     description="Fit the simulated soil's parameters to recorded drives.")
    parser.add_argument("recordings", nargs="+", type=Path, metavar="RECORDING",
                        help="MCAP recordings, or directories of them")
    deformable = [g for g in GROUNDS if resolve_ground(g)[0].deformable]
    parser.add_argument("--start", required=True, help=f"start soil: {', '.join(deformable)} or a soil file (.toml)")
    parser.add_argument("--fit", required=True, help=f"comma-separated parameters to fit: {', '.join(FITTABLE)}")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, help="local worker processes (default 1: this process)")
    where.add_argument("--ray", metavar="ADDRESS", default=None, help="run the replays on the Ray cluster at ADDRESS")
    parser.add_argument("--slope", type=float, default=None,
                        help="slope [deg] of the recordings whose metadata does not say it")
    parser.add_argument("--name", default=None, help="name of the fitted soil (default START_calibrated)")
    parser.add_argument("--max-evaluations", type=int, default=MAX_EVALUATIONS,
                        help=f"budget of candidate soils to replay, the Jacobian's included (default {MAX_EVALUATIONS})")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `archimede calibrate`; returns the exit code."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)

    try:
        if args.workers is not None and args.workers < 1:
            raise CalibrationError(f"--workers must be >= 1, got {args.workers}")
        start, setup_wheels = start_soil(args.start)
        runs = [recorded_run(path, args.slope) for path in recording_paths(args.recordings)]
        if setup_wheels is not None:
            wrong = [run.name for run in runs if run.wheel_set not in (None, setup_wheels)]
            if wrong:
                raise CalibrationError(f"setup {args.start} has {setup_wheels}, but {', '.join(wrong)} were driven "
                                       "with other wheels; start from the bare soil name instead")
        bar = tqdm(total=None, unit="run", disable=args.quiet, file=sys.stderr, dynamic_ncols=True)

        def progress(event: dict) -> None:
            bar.set_postfix_str(f"soil {event['evaluations'] + 1} of at most {event['max_evaluations']}", refresh=False)
            bar.update(1)

        try:
            with Executor(args.workers or 1, args.ray) as executor:
                result = calibrate(runs, start, args.fit.split(","), executor=executor, name=args.name,
                                   max_evaluations=args.max_evaluations, progress=progress)
        finally:
            bar.close()
    except RayUnavailable as error:
        print(f"archimede calibrate: error: {error}", file=sys.stderr)
        return EXIT_NO_RAY
    except ValueError as error:  # CalibrationError, SoilFileError
        print(f"archimede calibrate: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    files = write_calibration(result, args.out)
    print(json.dumps({
        "files": [str(f) for f in files],
        "fitted": {p["name"]: p["fitted"] for p in result.parameters},
        "uncertainty": {p["name"]: p["uncertainty"] for p in result.parameters},
        "rms_gap_before_pp": round(result.optimizer["rms_before_pp"], 4),
        "rms_gap_after_pp": round(result.optimizer["rms_after_pp"], 4),
        "evaluations": result.optimizer["evaluations"], "runs_simulated": result.optimizer["runs_simulated"],
        "wall_time_s": round(result.wall_time_s, 3),
    }))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
