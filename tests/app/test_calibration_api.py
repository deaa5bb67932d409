"""Soil calibration over the API, as the page asks for it: a real server, recordings made by the
simulation on a soil the test picks, a fit in the server's worker process, its report and files,
and the simulation restarted on the fitted soil."""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
import typing

import pytest

from app.api.routes.calibration import FitName
from experiments.calibration import FITTABLE
from experiments.scenario_recording import scenario_meta, scenario_states, write_scenario_recording
from experiments.scenarios import run_scenario
from recording import SessionRecorder
from sim.soils import SOILS
from tests.app.conftest import POLL_INTERVAL

#: The hidden soil: tephra with a stronger friction angle (the one parameter fitted here).
HIDDEN = dataclasses.replace(SOILS["tephra"], name="hidden", friction_angle=math.radians(44.0))
#: Generous bound on a calibration of two short recordings [s]; it takes a few seconds.
FIT_DEADLINE = 180.0


@pytest.fixture(scope="module")
def calibration_server(launch, tmp_path_factory):
    recordings = tmp_path_factory.mktemp("calibration-recordings")
    for slope in (6.0, 18.0):
        result = run_scenario("uphill", soil=HIDDEN, slope_deg=slope, duration=2.5, keep_ticks=True)
        write_scenario_recording(result, recordings, f"uphill_hidden_{slope:g}deg")
    still = run_scenario("uphill", soil=HIDDEN, slope_deg=6.0, duration=1.5, keep_ticks=True)
    first = scenario_states(still)[0]
    recorder = SessionRecorder(recordings, fsync=False)
    info = recorder.start(scenario_meta(still))
    for k in range(100):
        recorder.record(dataclasses.replace(first, time=first.time + k / 100.0))
    recorder.stop()
    server = launch("--recordings", str(recordings), "--terrain", "incline", "--slope", "6", "--soil", "tephra")
    server.still_name = info.name
    yield server
    server.stop()


def _wait_done(http, job_id: str) -> dict:
    end = time.monotonic() + FIT_DEADLINE
    while True:
        job = http.get(f"api/calibrations/{job_id}").json()
        assert 0.0 <= job["progress"] <= 1.0
        if job["state"] != "running":
            return job
        assert time.monotonic() < end, f"the calibration did not finish within {FIT_DEADLINE} s: {job}"
        time.sleep(POLL_INTERVAL)  # a poll interval inside the deadline loop


def test_the_api_names_exactly_the_fittable_parameters():
    assert set(typing.get_args(FitName)) == set(FITTABLE)


def test_a_calibration_fits_reports_and_restarts_the_simulation_on_its_soil(calibration_server):
    server = calibration_server
    with server.client() as http:
        started = http.post("api/calibrations", json={
            "recordings": ["uphill_hidden_6deg.mcap", "uphill_hidden_18deg.mcap"], "start": "tephra",
            "fit": ["friction_angle"]})
        assert started.status_code == 202, started.text
        job = started.json()
        assert job["state"] in ("running", "done") and job["fit"] == ["friction_angle"]
        job = _wait_done(http, job["id"])
        assert job["state"] == "done", job["message"]
        assert job["progress"] == 1.0 and job["can_apply"] and job["runs_simulated"] >= 4
        (parameter,) = job["report"]["parameters"]
        assert parameter["fitted_deg"] == pytest.approx(44.0, abs=0.3) and parameter["uncertainty"] > 0.0
        for run in job["report"]["runs"]:
            assert abs(run["after"]["slip_gap_pp"]) < 0.5 < abs(run["before"]["slip_gap_pp"])
        files = {f["name"]: f["url"] for f in job["files"]}
        assert set(files) == {"fitted_soil.toml", "calibration.json", "slip_vs_slope.png"}
        plot = http.get(files["slip_vs_slope.png"])
        assert plot.status_code == 200 and plot.headers["content-type"] == "image/png" and plot.content[:4] == b"\x89PNG"
        soil = tomllib.loads(http.get(files["fitted_soil.toml"]).text)
        assert soil["name"] == "tephra_calibrated" and soil["friction_angle"] == pytest.approx(parameter["fitted"])
        assert [j["id"] for j in http.get("api/calibrations").json()["calibrations"]][0] == job["id"]
        assert server.state()["backend"]["details"]["soil"] == "tephra"
        applied = http.post(f"api/calibrations/{job['id']}/apply")
        assert applied.status_code == 202 and applied.json() == {"accepted": True, "soil": "tephra_calibrated"}
    state = server.wait_state(lambda s: s["backend"]["details"].get("soil") == "tephra_calibrated")
    assert state["backend"]["details"]["terrain"]["slope_deg"] == pytest.approx(6.0)  # same world, new soil


def test_a_recording_without_motion_fails_the_calibration_saying_why(calibration_server):
    with calibration_server.client() as http:
        started = http.post("api/calibrations", json={
            "recordings": [calibration_server.still_name], "start": "eac1a", "fit": ["cohesion"]})
        assert started.status_code == 202, started.text
        job = _wait_done(http, started.json()["id"])
        assert job["state"] == "failed" and "has no motion" in job["message"] and not job["can_apply"]
        assert http.get(f"api/calibrations/{job['id']}/files/fitted_soil.toml").status_code == 409
        assert http.post(f"api/calibrations/{job['id']}/apply").status_code == 409


@pytest.mark.parametrize(
    ("body", "status", "named"),
    [
        ({"recordings": ["absent.mcap"], "start": "tephra", "fit": ["sinkage"]}, 404, "absent.mcap"),
        ({"recordings": ["../x.mcap"], "start": "tephra", "fit": ["sinkage"]}, 400, "is not valid"),
        ({"recordings": ["uphill_hidden_6deg.mcap"], "start": "hard", "fit": ["sinkage"]}, 422, "start"),
        ({"recordings": ["uphill_hidden_6deg.mcap"], "start": "tephra", "fit": ["porosity"]}, 422, "fit"),
        ({"recordings": [], "start": "tephra", "fit": ["sinkage"]}, 422, "recordings"),
        ({"recordings": ["uphill_hidden_6deg.mcap"], "start": "tephra", "fit": ["sinkage"], "slope_deg": 45}, 422, "slope_deg"),
    ],
)
def test_bad_requests_are_refused_naming_the_problem(calibration_server, body, status, named):
    with calibration_server.client() as http:
        answer = http.post("api/calibrations", json=body)
        assert answer.status_code == status and named in answer.text


def test_an_unknown_calibration_is_a_404(calibration_server):
    with calibration_server.client() as http:
        assert http.get("api/calibrations/0123abcd").status_code == 404
        assert http.post("api/calibrations/0123abcd/apply").status_code == 404
