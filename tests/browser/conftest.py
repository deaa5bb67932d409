"""Fixtures for the browser tests: a real `archimede serve` process (simulation backend, ephemeral
127.0.0.1 port) and a real headless Chromium driven by Playwright's sync API.

Everything waits by polling a condition against a deadline; nothing sleeps to synchronise. Tabs
open without the 3-D viewer unless a test asks for it (`viewer_page`).
Skipped (with the reason) only when /usr/bin/chromium is missing, and failed then under CI.
"""

from __future__ import annotations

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

# Where Debian's chromium is and the flags it needs here: one home, shared with `archimede bench page`.
from bench.page import CHROMIUM, CHROMIUM_ARGS, VIEWPORT

#: Generous bounds on waiting [s]; a healthy run meets them far sooner. Software WebGL makes the
#: browser slow on two cores, so these are about liveness, never about speed.
START_DEADLINE = 90.0
DEADLINE = 30.0
#: Pause between two polls of a condition [s]: a poll interval, not a synchronisation. Without
#: it wait_state would ask /api/state back to back and take CPU from the server and the browser.
POLL_S = 0.02
_URL_LINE = re.compile(r"Archimede teleop: (http://127\.0\.0\.1:\d+/)")
#: The checkout under test: the server runs its code even from another directory (without it,
#: a venv installed editable from another checkout would serve that checkout's page and API).
CHECKOUT = Path(__file__).resolve().parents[2]


class TeleopServer:
    """A running `archimede serve`: its URL and a REST view of the state."""

    def __init__(self, proc: subprocess.Popen, url: str) -> None:
        self.proc = proc
        self.url = url

    def state(self) -> dict:
        return httpx.get(self.url + "api/state", timeout=10.0).json()

    def wait_state(self, predicate, what: str, deadline: float = DEADLINE) -> dict:
        end = time.monotonic() + deadline
        while True:
            state = self.state()
            if predicate(state):
                return state
            if time.monotonic() > end:
                raise AssertionError(f"{what}: not seen within {deadline} s; last state: {state}")
            time.sleep(POLL_S)  # poll interval of the deadline loop above


def start_server(workdir: Path, *extra: str) -> TeleopServer:
    """Start `archimede serve --port 0` in workdir and wait until it answers /api/health."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARCHIMEDE_")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (str(CHECKOUT), env.get("PYTHONPATH"))))
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", "0", *extra],
        cwd=workdir,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    end = time.monotonic() + START_DEADLINE
    url, seen = None, []
    while url is None:
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise RuntimeError("archimede serve did not announce its URL; output:\n" + "".join(seen))
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            continue
        seen.append(line)
        match = _URL_LINE.search(line)
        if match:
            url = match.group(1)
    while True:
        try:
            if httpx.get(url + "api/health", timeout=5.0).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() > end:
            proc.kill()
            raise RuntimeError(f"archimede serve at {url} never answered /api/health")
        time.sleep(0.1)  # poll interval of the readiness loop above, not a synchronisation
    return TeleopServer(proc, url)


def stop_server(server: TeleopServer) -> None:
    if server.proc.poll() is None:
        server.proc.send_signal(signal.SIGINT)
        try:
            server.proc.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            server.proc.kill()
            server.proc.wait()


def _no_chromium() -> None:
    """Skip where a developer has no Chromium; in CI (.ci/run installs it) that is a failure."""
    message = f"{CHROMIUM} is missing (apt-get install chromium)"
    if os.environ.get("CI"):
        pytest.fail(message + "; CI must run the browser tests")
    pytest.skip(message)


@pytest.fixture(scope="module")
def teleop_server(tmp_path_factory):
    if not CHROMIUM.exists():
        _no_chromium()
    server = start_server(tmp_path_factory.mktemp("serve"))
    yield server
    stop_server(server)


def launch_chromium(playwright, profile: Path, timeout_s: float = DEADLINE, viewport: dict = VIEWPORT, **options):
    """Debian's headless chromium with a profile of its own (a persistent context: no state
    shared with other contexts) and every wait of its pages bounded by timeout_s [s].
    options: more of Playwright's context options (is_mobile, has_touch)."""
    context = playwright.chromium.launch_persistent_context(
        str(profile), executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True, viewport=viewport, **options
    )
    context.set_default_timeout(timeout_s * 1000)
    return context


@pytest.fixture(scope="module")
def browser_context(tmp_path_factory):
    if not CHROMIUM.exists():
        _no_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = launch_chromium(playwright, tmp_path_factory.mktemp("chromium-profile"))
        yield context
        context.close()


#: The page the 3-D viewer's frame gets in a tab opened without the viewer.
NO_VIEWER = "<!doctype html><title>viewer left out by the test</title>"
#: Every request of the viewer's frame (its page, scripts and socket; cross-site or not).
_VIEWER_REQUEST = re.compile(r"^https?://[^/]+/viser/")


def leave_out_viewer(page) -> None:
    """The 3-D view's frame gets an empty page in this tab (see open_teleop)."""
    page.route(_VIEWER_REQUEST, lambda route: route.fulfill(status=200, content_type="text/html", body=NO_VIEWER))


def open_teleop(context, url: str, init_script: str | None = None, viewer: bool = False):
    """A new tab on the teleop page, once its socket says connected and a state has arrived.

    Without `viewer` the 3-D view's frame gets an empty page: software WebGL keeps a core busy
    for seconds while a viewer loads (shader compiles, meshes), which the tests of the page's own
    controls do not need. The tests of the viewer open it."""
    page = context.new_page()
    if not viewer:
        leave_out_viewer(page)
    if init_script:
        page.add_init_script(init_script)
    page.goto(url)
    page.wait_for_function(
        "() => window.teleop && window.teleop.app.connected && window.teleop.app.latest !== null"
        " && window.teleop.app.me !== null"
    )
    return page


@pytest.fixture
def open_page(browser_context, teleop_server):
    """open_page(init_script=None, viewer=False) -> a connected teleop tab, closed after the test."""
    pages = []

    def _open(init_script: str | None = None, viewer: bool = False):
        pages.append(open_teleop(browser_context, teleop_server.url, init_script, viewer))
        return pages[-1]

    yield _open
    for page in pages:
        page.close()


@pytest.fixture
def page(open_page):
    """A teleop tab without the 3-D viewer."""
    return open_page()


@pytest.fixture
def viewer_page(open_page):
    """A teleop tab with the 3-D viewer."""
    return open_page(viewer=True)


@pytest.fixture
def viewport() -> dict:
    return dict(VIEWPORT)
