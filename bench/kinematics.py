"""`archimede bench kinematics`: solve throughput and odometry rate, one JSON line.

Commands are random normal twists (sigma 0.3 m/s, 0.3 m/s, 0.5 rad/s); in general_ackermann
about three quarters of them are inadmissible and go through the projection, the slow path.
Single commands and batches run through the one compiled pipeline (kinematics/kernel.py);
`single_call_batched_path_us` is the same commands passed as (1, 3) batches.
The batched figures are also measured in --compare-mode (outer_ackermann by default).

The baseline is WPILib's SwerveDrive4Kinematics.toSwerveModuleStates (robotpy-wpimath, C++,
the `bench` extra), built with the same wheel positions and timed in the same process,
interleaved with ours, each side taking its next input from a list built before timing (ours
(3,) float arrays): `wpilib_call_us` on a prebuilt ChassisSpeeds, `wpilib_call_with_speeds_us`
building the ChassisSpeeds from the three floats as our call takes them. `single_vs_wpilib` is
our single call over WPILib's (target <= 1); `batched_vs_wpilib_N...` our batched rate over
WPILib's per-call rate (target >= 7). Without robotpy-wpimath these keys are absent and the
bench says so on stderr. Each figure is the median of several repeats (the first solve call,
which may compile, is made before timing).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import timeit

import numpy as np

from bench import machine
from kinematics import POLICIES, Odometry, RoverGeometry, solve

SIGMA = (0.3, 0.3, 0.5)
BATCHES = (10**3, 10**4, 10**5)
#: Batched throughput target: this many times WPILib's per-call rate (issue 12).
TARGET_BATCHED_VS_WPILIB = 7.0
REPEAT = 7


def _median(fn, number: int, repeat: int = REPEAT) -> float:
    """Median seconds per call over `repeat` runs of `number` calls."""
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number


def wpilib_kinematics():
    """(SwerveDrive4Kinematics with the Archimede's wheel positions, ChassisSpeeds), or None
    when robotpy-wpimath (pip install archimede-teleop[bench]) is not installed."""
    try:
        from wpimath.geometry import Translation2d
        from wpimath.kinematics import ChassisSpeeds, SwerveDrive4Kinematics
    except ImportError:
        return None
    wheels = RoverGeometry.archimede().wheel_positions
    return SwerveDrive4Kinematics(*[Translation2d(float(x), float(y)) for x, y in wheels]), ChassisSpeeds


def _batched(mode: str, policy: str, rng, prefix: str, result: dict, wpilib_rate: float | None) -> None:
    sigma = np.array(SIGMA)
    for n in BATCHES:
        batch = rng.normal(size=(n, 3)) * sigma
        seconds = _median(lambda batch=batch: solve(mode, batch, policy=policy), number=max(1, 10**5 // n // 5))
        result[f"{prefix}twists_per_s_N{n}"] = round(n / seconds)
        if wpilib_rate:
            result[f"{prefix}batched_vs_wpilib_N{n}"] = round(n / seconds / wpilib_rate, 2)
        if n == BATCHES[-1]:
            result[f"{prefix}projected_share"] = round(float(1.0 - solve(mode, batch, policy=policy).admissible.mean()), 3)


def measure(mode: str = "general_ackermann", policy: str = "paper", seed: int = 0,
            compare_mode: str | None = "outer_ackermann") -> dict:
    rng = np.random.default_rng(seed)
    sigma = np.array(SIGMA)
    result: dict = {"bench": "kinematics", "mode": mode, "policy": policy, "python": platform.python_version()}
    single = rng.normal(size=(64, 3)) * sigma
    solve(mode, single[0], policy=policy)  # compiles, or loads numba's cache, outside the timing
    rows = iter(range(10**9))
    commands = list(single)  # (3,) arrays made before timing, as WPILib's ChassisSpeeds are
    wpilib = wpilib_kinematics()
    ours_times, wpilib_times, wpilib_speeds_times = [], [], []
    if wpilib is None:
        print("robotpy-wpimath is not installed (pip install -e .[bench]): no WPILib baseline", file=sys.stderr)
    else:
        kinematics, chassis_speeds = wpilib
        speeds = [chassis_speeds(*row) for row in single.tolist()]
        floats = single.tolist()
    for _ in range(REPEAT):  # interleaved, so a burst of load hits both sides alike
        ours_times.append(_median(lambda: solve(mode, commands[next(rows) % 64], policy=policy), number=2000, repeat=1))
        if wpilib is not None:
            wpilib_times.append(_median(lambda: kinematics.toSwerveModuleStates(speeds[next(rows) % 64]), 20000, 1))
            wpilib_speeds_times.append(
                _median(lambda: kinematics.toSwerveModuleStates(chassis_speeds(*floats[next(rows) % 64])), 20000, 1))
    per_call = statistics.median(ours_times)
    result["single_call_us"] = round(per_call * 1e6, 2)
    wpilib_rate = None
    if wpilib is not None:
        wpilib_call = statistics.median(wpilib_times)
        result["wpilib_call_us"] = round(wpilib_call * 1e6, 3)
        result["wpilib_call_with_speeds_us"] = round(statistics.median(wpilib_speeds_times) * 1e6, 3)
        result["wpilib_calls_per_s"] = round(1.0 / wpilib_call)
        result["single_vs_wpilib"] = round(per_call / wpilib_call, 2)
        wpilib_rate = 1.0 / wpilib_call
    as_batches = single[:, None, :]
    per_call_batched = _median(lambda: solve(mode, as_batches[next(rows) % 64], policy=policy), number=2000)
    result["single_call_batched_path_us"] = round(per_call_batched * 1e6, 2)
    result["single_path_speedup"] = round(per_call_batched / per_call, 1)
    admissible_cmd = np.array([0.2, 0.0, 0.05])
    result["single_call_admissible_us"] = round(_median(lambda: solve(mode, admissible_cmd, policy=policy), 2000) * 1e6, 2)
    _batched(mode, policy, rng, "", result, wpilib_rate)
    if compare_mode:
        result["compare_mode"] = compare_mode
        _batched(compare_mode, policy, rng, "compare_", result, wpilib_rate)
    odometry = Odometry()
    steer = solve("symmetric_ackermann", [0.2, 0.0, 0.1]).steer[0]
    angle = np.zeros(4)
    step = np.full(4, 0.01)

    def one_update():
        nonlocal angle
        angle = angle + step
        odometry.update(steer, angle)

    result["odometry_updates_per_s"] = round(1.0 / _median(one_update, number=5000))
    return result


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result, for docs/bench.json and the README."""
    mode, f = result["mode"], machine.figure
    items = [
        f("single_call_us", f"single `solve` call, {mode}, random commands", result["single_call_us"],
          "µs", "python_loop", "time", "call"),
    ]
    if "wpilib_call_us" in result:
        items += [
            f("wpilib_call_us", "WPILib `SwerveDrive4Kinematics.toSwerveModuleStates` per call, same process",
              result["wpilib_call_us"], "µs", "python_loop", "time", "call"),
            f("single_vs_wpilib", "single `solve` call over WPILib's per call (target ≤ 1)", result["single_vs_wpilib"], "×"),
        ]
    items += [
        f("single_call_admissible_us", f"single `solve` call, {mode}, admissible command",
          result["single_call_admissible_us"], "µs", "python_loop", "time", "call"),
        f("single_call_batched_path_us", "the same random commands one at a time as (1, 3) batches",
          result["single_call_batched_path_us"], "µs", "numpy_small", "time", "call"),
    ]
    for prefix, name in (("", mode), ("compare_", result.get("compare_mode"))):
        if f"{prefix}twists_per_s_N{BATCHES[0]}" not in result:
            continue
        projected = result.get(f"{prefix}projected_share")
        for n in BATCHES:
            if f"{prefix}twists_per_s_N{n}" not in result:
                continue  # an older result without this N
            notes = [f"{projected:.0%} projected"] if projected is not None else []
            ratio = result.get(f"{prefix}batched_vs_wpilib_N{n}")
            if ratio is not None:
                notes.append(f"{ratio:g}× WPILib's per-call rate, target ≥ {TARGET_BATCHED_VS_WPILIB:g}×")
            exponent = {10**3: "³", 10**4: "⁴", 10**5: "⁵"}[n]
            label = f"batched `solve`, N = 10{exponent}, {name}" + (f" ({', '.join(notes)})" if notes else "")
            items.append(f(f"{prefix}twists_per_s_N{n}", label, result[f"{prefix}twists_per_s_N{n}"], "twists/s",
                           "numpy_small", "rate", "twist"))
    items.append(f("odometry_updates_per_s", "odometry updates", result["odometry_updates_per_s"], "updates/s",
                   "numpy_small", "rate", "update"))
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench kinematics", description=__doc__)
    parser.add_argument("--mode", default="general_ackermann")
    parser.add_argument("--policy", default="paper", choices=POLICIES)
    parser.add_argument("--compare-mode", default="outer_ackermann", help="second mode for the batched figures ('' skips)")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    settings = {"mode": args.mode, "policy": args.policy, "compare_mode": args.compare_mode or None, "repeat": REPEAT}
    return machine.main_for("kinematics", args,
                            lambda: measure(args.mode, args.policy, compare_mode=args.compare_mode or None),
                            figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
