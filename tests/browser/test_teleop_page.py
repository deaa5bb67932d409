"""The teleop page in a real headless Chromium against a real `archimede serve` (simulation).

Each test drives the page the way a person would (keys, buttons, a pointer on the joystick, a
gamepad through the Gamepad API) and checks the rover through GET /api/state.
"""

from __future__ import annotations

import io
import math
import re
import struct
import time

import matplotlib.image
import numpy as np
import pytest

from tests.app.page_files import page_files
from tests.browser.conftest import leave_out_viewer

pytestmark = pytest.mark.browser

#: How far the truth must move to count as "the rover moved" [m] (well above sim settling noise).
MOVED = 0.05
#: Below this the command counts as zero [m/s, rad/s].
STILL = 1e-6


def _truth_xy(state: dict) -> tuple[float, float]:
    return state["truth_pose"]["x"], state["truth_pose"]["y"]


def _command_is_zero(state: dict) -> bool:
    c = state["command"]
    return abs(c["vx"]) < STILL and abs(c["vy"]) < STILL and abs(c["wz"]) < STILL


def _select_mode(page, server, mode: str) -> None:
    """Click the page's mode button and wait until the control loop runs that mode."""
    page.locator(f'#modes button[data-mode="{mode}"]').click()
    server.wait_state(lambda s: s["mode"] == mode, f"mode {mode}")


def _ready(page, server, mode: str = "symmetric_ackermann") -> dict:
    """E-stop released, the given mode, the rover at rest under no command."""
    # Another tab's lease (an earlier test's) lapses after the lease timeout of silence.
    server.wait_state(lambda s: s["lease_holder"] is None, "nobody holding control")
    if server.state()["estop"]:
        page.get_by_role("button", name="Release e-stop").click()
        server.wait_state(lambda s: not s["estop"], "e-stop released")
    _select_mode(page, server, mode)
    return server.wait_state(
        lambda s: _command_is_zero(s) and s["phase"] == "idle", "the rover idle with no command"
    )


def _wait_moved(server, start: tuple[float, float], what: str) -> dict:
    return server.wait_state(lambda s: math.dist(_truth_xy(s), start) > MOVED, what)


def test_holding_w_drives_forward_and_releasing_stops(page, teleop_server):
    start = _truth_xy(_ready(page, teleop_server))
    page.keyboard.down("w")
    try:
        moved = _wait_moved(teleop_server, start, "the rover moving while W is held")
        assert moved["command"]["vx"] > 0.0
        assert moved["lease_holder"] == page.evaluate("window.teleop.app.me")
        x0, y0 = start
        yaw = teleop_server.state()["truth_pose"]["yaw"]
        # Forward in the body frame: the displacement points along the heading.
        dx, dy = moved["truth_pose"]["x"] - x0, moved["truth_pose"]["y"] - y0
        assert dx * math.cos(yaw) + dy * math.sin(yaw) > 0.0
    finally:
        page.keyboard.up("w")
    # One zero drive on release: the command drops at once (not after the watchdog lapses).
    teleop_server.wait_state(_command_is_zero, "the command zero after W is released")
    page.wait_for_function("() => !window.teleop.app.driving")


def test_mode_button_switches_the_drive_mode(page, teleop_server):
    current = teleop_server.state()["mode"]
    target = "in_place" if current != "in_place" else "lateral"
    button = page.locator(f'#modes button[data-mode="{target}"]')
    button.click()
    teleop_server.wait_state(lambda s: s["mode"] == target, f"mode {target} after clicking its button")
    page.wait_for_function(
        f"() => document.querySelector('#modes button[data-mode=\"{target}\"]').getAttribute('aria-pressed') === 'true'"
    )
    pressed = page.locator('#modes button[aria-pressed="true"]')
    assert pressed.count() == 1


