"""`archimede bench sim`: headless real-time factors and the wall time of `scenario all`, one JSON line.

Real-time factor = simulated seconds / wall seconds of SimWorld.step while the rover drives
(2.5 rad/s, steering goals changing every second), on flat ground, a 15 deg incline and the
seeded 256 x 256 heightfield; hard ground, and loose soil A where the slip model runs too. Each
runs SimConfig's default solver iterations: SOLVER_ITERATIONS (50) on the planes,
HEIGHTFIELD_SOLVER_ITERATIONS (30) on the heightfield, where more stopped improving the result.
`rtf_backend_flat` is the threaded SimBackend in as-fast-as-possible mode (telemetry published
every 2 steps); `backend_wake_delay_ms_p50` / `_max` is how late another thread of the process
wakes from a 10 ms sleep while that backend runs (waiting for the GIL, which PyBullet holds while
it steps; SimBackend pauses every GIL_SLICE to bound it). Each figure is the best of several repeats, so other load on the machine
inflates it least; the `*_cpu` figures divide by CPU time instead of wall time. Targets (wall
clock): >= 15x flat, >= 8x heightfield; and three ratios to the flat bare world's rate of the same
run (RATIOS): heightfield >= 0.6, loose soil >= 0.85, threaded backend >= 0.8.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import platform
import tempfile
import time

import numpy as np

from backend.interface import WheelCommand
from bench import machine
from description.terrain import FlatTerrain, HeightfieldTerrain, InclineTerrain
from experiments import scenario_cli
from sim.backend import SimBackend
from sim.world import DT, SimConfig, SimWorld

TARGETS = {"rtf_flat": 15.0, "rtf_heightfield": 8.0}
#: What each extra costs, as a real-time factor over the bare flat world's in the same run:
#: (figure, numerator, denominator, target, label).
RATIOS = (
    ("ratio_heightfield_flat", "rtf_heightfield", "rtf_flat", 0.6, "heightfield 256² / flat ground"),
    ("ratio_loose_hard_flat", "rtf_flat_loose", "rtf_flat", 0.85, "loose soil A (slip model) / hard ground, flat"),
    ("ratio_backend_bare_flat", "rtf_backend_flat", "rtf_flat", 0.8, "threaded SimBackend / bare SimWorld, flat"),
)


def _rtf(config: SimConfig, seconds: float, repeat: int) -> tuple[float, float, float]:
    """(best wall-clock real-time factor, best CPU-time one, world build time [s]) over
    `repeat` runs of `seconds` of driving. The CPU figure (simulated seconds per second of this
    thread's CPU time) shows the code's speed even when other work shares the cores."""
    best, best_cpu, build = 0.0, 0.0, math.inf
    steps_per_second = int(round(1.0 / DT))
    for _ in range(repeat):
        started = time.perf_counter()
        with SimWorld(config) as world:
            build = min(build, time.perf_counter() - started)
            elapsed = cpu = 0.0
            for second in range(int(seconds)):
                world.command(np.full(4, 0.15 * (-1) ** second), np.full(4, 2.5))
                t0, c0 = time.perf_counter(), time.thread_time()
                world.step(steps_per_second)
                elapsed += time.perf_counter() - t0
                cpu += time.thread_time() - c0
        best = max(best, int(seconds) / elapsed)
        best_cpu = max(best_cpu, int(seconds) / max(cpu, 1e-9))
    return best, best_cpu, build


def _backend_rtf(seconds: float) -> tuple[float, float, float]:
    """(real-time factor, median and max wake-up delay [ms] of this thread's 10 ms sleeps)."""
    backend = SimBackend(realtime=False, command_timeout=5.0)
    backend.start()
    try:
        command = WheelCommand(np.zeros(4), np.full(4, 2.5), np.array([0.2125, 0.0, 0.0]), "parallel", time.monotonic())
        backend.send(command)
        first = backend.latest()
        started = time.perf_counter()
        delays = []
        while backend.latest().stamp - first.stamp < seconds:
            backend.send(WheelCommand(command.steer, command.wheel_speed, command.twist, command.mode, time.monotonic()))
            t0 = time.perf_counter()
            time.sleep(0.01)
            delays.append(time.perf_counter() - t0 - 0.01)
        rtf = (backend.latest().stamp - first.stamp) / (time.perf_counter() - started)
        return rtf, 1e3 * float(np.median(delays)), 1e3 * float(np.max(delays))
    finally:
        backend.close()


def _scenario_all_wall() -> float:
    with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()):
        started = time.perf_counter()
        code = scenario_cli.main(["all", "--out", out, "--quiet"])
        wall = time.perf_counter() - started
    if code != 0:
        raise RuntimeError(f"scenario all exited {code}")
    return wall


def measure(seconds: float = 10.0, repeat: int = 3, scenarios: bool = True) -> dict:
    result: dict = {"bench": "sim", "python": platform.python_version(), "sim_seconds_per_run": seconds}
    cases = {
        "rtf_flat": SimConfig(terrain=FlatTerrain()),
        "rtf_incline": SimConfig(terrain=InclineTerrain(math.radians(15.0))),
        "rtf_heightfield": SimConfig(terrain=HeightfieldTerrain(seed=0)),
        "rtf_flat_loose": SimConfig(terrain=FlatTerrain(), soil="A"),
        "rtf_incline_loose": SimConfig(terrain=InclineTerrain(math.radians(15.0)), soil="A"),
        "rtf_heightfield_loose": SimConfig(terrain=HeightfieldTerrain(seed=0), soil="A"),
    }
    for name, config in cases.items():
        rtf, rtf_cpu, build = _rtf(config, seconds, repeat)
        result[name] = round(rtf, 1)
        result[f"{name}_cpu"] = round(rtf_cpu, 1)
        if name == "rtf_heightfield":
            result["heightfield_build_s"] = round(build, 3)
    rtf, delay_median, delay_max = _backend_rtf(seconds)
    result["rtf_backend_flat"] = round(rtf, 1)
    result["backend_wake_delay_ms_p50"] = round(delay_median, 2)
    result["backend_wake_delay_ms_max"] = round(delay_max, 2)
    for key, numerator, denominator, _target, _label in RATIOS:
        result[key] = round(result[numerator] / result[denominator], 2)
    if scenarios:
        result["scenario_all_wall_s"] = round(_scenario_all_wall(), 2)
    targets = {**TARGETS, **{key: target for key, _n, _d, target, _label in RATIOS}}
    result["targets"] = targets
    result["meets_targets"] = all(result[key] >= value for key, value in targets.items())
    return result


CASES = (
    ("rtf_flat", "flat ground"),
    ("rtf_incline", "incline 15°"),
    ("rtf_heightfield", "heightfield 256²"),
    ("rtf_flat_loose", "flat ground, loose soil A (slip model on)"),
    ("rtf_incline_loose", "incline 15°, loose soil A"),
    ("rtf_heightfield_loose", "heightfield 256², loose soil A"),
)


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result, for docs/bench.json and the README. A
    real-time factor's cost is in pure-Python calibration iterations per simulated second: a
    rough scale only (PyBullet's stepping is C++; the calibration is the interpreter)."""
    f = machine.figure
    items = []
    for key, label in CASES:
        target = TARGETS.get(key)
        suffix = f" (target ≥ {target:g}×)" if target else ""
        items.append(f(key, f"SimWorld.step, {label}{suffix}", result[key], "× real time", "python_loop", "rate", "simulated s"))
        items.append(f(f"{key}_cpu", "the same per CPU second of the stepping thread", result[f"{key}_cpu"], "× real time"))
    items += [
        f("heightfield_build_s", "heightfield world build", result["heightfield_build_s"], "s", "python_loop", "time", "build"),
        f("rtf_backend_flat", "threaded SimBackend, flat ground, as fast as possible", result["rtf_backend_flat"],
          "× real time", "python_loop", "rate", "simulated s"),
        f("backend_wake_delay_ms_p50", "another thread's wake-up delay while the backend steps, p50",
          result["backend_wake_delay_ms_p50"], "ms"),
        f("backend_wake_delay_ms_max", "the same, max", result["backend_wake_delay_ms_max"], "ms"),
    ]
    for key, _numerator, _denominator, target, label in RATIOS:
        if key in result:
            items.append(f(key, f"{label} (target ≥ {target:g})", result[key], "of the flat rate"))
    if "scenario_all_wall_s" in result:
        items.append(f("scenario_all_wall_s", "`archimede scenario all`, wall time", result["scenario_all_wall_s"], "s",
                       "python_loop", "time", "run"))
    targets = result.get("targets", TARGETS)
    items.append(f("meets_targets", "meets the targets (" + ", ".join(f"{k} ≥ {v:g}" for k, v in targets.items()) + ")",
                   result["meets_targets"], ""))
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench sim", description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--repeat", type=int, default=3, help="repeats per figure (best is kept)")
    parser.add_argument("--no-scenarios", action="store_true", help="skip the `scenario all` wall time")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    if not (args.seconds >= 1 and args.repeat >= 1):
        parser.error("--seconds must be >= 1 and --repeat >= 1")
    settings = {"sim_seconds_per_run": args.seconds, "repeat": args.repeat, "scenarios": not args.no_scenarios}
    return machine.main_for("sim", args, lambda: measure(args.seconds, args.repeat, not args.no_scenarios),
                            figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
