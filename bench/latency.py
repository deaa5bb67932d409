"""`archimede bench latency`: the command -> state echo over the teleop WebSocket under the
load of issue 12 (one driver at 50 Hz, 30 teleop viewers, 5 viser viewers; target p99 <= 33 ms,
one period of the 30 Hz state stream), the same driver alone as the same-run baseline, the
control loop's jitter and the server's CPU; one JSON line.

A real `archimede serve` process (simulation backend) on an ephemeral 127.0.0.1 port. The
viewers run in a process of their own and the driver in this one (bench.latency_load says what
each does). The echo is the time from sending a drive frame to the first state frame that shows
it: the loop picks the request up at its next tick (100 Hz), then the state hub is woken to
send that tick's state. Jitter (a tick's start behind its schedule) and compute time per tick
come from the server's own /api/diagnostics over each window; CPU is utime + stime over the
window as % of one core, for the server and for the viewers' process (on a 2-core machine the
load generator competes with the server: its CPU says how much). `timer_baseline_ms` is a bare
100 Hz sleep loop in a separate process during the window: lateness there is the machine's
(other load), not the server's. `driver_send_late_ms` is how late the driver's own sends were
behind their schedule: when it is large, the bench process itself was kept waiting.

The cases run one after the other on one server, which serves Foxglove too (`--foxglove-port`):
`driver_only` (no viewers, no Foxglove subscriber), `foxglove` (the same driver, and one
Foxglove client subscribed to every channel: bench.latency_foxglove), then `loaded`
(--teleop-viewers, --viser-viewers). The pair driver_only / foxglove is issue 13's "without
slowing the loop": the loop's lateness with and without a Foxglove subscriber, same run, same
server (`foxglove` in the result). The analysis case (bench.latency_analysis; skipped with
--analysis-s 0) comes last.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import re
import tempfile
from pathlib import Path

import httpx

from bench import machine
from bench.latency_analysis import SYNTH_IDLE_S, analysis_case, synthesise_recording
from bench.latency_foxglove import FoxgloveSubscriber
from bench.latency_load import Session
from bench.live import (
    cpu_seconds,
    ms,
    start_server,
    start_timer,
    stats_ms,
    stop_server,
    timer_result,
)

#: Issue 12's load: viewers of each kind, and the driver's rate [Hz].
TELEOP_VIEWERS, VISER_VIEWERS, DRIVE_HZ = 30, 5, 50.0
#: Issue 12's target for the loaded echo's p99 [ms]: one period of the 30 Hz state stream.
TARGET_P99_MS = 33.0
#: Measurement window per case [s]; the loop's diagnostics cover at most 20.48 s.
SECONDS = 20.0
#: The analysis case's windows are at most this long [s].
ANALYSIS_WINDOW_S = 8.0


async def _case(url: str, pid: int, name: str, teleop: int, viser_count: int, seconds: float, drive_hz: float,
                foxglove_port: int | None = None) -> dict:
    """One window; with `foxglove_port`, a Foxglove subscriber to every channel runs through it."""
    async with contextlib.AsyncExitStack() as stack:
        session = await stack.enter_async_context(Session(url, teleop, viser_count, drive_hz))
        fox = await stack.enter_async_context(FoxgloveSubscriber(foxglove_port)) if foxglove_port else None
        http, driver = session.http, session.driver
        timer = start_timer(seconds)
        overruns_before = (await http.get("api/diagnostics")).json()["overruns"]
        viewers_pid = session.viewers.pid if session.viewers is not None else None
        loop = asyncio.get_running_loop()
        cpu_before, own_before, wall_before = cpu_seconds(pid), cpu_seconds(os.getpid()), loop.time()
        viewers_before = cpu_seconds(viewers_pid) if viewers_pid else 0.0
        frames_before = driver.frames
        driver.reset()
        if fox is not None:
            fox.reset()
        driver.recording = True
        await asyncio.sleep(seconds)
        driver.recording = False
        wall = loop.time() - wall_before
        cpu, own = cpu_seconds(pid) - cpu_before, cpu_seconds(os.getpid()) - own_before
        viewers_cpu = cpu_seconds(viewers_pid) - viewers_before if viewers_pid else 0.0
        frames = driver.frames - frames_before
        diagnostics = (await http.get("api/diagnostics", params={"window_s": min(seconds, 60.0)})).json()
        timer_ms = await asyncio.to_thread(timer_result, timer)
        subscriber = None if fox is None else {
            "channels": fox.channels,
            "messages_per_s": round(fox.messages / wall, 1),
            "kbytes_per_s": round(fox.bytes / wall / 1e3, 1),
        }
    return {
        "case": name,
        "teleop_viewers": teleop,
        "viser_viewers": viser_count,
        "drive_hz": drive_hz,
        "window_s": round(wall, 2),
        "latency_ms": stats_ms(driver.latencies),
        "commands_sent": driver.sent,
        "commands_superseded": driver.superseded,
        "driver_send_late_ms": stats_ms(driver.send_late),
        "state_frames_per_s": round(frames / wall, 1),
        "loop_lateness_ms": ms(diagnostics["lateness_s"]),
        "loop_compute_ms": ms(diagnostics["compute_s"]),
        "loop_overruns": diagnostics["overruns"] - overruns_before,
        "server_cpu_percent": round(100.0 * cpu / wall, 1),
        "viewers_cpu_percent": round(100.0 * viewers_cpu / wall, 1),
        "driver_cpu_percent": round(100.0 * own / wall, 1),
        "timer_baseline_ms": timer_ms,
        "foxglove_subscriber": subscriber,
    }


def measure(teleop_viewers: int = TELEOP_VIEWERS, viser_viewers: int = VISER_VIEWERS, drive_hz: float = DRIVE_HZ,
            seconds: float = SECONDS, analysis_s: float = 60.0) -> dict:
    """Start a server, measure the driver alone, then under the viewers, then (analysis_s > 0)
    the analysis case; stop it."""
    with tempfile.TemporaryDirectory(prefix="archimede-bench-") as recordings:
        recording = None
        if analysis_s:
            # Written before the server starts, so the synthesis does not load the machine during a case.
            recording = Path(recordings) / synthesise_recording(Path(recordings), analysis_s, 100.0)
        announced: list[str] = []
        proc, url, startup = start_server("--recordings", recordings, "--foxglove-port", "0", announced=announced)
        try:
            info = httpx.get(url + "api/info", timeout=10.0).json()
            fox_port = _foxglove_port(announced)
            plan = (("driver_only", 0, 0, None), ("foxglove", 0, 0, fox_port), ("loaded", teleop_viewers, viser_viewers, None))
            cases = [asyncio.run(_case(url, proc.pid, name, teleop, viser_count, seconds, drive_hz, port))
                     for name, teleop, viser_count, port in plan]
            analysis = None
            if recording is not None:
                analysis = asyncio.run(analysis_case(url, proc.pid, recording, analysis_s,
                                                     min(seconds, ANALYSIS_WINDOW_S), drive_hz))
        finally:
            shutdown = stop_server(proc)
    loaded = cases[-1]["latency_ms"]["p99"]
    without, with_ = cases[0]["loop_lateness_ms"], cases[1]["loop_lateness_ms"]
    return {
        "bench": "latency",
        "control_rate_hz": info["control_rate_hz"],
        "control_period_ms": round(1e3 / info["control_rate_hz"], 2),
        "state_rate_hz": info["state_rate_hz"],
        "seconds_per_case": seconds,
        "target_p99_ms": TARGET_P99_MS,
        "meets_target": loaded is not None and loaded <= TARGET_P99_MS,
        "cpu_count": os.cpu_count(),
        "startup_s": round(startup, 2),
        "shutdown_s": round(shutdown, 2),
        "shutdown_exit_code": proc.returncode,
        "cases": cases,
        "foxglove": {
            "loop_lateness_ms": {
                "without_subscriber": {"p50": without.get("p50"), "p99": without.get("p99")},
                "with_subscriber": {"p50": with_.get("p50"), "p99": with_.get("p99")},
            },
            "subscriber": cases[1]["foxglove_subscriber"],
        },
        "analysis": analysis,
    }


def _foxglove_port(lines: list[str]) -> int:
    for line in lines:
        match = re.search(r"Archimede Foxglove: ws://127\.0\.0\.1:(\d+)/", line)
        if match:
            return int(match.group(1))
    raise RuntimeError(f"the server announced no Foxglove port: {lines}")


def _load(case: dict) -> str:
    if case.get("foxglove_subscriber"):
        return f"driver at {case['drive_hz']:g} Hz and a Foxglove subscriber to every channel"
    if not (case["teleop_viewers"] or case["viser_viewers"]):
        return f"driver at {case['drive_hz']:g} Hz alone"
    return f"driver at {case['drive_hz']:g} Hz, {case['teleop_viewers']} teleop + {case['viser_viewers']} viser viewers"


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result, for docs/bench.json and the README. None is
    scaled by the calibration: latency and lateness here are mostly the machine's other load
    and the scheduler (see `timer_baseline_ms`), not CPU speed."""
    f = machine.figure
    items = [f("startup_s", "`archimede serve` start-up to healthy", result["startup_s"], "s"),
             f("shutdown_s", "shutdown on SIGINT", result["shutdown_s"], "s")]
    for case in result["cases"]:
        n, load = case["case"], _load(case)
        items += [
            f(f"{n}.latency_p50_ms", f"{load}: command→state p50", case["latency_ms"]["p50"], "ms"),
            f(f"{n}.latency_p99_ms", f"{load}: command→state p99", case["latency_ms"]["p99"], "ms"),
            f(f"{n}.loop_lateness_p99_ms", f"{load}: control-loop lateness p99", case["loop_lateness_ms"].get("p99"), "ms"),
            f(f"{n}.loop_compute_p50_ms", f"{load}: compute per control tick p50", case["loop_compute_ms"].get("p50"), "ms"),
            f(f"{n}.server_cpu_percent", f"{load}: server CPU", case["server_cpu_percent"], "% of a core"),
            f(f"{n}.viewers_cpu_percent", f"{load}: the viewers' process CPU", case["viewers_cpu_percent"], "% of a core"),
            f(f"{n}.timer_baseline_p99_ms", f"{load}: bare 100 Hz sleep loop's lateness p99 (the machine)",
              case["timer_baseline_ms"]["p99"], "ms"),
        ]
    fox = result.get("foxglove")
    if fox:
        for key, label in (("without_subscriber", "without"), ("with_subscriber", "with")):
            lateness = fox["loop_lateness_ms"][key]
            for p in ("p50", "p99"):
                items.append(f(f"foxglove.loop_lateness_{p}_{key}_ms",
                               f"control-loop lateness {p}, driver alone, {label} a Foxglove subscriber", lateness[p], "ms"))
    items.append(f("meets_target", f"loaded command→state p99 ≤ {result['target_p99_ms']:g} ms", result["meets_target"], ""))
    analysis = result.get("analysis")
    if analysis:
        items += [
            f("analysis.analysis_s_p50", f"analysis of a {analysis['recording_s']:g} s recording through the API, p50",
              analysis["analysis_s"]["p50"], "s"),
            f("analysis.loop_lateness_p99_idle_ms", "control-loop lateness p99, nothing else running",
              analysis["loop_lateness_p99_ms"]["idle"], "ms"),
            f("analysis.loop_lateness_p99_alongside_ms", "control-loop lateness p99, analyses back to back",
              analysis["loop_lateness_p99_ms"]["alongside"], "ms"),
        ]
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench latency", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--teleop-viewers", type=int, default=TELEOP_VIEWERS, help="teleop WebSocket viewers of the loaded case")
    parser.add_argument("--viser-viewers", type=int, default=VISER_VIEWERS, help="viser viewers of the loaded case")
    parser.add_argument("--drive-hz", type=float, default=DRIVE_HZ, help="drive frames per second [Hz]")
    parser.add_argument("--seconds", type=float, default=SECONDS, help="measurement window per case [s]")
    parser.add_argument("--analysis-s", type=float, default=60.0,
                        help="length of the recording the analysis case analyses [s]; 0 skips the case")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    if args.teleop_viewers < 0 or args.viser_viewers < 0 or not (0 < args.seconds <= 60) or not (1.0 <= args.drive_hz <= 100.0):
        parser.error("viewer counts must be >= 0, seconds in (0, 60], drive-hz in [1, 100]")
    if not (args.analysis_s == 0 or 3 * SYNTH_IDLE_S <= args.analysis_s <= 600):
        parser.error(f"analysis-s must be 0 (skip) or in [{3 * SYNTH_IDLE_S:g}, 600] s")
    settings = {"teleop_viewers": args.teleop_viewers, "viser_viewers": args.viser_viewers, "drive_hz": args.drive_hz,
                "seconds_per_case": args.seconds, "analysis_recording_s": args.analysis_s}
    return machine.main_for(
        "latency", args,
        lambda: measure(args.teleop_viewers, args.viser_viewers, args.drive_hz, args.seconds, args.analysis_s),
        figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
