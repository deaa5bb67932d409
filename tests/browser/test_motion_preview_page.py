"""The motion preview from the page, end to end: headless Chromium on the teleop page, a real
server, and a second viser client on the relay that reads what the scene shows (the rendered
canvas cannot be inspected, the scene's nodes can)."""

from __future__ import annotations

import math

from tests.app.test_scene import SceneMirror
from tests.browser.test_teleop_page import _PICKED, _command_is_zero, _pick_readout, _ready


def _mirror(server) -> SceneMirror:
    return SceneMirror(url="ws" + server.url[len("http") :] + "viser")


def _preview_shown(mirror: SceneMirror) -> bool:
    node = mirror.nodes.get("/preview")
    return node is not None and node["visible"]


def _ghost_ahead(mirror: SceneMirror) -> bool:
    ghost = mirror.nodes.get("/preview/ghost")
    return ghost is not None and ghost["position"] is not None and math.hypot(*ghost["position"][:2]) > 0.05


def test_a_click_on_the_ground_previews_the_drive_about_it_before_driving(viewer_page, teleop_server):
    page = viewer_page
    _ready(page, teleop_server, "symmetric_ackermann")
    viewer = page.frame_locator("#viser-frame")
    readout = _pick_readout(viewer)
    if _PICKED.search(readout.text_content()):  # the pick is shared: an earlier tab's is still set
        viewer.get_by_role("button", name="Forget picked ICR").click()
        viewer.locator("p", has_text="no ICR picked").wait_for()
    mirror = _mirror(teleop_server)
    try:
        mirror.poll(lambda m: "/preview" in m.nodes and not _preview_shown(m), "no preview before a pick")
        box = page.locator("#viser-frame").bounding_box()
        page.mouse.click(box["x"] + 0.3 * box["width"], box["y"] + 0.7 * box["height"])
        viewer.locator("p", has_text="picked ICR").wait_for()
        mirror.poll(lambda m: _preview_shown(m) and _ghost_ahead(m), "the preview of the drive about the pick")
        state = teleop_server.state()
        assert state["phase"] == "idle" and _command_is_zero(state), "a preview moves nothing"
        viewer.get_by_role("button", name="Forget picked ICR").click()
        mirror.poll(lambda m: not _preview_shown(m), "the preview gone with the pick")
    finally:
        mirror.close()


def test_holding_a_key_shows_the_preview_and_letting_go_hides_it(page, teleop_server):
    _ready(page, teleop_server, "symmetric_ackermann")
    mirror = _mirror(teleop_server)
    try:
        mirror.poll(lambda m: "/preview" in m.nodes, "the preview nodes")
        page.keyboard.down("w")
        page.keyboard.down("q")
        try:
            teleop_server.wait_state(lambda s: s["phase"] == "drive", "driving")
            mirror.poll(lambda m: _preview_shown(m) and _ghost_ahead(m), "the preview while the keys are held")
        finally:
            page.keyboard.up("q")
            page.keyboard.up("w")
        teleop_server.wait_state(_command_is_zero, "the command zero once the keys are let go")
        mirror.poll(lambda m: not _preview_shown(m), "the preview hidden once the keys are let go")
    finally:
        mirror.close()
