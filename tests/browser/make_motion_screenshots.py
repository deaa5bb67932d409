"""Make docs/preview.png and docs/delay.png: the motion preview while a command is held, and the
predictive display on a delayed link.

Run by hand (not collected by pytest, never run by the tests):

    .venv/bin/python tests/browser/make_motion_screenshots.py [--out DIR] [--delay SECONDS]

For each picture it starts `archimede serve` (simulation; the second with --link-delay) on a free
127.0.0.1 port with limits that make W+Q a wide arc and a 6 s preview horizon, opens the page in headless Chromium, holds W+Q (forward, turning left) and takes
the screenshot while the keys are held: preview.png once the rover has driven ARC_M of its arc
(the blue ghost at the end of the preview horizon and its path ahead), delay.png once the
prediction runs steadily ahead of the delayed rover (the orange ghost where a command sent now
takes effect, the path from the delayed rover to it, the preview continuing from it). Every wait
is on a condition with a deadline; none sleeps.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.browser.conftest import (  # noqa: E402
    CHROMIUM,
    START_DEADLINE,
    launch_chromium,
    start_server,
    stop_server,
)
from tests.browser.make_screenshot import drive_arc, let_go  # noqa: E402

#: Path driven before the preview picture [m].
ARC_M = 0.3
#: The operator's limits the pictures are taken with [m/s, rad/s]: W+Q asks for half of each, an
#: arc of radius 1.6 m at 0.4 m/s, wide and fast enough to show the paths.
MAX_LINEAR_SPEED = 0.8
MAX_YAW_RATE = 0.5
#: The preview horizon of the pictures [s]: longer than the 3 s default, so the path clears the
#: rover in the camera's view.
HORIZON_S = 6.0
#: The delayed picture waits until the prediction leads the delayed odometry by this share of
#: a round trip at the speed driven (the ramp is over and the link is full).
LEAD_SHARE = 0.8


def _lead(state: dict) -> float:
    """How far the predicted pose is ahead of the delayed odometry pose [m]."""
    predicted, odometry = state["predicted_pose"], state["odometry_pose"]
    return math.hypot(predicted["x"] - odometry["x"], predicted["y"] - odometry["y"])


def shoot(tmp_path: Path, name: str, extra: tuple[str, ...], ready) -> Path:
    """Serve with `extra` flags, hold W+Q until ready(page, server, start_state), screenshot."""
    from playwright.sync_api import sync_playwright

    workdir = tmp_path / name
    workdir.mkdir()
    config = workdir / "pictures.toml"
    config.write_text(
        f"max_linear_speed = {MAX_LINEAR_SPEED}\nmax_yaw_rate = {MAX_YAW_RATE}\npreview_horizon_s = {HORIZON_S}\n"
    )
    server = start_server(workdir, "--config", str(config), *extra)
    try:
        with sync_playwright() as playwright:
            # The software-rendered viewer is slow: the bound is about liveness, not speed.
            context = launch_chromium(playwright, workdir / "profile", START_DEADLINE)
            page = context.new_page()
            page.goto(server.url)
            page.wait_for_function("() => window.teleop && window.teleop.app.latest !== null")
            viewer = page.frame_locator("#viser-frame")
            viewer.locator("p", has_text="Click-to-drive:").wait_for()
            page.locator("#log").click()  # keyboard focus on the page
            start = server.state()
            drive_arc(page, server, 0.02, "the rover moving")
            viewer.locator("p", has_text="Phase: driving").wait_for()  # the viewer keeps up
            ready(page, server, start)
            page.evaluate("document.querySelector('.panel').scrollTop = 0")
            shot = workdir / f"{name}.png"
            page.screenshot(path=str(shot))
            let_go(page)
            context.close()
    finally:
        stop_server(server)
    return shot


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs")
    parser.add_argument("--delay", type=float, default=1.3, help="one-way link delay of delay.png [s]")
    args = parser.parse_args(argv)
    if not CHROMIUM.exists():
        print(f"{CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 1

    def preview_ready(page, server, start) -> None:
        server.wait_state(
            lambda s: s["distance_travelled"] - start["distance_travelled"] >= ARC_M, f"{ARC_M} m of the arc",
            deadline=START_DEADLINE,
        )

    def delay_ready(page, server, start) -> None:
        def leading(state: dict) -> bool:
            speed = math.hypot(state["twist"]["vx"], state["twist"]["vy"])
            return state["phase"] == "drive" and speed > 0.0 and _lead(state) >= LEAD_SHARE * 2 * args.delay * speed

        server.wait_state(leading, "the prediction a round trip ahead", deadline=START_DEADLINE)

    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        args.out.mkdir(parents=True, exist_ok=True)
        for name, extra, ready in (
            ("preview", (), preview_ready),
            ("delay", ("--link-delay", str(args.delay)), delay_ready),
        ):
            shot = shoot(tmp_path, name, extra, ready)
            shutil.copyfile(shot, args.out / f"{name}.png")
            print(f"wrote {args.out / f'{name}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