def test_a_pure_yaw_request_in_symmetric_mode_is_flagged_as_projected(page, teleop_server):
    _ready(page, teleop_server, "symmetric_ackermann")
    page.keyboard.down("q")
    try:
        teleop_server.wait_state(lambda s: not s["admissible"] and not _command_is_zero(s), "a projected command")
        page.wait_for_function("() => document.querySelector('#projected-flag').textContent.includes('PROJECTED')")
        assert page.locator("#projected-flag").get_attribute("data-tone") == "warn"
    finally:
        page.keyboard.up("q")
    teleop_server.wait_state(_command_is_zero, "the command zero after Q is released")


def test_window_blur_stops_a_held_key(page, teleop_server):
    start = _truth_xy(_ready(page, teleop_server))
    page.keyboard.down("w")
    try:
        _wait_moved(teleop_server, start, "the rover moving while W is held")
        # Focus leaves the page (e.g. into another window): the key is still down, but the page
        # can no longer see its release, so it must stop.
        page.evaluate("window.dispatchEvent(new Event('blur'))")
        teleop_server.wait_state(_command_is_zero, "the command zero after the window lost focus")
        assert page.evaluate("window.teleop.input.keys.size") == 0
    finally:
        page.keyboard.up("w")


def test_a_hidden_tab_stops(page, teleop_server):
    start = _truth_xy(_ready(page, teleop_server))
    page.keyboard.down("w")
    try:
        _wait_moved(teleop_server, start, "the rover moving while W is held")
        page.evaluate(
            "Object.defineProperty(document, 'visibilityState', {value: 'hidden', configurable: true});"
            "document.dispatchEvent(new Event('visibilitychange'))"
        )
        teleop_server.wait_state(_command_is_zero, "the command zero after the tab was hidden")
        page.wait_for_function("() => document.querySelector('#log').textContent.includes('Stopped: tab hidden')")
        assert page.evaluate("window.teleop.app.driving") is False
    finally:
        page.keyboard.up("w")


FAKE_GAMEPAD = """
window.__pad = {
  id: "Test gamepad (standard)", index: 0, connected: true, mapping: "standard", timestamp: 0,
  axes: [0, 0, 0, 0],
  buttons: Array.from({length: 17}, () => ({pressed: false, touched: false, value: 0})),
};
navigator.getGamepads = () => [window.__pad];
"""


def test_gamepad_drives_only_while_rb_is_held(open_page, teleop_server):
    page = open_page(FAKE_GAMEPAD)
    start = _truth_xy(_ready(page, teleop_server))
    page.evaluate("window.__pad.axes[1] = -1")  # left stick fully forward
    page.wait_for_function("() => document.querySelector('#gamepad-text').textContent.includes('hold RB')")
    # The page has polled the pad with the stick forward and RB up: nothing goes out.
    assert page.evaluate("window.teleop.app.driving") is False
    assert _command_is_zero(teleop_server.state())
    page.evaluate("window.__pad.buttons[5].pressed = true; window.__pad.buttons[5].value = 1")
    moved = _wait_moved(teleop_server, start, "the rover moving with RB held")
    assert moved["command"]["vx"] > 0.0
    page.evaluate("window.__pad.buttons[5].pressed = false; window.__pad.buttons[5].value = 0")
    teleop_server.wait_state(_command_is_zero, "the command zero once RB is let go")


def test_on_screen_joystick_drives_while_dragged(page, teleop_server):
    start = _truth_xy(_ready(page, teleop_server))
    stick = page.locator("#stick-move")
    stick.scroll_into_view_if_needed()
    box = stick.bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    try:
        page.mouse.move(cx, cy - box["height"] / 2, steps=4)  # drag straight up: forward
        moved = _wait_moved(teleop_server, start, "the rover moving while the joystick is dragged up")
        assert moved["command"]["vx"] > 0.0
    finally:
        page.mouse.up()
    teleop_server.wait_state(_command_is_zero, "the command zero after the joystick is let go")


