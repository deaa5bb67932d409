"""`archimede bench all`: every bench in one process, one after the other, each with a
calibration measured right before it; with --json PATH (what `make bench` does, into
docs/bench.json) the results, the machine and the calibrations go into that file, from which
`python -m bench.readme` rewrites the README's Performance tables.

The defaults keep the whole run to a few minutes on 2 cores: kinematics as `bench kinematics`,
sim as `bench sim` (10 simulated seconds per run, best of 3, and `scenario all`), latency as
`bench latency` (the driver at 50 Hz alone, then with 30 teleop and 5 viser viewers, 20 s each)
and the analysis case on a 60 s recording, hostile as `bench hostile` (30 s with and without
the flood), page with 5 cold loads and their warm reloads. A
bench that fails is recorded with its error (the file then says the last run of it failed) and
the exit status is 1. A bench this machine cannot run (page without chromium) is skipped with
the reason, and the file keeps its last figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

from bench import machine

NAMES = ("kinematics", "sim", "latency", "hostile", "page")


def _plan(args) -> dict:
    from bench import hostile, kinematics, latency, page, sim

    return {
        "kinematics": (lambda: kinematics.measure(), kinematics.figures,
                       {"mode": "general_ackermann", "policy": "paper", "compare_mode": "outer_ackermann", "repeat": 5}),
        "sim": (lambda: sim.measure(args.sim_seconds, args.sim_repeat, not args.no_scenarios), sim.figures,
                {"sim_seconds_per_run": args.sim_seconds, "repeat": args.sim_repeat, "scenarios": not args.no_scenarios}),
        "latency": (lambda: latency.measure(latency.TELEOP_VIEWERS, latency.VISER_VIEWERS, latency.DRIVE_HZ,
                                            args.latency_seconds, args.analysis_s), latency.figures,
                    {"teleop_viewers": latency.TELEOP_VIEWERS, "viser_viewers": latency.VISER_VIEWERS,
                     "drive_hz": latency.DRIVE_HZ, "seconds_per_case": args.latency_seconds,
                     "analysis_recording_s": args.analysis_s}),
        "hostile": (lambda: hostile.measure(seconds=args.hostile_seconds), hostile.figures,
                    {"viewers": hostile.VIEWERS, "flood_threads": hostile.FLOOD_THREADS, "seconds_per_case": args.hostile_seconds,
                     "presses_per_case": hostile.PRESSES, "drive_hz": hostile.DRIVE_HZ, "load_nice": hostile.LOAD_NICE}),
        "page": (lambda: page.measure(args.page_repeat), page.figures, {"repeat": args.page_repeat}),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench all", description=__doc__)
    parser.add_argument("--only", default=",".join(NAMES), help="comma-separated benches to run")
    parser.add_argument("--sim-seconds", type=float, default=10.0, help="simulated seconds per sim run")
    parser.add_argument("--sim-repeat", type=int, default=3, help="repeats per sim figure")
    parser.add_argument("--no-scenarios", action="store_true", help="skip the `scenario all` wall time")
    parser.add_argument("--latency-seconds", type=float, default=20.0, help="measurement window per latency case [s]")
    parser.add_argument("--analysis-s", type=float, default=60.0, help="recording length of the analysis case; 0 skips it")
    parser.add_argument("--hostile-seconds", type=float, default=30.0, help="measurement window per hostile case [s]")
    parser.add_argument("--page-repeat", type=int, default=5, help="cold page loads (each then reloaded warm)")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    names = [name for name in args.only.split(",") if name]
    unknown = sorted(set(names) - set(NAMES))
    if unknown:
        parser.error(f"unknown bench(es) {', '.join(unknown)}; expected some of {', '.join(NAMES)}")
    if not (args.sim_seconds >= 1 and args.sim_repeat >= 1 and 0 < args.latency_seconds <= 60 and args.page_repeat >= 1
            and 0 < args.hostile_seconds <= 60):
        parser.error("--sim-seconds >= 1, --sim-repeat >= 1, --latency-seconds and --hostile-seconds in (0, 60], "
                     "--page-repeat >= 1")
    if not (args.analysis_s == 0 or 3.0 <= args.analysis_s <= 600):
        parser.error("--analysis-s must be 0 (skip) or in [3, 600] s")

    machine_ = machine.machine()
    plan = _plan(args)
    entries, failed = {}, []
    for name in names:
        measure, figures, settings = plan[name]
        try:
            entries[name] = machine.run(name, measure, figures, settings)
        except machine.Unavailable as reason:
            print(f"bench {name}: skipped: {reason}", file=sys.stderr, flush=True)
            continue
        except Exception as error:  # recorded, not hidden: the file says this bench's last run failed
            traceback.print_exc()
            failed.append(name)
            entries[name] = {"started": machine._now(), "error": f"{type(error).__name__}: {error}", "settings": settings,
                             "calibration": machine.calibration(), "figures": [], "result": None}
        print(json.dumps({"bench": name, **({"error": entries[name]["error"]} if name in failed else entries[name]["result"])}),
              flush=True)
    if args.json and entries:
        machine.merge(Path(args.json), entries, machine_)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
