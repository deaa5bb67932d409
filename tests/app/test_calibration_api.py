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
from sim.soil_file import soil_values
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
        assert job["plot_png"].startswith("data:image/png;base64,iVBOR")  # a PNG's signature, base64
        soil = tomllib.loads(job["fitted_soil_toml"])
        assert soil["name"] == "tephra_calibrated" and soil["friction_angle"] == pytest.approx(parameter["fitted"])
        assert job["report"]["fitted"]["friction_angle"] == soil["friction_angle"]
        assert server.state()["backend"]["details"]["soil"] == "tephra"
        applied = http.put("api/sim/soil", json=job["report"]["fitted"])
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
        assert job["report"] is None and job["fitted_soil_toml"] is None and job["plot_png"] is None


@pytest.mark.parametrize(
    ("body", "status", "named"),
    [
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


def test_a_missing_recording_fails_the_calibration_naming_it(calibration_server):
    with calibration_server.client() as http:
        started = http.post("api/calibrations", json={"recordings": ["absent.mcap"], "start": "tephra", "fit": ["sinkage"]})
        assert started.status_code == 202, started.text
        job = _wait_done(http, started.json()["id"])
        assert job["state"] == "failed" and "no recording named 'absent.mcap'" in job["message"]


def test_an_unknown_calibration_is_a_404(calibration_server):
    with calibration_server.client() as http:
        assert http.get("api/calibrations/0123abcd").status_code == 404


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"sinkage": 0.0}, "sinkage"),
        ({"deformable": False}, "deformable"),
        ({"friction_angle": 2.0}, "friction_angle"),
        ({"porosity": 0.3}, "porosity"),
        ({"name": "../soil"}, "name must be"),
    ],
)
def test_a_bad_soil_is_refused_and_the_simulation_keeps_its_own(calibration_server, change, named):
    soil = {**soil_values(SOILS["eac1a"]), "name": "lab", **change}
    before = calibration_server.state()["backend"]["details"]["soil"]
    with calibration_server.client() as http:
        answer = http.put("api/sim/soil", json=soil)
    assert answer.status_code == 422 and named in answer.text
    assert calibration_server.state()["backend"]["details"]["soil"] == before