def test_space_latches_the_estop_and_the_page_says_so(page, teleop_server):
    _ready(page, teleop_server)
    page.locator("#log").click()  # keyboard focus on the page, not on a button
    page.keyboard.press("Space")
    teleop_server.wait_state(lambda s: s["estop"] and s["phase"] == "estop", "the e-stop latched")
    page.wait_for_function("() => !document.querySelector('#message-banner').hidden")
    page.wait_for_function("() => document.querySelector('#phase-text').textContent.includes('EMERGENCY')")
    assert page.locator("#btn-estop").get_attribute("aria-pressed") == "true"
    # Driving is refused while latched; the page shows the server's reason and nothing moves.
    page.keyboard.down("w")
    try:
        page.wait_for_function("() => document.querySelector('#log').textContent.includes('Server: e-stop latched')")
        latched = teleop_server.state()
        assert latched["phase"] == "estop"
        assert all(abs(v) < STILL for v in latched["twist"].values())
        assert all(abs(w["speed_goal"]) < STILL for w in latched["wheels"])
    finally:
        page.keyboard.up("w")
    page.get_by_role("button", name="Release e-stop").click()
    teleop_server.wait_state(lambda s: not s["estop"], "the e-stop released")


#: The ground as the viewer draws it: the grid's warm light grey plane and lines (app.scene:
#: plane_color (238, 234, 224), cell_color (205, 205, 200)), lit more or less brightly (the
#: viewer's lighting varies while it loads; at its palest the plane is (247, 246, 242)): at
#: least GROUND_LUMINANCE bright [0-255], red >= green >= blue and red at least GROUND_WARMTH
#: above blue. Neither a blank (white or grey-blue) canvas nor a region fill is that colour.
GROUND_LUMINANCE = 170.0
GROUND_WARMTH = 3
#: A pixel whose blue exceeds its red by this much shows a drawn region (the blue region fill
#: over the ground, (226, 233, 245) at its palest); nothing else in the scene is that blue [0-255].
REGION_BLUE_EXCESS = 12
#: Least share of the visible canvas the ground and the regions cover, least spread of
#: luminance over it [0-255], least number of distinct colours (in 16-level bins per channel).
#: A blank canvas (one colour) fails them all; the drawn scene clears each several times over.
MIN_GROUND_SHARE = 0.2
MIN_REGION_SHARE = 0.02
MIN_LUMINANCE_STD = 4.0
MIN_COLOURS = 12
#: Grid step of the canvas pixels looked at [CSS px], and the least number of them the viewer's
#: panels must leave uncovered for the check to mean something.
PIXEL_STEP = 12
MIN_CANVAS_POINTS = 1000

#: In the viewer's document, in one call (each call into a frame that software-renders WebGL
#: waits for its busy main thread): its 3-D canvas, the one with the largest drawing buffer (the
#: others are an empty placeholder and the panel's small plots), and the points of a PIXEL_STEP
#: grid over it where it is on top (no panel or notification over it), in the frame's CSS pixels.
#: null while that canvas is not laid out yet.
_UNCOVERED_CANVAS_POINTS = """(doc, step) => {
  const canvas = [...doc.querySelectorAll('canvas')].reduce(
    (best, c) => (best === null || c.width * c.height > best.width * best.height ? c : best), null);
  if (canvas === null || canvas.width * canvas.height === 0) return null;
  const r = canvas.getBoundingClientRect(), points = [];
  if (r.width === 0 || r.height === 0) return null;
  for (let y = r.top + step / 2; y < r.bottom; y += step)
    for (let x = r.left + step / 2; x < r.right; x += step)
      if (doc.elementFromPoint(x, y) === canvas) points.push([x, y]);
  return points;
}"""
#: In the page: where the viewer frame's content starts [CSS px] (its box plus its border).
_FRAME_CONTENT_ORIGIN = """() => {
  const f = document.querySelector('#viser-frame'), r = f.getBoundingClientRect();
  return [r.left + f.clientLeft, r.top + f.clientTop];
}"""


