"""Fixtures for the server tests: real `archimede serve` processes (uvicorn on an ephemeral
127.0.0.1 port, simulation backend) and a small synchronous teleop WebSocket client.

Everything waits by polling a condition against a deadline; nothing sleeps to synchronise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
import websockets.sync.client

#: Generous bounds on waiting for a condition [s]; a healthy run meets them far sooner.
DEADLINE = 20.0
#: Pause between two polls of /api/state inside a deadline loop [s], so a waiting test does not
#: compete with the 100 Hz control loop for the two cores.
POLL_INTERVAL = 0.02
START_DEADLINE = 60.0
#: Control-loop time a "no motion" check lets pass after a request [s]: ten ticks at 100 Hz,
#: longer than a command takes from the API to the loop's next tick.
LOOP_SETTLE = 0.1
#: How long a test's HTTP request may wait for its answer [s]: sized for a loaded, slow 2-core
#: machine, where a report made by the analysis worker (niceness +10, behind every other
#: server of the suite) was seen to take over 10 s. A healthy answer comes far sooner.
REQUEST_TIMEOUT = 60.0
#: The checkout's root: devtools/ lives there.
CHECKOUT = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def repeating(send, period: float):
    """Call `send()` every `period` seconds from a thread while the block runs (a client that
    keeps holding a key); a failed send is retried at the next period."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            with contextlib.suppress(Exception):
                send()
            stop.wait(period)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


@dataclasses.dataclass
class ServerProcess:
    proc: subprocess.Popen
    url: str  # http://127.0.0.1:PORT/
    stderr_lines: list[str]
    stdout_lines: list[str] = dataclasses.field(default_factory=list)  # up to the URL line

    @property
    def ws_url(self) -> str:
        return "ws" + self.url[len("http") :]

    def client(self, **kwargs) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=REQUEST_TIMEOUT, **kwargs)

    def state(self) -> dict:
        return httpx.get(self.url + "api/state", timeout=REQUEST_TIMEOUT).json()

    def release(self, http: httpx.Client) -> httpx.Response:
        """POST /api/estop/release with `http` (its headers: token, Origin), naming the e-stop
        generation the server shows now, as an operator who has seen the latest state."""
        return http.post("api/estop/release", params={"generation": self.state()["estop_generation"]})

    def wait_state(self, predicate, deadline: float = DEADLINE) -> dict:
        end = time.monotonic() + deadline
        while True:
            state = self.state()
            if predicate(state):
                return state
            if time.monotonic() > end:
                raise AssertionError(f"state condition not met within {deadline} s; last state: {state}")
            time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait

    def later_state(self, seconds: float = LOOP_SETTLE) -> dict:
        """A state from at least `seconds` of control-loop time after now: one the loop made
        after it had ticked on whatever request was just sent (a check of "no motion" on the
        state read at once would pass before a tick could move anything)."""
        start = self.state()["time"]
        return self.wait_state(lambda state: state["time"] >= start + seconds)

    def stop(self) -> int:
        """Ctrl-C, as a person would; the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(DEADLINE)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def start_server(*args: str, env: dict | None = None) -> ServerProcess:
    """`archimede serve --port 0 ARGS` in a subprocess; returns once /api/health says ok."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
    for name in list(full_env):
        if name.startswith("ARCHIMEDE_") and (env is None or name not in env):
            del full_env[name]
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=full_env,
    )
    lines: queue.Queue[str] = queue.Queue()
    stderr_lines: list[str] = []
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    threading.Thread(target=lambda: stderr_lines.extend(proc.stderr), daemon=True).start()
    end = time.monotonic() + START_DEADLINE
    url = None
    stdout_lines: list[str] = []
    while url is None:
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise RuntimeError(f"server did not start (exit {proc.poll()}): {''.join(stderr_lines)}")
        with contextlib.suppress(queue.Empty):
            stdout_lines.append(lines.get(timeout=0.5))
            match = re.search(r"http://127\.0\.0\.1:\d+/", stdout_lines[-1])
            url = match.group(0) if match else None
    server = ServerProcess(proc, url, stderr_lines, stdout_lines)
    while True:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(url + "api/health", timeout=5.0).json()["status"] == "ok":
                return server
        if time.monotonic() > end:
            server.stop()
            raise RuntimeError(f"server never became healthy: {''.join(stderr_lines)}")
        time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop, not a wait


