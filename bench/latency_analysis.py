"""The analysis case of `archimede bench latency`: does analysing a recording through the API
disturb the control loop?

A recording of `recording_s` seconds is synthesised with the project's own SessionRecorder (a
steady arc at the control rate, the truth slipping behind the odometry) into the server's
recordings directory. With one teleop and one viser viewer and the driver, the loop lateness is
measured over one window with nothing else running (`idle`), then over one window during which
the recording is analysed back to back through GET /api/recordings/NAME/analysis (`alongside`;
each analysis is forced to rebuild by moving the file's mtime). The analyses run in the
server's analysis worker process, so `alongside` should differ from `idle` by what a second
busy process costs the machine, not by GIL contention; the CPU of the server and of the worker
over each window shows where the work went. The loop keeps the timing of its last 2048 ticks
(20.48 s at 100 Hz): `loop_ticks` says what a window covers.
"""

from __future__ import annotations

import asyncio
import os
import time
from pathlib import Path

import httpx
import numpy as np

from backend.interface import WHEEL_NAMES
from backend.state import Phase, RoverState, WheelState
from bench.latency_load import Session
from bench.live import cpu_seconds, ms, start_timer, timer_result
from kinematics import RoverGeometry, integrate_se2
from recording import SessionRecorder

#: The synthesised recording: a steady left arc [vx m/s, vy m/s, wz rad/s] between two idle
#: stretches of SYNTH_IDLE_S [s]; the truth covers (1 - SYNTH_SLIP) of the odometry's step.
SYNTH_TWIST = (0.3, 0.0, 0.05)
SYNTH_IDLE_S = 1.0
SYNTH_SLIP = 0.05
SYNTH_WHEEL_SET = "low_grousers"
#: How long one analysis through the API may take before the bench gives up [s].
ANALYSIS_TIMEOUT = 300.0


def synthesise_recording(directory: Path, seconds: float, rate_hz: float) -> str:
    """Write a recording of `seconds` [s] at `rate_hz` [Hz] into `directory` with the project's
    SessionRecorder; its file name. The states are a steady arc (SYNTH_TWIST) between idle
    stretches, with the wheels' steering and rates that realise it and a slipping truth."""
    geometry = RoverGeometry.archimede(SYNTH_WHEEL_SET)
    recorder = SessionRecorder(directory, geometry=geometry, fsync=False)
    recorder.start({"session": "sim", "backend": "sim", "wheel_set": SYNTH_WHEEL_SET, "soil": None,
                    "note": "synthesised by archimede bench latency"})
    twist = np.array(SYNTH_TWIST)
    # Each wheel's contact velocity v_i = (vx - wz y_i, vy + wz x_i) [m/s].
    x, y = geometry.wheel_positions.T
    velocity = np.column_stack([twist[0] - twist[2] * y, twist[1] + twist[2] * x])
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


def _touch(path: Path) -> None:
    """Move the file's mtime on, so the server's report cache is stale and the next analysis rebuilds."""
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))


async def _window(http: httpx.AsyncClient, pid: int, worker_pid: int, seconds: float, work=None) -> dict:
    """Loop timing, and the CPU of the server and of its analysis worker, over `seconds` [s]
    while `work()` (a coroutine function, if any) runs; work is started again as long as the
    window lasts, and the window ends when the last one has."""
    overruns_before = (await http.get("api/diagnostics")).json()["overruns"]
    timer = start_timer(seconds)
    cpu_before, worker_before, started = cpu_seconds(pid), cpu_seconds(worker_pid), time.monotonic()
    done = []
    while time.monotonic() - started < seconds:
        if work is None:
            await asyncio.sleep(seconds - (time.monotonic() - started))
        else:
            done.append(await work())
    wall = time.monotonic() - started
    cpu, worker_cpu = cpu_seconds(pid) - cpu_before, cpu_seconds(worker_pid) - worker_before
    diagnostics = (await http.get("api/diagnostics", params={"window_s": min(wall, 60.0)})).json()
    timer_ms = await asyncio.to_thread(timer_result, timer)
    return {
        "window_s": round(wall, 2),
        "loop_lateness_ms": ms(diagnostics["lateness_s"]),
        "loop_compute_ms": ms(diagnostics["compute_s"]),
        "loop_overruns": diagnostics["overruns"] - overruns_before,
        "loop_ticks": diagnostics["window_ticks"],
        "server_process_cpu_percent": round(100.0 * cpu / wall, 1),
        "worker_process_cpu_percent": round(100.0 * worker_cpu / wall, 1),
        "timer_baseline_ms": timer_ms,
        "done": done,
    }


async def analysis_case(url: str, pid: int, path: Path, recording_s: float, seconds: float, drive_hz: float) -> dict:
    """Loop lateness with nothing else running, then with `path` analysed back to back."""
    name = path.name

    async with Session(url, 1, 1, drive_hz) as session:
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
