"""The page's Recording panel and Replay bar, and the offline API docs, in a real headless
Chromium against a real `archimede serve` (simulation; it records into its own temporary
working directory). Checked through the page and through the REST API.
"""

from __future__ import annotations

import re
import time

import httpx
import pytest

from tests.browser.conftest import POLL_S

#: Bound on waiting for a condition [s] (the browser is slow with software WebGL).
DEADLINE = 30.0

pytestmark = pytest.mark.browser

NOTE = "browser test recording"
STILL = 1e-6  # below this the command counts as zero [m/s, rad/s]


def _api(server, path: str) -> dict:
    return httpx.get(server.url + path, timeout=10.0).json()


def _wait_replay(server, predicate, what: str, deadline: float = DEADLINE) -> dict:
    end = time.monotonic() + deadline
    while True:
        status = _api(server, "api/replay")
        if predicate(status):
            return status
        if time.monotonic() > end:
            status.pop("state", None)
            raise AssertionError(f"{what}: not seen within {deadline} s; last replay status: {status}")
        time.sleep(POLL_S)  # a poll interval inside the deadline loop, not a wait


def _record_from_the_page(page, server) -> str:
    """Start a recording with a note, let it take some ticks, stop it; returns its file name."""
    page.locator("#recording-note").fill(NOTE)
    page.get_by_role("button", name="Start recording").click()
    page.wait_for_function("() => document.querySelector('#recording-status').textContent.startsWith('Recording ')")
    status = _api(server, "api/recordings")["status"]
    assert status["recording"] is True
    name = status["name"]
    # The list marks the file being written.
    page.locator(f'#recordings li[data-name="{name}"][data-active="true"]').wait_for()
    page.wait_for_function(
        "() => /Recording .*: ([1-9][0-9]*) ticks written/.test(document.querySelector('#recording-status').textContent)"
    )
    page.get_by_role("button", name="Stop recording").click()
    page.wait_for_function("() => document.querySelector('#recording-status').textContent.startsWith('Not recording')")
    page.locator(f'#recordings li[data-name="{name}"][data-active="false"]').wait_for()
    return name


def test_start_and_stop_recording_from_the_page_lists_a_downloadable_file(page, teleop_server):
    name = _record_from_the_page(page, teleop_server)
    listing = _api(teleop_server, "api/recordings")
    entry = next(r for r in listing["recordings"] if r["name"] == name)
    assert entry["complete"] is True and entry["meta"]["note"] == NOTE and entry["dropped"] == 0

    item = page.locator(f'#recordings li[data-name="{name}"]')
    assert NOTE in item.locator(".rec-facts").text_content()
    link = item.get_by_role("link", name=f"Download {name}")
    href = link.get_attribute("href")
    assert href == f"/api/recordings/{name}" and link.get_attribute("download") == name
    download = httpx.get(teleop_server.url + href.lstrip("/"), timeout=10.0)
    assert download.status_code == 200 and len(download.content) == entry["size_bytes"]
    assert page.get_by_role("button", name="Stop recording").is_disabled()
    assert page.get_by_role("button", name="Start recording").is_enabled()


def test_replay_bar_plays_scrubs_and_goes_back_to_live_and_blocks_driving(page, teleop_server):
    name = _record_from_the_page(page, teleop_server)
    controls = page.locator("#replay-controls")
    assert page.locator("#view-live").is_visible() and controls.is_hidden()
    page.get_by_role("button", name=f"Replay {name}").click()
    controls.wait_for(state="visible")
    heading = page.locator("#replay-heading")
    assert heading.is_visible() and page.locator("#view-live").is_hidden()
    assert name in heading.text_content() and "read-only" in heading.text_content()
    page.wait_for_function("() => document.querySelector('#view-text').textContent === 'REPLAY (read-only)'")
    status = _api(teleop_server, "api/replay")
    assert status["active"] is True and status["recording"] == name and status["playing"] is False

    # Scrub to the middle: the server's play head follows the slider.
    middle = 0.5 * (status["start"] + status["end"])
    page.locator("#replay-scrub").fill(str(middle))
    page.wait_for_function("() => !window.teleop.app.scrubbing")  # the release's seek has answered
    _wait_replay(teleop_server, lambda r: abs(r["position"] - middle) < 0.02, "the play head at the slider's value")

    # Speed, then play to the end.
    page.locator("#replay-speed").select_option("8")
    _wait_replay(teleop_server, lambda r: r["speed"] == 8.0, "replay speed 8x")
    page.get_by_role("button", name="Play", exact=True).click()
    _wait_replay(teleop_server, lambda r: r["position"] == r["end"] and not r["playing"], "the replay played to its end")
    page.locator("#btn-replay-play", has_text="Play").wait_for()

    # While a replay is shown, a held key does not drive the (unseen) live rover.
    page.locator("#h-drive").click()
    page.keyboard.down("w")
    try:
        page.wait_for_function("() => document.querySelector('#drive-state').textContent.includes('a replay is shown')")
        state = teleop_server.state()
        assert abs(state["command"]["vx"]) < STILL and state["lease_holder"] is None
    finally:
        page.keyboard.up("w")

    page.get_by_role("button", name="Back to live").click()
    controls.wait_for(state="hidden")
    assert page.locator("#view-live").is_visible()
    page.wait_for_function("() => document.querySelector('#view-text').textContent === 'live'")
    assert _api(teleop_server, "api/replay")["active"] is False


def test_analyse_shows_the_figures_of_merit_and_plots_of_a_recording(page, teleop_server):
    name = _record_from_the_page(page, teleop_server)
    page.get_by_role("button", name=f"Analyse {name}").click()
    panel = page.locator("#analysis")
    panel.wait_for(state="visible")
    page.wait_for_function("() => document.querySelector('#analysis-status').dataset.tone !== 'neutral'",
                           timeout=DEADLINE * 1000)
    assert page.locator("#analysis-status").get_attribute("data-tone") == "ok", page.locator("#analysis-status").text_content()
    report = httpx.get(f"{teleop_server.url}api/recordings/{name}/analysis", timeout=30.0).json()
    # The page shows what the API says (the path length, rounded as shown).
    shown = page.locator('#analysis-figures dd[data-key="path_length"]').text_content()
    assert shown == f"{report['metrics']['path_length']:.2f} m"
    pngs = [f["url"] for f in report["files"] if f["kind"] == "png"]
    assert pngs and page.locator("#analysis-plots img").count() == len(pngs)
    # Every plot decodes in the browser (naturalWidth is 0 for a broken image).
    page.wait_for_function(
        "() => [...document.querySelectorAll('#analysis-plots img')].every((i) => i.complete && i.naturalWidth > 0)",
        timeout=DEADLINE * 1000,
    )
    csv_links = page.locator("#analysis-files a")
    assert csv_links.count() == sum(f["kind"] == "csv" for f in report["files"]) > 0
    assert csv_links.first.get_attribute("href").startswith(f"/api/recordings/{name}/analysis/")


def test_the_api_docs_render_offline(browser_context, teleop_server):
    docs = browser_context.new_page()
    outside: list[str] = []
    docs.on("request", lambda request: outside.append(request.url) if not request.url.startswith(teleop_server.url) else None)
    try:
        docs.goto(teleop_server.url + "docs")
        title = docs.locator(".information-container .title")
        title.wait_for()
        assert re.match(r"^Archimede teleop", title.text_content())
        docs.get_by_text("/api/recordings/start").first.wait_for()
        docs.get_by_text("/api/replay/seek").first.wait_for()
    finally:
        docs.close()
    assert outside == []
