"""The Recording panel's soil calibration in a real headless Chromium against a real `archimede
serve` (simulation on an incline): pick recordings, press Calibrate, watch the progress, read
the report, and restart the simulation on the fitted soil."""

from __future__ import annotations

import dataclasses
import math

import pytest

from experiments.scenario_recording import write_scenario_recording
from experiments.scenarios import run_scenario
from sim.soils import SOILS
from tests.browser.conftest import CHROMIUM, open_teleop, start_server, stop_server

pytestmark = pytest.mark.browser

#: A calibration of two short recordings takes seconds; the bound is generous for busy cores [ms].
FIT_DEADLINE_MS = 180_000
HIDDEN = dataclasses.replace(SOILS["tephra"], name="hidden", friction_angle=math.radians(44.0))
NAMES = ("uphill_hidden_6deg.mcap", "uphill_hidden_18deg.mcap")


@pytest.fixture(scope="module")
def calibration_server(tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)")
    workdir = tmp_path_factory.mktemp("serve-calibration")
    for slope in (6.0, 18.0):
        result = run_scenario("uphill", soil=HIDDEN, slope_deg=slope, duration=2.5, keep_ticks=True)
        write_scenario_recording(result, workdir / "recordings", f"uphill_hidden_{slope:g}deg")
    server = start_server(workdir, "--terrain", "incline", "--slope", "6", "--soil", "tephra")
    yield server
    stop_server(server)


def test_calibrate_from_the_page_and_restart_on_the_fitted_soil(browser_context, calibration_server):
    page = open_teleop(browser_context, calibration_server.url)
    try:
        page.get_by_text("Calibrate the soil").click()
        for name in NAMES:
            page.get_by_label(name, exact=True).check()
        page.get_by_label("shear modulus K").uncheck()  # fit the friction angle alone: quicker
        assert page.get_by_label("friction angle φ").is_checked()
        calibrate = page.get_by_role("button", name="Calibrate", exact=True)
        assert calibrate.is_enabled()
        calibrate.click()
        page.wait_for_function("() => document.querySelector('#calibrate').dataset.state !== undefined")
        page.wait_for_function("() => document.querySelector('#calibrate').dataset.state !== 'running'",
                               timeout=FIT_DEADLINE_MS)
        status = page.locator("#cal-status").text_content()
        assert status.startswith("Done: fitted friction_angle"), status
        assert page.locator("#cal-progress").evaluate("p => p.value") == 1.0
        row = page.locator("#cal-report table[data-role=parameters] tr").nth(1).locator("td")
        assert row.nth(0).text_content() == "friction_angle" and row.nth(3).text_content() == "deg"
        fitted = float(row.nth(2).text_content().split("±")[0])
        assert fitted == pytest.approx(44.0, abs=0.3)
        assert page.locator("#cal-report table[data-role=runs] tr").count() == 1 + len(NAMES)
        page.locator("#cal-report img").evaluate("img => img.decode()")  # the plot loaded
        assert page.locator("#cal-report img").evaluate("img => img.naturalWidth") > 100
        assert page.get_by_role("link", name="fitted_soil.toml").get_attribute("download") == "fitted_soil.toml"
        page.get_by_role("button", name="Restart the simulation on the fitted soil").click()
        calibration_server.wait_state(lambda s: s["backend"]["details"].get("soil") == "tephra_calibrated",
                                      "the simulation on the fitted soil")
        page.wait_for_function("() => document.querySelector('#cal-status').textContent.includes('restarted on')")
    finally:
        page.close()
