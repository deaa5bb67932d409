"""`archimede bench page`: how long the teleop page takes to come up in headless Chromium, one
JSON line.

A real `archimede serve` (simulation backend) on an ephemeral 127.0.0.1 port, and Debian's
chromium driven by Playwright, launched afresh for every repeat (its start-up is not timed): a
new browser has no HTTP cache, no compiled-script cache and no compiled-shader cache, so each
cold load pays for all of it, as a person opening the page the first time does. Every time is
from the navigation's start (the page's `performance.timeOrigin`) to:

- `state`: the page's first rover state shown (window.teleop.app.latest set and the page's
  DOM updated from it);
- `panel`: the viser viewer's panel drawn in the #viser-frame iframe (its "EMERGENCY STOP"
  button laid out and visible);
- `rover`: the 3-D canvas showing the rover, fully opaque (its wheels and legs are the only
  dark things in the scene: DARK_SHARE of the canvas darker than DARK_LUMINANCE; the viewer
  keeps its drawing buffer, so the probe reads the canvas itself, downscaled, every PROBE_MS:
  the mark is up to PROBE_MS late, and the reads cost the viewer a little).

The marks are taken inside the browser (a script installed in the page and its frames before
their own scripts), so no polling from here adds to them. After each cold load the same tab
is reloaded (`warm`): HTTP cache and compiled code then help. Bytes are what the tab received
over HTTP (bodies as sent, so compressed where the server compressed them, plus headers), and
over the viewer's WebSocket until the rover was drawn. `breakdown` has the cold loads'
p50 of the steps in between (from the page's and the frame's own performance entries).
`idle`: then the tab stands still (nothing drives) and the CPU of the browser and of the
server, and the viewer socket's rate, are measured over IDLE_S: what an open tab costs.

Target: the viewer's panel within TARGET_PANEL_S of page open, at the cold p50.
machine.Unavailable when chromium or the playwright package is missing (`bench all` skips it).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import machine

#: Debian's chromium and the flags it needs headless in a closed network (STACK_NOTES).
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)
VIEWPORT = {"width": 1440, "height": 900}
#: Page open -> viewer panel drawn, cold p50 [s] (issue 12).
TARGET_PANEL_S = 3.0
#: Generous bound on any one load [s]: liveness, not speed.
LOAD_DEADLINE_S = 90.0
#: The rover check: share of the downscaled canvas darker than DARK_LUMINANCE [0-255]. The
#: rover's wheels (0.08 grey) and legs (0.25 grey) cover ~1 % of the start view; the ground,
#: grid, regions and traces are all far lighter.
DARK_LUMINANCE = 60
DARK_SHARE = 0.002
#: Canvas downscale and probe interval [ms] of the rover check.
PROBE_SCALE = 4
PROBE_MS = 100
#: After the warm reload, the tab is left open with nothing moving: IDLE_SETTLE_S to let it
#: settle, then the CPU of the browser (all its processes) and of the server over IDLE_S [s].
IDLE_SETTLE_S = 2.0
IDLE_S = 4.0
#: The viewer panel's element that says it is drawn (app.gui.panel's first button).
PANEL_TEXT = "EMERGENCY STOP"

#: Installed in every document of the tab before its own scripts; writes epoch-ms marks into
#: window.__pageBench (epoch ms: the page and its cross-site frame have different time origins).
_PROBE = """
(() => {
  const marks = window.__pageBench = {};
  const now = () => performance.timeOrigin + performance.now();
  const watch = (done) => {
    const observer = new MutationObserver(() => { if (done()) observer.disconnect(); });
    observer.observe(document, {childList: true, subtree: true, characterData: true, attributes: true});
  };
  if (!location.pathname.startsWith("/viser")) {
    watch(() => {
      if (window.teleop && window.teleop.app && window.teleop.app.latest !== null) marks.state = now();
      return marks.state !== undefined;
    });
    return;
  }
  watch(() => {
    for (const button of document.querySelectorAll("button")) {
      if (button.textContent.includes(%(panel)r) && button.checkVisibility()) { marks.panel = now(); return true; }
    }
    return false;
  });
  const small = document.createElement("canvas"), context = small.getContext("2d", {willReadFrequently: true});
  const probe = setInterval(() => {
    let canvas = null;
    for (const c of document.querySelectorAll("canvas")) if (!canvas || c.width * c.height > canvas.width * canvas.height) canvas = c;
    if (!canvas || canvas.width < %(scale)d || canvas.height < %(scale)d) return;
    small.width = Math.floor(canvas.width / %(scale)d); small.height = Math.floor(canvas.height / %(scale)d);
    context.drawImage(canvas, 0, 0, small.width, small.height);
    const pixels = context.getImageData(0, 0, small.width, small.height).data;
    let dark = 0;
    for (let i = 0; i < pixels.length; i += 4) {
      if (pixels[i + 3] > 0 && 0.299 * pixels[i] + 0.587 * pixels[i + 1] + 0.114 * pixels[i + 2] < %(dark)d) dark++;
    }
    if (dark < %(share)r * small.width * small.height) return;
    if (marks.drawn === undefined) marks.drawn = now();
    // viser keeps its canvas nearly transparent until its environment map is ready, then fades it in.
    if (parseFloat(getComputedStyle(canvas).opacity) >= 1) { marks.rover = now(); clearInterval(probe); }
  }, %(interval)d);
})();
""" % {"panel": PANEL_TEXT, "scale": PROBE_SCALE, "dark": DARK_LUMINANCE, "share": DARK_SHARE, "interval": PROBE_MS}  # noqa: UP031 (JavaScript braces)

#: In a document: its time origin [epoch ms] and its own load steps [ms from that origin].
_ENTRIES = """() => {
  const nav = performance.getEntriesByType("navigation")[0] || {};
  const paint = Object.fromEntries(performance.getEntriesByType("paint").map((e) => [e.name, e.startTime]));
  return {origin: performance.timeOrigin, response_start: nav.responseStart, response_end: nav.responseEnd,
          dom_content_loaded: nav.domContentLoadedEventEnd, first_contentful_paint: paint["first-contentful-paint"] ?? null,
          marks: window.__pageBench || {},
          resources: performance.getEntriesByType("resource").map((e) => ({name: e.name, start: e.startTime, end: e.responseEnd}))};
}"""


def unavailable() -> str | None:
    """Why the bench cannot run on this machine, or None when it can."""
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is missing (apt-get install chromium)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is missing (pip install '.[test]'; never `playwright install`)"
    return None


def _is_viewer(frame) -> bool:
    return "/viser/" in frame.url


def _load(page, url: str | None, sockets: list[int]) -> dict:
    """Navigate to `url` (None: reload) and wait for the three marks; one load's figures."""
    received: list = []
    on_finished = received.append
    page.on("requestfinished", on_finished)
    sockets[0] = 0
    timeout = LOAD_DEADLINE_S * 1e3
    try:
        with page.expect_event("framenavigated", predicate=_is_viewer, timeout=timeout) as navigated:
            if url is None:
                page.reload(wait_until="commit")
            else:
                page.goto(url, wait_until="commit")
        frame = navigated.value
        page.wait_for_function("() => window.__pageBench && window.__pageBench.state", polling=250, timeout=timeout)
        frame.wait_for_function("() => window.__pageBench && window.__pageBench.panel && window.__pageBench.rover",
                                polling=250, timeout=timeout)
        top, inner = page.evaluate(_ENTRIES), frame.evaluate(_ENTRIES)
    finally:
        page.remove_listener("requestfinished", on_finished)
    origin = top["origin"]

    def since_open(frame_ms: float | None) -> float | None:
        """A time in the viewer frame [ms from its origin] as s from the page's navigation start."""
        return None if frame_ms is None else (inner["origin"] - origin + frame_ms) / 1e3

    info = [r["end"] for r in top["resources"] if r["name"].endswith("/api/info")]
    http_bytes = sum(r.sizes()["responseBodySize"] + r.sizes()["responseHeadersSize"] for r in received)
    viewer_html = [r.sizes()["responseBodySize"] for r in received if _is_viewer(r) and r.resource_type == "document"]
    return {
        "state_s": (top["marks"]["state"] - origin) / 1e3,
        "panel_s": (inner["marks"]["panel"] - origin) / 1e3,
        "rover_s": (inner["marks"]["rover"] - origin) / 1e3,
        "http_bytes": http_bytes,
        "viewer_html_bytes": viewer_html[0] if viewer_html else 0,
        "viewer_ws_bytes": sockets[0],
        "breakdown_s": {
            "page_html": top["response_end"] / 1e3,
            "page_facts": min(info) / 1e3 if info else None,
            "viewer_navigation": since_open(0.0),
            "viewer_html_first_byte": since_open(inner["response_start"]),
            "viewer_html": since_open(inner["response_end"]),
            "viewer_dom_content_loaded": since_open(inner["dom_content_loaded"]),
            "viewer_first_paint": since_open(inner["first_contentful_paint"]),
            "viewer_canvas_rover": (inner["marks"]["drawn"] - origin) / 1e3,
        },
    }


