"""Soil calibration from the page: fit the simulated soil to recordings, watch the fit, read its
report, and restart the simulation on the fitted soil.

POST /api/calibrations starts one (app.calibration_jobs: in a spawned worker process, never in
the server's threads, one at a time); GET /api/calibrations/{id} is its state and progress, then
its report (experiments.calibration: each parameter with its uncertainty, the gap per run before
and after); GET .../files/{file} serves its fitted soil file, report and plot; POST .../apply
rebuilds the simulation on the fitted soil through the control loop's reset (lease and e-stop
rules as for POST /api/reset), and only when the backend is the simulation. Starting and applying
need the token when one is set (a calibration takes a core for a while; applying resets the
rover); reading needs nothing, like the recordings' analyses. The handlers are plain defs:
FastAPI runs them in its thread pool, so reading the small progress and report files and
starting the worker process never block the event loop.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Path, status
from fastapi.responses import FileResponse
from pydantic import Field

from app.api.deps import Driver, RuntimeDep, port_errors
from app.api.models import RECORDING_NAME_PATTERN, ErrorOut, _In, _Out
from app.api.routes.recordings import recording_path
from app.calibration_jobs import FILES, CalibrationBusy, CalibrationRefused, Job
from sim.soil_file import load_soil_file
from sim.soils import GROUNDS, SOILS, SETUPS

router = APIRouter(prefix="/api/calibrations", tags=["calibration"])
PREFIX = "/api/calibrations"

#: The soils a calibration may start from: the ones with a slip model, and the setups on them.
StartSoil = Literal[tuple(g for g in GROUNDS if g in SETUPS or SOILS[g].deformable)]  # type: ignore[valid-type]
#: The parameters a fit may name (experiments.calibration.FITTABLE; test_calibration_api checks they agree).
FitName = Literal["cohesion", "friction_angle", "shear_modulus", "sinkage", "rolling_resistance", "contact_friction"]
ID_PATTERN = r"^[0-9a-f]{8}$"
CalibrationId = Annotated[
    str, Path(description="A calibration's id, as POST /api/calibrations answered it", examples=["0a1b2c3d"],
              json_schema_extra={"pattern": ID_PATTERN})
]
FileName = Literal[FILES]  # type: ignore[valid-type]
MEDIA_TYPES = {".png": "image/png", ".json": "application/json", ".toml": "application/toml"}
UNKNOWN = {404: {"model": ErrorOut, "description": "No calibration with this id (the server forgets them at restart)"}}


class CalibrationStartIn(_In):
    recordings: list[Annotated[str, Field(max_length=200, json_schema_extra={"pattern": RECORDING_NAME_PATTERN})]] = Field(
        min_length=1, max_length=20, description="Recording file names, as GET /api/recordings lists them"
    )
    start: StartSoil = Field(description="The soil the fit starts from (and keeps the other parameters of)")
    fit: list[FitName] = Field(min_length=1, max_length=6, description="The soil parameters to fit")
    slope_deg: float | None = Field(
        None, ge=0.0, le=30.0, description="Slope [deg] of the recordings whose metadata does not say it"
    )


class CalibrationFileOut(_Out):
    name: str
    url: str


class CalibrationOut(_Out):
    """A calibration: running (progress), done (its report and files) or failed (why)."""

    id: str
    state: Literal["running", "done", "failed"]
    progress: float = Field(ge=0.0, le=1.0, description="Fraction of the fit's budget of candidate soils used")
    runs_simulated: int = Field(description="Recording replays simulated so far")
    evaluations: int = Field(description="Candidate soils replayed so far")
    max_evaluations: int = Field(description="The fit's budget of candidate soils (0 before the first replay)")
    message: str = Field(description="What is happening, what was fitted, or why it failed")
    recordings: list[str]
    start: str
    fit: list[str]
    slope_deg: float | None
    report: dict[str, Any] | None = Field(
        description="calibration.json once done: each parameter's start, fitted value and uncertainty "
        "(standard deviation, soil file units), their correlation, the gap per run before and after"
    )
    files: list[CalibrationFileOut] = Field(description="The fitted soil file (TOML), the report (JSON), the plot (PNG)")
    can_apply: bool = Field(description="Done, and the backend is the simulation: POST .../apply restarts it on the fitted soil")


class CalibrationsOut(_Out):
    calibrations: list[CalibrationOut] = Field(description="Newest first")


class CalibrationAppliedOut(_Out):
    accepted: bool
    soil: str = Field(description="The soil the simulation restarts on")


def _out(runtime, job: Job) -> CalibrationOut:
    facts = job.status()
    files = [CalibrationFileOut(name=f, url=f"{PREFIX}/{job.id}/files/{f}") for f in facts.pop("files")]
    return CalibrationOut(**facts, files=files, can_apply=facts["state"] == "done" and runtime.simulated)


def _job(runtime, job_id: str) -> Job:
    job = runtime.calibrations.get(job_id)
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no calibration {job_id!r}; GET /api/calibrations lists them")
    return job


@router.post(
    "", status_code=202, response_model=CalibrationOut,
    responses={400: {"model": ErrorOut, "description": "A name that is not a recording file name"},
               404: {"model": ErrorOut, "description": "No such recording"},
               409: {"model": ErrorOut, "description": "A calibration is running, or a recording is still being written"}},
    summary="Start fitting the simulated soil to recordings (in a worker process; poll GET .../{id})",
)
def start_calibration(runtime: RuntimeDep, body: CalibrationStartIn, _driver: Driver) -> CalibrationOut:
    paths = [recording_path(runtime, name) for name in body.recordings]
    recorder = runtime.recorder.status()
    if recorder["recording"] and recorder["name"] in body.recordings:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"recording {recorder['name']!r} is still being written; POST /api/recordings/stop first")
    try:
        job = runtime.calibrations.start(paths, body.start, list(body.fit), body.slope_deg)
    except CalibrationBusy as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    except CalibrationRefused as error:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(error)) from None
    return _out(runtime, job)


@router.get("", response_model=CalibrationsOut, summary="The calibrations of this server run, newest first")
def list_calibrations(runtime: RuntimeDep) -> CalibrationsOut:
    return CalibrationsOut(calibrations=[_out(runtime, job) for job in runtime.calibrations.jobs()])


@router.get("/{job_id}", response_model=CalibrationOut, responses=UNKNOWN,
            summary="A calibration's state and progress; its report once done")
def get_calibration(runtime: RuntimeDep, job_id: CalibrationId) -> CalibrationOut:
    return _out(runtime, _job(runtime, job_id))


@router.get(
    "/{job_id}/files/{file}", response_class=FileResponse,
    responses={200: {"content": {"image/png": {}, "application/json": {}, "application/toml": {}},
                     "description": "A file of the calibration"},
               **UNKNOWN, 409: {"model": ErrorOut, "description": "The calibration has not finished, or failed"}},
    summary="A finished calibration's fitted soil file (TOML), report (JSON) or plot (PNG)",
)
def calibration_file(runtime: RuntimeDep, job_id: CalibrationId, file: FileName) -> FileResponse:
    job = _job(runtime, job_id)
    if job.fitted_soil_path is None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"calibration {job_id} has no files: it is {job.status()['state']}")
    target = job.directory / file  # one of FILES: the request never builds a path of its own
    return FileResponse(target, media_type=MEDIA_TYPES[target.suffix], filename=file)


@router.post(
    "/{job_id}/apply", status_code=202, response_model=CalibrationAppliedOut,
    responses={**UNKNOWN, 409: {"model": ErrorOut, "description": "Not finished, not the simulation, another "
                                "client holds the lease, or the e-stop is latched"}},
    summary="Restart the simulation on the fitted soil (a reset: the rover back at its start, stopped)",
)
def apply_calibration(runtime: RuntimeDep, job_id: CalibrationId, driver: Driver) -> CalibrationAppliedOut:
    job = _job(runtime, job_id)
    path = job.fitted_soil_path
    if path is None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"calibration {job_id} has no fitted soil: it is {job.status()['state']}")
    if not runtime.simulated:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"the backend is {runtime.settings.rover.backend!r}: only the simulation's soil can be changed")
    soil = load_soil_file(path)
    with port_errors():
        runtime.restart_on_soil(soil, source=driver)
    return CalibrationAppliedOut(accepted=True, soil=soil.name)
