"""`archimede bench latency`: command->state latency over the teleop WebSocket, control-loop
jitter and server CPU, with 1, 10 and 30 viewers; one JSON line.

A real `archimede serve` process (simulation backend) on an ephemeral 127.0.0.1 port. One
viewer is what one browser tab with the teleop page costs the server: a viser client through
the /viser relay plus a teleop WebSocket watcher, both reading everything they are sent. One
driver holds control and sends a drive frame at --drive-hz with a new vx each time; latency is
from sending it to the first state frame whose `command.vx` shows it (the loop picks the request
up at its next tick, then the hub is woken to send the state). Jitter (tick start behind its
schedule) and compute time per tick come from the server's own /api/diagnostics over each
measurement window; server CPU is utime + stime of the process over the window, as % of one
core. `timer_baseline_ms` is a bare 100 Hz sleep loop in a separate process during the window:
lateness there is the machine's (other load), not the server's.

The analysis case (`analysis`, skipped with --analysis-s 0): a recording of --analysis-s seconds
is synthesised with the project's own SessionRecorder (a steady arc at the control rate, the
truth slipping behind the odometry) into the server's recordings directory. With one viewer and
the driver as above, the loop lateness is measured over one window with nothing else running
(`idle`), then over one window during which the recording is analysed back to back through
GET /api/recordings/NAME/analysis (`alongside`; each analysis is forced to rebuild by moving the
file's mtime). The analyses run in the server's analysis worker process, so `alongside` should
differ from `idle` by what a second busy process costs the machine, not by GIL contention; the
CPU of the server and of the worker over each window shows where the work went. The loop keeps
the timing of its last 2048 ticks (20.48 s at 100 Hz): `loop_ticks` says what a window covers.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import viser
import websockets
from websockets.asyncio.client import connect

from backend.interface import WHEEL_NAMES
from backend.state import Phase, RoverState, WheelState
from bench import machine
from kinematics import RoverGeometry, integrate_se2
from kinematics.inverse import wheel_velocities
from recording import SessionRecorder

#: The bench's drive values: vx = BASE + STEP * (k mod CYCLE) [m/s], distinct within a cycle.
VX_BASE, VX_STEP, VX_CYCLE = 0.05, 0.001, 100
START_TIMEOUT = 60.0
#: The synthesised recording: a steady left arc [vx m/s, vy m/s, wz rad/s] between two idle
#: stretches of SYNTH_IDLE_S [s]; the truth covers (1 - SYNTH_SLIP) of the odometry's step.
SYNTH_TWIST = (0.3, 0.0, 0.05)
SYNTH_IDLE_S = 1.0
SYNTH_SLIP = 0.05
SYNTH_WHEEL_SET = "low_grousers"
#: How long one analysis through the API may take before the bench gives up [s].
ANALYSIS_TIMEOUT = 300.0
_BASELINE = """
import json, sys, threading, time
seconds, period = float(sys.argv[1]), 0.01
late, wait, next_t = [], threading.Event().wait, time.monotonic()
end = next_t + seconds
while next_t < end:
    next_t += period
    wait(max(0.0, next_t - time.monotonic()))
    late.append(time.monotonic() - next_t)
