"""`archimede bench hostile`: does the control loop keep its schedule while a hostile web page
floods the server? Issue 20's load: one driver at 50 Hz on the teleop WebSocket, 100 state
viewers (teleop WebSockets, 30 Hz), and 4 threads flooding GET /api/preview (horizon 30 s),
GET /api/regions and POST /api/regions with a foreign Origin, for --seconds (30); the same
without the flood first, on the same server, as the baseline. One JSON line.

Per case: the loop's lateness (a tick's start behind its schedule: p50, p99, p99.9, max, from the
server's /api/diagnostics over the window), the largest gap in any viewer's state stream (by
arrival in the viewers' process, and by the frames' own loop time), and the time from sending
POST /api/estop to the first state on the driver's socket with the e-stop latched and every
wheel's commanded speed (speed_goal) zero, over at least --presses presses (the case runs on
until it has them). Each press is made while the rover drives, and followed by a release that
names the press's generation (POST /api/estop/release?generation=N, with the lease given up
first so the REST release may take it), a neutral drive frame and the drive again.

The viewers and the flood run in processes of their own (bench.hostile_load), the driver and
the presses in this one, so neither load's GIL or event loop delays the measuring client; they
run at niceness --load-nice (10), since on a 2-core machine their CPU (other machines' in real
use) would otherwise be taken from the server. The bare 100 Hz sleep loop (bench.live) runs
beside each window: its lateness is the machine's. `estop_answer_ms` is the press's HTTP round
trip alone (its answer may come before or after the state that shows it).
Targets (issue 20, under the flood): lateness p99.9 <= 5 ms and max <= 20 ms, no viewer gap over
70 ms, e-stop to zero wheel speeds <= 20 ms p99.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import time

import httpx
import numpy as np
import websockets
from websockets.asyncio.client import connect

from bench import machine
from bench.hostile_load import LoadProcess
from bench.live import cpu_seconds, ms, start_server, start_timer, stop_server, timer_result

VIEWERS, FLOOD_THREADS, DRIVE_HZ, SECONDS, PRESSES = 100, 4, 50.0, 30.0, 50
#: The load processes' niceness: on a 2-core machine the 100 viewers and the flood (other
#: machines' work in real use) would otherwise take the CPU the server needs.
LOAD_NICE = 10
#: The driver's forward speed [m/s].
DRIVE_VX = 0.3
#: Issue 20's targets under the flood [ms].
TARGETS = {"lateness_p999_ms": 5.0, "lateness_max_ms": 20.0, "viewer_gap_ms": 70.0, "estop_p99_ms": 20.0}
#: How long the rover may take to drive, a state to show a press or a release [s].
WAIT_S = 30.0
#: A press comes this long [s] after the rover drives again (random within).
PRESS_DELAY = (0.1, 0.3)
#: After the window, the case may run this many times its length to complete its presses.
OVERTIME = 3.0
SETTLE_S = 1.0
SEED = 20


class Driver:
    """Holds control on the teleop WebSocket and drives at `rate_hz`; keeps the newest state and
    lets a caller wait for the first state that meets a condition."""

    def __init__(self, ws, rate_hz: float) -> None:
        self.ws, self.period = ws, 1.0 / rate_hz
        self.state: dict | None = None
        self.paused = False
        self._waiters: list[tuple] = []

    async def read(self) -> None:
        try:
            async for text in self.ws:
                now = time.perf_counter()
                frame = json.loads(text)
                if frame.get("type") != "state":
                    continue
                self.state = frame
                for waiter in list(self._waiters):
                    condition, future = waiter
                    if not future.done() and condition(frame):
                        future.set_result(now)
                        self._waiters.remove(waiter)
        except websockets.exceptions.ConnectionClosed:
            pass

    async def until(self, condition) -> float:
        """The arrival time (perf_counter) of the first state from now on that meets `condition`."""
        future = asyncio.get_running_loop().create_future()
        self._waiters.append((condition, future))
        return await asyncio.wait_for(future, WAIT_S)

    async def send(self, message: dict) -> None:
        await self.ws.send(json.dumps(message))

    async def drive(self) -> None:
        due = time.perf_counter()
        while True:
            if not self.paused:
                await self.send({"type": "drive", "vx": DRIVE_VX, "vy": 0.0, "wz": 0.0})
            due = max(due + self.period, time.perf_counter() - self.period)
            await asyncio.sleep(due - time.perf_counter())


def _driving(state: dict) -> bool:
    return state["phase"] == "drive" and not state["estop"] and any(w["speed_goal"] != 0.0 for w in state["wheels"])


async def _press(driver: Driver, http: httpx.AsyncClient) -> tuple[float, float]:
    """One press while driving, and its release; the press's time to zero wheel speeds and to
    its HTTP answer [s]."""
    await driver.until(_driving)
    before = driver.state["estop_generation"]
    stopped = asyncio.ensure_future(driver.until(
        lambda s: s["estop"] and s["estop_generation"] > before and all(w["speed_goal"] == 0.0 for w in s["wheels"])))
    await asyncio.sleep(0)  # the waiter is registered before the press is sent
    sent = time.perf_counter()
    answer = (await http.post("api/estop")).raise_for_status().json()
    answered = time.perf_counter()
    arrived = await stopped
    generation = answer["generation"]
    # Give the lease up, so the REST release (another client) may take it; neutral input after it.
    driver.paused = True
    await driver.send({"type": "release_control"})
    (await http.post("api/estop/release", params={"generation": generation})).raise_for_status()
    await driver.until(lambda s: not s["estop"])
    await driver.send({"type": "take_control"})
    await driver.send({"type": "drive", "vx": 0.0, "vy": 0.0, "wz": 0.0})
    driver.paused = False
    return arrived - sent, answered - sent


async def _case(url: str, pid: int, name: str, viewers: int, flood_threads: int, seconds: float, presses: int,
                drive_hz: float, nice: int) -> dict:
    rng = random.Random(SEED)
    loads: dict[str, LoadProcess] = {}
    tasks: list[asyncio.Task] = []
    async with contextlib.AsyncExitStack() as stack:
        http = await stack.enter_async_context(httpx.AsyncClient(base_url=url, timeout=WAIT_S))
        stack.callback(lambda: [load.kill() for load in loads.values()])
        loads["viewers"] = await asyncio.to_thread(LoadProcess, url, "viewers", viewers, nice)
        if flood_threads:
            loads["flood"] = await asyncio.to_thread(LoadProcess, url, "flood", flood_threads, nice)
        ws = await stack.enter_async_context(connect("ws" + url[len("http"):] + "api/teleop", compression=None))
        driver = Driver(ws, drive_hz)
        tasks += [asyncio.create_task(driver.read()), asyncio.create_task(driver.drive())]
        await driver.send({"type": "take_control"})
        await driver.until(_driving)
        await asyncio.sleep(SETTLE_S)

        loop = asyncio.get_running_loop()
        timer = start_timer(seconds)
        overruns_before = (await http.get("api/diagnostics")).json()["overruns"]
        cpu_before = {key: cpu_seconds(p) for key, p in (("server", pid), *((k, v.pid) for k, v in loads.items()))}
        for load in loads.values():
            load.start()
        started = loop.time()
        times: list[float] = []
        answers: list[float] = []
        while len(times) < presses or loop.time() - started < seconds:
            if loop.time() - started > OVERTIME * seconds + WAIT_S:
                break  # the presses are too slow: report the ones made
            await asyncio.sleep(rng.uniform(*PRESS_DELAY))
            stop_s, answer_s = await _press(driver, http)
            times.append(stop_s)
            answers.append(answer_s)
        wall = loop.time() - started
        cpu = {key: round(100.0 * (cpu_seconds(p) - cpu_before[key]) / wall, 1)
               for key, p in (("server", pid), *((k, v.pid) for k, v in loads.items()))}
        diagnostics = (await http.get("api/diagnostics", params={"window_s": min(wall, 60.0)})).json()
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        results = {key: await asyncio.to_thread(load.close) for key, load in loads.items()}
        timer_ms = await asyncio.to_thread(timer_result, timer)
    view = results["viewers"]
    return {
        "case": name,
        "viewers": viewers,
        "flood_threads": flood_threads,
        "drive_hz": drive_hz,
        "window_s": round(wall, 2),
        "loop_lateness_ms": ms(diagnostics["lateness_s"]),
        "loop_compute_ms": ms(diagnostics["compute_s"]),
        "loop_window_ticks": diagnostics["window_ticks"],
        "loop_overruns": diagnostics["overruns"] - overruns_before,
        "collector": diagnostics.get("collector"),
        "viewer_max_gap_ms": None if view["max_gap_s"] is None else round(view["max_gap_s"] * 1e3, 1),
        "viewer_max_loop_time_gap_ms": None if view["max_loop_time_gap_s"] is None
        else round(view["max_loop_time_gap_s"] * 1e3, 1),
        "viewer_frames_per_s": round(view["frames"] / wall / max(1, viewers), 1),
        "viewers_closed_early": view["closed_early"],
        "estop_to_zero_ms": _stats_ms(times),
        "estop_answer_ms": _stats_ms(answers),
        "flood": results.get("flood"),
        "cpu_percent": cpu,
        "timer_baseline_ms": timer_ms,
    }


def _stats_ms(values: list[float]) -> dict:
    """p50, p99, max [ms] of `values` [s] and their count."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    array = np.asarray(values) * 1e3
    p50, p99 = np.percentile(array, [50, 99])
    return {"p50": round(float(p50), 2), "p99": round(float(p99), 2), "max": round(float(array.max()), 2),
            "n": len(values)}


