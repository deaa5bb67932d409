"""`archimede bench kinematics`: solve throughput and odometry rate, one JSON line.

Commands are random normal twists (sigma 0.3 m/s, 0.3 m/s, 0.5 rad/s); in general_ackermann
about three quarters of them are inadmissible and go through the projection, the slow path.
A single (3,) twist takes the plain-float path (kinematics/single.py); `single_call_batched_path_us`
is the same commands one at a time as (1, 3) batches through the numpy path, the baseline the
plain-float path is measured against in the same run (`single_path_speedup`). The batched
figures are also measured in --compare-mode (outer_ackermann by default).
Each figure is the best of several repeats, so other load on the machine inflates it least.
"""

from __future__ import annotations

import argparse
import platform
import timeit

import numpy as np

from bench import machine
from kinematics import POLICIES, Odometry, solve

SIGMA = (0.3, 0.3, 0.5)
BATCHES = (10**3, 10**5)
#: The batched path's throughput target [twists/s], for large batches.
TARGET_TWISTS_PER_S = 10**6


def _best(fn, number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def _batched(mode: str, policy: str, rng, prefix: str, result: dict) -> None:
    sigma = np.array(SIGMA)
    for n in BATCHES:
        batch = rng.normal(size=(n, 3)) * sigma
        seconds = _best(lambda: solve(mode, batch, policy=policy), number=max(1, 10**5 // n // 10), repeat=5)
        result[f"{prefix}twists_per_s_N{n}"] = round(n / seconds)
        if n == BATCHES[-1]:
            result[f"{prefix}projected_share"] = round(float(1.0 - solve(mode, batch, policy=policy).admissible.mean()), 3)


def measure(mode: str = "general_ackermann", policy: str = "paper", seed: int = 0,
            compare_mode: str | None = "outer_ackermann") -> dict:
    rng = np.random.default_rng(seed)
    sigma = np.array(SIGMA)
    result: dict = {"bench": "kinematics", "mode": mode, "policy": policy, "python": platform.python_version()}
    single = rng.normal(size=(64, 3)) * sigma
    rows = iter(range(10**9))
    per_call = _best(lambda: solve(mode, single[next(rows) % 64], policy=policy), number=2000, repeat=5)
    result["single_call_us"] = round(per_call * 1e6, 2)
    as_batches = single[:, None, :]
    per_call_batched = _best(lambda: solve(mode, as_batches[next(rows) % 64], policy=policy), number=500, repeat=5)
    result["single_call_batched_path_us"] = round(per_call_batched * 1e6, 2)
    result["single_path_speedup"] = round(per_call_batched / per_call, 1)
    admissible_cmd = np.array([0.2, 0.0, 0.05])
    result["single_call_admissible_us"] = round(_best(lambda: solve(mode, admissible_cmd, policy=policy), 2000, 5) * 1e6, 2)
    _batched(mode, policy, rng, "", result)
    if compare_mode:
        result["compare_mode"] = compare_mode
        _batched(compare_mode, policy, rng, "compare_", result)
    odometry = Odometry()
    steer = solve("symmetric_ackermann", [0.2, 0.0, 0.1]).steer[0]
    angle = np.zeros(4)
    step = np.full(4, 0.01)

    def one_update():
        nonlocal angle
        angle = angle + step
        odometry.update(steer, angle)

    result["odometry_updates_per_s"] = round(1.0 / _best(one_update, number=5000, repeat=5))
    return result


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result, for docs/bench.json and the README."""
    mode, f = result["mode"], machine.figure
    items = [
        f("single_call_us", f"single `solve` call, {mode}, random commands", result["single_call_us"],
          "µs", "python_loop", "time", "call"),
        f("single_call_admissible_us", f"single `solve` call, {mode}, admissible command",
          result["single_call_admissible_us"], "µs", "python_loop", "time", "call"),
        f("single_call_batched_path_us", "the same random commands one at a time as (1, 3) batches (numpy path)",
          result["single_call_batched_path_us"], "µs", "numpy_small", "time", "call"),
        f("single_path_speedup", "plain-float path's speed-up over the numpy path, same commands", result["single_path_speedup"], "×"),
    ]
    for prefix, name in (("", mode), ("compare_", result.get("compare_mode"))):
        if f"{prefix}twists_per_s_N{BATCHES[0]}" not in result:
            continue
        projected = result.get(f"{prefix}projected_share")
        for n in BATCHES:
            notes = [f"{projected:.0%} projected"] if projected is not None else []
            if n == BATCHES[-1]:
                notes.append(f"target ≥ {TARGET_TWISTS_PER_S / 1e6:g} M twists/s")
            exponent = "³" if n == 10**3 else "⁵"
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
    settings = {"mode": args.mode, "policy": args.policy, "compare_mode": args.compare_mode or None, "repeat": 5}
    return machine.main_for("kinematics", args,
                            lambda: measure(args.mode, args.policy, compare_mode=args.compare_mode or None),
                            figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
