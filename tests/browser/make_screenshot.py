"""Make docs/screenshot.png: the teleop page with the 3-D view, the rover turning on an arc.

Run by hand (not collected by pytest, never run by the tests):

    .venv/bin/python tests/browser/make_screenshot.py [--output PATH]

It starts `archimede serve` (simulation) on a free 127.0.0.1 port, opens the page in headless
Chromium, picks General Ackermann, holds W+Q until the rover has driven an arc (traces, ICRs,
wheel arrows visible), lets go until the viewer shows the rover at rest, turns again until the
viewer shows it driving, and saves the screenshot to a temporary directory, then copies it to
PATH (default: docs/screenshot.png in the repository). Every wait is on a condition with a
deadline; none sleeps.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.browser.conftest import (  # noqa: E402
    CHROMIUM,
    DEADLINE,
    START_DEADLINE,
    launch_chromium,
    start_server,
    stop_server,
)

#: Path length of the first arc, so the traces show [m] (W+Q turns on a tight circle, so this
#: is distance travelled, not displacement).
ARC_M = 0.5
#: How far into the second turn the picture is taken [m of path].
SHOT_AFTER_M = 0.3


def _xy(state: dict) -> tuple[float, float]:
    return state["truth_pose"]["x"], state["truth_pose"]["y"]


def drive_arc(page, server, metres: float, what: str) -> dict:
    """Hold W+Q (forward and turn left) until the rover has travelled `metres` of path; returns
    that state with the keys still held."""
    start = server.state()["distance_travelled"]
    page.keyboard.down("w")
    page.keyboard.down("q")
    return server.wait_state(lambda s: s["distance_travelled"] - start >= metres, what, deadline=START_DEADLINE)


def let_go(page) -> None:
    page.keyboard.up("q")
    page.keyboard.up("w")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=REPO / "docs" / "screenshot.png")
    args = parser.parse_args(argv)
    if not CHROMIUM.exists():
        print(f"{CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        server = start_server(tmp_path)
        try:
            with sync_playwright() as playwright:
                # The software-rendered viewer is slow: the bound is about liveness, not speed.
                context = launch_chromium(playwright, tmp_path / "profile", START_DEADLINE)
                page = context.new_page()
                page.goto(server.url)
                page.wait_for_function("() => window.teleop && window.teleop.app.latest !== null")
                page.locator('#modes button[data-mode="general_ackermann"]').click()
                server.wait_state(lambda s: s["mode"] == "general_ackermann", "general_ackermann")
                viewer = page.frame_locator("#viser-frame")
                # The tab's own click-to-drive line: the viewer has replayed the scene and viser
                # has registered the tab.
                viewer.locator("p", has_text="Click-to-drive:").wait_for()
                page.locator("#log").click()  # keyboard focus on the page
                start = server.state()["distance_travelled"]
                drive_arc(page, server, ARC_M, f"a {ARC_M} m arc")
                let_go(page)
                rest = server.wait_state(
                    lambda s: s["phase"] == "idle" and all(abs(v) < 1e-6 for v in s["twist"].values()),
                    "the rover at rest",
                    deadline=DEADLINE,
                )
                # The viewer caught up: its pose readout shows where the rover came to rest.
                for value in _xy(rest):
                    viewer.get_by_text(f"{value:+.3f}", exact=True).first.wait_for()
                # Turn again for the picture, so the ICRs, axle lines and wheel arrows are on screen,
                # once the viewer says the rover is driving.
                state = drive_arc(page, server, SHOT_AFTER_M, "the second turn under way")
                viewer.locator("p", has_text="Phase: driving").wait_for()
                moved = state["distance_travelled"] - start
                page.evaluate("document.querySelector('.panel').scrollTop = 0")
                shot = tmp_path / "screenshot.png"
                page.screenshot(path=str(shot))
                let_go(page)
                context.close()
            args.output.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, args.output)
        finally:
            stop_server(server)
    print(f"wrote {args.output} (rover travelled {moved:.2f} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