class Teleop:
    """A teleop WebSocket client: send messages, read frames until a condition holds, and hold a
    drive input (a thread sending drive frames at 20 Hz, as a held key would). A reader thread
    drains the socket, as a browser tab does."""

    def __init__(self, server: ServerProcess, token: str | None = None, headers: dict | None = None) -> None:
        url = server.ws_url + "api/teleop" + (f"?token={token}" if token is not None else "")
        self.ws = websockets.sync.client.connect(url, additional_headers=headers, open_timeout=10)
        self._send_lock = threading.Lock()
        self._frames: queue.Queue[dict | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.errors: list[str] = []
        self.last_state: dict | None = None
        self.hello = self.next_of("hello")
        self.id = self.hello["client_id"]

    def _read(self) -> None:
        with contextlib.suppress(Exception):
            for text in self.ws:
                self._frames.put(json.loads(text))
        self._frames.put(None)

    def send(self, message: dict | str | bytes) -> None:
        with self._send_lock:
            self.ws.send(json.dumps(message) if isinstance(message, dict) else message)

    def frame(self, timeout: float = DEADLINE) -> dict:
        try:
            frame = self._frames.get(timeout=timeout)
        except queue.Empty:
            raise AssertionError(f"no frame within {timeout:.1f} s") from None
        if frame is None:
            self._frames.put(None)
            raise AssertionError("the server closed the socket")
        if frame["type"] == "error":
            self.errors.append(frame["message"])
        elif frame["type"] == "state":
            self.last_state = frame
        return frame

    def next_of(self, kind: str, deadline: float = DEADLINE) -> dict:
        end = time.monotonic() + deadline
        while True:
            frame = self.frame(timeout=max(0.01, end - time.monotonic()))
            if frame["type"] == kind:
                return frame

    def wait_state(self, predicate, deadline: float = DEADLINE) -> dict:
        end = time.monotonic() + deadline
        state = None
        while True:
            try:
                state = self.next_of("state", deadline=max(0.01, end - time.monotonic()))
            except AssertionError as error:  # no frame before the deadline: say what was seen last
                raise AssertionError(f"state condition not met within {deadline} s ({error}); last state: {state}") from None
            if predicate(state):
                return state
            if time.monotonic() > end:
                raise AssertionError(f"state condition not met within {deadline} s; last state: {state}")

    def release_estop(self) -> None:
        """Send estop_release naming the e-stop generation of the last state this client read,
        as the page does with the one it shows."""
        if self.last_state is None:
            self.wait_state(lambda s: True)
        self.send({"type": "estop_release", "generation": self.last_state["estop_generation"]})

    def wait_error(self, deadline: float = DEADLINE) -> str:
        """The next error message (including ones already received and not yet consumed)."""
        end = time.monotonic() + deadline
        while not self.errors:
            self.frame(timeout=max(0.01, end - time.monotonic()))
        return self.errors.pop(0)

    def take_control(self) -> dict:
        """Take the lease; the first state that shows it. Fails on a refusal."""
        self.errors.clear()
        self.send({"type": "take_control"})

        def taken(state: dict) -> bool:
            if self.errors:
                raise AssertionError(f"take_control refused: {self.errors[0]}")
            return state["lease_holder"] == self.id

        return self.wait_state(taken)

    def _repeating(self, message: dict, period: float):
        """Send `message` every `period` seconds, from a thread, while the block runs."""
        return repeating(lambda: self.send(message), period)

    def hold(self, vx: float = 0.0, vy: float = 0.0, wz: float = 0.0, period: float = 0.05):
        """Send a drive frame every `period` seconds while the block runs."""
        return self._repeating({"type": "drive", "vx": vx, "vy": vy, "wz": wz}, period)

    def renewing(self, period: float = 0.2):
        """Renew the control lease (take_control, no drive input) every `period` seconds while
        the block runs, so the lease cannot lapse whatever the block waits for."""
        return self._repeating({"type": "take_control"}, period)

    def close(self) -> None:
        self.ws.close()


def restore(server: ServerProcess, token: str | None = None) -> None:
    """Bring a shared server back to a known state: lease free, e-stop released, default mode
    and limits, rover stopped (where it is: tests measure motion relative to their start)."""
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with server.client(headers=headers) as http:
        server.wait_state(lambda s: s["lease_holder"] is None)
        assert server.release(http).status_code == 200
        assert http.put("api/mode", json={"mode": "symmetric_ackermann", "policy": "paper"}).status_code == 200
        assert http.put("api/limits", json={"max_linear": 0.4, "max_angular": 1.0}).status_code == 200
    server.wait_state(
        lambda s: s["phase"] == "idle"
        and s["mode"] == "symmetric_ackermann"
        and all(abs(w["speed"]) < 0.05 for w in s["wheels"])
        and s["message"] == ""
    )


@contextlib.contextmanager
def emulator_process(*args: str):
    """`python -m devtools.rover_emulator --port 0 ARGS` for the block; yields the JSON line it
    announces itself with (url, ports), and stops it after. Runs in the checkout's root, where
    `-m` finds devtools/ (a development package, not installed with the product)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "devtools.rover_emulator", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=CHECKOUT,
    )
    try:
        yield json.loads(proc.stdout.readline())
    finally:
        proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)
        if proc.poll() is None:
            proc.kill()


@pytest.fixture(scope="session")
def run_emulator():
    """emulator_process(*args): a context manager running the project's rosbridge emulator."""
    return emulator_process


@pytest.fixture(scope="session")
def launch():
    """start_server(*args, env=None) -> ServerProcess; stop it with .stop()."""
    return start_server


@pytest.fixture(scope="session")
def restore_server():
    """restore(server, token=None): back to a known state before a test."""
    return restore


@pytest.fixture(scope="session")
def app_server():
    server = start_server()
    yield server
    server.stop()


@pytest.fixture
def teleop_factory():
    opened: list[Teleop] = []

    def make(server: ServerProcess, **kwargs) -> Teleop:
        client = Teleop(server, **kwargs)
        opened.append(client)
        return client

    yield make
    for client in opened:
        with contextlib.suppress(Exception):
            client.close()


@pytest.fixture
def srv(app_server):
    """The shared server, restored before each test."""
    restore(app_server)
    return app_server
