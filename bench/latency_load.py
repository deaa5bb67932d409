"""The load `archimede bench latency` puts on a server: one driver that measures the echo, and
the viewers, which run in a process of their own (`python -m bench.latency_load URL --teleop N
--viser M`) so that reading their frames does not delay the driver's event loop: the echo
measured is the server's, not the bench's own backlog.

A teleop viewer is the teleop page's state stream (WS /api/teleop, watching); a viser viewer is
the 3-D viewer (the /viser relay, with viser's subprotocol). Both read everything they are sent
and parse nothing. The driver holds control and sends a drive frame at `drive_hz` [Hz] (each
send jittered about a fixed grid, see JITTER) with a new vx [m/s] each time; a command's echo is the first state frame that
shows it or a command sent after it (a command the loop skipped because a newer one came in the
same tick is echoed by that newer one's state).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import subprocess
import sys
import time

import httpx
import msgspec
import viser
import websockets
from websockets.asyncio.client import connect

#: The drive values: vx = BASE + STEP * (k mod CYCLE) [m/s], distinct within a cycle.
VX_BASE, VX_STEP, VX_CYCLE = 0.05, 0.001, 100
#: The driver's sends leave their grid slots by up to this share of a period, either way (at
#: 50 Hz, +-5 ms: one control period in all, so every phase against the ticks is as likely).
JITTER = 0.25
SEED = 12
#: How long the viewers and the driver may take to be connected and the rover to drive [s].
WARMUP_TIMEOUT = 60.0
#: Settling time after the warm-up, before a measurement may start [s].
SETTLE_S = 1.0
#: How long the rover may take to stop after the load goes [s].
STOP_TIMEOUT = 10.0
#: What a browser's viser client sends first: viser counts a client as connected (and builds
#: its per-tab GUI) from its first camera pose on.
CAMERA = {
    "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, -3.0, 2.0), "fov": 1.0,
    "near": 0.01, "far": 100.0, "image_height": 720, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
}


def _ws_base(url: str) -> str:
    return "ws" + url[len("http"):]


async def _drain(ws, counter: list[int]) -> None:
    try:
        async for _ in ws:
            counter[0] += 1
    except websockets.exceptions.ConnectionClosed:
        pass


async def _viewers(url: str, teleop: int, viser_count: int) -> int:
    """Connect the viewers, say so on stdout, read until stdin closes; the frames received."""
    base = _ws_base(url)
    received, sockets = [0], []
    for _ in range(viser_count):
        ws = await connect(base + "viser", subprotocols=[f"viser-v{viser.__version__}"], max_size=None, compression=None)
        await ws.send(msgspec.msgpack.encode(CAMERA))
        sockets.append(ws)
    for _ in range(teleop):
        sockets.append(await connect(base + "api/teleop", compression=None))
    tasks = [asyncio.create_task(_drain(ws, received)) for ws in sockets]
    print(json.dumps({"ready": True}), flush=True)
    await asyncio.to_thread(sys.stdin.read)  # the bench closes our stdin when it is done
    for ws in sockets:
        await ws.close()
    await asyncio.gather(*tasks, return_exceptions=True)
    return received[0]


class Viewers:
    """The viewers' process: `teleop` teleop and `viser` viser viewers on the server at `url`."""

    def __init__(self, url: str, teleop: int, viser_count: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bench.latency_load", url, "--teleop", str(teleop), "--viser", str(viser_count)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )
        line = self.proc.stdout.readline()
        if not line or not json.loads(line).get("ready"):
            self.proc.kill()
            raise RuntimeError(f"the viewers did not connect (exit {self.proc.wait()})")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def close(self) -> int:
        """Disconnect them; the frames they received."""
        out, _ = self.proc.communicate(input="", timeout=60.0)
        return json.loads(out.strip().splitlines()[-1])["frames"]


class Driver:
    """Holds control and measures command -> state latency (the echo) [s]."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.pending: list[tuple[int, float]] = []  # (k, send time), oldest first, not yet echoed
        self.latencies: list[float] = []
        self.superseded = 0  # echoed by a newer command's state
        self.recording = False
        self.frames = 0
        self.sent = 0
        self.send_late: list[float] = []  # how late each send was behind its schedule [s]

    async def read(self) -> None:
        try:
            async for text in self.ws:
                now = time.perf_counter()  # before parsing: the echo ends when the frame is here
                frame = json.loads(text)
                if frame["type"] != "state":
                    continue
                self.frames += 1
                key = round((frame["command"]["vx"] - VX_BASE) / VX_STEP)
                if not 0 <= key < VX_CYCLE:  # a stopped rover's zero command, not one of ours
                    continue
                # The newest pending command with this key; it echoes every older one too.
                hit = next((i for i in range(len(self.pending) - 1, -1, -1) if self.pending[i][0] % VX_CYCLE == key), None)
                if hit is None:
                    continue
                echoed, self.pending = self.pending[: hit + 1], self.pending[hit + 1 :]
                if self.recording:
                    self.latencies += [now - sent for _, sent in echoed]
                    self.superseded += len(echoed) - 1
        except websockets.exceptions.ConnectionClosed:
            pass

    async def drive(self, rate_hz: float, stop: asyncio.Event) -> None:
        # Each send at a random offset of up to +-JITTER periods from its slot on a fixed grid: on
        # the grid alone, the sends would keep one phase against the control loop's ticks (both
        # periodic on one clock), and the echo would measure that phase, not the loop's range.
        rng = random.Random(SEED)
        k, period, grid = 0, 1.0 / rate_hz, time.perf_counter()
        due = grid
        while not stop.is_set():
            now = time.perf_counter()
            if self.recording:
                self.send_late.append(now - due)
                self.sent += 1
            self.pending.append((k, now))
            del self.pending[:-VX_CYCLE]  # a key is reused after a cycle: older ones can no longer be told apart
            await self.ws.send(json.dumps({"type": "drive", "vx": VX_BASE + VX_STEP * (k % VX_CYCLE), "vy": 0.0, "wz": 0.0}))
            k += 1
            grid = max(grid + period, time.perf_counter() - period * JITTER)  # fell behind: no burst
            due = grid + period * rng.uniform(-JITTER, JITTER)
            await asyncio.sleep(due - time.perf_counter())

    def reset(self) -> None:
        self.latencies, self.send_late, self.superseded, self.sent = [], [], 0, 0


class Session:
    """`teleop` teleop and `viser` viser viewers (in their own process) and one driver holding
    control at `drive_hz`, on the server at `url`, for an `async with` block; `http` is an API
    client, `driver` the Driver, `viewers` the Viewers (None without any)."""

    def __init__(self, url: str, teleop: int, viser_count: int, drive_hz: float) -> None:
        self.url, self.teleop, self.viser, self.drive_hz = url, teleop, viser_count, drive_hz
        self.http: httpx.AsyncClient | None = None
        self.driver: Driver | None = None
        self.viewers: Viewers | None = None
        self.viewer_frames = 0
        self._tasks: list[asyncio.Task] = []
        self._driver_ws = None
        self._stop = asyncio.Event()

    async def __aenter__(self) -> Session:
        try:
            await self._open()
        except BaseException:
            await self.__aexit__()
            raise
        return self

    async def _open(self) -> None:
        self.http = httpx.AsyncClient(base_url=self.url, timeout=10.0)
        if self.teleop or self.viser:
            self.viewers = await asyncio.to_thread(Viewers, self.url, self.teleop, self.viser)
        self._driver_ws = await connect(_ws_base(self.url) + "api/teleop", compression=None)
        self.driver = Driver(self._driver_ws)
        self._tasks.append(asyncio.create_task(self.driver.read()))
        await self._driver_ws.send(json.dumps({"type": "take_control"}))
        self._tasks.append(asyncio.create_task(self.driver.drive(self.drive_hz, self._stop)))
        deadline = time.monotonic() + WARMUP_TIMEOUT
        while True:
            diagnostics = (await self.http.get("api/diagnostics")).json()
            state = (await self.http.get("api/state")).json()
            if (diagnostics["viser_clients"] >= self.viser and diagnostics["teleop_clients"] >= self.teleop + 1
                    and state["phase"] == "drive"):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"the load did not come up within {WARMUP_TIMEOUT} s: {diagnostics}, phase {state['phase']}")
            await asyncio.sleep(0.2)
        await asyncio.sleep(SETTLE_S)

    async def __aexit__(self, *exc) -> None:
        self._stop.set()
        if self._driver_ws is not None:
            await self._driver_ws.close()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.viewers is not None:
            self.viewer_frames = await asyncio.to_thread(self.viewers.close)
        if self.http is None:
            return
        # Let the rover stop before the next case.
        deadline = time.monotonic() + STOP_TIMEOUT
        while (await self.http.get("api/state")).json()["phase"] != "idle" and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        await self.http.aclose()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.latency_load", description=__doc__)
    parser.add_argument("url", help="the server, http://127.0.0.1:PORT/")
    parser.add_argument("--teleop", type=int, default=0, help="teleop viewers")
    parser.add_argument("--viser", type=int, default=0, help="viser viewers")
    args = parser.parse_args(argv)
    if args.teleop < 0 or args.viser < 0:
        parser.error("viewer counts must be >= 0")
    frames = asyncio.run(_viewers(args.url, args.teleop, args.viser))
    print(json.dumps({"frames": frames}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
