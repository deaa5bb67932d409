"""Make docs/whatif.png (the what-if panel, edited regions beside the real ones) and
docs/phone.png (the page at 390 x 844).

Run by hand (not collected by pytest, never run by the tests):

    .venv/bin/python tests/browser/make_whatif_screenshots.py [--docs DIR]

It serves the app (simulation) in this process on a free 127.0.0.1 port, so it can set the
what-if sliders of the viewer's tab directly (the same handles a person drags), opens the page
in headless Chromium, picks Outer Ackermann, edits every steering range to +-45 deg and lx to
0.30 m, opens the viewer's What-if folder and saves the page; then opens the page as a 390 x 844
touch screen and saves that. Every wait is on a condition with a deadline; none sleeps.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

import httpx  # noqa: E402
import uvicorn  # noqa: E402

from app.server import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.browser.conftest import CHROMIUM, START_DEADLINE, launch_chromium  # noqa: E402

PHONE = {"width": 390, "height": 844}
#: The edit shown: every range +-45 deg, a shorter wheelbase.
EDITED_DEG = (-45.0, 45.0)
EDITED_LX = 0.30
#: The viewer's folders folded for the picture (app.gui.panel, app.gui.scene_panel).
FOLD = ("Drive", "Status", "Pose", "Wheels", "Odometry error", "Scene and click-to-drive")
#: Where and how far the mouse wheel zooms the 3-D view out [px], [wheel delta].
ZOOM_AT = (300, 600)
ZOOM_OUT_WHEEL = 2000
#: Pause between two polls of a condition [s] (a poll interval, not a synchronisation).
POLL_S = 0.05


def wait_for(condition, what: str, deadline: float = START_DEADLINE):
    end = time.monotonic() + deadline
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise RuntimeError(f"{what}: not seen within {deadline} s")
        time.sleep(POLL_S)  # poll interval of the deadline loop above


def serve(tmp: Path):
    """The app on a free loopback port, in a thread; (url, app, uvicorn server, its thread)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    settings = Settings(recording={"recordings_dir": tmp / "recordings"})
    app = create_app(settings, port=port)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on", ws_per_message_deflate=False))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}/"

    def healthy() -> bool:
        try:
            return httpx.get(url + "api/health", timeout=5.0).status_code == 200
        except httpx.HTTPError:
            return False

    wait_for(healthy, "the server answering /api/health")
    return url, app, server, thread


def whatif_shot(context, url: str, app, out: Path) -> None:
    page = context.new_page()
    page.goto(url)
    page.wait_for_function("() => window.teleop && window.teleop.app.latest !== null && window.teleop.app.facts")
    page.locator('#modes button[data-mode="outer_ackermann"]').click()
    wait_for(lambda: httpx.get(url + "api/state", timeout=5.0).json()["mode"] == "outer_ackermann", "outer_ackermann")
    viewer = page.frame_locator("#viser-frame")
    viewer.get_by_text("What-if geometry").first.wait_for()
    tab = wait_for(lambda: (app.state.runtime.whatif.tabs() or [None])[0], "the tab's what-if panel")
    for low, high in tab.sliders:
        low.value, high.value = EDITED_DEG
    tab.lx.value = EDITED_LX
    # Fold the viewer's other folders so the what-if folder and its table are in view, then open it.
    for folder in FOLD:
        heading = viewer.get_by_text(folder, exact=True).first
        if heading.is_visible():
            heading.click()
    viewer.get_by_text("What-if geometry").first.click()
    viewer.get_by_text("lx, half-wheelbase [m]").first.wait_for()
    viewer.get_by_text("what-if [m]").first.wait_for()
    # Scroll the viewer's panel down to the radius table's last row.
    viewer.locator("td", has_text="General Ackermann").first.evaluate("(el) => el.scrollIntoView({block: 'end'})")
    # Zoom out over the ground so both wedges are in the picture, then give the page the focus back.
    page.mouse.move(*ZOOM_AT)
    page.mouse.wheel(0, ZOOM_OUT_WHEEL)
    page.locator("#log").click()
    page.wait_for_function("() => document.getElementById('focus-hint').hidden")
    page.evaluate("document.querySelector('.panel').scrollTop = 0")
    page.screenshot(path=str(out))
    page.close()


def phone_shot(playwright, profile: Path, url: str, out: Path) -> None:
    context = launch_chromium(playwright, profile, START_DEADLINE, viewport=PHONE, is_mobile=True, has_touch=True)
    page = context.new_page()
    page.goto(url)
    page.wait_for_function("() => window.teleop && document.querySelectorAll('#modes button').length > 0")
    page.frame_locator("#viser-frame").get_by_text("Archimede rover").first.wait_for()
    page.frame_locator("#viser-frame").locator("p", has_text="Click-to-drive:").first.wait_for(state="attached")
    page.screenshot(path=str(out))
    context.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", type=Path, default=REPO / "docs")
    args = parser.parse_args(argv)
    if not CHROMIUM.exists():
        print(f"{CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        url, app, server, thread = serve(tmp_path)
        try:
            with sync_playwright() as playwright:
                context = launch_chromium(playwright, tmp_path / "profile", START_DEADLINE)
                whatif_shot(context, url, app, tmp_path / "whatif.png")
                context.close()
                phone_shot(playwright, tmp_path / "phone-profile", url, tmp_path / "phone.png")
            args.docs.mkdir(parents=True, exist_ok=True)
            for name in ("whatif.png", "phone.png"):
                shutil.copyfile(tmp_path / name, args.docs / name)
        finally:
            server.should_exit = True  # the lifespan stops the runtime
            thread.join(timeout=START_DEADLINE)
    print(f"wrote {args.docs / 'whatif.png'} and {args.docs / 'phone.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
