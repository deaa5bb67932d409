"""The load `archimede bench hostile` puts on a server, each kind in a process of its own so its
GIL and its event loop do not skew the measuring client's:

- `python -m bench.hostile_load URL viewers N`: N teleop WebSocket viewers (the page's 30 Hz
  state stream). Each notes when every state frame arrives (its own clock) and the frame's
  loop time (the state's `time`, read without parsing the frame); after a `start` line on stdin
  the largest gap of each, until stdin closes.
- `python -m bench.hostile_load URL flood N`: N threads, each cycling as fast as it is answered
  through GET /api/preview (horizon 30 s), GET /api/regions and POST /api/regions, with values
  varied so no cache helps, as a hostile page's no-cors requests: a foreign Origin and
  `Sec-Fetch-Site: cross-site`. It counts the answers by status, from `start` on.

Both print {"ready": true} when connected, then one JSON line of results when stdin closes.
"""

from __future__ import annotations

import argparse
import asyncio
import http.client
import json
import os
import random
import subprocess
import sys
import threading
import time
import urllib.parse

import websockets
from websockets.asyncio.client import connect

#: What a hostile page's requests carry (a browser adds both to a cross-site no-cors request).
HOSTILE_HEADERS = {"Origin": "http://hostile.example", "Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "no-cors"}
#: The head of every state frame (app.serialize: compact JSON, type first, then time).
STATE_HEAD = '{"type":"state","time":'
MODES = ("general_ackermann", "symmetric_ackermann", "outer_ackermann", "car_like", "in_place", "parallel")


class _Gaps:
    """The largest gap between one viewer's state frames, by arrival [s] and by loop time [s]."""

    __slots__ = ("last_arrival", "last_time", "arrival", "loop", "frames")

    def __init__(self) -> None:
        self.last_arrival = self.last_time = None
        self.arrival = self.loop = 0.0
        self.frames = 0

    def note(self, text: str) -> None:
        now = time.perf_counter()
        end = text.find(",", len(STATE_HEAD))
        stamp = float(text[len(STATE_HEAD):end])
        if self.last_arrival is not None:
            self.arrival = max(self.arrival, now - self.last_arrival)
            self.loop = max(self.loop, stamp - self.last_time)
        self.last_arrival, self.last_time = now, stamp
        self.frames += 1

    def restart(self) -> None:
        self.arrival = self.loop = 0.0
        self.frames = 0


async def _viewer(ws, gaps: _Gaps) -> None:
    try:
        async for text in ws:
            if isinstance(text, str) and text.startswith(STATE_HEAD):
                gaps.note(text)
    except websockets.exceptions.ConnectionClosed:
        pass


async def _viewers(url: str, count: int) -> dict:
    base = "ws" + url[len("http"):] + "api/teleop"
    sockets = [await connect(base, compression=None, max_size=None) for _ in range(count)]
    gaps = [_Gaps() for _ in sockets]
    tasks = [asyncio.create_task(_viewer(ws, g)) for ws, g in zip(sockets, gaps, strict=False)]
    print(json.dumps({"ready": True}), flush=True)
    await asyncio.to_thread(sys.stdin.readline)  # "start"
    for g in gaps:
        g.restart()
    await asyncio.to_thread(sys.stdin.read)  # until the bench closes our stdin
    result = {
        "viewers": count,
        "closed_early": sum(task.done() for task in tasks),
        "max_gap_s": max((g.arrival for g in gaps), default=None),
        "max_loop_time_gap_s": max((g.loop for g in gaps), default=None),
        "frames": sum(g.frames for g in gaps),
    }
    for ws in sockets:
        await ws.close()
    await asyncio.gather(*tasks, return_exceptions=True)
    return result


def _requests(rng: random.Random):
    """The hostile requests, forever: (method, path, body)."""
    while True:
        vx, wz = rng.uniform(-0.7, 0.7), rng.uniform(-0.5, 0.5)
        yield "GET", f"/api/preview?vx={vx:.4f}&wz={wz:.4f}&horizon=30", None
        mode, extent = rng.choice(MODES), rng.uniform(1.0, 50.0)
        yield "GET", f"/api/regions?mode={mode}&extent={extent:.4f}", None
        body = {"steer_limits_deg": [[-rng.uniform(30, 120), rng.uniform(30, 120)]] * 4,
                "lx": rng.uniform(0.2, 1.0), "ly": rng.uniform(0.2, 1.0), "extent": extent}
        yield "POST", "/api/regions", json.dumps(body)  # a no-cors POST: text/plain


class Flood:
    """`threads` threads requesting as fast as they are answered; counts by (path, status)."""

    def __init__(self, url: str, threads: int) -> None:
        parts = urllib.parse.urlsplit(url)
        self.host, self.port = parts.hostname, parts.port
        self.counting = False
        self.stopping = threading.Event()
        self.counts: dict[str, int] = {}
        self.errors = 0
        self._lock = threading.Lock()
        self.threads = [threading.Thread(target=self._run, args=(seed,), daemon=True) for seed in range(threads)]

    def _run(self, seed: int) -> None:
        rng = random.Random(seed)
        connection = http.client.HTTPConnection(self.host, self.port, timeout=30)
        for method, path, body in _requests(rng):
            if self.stopping.is_set():
                break
            headers = dict(HOSTILE_HEADERS)
            if body is not None:
                headers["Content-Type"] = "text/plain;charset=UTF-8"
            try:
                connection.request(method, path, body=body, headers=headers)
                response = connection.getresponse()
                response.read()
                status = response.status
                if response.getheader("connection", "").lower() == "close":
                    connection.close()
            except (OSError, http.client.HTTPException):
                status = None
                connection.close()
                connection = http.client.HTTPConnection(self.host, self.port, timeout=30)
            if self.counting:
                key = f"{method} {path.split('?')[0]} {status}"
                with self._lock:
                    self.counts[key] = self.counts.get(key, 0) + 1
                    self.errors += status is None
        connection.close()


def _flood(url: str, threads: int) -> dict:
    flood = Flood(url, threads)
    for thread in flood.threads:
        thread.start()
    print(json.dumps({"ready": True}), flush=True)
    sys.stdin.readline()  # "start"
    flood.counting = True
    started = time.perf_counter()
    sys.stdin.read()
    flood.counting = False
    wall = time.perf_counter() - started
    flood.stopping.set()
    for thread in flood.threads:
        thread.join(35.0)
    total = sum(flood.counts.values())
    return {"threads": threads, "requests": total, "requests_per_s": round(total / wall, 1),
            "by_status": dict(sorted(flood.counts.items())), "connection_errors": flood.errors}


class LoadProcess:
    """One `python -m bench.hostile_load URL KIND N` process: started and connected on
    construction, at niceness `nice`; start() begins its counting, close() ends it and returns its
    results."""

    def __init__(self, url: str, kind: str, count: int, nice: int = 0) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "bench.hostile_load", url, kind, str(count)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     preexec_fn=(lambda: os.nice(nice)) if nice else None)
        line = self.proc.stdout.readline()
        if not line or not json.loads(line).get("ready"):
            self.proc.kill()
            raise RuntimeError(f"the {kind} process did not connect (exit {self.proc.wait()})")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def start(self) -> None:
        self.proc.stdin.write("start\n")
        self.proc.stdin.flush()

    def close(self) -> dict:
        out, _ = self.proc.communicate(input="", timeout=90.0)
        return json.loads(out.strip().splitlines()[-1])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.hostile_load", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("url", help="the server, http://127.0.0.1:PORT/")
    parser.add_argument("kind", choices=("viewers", "flood"))
    parser.add_argument("count", type=int, help="viewers, or flooding threads")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error("count must be >= 1")
    result = asyncio.run(_viewers(args.url, args.count)) if args.kind == "viewers" else _flood(args.url, args.count)
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