def _verdict(case: dict) -> dict:
    lateness, estop = case["loop_lateness_ms"], case["estop_to_zero_ms"]

    def at_most(value, target) -> bool:
        return value is not None and value <= target

    return {
        "lateness_p999": at_most(lateness.get("p999"), TARGETS["lateness_p999_ms"]),
        "lateness_max": at_most(lateness.get("max"), TARGETS["lateness_max_ms"]),
        # By the frames' loop time: the server's spacing, not the (niced) viewers' own scheduling.
        "viewer_gap": at_most(case["viewer_max_loop_time_gap_ms"], TARGETS["viewer_gap_ms"]),
        "estop_p99": at_most(estop["p99"], TARGETS["estop_p99_ms"]) and estop["n"] >= 1,
    }


def measure(viewers: int = VIEWERS, flood_threads: int = FLOOD_THREADS, seconds: float = SECONDS,
            presses: int = PRESSES, drive_hz: float = DRIVE_HZ, load_nice: int = LOAD_NICE) -> dict:
    """Start a server, measure without the flood, then with it; stop it."""
    load_start = machine.load_average()
    proc, url, startup = start_server()
    try:
        info = httpx.get(url + "api/info", timeout=10.0).json()
        cases = [asyncio.run(_case(url, proc.pid, name, viewers, threads, seconds, presses, drive_hz, load_nice))
                 for name, threads in (("quiet", 0), ("flood", flood_threads))]
    finally:
        shutdown = stop_server(proc)
    verdict = _verdict(cases[-1])
    return {
        "bench": "hostile",
        "control_rate_hz": info["control_rate_hz"],
        "state_rate_hz": info["state_rate_hz"],
        "seconds_per_case": seconds,
        "presses_per_case": presses,
        "viewers": viewers,
        "flood_threads": flood_threads,
        "drive_hz": drive_hz,
        "load_nice": load_nice,
        "cpu_count": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": machine.load_average(),
        "startup_s": round(startup, 2),
        "shutdown_s": round(shutdown, 2),
        "targets": TARGETS,
        "meets": verdict,
        "meets_targets": all(verdict.values()),
        "cases": cases,
    }


