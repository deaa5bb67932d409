"""A live `archimede serve` process for the benches that measure one: start it, read its CPU
time, stop it; the bare 100 Hz sleep loop that says how late the machine itself is; and the
statistics the latency benches report.

Times in seconds unless a name says `_ms`; CPU time is utime + stime from /proc [s].
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import httpx
import numpy as np

#: How long the server may take to become healthy [s].
START_TIMEOUT = 60.0
#: How long a SIGINT may take to stop it before it is killed [s].
STOP_TIMEOUT = 30.0
#: The bare sleep loop: 100 Hz on an Event wait, in a process of its own, printing its lateness.
_TIMER = """
import json, sys, threading, time
seconds, period = float(sys.argv[1]), 0.01
late, wait, next_t = [], threading.Event().wait, time.monotonic()
end = next_t + seconds
while next_t < end:
    next_t += period
    wait(max(0.0, next_t - time.monotonic()))
    late.append(time.monotonic() - next_t)
late.sort()
print(json.dumps({"p50": round(late[len(late) // 2] * 1e3, 2), "p99": round(late[int(len(late) * 0.99)] * 1e3, 2),
                  "p999": round(late[int(len(late) * 0.999)] * 1e3, 2), "max": round(late[-1] * 1e3, 2)}))
"""


def stats_ms(values: list[float]) -> dict:
    """p50, p99 and max [ms] of `values` [s], and how many there were."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    array = np.asarray(values) * 1e3
    p50, p99 = np.percentile(array, [50, 99])
    return {"p50": round(float(p50), 2), "p99": round(float(p99), 2), "max": round(float(array.max()), 2), "n": len(values)}


def ms(timing: dict) -> dict:
    """A dict of times [s] (None allowed) in ms, rounded."""
    return {k: None if v is None else round(v * 1e3, 2) for k, v in timing.items()}


def cpu_seconds(pid: int) -> float:
    """CPU time [s] the process `pid` has used so far (all its threads)."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_server(*args: str, announced: list[str] | None = None) -> tuple[subprocess.Popen, str, float]:
    """`archimede serve --port 0 ARGS` (simulation); the process, its URL and its start-up time [s].
    `announced`, when given, receives the lines the server printed up to its URL (the Foxglove
    server's URL comes before it)."""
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
        if announced is not None:
            announced.append(line)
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


def stop_server(proc: subprocess.Popen) -> float:
    """SIGINT, then a kill after STOP_TIMEOUT; how long it took to stop [s]."""
    stopping = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(STOP_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return time.monotonic() - stopping


def start_timer(seconds: float) -> subprocess.Popen:
    """Start the bare 100 Hz sleep loop for `seconds` [s]; read it with timer_result()."""
    return subprocess.Popen([sys.executable, "-c", _TIMER, str(seconds)], stdout=subprocess.PIPE, text=True)


def timer_result(proc: subprocess.Popen) -> dict:
    """The sleep loop's lateness p50, p99, p99.9 and max [ms] (blocks until it has finished)."""
    out, _ = proc.communicate()
    return json.loads(out)