def _uncovered_canvas_points(page) -> np.ndarray:
    """(N, 2) page coordinates [CSS px] of the grid points where the viewer's 3-D canvas shows,
    once it is laid out."""
    frame = page.locator("#viser-frame").element_handle().content_frame()
    found = frame.wait_for_function(f"(step) => ({_UNCOVERED_CANVAS_POINTS})(document, step)", arg=PIXEL_STEP)
    points = np.array(found.json_value(), dtype=float).reshape(-1, 2) + np.array(page.evaluate(_FRAME_CONTENT_ORIGIN))
    assert len(points) >= MIN_CANVAS_POINTS, f"the viewer's panels cover its canvas: {len(points)} grid points left"
    return points


def _canvas_pixels(points: np.ndarray, screenshot: bytes) -> np.ndarray:
    """(N, 3) RGB [0-255] of the PNG screenshot at those page points."""
    image = np.rint(matplotlib.image.imread(io.BytesIO(screenshot), format="png")[..., :3] * 255.0).astype(int)
    return image[points[:, 1].astype(int), points[:, 0].astype(int)]


def scene_not_drawn(rgb: np.ndarray) -> str | None:
    """What the canvas pixels (N, 3) lack of the drawn scene (the ground, a drive-mode region,
    spread), or None when they show it."""
    red, green, blue = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    luminance = 0.299 * red + 0.587 * green + 0.114 * blue
    ground = np.mean(
        (luminance >= GROUND_LUMINANCE) & (red >= green) & (green >= blue) & (red - blue >= GROUND_WARMTH)
    )
    region = np.mean(blue - red > REGION_BLUE_EXCESS)
    colours = len(np.unique(rgb // 16, axis=0))
    seen = (
        f"ground {ground:.3f} and regions {region:.3f} of the canvas; luminance std {luminance.std():.1f}; "
        f"{colours} colours; median colour {np.median(rgb, axis=0)}"
    )
    if ground < MIN_GROUND_SHARE:
        return f"no ground drawn: {seen}"
    if region < MIN_REGION_SHARE:
        return f"no drive-mode region drawn: {seen}"
    if luminance.std() < MIN_LUMINANCE_STD or colours < MIN_COLOURS:
        return f"a flat canvas: {seen}"
    return None


def test_the_scene_check_refuses_a_blank_canvas_and_accepts_ground_with_a_region():
    blank = np.full((2000, 3), (254, 254, 253))
    assert scene_not_drawn(blank).startswith("no ground drawn")
    ground = np.tile([[238, 234, 224], [205, 205, 200], [180, 176, 168], [247, 246, 242]], (400, 1))
    assert scene_not_drawn(ground).startswith("no drive-mode region drawn")
    rng = np.random.default_rng(0)
    region = np.clip(np.array([200, 215, 240]) + rng.integers(-40, 10, (400, 3)), 0, 255)
    assert scene_not_drawn(np.vstack([ground, region])) is None


#: How long the viewer may take to draw its first frame of the scene once its panel shows the
#: live rover [s]: a liveness bound. Its panel is DOM and shows at once; the canvas waits for
#: software WebGL to compile the scene's shaders, which takes seconds on a loaded machine.
FIRST_DRAW_DEADLINE = 60.0


def _screenshot_once_drawn(page, points: np.ndarray) -> bytes:
    """A screenshot of the page (PNG bytes) once its canvas shows the scene at those points.

    The viewer's status panel says nothing about its canvas: under load the canvas was still
    blank (only the clear colour) when the panel already showed the rover driving (CI, 1 run in
    about 20). No event tells when WebGL has drawn, so the screenshots themselves are the signal."""
    end = time.monotonic() + FIRST_DRAW_DEADLINE
    while True:
        shot = page.screenshot()
        missing = scene_not_drawn(_canvas_pixels(points, shot))
        if missing is None:
            return shot
        if time.monotonic() > end:
            raise AssertionError(f"the scene not drawn within {FIRST_DRAW_DEADLINE} s: {missing}")


def test_screenshot_of_the_page_shows_the_3d_scene_drawn(viewer_page, teleop_server, tmp_path, viewport):
    page = viewer_page
    start = _truth_xy(_ready(page, teleop_server, "general_ackermann"))
    viewer = page.frame_locator("#viser-frame")
    page.keyboard.down("w")
    page.keyboard.down("q")
    try:
        _wait_moved(teleop_server, start, "the rover moving on an arc")
        # The tab's click-to-drive line shows once it has replayed the scene; its status panel
        # then follows the live rover.
        _pick_readout(viewer)
        viewer.locator("p", has_text="Phase: driving").wait_for()
    finally:
        page.keyboard.up("q")
        page.keyboard.up("w")
    points = _uncovered_canvas_points(page)
    data = _screenshot_once_drawn(page, points)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (viewport["width"], viewport["height"])
    (tmp_path / "teleop.png").write_bytes(data)


#: The picked ICR in the viewer's click-to-drive line (app.gui.scene_panel.format_pick), 3 decimals [m].
_PICKED = re.compile(r"picked ICR x ([+-]\d+\.\d+) m, y ([+-]\d+\.\d+) m")


def _pick_readout(viewer):
    """This tab's click-to-drive line in the viewer panel. The server adds it once viser has
    registered the tab, after the tab has applied the scene's click filter: from the moment it
    shows, a click in this tab reaches the scene (an earlier click is dropped)."""
    readout = viewer.locator("p", has_text="Click-to-drive:")
    readout.wait_for()
    return readout


def test_clicking_the_ground_picks_an_icr_and_the_viewer_button_drives_about_it(viewer_page, teleop_server):
    page = viewer_page
    start = _truth_xy(_ready(page, teleop_server, "symmetric_ackermann"))
    viewer = page.frame_locator("#viser-frame")
    readout = _pick_readout(viewer)
    if _PICKED.search(readout.text_content()):  # the pick is shared: an earlier tab's is still set
        viewer.get_by_role("button", name="Forget picked ICR").click()
        viewer.locator("p", has_text="no ICR picked").wait_for()
    box = page.locator("#viser-frame").bounding_box()  # the canvas fills the frame
    # Below the middle of the view, left of the viewer's panel: the camera looks down at the
    # rover, so this ray meets the ground.
    page.mouse.click(box["x"] + 0.3 * box["width"], box["y"] + 0.7 * box["height"])
    picked_text = viewer.locator("p", has_text="picked ICR")
    picked_text.wait_for()
    picked = tuple(float(v) for v in _PICKED.search(picked_text.text_content()).groups())
    viewer.get_by_role("button", name="Hold to drive about the picked ICR").hover()
    page.mouse.down()
    try:
        # The viewer's hold repeats come from a timer in a software-rendered frame, so they can
        # be further apart than the watchdog: the rover may stop between them. Wait for it to be
        # seen moved while a hold is driving it (between holds it is idle, with no ICR).
        moved = teleop_server.wait_state(
            lambda s: math.dist(_truth_xy(s), start) > MOVED
            and s["phase"] == "drive"
            and s["icr_commanded"] is not None
            and (s["lease_holder"] or "").startswith("viser:"),
            "the rover moved and driving about the clicked ICR",
        )
        commanded = (moved["icr_commanded"]["x"], moved["icr_commanded"]["y"])
        assert commanded == pytest.approx(picked, abs=1e-3)  # the ICR the click picked
        # Symmetric Ackermann snaps any ICR onto the lateral axis outside the minimum radius.
        assert abs(moved["icr"]["x"]) < 1e-6 and abs(moved["icr"]["y"]) >= 0.76
    finally:
        page.mouse.up()
    teleop_server.wait_state(_command_is_zero, "the command zero once the viewer button is let go")


def test_a_held_key_waits_for_another_tabs_control_then_takes_over(open_page, teleop_server):
    driver, other = open_page(), open_page()
    start = _truth_xy(_ready(driver, teleop_server))
    other.get_by_role("button", name="Take control").click()
    other_id = other.evaluate("window.teleop.app.me")
    teleop_server.wait_state(lambda s: s["lease_holder"] == other_id, "the other tab holding control")
    driver.wait_for_function(
        f"() => document.querySelector('#control-text').textContent.includes('held by {other_id}')"
    )
    driver.locator("#log").click()
    driver.keyboard.down("w")
    try:
        driver.wait_for_function("() => document.querySelector('#log').textContent.includes('holds control')")
        assert teleop_server.state()["lease_holder"] == other_id
        assert math.dist(_truth_xy(teleop_server.state()), start) < MOVED
        other.get_by_role("button", name="Release control").click()
        moved = _wait_moved(teleop_server, start, "the held key taking over once the other tab let go")
        assert moved["lease_holder"] == driver.evaluate("window.teleop.app.me")
    finally:
        driver.keyboard.up("w")
    teleop_server.wait_state(_command_is_zero, "the command zero after W is released")


def test_the_pages_modules_load_past_the_guard_as_javascript(browser_context, teleop_server):
    # Module scripts are fetched in CORS mode; each must pass the Host and Origin guard and come
    # as JavaScript (a browser refuses a module of any other type), revalidated on every load.
    page = browser_context.new_page()
    scripts = []
    page.on("response", lambda r: scripts.append(r) if r.request.resource_type == "script" else None)
    try:
        leave_out_viewer(page)
        page.goto(teleop_server.url)
        page.wait_for_function("() => window.teleop && window.teleop.app.connected")
        loaded = {r.url[len(teleop_server.url):]: r for r in scripts if r.url.startswith(teleop_server.url)}
        assert set(loaded) == {name for name in page_files() if name.endswith(".js")}
        for name, response in loaded.items():
            assert response.status == 200, name
            assert response.headers["content-type"].split(";")[0] == "text/javascript", name
            assert response.headers["cache-control"] == "no-cache", name
    finally:
        page.close()


def test_without_the_servers_facts_the_page_offers_no_driving_and_retries(browser_context, teleop_server):
    page = browser_context.new_page()
    try:
        leave_out_viewer(page)
        withheld = {"detail": "facts withheld by the test"}
        page.route("**/api/info", lambda route: route.fulfill(status=503, json=withheld))
        page.goto(teleop_server.url)
        page.wait_for_function("() => window.teleop && window.teleop.app.connected && window.teleop.app.me !== null")
        page.wait_for_function(
            "() => document.querySelector('#log').textContent.includes('Could not read the drive modes')"
        )
        assert "facts withheld by the test" in page.locator("#log").text_content()
        assert page.locator("#modes button").count() == 0
        assert "GET /api/info failed" in page.locator("#mode-help").text_content()
        assert "GET /api/info failed" in page.locator("#drive-state").text_content()
        assert page.locator("#drive-state").get_attribute("data-tone") == "danger"
        me = page.evaluate("window.teleop.app.me")
        page.locator("#log").click()
        page.keyboard.down("w")
        try:
            page.wait_for_function("() => document.querySelector('#drive-state').textContent.startsWith('Not sending')")
            assert page.evaluate("window.teleop.app.driving") is False
            state = teleop_server.state()
            assert state["lease_holder"] != me and _command_is_zero(state)
        finally:
            page.keyboard.up("w")
        page.unroute("**/api/info")  # the server answers again: the page's retry reads the facts
        page.locator('#modes button[data-mode="in_place"]').wait_for()
        page.wait_for_function("() => document.querySelector('#log').textContent.includes('driving is on')")
        page.wait_for_function("() => document.querySelector('#drive-state').textContent.startsWith('Not driving')")
    finally:
        page.close()