def figures(result: dict) -> list[dict]:
    """The headline figures, for docs/bench.json: each measure beside its value without the flood."""
    f = machine.figure
    items = []
    for case in result["cases"]:
        n = case["case"]
        load = "under the flood" if case["flood_threads"] else "without the flood"
        lateness = case["loop_lateness_ms"]
        for p in ("p50", "p99", "p999", "max"):
            items.append(f(f"{n}.loop_lateness_{p}_ms", f"control-loop lateness {p}, {load}", lateness.get(p), "ms"))
        items += [
            f(f"{n}.viewer_max_gap_ms", f"largest gap in a viewer's state stream (loop time), {load}",
              case["viewer_max_loop_time_gap_ms"], "ms"),
            f(f"{n}.estop_p99_ms", f"e-stop to zero wheel speeds p99 ({case['estop_to_zero_ms']['n']} presses), {load}",
              case["estop_to_zero_ms"]["p99"], "ms"),
            f(f"{n}.estop_max_ms", f"e-stop to zero wheel speeds max, {load}", case["estop_to_zero_ms"]["max"], "ms"),
            f(f"{n}.server_cpu_percent", f"server CPU, {load}", case["cpu_percent"]["server"], "% of a core"),
        ]
    items.append(f("meets_targets", "meets issue 20's targets under the flood", result["meets_targets"], ""))
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench hostile", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--viewers", type=int, default=VIEWERS, help="teleop WebSocket state viewers")
    parser.add_argument("--flood-threads", type=int, default=FLOOD_THREADS, help="threads flooding the expensive GETs")
    parser.add_argument("--seconds", type=float, default=SECONDS, help="measurement window per case [s]")
    parser.add_argument("--presses", type=int, default=PRESSES, help="e-stop presses per case (at least)")
    parser.add_argument("--drive-hz", type=float, default=DRIVE_HZ, help="drive frames per second [Hz]")
    parser.add_argument("--load-nice", type=int, default=LOAD_NICE, help="niceness of the viewers' and the flood's processes")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    if not (args.viewers >= 1 and args.flood_threads >= 1 and 0 < args.seconds <= 60 and args.presses >= 1
            and 1.0 <= args.drive_hz <= 100.0 and 0 <= args.load_nice <= 19):
        parser.error("viewers >= 1, flood-threads >= 1, seconds in (0, 60], presses >= 1, drive-hz in [1, 100], "
                     "load-nice in [0, 19]")
    settings = {"viewers": args.viewers, "flood_threads": args.flood_threads, "seconds_per_case": args.seconds,
                "presses_per_case": args.presses, "drive_hz": args.drive_hz, "load_nice": args.load_nice}
    return machine.main_for(
        "hostile", args,
        lambda: measure(args.viewers, args.flood_threads, args.seconds, args.presses, args.drive_hz, args.load_nice),
        figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