late.sort()
print(json.dumps({"p50": round(late[len(late) // 2] * 1e3, 2), "p99": round(late[int(len(late) * 0.99)] * 1e3, 2)}))
"""


def _stats_ms(values: list[float]) -> dict:
    if not values:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    array = np.asarray(values) * 1e3
    p50, p99 = np.percentile(array, [50, 99])
    return {"p50": round(float(p50), 2), "p99": round(float(p99), 2), "max": round(float(array.max()), 2), "n": len(values)}


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def synthesise_recording(directory: Path, seconds: float, rate_hz: float) -> str:
    """Write a recording of `seconds` [s] at `rate_hz` [Hz] into `directory` with the project's
    SessionRecorder; its file name. The states are a steady arc (SYNTH_TWIST) between idle
    stretches, with the wheels' steering and rates that realise it and a slipping truth."""
    geometry = RoverGeometry.archimede(SYNTH_WHEEL_SET)
    recorder = SessionRecorder(directory, geometry=geometry, fsync=False)
    recorder.start({"session": "sim", "backend": "sim", "wheel_set": SYNTH_WHEEL_SET, "soil": None,
                    "note": "synthesised by archimede bench latency"})
    twist = np.array(SYNTH_TWIST)
    velocity = wheel_velocities(twist[None, :], geometry)[0]
    steer = np.arctan2(velocity[:, 1], velocity[:, 0])
    rate = np.hypot(velocity[:, 0], velocity[:, 1]) / geometry.wheel_radius
    dt = 1.0 / rate_hz
    odometry, truth, angle, distance = np.zeros(3), np.zeros(3), np.zeros(4), 0.0
    for k in range(round(seconds * rate_hz)):
        t = k * dt
        driving = SYNTH_IDLE_S <= t < seconds - SYNTH_IDLE_S
        if driving:
            odometry = integrate_se2(odometry, twist * dt)
            truth = integrate_se2(truth, twist * dt * (1.0 - SYNTH_SLIP))
            angle = angle + rate * dt
            distance += float(np.hypot(twist[0], twist[1])) * dt * (1.0 - SYNTH_SLIP)
        speed = rate if driving else np.zeros(4)
        wheels = tuple(
            WheelState(name, float(steer[i]), float(steer[i]), float(speed[i]), float(speed[i]), float(angle[i]),
                       float(geometry.steer_limits[i, 0]), float(geometry.steer_limits[i, 1]))
            for i, name in enumerate(WHEEL_NAMES)
        )
        command = tuple(float(v) for v in twist) if driving else (0.0, 0.0, 0.0)
        icr = (0.0, float(twist[0] / twist[2]))
        state = RoverState(
            time=t, mode="symmetric_ackermann", policy="paper", phase=Phase.DRIVE if driving else Phase.IDLE,
            estop=False, lease_holder="bench", command=command, twist=command, admissible=True,
            icr_commanded=icr, icr=icr, truth_pose=(float(truth[0]), float(truth[1]), 0.0, 0.0, 0.0, float(truth[2])),
            odometry_pose=tuple(float(v) for v in odometry), rover_odometry_pose=None, wheels=wheels,
            backend={"name": "sim", "details": {}}, distance_travelled=distance,
            odometry_error=float(np.hypot(*(odometry[:2] - truth[:2]))), trace_epoch=0,
        )
        while recorder.status()["queue_depth"] > recorder.queue_size // 2:  # let the writer keep up
            time.sleep(0.01)
        recorder.record(state)
    info = recorder.stop()
    if info is None or info.dropped:
        raise RuntimeError(f"the synthesised recording lost ticks: {info}")
    return info.name


def start_server(*args: str) -> tuple[subprocess.Popen, str, float]:
    """`archimede serve --port 0 ARGS` (simulation); the process, its URL and its start-up time [s]."""
    started = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={k: v for k, v in os.environ.items() if not k.startswith("ARCHIMEDE_")},
    )
    match = None
    for line in proc.stdout:  # the URL line comes once the server accepts connections
        match = re.search(r"http://127\.0\.0\.1:\d+/", line)
        if match is not None:
            break
    if match is None:
        proc.kill()
        raise RuntimeError(f"the server did not start (exit {proc.wait()})")
    url = match.group(0)
    while time.monotonic() - started < START_TIMEOUT:
        try:
            if httpx.get(url + "api/health", timeout=5.0).json()["status"] == "ok":
                return proc, url, time.monotonic() - started
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the server never became healthy")


async def _drain(ws, counter: list[int]) -> None:
    try:
        async for message in ws:
            counter[0] += 1
    except websockets.exceptions.ConnectionClosed:
        pass


class Driver:
    """Holds control and measures command -> state latency."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.pending: dict[int, float] = {}  # k mod CYCLE -> send time
        self.latencies: list[float] = []
        self.recording = False
        self.frames = 0

    async def read(self) -> None:
        try:
            async for text in self.ws:
                frame = json.loads(text)
                if frame["type"] != "state":
                    continue
                self.frames += 1
                key = round((frame["command"]["vx"] - VX_BASE) / VX_STEP)
                sent = self.pending.pop(key, None)
                if sent is not None and self.recording:
                    self.latencies.append(time.perf_counter() - sent)
        except websockets.exceptions.ConnectionClosed:
            pass

    async def drive(self, rate_hz: float, stop: asyncio.Event) -> None:
        k = 0
        while not stop.is_set():
            key = k % VX_CYCLE
            self.pending[key] = time.perf_counter()
            await self.ws.send(json.dumps({"type": "drive", "vx": VX_BASE + VX_STEP * key, "vy": 0.0, "wz": 0.0}))
            k += 1
            await asyncio.sleep(1.0 / rate_hz)


class Session:
    """`viewers` viewers and one driver holding control and driving at `drive_hz` on the server
    at `url`, for an `async with` block; `http` is an API client, `driver` the Driver."""

    def __init__(self, url: str, viewers: int, drive_hz: float) -> None:
        self.url, self.viewers, self.drive_hz = url, viewers, drive_hz
        self.http: httpx.AsyncClient | None = None
        self.driver: Driver | None = None
        self._opened, self._tasks, self.received = [], [], [0]
        self._stop = asyncio.Event()

    async def __aenter__(self) -> "Session":
        ws_base = "ws" + self.url[len("http") :]
        subprotocol = f"viser-v{viser.__version__}"
        self.http = httpx.AsyncClient(base_url=self.url, timeout=10.0)
        for _ in range(self.viewers):
            viser_ws = await connect(ws_base + "viser", subprotocols=[subprotocol], max_size=None, compression=None)
            teleop_ws = await connect(ws_base + "api/teleop", compression=None)
            self._opened += [viser_ws, teleop_ws]
            self._tasks += [asyncio.create_task(_drain(ws, self.received)) for ws in (viser_ws, teleop_ws)]
        driver_ws = await connect(ws_base + "api/teleop", compression=None)
        self._opened.append(driver_ws)
        self.driver = Driver(driver_ws)
        self._tasks.append(asyncio.create_task(self.driver.read()))
        await driver_ws.send(json.dumps({"type": "take_control"}))
        self._tasks.append(asyncio.create_task(self.driver.drive(self.drive_hz, self._stop)))
        # Warm up until every viewer is connected and the rover drives.
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            diagnostics = (await self.http.get("api/diagnostics")).json()
            state = (await self.http.get("api/state")).json()
            if diagnostics["viser_clients"] >= self.viewers and state["phase"] == "drive":
                break
            await asyncio.sleep(0.2)
        await asyncio.sleep(1.0)
        return self

    async def __aexit__(self, *exc) -> None:
        self._stop.set()
        for ws in self._opened:
            await ws.close()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        # Let the rover stop before the next level.
        deadline = time.monotonic() + 10.0
        while (await self.http.get("api/state")).json()["phase"] != "idle" and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        await self.http.aclose()


def _ms(timing: dict) -> dict:
    return {k: None if v is None else round(v * 1e3, 2) for k, v in timing.items()}


async def _level(url: str, pid: int, viewers: int, seconds: float, drive_hz: float) -> dict:
    async with Session(url, viewers, drive_hz) as session:
        http, driver = session.http, session.driver
        baseline = subprocess.Popen([sys.executable, "-c", _BASELINE, str(seconds)], stdout=subprocess.PIPE, text=True)
        overruns_before = (await http.get("api/diagnostics")).json()["overruns"]
        cpu_before, wall_before, frames_before = _cpu_seconds(pid), time.monotonic(), driver.frames
        driver.recording = True
        await asyncio.sleep(seconds)
        driver.recording = False
        cpu = _cpu_seconds(pid) - cpu_before
        wall = time.monotonic() - wall_before
        frames = driver.frames - frames_before
        diagnostics = (await http.get("api/diagnostics", params={"window_s": seconds})).json()
        baseline_out, _ = await asyncio.to_thread(baseline.communicate)

    return {
        "viewers": viewers,
        "latency_ms": _stats_ms(driver.latencies),
        "commands_sent_per_s": drive_hz,
        "state_frames_per_s": round(frames / wall, 1),
        "loop_lateness_ms": _ms(diagnostics["lateness_s"]),
        "loop_compute_ms": _ms(diagnostics["compute_s"]),
        "loop_overruns": diagnostics["overruns"] - overruns_before,
        "server_cpu_percent": round(100.0 * cpu / wall, 1),
        "timer_baseline_ms": json.loads(baseline_out),
    }


def _touch(path: Path) -> None:
    """Move the file's mtime on, so the server's report cache is stale and the next analysis rebuilds."""
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))


async def _window(http: httpx.AsyncClient, pid: int, worker_pid: int, seconds: float, work=None) -> dict:
    """Loop timing, and the CPU of the server and of its analysis worker, over `seconds` [s]
    while `work()` (a coroutine function, if any) runs; work is started again as long as the
    window lasts, and the window ends when the last one has."""
    overruns_before = (await http.get("api/diagnostics")).json()["overruns"]
    baseline = subprocess.Popen([sys.executable, "-c", _BASELINE, str(seconds)], stdout=subprocess.PIPE, text=True)
    cpu_before, worker_before, started = _cpu_seconds(pid), _cpu_seconds(worker_pid), time.monotonic()
    done = []
    while time.monotonic() - started < seconds:
        if work is None:
            await asyncio.sleep(seconds - (time.monotonic() - started))
        else:
            done.append(await work())
    wall = time.monotonic() - started
    cpu, worker_cpu = _cpu_seconds(pid) - cpu_before, _cpu_seconds(worker_pid) - worker_before
    diagnostics = (await http.get("api/diagnostics", params={"window_s": min(wall, 60.0)})).json()
    baseline_out, _ = await asyncio.to_thread(baseline.communicate)
    return {
        "window_s": round(wall, 2),
        "loop_lateness_ms": _ms(diagnostics["lateness_s"]),
        "loop_compute_ms": _ms(diagnostics["compute_s"]),
        "loop_overruns": diagnostics["overruns"] - overruns_before,
        "loop_ticks": diagnostics["window_ticks"],
        "server_process_cpu_percent": round(100.0 * cpu / wall, 1),
        "worker_process_cpu_percent": round(100.0 * worker_cpu / wall, 1),
        "timer_baseline_ms": json.loads(baseline_out),
        "done": done,
    }


async def _analysis_case(url: str, pid: int, path: Path, recording_s: float, seconds: float, drive_hz: float) -> dict:
    """Loop lateness with nothing else running, then with `path` analysed back to back."""
    name = path.name

    async with Session(url, 1, drive_hz) as session:
        http = session.http

        async def analyse() -> dict:
            _touch(path)
            started = time.monotonic()
            answer = await http.get(f"api/recordings/{name}/analysis", timeout=ANALYSIS_TIMEOUT)
            if answer.status_code != 200:
                raise RuntimeError(f"analysis of {name} failed: {answer.status_code} {answer.text}")
            body = answer.json()
            return {"s": time.monotonic() - started, "worker_pid": body.get("worker_pid")}

        warm = await analyse()  # the first one also starts the worker process
        worker_pid = warm["worker_pid"]
        if not isinstance(worker_pid, int) or worker_pid == pid:
            raise RuntimeError(f"the analysis did not run in a worker process (worker_pid {worker_pid!r}, server {pid})")
        idle = await _window(http, pid, worker_pid, seconds)
        alongside = await _window(http, pid, worker_pid, seconds, analyse)

    runs = alongside.pop("done")
    idle.pop("done")
    durations = [run["s"] for run in runs]
    return {
        "recording_s": recording_s,
        "recording_mb": round(path.stat().st_size / 1e6, 2),
        "first_analysis_s": round(warm["s"], 2),
        "analyses_alongside": len(runs),
        "analysis_s": {"p50": round(float(np.median(durations)), 2), "max": round(max(durations), 2)},
        "worker_pid": worker_pid,
        "same_worker_throughout": all(run["worker_pid"] == worker_pid for run in runs),
        "loop_lateness_p99_ms": {"idle": idle["loop_lateness_ms"]["p99"], "alongside": alongside["loop_lateness_ms"]["p99"]},
        "idle": idle,
        "alongside": alongside,
    }


def measure(viewers=(1, 10, 30), seconds: float = 8.0, drive_hz: float = 20.0, analysis_s: float = 60.0) -> dict:
    """Start a server, measure each viewer level and (analysis_s > 0) the analysis case, stop it."""
    with tempfile.TemporaryDirectory(prefix="archimede-bench-") as recordings:
        recording = None
        if analysis_s:
            # Written before the server starts, so the synthesis does not load the machine during a level.
            recording = Path(recordings) / synthesise_recording(Path(recordings), analysis_s, 100.0)
        proc, url, startup = start_server("--recordings", recordings)
        try:
            info = httpx.get(url + "api/info", timeout=10.0).json()
            levels = [asyncio.run(_level(url, proc.pid, n, seconds, drive_hz)) for n in viewers]
            analysis = None
            if recording is not None:
                analysis = asyncio.run(_analysis_case(url, proc.pid, recording, analysis_s, seconds, drive_hz))
        finally:
            stopping = time.monotonic()
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            shutdown = time.monotonic() - stopping
    return {
        "bench": "latency",
        "control_rate_hz": info["control_rate_hz"],
        "control_period_ms": round(1e3 / info["control_rate_hz"], 2),
        "state_rate_hz": info["state_rate_hz"],
        "seconds_per_level": seconds,
        "cpu_count": os.cpu_count(),
        "startup_s": round(startup, 2),
        "shutdown_s": round(shutdown, 2),
        "shutdown_exit_code": proc.returncode,
        "levels": levels,
        "analysis": analysis,
    }


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result, for docs/bench.json and the README. None is
    scaled by the calibration: latency and lateness here are mostly the machine's other load
    and the scheduler (see `timer_baseline_ms`), not CPU speed."""
    f = machine.figure
    items = [f("startup_s", "`archimede serve` start-up to healthy", result["startup_s"], "s"),
             f("shutdown_s", "shutdown on SIGINT", result["shutdown_s"], "s")]
    for level in result["levels"]:
        n = level["viewers"]
        items += [
            f(f"viewers_{n}.latency_p50_ms", f"{n} viewers: command→state p50", level["latency_ms"]["p50"], "ms"),
            f(f"viewers_{n}.latency_p99_ms", f"{n} viewers: command→state p99", level["latency_ms"]["p99"], "ms"),
            f(f"viewers_{n}.loop_lateness_p50_ms", f"{n} viewers: control-loop lateness p50",
              level["loop_lateness_ms"].get("p50"), "ms"),
            f(f"viewers_{n}.loop_lateness_p99_ms", f"{n} viewers: control-loop lateness p99",
              level["loop_lateness_ms"].get("p99"), "ms"),
            f(f"viewers_{n}.loop_compute_p50_ms", f"{n} viewers: compute per control tick p50",
              level["loop_compute_ms"].get("p50"), "ms"),
            f(f"viewers_{n}.server_cpu_percent", f"{n} viewers: server CPU", level["server_cpu_percent"], "% of a core"),
            f(f"viewers_{n}.timer_baseline_p99_ms", f"{n} viewers: bare 100 Hz sleep loop's lateness p99 (the machine)",
              level["timer_baseline_ms"]["p99"], "ms"),
        ]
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
    parser.add_argument("--viewers", default="1,10,30", help="comma-separated viewer counts")
    parser.add_argument("--seconds", type=float, default=8.0, help="measurement window per level [s]")
    parser.add_argument("--drive-hz", type=float, default=20.0, help="drive frames per second")
    parser.add_argument("--analysis-s", type=float, default=60.0,
                        help="length of the recording the analysis case analyses [s]; 0 skips the case")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    counts = [int(v) for v in args.viewers.split(",")]
    if any(c < 0 for c in counts) or not (0 < args.seconds <= 600) or not (1.0 <= args.drive_hz <= 100.0):
        parser.error("viewers must be >= 0, seconds in (0, 600], drive-hz in [1, 100]")
    if not (args.analysis_s == 0 or 3 * SYNTH_IDLE_S <= args.analysis_s <= 600):
        parser.error(f"analysis-s must be 0 (skip) or in [{3 * SYNTH_IDLE_S:g}, 600] s")
    settings = {"viewers": counts, "seconds_per_level": args.seconds, "drive_hz": args.drive_hz,
                "analysis_recording_s": args.analysis_s}
    return machine.main_for("latency", args,
                            lambda: measure(counts, args.seconds, args.drive_hz, args.analysis_s), figures, settings)


if __name__ == "__main__":
    raise SystemExit(main())
