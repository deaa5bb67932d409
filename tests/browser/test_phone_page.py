"""The teleop page on a phone (390 x 844, touch), in a real headless Chromium against a real
`archimede serve` (simulation): the 3-D canvas covers most of the screen and the viewer connects
by itself; the e-stop, the joysticks and the mode picker float over it, visible without scrolling
and not covered (elementFromPoint at their centres), clear of the viewer's own panel; nothing
overflows sideways; the rest of the panel opens over the view.
"""

from __future__ import annotations

import httpx
import pytest

from tests.browser.conftest import launch_chromium, open_teleop

pytestmark = pytest.mark.browser

PHONE = {"width": 390, "height": 844}
#: Share of the phone's screen the 3-D canvas must cover.
CANVAS_SHARE = 0.8
#: The viewer's panel label (RoverGui's server label): its bottom sheet holds it.
VIEWER_LABEL = "Archimede rover"


@pytest.fixture(scope="module")
def phone_context(tmp_path_factory, teleop_server):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = launch_chromium(
            playwright, tmp_path_factory.mktemp("phone-profile"), viewport=PHONE, is_mobile=True, has_touch=True
        )
        yield context
        context.close()


@pytest.fixture
def phone_page(phone_context, teleop_server):
    page = open_teleop(phone_context, teleop_server.url, viewer=True)
    yield page
    page.close()


def _box(page, selector: str) -> dict:
    box = page.locator(selector).first.bounding_box()
    assert box is not None, f"{selector} is not laid out"
    return box


def _uncovered(page, selector: str) -> bool:
    """The element at the centre of `selector`'s box is it (or inside it): nothing covers it."""
    return page.evaluate(
        """(selector) => {
            const el = document.querySelector(selector);
            const r = el.getBoundingClientRect();
            const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
            return hit !== null && (hit === el || el.contains(hit));
        }""",
        selector,
    )


def _inside_screen(box: dict) -> bool:
    return box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= PHONE["width"] and box["y"] + box["height"] <= PHONE["height"]


def _overlap(a: dict, b: dict) -> bool:
    return not (a["x"] + a["width"] <= b["x"] or b["x"] + b["width"] <= a["x"]
                or a["y"] + a["height"] <= b["y"] or b["y"] + b["height"] <= a["y"])  # fmt: skip


def _viewer_panel(page) -> dict:
    """The box of the viewer's own panel (the fixed sheet holding its label), in page pixels:
    the viewer's frame fills the screen from its top-left corner."""
    frame = page.frame_locator("#viser-frame")
    frame.get_by_text(VIEWER_LABEL).first.wait_for()  # connected by itself: the server's label shows
    box = frame.get_by_text(VIEWER_LABEL).first.evaluate(
        """(el) => {
            while (el && getComputedStyle(el).position !== "fixed") el = el.parentElement;
            if (!el) return null;
            const r = el.getBoundingClientRect();
            return {x: r.x, y: r.y, width: r.width, height: r.height};
        }"""
    )
    assert box is not None, "the viewer's panel is not a fixed sheet"
    frame_box = _box(page, "#viser-frame")
    return {**box, "x": box["x"] + frame_box["x"], "y": box["y"] + frame_box["y"]}


def test_on_a_phone_the_view_fills_the_screen_and_the_controls_float_over_it(phone_page):
    page = phone_page
    page.wait_for_function("() => document.querySelectorAll('#modes button').length > 0")
    viewer_panel = _viewer_panel(page)
    canvas = page.frame_locator("#viser-frame").locator("canvas").first.bounding_box()
    assert canvas is not None
    visible_w = min(canvas["x"] + canvas["width"], PHONE["width"]) - max(canvas["x"], 0)
    visible_h = min(canvas["y"] + canvas["height"], PHONE["height"]) - max(canvas["y"], 0)
    assert visible_w * visible_h >= CANVAS_SHARE * PHONE["width"] * PHONE["height"], canvas
    floating = {
        "e-stop": "#btn-estop",
        "move joystick": "#stick-move",
        "turn joystick": "#stick-yaw",
        "mode picker": "#modes",
        "first mode button": "#modes button",
    }
    for what, selector in floating.items():
        box = _box(page, selector)
        assert _inside_screen(box), (what, box)
        assert page.locator(selector).first.is_visible(), what
        assert not _overlap(box, viewer_panel), (what, box, viewer_panel)
    for what in ("#btn-estop", "#stick-move", "#stick-yaw", "#modes"):
        assert _uncovered(page, what), what
    sizes = page.evaluate(
        "() => ({sw: document.documentElement.scrollWidth, iw: innerWidth, sh: document.documentElement.scrollHeight, ih: innerHeight, y: scrollY})"
    )
    assert sizes["sw"] <= sizes["iw"] == PHONE["width"], sizes  # no sideways overflow
    assert sizes["sh"] <= sizes["ih"] and sizes["y"] == 0, sizes  # nothing below the fold to scroll to


def test_on_a_phone_the_estop_stops_and_the_rest_of_the_panel_opens_over_the_view(phone_page, teleop_server):
    page = phone_page
    assert not page.locator("#btn-take").is_visible()
    page.locator("#btn-panel").tap()
    page.locator("#btn-take").wait_for(state="visible")
    assert _inside_screen(_box(page, "#btn-take"))
    page.locator("#btn-panel").tap()
    page.locator("#btn-take").wait_for(state="hidden")
    page.locator("#btn-estop").tap()
    teleop_server.wait_state(lambda s: s["estop"], "the e-stop latched from the phone")
    httpx.post(teleop_server.url + "api/estop/release", params={"generation": teleop_server.state()["estop_generation"]}, timeout=10.0)
    teleop_server.wait_state(lambda s: not s["estop"], "the e-stop released")