def _count_viewer_socket(page, sockets: list[int]) -> None:
    def opened(socket) -> None:
        if "/viser" in socket.url:
            socket.on("framereceived", lambda payload: sockets.__setitem__(0, sockets[0] + len(payload)))

    page.on("websocket", opened)


def _summary(values: list[float], digits: int = 2) -> dict:
    return {"p50": round(float(np.median(values)), digits), "max": round(float(np.max(values)), digits),
            "all": [round(v, digits) for v in values]}


def _summarise(loads: list[dict]) -> dict:
    out = {key: _summary([load[key] for load in loads]) for key in ("state_s", "panel_s", "rover_s")}
    for key in ("http_bytes", "viewer_html_bytes", "viewer_ws_bytes"):
        out[key] = int(np.median([load[key] for load in loads]))
    out["breakdown_s"] = {}
    for key, _what in BREAKDOWN:
        values = [load["breakdown_s"][key] for load in loads if load["breakdown_s"][key] is not None]
        out["breakdown_s"][key] = round(float(np.median(values)), 3) if values else None
    return out


def _cpu_seconds_by_process() -> dict[int, tuple[int, float]]:
    """{pid: (parent pid, user + system CPU [s])} of every process this user can read."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as stat:
                fields = stat.read().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        out[int(entry)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
    return out


def _subtree(processes: dict[int, tuple[int, float]], root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for pid, (parent, _cpu) in processes.items():
        children.setdefault(parent, []).append(pid)
    found, pending = set(), [root]
    while pending:
        pid = pending.pop()
        found.add(pid)
        pending += children.get(pid, [])
    return found


def _idle_cpu(page, server_pid: int, sockets: list[int]) -> dict:
    """CPU of the browser (this process's descendants but the server: Playwright's driver and
    chromium) and of the server [% of one core], and the viewer socket's rate [kB/s], while
    the loaded tab stands still for IDLE_S."""
    page.wait_for_timeout(IDLE_SETTLE_S * 1e3)  # the settling the window is about, not a synchronisation

    def sample() -> tuple[float, float]:
        processes = _cpu_seconds_by_process()
        server = _subtree(processes, server_pid)
        browser = _subtree(processes, os.getpid()) - server - {os.getpid()}
        return (sum(processes[pid][1] for pid in browser if pid in processes),
                sum(processes[pid][1] for pid in server if pid in processes))

    (browser0, server0), bytes0, started = sample(), sockets[0], time.monotonic()
    page.wait_for_timeout(IDLE_S * 1e3)  # the measurement window
    (browser1, server1), elapsed = sample(), time.monotonic() - started
    return {"browser_cpu_percent": 100.0 * (browser1 - browser0) / elapsed,
            "server_cpu_percent": 100.0 * (server1 - server0) / elapsed,
            "viewer_ws_kb_per_s": (sockets[0] - bytes0) / elapsed / 1e3}


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def measure(repeat: int = 5) -> dict:
    """`repeat` cold loads, each in a fresh browser, each followed by one warm reload."""
    reason = unavailable()
    if reason is not None:
        raise machine.Unavailable(reason)
    from playwright.sync_api import sync_playwright

    # The benches' server start-up (--port 0, the URL from its first line, then healthy),
    # imported here: bench.readme reads this module's constants without the server's stack.
    from bench.live import start_server

    cold, warm, idle = [], [], []
    with tempfile.TemporaryDirectory(prefix="archimede-bench-page-") as recordings:
        proc, url, startup = start_server("--recordings", recordings)
        try:
            with sync_playwright() as playwright:
                for _ in range(repeat):
                    browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS),
                                                         headless=True)
                    try:
                        context = browser.new_context(viewport=VIEWPORT)
                        context.add_init_script(_PROBE)
                        page = context.new_page()
                        sockets = [0]
                        _count_viewer_socket(page, sockets)
                        cold.append(_load(page, url, sockets))
                        warm.append(_load(page, None, sockets))
                        idle.append(_idle_cpu(page, proc.pid, sockets))
                    finally:
                        with contextlib.suppress(Exception):  # a browser that died is gone anyway
                            browser.close()
        finally:
            _stop(proc)
    result = {
        "bench": "page",
        "python": platform.python_version(),
        "repeat": repeat,
        "server_startup_s": round(startup, 2),
        "cold": _summarise(cold),
        "warm": _summarise(warm),
        "idle": {key: round(float(np.median([window[key] for window in idle])), 1) for key in idle[0]},
        "idle_s": IDLE_S,
        "target_panel_s": TARGET_PANEL_S,
    }
    result["meets_target"] = result["cold"]["panel_s"]["p50"] <= TARGET_PANEL_S
    return result


#: The steps of a load in `breakdown_s` (s from the navigation's start), in order, with what each is.
BREAKDOWN = (
    ("page_html", "page HTML loaded"),
    ("page_facts", "GET /api/info answered"),
    ("viewer_navigation", "viewer frame starts loading"),
    ("viewer_html_first_byte", "its first byte"),
    ("viewer_html", "its HTML loaded"),
    ("viewer_dom_content_loaded", "its DOMContentLoaded"),
    ("viewer_first_paint", "its first paint"),
    ("viewer_canvas_rover", "the rover in its canvas (shown or not)"),
)
#: (key, what) of each timed mark, in the order the README shows them.
MARKS = (
    ("state_s", "the page's first state shown"),
    ("panel_s", "the viewer's panel drawn"),
    ("rover_s", "the rover drawn in the 3-D view"),
)


def figures(result: dict) -> list[dict]:
    """The headline figures of a measure() result. None is scaled by the calibration: most of
    the time is the browser's (script compile, layout, software WebGL), not this code's."""
    f = machine.figure
    items = []
    for load, how in (("cold", "cold (fresh browser)"), ("warm", "warm reload")):
        for key, what in MARKS:
            summary = result[load][key]
            target = f" (target ≤ {result['target_panel_s']:g} s)" if (load, key) == ("cold", "panel_s") else ""
            items.append(f(f"{load}.{key}_p50", f"{how}: page open → {what}, p50{target}", summary["p50"], "s"))
            items.append(f(f"{load}.{key}_max", f"{how}: the same, max", summary["max"], "s"))
        items.append(f(f"{load}.http_kb", f"{how}: bytes received over HTTP", round(result[load]["http_bytes"] / 1e3, 1),
                       "kB"))
    idle = result["idle"]
    items += [
        f("idle.browser_cpu_percent", "loaded tab standing still: browser CPU, p50", idle["browser_cpu_percent"],
          "% of a core"),
        f("idle.server_cpu_percent", "the same: server CPU, p50", idle["server_cpu_percent"], "% of a core"),
        f("idle.viewer_ws_kb_per_s", "the same: the viewer's socket, p50", idle["viewer_ws_kb_per_s"], "kB/s"),
    ]
    items.append(f("meets_target", f"meets the target (viewer panel ≤ {result['target_panel_s']:g} s, cold p50)",
                   result["meets_target"], ""))
    return items


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="archimede bench page", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5, help="cold loads (each in a fresh browser, then a warm reload)")
    machine.add_json_option(parser)
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    reason = unavailable()
    if reason is not None:
        parser.exit(1, f"archimede bench page: cannot run: {reason}\n")
    return machine.main_for("page", args, lambda: measure(args.repeat), figures, {"repeat": args.repeat})


if __name__ == "__main__":
    raise SystemExit(main())
