"""`archimede scenario ...`: run the paper's experiments in simulation and write reports.

    archimede scenario NAME [--soil S ...] [--soil-file FILE ...] [--wheel-speed W ...] [--slope DEG]
                            [--mode M] [--wheel-set low_grousers|high_grousers] [--out DIR] [--record DIR]
    archimede scenario all

NAME: crab_line, quarter_circle, s_path, square (flat paths), uphill (one incline run, needs
--slope), slip (the uphill sweep over 5/10/15/20 deg, two wheel speeds, setups A and B), all
(the four flat paths and the slip sweep), list (the names). Writes CSV, JSON and PNG files to
--out (default ./reports) and a summary.json of everything run; prints one line per run.
--soil-file FILE runs on the soil of a soil file (sim.soil_file; `archimede soil show NAME`
prints a built-in one), beside or instead of --soil. --record DIR also writes each run as an
MCAP recording in the app's format (experiments.scenario_recording), named as its report files.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from description.robot import WHEEL_SETS
from experiments import scenario_report
from experiments.output import write_json
from experiments.scenario_recording import write_scenario_recording
from experiments.scenarios import (
    FLAT_PATHS,
    SLIP_SLOPES_DEG,
    SLIP_WHEEL_SPEEDS,
    UPHILL_DURATION,
    run_scenario,
    run_slip_sweep,
)
from sim.sensors import SensorConfig
from sim.soil_file import load_soil_file

NAMES = FLAT_PATHS + ("uphill", "slip", "all", "list")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="archimede scenario", description="Run the Archimede paper's experiments in the PyBullet simulation."
    )
    parser.add_argument("name", choices=NAMES, help="scenario to run")
    parser.add_argument(
        "--soil", action="append", default=None,
        help="hard, A (tephra, low grousers), B (EAC-1A, high grousers), tephra, eac1a; repeat for several "
        "(flat paths default hard; slip defaults to A and B)",
    )
    parser.add_argument(
        "--soil-file", type=Path, action="append", default=None, metavar="FILE",
        help="a soil file (TOML, see `archimede soil show tephra`), repeatable; runs beside the --soil names",
    )
    parser.add_argument(
        "--wheel-speed", type=float, action="append", default=None,
        help="drive-wheel speed [rad/s], repeatable (flat paths default 2.5; slip defaults to 1.5 and 3.0)",
    )
    parser.add_argument("--slope", type=float, action="append", default=None, help="slope [deg] for uphill/slip, repeatable")
    parser.add_argument("--heading", type=float, default=0.0, help="uphill direction of the incline [deg], CCW from +x")
    parser.add_argument("--duration", type=float, default=UPHILL_DURATION, help="uphill driving time per run [s]")
    parser.add_argument("--length-scale", type=float, default=1.0, help="shorten the flat paths by this factor (0..1]")
    parser.add_argument(
        "--mode", default=None,
        help="drive mode of every leg (e.g. general_ackermann for quarter_circle, parallel for uphill); "
        "default: each path's own",
    )
    parser.add_argument(
        "--wheel-set", default=None, choices=WHEEL_SETS,
        help="wheels for the soils that do not fix them (hard, tephra, eac1a); default: the soil's",
    )
    parser.add_argument("--noise", action="store_true", help="add encoder noise (steer 2 mrad, wheel 2 mrad)")
    parser.add_argument("--out", type=Path, default=Path("reports"), help="output directory (default ./reports)")
    parser.add_argument("--record", type=Path, default=None, metavar="DIR",
                        help="also write each run as an MCAP recording (the app's format) into DIR")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _progress(total: int, quiet: bool, unit: str):
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, disable=quiet, file=sys.stderr, leave=False)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code (0 ok, 2 bad arguments)."""
    args = _parser().parse_args(argv)
    if args.name == "list":
        print("\n".join(n for n in NAMES if n != "list"))
        return 0
    sensors = SensorConfig(steer_noise=0.002, wheel_noise=0.002) if args.noise else SensorConfig()
    started = time.perf_counter()
    summary: dict = {"runs": [], "slip": None}
    try:
        soil_files = [load_soil_file(path) for path in args.soil_file or []]
        record = args.record is not None

        def recorded(result, stem: str) -> None:
            if record:
                write_scenario_recording(result, args.record, _safe(stem))

        if args.name in FLAT_PATHS + ("uphill", "all"):
            names = FLAT_PATHS if args.name == "all" else (args.name,)
            soils = (args.soil or ([] if soil_files else ["hard"])) + soil_files
            speeds = args.wheel_speed or [None]
            slopes = args.slope or [None]
            if args.name == "uphill" and args.slope is None:
                raise ValueError("uphill needs --slope DEG (0..30)")
            jobs = [
                (name, soil, speed, slope if name == "uphill" else None)
                for name in names for soil in soils for speed in speeds
                for slope in (slopes if name == "uphill" else [None])
            ]
            bar = _progress(len(jobs), args.quiet, "run")
            for name, soil, speed, slope in jobs:
                soil_name = soil if isinstance(soil, str) else soil.name
                bar.set_description(f"{name} {soil_name}")
                result = run_scenario(
                    name, soil=soil, wheel_speed=speed, slope_deg=slope, heading_deg=args.heading, sensors=sensors,
                    length_scale=args.length_scale, duration=args.duration, mode=args.mode, wheel_set=args.wheel_set,
                    keep_ticks=record,
                )
                stem = f"{name}_{soil_name}" + (f"_{slope:g}deg" if slope is not None else "") + (
                    f"_{speed:g}rads" if speed is not None else ""
                ) + (f"_{args.mode}" if args.mode else "") + (f"_{args.wheel_set}" if args.wheel_set else "")
                files = scenario_report.write_scenario(args.out, result, stem=stem)
                recorded(result, stem)
                summary["runs"].append({**result.summary(), "files": [f.name for f in files]})
                bar.update(1)
                _print_run(result)
            bar.close()
        if args.name in ("slip", "all"):
            setups = ((args.soil or []) + soil_files if args.name == "slip" else []) or ["A", "B"]
            speeds = args.wheel_speed or list(SLIP_WHEEL_SPEEDS)
            slopes = args.slope or list(SLIP_SLOPES_DEG)
            bar = _progress(len(setups) * len(speeds) * len(slopes), args.quiet, "run")

            def tick(result) -> None:
                slope = result.config["terrain"]["slope_deg"]
                bar.set_description(f"slip {result.config['soil']} {slope:.0f} deg")
                bar.update(1)
                recorded(result, f"slip_{result.config['soil']}_{slope:g}deg_{result.config['wheel_speed']:g}rads")

            sweep = run_slip_sweep(
                setups, slopes, speeds, duration=args.duration, sensors=sensors, mode=args.mode,
                wheel_set=args.wheel_set, on_run=tick, keep_ticks=record,
            )
            bar.close()
            files = scenario_report.write_sweep(args.out, sweep)
            summary["slip"] = {**sweep.summary(), "files": [f.name for f in files]}
            _print_sweep(sweep)
    except ValueError as error:
        print(f"archimede scenario: error: {error}", file=sys.stderr)
        return 2
    summary["wall_time_s"] = time.perf_counter() - started
    write_json(args.out / "summary.json", summary)
    print(f"wrote {args.out}/ in {summary['wall_time_s']:.1f} s")
    return 0


def _safe(stem: str) -> str:
    """A stem as a recording name takes it: characters other than letters, digits, '.', '_' and
    '-' become '_'."""
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in stem)


def _print_run(result) -> None:
    m, c = result.metrics, result.config
    print(
        f"{result.name:15s} {c['soil']:6s} length {m['path_length']:6.3f} m  end error {m['end_error_m'] * 100:6.2f} cm "
        f"({m['end_error_pct']:5.2f} %)  deviation rms {m['deviation_rms'] * 100:5.2f} cm max "
        f"{m['deviation_max'] * 100:5.2f} cm  slip {m['slip_median_pct']:5.1f} % (IQR {m['slip_iqr_pct']:.1f})"
    )


def _print_sweep(sweep) -> None:
    for row in sweep.table:
        print(
            f"slip {row['setup']:6s} {row['slope_deg']:4.0f} deg  {row['wheel_speed']:4.1f} rad/s  "
            f"median {row['slip_median_pct']:5.1f} %  IQR {row['slip_iqr_pct']:4.1f}"
        )


if __name__ == "__main__":
    sys.exit(main())
