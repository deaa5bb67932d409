"""The page's drive send rate follows the watchdog the server names in its hello: a server
started with a shorter watchdog gets drive frames more often, three per watchdog period."""

from __future__ import annotations

import pytest

from tests.browser.conftest import CHROMIUM, open_teleop, start_server, stop_server

pytestmark = pytest.mark.browser

#: A watchdog well under the default (0.3 s): watchdog/3 is 30 ms, inside the page's clamp.
SHORT_WATCHDOG_S = 0.09

#: Records every setInterval the page asks for (the period it schedules each function at).
RECORD_INTERVALS = """
window.__intervals = [];
const original = window.setInterval;
window.setInterval = function (fn, delay, ...rest) {
  window.__intervals.push({ name: fn && fn.name, delay });
  return original.call(window, fn, delay, ...rest);
};
"""


@pytest.fixture(scope="module")
def short_watchdog_server(tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing")
    workdir = tmp_path_factory.mktemp("serve-watchdog")
    config = workdir / "watchdog.toml"
    config.write_text(f"watchdog_s = {SHORT_WATCHDOG_S}\n")
    server = start_server(workdir, "--config", str(config))
    yield server
    stop_server(server)


def send_loop_periods(page) -> list[float]:
    return page.evaluate(
        "window.__intervals.filter((i) => i.name === 'tick').map((i) => i.delay)"
    )


def test_a_shorter_watchdog_makes_the_page_send_three_frames_per_watchdog(
    browser_context, short_watchdog_server
):
    page = open_teleop(browser_context, short_watchdog_server.url, RECORD_INTERVALS)
    try:
        assert page.evaluate("window.teleop.app.watchdog") == pytest.approx(
            SHORT_WATCHDOG_S
        )
        page.wait_for_function("() => window.teleop.app.sendPeriodMs !== null")
        assert page.evaluate("window.teleop.app.sendPeriodMs") == pytest.approx(
            1000 * SHORT_WATCHDOG_S / 3
        )
        # The loop that runs is the one at that period (it was rescheduled after the hello).
        assert send_loop_periods(page)[-1] == pytest.approx(1000 * SHORT_WATCHDOG_S / 3)
    finally:
        page.close()


def test_the_default_watchdog_keeps_20_hz_and_the_period_is_clamped(
    page, teleop_server
):
    assert page.evaluate("window.teleop.app.sendPeriodMs") == pytest.approx(50.0)
    periods = page.evaluate(
        "async () => { const d = await import('/drive.js');"
        " return [0.06, 0.09, 0.3, 1.0].map((w) => d.sendPeriodMs(w)); }"
    )
    assert periods == pytest.approx([20.0, 30.0, 50.0, 50.0])
